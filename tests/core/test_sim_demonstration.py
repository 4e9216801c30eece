"""Multi-interaction demonstration simulator: sensor streams, truth, timeline, config."""

from __future__ import annotations

import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from cgi_infer.core.errors import CoreError
from cgi_infer.core.sim import NoiseModel, SimulationOptions, simulate_session
from cgi_infer.core.sim.demonstration import SimulatedDemonstration, simulate_demonstration
from cgi_infer.io.demonstrations import demonstration_streams, write_demonstration

TYPES = ["axial_rotation", "prismatic", "planar", "point_on_plane", "fixed_point",
         "concentric_cylinder"]
QUIET = SimulationOptions(noise=NoiseModel.none())


def _demo(tool: str, seed: int, *, gentle: bool = False, noise: bool = False,
          ft_rate_hz: float = 240.0, n: int = 3) -> SimulatedDemonstration:
    rng = np.random.default_rng(seed)
    kinds = [TYPES[(seed + 2 * k) % len(TYPES)] for k in range(n)]
    opts = SimulationOptions() if noise else QUIET
    return simulate_demonstration(kinds, rng, tool=tool, options=opts, ft_rate_hz=ft_rate_hz,
                                  gentle=gentle)


def _object_wrench_from_sensors(demo: SimulatedDemonstration, mocap_index: np.ndarray,
                                ft_index: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
    """Independent re-implementation: message -> wrench on the object about its origin (world).

    Uses scipy rotations (not the project's) and the noise-free bodies of a noise-free
    demonstration. Returns the summed force, moment and per-sensor world forces.
    """
    r_obj = demo.object_position[mocap_index]
    rot_obj = Rotation.from_quat(demo.object_quat_xyzw[mocap_index])
    total_f = np.zeros((mocap_index.size, 3))
    total_n = np.zeros((mocap_index.size, 3))
    per_sensor = {}
    for s in demo.sensors:
        if s.body == "object":
            r_b, rot_b = r_obj, rot_obj
        else:
            _topic, t_b, pos_b, quat_b = demo.bodies[s.body]
            np.testing.assert_array_equal(t_b, demo.t_ns)
            r_b, rot_b = pos_b[mocap_index], Rotation.from_quat(quat_b[mocap_index])
        rot_s = rot_b * Rotation.from_quat(s.mount_quat_xyzw)
        origin = r_b + rot_b.apply(s.mount_translation)
        np.testing.assert_array_equal(s.t_ns[ft_index], demo.t_ns[mocap_index])
        f_w = s.wrench_sign * rot_s.apply(s.force[ft_index])
        n_w = s.wrench_sign * rot_s.apply(s.torque[ft_index])
        total_f += f_w
        total_n += n_w + np.cross(origin - r_obj, f_w)
        per_sensor[s.name] = f_w
    return total_f, total_n, per_sensor


@pytest.mark.parametrize("tool", ["instrumented_tongs", "constraint_sabre"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_summed_sensor_wrench_is_the_object_wrench(tool: str, seed: int) -> None:
    demo = _demo(tool, seed)
    idx = np.arange(len(demo.truth))
    # 240 Hz F/T against 120 Hz mocap: every second F/T stamp is a mocap stamp.
    f, n, _ = _object_wrench_from_sensors(demo, idx, 2 * idx)
    scale = 1.0 + np.abs(demo.truth.force).max()
    np.testing.assert_allclose(f, demo.truth.force, atol=1e-9 * scale)
    np.testing.assert_allclose(n, demo.truth.moment, atol=1e-9 * scale)


def test_ft_stream_interpolates_between_mocap_stamps() -> None:
    demo = _demo("constraint_sabre", 3, ft_rate_hz=1000.0)
    (s,) = demo.sensors
    assert s.t_ns[0] == demo.t_ns[0]
    assert np.all(np.diff(s.t_ns) > 0) and s.t_ns[-1] <= demo.t_ns[-1]
    np.testing.assert_allclose(np.median(np.diff(s.t_ns)), 1e6, atol=1)
    # Wrench (world, about the sensor) vs. the truth wrench interpolated in time.
    t = demo.t_ns.astype(float)
    ft_t = s.t_ns.astype(float)
    rot_s = Rotation.from_quat(demo.object_quat_xyzw)
    f_truth_sensor = -rot_s.inv().apply(demo.truth.force)  # the wrench_sign -1 message
    for k in range(3):
        expect = np.interp(ft_t, t, f_truth_sensor[:, k])
        assert np.max(np.abs(expect - s.force[:, k])) < 0.02 + 0.01 * np.abs(expect).max()


def test_tongs_pinch_is_large_and_cancels() -> None:
    demo = _demo("instrumented_tongs", 4)
    grasp = demo.pinch > 0
    assert grasp.any() and np.all(demo.pinch[grasp] >= 5.0) and np.all(demo.pinch <= 20.0)
    idx = np.flatnonzero(grasp)
    f, _, per = _object_wrench_from_sensors(demo, idx, 2 * idx)
    left = demo.bodies["tongs_left"][2][idx]
    right = demo.bodies["tongs_right"][2][idx]
    u = (left - right) / np.linalg.norm(left - right, axis=1, keepdims=True)
    squeeze_left = -np.einsum("ij,ij->i", per["left"], u)  # left arm pushes towards right
    squeeze_right = np.einsum("ij,ij->i", per["right"], u)
    bound = demo.pinch[idx] - np.linalg.norm(demo.truth.force[idx], axis=1) - 1e-9
    assert np.all(squeeze_left >= bound) and np.all(squeeze_right >= bound)
    assert np.median(squeeze_left) > 4.0
    # ... yet the sum carries no pinch at all.
    np.testing.assert_allclose(f, demo.truth.force[idx], atol=1e-9)


def test_tongs_arms_grip_rigidly_and_open_when_idle() -> None:
    demo = _demo("instrumented_tongs", 5)
    r = demo.object_position
    rot = Rotation.from_quat(demo.object_quat_xyzw)
    grasp = demo.pinch > 0
    width = np.linalg.norm(demo.bodies["tongs_left"][2] - demo.bodies["tongs_right"][2], axis=1)
    for name, sign in (("tongs_left", 1.0), ("tongs_right", -1.0)):
        _topic, _t, pos, quat = demo.bodies[name]
        grip = rot.apply(np.array([0.0, sign * 0.03, 0.0]))
        np.testing.assert_allclose(pos[grasp], (r + grip)[grasp], atol=1e-12)
        rel = (rot[grasp].inv() * Rotation.from_quat(quat[grasp])).magnitude()
        assert np.max(rel) < 1e-9
    assert np.allclose(width[grasp], 0.06)
    assert width[~grasp].max() > 0.09  # opened
    # The idle sensors read nothing (noise-free run).
    for s in demo.sensors:
        idle_ft = ~grasp[np.arange(len(demo.truth))]
        assert np.all(s.force[: 2 * len(demo.truth) : 2][idle_ft] == 0.0)
    # Object at rest and without wrench while idle.
    assert np.all(demo.truth.force[~grasp] == 0.0)
    assert np.all(demo.truth.velocity[~grasp] == 0.0)


@pytest.mark.parametrize("tool", ["instrumented_tongs", "constraint_sabre"])
def test_poses_continuous_and_velocities_consistent(tool: str) -> None:
    demo = _demo(tool, 6)
    tr = demo.truth
    t = (tr.t_ns - tr.t_ns[0]) * 1e-9
    step = np.linalg.norm(np.diff(tr.position, axis=0), axis=1)
    assert step.max() < 0.02
    rot = Rotation.from_quat(tr.quat_xyzw)
    ang_step = (rot[:-1].inv() * rot[1:]).magnitude()
    assert ang_step.max() < np.deg2rad(3.0)
    # Central differences agree with the velocity fields everywhere, junctions included.
    v_fd = (tr.position[2:] - tr.position[:-2]) / (t[2:] - t[:-2])[:, None]
    assert np.max(np.abs(v_fd - tr.velocity[1:-1])) < 0.02
    w_fd = (rot[2:] * rot[:-2].inv()).as_rotvec() / (t[2:] - t[:-2])[:, None]
    assert np.max(np.abs(w_fd - tr.angular_velocity[1:-1])) < 0.05


@pytest.mark.parametrize("gentle", [False, True])
@pytest.mark.parametrize("tool", ["instrumented_tongs", "constraint_sabre"])
def test_segments_ordered_disjoint_and_typed(tool: str, gentle: bool) -> None:
    rng = np.random.default_rng(7)
    kinds = ["planar", "axial_rotation", "prismatic", "fixed_point"]
    demo = simulate_demonstration(kinds, rng, tool=tool, gentle=gentle)
    assert [s.constraint for s in demo.segments] == kinds
    starts = np.array([s.start_ns for s in demo.segments])
    ends = np.array([s.end_ns for s in demo.segments])
    assert np.all(ends > starts) and np.all(starts[1:] > ends[:-1])
    assert starts[0] > demo.t_ns[0] and ends[-1] < demo.t_ns[-1]
    dur = (ends - starts) * 1e-9
    if gentle:
        np.testing.assert_allclose(dur, 1.5, atol=2.0 / 120)
    else:
        assert np.all((dur > 3.0 - 0.02) & (dur < 6.0 + 0.02))
    for s in demo.segments:
        assert demo.t_ns[s.start_index] == s.start_ns and demo.t_ns[s.end_index - 1] == s.end_ns
        assert s.params  # documented names from the segment simulator
    n = len(demo.truth)
    assert demo.object_position.shape == (n, 3) and demo.object_quat_xyzw.shape == (n, 4)


def test_free_space_wrench_is_weight_plus_inertia() -> None:
    demo = _demo("constraint_sabre", 8)
    tr = demo.truth
    inside = np.zeros(len(tr), dtype=bool)
    for s in demo.segments:
        inside[s.start_index : s.end_index] = True
    free = np.flatnonzero(~inside)[1:-1]
    free = free[(free > 0) & (free < len(tr) - 1)]
    t = (tr.t_ns - tr.t_ns[0]) * 1e-9
    acc = (tr.velocity[free + 1] - tr.velocity[free - 1]) / (t[free + 1] - t[free - 1])[:, None]
    expect = demo.mass_kg * (acc - np.array([0.0, 0.0, -9.81]))
    # Up to the centre-of-mass acceleration terms (small for the slow transit).
    assert np.max(np.abs(tr.force[free] - expect)) < 0.05
    com_w = Rotation.from_quat(tr.quat_xyzw[free]).apply(demo.com_body)
    np.testing.assert_allclose(tr.moment[free], np.cross(com_w, tr.force[free]), atol=0.01)


def test_gentle_interactions_push_lightly() -> None:
    demo = _demo("instrumented_tongs", 9, gentle=True)
    w_support = demo.mass_kg * 9.81
    for s in demo.segments:
        f = demo.truth.force[s.start_index : s.end_index]
        extra = np.linalg.norm(f - np.array([0.0, 0.0, w_support]), axis=1)
        assert np.max(extra) < 1.0 + 0.1 * w_support


def test_ft_noise_is_white_and_scaled_to_the_rate() -> None:
    demo = _demo("instrumented_tongs", 10, noise=True, ft_rate_hz=1000.0)
    grasp_ft = np.interp(demo.sensors[0].t_ns, demo.t_ns, (demo.pinch > 0).astype(float)) > 0
    noise = NoiseModel()
    for s in demo.sensors:
        idle = s.force[~grasp_ft]
        expected = noise.force_n * np.sqrt(1000.0 / 60.0)
        assert 0.8 * expected < idle.std(axis=0).mean() < 1.2 * expected
        # white: neighbouring samples uncorrelated
        x = idle[:, 0] - idle[:, 0].mean()
        assert abs(np.dot(x[1:], x[:-1]) / np.dot(x, x)) < 0.1


def test_deterministic_and_options_respected() -> None:
    a = _demo("instrumented_tongs", 11, noise=True)
    b = _demo("instrumented_tongs", 11, noise=True)
    np.testing.assert_array_equal(a.object_position, b.object_position)
    np.testing.assert_array_equal(a.sensors[1].torque, b.sensors[1].torque)
    opts = replace(QUIET, rate_hz=100.0, start_ns=5_000_000_000)
    c = simulate_demonstration(["planar"], np.random.default_rng(1), options=opts)
    assert c.t_ns[0] == 5_000_000_000
    np.testing.assert_array_equal(np.diff(c.t_ns), 10_000_000)


def test_config_dict_matches_contract_schema() -> None:
    for tool, n_sensors in (("instrumented_tongs", 2), ("constraint_sabre", 1)):
        demo = _demo(tool, 12, n=1)
        cfg = demo.config_dict()
        assert yaml.safe_load(yaml.safe_dump(cfg)) == cfg  # plain YAML types only
        assert set(cfg) == {"tool", "object_pose_topic", "sensors", "thresholds"}
        assert cfg["tool"] == tool and cfg["object_pose_topic"] == demo.object_pose_topic
        assert len(cfg["sensors"]) == n_sensors
        for entry, sensor in zip(cfg["sensors"], demo.sensors, strict=True):
            assert set(entry) == {"name", "wrench_topic", "body_pose_topic", "mount",
                                  "wrench_sign"}
            assert set(entry["mount"]) == {"translation", "rotation"}
            assert len(entry["mount"]["translation"]) == 3
            assert len(entry["mount"]["rotation"]) == 4
            assert entry["wrench_sign"] in (1, -1)
            assert entry["wrench_topic"] == sensor.wrench_topic
            if sensor.body == "object":
                assert entry["body_pose_topic"] == "object"
            else:
                assert entry["body_pose_topic"] == demo.bodies[sensor.body][0]
        assert set(cfg["thresholds"]) == set(TYPES)
        for th in cfg["thresholds"].values():
            assert set(th) == {"position", "force", "moment"}
    tongs = _demo("instrumented_tongs", 0, n=1).config_dict()
    assert tongs["object_pose_topic"] == "/mocap/object/pose"
    left, right = tongs["sensors"]
    assert left["wrench_topic"] == "/ft/left/wrench"
    assert left["mount"] == {"translation": [0.0, 0.02, 0.15], "rotation": [0.0, 0.0, 0.0, 1.0]}
    assert right["mount"] == {"translation": [0.0, -0.02, 0.15],
                              "rotation": [1.0, 0.0, 0.0, 0.0]}
    sabre = _demo("constraint_sabre", 0, n=1).config_dict()
    assert sabre["object_pose_topic"] == "/mocap/sabre/pose"
    assert sabre["sensors"][0]["wrench_sign"] == -1
    assert sabre["sensors"][0]["mount"]["translation"] == [0.0, 0.0, 0.05]


def test_truth_entry_uses_contract_names() -> None:
    demo = _demo("constraint_sabre", 13, n=2)
    entry = demo.truth_entry("take.mcap", "take.yaml")
    assert set(entry) == {"file", "config", "tool", "segments"}
    for seg, truth in zip(entry["segments"], demo.segments, strict=True):
        assert set(seg) == {"start", "end", "type", "params"}
        assert seg["type"] == truth.constraint
        assert seg["start"] == pytest.approx(truth.start_ns * 1e-9)


def test_bad_arguments_raise_core_error() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(CoreError, match="tool"):
        simulate_demonstration(["planar"], rng, tool="spoon")
    with pytest.raises(CoreError, match="hinge"):
        simulate_demonstration(["hinge"], rng)
    with pytest.raises(CoreError):
        simulate_demonstration([], rng)


# ---------------------------------------------------------------------------------------
# free arms, untared bias and drift, no carry, inertia, dropouts, sessions

GYRATION_M = 0.04  # the simulator's isotropic radius of gyration (module doc)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` of the runs of True in a 1-d bool mask."""
    m = np.concatenate(([0], mask.astype(int), [0]))
    e = np.flatnonzero(np.diff(m))
    return [(int(a), int(b)) for a, b in zip(e[::2], e[1::2], strict=True)]


def _grip_poses(demo: SimulatedDemonstration, sign: float) -> tuple[np.ndarray, Rotation]:
    rot = Rotation.from_quat(demo.truth.quat_xyzw)
    return demo.truth.position + rot.apply(np.array([0.0, sign * 0.03, 0.0])), rot


def _open_ft(demo: SimulatedDemonstration, sensor_t_ns: np.ndarray) -> np.ndarray:
    """F/T samples whose neighbouring mocap samples are both open (not grasped)."""
    grasped = (demo.pinch > 0).astype(float)
    return np.interp(sensor_t_ns, demo.t_ns, grasped) == 0.0


@pytest.mark.parametrize(("seed", "idle_s"), [(0, (1.0, 2.0)), (1, (1.0, 2.0)), (2, (0.5, 0.5))])
def test_free_arms_leave_turn_and_come_back(seed: int, idle_s: tuple[float, float]) -> None:
    rng = np.random.default_rng(seed)
    demo = simulate_demonstration(["planar", "prismatic", "fixed_point"], rng, options=QUIET,
                                  ft_rate_hz=240.0, free_arms=True, idle_s=idle_s)
    grasp = demo.pinch > 0
    idle_runs = _runs(~grasp)
    assert len(idle_runs) == 6  # lead-in, 2 x (before and after the carry), lead-out
    for name, sign in (("tongs_left", 1.0), ("tongs_right", -1.0)):
        _topic, _t, pos, quat = demo.bodies[name]
        grip, rot = _grip_poses(demo, sign)
        rot_arm = Rotation.from_quat(quat)
        dist = np.linalg.norm(pos - grip, axis=1)
        turn = np.rad2deg((rot.inv() * rot_arm).magnitude())
        # rigid grip while grasped
        assert dist[grasp].max() < 1e-9 and turn[grasp].max() < 1e-6
        for a, b in idle_runs:
            # at the grip pose on the idle period's first and last sample (< 1 mm, 0.1 deg)
            assert max(dist[a], dist[b - 1]) < 1e-3 and max(turn[a], turn[b - 1]) < 0.1
            if idle_s[0] >= 1.0:
                assert np.mean(dist[a:b] >= 0.08) > 0.4, (name, a, b)
                assert turn[a:b].max() > 25.0
            else:  # 0.5 s: a smaller, still smooth excursion
                assert dist[a:b].max() > 0.05 and turn[a:b].max() > 15.0
            assert dist[a:b].max() < 0.25 and turn[a:b].max() < 120.0
        # continuous: per-sample steps within a fast hand motion (1.8 m/s, 10 rad/s)
        step = np.linalg.norm(np.diff(pos, axis=0), axis=1)
        assert step.max() < 1.8 / 120.0
        ang_step = (rot_arm[:-1].inv() * rot_arm[1:]).magnitude()
        assert ang_step.max() < 10.0 / 120.0
    # the object stays at rest while idle, the open sensors read nothing (no noise, bias)
    assert np.all(demo.truth.velocity[~grasp] == 0.0)
    assert np.all(demo.truth.force[~grasp] == 0.0)
    for sensor in demo.sensors:
        open_ft = _open_ft(demo, sensor.t_ns)
        assert open_ft.sum() > 0.05 * open_ft.size
        assert np.all(sensor.force[open_ft] == 0.0) and np.all(sensor.torque[open_ft] == 0.0)


def test_free_arm_sensors_read_bias_and_noise_only_while_open() -> None:
    rng = np.random.default_rng(20)
    demo = simulate_demonstration(["axial_rotation", "planar"], rng, ft_rate_hz=500.0,
                                  free_arms=True, sensor_bias_axis=(0.04, 0.002))
    sd_f = NoiseModel().force_n * np.sqrt(500.0 / 60.0)
    sd_t = NoiseModel().moment_nm * np.sqrt(500.0 / 60.0)
    for sensor in demo.sensors:
        open_ft = _open_ft(demo, sensor.t_ns)
        dev_f = sensor.force[open_ft] - sensor.bias_force
        dev_t = sensor.torque[open_ft] - sensor.bias_torque
        assert np.abs(dev_f).max() < 6.0 * sd_f and np.abs(dev_t).max() < 6.0 * sd_t
        np.testing.assert_allclose(dev_f.std(axis=0), sd_f, rtol=0.15)
        assert np.linalg.norm(dev_f.mean(axis=0)) < 0.1 * sd_f


def test_per_axis_bias_is_constant_and_within_bounds() -> None:
    bounds = (0.04, 0.002)
    biggest = 0.0
    for seed in range(3):
        kinds = ["prismatic", "concentric_cylinder"]
        plain = simulate_demonstration(kinds, np.random.default_rng(seed), options=QUIET,
                                       ft_rate_hz=240.0)
        biased = simulate_demonstration(kinds, np.random.default_rng(seed), options=QUIET,
                                        ft_rate_hz=240.0, sensor_bias_axis=bounds)
        for s0, s1 in zip(plain.sensors, biased.sensors, strict=True):
            # noise-free: the biased message is the plain one plus a constant, everywhere
            df, dt = s1.force - s0.force, s1.torque - s0.torque
            np.testing.assert_allclose(df, np.broadcast_to(s1.bias_force, df.shape), atol=1e-12)
            np.testing.assert_allclose(dt, np.broadcast_to(s1.bias_torque, dt.shape),
                                       atol=1e-12)
            assert np.all(np.abs(s1.bias_force) <= bounds[0])
            assert np.all(np.abs(s1.bias_torque) <= bounds[1])
            assert np.all(s1.drift_force == 0.0)
            biggest = max(biggest, float(np.abs(s1.bias_force).max() / bounds[0]))
        assert len({tuple(s.bias_force) for s in biased.sensors}) == 2  # one per sensor
    assert biggest > 0.3  # uniform in the whole +-bound, not a tiny offset


@pytest.mark.parametrize("rate", [0.0, 0.3])
def test_bias_drifts_at_the_given_rate(rate: float) -> None:
    """Open-tongs readings of the first and last minute differ by rate x elapsed time."""
    rng = np.random.default_rng(21)
    kinds = [TYPES[k % 6] for k in range(24)]
    demo = simulate_demonstration(kinds, rng, options=replace(SimulationOptions(), rate_hz=60.0),
                                  ft_rate_hz=120.0, carry=False, interaction_s=(3.0, 4.0),
                                  idle_s=(1.0, 3.0), sensor_bias_axis=(0.04, 0.002),
                                  sensor_drift_n_per_min=rate)
    for sensor in demo.sensors:
        t_min = (sensor.t_ns - sensor.t_ns[0]) * 1e-9 / 60.0
        assert t_min[-1] > 2.0
        open_ft = _open_ft(demo, sensor.t_ns)
        first = open_ft & (t_min < 1.0)
        last = open_ft & (t_min > t_min[-1] - 1.0)
        elapsed_min = t_min[last].mean() - t_min[first].mean()
        diff_f = sensor.force[last].mean(axis=0) - sensor.force[first].mean(axis=0)
        diff_t = sensor.torque[last].mean(axis=0) - sensor.torque[first].mean(axis=0)
        assert np.linalg.norm(diff_f) == pytest.approx(rate * elapsed_min, abs=0.01)
        assert np.linalg.norm(diff_t) == pytest.approx(0.01 * rate * elapsed_min, abs=5e-4)
        np.testing.assert_allclose(diff_f, 60.0 * sensor.drift_force * elapsed_min, atol=0.01)
        assert np.linalg.norm(sensor.drift_force) == pytest.approx(rate / 60.0)


def test_no_carry_object_rests_between_interactions() -> None:
    rng = np.random.default_rng(22)
    kinds = ["fixed_point", "planar", "axial_rotation", "prismatic", "point_on_plane"]
    demo = simulate_demonstration(kinds, rng, options=QUIET, ft_rate_hz=240.0, carry=False,
                                  free_arms=True, idle_s=(0.5, 3.0))
    tr = demo.truth
    assert [s.constraint for s in demo.segments] == kinds
    inside = np.zeros(len(tr), dtype=bool)
    for s in demo.segments:
        inside[s.start_index : s.end_index] = True
    # everything outside the interactions is idle: open tongs, object at rest, no wrench
    assert np.array_equal(inside, demo.pinch > 0)
    assert np.all(tr.velocity[~inside] == 0.0) and np.all(tr.angular_velocity[~inside] == 0.0)
    assert np.all(tr.force[~inside] == 0.0)
    gaps = _runs(~inside)
    assert len(gaps) == len(kinds) + 1  # lead-in, one release between each pair, lead-out
    for a, b in gaps:
        assert np.ptp(tr.position[a:b], axis=0).max() == 0.0
        assert np.ptp(tr.quat_xyzw[a:b], axis=0).max() == 0.0
    for prev, nxt in itertools.pairwise(demo.segments):
        # the next interaction starts where the previous one left the object
        np.testing.assert_allclose(tr.position[nxt.start_index],
                                   tr.position[prev.end_index - 1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(tr.quat_xyzw[nxt.start_index],
                                   tr.quat_xyzw[prev.end_index - 1], atol=1e-12)
        release = (nxt.start_ns - prev.end_ns) * 1e-9
        assert 0.5 <= release <= 3.0 + 2.0 / 120.0
    # poses continuous through the junctions
    step = np.linalg.norm(np.diff(tr.position, axis=0), axis=1)
    assert step.max() < 0.02
    # with the carry, the object moves between interactions
    carried = simulate_demonstration(kinds, np.random.default_rng(22), options=QUIET)
    inside_c = np.zeros(len(carried.truth), dtype=bool)
    for s in carried.segments:
        inside_c[s.start_index : s.end_index] = True
    assert np.abs(carried.truth.velocity[~inside_c]).max() > 0.05


@pytest.mark.parametrize("tool", ["instrumented_tongs", "constraint_sabre"])
def test_inertia_adds_m_a_c_and_its_moment(tool: str) -> None:
    kinds = ["planar", "concentric_cylinder", "fixed_point"]
    off = simulate_demonstration(kinds, np.random.default_rng(23), tool=tool, options=QUIET,
                                 ft_rate_hz=240.0)
    on = simulate_demonstration(kinds, np.random.default_rng(23), tool=tool, options=QUIET,
                                ft_rate_hz=240.0, inertia=True)
    np.testing.assert_array_equal(on.truth.position, off.truth.position)
    np.testing.assert_array_equal(on.truth.velocity, off.truth.velocity)
    idx = np.arange(len(on.truth))
    f_on, n_on, _ = _object_wrench_from_sensors(on, idx, 2 * idx)
    f_off, n_off, _ = _object_wrench_from_sensors(off, idx, 2 * idx)
    d_f, d_n = f_on - f_off, n_on - n_off
    np.testing.assert_allclose(d_f, on.truth.force - off.truth.force, atol=1e-9)
    np.testing.assert_allclose(d_n, on.truth.moment - off.truth.moment, atol=1e-9)
    tr = on.truth
    t = (tr.t_ns - tr.t_ns[0]) * 1e-9
    inside = np.zeros(len(tr), dtype=bool)
    biggest = 0.0
    for s in on.segments:
        inside[s.start_index : s.end_index] = True
        i = np.arange(s.start_index + 1, s.end_index - 1)  # central differences
        dt = (t[i + 1] - t[i - 1])[:, None]
        acc = (tr.velocity[i + 1] - tr.velocity[i - 1]) / dt
        alpha = (tr.angular_velocity[i + 1] - tr.angular_velocity[i - 1]) / dt
        w = tr.angular_velocity[i]
        com_w = Rotation.from_quat(tr.quat_xyzw[i]).apply(on.com_body)
        a_c = acc + np.cross(alpha, com_w) + np.cross(w, np.cross(w, com_w))
        m_a = on.mass_kg * a_c
        np.testing.assert_allclose(d_f[i], m_a, atol=1e-6)
        np.testing.assert_allclose(d_n[i], np.cross(com_w, m_a)
                                   + on.mass_kg * GYRATION_M**2 * alpha, atol=1e-7)
        biggest = max(biggest, float(np.abs(m_a).max()))
    assert biggest > 0.01  # a visible term
    assert np.all(d_f[~inside] == 0.0) and np.all(d_n[~inside] == 0.0)


def test_dropouts_thin_the_written_pose_streams(tmp_path: Path) -> None:
    kinds = ["planar", "prismatic"]
    opts = replace(QUIET, rate_hz=120.0)
    demo = simulate_demonstration(kinds, np.random.default_rng(24), options=opts,
                                  ft_rate_hz=240.0, dropout_rate_hz=4.0)
    n = len(demo.t_ns)
    assert demo.pose_keep.shape == (n,) and demo.pose_keep[0] and demo.pose_keep[-1]
    assert len(demo.truth) == n and demo.object_position.shape == (n, 3)  # full time base
    poses, wrenches = demonstration_streams(demo)
    assert len(poses) == 3
    lost = n - len(poses[0].t_ns)
    duration = (demo.t_ns[-1] - demo.t_ns[0]) * 1e-9
    assert 4.0 * duration * 0.5 < lost < 4.0 * duration * 3.0  # 1-3 frames per dropout
    for p in poses:
        np.testing.assert_array_equal(p.t_ns, poses[0].t_ns)  # one tracker, one mask
        assert p.t_ns[0] == demo.t_ns[0] and p.t_ns[-1] == demo.t_ns[-1]
        assert np.diff(p.t_ns).max() * 1e-9 <= 0.03 + 1.0 / 120.0 + 1e-9
        assert p.position.shape == (len(p.t_ns), 3) and p.quat_xyzw.shape == (len(p.t_ns), 4)
    np.testing.assert_array_equal(poses[0].position, demo.object_position[demo.pose_keep])
    for w, s in zip(wrenches, demo.sensors, strict=True):
        np.testing.assert_array_equal(w.t_ns, s.t_ns)  # the F/T streams are complete
    # the wide CSV loses those rows
    path = write_demonstration(demo, tmp_path, "drop", "csv")
    rows = path.read_text("utf-8").splitlines()
    assert len(rows) == 1 + int(demo.pose_keep.sum())
    # long dropouts: overlapping ones are split so no gap exceeds dropout_max_s
    many = simulate_demonstration(kinds, np.random.default_rng(25), options=opts,
                                  ft_rate_hz=240.0, dropout_rate_hz=30.0, dropout_max_s=0.1)
    gaps = np.diff(demonstration_streams(many)[0][0].t_ns) * 1e-9
    assert gaps.max() <= 0.1 + 1.0 / 120.0 + 1e-9 and gaps.max() > 0.09
    # rate 0: nothing dropped, and the streams are the arrays themselves
    none = simulate_demonstration(kinds, np.random.default_rng(24), options=opts,
                                  ft_rate_hz=240.0)
    assert none.pose_keep.all()
    assert all(len(p.t_ns) == len(none.t_ns) for p in demonstration_streams(none)[0])


def test_defaults_keep_every_frame_and_no_bias() -> None:
    demo = _demo("instrumented_tongs", 0)
    assert demo.pose_keep.dtype == bool and demo.pose_keep.all()
    for s in demo.sensors:
        assert np.all(s.bias_force == 0.0) and np.all(s.drift_force == 0.0)
    built = SimulatedDemonstration(demo.tool, demo.t_ns, demo.object_pose_topic,
                                   demo.object_position, demo.object_quat_xyzw, demo.bodies,
                                   demo.sensors, demo.truth, demo.segments)
    assert built.pose_keep.shape == demo.t_ns.shape and built.pose_keep.all()


def test_session_timeline() -> None:
    rng = np.random.default_rng(26)
    demo = simulate_session(rng, duration_s=60.0, n_interactions=9, ft_rate_hz=240.0)
    duration = (demo.t_ns[-1] - demo.t_ns[0]) * 1e-9
    assert duration == pytest.approx(60.0, rel=0.1)
    segs = demo.segments
    assert len(segs) == 9
    assert {s.constraint for s in segs} == set(TYPES)
    assert {s.constraint for s in segs[:6]} == set(TYPES)  # each cycle covers all six
    seg_s = np.array([(s.end_ns - s.start_ns) * 1e-9 for s in segs])
    assert np.all(seg_s >= 1.5) and np.all(seg_s <= 4.0 + 2.0 / 120.0)
    release = np.array([(b.start_ns - a.end_ns) * 1e-9 for a, b in itertools.pairwise(segs)])
    assert np.all(release >= 0.5) and np.all(release <= 3.0 + 2.0 / 120.0)
    lead_in, lead_out = (segs[0].start_ns - demo.t_ns[0]) * 1e-9, (demo.t_ns[-1] -
                                                                    segs[-1].end_ns) * 1e-9
    assert 1.0 <= lead_in <= 2.0 + 2.0 / 120.0 and 1.0 <= lead_out <= 2.0 + 2.0 / 120.0
    # no carry: the object rests between interactions; tongs open, arms away
    tr = demo.truth
    grasp = demo.pinch > 0
    assert np.all(tr.velocity[~grasp] == 0.0) and np.all(tr.force[~grasp] == 0.0)
    for a, b in itertools.pairwise(segs):
        np.testing.assert_allclose(tr.position[b.start_index], tr.position[a.end_index - 1],
                                   rtol=0, atol=1e-12)
    grip, _ = _grip_poses(demo, 1.0)
    away = np.linalg.norm(demo.bodies["tongs_left"][2] - grip, axis=1)
    assert away[~grasp].max() > 0.08 and away[grasp].max() < 0.01  # (mocap noise 0.1 mm)
    # untared, drifting sensors; no dropouts by default
    for s in demo.sensors:
        assert np.all(np.abs(s.bias_force) <= 0.04)
        assert np.all(np.abs(s.bias_torque) <= 0.002)
        assert np.linalg.norm(s.drift_force) == pytest.approx(0.03 / 60.0)
    assert demo.pose_keep.all()
    # deterministic
    again = simulate_session(np.random.default_rng(26), duration_s=60.0, n_interactions=9,
                             ft_rate_hz=240.0)
    np.testing.assert_array_equal(again.sensors[0].force, demo.sensors[0].force)


def test_session_options() -> None:
    rng = np.random.default_rng(27)
    demo = simulate_session(rng, duration_s=40.0, n_interactions=6, rate_hz=100.0,
                            ft_rate_hz=200.0, tool="constraint_sabre", gentle=True,
                            dropout_rate_hz=2.0, types=["planar", "prismatic"])
    assert np.diff(demo.t_ns).max() == 10_000_000
    assert [s.constraint for s in demo.segments].count("planar") == 3
    assert (demo.t_ns[-1] - demo.t_ns[0]) * 1e-9 == pytest.approx(40.0, rel=0.1)
    assert not demo.pose_keep.all()
    inside = np.zeros(len(demo.truth), dtype=bool)
    for s in demo.segments:
        inside[s.start_index : s.end_index] = True
    assert np.abs(demo.truth.velocity[~inside]).max() > 0.05  # the sabre carries between
    w = demo.mass_kg * 9.81
    for s in demo.segments:  # gentle pushes (plus the inertia of a short interaction)
        f = demo.truth.force[s.start_index : s.end_index]
        assert np.linalg.norm(f - np.array([0.0, 0.0, w]), axis=1).max() < 1.5 + 0.5 * w


def test_new_options_are_checked() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(CoreError, match="sensor_drift"):
        simulate_demonstration(["planar"], rng, sensor_drift_n_per_min=-1.0)
    with pytest.raises(CoreError, match="dropout_rate"):
        simulate_demonstration(["planar"], rng, dropout_rate_hz=float("nan"))
    with pytest.raises(CoreError, match="dropout_max"):
        simulate_demonstration(["planar"], rng, dropout_rate_hz=1.0, dropout_max_s=0.0)
    with pytest.raises(CoreError, match="sensor_bias_axis"):
        simulate_demonstration(["planar"], rng, sensor_bias_axis=(-0.1, 0.0))
    for kw in ({"free_arms": True}, {"carry": False}):
        with pytest.raises(CoreError, match="tongs"):
            simulate_demonstration(["planar"], rng, tool="constraint_sabre", **kw)
    with pytest.raises(CoreError, match="interaction"):
        simulate_session(rng, n_interactions=0)
    with pytest.raises(CoreError, match="hinge"):
        simulate_session(rng, types=["hinge"])
    with pytest.raises(CoreError, match="tool"):
        simulate_session(rng, tool="spoon")


@pytest.mark.parametrize("tool", ["instrumented_tongs", "constraint_sabre"])
def test_chains_run_back_to_back_through_the_switch_pose(tool: str) -> None:
    from cgi_infer.core.infer import infer_segment

    kinds = ["point_on_plane", "fixed_point", "prismatic"]
    demo = simulate_demonstration(kinds, np.random.default_rng(4), tool=tool, chain=True)
    assert [s.constraint for s in demo.segments] == kinds
    tr = demo.truth
    for a, b in zip(demo.segments[:-1], demo.segments[1:], strict=True):
        # no release, idle or free space: the next one starts with the next sample,
        # where the last one left the object (at rest: both motions allow it)
        assert b.start_index == a.end_index
        j = b.start_index
        np.testing.assert_allclose(tr.position[j], tr.position[j - 1], atol=1e-12)
        assert abs(float(np.dot(tr.quat_xyzw[j], tr.quat_xyzw[j - 1]))) == pytest.approx(1.0)
        assert np.allclose(tr.velocity[j - 1: j + 1], 0.0, atol=1e-9)
    if tool == "instrumented_tongs":  # grasped throughout the chain
        pinch = demo.pinch[demo.segments[0].start_index: demo.segments[-1].end_index]
        assert np.all(pinch > 0.0)
    # Each piece's noise-free motion and wrench is its constraint's: the inference on it
    # (geometry refitted from scratch) answers the simulated type.
    for s in demo.segments:
        res = infer_segment(tr.select(slice(s.start_index, s.end_index)))
        assert res.constraint == s.constraint


def test_chain_without_chain_releases_between() -> None:
    kinds = ["planar", "axial_rotation"]
    demo = simulate_demonstration(kinds, np.random.default_rng(4))
    a, b = demo.segments
    assert b.start_index > a.end_index  # an idle period between
