"""Force-action recognizer on simulated multi-interaction demonstrations."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cgi_infer.core.errors import CoreError
from cgi_infer.core.samples import Samples
from cgi_infer.core.segment import (
    RECOGNIZERS,
    Segment,
    SegmentationParams,
    contact_score,
    segment,
)
from cgi_infer.core.sim import NoiseModel
from cgi_infer.core.sim.demonstration import SimulatedDemonstration, simulate_demonstration

TYPES = ["axial_rotation", "prismatic", "planar", "point_on_plane", "fixed_point",
         "concentric_cylinder"]
RATE_NS = 1e9 / 120.0
NOISE = NoiseModel()


def _demo(tool: str, seed: int, gentle: bool, n: int = 3) -> SimulatedDemonstration:
    rng = np.random.default_rng(seed)
    kinds = list(rng.permutation(TYPES)[:n])
    return simulate_demonstration(kinds, rng, tool=tool, gentle=gentle)


def _noisy(truth: Samples, seed: int, noise: NoiseModel = NOISE) -> Samples:
    """``truth`` with the segment simulator's noise model on every field."""
    rng = np.random.default_rng(1000 + seed)
    n = len(truth)
    dq = Rotation.from_rotvec(noise.orientation_rad * rng.normal(size=(n, 3)))
    quat = (dq * Rotation.from_quat(truth.quat_xyzw)).as_quat()
    assert truth.force is not None and truth.moment is not None
    return Samples(
        t_ns=truth.t_ns,
        position=truth.position + noise.position_m * rng.normal(size=(n, 3)),
        quat_xyzw=quat,
        velocity=truth.velocity + noise.velocity_mps * rng.normal(size=(n, 3)),
        angular_velocity=truth.angular_velocity
        + noise.angular_velocity_radps * rng.normal(size=(n, 3)),
        force=truth.force + noise.force_n * rng.normal(size=(n, 3)),
        moment=truth.moment + noise.moment_nm * rng.normal(size=(n, 3)),
    )


def _from_sensor_streams(demo: SimulatedDemonstration) -> Samples:
    """The io path, re-done independently: low-pass each F/T stream, resample it at the
    mocap stamps, express it on the object about its origin (world) and sum."""
    r = demo.object_position
    rot_obj = Rotation.from_quat(demo.object_quat_xyzw)
    force = np.zeros((len(demo.t_ns), 3))
    moment = np.zeros_like(force)
    for s in demo.sensors:
        if s.body == "object":
            r_b, rot_b = r, rot_obj
        else:
            _topic, _t, r_b, q_b = demo.bodies[s.body]
            rot_b = Rotation.from_quat(q_b)
        rot_s = rot_b * Rotation.from_quat(s.mount_quat_xyzw)
        origin = r_b + rot_b.apply(s.mount_translation)
        k = max(1, round(s.t_ns.size / len(demo.t_ns)))  # ~ F/T samples per mocap period
        kernel = np.ones(k) / k
        ft = np.column_stack([np.convolve(c, kernel, mode="same") for c in
                              np.column_stack((s.force, s.torque)).T])
        at = np.column_stack([np.interp(demo.t_ns, s.t_ns, c) for c in ft.T])
        f_w = s.wrench_sign * rot_s.apply(at[:, :3])
        n_w = s.wrench_sign * rot_s.apply(at[:, 3:])
        force += f_w
        moment += n_w + np.cross(origin - r, f_w)
    t = (demo.t_ns - demo.t_ns[0]) * 1e-9
    vel = np.gradient(r, t, axis=0)
    omega = np.gradient(rot_obj.as_rotvec(), t, axis=0)  # crude; unused by the recognizer
    return Samples(demo.t_ns, r, demo.object_quat_xyzw, vel, omega, force, moment)


def _assert_matches(found: list[Segment], demo: SimulatedDemonstration,
                    tol_s: float = 0.1, min_iou: float = 0.9) -> None:
    """Every interaction found once, none invented, boundaries and IoU within targets."""
    truth = demo.segments
    t0 = demo.t_ns[0]

    def spans(segs: list[Segment] | tuple) -> list[tuple[float, float]]:
        return [((x.start_ns - t0) * 1e-9, (x.end_ns - t0) * 1e-9) for x in segs]

    msg = f"truth {spans(truth)} found {spans(found)}"
    assert len(found) == len(truth), msg
    for f, t in zip(found, truth, strict=True):
        assert abs(f.start_ns - t.start_ns) * 1e-9 <= tol_s, msg
        assert abs(f.end_ns - t.end_ns) * 1e-9 <= tol_s, msg
        inter = min(f.end_ns, t.end_ns) - max(f.start_ns, t.start_ns)
        union = max(f.end_ns, t.end_ns) - min(f.start_ns, t.start_ns)
        assert inter / union >= min_iou, msg
        assert demo.t_ns[f.start_index] == f.start_ns
        assert demo.t_ns[f.end_index - 1] == f.end_ns


@pytest.mark.parametrize("gentle", [False, True], ids=["normal", "gentle"])
@pytest.mark.parametrize("tool", ["instrumented_tongs", "constraint_sabre"])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_finds_every_interaction_from_noisy_truth(tool: str, seed: int, gentle: bool) -> None:
    demo = _demo(tool, seed, gentle)
    found = segment(_noisy(demo.truth, seed))
    _assert_matches(found, demo)


@pytest.mark.parametrize(("tool", "seed", "gentle"), [
    ("instrumented_tongs", 4, False), ("instrumented_tongs", 5, True),
    ("constraint_sabre", 4, False), ("constraint_sabre", 5, True),
])
def test_finds_every_interaction_from_summed_sensor_streams(tool: str, seed: int,
                                                            gentle: bool) -> None:
    demo = _demo(tool, seed, gentle)
    _assert_matches(segment(_from_sensor_streams(demo)), demo)


@pytest.mark.parametrize("tool", ["instrumented_tongs", "constraint_sabre"])
@pytest.mark.parametrize("seed", [60, 61, 63])
def test_single_gentle_interaction(tool: str, seed: int) -> None:
    """One interaction only: for the tongs there is no free space to learn the weight
    from, and part of the interaction must not be taken for it."""
    rng = np.random.default_rng(seed)
    demo = simulate_demonstration([TYPES[seed % 6]], rng, tool=tool, gentle=True)
    _assert_matches(segment(_noisy(demo.truth, seed)), demo)


def test_gravity_fit_recovers_the_mass() -> None:
    demo = _demo("constraint_sabre", 6, False)
    cs = contact_score(_noisy(demo.truth, 6))
    assert cs.weight is not None
    assert cs.weight.mass_kg == pytest.approx(demo.mass_kg, rel=0.05, abs=0.003)
    np.testing.assert_allclose(cs.weight.mass_com_body, demo.mass_kg * demo.com_body,
                               atol=2e-3)


@pytest.mark.parametrize("tool", ["instrumented_tongs", "constraint_sabre"])
def test_constant_body_frame_bias_is_ignored(tool: str) -> None:
    """A sensor bias seen through a rigid mount is constant in the object frame."""
    demo = _demo(tool, 7, False)
    s = _noisy(demo.truth, 7)
    assert s.force is not None and s.moment is not None
    b_f, b_n = np.array([0.4, -0.3, 0.5]), np.array([0.01, 0.02, -0.01])
    rot = Rotation.from_quat(s.quat_xyzw)
    biased = replace(s, force=s.force + rot.apply(b_f), moment=s.moment + rot.apply(b_n))
    cs = contact_score(biased)
    if tool == "instrumented_tongs":  # seen while idle
        np.testing.assert_allclose(cs.bias_body, np.concatenate((b_f, b_n)), atol=0.01)
    assert cs.weight is not None  # and fitted with the free-space model
    np.testing.assert_allclose(cs.weight.bias_body[:3], b_f, atol=0.05)
    _assert_matches(segment(biased), demo)


def test_summed_streams_with_sensor_bias() -> None:
    rng = np.random.default_rng(15)
    demo = simulate_demonstration(["prismatic", "fixed_point", "planar"], rng,
                                  tool="constraint_sabre", sensor_bias_n=0.3)
    _assert_matches(segment(_from_sensor_streams(demo)), demo)


def test_without_gravity_compensation_the_carried_weight_looks_like_contact() -> None:
    demo = _demo("constraint_sabre", 16, False)
    s = _noisy(demo.truth, 16)
    plain = segment(s, SegmentationParams(gravity_compensation=False))
    assert len(plain) == 1  # the whole carried recording
    assert plain[0].start_ns < demo.segments[0].start_ns
    assert plain[0].end_ns > demo.segments[-1].end_ns
    _assert_matches(segment(s), demo)


def test_idle_and_free_space_alone_give_no_segment() -> None:
    for tool in ("instrumented_tongs", "constraint_sabre"):
        demo = _demo(tool, 8, False)
        s = _noisy(demo.truth, 8)
        # From just after the first interaction to just before the second.
        between = slice(demo.segments[0].end_index + 1, demo.segments[1].start_index)
        assert segment(s.select(between)) == []


def test_no_interaction_is_invented_on_long_free_space() -> None:
    rng = np.random.default_rng(9)
    demo = simulate_demonstration(["planar", "prismatic"], rng, tool="constraint_sabre",
                                  free_space_s=(5.0, 8.0))
    _assert_matches(segment(_noisy(demo.truth, 9)), demo)


def test_a_mocap_hole_splits_a_segment_and_is_never_bridged() -> None:
    demo = _demo("instrumented_tongs", 10, False, n=1)
    s = _noisy(demo.truth, 10)
    seg = demo.segments[0]
    mid = (seg.start_index + seg.end_index) // 2
    hole = np.ones(len(s), dtype=bool)
    hole[mid : mid + 60] = False  # 0.5 s dropout, longer than max_gap_s
    found = segment(s.select(hole))
    gap_lo, gap_hi = s.t_ns[mid - 1], s.t_ns[mid + 60]
    assert len(found) == 2
    assert found[0].end_ns <= gap_lo and found[1].start_ns >= gap_hi
    assert abs(found[0].start_ns - seg.start_ns) * 1e-9 <= 0.1
    assert abs(found[1].end_ns - seg.end_ns) * 1e-9 <= 0.1
    # A short hole (below max_gap_s) does not split it.
    short = np.ones(len(s), dtype=bool)
    short[mid : mid + 6] = False  # 0.05 s
    assert len(segment(s.select(short))) == 1


def _static_samples(force: np.ndarray) -> Samples:
    n = force.shape[0]
    t = (1_000_000_000 + np.round(np.arange(n) * RATE_NS)).astype(np.int64)
    pos = np.tile([0.4, 0.1, 0.2], (n, 1))
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    zero = np.zeros((n, 3))
    return Samples(t, pos, quat, zero, zero.copy(), force, zero.copy())


def test_hysteresis_merge_and_min_duration() -> None:
    rng = np.random.default_rng(11)
    n = 120 * 12
    f = 0.005 * rng.normal(size=(n, 3))
    t = np.arange(n) / 120.0
    push = np.array([1.0, 0.0, 0.0])  # horizontal: no weight can explain it
    f[(t >= 1.0) & (t < 2.0)] += push
    f[(t >= 2.1) & (t < 3.0)] += push  # 0.1 s dip: merged with the previous push
    f[(t >= 5.0) & (t < 5.2)] += push  # 0.2 s blip: shorter than min_duration_s
    f[(t >= 7.0) & (t < 8.5)] += 0.1 * push  # below the enter threshold
    f[(t >= 9.0) & (t < 10.0)] += 0.3 * push  # gentle but real
    found = segment(_static_samples(f))
    spans = [((s.start_ns - 1e9) * 1e-9, (s.end_ns - 1e9) * 1e-9) for s in found]
    assert len(spans) == 2, spans
    assert spans[0] == pytest.approx((1.0, 3.0), abs=0.05)
    assert spans[1] == pytest.approx((9.0, 10.0), abs=0.05)
    # Without merging the dip splits the first push; a higher threshold drops the gentle one.
    params = SegmentationParams(merge_gap_s=0.0, enter_threshold_n=0.5, exit_threshold_n=0.2)
    spans = [((s.start_ns - 1e9) * 1e-9, (s.end_ns - 1e9) * 1e-9)
             for s in segment(_static_samples(f), params)]
    assert len(spans) == 2 and spans[0][1] == pytest.approx(2.0, abs=0.05), spans
    assert spans[1][0] == pytest.approx(2.1, abs=0.05)


def test_noise_raises_the_thresholds() -> None:
    rng = np.random.default_rng(12)
    f = 0.2 * rng.normal(size=(1200, 3))  # very noisy idle sensor
    s = _static_samples(f)
    cs = contact_score(s)
    assert cs.enter_threshold > SegmentationParams().enter_threshold_n
    assert segment(s) == []


def test_kinematics_only_falls_back_to_motion() -> None:
    demo = _demo("instrumented_tongs", 13, False)
    s = _noisy(demo.truth, 13)
    kin = replace(s, force=None, moment=None)
    found = segment(kin)
    # Every interaction lies inside a found motion segment (less its slow ends) ...
    for t in demo.segments:
        assert any(f.start_ns <= t.start_ns + 0.5e9 and f.end_ns >= t.end_ns - 0.5e9
                   for f in found)
    # ... and no found segment reaches into the middle of an idle period.
    grasp = demo.pinch > 0
    idle_runs = np.flatnonzero(np.diff(np.concatenate(([1], grasp.astype(int), [1]))))
    for lo, hi in zip(idle_runs[::2], idle_runs[1::2], strict=True):
        mid_ns = demo.t_ns[(lo + hi) // 2]
        assert not any(f.start_ns <= mid_ns <= f.end_ns for f in found)


def test_trim_to_motion_keeps_segments_inside_their_motion() -> None:
    demo = _demo("instrumented_tongs", 14, False)
    s = _noisy(demo.truth, 14)
    trimmed = segment(s, SegmentationParams(trim_to_motion=True))
    plain = segment(s)
    assert len(trimmed) == len(plain) == len(demo.segments)
    for a, b in zip(trimmed, plain, strict=True):
        assert a.start_ns >= b.start_ns and a.end_ns <= b.end_ns


def test_registry_dispatches_on_method() -> None:
    def everything(samples: Samples, params: SegmentationParams) -> list[Segment]:
        return [Segment(0, len(samples), int(samples.t_ns[0]), int(samples.t_ns[-1]))]

    s = _static_samples(np.zeros((100, 3)))
    RECOGNIZERS["everything"] = everything
    try:
        got = segment(s, SegmentationParams(method="everything"))
        assert got == everything(s, SegmentationParams())
    finally:
        del RECOGNIZERS["everything"]
    with pytest.raises(CoreError, match="everything"):
        segment(s, SegmentationParams(method="everything"))


def test_degenerate_inputs() -> None:
    empty = _static_samples(np.zeros((0, 3)))
    assert segment(empty) == []
    s = _static_samples(np.zeros((10, 3)))
    bad = replace(s, t_ns=s.t_ns[::-1].copy())
    with pytest.raises(CoreError, match="increasing"):
        segment(bad)
