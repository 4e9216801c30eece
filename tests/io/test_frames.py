"""Sensor wrenches -> the object wrench (io.frames), checked by independent computations.

The synthetic sensor readings are produced by the inverse map, written here with scipy's
Rotation: given each arm's share of the object wrench (force and moment about the object
origin, world axes), the reading is ``s A_s^T f`` and ``s A_s^T (n - (o_s - r_obj) x f)``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cgi_infer.io.config import SensorConfig, ToolConfig, builtin_config
from cgi_infer.io.frames import (
    SensorWrenches,
    group_sensors,
    object_wrench_rows,
    sensors_on_mocap,
)
from cgi_infer.io.loading import clean_streams, samples_from_streams
from cgi_infer.io.streams import PoseSource, PoseStream, RecordingStreams, TopicInfo, WrenchStream
from tests.io.test_sync import NS, T0, motion_position, motion_rotation, uniform_stamps

PS, WS = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/WrenchStamped"


def sensor_wrench_to_object(*, force_sensor: np.ndarray, torque_sensor: np.ndarray,
                            body_position: np.ndarray, body_quat_xyzw: np.ndarray,
                            mount_translation: np.ndarray, mount_quat_xyzw: np.ndarray,
                            object_position: np.ndarray, wrench_sign: int
                            ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`object_wrench_rows` on ``(n, 3)`` / ``(n, 4)`` arrays (the tests' shapes)."""
    force, moment = object_wrench_rows(
        force_sensor.T, torque_sensor.T, body_position.T, body_quat_xyzw.T,
        mount_translation, mount_quat_xyzw, object_position.T, wrench_sign)
    return force.T, moment.T


def test_moment_transfer_hand_computed() -> None:
    # Body at (1, 0, 0) turned 90 deg about z; sensor 0.1 m along body y, flipped 180 deg
    # about x. Reading f = (1, 0, 0) N, tau = (0, 0, 1) N m; object origin at the world
    # origin. By hand: A_s f = (0, 1, 0), A_s tau = (0, 0, -1), o_s = (0.9, 0, 0),
    # n = (0, 0, -1) + (0.9, 0, 0) x (0, 1, 0) = (0, 0, -0.1).
    s = np.sqrt(0.5)
    args: dict[str, Any] = {
        "force_sensor": np.array([[1.0, 0.0, 0.0]]),
        "torque_sensor": np.array([[0.0, 0.0, 1.0]]),
        "body_position": np.array([[1.0, 0.0, 0.0]]),
        "body_quat_xyzw": np.array([[0.0, 0.0, s, s]]),
        "mount_translation": np.array([0.0, 0.1, 0.0]),
        "mount_quat_xyzw": np.array([1.0, 0.0, 0.0, 0.0]),
        "object_position": np.zeros((1, 3)),
    }
    f, n = sensor_wrench_to_object(**args, wrench_sign=1)
    np.testing.assert_allclose(f, [[0.0, 1.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(n, [[0.0, 0.0, -0.1]], atol=1e-15)
    f, n = sensor_wrench_to_object(**args, wrench_sign=-1)
    np.testing.assert_allclose(f, [[0.0, -1.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(n, [[0.0, 0.0, 0.1]], atol=1e-15)
    # About an object origin at (0.9, 0.5, 0): n = tau_w + (0, -0.5, 0) x (0, 1, 0) = tau_w.
    args["object_position"] = np.array([[0.9, 0.5, 0.0]])
    f, n = sensor_wrench_to_object(**args, wrench_sign=1)
    np.testing.assert_allclose(n, [[0.0, 0.0, -1.0]], atol=1e-15)


def test_object_wrench_rows_moment_is_the_lever_cross_the_force() -> None:
    # A pure force at a known offset from the object origin gives the moment r x f; and
    # the wrench's power is the same about the sensor and about the object for any rigid
    # motion (v, omega): f_s . v_s + tau_s . omega with v_s = v + omega x (o_s - r_obj).
    rng = np.random.default_rng(8)
    n = 50
    q_body, q_mount = Rotation.random(n, rng), Rotation.random(random_state=rng)
    r_body, r_obj = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    t_mount = np.array([0.01, -0.02, 0.15])
    f_s, tau_s = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    rot_s = q_body * q_mount
    o_s = r_body + q_body.apply(t_mount)
    for sign in (1, -1):
        force, moment = object_wrench_rows(
            f_s.T, np.zeros((3, n)), r_body.T, q_body.as_quat().T, t_mount, q_mount.as_quat(),
            r_obj.T, sign)
        np.testing.assert_allclose(force.T, sign * rot_s.apply(f_s), rtol=0, atol=1e-14)
        np.testing.assert_allclose(moment.T, np.cross(o_s - r_obj, force.T), rtol=0, atol=1e-14)
        force, moment = object_wrench_rows(
            f_s.T, tau_s.T, r_body.T, q_body.as_quat().T, t_mount, q_mount.as_quat(), r_obj.T,
            sign)
        v, omega = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
        v_s = v + np.cross(omega, o_s - r_obj)
        power_sensor = sign * (np.sum(rot_s.apply(f_s) * v_s, 1)
                               + np.sum(rot_s.apply(tau_s) * omega, 1))
        power_object = np.sum(force.T * v, 1) + np.sum(moment.T * omega, 1)
        np.testing.assert_allclose(power_object, power_sensor, rtol=0, atol=1e-12)


def _two_clock_tongs(offset_ns: int) -> tuple[ToolConfig, RecordingStreams]:
    """:func:`tongs_demo` with the right sensor's stamps shifted by ``offset_ns`` (its
    readings re-evaluated there): two F/T clocks."""
    config, streams = tongs_demo(pinch_n=20.0, duration_s=1.0)
    right = config.sensors[1]
    t_ft = streams.wrenches[right.wrench_topic].t_ns + offset_ns
    s_ft = (t_ft - T0) / NS
    f_true, n_true = true_object_wrench(s_ft)
    r_obj, rot_obj = motion_position(s_ft), motion_rotation(s_ft)
    c_left = r_obj + rot_obj.apply([0.0, 0.03, 0.02])
    c_right = r_obj + rot_obj.apply([0.0, -0.03, 0.02])
    d = (c_right - c_left) / np.linalg.norm(c_right - c_left, axis=1, keepdims=True)
    share = (0.5 * f_true - 20.0 * d, 0.5 * n_true - np.cross(c_right - r_obj, 20.0 * d))
    force, torque = readings(s_ft, right, *share, arm_pose(s_ft, -1.0))
    streams.wrenches[right.wrench_topic] = WrenchStream(right.wrench_topic, t_ft, force, torque)
    return config, streams


def test_group_sensors_shares_brackets_and_sums_only_sensors_alike() -> None:
    config, streams = tongs_demo(pinch_n=20.0, duration_s=1.0)
    clean = clean_streams(streams, config)
    (both,) = group_sensors(clean.wrenches, clean.bodies, clean.object)
    assert both.members == (0, 1)
    # Both arms are tracked in the same frames (3 ms after the object's): one bracket.
    assert both.body_frames[0] is both.body_frames[1]
    object_at, body_at = both.brackets()
    assert body_at[0] is body_at[1] and body_at[0] is not object_at
    # A second F/T clock: two groups, each with its own stamps.
    config, streams = _two_clock_tongs(300_000)
    clean = clean_streams(streams, config)
    groups = group_sensors(clean.wrenches, clean.bodies, clean.object)
    assert [g.members for g in groups] == [(0,), (1,)]
    # Sensors on the object share the object's bracket.
    solo = group_sensors(clean.wrenches[:1], [None], clean.object)
    assert solo[0].body_frames[0] is solo[0].object_frames
    object_at, body_at = solo[0].brackets()
    assert body_at[0] is object_at


def test_two_f_t_clocks_give_the_object_wrench() -> None:
    config, streams = _two_clock_tongs(300_000)
    samples, summary = samples_from_streams(streams, config)
    assert samples.force is not None and samples.moment is not None
    s = (samples.t_ns - T0) / NS
    f_true, n_true = true_object_wrench(s)
    inner = (s > 0.2) & (s < 0.8)
    np.testing.assert_allclose(samples.force[inner], f_true[inner], rtol=0, atol=5e-4)
    np.testing.assert_allclose(samples.moment[inner], n_true[inner], rtol=0, atol=2e-4)
    # The shifted clock's last samples lie past the arms' last frame: not usable.
    usable = {t: summary.topics[t]["usable"] for t in ("/ft/left/wrench", "/ft/right/wrench")}
    assert usable["/ft/right/wrench"] < usable["/ft/left/wrench"]


def test_sensor_frames_on_the_mocap_stamps_are_the_body_frames_times_the_mount() -> None:
    config, streams = tongs_demo(pinch_n=20.0, duration_s=1.0)
    samples, _ = samples_from_streams(streams, config)
    assert samples.sensors is not None
    s = (samples.t_ns - T0) / NS
    for k, (sensor, side) in enumerate(zip(config.sensors, (1.0, -1.0), strict=True)):
        r_b, rot_b = arm_pose(s, side)  # interpolated 3 ms from 120 Hz frames: ~1e-4
        rot_s = rot_b * Rotation.from_quat(sensor.mount_quat_xyzw)
        np.testing.assert_allclose(samples.sensors.rotation[k], rot_s.as_matrix(), atol=2e-4)
        np.testing.assert_allclose(samples.sensors.origin[k],
                                   r_b + rot_b.apply(sensor.mount_translation), atol=2e-4)
        # A mount error (here the other arm's) would be off by far more.
        wrong = rot_b * Rotation.from_quat(config.sensors[1 - k].mount_quat_xyzw)
        assert np.max(np.abs(samples.sensors.rotation[k] - wrong.as_matrix())) > 0.5


# ------------------------------------------------------------------ tongs demonstration

def true_object_wrench(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slowly varying wrench on the object (N, N m about its origin), s in seconds."""
    f = np.stack([2.0 * np.sin(s), np.cos(1.3 * s), -3.0 + 0.5 * np.sin(2 * s)], axis=1)
    n = np.stack([0.2 * np.cos(0.8 * s), -0.1 + 0.05 * s, 0.3 * np.sin(1.7 * s)], axis=1)
    return f, n


def arm_pose(s: np.ndarray, side: float) -> tuple[np.ndarray, Rotation]:
    """An arm moving with the object plus its own wobble (side = +1 left, -1 right)."""
    r_obj = motion_position(s)
    wobble = Rotation.from_rotvec(np.stack(
        [0.3 * side * np.sin(0.9 * s), 0.2 * np.cos(1.4 * s), 0.1 * side + 0 * s], axis=1))
    rot = motion_rotation(s) * wobble
    offset = np.array([0.0, 0.05 * side, -0.15])
    return r_obj + rot.apply(offset), rot


def readings(
    s: np.ndarray, sensor: SensorConfig, share_f: np.ndarray, share_n: np.ndarray,
    body: tuple[np.ndarray, Rotation] | None,
) -> tuple[np.ndarray, np.ndarray]:
    """The inverse map: what the sensor reads when its arm applies (share_f, share_n)."""
    r_obj = motion_position(s)
    r_b, rot_b = body if body is not None else (r_obj, motion_rotation(s))
    rot_s = rot_b * Rotation.from_quat(sensor.mount_quat_xyzw)
    o_s = r_b + rot_b.apply(sensor.mount_translation)
    n_about_sensor = share_n - np.cross(o_s - r_obj, share_f)
    sign = sensor.wrench_sign
    return sign * rot_s.inv().apply(share_f), sign * rot_s.inv().apply(n_about_sensor)


def tongs_demo(
    pinch_n: float = 20.0, duration_s: float = 3.0
) -> tuple[ToolConfig, RecordingStreams]:
    """The built-in tongs config with the right sensor's sign set to -1, and streams.

    Object and arms tracked at 120 Hz (arm stamps offset by 3 ms), sensors at 1 kHz.
    The arms squeeze the object with ``pinch_n`` along the line between their contact
    points and share the true wrench equally.
    """
    base = builtin_config("tongs")
    left, right = base.sensors
    right = replace(right, wrench_sign=-1)
    config = replace(base, sensors=(left, right), source="test")
    t_obj = uniform_stamps(120, duration_s)
    t_arm = uniform_stamps(120, duration_s, 3_000_000)
    t_ft = uniform_stamps(1000, duration_s)
    s_obj, s_arm, s_ft = ((t - T0) / NS for t in (t_obj, t_arm, t_ft))

    f_true, n_true = true_object_wrench(s_ft)
    r_obj, rot_obj = motion_position(s_ft), motion_rotation(s_ft)
    c_left = r_obj + rot_obj.apply([0.0, 0.03, 0.02])  # contact points on the object
    c_right = r_obj + rot_obj.apply([0.0, -0.03, 0.02])
    d = (c_right - c_left) / np.linalg.norm(c_right - c_left, axis=1, keepdims=True)
    squeeze = pinch_n * d  # left pushes towards the right contact, right the opposite
    shares = {
        "left": (0.5 * f_true + squeeze, 0.5 * n_true + np.cross(c_left - r_obj, squeeze)),
        "right": (0.5 * f_true - squeeze, 0.5 * n_true - np.cross(c_right - r_obj, squeeze)),
    }
    poses = {"/mocap/object/pose": PoseStream("/mocap/object/pose", t_obj,
                                              motion_position(s_obj),
                                              motion_rotation(s_obj).as_quat())}
    wrenches = {}
    for sensor, side in ((left, 1.0), (right, -1.0)):
        assert sensor.body_pose is not None
        r_b, rot_b = arm_pose(s_arm, side)
        poses[sensor.body_pose.topic] = PoseStream(sensor.body_pose.topic, t_arm, r_b,
                                                   rot_b.as_quat())
        force, torque = readings(s_ft, sensor, *shares[sensor.name], arm_pose(s_ft, side))
        wrenches[sensor.wrench_topic] = WrenchStream(sensor.wrench_topic, t_ft, force, torque)
    topics = {k: TopicInfo(k, PS, len(v)) for k, v in poses.items()}
    topics |= {k: TopicInfo(k, WS, len(v)) for k, v in wrenches.items()}
    return config, RecordingStreams("tongs.mcap", "mcap", topics, poses, wrenches)


def test_two_arm_tongs_sum_to_the_object_wrench_despite_a_large_pinch() -> None:
    config, streams = tongs_demo(pinch_n=20.0)
    samples, summary = samples_from_streams(streams, config)
    assert samples.force is not None and samples.moment is not None
    s = (samples.t_ns - T0) / NS
    f_true, n_true = true_object_wrench(s)
    interior = (s > 0.2) & (s < 2.8)
    # Error budget: arm poses are interpolated from 120 Hz to the 1 kHz wrench stamps
    # (~1e-5 rad and ~3e-6 m, times the 20 N pinch and 0.15 m arms) and the 48 Hz
    # low-pass passes these sub-2 Hz signals unchanged: a few 1e-4 N, 1e-4 N m.
    np.testing.assert_allclose(samples.force[interior], f_true[interior], rtol=0, atol=5e-4)
    np.testing.assert_allclose(samples.moment[interior], n_true[interior], rtol=0, atol=2e-4)
    assert summary.topics["/ft/left/wrench"]["lowpass_hz"] == pytest.approx(48.0, rel=1e-6)
    assert summary.n_valid == len(samples)


def test_each_sensor_alone_carries_the_pinch_and_a_sign_error_breaks_the_sum() -> None:
    config, streams = tongs_demo(pinch_n=20.0, duration_s=1.0)
    clean = clean_streams(streams, config)
    obj, t = clean.object, clean.object.stream.t_ns

    def alone(i: int, sensor: SensorConfig) -> SensorWrenches:
        return sensors_on_mocap([sensor], [clean.wrenches[i]], [clean.bodies[i]], obj, t, 48.0)

    left, right = config.sensors
    parts = [alone(0, left), alone(1, right)]
    s = (t - T0) / NS
    inner = (s > 0.2) & (s < 0.8) & parts[0].valid[0] & parts[1].valid[0]
    f_true, _ = true_object_wrench(s)
    # Each arm's force differs from half the object force by the 20 N squeeze.
    np.testing.assert_allclose(
        np.linalg.norm(parts[0].force[inner] - 0.5 * f_true[inner], axis=1), 20.0, atol=2e-3)
    # Reading the right sensor with the wrong sign leaves ~40 N of error.
    bad = alone(1, replace(right, wrench_sign=1))
    err = np.linalg.norm(parts[0].force + bad.force - f_true, axis=1)[inner]
    assert err.min() > 10.0
    # Both at once: the stage sums them (filtered once, as they share stamps) to the same.
    both = sensors_on_mocap(config.sensors, clean.wrenches, clean.bodies, obj, t, 48.0)
    np.testing.assert_allclose(both.force, parts[0].force + parts[1].force, rtol=0, atol=1e-12)
    np.testing.assert_allclose(both.reading[1], parts[1].reading[0], rtol=0, atol=0)


def test_sensor_on_the_object_uses_the_object_pose() -> None:
    config = replace(builtin_config("sabre"), source="test")
    (sensor,) = config.sensors
    assert sensor.body_pose is None and sensor.wrench_sign == -1
    t_obj = uniform_stamps(120, 2.0)
    t_ft = uniform_stamps(500, 2.0, 1_000_000)
    s_obj, s_ft = (t_obj - T0) / NS, (t_ft - T0) / NS
    f_true, n_true = true_object_wrench(s_ft)
    force, torque = readings(s_ft, sensor, f_true, n_true, None)
    topic = config.object_pose.topic
    streams = RecordingStreams(
        "sabre.mcap", "mcap", {topic: TopicInfo(topic, PS, t_obj.size),
                               sensor.wrench_topic: TopicInfo(sensor.wrench_topic, WS, 1)},
        poses={topic: PoseStream(topic, t_obj, motion_position(s_obj),
                                 motion_rotation(s_obj).as_quat())},
        wrenches={sensor.wrench_topic: WrenchStream(sensor.wrench_topic, t_ft, force, torque)},
    )
    samples, summary = samples_from_streams(streams, config)
    assert samples.force is not None and samples.moment is not None
    s = (samples.t_ns - T0) / NS
    f_ref, n_ref = true_object_wrench(s)
    inner = (s > 0.2) & (s < 1.8)
    np.testing.assert_allclose(samples.force[inner], f_ref[inner], rtol=0, atol=1e-3)
    np.testing.assert_allclose(samples.moment[inner], n_ref[inner], rtol=0, atol=1e-3)
    assert list(summary.topics) == [topic, sensor.wrench_topic]


def test_tf_pose_source_key_is_used_for_the_body() -> None:
    # A body pose given as a TF source is looked up under PoseSource.key.
    config, streams = tongs_demo(duration_s=1.0)
    left, right = config.sensors
    assert left.body_pose is not None
    src = PoseSource("/tf", "world", "tongs_left")
    streams.poses[src.key] = streams.poses.pop(left.body_pose.topic)
    config = replace(config, sensors=(replace(left, body_pose=src), right))
    samples, summary = samples_from_streams(streams, config)
    assert src.key in summary.topics and len(samples) > 0
