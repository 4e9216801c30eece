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
data, an offset, length or count that points outside the file, its chunk or its record)
raises :class:`cgi_infer.io.errors.RecordingError`; a truncated tail is dropped with a
warning saying how many bytes were lost. Every offset, length and count read from the file
is checked against the size of the buffer it indexes before it is used, and decompression
never produces more than the chunk's declared uncompressed size, itself at most
:data:`MAX_CHUNK_BYTES` (a compression bomb fails at once, without the memory).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cgi_infer.core.arrays import IntArray
from cgi_infer.errors import describe, show
from cgi_infer.io.errors import RecordingError

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MSG_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_DATA_END = 7, 8, 0x0B, 0x0F
_MSG_HEADER = 31  # opcode 1 + length 8 + channel 2 + sequence 4 + log 8 + publish 8
#: The largest uncompressed chunk read (writers use chunks of a few MiB at most).
MAX_CHUNK_BYTES = 256 * 1024 * 1024
#: The most uncompressed chunk bytes one file may expand to, as a multiple of its size
#: (at least MAX_CHUNK_BYTES): robot recordings compress a few times, bombs millions.
MAX_EXPANSION = 100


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
class ChannelRecords:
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
    segments: dict[int, list[ChannelRecords]] = field(default_factory=dict)


def _fits(off: int, size: int, end: int) -> bool:
    """``[off, off + size)`` lies inside ``[0, end)``."""
    return off >= 0 and size >= 0 and off + size <= end


def _unpack(fmt: str, buf: bytes, off: int, end: int) -> tuple[Any, ...]:
    """``struct.unpack_from`` of a field that must lie before ``end`` (else Unusual)."""
    if not _fits(off, struct.calcsize(fmt), min(end, len(buf))):
        raise Unusual("field past the end of its record")
    return struct.unpack_from(fmt, buf, off)


def _str(buf: bytes, off: int, end: int | None = None) -> tuple[str, int]:
    end = len(buf) if end is None else min(end, len(buf))
    (n,) = _unpack("<I", buf, off, end)
    stop = off + 4 + n
    if stop > end:
        raise Unusual("string past end of record")
    return buf[off + 4 : stop].decode("utf-8"), stop


def _parse_schema(buf: bytes, off: int, end: int | None = None) -> Schema:
    end = len(buf) if end is None else min(end, len(buf))
    (sid,) = _unpack("<H", buf, off, end)
    name, off = _str(buf, off + 2, end)
    enc, off = _str(buf, off, end)
    (n,) = _unpack("<I", buf, off, end)
    if off + 4 + n > end:
        raise Unusual("schema data past end of record")
    return Schema(sid, name, enc, bytes(buf[off + 4 : off + 4 + n]))


def _parse_channel(buf: bytes, off: int, end: int | None = None) -> Channel:
    end = len(buf) if end is None else min(end, len(buf))
    cid, sid = _unpack("<HH", buf, off, end)
    topic, off = _str(buf, off + 4, end)
    enc, off = _str(buf, off, end)
    return Channel(cid, sid, topic, enc)


class Walker:
    """Walks one MCAP file held in memory (``data``), named ``path`` in messages."""

    def __init__(self, data: bytes, path: str) -> None:
        self.data = data
        self.path = path
        self._zstd: Any = None
        self._budget = max(MAX_CHUNK_BYTES, MAX_EXPANSION * len(data))
        if len(data) < len(MAGIC) or data[: len(MAGIC)] != MAGIC:
            raise RecordingError(f"{path}: not an MCAP file (bad magic bytes)")

    def damaged(self, what: str) -> RecordingError:
        """The error for damage at a known place (``what`` says where and what)."""
        return RecordingError(f"{self.path}: damaged MCAP file: {what}")

    # ------------------------------------------------------------------ decompression
    def _decompress(self, comp: str, payload: bytes | memoryview, usize: int, crc: int,
                    at: int) -> bytes:
        if comp not in ("", "zstd", "lz4"):
            raise Unusual(f"compression {comp!r}")
        if usize > MAX_CHUNK_BYTES:
            raise self.damaged(
                f"chunk at byte {at} declares {usize} uncompressed bytes, more than the "
                f"{MAX_CHUNK_BYTES >> 20} MiB a chunk may hold (a compression bomb?)")
        if usize > self._budget:
            raise self.damaged(
                f"chunk at byte {at}: its chunks expand to more than {MAX_EXPANSION} times "
                f"the file's {len(self.data)} bytes (a compression bomb?)")
        self._budget -= usize
        try:
            if comp == "":
                out = bytes(payload)
            elif comp == "zstd":
                import zstandard

                if self._zstd is None:
                    self._zstd = zstandard.ZstdDecompressor()
                declared = zstandard.frame_content_size(payload)
                if declared > usize:
                    raise self.damaged(
                        f"zstd chunk at byte {at}: its frame declares {declared} bytes, the "
                        f"chunk {usize} (a compression bomb?)")
                # Never more than usize + 1 bytes, whatever the frames claim or hold.
                with self._zstd.stream_reader(payload, read_across_frames=True) as reader:
                    out = reader.read(usize + 1)
            else:
                import lz4.frame

                out = lz4.frame.LZ4FrameDecompressor().decompress(payload,
                                                                  max_length=usize + 1)
        except RecordingError:
            raise
        except Exception as err:
            raise RecordingError(
                f"{self.path}: damaged {comp} chunk at byte {at}: {describe(err)}"
            ) from err
        if len(out) != usize:
            more = "more than" if len(out) > usize else f"{len(out)} bytes,"
            raise RecordingError(
                f"{self.path}: damaged chunk at byte {at}: {more} {usize} bytes expected "
                "after decompression"
            )
        if crc and zlib.crc32(out) != crc:
            raise RecordingError(f"{self.path}: damaged chunk at byte {at}: CRC mismatch")
        return out

    def chunk_records(self, at: int) -> bytes:
        """The uncompressed records of the chunk record at file offset ``at``."""
        d = self.data
        n = len(d)
        if not _fits(at, 9, n) or at < len(MAGIC):
            raise self.damaged(f"a chunk offset ({at}) points outside the file ({n} bytes)")
        op, length = struct.unpack_from("<BQ", d, at)
        if op != OP_CHUNK:
            raise Unusual("chunk index does not point at a chunk")
        body = at + 9
        end = body + length
        if end > n:
            raise self.damaged(f"the chunk at byte {at} claims {length} bytes, past the end "
                               f"of the file ({n} bytes)")
        if length < 32:
            raise self.damaged(f"the chunk at byte {at} is too short ({length} bytes)")
        _, _, usize, crc = struct.unpack_from("<QQQI", d, body)
        try:
            comp, off = _str(d, body + 28, end)
            (rlen,) = _unpack("<Q", d, off, end)
        except (Unusual, UnicodeDecodeError) as err:
            raise self.damaged(f"the chunk at byte {at} has a bad header ({err})") from err
        off += 8
        if off + rlen > end:
            raise self.damaged(f"the chunk at byte {at}: its records ({rlen} bytes) run past "
                               f"the chunk's {length} bytes")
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
            op, ln = _unpack("<BQ", d, pos, foot)
            body = pos + 9
            end = body + ln
            if end > foot:
                raise Unusual("summary record past footer")
            if op == OP_SCHEMA:
                s = _parse_schema(d, body, end)
                idx.schemas[s.id] = s
            elif op == OP_CHANNEL:
                c = _parse_channel(d, body, end)
                idx.channels[c.id] = c
            elif op == OP_CHUNK_INDEX:
                _, _, cstart, clen, mlen = _unpack("<QQQQI", d, body, end)
                moff = body + 36
                if moff + mlen + 8 > end:
                    raise Unusual("chunk index entries past the record")
                entries = np.frombuffer(d, dtype=np.dtype([("c", "<u2"), ("o", "<u8")]),
                                        count=mlen // 10, offset=moff)
                off = moff + mlen + 8  # message_index_length
                comp, off = _str(d, off, end)
                _csize, usize = _unpack("<QQ", d, off, end)
                idx.chunks.append(ChunkIndex(
                    int(cstart), int(clen),
                    {int(c): int(o) for c, o in zip(entries["c"], entries["o"], strict=True)},
                    comp, int(usize)))
            elif op == OP_STATISTICS:
                have_stats = True
                (mlen,) = _unpack("<I", d, body + 42, end)
                if body + 46 + mlen > end:
                    raise Unusual("statistics entries past the record")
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
                    rl = self._message_index(off, cid)[1]
                    idx.counts[cid] = idx.counts.get(cid, 0) + rl // 16
        indexed = {c for ci in idx.chunks for c in ci.msg_index} | set(idx.counts)
        if not indexed <= set(idx.channels):
            return None  # the summary does not repeat the channels: scan for them
        for cid in idx.channels:
            idx.counts.setdefault(cid, 0)
        return idx

    def _message_index(self, off: int, cid: int) -> tuple[int, int]:
        """(offset of the entries, their length in bytes) of the message index record at
        file offset ``off``, checked to lie in the file; Unusual when it is not channel
        ``cid``'s message index."""
        d = self.data
        if not _fits(off, 15, len(d)):
            raise self.damaged(f"the message index of channel {cid} is said to be at byte "
                               f"{off}, outside the file ({len(d)} bytes)")
        op, ln, mcid, rl = struct.unpack_from("<BQHI", d, off)
        if op != OP_MSG_INDEX or mcid != cid:
            raise Unusual("message index offset does not point at its index")
        if 6 + rl > ln or off + 15 + rl > len(d):
            raise self.damaged(f"the message index at byte {off} claims {rl} bytes of "
                               "entries, past the end of its record or of the file")
        return off + 15, rl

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
                if ln < _MSG_HEADER - 9:
                    break  # a message record shorter than its header: damage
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
                s = _parse_schema(buf, body, body + ln)
                idx.schemas[s.id] = s
            elif op == OP_CHANNEL:
                c = _parse_channel(buf, body, body + ln)
                idx.channels[c.id] = c
            elif op in (OP_DATA_END, OP_FOOTER) and top:
                return end
            pos = body + ln
        return pos

    @staticmethod
    def _add_segments(idx: McapIndex, buf: bytes, starts: dict[int, list[int]]) -> None:
        for cid, st in starts.items():
            idx.segments.setdefault(cid, []).append(ChannelRecords(buf, np.asarray(st, np.int64)))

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
    def segments_from_summary(self, idx: McapIndex, wanted: set[int]
                              ) -> dict[int, list[ChannelRecords]]:
        """Segments of the wanted channels, using chunk and message indexes."""
        d = self.data
        out: dict[int, list[ChannelRecords]] = {c: [] for c in wanted}
        for ci in idx.chunks:
            cids = [c for c in wanted if c in ci.msg_index]
            if not cids:
                if not ci.msg_index:  # a chunk without message indexes: scan it
                    cids = []
                    recs = self.chunk_records(ci.start)
                    inner: dict[int, list[int]] = {}
                    self._walk(recs, 0, len(recs), McapIndex(), wanted, inner, top=False)
                    for cid, st in inner.items():
                        out[cid].append(ChannelRecords(recs, np.asarray(st, np.int64)))
                continue
            recs = self.chunk_records(ci.start)
            for cid in cids:
                at, rl = self._message_index(ci.msg_index[cid], cid)
                pairs = np.frombuffer(d, dtype="<u8", count=2 * (rl // 16), offset=at)
                offsets = pairs[1::2]
                if offsets.size and int(offsets.max()) >= len(recs):
                    raise self.damaged(
                        f"the message index at byte {ci.msg_index[cid]} points at byte "
                        f"{int(offsets.max())} of a chunk of {len(recs)} bytes")
                out[cid].append(ChannelRecords(recs, offsets.astype(np.int64)))
        return out


def _log_times(seg: ChannelRecords) -> IntArray:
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
    segments: list[ChannelRecords], path: str, topic: str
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
        where = f"{show(path)}: topic {show(topic)}"
        if (int(st.min()) < 0 or int(st.max()) + _MSG_HEADER > u.shape[0]
                or bool(np.any(u[st] != OP_MESSAGE))):
            raise RecordingError(f"{where}: message index points outside a record")
        head = _gather(u, st, _MSG_HEADER)
        rec_len_u = head[:, 1:9].copy().view("<u8")[:, 0]
        # Compared unsigned, before any arithmetic: a length near 2**64 must not wrap.
        room = (u.shape[0] - 9 - st).astype(np.uint64)
        if bool(np.any(rec_len_u < _MSG_HEADER - 9)) or bool(np.any(rec_len_u > room)):
            raise RecordingError(f"{where}: message record past its chunk")
        rec_len = rec_len_u.astype(np.int64)
        log = head[:, 15:23].copy().view("<u8")[:, 0].astype(np.int64)
        sizes = rec_len - (_MSG_HEADER - 9)
        order = np.argsort(st, kind="stable")
        ends = st[order] + 9 + rec_len[order]
        if bool(np.any(ends[:-1] > st[order][1:])):
            raise RecordingError(f"{where}: message records overlap (a damaged index)")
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
