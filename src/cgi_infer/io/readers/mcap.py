"""MCAP recordings, ROS 2 profile (``ros2msg`` / ``cdr``) and ROS 1 profile (``ros1msg`` /
``ros1``).

The fast path is the lean walk of :mod:`._mcap_fast` plus the structured views of
:mod:`._decode`; anything the walk does not understand falls back to the ``mcap`` library
reader (same payloads, same decoders). A truncated file keeps what precedes the damage
and says in :attr:`RecordingStreams.warnings` how many bytes were dropped.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path

from cgi_infer.errors import describe
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.readers import _mcap_fast as fast
from cgi_infer.io.readers._base import MessageReader, check_path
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
    """Reads an ``.mcap`` file (opened read-only, read once into memory)."""

    format = "mcap"

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        check_path(self.path, directory=False)
        if self.path.is_dir():
            raise RecordingError(f"{self.path}: is a directory, not an MCAP file")
        self._walker: fast.Walker | None = None
        self._idx: fast.McapIndex | None = None
        self._library = False
        self._topics: dict[str, TopicInfo] | None = None
        self._lib_types: dict[str, tuple[str, str]] = {}

    # ------------------------------------------------------------------ index
    def _index(self) -> fast.McapIndex | None:
        if self._idx is not None or self._library:
            return self._idx
        try:
            data = self.path.read_bytes()
        except OSError as err:
            raise RecordingError(f"{self.path}: cannot read: {err.strerror}") from err
        except MemoryError as err:
            raise RecordingError(f"{self.path}: too large to read into memory") from err
        walker = fast.Walker(data, str(self.path))
        try:
            try:
                idx = walker.summary()
            except (fast.Unusual, struct.error, ValueError, UnicodeDecodeError):
                idx = None  # a damaged summary section: the data section may still be fine
            if idx is None:
                idx = walker.scan(None)
        except fast.Unusual:
            self._library = True
            return None
        except _DAMAGE as err:
            raise RecordingError(f"{self.path}: damaged MCAP records: {describe(err)}") from err
        self._walker, self._idx = walker, idx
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
    def raw_topics(self, topics: Sequence[str]) -> tuple[dict[str, RawTopic], list[str]]:
        """Raw payloads of ``topics`` through the lean walk (library on anything unusual)."""
        idx = self._index()
        if idx is not None and self._walker is not None:
            try:
                return self._raw_fast(idx, self._walker, topics)
            except fast.Unusual:
                self._library = True
            except _DAMAGE as err:  # a check the walk lacks: still one line naming the file
                raise RecordingError(f"{self.path}: damaged MCAP file: {describe(err)}") from err
        return self._raw_library(topics)

    def _raw_fast(self, idx: fast.McapIndex, walker: fast.Walker, topics: Sequence[str]
                  ) -> tuple[dict[str, RawTopic], list[str]]:
        by_topic: dict[str, list[int]] = {}
        for cid, ch in sorted(idx.channels.items()):
            by_topic.setdefault(ch.topic, []).append(cid)
        wanted = {cid for t in topics for cid in by_topic.get(t, [])}
        segs = walker.segments_from_summary(idx, wanted) if idx.has_summary else idx.segments
        out: dict[str, RawTopic] = {}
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
            all_segs = [s for cid in cids for s in segs.get(cid, [])]
            data, offsets, log_ns = fast.payloads(all_segs, str(self.path), topic)
            text = schema.data.decode("utf-8", "replace") if schema is not None else ""
            out[topic] = RawTopic(topic, msgtype, enc, data, offsets, log_ns, msgdef=text)
        return out, list(idx.warnings)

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

    def _raw_library(self, topics: Sequence[str]) -> tuple[dict[str, RawTopic], list[str]]:
        from mcap.reader import make_reader

        payloads: dict[str, list[bytes]] = {t: [] for t in topics}
        logs: dict[str, list[int]] = {t: [] for t in topics}
        meta: dict[str, tuple[str, str]] = {}
        defs: dict[str, str] = {}
        try:
            with self.path.open("rb") as f:
                reader = make_reader(f)
                for schema, channel, msg in reader.iter_messages(topics=list(topics),
                                                                 log_time_order=False):
                    payloads[channel.topic].append(msg.data)
                    logs[channel.topic].append(msg.log_time)
                    meta[channel.topic] = (schema.name if schema else "",
                                           channel.message_encoding)
                    if schema is not None:
                        defs[channel.topic] = schema.data.decode("utf-8", "replace")
        except Exception as err:
            raise RecordingError(f"{self.path}: damaged MCAP file: {describe(err)}") from err
        out: dict[str, RawTopic] = {}
        for t in topics:
            name, menc = meta.get(t) or self._lib_types.get(t) or ("", "cdr")
            enc = _encoding(menc)
            if enc is None:
                raise RecordingError(f"{self.path}: topic {t}: message encoding {menc!r} "
                                     "is not cdr or ros1")
            out[t] = raw_from_payloads(t, name, enc, payloads[t], logs[t], defs.get(t, ""))
        return out, []

