"""Shared read logic of the message-based readers (MCAP, ROS 1 bag, ROS 2 bag).

A subclass provides :meth:`topics` and :meth:`raw_topics` (raw payloads of the named
topics only); :meth:`read` checks the request against the index, then decodes.
"""

from __future__ import annotations

import stat
from collections.abc import Sequence
from pathlib import Path

from cgi_infer.errors import describe, show
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.files import check_regular, stat_input
from cgi_infer.io.readers._decode import (
    RawTopic,
    TfEdge,
    check_kind,
    decode_pose,
    decode_tf,
    decode_wrench,
)
from cgi_infer.io.readers._tf import compose_tf
from cgi_infer.io.streams import PoseSource, RecordingStreams, TopicInfo


def missing_topic(path: Path, topic: str, topics: dict[str, TopicInfo]) -> RecordingError:
    """The error for a topic the file does not have (lists the topics it has)."""
    have = ", ".join(show(t) for t in sorted(topics)) or "none"
    return RecordingError(f"{show(path)}: topic {show(topic)} not in the recording "
                          f"(topics: {have})")


def check_path(path: Path, directory: bool = True) -> None:
    """Raise :class:`RecordingError` for a missing or empty input, or one that is neither
    a regular file nor (where ``directory``) a directory (a FIFO, a device, a link to one)."""
    st = stat_input(path)
    if stat.S_ISDIR(st.st_mode):
        if not directory:
            raise RecordingError(f"{path}: is a directory, not a recording file")
        return
    check_regular(path)
    if st.st_size == 0:
        raise RecordingError(f"{path}: empty file, not a recording")


def static_topics_for(topic: str, topics: dict[str, TopicInfo]) -> list[str]:
    """The static TF topics that go with TF topic ``topic`` (``/tf`` -> ``/tf_static``)."""
    out = []
    for cand in (topic + "_static", "/tf_static"):
        if cand != topic and cand in topics and cand not in out:
            out.append(cand)
    return out


class MessageReader:
    """Base of the readers of message-based recordings."""

    format: str = ""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def topics(self) -> dict[str, TopicInfo]:  # pragma: no cover - abstract
        raise NotImplementedError

    def raw_topics(self, topics: Sequence[str]) -> tuple[dict[str, RawTopic], list[str]]:
        """Raw payloads of ``topics`` (only those), plus warnings."""
        raise NotImplementedError  # pragma: no cover - abstract

    def read(self, poses: Sequence[PoseSource], wrenches: Sequence[str]) -> RecordingStreams:
        """Decode the pose sources and wrench topics asked for (and nothing else)."""
        index = self.topics()
        wanted: list[str] = []
        static_of: dict[str, list[str]] = {}
        for src in poses:
            if src.topic not in index:
                raise missing_topic(self.path, src.topic, index)
            if src.child is not None:
                check_kind(index[src.topic].msgtype, "tf", str(self.path), src.topic)
                static_of[src.topic] = static_topics_for(src.topic, index)
                wanted += [src.topic, *static_of[src.topic]]
            else:
                check_kind(index[src.topic].msgtype, "pose", str(self.path), src.topic)
                wanted.append(src.topic)
        for topic in wrenches:
            if topic not in index:
                raise missing_topic(self.path, topic, index)
            check_kind(index[topic].msgtype, "wrench", str(self.path), topic)
            wanted.append(topic)
        wanted = list(dict.fromkeys(wanted))
        raw, warnings = self.raw_topics(wanted)
        out = RecordingStreams(str(self.path), self.format, index, warnings=list(warnings))
        tf_cache: dict[str, dict[tuple[str, str], TfEdge]] = {}
        try:
            for src in poses:
                if src.child is None:
                    out.poses[src.key] = decode_pose(raw[src.topic])
                    continue
                edges = tf_cache.get(src.topic)
                if edges is None:
                    edges = {}
                    for st in static_of[src.topic]:
                        edges.update(decode_tf(raw[st], static=True))
                    edges.update(decode_tf(raw[src.topic], static=src.topic.endswith("_static")))
                    tf_cache[src.topic] = edges
                out.poses[src.key] = compose_tf(edges, src.parent or "", src.child,
                                                src.topic, str(self.path))
            for topic in wrenches:
                out.wrenches[topic] = decode_wrench(raw[topic])
        except RecordingError:
            raise
        except Exception as err:  # a payload the library cannot deserialise
            raise RecordingError(f"{self.path}: cannot decode messages: {describe(err)}") from err
        return out
