"""Streams -> Samples (io.loading): topic checks, gaps, kinematics only, every file format."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cgi_infer.core.samples import Samples
from cgi_infer.io import writers
from cgi_infer.io.config import ToolConfig, builtin_config
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.loading import (
    clean_streams,
    load_recording,
    samples_from_streams,
    validate_topics,
    wrench_cutoff_hz,
)
from cgi_infer.io.streams import PoseStream, RecordingStreams, TopicInfo, WrenchStream
from cgi_infer.io.sync import SyncOptions
from tests.io.test_frames import tongs_demo
from tests.io.test_sync import NS, T0, motion_velocity, pose_stream, uniform_stamps


def kinematic_config() -> ToolConfig:
    return replace(builtin_config("tongs"), sensors=(), source="test")


def kinematic_streams(t_ns: np.ndarray) -> RecordingStreams:
    pose = pose_stream(t_ns)
    topic = pose.topic
    return RecordingStreams("k.mcap", "mcap", {topic: TopicInfo(topic, "x", len(pose))},
                            poses={topic: pose})


# ----------------------------------------------------------------------- topic checks

def test_missing_topic_names_file_topic_and_the_topics_that_exist() -> None:
    config, streams = tongs_demo(duration_s=0.2)
    topics = dict(streams.topics)
    del topics["/ft/right/wrench"]
    with pytest.raises(RecordingError) as info:
        validate_topics(topics, config, "take.mcap")
    msg = str(info.value)
    assert msg.startswith("take.mcap: topic /ft/right/wrench ")
    assert "/ft/left/wrench" in msg and "/mocap/object/pose" in msg


def test_wrong_topic_type_is_rejected() -> None:
    config, streams = tongs_demo(duration_s=0.2)
    topics = dict(streams.topics)
    topics["/mocap/tongs_left/pose"] = TopicInfo("/mocap/tongs_left/pose",
                                                 "geometry_msgs/msg/WrenchStamped", 10)
    with pytest.raises(RecordingError, match=r"take\.mcap: topic /mocap/tongs_left/pose has "
                                             r"type geometry_msgs/msg/WrenchStamped"):
        validate_topics(topics, config, "take.mcap")
    topics = dict(streams.topics)
    topics["/ft/left/wrench"] = TopicInfo("/ft/left/wrench", "geometry_msgs/PoseStamped", 10)
    with pytest.raises(RecordingError, match="not usable as a wrench source"):
        validate_topics(topics, config, "take.mcap")


# ------------------------------------------------------------------ the first stage

def test_clean_streams_cleans_each_stream_once_in_config_order() -> None:
    config, streams = tongs_demo(duration_s=1.0)
    clean = clean_streams(streams, config)
    assert list(clean.topics) == ["/mocap/object/pose", "/ft/left/wrench",
                                  "/mocap/tongs_left/pose", "/ft/right/wrench",
                                  "/mocap/tongs_right/pose"]
    assert [v["role"] for v in clean.topics.values()] == [
        "object_pose", "wrench", "body_pose", "wrench", "body_pose"]
    assert clean.object.stream.t_ns.size == streams.poses["/mocap/object/pose"].t_ns.size
    assert clean.object.gap_ns == clean.object_cleaning.gap_ns == 50_000_000
    assert clean.wrenches[0].rate_hz == pytest.approx(1000.0)
    # Two sensors on one wrench topic and one body: each stream is cleaned once.
    left, right = config.sensors
    twin = replace(config, sensors=(left, replace(right, wrench_topic=left.wrench_topic,
                                                  body_pose=left.body_pose)))
    clean = clean_streams(streams, twin)
    assert clean.wrenches[0] is clean.wrenches[1] and clean.bodies[0] is clean.bodies[1]
    assert list(clean.topics) == ["/mocap/object/pose", "/ft/left/wrench",
                                  "/mocap/tongs_left/pose"]
    del streams.wrenches["/ft/right/wrench"]
    with pytest.raises(RecordingError, match=r"tongs\.mcap: wrench topic /ft/right/wrench was"):
        clean_streams(streams, config)


def test_wrench_cutoff_is_configured_or_0_4_of_the_mocap_rate() -> None:
    assert wrench_cutoff_hz(SyncOptions(), 120.0) == pytest.approx(48.0)
    assert wrench_cutoff_hz(SyncOptions(wrench_lowpass_hz=20.0), 120.0) == 20.0
    assert wrench_cutoff_hz(SyncOptions(), None) == np.inf


# ------------------------------------------------------------------ samples and gaps

def test_kinematics_only_config_gives_samples_without_wrench() -> None:
    t = uniform_stamps(120, 2.0)
    samples, summary = samples_from_streams(kinematic_streams(t), kinematic_config())
    assert samples.force is None and samples.moment is None and not samples.has_wrench
    assert summary.n_samples == summary.n_valid == t.size and summary.n_excluded == 0
    s = (samples.t_ns - T0) / NS
    np.testing.assert_allclose(samples.velocity[7:-7], motion_velocity(s)[7:-7], atol=2e-4)
    json.dumps(summary.to_dict())  # JSON-able


def test_gap_and_short_run_samples_are_excluded_and_counted() -> None:
    # 1 s, a 0.3 s hole, 0.04 s (5 samples, shorter than the 11-sample window), a hole, 1 s.
    t = np.concatenate([uniform_stamps(100, 1.0), uniform_stamps(100, 0.04, 1_300_000_000),
                        uniform_stamps(100, 1.0, 1_700_000_000)])
    samples, summary = samples_from_streams(kinematic_streams(t), kinematic_config())
    assert summary.n_samples == t.size
    assert summary.n_excluded == 5 and summary.n_valid == t.size - 5
    assert summary.topics["/mocap/object/pose"]["gaps"] == 2
    kept = set(samples.t_ns.tolist())
    assert not kept & set(t[101:106].tolist())
    assert any("5 of" in w and "excluded" in w for w in summary.warnings)


def test_wrench_missing_inside_a_mocap_gap_excludes_those_samples() -> None:
    config, streams = tongs_demo(duration_s=1.0)
    # Drop 0.1 s of the left arm's mocap: wrench samples there have no body pose.
    arm = streams.poses["/mocap/tongs_left/pose"]
    s = (arm.t_ns - T0) / NS
    keep = (s < 0.4) | (s > 0.5)
    streams.poses[arm.topic] = PoseStream(arm.topic, arm.t_ns[keep], arm.position[keep],
                                          arm.quat_xyzw[keep])
    samples, summary = samples_from_streams(streams, config)
    st = (samples.t_ns - T0) / NS
    assert not np.any((st > 0.41) & (st < 0.49))
    assert summary.n_excluded >= 10
    assert summary.topics["/mocap/tongs_left/pose"]["gaps"] == 1


def test_stamp_repair_is_reported_and_reject_raises() -> None:
    t = uniform_stamps(120, 1.0)
    streams = kinematic_streams(t)
    pose = streams.poses["/mocap/object/pose"]
    order = np.concatenate([np.arange(10), [11, 10], np.arange(12, t.size), [20]])
    streams.poses[pose.topic] = PoseStream(pose.topic, pose.t_ns[order], pose.position[order],
                                           pose.quat_xyzw[order])
    samples, summary = samples_from_streams(streams, kinematic_config())
    info = summary.topics[pose.topic]
    assert (info["reordered"], info["duplicates"], info["count"]) == (2, 1, t.size + 1)
    np.testing.assert_array_equal(samples.t_ns, t)
    assert any("sorted" in w for w in summary.warnings)
    strict = replace(kinematic_config(), sync=SyncOptions(stamps="reject"))
    with pytest.raises(RecordingError, match=r"k\.mcap: /mocap/object/pose: non-monotonic"):
        samples_from_streams(streams, strict)


def test_object_frame_wrench_is_taken_as_is() -> None:
    t = uniform_stamps(120, 1.0)
    pose = pose_stream(t, topic="object")
    rng = np.random.default_rng(2)
    force, moment = rng.normal(size=(t.size, 3)), rng.normal(size=(t.size, 3))
    streams = RecordingStreams("w.csv", "csv", {"object": TopicInfo("object", "x", t.size)},
                               poses={"object": pose},
                               wrenches={"object": WrenchStream("object", t, force, moment)},
                               object_frame_wrench=True)
    samples, summary = samples_from_streams(streams, builtin_config("sabre"))
    assert samples.force is not None and samples.moment is not None
    np.testing.assert_array_equal(samples.force, force)  # no transform, no filter
    np.testing.assert_array_equal(samples.moment, moment)
    assert summary.n_valid == t.size


# -------------------------------------------------------------------- real files

def _tongs_streams() -> tuple[ToolConfig, RecordingStreams]:
    return tongs_demo(pinch_n=20.0, duration_s=1.0)


def _write_all(streams: RecordingStreams) -> tuple[list[PoseStream], list[WrenchStream]]:
    return list(streams.poses.values()), list(streams.wrenches.values())


WRITERS: dict[str, tuple[str, Callable[..., None]]] = {
    "mcap-ros2": ("take.mcap", writers.write_mcap_ros2),
    "mcap-ros1": ("take.mcap", writers.write_mcap_ros1),
    "ros1bag": ("take.bag", writers.write_ros1_bag),
    "ros2bag-sqlite3": ("take", writers.write_ros2_bag),
    "ros2bag-mcap": ("take", lambda p, a, b: writers.write_ros2_bag(p, a, b, storage="mcap")),
    "csv-topics": ("take_csv", writers.write_topics_csv),
}


def _assert_same(a: Samples, b: Samples, atol: float = 1e-9) -> None:
    np.testing.assert_array_equal(a.t_ns, b.t_ns)
    for name in ("position", "quat_xyzw", "velocity", "angular_velocity", "force", "moment"):
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_allclose(x, y, rtol=0, atol=atol, err_msg=name)


def test_end_to_end_mcap_matches_the_in_memory_pipeline(tmp_path: Path) -> None:
    config, streams = _tongs_streams()
    path = tmp_path / "take.mcap"
    writers.write_mcap_ros2(path, *_write_all(streams))
    loaded = load_recording(path, config)
    assert loaded.format == "mcap" and loaded.path == path and loaded.config is config
    expected, _ = samples_from_streams(streams, config)
    _assert_same(loaded.samples, expected)
    assert set(loaded.summary.topics) == {
        "/mocap/object/pose", "/mocap/tongs_left/pose", "/mocap/tongs_right/pose",
        "/ft/left/wrench", "/ft/right/wrench"}
    json.dumps(loaded.summary.to_dict())


def test_end_to_end_missing_topic_in_a_real_file(tmp_path: Path) -> None:
    config, streams = _tongs_streams()
    path = tmp_path / "take.mcap"
    poses, wrenches = _write_all(streams)
    writers.write_mcap_ros2(path, poses, wrenches[:1])
    with pytest.raises(RecordingError, match=r"take\.mcap: topic /ft/right/wrench .*topics: "):
        load_recording(path, config)


def test_every_format_gives_the_same_samples(tmp_path: Path) -> None:
    config, streams = _tongs_streams()
    reference, _ = samples_from_streams(streams, config)
    for key, (name, write) in WRITERS.items():
        path = tmp_path / key / name
        path.parent.mkdir()
        write(path, *_write_all(streams))
        loaded = load_recording(path, config)
        _assert_same(loaded.samples, reference)
    # The wide CSV holds already-synchronised samples: written from the reference, it
    # loads back to the same samples (velocities recomputed from the same poses).
    assert reference.force is not None
    csv = tmp_path / "wide.csv"
    writers.write_wide_csv(csv, reference.t_ns, reference.position, reference.quat_xyzw,
                           reference.force, reference.moment)
    wide = load_recording(csv, config)
    assert wide.format == "csv"
    np.testing.assert_allclose(wide.samples.force, reference.force, rtol=0, atol=1e-12)
    np.testing.assert_allclose(wide.samples.position, reference.position, rtol=0, atol=1e-12)
    inner = slice(7, -7)  # away from the run ends, velocities agree
    np.testing.assert_allclose(wide.samples.velocity[inner], reference.velocity[inner],
                               rtol=0, atol=1e-9)
