"""Bad input: every case raises RecordingError with a one-line message naming the file
(and the topic where it applies), or, for a truncated MCAP, recovers with a warning."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from cgi_infer.io import writers
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.readers import detect_format, open_recording
from cgi_infer.io.readers._mcap_fast import MAGIC, OP_CHUNK
from cgi_infer.io.streams import PoseSource
from tests.io.conftest import make_pose, make_wrench


def _one_line(err: pytest.ExceptionInfo[RecordingError], *parts: str) -> None:
    msg = str(err.value)
    assert "\n" not in msg
    for part in parts:
        assert part in msg, (part, msg)


def _chunk_offsets(data: bytes) -> list[int]:
    """File offsets of the chunk records (an independent little walk of the data section)."""
    pos, out = len(MAGIC), []
    while pos + 9 <= len(data):
        op, ln = struct.unpack_from("<BQ", data, pos)
        if op == OP_CHUNK:
            out.append(pos)
        if op == 0x0F:  # data end
            break
        pos += 9 + ln
    return out


@pytest.fixture
def big_mcap(tmp_path: Path) -> Path:
    path = tmp_path / "big.mcap"
    writers.write_mcap_ros2(path, [make_pose(400)], [make_wrench(400)], chunk_size=4096)
    return path


def test_truncated_mcap_recovers_prefix_with_warning(tmp_path: Path, big_mcap: Path) -> None:
    data = big_mcap.read_bytes()
    chunks = _chunk_offsets(data)
    assert len(chunks) > 4
    cut = chunks[3] + 50  # inside the fourth chunk
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:cut])
    reader = open_recording(path)
    got = reader.read([PoseSource("/mocap/object/pose")], ["/ft/wrench"])
    full = make_pose(400)
    n = len(got.poses["/mocap/object/pose"])
    assert 0 < n < 400
    np.testing.assert_array_equal(got.poses["/mocap/object/pose"].t_ns, full.t_ns[:n])
    np.testing.assert_array_equal(got.poses["/mocap/object/pose"].position, full.position[:n])
    assert len(got.warnings) == 1
    assert str(path) in got.warnings[0] and f"last {cut - chunks[3]} bytes" in got.warnings[0]


def test_damaged_compressed_chunk(tmp_path: Path, big_mcap: Path) -> None:
    data = bytearray(big_mcap.read_bytes())
    at = _chunk_offsets(bytes(data))[1]
    for k in range(80, 120):  # inside the compressed records of the second chunk
        data[at + k] ^= 0x5A
    path = tmp_path / "bad.mcap"
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError) as err:
        open_recording(path).read([PoseSource("/mocap/object/pose")], [])
    _one_line(err, str(path), "damaged", f"byte {at}")


def test_empty_file(tmp_path: Path) -> None:
    for name in ("e.mcap", "e.bag", "e.csv", "e"):
        path = tmp_path / name
        path.write_bytes(b"")
        with pytest.raises(RecordingError) as err:
            open_recording(path).read([PoseSource("/p")], [])
        _one_line(err, str(path), "empty")


def test_not_a_recording(tmp_path: Path) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("just some notes\n" * 10)
    with pytest.raises(RecordingError) as err:
        open_recording(text).topics()
    _one_line(err, str(text), "not an MCAP")
    bag = tmp_path / "notes.bag"
    bag.write_text("hello\n" * 10)
    with pytest.raises(RecordingError) as err:
        open_recording(bag).topics()
    _one_line(err, str(bag))
    blob = tmp_path / "blob.dat"
    blob.write_bytes(bytes(range(256)))
    with pytest.raises(RecordingError) as err:
        detect_format(blob)
    _one_line(err, str(blob), "not a recording")
    folder = tmp_path / "empty_dir"
    folder.mkdir()
    with pytest.raises(RecordingError) as err:
        open_recording(folder)
    _one_line(err, str(folder))


def test_missing_file(tmp_path: Path) -> None:
    for name in ("none.mcap", "none.bag", "none"):
        with pytest.raises(RecordingError) as err:
            open_recording(tmp_path / name)
        _one_line(err, str(tmp_path / name), "no such file")


@pytest.mark.parametrize("fmt", ["mcap", "ros1bag", "ros2bag", "csv-topics"])
def test_absent_topic_lists_the_topics(tmp_path: Path, fmt: str) -> None:
    p, w = make_pose(5), make_wrench(5)
    path = {"mcap": tmp_path / "a.mcap", "ros1bag": tmp_path / "a.bag",
            "ros2bag": tmp_path / "bag", "csv-topics": tmp_path / "csvs"}[fmt]
    {"mcap": writers.write_mcap_ros2, "ros1bag": writers.write_ros1_bag,
     "ros2bag": writers.write_ros2_bag, "csv-topics": writers.write_topics_csv}[fmt](
        path, [p], [w])
    reader = open_recording(path)
    with pytest.raises(RecordingError) as err:
        reader.read([PoseSource("/mocap/missing")], [])
    _one_line(err, str(path), "/mocap/missing", p.topic, w.topic)
    with pytest.raises(RecordingError) as err:
        reader.read([], ["/ft/missing"])
    _one_line(err, str(path), "/ft/missing", p.topic)


@pytest.mark.parametrize("fmt", ["mcap", "ros1bag", "csv-topics"])
def test_wrong_type_for_the_request(tmp_path: Path, fmt: str) -> None:
    p, w = make_pose(5), make_wrench(5)
    path = {"mcap": tmp_path / "a.mcap", "ros1bag": tmp_path / "a.bag",
            "csv-topics": tmp_path / "csvs"}[fmt]
    {"mcap": writers.write_mcap_ros2, "ros1bag": writers.write_ros1_bag,
     "csv-topics": writers.write_topics_csv}[fmt](path, [p], [w])
    reader = open_recording(path)
    with pytest.raises(RecordingError) as err:
        reader.read([PoseSource(w.topic)], [])  # a WrenchStamped topic asked as a pose
    _one_line(err, str(path), w.topic, "WrenchStamped", "pose")
    with pytest.raises(RecordingError) as err:
        reader.read([], [p.topic])
    _one_line(err, str(path), p.topic, "PoseStamped", "wrench")
    with pytest.raises(RecordingError) as err:
        reader.read([PoseSource(p.topic, "world", "object")], [])
    _one_line(err, str(path), p.topic)


def test_tf_frames_not_connected(tmp_path: Path) -> None:
    from tests.io.conftest import T0_NS, write_ros2_dicts
    from tests.io.test_readers import _tf_msg

    path = tmp_path / "tf.mcap"
    write_ros2_dicts(path, [("/tf", "tf2_msgs/msg/TFMessage", T0_NS + i,
                             _tf_msg(T0_NS + i, "world", "a", [0, 0, 0], [0, 0, 0, 1]))
                            for i in range(3)])
    with pytest.raises(RecordingError) as err:
        open_recording(path).read([PoseSource("/tf", "world", "nowhere")], [])
    _one_line(err, str(path), "/tf", "nowhere", "a, world")


def test_bad_wide_csv(tmp_path: Path) -> None:
    path = tmp_path / "w.csv"
    path.write_text("t,px,py,pz,qx,qy,qz,qw,fx,fy\n0,1,2,3,0,0,0,1,1,1\n")
    with pytest.raises(RecordingError) as err:
        open_recording(path).read([], [])
    _one_line(err, str(path), "fz")
    path.write_text("t,px,py,pz,qx,qy,qz,qw\n0,1,2,3,0,0,0,1\n0.1,1,x,3,0,0,0,1\n")
    with pytest.raises(RecordingError) as err:
        open_recording(path).read([], [])
    _one_line(err, str(path), "line 3", "py")
    path.write_text("t,px,py,pz,qx,qy,qz,qw\n0,1,2,3,0,0,0\n")
    with pytest.raises(RecordingError) as err:
        open_recording(path).read([], [])
    _one_line(err, str(path), "line 2")


def test_damaged_summary_falls_back_to_scan(tmp_path: Path, big_mcap: Path) -> None:
    data = bytearray(big_mcap.read_bytes())
    foot = len(data) - len(MAGIC) - 29
    (sum_start,) = struct.unpack_from("<Q", data, foot + 9)
    data[sum_start : sum_start + 1] = b"\x08"  # first summary record now a bogus chunk index
    data[sum_start + 1 : sum_start + 9] = struct.pack("<Q", 2**40)
    path = tmp_path / "s.mcap"
    path.write_bytes(bytes(data))
    got = open_recording(path).read([PoseSource("/mocap/object/pose")], [])
    np.testing.assert_array_equal(got.poses["/mocap/object/pose"].t_ns, make_pose(400).t_ns)
