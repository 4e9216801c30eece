"""Inference on one segment: fit every model, score it, vote (paper "Inference Approach")."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cgi_infer.core.errors import CoreError
from cgi_infer.core.fit import FitResult, batch_from_samples, fit_model, fit_sample_indices
from cgi_infer.core.forces import GravityEstimate, WrenchCriteria, wrench_criteria
from cgi_infer.core.models import MODELS, ConstraintModel, ReportParameters
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.rotations import continuous_quats_xyzw, normalize_quats_xyzw
from cgi_infer.core.samples import Samples
from cgi_infer.core.select import SELECTION_MODES, Votes, select, vote_counts
from cgi_infer.core.thresholds import PAPER_THRESHOLDS, Thresholds

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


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

    @property
    def constraint(self) -> str:
        return self.model.name

    @property
    def parameters(self) -> dict[str, Any]:
        """The report's parameters (CONTRACT section 5) of the fitted model."""
        return self.record.to_report()

    @property
    def eligible(self) -> BoolArray:
        ok = self.position_ok
        if self.force_ok is not None and self.moment_ok is not None:
            ok = ok & self.force_ok & self.moment_ok
        return ok

    @property
    def fit_error(self) -> dict[str, float]:
        return {
            "mean": float(np.mean(self.kinematic_error)),
            "max": float(np.max(self.kinematic_error)),
        }

    def votes(self) -> Votes:
        return Votes(
            constraint=self.constraint,
            dof=self.model.dof,
            position_ok=int(self.position_ok.sum()),
            force_ok=None if self.force_ok is None else int(self.force_ok.sum()),
            moment_ok=None if self.moment_ok is None else int(self.moment_ok.sum()),
            eligible=int(self.eligible.sum()),
            fit_error_mean=self.fit_error["mean"],
        )

    def to_report(self) -> dict[str, Any]:
        """The CONTRACT's ``candidates`` entry (plus fit diagnostics)."""
        v = self.votes()
        out: dict[str, Any] = {
            "constraint": self.constraint,
            "dof": self.model.dof,
            "eligible": v.eligible,
            "position_ok": v.position_ok,
            "force_ok": v.force_ok,
            "moment_ok": v.moment_ok,
            "parameters": self.parameters,
            "fit_error": self.fit_error,
            "fit": {
                "success": self.fit.success,
                "message": self.fit.message,
                "cost": self.fit.cost,
                "nfev": self.fit.nfev,
                "n_fit_samples": self.fit.n_fit_samples,
            },
        }
        if self.criteria is not None:
            out["force_error"] = _stats(self.criteria.f_error)
            out["moment_error"] = _stats(self.criteria.n_error)
            if self.criteria.gravity is not None:
                out["gravity"] = {
                    "mass_kg": self.criteria.gravity.mass_kg,
                    "com_body": self.criteria.gravity.com_body.tolist(),
                }
        return out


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
        """The CONTRACT section 5 segment entry."""
        win = self.winner
        return {
            "start": self.start_ns * 1e-9,
            "end": self.end_ns * 1e-9,
            "n_samples": self.n_samples,
            "constraint": self.constraint,
            "dof": None if win is None else win.model.dof,
            "parameters": {} if win is None else win.parameters,
            "fit_error": None if win is None else win.fit_error,
            "votes": self.votes,
            "selection": self.mode,
            "candidates": [c.to_report() for c in self.candidates],
            **self.extra,
        }


#: The constraint reported for a segment whose object does not move enough to excite any
#: constraint (``InferenceOptions.min_motion_m``).
STATIC = "static"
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
) -> CandidateResult:
    """Evaluate the kinematic, force and moment criteria of a fitted model on all samples."""
    batch = batch_from_samples(samples)
    alpha = fit.alpha
    kin = model.kinematic_error(batch, alpha)
    if options.kinematic_orientation:
        length = 0.1 if options.moment_length_m is None else options.moment_length_m
        kin = np.hypot(kin, model.orientation_error(batch, alpha, length))
    criteria = None
    force_ok = moment_ok = None
    if use_wrench and samples.force is not None and samples.moment is not None:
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
        )
        force_ok = criteria.f_error <= thresholds.force
        moment_ok = criteria.n_error <= thresholds.moment
    return CandidateResult(
        model=model,
        fit=fit,
        record=model.parameters(alpha, batch),
        kinematic_error=kin,
        criteria=criteria,
        position_ok=kin <= thresholds.position,
        force_ok=force_ok,
        moment_ok=moment_ok,
    )


def infer_segment(
    samples: Samples,
    thresholds: Mapping[str, Thresholds] = PAPER_THRESHOLDS,
    options: InferenceOptions | None = None,
    *,
    models: Mapping[str, ConstraintModel] = MODELS,
    gravity_prior: GravityEstimate | None = None,
) -> SegmentResult:
    """Fit every model to ``samples`` (one constrained segment), score and vote."""
    options = InferenceOptions() if options is None else options
    n = len(samples)
    if n < 10:
        raise CoreError(f"segment has {n} samples; at least 10 are needed")
    mode = resolve_mode(samples, options)
    if options.min_motion_m > 0.0:
        extent = motion_extent(samples)
        if extent < options.min_motion_m:
            return SegmentResult(
                start_ns=int(samples.t_ns[0]),
                end_ns=int(samples.t_ns[-1]),
                n_samples=n,
                constraint=STATIC,
                mode=mode,
                candidates=(),
                extra={"motion_extent_m": extent},
            )
    use_wrench = mode == "force"
    rng = np.random.default_rng(options.seed)
    fit_batch = batch_from_samples(samples.select(fit_sample_indices(n, options.fit_samples, rng)))
    candidates = []
    for name, model in models.items():
        if name not in thresholds:
            raise CoreError(f"no thresholds for constraint type {name!r}")
        fit = fit_model(
            model,
            fit_batch,
            restarts=options.restarts,
            optimizer=options.optimizer,
            rng=rng,
            velocity_weight_s=options.velocity_weight_s,
        )
        candidates.append(
            score_candidate(
                model,
                samples,
                fit,
                thresholds[name],
                options,
                use_wrench=use_wrench,
                gravity_prior=gravity_prior,
            )
        )
    winner = select(
        [c.votes() for c in candidates],
        n,
        mode,
        min_fraction=options.min_eligible_fraction,
        kinematic_fraction=options.kinematic_fraction,
        undecided_ties=options.undecided_ties,
    )
    return SegmentResult(
        start_ns=int(samples.t_ns[0]),
        end_ns=int(samples.t_ns[-1]),
        n_samples=n,
        constraint=winner,
        mode=mode,
        candidates=tuple(candidates),
    )
