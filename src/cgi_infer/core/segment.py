"""Force-action recognizer: split a whole recording into constrained segments.

The paper segments with a trained recognizer (Subramani et al. 2017). The default
recognizer here needs no training; further recognizers register in
:data:`RECOGNIZERS` under the name :attr:`SegmentationParams.method` selects.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from cgi_infer.core.arrays import BoolArray, FloatArray, IntArray
from cgi_infer.core.errors import CoreError
from cgi_infer.core.rotations import (
    conjugate_quats_xyzw,
    continuous_quats_xyzw,
    multiply_quats_xyzw,
    rotvecs_from_quats_xyzw,
)
from cgi_infer.core.samples import Samples
from cgi_infer.core.sensor_bias import (
    SensorBias,
    estimate_sensor_bias,
    remove_sensor_bias,
    white_noise_sigma,
)


@dataclass(frozen=True)
class SegmentationParams:
    """Parameters of the recognizer (the ``segmentation:`` section of a tool config).

    Every field has a simple type (float/int/bool/str/None) so a YAML mapping can be
    applied field by field.

    Attributes:
        method: name of the recognizer in :data:`RECOGNIZERS`; ``"threshold"`` is the
            training-free default described in :func:`segment`.
        smoothing_s: width (s) of the moving-average window applied to the wrench
            before scoring; short, so segment boundaries move by at most half of it.
        moment_length_m: characteristic length L (m) combining force and moment in the
            contact score ``sqrt(|df|^2 + |dn / L|^2)`` (N).
        enter_threshold_n: hysteresis high threshold (N) on the contact score: a
            contact run must reach it somewhere.
        exit_threshold_n: hysteresis low threshold (N): a contact run lasts while the
            score stays above it.
        noise_factor: both thresholds are raised to at least this many times the
            estimated noise standard deviation of the smoothed score (the exit
            threshold to half of that), so noisy sensors do not invent contacts.
        gravity_compensation: estimate the weight (mass m and centre of mass c) that
            the tool carries in free space and do not count it as contact.
        gravity_mps2: magnitude of gravity (m/s^2); gravity points along world -z.
        inertia_compensation: include the translational inertia ``m a`` (a from the
            mocap velocity) in the free-space wrench model.
        min_mass_kg: a free-space weight estimate below this mass is rejected (then
            no gravity compensation is done).
        min_free_space_fraction: the free-space model must explain at least this
            fraction of the non-idle samples, else no gravity compensation is done.
        bias_removal: estimate a constant wrench bias from the idle samples (object at
            rest, tool not touching it) and do not count it as contact.
        rest_speed_mps: below this speed (m/s), with the angular speed times
            ``moment_length_m`` also below it, the object is at rest.
        min_duration_s: contact runs shorter than this (s) are dropped.
        merge_gap_s: contact runs separated by less than this (s) are merged.
        max_gap_s: a hole in the mocap time stamps longer than this (s) and than 4 x the
            median step (the loader's rate-relative gap rule) always splits a segment;
            segments never bridge it.
        trim_to_motion: trim each segment to its first and last moving sample.
        motion_smoothing_s: window (s) of the speed smoothing used by the motion rule
            (kinematics-only recordings) and by ``trim_to_motion``.
        ransac_iterations: random hypotheses of the free-space weight fit.
        seed: seed of the random hypotheses (reproducible segmentations).
        bias_max_n: an idle wrench bias (score units, N) larger than this is not
            accepted as a bias (a resting object carried by a rigid tool is not idle).
        inertia_window_s: half-width (s) of the second difference of the positions
            giving the acceleration of the inertia model.
        min_idle_s: an idle bias is accepted only when at least this much time (s) of
            resting samples agree on it.
        sensor_contact: with sensors on separately tracked bodies (the tongs' arms), decide
            contact from each sensor's own reading relative to its own idle bias (see
            :func:`grasp_recognizer`) instead of from the object wrench alone.
        grasp_enter_threshold_n: hysteresis high threshold (N) of a sensor's loaded score
            ``|(f - b_f, (tau - b_tau) / L)|``; a grasp needs every such sensor loaded.
        grasp_exit_threshold_n: hysteresis low threshold (N) of the loaded score.
        bias_smoothing_s: averaging window (s) of the idle readings in a sensor's bias
            track (drift is followed between idle periods).
        sensor_bias_removal: remove each separately tracked sensor's estimated bias
            track from its readings and from the object wrench before inference (the
            pipeline's job, :func:`cgi_infer.api.run_inference`; the bias of a sensor on
            the object is absorbed by the free-space model instead).
        merge_max_gap_s: neighbouring segments at most this far apart (s) are merged
            when one fitted model explains both (:mod:`cgi_infer.core.merge`; the
            pipeline's job); 0 = never merge.
        merge_short_s: a segment this short (s) may merge with a neighbour of another
            type (a short piece at the end of a motion is typed by its noise).
        merge_explained_fraction: the merged model must explain each part at least this
            fraction as well as the part's own winner did.
        change_detection: split a segment where the best-explaining model changes (a
            chain of constraints without letting go; :mod:`cgi_infer.core.changepoint`,
            the pipeline's job, after merging). An extension (off in the ``inference:
            paper`` preset).
        change_penalty_s: cost of one more piece, in seconds' worth of samples: a split
            must explain at least this many more seconds of samples than the whole.
        change_min_piece_s: the shortest piece (s) a split may make.
        change_window_s: length (s) of the windows each model is fitted on.
        change_max_fraction: only segments whose winner explains less than this fraction
            of their samples are examined.
    """

    method: str = "threshold"
    smoothing_s: float = 0.05
    moment_length_m: float = 0.1
    enter_threshold_n: float = 0.15
    exit_threshold_n: float = 0.065
    noise_factor: float = 6.0
    gravity_compensation: bool = True
    gravity_mps2: float = 9.81
    inertia_compensation: bool = True
    min_mass_kg: float = 0.005
    min_free_space_fraction: float = 0.05
    bias_removal: bool = True
    rest_speed_mps: float = 0.005
    min_duration_s: float = 0.5
    merge_gap_s: float = 0.3
    max_gap_s: float = 0.1
    trim_to_motion: bool = False
    motion_smoothing_s: float = 0.1
    ransac_iterations: int = 200
    seed: int = 0
    bias_max_n: float = 1.0
    inertia_window_s: float = 0.1
    min_idle_s: float = 0.5
    sensor_contact: bool = True
    grasp_enter_threshold_n: float = 0.5
    grasp_exit_threshold_n: float = 0.2
    bias_smoothing_s: float = 0.5
    sensor_bias_removal: bool = True
    merge_max_gap_s: float = 2.0
    merge_short_s: float = 2.0
    merge_explained_fraction: float = 0.8
    change_detection: bool = True
    change_penalty_s: float = 1.0
    change_min_piece_s: float = 2.5
    change_window_s: float = 1.0
    change_max_fraction: float = 0.8

    def __post_init__(self) -> None:
        for name in ("change_penalty_s", "change_min_piece_s", "change_window_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: must be positive (got {value})")
        if not 0.0 <= self.change_max_fraction <= 1.0:
            raise ValueError("change_max_fraction: must be within [0, 1] "
                             f"(got {self.change_max_fraction})")


@dataclass(frozen=True)
class Segment:
    """One constrained segment of a recording.

    Attributes:
        start_index: index of its first sample.
        end_index: one past its last sample: the segment is ``samples[start:end]``.
        start_ns: stamp of its first sample (ns).
        end_ns: stamp of its last sample (ns), i.e. ``t_ns[end_index - 1]``.
    """

    start_index: int
    end_index: int
    start_ns: int
    end_ns: int

    @property
    def n_samples(self) -> int:
        """Number of samples in the segment."""
        return self.end_index - self.start_index


class Recognizer(Protocol):
    """A force-action recognizer: the constrained segments of a whole recording.

    A trained recognizer (e.g. wavelet features and a classifier, as in the paper)
    implements this signature and registers itself in :data:`RECOGNIZERS`.
    """

    def __call__(self, samples: Samples, params: SegmentationParams) -> list[Segment]: ...


@dataclass(frozen=True)
class WeightEstimate:
    """The free-space wrench model ``f = m (a - g)``, ``n = (A c) x m (a - g)``.

    Attributes:
        mass_kg: mass m carried by the tool (kg).
        mass_com_body: ``(3,)`` m times the centre of mass c in the body frame (kg m).
        inlier_fraction: fraction of the non-idle samples the model explains.
        bias_body: ``(6,)`` constant body-frame wrench bias of the free-space model
            (force N, moment N m about the body origin), zeros without ``bias_removal``.
    """

    mass_kg: float
    mass_com_body: FloatArray
    inlier_fraction: float
    bias_body: FloatArray = field(default_factory=lambda: np.zeros(6))


@dataclass(frozen=True)
class ContactScore:
    """Diagnostics of the threshold recognizer (for plots and tuning).

    Attributes:
        score: ``(n,)`` contact score (N): the smaller of the distances of the smoothed
            wrench from the idle bias and from the free-space model, or the smoothed
            speed (m/s) for kinematics-only samples.
        enter_threshold: the hysteresis high threshold actually used.
        exit_threshold: the hysteresis low threshold actually used.
        bias_body: ``(6,)`` idle bias in the body axes (force N, moment N m about the
            body origin), zeros if none was found.
        weight: the free-space weight model, or None when not used.
        free_space_residual: ``(n,)`` smoothed distance (N) of the wrench from the
            free-space model (inf where there is none).
    """

    score: FloatArray
    enter_threshold: float
    exit_threshold: float
    bias_body: FloatArray
    weight: WeightEstimate | None
    free_space_residual: FloatArray | None = None


# ---------------------------------------------------------------------------
# vectorised helpers


def _blocks(t_ns: IntArray, max_gap_s: float) -> tuple[IntArray, IntArray]:
    """Per-sample first index and one-past-last index of its gap-free block.

    A hole is a step longer than ``max(max_gap_s, 4 x the median step)``: relative to the
    stream's rate, like the loader's gaps (``cgi_infer.io.sync.GAP_FACTOR`` = 4), so a slow
    stream (a 2 Hz tracker) still has blocks.
    """
    gap_factor = 4.0  # = cgi_infer.io.sync.GAP_FACTOR (core does not import io)
    n = t_ns.shape[0]
    dt = np.diff(t_ns).astype(np.float64) * 1e-9
    limit = max(max_gap_s, gap_factor * float(np.median(dt))) if dt.size else max_gap_s
    breaks = np.flatnonzero(dt > limit) + 1
    edges = np.concatenate(([0], breaks, [n])).astype(np.int64)
    block = np.repeat(np.arange(edges.shape[0] - 1), np.diff(edges))
    return edges[block], edges[block + 1]


def _moving_mean(x: FloatArray, half: int, lo_bound: IntArray, hi_bound: IntArray) -> FloatArray:
    """Centred moving mean of ``(n, k)`` rows over ``2 half + 1`` samples within blocks."""
    n = x.shape[0]
    if half <= 0 or n == 0:
        return x.copy()
    csum = np.concatenate((np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)), axis=0)
    idx = np.arange(n)
    lo = np.maximum(idx - half, lo_bound)
    hi = np.minimum(idx + half + 1, hi_bound)
    out: FloatArray = (csum[hi] - csum[lo]) / (hi - lo)[:, None]
    return out


def _runs(mask: BoolArray, block_start: IntArray) -> tuple[IntArray, IntArray]:
    """``[start, end)`` of the runs of True in ``mask``, split at block boundaries."""
    n = mask.shape[0]
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    new_block = np.zeros(n, dtype=bool)
    new_block[1:] = block_start[1:] != block_start[:-1]
    prev = np.concatenate(([False], mask[:-1])) & ~new_block
    nxt = np.concatenate((mask[1:], [False]))
    nxt[:-1] &= ~new_block[1:]
    starts = np.flatnonzero(mask & ~prev)
    ends = np.flatnonzero(mask & ~nxt) + 1
    return starts.astype(np.int64), ends.astype(np.int64)


def _merge(
    starts: IntArray, ends: IntArray, t_ns: IntArray, block_start: IntArray, gap_max_s: float
) -> tuple[IntArray, IntArray]:
    """Merge ``[start, end)`` runs separated by at most ``gap_max_s`` within one block."""
    if starts.shape[0] == 0:
        return starts, ends
    gap_s = (t_ns[starts[1:]] - t_ns[ends[:-1] - 1]).astype(np.float64) * 1e-9
    same_block = block_start[starts[1:]] == block_start[ends[:-1] - 1]
    join = (gap_s <= gap_max_s) & same_block
    first = np.flatnonzero(np.concatenate(([True], ~join)))
    last = np.concatenate((first[1:] - 1, [starts.shape[0] - 1]))
    return starts[first], ends[last]


def _contact_runs(
    score: FloatArray,
    enter: float,
    exit_: float,
    t_ns: IntArray,
    block_start: IntArray,
    params: SegmentationParams,
) -> tuple[IntArray, IntArray]:
    """Hysteresis with gap merging and a minimum duration.

    Runs where ``score > exit_`` are merged across gaps up to ``merge_gap_s`` (never
    across a block boundary), kept when they reach ``score > enter`` somewhere and
    when they last at least ``min_duration_s``.
    """
    starts, ends = _runs(score > exit_, block_start)
    starts, ends = _merge(starts, ends, t_ns, block_start, params.merge_gap_s)
    high = np.concatenate(([0], np.cumsum(score > enter)))
    keep = high[ends] > high[starts]
    starts, ends = starts[keep], ends[keep]
    dur_s = (t_ns[ends - 1] - t_ns[starts]).astype(np.float64) * 1e-9
    keep = dur_s >= params.min_duration_s
    return starts[keep], ends[keep]


def _window_offsets(
    t_ns: IntArray, half_s: float, lo_bound: IntArray, hi_bound: IntArray
) -> tuple[IntArray, IntArray]:
    """Indices ``i - k`` and ``i + k`` (clipped to the block) for a half-width in seconds."""
    n = t_ns.shape[0]
    dt = np.diff(t_ns)
    period_s = float(np.median(dt)) * 1e-9 if n > 1 else 1.0
    k = max(1, round(half_s / max(period_s, 1e-12)))
    idx = np.arange(n)
    return np.maximum(idx - k, lo_bound), np.minimum(idx + k, hi_bound - 1)


def _motion_speed(
    samples: Samples, params: SegmentationParams, lo_bound: IntArray, hi_bound: IntArray
) -> FloatArray:
    """``(n,)`` speed from pose differences over ``motion_smoothing_s`` (robust to noise).

    The larger of the body-origin speed (m/s) and the angular speed times
    ``moment_length_m``; computed from the poses, not from the velocity field, so a
    noisy differentiated velocity does not make an idle object look moving.
    """
    lo, hi = _window_offsets(samples.t_ns, 0.5 * params.motion_smoothing_s, lo_bound, hi_bound)
    span_s = (samples.t_ns[hi] - samples.t_ns[lo]).astype(np.float64) * 1e-9
    span_s = np.where(span_s > 0.0, span_s, np.inf)
    lin = np.linalg.norm(samples.position[hi] - samples.position[lo], axis=1) / span_s
    q = continuous_quats_xyzw(samples.quat_xyzw)
    rel = multiply_quats_xyzw(conjugate_quats_xyzw(q[lo]), q[hi])
    ang = np.linalg.norm(rotvecs_from_quats_xyzw(rel), axis=1) / span_s
    speed: FloatArray = np.maximum(lin, ang * params.moment_length_m)
    return speed


def _acceleration(
    samples: Samples, params: SegmentationParams, lo_bound: IntArray, hi_bound: IntArray
) -> FloatArray:
    """``(n, 3)`` acceleration of the body origin from a wide second difference of r."""
    lo, hi = _window_offsets(samples.t_ns, params.inertia_window_s, lo_bound, hi_bound)
    idx = np.arange(samples.t_ns.shape[0])
    t = samples.t_ns.astype(np.float64) * 1e-9
    r = samples.position
    ok = (lo < idx) & (hi > idx)
    dtm = np.where(ok, t - t[lo], 1.0)
    dtp = np.where(ok, t[hi] - t, 1.0)
    acc = 2.0 * ((r[hi] - r) / dtp[:, None] - (r - r[lo]) / dtm[:, None]) / (dtm + dtp)[:, None]
    out: FloatArray = np.where(ok[:, None], acc, 0.0)
    return out


def _body_frame(rot: FloatArray, w: FloatArray) -> FloatArray:
    """``(n, 6)`` world wrenches ``(f, n / L)`` expressed in the body axes."""
    out: FloatArray = np.concatenate(
        (np.einsum("nji,nj->ni", rot, w[:, :3]), np.einsum("nji,nj->ni", rot, w[:, 3:])), axis=1
    )
    return out


def _estimate_bias(
    v_body: FloatArray,
    at_rest: BoolArray,
    tol: float,
    min_count: int,
    params: SegmentationParams,
) -> FloatArray | None:
    """Idle bias ``(6,)`` in body axes: the most agreed-on small body-frame wrench among
    samples at rest, or None when fewer than ``min_count`` samples agree (no idle)."""
    cand_pool = np.flatnonzero(at_rest & (np.linalg.norm(v_body, axis=1) < params.bias_max_n))
    if cand_pool.shape[0] < max(1, min_count):
        return None
    rng = np.random.default_rng(params.seed)
    pool = cand_pool
    if pool.shape[0] > 4000:
        pool = np.sort(rng.choice(pool, 4000, replace=False))
    cands = pool if pool.shape[0] <= 200 else rng.choice(pool, 200, replace=False)
    dist = np.linalg.norm(v_body[cands][:, None, :] - v_body[pool][None, :, :], axis=2)
    votes = np.sum(dist < tol, axis=1)
    best = int(np.argmax(votes))
    if votes[best] * cand_pool.shape[0] < min_count * pool.shape[0]:
        return None
    inliers = pool[dist[best] < tol]
    bias: FloatArray = np.median(v_body[inliers], axis=0)
    return bias


def _weight_matrices(
    rot: FloatArray, accel: FloatArray, params: SegmentationParams, length: float
) -> tuple[FloatArray, FloatArray]:
    """``u = a - g`` ``(n, 3)`` and ``M (n, 3, 3)`` with ``n / L = M (m c_body)``."""
    g = np.array([0.0, 0.0, -params.gravity_mps2])
    u = (accel if params.inertia_compensation else np.zeros_like(accel)) - g
    # n = (A mc) x u = -skew(u) A mc
    ux, uy, uz = u[:, 0], u[:, 1], u[:, 2]
    zero = np.zeros_like(ux)
    skew_u = np.stack(
        [np.stack([zero, -uz, uy], 1), np.stack([uz, zero, -ux], 1), np.stack([-uy, ux, zero], 1)],
        axis=1,
    )
    m_mat = -np.einsum("nij,njk->nik", skew_u, rot) / length
    return u, m_mat


def _free_space_design(
    u: FloatArray, m_mat: FloatArray, rot: FloatArray, with_bias: bool
) -> FloatArray:
    """``(n, 6, k)`` design of the free-space model, unknowns ``(m, m c_body[, bias])``.

    Rows are ``(f, n / L)``; ``k = 4`` without and ``k = 10`` with a constant body-frame
    bias ``(b_f, b_n / L)`` (a sensor bias seen through a rigid mount or grasp).
    """
    n = u.shape[0]
    k = 10 if with_bias else 4
    design = np.zeros((n, 6, k))
    design[:, :3, 0] = u
    design[:, 3:, 1:4] = m_mat
    if with_bias:
        design[:, :3, 4:7] = rot
        design[:, 3:, 7:10] = rot
    return design


def _fit_weight(
    w: FloatArray, design: FloatArray, pool: IntArray, tol: float, params: SegmentationParams
) -> tuple[FloatArray, float] | None:
    """RANSAC over small sample sets, then least-squares refits on the consensus set.

    Returns the unknowns ``(k,)`` and the fraction of ``pool`` they explain, or None.
    """
    k = design.shape[2]
    size = 2 if k <= 4 else 3
    if pool.shape[0] < size:
        return None
    rng = np.random.default_rng(params.seed + 1)
    sub = pool if pool.shape[0] <= 3000 else np.sort(rng.choice(pool, 3000, replace=False))
    h = max(1, params.ransac_iterations)
    picks = rng.choice(sub, size=(h, size))
    big = design[picks].reshape(h, 6 * size, k)
    rhs = w[picks].reshape(h, 6 * size)
    normal = np.einsum("hri,hrj->hij", big, big)
    ridge = 1e-9 * np.einsum("hii->h", normal)[:, None, None] * np.eye(k) + 1e-12 * np.eye(k)
    sol = np.linalg.solve(normal + ridge, np.einsum("hri,hr->hi", big, rhs)[..., None])[..., 0]

    def residual(x: FloatArray, idx: IntArray) -> FloatArray:
        pred = np.einsum("prk,hk->hpr", design[idx], x)
        out: FloatArray = np.linalg.norm(w[idx][None] - pred, axis=2)
        return out

    votes = np.sum(residual(sol, sub) < tol, axis=1)
    votes = np.where(sol[:, 0] >= params.min_mass_kg, votes, -1)
    best = int(np.argmax(votes))
    if votes[best] < size:
        return None
    x = sol[best]
    inl = pool[residual(x[None], pool)[0] < tol]
    for _ in range(2):
        if inl.shape[0] < size:
            return None
        x, *_ = np.linalg.lstsq(design[inl].reshape(-1, k), w[inl].reshape(-1), rcond=None)
        inl = pool[residual(x[None], pool)[0] < tol]
    frac = inl.shape[0] / pool.shape[0]
    if float(x[0]) < params.min_mass_kg or frac < params.min_free_space_fraction:
        return None
    return np.asarray(x, dtype=np.float64), frac


# ---------------------------------------------------------------------------
# the training-free recognizer


def contact_score(
    samples: Samples,
    params: SegmentationParams = SegmentationParams(),
    *,
    free_space_pool: BoolArray | None = None,
) -> ContactScore:
    """The per-sample contact score of the threshold recognizer.

    With a wrench, ``w = (f, n / L)`` (N) is compared with two explanations of a
    sample that is *not* a constrained interaction:

    * idle: the tool does not touch the object, ``w = A b`` with ``b`` a constant
      body-frame bias: the body-frame wrench that at least ``min_idle_s`` of samples at
      rest agree on, if it is small (below ``bias_max_n``), else zero
      (``bias_removal``);
    * free space: the tool carries the object, ``f = m (a - g) + A b_f``,
      ``n = (A c) x m (a - g) + A b_n`` with m, m c (and, with ``bias_removal``, a
      body-frame bias ``b``: a sensor bias seen through a rigid mount or grasp) fitted by
      RANSAC and least squares to the samples the idle model does not explain
      (``gravity_compensation``). When an idle period was found, its bias is used and
      only m and m c are fitted (a stiffer model that cannot mistake part of an
      interaction for free space as easily); else the bias is fitted too.

    The residuals of both are smoothed over ``smoothing_s`` and the score is the
    smaller norm (or, when smaller, the smoothed per-sample smaller norm, which follows
    a switch between the two explanations, as at a grasp). Without a wrench the score is
    the pose-difference speed (m/s).

    ``free_space_pool`` ``(n,)``: fit the free-space model to these samples only (the
    grasped, moving ones), with no idle bias (the sensors' own biases already removed).
    """
    n = len(samples)
    lo_b, hi_b = _blocks(samples.t_ns, params.max_gap_s)
    period_s = float(np.median(np.diff(samples.t_ns))) * 1e-9 if n > 1 else 1.0
    half = max(0, round(0.5 * params.smoothing_s / max(period_s, 1e-12)))
    speed = _motion_speed(samples, params, lo_b, hi_b) if n else np.zeros(0)
    if samples.force is None or samples.moment is None:
        return ContactScore(
            score=speed,
            enter_threshold=2.0 * params.rest_speed_mps,
            exit_threshold=params.rest_speed_mps,
            bias_body=np.zeros(6),
            weight=None,
        )
    length = params.moment_length_m
    w = np.concatenate((samples.force, samples.moment / length), axis=1)
    sigma = white_noise_sigma(w) / np.sqrt(2 * half + 1)
    enter = max(params.enter_threshold_n, params.noise_factor * sigma)
    exit_ = min(enter, max(params.exit_threshold_n, 0.5 * params.noise_factor * sigma))
    ws = _moving_mean(w, half, lo_b, hi_b)
    rot = samples.rotation
    at_rest = speed < params.rest_speed_mps
    # The idle bias: a body-frame wrench many resting samples agree on.
    min_count = round(params.min_idle_s / max(period_s, 1e-12))
    idle_bias = (
        _estimate_bias(_body_frame(rot, ws), at_rest, exit_, min_count, params)
        if params.bias_removal and free_space_pool is None
        else None
    )
    bias_body = np.zeros(6) if idle_bias is None else idle_bias
    idle_model = np.concatenate(
        (rot @ bias_body[:3], rot @ bias_body[3:]), axis=1
    ) if np.any(bias_body) else np.zeros_like(w)
    idle_res = np.linalg.norm(_moving_mean(w - idle_model, half, lo_b, hi_b), axis=1)
    weight: WeightEstimate | None = None
    fs_res = np.full(n, np.inf)
    raw_min = np.linalg.norm(w - idle_model, axis=1)
    if params.gravity_compensation and n > 1:
        accel = _acceleration(samples, params, lo_b, hi_b)
        u, m_mat = _weight_matrices(rot, accel, params, length)
        # With an idle period the sensor bias is known: the stiff 4-unknown model of
        # w - A b; without one (a rigid tool) the bias is fitted with the weight.
        with_bias = params.bias_removal and idle_bias is None and free_space_pool is None
        design = _free_space_design(u, m_mat, rot, with_bias)
        pool_mask = idle_res > enter if free_space_pool is None else free_space_pool
        pool = np.flatnonzero(pool_mask).astype(np.int64)
        idle_s = _moving_mean(idle_model, half, lo_b, hi_b)
        fitted = _fit_weight(ws - idle_s, design, pool, exit_, params)
        if fitted is not None:
            x, frac = fitted
            b = x[4:10] if with_bias else bias_body  # (f, n / L) body axes
            bias_fs = np.concatenate((b[:3], b[3:] * length))
            weight = WeightEstimate(float(x[0]), x[1:4].copy(), frac, bias_fs)
            model = np.einsum("nrk,k->nr", design, x) + idle_model
            fs_res = np.linalg.norm(_moving_mean(w - model, half, lo_b, hi_b), axis=1)
            raw_min = np.minimum(raw_min, np.linalg.norm(w - model, axis=1))
    # A window straddling a grasp (idle -> carried) is explained by neither smoothed
    # model; the smoothed per-sample best explanation covers it.
    switch_res = _moving_mean(raw_min[:, None], half, lo_b, hi_b)[:, 0]
    return ContactScore(
        score=np.minimum(np.minimum(idle_res, fs_res), switch_res),
        enter_threshold=enter,
        exit_threshold=exit_,
        bias_body=np.concatenate((bias_body[:3], bias_body[3:] * length)),
        weight=weight,
        free_space_residual=fs_res,
    )


def sensor_bias(samples: Samples, params: SegmentationParams = SegmentationParams()
                ) -> SensorBias | None:
    """The idle bias track of each sensor on a separately tracked body
    (:func:`~cgi_infer.core.sensor_bias.estimate_sensor_bias` with this recognizer's
    parameters; sensors on the object keep a zero track), or None without readings."""
    if samples.sensors is None or len(samples) == 0:
        return None
    return estimate_sensor_bias(
        samples.sensors,
        samples.t_ns,
        moment_length_m=params.moment_length_m,
        smoothing_s=params.smoothing_s,
        enter_n=params.grasp_enter_threshold_n,
        exit_n=params.grasp_exit_threshold_n,
        noise_factor=params.noise_factor,
        bias_max_n=params.bias_max_n,
        bias_smoothing_s=params.bias_smoothing_s,
        min_idle_s=params.min_idle_s,
        seed=params.seed,
        which=samples.sensors.separate,
    )


def _uses_grasp(samples: Samples, params: SegmentationParams) -> bool:
    return (params.sensor_contact and samples.has_wrench and samples.sensors is not None
            and any(samples.sensors.separate))


def _mask_from_runs(n: int, starts: IntArray, ends: IntArray) -> BoolArray:
    delta = np.zeros(n + 1, dtype=np.int64)
    np.add.at(delta, starts, 1)
    np.add.at(delta, ends, -1)
    out: BoolArray = np.cumsum(delta[:n]) > 0
    return out


def _long_runs(mask: BoolArray, t_ns: IntArray, block_start: IntArray, min_s: float
               ) -> tuple[IntArray, IntArray]:
    starts, ends = _runs(mask, block_start)
    dur_s = (t_ns[ends - 1] - t_ns[starts]).astype(np.float64) * 1e-9 if starts.size else (
        np.zeros(0))
    keep = dur_s >= min_s
    return starts[keep], ends[keep]


def grasp_recognizer(samples: Samples, params: SegmentationParams,
                     bias: SensorBias | None = None) -> list[Segment]:
    """Contact from the sensors on separately tracked bodies (the tongs' arms).

    Each such sensor's reading in its own frame is compared with its own idle bias
    track (:func:`sensor_bias`): the tongs grasp while every one of them is loaded (the
    pinch loads both arms against each other; it cancels in the object wrench, which is
    why the object wrench alone cannot show it). An open arm reads its bias however it
    moves and turns, so released tongs are never contact, and a release splits the
    interactions however short it is (beyond ``merge_gap_s``).

    Grasped periods in which the object is carried through free space are not
    constrained: with ``gravity_compensation`` the free-space weight model is fitted to
    the grasped, moving samples (biases removed), and a grasped stretch of at least
    ``min_duration_s`` that it explains while the object moves is cut out. Grasp runs
    shorter than ``min_duration_s`` are dropped; segments never bridge a mocap hole.

    When a sensor's bias cannot be estimated (it never unloads), the object wrench
    decides, as for a rigid tool (:func:`threshold_recognizer` without ``sensor_contact``).

    ``bias``: the estimate (:func:`sensor_bias`) already removed from ``samples`` by the
    caller (``sensor_bias_removal``): its loaded score is used and it is neither estimated
    nor removed again.
    """
    n = len(samples)
    t = samples.t_ns
    lo_b, _hi_b = _blocks(t, params.max_gap_s)
    removed = bias is not None
    if bias is None:
        bias = sensor_bias(samples, params)
    assert bias is not None and samples.sensors is not None
    sep = np.flatnonzero(np.asarray(samples.sensors.separate))
    if not all(bias.estimated[i] for i in sep):
        # A sensor that never unloads gives no grasp evidence: the object wrench decides.
        return threshold_recognizer(samples, replace(params, sensor_contact=False))
    loaded = bias.loaded_score[sep].min(axis=0)
    enter = float(bias.enter_threshold[sep].max())
    exit_ = float(bias.exit_threshold[sep].max())
    starts, ends = _contact_runs(loaded, enter, exit_, t, lo_b, params)
    grasp = _mask_from_runs(n, starts, ends)
    if params.gravity_compensation and np.any(grasp):
        clean = samples if removed else remove_sensor_bias(samples, bias)
        moving = _motion_speed(clean, params, lo_b, _hi_b) >= params.rest_speed_mps
        cs = contact_score(clean, params, free_space_pool=grasp & moving)
        if cs.weight is not None and cs.free_space_residual is not None:
            free = grasp & moving & (cs.free_space_residual <= cs.exit_threshold)
            f_starts, f_ends = _long_runs(free, t, lo_b, params.min_duration_s)
            grasp &= ~_mask_from_runs(n, f_starts, f_ends)
            starts, ends = _long_runs(grasp, t, lo_b, params.min_duration_s)
    return [
        Segment(int(a), int(b), int(t[a]), int(t[b - 1]))
        for a, b in zip(starts.tolist(), ends.tolist(), strict=True)
    ]


def threshold_recognizer(samples: Samples, params: SegmentationParams,
                         bias: SensorBias | None = None) -> list[Segment]:
    """Training-free recognizer: hysteresis on :func:`contact_score`, merge, min duration.

    A sample is in contact when its wrench is explained neither by the idle bias nor
    by the free-space weight model. Runs with the score above the exit threshold are
    merged across gaps up to ``merge_gap_s``; a merged run is a segment when it reaches
    the enter threshold somewhere and lasts at least ``min_duration_s``. Segments never
    bridge a mocap hole longer than ``max_gap_s``.

    Kinematics-only samples (``force is None``): the motion rule — a segment is a run
    in which the object moves (pose-difference speed above ``rest_speed_mps``, entering
    at twice that). It cannot tell free-space transit from constrained motion; it
    only separates periods of motion by periods of rest.

    With readings from sensors on separately tracked bodies (``sensor_contact``), the
    contact evidence is theirs: see :func:`grasp_recognizer` (and for ``bias``).
    """
    n = len(samples)
    if n == 0:
        return []
    if np.any(np.diff(samples.t_ns) <= 0):
        raise CoreError("sample stamps are not strictly increasing")
    if _uses_grasp(samples, params):
        return grasp_recognizer(samples, params, bias)
    lo_b, hi_b = _blocks(samples.t_ns, params.max_gap_s)
    cs = contact_score(samples, params)
    starts, ends = _contact_runs(
        cs.score, cs.enter_threshold, cs.exit_threshold, samples.t_ns, lo_b, params
    )
    if params.trim_to_motion and starts.shape[0]:
        moving = _motion_speed(samples, params, lo_b, hi_b) >= params.rest_speed_mps
        cum = np.concatenate(([0], np.cumsum(moving)))
        has = cum[ends] > cum[starts]
        starts, ends = starts[has], ends[has]
        idx = np.flatnonzero(moving)
        first = idx[np.searchsorted(idx, starts)]
        last = idx[np.searchsorted(idx, ends) - 1]
        starts, ends = first, last + 1
        dur_s = (samples.t_ns[ends - 1] - samples.t_ns[starts]).astype(np.float64) * 1e-9
        keep = dur_s >= params.min_duration_s
        starts, ends = starts[keep], ends[keep]
    t = samples.t_ns
    return [
        Segment(int(s), int(e), int(t[s]), int(t[e - 1]))
        for s, e in zip(starts.tolist(), ends.tolist(), strict=True)
    ]


#: Recognizers by name (``SegmentationParams.method``).
RECOGNIZERS: dict[str, Recognizer] = {"threshold": threshold_recognizer}


def segment(samples: Samples, params: SegmentationParams = SegmentationParams(),
            bias: SensorBias | None = None) -> list[Segment]:
    """The constrained segments of a whole recording, in time order, disjoint.

    ``samples`` is the recording on the mocap time base with the summed wrench applied
    to the object (about its origin, world axes), or without a wrench. The recognizer
    is ``RECOGNIZERS[params.method]``; see :func:`threshold_recognizer` for the default.
    ``bias``: the sensors' bias (:func:`sensor_bias`) the caller already removed from
    ``samples``, for the default recognizer to use rather than estimate again.
    Raises :class:`CoreError` for an unknown method or non-increasing stamps.
    """
    recognizer = RECOGNIZERS.get(params.method)
    if recognizer is None:
        known = ", ".join(sorted(RECOGNIZERS))
        raise CoreError(f"unknown segmentation method {params.method!r} (known: {known})")
    if bias is not None and recognizer is threshold_recognizer:
        return threshold_recognizer(samples, params, bias)
    return recognizer(samples, params)
