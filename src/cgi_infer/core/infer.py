"""Inference on one segment: fit every model, score it, vote (paper "Inference Approach")."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cgi_infer.core.arrays import BoolArray, FloatArray
from cgi_infer.core.choices import SELECTION_MODES
from cgi_infer.core.confidence import length_margin, segment_confidence, vote_margin
from cgi_infer.core.errors import CoreError
from cgi_infer.core.fit import (
    OUTLIER_SCALES,
    FitResult,
    batch_from_samples,
    fit_model,
    fit_sample_indices,
    polish_on_criterion,
    refine_fit,
    sample_residual_parts,
    tighten_fit,
)
from cgi_infer.core.forces import GravityEstimate, WrenchCriteria, wrench_criteria
from cgi_infer.core.models import MODELS, ConstraintModel, ReportParameters
from cgi_infer.core.noise import (
    AUTO_FALSE_REJECTION,
    NoiseLevels,
    auto_position_threshold,
    estimate_noise,
    noise_lever,
    position_noise_m,
    rotation_noise_rad,
    rounding_floor,
    with_auto_position,
    wrench_noise_sources,
    wrench_thresholds_from_moments,
)
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.rotations import (
    continuous_quats_xyzw,
    normalize_quats_xyzw,
)
from cgi_infer.core.samples import Samples
from cgi_infer.core.select import Votes, all_tied, select, vote_counts
from cgi_infer.core.thresholds import PAPER_THRESHOLDS, Thresholds, required_thresholds
from cgi_infer.core.uncertainty import parameter_errors


@dataclass(frozen=True)
class CandidateResult:
    """One model's fit and per-sample criteria on a segment.

    ``kinematic_error`` (n,) m; ``criteria`` the force/moment analysis (None without
    wrenches); ``position_ok`` etc. the boolean lists L_p, L_f, L_n, and eligible.
    """

    model: ConstraintModel
    fit: FitResult
    record: ReportParameters
    kinematic_error: FloatArray
    criteria: WrenchCriteria | None
    position_ok: BoolArray
    force_ok: BoolArray | None
    moment_ok: BoolArray | None
    outliers: NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    t_ns: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    description_length: float | None = None
    not_determined: str | None = None
    #: Why the motion does not support the model (its ``kinematic_support``: None for
    #: the paper's six), or None; such a model cannot win.
    unsupported: str | None = None
    #: With ``thresholds: auto`` and wrenches: the per-sample force (N) and moment (N m)
    #: thresholds derived from the noise (:func:`auto_wrench_limits`), else None.
    wrench_limits: tuple[FloatArray, FloatArray] | None = None

    @property
    def constraint(self) -> str:
        return self.model.name

    @property
    def parameters(self) -> dict[str, Any]:
        """The report's parameters (docs/format.md, Report) of the fitted model."""
        return self.record.to_report()

    # The derived quantities below are kept per instance (the record is frozen; the
    # selection asks for them many times).
    @cached_property
    def eligible(self) -> BoolArray:
        ok = self.position_ok
        if self.force_ok is not None and self.moment_ok is not None:
            ok = ok & self.force_ok & self.moment_ok
        return ok

    @cached_property
    def fit_error(self) -> dict[str, float]:
        return {
            "mean": float(np.mean(self.kinematic_error)),
            "max": float(np.max(self.kinematic_error)),
        }

    def votes(self) -> Votes:
        return self._votes

    @cached_property
    def _votes(self) -> Votes:
        return Votes(
            constraint=self.constraint,
            dof=self.model.dof,
            position_ok=int(self.position_ok.sum()),
            force_ok=None if self.force_ok is None else int(self.force_ok.sum()),
            moment_ok=None if self.moment_ok is None else int(self.moment_ok.sum()),
            eligible=int(self.eligible.sum()),
            fit_error_mean=self.fit_error["mean"],
            converged=self.fit.success and self.unsupported is None,
        )

    def to_report(self) -> dict[str, Any]:
        """The report's ``candidates`` entry, fit diagnostics included (docs/format.md)."""
        v = self.votes()
        out: dict[str, Any] = {
            "constraint": self.constraint,
            "dof": self.model.dof,
            "eligible": v.eligible,
            "position_ok": v.position_ok,
            "force_ok": v.force_ok,
            "moment_ok": v.moment_ok,
            "parameters": self.parameters,
            "fit_error": dict(self.fit_error),
            "fit": {
                "success": self.fit.success,
                "message": self.fit.message,
                "cost": self.fit.cost,
                "nfev": self.fit.nfev,
                "n_fit_samples": self.fit.n_fit_samples,
                "loss": self.fit.loss,
                "scale": self.fit.scale,
            },
            "outliers": {
                "count": int(self.outliers.size),
                "times": [float(t) * 1e-9 for t in self.t_ns[self.outliers[:_LISTED]]],
            },
        }
        if not self.fit.success and self.not_determined is not None:
            out["excluded"] = ("fit did not converge (geometry not determined: "
                               f"{self.not_determined}): it cannot win")
        elif not self.fit.success:
            out["excluded"] = "fit did not converge: it cannot win"
        elif self.not_determined is not None:
            out["excluded"] = f"geometry not determined: {self.not_determined}"
        elif self.unsupported is not None:
            out["excluded"] = f"not supported by the motion: {self.unsupported}"
        if self.description_length is not None:  # nats; None: cannot win
            dl = self.description_length
            out["description_length"] = dl if np.isfinite(dl) else None
        if self.criteria is not None:
            out["force_error"] = _stats(self.criteria.f_error)
            out["moment_error"] = _stats(self.criteria.n_error)
            if self.criteria.gravity is not None:
                out["gravity"] = self.criteria.gravity.to_report()
        return out


def _criterion_length(options: InferenceOptions) -> float:
    return 0.1 if options.moment_length_m is None else options.moment_length_m


def _angle_weight(options: InferenceOptions, mode: str) -> float:
    """The fit's angle-row weight (see ``InferenceOptions.angle_weight_m``)."""
    if options.angle_weight_m is not None:
        return options.angle_weight_m
    return _criterion_length(options) if mode in ("kinematics", "kinematics_threshold") else 1.0


_LISTED = 50  # outlier times listed per candidate (the count is always complete)


def _stats(x: FloatArray) -> dict[str, float]:
    return {"mean": float(np.mean(x)), "median": float(np.median(x)), "max": float(np.max(x))}


@dataclass(frozen=True)
class SegmentResult:
    """The inference on one segment: the selected constraint and every candidate."""

    start_ns: int
    end_ns: int
    n_samples: int
    constraint: str
    mode: str
    candidates: tuple[CandidateResult, ...]
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def winner(self) -> CandidateResult | None:
        for c in self.candidates:
            if c.constraint == self.constraint:
                return c
        return None

    @property
    def votes(self) -> dict[str, int]:
        return dict(vote_counts([c.votes() for c in self.candidates], self.mode))

    def to_report(self) -> dict[str, Any]:
        """The report's segment entry (docs/format.md)."""
        win = self.winner
        return {
            "start": self.start_ns * 1e-9,
            "end": self.end_ns * 1e-9,
            "n_samples": self.n_samples,
            "constraint": self.constraint,
            "dof": None if win is None else win.model.dof,
            "parameters": {} if win is None else win.parameters,
            "fit_error": None if win is None else dict(win.fit_error),
            "votes": self.votes,
            "selection": self.mode,
            "candidates": [c.to_report() for c in self.candidates],
            **self.extra,
        }


#: The constraint reported for a segment whose object does not move enough to excite any
#: constraint (``InferenceOptions.min_motion_m``).
STATIC = "static"
#: The rigid model's name: a segment below ``min_motion_m`` whose wrench demands a
#: reaction (see :func:`_still_segment`).
RIGID = "rigid"
_MOTION_LENGTH_M = 0.1  # turns count as the arc they sweep at this distance


def motion_extent(samples: Samples, smoothing_s: float = 0.1) -> float:
    """How far the object moves within ``samples`` (m), robust to mocap noise.

    The poses are averaged over ``smoothing_s`` (a box window, which divides white noise
    by the square root of its length); then the 95th percentiles of the body origin's
    distance from its mean position and of the turn from the mean orientation (rad,
    times 0.1 m) are taken, and the larger is returned. An object resting within a few
    tenths of a millimetre gives about zero; a 6 degree swing about a hinge gives 5 mm.
    The centroid and the chordal mean orientation make it independent of the world frame.
    """
    n = len(samples)
    if n < 2:
        return 0.0
    period_s = float(np.median(np.diff(samples.t_ns))) * 1e-9
    half = max(0, round(0.5 * smoothing_s / max(period_s, 1e-12)))
    idx = np.arange(n)
    lo = np.maximum(idx - half, 0)
    hi = np.minimum(idx + half + 1, n)
    q = continuous_quats_xyzw(samples.quat_xyzw)
    cols = np.concatenate((samples.position, q), axis=1)
    csum = np.concatenate((np.zeros((1, 7)), np.cumsum(cols, axis=0)))
    smooth = (csum[hi] - csum[lo]) / (hi - lo)[:, None]
    r, qs = smooth[:, :3], normalize_quats_xyzw(smooth[:, 3:])
    trans = np.percentile(np.linalg.norm(r - np.mean(r, axis=0), axis=1), 95)
    q_mean = normalize_quats_xyzw(np.sum(qs, axis=0)[None])[0]
    cos_half = np.clip(np.abs(qs @ q_mean), 0.0, 1.0)
    turn = np.percentile(2.0 * np.arccos(cos_half), 95)
    return float(max(trans, turn * _MOTION_LENGTH_M))


#: Per-dimension cap (in noise variances) of a sample's cost in the description length:
#: an outlier costs a bounded amount.
_MDL_CAP = 9.0
_TWO_PI_E = 2.0 * float(np.pi) * float(np.exp(1.0))
_OUTLIER_NATS = float(np.log(20.0))
_NOISE_FLOOR_M = 1e-5
_WHITE_FACTOR = 2.0
_TRIM = 0.9  # noise levels from the smallest 90 % of the squared errors


def _trimmed_mean(x: FloatArray) -> float:
    if x.size == 0:
        return 0.0
    k = max(1, int(np.ceil(_TRIM * x.size)))
    return float(np.mean(np.partition(x, k - 1)[:k]))


@dataclass(frozen=True)
class KinematicSelection:
    """The kinematics-only selection by description length (see
    :func:`kinematic_description_lengths`): the winner, every model's length (nats; inf
    for one that cannot win), the noise levels it used and the threshold rule's answer."""

    winner: str
    description_length: dict[str, float]
    noise_position_m: float
    noise_orientation_m: float
    threshold_rule: str

    def to_report(self) -> dict[str, Any]:
        return {
            "method": "description_length",
            "winner": self.winner,
            "description_length": {
                k: (v if np.isfinite(v) else None) for k, v in self.description_length.items()
            },
            "noise": {"position_m": self.noise_position_m,
                      "orientation_m": self.noise_orientation_m},
            "threshold_rule": self.threshold_rule,
        }


def kinematic_description_lengths(
    candidates: Sequence[CandidateResult], samples: Samples, options: InferenceOptions,
    *, white_noise: bool = False,
) -> tuple[dict[str, float], float, float]:
    """Each model's description length (nats) of the segment's poses, and the noise.

    The position errors p are the models' kinematic criteria; the orientation errors o
    the part of each sample's turn (relative to the mean orientation) the model forbids
    (``model.rotation_residual``: all of it for a drawer, the part off the axis for a
    hinge, a collar or a plane, nothing for a ball joint or a pen tip), times L, so the
    models' orientation dimensions are comparable (no lever arms, no degenerate body
    vectors).

    Departure (the paper has no kinematics-only selection; cgi's threshold rule, "the
    fewest-DOF model passing 90 % of the samples at the config's position threshold",
    is kept as ``selection: kinematics_threshold``). For model m with kinematic errors
    p_i (position, ``k_p`` dimensions) and o_i (orientation times L, ``k_o``):

        DL_m = sum_i 1/2 min(p_i^2 / s_p^2 + o_i^2 / s_o^2, c (k_p + k_o))
               + n dof_m l + 1/2 P_m log n,   l = log(E / (s_p sqrt(2 pi e))),
        c = max(9, 2 (l + log 20))

    The first term codes the constrained dimensions at the noise level (an outlier
    costs at most what coding that dimension freely costs plus log 20, the bits that say
    it is one at a 5 % outlier rate: a model that constrains more dimensions must not
    win with every sample an outlier); the second codes each free degree of freedom
    of every sample over the motion's extent E (:func:`motion_extent`): a model that
    constrains more of the motion saves it, when its errors stay at the noise; the third
    codes the P free geometric parameters. The noise levels are the data's own: s_p is
    the smallest per-dimension trimmed mean square position error (smallest 90 %) over
    the converged fits (determined or not; tracker drifts included; not those the motion
    does not support, nor a model nesting another candidate), but at least twice
    the white position noise (:func:`position_noise_m`: the smallest error is often a flexible
    model's that hides the noise in its free dimensions, e.g. a pen tip's single
    dimension on a real door) and at most the second smallest error (when only the
    true model fits, the second smallest is a wrong model's misfit: taken as the noise,
    it let fewer-DOF models win 4 of 20 seeded pen trials at 30 Hz), floored at 10 um;
    s_o the white orientation noise times L
    (:func:`rotation_noise_rad`), and at least s_p. With ``white_noise`` s_p is twice the
    white position noise alone (floored at 10 um): the null model's test (see
    :data:`NULL_MODEL_RULE`), where no fit's error may set the noise. A fit that did not
    converge, or whose geometry the motion does not determine (``model.identifiable``), or that the
    motion does not support (``model.kinematic_support``: a type cgi adds to the paper's
    whose residuals are a smooth misfit rather than noise), gets inf.
    """
    batch = batch_from_samples(samples)
    n = len(samples)
    length = _criterion_length(options)
    errors = []
    for c in candidates:
        p = (c.model.paper_kinematic_error(batch, c.fit.alpha)
             if options.kinematic_criteria == "paper"
             else c.model.kinematic_error(batch, c.fit.alpha))
        kp, _ = c.model.criterion_dimensions()
        turn = c.model.rotation_residual(batch, c.fit.alpha) if options.kinematic_orientation \
            else None
        if turn is None:
            o2, ko = np.zeros(n), 0
        else:
            o2, ko = length**2 * np.einsum("nd,nd->n", turn, turn), turn.shape[1]
        errors.append((c, np.square(p), o2, kp, ko))
    # The noise comes from models that can win and that no other candidate duplicates:
    # a model nesting another present one (the screw the hinge) fits at least as well as
    # it, so its error would be "the second smallest" whenever the nested model fits,
    # and adding it to the candidates would move every description length (a kitchen
    # door's 1.8 s tail went from hinge to pen tip that way).
    present = {c.constraint for c in candidates}
    sp2 = [] if white_noise else sorted(_trimmed_mean(p2) / kp for c, p2, _, kp, _ in errors
                 if kp > 0 and c.fit.success and c.unsupported is None
                 and c.model.nests not in present)
    if sp2:
        # The best fit's error, but at least twice the white noise (a flexible model can
        # hide noise in its free dimensions) and at most the second best fit's error.
        low = max(sp2[0], (_WHITE_FACTOR * position_noise_m(samples)) ** 2)
        var_p = min(sp2[1], low) if len(sp2) > 1 else low
    elif white_noise:
        var_p = (_WHITE_FACTOR * position_noise_m(samples)) ** 2
    else:
        var_p = 0.0
    var_p = max(var_p, _NOISE_FLOOR_M**2)
    # Orientation: no model's turn residual can set it (when the object tilts, every model
    # that forbids tilting misfits), so it is the white noise of the orientations
    # (third differences) times L, and at least the position noise (L is the length at
    # which a radian and a metre count alike).
    var_o = max(var_p, (length * rotation_noise_rad(samples)) ** 2)
    extent = motion_extent(samples)
    log_n = float(np.log(n))

    def lengths(var_p: float, var_o: float) -> dict[str, float]:
        per_dof = max(float(np.log(max(extent, np.sqrt(var_p))
                                    / np.sqrt(var_p * _TWO_PI_E))), 1.0)
        out: dict[str, float] = {}
        for c, p2, o2, kp, ko in errors:
            if not c.fit.success or c.not_determined is not None or c.unsupported is not None:
                out[c.constraint] = float("inf")
                continue
            z2 = p2 / var_p + (o2 / var_o if ko > 0 else 0.0)
            cap = max(_MDL_CAP, 2.0 * (per_dof + _OUTLIER_NATS)) * (kp + ko)
            cost = 0.5 * float(np.sum(np.minimum(z2, cap)))
            n_free = c.model.n_params - c.model.parameter_equations(c.fit.alpha)[0].shape[0]
            out[c.constraint] = cost + n * c.model.dof * per_dof + 0.5 * n_free * log_n
        return out

    out = lengths(var_p, var_o)
    return out, float(np.sqrt(var_p)), float(np.sqrt(var_o))


def resolve_mode(samples: Samples, options: InferenceOptions) -> str:
    """The selection mode for ``samples`` (see ``InferenceOptions.selection``)."""
    mode = options.selection
    if mode not in SELECTION_MODES:
        raise CoreError(
            f"unknown selection mode {mode!r}; choose one of {', '.join(SELECTION_MODES)}"
        )
    if mode == "auto":
        return "force" if samples.has_wrench else "kinematics"
    if mode == "force" and not samples.has_wrench:
        raise CoreError("selection 'force' needs wrench data; the recording has none")
    return mode


def score_candidate(
    model: ConstraintModel,
    samples: Samples,
    fit: FitResult,
    thresholds: Thresholds,
    options: InferenceOptions,
    *,
    use_wrench: bool,
    gravity_prior: GravityEstimate | None = None,
    noise: NoiseLevels | None = None,
) -> CandidateResult:
    """Evaluate the kinematic, force and moment criteria of a fitted model on all samples.

    With ``noise`` (``thresholds: auto``) the force and moment thresholds are derived per
    sample from it (:func:`auto_wrench_limits`) instead of ``thresholds``' numbers."""
    batch = batch_from_samples(samples)
    alpha = fit.alpha
    wrenches = use_wrench and samples.force is not None and samples.moment is not None
    # One evaluation of the pose equations (and the wrench basis) serves every criterion.
    ev = model.evaluate(batch, alpha, jacobians=False, basis=wrenches)
    kin = (model.paper_kinematic_error(batch, alpha) if options.kinematic_criteria == "paper"
           else model.kinematic_error(batch, alpha))
    if options.kinematic_orientation:
        kin = np.hypot(kin, model.orientation_error(batch, alpha, _criterion_length(options),
                                                    phi=ev.phi))
    criteria = None
    force_ok = moment_ok = None
    wrench_limits = None
    if wrenches:
        assert samples.force is not None and samples.moment is not None
        criteria = wrench_criteria(
            model,
            batch,
            alpha,
            samples.force,
            samples.moment,
            gravity=options.gravity,
            gravity_vector=options.gravity_vector,
            moment_length=options.moment_length_m,
            rest_speed=options.rest_speed,
            gravity_prior=gravity_prior,
            friction=options.friction,
            evaluation=ev,
            noise_sources=None if noise is None else wrench_noise_sources(
                noise, samples.force, samples.moment, noise_lever(model, alpha)),
            velocity_noise=(0.0, 0.0) if noise is None else (
                noise.velocity_mps, noise.angular_velocity_radps),
        )
        if noise is not None and criteria.noise_moments is not None:
            wrench_limits = auto_wrench_limits(criteria, samples.force, samples.moment)
            force_ok = criteria.f_error <= wrench_limits[0]
            moment_ok = criteria.n_error <= wrench_limits[1]
        else:
            force_ok = criteria.f_error <= thresholds.force
            moment_ok = criteria.n_error <= thresholds.moment
    outliers = np.zeros(0, dtype=np.intp)
    if fit.loss == "tukey" and fit.scale > 0.0:
        rho, _ = sample_residual_parts(model, batch, alpha, options.velocity_weight_s,
                                       _angle_weight(options, "force" if use_wrench
                                                     else "kinematics"), evaluation=ev)
        outliers = np.flatnonzero(rho > OUTLIER_SCALES * fit.scale).astype(np.intp)
    return CandidateResult(
        model=model,
        fit=fit,
        unsupported=model.kinematic_support(batch, alpha),
        record=model.parameters(alpha, batch),
        kinematic_error=kin,
        criteria=criteria,
        position_ok=kin <= thresholds.position,
        force_ok=force_ok,
        moment_ok=moment_ok,
        outliers=outliers,
        t_ns=samples.t_ns,
        wrench_limits=wrench_limits,
    )


def auto_wrench_limits(criteria: WrenchCriteria, force: FloatArray, moment: FloatArray,
                       ) -> tuple[FloatArray, FloatArray]:
    """Per-sample force and moment thresholds of ``thresholds: auto``: the noise's
    quantile (:func:`wrench_thresholds_from_moments`) over the rounding
    (:func:`rounding_floor`)."""
    assert criteria.noise_moments is not None
    f_q, n_q = wrench_thresholds_from_moments(criteria.noise_moments)
    f_s, n_s = rounding_floor(force, moment)
    return np.hypot(f_q, f_s), np.hypot(n_q, n_s)


def _limit_summary(limit: FloatArray) -> dict[str, float]:
    """A per-sample threshold's median and range, for the report."""
    return {"median": float(np.median(limit)), "min": float(np.min(limit)),
            "max": float(np.max(limit))}


def infer_segment(
    samples: Samples,
    thresholds: Mapping[str, Thresholds] = PAPER_THRESHOLDS,
    options: InferenceOptions | None = None,
    *,
    models: Mapping[str, ConstraintModel] | None = None,
    gravity_prior: GravityEstimate | None = None,
    noise: NoiseLevels | None = None,
) -> SegmentResult:
    """Fit every model to ``samples`` (one constrained segment), score and vote.

    With ``options.auto_thresholds`` each model's position threshold is derived from
    ``noise`` (the recording's; default: the segment's own, :func:`estimate_noise`) and
    its fitted geometry (:func:`~cgi_infer.core.noise.auto_position_threshold`)."""
    options = InferenceOptions() if options is None else options
    if models is None:
        models = {name: MODELS[name] for name in options.models}
    n = len(samples)
    if n < 10:
        raise CoreError(f"segment has {n} samples; at least 10 are needed")
    mode = resolve_mode(samples, options)
    if options.min_motion_m > 0.0:
        extent = motion_extent(samples)
        if extent < options.min_motion_m:
            return _still_segment(samples, extent, mode, thresholds, options, models,
                                  gravity_prior)
    use_wrench = mode == "force"
    rng = np.random.default_rng(options.seed)
    fit_batch = batch_from_samples(samples.select(fit_sample_indices(n, options.fit_samples, rng)))
    # Kinematics only, the criterion is all the evidence there is: a model whose criterion
    # is not its pose equations (the hinge) is fitted on it. With forces the reaction
    # criteria decide, and the paper's fit of all pose equations is kept (polishing the
    # hinge there gains it votes on ball joints).
    polish = (mode == "kinematics" and options.kinematic_criteria == "cgi"
              and options.kinematic_orientation)
    angle_weight = _angle_weight(options, mode)
    if options.auto_thresholds and noise is None:
        noise = estimate_noise(samples)
    derived: dict[str, float] = {}
    wrench_noise = (noise if options.auto_thresholds and noise is not None
                    and noise.force_n is not None and noise.moment_nm is not None else None)

    chosen_limits = {name: required_thresholds(name, thresholds) for name in models}

    def limits(name: str, alpha: FloatArray) -> Thresholds:
        if not options.auto_thresholds or noise is None:
            return chosen_limits[name]
        derived[name] = auto_position_threshold(models[name], alpha, noise,
                                                _criterion_length(options),
                                                options.kinematic_orientation)
        return with_auto_position(chosen_limits[name], derived[name])

    # The whole segment's batch, held for the inference (the scores and checks share it
    # and the per-sample products it keeps).
    whole = batch_from_samples(samples)
    candidates = []
    for name, model in models.items():
        fit = fit_model(
            model,
            fit_batch,
            restarts=options.restarts,
            optimizer=options.optimizer,
            rng=rng,
            velocity_weight_s=options.velocity_weight_s,
            loss=options.loss,
            max_nfev=options.fit_max_nfev,
            angle_weight_m=angle_weight,
        )
        if polish:
            fit = polish_on_criterion(model, fit_batch, fit, _criterion_length(options))
        candidates.append(
            score_candidate(
                model,
                samples,
                fit,
                limits(name, fit.alpha),
                options,
                use_wrench=use_wrench,
                gravity_prior=gravity_prior,
                noise=wrench_noise,
            )
        )

    # The fits that decide the selection (the winner and the runner-up with any votes;
    # kinematics only, all of them) must have converged:
    # those that have not get more budget and other starts, and are scored again.
    # A fit whose geometry the motion does not determine (a plane through a drawer's
    # line) crawls along its valley: it gets no more budget and, unconverged, is marked
    # so (kinematics only, it cannot win even when converged, see _decide).
    for j, c in enumerate(candidates):
        if not c.fit.success:
            candidates[j] = replace(c, not_determined=c.model.identifiable(whole, c.fit.alpha))
    refined = {c.constraint for c in candidates if c.not_determined is not None}
    for _ in range(len(candidates)):
        counts = vote_counts([c.votes() for c in candidates], mode)
        ranked = sorted(
            (c for c in candidates if c.fit.success or c.constraint not in refined),
            key=lambda c: (-counts[c.constraint], c.model.dof),
        )
        if mode == "kinematics":  # every model's description length counts
            todo = [c for c in candidates if not c.fit.success and c.constraint not in refined]
        else:
            todo = [c for c in ranked[:2] if not c.fit.success and c.constraint not in refined
                    and counts[c.constraint] > 0]
        if not todo:
            break
        for c in todo:
            refined.add(c.constraint)
            fit = refine_fit(c.model, fit_batch, c.fit, optimizer=options.optimizer,
                             velocity_weight_s=options.velocity_weight_s,
                             angle_weight_m=angle_weight)
            if polish:
                fit = polish_on_criterion(c.model, fit_batch, fit, _criterion_length(options))
            i = next(j for j, x in enumerate(candidates) if x.constraint == c.constraint)
            candidates[i] = score_candidate(c.model, samples, fit, limits(c.constraint, fit.alpha),
                                            options, use_wrench=use_wrench,
                                            gravity_prior=gravity_prior, noise=wrench_noise)
            if not fit.success:  # say why, where the geometry is the reason
                candidates[i] = replace(candidates[i], not_determined=c.model.identifiable(
                    whole, fit.alpha))
    winner, final, extra = _decide(candidates, samples, mode, options)
    # The chosen model's geometry, refitted with the efficient Tukey constant; kept when
    # the answer stays the same (it is the geometry that is refined, not the choice). The
    # refit (a departure, with the robust fit) is on every sample of the segment, not the
    # ``fit_samples`` the candidates were fitted and compared on (at 120 Hz a random 200
    # of a 6 s segment's 720 left a pen's weakly determined plane normal several times
    # worse), and on the pose equations alone: the velocities are differentiated from the
    # same poses, so their equations add no information, only the differentiation's
    # error (a Savitzky-Golay lag biased a pen's plane by 0.4 degrees on noise-free 10 Hz
    # poses) and the spoilt velocities of a pose outlier's neighbours.
    chosen = next((j for j, c in enumerate(candidates) if c.constraint == winner), None)
    if options.loss == "tukey" and chosen is not None and candidates[chosen].fit.success:
        c = candidates[chosen]
        fit = tighten_fit(c.model, whole, c.fit, optimizer=options.optimizer,
                          velocity_weight_s=0.0, angle_weight_m=angle_weight)
        if fit.alpha is not c.fit.alpha:
            if polish:
                fit = polish_on_criterion(c.model, whole, fit, _criterion_length(options))
            trial = list(candidates)
            trial[chosen] = score_candidate(c.model, samples, fit,
                                            limits(c.constraint, fit.alpha), options,
                                            use_wrench=use_wrench, gravity_prior=gravity_prior,
                                            noise=wrench_noise)
            decided = _decide(trial, samples, mode, options)
            if decided[0] == winner:
                winner, final, extra = decided
            else:  # the derived threshold of the kept fit
                limits(c.constraint, c.fit.alpha)
    win = next((c for c in final if c.constraint == winner), None)
    if win is not None:
        se, unobservable = parameter_errors(win.model, whole, win.fit.alpha, angle_weight)
        reason = win.model.identifiable(whole, win.fit.alpha)
        if reason is not None:
            unobservable["geometry"] = reason
        extra["parameters_se"] = se
        if unobservable:
            extra["not_observable"] = unobservable
    if options.auto_thresholds and noise is not None:
        extra["thresholds_auto"] = {
            "noise": noise.to_report(),
            "false_rejection_rate": AUTO_FALSE_REJECTION,
            "position": {c.constraint: derived[c.constraint] for c in final},
        }
        if wrench_noise is not None:
            for key, part in (("force", 0), ("moment", 1)):
                extra["thresholds_auto"][key] = {
                    c.constraint: _limit_summary(c.wrench_limits[part])
                    for c in final if c.wrench_limits is not None}
    return SegmentResult(
        start_ns=int(samples.t_ns[0]),
        end_ns=int(samples.t_ns[-1]),
        n_samples=n,
        constraint=winner,
        mode=mode,
        candidates=tuple(final),
        extra=extra,
    )


#: Kinematics only, the null model's test (a departure): when the description length
#: picks a constrained model while ``free`` is a candidate, by less than
#: :data:`NULL_TEST_MARGIN_NATS` per sample, the lengths are computed again
#: with the position noise at twice the white noise alone
#: (``kinematic_description_lengths(..., white_noise=True)``), and ``free`` wins when it
#: is then the shortest. The selection's noise is the best fit's error, which on a free
#: carry is the least bad misfit (a pen tip's plane through a 6-DOF path): measured
#: against it, that misfit looks like noise and beats the free model's 6 coded dimensions;
#: measured against the white noise, every constrained model's misfit costs the capped
#: outlier price on most samples and ``free`` is shorter, while a true model's errors stay
#: at the noise and it keeps its lead (its dimensions cost less than ``l`` each).
NULL_MODEL_RULE = "white_noise_description_length"
#: The null model's test applies only when the constrained winner's lead over ``free`` is
#: below this many nats per sample. Measured (kinematics only): free carries at the
#: default noise lead by 0.3-2.7 nats a sample (the least bad misfit; 12 seeded 3 s
#: carries), models at the noise on their own motion by 4.1 (pen tip) to 29 (hinge), and
#: a ground robot's drive on real data (evo's example bag, its tracking drifting by
#: centimetres from a plane) by 2.8 to 17: a lead above 3 nats is kept whatever the white
#: noise says (the robot's one segment below, 12 samples, keeps its answer in the test).
NULL_TEST_MARGIN_NATS = 3.0


#: A segment that moves less than ``min_motion_m`` is ``rigid`` (held against a fixture)
#: rather than ``static`` only when the free model fails its force or moment criterion on
#: more than this share of the samples: at rest the poses cannot tell an object pressed
#: against a fixture from one held still in the air, the wrench can (a reaction is
#: demanded). A departure (cgi adds both models).
RIGID_REACTION_SHARE = 0.5


def _still_segment(
    samples: Samples, extent: float, mode: str, thresholds: Mapping[str, Thresholds],
    options: InferenceOptions, models: Mapping[str, ConstraintModel],
    gravity_prior: GravityEstimate | None,
) -> SegmentResult:
    """The answer for a segment that moves less than ``options.min_motion_m``: ``static``
    (no fits), or, with wrenches and both the ``free`` and the ``rigid`` model among the
    candidates, those two fitted (closed forms) and scored, and ``rigid`` when the free
    model fails on more than :data:`RIGID_REACTION_SHARE` of the samples and the rigid
    model is supported (its residuals noise) and passes its position criterion on at
    least ``min_eligible_fraction`` of them (and on one)."""
    n = len(samples)
    extra: dict[str, Any] = {"motion_extent_m": extent}

    def result(constraint: str, candidates: tuple[CandidateResult, ...]) -> SegmentResult:
        return SegmentResult(start_ns=int(samples.t_ns[0]), end_ns=int(samples.t_ns[-1]),
                             n_samples=n, constraint=constraint, mode=mode,
                             candidates=candidates, extra=extra)

    if mode != "force" or "free" not in models or RIGID not in models:
        return result(STATIC, ())
    batch = batch_from_samples(samples)
    scored = []
    for name in ("free", RIGID):
        model = models[name]
        fit = fit_model(model, batch, velocity_weight_s=options.velocity_weight_s,
                        loss=options.loss, angle_weight_m=_angle_weight(options, mode))
        scored.append(score_candidate(model, samples, fit, required_thresholds(name, thresholds),
                                      options, use_wrench=True, gravity_prior=gravity_prior))
    free, rigid = scored
    free_share = float(free.eligible.sum()) / n
    rigid_votes = int(rigid.eligible.sum())
    extra["free_eligible_share"] = free_share
    held = (free_share < RIGID_REACTION_SHARE and rigid.votes().converged and rigid_votes > 0
            and rigid_votes >= options.min_eligible_fraction * n)
    if not held:  # static: no candidates listed, as without the two models
        return result(STATIC, ())
    runner, margin, share = vote_margin({"free": int(free.eligible.sum()),
                                         RIGID: rigid_votes}, RIGID, n)
    extra["confidence"] = segment_confidence("votes", runner, margin, share).to_report()
    se, unobservable = parameter_errors(rigid.model, batch, rigid.fit.alpha,
                                        _angle_weight(options, mode))
    extra["parameters_se"] = se
    if unobservable:
        extra["not_observable"] = unobservable
    return result(RIGID, tuple(scored))


#: A model cgi adds that nests the vote winner (``ConstraintModel.nests``: the screw
#: nests the hinge) wins instead when the motion supports it and it has at least this
#: share of the winner's votes: with Table 3's 10 mm hinge threshold the hinge passes
#: a screw's advance of a few mm, and its reaction carries the screw's wrenches, so the
#: votes cannot separate them (they differ by noise); the determined pitch does. A
#: departure (the paper has no nested models).
NESTED_VOTE_SHARE = 0.95


def _prefer_nesting(candidates: Sequence[CandidateResult], winner: str, mode: str) -> str:
    """The voted ``winner``, or the supported model nesting it (:data:`NESTED_VOTE_SHARE`)."""
    counts = vote_counts([c.votes() for c in candidates], mode)
    won = counts.get(winner, 0)
    nesting = [c for c in candidates if c.model.nests == winner and c.votes().converged
               and counts[c.constraint] > 0 and counts[c.constraint] >= NESTED_VOTE_SHARE * won]
    if not nesting:
        return winner
    return max(nesting, key=lambda c: counts[c.constraint]).constraint


def _decide(
    candidates: Sequence[CandidateResult], samples: Samples, mode: str,
    options: InferenceOptions,
) -> tuple[str, list[CandidateResult], dict[str, Any]]:
    """The selection on scored ``candidates``: the answer, the candidates as reported
    (kinematics only, with ``not_determined`` and ``description_length``) and the
    segment's extra report entries."""
    n = len(samples)
    candidates = list(candidates)
    votes = [c.votes() for c in candidates]
    if mode == "position_votes":
        # A model without pose equations (the free model) passes the kinematic criterion
        # by construction: positions alone are no evidence for it, so it cannot win
        # there (its evidence is the wrench).
        votes = [replace(v, converged=False) if c.model.n_rows == 0 else v
                 for c, v in zip(candidates, votes, strict=True)]
    winner = select(
        votes,
        n,
        mode,
        min_fraction=options.min_eligible_fraction,
        kinematic_fraction=options.kinematic_fraction,
        undecided_ties=options.undecided_ties,
    )
    if mode != "kinematics":
        winner = _prefer_nesting(candidates, winner, mode)
    extra: dict[str, Any] = {}
    if mode == "kinematics":
        fit_samples = batch_from_samples(samples)
        candidates = [
            replace(c, not_determined=c.model.identifiable(fit_samples, c.fit.alpha),
                    unsupported=c.model.kinematic_support(fit_samples, c.fit.alpha))
            for c in candidates
        ]
        lengths, noise_p, noise_o = kinematic_description_lengths(candidates, samples, options)
        candidates = [replace(c, description_length=lengths[c.constraint]) for c in candidates]
        finite = {k: v for k, v in lengths.items() if np.isfinite(v)}
        tied = options.undecided_ties and all_tied([c.votes() for c in candidates], mode)
        chosen = min(finite, key=lambda k: finite[k]) if finite and not tied else "unknown"
        null_test: dict[str, Any] | None = None
        if ("free" in finite and chosen not in ("free", "unknown")
                and (finite["free"] - finite[chosen]) / n < NULL_TEST_MARGIN_NATS):
            white, white_p, _ = kinematic_description_lengths(candidates, samples, options,
                                                              white_noise=True)
            best = min((k for k in white if np.isfinite(white[k])), key=lambda k: white[k])
            null_test = {"noise_position_m": white_p, "winner": best,
                         "description_length": {k: (v if np.isfinite(v) else None)
                                                for k, v in white.items()}}
            if best == "free":
                chosen = "free"
        extra["kinematic_selection"] = KinematicSelection(
            chosen, lengths, noise_p, noise_o, winner).to_report()
        if null_test is not None:
            extra["kinematic_selection"]["null_model_test"] = null_test
        winner = chosen
        if winner in lengths:
            runner, margin = length_margin(lengths, winner, n)
            extra["confidence"] = segment_confidence("description_length", runner,
                                                     margin).to_report()
    elif any(c.constraint == winner for c in candidates):
        counts = vote_counts([c.votes() for c in candidates], mode)
        runner, margin, share = vote_margin(
            {v.constraint: counts[v.constraint] for v in votes if v.converged}, winner, n)
        extra["confidence"] = segment_confidence("votes", runner, margin, share).to_report()
    return winner, candidates, extra

