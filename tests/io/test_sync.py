"""Stamp repair, gaps, interpolation, low-pass and smoothing differentiation (io.sync).

The motion helpers here are closed-form: positions and rotations with analytic
derivatives, built with scipy's Rotation (independent of cgi_infer.core.rotations).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal
from scipy.spatial.transform import Rotation

from cgi_infer.io.errors import RecordingError
from cgi_infer.io.streams import PoseStream, WrenchStream
from cgi_infer.io.sync import (
    PoseTrack,
    SyncOptions,
    _window_medians,
    bracket,
    clean_pose_stream,
    clean_wrench_stream,
    filtfilt_rows,
    interpolate_poses,
    lowpass_runs,
    lowpass_sos,
    median_rows,
    pose_velocities,
    repair_stamps,
    run_bounds,
    savgol_derivatives,
    savgol_window,
    steps_within,
)

NS = 1_000_000_000
T0 = 1_700_000_000 * NS  # epoch-like stamps: int64 precision matters


# --------------------------------------------------------------------- closed-form motion

def motion_position(t: np.ndarray) -> np.ndarray:
    """``(n, 3)`` closed-form position at times ``t`` (s, relative)."""
    return np.stack([0.3 * np.sin(1.1 * t), 0.2 * np.cos(0.7 * t), 0.05 * t + 0.5], axis=1)


def motion_velocity(t: np.ndarray) -> np.ndarray:
    return np.stack([0.33 * np.cos(1.1 * t), -0.14 * np.sin(0.7 * t), 0.05 + 0 * t], axis=1)


def motion_angles(t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Yaw a(t) about world z, then roll b(t) about the rotated x axis, and their rates."""
    a = 0.8 * np.sin(np.pi * t)
    da = 0.8 * np.pi * np.cos(np.pi * t)
    b = 0.5 * np.cos(0.6 * np.pi * t) + 0.2
    db = -0.5 * 0.6 * np.pi * np.sin(0.6 * np.pi * t)
    return a, da, b, db


def motion_rotation(t: np.ndarray) -> Rotation:
    a, _, b, _ = motion_angles(t)
    return Rotation.from_rotvec(a[:, None] * [0, 0, 1]) * Rotation.from_rotvec(
        b[:, None] * [1, 0, 0])


def motion_omega(t: np.ndarray) -> np.ndarray:
    """World angular velocity of :func:`motion_rotation`: a' e_z + A_z(a) (b' e_x)."""
    a, da, _, db = motion_angles(t)
    yaw = Rotation.from_rotvec(a[:, None] * [0, 0, 1])
    return da[:, None] * np.array([0, 0, 1.0]) + yaw.apply(db[:, None] * np.array([1.0, 0, 0]))


def pose_stream(t_ns: np.ndarray, topic: str = "/mocap/object/pose") -> PoseStream:
    t = (t_ns - T0) / NS
    return PoseStream(topic=topic, t_ns=t_ns.astype(np.int64), position=motion_position(t),
                      quat_xyzw=motion_rotation(t).as_quat())


def uniform_stamps(rate_hz: float, duration_s: float, offset_ns: int = 0) -> np.ndarray:
    n = round(duration_s * rate_hz) + 1
    return T0 + offset_ns + np.round(np.arange(n) * (NS / rate_hz)).astype(np.int64)


# ----------------------------------------------------------------------------- stamps

def test_repair_sorts_stably_and_drops_duplicates() -> None:
    t = np.array([10, 20, 20, 15, 30, 30, 30, 25], dtype=np.int64)
    rep = repair_stamps(t, "repair", "rec.mcap", "/a")
    np.testing.assert_array_equal(t[rep.order], [10, 15, 20, 25, 30])
    # The first of each repeated stamp (in message order) is kept.
    np.testing.assert_array_equal(rep.order, [0, 3, 1, 7, 4])
    assert rep.reordered == 2  # 20 -> 15 and 30 -> 25
    assert rep.duplicates == 3


@pytest.mark.parametrize(
    ("stamps", "kind", "index"),
    [([10, 20, 15, 30], "non-monotonic", 2), ([10, 20, 20, 30], "duplicate", 2)],
)
def test_reject_names_file_topic_and_index(stamps: list[int], kind: str, index: int) -> None:
    t = np.array(stamps, dtype=np.int64)
    with pytest.raises(RecordingError) as info:
        repair_stamps(t, "reject", "take.mcap", "/ft/left/wrench")
    msg = str(info.value)
    assert msg.startswith("take.mcap: /ft/left/wrench: ")
    assert kind in msg and f"index {index}" in msg
    assert "\n" not in msg


def test_clean_pose_stream_normalises_and_makes_signs_continuous() -> None:
    t = uniform_stamps(100, 1.0)
    ref = pose_stream(t)
    quat = ref.quat_xyzw * 1.7  # not unit
    quat[1::2] *= -1.0  # alternating hemispheres: same rotations
    raw = PoseStream(ref.topic, t, ref.position, quat)
    cleaned, rep = clean_pose_stream(raw, "repair", "x.mcap")
    assert rep.duplicates == 0 and rep.reordered == 0
    np.testing.assert_allclose(np.linalg.norm(cleaned.quat_xyzw, axis=1), 1.0, atol=1e-12)
    dots = np.sum(cleaned.quat_xyzw[1:] * cleaned.quat_xyzw[:-1], axis=1)
    assert np.all(dots > 0)
    # Still the same rotations.
    angle = (Rotation.from_quat(cleaned.quat_xyzw).inv() * Rotation.from_quat(
        ref.quat_xyzw)).magnitude()
    assert np.max(angle) < 1e-9


def test_clean_pose_stream_sorts_all_columns_together() -> None:
    t = uniform_stamps(100, 0.5)
    ref = pose_stream(t)
    perm = np.random.default_rng(3).permutation(t.size)
    raw = PoseStream(ref.topic, t[perm], ref.position[perm], ref.quat_xyzw[perm])
    cleaned, rep = clean_pose_stream(raw, "repair", "x.mcap")
    assert rep.reordered > 0
    np.testing.assert_array_equal(cleaned.t_ns, t)
    np.testing.assert_allclose(cleaned.position, ref.position, atol=0)


def test_zero_and_non_finite_poses_are_dropped_with_count_index_and_time() -> None:
    t = uniform_stamps(100, 0.2)
    ref = pose_stream(t)
    quat = ref.quat_xyzw.copy()
    pos = ref.position.copy()
    quat[5] = 0.0
    pos[7, 1] = np.nan
    quat[3, 3] = np.inf
    cleaned, info = clean_pose_stream(PoseStream(ref.topic, t, pos, quat), "repair", "rec.bag")
    np.testing.assert_array_equal(cleaned.t_ns, np.delete(t, [3, 5, 7]))
    np.testing.assert_array_equal(info.kept, np.delete(np.arange(t.size), [3, 5, 7]))
    assert info.invalid == 3 and (info.first_invalid, info.first_invalid_ns) == (3, int(t[3]))
    assert info.invalid_kinds == {"non-finite position": 1, "non-finite orientation": 1,
                                  "zero-length quaternion": 1}
    (warning,) = info.warnings(ref.topic)
    assert warning.startswith("/mocap/object/pose: 3 invalid messages dropped (")
    assert "the first is message 3 (t = 1700000000.030000000 s)" in warning
    # Nothing valid left: one line naming the file and topic.
    with pytest.raises(RecordingError) as err:
        clean_pose_stream(PoseStream(ref.topic, t, ref.position, np.zeros_like(quat)), "repair",
                          "rec.bag")
    msg = str(err.value)
    assert msg.startswith("rec.bag: /mocap/object/pose: no valid pose message: all 21 ")
    assert "zero-length quaternion" in msg and "\n" not in msg


def test_non_finite_wrenches_are_dropped_and_an_all_bad_stream_is_an_error() -> None:
    t = uniform_stamps(1000, 0.1)
    force = np.zeros((t.size, 3))
    torque = np.zeros((t.size, 3))
    torque[42, 2] = np.nan
    cleaned, info = clean_wrench_stream(WrenchStream("/ft/x", t, force, torque), "repair",
                                        "r.mcap")
    assert len(cleaned) == t.size - 1 and int(t[42]) not in set(cleaned.t_ns.tolist())
    assert info.invalid == 1 and info.invalid_kinds == {"non-finite torque": 1}
    assert "message 42" in info.warnings("/ft/x")[0]
    with pytest.raises(RecordingError, match=r"r\.mcap: /ft/x: no valid wrench message"):
        clean_wrench_stream(WrenchStream("/ft/x", t, force + np.inf, torque), "repair", "r.mcap")


# -------------------------------------------------------------- gaps and interpolation

def test_runs_split_at_long_steps_only() -> None:
    t = np.array([0, 10, 20, 100, 110, 300], dtype=np.int64)
    ok = steps_within(t, 50)
    starts, stops = run_bounds(ok)
    np.testing.assert_array_equal(starts, [0, 3, 5])
    np.testing.assert_array_equal(stops, [3, 5, 6])


def test_slerp_interpolation_is_exact_for_constant_rate_rotation() -> None:
    # Constant angular velocity about a fixed axis and linear translation: slerp and
    # linear interpolation reproduce it exactly between samples.
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    rate, speed = 2.5, np.array([0.1, -0.2, 0.3])  # rad/s, m/s

    def truth(t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = (t_ns - T0) / NS
        return s[:, None] * speed, Rotation.from_rotvec((rate * s)[:, None] * axis).as_quat()

    t_src = uniform_stamps(50, 2.0)
    pos, quat = truth(t_src)
    stream = PoseStream("/p", t_src, pos, quat)
    t_q = T0 + np.sort(np.random.default_rng(1).integers(0, 2 * NS, 200))
    p_i, q_i, valid = interpolate_poses(stream, t_q, 50_000_000)
    assert np.all(valid)
    p_true, q_true = truth(t_q)
    np.testing.assert_allclose(p_i, p_true, atol=1e-12)
    err = (Rotation.from_quat(q_i).inv() * Rotation.from_quat(q_true)).magnitude()
    assert np.max(err) < 1e-9


def test_pose_track_slerp_matches_scipy_across_sign_flips_and_standstills() -> None:
    # An independent slerp (scipy's Slerp per step) at queries inside every step; the
    # stream holds a sign flip (the same rotation) and a standstill (equal quaternions).
    from scipy.spatial.transform import Slerp

    rng = np.random.default_rng(4)
    rot = Rotation.from_rotvec(rng.normal(0.0, 0.6, (40, 3)))
    quat = rot.as_quat()
    quat[7] *= -1.0
    quat[20] = quat[19]
    t_src = uniform_stamps(30, 39 / 30)
    track = PoseTrack(PoseStream("/p", t_src, np.zeros((40, 3)), quat), 10 * NS)
    t_q = np.sort(rng.integers(t_src[0], t_src[-1], 500))
    got = track.quat_rows_at(track.bracket(t_q)).T
    want = Slerp((t_src - T0) / NS, Rotation.from_quat(quat))((t_q - T0) / NS)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-15)
    assert np.max((Rotation.from_quat(got).inv() * want).magnitude()) < 1e-12
    # At the stamps themselves: the stream's own quaternion.
    np.testing.assert_array_equal(track.quat_rows_at(track.bracket(t_src[:-1])).T, quat[:-1])


def test_linear_rows_resample_an_affine_signal_exactly_and_zero_invalid_queries() -> None:
    # Resampling onto other stamps: exact for affine signals, within h^2 max|x''| / 8 for
    # a smooth one, exact at the source stamps; invalid queries (a gap) hold zeros.
    t_src = np.concatenate([uniform_stamps(1000, 1.0), uniform_stamps(1000, 1.0, 1_200_000_000)])
    s = (t_src - T0) / NS
    rows = np.stack([3.0 - 2.0 * s, np.sin(2 * np.pi * 5.0 * s)])
    t_q = uniform_stamps(120, 2.2, 100_000)
    br = bracket(t_src, t_q, steps_within(t_src, 50_000_000))
    out = br.linear_rows(rows)
    q = (t_q - T0) / NS
    gap = ~br.valid
    assert gap.any() and np.all((q[gap] > 1.0) & (q[gap] < 1.2) | (q[gap] > s[-1]))
    np.testing.assert_allclose(out[0, ~gap], 3.0 - 2.0 * q[~gap], rtol=0, atol=1e-14)
    bound = (1e-3) ** 2 * (2 * np.pi * 5.0) ** 2 / 8
    assert np.max(np.abs(out[1, ~gap] - np.sin(2 * np.pi * 5.0 * q[~gap]))) <= bound
    np.testing.assert_array_equal(out[:, gap], 0.0)
    np.testing.assert_array_equal(bracket(t_src, t_src, np.ones(t_src.size - 1, bool))
                                  .linear_rows(rows), rows)


def test_running_median_of_five_is_the_middle_value() -> None:
    from itertools import permutations

    for order in permutations(range(5)):
        assert _window_medians(np.array(order, dtype=float)[:, None], 5)[0, 0] == 2.0
    x = np.random.default_rng(2).normal(size=(400, 4)).round(1)  # with ties
    want = np.median(np.lib.stride_tricks.sliding_window_view(x, 5, axis=0), axis=-1)
    np.testing.assert_array_equal(_window_medians(x, 5), want)


def test_median_rows_is_numpy_median() -> None:
    rng = np.random.default_rng(6)
    for n in (1, 2, 7, 8, 1001):
        x = rng.normal(size=(3, n)).round(2)
        np.testing.assert_array_equal(median_rows(x), np.median(x, axis=-1))
        steps = rng.integers(8_333_333, 8_333_335, n)
        assert median_rows(steps) == np.median(steps)
    x[1, 5] = np.nan  # not all finite: numpy's own answer
    np.testing.assert_array_equal(median_rows(x), np.median(x, axis=-1))


def test_no_interpolation_across_a_long_gap_or_outside_the_stream() -> None:
    t_src = np.concatenate([uniform_stamps(100, 1.0), uniform_stamps(100, 1.0, 1_300_000_000)])
    stream = pose_stream(t_src)
    gap_lo, gap_hi = t_src[100], t_src[101]  # 0.3 s apart
    t_q = np.array([T0 - 1, T0, gap_lo - 3_000_000, gap_lo, gap_lo + 1, gap_hi - 1, gap_hi,
                    t_src[-1], t_src[-1] + 1], dtype=np.int64)
    _, _, valid = interpolate_poses(stream, t_q, 50_000_000)
    np.testing.assert_array_equal(valid, [False, True, True, True, False, False, True, True,
                                          False])
    # With a larger max gap the same hole is bridged.
    _, _, valid = interpolate_poses(stream, t_q, 400_000_000)
    assert valid[4] and valid[5]


def test_bracket_exact_hit_on_an_unusable_sample_has_no_value() -> None:
    t_src = np.array([0, 10, 20, 30], dtype=np.int64)
    usable = np.array([True, False, True, True])
    step_ok = np.array([False, False, True])
    br = bracket(t_src, np.array([0, 5, 10, 20, 25, 30], dtype=np.int64), step_ok, usable)
    np.testing.assert_array_equal(br.valid, [True, False, False, True, True, True])


# ------------------------------------------------------------------- differentiation

@pytest.mark.parametrize(("window", "order"), [(13, 2), (9, 3), (5, 1)])
def test_savgol_matches_scipy_on_uniform_stamps(window: int, order: int) -> None:
    t = uniform_stamps(125, 1.5)  # exactly 8 ms steps
    x = np.random.default_rng(0).normal(size=(t.size, 2)).cumsum(axis=0)
    ours, valid = savgol_derivatives(t, x, np.ones(t.size - 1, bool), window, order)
    assert np.all(valid)
    ref = signal.savgol_filter(x, window, order, deriv=1, delta=1 / 125, axis=0, mode="interp")
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)


def test_savgol_is_exact_for_quadratics_on_irregular_stamps() -> None:
    rng = np.random.default_rng(5)
    t = uniform_stamps(120, 2.0) + rng.integers(-1_000_000, 1_000_000, 241)
    t = np.delete(t, [50, 51, 120])  # dropped frames inside the run
    s = (t - T0) / NS
    x = np.stack([3.0 * s**2 - s + 2.0, -0.5 * s**2 + 4.0 * s], axis=1)
    dx = np.stack([6.0 * s - 1.0, -s + 4.0], axis=1)
    deriv, valid = savgol_derivatives(t, x, np.ones(t.size - 1, bool), 13, 2)
    assert np.all(valid)
    np.testing.assert_allclose(deriv, dx, atol=1e-7)


def test_pose_velocities_match_analytic_motion() -> None:
    t = uniform_stamps(120, 4.0)
    stream, _ = clean_pose_stream(pose_stream(t), "repair", "x")
    opts = SyncOptions()
    v, omega, valid = pose_velocities(stream, opts)
    assert np.all(valid)
    s = (t - T0) / NS
    interior = slice(7, -7)  # full symmetric windows (13 samples at 120 Hz)
    # The symmetric SG slope errs by f3 dt^2 sum(k^4) / (6 sum(k^2)) (k = -6..6, f3 the
    # third derivative) plus higher orders: allow 1.2 x that bound with max|f3|.
    k = np.arange(-6, 7)
    c = (1 / 120) ** 2 * np.sum(k**4) / (6 * np.sum(k**2))
    third_x = 0.3 * 1.1**3  # max |x3|; y3 is smaller
    np.testing.assert_allclose(v[interior], motion_velocity(s)[interior], rtol=0,
                               atol=1.2 * c * third_x)
    # Rotation: |a3| <= 0.8 pi^3, |b3| <= 0.5 (0.6 pi)^3, plus cross terms: 1e-2 rad/s.
    assert c * (0.8 * np.pi**3 + 0.5 * (0.6 * np.pi) ** 3) < 1e-2
    np.testing.assert_allclose(omega[interior], motion_omega(s)[interior], rtol=0, atol=1e-2)
    rel = np.linalg.norm(omega - motion_omega(s), axis=1).max() / np.linalg.norm(
        motion_omega(s), axis=1).max()
    assert rel < 0.03  # edges too (one-sided windows)


def test_velocities_never_mix_runs_and_short_runs_are_excluded() -> None:
    # Slope +1 m/s before a 0.2 s gap, -1 m/s after it: any window crossing the gap
    # would blur the derivative near it. A 5-sample run is shorter than the window.
    first = uniform_stamps(100, 1.0)
    second = uniform_stamps(100, 1.0, 1_200_000_000)
    third = uniform_stamps(100, 0.04, 2_500_000_000)
    t = np.concatenate([first, second, third])
    s = (t - T0) / NS
    x = np.where(s < 1.1, s, 3.0 - s)
    pos = np.stack([x, 0 * x, 0 * x], axis=1)
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (t.size, 1))
    stream = PoseStream("/p", t, pos, quat)
    opts = SyncOptions(max_gap_s=0.05, velocity_window_s=0.1)
    assert savgol_window(t, 0.1, 2) == 11
    v, omega, valid = pose_velocities(stream, opts)
    n1, n2 = first.size, second.size
    assert valid[: n1 + n2].all() and not valid[n1 + n2:].any()
    assert third.size == 5
    np.testing.assert_allclose(v[:n1, 0], 1.0, atol=1e-9)
    np.testing.assert_allclose(v[n1:n1 + n2, 0], -1.0, atol=1e-9)
    np.testing.assert_allclose(omega[valid], 0.0, atol=1e-12)


# ------------------------------------------------------------------------- low-pass

def test_lowpass_keeps_slow_signal_and_removes_fast_one_per_run() -> None:
    t = np.concatenate([uniform_stamps(1000, 2.0), uniform_stamps(1000, 2.0, 2_500_000_000)])
    s = (t - T0) / NS
    slow = np.sin(2 * np.pi * 1.0 * s)
    fast = 0.5 * np.sin(2 * np.pi * 200.0 * s)
    ok = steps_within(t, 50_000_000)
    out, applied = lowpass_runs(t, np.stack([slow + fast], axis=1), ok, 48.0)
    assert applied
    interior = np.abs(s - 1.0) < 0.8  # inside the first run, away from its ends
    interior |= np.abs(s - 3.5) < 0.8
    np.testing.assert_allclose(out[interior, 0], slow[interior], atol=2e-3)
    # A cutoff above 0.45 x the rate: nothing to filter.
    out, applied = lowpass_runs(t, slow[:, None], ok, 480.0)
    assert not applied
    np.testing.assert_array_equal(out[:, 0], slow)


def test_filtfilt_rows_is_sosfiltfilt_of_each_run_and_each_row_alone() -> None:
    sos = lowpass_sos(1000.0, 48.0)
    assert sos is not None and lowpass_sos(1000.0, 450.0) is None and lowpass_sos(None, 5.0) is None
    x = np.random.default_rng(5).normal(size=(4, 900))
    ok = np.ones(899, dtype=bool)
    ok[[99, 100, 600]] = False  # runs [0, 100), [100], [101, 601), [601, 900): one of 1 sample
    got = filtfilt_rows(sos, x, ok)
    want = x.copy()
    for a, b in ((0, 100), (101, 601), (601, 900)):
        want[:, a:b] = signal.sosfiltfilt(sos, x[:, a:b], axis=-1, padlen=min(15, b - a - 1))
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(filtfilt_rows(sos, x[2:3], ok), want[2:3])  # rows apart
    y = x.copy()
    assert filtfilt_rows(sos, y, ok, in_place=True) is y
    np.testing.assert_array_equal(y, want)


def test_sync_options_validate_fields() -> None:
    with pytest.raises(ValueError, match="max_gap_s"):
        SyncOptions(max_gap_s=0)
    with pytest.raises(ValueError, match="stamps"):
        SyncOptions(stamps="sort")
    with pytest.raises(ValueError, match="wrench_lowpass_hz"):
        SyncOptions(wrench_lowpass_hz=-1.0)
    with pytest.raises(ValueError, match="velocity_polyorder"):
        SyncOptions(velocity_polyorder=0)
