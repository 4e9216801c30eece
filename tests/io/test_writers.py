"""Writers: round trips through every format, checks by the libraries' own readers, and
no partial output on failure."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from cgi_infer.io import writers
from cgi_infer.io.errors import IoError
from cgi_infer.io.readers import open_recording
from cgi_infer.io.streams import PoseSource, PoseStream, WrenchStream
from tests.io.conftest import make_pose, make_wrench

Writer = Callable[[Path, list[PoseStream], list[WrenchStream]], None]

FORMATS: dict[str, tuple[str, Writer]] = {
    "mcap-ros2-zstd": ("rec.mcap", lambda p, a, b: writers.write_mcap_ros2(p, a, b)),
    "mcap-ros2-lz4": ("rec.mcap", lambda p, a, b: writers.write_mcap_ros2(p, a, b, "lz4")),
    "mcap-ros2-none": ("rec.mcap", lambda p, a, b: writers.write_mcap_ros2(p, a, b, "none")),
    "mcap-ros2-numpy": ("rec.mcap", lambda p, a, b: writers.write_mcap_ros2(
        p, a, b, encoder="numpy", chunk_size=2048)),
    "mcap-ros1": ("rec.mcap", lambda p, a, b: writers.write_mcap_ros1(p, a, b)),
    "ros1bag": ("rec.bag", writers.write_ros1_bag),
    "ros2bag-sqlite3": ("rec_bag", writers.write_ros2_bag),
    "ros2bag-mcap": ("rec_bag", lambda p, a, b: writers.write_ros2_bag(p, a, b, "mcap")),
    "csv-topics": ("rec_csv", writers.write_topics_csv),
}


@pytest.mark.parametrize("name", list(FORMATS))
def test_round_trip_every_format(tmp_path: Path, name: str) -> None:
    fname, write = FORMATS[name]
    p1, p2 = make_pose(90, "/mocap/object/pose", 3), make_pose(70, "/mocap/tongs/pose", 4, "map")
    w1 = make_wrench(110, "/ft/left/wrench")
    path = tmp_path / fname
    write(path, [p1, p2], [w1])
    assert sorted(x.name for x in tmp_path.iterdir()) == [fname]  # no temp files left
    reader = open_recording(path)
    topics = reader.topics()
    assert {t: topics[t].count for t in topics} == {p1.topic: 90, p2.topic: 70, w1.topic: 110}
    got = reader.read([PoseSource(p1.topic), PoseSource(p2.topic)], [w1.topic])
    for want in (p1, p2):
        g = got.poses[want.topic]
        np.testing.assert_array_equal(g.t_ns, want.t_ns)
        assert g.t_ns.dtype == np.int64
        np.testing.assert_allclose(g.position, want.position, rtol=0, atol=1e-9)
        np.testing.assert_allclose(g.quat_xyzw, want.quat_xyzw, rtol=0, atol=1e-9)
        assert g.frame_id == want.frame_id
    g = got.wrenches[w1.topic]
    np.testing.assert_array_equal(g.t_ns, w1.t_ns)
    np.testing.assert_allclose(g.force, w1.force, rtol=0, atol=1e-9)
    np.testing.assert_allclose(g.torque, w1.torque, rtol=0, atol=1e-9)
    assert g.frame_id == w1.frame_id
    assert not got.object_frame_wrench


def test_wide_csv_round_trip(tmp_path: Path) -> None:
    p, w = make_pose(80), make_wrench(80)
    path = tmp_path / "take.csv"
    writers.write_wide_csv(path, p.t_ns, p.position, p.quat_xyzw, w.force, w.torque)
    assert path.read_text().splitlines()[0] == "t,px,py,pz,qx,qy,qz,qw,fx,fy,fz,mx,my,mz"
    got = open_recording(path).read([PoseSource("/whatever")], ["/ignored"])
    assert got.format == "csv" and got.object_frame_wrench
    np.testing.assert_array_equal(got.poses["object"].t_ns, p.t_ns)
    np.testing.assert_allclose(got.poses["object"].position, p.position, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.poses["object"].quat_xyzw, p.quat_xyzw, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(got.wrenches["object"].t_ns, p.t_ns)
    np.testing.assert_allclose(got.wrenches["object"].force, w.force, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.wrenches["object"].torque, w.torque, rtol=0, atol=1e-9)


def test_wide_csv_kinematics_only(tmp_path: Path) -> None:
    p = make_pose(20)
    path = tmp_path / "kin.csv"
    writers.write_wide_csv(path, p.t_ns, p.position, p.quat_xyzw)
    got = open_recording(path).read([PoseSource("x")], [])
    assert got.wrenches == {}
    np.testing.assert_array_equal(got.poses["object"].t_ns, p.t_ns)


def test_mcap_ros2_checked_by_mcap_ros2_reader(tmp_path: Path) -> None:
    """The library decoder reads back what the writer wrote (independent of our reader)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    p, w = make_pose(40), make_wrench(30)
    for enc in ("library", "numpy"):
        path = tmp_path / f"{enc}.mcap"
        writers.write_mcap_ros2(path, [p], [w], encoder=enc)  # type: ignore[arg-type]
        px, fz, stamps = [], [], []
        with path.open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, channel, message, ros_msg in reader.iter_decoded_messages():
                if channel.topic == p.topic:
                    px.append(ros_msg.pose.position.x)
                    h = ros_msg.header
                    stamps.append(h.stamp.sec * 1_000_000_000 + h.stamp.nanosec)
                    assert h.frame_id == "world"
                    assert message.log_time == stamps[-1]
                else:
                    fz.append(ros_msg.wrench.force.z)
        np.testing.assert_array_equal(px, p.position[:, 0])
        np.testing.assert_array_equal(fz, w.force[:, 2])
        np.testing.assert_array_equal(stamps, p.t_ns)


def test_ros1_bag_checked_by_rosbags(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    p = make_pose(25)
    path = tmp_path / "x.bag"
    writers.write_ros1_bag(path, [p], [])
    with AnyReader([path]) as r:
        msgs = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages()]
    np.testing.assert_array_equal([m.pose.orientation.w for m in msgs], p.quat_xyzw[:, 3])
    np.testing.assert_array_equal(
        [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs], p.t_ns)


def test_failed_write_leaves_no_file(tmp_path: Path) -> None:
    p = make_pose(10)
    bad = PoseStream(p.topic, p.t_ns[:5], p.position, p.quat_xyzw)  # 5 stamps, 10 rows
    with pytest.raises(IoError):
        writers.write_wide_csv(tmp_path / "a.csv", bad.t_ns, bad.position, bad.quat_xyzw)
    with pytest.raises(IoError):
        writers.write_mcap_ros2(tmp_path / "a.mcap", [bad], [], encoder="numpy")
    with pytest.raises(IoError):
        writers.write_topics_csv(tmp_path / "dir", [bad], [])
    assert list(tmp_path.iterdir()) == []


def test_existing_output_is_replaced_whole(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    writers.write_mcap_ros2(path, [make_pose(10)], [])
    writers.write_mcap_ros2(path, [make_pose(7)], [])
    assert open_recording(path).topics()["/mocap/object/pose"].count == 7
