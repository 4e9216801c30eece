"""Merging neighbouring segments that one constraint explains (core/merge.py)."""

from __future__ import annotations

import numpy as np

from cgi_infer.core.infer import SegmentResult, infer_segment
from cgi_infer.core.merge import merge_adjacent
from cgi_infer.core.options import InferenceOptions
from cgi_infer.core.rotations import multiply_quats_xyzw, quats_xyzw_from_rotvecs
from cgi_infer.core.samples import Samples
from cgi_infer.core.segment import Segment, SegmentationParams, segment
from cgi_infer.core.sim import SimulationOptions
from cgi_infer.core.sim.segments import simulate_segment
from cgi_infer.core.thresholds import PAPER_THRESHOLDS

RATE = 120.0
OPTIONS = InferenceOptions()


def _rest(r: np.ndarray, q: np.ndarray, n: int, rng: np.random.Generator) -> dict:
    dq = quats_xyzw_from_rotvecs(5e-4 * rng.normal(size=(n, 3)))
    return {"position": r + 1e-4 * rng.normal(size=(n, 3)),
            "quat_xyzw": multiply_quats_xyzw(dq, np.tile(q, (n, 1))),
            "velocity": np.zeros((n, 3)), "angular_velocity": np.zeros((n, 3))}


def _piece(s: Samples) -> dict:
    return {"position": s.position, "quat_xyzw": s.quat_xyzw, "velocity": s.velocity,
            "angular_velocity": s.angular_velocity}


def _chain(parts: list[dict]) -> Samples:
    """Kinematics-only samples of the pieces back to back on one 120 Hz time base."""
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    n = cat["position"].shape[0]
    t_ns = 1_700_000_000_000_000_000 + np.round(np.arange(n) * 1e9 / RATE).astype(np.int64)
    return Samples(t_ns=t_ns, **cat)


def _infer_all(samples: Samples, segs: list[Segment]) -> list[SegmentResult]:
    return [infer_segment(samples.select(slice(s.start_index, s.end_index)), PAPER_THRESHOLDS,
                          OPTIONS) for s in segs]


def _merge(samples: Samples, segs: list[Segment], params: SegmentationParams):
    results = _infer_all(samples, segs)

    def infer(part: Samples) -> SegmentResult:
        return infer_segment(part, PAPER_THRESHOLDS, OPTIONS)

    return merge_adjacent(samples, segs, results, infer, params, PAPER_THRESHOLDS, OPTIONS)


def _drawer_with_a_pause(seed: int) -> tuple[Samples, int]:
    """A prismatic motion, stopped for 1 s half way, then continued along the same axis."""
    rng = np.random.default_rng(seed)
    seg = simulate_segment("prismatic", rng, SimulationOptions(duration_s=6.0))
    s = seg.samples
    half = len(s) // 2
    pause = _rest(s.position[half - 1], s.quat_xyzw[half - 1], int(RATE), rng)
    return _chain([_piece(s.select(slice(0, half))), pause,
                   _piece(s.select(slice(half, len(s))))]), half


def test_a_pause_inside_one_motion_is_not_a_new_constraint() -> None:
    for seed in range(3):
        samples, _half = _drawer_with_a_pause(seed)
        params = SegmentationParams()
        segs = segment(samples, params)
        assert len(segs) >= 2  # the motion rule splits at the pause
        merged = _merge(samples, segs, params)
        assert len(merged.segments) == 1, merged.notes
        assert merged.results[0].constraint == "prismatic"
        assert merged.notes and "merged" in merged.notes[0]
        # The merged segment spans both parts; its inference used their samples only.
        assert merged.segments[0].start_ns == segs[0].start_ns
        assert merged.segments[0].end_ns == segs[-1].end_ns
        assert merged.results[0].n_samples == sum(s.n_samples for s in segs)


def test_merging_can_be_switched_off() -> None:
    samples, _ = _drawer_with_a_pause(0)
    params = SegmentationParams(merge_max_gap_s=0.0)
    segs = segment(samples, params)
    assert len(_merge(samples, segs, params).segments) == len(segs)


def test_different_constraints_are_not_merged() -> None:
    """A hinge swing, a 1 s rest, then a short (1.6 s) slide from where it stopped: the
    short piece is a merge candidate, but the hinge does not explain it."""
    for seed in range(3):
        rng = np.random.default_rng(100 + seed)
        hinge = simulate_segment("axial_rotation", rng, SimulationOptions(duration_s=4.0))
        h = hinge.samples
        start = (hinge.truth.position[-1], hinge.truth.quat_xyzw[-1])
        slide = simulate_segment("prismatic", rng, SimulationOptions(duration_s=1.6),
                                 start_pose=start).samples
        samples = _chain([_piece(h), _rest(start[0], start[1], int(RATE), rng), _piece(slide)])
        params = SegmentationParams()
        segs = segment(samples, params)
        results = _infer_all(samples, segs)
        merged = _merge(samples, segs, params)
        kinds = {r.constraint for r in merged.results}
        assert len(merged.segments) >= 2, (kinds, [r.constraint for r in results])


def test_a_gap_longer_than_merge_max_gap_is_never_bridged() -> None:
    samples, half = _drawer_with_a_pause(1)
    params = SegmentationParams(merge_max_gap_s=0.2)  # shorter than the 1 s pause
    merged = _merge(samples, segment(samples, params), params)
    before, after = samples.t_ns[half - 1], samples.t_ns[half + int(RATE)]
    assert not any(s.start_ns <= before and s.end_ns >= after for s in merged.segments)
    # ... which the default (2 s) does bridge.
    default = SegmentationParams()
    merged = _merge(samples, segment(samples, default), default)
    assert any(s.start_ns <= before and s.end_ns >= after for s in merged.segments)
