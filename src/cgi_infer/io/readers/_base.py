"""Shared read logic of the message-based readers (MCAP, ROS 1 bag, ROS 2 bag).

A subclass provides :meth:`~MessageReader.topics` and :meth:`~MessageReader.raw_batches`
(raw payloads of the named topics only, a batch at a time: one MCAP chunk, or up to
:data:`BATCH_MESSAGES` messages of a bag); :meth:`~MessageReader.read` checks the request
against the index, then decodes each batch into columnar pieces as it comes and joins
each topic's pieces once at the end, so memory holds the decoded arrays plus one batch of
raw bytes, never all payloads of a recording.
"""

from __future__ import annotations

import stat
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, BinaryIO, TypeAlias

import numpy as np

from cgi_infer.core.arrays import IntArray
from cgi_infer.errors import describe, show
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.files import check_regular, stat_input
from cgi_infer.io.readers._decode import (
    RawTopic,
    TfEdge,
    check_kind,
    concat_raw,
    decode_pose,
    decode_tf,
    decode_wrench,
    header_stamps,
    merge_tf_edges,
)
from cgi_infer.io.readers._tf import compose_tf
from cgi_infer.io.streams import (
    PoseSource,
    PoseStream,
    RecordingStreams,
    TopicInfo,
    WrenchStream,
)

#: Messages per topic in one batch of the readers that iterate messages (bags, the
#: ``mcap`` library reader): small enough that a batch's payloads stay a few MiB.
BATCH_MESSAGES = 65_536

#: One batch of a reader: (topic, part, payloads). A topic's parts (its channels) are
#: joined in part order, each part's batches in the order they came. ``None`` says that
#: everything handed on so far comes again (the MCAP walk gave way to the library reader).
Batch: TypeAlias = tuple[str, int, RawTopic] | None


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


#: The most messages per topic preallocated from the index's count (a count read from
#: the file is only a hint: past it the arrays grow, below it they are cut to size).
MAX_HINT = 1 << 26


class _Part:
    """The decoded messages of one part (channel) of a topic, copied batch by batch into
    arrays allocated once from the count hint (untouched capacity costs no memory)."""

    def __init__(self, hint: int) -> None:
        self.hint = hint
        self.n = 0
        self.cols: list[Any] = []
        self.frame = self.child = ""
        self.empty: tuple[IntArray, Any, Any, str, str] | None = None

    def add(self, t_ns: IntArray, a: Any, b: Any, frame: str, child: str) -> None:
        k = int(t_ns.shape[0])
        if k == 0:
            if self.empty is None:
                self.empty = (t_ns, a, b, frame, child)
            return
        if not self.cols:
            cap = max(self.hint, k)
            self.cols = [np.empty((cap, *x.shape[1:]), dtype=x.dtype) for x in (t_ns, a, b)]
            self.frame = frame
        elif self.n + k > self.cols[0].shape[0]:  # more than the hint said: grow
            cap = max(2 * self.cols[0].shape[0], self.n + k)
            grown = []
            for col in self.cols:
                new = np.empty((cap, *col.shape[1:]), dtype=col.dtype)
                new[: self.n] = col[: self.n]
                grown.append(new)
            self.cols = grown
        for col, x in zip(self.cols, (t_ns, a, b), strict=True):
            col[self.n : self.n + k] = x
        self.n += k
        self.child = child

    def result(self) -> tuple[IntArray, Any, Any, str, str] | None:
        if not self.cols:
            return self.empty
        n = self.n
        cols = [c if c.shape[0] == n else c[:n].copy() for c in self.cols]
        self.cols = []
        return cols[0], cols[1], cols[2], self.frame, self.child


class _Columns:
    """Decoded messages of one topic, per part: ``t_ns`` and two value arrays (position
    and quaternion, or force and torque), filled in place batch by batch, so memory holds
    the final arrays plus one batch."""

    def __init__(self, hint: int) -> None:
        self.hint = hint
        self.parts: dict[int, _Part] = {}

    def add(self, part: int, t_ns: IntArray, a: Any, b: Any, frame: str, child: str) -> None:
        if part not in self.parts:
            self.parts[part] = _Part(self.hint)
        self.parts[part].add(t_ns, a, b, frame, child)

    def join(self) -> tuple[IntArray, Any, Any, str, str] | None:
        """(t_ns, a, b, frame of the first message, child frame of the last), or None when
        nothing was added; parts without messages count only when all are empty."""
        results = [r for k in sorted(self.parts) if (r := self.parts[k].result()) is not None]
        self.parts.clear()
        if not results:
            return None
        full = [r for r in results if r[0].shape[0]] or results[:1]
        if len(full) == 1:
            return full[0]
        t_ns, a, b = (np.concatenate([r[k] for r in full]) for k in range(3))
        return t_ns, a, b, full[0][3], full[-1][4]


def _empty_raw(topic: str, msgtype: str) -> RawTopic:
    return RawTopic(topic, msgtype, "cdr", b"", np.zeros(1, np.int64), np.zeros(0, np.int64))


class MessageReader:
    """Base of the readers of message-based recordings."""

    format: str = ""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def topics(self) -> dict[str, TopicInfo]:  # pragma: no cover - abstract
        raise NotImplementedError

    def raw_batches(self, topics: Sequence[str], warnings: list[str]
                    ) -> Iterator[Batch]:  # pragma: no cover - abstract
        """Raw payloads of ``topics`` (only those) a batch at a time; warnings are added
        to ``warnings`` by the end of the iteration."""
        raise NotImplementedError

    def _batches(self, topics: Sequence[str], warnings: list[str]
                 ) -> Iterator[tuple[str, int, RawTopic] | None]:
        """:meth:`raw_batches`, closed (its file too) when the caller stops early."""
        batches = self.raw_batches(topics, warnings)
        try:
            yield from batches
        finally:
            close = getattr(batches, "close", None)
            if close is not None:
                close()

    def raw_topics(self, topics: Sequence[str]) -> tuple[dict[str, RawTopic], list[str]]:
        """All raw payloads of ``topics`` (only those) at once, plus warnings (holds every
        payload: :meth:`read` and :meth:`stamps` decode batch by batch instead)."""
        warnings: list[str] = []
        pieces: dict[str, dict[int, list[RawTopic]]] = {t: {} for t in topics}
        for item in self._batches(topics, warnings):
            if item is None:
                pieces = {t: {} for t in topics}
                continue
            topic, part, raw = item
            pieces[topic].setdefault(part, []).append(raw)
        index = self.topics()
        out = {}
        for t in topics:
            got = [r for k in sorted(pieces[t]) for r in pieces[t][k]]
            out[t] = concat_raw(got) if got else _empty_raw(t, index[t].msgtype)
        return out, warnings

    def stamps(self, topics: Sequence[str]) -> tuple[dict[str, IntArray], list[str]]:
        """Header stamps of every message of ``topics`` (:func:`header_stamps`, batch by
        batch), plus warnings."""
        warnings: list[str] = []
        pieces: dict[str, dict[int, list[IntArray]]] = {t: {} for t in topics}
        for item in self._batches(topics, warnings):
            if item is None:
                pieces = {t: {} for t in topics}
                continue
            topic, part, raw = item
            pieces[topic].setdefault(part, []).append(header_stamps(raw))
        out = {}
        for t in topics:
            got = [s for k in sorted(pieces[t]) for s in pieces[t][k]]
            out[t] = np.concatenate(got) if got else np.zeros(0, np.int64)
        return out, warnings

    def read(self, poses: Sequence[PoseSource], wrenches: Sequence[str]) -> RecordingStreams:
        """Decode the pose sources and wrench topics asked for (and nothing else)."""
        index = self.topics()
        wanted: list[str] = []
        static_of: dict[str, list[str]] = {}
        kinds: dict[str, str] = {}
        for src in poses:
            if src.topic not in index:
                raise missing_topic(self.path, src.topic, index)
            if src.child is not None:
                check_kind(index[src.topic].msgtype, "tf", str(self.path), src.topic)
                static_of[src.topic] = static_topics_for(src.topic, index)
                wanted += [src.topic, *static_of[src.topic]]
                for t in (src.topic, *static_of[src.topic]):
                    kinds[t] = "tf"
            else:
                check_kind(index[src.topic].msgtype, "pose", str(self.path), src.topic)
                wanted.append(src.topic)
                kinds[src.topic] = "pose"
        for topic in wrenches:
            if topic not in index:
                raise missing_topic(self.path, topic, index)
            check_kind(index[topic].msgtype, "wrench", str(self.path), topic)
            wanted.append(topic)
            kinds[topic] = "wrench"
        wanted = list(dict.fromkeys(wanted))
        warnings: list[str] = []
        def hint(t: str) -> int:
            return max(0, min(int(index[t].count), MAX_HINT))

        columns = {t: _Columns(hint(t)) for t in wanted if kinds[t] != "tf"}
        tf_pieces: dict[str, dict[int, list[dict[tuple[str, str], TfEdge]]]] = {
            t: {} for t in wanted if kinds[t] == "tf"}
        for item in self._batches(wanted, warnings):
            if item is None:
                columns = {t: _Columns(hint(t)) for t in columns}
                tf_pieces = {t: {} for t in tf_pieces}
                continue
            topic, part, raw = item
            self._decode_batch(topic, part, raw, kinds[topic], columns, tf_pieces)
            del raw, item
        out = RecordingStreams(str(self.path), self.format, index, warnings=list(warnings))
        streams: dict[str, PoseStream | WrenchStream] = {}
        for topic, cols in columns.items():
            joined = cols.join()
            if joined is None:  # no message at all: decode an empty batch as before
                self._decode_batch(topic, 0, _empty_raw(topic, index[topic].msgtype),
                                   kinds[topic], columns, tf_pieces)
                joined = cols.join()
                assert joined is not None
            t_ns, a, b, frame, child = joined
            if kinds[topic] == "pose":
                streams[topic] = PoseStream(topic, t_ns, a, b, frame_id=frame,
                                            child_frame_id=child)
            else:
                streams[topic] = WrenchStream(topic, t_ns, a, b, frame_id=frame)
        tf_edges = {t: merge_tf_edges([e for k in sorted(parts) for e in parts[k]])
                    for t, parts in tf_pieces.items()}
        for src in poses:
            if src.child is None:
                stream = streams[src.topic]
                assert isinstance(stream, PoseStream)
                out.poses[src.key] = stream
                continue
            edges: dict[tuple[str, str], TfEdge] = {}
            for st in static_of[src.topic]:
                edges.update(tf_edges[st])
            edges.update(tf_edges[src.topic])
            out.poses[src.key] = compose_tf(edges, src.parent or "", src.child,
                                            src.topic, str(self.path))
        for topic in wrenches:
            stream = streams[topic]
            assert isinstance(stream, WrenchStream)
            out.wrenches[topic] = stream
        return out

    def _decode_batch(self, topic: str, part: int, raw: RawTopic, kind: str,
                      columns: dict[str, _Columns],
                      tf_pieces: dict[str, dict[int, list[dict[tuple[str, str], TfEdge]]]]
                      ) -> None:
        """Decode one batch into its topic's pieces."""
        try:
            if kind == "tf":
                edges = decode_tf(raw, static=topic.endswith("_static"))
                tf_pieces[topic].setdefault(part, []).append(edges)
            elif kind == "pose":
                p = decode_pose(raw)
                columns[topic].add(part, p.t_ns, p.position, p.quat_xyzw, p.frame_id,
                                   p.child_frame_id)
            else:
                w = decode_wrench(raw)
                columns[topic].add(part, w.t_ns, w.force, w.torque, w.frame_id, "")
        except RecordingError:
            raise
        except Exception as err:  # a payload the library cannot deserialise
            raise RecordingError(f"{self.path}: cannot decode messages: {describe(err)}") from err


def read_at(f: BinaryIO, path: Path | str, off: int, n: int) -> bytes:
    """``n`` bytes at offset ``off`` of the open binary file ``f`` (the caller checked they
    lie in the file); an OS error or a short read is a one-line :class:`RecordingError`
    naming ``path`` (a file that changed while being read)."""
    try:
        f.seek(off)
        data = f.read(n)
    except OSError as err:
        raise RecordingError(f"{path}: cannot read: {err.strerror}") from err
    if len(data) != n:
        raise RecordingError(
            f"{path}: the file ended at byte {off + len(data)} while {n} bytes at "
            f"byte {off} were read (did it change while being read?)")
    return data
