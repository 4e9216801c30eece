"""ROS 1 ``.bag`` files and ROS 2 bag directories (sqlite3 or mcap storage).

ROS 1 bags are read by :mod:`._ros1bag` (the index section, then only the chunks holding
the requested topics, one at a time, payloads gathered with numpy). ROS 2 bags go through
:class:`rosbags.highlevel.AnyReader`, which yields raw CDR payloads; only the connections
of the requested topics are iterated, message by message. Either way the payloads go in
batches to the structured views of :mod:`._decode` (library deserialisation for the other
types), so that no more than a batch of raw payloads is held at once.
:class:`RosbagsRos1BagReader` reads ROS 1 bags through ``rosbags`` too: the reference of
the tests, not registered.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, BinaryIO

from cgi_infer.errors import describe, show
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.files import check_regular
from cgi_infer.io.readers._base import BATCH_MESSAGES, Batch, MessageReader, check_path
from cgi_infer.io.readers._decode import RawTopic, concat_raw, raw_from_payloads, ros2_msgtype
from cgi_infer.io.readers._ros1bag import BagIndex, Connection, Ros1Bag
from cgi_infer.io.streams import TopicInfo


class _AnyBagReader(MessageReader):
    """Common code of the two bag readers."""

    _encoding: Any = "cdr"

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        check_path(self.path)
        self._topics: dict[str, TopicInfo] | None = None

    def _bag_path(self) -> Path:
        return self.path

    def _open(self) -> Any:
        from rosbags.highlevel import AnyReader

        try:
            reader = AnyReader([self._bag_path()])
            reader.open()
        except Exception as err:
            raise RecordingError(
                f"{self.path}: not a readable {self.format}: {describe(err)}"
            ) from err
        return reader

    def topics(self) -> dict[str, TopicInfo]:
        """Topics, types and counts from the bag's index / metadata."""
        if self._topics is None:
            reader = self._open()
            try:
                out: dict[str, TopicInfo] = {}
                for c in reader.connections:
                    prev = out.get(c.topic)
                    n = int(c.msgcount) + (prev.count if prev else 0)
                    out[c.topic] = TopicInfo(c.topic, c.msgtype, n)
                self._topics = out
            finally:
                reader.close()
        return self._topics

    def raw_batches(self, topics: Sequence[str], warnings: list[str]) -> Iterator[Batch]:
        """Payloads of ``topics`` (only their connections are read), message by message
        into batches of at most :data:`BATCH_MESSAGES` messages per topic."""
        reader = self._open()
        payloads: dict[str, list[bytes]] = {t: [] for t in topics}
        logs: dict[str, list[int]] = {t: [] for t in topics}
        types: dict[str, str] = {}
        store = reader.typestore

        def batch(t: str) -> Batch:
            raw = raw_from_payloads(t, types.get(t, ""), self._encoding, payloads[t], logs[t],
                                    store=store)
            payloads[t], logs[t] = [], []
            return t, 0, raw

        try:
            try:
                conns = [c for c in reader.connections if c.topic in payloads]
                for c in conns:
                    types[c.topic] = c.msgtype
                for conn, t, data in reader.messages(connections=conns):
                    topic = conn.topic
                    payloads[topic].append(bytes(data))
                    logs[topic].append(t)
                    if len(logs[topic]) >= BATCH_MESSAGES:
                        yield batch(topic)
            except Exception as err:
                raise RecordingError(
                    f"{self.path}: damaged {self.format}: {describe(err)}") from err
        finally:
            reader.close()
        for t in topics:
            yield batch(t)


#: Payload bytes of a topic handed on at once by the ROS 1 bag reader (about a chunk:
#: a few chunks of raw bytes held, not :data:`BATCH_MESSAGES` messages of each topic).
BATCH_BYTES = 1 << 20


class RosbagsRos1BagReader(_AnyBagReader):
    """A ROS 1 ``.bag`` file through ``rosbags`` (the reference of the tests of
    :class:`Ros1BagReader`; not registered)."""

    format = "ros1bag"
    _encoding = "ros1"

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        _check_ros1_file(self.path)


def _check_ros1_file(path: Path) -> None:
    if path.is_dir():
        raise RecordingError(f"{path}: is a directory, not a ROS 1 bag")
    check_regular(path, "ROS 1 bag")


class Ros1BagReader(MessageReader):
    """A ROS 1 ``.bag`` file (format 2.0), read by :mod:`._ros1bag`: the index section
    for the topics and counts, then only the chunks holding the requested topics, one at
    a time; the payloads of a topic go to :mod:`._decode` in batches of at most
    :data:`BATCH_MESSAGES` messages and about :data:`BATCH_BYTES` bytes, in file order (a
    topic's connections merged in the order their messages lie in the file; rosbags
    orders by log time, the same wherever a topic's log times do not go back)."""

    format = "ros1bag"

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        check_path(self.path)
        _check_ros1_file(self.path)
        self._index: BagIndex | None = None
        self._topics: dict[str, TopicInfo] | None = None

    def _open(self) -> BinaryIO:
        try:
            return self.path.open("rb")
        except OSError as err:
            raise RecordingError(f"{self.path}: cannot read: {err.strerror}") from err

    def _bag_index(self) -> BagIndex:
        if self._index is None:
            with self._open() as f:
                self._index = Ros1Bag(f, str(self.path)).index()
        return self._index

    def topics(self) -> dict[str, TopicInfo]:
        """Topics, types and counts from the connection and chunk info records."""
        if self._topics is None:
            idx = self._bag_index()
            counts: dict[int, int] = {}
            for ch in idx.chunks:
                for c, n in ch.counts.items():
                    counts[c] = counts.get(c, 0) + n
            out: dict[str, TopicInfo] = {}
            for c in sorted(idx.connections):
                conn = idx.connections[c]
                prev = out.get(conn.topic)
                n = counts.get(c, 0) + (prev.count if prev else 0)
                out[conn.topic] = TopicInfo(conn.topic, ros2_msgtype(conn.msgtype), n)
            self._topics = out
        return self._topics

    def _check_definition(self, conn: Connection) -> None:
        """A requested connection's message definition must parse (as rosbags needs it
        to, for the types its default store lacks)."""
        try:
            _parse_definition(conn.msgdef, ros2_msgtype(conn.msgtype))
        except Exception as err:
            raise RecordingError(
                f"{self.path}: not a readable {self.format}: topic {show(conn.topic)}: "
                f"bad message definition of {show(conn.msgtype)}: {describe(err)}") from err

    def raw_batches(self, topics: Sequence[str], warnings: list[str]) -> Iterator[Batch]:
        """Payloads of ``topics`` (only their connections' chunks are read), chunk by
        chunk into batches of at most :data:`BATCH_MESSAGES` messages per topic."""
        idx = self._bag_index()
        warnings.extend(idx.warnings)
        wanted = {c: conn for c, conn in idx.connections.items() if conn.topic in topics}
        for conn in wanted.values():
            self._check_definition(conn)
        types = {conn.topic: ros2_msgtype(conn.msgtype) for conn in wanted.values()}
        defs = {conn.topic: conn.msgdef for conn in wanted.values()}
        pending: dict[str, list[RawTopic]] = {t: [] for t in topics}
        counts = dict.fromkeys(topics, 0)
        sizes = dict.fromkeys(topics, 0)

        def batch(t: str, n: int | None = None) -> Batch:
            """The first ``n`` (default all) pending messages of ``t`` as one batch."""
            got = pending[t]
            if not got:
                return t, 0, raw_from_payloads(t, types.get(t, ""), "ros1", [], [],
                                               msgdef=defs.get(t, ""))
            raw = concat_raw(got)
            if n is None or n >= len(raw):
                pending[t], counts[t], sizes[t] = [], 0, 0
                return t, 0, raw
            head, rest = _split(raw, n)
            pending[t], counts[t], sizes[t] = [rest], len(rest), len(rest.data)
            return t, 0, head

        with self._open() as f:
            bag = Ros1Bag(f, str(self.path))
            for m in bag.read(idx, set(wanted)):
                t = wanted[m.conn].topic
                pending[t].append(RawTopic(t, types[t], "ros1", m.data, m.offsets,
                                           m.log_ns, defs[t]))
                counts[t] += len(m.log_ns)
                sizes[t] += len(m.data)
                while counts[t] >= BATCH_MESSAGES:
                    yield batch(t, BATCH_MESSAGES)
                if sizes[t] >= BATCH_BYTES:
                    yield batch(t)
        for t in topics:
            yield batch(t)


def _split(raw: RawTopic, n: int) -> tuple[RawTopic, RawTopic]:
    """The first ``n`` messages of ``raw`` and the rest."""
    cut = int(raw.offsets[n])
    base = int(raw.offsets[0])
    head = RawTopic(raw.topic, raw.msgtype, raw.encoding, raw.data[base:cut],
                    raw.offsets[: n + 1] - base, raw.log_ns[:n], raw.msgdef, raw.store)
    rest = RawTopic(raw.topic, raw.msgtype, raw.encoding, raw.data[cut : int(raw.offsets[-1])],
                    raw.offsets[n:] - cut, raw.log_ns[n:], raw.msgdef, raw.store)
    return head, rest


@functools.cache
def _parse_definition(msgdef: str, name: str) -> None:
    from rosbags.typesys import get_types_from_msg

    get_types_from_msg(msgdef, name)


class Ros2BagReader(_AnyBagReader):
    """A ROS 2 bag directory (``metadata.yaml`` + ``.db3`` or ``.mcap`` files).

    A path to the ``metadata.yaml`` or to a storage file inside the directory means the
    directory.
    """

    format = "ros2bag"
    _encoding = "cdr"

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        bag = self._bag_path()
        try:
            entries = sorted(bag.iterdir())
        except OSError as err:
            raise RecordingError(f"{bag}: cannot list the bag directory: "
                                 f"{err.strerror or err}") from err
        for entry in entries:  # a FIFO or a device in the bag would block or flood the read
            if not entry.is_dir():
                check_regular(entry, "bag")

    def _bag_path(self) -> Path:
        p = self.path
        return p if p.is_dir() else p.parent
