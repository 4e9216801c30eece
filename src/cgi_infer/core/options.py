"""Options of the inference step (the `inference:` section of a tool config)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cgi_infer.core.choices import FRICTION_MODES, LOSSES, OPTIMIZERS, SELECTION_MODES
from cgi_infer.core.constraint_types import CONSTRAINT_TYPES, PAPER_CONSTRAINT_TYPES
from cgi_infer.core.errors import InvalidOptionError

GRAVITY_SOURCES = ("segment", "free_space")
KINEMATIC_CRITERIA = ("cgi", "paper")


@dataclass(frozen=True)
class InferenceOptions:
    """How each segment is fitted and scored.

    Attributes:
        gravity: estimate the object's mass and centre of mass per segment and remove
            its weight before the force/moment criteria (departure (a) from the paper;
            False reproduces the paper).
        gravity_vector: gravitational acceleration in the world frame (m/s^2).
        gravity_source: "segment" (estimate (m, m c) in every segment, jointly with the
            multipliers) or "free_space" (use the weight the segmentation fitted to the
            recording's free-space motion, when it found one; else per segment).
        moment_length_m: characteristic length L weighing moments in the multiplier fit,
            ``|f|^2 + |n / L|^2`` (departure (b)); None reproduces the paper (unweighted).
        kinematic_orientation: add the orientation equations (scaled by
            ``moment_length_m``, or 0.1 m when that is None) to the kinematic criterion,
            which in the paper measures positions only (departure (c); False = paper).
        velocity_weight_s: weight (a time, s) of the velocity equations delta Phi in the
            fit objective, so they add lengths to lengths (departure (d)); 1.0 is the paper.
        angle_weight_m: weight (a length, m) of the angle equations (a sine) in the fit
            objective; None = the criterion's L (``moment_length_m``, 0.1 m) for
            kinematics-only segments, so the fit adds lengths to lengths as the criterion
            it must pass does (a departure: with a degree of tracking noise the paper's
            weight lets the angles outweigh 17 mm of position), and 1.0 (the paper) when
            the forces decide.
        fit_samples: fit on this many random samples of the segment (the paper's random
            sampling); 0 = all samples.
        restarts: random restarts of the kinematic fit besides the data-driven guesses.
        optimizer: "least_squares" (Levenberg-Marquardt on the stacked residuals with the
            analytic Jacobian) or "bfgs" (the scalar objective, as the paper did).
        seed: seed of the random sample selection and restarts (reproducible reports).
        min_eligible_fraction: a segment whose best model has fewer eligible samples than
            this fraction of its samples is reported as "unknown".
        kinematic_fraction: kinematics-only selection: a model "explains" a segment when
            at least this fraction of samples pass its position threshold.
        selection: "auto" (force/moment voting when the recording has wrenches, else
            kinematics-only), "force" (require wrenches), "kinematics" (least-DOF model
            that explains the positions), or "position_votes" (the paper's voting on
            the kinematic criterion alone: the ablation "without force and moment").
        friction: "sequential" (the paper: friction removed along v_hat and omega_hat after
            the reaction) or "joint" (friction magnitudes fitted with the multipliers).
        rest_speed: below this speed (m/s) / angular speed (rad/s, same number) a sample is
            at rest and no friction direction is removed.
        min_motion_m: a segment whose object moves less than this (m; the larger of the
            body origin's excursion and the turn times 0.1 m, see
            :func:`~cgi_infer.core.infer.motion_extent`) does not excite any constraint:
            it is reported as ``static``, with no fits. 0 = classify every segment (the
            paper). A departure from the paper.
        undecided_ties: when every model gets the same votes the data cannot tell the
            models apart: report ``unknown`` instead of the fewest-DOF model (False = the
            paper's tie-break). A departure from the paper.
        kinematic_criteria: "cgi" (the hinge's position criterion is the body origin's
            distance from its circle, and its orientation criterion the two tilt angles,
            free of the lever arm, see ``AxialRotation.kinematic_error``; a departure) or
            "paper" (Table 2 to the letter: the distance of s* from the axis line).
        loss: "tukey" (robust fit: per-sample Tukey biweights from the data's own
            residual scale, see :mod:`cgi_infer.core.fit`; a departure) or "linear"
            (plain least squares, the paper).
        auto_thresholds: each model's position threshold derived from the recording's
            own noise and the model's fitted geometry (see :mod:`cgi_infer.core.noise`);
            set by a config's ``thresholds: auto``. A departure from the paper.
        models: the candidate constraint types, fitted and voted on in every segment
            (default: every registered type, :data:`CONSTRAINT_TYPES`; the paper
            preset: the paper's six). Adding types is a departure from the paper.
        keep_rigid: keep the recognizer's segments that come out ``rigid`` (the object
            held still against a fixture while the wrench demands a reaction, see
            :func:`~cgi_infer.core.infer.infer_segment`); False drops them with a warning,
            as the ``static`` ones always are. A ``--window`` or ``--whole`` segment is
            reported either way. A departure (cgi adds the rigid model).
        fit_max_nfev: evaluation budget of each model's final fit run; the fits that
            decide the selection and have not converged get
            :data:`~cgi_infer.core.fit.REFINE_NFEV` more, and a fit that still has not
            converged cannot win.
    """

    gravity: bool = True
    gravity_vector: tuple[float, float, float] = (0.0, 0.0, -9.81)
    gravity_source: str = "segment"
    moment_length_m: float | None = 0.1
    kinematic_orientation: bool = True
    velocity_weight_s: float = 0.1
    angle_weight_m: float | None = None
    fit_samples: int = 200
    restarts: int = 1
    optimizer: str = "least_squares"
    seed: int = 0
    min_eligible_fraction: float = 0.0
    kinematic_fraction: float = 0.9
    selection: str = "auto"
    friction: str = "sequential"
    rest_speed: float = 1e-3
    min_motion_m: float = 0.005
    undecided_ties: bool = True
    kinematic_criteria: str = "cgi"
    loss: str = "tukey"
    fit_max_nfev: int = 40
    auto_thresholds: bool = False
    models: tuple[str, ...] = CONSTRAINT_TYPES
    keep_rigid: bool = True

    @classmethod
    def paper(cls) -> InferenceOptions:
        """The paper's method exactly: every departure off (:data:`PAPER_OPTIONS`)."""
        return PAPER_OPTIONS

    def __post_init__(self) -> None:
        choices = {
            "optimizer": (self.optimizer, OPTIMIZERS),
            "selection": (self.selection, SELECTION_MODES),
            "friction": (self.friction, FRICTION_MODES),
            "gravity_source": (self.gravity_source, GRAVITY_SOURCES),
            "loss": (self.loss, LOSSES),
            "kinematic_criteria": (self.kinematic_criteria, KINEMATIC_CRITERIA),
        }
        for name, (value, allowed) in choices.items():
            if value not in allowed:
                raise InvalidOptionError(f"{name}: {value!r} is not one of {', '.join(allowed)}")
        positive = {"velocity_weight_s": self.velocity_weight_s}
        if self.angle_weight_m is not None:
            positive["angle_weight_m"] = self.angle_weight_m
        if self.moment_length_m is not None:
            positive["moment_length_m"] = self.moment_length_m
        for name, number in positive.items():
            if not number > 0:
                raise InvalidOptionError(f"{name}: must be positive (got {number})")
        if self.fit_max_nfev < 1:
            raise InvalidOptionError(f"fit_max_nfev: must be at least 1 (got {self.fit_max_nfev})")
        for name, count in (("fit_samples", self.fit_samples), ("restarts", self.restarts)):
            if count < 0:
                raise InvalidOptionError(f"{name}: must be zero or positive (got {count})")
        for name, fraction in (("min_eligible_fraction", self.min_eligible_fraction),
                               ("kinematic_fraction", self.kinematic_fraction)):
            if not 0.0 <= fraction <= 1.0:
                raise InvalidOptionError(f"{name}: must be within [0, 1] (got {fraction})")
        if not (np.isfinite(self.min_motion_m) and self.min_motion_m >= 0.0):
            raise InvalidOptionError(
                f"min_motion_m: must be zero or positive (got {self.min_motion_m})")
        if not self.models:
            raise InvalidOptionError("models: list at least one constraint type")
        for name in self.models:
            if name not in CONSTRAINT_TYPES:
                raise InvalidOptionError(
                    f"models: {name!r} is not one of {', '.join(CONSTRAINT_TYPES)}")
        if len(set(self.models)) != len(self.models):
            raise InvalidOptionError(f"models: {', '.join(self.models)} lists a type twice")
        if not self.rest_speed >= 0.0:
            raise InvalidOptionError(
                f"rest_speed: must be zero or positive (got {self.rest_speed})")


#: The paper's method exactly: every departure off (no weight model, unweighted moments,
#: positions only in the kinematic criterion, velocity equations at weight 1, every
#: segment classified, the fewest-DOF tie-break, plain least squares, the paper's six
#: constraint types).
PAPER_OPTIONS = InferenceOptions(
    gravity=False,
    moment_length_m=None,
    kinematic_orientation=False,
    velocity_weight_s=1.0,
    angle_weight_m=1.0,
    min_motion_m=0.0,
    undecided_ties=False,
    loss="linear",
    kinematic_criteria="paper",
    models=PAPER_CONSTRAINT_TYPES,
)
