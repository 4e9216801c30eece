"""Merging adjacent segments that one constraint explains (a pause is not a new constraint).

The recognizer splits a recording wherever the contact or the motion stops: a pause in
the middle of a door swing, a drawer that stops before its last centimetre, a tongs
re-grasp. Two neighbouring segments are merged when one fitted model of one type
explains their union within its thresholds:

* candidates: neighbours at most ``merge_max_gap_s`` apart that have the same type, or
  of which one lasts at most ``merge_short_s`` (a short piece at the end of a motion is
  often typed by its noise);
* a cheap test first: the longer segment's winning model, with its fitted parameters,
  must explain the other one's samples (its eligible fraction there at least
  ``merge_explained_fraction`` of that segment's own winner's);
* then the union (both segments' samples, not the gap between them) is inferred afresh,
  and merged when its winner is the longer segment's type and explains each part as well.

A merged segment spans from the first one's start to the second one's end.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cgi_infer.core.arrays import BoolArray
from cgi_infer.core.forces import GravityEstimate
from cgi_infer.core.infer import STATIC, CandidateResult, SegmentResult, score_candidate
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.samples import Samples
from cgi_infer.core.segment import Segment, SegmentationParams
from cgi_infer.core.thresholds import Thresholds, required_thresholds

InferFn = Callable[[Samples], SegmentResult]

_UNDECIDED = ("unknown", STATIC)


@dataclass(frozen=True)
class MergeOutcome:
    """The segments after merging, their results and one note per merge made."""

    segments: tuple[Segment, ...]
    results: tuple[SegmentResult, ...]
    notes: tuple[str, ...]


def _winner_ok(candidate: CandidateResult, mode: str) -> BoolArray:
    """The per-sample mask the selection counted for ``candidate`` in ``mode``."""
    return candidate.position_ok if mode in ("kinematics", "position_votes") else (
        candidate.eligible)


def _fraction(result: SegmentResult) -> float:
    win = result.winner
    if win is None or result.n_samples == 0:
        return 0.0
    return float(np.mean(_winner_ok(win, result.mode)))


def _duration_s(seg: Segment) -> float:
    return (seg.end_ns - seg.start_ns) * 1e-9


def _indices(a: Segment, b: Segment) -> NDArray[np.intp]:
    return np.concatenate((np.arange(a.start_index, a.end_index),
                           np.arange(b.start_index, b.end_index))).astype(np.intp)


def merge_adjacent(
    samples: Samples,
    segments: Sequence[Segment],
    results: Sequence[SegmentResult],
    infer: InferFn,
    params: SegmentationParams,
    thresholds: Mapping[str, Thresholds],
    options: InferenceOptions,
    gravity_prior: GravityEstimate | None = None,
) -> MergeOutcome:
    """Merge neighbours one constraint explains (see the module docstring).

    ``segments`` and ``results`` are parallel, in time order; ``infer`` infers a
    segment's samples (the same way the results were made). ``merge_max_gap_s <= 0``
    disables merging.
    """
    segs = list(segments)
    res = list(results)
    notes: list[str] = []
    if params.merge_max_gap_s <= 0.0 or len(segs) < 2:
        return MergeOutcome(tuple(segs), tuple(res), ())
    i = 0
    while i + 1 < len(segs):
        a, b = segs[i], segs[i + 1]
        ra, rb = res[i], res[i + 1]
        merged = _try_merge(samples, a, b, ra, rb, infer, params, thresholds, options,
                            gravity_prior)
        if merged is None:
            i += 1
            continue
        segs[i] = Segment(a.start_index, b.end_index, a.start_ns, b.end_ns)
        res[i] = merged
        del segs[i + 1], res[i + 1]
        t0 = samples.t_ns[0]
        notes.append(
            f"segments {(a.start_ns - t0) * 1e-9:.2f}-{(a.end_ns - t0) * 1e-9:.2f} s "
            f"({ra.constraint}) and {(b.start_ns - t0) * 1e-9:.2f}-"
            f"{(b.end_ns - t0) * 1e-9:.2f} s ({rb.constraint}) merged: one "
            f"{merged.constraint} explains both"
        )
    return MergeOutcome(tuple(segs), tuple(res), tuple(notes))


def _try_merge(
    samples: Samples,
    a: Segment,
    b: Segment,
    ra: SegmentResult,
    rb: SegmentResult,
    infer: InferFn,
    params: SegmentationParams,
    thresholds: Mapping[str, Thresholds],
    options: InferenceOptions,
    gravity_prior: GravityEstimate | None,
) -> SegmentResult | None:
    gap_s = (b.start_ns - a.end_ns) * 1e-9
    if gap_s > params.merge_max_gap_s:
        return None
    same = ra.constraint == rb.constraint and ra.constraint not in _UNDECIDED
    short = min(_duration_s(a), _duration_s(b)) <= params.merge_short_s
    if not (same or short):
        return None
    long_res, other_seg, other_res = (
        (ra, b, rb) if _duration_s(a) >= _duration_s(b) else (rb, a, ra))
    if long_res.constraint in _UNDECIDED or long_res.winner is None:
        return None
    need = params.merge_explained_fraction
    # Cheap test: the long segment's fitted winner on the other segment's samples.
    win = long_res.winner
    other = samples.select(slice(other_seg.start_index, other_seg.end_index))
    scored = score_candidate(
        win.model, other, win.fit, required_thresholds(win.constraint, thresholds), options,
        use_wrench=long_res.mode == "force", gravity_prior=gravity_prior,
    )
    own = _fraction(other_res) if other_res.constraint not in _UNDECIDED else 1.0
    if float(np.mean(_winner_ok(scored, long_res.mode))) < need * own:
        return None
    union = infer(samples.select(_indices(a, b)))
    if union.constraint != long_res.constraint or union.winner is None:
        return None
    ok = _winner_ok(union.winner, union.mode)
    n_a = a.end_index - a.start_index
    for part_ok, part_res in ((ok[:n_a], ra), (ok[n_a:], rb)):
        own = _fraction(part_res) if part_res.constraint not in _UNDECIDED else 1.0
        if float(np.mean(part_ok)) < need * own:
            return None
    return union

