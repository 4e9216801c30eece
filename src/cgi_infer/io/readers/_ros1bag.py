"""A streaming walk of ROS 1 bag files (format 2.0), without per-message objects.

The format (http://wiki.ros.org/Bags/Format/2.0): the magic line ``#ROSBAG V2.0\\n``, then
records, each ``header_len u32``, a header of fields (``len u32`` + ``name=value``),
``data_len u32`` and the data. Record types by the header's ``op`` byte:

* ``0x03`` bag header: ``index_pos`` (u64, where the index section starts),
  ``conn_count``, ``chunk_count`` (u32);
* ``0x05`` chunk: ``compression`` (``none``, ``bz2``, ``lz4``) and ``size`` (u32, the
  uncompressed size); its data are the (compressed) message and connection records;
* ``0x04`` index data, after each chunk, one per connection in it: ``ver`` = 1, ``conn``,
  ``count``; data: ``count`` times (``sec u32``, ``nsec u32``, ``offset u32``), the offset
  of a message record inside the uncompressed chunk;
* ``0x07`` connection: ``conn`` (u32), ``topic``; data: the connection header (fields
  ``type``, ``md5sum``, ``message_definition``, ...); inside chunks and again in the
  index section;
* ``0x02`` message data: ``conn``, ``time`` (``sec u32`` + ``nsec u32``); data: the
  ROS 1 serialised message;
* ``0x06`` chunk info, in the index section: ``ver`` = 1, ``chunk_pos`` (u64),
  ``start_time``, ``end_time``, ``count``; data: ``count`` times (``conn u32``,
  ``count u32``), the messages of each connection in that chunk.

:meth:`Ros1Bag.index` reads the bag header and the index section (connections and chunk
infos) with positioned reads of the open file; without an index section (a bag never
closed, or one cut short: then the incomplete last record is dropped with a warning) it
makes one pass over the file, a chunk at a time. :meth:`Ros1Bag.messages`
reads only the chunks holding wanted connections, one at a time, decompresses each
(bounded by its declared ``size``), takes the wanted connections' message offsets from the
index data records after it as numpy arrays (or, where they are missing, from a walk of
the chunk's records), checks every message record at once (one header layout for all the
messages of a connection in a chunk, else record by record) and gathers the payloads with
numpy, so memory holds one chunk (compressed and uncompressed) beside the payloads kept.

Every length, offset and count read from the file is checked against the size of the file,
the chunk or the record it indexes before it is used; any damage raises
:class:`~cgi_infer.io.errors.RecordingError` naming the file and the byte.
"""

from __future__ import annotations

import bz2
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, BinaryIO

import numpy as np

from cgi_infer.core.arrays import IntArray
from cgi_infer.errors import describe, show
from cgi_infer.io.errors import RecordingError
from cgi_infer.io.readers._base import read_at

MAGIC = b"#ROSBAG V2.0\n"
OP_MESSAGE, OP_BAG_HEADER, OP_INDEX, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = (
    0x02, 0x03, 0x04, 0x05, 0x06, 0x07)
#: The largest uncompressed chunk read (rosbag writes chunks of 768 KiB by default).
MAX_CHUNK_BYTES = 256 * 1024 * 1024
#: The most uncompressed chunk bytes one pass may expand to, as a multiple of the file
#: size (at least MAX_CHUNK_BYTES): recordings compress a few times, bombs millions.
MAX_EXPANSION = 100
#: The largest record header (a connection record's header holds two short fields; the
#: message definition is in its data).
MAX_HEADER_BYTES = 1 << 20
#: The largest record data (a chunk's compressed records: bz2 and lz4 add well under
#: 1/64 to incompressible data); a longer record is damage even when the file ends in it.
MAX_RECORD_BYTES = MAX_CHUNK_BYTES + MAX_CHUNK_BYTES // 64 + (1 << 16)
#: The largest connection record data (the connection header with the definition).
MAX_CONNECTION_BYTES = 16 << 20
#: The longest message record header checked for all records at once (rosbag writes 38
#: bytes: op, conn, time); longer or differing headers are checked record by record.
MAX_MESSAGE_HEADER = 1024
#: Bytes of payload gathered by one numpy gather (its int64 index takes 8 times that).
GATHER_BYTES = 1 << 20

_U32 = struct.Struct("<I")
_INDEX_DTYPE = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("offset", "<u4")])
_INFO_DTYPE = np.dtype([("conn", "<u4"), ("count", "<u4")])


@dataclass
class Connection:
    """One connection record: id, topic, message type and definition."""

    conn: int
    topic: str
    msgtype: str
    md5sum: str = ""
    msgdef: str = ""


@dataclass
class ChunkInfo:
    """One chunk info record: the chunk's file offset, its message count per connection."""

    pos: int
    counts: dict[int, int]


@dataclass
class BagIndex:
    """Connections by id and the chunks in file order (``scanned``: found by a pass)."""

    connections: dict[int, Connection] = field(default_factory=dict)
    chunks: list[ChunkInfo] = field(default_factory=list)
    scanned: bool = False
    warnings: list[str] = field(default_factory=list)


@dataclass
class Messages:
    """The messages of one connection in one chunk, in file order: payloads ``data``
    concatenated with ``offsets`` (n + 1,) into it and log times ``log_ns`` (n,)."""

    conn: int
    data: bytes
    offsets: IntArray
    log_ns: IntArray


def _fits(off: int, size: int, end: int) -> bool:
    """``[off, off + size)`` lies inside ``[0, end)``."""
    return off >= 0 and size >= 0 and off + size <= end


class Ros1Bag:
    """Positioned reads of one ROS 1 bag through ``f`` (open, binary, seekable), named
    ``path`` in messages; one object serves one pass (its expansion budget)."""

    def __init__(self, f: BinaryIO, path: str) -> None:
        self.f = f
        self.path = path
        try:
            self.size = os.fstat(f.fileno()).st_size
        except OSError as err:
            raise RecordingError(f"{path}: cannot read: {err.strerror}") from err
        self._budget = max(MAX_CHUNK_BYTES, MAX_EXPANSION * self.size)
        if self.size < len(MAGIC) or self._read(0, len(MAGIC)) != MAGIC:
            raise RecordingError(f"{path}: not a readable ros1bag (no '#ROSBAG V2.0' "
                                 "magic line)")

    # ------------------------------------------------------------------ basics
    def damaged(self, what: str) -> RecordingError:
        return RecordingError(f"{self.path}: damaged ros1bag: {what}")

    def _read(self, off: int, n: int) -> bytes:
        """``n`` bytes at file offset ``off`` (the caller checked they lie in the file)."""
        return read_at(self.f, self.path, off, n)

    def fields(self, buf: bytes, off: int, end: int, where: str) -> dict[str, bytes]:
        """The ``name=value`` fields of a record header ``buf[off:end]``."""
        out: dict[str, bytes] = {}
        while off < end:
            if not _fits(off, 4, end):
                raise self.damaged(f"{where}: a header field's length runs past the header")
            (n,) = _U32.unpack_from(buf, off)
            if not _fits(off + 4, n, end):
                raise self.damaged(f"{where}: a header field of {n} bytes runs past the "
                                   f"header's end")
            item = buf[off + 4 : off + 4 + n]
            eq = item.find(b"=")
            if eq < 0:
                raise self.damaged(f"{where}: a header field without '='")
            out[item[:eq].decode("ascii", "replace")] = bytes(item[eq + 1 :])
            off += 4 + n
        return out

    def _field(self, fields: dict[str, bytes], name: str, fmt: str, where: str) -> Any:
        value = fields.get(name)
        if value is None or len(value) != struct.calcsize(fmt):
            got = "missing" if value is None else f"{len(value)} bytes"
            raise self.damaged(f"{where}: header field {name!r} {got}, expected "
                               f"{struct.calcsize(fmt)} bytes")
        return struct.unpack(fmt, value)[0]

    def _op(self, fields: dict[str, bytes], where: str) -> int:
        return int(self._field(fields, "op", "<B", where))

    def record_at(self, pos: int, end: int | None = None, max_data: int | None = None
                  ) -> tuple[dict[str, bytes], int, int]:
        """(header fields, data offset, data length) of the top-level record at ``pos``;
        the record must end before ``end`` (default: the file's end)."""
        end = self.size if end is None else end
        where = f"record at byte {pos}"
        if not _fits(pos, 4, end):
            raise self.damaged(f"{where}: past the end of the file ({self.size} bytes)")
        (hlen,) = _U32.unpack(self._read(pos, 4))
        if hlen > MAX_HEADER_BYTES or not _fits(pos + 4, hlen + 4, end):
            raise self.damaged(f"{where}: its header of {hlen} bytes runs past the end "
                               f"({end} bytes)")
        head = self._read(pos + 4, hlen + 4)
        fields = self.fields(head, 0, hlen, where)
        (dlen,) = _U32.unpack_from(head, hlen)
        data_at = pos + 8 + hlen
        if not _fits(data_at, dlen, end):
            raise self.damaged(f"{where}: its data of {dlen} bytes run past the end "
                               f"({end} bytes)")
        if max_data is not None and dlen > max_data:
            raise self.damaged(f"{where}: {dlen} bytes of data, more than {max_data} "
                               "expected")
        return fields, data_at, dlen

    # ------------------------------------------------------------------ records
    def connection(self, fields: dict[str, bytes], data: bytes, where: str) -> Connection:
        conn = int(self._field(fields, "conn", "<I", where))
        info = self.fields(data, 0, len(data), f"{where} (connection header)")
        topic = fields.get("topic", info.get("topic"))
        if topic is None or "type" not in info:
            raise self.damaged(f"{where}: connection {conn} without a topic or a type")

        def text(b: bytes) -> str:
            return b.decode("utf-8", "replace")

        return Connection(conn, text(topic), text(info["type"]), text(info.get("md5sum", b"")),
                          text(info.get("message_definition", b"")))

    def _chunk_info(self, fields: dict[str, bytes], data: bytes, where: str) -> ChunkInfo:
        ver = int(self._field(fields, "ver", "<I", where))
        if ver != 1:
            raise self.damaged(f"{where}: chunk info version {ver} (expected 1)")
        pos = int(self._field(fields, "chunk_pos", "<Q", where))
        count = int(self._field(fields, "count", "<I", where))
        if len(data) != count * _INFO_DTYPE.itemsize:
            raise self.damaged(f"{where}: {len(data)} bytes of data for {count} connections")
        arr = np.frombuffer(data, dtype=_INFO_DTYPE)
        return ChunkInfo(pos, dict(zip(arr["conn"].tolist(), arr["count"].tolist(),
                                       strict=True)))

    def bag_header(self) -> tuple[int, int, int, int]:
        """(index_pos, conn_count, chunk_count, offset of the first record after it)."""
        fields, at, dlen = self.record_at(len(MAGIC))
        where = f"bag header at byte {len(MAGIC)}"
        if self._op(fields, where) != OP_BAG_HEADER:
            raise RecordingError(f"{self.path}: not a readable ros1bag (the first record is "
                                 "not a bag header)")
        index_pos = int(self._field(fields, "index_pos", "<Q", where))
        conns = int(self._field(fields, "conn_count", "<I", where))
        chunks = int(self._field(fields, "chunk_count", "<I", where))
        return index_pos, conns, chunks, at + dlen

    def index(self) -> BagIndex:
        """Connections and chunk infos from the index section, or from a pass over the
        file when the bag has none (``index_pos`` 0: never closed)."""
        index_pos, n_conns, n_chunks, first = self.bag_header()
        if index_pos == 0:  # never closed: perhaps cut short by a crash as well
            return self.scan(first, tail_ok=True)
        if index_pos >= self.size and first < self.size:  # cut short: read what is left
            idx = self.scan(first, tail_ok=True)
            idx.warnings.insert(0, f"{self.path}: truncated: the index section at byte "
                                f"{index_pos} lies past the file's end ({self.size} bytes); "
                                "the chunks were read one by one")
            return idx
        if index_pos < first:
            raise self.damaged(f"the index section at byte {index_pos} lies inside the bag "
                               f"header (bytes 0 to {first})")
        idx = BagIndex()
        pos = index_pos
        # Each record holds at least 8 bytes: the counts cannot promise more records
        # (a cut index section, or a lie: the chunks are read one by one either way).
        if (n_conns + n_chunks) * 8 > self.size - index_pos:
            idx = self.scan(first, tail_ok=True)
            idx.warnings.insert(0, f"{self.path}: truncated or damaged: the bag header "
                                f"promises {n_conns} connections and {n_chunks} chunks, more "
                                f"than the index section at byte {index_pos} holds; the "
                                "chunks were read one by one")
            return idx
        for _ in range(n_conns + n_chunks):
            try:
                fields, at, dlen = self.record_at(pos, max_data=MAX_CONNECTION_BYTES)
            except RecordingError:
                if not self._cut_short(pos):
                    raise
                idx = self.scan(first, tail_ok=True)
                idx.warnings.insert(0, f"{self.path}: truncated: the index section at byte "
                                    f"{index_pos} is cut short by the file's end; the "
                                    "chunks were read one by one")
                return idx
            where = f"index record at byte {pos}"
            op = self._op(fields, where)
            data = self._read(at, dlen)
            if op == OP_CONNECTION:
                c = self.connection(fields, data, where)
                idx.connections[c.conn] = c
            elif op == OP_CHUNK_INFO:
                idx.chunks.append(self._chunk_info(fields, data, where))
            else:
                raise self.damaged(f"{where}: op {op:#04x} in the index section")
            pos = at + dlen
        for ch in idx.chunks:
            if not _fits(ch.pos, 8, index_pos) or ch.pos < first:
                raise self.damaged(f"a chunk info points at byte {ch.pos}, outside the "
                                   f"chunks (bytes {first} to {index_pos})")
        idx.chunks.sort(key=lambda c: c.pos)
        return idx

    def scan(self, first: int, tail_ok: bool = False) -> BagIndex:
        """The index by one pass over the records (chunks decompressed one at a time);
        with ``tail_ok`` a last record cut short by the file's end (a truncated file) is
        dropped with a warning."""
        idx = BagIndex(scanned=True)
        pos = first
        while pos < self.size:
            try:
                fields, at, dlen = self.record_at(pos)
            except RecordingError:
                if not (tail_ok and self._cut_short(pos)):
                    raise
                if pos == first:
                    raise self.damaged(f"no complete record after the bag header: the file "
                                       f"ends inside the record at byte {pos}") from None
                idx.warnings.append(
                    f"{self.path}: truncated or damaged after byte {pos}: the last "
                    f"{self.size - pos} bytes (an incomplete record) were dropped with the "
                    "messages in them")
                break
            where = f"record at byte {pos}"
            op = self._op(fields, where)
            if op == OP_CHUNK:
                buf = self._decompress(fields, at, dlen, pos)
                conns, offsets = self.walk_chunk(buf, pos)
                idx.connections.update({c.conn: c for c in conns})
                idx.chunks.append(ChunkInfo(pos, {c: len(o) for c, o in offsets.items()}))
            elif op == OP_CONNECTION:
                if dlen > MAX_CONNECTION_BYTES:
                    raise self.damaged(f"{where}: a connection record of {dlen} bytes, more "
                                       f"than {MAX_CONNECTION_BYTES >> 20} MiB")
                c = self.connection(fields, self._read(at, dlen), where)
                idx.connections[c.conn] = c
            pos = at + dlen
        return idx

    def _cut_short(self, pos: int) -> bool:
        """The record at ``pos`` would be whole but for the file's end."""
        if not _fits(pos, 4, self.size):
            return True
        (hlen,) = _U32.unpack(self._read(pos, 4))
        if hlen > MAX_HEADER_BYTES:
            return False
        if not _fits(pos + 4, hlen + 4, self.size):
            return True
        (dlen,) = _U32.unpack(self._read(pos + 4 + hlen, 4))
        if dlen > MAX_RECORD_BYTES:  # could not be read whole either: a lie, not a cut
            return False
        return not _fits(pos + 8 + hlen, dlen, self.size)

    # ------------------------------------------------------------------ chunks
    def _decompress(self, fields: dict[str, bytes], at: int, dlen: int, pos: int) -> bytes:
        """The uncompressed records of the chunk record at ``pos`` (header ``fields``,
        data ``dlen`` bytes at ``at``), never more than its declared ``size``."""
        where = f"chunk at byte {pos}"
        comp = fields.get("compression", b"").decode("ascii", "replace")
        size = int(self._field(fields, "size", "<I", where))
        if comp not in ("none", "bz2", "lz4"):
            raise self.damaged(f"{where}: unknown compression {show(comp)!r} "
                               "(none, bz2, lz4)")
        if size > MAX_CHUNK_BYTES:
            raise self.damaged(f"{where} declares {size} uncompressed bytes, more than the "
                               f"{MAX_CHUNK_BYTES >> 20} MiB a chunk may hold")
        if size > self._budget:
            raise self.damaged(f"{where}: the chunks expand to more than {MAX_EXPANSION} "
                               f"times the file's {self.size} bytes (a compression bomb?)")
        self._budget -= size
        if comp == "none" and dlen != size:
            raise self.damaged(f"{where}: {dlen} bytes of records, its header says {size}")
        payload = self._read(at, dlen)
        if comp == "none":
            return payload
        try:
            if comp == "bz2":
                d: Any = bz2.BZ2Decompressor()
                out = d.decompress(payload, max_length=size + 1)
            else:
                import lz4.frame

                out = lz4.frame.LZ4FrameDecompressor().decompress(payload,
                                                                  max_length=size + 1)
        except Exception as err:
            raise self.damaged(f"{where}: cannot decompress its {comp} data: "
                               f"{describe(err)}") from err
        if len(out) != size:
            more = "more than" if len(out) > size else f"{len(out)} bytes,"
            raise self.damaged(f"{where}: {more} the {size} bytes its header says after "
                               "decompression")
        return bytes(out)

    def chunk(self, info: ChunkInfo, wanted: set[int]) -> tuple[bytes, dict[int, IntArray]]:
        """(uncompressed records, wanted connection -> message record offsets in them,
        file order) of the chunk at ``info.pos``; offsets from the index data records after
        the chunk, or a walk of its records where those are missing or disagree."""
        pos = info.pos
        fields, at, dlen = self.record_at(pos)
        if self._op(fields, f"chunk at byte {pos}") != OP_CHUNK:
            raise self.damaged(f"a chunk info points at byte {pos}, which is not a chunk")
        buf = self._decompress(fields, at, dlen, pos)
        offsets: dict[int, IntArray] = {}
        nxt = at + dlen
        while nxt < self.size:  # the index data records after the chunk
            (hlen,) = _U32.unpack(self._read(nxt, 4)) if _fits(nxt, 4, self.size) else (0,)
            if hlen == 0 or hlen > 4096 or self._cut_short(nxt):
                break
            ifields, iat, ilen = self.record_at(nxt)
            where = f"index data at byte {nxt}"
            if ifields.get("op") != bytes([OP_INDEX]):
                break
            conn = int(self._field(ifields, "conn", "<I", where))
            count = int(self._field(ifields, "count", "<I", where))
            if ilen != count * _INDEX_DTYPE.itemsize:
                raise self.damaged(f"{where}: {ilen} bytes of data for {count} entries")
            if conn in wanted:
                arr = np.frombuffer(self._read(iat, ilen), dtype=_INDEX_DTYPE)
                offsets[conn] = np.sort(arr["offset"].astype(np.int64), kind="stable")
            nxt = iat + ilen
        need = {c for c in wanted if info.counts.get(c, 0) > 0}
        if not need <= offsets.keys() or any(len(offsets[c]) != info.counts[c] for c in need):
            _, walked = self.walk_chunk(buf, pos)
            offsets = {c: o for c, o in walked.items() if c in wanted}
        return buf, {c: o for c, o in offsets.items() if len(o)}

    def walk_chunk(self, buf: bytes, pos: int
                   ) -> tuple[list[Connection], dict[int, IntArray]]:
        """Connections and message record offsets per connection of one uncompressed
        chunk, record by record (used only where the index data records do not say)."""
        conns: list[Connection] = []
        offs: dict[int, list[int]] = {}
        off, end = 0, len(buf)
        while off < end:
            where = f"chunk at byte {pos}, its record at byte {off}"
            if not _fits(off, 4, end):
                raise self.damaged(f"{where}: truncated")
            (hlen,) = _U32.unpack_from(buf, off)
            if not _fits(off + 4, hlen + 4, end):
                raise self.damaged(f"{where}: a header of {hlen} bytes past the chunk's end")
            fields = self.fields(buf, off + 4, off + 4 + hlen, where)
            (dlen,) = _U32.unpack_from(buf, off + 4 + hlen)
            data_at = off + 8 + hlen
            if not _fits(data_at, dlen, end):
                raise self.damaged(f"{where}: {dlen} bytes of data past the chunk's end")
            op = self._op(fields, where)
            if op == OP_MESSAGE:
                offs.setdefault(int(self._field(fields, "conn", "<I", where)), []).append(off)
            elif op == OP_CONNECTION:
                conns.append(self.connection(fields, buf[data_at : data_at + dlen], where))
            off = data_at + dlen
        return conns, {c: np.asarray(o, dtype=np.int64) for c, o in offs.items()}

    def messages(self, buf: bytes, starts: IntArray, conn: int, pos: int) -> Messages:
        """Payloads and log times of the message records at ``starts`` of ``buf`` (the
        uncompressed chunk at file byte ``pos``), all of connection ``conn``: records of
        one header layout in one gather, else record by record."""
        u = np.frombuffer(buf, dtype=np.uint8)
        end = len(buf)
        where = f"chunk at byte {pos}"
        if bool(np.any((starts < 0) | (starts + 8 > end))):
            raise self.damaged(f"{where}: a message offset points past the chunk's "
                               f"{end} bytes")
        # Records follow one another: offsets increase by at least a record's 8 bytes of
        # lengths (so that the gathers below stay within the chunk's size, whatever the
        # index says).
        if bool(np.any(np.diff(starts) < 8)):
            raise self.damaged(f"{where}: the index's message offsets repeat or overlap")
        got = self._uniform(buf, u, starts, conn, where)
        if got is None:
            hlen = _u32_at(u, starts)
            if bool(np.any(starts + 8 + hlen > end)):
                raise self.damaged(f"{where}: a message record header runs past the chunk")
            log_ns = np.array([self._message_time(buf, int(s), conn, where)
                               for s in starts.tolist()], dtype=np.int64)
            dlen = _u32_at(u, starts + 4 + hlen)
        else:
            log_ns, hlen, dlen = got
        data_at = starts + 8 + hlen
        if bool(np.any(data_at + dlen > end)):
            raise self.damaged(f"{where}: a message's data run past the chunk")
        if bool(np.any(data_at[:-1] + dlen[:-1] > starts[1:])):
            raise self.damaged(f"{where}: message records overlap")
        offsets = np.zeros(len(starts) + 1, dtype=np.int64)
        np.cumsum(dlen, out=offsets[1:])
        return Messages(conn, _gather(u, data_at, dlen, offsets), offsets, log_ns)

    def _uniform(self, buf: bytes, u: np.ndarray[Any, np.dtype[np.uint8]], starts: IntArray,
                 conn: int, where: str) -> tuple[IntArray, IntArray, IntArray] | None:
        """(log times, header lengths, data lengths) of message records sharing one
        header layout (the first record's: field names and lengths, op 2, connection
        ``conn``), gathered and checked all at once; None when a header differs in
        anything but the time (or is too long for this)."""
        end = len(buf)
        s0 = int(starts[0])
        (hlen,) = _U32.unpack_from(buf, s0)
        if (hlen > MAX_MESSAGE_HEADER or bool(np.any(starts + 8 + hlen > end))
                or bool(np.any(np.diff(starts) < hlen + 8))):
            return None
        fields = self.fields(buf, s0 + 4, s0 + 4 + hlen, f"{where}, record at byte {s0}")
        if fields.get("op") != bytes([OP_MESSAGE]) or fields.get("conn") != _U32.pack(conn):
            raise self.damaged(f"{where}: the index points at byte {s0}, not at a message "
                               f"of connection {conn}")
        time_at = _field_value_at(buf, s0 + 4, s0 + 4 + hlen, b"time")
        if time_at is None or len(fields.get("time", b"")) != 8:
            raise self.damaged(f"{where}, record at byte {s0}: no 8-byte time field")
        # header length, header, data length of every record: one gather
        width = hlen + 8
        recs = np.empty((len(starts), width), dtype=np.uint8)
        cols = np.arange(width)
        step = max(1, GATHER_BYTES // width)
        for i in range(0, len(starts), step):  # groups of records, not records
            recs[i : i + step] = u[starts[i : i + step, None] + cols]
        keep = np.ones(hlen + 4, dtype=bool)
        rel = time_at - s0
        keep[rel : rel + 8] = False
        if not bool(np.all(recs[:, : hlen + 4][:, keep] == recs[0, : hlen + 4][keep])):
            return None
        t = np.ascontiguousarray(recs[:, rel : rel + 8]).view("<u4")
        log_ns = t[:, 0].astype(np.int64) * 1_000_000_000 + t[:, 1].astype(np.int64)
        dlen = np.ascontiguousarray(recs[:, hlen + 4 :]).view("<u4")[:, 0].astype(np.int64)
        return log_ns, np.full(len(starts), hlen, dtype=np.int64), dlen

    def _message_time(self, buf: bytes, start: int, conn: int, where: str) -> int:
        """The log time of one message record (checked: op 2 of connection ``conn``)."""
        (hlen,) = _U32.unpack_from(buf, start)
        fields = self.fields(buf, start + 4, start + 4 + hlen, f"{where}, record at byte "
                             f"{start}")
        if fields.get("op") != bytes([OP_MESSAGE]) or fields.get("conn") != _U32.pack(conn):
            raise self.damaged(f"{where}: the index points at byte {start}, not at a "
                               f"message of connection {conn}")
        t = fields.get("time", b"")
        if len(t) != 8:
            raise self.damaged(f"{where}, record at byte {start}: no 8-byte time field")
        sec, nsec = struct.unpack("<II", t)
        return int(sec) * 1_000_000_000 + int(nsec)

    def read(self, idx: BagIndex, wanted: set[int]) -> Iterator[Messages]:
        """The messages of the ``wanted`` connections, chunk by chunk in file order and,
        within a chunk, connection by connection in id order."""
        for info in idx.chunks:
            if not any(info.counts.get(c, 0) for c in wanted):
                continue
            buf, offsets = self.chunk(info, wanted)
            for conn in sorted(offsets):
                yield self.messages(buf, offsets[conn], conn, info.pos)
            del buf


def _u32_at(u: np.ndarray[Any, np.dtype[np.uint8]], at: IntArray) -> IntArray:
    """Little-endian u32 at each offset ``at`` of ``u`` (offsets checked by the caller)."""
    out: IntArray = u[at].astype(np.int64)
    for k in (1, 2, 3):
        out |= u[at + k].astype(np.int64) << (8 * k)
    return out


def _field_value_at(buf: bytes, off: int, end: int, name: bytes) -> int | None:
    """Offset in ``buf`` of the value of header field ``name`` (fields already checked)."""
    while off < end:
        (n,) = _U32.unpack_from(buf, off)
        item = buf[off + 4 : off + 4 + n]
        if item.startswith(name + b"="):
            return off + 4 + len(name) + 1
        off += 4 + n
    return None


def _gather(u: np.ndarray[Any, np.dtype[np.uint8]], starts: IntArray, sizes: IntArray,
            offsets: IntArray) -> bytes:
    """The byte ranges ``[starts, starts + sizes)`` of ``u`` concatenated (numpy gathers
    of at most about :data:`GATHER_BYTES` bytes each)."""
    n = int(starts.shape[0])
    total = int(offsets[-1])
    if n == 0 or total == 0:
        return b""
    out = np.empty(total, dtype=np.uint8)
    size = int(sizes[0])
    if size and bool(np.all(sizes == size)):  # one size (PoseStamped, WrenchStamped): rows
        rows = out.reshape(n, size)
        step = max(1, GATHER_BYTES // size)
        cols = np.arange(size)
        for i in range(0, n, step):  # groups of messages, not messages
            rows[i : i + step] = u[starts[i : i + step, None] + cols]
        return out.tobytes()
    i = 0
    while i < n:  # groups of messages, not messages
        j = int(np.searchsorted(offsets, offsets[i] + GATHER_BYTES, side="right")) - 1
        j = min(max(j, i + 1), n)
        lo, hi = int(offsets[i]), int(offsets[j])
        if hi > lo:
            rel = np.repeat(starts[i:j] - offsets[i:j], sizes[i:j])
            out[lo:hi] = u[rel + np.arange(lo, hi)]
        i = j
    return out.tobytes()
