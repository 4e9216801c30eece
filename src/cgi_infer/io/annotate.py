"""``cgi annotate``: a recording's MCAP plus its report's constraints as Foxglove channels.

The output holds every record of the input MCAP (schemas, channels, messages,
attachments, metadata; message bytes, log and publish times unchanged) and three
protobuf channels with the published Foxglove schemas (``foxglove-schemas-protobuf``,
the optional extra ``cgi-infer[foxglove]``):

* ``/cgi/scene`` (``foxglove.SceneUpdate``): one update per report segment, stamped at
  the segment's first sample, its entities living for the segment's duration: the axis
  as an arrow (``axial_rotation``, ``prismatic``, ``concentric_cylinder``), the plane as
  a translucent disc with its normal (``point_on_plane``, ``planar``), the fixed point as
  a sphere (``fixed_point``), the rigid hold's place as a sphere (``rigid``; ``free``
  draws nothing but its label) — in the world frame, the frame of the object's poses — and
  a text label (type, confidence, fit error). The body point (``point_body``) is a sphere
  in the object's frame :data:`OBJECT_FRAME`, frame-locked so it moves with the object,
  with its trace over the segment as a line in the world frame.
* ``/cgi/object_frame`` (``foxglove.FrameTransform``): the object's pose, world ->
  :data:`OBJECT_FRAME`, one transform per pose message of the config's object pose
  source (whole recording).
* ``/cgi/segments`` (``foxglove.Event``): one event per segment, start and end time, and
  its type, confidence, fit error, sample count as metadata (strings).

An indexed MCAP (a summary with chunk indexes, what every usual writer makes) is
extended in place of a rewrite: its data section is copied byte for byte, the new
channels follow in new chunks, and a new summary indexes both. Any other MCAP is
rewritten record by record (channel ids may then be renumbered; message bytes and
times stay). Only MCAP recordings are annotated.
"""

from __future__ import annotations

import json
import math
import os
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from cgi_infer import __version__
from cgi_infer.core.evaluate import recording_stem
from cgi_infer.errors import describe, show
from cgi_infer.io.errors import IoError
from cgi_infer.io.report import read_report

if TYPE_CHECKING:
    from cgi_infer.io.config import ToolConfig
    from cgi_infer.io.streams import PoseStream
    from cgi_infer.report import Report, SegmentReport

#: Topics of the channels ``cgi annotate`` adds; a recording already holding a topic
#: under ``/cgi/`` is refused (annotate the original recording instead).
SCENE_TOPIC = "/cgi/scene"
FRAME_TOPIC = "/cgi/object_frame"
SEGMENTS_TOPIC = "/cgi/segments"
TOPIC_PREFIX = "/cgi/"
#: The object's frame, child of the world frame in ``/cgi/object_frame``.
OBJECT_FRAME = "cgi/object"
#: The world frame when the object's poses name none.
DEFAULT_WORLD_FRAME = "world"
INSTALL_HINT = "pip install 'cgi-infer[foxglove]'"

#: One colour per constraint type (the figures' palette), RGB in 0..1.
TYPE_RGB: dict[str, tuple[float, float, float]] = {
    "fixed_point": (0.12, 0.47, 0.71),
    "point_on_plane": (1.0, 0.5, 0.05),
    "concentric_cylinder": (0.17, 0.63, 0.17),
    "planar": (0.84, 0.15, 0.16),
    "prismatic": (0.58, 0.4, 0.74),
    "axial_rotation": (0.55, 0.34, 0.29),
    "point_on_line": (0.89, 0.47, 0.76),
    "screw": (0.74, 0.74, 0.13),
    "free": (0.09, 0.75, 0.81),
    "rigid": (0.2, 0.2, 0.2),
}
_GREY = (0.6, 0.6, 0.6)
_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_RECORD = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, crc
_DATA_END_RECORD = 1 + 8 + 4
_CHUNK_BYTES = 1 << 20  # uncompressed bytes per new chunk
#: The largest record read from the input (the readers' bound on a chunk).
_RECORD_LIMIT = 256 << 20
#: Report times are float seconds (about 0.2 us resolution at epoch stamps): a sample
#: within this much of a segment's end is in the segment.
_SLACK_NS = 1_000


class AnnotateError(IoError):
    """A recording cannot be annotated (not an MCAP, a report of another recording...)."""


class CopyError(AnnotateError):
    """The input MCAP cannot be copied (a message says why, without the file name)."""


class FoxgloveMissingError(AnnotateError):
    """The optional Foxglove schemas are not installed."""


def require_foxglove() -> None:
    """Raise :class:`FoxgloveMissingError` with the install hint unless the Foxglove
    protobuf schemas (``foxglove-schemas-protobuf``, ``mcap-protobuf-support``) import."""
    try:
        import foxglove_schemas_protobuf.SceneUpdate_pb2  # noqa: F401
        import mcap_protobuf.schema  # noqa: F401
    except ImportError as err:
        raise FoxgloveMissingError(
            f"cgi annotate needs the optional Foxglove schemas: {INSTALL_HINT} "
            f"({describe(err)})") from err


@dataclass(frozen=True)
class AnnotateResult:
    """What :func:`annotate_recording` wrote."""

    out: Path
    n_segments: int
    n_transforms: int
    world_frame: str
    #: True: the input's data section was copied verbatim; False: rewritten record by record.
    spliced: bool
    topics: tuple[str, ...] = (SCENE_TOPIC, FRAME_TOPIC, SEGMENTS_TOPIC)


# --- inputs ----------------------------------------------------------------------------


def check_recording(recording: Path) -> None:
    """Raise :class:`AnnotateError` unless ``recording`` is an MCAP file."""
    from cgi_infer.io.readers import detect_format

    fmt = detect_format(recording)
    if fmt != "mcap":
        hint = ("pass the .mcap file of the bag directory" if fmt == "ros2bag"
                else "convert it first, e.g. `mcap convert in.bag out.mcap`"
                if fmt == "ros1bag" else "write the recording as MCAP first")
        raise AnnotateError(f"{show(recording)}: annotate needs an MCAP recording "
                            f"(this is {fmt}; {hint})")
    with Path(recording).open("rb") as f:
        head = f.read(len(_MAGIC))
    if head != _MAGIC:
        raise AnnotateError(f"{show(recording)}: not an MCAP file (no MCAP magic bytes)")


def object_poses(recording: Path, config: ToolConfig) -> PoseStream:
    """The object's poses (the config's ``object_pose_topic``), finite rows only, unit
    quaternions."""
    from cgi_infer.io.readers import open_recording
    from cgi_infer.io.streams import PoseStream

    reader = open_recording(recording, format="mcap")
    streams = reader.read([config.object_pose], [])
    stream = streams.poses.get(config.object_pose.key)
    if stream is None or len(stream) == 0:
        raise AnnotateError(f"{show(recording)}: no object poses on "
                            f"{show(config.object_pose.key)}")
    q = np.asarray(stream.quat_xyzw, dtype=np.float64)
    r = np.asarray(stream.position, dtype=np.float64)
    norm = np.linalg.norm(q, axis=1)
    good = np.isfinite(r).all(axis=1) & np.isfinite(norm) & (norm > 1e-9)
    order = np.argsort(stream.t_ns[good], kind="stable")
    return PoseStream(stream.topic, np.asarray(stream.t_ns[good][order], dtype=np.int64),
                      r[good][order], (q[good] / norm[good, None])[order],
                      frame_id=stream.frame_id, child_frame_id=stream.child_frame_id)


def segment_spans(report: Report, report_path: Path, recording: Path,
                  t_ns: np.ndarray) -> list[tuple[int, int]]:
    """Each segment's (first, last) pose stamp in ns; :class:`AnnotateError` when the
    report is of another recording (another stem, a segment outside its poses' span)."""
    names = f"report {show(report_path)} does not belong to recording {show(recording)}"
    mine, theirs = recording_stem(str(recording)), recording_stem(report.recording)
    if mine != theirs:
        raise AnnotateError(f"{names}: it was made from {theirs!r}, not {mine!r}")
    period = float(np.median(np.diff(t_ns))) if len(t_ns) > 1 else 0.0
    tolerance = max(10_000_000, int(2 * period))
    first, last = int(t_ns[0]), int(t_ns[-1])
    spans: list[tuple[int, int]] = []
    for i, seg in enumerate(report.segments):
        if not (math.isfinite(seg.start) and math.isfinite(seg.end)):
            raise AnnotateError(f"{names}: segment {i} has no finite start and end")
        start, end = round(seg.start * 1e9), round(seg.end * 1e9)
        if start < first - tolerance or end > last + tolerance or end < start:
            raise AnnotateError(
                f"{names}: segment {i} ({seg.start:.3f}-{seg.end:.3f} s) lies outside the "
                f"span of its object poses {first * 1e-9:.3f}-{last * 1e-9:.3f} s")
        lo = int(np.searchsorted(t_ns, start - _SLACK_NS, side="left"))
        hi = int(np.searchsorted(t_ns, end + _SLACK_NS, side="right")) - 1
        if lo <= hi:  # snap to the samples' exact stamps
            start, end = int(t_ns[lo]), int(t_ns[hi])
        spans.append((max(start, 0), max(end, 0)))
    return spans


# --- geometry --------------------------------------------------------------------------


def _matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of unit quaternions x, y, z, w (n, 4)."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], axis=1)


def quat_from_to(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray
                 ) -> tuple[float, float, float, float]:
    """The shortest rotation (x, y, z, w) taking unit vector ``a`` to unit vector ``b``."""
    u, v = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    c = float(u @ v)
    if c < -1.0 + 1e-12:  # opposite: half a turn about any axis normal to a
        axis = np.cross(u, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(u, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return (float(axis[0]), float(axis[1]), float(axis[2]), 0.0)
    xyz = np.cross(u, v)
    q = np.array([xyz[0], xyz[1], xyz[2], 1.0 + c])
    q /= np.linalg.norm(q)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _vec(params: dict[str, Any], key: str, where: str, unit: bool = False) -> np.ndarray:
    try:
        v = np.asarray(params[key], dtype=np.float64).reshape(-1)
    except (KeyError, TypeError, ValueError) as err:
        raise AnnotateError(f"{where}: parameter {key} missing or not 3 numbers") from err
    if v.shape != (3,) or not np.isfinite(v).all():
        raise AnnotateError(f"{where}: parameter {key} must be 3 finite numbers")
    if unit:
        n = float(np.linalg.norm(v))
        if n < 1e-9:
            raise AnnotateError(f"{where}: parameter {key} is a zero vector")
        v = v / n
    return v


def _scalar(params: dict[str, Any], key: str, where: str) -> float:
    value = params.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise AnnotateError(f"{where}: parameter {key} missing or not a finite number")
    return float(value)


@dataclass(frozen=True)
class Shape:
    """One primitive of a segment's scene, in the world frame unless ``in_object``."""

    kind: str  # arrow, disc, sphere, line
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    size: float = 0.0  # arrow length, disc or sphere diameter, line thickness (m)
    alpha: float = 1.0
    points: tuple[tuple[float, float, float], ...] = ()
    in_object: bool = False


def _t(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def segment_shapes(seg: SegmentReport, where: str, r: np.ndarray, q: np.ndarray
                   ) -> tuple[list[Shape], np.ndarray]:
    """The primitives drawing ``seg``'s constraint, and where its label goes; ``r``,
    ``q`` the object's poses over the segment (at least one)."""
    p = {} if seg.parameters is None else seg.parameters.to_report()
    kind = seg.constraint
    shapes: list[Shape] = []
    centre = r.mean(axis=0)
    traced = r
    if "point_body" in p and kind in ("fixed_point", "point_on_plane", "concentric_cylinder",
                                      "point_on_line"):
        body = _vec(p, "point_body", where)
        traced = r + _matrices(q) @ body
        step = max(1, len(traced) // 500)
        shapes.append(Shape("sphere", _t(body), size=0.015, in_object=True))
        shapes.append(Shape("line", (0.0, 0.0, 0.0), size=0.003,
                            points=tuple(_t(x) for x in traced[::step])))
        centre = traced.mean(axis=0)
    if kind in ("axial_rotation", "prismatic", "concentric_cylinder", "screw"):
        d = _vec(p, "axis_direction_world", where, unit=True)
        a = _vec(p, "axis_point_world", where)
        along = (traced - a) @ d
        mid = float(along.mean())
        length = max(0.2, 1.5 * float(along.max() - along.min()))
        tail = a + d * (mid - length / 2)
        shapes.append(Shape("arrow", _t(tail), quat_from_to((1.0, 0.0, 0.0), d), size=length))
        centre = a + d * mid
    elif kind == "point_on_line":  # the line, over the body point's slide and beyond
        d = _vec(p, "line_direction_world", where, unit=True)
        a = _vec(p, "line_point_world", where)
        along = (traced - a) @ d
        mid = float(along.mean())
        length = max(0.2, 1.5 * float(along.max() - along.min()))
        shapes.append(Shape("line", (0.0, 0.0, 0.0), size=0.004,
                            points=(_t(a + d * (mid - length / 2)),
                                    _t(a + d * (mid + length / 2)))))
        centre = a + d * mid
    elif kind in ("point_on_plane", "planar"):
        n = _vec(p, "plane_normal_world", where)
        norm = float(np.linalg.norm(n))
        if norm < 1e-9:
            raise AnnotateError(f"{where}: parameter plane_normal_world is a zero vector")
        offset = _scalar(p, "plane_offset", where) / norm
        n = n / norm
        c = centre - n * (float(centre @ n) - offset)  # the centre's foot on the plane
        spread = traced - c
        radial = np.linalg.norm(spread - np.outer(spread @ n, n), axis=1)
        diameter = max(0.2, 2.4 * float(radial.max()))
        shapes.append(Shape("disc", _t(c), quat_from_to((0.0, 0.0, 1.0), n), size=diameter,
                            alpha=0.3))
        shapes.append(Shape("arrow", _t(c), quat_from_to((1.0, 0.0, 0.0), n), size=0.1))
        centre = c
    elif kind == "fixed_point":
        w = _vec(p, "point_world", where)
        shapes.append(Shape("sphere", _t(w), size=0.03, alpha=0.6))
        centre = w
    elif kind == "rigid":  # the held place of the body origin
        w = _vec(p, "position_world", where)
        shapes.append(Shape("sphere", _t(w), size=0.03, alpha=0.6))
        centre = w
    # free: nothing constrains the object, nothing to draw but the label (at the mean
    # position of its path)
    return shapes, centre


# --- messages --------------------------------------------------------------------------


def _stamp(msg: Any, ns: int) -> None:
    msg.seconds, msg.nanos = divmod(int(ns), 1_000_000_000)


def _format_number(value: Any, scale: float = 1.0, digits: int = 3) -> str:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return "null"
    return f"{value * scale:.{digits}g}"


def segment_facts(index: int, seg: SegmentReport, span: tuple[int, int]) -> dict[str, str]:
    """The annotation of a segment: key -> text (the Event's and the entity's metadata)."""
    conf = seg.details.get("confidence") or {}
    fit = seg.fit_error or {}
    return {
        "segment": str(index),
        "constraint": seg.constraint,
        "start_ns": str(span[0]),
        "end_ns": str(span[1]),
        "n_samples": str(seg.n_samples),
        "confidence": _format_number(conf.get("probability")),
        "ambiguous": json.dumps(conf.get("ambiguous")),
        "runner_up": str(conf.get("runner_up")),
        "fit_error_mean_m": _format_number(fit.get("mean"), digits=4),
        "fit_error_max_m": _format_number(fit.get("max"), digits=4),
        "selection": seg.selection,
    }


def _label(facts: dict[str, str]) -> str:
    text = f"#{facts['segment']} {facts['constraint']}"
    if facts["confidence"] != "null":
        text += f"  p={facts['confidence']}"
    if facts["fit_error_mean_m"] != "null":
        text += f"  fit {float(facts['fit_error_mean_m']) * 1000:.3g} mm"
    return text


def scene_update(index: int, seg: SegmentReport, span: tuple[int, int], world: str,
                 r: np.ndarray, q: np.ndarray, where: str) -> bytes:
    """The ``foxglove.SceneUpdate`` of one segment (serialized)."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    shapes, centre = segment_shapes(seg, where, r, q)
    facts = segment_facts(index, seg, span)
    rgb = TYPE_RGB.get(seg.constraint, _GREY)
    update = SceneUpdate()
    ents = {}
    for in_object in (False, True):
        if in_object and not any(s.in_object for s in shapes):
            continue
        e = update.entities.add()
        _stamp(e.timestamp, span[0])
        lifetime = max(span[1] - span[0], 1)  # a zero lifetime would mean forever
        e.lifetime.seconds, e.lifetime.nanos = divmod(lifetime, 1_000_000_000)
        e.frame_id = OBJECT_FRAME if in_object else world
        e.id = f"cgi/segment/{index}" + ("/body_point" if in_object else "")
        e.frame_locked = in_object
        for k, v in facts.items():
            e.metadata.add(key=k, value=v)
        ents[in_object] = e
    for s in shapes:
        e = ents[s.in_object]
        prim: Any
        if s.kind == "arrow":
            prim = e.arrows.add()
            prim.shaft_length, prim.head_length = 0.85 * s.size, 0.15 * s.size
            prim.shaft_diameter = max(0.004, 0.02 * s.size)
            prim.head_diameter = 2.5 * prim.shaft_diameter
        elif s.kind == "disc":
            prim = e.cylinders.add()
            prim.size.x = prim.size.y = s.size
            prim.size.z = 0.001
            prim.bottom_scale = prim.top_scale = 1.0
        elif s.kind == "sphere":
            prim = e.spheres.add()
            prim.size.x = prim.size.y = prim.size.z = s.size
        else:  # line: the body point's trace
            prim = e.lines.add()
            prim.type = prim.LINE_STRIP
            prim.thickness = s.size
            for x, y, z in s.points:
                prim.points.add(x=x, y=y, z=z)
        prim.pose.position.x, prim.pose.position.y, prim.pose.position.z = s.position
        (prim.pose.orientation.x, prim.pose.orientation.y, prim.pose.orientation.z,
         prim.pose.orientation.w) = s.orientation
        prim.color.r, prim.color.g, prim.color.b = rgb
        prim.color.a = s.alpha
    text = ents[False].texts.add()
    text.pose.position.x, text.pose.position.y, text.pose.position.z = _t(centre)
    text.pose.orientation.w = 1.0
    text.billboard, text.scale_invariant, text.font_size = True, True, 14.0
    text.color.r, text.color.g, text.color.b = rgb
    text.color.a = 1.0
    text.text = _label(facts)
    return bytes(update.SerializeToString())


def segment_event(index: int, seg: SegmentReport, span: tuple[int, int]) -> bytes:
    """The ``foxglove.Event`` of one segment (serialized)."""
    from foxglove_schemas_protobuf.Event_pb2 import Event

    event = Event()
    _stamp(event.start_time, span[0])
    _stamp(event.end_time, span[1])
    for k, v in segment_facts(index, seg, span).items():
        event.metadata.add(key=k, value=v)
    return bytes(event.SerializeToString())


def frame_transforms(poses: PoseStream, world: str) -> list[tuple[int, bytes]]:
    """One ``foxglove.FrameTransform`` world -> :data:`OBJECT_FRAME` per pose."""
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

    msg = FrameTransform(parent_frame_id=world, child_frame_id=OBJECT_FRAME)
    out: list[tuple[int, bytes]] = []
    t_ns = poses.t_ns.tolist()
    r, q = poses.position.tolist(), poses.quat_xyzw.tolist()
    ts, tr, rot = msg.timestamp, msg.translation, msg.rotation
    for t, (x, y, z), (qx, qy, qz, qw) in zip(t_ns, r, q, strict=True):
        ts.seconds, ts.nanos = divmod(t, 1_000_000_000)
        tr.x, tr.y, tr.z = x, y, z
        rot.x, rot.y, rot.z, rot.w = qx, qy, qz, qw
        out.append((t, msg.SerializeToString()))
    return out


# --- MCAP output -----------------------------------------------------------------------


@dataclass
class NewChannel:
    """A channel to add: its protobuf message class, topic and (log time, bytes) messages."""

    topic: str
    message_class: Any
    messages: list[tuple[int, bytes]]


def _schema_data(message_class: Any) -> bytes:
    from mcap_protobuf.schema import build_file_descriptor_set

    return bytes(build_file_descriptor_set(message_class).SerializeToString())


def _channel_metadata(report_path: Path) -> dict[str, str]:
    return {"generated_by": f"cgi {__version__}", "report": Path(report_path).name}


def _read_footer(f: IO[bytes], size: int) -> tuple[int, int] | None:
    """(summary_start, data_end_offset) of an MCAP with a summary, else None."""
    from mcap.opcode import Opcode

    if size < 2 * len(_MAGIC) + _FOOTER_RECORD + _DATA_END_RECORD:
        return None
    f.seek(size - len(_MAGIC) - _FOOTER_RECORD)
    tail = f.read(_FOOTER_RECORD + len(_MAGIC))
    if tail[-len(_MAGIC):] != _MAGIC or tail[0] != Opcode.FOOTER:
        return None
    (length, summary_start, _offsets) = struct.unpack_from("<QQQ", tail, 1)
    if length != 20 or summary_start == 0:
        return None
    data_end = summary_start - _DATA_END_RECORD
    if data_end < len(_MAGIC):
        return None
    f.seek(data_end)
    rec = f.read(_DATA_END_RECORD)
    if len(rec) != _DATA_END_RECORD or rec[0] != Opcode.DATA_END or \
            struct.unpack_from("<Q", rec, 1)[0] != 4:
        return None
    return summary_start, data_end


def _copy_range(src: IO[bytes], dst: IO[bytes], length: int) -> None:
    """The first ``length`` bytes of ``src`` onto ``dst`` at its position (a kernel copy
    where the system offers one)."""
    dst.flush()
    base = dst.tell()
    done = 0
    try:
        while done < length:
            n = os.copy_file_range(src.fileno(), dst.fileno(), length - done, done,
                                   base + done)
            if n == 0:
                break
            done += n
    except (AttributeError, OSError):  # no copy_file_range, or not between these files
        pass
    dst.seek(base + done)
    src.seek(done)
    remaining = length - done
    while remaining:
        block = src.read(min(remaining, 1 << 22))
        if not block:
            raise CopyError("the recording ended while it was copied")
        dst.write(block)
        remaining -= len(block)


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish


def _chunks(messages: list[tuple[int, int, bytes]], compression: str
            ) -> list[tuple[Any, dict[int, list[tuple[int, int]]]]]:
    """(Chunk record, its message index: channel -> [(log time, offset)]) per ~1 MiB of
    (log time, channel, data) messages in time order; publish time = log time."""
    from mcap.opcode import Opcode
    from mcap.records import Chunk

    out = []
    parts: list[bytes] = []
    size = 0
    index: dict[int, list[tuple[int, int]]] = {}
    start = end = 0
    head = _MESSAGE_HEAD.pack
    for n, (t, channel, data) in enumerate(messages):
        if not index:
            start = t
        end = max(end, t)
        index.setdefault(channel, []).append((t, size))
        record = head(Opcode.MESSAGE, 22 + len(data), channel, 0, t, t)
        parts += (record, data)
        size += len(record) + len(data)
        if size >= _CHUNK_BYTES or n == len(messages) - 1:
            raw = b"".join(parts)
            packed = _compress(raw, compression)
            out.append((Chunk(compression=compression, data=packed, message_start_time=start,
                              message_end_time=end, uncompressed_crc=zlib.crc32(raw),
                              uncompressed_size=len(raw)), index))
            parts, size, index, end = [], 0, {}, 0
    return out


def _message_index(channel: int, entries: list[tuple[int, int]]) -> bytes:
    """A MessageIndex record: (log time, offset in the chunk's records) per message."""
    pairs = np.asarray(entries, dtype="<u8").tobytes()
    from mcap.opcode import Opcode

    return struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + len(pairs), channel,
                       len(pairs)) + pairs


def _compress(raw: bytes, compression: str) -> bytes:
    if compression == "zstd":
        import zstandard

        return bytes(zstandard.ZstdCompressor().compress(raw))
    return raw


def _new_records(channels: Sequence[NewChannel], schema_base: int, channel_base: int,
                 report_path: Path) -> tuple[list[Any], list[Any], list[tuple[int, int, bytes]]]:
    from mcap.records import Channel, Schema

    schemas, chans, messages = [], [], []
    for k, ch in enumerate(channels):
        name = ch.message_class.DESCRIPTOR.full_name
        schemas.append(Schema(id=schema_base + k, name=name, encoding="protobuf",
                              data=_schema_data(ch.message_class)))
        chans.append(Channel(id=channel_base + k, topic=ch.topic, message_encoding="protobuf",
                             schema_id=schema_base + k, metadata=_channel_metadata(report_path)))
        messages += [(t, channel_base + k, data) for t, data in ch.messages]
    messages.sort(key=lambda m: (m[0], m[1]))
    return schemas, chans, messages


def splice_mcap(src: IO[bytes], dst: IO[bytes], channels: Sequence[NewChannel],
                report_path: Path) -> bool:
    """Copy the indexed MCAP ``src`` onto ``dst`` with ``channels`` added after its data
    section (which stays byte-identical) and a summary indexing both. False (nothing
    written) when ``src`` is not an MCAP this can extend; then use :func:`rewrite_mcap`."""
    from mcap.data_stream import RecordBuilder
    from mcap.opcode import Opcode
    from mcap.reader import SeekingReader
    from mcap.records import (
        ChunkIndex,
        DataEnd,
        Footer,
        Metadata,
        MetadataIndex,
        Statistics,
        SummaryOffset,
    )

    size = os.fstat(src.fileno()).st_size
    found = _read_footer(src, size)
    if found is None:
        return False
    _summary_start, data_end = found
    src.seek(0)
    summary = SeekingReader(src, record_size_limit=_RECORD_LIMIT).get_summary()
    stats = summary.statistics if summary is not None else None
    if (summary is None or stats is None or not summary.chunk_indexes
            or stats.chunk_count != len(summary.chunk_indexes)
            or stats.channel_count != len(summary.channels)
            or stats.schema_count != len(summary.schemas)
            or stats.attachment_count != len(summary.attachment_indexes)
            or stats.metadata_count != len(summary.metadata_indexes)):
        return False
    src.seek(data_end + 9)
    (data_crc,) = struct.unpack("<I", src.read(4))

    schema_base = max(summary.schemas, default=0) + 1
    channel_base = max(summary.channels, default=0) + 1
    if channel_base + len(channels) > 0xFFFF:
        return False
    schemas, chans, messages = _new_records(channels, schema_base, channel_base, report_path)
    compression = summary.chunk_indexes[0].compression or "zstd"
    if compression not in ("zstd", ""):
        compression = "zstd"

    dst.seek(0)
    _copy_range(src, dst, data_end)
    offset = data_end
    crc = data_crc

    def emit(data: bytes) -> None:
        nonlocal offset, crc
        dst.write(data)
        if data_crc:
            crc = zlib.crc32(data, crc)
        offset += len(data)

    b: Any = RecordBuilder()  # mcap's builder is untyped
    for rec in (*schemas, *chans):
        rec.write(b)
    emit(b.end())
    chunk_indexes = []
    for chunk, index in _chunks(messages, compression):
        chunk.write(b)
        chunk_start, body = offset, b.end()
        emit(body)
        offsets = {}
        for channel, entries in index.items():
            offsets[channel] = offset
            emit(_message_index(channel, entries))
        chunk_indexes.append(ChunkIndex(
            message_start_time=chunk.message_start_time, message_end_time=chunk.message_end_time,
            chunk_start_offset=chunk_start, chunk_length=len(body),
            message_index_offsets=offsets, message_index_length=offset - chunk_start - len(body),
            compression=chunk.compression, compressed_size=len(chunk.data),
            uncompressed_size=chunk.uncompressed_size))
    meta = Metadata(name="cgi.annotate", metadata=_channel_metadata(report_path))
    meta_offset = offset
    meta.write(b)
    emit(b.end())
    metadata_indexes = [*summary.metadata_indexes,
                        MetadataIndex(offset=meta_offset, length=offset - meta_offset,
                                      name=meta.name)]
    DataEnd(crc if data_crc else 0).write(b)
    emit(b.end())

    counts = dict(stats.channel_message_counts)
    for ch in chans:
        counts[ch.id] = sum(1 for m in messages if m[1] == ch.id)
    times = [m[0] for m in messages]
    new_stats = Statistics(
        message_count=stats.message_count + len(messages),
        schema_count=stats.schema_count + len(schemas),
        channel_count=stats.channel_count + len(chans),
        attachment_count=stats.attachment_count,
        metadata_count=stats.metadata_count + 1,
        chunk_count=stats.chunk_count + len(chunk_indexes),
        message_start_time=min([stats.message_start_time, *times[:1]]) if stats.message_count
        else min(times, default=0),
        message_end_time=max([stats.message_end_time, *times[-1:]]),
        channel_message_counts=counts)
    groups: list[tuple[int, Sequence[Any]]] = [
        (Opcode.SCHEMA, [*summary.schemas.values(), *schemas]),
        (Opcode.CHANNEL, [*summary.channels.values(), *chans]),
        (Opcode.STATISTICS, [new_stats]),
        (Opcode.CHUNK_INDEX, [*summary.chunk_indexes, *chunk_indexes]),
        (Opcode.ATTACHMENT_INDEX, summary.attachment_indexes),
        (Opcode.METADATA_INDEX, metadata_indexes),
    ]
    summary_start = offset
    sb: Any = RecordBuilder()
    summary_offsets = []
    for opcode, records in groups:
        if not records:
            continue
        group_start = sb.count
        for rec in records:
            rec.write(sb)
        summary_offsets.append(SummaryOffset(group_opcode=opcode,
                                             group_start=summary_start + group_start,
                                             group_length=sb.count - group_start))
    summary_offset_start = summary_start + sb.count
    for so in summary_offsets:
        so.write(sb)
    data = sb.end()
    summary_crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start,
                                         summary_offset_start), zlib.crc32(data))
    dst.write(data)
    Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
           summary_crc=summary_crc).write(b)
    dst.write(b.end())
    dst.write(_MAGIC)
    return True


def rewrite_mcap(src: IO[bytes], dst: IO[bytes], channels: Sequence[NewChannel],
                 report_path: Path) -> None:
    """Copy every record of the MCAP ``src`` onto ``dst`` through the mcap writer
    (schemas and channels renumbered in order of appearance; messages' bytes, log and
    publish times and sequence numbers unchanged), then ``channels``."""
    from mcap.records import Attachment, Channel, DataEnd, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    src.seek(0)
    writer: Any = Writer(dst, compression=CompressionType.ZSTD)
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    started = False
    for rec in StreamReader(src, skip_magic=False, record_size_limit=_RECORD_LIMIT).records:
        if isinstance(rec, Header):
            writer.start(profile=rec.profile, library=rec.library)
            started = True
        elif isinstance(rec, Schema) and rec.id not in schema_ids:
            schema_ids[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
        elif isinstance(rec, Channel) and rec.id not in channel_ids:
            if rec.topic.startswith(TOPIC_PREFIX):
                raise CopyError(_ANNOTATED.format(show(rec.topic)))
            channel_ids[rec.id] = writer.register_channel(
                rec.topic, rec.message_encoding, schema_ids.get(rec.schema_id, 0),
                rec.metadata)
        elif isinstance(rec, Message):
            if rec.channel_id not in channel_ids:
                raise CopyError(f"message on channel {rec.channel_id} before its "
                                    "channel record")
            writer.add_message(channel_ids[rec.channel_id], rec.log_time, rec.data,
                               rec.publish_time, rec.sequence)
        elif isinstance(rec, Attachment):
            writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type,
                                  rec.data)
        elif isinstance(rec, Metadata):
            writer.add_metadata(rec.name, rec.metadata)
        elif isinstance(rec, DataEnd):
            break
    if not started:
        raise CopyError("no MCAP header record")
    for ch in channels:
        schema = writer.register_schema(ch.message_class.DESCRIPTOR.full_name, "protobuf",
                                        _schema_data(ch.message_class))
        cid = writer.register_channel(ch.topic, "protobuf", schema,
                                      _channel_metadata(report_path))
        for t, data in ch.messages:
            writer.add_message(cid, t, data, t)
    writer.add_metadata("cgi.annotate", _channel_metadata(report_path))
    writer.finish()


_ANNOTATED = "already has {} (an annotated file?); annotate the original recording"


def _existing_topics(recording: Path) -> list[str]:
    from mcap.reader import make_reader

    with Path(recording).open("rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except Exception:  # no footer or a damaged one: the copy reports it
            return []
    return [] if summary is None else [c.topic for c in summary.channels.values()]


def annotate_recording(recording: Path, report_path: Path, out: Path, *,
                       config: Path | None = None, tool: str | None = None,
                       rewrite: bool = False) -> AnnotateResult:
    """Write ``out``: the MCAP ``recording`` plus the Foxglove channels of the report at
    ``report_path`` (module docstring). ``config`` / ``tool`` as for ``cgi infer`` (the
    object pose source). ``rewrite`` forces the record-by-record copy. ``out`` appears
    whole or not at all; the inputs are only read."""
    from cgi_infer.io.atomic import atomic_output
    from cgi_infer.io.config import resolve_config, sibling_config_path
    from cgi_infer.io.files import check_output_file, check_regular, refuse_overwrite

    recording, report_path, out = Path(recording), Path(report_path), Path(out)
    require_foxglove()
    check_regular(recording)
    inputs = [(recording, "recording"), (report_path, "report"),
              (sibling_config_path(recording), "recording's config")]
    inputs += [(Path(c), "config") for c in (config, tool) if c is not None]
    refuse_overwrite(out, inputs)
    check_output_file(out)
    check_recording(recording)
    report = read_report(report_path)
    taken = [t for t in _existing_topics(recording) if t.startswith(TOPIC_PREFIX)]
    if taken:
        raise AnnotateError(f"{show(recording)}: {_ANNOTATED.format(show(taken[0]))}")
    cfg = resolve_config(recording, config, tool, format="mcap")
    poses = object_poses(recording, cfg)
    spans = segment_spans(report, report_path, recording, poses.t_ns)
    world = poses.frame_id or DEFAULT_WORLD_FRAME

    from foxglove_schemas_protobuf.Event_pb2 import Event
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    scene: list[tuple[int, bytes]] = []
    events: list[tuple[int, bytes]] = []
    for i, (seg, span) in enumerate(zip(report.segments, spans, strict=True)):
        lo = int(np.searchsorted(poses.t_ns, span[0], side="left"))
        hi = int(np.searchsorted(poses.t_ns, span[1], side="right"))
        if hi <= lo:  # no pose inside: the nearest one
            lo = min(lo, len(poses.t_ns) - 1)
            hi = lo + 1
        where = f"{show(report_path)}: segment {i} ({seg.constraint})"
        scene.append((span[0], scene_update(i, seg, span, world, poses.position[lo:hi],
                                            poses.quat_xyzw[lo:hi], where)))
        events.append((span[0], segment_event(i, seg, span)))
    transforms = frame_transforms(poses, world)
    channels = [NewChannel(SCENE_TOPIC, SceneUpdate, scene),
                NewChannel(FRAME_TOPIC, FrameTransform, transforms),
                NewChannel(SEGMENTS_TOPIC, Event, events)]

    import zstandard
    from mcap.exceptions import McapError

    try:
        with recording.open("rb") as src, atomic_output(out, "wb") as dst:
            spliced = not rewrite and splice_mcap(src, dst, channels, report_path)
            if not spliced:
                dst.seek(0)
                dst.truncate()
                rewrite_mcap(src, dst, channels, report_path)
    except CopyError as err:
        raise AnnotateError(f"{show(recording)}: {err}") from err
    except (McapError, struct.error, ValueError, RuntimeError,
            zstandard.ZstdError) as err:
        # mcap's record errors; struct: a record cut short; zstandard's ZstdError and
        # lz4's errors (RuntimeError), a ValueError for a bad UTF-8 name
        raise AnnotateError(f"{show(recording)}: cannot copy the MCAP ({describe(err)}; "
                            "truncated or damaged?)") from err
    return AnnotateResult(out=out, n_segments=len(report.segments),
                          n_transforms=len(transforms), world_frame=world, spliced=spliced)
