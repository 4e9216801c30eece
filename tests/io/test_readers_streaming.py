"""Streaming reads: the MCAP walk reads one chunk at a time and every reader hands on
batches that are decoded as they come; the arrays are exactly those written, whatever
the layout (summary or not, compression, chunking, truncation, bag formats, batch size),
and the raw bytes held at once stay about one chunk."""

from __future__ import annotations

import struct
import tracemalloc
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cgi_infer.io import writers
from cgi_infer.io.readers import _mcap_fast as fast
from cgi_infer.io.readers import bag as bag_reader
from cgi_infer.io.readers import mcap as mcap_reader
from cgi_infer.io.readers import open_recording
from cgi_infer.io.readers._base import MessageReader
from cgi_infer.io.streams import PoseSource, PoseStream, RecordingStreams, WrenchStream
from tests.io.conftest import T0_NS, make_pose, make_wrench, stamp, write_ros2_dicts

POSES = [make_pose(700), make_pose(300, topic="/b/pose", seed=5, frame_id="")]
WRENCHES = [make_wrench(1500),
            make_wrench(400, topic="/w2", seed=9, frame_id="a_longer_sensor_frame")]
ALL: list[PoseStream | WrenchStream] = [*POSES, *WRENCHES]
SOURCES = [PoseSource(p.topic) for p in POSES]
TOPICS = [w.topic for w in WRENCHES]


def _write_plain(path: Path, poses: list[PoseStream], wrenches: list[WrenchStream],
                 **options: Any) -> Path:
    """An MCAP by the plain ``mcap`` writer with ``options`` (no summary, no indexes,
    no chunks, ...), the payloads packed as :func:`writers.cdr_payloads` packs them."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    streams: list[PoseStream | WrenchStream] = [*poses, *wrenches]
    with path.open("wb") as f:
        w = Writer(f, **options)
        w.start(profile="ros2", library="test")
        sids = {}
        for name in ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/WrenchStamped"):
            text = store.generate_msgdef(name, ros_version=2)[0]
            sids[name] = w.register_schema(name, "ros2msg", text.encode())
        events = []
        for k, s in enumerate(streams):
            name = ("geometry_msgs/msg/PoseStamped" if isinstance(s, PoseStream)
                    else "geometry_msgs/msg/WrenchStamped")
            cid = w.register_channel(s.topic, "cdr", sids[name])
            data, size = writers.cdr_payloads(s)
            events += [(int(t), k, i, cid, data[i * size : (i + 1) * size])
                       for i, t in enumerate(s.t_ns.tolist())]
        for t, _k, i, cid, payload in sorted(events, key=lambda e: (e[0], e[1])):
            w.add_message(cid, log_time=t, data=payload, publish_time=t, sequence=i)
        w.finish()
    return path


def assert_streams(got: RecordingStreams, poses: list[PoseStream],
                   wrenches: list[WrenchStream], n: dict[str, int] | None = None) -> None:
    """``got`` holds exactly the written streams (their first ``n[topic]`` messages)."""
    for p in poses:
        g, k = got.poses[p.topic], (n or {}).get(p.topic, len(p))
        assert len(g) == k and g.frame_id == p.frame_id
        for a, b in ((g.t_ns, p.t_ns), (g.position, p.position), (g.quat_xyzw, p.quat_xyzw)):
            assert a.dtype == b.dtype and a.flags.c_contiguous
            np.testing.assert_array_equal(a, b[:k])
    for w in wrenches:
        h, k = got.wrenches[w.topic], (n or {}).get(w.topic, len(w))
        assert len(h) == k and h.frame_id == w.frame_id
        for a, b in ((h.t_ns, w.t_ns), (h.force, w.force), (h.torque, w.torque)):
            assert a.dtype == b.dtype and a.flags.c_contiguous
            np.testing.assert_array_equal(a, b[:k])


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_mcap_with_summary_many_chunks(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "s.mcap"
    writers.write_mcap_ros2(path, POSES, WRENCHES, compression=compression, chunk_size=4096,
                            encoder="numpy")
    got = open_recording(path).read(SOURCES, TOPICS)
    assert_streams(got, POSES, WRENCHES)
    assert got.warnings == []


@pytest.mark.parametrize("options", [
    {"index_types": 0, "repeat_channels": False, "repeat_schemas": False,
     "use_statistics": False, "use_summary_offsets": False},  # no summary section at all
    {"use_statistics": False},  # counts from the message indexes
    {"use_chunking": False},  # messages at the top level
    {"use_chunking": False, "index_types": 0, "repeat_channels": False,
     "repeat_schemas": False, "use_statistics": False, "use_summary_offsets": False},
])
def test_mcap_layouts_stream_the_same_arrays(tmp_path: Path, options: dict[str, Any]) -> None:
    from mcap.writer import IndexType

    if "index_types" in options:
        options = {**options, "index_types": IndexType.NONE}
    path = _write_plain(tmp_path / "l.mcap", POSES, WRENCHES, chunk_size=4096, **options)
    reader = open_recording(path)
    assert {t: i.count for t, i in reader.topics().items()} == {s.topic: len(s) for s in ALL}
    assert_streams(reader.read(SOURCES, TOPICS), POSES, WRENCHES)


def test_unchunked_blocks_span_windows(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                       ) -> None:
    """Top-level messages of a file without chunks go in blocks of at most WINDOW bytes."""
    path = _write_plain(tmp_path / "u.mcap", POSES, WRENCHES, use_chunking=False,
                        use_summary_offsets=False)
    monkeypatch.setattr(fast, "WINDOW", 5000)
    with path.open("rb") as f:
        idx = fast.Walker(f, str(path)).scan()
    assert len(idx.blocks) > 20 and all(b.length <= 5000 for b in idx.blocks)
    assert_streams(open_recording(path).read(SOURCES, TOPICS), POSES, WRENCHES)


@pytest.mark.parametrize("layout", ["summary", "scan", "unchunked"])
def test_truncated_file_keeps_the_prefix(tmp_path: Path, layout: str) -> None:
    path = tmp_path / "full.mcap"
    if layout == "unchunked":
        _write_plain(path, POSES, WRENCHES, use_chunking=False)
    else:
        writers.write_mcap_ros2(path, POSES, WRENCHES, chunk_size=4096, encoder="numpy")
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6) + 3])
    reader = open_recording(cut)
    got = reader.read(SOURCES, TOPICS)
    n = {s.topic: len(s) for s in (*got.poses.values(), *got.wrenches.values())}
    assert 0 < n[POSES[0].topic] < len(POSES[0])
    assert_streams(got, POSES, WRENCHES, n)
    assert len(got.warnings) == 1 and "truncated or damaged after byte" in got.warnings[0]
    assert {t: i.count for t, i in reader.topics().items()} == n


@pytest.mark.parametrize("kind", ["ros1bag", "ros2bag", "ros2bag-mcap", "mcap-ros1"])
def test_bags_and_ros1_mcap_in_small_batches(tmp_path: Path, kind: str,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bag_reader, "BATCH_MESSAGES", 97)
    if kind == "ros1bag":
        path = tmp_path / "r.bag"
        writers.write_ros1_bag(path, POSES, WRENCHES)
    elif kind == "mcap-ros1":
        path = tmp_path / "r.mcap"
        writers.write_mcap_ros1(path, POSES, WRENCHES, chunk_size=4096)
    else:
        path = tmp_path / "bag"
        writers.write_ros2_bag(path, POSES, WRENCHES,
                               storage="mcap" if kind.endswith("mcap") else "sqlite3")
    reader = open_recording(path)
    assert isinstance(reader, MessageReader)
    batches = [b for b in reader.raw_batches(TOPICS, []) if b is not None]
    if kind != "mcap-ros1":
        assert max(len(raw) for _t, _p, raw in batches) == 97
    assert_streams(open_recording(path).read(SOURCES, TOPICS), POSES, WRENCHES)


def test_library_fallback_mid_stream_starts_over(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """The walk gives way to the library reader after handing on some chunks: what it
    handed on is dropped, nothing comes twice."""
    path = tmp_path / "s.mcap"
    writers.write_mcap_ros2(path, POSES, WRENCHES, chunk_size=4096, encoder="numpy")
    blocks = fast.Walker.blocks

    def some_then_unusual(self: fast.Walker, *args: Any) -> Iterator[Any]:
        it = blocks(self, *args)
        yield next(it)
        yield next(it)
        raise fast.Unusual("pretend the third chunk is something new")

    monkeypatch.setattr(fast.Walker, "blocks", some_then_unusual)
    monkeypatch.setattr(mcap_reader, "BATCH_MESSAGES", 250)
    reader = open_recording(path)
    assert isinstance(reader, MessageReader)
    assert_streams(reader.read(SOURCES, TOPICS), POSES, WRENCHES)
    stamps, _ = reader.stamps(TOPICS)
    for w in WRENCHES:
        np.testing.assert_array_equal(stamps[w.topic], w.t_ns)


def _tf(t: int, parent: str, child: str, x: float) -> dict[str, Any]:
    return {"transforms": [{"header": {"stamp": stamp(t), "frame_id": parent},
                            "child_frame_id": child,
                            "transform": {"translation": {"x": x, "y": 0.0, "z": 0.0},
                                          "rotation": {"x": 0.0, "y": 0.0, "z": 0.0,
                                                       "w": 1.0}}}]}


def test_tf_over_many_chunks_equals_one_chunk(tmp_path: Path) -> None:
    """TF decoded chunk by chunk and merged: the same arrays as from one chunk, stamps out
    of order and repeated included."""
    tfm = "tf2_msgs/msg/TFMessage"
    rng = np.random.default_rng(4)
    jitter = rng.integers(-3, 4, 400) * 1_000_000  # out of order, some stamps repeated
    msgs = [("/tf", tfm, T0_NS + i, _tf(T0_NS + 10_000_000 * (i // 2) + int(jitter[i]),
                                        "world", "a" if i % 3 else "b", float(i)))
            for i in range(400)]
    msgs.append(("/tf_static", tfm, T0_NS, _tf(T0_NS, "a", "c", 0.5)))
    msgs.sort(key=lambda m: m[2])
    small, big = tmp_path / "small.mcap", tmp_path / "big.mcap"
    write_ros2_dicts(small, msgs, chunk_size=2048)
    write_ros2_dicts(big, msgs, chunk_size=1 << 24)
    sources = [PoseSource("/tf", "world", "a"), PoseSource("/tf", "world", "c"),
               PoseSource("/tf", "world", "b")]
    one, many = open_recording(big).read(sources, []), open_recording(small).read(sources, [])
    for key, want in one.poses.items():
        got = many.poses[key]
        for a, b in ((got.t_ns, want.t_ns), (got.position, want.position),
                     (got.quat_xyzw, want.quat_xyzw)):
            np.testing.assert_array_equal(a, b)


# ----------------------------------------------------------------------------- memory

@pytest.fixture(scope="module")
def many_chunks(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uncompressed MCAP of ~16 MB in 1 MiB chunks: 120,000 wrenches (7 ms apart) and
    12,000 poses (70 ms apart) over the same 14 minutes, so every chunk holds poses."""
    path = tmp_path_factory.mktemp("mem") / "many.mcap"
    writers.write_mcap_ros2(path, [make_pose(12_000, period_ns=70_000_000)],
                            [make_wrench(120_000)], compression="none", encoder="numpy")
    return path


@pytest.mark.parametrize("layout", ["summary", "scan"])
def test_reading_holds_about_one_chunk(many_chunks: Path, layout: str,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """Reading the poses of a file of 16 MB: no read larger than a chunk (the scan's
    too), and a traced peak of the read far below the file's size (the arrays kept are
    ~0.8 MB)."""
    size = many_chunks.stat().st_size
    assert size > 15e6
    if layout == "scan":
        monkeypatch.setattr(fast.Walker, "summary", lambda self: None)
    reads: list[int] = []
    read = fast.Walker._read

    def counted(self: fast.Walker, off: int, n: int) -> bytes:
        reads.append(n)
        return read(self, off, n)

    monkeypatch.setattr(fast.Walker, "_read", counted)
    reader = open_recording(many_chunks)
    reader.topics()  # the index (or the scan, untraced: tracing slows its record loop)
    tracemalloc.start()
    try:
        got = reader.read([PoseSource("/mocap/object/pose")], [])
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(got.poses["/mocap/object/pose"]) == 12_000
    assert max(reads) < (1 << 20) + 4096 < size / 10
    assert sum(reads) > 0.8 * size  # every chunk was read (all hold poses)
    # The chunk read, its payloads gathered and their arrays, the arrays kept: a few MiB.
    assert peak < min(4 << 20, size / 4), f"traced peak {peak / 1e6:.1f} MB"


def test_chunk_records_longer_than_any_compression_makes(tmp_path: Path) -> None:
    """A zstd chunk of 1 KiB that holds 1 MiB of 'compressed' bytes is refused before
    they are read."""
    from cgi_infer.io.errors import RecordingError

    body = struct.pack("<QQQI", 0, 0, 1024, 0) + struct.pack("<I", 4) + b"zstd"
    junk = bytes(1 << 20)
    chunk = struct.pack("<BQ", fast.OP_CHUNK, len(body) + 8 + len(junk)) + body
    chunk += struct.pack("<Q", len(junk)) + junk
    path = tmp_path / "long.mcap"
    path.write_bytes(fast.MAGIC + chunk + fast.MAGIC)
    with path.open("rb") as f, pytest.raises(RecordingError, match="more than zstd makes"):
        fast.Walker(f, str(path)).chunk_records(len(fast.MAGIC))


@pytest.mark.parametrize("case", ["grown", "cut"])
def test_count_hint_is_only_a_hint(tmp_path: Path, case: str,
                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """Arrays preallocated from the index's count grow past it (a count too small) and
    are cut to the messages read (a count too large): the same arrays either way."""
    from dataclasses import replace

    from cgi_infer.io.readers import _base

    path = tmp_path / "s.mcap"
    writers.write_mcap_ros2(path, POSES, WRENCHES, chunk_size=4096, encoder="numpy")
    reader = open_recording(path)
    assert isinstance(reader, MessageReader)
    if case == "grown":
        monkeypatch.setattr(_base, "MAX_HINT", 10)
    else:
        inflated = {t: replace(i, count=i.count * 3 + 5) for t, i in reader.topics().items()}
        monkeypatch.setattr(reader, "topics", lambda: inflated)
    got = reader.read(SOURCES, TOPICS)
    assert_streams(got, POSES, WRENCHES)
    for s in (*got.poses.values(), *got.wrenches.values()):
        assert s.t_ns.base is None or s.t_ns.base.shape[0] == len(s)
