"""A lean MCAP walk: raw payloads of chosen channels, without per-message objects.

The file is read with one ``read()``. With a summary section (footer ``summary_start``
non-zero) the chunk indexes say which chunks hold the wanted channels and where their
message indexes are; only those chunks are decompressed (zstd / lz4 / none, CRC checked)
and the message offsets come from the message index records as numpy arrays. Without a
summary (a truncated file, a writer without indexes) the records are scanned linearly.

Payload bytes are copied per chunk with one numpy gather (or a strided view when the
channel's records are evenly spaced in the chunk) into one buffer per channel.

Anything this walk does not understand raises :class:`Unusual`; the caller then uses the
``mcap`` library reader. Damage it does understand (bad chunk CRC, undecodable compressed
data) raises :class:`cgi_infer.io.errors.RecordingError`; a truncated tail is dropped with a
warning saying how many bytes were lost.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cgi_infer.io.errors import RecordingError
from cgi_infer.io.streams import IntArray

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MSG_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_DATA_END = 7, 8, 0x0B, 0x0F
_MSG_HEADER = 31  # opcode 1 + length 8 + channel 2 + sequence 4 + log 8 + publish 8


class Unusual(Exception):
    """Something the lean walk does not handle; use the library reader."""


@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str


@dataclass
class ChunkIndex:
    start: int  # file offset of the chunk record
    length: int
    msg_index: dict[int, int]  # channel id -> file offset of its message index record
    compression: str
    uncompressed_size: int


@dataclass
class Segment:
    """Message records of one channel inside one buffer (a chunk or the file)."""

    buf: bytes
    starts: IntArray  # offsets of the message records (opcode byte)


@dataclass
class McapIndex:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    first_ns: dict[int, int] = field(default_factory=dict)
    last_ns: dict[int, int] = field(default_factory=dict)
    chunks: list[ChunkIndex] = field(default_factory=list)
    has_summary: bool = False
    warnings: list[str] = field(default_factory=list)
    # filled by a linear scan: segments per channel id
    segments: dict[int, list[Segment]] = field(default_factory=dict)


def _str(buf: bytes, off: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, off)
    end = off + 4 + n
    if end > len(buf):
        raise Unusual("string past end of record")
    return buf[off + 4 : end].decode("utf-8"), end


def _parse_schema(buf: bytes, off: int) -> Schema:
    (sid,) = struct.unpack_from("<H", buf, off)
    name, off = _str(buf, off + 2)
    enc, off = _str(buf, off)
    (n,) = struct.unpack_from("<I", buf, off)
    return Schema(sid, name, enc, bytes(buf[off + 4 : off + 4 + n]))


def _parse_channel(buf: bytes, off: int) -> Channel:
    cid, sid = struct.unpack_from("<HH", buf, off)
    topic, off = _str(buf, off + 4)
    enc, off = _str(buf, off)
    return Channel(cid, sid, topic, enc)


class Walker:
    """Walks one MCAP file held in memory (``data``), named ``path`` in messages."""

    def __init__(self, data: bytes, path: str) -> None:
        self.data = data
        self.path = path
        self._zstd: Any = None
        if len(data) < len(MAGIC) or data[: len(MAGIC)] != MAGIC:
            raise RecordingError(f"{path}: not an MCAP file (bad magic bytes)")

    # ------------------------------------------------------------------ decompression
    def _decompress(self, comp: str, payload: bytes | memoryview, usize: int, crc: int,
                    at: int) -> bytes:
        try:
            if comp == "":
                out = bytes(payload)
            elif comp == "zstd":
                if self._zstd is None:
                    import zstandard

                    self._zstd = zstandard.ZstdDecompressor()
                out = self._zstd.decompress(payload, max_output_size=usize)
            elif comp == "lz4":
                import lz4.frame

                out = lz4.frame.decompress(payload)
            else:
                raise Unusual(f"compression {comp!r}")
        except Unusual:
            raise
        except Exception as err:
            raise RecordingError(
                f"{self.path}: damaged {comp} chunk at byte {at}: {err}"
            ) from err
        if len(out) != usize:
            raise RecordingError(
                f"{self.path}: damaged chunk at byte {at}: {len(out)} bytes after "
                f"decompression, {usize} expected"
            )
        if crc and zlib.crc32(out) != crc:
            raise RecordingError(f"{self.path}: damaged chunk at byte {at}: CRC mismatch")
        return out

    def chunk_records(self, at: int) -> bytes:
        """The uncompressed records of the chunk record at file offset ``at``."""
        d = self.data
        op, length = struct.unpack_from("<BQ", d, at)
        if op != OP_CHUNK:
            raise Unusual("chunk index does not point at a chunk")
        body = at + 9
        _, _, usize, crc = struct.unpack_from("<QQQI", d, body)
        comp, off = _str(d, body + 28)
        (rlen,) = struct.unpack_from("<Q", d, off)
        off += 8
        if off + rlen > body + length or off + rlen > len(d):
            raise Unusual("chunk records past the chunk")
        return self._decompress(comp, memoryview(d)[off : off + rlen], usize, crc, at)

    # ------------------------------------------------------------------ summary
    def summary(self) -> McapIndex | None:
        """The index from the summary section, or None when there is none."""
        d = self.data
        foot = len(d) - len(MAGIC) - 29
        if foot < len(MAGIC) or d[-len(MAGIC) :] != MAGIC or d[foot] != OP_FOOTER:
            return None
        length, sum_start, _sum_off = struct.unpack_from("<QQQ", d, foot + 1)
        if length != 20 or sum_start == 0:
            return None
        if not len(MAGIC) <= sum_start <= foot:
            raise Unusual("summary start outside the file")
        idx = McapIndex(has_summary=True)
        have_stats = False
        pos = sum_start
        while pos < foot:
            op, ln = struct.unpack_from("<BQ", d, pos)
            body = pos + 9
            if body + ln > foot:
                raise Unusual("summary record past footer")
            if op == OP_SCHEMA:
                s = _parse_schema(d, body)
                idx.schemas[s.id] = s
            elif op == OP_CHANNEL:
                c = _parse_channel(d, body)
                idx.channels[c.id] = c
            elif op == OP_CHUNK_INDEX:
                _, _, cstart, clen, mlen = struct.unpack_from("<QQQQI", d, body)
                moff = body + 36
                entries = np.frombuffer(d, dtype=np.dtype([("c", "<u2"), ("o", "<u8")]),
                                        count=mlen // 10, offset=moff)
                off = moff + mlen + 8  # message_index_length
                comp, off = _str(d, off)
                _csize, usize = struct.unpack_from("<QQ", d, off)
                idx.chunks.append(ChunkIndex(
                    int(cstart), int(clen),
                    {int(c): int(o) for c, o in zip(entries["c"], entries["o"], strict=True)},
                    comp, int(usize)))
            elif op == OP_STATISTICS:
                have_stats = True
                (mlen,) = struct.unpack_from("<I", d, body + 42)
                entries = np.frombuffer(d, dtype=np.dtype([("c", "<u2"), ("n", "<u8")]),
                                        count=mlen // 10, offset=body + 46)
                idx.counts = {int(c): int(n) for c, n in zip(entries["c"], entries["n"],
                                                              strict=True)}
            pos = body + ln
        if not idx.chunks:
            return None  # an unchunked file (messages outside chunks): scan it
        if not have_stats:
            for ci in idx.chunks:
                for cid, off in ci.msg_index.items():
                    (rl,) = struct.unpack_from("<I", d, off + 11)
                    idx.counts[cid] = idx.counts.get(cid, 0) + rl // 16
        indexed = {c for ci in idx.chunks for c in ci.msg_index} | set(idx.counts)
        if not indexed <= set(idx.channels):
            return None  # the summary does not repeat the channels: scan for them
        for cid in idx.channels:
            idx.counts.setdefault(cid, 0)
        return idx

    # ------------------------------------------------------------------ linear scan
    def _walk(self, buf: bytes, start: int, end: int, idx: McapIndex, wanted: set[int] | None,
              starts: dict[int, list[int]], top: bool) -> int:
        """Walk records buf[start:end]; returns where it stopped (end, or the damage)."""
        pos = start
        unpack = struct.unpack_from
        while pos + 9 <= end:
            op, ln = unpack("<BQ", buf, pos)
            body = pos + 9
            if body + ln > end:
                break
            if op == OP_MESSAGE:
                (cid,) = unpack("<H", buf, body)
                if wanted is None or cid in wanted:
                    starts.setdefault(cid, []).append(pos)
            elif op == OP_CHUNK and top:
                try:
                    recs = self.chunk_records(pos)
                except RecordingError as err:
                    idx.warnings.append(str(err))
                    raise
                inner: dict[int, list[int]] = {}
                stop = self._walk(recs, 0, len(recs), idx, wanted, inner, top=False)
                if stop != len(recs):
                    raise RecordingError(
                        f"{self.path}: damaged chunk at byte {pos}: bad record at {stop}"
                    )
                self._add_segments(idx, recs, inner)
            elif op == OP_SCHEMA:
                s = _parse_schema(buf, body)
                idx.schemas[s.id] = s
            elif op == OP_CHANNEL:
                c = _parse_channel(buf, body)
                idx.channels[c.id] = c
            elif op in (OP_DATA_END, OP_FOOTER) and top:
                return end
            pos = body + ln
        return pos

    @staticmethod
    def _add_segments(idx: McapIndex, buf: bytes, starts: dict[int, list[int]]) -> None:
        for cid, st in starts.items():
            idx.segments.setdefault(cid, []).append(Segment(buf, np.asarray(st, np.int64)))

    def scan(self, wanted: set[int] | None) -> McapIndex:
        """Linear scan of the whole file (collects ``wanted`` channels, None = all)."""
        idx = McapIndex()
        d = self.data
        top: dict[int, list[int]] = {}
        stop = self._walk(d, len(MAGIC), len(d), idx, wanted, top, top=True)
        self._add_segments(idx, d, top)
        if stop == len(MAGIC):
            raise RecordingError(f"{self.path}: damaged or empty MCAP: no complete record "
                                 "after the magic bytes")
        if stop < len(d):
            lost = len(d) - stop
            idx.warnings.append(
                f"{self.path}: truncated or damaged after byte {stop}: the last {lost} bytes "
                "(an incomplete record) were dropped with the messages in them"
            )
        for cid, segs in idx.segments.items():
            idx.counts[cid] = sum(int(s.starts.shape[0]) for s in segs)
            logs = [_log_times(s) for s in segs if s.starts.shape[0]]
            if logs:
                idx.first_ns[cid] = int(min(x.min() for x in logs))
                idx.last_ns[cid] = int(max(x.max() for x in logs))
        for cid in idx.channels:
            idx.counts.setdefault(cid, 0)
        return idx

    # ------------------------------------------------------------------ collection
    def segments_from_summary(self, idx: McapIndex, wanted: set[int]) -> dict[int, list[Segment]]:
        """Segments of the wanted channels, using chunk and message indexes."""
        d = self.data
        out: dict[int, list[Segment]] = {c: [] for c in wanted}
        for ci in idx.chunks:
            cids = [c for c in wanted if c in ci.msg_index]
            if not cids:
                if not ci.msg_index:  # a chunk without message indexes: scan it
                    cids = []
                    recs = self.chunk_records(ci.start)
                    inner: dict[int, list[int]] = {}
                    self._walk(recs, 0, len(recs), McapIndex(), wanted, inner, top=False)
                    for cid, st in inner.items():
                        out[cid].append(Segment(recs, np.asarray(st, np.int64)))
                continue
            recs = self.chunk_records(ci.start)
            for cid in cids:
                off = ci.msg_index[cid]
                op, _ln, mcid, rl = struct.unpack_from("<BQHI", d, off)
                if op != OP_MSG_INDEX or mcid != cid:
                    raise Unusual("message index offset does not point at its index")
                pairs = np.frombuffer(d, dtype="<u8", count=2 * (rl // 16), offset=off + 15)
                out[cid].append(Segment(recs, pairs[1::2].astype(np.int64)))
        return out


def _log_times(seg: Segment) -> IntArray:
    u = np.frombuffer(seg.buf, dtype=np.uint8)
    return _gather(u, seg.starts + 15, 8).view("<u8")[:, 0].astype(np.int64)


def _gather(u: np.ndarray[Any, np.dtype[np.uint8]], starts: IntArray, size: int
            ) -> np.ndarray[Any, np.dtype[np.uint8]]:
    """Rows ``u[s : s + size]`` for every ``s`` in ``starts``: (k, size) uint8 (a copy)."""
    k = starts.shape[0]
    if k == 0 or size == 0:
        return np.zeros((k, size), dtype=np.uint8)
    if k > 1:
        step = np.diff(starts)
        d0 = int(step[0])
        if d0 > 0 and bool(np.all(step == d0)):
            s0 = int(starts[0])
            base = u[s0:]
            return np.lib.stride_tricks.as_strided(base, shape=(k, size), strides=(d0, 1),
                                                   writeable=False).copy()
    # Rows of a copy-free sliding-window view: only k indices, not k x size of them.
    windows = np.lib.stride_tricks.sliding_window_view(u, size)
    out: np.ndarray[Any, np.dtype[np.uint8]] = windows[starts]
    return out


def payloads(
    segments: list[Segment], path: str, topic: str
) -> tuple[bytes | bytearray, IntArray, IntArray]:
    """Concatenate the payloads of a channel's segments: (data, offsets (n+1,), log_ns (n,)).

    The payloads are copied once, into one buffer allocated for all of them.
    """
    heads: list[tuple[np.ndarray[Any, np.dtype[np.uint8]], IntArray, IntArray]] = []
    sizes_all: list[IntArray] = []
    logs: list[IntArray] = []
    for seg in segments:
        st = seg.starts
        if st.shape[0] == 0:
            continue
        u = np.frombuffer(seg.buf, dtype=np.uint8)
        if int(st.max()) + _MSG_HEADER > u.shape[0] or bool(np.any(u[st] != OP_MESSAGE)):
            raise RecordingError(f"{path}: topic {topic}: message index points outside a record")
        head = _gather(u, st, _MSG_HEADER)
        rec_len = head[:, 1:9].copy().view("<u8")[:, 0].astype(np.int64)
        log = head[:, 15:23].copy().view("<u8")[:, 0].astype(np.int64)
        sizes = rec_len - (_MSG_HEADER - 9)
        if bool(np.any(sizes < 0)) or int((st + _MSG_HEADER + sizes).max()) > u.shape[0]:
            raise RecordingError(f"{path}: topic {topic}: message record past its chunk")
        heads.append((u, st, sizes))
        sizes_all.append(sizes)
        logs.append(log)
    if not sizes_all:
        return b"", np.zeros(1, np.int64), np.zeros(0, np.int64)
    sizes = np.concatenate(sizes_all)
    offsets = np.zeros(sizes.shape[0] + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    data = bytearray(int(offsets[-1]))
    out = np.frombuffer(data, dtype=np.uint8)
    pos = 0
    for u, st, seg_sizes in heads:
        total = int(seg_sizes.sum())
        s0 = int(seg_sizes[0])
        if bool(np.all(seg_sizes == s0)):
            out[pos : pos + total].reshape(-1, s0)[:] = _gather(u, st + _MSG_HEADER, s0)
        else:
            at = pos
            for a, n in zip(st.tolist(), seg_sizes.tolist(), strict=True):
                out[at : at + n] = u[a + _MSG_HEADER : a + _MSG_HEADER + n]
                at += n
        pos += total
    return data, offsets, np.concatenate(logs)
