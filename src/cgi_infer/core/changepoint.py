"""Model-based change detection: splitting a contact run where the constraint changes.

Real demonstrations chain constraints without letting go (a pen slides on the paper,
then pivots on its tip; a drawer runs out, then its knob is turned): the recognizer
(:mod:`cgi_infer.core.segment`) finds one contact run, and no single model explains it.
This module is the counterpart of :mod:`cgi_infer.core.merge` (which joins neighbours
one constraint explains); it splits a run where the best-explaining model changes:

1. **Windows.** The run is cut into ``K`` windows of about ``change_window_s``. Every
   model is fitted on every window (the fit of a model over a stretch that straddles a
   switch is wrong for both sides; a window lies within one constraint but at most
   one per switch), and each of the ``6 K`` fits is scored on every window of the run
   with the selection's own criteria (:func:`~cgi_infer.core.infer.score_candidate`:
   kinematic, force and moment thresholds; the weight estimate of the fit's own window).
   ``miss[c, k]`` counts the samples of window ``k`` that fit ``c`` does not explain (not
   eligible: the votes a segment's selection counts, ``1 - eligible`` per sample).
2. **Optimal partitioning.** A piece ``[a, b)`` of windows costs
   ``min_c sum_{k=a}^{b-1} miss[c, k]`` over the fits ``c`` made on its own windows (its
   best-explaining model, with geometry from its own data), plus a penalty of
   ``change_penalty_s`` seconds' worth of samples per piece; dynamic programming gives
   the partition of least total cost whose pieces last at least ``change_min_piece_s``
   (:func:`optimal_partition`; exact, ``O(K^2)`` pieces).
3. **Refinement.** The pieces are inferred (:func:`~cgi_infer.core.infer.infer_segment`,
   the caller's ``infer``); each boundary moves, within a window of its first place, to
   the sample that maximizes the samples the left piece's winner explains before it
   plus those the right one's explains after it (:func:`refine_boundary`); the pieces
   are inferred again.
4. **Keeping the split.** A boundary is kept only when the two pieces' winners differ
   (neither undecided), each piece lasts at least ``change_min_piece_s``, the pieces'
   winners explain at least the penalty's worth of samples more than the whole run's
   winner does, and :mod:`cgi_infer.core.merge` would not join the two pieces again
   (its test is the veto: the splitter never makes a split the merger undoes).

Only runs the forces decide (``selection`` ``force``), whose winner explains less than
``change_max_fraction`` of their samples and that last at least twice the minimum piece
are examined (a run one model explains is
one constraint: no fits are spent on it).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.errors import CoreError
from cgi_infer.core.fit import batch_from_samples, fit_model, fit_sample_indices
from cgi_infer.core.forces import GravityEstimate
from cgi_infer.core.infer import (
    STATIC,
    CandidateResult,
    SegmentResult,
    _angle_weight,
    score_candidate,
)
from cgi_infer.core.merge import _try_merge, _winner_ok
from cgi_infer.core.models import MODELS
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.samples import Samples
from cgi_infer.core.segment import Segment, SegmentationParams
from cgi_infer.core.thresholds import Thresholds, required_thresholds

InferFn = Callable[[Samples], SegmentResult]

_UNDECIDED = ("unknown", STATIC)



@dataclass(frozen=True)
class Split:
    """The pieces a run was split into (in time order), their results and a note."""

    segments: tuple[Segment, ...]
    results: tuple[SegmentResult, ...]
    note: str


def optimal_partition(
    cost: FloatArray, origin: NDArray[np.intp], penalty: float, min_windows: int
) -> list[int]:
    """The partition of ``K`` windows into pieces of least total cost.

    ``cost[c, k]``: the cost of candidate ``c`` on window ``k``; candidate ``c`` was made
    on window ``origin[c]`` and may only explain a piece that contains it (a piece's
    geometry comes from its own data). A piece ``[a, b)`` costs
    ``min_c sum_{a <= k < b} cost[c, k] + penalty``; every piece has at least
    ``min_windows`` windows. Returns the inner boundaries (window indices, increasing;
    empty: one piece).
    """
    n_cand, k_win = cost.shape
    if origin.shape != (n_cand,):
        raise CoreError(f"origin has shape {origin.shape}, expected ({n_cand},)")
    if np.any((origin < 0) | (origin >= k_win)):
        raise CoreError("origin: window indices out of range")
    min_windows = max(1, min_windows)
    # cum[c, b] = sum_{k < b} cost[c, k]
    cum = np.concatenate((np.zeros((n_cand, 1)), np.cumsum(cost, axis=1)), axis=1)
    best = np.full(k_win + 1, np.inf)
    best[0] = 0.0
    back = np.zeros(k_win + 1, dtype=np.intp)
    for b in range(min_windows, k_win + 1):
        starts = np.arange(0, b - min_windows + 1)
        # the piece [a, b) for every start a: every candidate's cost, masked to its origin
        piece_cost = cum[:, b][:, None] - cum[:, starts]  # (n_cand, n_starts)
        inside = (origin[:, None] >= starts[None, :]) & (origin[:, None] < b)
        piece = np.where(inside, piece_cost, np.inf).min(axis=0)
        total = best[starts] + piece + penalty
        j = int(np.argmin(total))
        best[b], back[b] = float(total[j]), int(starts[j])
    if not np.isfinite(best[k_win]):
        return []
    cuts = []
    b = k_win
    while b > 0:
        a = int(back[b])
        if a > 0:
            cuts.append(a)
        b = a
    return sorted(cuts)


def refine_boundary(
    left_cost: FloatArray,
    right_cost: FloatArray,
    lo: int,
    hi: int,
    speed: FloatArray | None = None,
) -> int:
    """The boundary ``b`` in ``[lo, hi]`` minimizing ``sum(left_cost[:b]) +
    sum(right_cost[b:])``: the left piece's model costs the samples before it and the
    right one's those from it on (per-sample costs over the same samples).

    With ``speed`` (per sample, smoothed), only its local minima below half its median
    are candidates (when there are any in range), and of those only the deepest (within
    :data:`_REST_RATIO` of the slowest): the twist at a switch must be one both
    constraints allow, which for two different constraints is in general rest (a pen
    that stops sliding while it keeps pivoting on its tip is the exception: then the
    slowest point in range is still a candidate), and near rest the costs are flat (a
    sample at rest satisfies both), so a slow-down inside one motion is no candidate
    however the costs weigh it (they are in each model's threshold units: a
    model with tight thresholds, a collar's 0.02 N, pays more for the same samples than
    one with loose ones, a plane's 1 N, and moved a boundary into a collar 0.5 s on
    into its motion, to the next slow-down); which rest it is, the costs decide. Ties:
    the one nearest the middle of the range."""
    n = left_cost.shape[0]
    if right_cost.shape != (n,):
        raise CoreError("refine_boundary: cost arrays of different lengths")
    lo, hi = max(0, lo), min(n, hi)
    if hi < lo:
        raise CoreError(f"refine_boundary: empty range [{lo}, {hi}]")
    left = np.concatenate(([0.0], np.cumsum(left_cost)))
    right = np.concatenate(([0.0], np.cumsum(right_cost)))
    b = np.arange(lo, hi + 1)
    if speed is not None:
        if speed.shape != (n,):
            raise CoreError("refine_boundary: speed of a different length")
        inner = b[(b > 0) & (b < n - 1)]
        s = speed[inner]
        stop = (s <= speed[inner - 1]) & (s <= speed[inner + 1]) & (
            s < 0.5 * float(np.median(speed)))
        if np.any(stop):
            # the deepest stops: a slow-down inside one motion is not a rest
            stop &= s <= _REST_RATIO * float(np.min(s[stop]))
            b = inner[stop]
    score = left[b] + (right[n] - right[b])
    top = np.flatnonzero(score <= score.min() + 1e-9)
    mid = 0.5 * (lo + hi)
    return int(b[top[np.argmin(np.abs(b[top] - mid))]])


#: A stop within this factor of the deepest stop in a boundary's range is a candidate
#: (a rest, not a slow-down: the smoothed speed at rest is noise, of one scale for all
#: the rests of a run).
_REST_RATIO = 2.0


#: Cap (in squared threshold units) of a sample's cost: a sample no model explains, or
#: an outlier, costs a bounded amount.
COST_CAP = 9.0


def sample_costs(candidate: CandidateResult, thresholds: Thresholds, mode: str) -> FloatArray:
    """``(n,)`` per-sample cost of ``candidate``: the sum of its criteria's squared errors
    in units of their thresholds (position; with forces deciding also force and moment),
    each capped at :data:`COST_CAP`. A sample that passes every criterion costs at most
    one per criterion; a fit that did not converge costs the cap everywhere."""
    n = candidate.kinematic_error.shape[0]
    parts = [(candidate.kinematic_error, thresholds.position)]
    if mode not in ("kinematics", "position_votes") and candidate.criteria is not None:
        parts += [(candidate.criteria.f_error, thresholds.force),
                  (candidate.criteria.n_error, thresholds.moment)]
    if not candidate.fit.success:
        return np.full(n, COST_CAP * len(parts))
    total = np.zeros(n)
    for err, limit in parts:
        total += np.minimum(np.square(err / limit), COST_CAP)
    return total


def _window_edges(t_ns: NDArray[np.int64], window_s: float) -> NDArray[np.intp]:
    """Sample indices ``(K + 1,)`` cutting the run into ``K`` windows of equal time."""
    duration = (int(t_ns[-1]) - int(t_ns[0])) * 1e-9
    k = max(1, int(np.floor(duration / window_s)))
    cuts = int(t_ns[0]) + np.round(np.linspace(0.0, duration, k + 1) * 1e9).astype(np.int64)
    edges = np.searchsorted(t_ns, cuts[1:-1], side="left")
    out: NDArray[np.intp] = np.concatenate(([0], edges, [t_ns.shape[0]])).astype(np.intp)
    return out


def _per_window(per_sample: FloatArray, edges: NDArray[np.intp]) -> FloatArray:
    cum = np.concatenate(([0.0], np.cumsum(per_sample)))
    out: FloatArray = cum[edges[1:]] - cum[edges[:-1]]
    return out


def window_costs(
    samples: Samples,
    edges: NDArray[np.intp],
    thresholds: Mapping[str, Thresholds],
    options: InferenceOptions,
    mode: str,
    gravity_prior: GravityEstimate | None = None,
) -> tuple[FloatArray, NDArray[np.intp]]:
    """``(M K, K)`` costs and ``(M K,)`` origins (M the models of ``options.models``): the
    cost (:func:`sample_costs`) on window ``k`` (columns) of the fit of model ``m`` on
    window ``j`` (row ``m K + j``, origin ``j``), each fit scored once on the whole run."""
    k_win = edges.shape[0] - 1
    use_wrench = mode == "force"
    rng = np.random.default_rng(options.seed)
    angle_weight = _angle_weight(options, mode)
    rows = []
    models = {name: MODELS[name] for name in options.models}
    for name, model in models.items():
        limit = required_thresholds(name, thresholds)
        for k in range(k_win):
            win = samples.select(slice(int(edges[k]), int(edges[k + 1])))
            idx = fit_sample_indices(len(win), options.fit_samples, rng)
            fit = fit_model(model, batch_from_samples(win.select(idx)),
                            restarts=options.restarts, optimizer=options.optimizer, rng=rng,
                            velocity_weight_s=options.velocity_weight_s, loss=options.loss,
                            max_nfev=options.fit_max_nfev, angle_weight_m=angle_weight)
            prior = gravity_prior
            if use_wrench and options.gravity and prior is None:
                # the weight estimated on the fit's own window, not over a run that
                # holds another constraint's samples
                own = score_candidate(model, win, fit, limit, options, use_wrench=True)
                prior = None if own.criteria is None else own.criteria.gravity
            scored = score_candidate(model, samples, fit, limit, options,
                                     use_wrench=use_wrench, gravity_prior=prior)
            rows.append(_per_window(sample_costs(scored, limit, mode), edges))
    origin = np.tile(np.arange(k_win), len(models)).astype(np.intp)
    return np.asarray(rows, dtype=np.float64), origin


def _explained(result: SegmentResult) -> int:
    win = result.winner
    if win is None or result.constraint in _UNDECIDED:
        return 0
    return int(np.sum(_winner_ok(win, result.mode)))


def split_run(
    samples: Samples,
    seg: Segment,
    result: SegmentResult,
    infer: InferFn,
    params: SegmentationParams,
    thresholds: Mapping[str, Thresholds],
    options: InferenceOptions,
    gravity_prior: GravityEstimate | None = None,
) -> Split | None:
    """Split the run ``seg`` (``result`` its inference) where the best-explaining model
    changes (see the module docstring), or None when it is one constraint.

    ``samples`` are the recording's (``seg`` indexes them); ``infer`` infers a piece's
    samples the way ``result`` was made."""
    if not params.change_detection or result.constraint == STATIC:
        return None
    if result.mode != "force":
        # Kinematics only, the selection is by description length, which these per-sample
        # costs are not: splitting a robot's planar floor track made pieces of every
        # type. Only segments the forces decide are examined.
        return None
    duration = (seg.end_ns - seg.start_ns) * 1e-9
    min_piece = params.change_min_piece_s
    if duration < 2.0 * min_piece:
        return None
    if _explained(result) >= params.change_max_fraction * result.n_samples:
        return None
    run = samples.select(slice(seg.start_index, seg.end_index))
    n = len(run)
    rate = (n - 1) / max(duration, 1e-9)
    # Proposal: a piece costs change_penalty_s of samples at their thresholds (the
    # partition may over-split); acceptance: each boundary must save that long of
    # samples unexplained (at the cap), checked against the union's own inference.
    proposal = params.change_penalty_s * rate
    penalty = proposal * COST_CAP
    edges = _window_edges(run.t_ns, params.change_window_s)
    k_win = edges.shape[0] - 1
    if k_win < 2:
        return None
    min_windows = max(1, int(np.ceil(min_piece / (duration / k_win) - 1e-9)))
    min_samples = max(10, int(np.ceil(min_piece * rate)))
    mode = result.mode
    use_wrench = mode == "force"
    cost, origin = window_costs(run, edges, thresholds, options, mode, gravity_prior)

    def run_costs(c: CandidateResult) -> FloatArray:
        # with the weight its own inference estimated (the run holds other constraints)
        prior = gravity_prior
        if prior is None and c.criteria is not None:
            prior = c.criteria.gravity
        limit = required_thresholds(c.constraint, thresholds)
        scored = score_candidate(c.model, run, c.fit, limit, options,
                                 use_wrench=use_wrench, gravity_prior=prior)
        return sample_costs(scored, limit, mode)

    memo: dict[tuple[int, int], SegmentResult] = {}

    def piece(a: int, b: int) -> SegmentResult:
        if (a, b) not in memo:
            memo[a, b] = infer(run.select(slice(a, b)))
        return memo[a, b]

    def infer_all(bounds: Sequence[int]) -> list[SegmentResult]:
        return [piece(a, b) for a, b in itertools.pairwise(bounds)]

    cuts = optimal_partition(cost, origin, proposal, min_windows)
    # The windows' fits must already show a gain of one boundary's worth over the best
    # of them explaining the whole run (else it is one constraint: no inference spent).
    if cuts and _partition_gain(cost, origin, cuts) < penalty:
        return None
    pieces: list[SegmentResult] = []
    bounds: list[int] = [0, n]
    for _ in range(_PASSES):
        if not cuts:
            return None
        bounds = [0, *(int(edges[c]) for c in cuts), n]
        pieces = infer_all(bounds)
        # Segment -> fit -> re-split: every piece's fits (made on the whole piece, a
        # better geometry than a window's) join the candidates, at the piece's middle.
        rows, mids = [cost], [origin]
        for (a, b), part in zip(itertools.pairwise(bounds), pieces, strict=True):
            mid = int(np.searchsorted(edges, (a + b) // 2, side="right")) - 1
            extra = [_per_window(run_costs(c), edges) for c in part.candidates]
            if extra:
                rows.append(np.asarray(extra))
                mids.append(np.full(len(extra), min(max(mid, 0), k_win - 1), dtype=np.intp))
        cost, origin = np.concatenate(rows), np.concatenate(mids)
        again = optimal_partition(cost, origin, proposal, min_windows)
        if again == cuts:
            break
        cuts = again
    else:
        if not cuts:
            return None
        bounds = [0, *(int(edges[c]) for c in cuts), n]
        pieces = infer_all(bounds)
    # Refine each boundary with its neighbours' winners, within two windows of it;
    # the pieces are inferred again and the boundaries refined again while they move.
    reach = 2 * int(np.max(np.diff(edges)))
    speed = _smoothed_speed(run, params.motion_smoothing_s, params.moment_length_m)
    for _ in range(_PASSES):
        moved = False
        for i in range(1, len(bounds) - 1):
            left, right = pieces[i - 1].winner, pieces[i].winner
            if left is None or right is None:
                continue
            a, b = bounds[i - 1], bounds[i + 1]
            lo = max(bounds[i] - reach, a + min_samples)
            hi = min(bounds[i] + reach, b - min_samples)
            if hi < lo:
                continue
            new = a + refine_boundary(run_costs(left)[a:b], run_costs(right)[a:b], lo - a,
                                      hi - a, speed[a:b])
            if new != bounds[i]:
                bounds[i], moved = new, True
        if not moved:
            break
        pieces = infer_all(bounds)
    return _kept(samples, seg, result, run, bounds, pieces, piece, infer, params,
                 thresholds, options, gravity_prior, penalty)


_PASSES = 2  # rounds of segment -> fit -> re-split, and of boundary refinement


def _partition_gain(cost: FloatArray, origin: NDArray[np.intp], cuts: Sequence[int]) -> float:
    """How much less the pieces at ``cuts`` cost (each its best candidate made on it)
    than the best single candidate over all the windows (no penalties)."""
    k_win = cost.shape[1]
    bounds = [0, *cuts, k_win]
    apart = 0.0
    for a, b in itertools.pairwise(bounds):
        inside = (origin >= a) & (origin < b)
        apart += float(cost[inside, a:b].sum(axis=1).min())
    return float(cost.sum(axis=1).min()) - apart


def _kept(
    samples: Samples,
    seg: Segment,
    result: SegmentResult,
    run: Samples,
    bounds: Sequence[int],
    pieces: Sequence[SegmentResult],
    piece: Callable[[int, int], SegmentResult],
    infer: InferFn,
    params: SegmentationParams,
    thresholds: Mapping[str, Thresholds],
    options: InferenceOptions,
    gravity_prior: GravityEstimate | None,
    penalty: float,
) -> Split | None:
    """The split of ``seg`` at ``bounds`` (run indices) if it is kept (the module
    docstring, step 4): neighbours that fail the test are joined and inferred again."""
    bounds, pieces = list(bounds), list(pieces)
    i = 1
    while i < len(bounds) - 1:
        a, b, c = bounds[i - 1], bounds[i], bounds[i + 1]
        left, right = pieces[i - 1], pieces[i]
        sa = _sub(seg, run, a, b)
        sb = _sub(seg, run, b, c)
        undecided = left.constraint in _UNDECIDED or right.constraint in _UNDECIDED
        short = min(sa.end_ns - sa.start_ns, sb.end_ns - sb.start_ns) * 1e-9 < (
            params.change_min_piece_s)
        union: SegmentResult | None = None
        join = (undecided or short or left.constraint == right.constraint
                or _try_merge(samples, sa, sb, left, right, infer, params, thresholds,
                              options, gravity_prior) is not None)
        if not join and left.winner is not None and right.winner is not None:
            # The boundary must save the penalty over one model of the union.
            # (each winner's criteria as its own inference scored them)
            union = piece(a, c)
            joint = _total_cost(union, thresholds, c - a)
            apart = _total_cost(left, thresholds, b - a) + _total_cost(right, thresholds, c - b)
            join = joint - apart < penalty
        if not join:
            i += 1
            continue
        del bounds[i]
        pieces[i - 1:i + 1] = [union if union is not None else piece(a, c)]
        i = max(1, i - 1)
    if len(pieces) < 2:
        return None
    segs = tuple(_sub(seg, run, a, b) for a, b in itertools.pairwise(bounds))
    t0 = int(samples.t_ns[0])
    text = ", ".join(f"{(s.start_ns - t0) * 1e-9:.2f}-{(s.end_ns - t0) * 1e-9:.2f} s "
                     f"({p.constraint})" for s, p in zip(segs, pieces, strict=True))
    note = (f"segment {(seg.start_ns - t0) * 1e-9:.2f}-{(seg.end_ns - t0) * 1e-9:.2f} s "
            f"({result.constraint}) split where the constraint changes: {text}")
    return Split(segs, tuple(pieces), note)


def _smoothed_speed(run: Samples, window_s: float, length_m: float) -> FloatArray:
    """``(n,)`` the speed ``|v| + L |omega|`` (m/s) averaged over ``window_s``."""
    raw = (np.linalg.norm(run.velocity, axis=1)
           + length_m * np.linalg.norm(run.angular_velocity, axis=1))
    n = raw.shape[0]
    period = float(np.median(np.diff(run.t_ns))) * 1e-9 if n > 1 else 1.0
    half = max(0, round(0.5 * window_s / max(period, 1e-12)))
    cum = np.concatenate(([0.0], np.cumsum(raw)))
    idx = np.arange(n)
    lo, hi = np.maximum(idx - half, 0), np.minimum(idx + half + 1, n)
    out: FloatArray = (cum[hi] - cum[lo]) / (hi - lo)
    return out


def _total_cost(result: SegmentResult, thresholds: Mapping[str, Thresholds], n: int) -> float:
    """The cost of a piece's samples under its winner (the cap each without one)."""
    win = result.winner
    if win is None or result.constraint in _UNDECIDED:
        return COST_CAP * 3.0 * n
    limit = required_thresholds(win.constraint, thresholds)
    return float(np.sum(sample_costs(win, limit, result.mode)))


def _sub(seg: Segment, run: Samples, a: int, b: int) -> Segment:
    """The piece ``[a, b)`` of the run ``seg`` (run indices) as a recording segment."""
    return Segment(seg.start_index + a, seg.start_index + b, int(run.t_ns[a]),
                   int(run.t_ns[b - 1]))
