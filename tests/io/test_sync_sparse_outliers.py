"""Real-data robustness of the loader: slow and irregular pose streams, pose outliers,
invalid messages, and the summary that says why samples were excluded.

Streams are closed-form motions (scipy's Rotation, independent of cgi_infer.core); the
recordings are real files written by the project's writers and read back with
:func:`cgi_infer.io.loading.load_recording` and a kinematics-only tool config.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import signal
from scipy.spatial.transform import Rotation

from cgi_infer.core.segment import _blocks
from cgi_infer.io.config import ToolConfig, config_from_mapping
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.loading import LoadedRecording, load_recording, samples_from_streams
from cgi_infer.io.streams import PoseStream, RecordingStreams, TopicInfo, WrenchStream
from cgi_infer.io.sync import (
    GAP_FACTOR,
    SyncOptions,
    clean_pose_stream,
    gap_ns,
    pose_velocities,
    savgol_derivatives,
    savgol_window,
    steps_within,
)
from cgi_infer.io.writers import write_mcap_ros2, write_ros1_bag
from tests.io.test_frames import tongs_demo

NS = 1_000_000_000
T0 = 1_700_000_000 * NS
TOPIC = "/obj"


def config(**sync: Any) -> ToolConfig:
    """A kinematics-only tool config with ``sync`` options."""
    data: dict[str, Any] = {"tool": "x", "object_pose_topic": TOPIC, "sensors": []}
    if sync:
        data["sync"] = sync
    return config_from_mapping(data, "test")


def jittered_stamps(rate_hz: float, duration_s: float, jitter: float, seed: int) -> np.ndarray:
    """Stamps at ``rate_hz``, each moved by up to ``jitter`` x the step (uniform)."""
    rng = np.random.default_rng(seed)
    k = np.arange(round(rate_hz * duration_s) + 1, dtype=np.float64)
    k += rng.uniform(-jitter, jitter, k.size)
    return T0 + np.round(k * NS / rate_hz).astype(np.int64)


def load(tmp_path: Path, stream: PoseStream, cfg: ToolConfig, name: str = "take.mcap"
         ) -> LoadedRecording:
    path = tmp_path / name
    (write_ros1_bag if name.endswith(".bag") else write_mcap_ros2)(path, [stream], [])
    return load_recording(path, cfg)


# ------------------------------------------------------------------ smooth slow motion
# Position: sinusoids. Orientation: a rotation about the fixed axis AXIS by the angle
# theta(s) = A_TH sin(W_TH s) + B_TH s. Slow enough for a 2 Hz tracker (periods >= 9 s).

AMP = np.array([0.2, 0.15, 0.1])
OMEGA = np.array([0.5, 0.7, 0.3])
PHASE = np.array([0.0, np.pi / 2, 1.0])
AXIS = np.array([1.0, -2.0, 2.0]) / 3.0
A_TH, W_TH, B_TH = 0.8, 0.6, 0.2


def slow_pose(t_ns: np.ndarray) -> PoseStream:
    s = (t_ns - T0) / NS
    position = AMP * np.sin(OMEGA * s[:, None] + PHASE)
    theta = A_TH * np.sin(W_TH * s) + B_TH * s
    quat = Rotation.from_rotvec(theta[:, None] * AXIS).as_quat()
    return PoseStream(TOPIC, t_ns.astype(np.int64), position, quat, frame_id="world")


def slow_velocity(t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = (t_ns - T0) / NS
    v = AMP * OMEGA * np.cos(OMEGA * s[:, None] + PHASE)
    theta_dot = A_TH * W_TH * np.cos(W_TH * s) + B_TH
    return v, theta_dot[:, None] * AXIS


def _phi_derivatives(s: np.ndarray) -> tuple[np.ndarray, ...]:
    """phi = theta / 2 of :func:`slow_pose` and its first three derivatives at ``s``."""
    phi = (A_TH * np.sin(W_TH * s) + B_TH * s) / 2
    d1 = (A_TH * W_TH * np.cos(W_TH * s) + B_TH) / 2
    d2 = -A_TH * W_TH**2 * np.sin(W_TH * s) / 2
    d3 = -A_TH * W_TH**3 * np.cos(W_TH * s) / 2
    return phi, d1, d2, d3


def velocity_error_bounds(t_ns: np.ndarray, opts: SyncOptions) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample bounds of the velocity and angular-velocity errors of :func:`slow_pose`.

    The derivative at sample i is ``sum_j W_ij f(t_j)`` with weights that reproduce
    polynomials up to degree 2 exactly (the local quadratic least-squares fit on the true
    stamps). Taylor's theorem with the Lagrange remainder then bounds the error by
    ``M3 / 6 * sum_j |W_ij| |t_j - t_i|^3`` (M3 = max |f'''|), for any stamps: jittered,
    sparse, one-sided at the run ends. The weights are the implementation's own (its
    derivatives of the unit vectors), but a wrong fit (uniform stamps assumed, a window
    across a gap) breaks the exactness on quadratics and the bound with it.

    Positions: M3 = AMP * OMEGA^3 per coordinate. Orientation: q = (AXIS sin(phi), cos phi)
    with phi = theta / 2, whose third derivatives are evaluated in closed form on a dense
    grid (their maxima per component), and |omega error| = |2 E(q) dq_error| <= 2
    |dq_error| (the rows of E(q) are orthonormal for a unit q).
    """
    step_ok = steps_within(t_ns, gap_ns(t_ns, opts))
    window = savgol_window(t_ns, opts.velocity_window_s, opts.velocity_polyorder)
    weights, _ = savgol_derivatives(t_ns, np.eye(t_ns.size), step_ok, window,
                                    opts.velocity_polyorder)
    tau = np.abs(t_ns[None, :] - t_ns[:, None]) / NS
    spread = np.sum(np.abs(weights) * tau**3, axis=1) / 6.0  # (n,)
    m3_position = np.linalg.norm(AMP * OMEGA**3)
    grid = np.linspace((t_ns[0] - T0) / NS, (t_ns[-1] - T0) / NS, 20001)
    phi, d1, d2, d3 = _phi_derivatives(grid)
    third_sin = -np.cos(phi) * d1**3 - 3 * np.sin(phi) * d1 * d2 + np.cos(phi) * d3
    third_cos = np.sin(phi) * d1**3 - 3 * np.cos(phi) * d1 * d2 - np.sin(phi) * d3
    m3_quat = np.hypot(np.linalg.norm(AXIS) * np.abs(third_sin).max(), np.abs(third_cos).max())
    return m3_position * spread, 2.0 * 1.001 * m3_quat * spread  # 0.1 %: the grid's maxima


@pytest.mark.parametrize("rate_hz", [2.0, 10.0, 30.0])
def test_velocities_are_right_on_jittered_stamps(rate_hz: float) -> None:
    t = jittered_stamps(rate_hz, 30.0, 0.3, seed=int(rate_hz))
    opts = SyncOptions()
    stream, _ = clean_pose_stream(slow_pose(t), "repair", "x", opts)
    assert len(stream) == t.size  # a smooth motion has no outliers
    v, omega, valid = pose_velocities(stream, opts)
    assert np.all(valid)
    v_true, omega_true = slow_velocity(t)
    bound_v, bound_w = velocity_error_bounds(t, opts)
    err_v = np.linalg.norm(v - v_true, axis=1)
    err_w = np.linalg.norm(omega - omega_true, axis=1)
    assert np.all(err_v <= bound_v + 1e-9) and np.all(err_w <= bound_w + 1e-9)
    # The bounds are tight enough to mean something. With full (centred) windows: 8 % of
    # the peak speed at 2 Hz, where the 5-sample window spans 2 s of a motion with 9 s
    # periods (the quadratic fit's own bias, ~(omega h)^2 sum k^4 / (6 sum k^2) = 7 %),
    # 0.4 % at 10 Hz and 0.05 % at 30 Hz (the bias falls as h^2); the one-sided windows at
    # the two ends of the recording are allowed ten times that.
    # The angular velocity, with its faster 0.6 rad/s term and a cruder bound: 1.5 x that.
    share = {2.0: 0.08, 10.0: 0.004, 30.0: 0.0005}[rate_hz]
    half = savgol_window(t, opts.velocity_window_s, opts.velocity_polyorder) // 2
    inner = slice(half, -half)
    for bound, truth, factor in ((bound_v, v_true, 1.0), (bound_w, omega_true, 1.5)):
        peak = factor * share * np.linalg.norm(truth, axis=1).max()
        assert bound[inner].max() < peak and bound.max() < 10 * peak
    # Ignoring the jitter (Savitzky-Golay on a uniform grid) breaks the bound.
    step = float(np.median(np.diff(t))) / NS
    window = savgol_window(t, opts.velocity_window_s, opts.velocity_polyorder)
    naive = signal.savgol_filter(stream.position, window, 2, deriv=1, delta=step, axis=0)
    assert np.any(np.linalg.norm(naive - v_true, axis=1) > bound_v)


def test_window_has_at_least_polyorder_plus_two_samples() -> None:
    t = jittered_stamps(2.0, 30.0, 0.0, seed=0)
    assert savgol_window(t, 0.1, 2) == 5  # 2 Hz: 5 samples (2 s), not an exact fit of 3
    assert savgol_window(t, 0.1, 1) == 3
    assert savgol_window(t, 0.1, 3) == 5
    assert savgol_window(jittered_stamps(120.0, 1.0, 0.0, 0), 0.1, 2) == 13  # unchanged


# ------------------------------------------------------------------------- sparse rates

def test_27hz_with_90ms_steps_has_no_gaps_and_an_absolute_max_gap_loses_samples(
    tmp_path: Path,
) -> None:
    # A ROS 1 bag at 27 Hz where 10 % of the steps are 90 ms (2.4 periods).
    rng = np.random.default_rng(27)
    n = 541
    steps = np.full(n - 1, round(NS / 27))
    long_steps = rng.choice(n - 1, size=(n - 1) // 10, replace=False)
    steps[long_steps] = 90_000_000
    t = T0 + np.concatenate([[0], np.cumsum(steps)])
    stream = slow_pose(t)
    loaded = load(tmp_path, stream, config(), "take.bag")
    summary = loaded.summary
    assert summary.n_samples == summary.n_valid == n and summary.n_excluded == 0
    info = summary.topics[TOPIC]
    assert info["gaps"] == 0 and info["outliers"] == 0
    assert info["gap_s"] == pytest.approx(GAP_FACTOR / 27, abs=1e-6)
    np.testing.assert_array_equal(loaded.samples.t_ns, t)
    assert all(c == 0 for c in summary.excluded_reasons.values())

    # The old absolute 50 ms threshold, as an override: every 90 ms step is a gap and the
    # samples in runs shorter than the 5-sample velocity window are lost.
    forced = load(tmp_path, stream, config(max_gap_s=0.05), "forced.bag").summary
    assert forced.topics[TOPIC]["gaps"] == long_steps.size
    breaks = np.flatnonzero(steps > 50_000_000) + 1
    lengths = np.diff(np.concatenate([[0], breaks, [n]]))
    lost = int(lengths[lengths < 5].sum())
    assert lost > 0.03 * n
    assert forced.n_excluded == forced.excluded_reasons["gap"] == lost
    assert any(w.startswith(f"{lost} of {n} samples excluded") and "over the gap threshold "
               "of 0.05 s" in w for w in forced.warnings)


def test_2hz_stream_is_usable_with_right_velocities(tmp_path: Path) -> None:
    t = jittered_stamps(2.0, 30.0, 0.1, seed=2)
    assert t.size == 61
    loaded = load(tmp_path, slow_pose(t), config())
    summary = loaded.summary
    assert summary.n_valid == summary.n_samples == 61  # was 0 with a 50 ms max gap
    assert summary.topics[TOPIC]["gap_s"] == pytest.approx(2.0, rel=0.05)
    v_true, omega_true = slow_velocity(t)
    bound_v, bound_w = velocity_error_bounds(t, SyncOptions())  # see there for the bound
    s = loaded.samples
    assert np.all(np.linalg.norm(s.velocity - v_true, axis=1) <= bound_v + 1e-9)
    assert np.all(np.linalg.norm(s.angular_velocity - omega_true, axis=1) <= bound_w + 1e-9)
    # The segmentation's blocks follow the stream's rate too: one block, not 61.
    lo, hi = _blocks(s.t_ns, 0.1)
    assert np.all(lo == 0) and np.all(hi == 61)
    holed = np.concatenate([s.t_ns[:30], s.t_ns[30:] + 5 * NS])  # a 5 s hole still splits
    lo, _ = _blocks(holed, 0.1)
    assert set(lo.tolist()) == {0, 30}


# ------------------------------------------------------------------------ pose outliers

def smooth_track(t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A hand-held motion: up to ~0.3 m/s and ~1 rad/s, positions (n, 3), quats (n, 4)."""
    s = (t_ns - T0) / NS
    position = np.stack([0.25 * np.sin(0.9 * s), 0.15 * np.cos(1.3 * s),
                         0.5 + 0.05 * np.sin(2.1 * s)], axis=1)
    axis = np.array([0.2, 0.4, 1.0]) / np.linalg.norm([0.2, 0.4, 1.0])
    rot = (Rotation.from_rotvec((1.2 * np.sin(0.8 * s))[:, None] * axis)
           * Rotation.from_rotvec((0.3 * np.sin(0.5 * s))[:, None] * np.array([1.0, 0, 0])))
    return position, rot.as_quat()


def inject_outliers(rng: np.random.Generator, position: np.ndarray, quat: np.ndarray,
                    fraction: float = 0.03) -> np.ndarray:
    """Corrupt ``fraction`` of the frames in place: single and double bad frames, each a
    position jump of 0.05-0.5 m or an orientation flip of 10-45 degrees (random
    directions), events at least 3 clean frames apart. Returns the (n,) bad mask."""
    n = position.shape[0]
    bad = np.zeros(n, dtype=bool)
    while bad.sum() < round(fraction * n):
        length = 1 + int(rng.random() < 0.5)
        i = int(rng.integers(3, n - 5))
        if bad[i - 3:i + length + 3].any():
            continue
        for j in range(i, i + length):
            bad[j] = True
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            if rng.random() < 0.5:
                position[j] += rng.uniform(0.05, 0.5) * direction
            else:
                flip = Rotation.from_rotvec(np.deg2rad(rng.uniform(10.0, 45.0)) * direction)
                quat[j] = (flip * Rotation.from_quat(quat[j])).as_quat()
    return bad


def noisy(rng: np.random.Generator, position: np.ndarray, quat: np.ndarray, sigma_m: float,
          sigma_deg: float) -> tuple[np.ndarray, np.ndarray]:
    n = position.shape[0]
    turn = Rotation.from_rotvec(np.deg2rad(sigma_deg) * rng.normal(size=(n, 3)))
    return (position + sigma_m * rng.normal(size=position.shape),
            (turn * Rotation.from_quat(quat)).as_quat())


def test_injected_outliers_are_caught_counted_and_warned(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    t = jittered_stamps(30.0, 30.0, 0.2, seed=11)
    position, quat = noisy(rng, *smooth_track(t), sigma_m=0.002, sigma_deg=0.2)
    bad = inject_outliers(rng, position, quat)
    assert bad.sum() == 27 and 0 < np.count_nonzero(bad[1:] & bad[:-1]) < 27  # doubles too
    stream = PoseStream(TOPIC, t, position, quat)
    loaded = load(tmp_path, stream, config())
    summary = loaded.summary
    dropped = ~np.isin(t, loaded.samples.t_ns)
    assert np.count_nonzero(dropped & bad) >= 0.95 * bad.sum()
    assert np.count_nonzero(dropped & ~bad) <= 0.005 * np.count_nonzero(~bad)
    count = int(dropped.sum())
    assert summary.topics[TOPIC]["outliers"] == count == summary.excluded_reasons["outlier"]
    assert summary.n_samples == summary.n_valid == t.size - count  # nothing else lost
    (warning,) = [w for w in summary.warnings if "outlier" in w]
    assert warning.startswith(f"{TOPIC}: {count} pose outliers dropped")
    # Switched off: every frame is kept.
    kept = load(tmp_path, stream, config(pose_outliers=False), "off.mcap").summary
    assert kept.topics[TOPIC]["outliers"] == 0 and kept.n_valid == t.size
    assert not any("outlier" in w for w in kept.warnings)


def _circle(s: np.ndarray) -> tuple[np.ndarray, Rotation]:
    # 2 m/s on a 0.2 m circle (20 m/s^2), spinning at 10 rad/s about a tilted axis.
    pos = np.stack([0.2 * np.cos(10 * s), 0.2 * np.sin(10 * s), 0.05 * np.sin(3 * s)], axis=1)
    return pos, Rotation.from_rotvec((10 * s)[:, None] * np.array([0.0, 0.6, 0.8]))


def _shake(s: np.ndarray) -> tuple[np.ndarray, Rotation]:
    # Back and forth at 3.2 Hz: 2 m/s through the middle, 40 m/s^2 at the reversals;
    # twisting +-0.5 rad (10 rad/s peak) about z.
    f = 2.0 / (2 * np.pi * 0.1)
    pos = np.stack([0.1 * np.sin(2 * np.pi * f * s), 0 * s, 0 * s], axis=1)
    twist = (0.5 * np.sin(2 * np.pi * f * s))[:, None] * np.array([0.0, 0.0, 1.0])
    return pos, Rotation.from_rotvec(twist)


def _tumble(s: np.ndarray) -> tuple[np.ndarray, Rotation]:
    # 10 rad/s about a slowly turning axis while moving at 2 m/s on a 1 m circle.
    axis = np.stack([np.sin(0.5 * s), np.cos(0.5 * s), 0.3 + 0 * s], axis=1)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    pos = np.stack([np.sin(2 * s), np.cos(2 * s), 0 * s], axis=1)
    return pos, Rotation.from_rotvec((10 * s)[:, None] * axis)


@pytest.mark.parametrize("motion", [_circle, _shake, _tumble])
def test_fast_smooth_motion_has_no_outliers(motion: Any) -> None:
    rng = np.random.default_rng(5)
    t = jittered_stamps(30.0, 20.0, 0.2, seed=5)
    pos, rot = motion((t - T0) / NS)
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=1) / (np.diff(t) / NS)
    assert 1.6 < speed.max() < 2.4  # up to about 2 m/s
    position, quat = noisy(rng, pos, rot.as_quat(), sigma_m=0.001, sigma_deg=0.1)
    cleaned, info = clean_pose_stream(PoseStream(TOPIC, t, position, quat), "repair", "x")
    assert info.outliers == 0 and len(cleaned) == t.size
    assert info.warnings(TOPIC) == []


# --------------------------------------------------------------------- invalid messages

def test_zero_and_nan_quaternions_in_a_real_mcap_are_dropped(tmp_path: Path) -> None:
    t = jittered_stamps(30.0, 10.0, 0.0, seed=0)
    ref = slow_pose(t)
    quat, position = ref.quat_xyzw.copy(), ref.position.copy()
    quat[[40, 41, 200]] = 0.0
    quat[120, 2] = np.nan
    position[250, 0] = np.nan
    loaded = load(tmp_path, PoseStream(TOPIC, t, position, quat), config())
    summary = loaded.summary
    info = summary.topics[TOPIC]
    assert info["invalid"] == 5 == summary.excluded_reasons["invalid"]
    assert info["count"] == t.size and summary.n_samples == summary.n_valid == t.size - 5
    np.testing.assert_array_equal(loaded.samples.t_ns, np.delete(t, [40, 41, 120, 200, 250]))
    (warning,) = [w for w in summary.warnings if "invalid" in w]
    assert warning.startswith(f"{TOPIC}: 5 invalid messages dropped (")
    assert "3 zero-length quaternion" in warning and "1 non-finite orientation" in warning
    assert f"the first is message 40 (t = {t[40] // NS}.{t[40] % NS:09d} s)" in warning
    # The rest is used as usual: velocities across the dropped frames are right.
    v_true, _ = slow_velocity(loaded.samples.t_ns)
    np.testing.assert_allclose(loaded.samples.velocity, v_true, atol=1e-3)


def test_a_pose_stream_of_only_bad_messages_is_a_one_line_error(tmp_path: Path) -> None:
    t = jittered_stamps(30.0, 1.0, 0.0, seed=0)
    ref = slow_pose(t)
    quat = np.zeros_like(ref.quat_xyzw)
    quat[::2, 0] = np.nan
    path = tmp_path / "bad.mcap"
    write_mcap_ros2(path, [PoseStream(TOPIC, t, ref.position, quat)], [])
    with pytest.raises(RecordingError) as err:
        load_recording(path, config())
    msg = str(err.value)
    assert msg.startswith(f"{path}: {TOPIC}: no valid pose message: all {t.size} are invalid")
    assert "\n" not in msg


def test_non_finite_wrenches_are_dropped_by_the_loader() -> None:
    cfg, streams = tongs_demo(duration_s=1.0)
    _, clean = samples_from_streams(streams, cfg)
    topic = "/ft/left/wrench"
    w = streams.wrenches[topic]
    force = w.force.copy()
    force[[100, 500]] = np.nan
    streams.wrenches[topic] = WrenchStream(topic, w.t_ns, force, w.torque, w.frame_id)
    samples, summary = samples_from_streams(streams, cfg)
    assert summary.topics[topic]["invalid"] == 2
    assert any(s.startswith(f"{topic}: 2 invalid messages dropped (2 non-finite force)")
               for s in summary.warnings)
    assert summary.n_valid == clean.n_valid and np.all(np.isfinite(samples.force))
    streams.wrenches[topic] = WrenchStream(topic, w.t_ns, force * np.nan, w.torque)
    with pytest.raises(RecordingError, match=f"{topic}: no valid wrench message"):
        samples_from_streams(streams, cfg)


# ------------------------------------------------------------------------------ why few

def _streams(t: np.ndarray) -> RecordingStreams:
    pose = slow_pose(t)
    return RecordingStreams("k.mcap", "mcap", {TOPIC: TopicInfo(TOPIC, "x", len(pose))},
                            poses={TOPIC: pose})


def test_why_few_names_the_gap_rule_and_the_setting() -> None:
    # 30 Hz with a 1 s step in the middle, max_gap_s forced below the 33 ms step.
    t = np.concatenate([jittered_stamps(30.0, 2.0, 0.0, 0),
                        jittered_stamps(30.0, 2.0, 0.0, 0) + 3 * NS])
    _, summary = samples_from_streams(_streams(t), config(max_gap_s=0.02))
    assert summary.n_valid == 0 and summary.excluded_reasons["gap"] == t.size
    why = summary.why_few()
    assert why.startswith(f"{TOPIC}: 0 of {t.size} samples are valid: {t.size} fell in runs "
                          "shorter than the 5-sample")
    assert "steps over the gap threshold of 0.02 s" in why
    assert "set sync.max_gap_s to 0.04 to keep runs split by 0.033 s steps" in why
    assert "\n" not in why and why.endswith(".")
    # The default (relative) rule keeps both halves; the 1 s step is still a gap.
    _, relaxed = samples_from_streams(_streams(t), config())
    assert relaxed.n_valid == t.size and relaxed.topics[TOPIC]["gaps"] == 1

    # Runs too short on either side of the 1 s step, under the default rule.
    short = np.concatenate([t[57:61], t[61:65]])
    assert short[4] - short[3] == NS
    _, summary = samples_from_streams(_streams(short), config())
    why = summary.why_few()
    assert summary.n_valid == 0 and summary.excluded_reasons["gap"] == 8
    assert "set sync.max_gap_s to 1.2 to keep runs split by 1 s steps" in why
    assert "4 x the median step" in why


def test_why_few_names_outliers_invalid_and_short_streams() -> None:
    t = jittered_stamps(30.0, 0.1, 0.0, 0)  # 4 samples: shorter than one window
    _, summary = samples_from_streams(_streams(t), config())
    assert summary.excluded_reasons["short_run"] == 4
    assert "are in a stream shorter than the 5-sample" in summary.why_few()
    longer = jittered_stamps(30.0, 10.0, 0.0, 0)
    pose = slow_pose(longer)
    position = pose.position.copy()
    position[100] += 0.3  # one jump
    quat = pose.quat_xyzw.copy()
    quat[200] = 0.0  # one invalid message
    streams = _streams(longer)
    streams.poses[TOPIC] = replace(pose, position=position, quat_xyzw=quat)
    _, summary = samples_from_streams(streams, config())
    assert summary.excluded_reasons["outlier"] == 1 and summary.excluded_reasons["invalid"] == 1
    why = summary.why_few()
    assert "1 object-pose samples were dropped as pose outliers" in why
    assert "sync.pose_outliers: false" in why and "1 object-pose messages were invalid" in why
    assert summary.to_dict()["excluded_reasons"] == summary.excluded_reasons
