"""Writers of recordings: MCAP (ROS 2 and ROS 1 profiles), ROS 1 / ROS 2 bags, CSVs.

Used by tests, ``cgi simulate`` and the sample data. Every stream becomes one topic of
``geometry_msgs/PoseStamped`` (:class:`PoseStream`) or ``geometry_msgs/WrenchStamped``
(:class:`WrenchStream`) messages with ``header.stamp = t_ns``, ``header.frame_id =
frame_id`` and log time ``t_ns``; messages of all topics are written in log-time order.
Messages are serialised by the real libraries (``mcap_ros2`` for ROS 2 MCAP, ``rosbags``
for the others), except ``write_mcap_ros2(..., encoder="numpy")``, which packs fixed-size
CDR payloads with numpy (for large benchmark files).

Each writer writes to a temporary name beside the target and renames it into place, so
a failure leaves no partial output.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from cgi_infer.io.errors import IoError
from cgi_infer.io.readers._decode import fixed_dtype
from cgi_infer.io.readers.csv_topics import POSE_FIELDS, WRENCH_FIELDS, file_stem_of_topic
from cgi_infer.io.readers.csv_wide import POSE_COLUMNS, WRENCH_COLUMNS
from cgi_infer.io.streams import PoseStream, WrenchStream

PS2, WS2 = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/WrenchStamped"
Stream = PoseStream | WrenchStream

__all__ = [
    "write_mcap_ros1",
    "write_mcap_ros2",
    "write_ros1_bag",
    "write_ros2_bag",
    "write_topics_csv",
    "write_wide_csv",
]


# --------------------------------------------------------------------------- helpers

@contextlib.contextmanager
def _atomic_file(path: Path) -> Iterator[Path]:
    """A temporary file name beside ``path``, renamed to ``path`` on success."""
    path = Path(path)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    mask = os.umask(0)
    os.umask(mask)
    os.fchmod(fd, 0o666 & ~mask)  # mkstemp makes 0600; recordings get the usual mode
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def _atomic_dir(path: Path) -> Iterator[Path]:
    """A not-yet-existing directory path named like ``path`` inside a temporary folder."""
    path = Path(path)
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise IoError(f"{path}: exists (a bag directory is written only to a new path)")
    parent = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        yield parent / path.name
        if path.exists():
            path.rmdir()
        (parent / path.name).replace(path)
    finally:
        shutil.rmtree(parent, ignore_errors=True)


def _values(s: Stream) -> np.ndarray[Any, np.dtype[np.float64]]:
    """(n, 7) pose or (n, 6) wrench values of a stream."""
    if isinstance(s, PoseStream):
        v = np.concatenate([s.position, s.quat_xyzw], axis=1)
    else:
        v = np.concatenate([s.force, s.torque], axis=1)
    if v.shape[0] != s.t_ns.shape[0]:
        raise IoError(f"stream {s.topic}: {s.t_ns.shape[0]} stamps but {v.shape[0]} values")
    return np.asarray(v, dtype=np.float64)


def _merged(streams: Sequence[Stream]) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]:
    """(stream index, row) of every message of every stream, in log-time order."""
    empty = [np.zeros(0, np.int64)]
    which = np.concatenate([np.full(len(s), i, np.int64) for i, s in enumerate(streams)] or empty)
    rows = np.concatenate([np.arange(len(s), dtype=np.int64) for s in streams] or empty)
    t = np.concatenate([np.asarray(s.t_ns, np.int64) for s in streams] or empty)
    order = np.argsort(t, kind="stable")
    return which[order].astype(np.int64), rows[order].astype(np.int64)


def _sec_nsec(t_ns: int) -> tuple[int, int]:
    return t_ns // 1_000_000_000, t_ns % 1_000_000_000


def _rosbags_msg(store: Any, s: Stream, i: int, ros1: bool) -> Any:
    """A rosbags message object of stream ``s``, row ``i``."""
    types = store.types
    sec, nsec = _sec_nsec(int(s.t_ns[i]))
    stamp = types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    hdr_cls = types["std_msgs/msg/Header"]
    header = (hdr_cls(seq=i, stamp=stamp, frame_id=s.frame_id) if ros1
              else hdr_cls(stamp=stamp, frame_id=s.frame_id))
    if isinstance(s, PoseStream):
        p, q = s.position[i], s.quat_xyzw[i]
        pose = types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]),
                                                      z=float(p[2])),
            orientation=types["geometry_msgs/msg/Quaternion"](
                x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))
        return types[PS2](header=header, pose=pose)
    v3 = types["geometry_msgs/msg/Vector3"]
    f, m = s.force[i], s.torque[i]
    wrench = types["geometry_msgs/msg/Wrench"](
        force=v3(x=float(f[0]), y=float(f[1]), z=float(f[2])),
        torque=v3(x=float(m[0]), y=float(m[1]), z=float(m[2])))
    return types[WS2](header=header, wrench=wrench)


def _store(ros1: bool) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def _msgtype(s: Stream) -> str:
    return PS2 if isinstance(s, PoseStream) else WS2


def _compression(name: str) -> Any:
    from mcap.writer import CompressionType

    table = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
             "none": CompressionType.NONE, "": CompressionType.NONE}
    if name not in table:
        raise IoError(f"unknown MCAP compression {name!r} (zstd, lz4, none)")
    return table[name]


def _dict_msg(s: Stream, i: int) -> dict[str, Any]:
    sec, nsec = _sec_nsec(int(s.t_ns[i]))
    header = {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": s.frame_id}
    if isinstance(s, PoseStream):
        p, q = s.position[i].tolist(), s.quat_xyzw[i].tolist()
        return {"header": header, "pose": {
            "position": dict(zip("xyz", p, strict=True)),
            "orientation": dict(zip("xyzw", q, strict=True))}}
    f, m = s.force[i].tolist(), s.torque[i].tolist()
    return {"header": header, "wrench": {"force": dict(zip("xyz", f, strict=True)),
                                         "torque": dict(zip("xyz", m, strict=True))}}


def cdr_payloads(s: Stream) -> tuple[bytes, int]:
    """All messages of ``s`` as fixed-size little-endian CDR payloads (numpy packing).

    Returns (concatenated bytes, size of one payload).
    """
    name = s.frame_id.encode("utf-8")
    v = _values(s)
    dt = fixed_dtype("cdr", len(name) + 1, v.shape[1])
    n = len(s)
    arr = np.zeros(n, dtype=dt)
    raw = arr.view(np.uint8).reshape(n, dt.itemsize)
    raw[:, 1] = 1  # CDR_LE encapsulation 00 01 00 00
    t = np.asarray(s.t_ns, np.int64)
    arr["sec"] = t // 1_000_000_000
    arr["nsec"] = t % 1_000_000_000
    arr["flen"] = len(name) + 1
    if name:
        raw[:, 16 : 16 + len(name)] = np.frombuffer(name, np.uint8)
    arr["v"] = v
    return arr.tobytes(), dt.itemsize


# --------------------------------------------------------------------------- MCAP

def write_mcap_ros2(path: Path, poses: Sequence[PoseStream], wrenches: Sequence[WrenchStream],
                    compression: str = "zstd", *, chunk_size: int = 1 << 20,
                    encoder: Literal["library", "numpy"] = "library") -> None:
    """A ROS 2-profile MCAP (``ros2msg`` schemas, ``cdr``) with summary and indexes.

    ``encoder="library"`` serialises with ``mcap_ros2.writer``; ``"numpy"`` packs the
    fixed-size payloads with numpy (the same payload bytes, much faster for big files).
    """
    streams: list[Stream] = [*poses, *wrenches]
    which, rows = _merged(streams)
    store = _store(ros1=False)
    with _atomic_file(Path(path)) as tmp, tmp.open("wb") as f:
        if encoder == "library":
            from mcap_ros2.writer import Writer as Ros2Writer

            w2 = Ros2Writer(f, chunk_size=chunk_size, compression=_compression(compression))
            schemas = {}
            for name in {_msgtype(s) for s in streams}:
                schemas[name] = w2.register_msgdef(name, store.generate_msgdef(
                    name, ros_version=2)[0])
            for k, i in zip(which.tolist(), rows.tolist(), strict=True):
                s = streams[k]
                t = int(s.t_ns[i])
                w2.write_message(s.topic, schemas[_msgtype(s)], _dict_msg(s, i),
                                 log_time=t, publish_time=t, sequence=i)
            w2.finish()  # type: ignore[no-untyped-call]
            return
        from mcap.writer import Writer

        w = Writer(f, chunk_size=chunk_size, compression=_compression(compression))
        w.start(profile="ros2", library="cgi")
        sids: dict[str, int] = {}
        for name in sorted({_msgtype(s) for s in streams}):
            sids[name] = w.register_schema(name, "ros2msg", store.generate_msgdef(
                name, ros_version=2)[0].encode())
        cids = [w.register_channel(s.topic, "cdr", sids[_msgtype(s)]) for s in streams]
        packed = [cdr_payloads(s) for s in streams]
        for k, i in zip(which.tolist(), rows.tolist(), strict=True):
            data, size = packed[k]
            t = int(streams[k].t_ns[i])
            w.add_message(cids[k], log_time=t, data=data[i * size : (i + 1) * size],
                          publish_time=t, sequence=i)
        w.finish()  # type: ignore[no-untyped-call]


def write_mcap_ros1(path: Path, poses: Sequence[PoseStream], wrenches: Sequence[WrenchStream],
                    compression: str = "zstd", *, chunk_size: int = 1 << 20) -> None:
    """A ROS 1-profile MCAP (``ros1msg`` schemas, ``ros1`` encoding; rosbags serialises)."""
    streams: list[Stream] = [*poses, *wrenches]
    which, rows = _merged(streams)
    store = _store(ros1=True)
    from mcap.writer import Writer

    with _atomic_file(Path(path)) as tmp, tmp.open("wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=_compression(compression))
        w.start(profile="ros1", library="cgi")
        sids: dict[str, int] = {}
        for name in sorted({_msgtype(s) for s in streams}):
            text = store.generate_msgdef(name, ros_version=1)[0]
            sids[name] = w.register_schema(name.replace("/msg/", "/"), "ros1msg", text.encode())
        cids = [w.register_channel(s.topic, "ros1", sids[_msgtype(s)]) for s in streams]
        for k, i in zip(which.tolist(), rows.tolist(), strict=True):
            s = streams[k]
            data = store.serialize_ros1(_rosbags_msg(store, s, i, ros1=True), _msgtype(s))
            t = int(s.t_ns[i])
            w.add_message(cids[k], log_time=t, data=bytes(data), publish_time=t, sequence=i)
        w.finish()  # type: ignore[no-untyped-call]


# --------------------------------------------------------------------------- bags

def _write_bag(writer: Any, streams: Sequence[Stream], store: Any,
               serialize: Callable[[Any, str], Any], ros1: bool) -> None:
    which, rows = _merged(streams)
    conns = [writer.add_connection(s.topic, _msgtype(s), typestore=store) for s in streams]
    for k, i in zip(which.tolist(), rows.tolist(), strict=True):
        s = streams[k]
        data = serialize(_rosbags_msg(store, s, i, ros1=ros1), _msgtype(s))
        writer.write(conns[k], int(s.t_ns[i]), bytes(data))


def write_ros1_bag(path: Path, poses: Sequence[PoseStream],
                   wrenches: Sequence[WrenchStream], compression: str = "none", *,
                   chunk_size: int = 1 << 20) -> None:
    """A ROS 1 ``.bag`` (rosbags writer, ROS 1 Noetic message definitions); chunks of
    about ``chunk_size`` bytes, ``compression`` none, bz2 or lz4."""
    from rosbags.rosbag1 import Writer

    formats = {"bz2": Writer.CompressionFormat.BZ2, "lz4": Writer.CompressionFormat.LZ4}
    if compression not in ("none", *formats):
        raise IoError(f"unknown ROS 1 bag compression {compression!r} (none, bz2, lz4)")
    store = _store(ros1=True)
    path = Path(path)
    parent = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        tmp = parent / path.name
        w = Writer(tmp)
        if compression in formats:
            w.set_compression(formats[compression])
        w.chunk_threshold = chunk_size
        with w:
            _write_bag(w, [*poses, *wrenches], store, store.serialize_ros1, ros1=True)
        tmp.replace(path)
    finally:
        shutil.rmtree(parent, ignore_errors=True)


def write_ros2_bag(path: Path, poses: Sequence[PoseStream], wrenches: Sequence[WrenchStream],
                   storage: Literal["sqlite3", "mcap"] = "sqlite3") -> None:
    """A ROS 2 bag directory (rosbags writer, version 9, sqlite3 or mcap storage)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}.get(storage)
    if plugin is None:
        raise IoError(f"unknown ROS 2 bag storage {storage!r} (sqlite3, mcap)")
    store = _store(ros1=False)
    with _atomic_dir(Path(path)) as tmp, Writer(tmp, version=9, storage_plugin=plugin) as w:
        _write_bag(w, [*poses, *wrenches], store, store.serialize_cdr, ros1=False)


# --------------------------------------------------------------------------- CSV

def _ns_text(t_ns: np.ndarray[Any, Any]) -> list[str]:
    """int64 ns -> exact decimal seconds text (9 fractional digits)."""
    out = []
    for t in np.asarray(t_ns, np.int64).tolist():
        sign = "-" if t < 0 else ""
        sec, nsec = divmod(abs(t), 1_000_000_000)
        out.append(f"{sign}{sec}.{nsec:09d}")
    return out


def write_wide_csv(path: Path, t_ns: ArrayLike, position: ArrayLike, quat_xyzw: ArrayLike,
                   force: ArrayLike | None = None, moment: ArrayLike | None = None) -> None:
    """The wide CSV of ``docs/format.md`` (t in exact decimal seconds; floats round-trip).

    ``t_ns`` (n,), ``position`` (n, 3), ``quat_xyzw`` (n, 4), ``force`` / ``moment``
    (n, 3) or both None (kinematics only).
    """
    t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    cols = [np.asarray(position, np.float64).reshape(-1, 3),
            np.asarray(quat_xyzw, np.float64).reshape(-1, 4)]
    header = ["t", *POSE_COLUMNS]
    if (force is None) != (moment is None):
        raise IoError(f"{path}: force and moment go together (both or neither)")
    if force is not None and moment is not None:
        cols += [np.asarray(force, np.float64).reshape(-1, 3),
                 np.asarray(moment, np.float64).reshape(-1, 3)]
        header += list(WRENCH_COLUMNS)
    values = np.concatenate(cols, axis=1)
    if values.shape[0] != t.shape[0]:
        raise IoError(f"{path}: {t.shape[0]} stamps but {values.shape[0]} rows of values")
    lines = [",".join(header)]
    lines += [ts + "," + ",".join(repr(x) for x in row)
              for ts, row in zip(_ns_text(t), values.tolist(), strict=True)]
    with _atomic_file(Path(path)) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_topics_csv(path: Path, poses: Sequence[PoseStream],
                     wrenches: Sequence[WrenchStream]) -> None:
    """A directory of per-topic CSVs in the bagpy dialect (see ``readers.csv_topics``)."""
    with _atomic_dir(Path(path)) as tmp:
        tmp.mkdir()
        streams: list[Stream] = [*poses, *wrenches]
        for s in streams:
            fields = POSE_FIELDS if isinstance(s, PoseStream) else WRENCH_FIELDS
            header = ["Time", "header.seq", "header.stamp.secs", "header.stamp.nsecs",
                      "header.frame_id", *fields]
            t = np.asarray(s.t_ns, np.int64)
            lines = [",".join(header)]
            for i, (ts, row) in enumerate(zip(_ns_text(t), _values(s).tolist(), strict=True)):
                sec, nsec = _sec_nsec(int(t[i]))
                lines.append(f"{ts},{i},{sec},{nsec},{s.frame_id},"
                             + ",".join(repr(x) for x in row))
            (tmp / f"{file_stem_of_topic(s.topic)}.csv").write_text(
                "\n".join(lines) + "\n", encoding="utf-8")
