"""Readers: structured view vs library decoding, message types, TF chains, MCAP layouts,
format detection, CSV dialects."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cgi_infer.core.rotations import matrices_from_quats_xyzw
from cgi_infer.io import writers
from cgi_infer.io.readers import READERS, detect_format, open_recording
from cgi_infer.io.readers import _mcap_fast as fast
from cgi_infer.io.readers._base import MessageReader
from cgi_infer.io.readers._decode import (
    decode_pose,
    decode_wrench,
    header_stamps,
    structured_view,
)
from cgi_infer.io.readers.csv_wide import seconds_text_to_ns
from cgi_infer.io.streams import PoseSource, PoseStream, WrenchStream
from tests.io.conftest import T0_NS, make_pose, make_wrench, msgdef, stamp, write_ros2_dicts


def _write(kind: str, path: Path, p: PoseStream, w: WrenchStream) -> Path:
    if kind == "mcap-ros2":
        writers.write_mcap_ros2(path / "r.mcap", [p], [w])
        return path / "r.mcap"
    if kind == "mcap-ros1":
        writers.write_mcap_ros1(path / "r.mcap", [p], [w])
        return path / "r.mcap"
    if kind == "ros1bag":
        writers.write_ros1_bag(path / "r.bag", [p], [w])
        return path / "r.bag"
    writers.write_ros2_bag(path / "bag", [p], [w])
    return path / "bag"


@pytest.mark.parametrize("kind", ["mcap-ros2", "mcap-ros1", "ros1bag", "ros2bag"])
def test_structured_view_equals_library_path(tmp_path: Path, kind: str) -> None:
    p, w = make_pose(60), make_wrench(50)
    reader = open_recording(_write(kind, tmp_path, p, w))
    assert isinstance(reader, MessageReader)
    raw, _ = reader.raw_topics([p.topic, w.topic])
    assert structured_view(raw[p.topic], 7) is not None  # the fast path applies
    assert structured_view(raw[w.topic], 6) is not None
    fast_p, lib_p = decode_pose(raw[p.topic]), decode_pose(raw[p.topic], force_library=True)
    fast_w, lib_w = decode_wrench(raw[w.topic]), decode_wrench(raw[w.topic], force_library=True)
    for a, b in ((fast_p.t_ns, lib_p.t_ns), (fast_p.position, lib_p.position),
                 (fast_p.quat_xyzw, lib_p.quat_xyzw), (fast_w.t_ns, lib_w.t_ns),
                 (fast_w.force, lib_w.force), (fast_w.torque, lib_w.torque)):
        np.testing.assert_array_equal(a, b)
    assert fast_p.frame_id == lib_p.frame_id == "world"
    np.testing.assert_array_equal(fast_p.position, p.position)
    np.testing.assert_array_equal(header_stamps(raw[p.topic]), p.t_ns)
    np.testing.assert_array_equal(header_stamps(raw[w.topic]), w.t_ns)


def _pose_dict(t: int, frame: str, v: np.ndarray[Any, Any]) -> dict[str, Any]:
    return {"header": {"stamp": stamp(t), "frame_id": frame},
            "pose": {"position": dict(zip("xyz", v[:3].tolist(), strict=True)),
                     "orientation": dict(zip("xyzw", v[3:].tolist(), strict=True))}}


def test_varying_frame_id_falls_back_to_library(tmp_path: Path) -> None:
    p = make_pose(30)
    vals = np.concatenate([p.position, p.quat_xyzw], axis=1)
    frames = ["a" if i % 3 else "a_longer_frame" for i in range(30)]
    msgs = [("/p", "geometry_msgs/msg/PoseStamped", int(t), _pose_dict(int(t), f, v))
            for t, f, v in zip(p.t_ns, frames, vals, strict=True)]
    path = tmp_path / "v.mcap"
    write_ros2_dicts(path, msgs)
    reader = open_recording(path)
    assert isinstance(reader, MessageReader)
    raw, _ = reader.raw_topics(["/p"])
    assert structured_view(raw["/p"], 7) is None
    got = reader.read([PoseSource("/p")], []).poses["/p"]
    np.testing.assert_array_equal(got.t_ns, p.t_ns)
    np.testing.assert_array_equal(got.position, p.position)
    np.testing.assert_array_equal(got.quat_xyzw, p.quat_xyzw)


def test_zero_stamp_uses_log_time_and_nan_is_kept(tmp_path: Path) -> None:
    v = np.array([1.0, np.nan, np.inf, 0.0, 0.0, 0.0, 1.0])
    msgs = [("/p", "geometry_msgs/msg/PoseStamped", T0_NS + k, _pose_dict(0 if k else 5, "w", v))
            for k in range(4)]
    path = tmp_path / "z.mcap"
    write_ros2_dicts(path, msgs)
    got = open_recording(path).read([PoseSource("/p")], []).poses["/p"]
    np.testing.assert_array_equal(got.t_ns, [5, T0_NS + 1, T0_NS + 2, T0_NS + 3])
    assert np.isnan(got.position[:, 1]).all() and np.isposinf(got.position[:, 2]).all()


def test_other_pose_types(tmp_path: Path) -> None:
    p = make_pose(12)
    msgs: list[tuple[str, str, int, dict[str, Any]]] = []
    for t, r, q in zip(p.t_ns.tolist(), p.position.tolist(), p.quat_xyzw.tolist(), strict=True):
        pose = {"position": dict(zip("xyz", r, strict=True)),
                "orientation": dict(zip("xyzw", q, strict=True))}
        hdr = {"stamp": stamp(t), "frame_id": "odom"}
        cov = {"pose": pose, "covariance": [0.0] * 36}
        msgs.append(("/odom", "nav_msgs/msg/Odometry", t, {
            "header": hdr, "child_frame_id": "base_link", "pose": cov,
            "twist": {"twist": {"linear": {"x": 1.0, "y": 0.0, "z": 0.0},
                                "angular": {"x": 0.0, "y": 0.0, "z": 0.0}},
                      "covariance": [0.0] * 36}}))
        msgs.append(("/amcl", "geometry_msgs/msg/PoseWithCovarianceStamped", t,
                     {"header": hdr, "pose": cov}))
        msgs.append(("/tr", "geometry_msgs/msg/TransformStamped", t, {
            "header": hdr, "child_frame_id": "tool",
            "transform": {"translation": dict(zip("xyz", r, strict=True)),
                          "rotation": dict(zip("xyzw", q, strict=True))}}))
    path = tmp_path / "types.mcap"
    write_ros2_dicts(path, msgs)
    got = open_recording(path).read([PoseSource("/odom"), PoseSource("/amcl"),
                                     PoseSource("/tr")], [])
    for topic, child in (("/odom", "base_link"), ("/amcl", ""), ("/tr", "tool")):
        s = got.poses[topic]
        np.testing.assert_array_equal(s.t_ns, p.t_ns)
        np.testing.assert_array_equal(s.position, p.position)
        np.testing.assert_array_equal(s.quat_xyzw, p.quat_xyzw)
        assert (s.frame_id, s.child_frame_id) == ("odom", child)


# ----------------------------------------------------------------------------- TF

def _rot_z(angle: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
    q = np.zeros((angle.shape[0], 4))
    q[:, 2], q[:, 3] = np.sin(angle / 2), np.cos(angle / 2)
    return q


def _hom(r: np.ndarray[Any, Any], q: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
    m = np.zeros((r.shape[0], 4, 4))
    m[:, :3, :3] = matrices_from_quats_xyzw(q)
    m[:, :3, 3] = r
    m[:, 3, 3] = 1.0
    return m


def _tf_msg(t: int, parent: str, child: str, r: list[float], q: list[float]) -> dict[str, Any]:
    return {"transforms": [{"header": {"stamp": stamp(t), "frame_id": parent},
                            "child_frame_id": child,
                            "transform": {"translation": dict(zip("xyz", r, strict=True)),
                                          "rotation": dict(zip("xyzw", q, strict=True))}}]}


def test_tf_chain_with_static_edge_and_interpolation(tmp_path: Path) -> None:
    """world -> a (/tf, 100 Hz), a -> b (/tf_static), b -> c (/tf, 30 Hz, uniform motion)."""
    tfm = "tf2_msgs/msg/TFMessage"
    t_a = T0_NS + np.arange(101, dtype=np.int64) * 10_000_000  # 1 s at 100 Hz
    t_c = T0_NS + np.arange(31, dtype=np.int64) * 33_333_333 + 1_000
    def wa(t: np.ndarray[Any, Any]) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]:
        s = (t - T0_NS) * 1e-9
        return np.stack([s, 0.5 * s, 0 * s + 0.2], 1), _rot_z(0.8 * s)
    def bc(t: np.ndarray[Any, Any]) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]:
        s = (t - T0_NS) * 1e-9  # linear position, constant angular rate: exact to interpolate
        return np.stack([0.1 + 0 * s, -0.3 * s, 0.05 * s], 1), _rot_z(-1.5 * s)
    r_ab, q_ab = np.array([[0.0, 0.2, 0.1]]), np.array([[0.0, np.sin(0.3), 0.0, np.cos(0.3)]])
    msgs = [("/tf_static", tfm, T0_NS, _tf_msg(T0_NS, "a", "b", r_ab[0].tolist(),
                                                q_ab[0].tolist()))]
    r, q = wa(t_a)
    msgs += [("/tf", tfm, int(t), _tf_msg(int(t), "/world", "a", r[i].tolist(), q[i].tolist()))
             for i, t in enumerate(t_a)]
    r, q = bc(t_c)
    msgs += [("/tf", tfm, int(t), _tf_msg(int(t), "b", "c", r[i].tolist(), q[i].tolist()))
             for i, t in enumerate(t_c)]
    msgs.sort(key=lambda m: m[2])
    path = tmp_path / "tf.mcap"
    write_ros2_dicts(path, msgs)
    got = open_recording(path).read(
        [PoseSource("/tf", "world", "c"), PoseSource("/tf", "c", "world")], [])
    fwd = got.poses["/tf:world->c"]
    # time base: the densest dynamic edge (world -> a), inside the span of b -> c
    want_t = t_a[(t_a >= t_c[0]) & (t_a <= t_c[-1])]
    np.testing.assert_array_equal(fwd.t_ns, want_t)
    m_wa, m_bc = _hom(*wa(want_t)), _hom(*bc(want_t))
    m_ab = np.repeat(_hom(r_ab, q_ab), want_t.shape[0], axis=0)
    want = m_wa @ m_ab @ m_bc
    got_m = _hom(fwd.position, fwd.quat_xyzw)
    np.testing.assert_allclose(got_m, want, atol=1e-9)
    inv = got.poses["/tf:c->world"]
    np.testing.assert_allclose(_hom(inv.position, inv.quat_xyzw), np.linalg.inv(want),
                               atol=1e-9)
    assert (fwd.frame_id, fwd.child_frame_id) == ("world", "c")


# ----------------------------------------------------------------------------- MCAP layouts

def _write_raw_mcap(path: Path, p: PoseStream, **options: Any) -> None:
    """PoseStamped MCAP by the plain mcap writer (payloads serialised by rosbags)."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    with path.open("wb") as f:
        w = Writer(f, **options)
        w.start("ros2", "test")
        sid = w.register_schema("geometry_msgs/msg/PoseStamped", "ros2msg",
                                msgdef("geometry_msgs/msg/PoseStamped").encode())
        cid = w.register_channel(p.topic, "cdr", sid)
        for i in range(len(p)):
            t = int(p.t_ns[i])
            msg = T["geometry_msgs/msg/PoseStamped"](
                header=T["std_msgs/msg/Header"](
                    stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
                    frame_id="world"),
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](*p.position[i].tolist()),
                    orientation=T["geometry_msgs/msg/Quaternion"](*p.quat_xyzw[i].tolist())))
            w.add_message(cid, log_time=t, data=bytes(store.serialize_cdr(
                msg, "geometry_msgs/msg/PoseStamped")), publish_time=t)
        w.finish()


@pytest.mark.parametrize("options", [
    {"use_chunking": False},
    {"chunk_size": 512, "index_types": 0, "use_summary_offsets": False},
    {"chunk_size": 700, "use_statistics": False},
    {"chunk_size": 400, "repeat_channels": False, "repeat_schemas": False},
], ids=["unchunked", "no-message-index", "no-statistics", "no-summary-channels"])
def test_mcap_layouts(tmp_path: Path, options: dict[str, Any]) -> None:
    from mcap.writer import IndexType

    if options.get("index_types") == 0:
        options = {**options, "index_types": IndexType.NONE}
    p = make_pose(75)
    path = tmp_path / "l.mcap"
    _write_raw_mcap(path, p, **options)
    reader = open_recording(path)
    assert reader.topics()[p.topic].count == 75
    got = reader.read([PoseSource(p.topic)], []).poses[p.topic]
    np.testing.assert_array_equal(got.t_ns, p.t_ns)
    np.testing.assert_array_equal(got.position, p.position)
    np.testing.assert_array_equal(got.quat_xyzw, p.quat_xyzw)


def test_library_fallback_gives_same_arrays(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                            ) -> None:
    p, w = make_pose(40), make_wrench(40)
    path = tmp_path / "f.mcap"
    writers.write_mcap_ros2(path, [p], [w], chunk_size=1024)
    ours = open_recording(path).read([PoseSource(p.topic)], [w.topic])

    def unusual(self: fast.Walker, *args: Any) -> None:
        raise fast.Unusual("pretend the walk met something new")

    monkeypatch.setattr(fast.Walker, "summary", unusual)
    monkeypatch.setattr(fast.Walker, "scan", unusual)
    reader = open_recording(path)
    lib = reader.read([PoseSource(p.topic)], [w.topic])
    assert reader._library  # type: ignore[attr-defined]
    np.testing.assert_array_equal(lib.poses[p.topic].position, ours.poses[p.topic].position)
    np.testing.assert_array_equal(lib.poses[p.topic].t_ns, p.t_ns)
    np.testing.assert_array_equal(lib.wrenches[w.topic].torque, w.torque)


def test_only_requested_topics_and_input_untouched(tmp_path: Path) -> None:
    p, w = make_pose(20), make_wrench(20)
    path = tmp_path / "r.mcap"
    writers.write_mcap_ros2(path, [p, make_pose(5, "/other")], [w])
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    mtime = path.stat().st_mtime_ns
    path.chmod(0o444)
    got = open_recording(path).read([PoseSource(p.topic)], [])
    assert list(got.poses) == [p.topic] and got.wrenches == {}
    assert set(got.topics) == {p.topic, "/other", w.topic}
    assert hashlib.sha256(path.read_bytes()).hexdigest() == digest
    assert path.stat().st_mtime_ns == mtime


# ----------------------------------------------------------------------------- detection

def test_detect_format(tmp_path: Path) -> None:
    p, w = make_pose(5), make_wrench(5)
    writers.write_mcap_ros2(tmp_path / "a.mcap", [p], [w])
    writers.write_ros1_bag(tmp_path / "a.bag", [p], [w])
    writers.write_ros2_bag(tmp_path / "bag2", [p], [w])
    writers.write_topics_csv(tmp_path / "csvs", [p], [w])
    writers.write_wide_csv(tmp_path / "w.csv", p.t_ns, p.position, p.quat_xyzw)
    shutil.copy(tmp_path / "a.mcap", tmp_path / "mcap_no_suffix")
    shutil.copy(tmp_path / "a.bag", tmp_path / "bag_no_suffix")
    one_csv = next((tmp_path / "csvs").glob("*.csv"))
    cases = {"a.mcap": "mcap", "a.bag": "ros1bag", "bag2": "ros2bag", "csvs": "csv-topics",
             "w.csv": "csv", "mcap_no_suffix": "mcap", "bag_no_suffix": "ros1bag",
             str(one_csv): "csv-topics"}
    for name, fmt in cases.items():
        assert detect_format(tmp_path / name) == fmt, name
        assert open_recording(tmp_path / name).format == fmt
    db3 = next((tmp_path / "bag2").glob("*.db3"))
    assert detect_format(db3) == "ros2bag"
    assert open_recording(db3).topics()[p.topic].count == 5
    assert set(READERS) == {"mcap", "ros1bag", "ros2bag", "csv", "csv-topics"}
    # forced format
    assert open_recording(tmp_path / "mcap_no_suffix", "mcap").topics()[w.topic].count == 5


# ----------------------------------------------------------------------------- CSV

def test_seconds_text_rounds_to_nearest_ns() -> None:
    text = np.array(["1700000000.123456789", "0.0000000015", "1.9999999996", "-0.5",
                     "12", "3.25", "1e-9", "1700000000.1234567894"])
    np.testing.assert_array_equal(seconds_text_to_ns(text), [
        1_700_000_000_123_456_789, 2, 2_000_000_000, -500_000_000, 12_000_000_000,
        3_250_000_000, 1, 1_700_000_000_123_456_789])


def test_wide_csv_any_column_order(tmp_path: Path) -> None:
    path = tmp_path / "o.csv"
    path.write_text("qw,t,px,py,pz,qx,qy,qz,extra\n1,0.5,1,2,3,0,0,0,x\n1,0.75,4,5,6,0,0,0,y\n")
    got = open_recording(path).read([], []).poses["object"]
    np.testing.assert_array_equal(got.t_ns, [500_000_000, 750_000_000])
    np.testing.assert_array_equal(got.position, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(got.quat_xyzw, [[0, 0, 0, 1], [0, 0, 0, 1]])


def test_csv_topics_rostopic_dialect(tmp_path: Path) -> None:
    """``rostopic echo -p /ft/wrench > ft-wrench.csv``: %time and stamps in integer ns."""
    path = tmp_path / "ft-wrench.csv"
    path.write_text(
        "%time,field.header.seq,field.header.stamp,field.header.frame_id,field.wrench.force.x,"
        "field.wrench.force.y,field.wrench.force.z,field.wrench.torque.x,field.wrench.torque.y,"
        "field.wrench.torque.z\n"
        "1700000000500000000,1,1700000000400000001,ft,1.5,2,3,0.1,0.2,0.3\n"
        "1700000000600000000,2,0,ft,-1,-2,-3,-0.1,-0.2,-0.3\n")
    reader = open_recording(path)
    assert reader.format == "csv-topics"
    assert reader.topics()["/ft/wrench"].msgtype == "geometry_msgs/WrenchStamped"
    got = reader.read([], ["/ft/wrench"]).wrenches["/ft/wrench"]
    np.testing.assert_array_equal(got.t_ns, [1700000000400000001, 1700000000600000000])
    np.testing.assert_array_equal(got.force, [[1.5, 2, 3], [-1, -2, -3]])
    np.testing.assert_array_equal(got.torque, [[0.1, 0.2, 0.3], [-0.1, -0.2, -0.3]])
    assert got.frame_id == "ft"
