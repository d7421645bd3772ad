"""One pass over ROS 2 MCAP files in log-time order, feeding the :class:`Aligner`
(:mod:`vtdata.convert.ros2_align`): which stream each channel feeds, a decoder per schema, a
handler per channel, and the re-sorting window for messages logged slightly out of order.

Each file is read through :class:`~vtdata.convert.ros2_reader.McapFile`, every CRC checked; a
damaged chunk is a bad record, and with ``skip_bad`` its time range becomes a gap that the trials
needing it are skipped for. Worker threads (``--jobs``) decompress and check the next chunks
while this one aligns; a camera frame is decoded only when a trial takes it (in a worker thread
once the trial's event arrives), from its chunk kept in memory or read again.
"""

from __future__ import annotations

import bisect
import contextlib
import heapq
import io
import itertools
import logging
import struct
from collections import deque
from collections.abc import Callable, Mapping
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, Schema
from mcap.summary import Summary
from mcap_ros2.decoder import DecoderFactory

from vtdata.convert import ros2_messages as M
from vtdata.convert.imaging import sample_image
from vtdata.convert.ros2_align import (
    Aligner,
    AlignSettings,
    Frame,
    Gap,
    Lazy,
    parse_event,
)
from vtdata.convert.ros2_layout import NS, REORDER_SLACK_S, LogLayout
from vtdata.convert.ros2_reader import BadChunk, Batch, ChunkRereader, ChunksUnchecked, McapFile
from vtdata.errors import VtDataError

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class LogFile:
    path: Path
    name: str  # as recorded in the provenance, relative to the input


@dataclass(frozen=True)
class FilePlan:
    """What a file's summary says: the wanted channels, their message count and start time.
    ``n_messages`` is None when the file has no summary statistics. ``summary_damage`` says why
    a damaged summary was set aside (``skip_bad`` only)."""

    file: LogFile
    summary: Summary | None
    found: dict[str, str]
    schemas: dict[str, str]
    n_messages: int | None
    start_time: int
    summary_damage: str | None = None


def kind_of(topic: str, layout: LogLayout, file_found: Mapping[str, str]) -> str | None:
    """Which stream a topic feeds (None: not wanted). The first camera topic seen in a file is
    its camera."""
    if topic in layout.image:
        chosen = file_found.get("image")
        return "image" if chosen is None or chosen == topic else None
    for kind, wanted in (("ft", layout.ft), ("tactile", layout.tactile), ("events", layout.events)):
        if topic == wanted:
            return kind
    return None


# (log time, payload, chunk offset, offset in the chunk) -> None
Handler = Callable[[int, memoryview, int, int], None]
IMAGES_IN_FLIGHT = 4  # camera frames queued for the worker threads at most


def sample_frame(msg: Any, to_rgb: Callable[[Any], np.ndarray], cfg: AlignSettings) -> Frame:
    """A decoded camera message as RGB (``to_rgb``), cropped and resized as the layout says."""
    try:
        rgb = to_rgb(msg)
    except (ValueError, AttributeError, TypeError, IndexError, struct.error) as e:
        return Frame(width=0, height=0, error=str(e) or type(e).__name__)
    h, w = rgb.shape[:2]
    try:
        return Frame(
            width=w, height=h, small=sample_image(rgb, cfg.layout.window(w, h), cfg.image_size)
        )
    except ValueError as e:
        return Frame(width=w, height=h, error=str(e))


def make_handler(
    aligner: Aligner,
    decoders: Decoders,
    kind: str,
    schema: Schema | None,
    channel: Channel,
    where_topic: str,
    cfg: AlignSettings,
    pool: Executor | None,
    rereader: ChunkRereader,
    path: Path,
) -> Handler:
    """What to do with each message of one channel: events parsed now, camera frames cropped
    and resized now (raw frames are large), F/T and tactile messages kept undecoded until a
    trial needs them (as a copy: a view would keep its whole chunk in memory)."""
    if kind == "events":

        def on_event(t: int, payload: memoryview, chunk: int, start: int) -> None:
            where = f"{where_topic} at log time {t}"
            data = bytes(payload)
            try:
                msg = None
                if channel.message_encoding != "json":
                    msg = decoders.get(schema, channel)(data)
                event = M.event_payload(msg, data, channel.message_encoding)
            except (ValueError, AttributeError, TypeError, IndexError, struct.error) as e:
                aligner.bad.reject(f"{where}: {e}")
                return
            parsed = parse_event(event, where, t)
            if isinstance(parsed, str):
                aligner.bad.reject(parsed)
                return
            aligner.add_event(t, parsed)

        return on_event
    decode = decoders.get(schema, channel)
    type_name = schema.name if schema is not None else ""
    add = aligner.add
    if kind == "image":
        if type_name.endswith("CompressedImage"):

            def on_compressed(t: int, payload: memoryview, chunk: int, start: int) -> None:
                lazy = Lazy(bytes(payload), decode, M.compressed_image_rgb)
                add(kind, t, Frame(width=0, height=0, lazy=lazy), where_topic)

            return on_compressed
        if not type_name.endswith("/Image"):
            raise VtDataError(
                f"{where_topic}: type {type_name}, expected sensor_msgs/msg/Image or"
                " CompressedImage"
            )

        def crop_and_resize(payload: memoryview) -> Frame:
            try:
                msg = decode(payload)
            except (ValueError, AttributeError, TypeError, IndexError, struct.error) as e:
                return Frame(width=0, height=0, error=str(e))
            return sample_frame(msg, M.image_rgb, cfg)

        in_flight: deque[Future[Frame]] = deque()

        def on_image(t: int, payload: memoryview, chunk: int, start: int) -> None:
            if chunk >= 0:  # decoded only if a trial takes it: keep its place in the file
                n = len(payload)

                def read_again(_: bytes) -> Any:
                    return decode(rereader.payload(path, chunk, start, n))

                frame = Frame(width=0, height=0, lazy=Lazy(b"", read_again, M.image_rgb))
            elif pool is None:
                frame = crop_and_resize(payload)
            else:  # a worker thread resizes (OpenCV releases the GIL) while this one reads on
                pending = pool.submit(crop_and_resize, payload)
                frame = Frame(width=0, height=0, pending=pending)
                in_flight.append(pending)
                while len(in_flight) > IMAGES_IN_FLIGHT:  # each holds a full-size frame
                    in_flight.popleft().result()
            add(kind, t, frame, where_topic)

        return on_image
    if kind == "ft":
        convert: Callable[[Any], np.ndarray] = M.wrench_values
    else:
        pos = cfg.layout.tactile_sensor_pos

        def convert(m: Any) -> np.ndarray:
            return M.taxel_counts(m, pos)

    def on_sensor(t: int, payload: memoryview, chunk: int, start: int) -> None:
        add(kind, t, Lazy(bytes(payload), decode, convert), where_topic)

    return on_sensor


# --------------------------------------------------------------------------------------------
# Per channel


class Decoders:
    """ROS 2 decoders from the schemas in the files, one per distinct schema."""

    def __init__(self) -> None:
        self._factory = DecoderFactory()
        self._cache: dict[tuple[str, bytes], Callable[[bytes | memoryview], Any]] = {}

    def get(self, schema: Schema | None, channel: Channel) -> Callable[[bytes | memoryview], Any]:
        """A decoder taking the message's bytes (or a view of them)."""
        if schema is None or channel.message_encoding != "cdr" or schema.encoding != "ros2msg":
            enc = "no schema" if schema is None else f"schema encoding {schema.encoding!r}"
            raise VtDataError(
                f"topic {channel.topic}: message encoding {channel.message_encoding!r} with"
                f" {enc}, expected ROS 2 CDR with a ros2msg schema"
            )
        key = (schema.name, bytes(schema.data))
        dec = self._cache.get(key)
        if dec is None:
            text = key[1].decode("utf-8", errors="replace")
            # Known layouts decode without the generic decoder: the Robotiq message with ROS 1
            # field names (which ROS 2 parsers refuse), and the three streams that make most of
            # a log's messages or bytes (XELA at 100 Hz, WrenchStamped at 100 Hz, Image).
            made = (
                M.robotiq_ft_decoder(text)
                or M.xela_stream_decoder(text)
                or M.wrench_stamped_decoder(text)
                or M.image_decoder(text)
            )
            if made is None:
                # mcap-ros2-support caches decoders by schema id, which is only unique within
                # one file: give each distinct schema an id of its own
                unique = Schema(
                    id=len(self._cache) + 1, name=key[0], encoding="ros2msg", data=key[1]
                )
                try:
                    # its parser prints the failing line before raising; the error says it
                    with contextlib.redirect_stderr(io.StringIO()):
                        generic = self._factory.decoder_for("cdr", unique)
                except Exception as e:  # the vendored ROS IDL parser raises types of its own
                    raise VtDataError(
                        f"topic {channel.topic}: schema {schema.name} cannot be parsed ({e})"
                    ) from None
                assert generic is not None

                def made(data: bytes | memoryview, generic: Any = generic) -> Any:
                    return generic(bytes(data))

            assert made is not None
            dec = self._cache[key] = made
        return dec


# log time, sequence, channel id, payload, offset of its chunk (-1: not to be read again), and
# the payload's offset in the chunk's data
Item = tuple[int, int, int, memoryview, int, int]


class ReorderWindow:
    """Messages in log-time order, sorted within a window of ``slack_ns``: a message is passed
    on once one ``slack_ns`` newer has arrived. A message older than one already passed on goes
    to ``on_late(message, newest log time)`` instead (which may raise).

    Works a chunk at a time: a batch with no message that late is merged by one sort (the
    common case, in order or nearly so); otherwise message by message through a heap, which
    gives the same order and the same late messages.
    """

    def __init__(self, slack_ns: int, on_late: Callable[[Item, int], None]) -> None:
        self.slack = slack_ns
        self.on_late = on_late
        self.held: list[Item] = []  # sorted (a sorted list is also a heap)
        self.newest = -(2**63)
        self.released = -(2**63)

    def push(self, batch: list[Item]) -> list[Item]:
        """Add a batch (in file order); returns the messages that can be passed on."""
        if not batch:
            return []
        slack = self.slack
        newest = self.newest
        in_window = batch[0][0] >= self.released
        for item in batch:
            t = item[0]
            if t < newest - slack or t < self.released:
                in_window = False
                break
            if t > newest:
                newest = t
        held = self.held
        if in_window:
            held.extend(batch)
            held.sort()
            self.newest = newest
            cut = bisect.bisect_left(held, newest - slack, key=lambda x: x[0])
            out = held[:cut]
            del held[:cut]
        else:
            out = []
            for item in batch:
                t = item[0]
                if t < self.released:
                    self.on_late(item, self.newest)
                    continue
                if t > self.newest:
                    self.newest = t
                heapq.heappush(held, item)
                while held[0][0] < self.newest - slack:
                    out.append(heapq.heappop(held))
                    self.released = out[-1][0]
            held.sort()
        if out:
            self.released = max(self.released, out[-1][0])
        return out

    def flush(self) -> list[Item]:
        out = sorted(self.held)
        self.held = []
        return out


class NeedsMerge(Exception):
    """A file read in file order turned out to be out of log-time order beyond the slack."""


def chunks_overlap(summary: Summary) -> bool:
    """Whether any two chunks of a file cover overlapping log-time ranges."""
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)
    return any(b.message_start_time < a.message_end_time for a, b in itertools.pairwise(chunks))


@dataclass
class StreamPass:
    """One pass over the log files, feeding the aligner.

    Each file is read in one of three ways. Chunks that overlap in time: the reader merges by
    log time (a heap operation per message). Chunks that follow each other: file order,
    re-sorted within a window of ``REORDER_SLACK_S`` (several times cheaper); a message older
    than one already passed on means the file is not in order after all, and the whole
    conversion restarts with ``merge_all``. No chunk index: file order in the same window
    (sorting it whole would hold it in memory), later messages are bad records.
    """

    cfg: AlignSettings
    aligner: Aligner
    decoders: Decoders
    found: dict[str, str]
    schemas_used: dict[str, str]
    progress: Progress | None
    total: int
    planned: bool  # progress counts messages (else bytes)
    merge_all: bool
    pool: Executor | None = None  # worker threads (--jobs N: N - 1 of them), or None
    rereader: ChunkRereader = field(default_factory=ChunkRereader)
    check_every_chunk: bool = False  # else chunk CRCs wait for a failed data-section CRC
    _deferred: bool = False  # some file's chunk CRCs were left to its data-section CRC
    n_messages: int = 0
    done_bytes: int = 0
    _seen: int = -(2**63)  # newest log time read so far, in file order
    _open_gap: Gap | None = None  # a damaged chunk's gap, open until the next message
    _file_found: dict[str, str] = field(default_factory=dict)
    _seq: int = 0  # messages read, for a stable order among equal log times

    def __post_init__(self) -> None:
        if self.pool is not None:
            self.aligner.prefetch = self._prefetch

    def _prefetch(self, frame: Frame) -> None:
        """Start cropping and resizing the frame a trial will take in a worker thread (OpenCV
        releases the GIL) while this one reads on. Its message is found here (the rereader
        belongs to this thread); a frame that cannot be read is left to the trial to report."""
        lazy = frame.lazy
        if self.pool is None or lazy is None or frame.small is not None:
            return
        if frame.pending is not None or frame.error is not None or lazy.value is not None:
            return
        try:
            msg = lazy.decode(lazy.data)
        except (ValueError, AttributeError, TypeError, IndexError, struct.error):
            return
        frame.pending = self.pool.submit(sample_frame, msg, lazy.convert, self.cfg)

    def run(self, plans: list[FilePlan]) -> None:
        try:
            for plan in plans:
                self._stream(plan)
                self.done_bytes += plan.file.path.stat().st_size
            self.aligner.finish()
        except VtDataError as e:
            if self._deferred:  # maybe a damaged chunk read as if whole: find out first
                raise ChunksUnchecked(str(e)) from None
            raise
        finally:
            self.rereader.close()
        if self.progress is not None:
            self.progress(self.total, self.total)

    def _bad_chunk(self, mf: McapFile, item: BadChunk, merged: bool) -> None:
        """A damaged chunk is a bad record; with ``skip_bad`` its time range becomes a gap in
        the aligner, and the trials that needed messages from it are skipped."""
        where = f"{mf.path}: chunk at offset {item.offset}"
        lost = "; the records after it cannot be followed" if item.rest_lost else ""
        self.aligner.bad.reject(f"{where}: {item.reason}{lost}")
        if merged and item.start_time is not None and item.end_time is not None:
            self.aligner.add_gap(item.start_time, item.end_time, where)
        else:  # file order: from the newest message before it to the next one after
            self._open_gap = self.aligner.add_gap(self._seen - self.cfg.reorder_ns, None, where)

    def _kind(self, mf: McapFile, cid: int) -> str | None:
        channel = mf.channels[cid]
        kind = kind_of(channel.topic, self.cfg.layout, self._file_found)
        if kind == "tactile" and self.cfg.calibration is None:
            return None  # --no-tactile: the topic is not read at all
        if kind is not None:
            self._file_found.setdefault(kind, channel.topic)
            self.found.setdefault(kind, channel.topic)
            schema = mf.schemas.get(channel.schema_id)
            self.schemas_used.setdefault(kind, schema.name if schema else channel.message_encoding)
        return kind

    def _wanted(self, mf: McapFile, batch: Batch, kinds: dict[int, str | None]) -> list[Item]:
        """The batch's messages on wanted channels as :data:`Item`; closes an open gap and
        tracks the newest time read."""
        slack = self.cfg.reorder_ns
        times = batch.log_times
        if self._open_gap is not None:
            for t in times:
                if t + slack >= self._open_gap.lo:
                    self._open_gap.hi = t + slack
                    self._open_gap = None
                    break
        newest = max(times)
        if newest > self._seen:
            self._seen = newest
        out = []
        seq = self._seq
        chunk = batch.offset if batch.chunked else -1
        starts = batch.starts if batch.chunked else [0] * len(times)
        for cid, t, data, start in zip(batch.channel_ids, times, batch.data, starts, strict=True):
            kind = kinds.get(cid, "")
            if kind == "":
                kind = kinds[cid] = self._kind(mf, cid)
            if kind is not None:
                out.append((t, seq, cid, data, chunk, start))
                seq += 1
        self._seq = seq
        return out

    def _stream(self, plan: FilePlan) -> None:
        """Feed one file's wanted messages to the aligner, in log-time order."""
        cfg = self.cfg
        path = plan.file.path
        if plan.summary_damage is not None:
            self.aligner.bad.reject(f"{plan.summary_damage}: read without it")
        self._file_found = {}
        kinds: dict[int, str | None] = {}
        handlers: dict[int, Handler] = {}
        first = True
        n = 0
        slack = cfg.reorder_ns

        def release(items: list[Item]) -> None:
            nonlocal first, n
            for t, _, cid, data, chunk, start in items:
                if first:
                    first = False
                    if self.aligner.now > t:  # an earlier recording: a break in time
                        self.aligner.reset()
                handler = handlers.get(cid)
                if handler is None:
                    channel = mf.channels[cid]
                    handler = handlers[cid] = make_handler(
                        self.aligner,
                        self.decoders,
                        kinds[cid] or "",
                        mf.schemas.get(channel.schema_id),
                        channel,
                        f"{path}: {channel.topic}",
                        cfg,
                        self.pool,
                        self.rereader,
                        path,
                    )
                handler(t, data, chunk, start)
                n += 1
                if self.progress is not None and n % 256 == 0:
                    done = self.n_messages + n if self.planned else self.done_bytes + f.tell()
                    self.progress(min(self.total, done), self.total)

        with open(path, "rb") as f:
            try:
                mf = McapFile(
                    path, f, drop_bad_summary=True, check_every_chunk=self.check_every_chunk
                )
                self._deferred = self._deferred or mf.defer_chunk_crcs
                if plan.summary_damage is not None:
                    mf.summary = None
                summary = mf.summary
                indexed = summary is not None and bool(summary.chunk_indexes)
                merged = (
                    summary is not None and indexed and (self.merge_all or chunks_overlap(summary))
                )

                def late(item: Item, newest: int) -> None:
                    topic = mf.channels[item[2]].topic
                    if indexed:  # the chunks follow in time but their messages do not: merge
                        raise NeedsMerge(f"{path}: {topic}")
                    t = item[0]
                    self.aligner.bad.reject(
                        f"{path}: {topic} at log time {t}: logged"
                        f" {(newest - t) / NS:.3f} s after newer messages (out of order by"
                        f" more than {REORDER_SLACK_S} s)"
                    )

                window = ReorderWindow(slack, late)
                for item in mf.merged() if merged else mf.file_order(self.pool):
                    if isinstance(item, BadChunk):
                        self._bad_chunk(mf, item, merged)
                        continue
                    if item.chunked:  # a frame a trial takes is then seldom read again
                        self.rereader.keep(path, item.offset, item.records)
                    wanted = self._wanted(mf, item, kinds)
                    release(wanted if merged else window.push(wanted))
                release(window.flush())
                if mf.outside_damage is not None:
                    self.aligner.bad.reject(mf.outside_damage)
                if mf.data_crc == "absent" and not mf.chunk_crcs_all:
                    log.warning("%s carries no CRCs: damage in it cannot be detected", path)
            except (VtDataError, NeedsMerge, ChunksUnchecked):
                raise
            except (McapError, struct.error, EOFError, ValueError) as e:
                raise VtDataError(f"{path}: corrupt or truncated MCAP data ({e})") from None
        self.n_messages += n
