"""Multi-interaction demonstration simulator: sensor streams, truth, timeline, config."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from cgi_infer.core.errors import CoreError
from cgi_infer.core.sim import NoiseModel, SimulationOptions
from cgi_infer.core.sim.demonstration import SimulatedDemonstration, simulate_demonstration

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
        assert s.params  # CONTRACT names from the segment simulator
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
