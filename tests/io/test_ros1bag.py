"""The ROS 1 bag reader of our own (:mod:`cgi_infer.io.readers._ros1bag`): the same arrays
as the rosbags reader on bags written by rosbags (none / bz2 / lz4 chunks), on the sample
and the real bags; bags built record by record from the format specification (a
connection record repeated in every chunk, no index data, mixed header layouts, no index
section); damaged and hostile bags fail with one line naming the file."""

from __future__ import annotations

import bz2
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cgi_infer.io import writers
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.readers import Ros1BagReader, open_recording
from cgi_infer.io.readers import _ros1bag as rb
from cgi_infer.io.readers.bag import RosbagsRos1BagReader
from cgi_infer.io.streams import PoseSource, PoseStream, RecordingStreams, WrenchStream
from tests.io.conftest import make_pose, make_wrench

ROOT = Path(__file__).resolve().parents[2]
SAMPLE_BAG = ROOT / "sample_data" / "hinge_ros1.bag"
REAL = ROOT.parent / "shared" / "real_data" / "evo"

POSES = [make_pose(700), make_pose(300, topic="/b/pose", seed=5, frame_id="")]
WRENCHES = [make_wrench(1500),
            make_wrench(400, topic="/w2", seed=9, frame_id="a_longer_sensor_frame")]
SOURCES = [PoseSource(p.topic) for p in POSES]
TOPICS = [w.topic for w in WRENCHES]


def _one_line(err: pytest.ExceptionInfo[RecordingError], *parts: str) -> str:
    msg = str(err.value)
    assert "\n" not in msg
    for part in parts:
        assert part in msg, (part, msg)
    return msg


def assert_same(a: RecordingStreams, b: RecordingStreams) -> None:
    """Identical streams (stamps, values, frames) in ``a`` and ``b``."""
    assert a.poses.keys() == b.poses.keys() and a.wrenches.keys() == b.wrenches.keys()
    for k, p in a.poses.items():
        q = b.poses[k]
        assert (p.frame_id, p.child_frame_id) == (q.frame_id, q.child_frame_id)
        for x, y in ((p.t_ns, q.t_ns), (p.position, q.position), (p.quat_xyzw, q.quat_xyzw)):
            assert x.dtype == y.dtype
            np.testing.assert_array_equal(x, y)
    for k, w in a.wrenches.items():
        v = b.wrenches[k]
        assert w.frame_id == v.frame_id
        for x, y in ((w.t_ns, v.t_ns), (w.force, v.force), (w.torque, v.torque)):
            assert x.dtype == y.dtype
            np.testing.assert_array_equal(x, y)


def assert_written(got: RecordingStreams, poses: list[PoseStream],
                   wrenches: list[WrenchStream]) -> None:
    for p in poses:
        g = got.poses[p.topic]
        assert g.frame_id == p.frame_id
        np.testing.assert_array_equal(g.t_ns, p.t_ns)
        np.testing.assert_array_equal(g.position, p.position)
        np.testing.assert_array_equal(g.quat_xyzw, p.quat_xyzw)
    for w in wrenches:
        h = got.wrenches[w.topic]
        assert h.frame_id == w.frame_id
        np.testing.assert_array_equal(h.t_ns, w.t_ns)
        np.testing.assert_array_equal(h.force, w.force)
        np.testing.assert_array_equal(h.torque, w.torque)


# --------------------------------------------------------------------- rosbags' bags
@pytest.mark.parametrize("compression", ["none", "bz2", "lz4"])
def test_same_arrays_as_rosbags(tmp_path: Path, compression: str) -> None:
    path = tmp_path / f"r_{compression}.bag"
    writers.write_ros1_bag(path, POSES, WRENCHES, compression, chunk_size=4096)
    with path.open("rb") as f:
        bag = rb.Ros1Bag(f, str(path))
        idx = bag.index()
        assert len(idx.chunks) > 20  # many chunks, each read on its own
        fields, _, _ = bag.record_at(idx.chunks[0].pos)
        assert fields["compression"] == compression.encode()
    ours, ref = Ros1BagReader(path), RosbagsRos1BagReader(path)
    assert ours.topics() == ref.topics()
    assert {t: i.count for t, i in ours.topics().items()} == {
        s.topic: len(s) for s in (*POSES, *WRENCHES)}
    got = ours.read(SOURCES, TOPICS)
    assert_same(got, ref.read(SOURCES, TOPICS))
    assert_written(got, POSES, WRENCHES)
    raw_ours, _ = ours.raw_topics(TOPICS)
    raw_ref, _ = ref.raw_topics(TOPICS)
    for t in TOPICS:
        assert raw_ours[t].data == raw_ref[t].data
        np.testing.assert_array_equal(raw_ours[t].log_ns, raw_ref[t].log_ns)


def test_registry_uses_our_reader() -> None:
    assert isinstance(open_recording(SAMPLE_BAG), Ros1BagReader)


def _compare_all(path: Path) -> None:
    ours, ref = Ros1BagReader(path), RosbagsRos1BagReader(path)
    topics = ours.topics()
    assert topics == ref.topics()
    raw_ours, _ = ours.raw_topics(list(topics))
    raw_ref, _ = ref.raw_topics(list(topics))
    for t in topics:
        assert raw_ours[t].data == raw_ref[t].data, t
        np.testing.assert_array_equal(raw_ours[t].offsets, raw_ref[t].offsets)
        np.testing.assert_array_equal(raw_ours[t].log_ns, raw_ref[t].log_ns)
    poses = [PoseSource(t) for t, i in topics.items() if "TFMessage" not in i.msgtype
             and "Wrench" not in i.msgtype]
    wrenches = [t for t, i in topics.items() if "Wrench" in i.msgtype]
    if poses or wrenches:
        assert_same(ours.read(poses, wrenches), ref.read(poses, wrenches))


def test_sample_bag_as_rosbags_reads_it() -> None:
    _compare_all(SAMPLE_BAG)


@pytest.mark.skipif(not REAL.is_dir(), reason=f"{REAL} not found")
@pytest.mark.parametrize("name", ["ROS_example.bag", "tf_example.bag"])
def test_real_bags_as_rosbags_reads_them(name: str) -> None:
    path = REAL / name
    if not path.is_file():
        pytest.skip(f"{path} not found")
    _compare_all(path)


def test_simulated_bag(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cgi_infer.cli.main import app

    out = tmp_path / "sim"
    r = CliRunner().invoke(app, ["simulate", "--out", str(out), "--type", "prismatic",
                                 "--seed", "3", "--format", "ros1bag"])
    assert r.exit_code == 0, r.output
    bags = sorted(out.rglob("*.bag"))
    assert bags
    _compare_all(bags[0])


def test_unrequested_topics_are_skipped(tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """A topic recorded after the others: its chunks are never decompressed when it is
    not asked for, and no message of another topic is gathered."""
    late = make_pose(600, topic="/late/pose", seed=4)
    late = PoseStream(late.topic, late.t_ns + 100_000_000_000, late.position,
                      late.quat_xyzw, frame_id="world")
    path = tmp_path / "r.bag"
    writers.write_ros1_bag(path, [POSES[0], late], [WRENCHES[0]], "bz2", chunk_size=4096)
    decompressed: list[int] = []
    gathered: list[int] = []
    real_decompress, real_messages = rb.Ros1Bag._decompress, rb.Ros1Bag.messages

    def spy_decompress(self: rb.Ros1Bag, fields: Any, at: int, dlen: int, pos: int) -> bytes:
        decompressed.append(pos)
        return real_decompress(self, fields, at, dlen, pos)

    def spy_messages(self: rb.Ros1Bag, buf: bytes, starts: Any, conn: int,
                     pos: int) -> rb.Messages:
        gathered.append(conn)
        return real_messages(self, buf, starts, conn, pos)

    monkeypatch.setattr(rb.Ros1Bag, "_decompress", spy_decompress)
    monkeypatch.setattr(rb.Ros1Bag, "messages", spy_messages)
    reader = Ros1BagReader(path)
    idx = reader._bag_index()
    got = reader.read([PoseSource(POSES[0].topic)], [])
    assert_written(got, [POSES[0]], [])
    late_conn = next(c for c, conn in idx.connections.items() if conn.topic == late.topic)
    late_only = [ch.pos for ch in idx.chunks if set(ch.counts) == {late_conn}]
    assert len(late_only) > 10
    assert not set(late_only) & set(decompressed)
    assert len(decompressed) < len(idx.chunks)
    pose_conn = next(c for c, conn in idx.connections.items() if conn.topic == POSES[0].topic)
    assert set(gathered) == {pose_conn}


def test_small_batches(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from cgi_infer.io.readers import bag as bag_reader

    monkeypatch.setattr(bag_reader, "BATCH_MESSAGES", 97)
    path = tmp_path / "r.bag"
    writers.write_ros1_bag(path, POSES, WRENCHES, "lz4", chunk_size=50_000)
    reader = Ros1BagReader(path)
    sizes = [len(raw) for b in reader.raw_batches(TOPICS, []) if b is not None
             for _t, _p, raw in [b]]
    assert max(sizes) == 97 and sum(sizes) == sum(len(w) for w in WRENCHES)
    assert_written(reader.read(SOURCES, TOPICS), POSES, WRENCHES)


def test_unknown_compression_name_of_writer(tmp_path: Path) -> None:
    from cgi_infer.io.errors import IoError

    with pytest.raises(IoError):
        writers.write_ros1_bag(tmp_path / "x.bag", POSES, WRENCHES, "zstd")


# --------------------------------------------------------------------- bags by hand
def _field(name: str, value: bytes) -> bytes:
    item = name.encode() + b"=" + value
    return struct.pack("<I", len(item)) + item


def _record(fields: list[tuple[str, bytes]], data: bytes) -> bytes:
    head = b"".join(_field(n, v) for n, v in fields)
    return struct.pack("<I", len(head)) + head + struct.pack("<I", len(data)) + data


def _u32(v: int) -> bytes:
    return struct.pack("<I", v)


def _time(t_ns: int) -> bytes:
    return struct.pack("<II", *divmod(t_ns, 1_000_000_000))


def _conn_record(conn: int, topic: str, msgtype: str) -> bytes:
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    text, md5 = store.generate_msgdef(msgtype, ros_version=1)
    header = b"".join([_field("topic", topic.encode()),
                       _field("type", msgtype.replace("/msg/", "/").encode()),
                       _field("md5sum", md5.encode()),
                       _field("message_definition", text.encode())])
    return _record([("op", b"\x07"), ("conn", _u32(conn)), ("topic", topic.encode())], header)


def _payloads(s: PoseStream | WrenchStream) -> list[bytes]:
    from cgi_infer.io.writers import _rosbags_msg, _store

    store = _store(ros1=True)
    name = ("geometry_msgs/msg/PoseStamped" if isinstance(s, PoseStream)
            else "geometry_msgs/msg/WrenchStamped")
    return [bytes(store.serialize_ros1(_rosbags_msg(store, s, i, ros1=True), name))
            for i in range(len(s))]


def build_bag(streams: list[PoseStream | WrenchStream], *, per_chunk: int = 40,
              compression: str = "none", conn_in_every_chunk: bool = True,
              index_data: bool = True, mixed_headers: bool = False,
              index_section: bool = True) -> bytes:
    """A ROS 1 bag built from the format specification, record by record."""
    types = {PoseStream: "geometry_msgs/msg/PoseStamped",
             WrenchStream: "geometry_msgs/msg/WrenchStamped"}
    events = sorted((int(t), k, i) for k, s in enumerate(streams)
                    for i, t in enumerate(s.t_ns.tolist()))
    payloads = [_payloads(s) for s in streams]
    conns = [_conn_record(k, s.topic, types[type(s)]) for k, s in enumerate(streams)]
    body = b""
    infos: list[tuple[int, dict[int, int], int, int]] = []
    seen: set[int] = set()
    chunks = []
    for c0 in range(0, len(events), per_chunk):
        part = events[c0 : c0 + per_chunk]
        recs = b""
        index: dict[int, list[tuple[int, int]]] = {}
        in_chunk: set[int] = set()
        for j, (t, k, i) in enumerate(part):
            if k not in seen or (conn_in_every_chunk and k not in in_chunk):
                recs += conns[k]
            seen.add(k)
            in_chunk.add(k)
            fields = [("op", b"\x02"), ("conn", _u32(k)), ("time", _time(t))]
            if mixed_headers and j % 2:
                fields = [fields[2], fields[0], fields[1]]
            index.setdefault(k, []).append((t, len(recs)))
            recs += _record(fields, payloads[k][i])
        data = {"none": lambda b: b, "bz2": bz2.compress}[compression](recs)
        chunk = _record([("op", b"\x05"), ("compression", compression.encode()),
                         ("size", _u32(len(recs)))], data)
        after = b""
        if index_data:
            for k, entries in sorted(index.items()):
                after += _record([("op", b"\x04"), ("ver", _u32(1)), ("conn", _u32(k)),
                                  ("count", _u32(len(entries)))],
                                 b"".join(_time(t) + _u32(o) for t, o in entries))
        chunks.append((chunk, after, {k: len(v) for k, v in index.items()}, part[0][0],
                       part[-1][0]))

    def bag_header(index_pos: int) -> bytes:  # 4096 bytes of header and padding
        fields = [("op", b"\x03"), ("index_pos", struct.pack("<Q", index_pos)),
                  ("conn_count", _u32(len(streams))), ("chunk_count", _u32(len(chunks)))]
        return _record(fields, b" " * (4096 - len(_record(fields, b""))))

    first = 13 + len(bag_header(0))
    pos = first
    for chunk, after, counts, t0, t1 in chunks:
        infos.append((pos, counts, t0, t1))
        body += chunk + after
        pos += len(chunk) + len(after)
    index_pos = pos if index_section else 0
    tail = b""
    if index_section:
        tail += b"".join(conns)
        for cpos, counts, t0, t1 in infos:
            tail += _record([("op", b"\x06"), ("ver", _u32(1)),
                             ("chunk_pos", struct.pack("<Q", cpos)),
                             ("start_time", _time(t0)), ("end_time", _time(t1)),
                             ("count", _u32(len(counts)))],
                            b"".join(_u32(k) + _u32(n) for k, n in sorted(counts.items())))
    return b"#ROSBAG V2.0\n" + bag_header(index_pos) + body + tail


HAND = [POSES[0], WRENCHES[0], POSES[1]]


@pytest.mark.parametrize("options", [
    {},
    {"compression": "bz2"},
    {"index_data": False},
    {"mixed_headers": True},
    {"index_section": False},
    {"index_section": False, "index_data": False, "compression": "bz2"},
])
def test_bag_built_from_the_specification(tmp_path: Path, options: dict[str, Any]) -> None:
    """Connection records repeated in every chunk, index data missing (the chunk's records
    walked), message headers in two field orders (checked record by record), no index
    section (one pass over the file): the arrays written, the counts of the topics."""
    path = tmp_path / "hand.bag"
    path.write_bytes(build_bag(HAND, **options))
    reader = open_recording(path)
    assert isinstance(reader, Ros1BagReader)
    assert {t: i.count for t, i in reader.topics().items()} == {s.topic: len(s) for s in HAND}
    assert reader.topics()[POSES[0].topic].msgtype == "geometry_msgs/msg/PoseStamped"
    got = reader.read(SOURCES, [WRENCHES[0].topic])
    assert_written(got, POSES, [WRENCHES[0]])
    if options.get("index_section", True) and options.get("index_data", True):
        # (rosbags needs both: it refuses a bag without its index data records)
        assert_same(got, RosbagsRos1BagReader(path).read(SOURCES, [WRENCHES[0].topic]))


# --------------------------------------------------------------------- damage
def _fails(tmp_path: Path, data: bytes, *parts: str) -> str:
    path = tmp_path / "bad.bag"
    path.write_bytes(data)
    with pytest.raises(RecordingError) as err:
        open_recording(path).read(SOURCES, [WRENCHES[0].topic])
    return _one_line(err, str(path), *parts)


def _patch(data: bytes, old: bytes, new: bytes, count: int = 1) -> bytes:
    assert len(old) == len(new) and old in data
    return data.replace(old, new, count)


def test_truncated_files(tmp_path: Path) -> None:
    """A bag cut short (its index section lost or cut) is read chunk by chunk up to the
    cut: the complete chunks' messages, the counts of what was read, one warning; cut
    inside the bag header it is not a bag."""
    data = build_bag(HAND)
    path = tmp_path / "cut.bag"
    for frac in (0.3, 0.6, 0.97, 0.999):
        path.write_bytes(data[: int(len(data) * frac)])
        reader = open_recording(path)
        got = reader.read(SOURCES, [WRENCHES[0].topic])
        n = {s.topic: len(s) for s in (*got.poses.values(), *got.wrenches.values())}
        assert {t: i.count for t, i in reader.topics().items() if t in n} == n
        assert 0 < n[POSES[0].topic] <= len(POSES[0])
        if frac < 0.9:
            assert n[POSES[0].topic] < len(POSES[0])
        for p in POSES:
            k = n[p.topic]
            np.testing.assert_array_equal(got.poses[p.topic].t_ns, p.t_ns[:k])
            np.testing.assert_array_equal(got.poses[p.topic].position, p.position[:k])
        assert got.warnings and all(str(path) in w and "\n" not in w for w in got.warnings)
        assert "truncated" in got.warnings[0]
    _fails(tmp_path, data[:40], "ros1bag")  # inside the bag header
    unindexed = build_bag(HAND, index_section=False)  # never closed, then cut
    path.write_bytes(unindexed[: int(len(unindexed) * 0.55)])
    got = open_recording(path).read(SOURCES, [WRENCHES[0].topic])
    k = len(got.poses[POSES[0].topic])
    assert 0 < k < len(POSES[0])
    np.testing.assert_array_equal(got.poses[POSES[0].topic].quat_xyzw, POSES[0].quat_xyzw[:k])
    assert len(got.warnings) == 1 and "truncated or damaged after byte" in got.warnings[0]
    # a record inside the file that claims more than the file holds is damage, not a cut
    bad = bytearray(unindexed)
    at = bad.index(b"op=\x05") - 8
    (hlen,) = struct.unpack_from("<I", bad, at)
    bad[at + 4 + hlen : at + 8 + hlen] = _u32(1 << 31)
    _fails(tmp_path, bytes(bad[: len(bad) // 2]) + bytes(bad[len(bad) // 2 :]),
           "damaged ros1bag", "run past the end")


def test_truncated_chunk_and_record(tmp_path: Path) -> None:
    """A chunk whose records stop short of its declared size; a chunk whose last record
    claims more data than the chunk holds."""
    data = build_bag(HAND)
    with_size = _field("size", _u32(3))[:9]  # b"\x09\0\0\0size=" then the value
    at = data.index(with_size) + len(with_size)
    (size,) = struct.unpack_from("<I", data, at)
    cut = data[:at] + _u32(size + 100) + data[at + 4 :]
    _fails(tmp_path, cut, "damaged ros1bag", "header says")
    # the last message record's data length lies: past the chunk's end
    unindexed = bytearray(build_bag(HAND, index_data=False))
    first_chunk = unindexed.index(b"op=\x05")
    rec = unindexed.index(b"time=", first_chunk)
    hl_at = unindexed.rindex(b"\x04\x00\x00\x00op=\x02", first_chunk, rec + 40)
    # header length field sits 4 bytes before the first field of the message header
    (hlen,) = struct.unpack_from("<I", unindexed, hl_at - 4)
    dl_at = hl_at + hlen
    unindexed[dl_at : dl_at + 4] = _u32(1 << 30)
    _fails(tmp_path, bytes(unindexed), "damaged ros1bag", "past the chunk")


def test_lying_lengths_and_offsets(tmp_path: Path) -> None:
    data = build_bag(HAND)
    head_at = 13
    # a bag header whose header length says 4 GiB
    _fails(tmp_path, data[:head_at] + _u32(0xFFFF_FFF0) + data[head_at + 4 :], "ros1bag")
    # the first chunk's data length says 4 GiB
    chunk_at = data.index(b"op=\x05") - 8
    (hlen,) = struct.unpack_from("<I", data, chunk_at)
    dl = chunk_at + 4 + hlen
    _fails(tmp_path, data[:dl] + _u32(0xFFFF_FFF0) + data[dl + 4 :], "damaged ros1bag",
           "run past the end")
    # an index data entry's offset points outside its chunk
    idx_at = data.index(b"op=\x04")
    (ihl,) = struct.unpack_from("<I", data, idx_at - 8)
    entry = idx_at - 8 + 4 + ihl + 4
    bad = data[: entry + 8] + _u32(0xFFFF_FF00) + data[entry + 12 :]
    _fails(tmp_path, bad, "damaged ros1bag", "past the chunk")
    # an index entry pointing at a connection record, not a message
    bad = data[: entry + 8] + _u32(0) + data[entry + 12 :]
    _fails(tmp_path, bad, "damaged ros1bag", "not at a message")
    # index entries repeating one offset (a gather of many copies of one record)
    (first_off,) = struct.unpack_from("<I", data, entry + 8)
    bad = data[: entry + 20] + _u32(first_off) + data[entry + 24 :]
    _fails(tmp_path, bad, "damaged ros1bag", "repeat or overlap")
    # a message whose data length runs into the next record (inside the chunk): into
    # its own connection's next message, or (not checked) another's, whose payload then
    # does not decode
    chunk_data = chunk_at + 8 + hlen
    rec = chunk_data + first_off
    (mh,) = struct.unpack_from("<I", data, rec)
    (md,) = struct.unpack_from("<I", data, rec + 4 + mh)
    bad = data[: rec + 4 + mh] + _u32(md + 50) + data[rec + 8 + mh :]
    msg = _fails(tmp_path, bad)
    assert "message records overlap" in msg or "cannot decode messages" in msg
    one = build_bag([POSES[0]])  # one connection: the next record is its own
    i0 = one.index(b"op=\x04")
    (h4,) = struct.unpack_from("<I", one, i0 - 8)
    (o0,) = struct.unpack_from("<I", one, i0 - 8 + 4 + h4 + 4 + 8)
    c0 = one.index(b"op=\x05") - 8
    (hc,) = struct.unpack_from("<I", one, c0)
    rec = c0 + 8 + hc + o0
    (mh,) = struct.unpack_from("<I", one, rec)
    (md,) = struct.unpack_from("<I", one, rec + 4 + mh)
    one_path = tmp_path / "one.bag"
    one_path.write_bytes(one[: rec + 4 + mh] + _u32(md + 50) + one[rec + 8 + mh :])
    with pytest.raises(RecordingError) as err:
        open_recording(one_path).read([PoseSource(POSES[0].topic)], [])
    _one_line(err, str(one_path), "damaged ros1bag", "message records overlap")
    # an index data count that does not fit its data
    count_at = data.index(b"count=", idx_at) + 6
    bad = data[:count_at] + _u32(10**6) + data[count_at + 4 :]
    _fails(tmp_path, bad, "damaged ros1bag", "entries")
    # a chunk info pointing past the chunks
    pos_at = data.rindex(b"chunk_pos=") + 10
    bad = data[:pos_at] + struct.pack("<Q", 1 << 40) + data[pos_at + 8 :]
    _fails(tmp_path, bad, "damaged ros1bag", "chunk info")
    # index_pos beyond the file (as in a cut file: the chunks are read one by one, with
    # a warning), or inside the bag header; counts beyond the index section
    ip = data.index(b"index_pos=") + 10
    path = tmp_path / "far.bag"
    path.write_bytes(data[:ip] + struct.pack("<Q", 1 << 50) + data[ip + 8 :])
    got = open_recording(path).read(SOURCES, [WRENCHES[0].topic])
    assert_written(got, POSES, [WRENCHES[0]])
    assert len(got.warnings) == 1 and "index section at byte" in got.warnings[0]
    _fails(tmp_path, data[:ip] + struct.pack("<Q", 20) + data[ip + 8 :],
           "damaged ros1bag", "index section")
    cc = data.index(b"chunk_count=") + 12
    path.write_bytes(data[:cc] + _u32(0xFFFF_FFFF) + data[cc + 4 :])
    got = open_recording(path).read(SOURCES, [WRENCHES[0].topic])
    assert_written(got, POSES, [WRENCHES[0]])
    assert len(got.warnings) == 1 and "promises" in got.warnings[0]
    # a header field whose length runs past its header
    f_at = data.index(b"op=\x05") - 4
    _fails(tmp_path, data[:f_at] + _u32(10_000) + data[f_at + 4 :], "damaged ros1bag")


def test_compression_bomb_and_unknown_compression(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    data = build_bag(HAND, compression="bz2")
    # a chunk saying 100 bytes whose bz2 data hold thousands: stops at 101 bytes
    at = data.index(b"size=") + 5
    made: list[int] = []
    real = bz2.BZ2Decompressor

    class Counting:
        def __init__(self) -> None:
            self.d = real()

        def decompress(self, payload: bytes, max_length: int = -1) -> bytes:
            out = self.d.decompress(payload, max_length=max_length)
            made.append(len(out))
            return out

    monkeypatch.setattr(rb.bz2, "BZ2Decompressor", Counting)
    msg = _fails(tmp_path, data[:at] + _u32(100) + data[at + 4 :], "damaged ros1bag",
                 "more than the 100 bytes")
    assert made == [101], msg
    # a chunk declaring more than a chunk may hold
    _fails(tmp_path, data[:at] + _u32(0xFFFF_FFFF) + data[at + 4 :], "damaged ros1bag",
           "MiB")
    _fails(tmp_path, _patch(data, b"compression=bz2", b"compression=xz2"),
           "damaged ros1bag", "unknown compression", "xz2")
    # bz2 data that do not decompress
    blob = bytearray(data)
    z = blob.index(b"BZh")
    blob[z + 20 : z + 60] = b"\x00" * 40
    _fails(tmp_path, bytes(blob), "damaged ros1bag", "decompress")


def test_not_a_bag(tmp_path: Path) -> None:
    data = build_bag(HAND)
    _fails(tmp_path, b"#ROSBAG V1.2\n" + data[13:], "not a readable ros1bag")
    _fails(tmp_path, _patch(data, b"op=\x03", b"op=\x09"), "not a readable ros1bag")


def test_bad_definition_of_a_requested_topic(tmp_path: Path) -> None:
    data = build_bag(HAND)
    bad = data.replace(b"geometry_msgs/Pose pose", b"geometr}_msgs/Pose pose")
    msg = _fails(tmp_path, bad, "not a readable ros1bag", POSES[0].topic)
    assert len(msg) < 600
    # the same damage on a topic not asked for does not matter
    path = tmp_path / "other.bag"
    path.write_bytes(bad)
    got = open_recording(path).read([], [WRENCHES[0].topic])
    assert_written(got, [], [WRENCHES[0]])


def test_one_chunk_in_memory_at_a_time(tmp_path: Path,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """Beside the arrays kept, memory holds about one chunk and one batch of payloads at a
    time, not the file."""
    import tracemalloc

    from cgi_infer.io.readers import bag as bag_reader

    monkeypatch.setattr(bag_reader, "BATCH_MESSAGES", 2000)
    chunk = 128 * 1024
    path = tmp_path / "big.bag"
    pose, wrench = make_pose(30_000, seed=3), make_wrench(60_000, seed=4)
    writers.write_ros1_bag(path, [pose], [wrench], "lz4", chunk_size=chunk)
    size = path.stat().st_size
    reader = Ros1BagReader(path)
    reader.topics()
    tracemalloc.start()
    got = reader.read([PoseSource(pose.topic)], [wrench.topic])
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert_written(got, [pose], [wrench])
    p, w = got.poses[pose.topic], got.wrenches[wrench.topic]
    kept = sum(a.nbytes for a in (p.t_ns, p.position, p.quat_xyzw, w.t_ns, w.force,
                                  w.torque))
    assert peak - kept < 24 * chunk < size / 2, (peak, kept, size)


def test_lz4_chunk_larger_than_it_says(tmp_path: Path) -> None:
    path = tmp_path / "r.bag"
    writers.write_ros1_bag(path, POSES, WRENCHES, "lz4", chunk_size=4096)
    data = path.read_bytes()
    at = data.index(b"size=") + 5
    _fails(tmp_path, data[:at] + _u32(64) + data[at + 4 :], "damaged ros1bag",
           "more than the 64 bytes")


@pytest.mark.parametrize("damage", ["chunk_size", "compression", "index_offset"])
def test_cgi_infer_of_a_hostile_bag_is_one_line(tmp_path: Path, damage: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """Through the command: exit 1, one line naming the file, no report."""
    from tests.io.test_hostile_inputs import infer_fails

    data = SAMPLE_BAG.read_bytes()
    if damage == "chunk_size":
        at = data.index(b"size=") + 5
        data = data[:at] + _u32(0xFFFF_FFFF) + data[at + 4 :]
    elif damage == "compression":
        data = _patch(data, b"compression=none", b"compression=zstd")
    else:
        idx_at = data.index(b"op=\x04")
        (ihl,) = struct.unpack_from("<I", data, idx_at - 8)
        entry = idx_at - 8 + 4 + ihl + 4
        data = data[: entry + 8] + _u32(7) + data[entry + 12 :]
    rec = tmp_path / "hostile.bag"
    rec.write_bytes(data)
    cfg = tmp_path / "hostile.yaml"
    cfg.write_text((SAMPLE_BAG.with_suffix(".yaml")).read_text("utf-8"), "utf-8")
    line = infer_fails(rec, cfg, tmp_path, capsys)
    assert "damaged ros1bag" in line
