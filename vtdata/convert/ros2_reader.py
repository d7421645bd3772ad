"""Reading MCAP files record by record, checking every CRC the file carries.

The MCAP format (mcap.dev/spec) stores three checksums, all CRC-32 (zlib):

* per **Chunk**, over its uncompressed records (``uncompressed_crc``; 0 = not computed);
* for the **data section**, in the DataEnd record, over every byte from the file's start up to
  DataEnd (``data_section_crc``; 0 = not computed);
* for the **summary section**, in the Footer, over the summary and the footer's first fields
  (``summary_crc``; 0 = not computed).

The ``mcap`` package checks none of them unless asked, and reports what it finds as exceptions
of many kinds without the offset. This reader checks all three, parses strictly (a record that
runs past its container, an opcode the format does not have, a chunk whose sizes do not add up),
and reports each damaged chunk as a :class:`BadChunk` naming its offset and what was wrong, so
that the converter can stop with one line or skip exactly the trials the chunk touched.

Messages come back per chunk as a :class:`Batch` (plain lists, the payloads as memoryviews into
the decompressed chunk), in file order (:meth:`McapFile.file_order`) or merged by log time over
the chunk index (:meth:`McapFile.merged`, for files whose chunks overlap in time).
"""

from __future__ import annotations

import heapq
import struct
import threading
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, ChunkIndex, Schema
from mcap.summary import Summary

# zlib's CRC-32, several times faster than most systems' zlib (SIMD): a chunk's CRC covers its
# uncompressed records, the largest cost of checking a compressed log after decompressing it.
from zlib_ng.zlib_ng import crc32

from vtdata.errors import VtDataError

try:  # optional in mcap too: only files with lz4 chunks need it
    import lz4.frame as lz4_frame
except ImportError:  # pragma: no cover - depends on the environment
    lz4_frame = None

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_DATA_END = 0x0F
KNOWN_OPCODES = frozenset(range(0x01, 0x10))  # Header .. DataEnd
PRIVATE_OPCODES = 0x80  # and above: user records, skipped by the spec's rule
FOOTER_RECORD = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc
MAX_CHUNK_BYTES = 4 << 30  # a chunk claiming more uncompressed bytes is damaged (mcap's limit)
KEPT_CHUNK_BYTES = 16 << 20  # decompressed chunks kept for reading frames again (ChunkRereader)

_HEAD = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
# a record's opcode and length with, if it is a message, its channel id, sequence and log time
_RECORD_HEAD = struct.Struct("<BQHIQ")


class ChunksUnchecked(Exception):
    """The data-section CRC failed in a pass that left the chunks' own CRCs unchecked: read the
    file again with ``check_every_chunk`` to find which chunks are damaged."""


class _Damage(Exception):
    """A record that cannot be read: ``offset`` in the file, ``reason`` in words."""

    def __init__(self, offset: int, reason: str) -> None:
        super().__init__(reason)
        self.offset = offset
        self.reason = reason


@dataclass
class Batch:
    """Messages of one chunk (or one unchunked message record), in the order given."""

    offset: int  # the chunk's offset in the file
    channel_ids: list[int] = field(default_factory=list)
    log_times: list[int] = field(default_factory=list)
    data: list[memoryview] = field(default_factory=list)
    starts: list[int] = field(default_factory=list)  # each payload's offset in the chunk's data
    chunked: bool = False  # from the chunk at ``offset``, which can be read again by offset
    records: bytes | memoryview = b""  # the chunk's decompressed records (chunked only)


@dataclass(frozen=True)
class BadChunk:
    """A damaged chunk (or record): its messages are lost. ``start_time`` and ``end_time`` are
    its log-time range from the (checked) chunk index, None when the index does not list it."""

    offset: int
    reason: str
    start_time: int | None = None
    end_time: int | None = None
    rest_lost: bool = False  # the file's records cannot be followed past this one


def _string(buf: bytes | memoryview, off: int, end: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    if off + n > end:
        raise ValueError("a string runs past its record")
    return bytes(buf[off : off + n]).decode("utf-8"), off + n


def _schema(buf: bytes | memoryview, off: int, end: int) -> Schema:
    (sid,) = _U16.unpack_from(buf, off)
    name, off = _string(buf, off + 2, end)
    encoding, off = _string(buf, off, end)
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    if off + n > end:
        raise ValueError("schema data runs past its record")
    return Schema(id=sid, name=name, encoding=encoding, data=bytes(buf[off : off + n]))


def _channel(buf: bytes | memoryview, off: int, end: int) -> Channel:
    (cid,) = _U16.unpack_from(buf, off)
    (schema_id,) = _U16.unpack_from(buf, off + 2)
    topic, off = _string(buf, off + 4, end)
    encoding, off = _string(buf, off, end)
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    stop = off + n
    if stop > end:
        raise ValueError("channel metadata runs past its record")
    metadata = {}
    while off < stop:
        k, off = _string(buf, off, stop)
        v, off = _string(buf, off, stop)
        metadata[k] = v
    return Channel(
        id=cid, topic=topic, message_encoding=encoding, metadata=metadata, schema_id=schema_id
    )


_local = threading.local()  # a zstd decompression context per thread, reused


def unpack_chunk(
    offset: int, body: bytes, check_crc: bool = True
) -> tuple[bytes | memoryview, bool]:
    """The records of the Chunk record at ``offset`` whose body (after opcode and length) is
    ``body``, decompressed and (with ``check_crc``) checked against its CRC, and whether it has
    one; raises :class:`_Damage`. (zstd, lz4 and zlib release the GIL: this can run in a worker
    thread.)"""
    try:
        _start, _end, size, crc, n = _CHUNK_HEAD.unpack_from(body, 0)
        compression = bytes(body[32 : 32 + n]).decode("utf-8")
        (n_records,) = _U64.unpack_from(body, 32 + n)
    except (struct.error, UnicodeDecodeError):
        raise _Damage(offset, "the chunk header is damaged") from None
    first = 32 + n + 8
    if first + n_records != len(body):
        raise _Damage(
            offset,
            f"the chunk's sizes do not add up ({first + n_records} bytes of {len(body)})",
        )
    if size > MAX_CHUNK_BYTES:
        raise _Damage(offset, f"the chunk claims {size} bytes uncompressed")
    records = memoryview(body)[first:]  # no copy
    data: bytes | memoryview
    try:
        if compression == "zstd":
            dctx = _local.zstd = getattr(_local, "zstd", None) or zstandard.ZstdDecompressor()
            data = dctx.decompress(records, max_output_size=size)
        elif compression == "lz4":
            if lz4_frame is None:
                raise _Damage(offset, "the chunk is lz4-compressed: pip install lz4")
            data = lz4_frame.decompress(records)
        elif compression == "":
            data = records
        else:
            raise _Damage(offset, f"unknown chunk compression {compression!r}")
    except _Damage:
        raise
    except (zstandard.ZstdError, RuntimeError, ValueError, MemoryError) as e:  # lz4: Runtime
        raise _Damage(offset, f"{compression} decompression failed ({e})") from None
    if len(data) != size:
        raise _Damage(
            offset, f"the chunk holds {len(data)} bytes uncompressed, its header says {size}"
        )
    if crc != 0 and check_crc:
        got = crc32(data)
        if got != crc:
            raise _Damage(offset, f"chunk CRC mismatch (stored {crc:#010x}, computed {got:#010x})")
    return data, crc != 0


class ChunkRereader:
    """Reads chunks again by offset, so that a camera frame is decoded only once a trial needs
    it: memory holds the frame's place, not its pixels. Keeps the newest chunks handed to
    :meth:`keep` (checked as the reading pass checks them, see :class:`McapFile`) or read again,
    up to ``kept_bytes`` and at least two: a frame in one of them is not decompressed twice."""

    def __init__(self, kept_bytes: int = KEPT_CHUNK_BYTES) -> None:
        self._files: dict[Path, IO[bytes]] = {}
        self._chunks: dict[tuple[Path, int], bytes | memoryview] = {}
        self._kept_bytes = kept_bytes
        self._n_bytes = 0
        self.n_read_again = 0  # chunks decompressed a second time

    def keep(self, path: Path, offset: int, data: bytes | memoryview) -> None:
        """Keep the decompressed records of the chunk at ``offset`` (dropping the oldest)."""
        key = (path, offset)
        old = self._chunks.pop(key, None)
        if old is not None:
            self._n_bytes -= len(old)
        self._chunks[key] = data
        self._n_bytes += len(data)
        while len(self._chunks) > 2 and self._n_bytes > self._kept_bytes:
            self._n_bytes -= len(self._chunks.pop(next(iter(self._chunks))))

    def payload(self, path: Path, offset: int, start: int, length: int) -> memoryview:
        data = self._chunks.get((path, offset))
        if data is None:
            f = self._files.get(path)
            if f is None:
                f = self._files[path] = open(path, "rb")  # closed by close()
            f.seek(offset)
            head = f.read(9)
            try:
                op, n = _HEAD.unpack_from(head, 0)
                if op != OP_CHUNK:
                    raise _Damage(offset, "no chunk here any more")
                data, _ = unpack_chunk(offset, f.read(n))
            except (_Damage, struct.error) as e:
                raise ValueError(
                    f"{path}: offset {offset}: changed while being converted ({e})"
                ) from None
            self.n_read_again += 1
        self.keep(path, offset, data)
        return memoryview(data)[start : start + length]

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._files.clear()
        self._chunks.clear()
        self._n_bytes = 0


def _ready(item: Batch | BadChunk | None) -> Callable[[], Batch | BadChunk | None]:
    return lambda: item


class McapFile:
    """One MCAP file open for reading, its footer and summary checked.

    ``summary`` is None when the file has none (or, with ``drop_bad_summary``, when it is
    damaged: ``summary_damage`` then says why). ``schemas`` and ``channels`` fill up as records
    are read (in merged mode they start from the summary's).
    """

    def __init__(
        self,
        path: Path,
        f: IO[bytes],
        *,
        drop_bad_summary: bool = False,
        check_every_chunk: bool = False,
    ) -> None:
        self.path = path
        self._f = f
        f.seek(0, 2)
        self.size = f.tell()
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.summary_damage: str | None = None
        self.data_crc: str = "absent"  # "ok", "absent" (0 in the file) or "not checked"
        self.chunk_crcs_all = True  # every chunk read carried its CRC
        self.n_bad_chunks = 0
        self.chunk_offsets: set[int] = set()
        self.outside_damage: str | None = None  # see file_order
        try:
            self.summary = self._read_summary()
        except _Damage as d:
            if not drop_bad_summary:
                raise self.error(d.offset, d.reason) from None
            self.summary_damage = f"{path}: summary section at offset {d.offset}: {d.reason}"
            self.summary = None
        # With a data-section CRC, which covers every stored byte, the chunks' own CRCs (over
        # their uncompressed records, many times more bytes when they compress well) are
        # checked only if it fails: see ChunksUnchecked.
        self.defer_chunk_crcs = not check_every_chunk and self._stored_data_crc() != 0

    def _stored_data_crc(self) -> int:
        """The DataEnd record's CRC, read where it ends the data section (0: absent, or not
        found there)."""
        f = self._f
        footer_at = self.size - len(MAGIC) - FOOTER_RECORD
        f.seek(footer_at + 9)
        summary_start = _U64.unpack(f.read(8))[0] if footer_at > 0 else 0
        end = summary_start or footer_at
        if end - 13 < len(MAGIC):
            return 0
        f.seek(end - 13)
        op, length, crc = struct.unpack("<BQI", f.read(13))
        return int(crc) if op == OP_DATA_END and length == 4 else 0

    def error(self, offset: int, reason: str) -> VtDataError:
        return VtDataError(f"{self.path}: offset {offset}: {reason}")

    # -- footer and summary

    def _read_summary(self) -> Summary | None:
        f = self._f
        footer_at = self.size - len(MAGIC) - FOOTER_RECORD
        if footer_at < len(MAGIC):
            raise _Damage(0, "too short to hold an MCAP footer")
        f.seek(footer_at)
        footer = f.read(FOOTER_RECORD)
        op, length = _HEAD.unpack_from(footer, 0)
        if op != OP_FOOTER or length != FOOTER_RECORD - 9:
            raise _Damage(footer_at, "the footer record is damaged (wrong opcode or length)")
        summary_start, _offsets_start, crc = struct.unpack_from("<QQI", footer, 9)
        if summary_start != 0 and not (len(MAGIC) <= summary_start < footer_at):
            raise _Damage(footer_at, f"the footer points the summary at {summary_start}, outside")
        if crc != 0:
            start = summary_start or footer_at
            f.seek(start)
            got = crc32(f.read(footer_at - start))
            got = crc32(footer[: FOOTER_RECORD - 4], got)
            if got != crc:
                raise _Damage(
                    start, f"summary CRC mismatch (stored {crc:#010x}, computed {got:#010x})"
                )
        if summary_start == 0:
            return None
        f.seek(0)
        try:
            summary = make_reader(f).get_summary()
        except (McapError, struct.error, ValueError, EOFError, KeyError, UnicodeDecodeError) as e:
            raise _Damage(summary_start, f"the summary section cannot be parsed ({e})") from None
        if summary is not None:
            for ci in summary.chunk_indexes:
                if not (len(MAGIC) <= ci.chunk_start_offset < summary_start):
                    raise _Damage(
                        summary_start,
                        f"the chunk index lists a chunk at {ci.chunk_start_offset}, outside the"
                        " data section",
                    )
        return summary

    # -- chunks

    def _chunk(self, offset: int, body: bytes) -> Batch:
        """The messages of the Chunk record at ``offset`` whose body (after opcode and length)
        is ``body``; raises :class:`_Damage`."""
        records = self._unpack(offset, body)
        batch = self._records(offset, records)
        batch.chunked = True
        batch.records = records
        return batch

    def _unpack(self, offset: int, body: bytes) -> bytes | memoryview:
        data, had_crc = unpack_chunk(offset, body, check_crc=not self.defer_chunk_crcs)
        if not had_crc:
            self.chunk_crcs_all = False
        return data

    def _records(self, offset: int, data: bytes | memoryview) -> Batch:
        """Parse the records inside an uncompressed chunk."""
        batch = Batch(offset)
        ids, times, payloads, starts = batch.channel_ids, batch.log_times, batch.data, batch.starts
        view = memoryview(data)
        n = len(data)
        o = 0
        head, record = _HEAD.unpack_from, _RECORD_HEAD.unpack_from
        last = n - _RECORD_HEAD.size  # records starting up to here can be read in one go
        cid = t = 0
        try:
            while o < n:
                if o <= last:  # the fields past the length mean something in messages only
                    op, length, cid, _seq, t = record(data, o)
                else:
                    op, length = head(data, o)
                o += 9
                end = o + length
                if end > n:
                    raise _Damage(offset, "a record inside the chunk runs past its end")
                if op == OP_MESSAGE:
                    if length < 22:  # (then also read in one go above: end <= n)
                        raise _Damage(offset, "a message record inside the chunk is too short")
                    ids.append(cid)
                    times.append(t)
                    payloads.append(view[o + 22 : end])
                    starts.append(o + 22)
                elif op == OP_SCHEMA:
                    s = _schema(data, o, end)
                    self.schemas[s.id] = s
                elif op == OP_CHANNEL:
                    c = _channel(data, o, end)
                    self.channels[c.id] = c
                o = end
        except (struct.error, ValueError, UnicodeDecodeError) as e:
            raise _Damage(offset, f"a record inside the chunk is malformed ({e})") from None
        for cid in set(ids):
            if cid not in self.channels:
                raise _Damage(
                    offset, f"a message names channel {cid}, which the file does not define"
                )
        return batch

    def _index_times(self) -> dict[int, ChunkIndex]:
        if self.summary is None:
            return {}
        return {ci.chunk_start_offset: ci for ci in self.summary.chunk_indexes}

    def _bad(self, d: _Damage, index: dict[int, ChunkIndex], rest_lost: bool = False) -> BadChunk:
        self.n_bad_chunks += 1
        ci = index.get(d.offset)
        return BadChunk(
            d.offset,
            d.reason,
            None if ci is None else ci.message_start_time,
            None if ci is None else ci.message_end_time,
            rest_lost,
        )

    def _data_crc_verdict(self, pos: int, stored: int, computed: int | None) -> None:
        """Record the data-section CRC's outcome (``computed`` None: could not be computed).
        A mismatch is an error, except where every chunk carried its own CRC and the damaged
        ones were already reported: then it is either explained by them or lies outside the
        messages (``outside_damage``, a bad record for the caller)."""
        if stored == 0:
            self.data_crc = "absent"
            return
        if computed is None:
            self.data_crc = "not checked"
            return
        if stored == computed:
            self.data_crc = "ok"
            return
        reason = f"data section CRC mismatch (stored {stored:#010x}, computed {computed:#010x})"
        self.data_crc = "mismatch"
        if self.defer_chunk_crcs:
            raise ChunksUnchecked(f"{self.path}: {reason}")
        if not (self.chunk_crcs_all and self.chunk_offsets):
            raise self.error(pos, f"{reason}: the file is damaged")
        if self.n_bad_chunks == 0:
            self.outside_damage = (
                f"{self.path}: offset {pos}: {reason}, though every chunk passes its own CRC:"
                " the damage lies outside the messages (in an index record)"
            )

    # -- whole file

    def file_order(self, pool: Executor | None = None) -> Iterator[Batch | BadChunk]:
        """Every message in file order, chunk by chunk, with the data-section CRC checked at
        DataEnd (``self.data_crc`` says the outcome; a mismatch raises :class:`VtDataError`
        unless every chunk carried and passed its own CRC, see :attr:`outside_damage`). With a
        ``pool``, the next chunks are decompressed and checked in its threads meanwhile."""
        queue: deque[Callable[[], Batch | BadChunk | None]] = deque()
        depth = 0 if pool is None else 2  # chunks in flight: memory stays a few chunks
        for make in self._file_order(pool):
            queue.append(make)
            while len(queue) > depth:
                item = queue.popleft()()
                if item is not None:
                    yield item
        while queue:
            item = queue.popleft()()
            if item is not None:
                yield item

    def _file_order(self, pool: Executor | None) -> Iterator[Callable[[], Batch | BadChunk | None]]:
        """:meth:`file_order`'s records, each as a function giving its batch (or damage);
        the DataEnd verdict comes last, once every chunk before it is resolved."""
        f = self._f
        f.seek(0)
        magic = f.read(len(MAGIC))
        if magic != MAGIC:
            raise self.error(0, "not an MCAP file (no MCAP magic at the start)")
        index = self._index_times()
        if self.summary is not None:  # checked: lets chunks after a damaged one be read
            self.schemas.update(self.summary.schemas)
            self.channels.update(self.summary.channels)
        crc = crc32(magic)
        crc_valid = True  # false once a record had to be skipped by the index
        pos = len(MAGIC)
        end_of_data = self.size - len(MAGIC) - FOOTER_RECORD
        while True:
            head = f.read(9)
            try:
                if len(head) < 9 or pos + 9 > end_of_data:
                    raise _Damage(pos, "the data section ends inside a record (no DataEnd)")
                op, length = _HEAD.unpack_from(head, 0)
                if pos + 9 + length > end_of_data:
                    raise _Damage(
                        pos, f"a record of {length} bytes runs past the end of the data section"
                    )
                if op not in KNOWN_OPCODES and op < PRIVATE_OPCODES:
                    raise _Damage(pos, f"unknown record opcode {op:#04x} (the file is damaged)")
            except _Damage as d:
                # the records cannot be followed: resume at the next indexed chunk, if any
                later = sorted(o for o in index if o > pos)
                bad = self._bad(d, index, rest_lost=not later)
                yield _ready(bad)
                if not later:
                    self.data_crc = "not checked"
                    return
                pos = later[0]
                f.seek(pos)
                crc_valid = False
                continue
            if op == OP_DATA_END:
                body = f.read(length)
                (stored,) = _U32.unpack_from(body, 0) if length >= 4 else (0,)
                computed = crc if crc_valid else None

                def verdict(
                    pos: int = pos, stored: int = stored, got: int | None = computed
                ) -> None:
                    self._data_crc_verdict(pos, stored, got)

                yield verdict
                break
            body = f.read(length)
            crc = crc32(body, crc32(head, crc))
            if op == OP_CHUNK:
                self.chunk_offsets.add(pos)
                if pool is None:
                    try:
                        batch: Batch | BadChunk = self._chunk(pos, body)
                    except _Damage as d:
                        batch = self._bad(d, index)
                    yield _ready(batch)
                else:
                    yield self._later(pos, pool.submit(self._unpack, pos, body), index)
            elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                if op == OP_MESSAGE:  # outside a chunk: only the data-section CRC covers it
                    self.chunk_crcs_all = False
                try:
                    one: Batch | BadChunk | None = self._records(pos, head + body)
                except _Damage as d:
                    one = self._bad(d, index)
                yield _ready(None if isinstance(one, Batch) and not one.channel_ids else one)
            elif op == OP_FOOTER:
                raise self.error(pos, "the file has no DataEnd record before its footer")
            pos += 9 + length
        missing = sorted(set(index) - self.chunk_offsets)
        if missing and crc_valid:
            raise self.error(
                missing[0],
                "the chunk index lists a chunk here that the data section does not hold:"
                " the file is damaged",
            )

    def _later(
        self, pos: int, unpacked: Future[bytes | memoryview], index: dict[int, ChunkIndex]
    ) -> Callable[[], Batch | BadChunk]:
        def finish() -> Batch | BadChunk:
            try:
                data = unpacked.result()
                batch = self._records(pos, data)
            except _Damage as d:
                return self._bad(d, index)
            batch.chunked = True
            batch.records = data
            return batch

        return finish

    def merged(self) -> Iterator[Batch | BadChunk]:
        """Every message in log-time order, merging chunks through the chunk index (the file
        must have one): a chunk is opened once the messages before its start time are out.
        The data-section CRC is checked by a separate pass first."""
        assert self.summary is not None
        self.defer_chunk_crcs = False  # the data-section CRC is checked last, by another read
        self.schemas.update(self.summary.schemas)
        self.channels.update(self.summary.channels)
        index = self._index_times()
        chunks = sorted(
            self.summary.chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset)
        )
        heap: list[tuple[int, int, int, memoryview]] = []
        seq = 0
        i = 0
        f = self._f
        while i < len(chunks) or heap:
            while i < len(chunks) and (not heap or chunks[i].message_start_time <= heap[0][0]):
                ci = chunks[i]
                i += 1
                f.seek(ci.chunk_start_offset)
                head = f.read(9)
                try:
                    if len(head) < 9:
                        raise _Damage(ci.chunk_start_offset, "the file ends inside a chunk")
                    op, length = _HEAD.unpack_from(head, 0)
                    if op != OP_CHUNK or 9 + length != ci.chunk_length:
                        raise _Damage(
                            ci.chunk_start_offset, "the chunk index points at no chunk here"
                        )
                    batch = self._chunk(ci.chunk_start_offset, f.read(length))
                except _Damage as d:
                    yield self._bad(d, index)
                    continue
                for cid, t, data in zip(
                    batch.channel_ids, batch.log_times, batch.data, strict=True
                ):
                    heapq.heappush(heap, (t, seq, cid, data))
                    seq += 1
            out = Batch(chunks[i].chunk_start_offset if i < len(chunks) else -1)
            limit = chunks[i].message_start_time if i < len(chunks) else None
            while heap and (limit is None or heap[0][0] < limit):
                t, _, cid, data = heapq.heappop(heap)
                out.channel_ids.append(cid)
                out.log_times.append(t)
                out.data.append(data)
            if out.channel_ids:
                yield out
        self._check_data_crc()

    def _check_data_crc(self) -> None:
        """Check the data-section CRC by reading the data section through (merged mode)."""
        f = self._f
        f.seek(len(MAGIC))
        crc = crc32(MAGIC)
        pos = len(MAGIC)
        while True:
            head = f.read(9)
            if len(head) < 9:
                raise self.error(pos, "the data section ends inside a record (no DataEnd)")
            op, length = _HEAD.unpack_from(head, 0)
            if pos + 9 + length > self.size:
                raise self.error(pos, f"a record of {length} bytes runs past the end of the file")
            if op == OP_DATA_END:
                (stored,) = _U32.unpack_from(f.read(length), 0) if length >= 4 else (0,)
                self._data_crc_verdict(pos, stored, crc)
                return
            if op == OP_CHUNK:
                self.chunk_offsets.add(pos)
            crc = crc32(f.read(length), crc32(head, crc))
            pos += 9 + length
