"""Per-topic CSV exports (format name ``csv-topics``): a directory of CSVs, or one CSV.

File -> topic: the file stem with every ``-`` turned into ``/`` and a leading ``/``
(bagpy's naming: ``/mocap/object/pose`` -> ``mocap-object-pose.csv``; ROS names contain
no ``-``, so the mapping is unambiguous). A directory means all its ``*.csv`` files.

Two column dialects are read (detected from the header):

* bagpy (``bagreader.message_by_topic``): ``Time`` (log time, float seconds),
  ``header.seq``, ``header.stamp.secs``, ``header.stamp.nsecs``, ``header.frame_id``, then
  ``pose.position.x .. pose.orientation.w`` (PoseStamped) or
  ``wrench.force.x .. wrench.torque.z`` (WrenchStamped);
* ``rostopic echo -p``: ``%time`` (log time, integer ns), ``field.header.seq``,
  ``field.header.stamp`` (integer ns), ``field.header.frame_id``, then the same fields with
  a ``field.`` prefix.

The type is PoseStamped when the ``pose.position.x`` column is there, WrenchStamped when
``wrench.force.x`` is. Stamps are exact int64 ns (the log time where the stamp is zero).
The writer (:func:`cgi_infer.io.writers.write_topics_csv`) writes the bagpy dialect.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cgi_infer.core.arrays import IntArray
from cgi_infer.errors import show
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.readers._base import check_path, missing_topic
from cgi_infer.io.readers._decode import check_kind
from cgi_infer.io.readers.csv_wide import (
    MAX_STAMP_S,
    float_columns,
    read_csv_table,
    stamp_column,
    text_column,
)
from cgi_infer.io.streams import PoseSource, PoseStream, RecordingStreams, TopicInfo, WrenchStream

POSE_FIELDS = tuple(f"pose.position.{a}" for a in "xyz") + tuple(
    f"pose.orientation.{a}" for a in "xyzw")
WRENCH_FIELDS = tuple(f"wrench.force.{a}" for a in "xyz") + tuple(
    f"wrench.torque.{a}" for a in "xyz")
PS_TYPE = "geometry_msgs/PoseStamped"
WS_TYPE = "geometry_msgs/WrenchStamped"


def topic_of_file(path: Path) -> str:
    """``mocap-object-pose.csv`` -> ``/mocap/object/pose``."""
    return "/" + path.stem.replace("-", "/").lstrip("/")


def file_stem_of_topic(topic: str) -> str:
    """``/mocap/object/pose`` -> ``mocap-object-pose`` (inverse of :func:`topic_of_file`)."""
    return topic.strip("/").replace("/", "-")


def _int_col(path: Path, header: list[str], table: np.ndarray[Any, Any], name: str) -> IntArray:
    try:
        values = np.char.strip(text_column(path, header, table, name))
        if values.shape[0] and int(np.char.str_len(np.char.lstrip(values, "+-0")).max()) > 19:
            raise ValueError("more than 19 digits")  # would overflow int64
        return values.astype(np.int64)
    except (ValueError, OverflowError) as err:
        raise RecordingError(f"{path}: column {name}: not integers") from err


class TopicsCsvReader:
    """Reader of per-topic CSV exports (see the module docstring)."""

    format = "csv-topics"

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        check_path(self.path)
        if self.path.is_dir():
            files = sorted(self.path.glob("*.csv"))
            if not files:
                raise RecordingError(f"{self.path}: directory holds no .csv files")
        else:
            files = [self.path]
        self._files = {topic_of_file(f): f for f in files}
        self._cache: dict[str, tuple[str, list[str], np.ndarray[Any, Any], str]] = {}

    def _load(self, topic: str) -> tuple[str, list[str], np.ndarray[Any, Any], str]:
        """(msgtype, header without dialect prefix, table, prefix) of a topic's file."""
        if topic not in self._cache:
            f = self._files[topic]
            header, table = read_csv_table(f)
            prefix = "field." if any(h.startswith("field.") for h in header) else ""
            plain = [h[len(prefix):] if prefix and h.startswith(prefix) else h for h in header]
            if POSE_FIELDS[0] in plain:
                msgtype, fields = PS_TYPE, POSE_FIELDS
            elif WRENCH_FIELDS[0] in plain:
                msgtype, fields = WS_TYPE, WRENCH_FIELDS
            else:
                raise RecordingError(f"{f}: topic {topic}: no pose.position.x or "
                                     "wrench.force.x column: not a PoseStamped/WrenchStamped CSV")
            lack = [c for c in fields if c not in plain]
            if lack:
                raise RecordingError(f"{f}: topic {topic}: missing column(s) {', '.join(lack)}")
            self._cache[topic] = (msgtype, plain, table, prefix)
        return self._cache[topic]

    def topics(self) -> dict[str, TopicInfo]:
        out = {}
        for topic in self._files:
            msgtype, _, table, _ = self._load(topic)
            out[topic] = TopicInfo(topic, msgtype, int(table.shape[0]))
        return out

    def _stamps(self, topic: str) -> tuple[IntArray, str]:
        _, h, table, prefix = self._load(topic)
        f = self._files[topic]
        if prefix:  # rostopic echo -p: integer ns
            stamp = _int_col(f, h, table, "header.stamp")
            log = _int_col(f, h, table, "%time") if "%time" in h else stamp
        else:
            secs = _int_col(f, h, table, "header.stamp.secs")
            nsecs = _int_col(f, h, table, "header.stamp.nsecs")
            if secs.size and int(np.abs(secs).max()) > MAX_STAMP_S:
                raise RecordingError(f"{show(f)}: column header.stamp.secs: out of range "
                                     f"(stamps lie within +-{MAX_STAMP_S:.3g} s)")
            stamp = secs * 1_000_000_000 + nsecs
            log = stamp_column(f, h, table, "Time") if "Time" in h else stamp
        frame = str(table[0, h.index("header.frame_id")]) if (
            "header.frame_id" in h and table.shape[0]) else ""
        return np.where(stamp == 0, log, stamp), frame

    def read(self, poses: Sequence[PoseSource], wrenches: Sequence[str]) -> RecordingStreams:
        index = self.topics()
        out = RecordingStreams(str(self.path), self.format, index)
        for src in poses:
            if src.topic not in index:
                raise missing_topic(self.path, src.topic, index)
            if src.child is not None:
                raise RecordingError(f"{self.path}: topic {src.topic}: csv-topics holds no "
                                     "TF messages (parent/child sources need /tf)")
            check_kind(index[src.topic].msgtype, "pose", str(self.path), src.topic)
            _, h, table, _ = self._load(src.topic)
            t_ns, frame = self._stamps(src.topic)
            v = float_columns(self._files[src.topic], h, table, POSE_FIELDS)
            out.poses[src.key] = PoseStream(src.topic, t_ns, v[:, :3].copy(), v[:, 3:].copy(),
                                            frame_id=frame)
        for topic in wrenches:
            if topic not in index:
                raise missing_topic(self.path, topic, index)
            check_kind(index[topic].msgtype, "wrench", str(self.path), topic)
            _, h, table, _ = self._load(topic)
            t_ns, frame = self._stamps(topic)
            v = float_columns(self._files[topic], h, table, WRENCH_FIELDS)
            out.wrenches[topic] = WrenchStream(topic, t_ns, v[:, :3].copy(), v[:, 3:].copy(),
                                               frame_id=frame)
        return out
