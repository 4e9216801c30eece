"""MCAP recordings, ROS 2 profile (``ros2msg`` / ``cdr``) and ROS 1 profile (``ros1msg`` /
``ros1``).

The fast path is the lean walk of :mod:`._mcap_fast` plus the structured views of
:mod:`._decode`; anything the walk does not understand falls back to the ``mcap`` library
reader (same payloads, same decoders). Both stream: the file is read one chunk at a time
and each chunk's payloads of the requested topics are handed on as one batch
(:meth:`McapReader.raw_batches`), so memory holds about one chunk of raw bytes besides
the decoded arrays. A truncated file keeps what precedes the damage and says in
:attr:`RecordingStreams.warnings` how many bytes were dropped.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import BinaryIO

from cgi_infer.errors import describe
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.readers import _mcap_fast as fast
from cgi_infer.io.readers._base import BATCH_MESSAGES, Batch, MessageReader, check_path
from cgi_infer.io.readers._decode import Encoding, RawTopic, raw_from_payloads
from cgi_infer.io.streams import TopicInfo

#: What damage the walk did not foresee raises from struct, numpy and int conversions.
_DAMAGE = (struct.error, ValueError, OverflowError, IndexError, UnicodeDecodeError,
           MemoryError)


def _encoding(message_encoding: str) -> Encoding | None:
    enc = message_encoding.lower()
    if enc == "cdr":
        return "cdr"
    if enc == "ros1":
        return "ros1"
    return None


class McapReader(MessageReader):
    """Reads an ``.mcap`` file (opened read-only, read one chunk at a time)."""

    format = "mcap"

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        check_path(self.path, directory=False)
        if self.path.is_dir():
            raise RecordingError(f"{self.path}: is a directory, not an MCAP file")
        self._idx: fast.McapIndex | None = None
        self._size = -1
        self._library = False
        self._topics: dict[str, TopicInfo] | None = None
        self._lib_types: dict[str, tuple[str, str]] = {}

    # ------------------------------------------------------------------ index
    def _open(self) -> tuple[BinaryIO, fast.Walker]:
        """The file, open read-only, and a walker over it (one pass)."""
        try:
            f = self.path.open("rb")
        except OSError as err:
            raise RecordingError(f"{self.path}: cannot read: {err.strerror}") from err
        try:
            return f, fast.Walker(f, str(self.path))
        except BaseException:
            f.close()
            raise

    def _index(self) -> fast.McapIndex | None:
        if self._idx is not None or self._library:
            return self._idx
        f, walker = self._open()
        with f:
            try:
                try:
                    idx = walker.summary()
                except (fast.Unusual, struct.error, ValueError, UnicodeDecodeError):
                    idx = None  # a damaged summary section: the data section may still be fine
                if idx is None:
                    idx = walker.scan()
            except fast.Unusual:
                self._library = True
                return None
            except _DAMAGE as err:
                raise RecordingError(
                    f"{self.path}: damaged MCAP records: {describe(err)}") from err
        self._idx, self._size = idx, walker.size
        return idx

    def topics(self) -> dict[str, TopicInfo]:
        """Topics with their schema name and message count (from the summary if any)."""
        if self._topics is not None:
            return self._topics
        idx = self._index()
        if idx is None:
            self._topics = self._library_topics()
            return self._topics
        out: dict[str, TopicInfo] = {}
        for cid, ch in sorted(idx.channels.items()):
            schema = idx.schemas.get(ch.schema_id)
            msgtype = schema.name if schema is not None else ""
            prev = out.get(ch.topic)
            count = idx.counts.get(cid, 0) + (prev.count if prev else 0)
            out[ch.topic] = TopicInfo(ch.topic, msgtype, count, idx.first_ns.get(cid),
                                      idx.last_ns.get(cid))
        self._topics = out
        return out

    # ------------------------------------------------------------------ payloads
    def raw_batches(self, topics: Sequence[str], warnings: list[str]) -> Iterator[Batch]:
        """Payloads of ``topics``, chunk by chunk, through the lean walk (the library
        reader on anything unusual, after a restart marker)."""
        idx = self._index()
        if idx is not None:
            plan = self._plan(idx, topics)
            try:
                f, walker = self._open()
                with f:
                    if walker.size != self._size:
                        raise RecordingError(f"{self.path}: changed while being read (was "
                                             f"{self._size} bytes, now {walker.size})")
                    for buf, starts in walker.blocks(idx, set(plan)):
                        for cid, st in starts.items():
                            topic, part, enc, msgtype, text = plan[cid]
                            data, offsets, log_ns = fast.payloads(
                                [fast.ChannelRecords(buf, st)], str(self.path), topic)
                            yield topic, part, RawTopic(topic, msgtype, enc, data, offsets,
                                                        log_ns, msgdef=text)
                warnings.extend(idx.warnings)
                return
            except fast.Unusual:
                self._library = True
                yield None  # what was handed on comes again, from the library reader
            except _DAMAGE as err:  # a check the walk lacks: still one line naming the file
                raise RecordingError(f"{self.path}: damaged MCAP file: {describe(err)}") from err
        yield from self._library_batches(topics)

    def _plan(self, idx: fast.McapIndex, topics: Sequence[str]
              ) -> dict[int, tuple[str, int, Encoding, str, str]]:
        """Channel id -> (topic, part, encoding, type, definition) of the wanted channels;
        a topic's channels are its parts in channel id order, all read as its first."""
        by_topic: dict[str, list[int]] = {}
        for cid, ch in sorted(idx.channels.items()):
            by_topic.setdefault(ch.topic, []).append(cid)
        plan: dict[int, tuple[str, int, Encoding, str, str]] = {}
        for topic in topics:
            cids = by_topic.get(topic, [])
            if not cids:
                raise RecordingError(f"{self.path}: topic {topic} not in the recording")
            ch = idx.channels[cids[0]]
            enc = _encoding(ch.message_encoding)
            if enc is None:
                raise RecordingError(
                    f"{self.path}: topic {topic}: message encoding {ch.message_encoding!r} "
                    "is not cdr or ros1"
                )
            schema = idx.schemas.get(ch.schema_id)
            msgtype = schema.name if schema is not None else ""
            text = schema.data.decode("utf-8", "replace") if schema is not None else ""
            for part, cid in enumerate(cids):
                plan[cid] = (topic, part, enc, msgtype, text)
        return plan

    # ------------------------------------------------------------------ library fallback
    def _library_topics(self) -> dict[str, TopicInfo]:
        try:
            with self.path.open("rb") as f:
                from mcap.reader import make_reader

                reader = make_reader(f)
                summary = reader.get_summary()
                if summary is None:
                    counts: dict[str, int] = {}
                    types: dict[str, str] = {}
                    for schema, channel, _msg in reader.iter_messages():
                        counts[channel.topic] = counts.get(channel.topic, 0) + 1
                        types[channel.topic] = schema.name if schema else ""
                        self._lib_types[channel.topic] = (types[channel.topic],
                                                          channel.message_encoding)
                    return {t: TopicInfo(t, types[t], n) for t, n in counts.items()}
                stats = summary.statistics
                out: dict[str, TopicInfo] = {}
                for cid, ch in summary.channels.items():
                    schema = summary.schemas.get(ch.schema_id)
                    n = stats.channel_message_counts.get(cid, 0) if stats else 0
                    name = schema.name if schema else ""
                    self._lib_types[ch.topic] = (name, ch.message_encoding)
                    out[ch.topic] = TopicInfo(ch.topic, name, n)
                return out
        except RecordingError:
            raise
        except Exception as err:
            raise RecordingError(f"{self.path}: not a readable MCAP file: {describe(err)}") from err

    def _library_batches(self, topics: Sequence[str]) -> Iterator[Batch]:
        """Payloads of ``topics`` from the ``mcap`` library reader, in batches of at most
        :data:`BATCH_MESSAGES` messages per topic."""
        from mcap.reader import make_reader

        payloads: dict[str, list[bytes]] = {t: [] for t in topics}
        logs: dict[str, list[int]] = {t: [] for t in topics}
        meta: dict[str, tuple[str, str, str]] = {}  # type, message encoding, definition

        def batch(t: str) -> Batch:
            name, menc, text = meta.get(t) or (*(self._lib_types.get(t) or ("", "cdr")), "")
            enc = _encoding(menc)
            if enc is None:
                raise RecordingError(f"{self.path}: topic {t}: message encoding {menc!r} "
                                     "is not cdr or ros1")
            raw = raw_from_payloads(t, name, enc, payloads[t], logs[t], text)
            payloads[t], logs[t] = [], []
            return t, 0, raw

        try:
            with self.path.open("rb") as f:
                reader = make_reader(f)
                for schema, channel, msg in reader.iter_messages(topics=list(topics),
                                                                 log_time_order=False):
                    t = channel.topic
                    payloads[t].append(msg.data)
                    logs[t].append(msg.log_time)
                    if t not in meta:
                        meta[t] = (schema.name if schema else "", channel.message_encoding,
                                   schema.data.decode("utf-8", "replace") if schema else "")
                    if len(payloads[t]) >= BATCH_MESSAGES:
                        yield batch(t)
        except RecordingError:
            raise
        except Exception as err:
            raise RecordingError(f"{self.path}: damaged MCAP file: {describe(err)}") from err
        for t in topics:
            if payloads[t] or t not in meta:
                yield batch(t)



