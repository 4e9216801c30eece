"""A lean MCAP walk: raw payloads of chosen channels, without per-message objects.

The file is read chunk by chunk with positioned reads of an open file (never whole): the
footer and the summary section from the end; with a summary section (footer
``summary_start`` non-zero) the chunk indexes say which chunks hold the wanted channels
and where their message indexes are, and only those chunks are read and decompressed
(zstd / lz4 / none, CRC checked), one at a time, the message offsets coming from the
message index records as numpy arrays. Without a summary (a truncated file, a writer
without indexes) :meth:`Walker.scan` walks the records linearly, also one chunk (or one
window of top-level records) at a time, and keeps only where each channel's records are
(:class:`Block`), so that the read pass decompresses each chunk once more and gathers.

:meth:`Walker.blocks` yields one block's bytes at a time with the record offsets of the
wanted channels in it; :func:`payloads` copies a channel's payloads out of one block with
one numpy gather (or a strided view when the records are evenly spaced), so memory holds
at most one chunk of raw bytes (compressed and uncompressed) besides what the caller keeps.

Anything this walk does not understand raises :class:`Unusual`; the caller then uses the
``mcap`` library reader. Damage it does understand (bad chunk CRC, undecodable compressed
data, an offset, length or count that points outside the file, its chunk or its record)
raises :class:`cgi_infer.io.errors.RecordingError`; a truncated tail is dropped with a
warning saying how many bytes were lost. Every offset, length and count read from the file
is checked against the size of the file or of the buffer it indexes before it is used, and
decompression never produces more than the chunk's declared uncompressed size, itself at
most :data:`MAX_CHUNK_BYTES` (a compression bomb fails at once, without the memory), and
all chunks of one pass together at most :data:`MAX_EXPANSION` times the file size.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, BinaryIO

import numpy as np

from cgi_infer.core.arrays import IntArray
from cgi_infer.errors import describe, show
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.readers._base import read_at

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MSG_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_DATA_END = 7, 8, 0x0B, 0x0F
_MSG_HEADER = 31  # opcode 1 + length 8 + channel 2 + sequence 4 + log 8 + publish 8
#: The largest uncompressed chunk read (writers use chunks of a few MiB at most).
MAX_CHUNK_BYTES = 256 * 1024 * 1024
#: The most uncompressed chunk bytes one file may expand to, as a multiple of its size
#: (at least MAX_CHUNK_BYTES): robot recordings compress a few times, bombs millions.
MAX_EXPANSION = 100
#: Compressed chunk records may exceed their uncompressed size by this fraction plus
#: :data:`_SLACK` bytes (zstd and lz4 frames of incompressible data grow by less).
_GROWTH = 64
_SLACK = 1 << 16
#: Bytes of top-level records read at once by the linear scan (and the largest span of
#: one block of unchunked messages, unless a single record is larger).
WINDOW = 4 << 20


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
    """Message records of one channel inside one buffer (a chunk or a file window)."""

    buf: bytes
    starts: IntArray  # offsets of the message records (opcode byte)


@dataclass
class Block:
    """Where the linear scan found message records: the chunk record at file offset ``at``
    (``chunk``), or ``length`` bytes of top-level records from ``at``; ``starts`` are the
    offsets of each channel's message records in the block's (uncompressed) bytes."""

    at: int
    length: int
    chunk: bool
    starts: dict[int, np.ndarray[Any, np.dtype[np.uint32]]]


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
    # filled by a linear scan: where each channel's records are, block by block
    blocks: list[Block] = field(default_factory=list)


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
    """Walks one MCAP file through positioned reads of ``f`` (open, binary, seekable),
    named ``path`` in messages. One walker serves one pass over the file: all chunks it
    decompresses together stay within :data:`MAX_EXPANSION` times the file's size."""

    def __init__(self, f: BinaryIO, path: str) -> None:
        self.f = f
        self.path = path
        self._zstd: Any = None
        try:
            self.size = os.fstat(f.fileno()).st_size
        except OSError as err:
            raise RecordingError(f"{path}: cannot read: {err.strerror}") from err
        self._budget = max(MAX_CHUNK_BYTES, MAX_EXPANSION * self.size)
        #: The most bytes one read asked for (what a chunk costs in raw bytes).
        self.largest_read = 0
        if self.size < len(MAGIC) or self._read(0, len(MAGIC)) != MAGIC:
            raise RecordingError(f"{path}: not an MCAP file (bad magic bytes)")

    def damaged(self, what: str) -> RecordingError:
        """The error for damage at a known place (``what`` says where and what)."""
        return RecordingError(f"{self.path}: damaged MCAP file: {what}")

    def _read(self, off: int, n: int) -> bytes:
        """``n`` bytes at file offset ``off``, which the caller checked lie in the file."""
        self.largest_read = max(self.largest_read, n)
        return read_at(self.f, self.path, off, n)

    # ------------------------------------------------------------------ decompression
    def _check_size(self, comp: str, usize: int, at: int) -> None:
        """Refuse a chunk before reading it: unknown compression (Unusual), or more
        uncompressed bytes than a chunk may hold or the file's budget has left."""
        if comp not in ("", "zstd", "lz4"):
            raise Unusual(f"compression {comp!r}")
        if usize > MAX_CHUNK_BYTES:
            raise self.damaged(
                f"chunk at byte {at} declares {usize} uncompressed bytes, more than the "
                f"{MAX_CHUNK_BYTES >> 20} MiB a chunk may hold (a compression bomb?)")
        if usize > self._budget:
            raise self.damaged(
                f"chunk at byte {at}: its chunks expand to more than {MAX_EXPANSION} times "
                f"the file's {self.size} bytes (a compression bomb?)")
        self._budget -= usize

    def _decompress(self, comp: str, payload: bytes, usize: int, crc: int, at: int) -> bytes:
        try:
            if comp == "":
                out = payload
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
            raise self._size_mismatch(at, len(out), usize)
        if crc and zlib.crc32(out) != crc:
            raise RecordingError(f"{self.path}: damaged chunk at byte {at}: CRC mismatch")
        return out

    def _size_mismatch(self, at: int, got: int, usize: int) -> RecordingError:
        more = "more than" if got > usize else f"{got} bytes,"
        return RecordingError(f"{self.path}: damaged chunk at byte {at}: {more} {usize} bytes "
                              "expected after decompression")

    def chunk_records(self, at: int) -> bytes:
        """The uncompressed records of the chunk record at file offset ``at`` (its header
        read and checked first, then its compressed records, in two reads)."""
        n = self.size
        if not _fits(at, 9, n) or at < len(MAGIC):
            raise self.damaged(f"a chunk offset ({at}) points outside the file ({n} bytes)")
        # op, length, start/end times, uncompressed size, CRC, compression (<= 64 bytes),
        # records length.
        head = self._read(at, min(n - at, 9 + 28 + 4 + 64 + 8))
        op, length = struct.unpack_from("<BQ", head, 0)
        if op != OP_CHUNK:
            raise Unusual("chunk index does not point at a chunk")
        end = 9 + length  # relative to ``at``, like every offset into ``head``
        if at + end > n:
            raise self.damaged(f"the chunk at byte {at} claims {length} bytes, past the end "
                               f"of the file ({n} bytes)")
        if length < 32:
            raise self.damaged(f"the chunk at byte {at} is too short ({length} bytes)")
        _, _, usize, crc, name_len = struct.unpack_from("<QQQII", head, 9)
        if name_len > 64 and 9 + 28 + 4 + name_len + 8 <= end:
            raise Unusual(f"a compression name of {name_len} bytes")
        try:
            comp, off = _str(head, 9 + 28, end)
            (rlen,) = _unpack("<Q", head, off, end)
        except (Unusual, UnicodeDecodeError) as err:
            raise self.damaged(f"the chunk at byte {at} has a bad header ({err})") from err
        off += 8
        if off + rlen > end:
            raise self.damaged(f"the chunk at byte {at}: its records ({rlen} bytes) run past "
                               f"the chunk's {length} bytes")
        self._check_size(comp, usize, at)
        if comp == "" and rlen != usize:
            raise self._size_mismatch(at, rlen, usize)
        if rlen > usize + usize // _GROWTH + _SLACK:
            raise self.damaged(f"the chunk at byte {at} holds {rlen} compressed bytes for "
                               f"{usize} uncompressed, more than {comp} makes of any data")
        return self._decompress(comp, self._read(at + off, rlen), usize, crc, at)

    # ------------------------------------------------------------------ summary
    def summary(self) -> McapIndex | None:
        """The index from the summary section, or None when there is none."""
        n = self.size
        foot = n - len(MAGIC) - 29
        if foot < len(MAGIC):
            return None
        tail = self._read(foot, 29 + len(MAGIC))
        if tail[29:] != MAGIC or tail[0] != OP_FOOTER:
            return None
        length, sum_start, _sum_off = struct.unpack_from("<QQQ", tail, 1)
        if length != 20 or sum_start == 0:
            return None
        if not len(MAGIC) <= sum_start <= foot:
            raise Unusual("summary start outside the file")
        d = self._read(sum_start, foot - sum_start)  # offsets below are into the section
        stop = len(d)
        idx = McapIndex(has_summary=True)
        have_stats = False
        pos = 0
        while pos < stop:
            op, ln = _unpack("<BQ", d, pos, stop)
            body = pos + 9
            end = body + ln
            if end > stop:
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
        del d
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
        """(file offset of the entries, their length in bytes) of the message index record
        at file offset ``off``, checked to lie in the file; Unusual when it is not channel
        ``cid``'s message index."""
        n = self.size
        if not _fits(off, 15, n):
            raise self.damaged(f"the message index of channel {cid} is said to be at byte "
                               f"{off}, outside the file ({n} bytes)")
        op, ln, mcid, rl = struct.unpack_from("<BQHI", self._read(off, 15))
        if op != OP_MSG_INDEX or mcid != cid:
            raise Unusual("message index offset does not point at its index")
        if 6 + rl > ln or off + 15 + rl > n:
            raise self.damaged(f"the message index at byte {off} claims {rl} bytes of "
                               "entries, past the end of its record or of the file")
        return off + 15, rl

    def _indexed_starts(self, ci: ChunkIndex, cid: int, chunk_len: int) -> IntArray:
        """Offsets of channel ``cid``'s message records in chunk ``ci`` (its message
        index), each checked to lie in the chunk's ``chunk_len`` bytes."""
        at, rl = self._message_index(ci.msg_index[cid], cid)
        pairs = np.frombuffer(self._read(at, 16 * (rl // 16)), dtype="<u8")
        offsets = pairs[1::2]
        if offsets.size and int(offsets.max()) >= chunk_len:
            raise self.damaged(
                f"the message index at byte {ci.msg_index[cid]} points at byte "
                f"{int(offsets.max())} of a chunk of {chunk_len} bytes")
        return offsets.astype(np.int64)

    # ------------------------------------------------------------------ linear scan
    def _walk(self, buf: bytes, start: int, end: int, idx: McapIndex, wanted: set[int] | None,
              starts: dict[int, list[int]]) -> int:
        """Walk the records of one chunk, buf[start:end]; returns where it stopped (end,
        or the damage)."""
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
            elif op == OP_SCHEMA:
                s = _parse_schema(buf, body, body + ln)
                idx.schemas[s.id] = s
            elif op == OP_CHANNEL:
                c = _parse_channel(buf, body, body + ln)
                idx.channels[c.id] = c
            pos = body + ln
        return pos

    def scan(self) -> McapIndex:
        """Linear scan of the whole file, one chunk (or window of top-level records) at a
        time: schemas, channels, counts, log-time ranges, and where every channel's
        records are (:attr:`McapIndex.blocks`); a truncated tail is a warning."""
        idx = McapIndex()
        n = self.size
        acc = _ScanTotals()
        win, win_at = b"", len(MAGIC)  # win holds the file's bytes from win_at on
        top: dict[int, list[int]] = {}  # top-level messages of the open block
        top_at = top_end = 0
        pos = len(MAGIC)
        stop = n
        unpack = struct.unpack_from

        def flush() -> None:
            if top:
                block = Block(top_at, top_end - top_at, False,
                              {c: np.asarray(s, np.uint32) for c, s in top.items()})
                idx.blocks.append(block)
                top.clear()

        while True:
            if pos + 9 > n:
                stop = pos
                break
            if pos + _MSG_HEADER > win_at + len(win):  # small windows between chunks
                win_at, win = pos, self._read(pos, min(WINDOW if top else 1 << 16, n - pos))
            op, ln = unpack("<BQ", win, pos - win_at)
            body = pos + 9
            if ln > n - body:
                stop = pos
                break
            if op == OP_MESSAGE:
                if ln < _MSG_HEADER - 9:
                    stop = pos
                    break  # a message record shorter than its header: damage
                cid, _seq, log = unpack("<HIQ", win, body - win_at)
                if top and body + ln - top_at > WINDOW:
                    flush()
                if not top:
                    top_at = pos
                top.setdefault(cid, []).append(pos - top_at)
                top_end = body + ln
                acc.add_one(cid, log)
            else:
                flush()
                if op == OP_CHUNK:
                    recs = self.chunk_records(pos)
                    inner: dict[int, list[int]] = {}
                    at = self._walk(recs, 0, len(recs), idx, None, inner)
                    if at != len(recs):
                        raise RecordingError(
                            f"{self.path}: damaged chunk at byte {pos}: bad record at {at}")
                    block = Block(pos, 0, True,
                                  {c: np.asarray(s, np.uint32) for c, s in inner.items()})
                    idx.blocks.append(block)
                    acc.add_block(recs, block)
                    del recs
                elif op in (OP_SCHEMA, OP_CHANNEL):
                    rec = (win[body - win_at : body - win_at + ln]
                           if body + ln <= win_at + len(win) else self._read(body, ln))
                    if op == OP_SCHEMA:
                        s = _parse_schema(rec, 0, ln)
                        idx.schemas[s.id] = s
                    else:
                        c = _parse_channel(rec, 0, ln)
                        idx.channels[c.id] = c
                elif op in (OP_DATA_END, OP_FOOTER):
                    break
            pos = body + ln
        flush()
        if stop == len(MAGIC):
            raise RecordingError(f"{self.path}: damaged or empty MCAP: no complete record "
                                 "after the magic bytes")
        if stop < n:
            lost = n - stop
            idx.warnings.append(
                f"{self.path}: truncated or damaged after byte {stop}: the last {lost} bytes "
                "(an incomplete record) were dropped with the messages in them"
            )
        idx.counts, idx.first_ns, idx.last_ns = acc.counts, acc.first, acc.last
        for cid in idx.channels:
            idx.counts.setdefault(cid, 0)
        return idx

    # ------------------------------------------------------------------ collection
    def blocks(self, idx: McapIndex, wanted: set[int]
               ) -> Iterator[tuple[bytes, dict[int, IntArray]]]:
        """(records, {channel id: offsets of its message records in them}) of every chunk
        or block holding wanted channels, in file order, one at a time: from the chunk and
        message indexes of the summary, or from the blocks of :meth:`scan`."""
        if not idx.has_summary:
            for b in idx.blocks:
                starts = {c: s.astype(np.int64) for c, s in b.starts.items() if c in wanted}
                if starts:
                    yield (self.chunk_records(b.at) if b.chunk else self._read(b.at, b.length),
                           starts)
            return
        for ci in idx.chunks:
            cids = [c for c in wanted if c in ci.msg_index]
            if not cids:
                if not ci.msg_index:  # a chunk without message indexes: walk it
                    recs = self.chunk_records(ci.start)
                    inner: dict[int, list[int]] = {}
                    self._walk(recs, 0, len(recs), McapIndex(), wanted, inner)
                    if inner:
                        yield recs, {c: np.asarray(s, np.int64) for c, s in inner.items()}
                continue
            recs = self.chunk_records(ci.start)
            yield recs, {c: self._indexed_starts(ci, c, len(recs)) for c in cids}


class _ScanTotals:
    """Message counts and first / last log times per channel, gathered by the scan."""

    def __init__(self) -> None:
        self.counts: dict[int, int] = {}
        self.first: dict[int, int] = {}
        self.last: dict[int, int] = {}

    def add_one(self, cid: int, log: int) -> None:
        self.counts[cid] = self.counts.get(cid, 0) + 1
        self.first[cid] = min(self.first.get(cid, log), log)
        self.last[cid] = max(self.last.get(cid, log), log)

    def add_block(self, buf: bytes, block: Block) -> None:
        for cid, st in block.starts.items():
            if not st.shape[0]:
                continue
            logs = _log_times(ChannelRecords(buf, st.astype(np.int64)))
            self.counts[cid] = self.counts.get(cid, 0) + int(st.shape[0])
            lo, hi = int(logs.min()), int(logs.max())
            self.first[cid] = min(self.first.get(cid, lo), lo)
            self.last[cid] = max(self.last.get(cid, hi), hi)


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
