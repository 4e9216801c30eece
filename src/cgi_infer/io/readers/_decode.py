"""Decoders from raw message payloads to columnar arrays.

Two paths give identical arrays:

* the *structured view*: when every payload of a topic has the same size (PoseStamped /
  WrenchStamped with a constant ``frame_id``), ONE numpy structured dtype is laid over the
  concatenated bytes and the stamps / float64 fields are read as columns;
* the *library* path: each payload is deserialised with ``rosbags``
  (``deserialize_cdr`` / ``deserialize_ros1``) and copied into preallocated arrays. It is
  used when sizes differ and for the other message types (Odometry,
  PoseWithCovarianceStamped, TransformStamped, TFMessage).

Layouts of the structured view (offsets in bytes):

* ROS 2 CDR: a 4-byte encapsulation header (``00 01 00 00`` little endian, ``00 00 00 00``
  big endian); then, relative to the end of that header: ``int32 sec``, ``uint32 nanosec``,
  ``uint32 len`` (including the NUL), ``len`` bytes of ``frame_id``, padding so that the
  first float64 sits at a multiple of 8, then the float64 fields.
* ROS 1: ``uint32 seq``, ``uint32 sec``, ``uint32 nsec``, ``uint32 len`` (no NUL),
  ``frame_id``, packed float64 fields.

Stamps are int64 ns ``sec * 1e9 + nanosec``; the log time replaces a zero stamp.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from cgi_infer.core.arrays import FloatArray, IntArray
from cgi_infer.errors import show
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.streams import PoseStream, WrenchStream

Encoding = Literal["cdr", "ros1"]

POSE_STAMPED = "geometry_msgs/PoseStamped"
POSE_COV = "geometry_msgs/PoseWithCovarianceStamped"
TRANSFORM_STAMPED = "geometry_msgs/TransformStamped"
ODOMETRY = "nav_msgs/Odometry"
WRENCH_STAMPED = "geometry_msgs/WrenchStamped"
TF_MESSAGE = "tf2_msgs/TFMessage"

POSE_TYPES = frozenset({POSE_STAMPED, POSE_COV, TRANSFORM_STAMPED, ODOMETRY})
WRENCH_TYPES = frozenset({WRENCH_STAMPED})
TF_TYPES = frozenset({TF_MESSAGE})
# Types whose first field is a std_msgs/Header (stamp readable at a fixed offset).
_HEADER_FIRST = POSE_TYPES | WRENCH_TYPES


def normalize_msgtype(msgtype: str) -> str:
    """``pkg/msg/Name`` and ``pkg/Name`` -> ``pkg/Name``."""
    parts = msgtype.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return f"{parts[0]}/{parts[2]}"
    return msgtype.strip()


def ros2_msgtype(msgtype: str) -> str:
    """``pkg/Name`` -> ``pkg/msg/Name`` (the rosbags typestore spelling)."""
    parts = normalize_msgtype(msgtype).split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return msgtype


@dataclass
class RawTopic:
    """All payloads of one topic: ``data`` concatenated, ``offsets`` (n + 1,) into it.

    ``log_ns`` (n,) are the log / receive times, ``encoding`` the serialisation,
    ``msgdef`` the message definition stored in the file (if any), ``store`` a rosbags
    typestore that knows the type (None: the default store, extended from ``msgdef``).
    """

    topic: str
    msgtype: str
    encoding: Encoding
    data: bytes | bytearray
    offsets: IntArray
    log_ns: IntArray
    msgdef: str = ""
    store: Any = None

    def __len__(self) -> int:
        return int(self.log_ns.shape[0])

    @property
    def sizes(self) -> IntArray:
        return np.diff(self.offsets)

    def payload(self, i: int) -> bytes:
        return bytes(self.data[int(self.offsets[i]) : int(self.offsets[i + 1])])


def raw_from_payloads(
    topic: str, msgtype: str, encoding: Encoding, payloads: list[bytes], log_ns: list[int],
    msgdef: str = "", store: Any = None,
) -> RawTopic:
    """Pack a list of payload bytes (one per message) into a :class:`RawTopic`."""
    sizes = np.fromiter((len(p) for p in payloads), dtype=np.int64, count=len(payloads))
    offsets = np.zeros(len(payloads) + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    return RawTopic(topic, msgtype, encoding, b"".join(payloads), offsets,
                    np.asarray(log_ns, dtype=np.int64).reshape(-1), msgdef, store)


def concat_raw(pieces: list[RawTopic]) -> RawTopic:
    """One :class:`RawTopic` of the batches of a topic, in order (type, encoding,
    definition and store of the first)."""
    first = pieces[0]
    if len(pieces) == 1:
        return first
    sizes = np.concatenate([p.sizes for p in pieces])
    offsets = np.zeros(sizes.shape[0] + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    data = b"".join(bytes(p.data[int(p.offsets[0]) : int(p.offsets[-1])]) for p in pieces)
    return RawTopic(first.topic, first.msgtype, first.encoding, data, offsets,
                    np.concatenate([p.log_ns for p in pieces]), first.msgdef, first.store)


@functools.cache
def _typestore(encoding: Encoding) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE if encoding == "cdr" else Stores.ROS1_NOETIC)


@functools.cache
def _typestore_with(encoding: Encoding, name: str, msgdef: str) -> Any:
    """A typestore that knows ``name``, registered from ``msgdef`` when the default lacks it."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    base = _typestore(encoding)
    if name in base.fielddefs or not msgdef:
        return base
    store = get_typestore(Stores.ROS2_HUMBLE if encoding == "cdr" else Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(msgdef, name))
    return store


def deserialize(raw: RawTopic, i: int) -> Any:
    """Message ``i`` of ``raw`` deserialised by rosbags (the library path)."""
    name = ros2_msgtype(raw.msgtype)
    if raw.store is None:
        raw.store = _typestore_with(raw.encoding, name, raw.msgdef)
    store = raw.store
    data = raw.payload(i)
    if raw.encoding == "cdr":
        return store.deserialize_cdr(data, name)
    return store.deserialize_ros1(data, name)


# --------------------------------------------------------------------------- structured view

def fixed_dtype(encoding: Encoding, name_len: int, n_floats: int, big_endian: bool = False
                ) -> np.dtype[Any]:
    """Structured dtype of a header + ``n_floats`` float64 message with ``name_len`` frame_id.

    ``name_len`` is the stored string length (CDR: including the NUL). Fields ``sec``,
    ``nsec``, ``flen``, ``v`` (``n_floats`` float64); CDR also ``encap`` (the 4 header
    bytes as a little-endian uint32).
    """
    e = ">" if big_endian else "<"
    if encoding == "cdr":
        float_off = 4 + ((12 + name_len + 7) // 8) * 8
        return np.dtype({
            "names": ["encap", "sec", "nsec", "flen", "v"],
            "formats": ["<u4", e + "i4", e + "u4", e + "u4", (e + "f8", (n_floats,))],
            "offsets": [0, 4, 8, 12, float_off],
            "itemsize": float_off + 8 * n_floats,
        })
    float_off = 16 + name_len
    return np.dtype({
        "names": ["seq", "sec", "nsec", "flen", "v"],
        "formats": ["<u4", "<u4", "<u4", "<u4", ("<f8", (n_floats,))],
        "offsets": [0, 4, 8, 12, float_off],
        "itemsize": float_off + 8 * n_floats,
    })


def _stamps(sec: Any, nsec: Any, log_ns: IntArray) -> IntArray:
    t = sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)
    return np.where(t == 0, log_ns, t)


def _frame_id_at(raw: RawTopic, i: int) -> str:
    """frame_id of message ``i`` (header-first types), read from the bytes."""
    p = raw.payload(i)
    if raw.encoding == "cdr":
        e = ">" if p[1] == 0 else "<"
        n = int(np.frombuffer(p, dtype=e + "u4", count=1, offset=12)[0])
        return p[16 : 16 + max(n - 1, 0)].decode("utf-8", "replace")
    n = int(np.frombuffer(p, dtype="<u4", count=1, offset=12)[0])
    return p[16 : 16 + n].decode("utf-8", "replace")


def structured_view(raw: RawTopic, n_floats: int) -> tuple[IntArray, FloatArray, str] | None:
    """(t_ns, floats (n, n_floats), frame_id) through one structured view, or None.

    None when the payloads are not all of the one size their first message implies
    (frame_id varies, other encapsulation, trailing bytes, ...).
    """
    n = len(raw)
    if n == 0:
        return None
    sizes = raw.sizes
    size = int(sizes[0])
    if size < 16 or not bool(np.all(sizes == size)):
        return None
    first = raw.data[:16]
    big = False
    if raw.encoding == "cdr":
        if first[0] != 0 or first[1] not in (0, 1):
            return None
        big = first[1] == 0
        name_len = int(np.frombuffer(first, dtype=(">" if big else "<") + "u4", count=1,
                                     offset=12)[0])
    else:
        name_len = int(np.frombuffer(first, dtype="<u4", count=1, offset=12)[0])
    dt = fixed_dtype(raw.encoding, name_len, n_floats, big)
    if dt.itemsize != size:
        return None
    view = np.frombuffer(raw.data, dtype=dt, count=n)
    if not bool(np.all(view["flen"] == name_len)):
        return None
    if raw.encoding == "cdr" and not bool(
            np.all(view["encap"] == int.from_bytes(first[:4], "little"))):
        return None
    t_ns = _stamps(view["sec"], view["nsec"], raw.log_ns)
    values = np.ascontiguousarray(view["v"], dtype=np.float64).reshape(n, n_floats)
    return t_ns, values, _frame_id_at(raw, 0)


# --------------------------------------------------------------------------- stamps only

def header_stamps(raw: RawTopic) -> IntArray:
    """Header stamps of every message (vectorised), or the log times for other types.

    Header-first types read ``sec``/``nanosec`` at a fixed offset; ``TFMessage`` uses its
    first transform's stamp; a zero stamp falls back to the log time.
    """
    kind = normalize_msgtype(raw.msgtype)
    n = len(raw)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    if kind in _HEADER_FIRST:
        off = 4
    elif kind in TF_TYPES:
        off = 8
    else:
        return raw.log_ns.copy()
    starts = raw.offsets[:-1]
    ok = raw.sizes >= off + 8
    buf = np.frombuffer(raw.data, dtype=np.uint8)
    idx = np.where(ok, starts + off, 0)[:, None] + np.arange(8)
    idx = np.minimum(idx, max(buf.shape[0] - 1, 0))
    gathered = buf[idx] if buf.shape[0] else np.zeros((n, 8), np.uint8)
    big = raw.encoding == "cdr" and raw.data[1:2] == b"\x00"
    e = ">" if big else "<"
    sec = gathered[:, :4].copy().view(e + ("i4" if raw.encoding == "cdr" else "u4"))[:, 0]
    nsec = gathered[:, 4:].copy().view(e + "u4")[:, 0]
    t = _stamps(sec, nsec, raw.log_ns)
    return np.where(ok, t, raw.log_ns)


# --------------------------------------------------------------------------- streams

def _stamp_of(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def decode_pose(raw: RawTopic, *, force_library: bool = False) -> PoseStream:
    """A pose-type topic -> :class:`PoseStream` (structured view when possible)."""
    kind = normalize_msgtype(raw.msgtype)
    if kind not in POSE_TYPES:
        raise ValueError(kind)
    if kind == POSE_STAMPED and not force_library:
        got = structured_view(raw, 7)
        if got is not None:
            t_ns, v, frame = got
            return PoseStream(raw.topic, t_ns, np.ascontiguousarray(v[:, :3]),
                              np.ascontiguousarray(v[:, 3:]), frame_id=frame)
    n = len(raw)
    t_ns = np.zeros(n, dtype=np.int64)
    values = np.zeros((n, 7), dtype=np.float64)
    frame, child = "", ""
    for i in range(n):
        msg = deserialize(raw, i)
        if kind == POSE_STAMPED:
            pose = msg.pose
            p, o = pose.position, pose.orientation
        elif kind == TRANSFORM_STAMPED:
            p, o = msg.transform.translation, msg.transform.rotation
            child = msg.child_frame_id
        else:  # Odometry, PoseWithCovarianceStamped: pose.pose
            p, o = msg.pose.pose.position, msg.pose.pose.orientation
            if kind == ODOMETRY:
                child = msg.child_frame_id
        values[i] = (p.x, p.y, p.z, o.x, o.y, o.z, o.w)
        t_ns[i] = _stamp_of(msg.header)
        frame = msg.header.frame_id if i == 0 else frame
    t_ns = np.where(t_ns == 0, raw.log_ns, t_ns)
    return PoseStream(raw.topic, t_ns, values[:, :3].copy(), values[:, 3:].copy(),
                      frame_id=frame, child_frame_id=child)


def decode_wrench(raw: RawTopic, *, force_library: bool = False) -> WrenchStream:
    """A WrenchStamped topic -> :class:`WrenchStream` (structured view when possible)."""
    if normalize_msgtype(raw.msgtype) not in WRENCH_TYPES:
        raise ValueError(raw.msgtype)
    if not force_library:
        got = structured_view(raw, 6)
        if got is not None:
            t_ns, v, frame = got
            return WrenchStream(raw.topic, t_ns, np.ascontiguousarray(v[:, :3]),
                                np.ascontiguousarray(v[:, 3:]), frame_id=frame)
    n = len(raw)
    t_ns = np.zeros(n, dtype=np.int64)
    values = np.zeros((n, 6), dtype=np.float64)
    frame = ""
    for i in range(n):
        msg = deserialize(raw, i)
        f, m = msg.wrench.force, msg.wrench.torque
        values[i] = (f.x, f.y, f.z, m.x, m.y, m.z)
        t_ns[i] = _stamp_of(msg.header)
        frame = msg.header.frame_id if i == 0 else frame
    t_ns = np.where(t_ns == 0, raw.log_ns, t_ns)
    return WrenchStream(raw.topic, t_ns, values[:, :3].copy(), values[:, 3:].copy(),
                        frame_id=frame)


@dataclass
class TfEdge:
    """Transforms parent -> child from TF: ``t_ns`` (n,), ``position`` (n, 3), ``quat_xyzw``."""

    parent: str
    child: str
    t_ns: IntArray
    position: FloatArray
    quat_xyzw: FloatArray
    static: bool


def strip_frame(name: str) -> str:
    """TF frame names compare without a leading slash."""
    return name.lstrip("/")


def decode_tf(raw: RawTopic, static: bool) -> dict[tuple[str, str], TfEdge]:
    """A TFMessage topic -> its edges (parent, child) with columnar transforms."""
    if normalize_msgtype(raw.msgtype) not in TF_TYPES:
        raise ValueError(raw.msgtype)
    acc: dict[tuple[str, str], list[list[float]]] = {}
    for i in range(len(raw)):
        msg = deserialize(raw, i)
        log = int(raw.log_ns[i])
        for tr in msg.transforms:
            key = (strip_frame(tr.header.frame_id), strip_frame(tr.child_frame_id))
            t = _stamp_of(tr.header) or log
            p, o = tr.transform.translation, tr.transform.rotation
            acc.setdefault(key, []).append([t, p.x, p.y, p.z, o.x, o.y, o.z, o.w])
    edges: dict[tuple[str, str], TfEdge] = {}
    for key, rows in acc.items():
        t_ns = np.array([int(r[0]) for r in rows], dtype=np.int64)
        vals = np.array([r[1:] for r in rows], dtype=np.float64).reshape(-1, 7)
        order = np.argsort(t_ns, kind="stable")
        edges[key] = TfEdge(key[0], key[1], t_ns[order], vals[order, :3], vals[order, 3:],
                            static)
    return edges


def merge_tf_edges(pieces: list[dict[tuple[str, str], TfEdge]]
                   ) -> dict[tuple[str, str], TfEdge]:
    """The edges of a TF topic decoded batch by batch (:func:`decode_tf` of each), joined:
    per edge, the batches in order, stably sorted by stamp (as one :func:`decode_tf` of
    all the messages)."""
    if len(pieces) == 1:
        return pieces[0]
    groups: dict[tuple[str, str], list[TfEdge]] = {}
    for edges in pieces:
        for key, edge in edges.items():
            groups.setdefault(key, []).append(edge)
    out: dict[tuple[str, str], TfEdge] = {}
    for key, group in groups.items():
        if len(group) == 1:
            out[key] = group[0]
            continue
        t_ns = np.concatenate([e.t_ns for e in group])
        pos = np.concatenate([e.position for e in group])
        quat = np.concatenate([e.quat_xyzw for e in group])
        order = np.argsort(t_ns, kind="stable")
        out[key] = TfEdge(key[0], key[1], t_ns[order], pos[order], quat[order],
                          group[-1].static)
    return out


def check_kind(raw_type: str, want: str, path: str, topic: str) -> str:
    """Raise :class:`RecordingError` unless ``raw_type`` suits ``want`` (pose/wrench/tf)."""
    kind = normalize_msgtype(raw_type)
    ok = {"pose": POSE_TYPES, "wrench": WRENCH_TYPES, "tf": TF_TYPES}[want]
    if kind not in ok:
        allowed = ", ".join(sorted(ok))
        raise RecordingError(
            f"{show(path)}: topic {show(topic)} has type {show(raw_type)}, not usable as a "
            f"{want} "
            f"source (expected {allowed})"
        )
    return kind
