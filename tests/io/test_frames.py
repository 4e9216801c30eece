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
from cgi_infer.io.frames import sensor_object_wrench_on_mocap, sensor_wrench_to_object
from cgi_infer.io.loading import samples_from_streams
from cgi_infer.io.streams import PoseSource, PoseStream, RecordingStreams, TopicInfo, WrenchStream
from cgi_infer.io.sync import SyncOptions, clean_pose_stream
from tests.io.test_sync import NS, T0, motion_position, motion_rotation, uniform_stamps

PS, WS = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/WrenchStamped"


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
    opts = SyncOptions()
    obj, _ = clean_pose_stream(streams.poses["/mocap/object/pose"], "repair", "x")
    left, right = config.sensors
    parts = []
    for sensor in (left, right):
        assert sensor.body_pose is not None
        body, _ = clean_pose_stream(streams.poses[sensor.body_pose.topic], "repair", "x")
        parts.append(sensor_object_wrench_on_mocap(
            sensor, streams.wrenches[sensor.wrench_topic], body, obj, obj.t_ns, opts, 48.0))
    s = (obj.t_ns - T0) / NS
    inner = (s > 0.2) & (s < 0.8) & parts[0].valid & parts[1].valid
    f_true, _ = true_object_wrench(s)
    # Each arm's force differs from half the object force by the 20 N squeeze.
    np.testing.assert_allclose(
        np.linalg.norm(parts[0].force[inner] - 0.5 * f_true[inner], axis=1), 20.0, atol=2e-3)
    # Reading the right sensor with the wrong sign leaves ~40 N of error.
    wrong = replace(right, wrench_sign=1)
    assert right.body_pose is not None
    body, _ = clean_pose_stream(streams.poses[right.body_pose.topic], "repair", "x")
    bad = sensor_object_wrench_on_mocap(
        wrong, streams.wrenches[wrong.wrench_topic], body, obj, obj.t_ns, opts, 48.0)
    err = np.linalg.norm(parts[0].force + bad.force - f_true, axis=1)[inner]
    assert err.min() > 10.0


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
