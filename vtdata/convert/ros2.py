"""ROS 2 robot logs in MCAP (DESIGN section 4): writing them from a dataset, converting them.

Topics (defaults; ``--topics MAP.toml`` overrides, see :class:`LogLayout`):

=============================  =============================================  =================
``/camera/color/image_raw``    ``sensor_msgs/msg/Image`` (rgb8, bgr8, mono8)  RealSense D435
 or ``.../compressed``         or ``CompressedImage`` (jpeg, png)
``/robotiq_ft_wrench``         ``geometry_msgs/msg/WrenchStamped`` or          Robotiq FT 300
                               ``robotiq_ft_sensor/msg/ft_sensor``            100 Hz
``/xServTopic``                ``xela_server_ros2/msg/SensStream``             XELA XR1944
``/vt/exploration``            JSON channel or ``std_msgs/msg/String``         one per trial
=============================  =============================================  =================

**Conversion.** :func:`convert_mcap` streams through one file, a folder of files, or a rosbag2
folder in log-time order and keeps, per stream, only the messages of the last ``history_s``
seconds (and those still needed by trials whose end it has not reached), so memory does not grow
with the log. Each exploration event becomes one sample:

* image: the last camera frame before ``t_contact`` (at most ``max_image_age_s`` older),
  cropped to a square (the centred one unless the layout names a crop), resized to
  ``image_size`` with area interpolation; the event's point is mapped with it;
* ``ft`` = wrench nearest ``t_mid`` − mean wrench over ``[t_contact − pre_contact_s,
  t_contact)``;
* ``tactile[k]`` = (counts nearest ``t_contact``, ``t_mid``, ``t_end`` − mean pre-contact counts)
  / counts per newton (:mod:`vtdata.convert.calibration`).

"Nearest" means within ``tolerance_s`` of the event time. A trial with missing data, times out
of order, or a point outside the crop is a bad record: an error, or a counted skip with
``skip_bad``.

:func:`write_mcap_logs` (in :mod:`vtdata.convert.ros2_writer`) writes such logs from a dataset.
"""

from __future__ import annotations

import bisect
import contextlib
import heapq
import io
import itertools
import logging
import math
import os
import struct
import time
from collections import deque
from collections.abc import Callable, Mapping
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Schema
from mcap.summary import Summary
from mcap_ros2.decoder import DecoderFactory

from vtdata import __version__
from vtdata import schema as S
from vtdata.convert import ros2_messages as M
from vtdata.convert.calibration import XelaCalibration, load_calibration
from vtdata.convert.report import BadRecords, ConvertReport, write_and_report
from vtdata.convert.ros2_align import (
    Aligner,
    AlignSettings,
    Frame,
    Gap,
    Lazy,
    crop_resize,
    parse_event,
)
from vtdata.convert.ros2_layout import (
    CAMERA_TOPIC,
    COMPRESSED_CAMERA_TOPIC,
    EVENTS_TOPIC,
    FT_TOPIC,
    HISTORY_S,
    MAX_IMAGE_AGE_S,
    NS,
    PRE_CONTACT_S,
    REORDER_SLACK_S,
    TACTILE_TOPIC,
    TOLERANCE_S,
    LogLayout,
    centred_square,
)
from vtdata.convert.ros2_reader import BadChunk, Batch, ChunkRereader, McapFile
from vtdata.convert.ros2_writer import write_mcap_logs
from vtdata.convert.samples import SampleCollector
from vtdata.errors import VtDataError
from vtdata.store import file_sha256

__all__ = [
    "CAMERA_TOPIC",
    "COMPRESSED_CAMERA_TOPIC",
    "EVENTS_TOPIC",
    "FT_TOPIC",
    "TACTILE_TOPIC",
    "LogLayout",
    "convert_mcap",
    "write_mcap_logs",
]

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]
MCAP_MAGIC = b"\x89MCAP0\r\n"


def _kind_of(topic: str, layout: LogLayout, file_found: Mapping[str, str]) -> str | None:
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
_IMAGES_IN_FLIGHT = 4  # camera frames queued for the worker threads at most


def _handler(
    aligner: Aligner,
    decoders: _Decoders,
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
                rgb = M.image_rgb(decode(payload))
            except (ValueError, AttributeError, TypeError, IndexError, struct.error) as e:
                return Frame(width=0, height=0, error=str(e))
            h, w = rgb.shape[:2]
            crop = cfg.layout.crop or centred_square(w, h)
            try:
                return Frame(width=w, height=h, small=crop_resize(rgb, crop, cfg.image_size))
            except ValueError as e:
                return Frame(width=w, height=h, error=str(e))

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
                while len(in_flight) > _IMAGES_IN_FLIGHT:  # each holds a full-size frame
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
# Inputs


@dataclass(frozen=True)
class _LogFile:
    path: Path
    name: str  # as recorded in the provenance, relative to the input


def _log_files(path: Path) -> tuple[list[_LogFile], list[_LogFile]]:
    """The MCAP files to read, in order, and any other input files (rosbag2 metadata)."""
    if path.is_file():
        if path.name == "metadata.yaml":
            return _log_files(path.parent)
        return [_LogFile(path, path.name)], []
    if not path.is_dir():
        raise VtDataError(f"{path}: no such file or folder: expected an .mcap file or a folder")
    meta = path / "metadata.yaml"
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text(encoding="utf-8"))
            bag = info["rosbag2_bagfile_information"]
            storage = bag.get("storage_identifier", "")
            rel = list(bag.get("relative_file_paths") or [])
        except (yaml.YAMLError, KeyError, TypeError, AttributeError, UnicodeDecodeError) as e:
            raise VtDataError(f"{meta}: not a rosbag2 metadata file ({e})") from None
        if storage != "mcap":
            raise VtDataError(
                f"{meta}: storage_identifier is {storage!r}, expected 'mcap': convert the bag"
                " with `ros2 bag convert` to MCAP storage first"
            )
        files = []
        for r in rel:
            p = path / str(r)
            if not p.is_file():
                raise VtDataError(f"{meta}: lists {r}, which is not in {path}")
            files.append(_LogFile(p, str(r)))
        if not files:
            raise VtDataError(f"{meta}: lists no files")
        return files, [_LogFile(meta, "metadata.yaml")]
    files = [_LogFile(p, p.name) for p in sorted(path.glob("*.mcap"))]
    if not files:
        raise VtDataError(f"{path}: holds no .mcap files (and no rosbag2 metadata.yaml)")
    return files, []


def _check_complete(path: Path) -> None:
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
        f.seek(max(0, size - len(MCAP_MAGIC)))
        tail = f.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        raise VtDataError(f"{path}: not an MCAP file (no MCAP magic at the start)")
    if size < 2 * len(MCAP_MAGIC) + 8 or tail != MCAP_MAGIC:
        raise VtDataError(
            f"{path}: truncated MCAP file (no footer at the end, the recording was cut off):"
            " repair it with `mcap recover` and convert the repaired file"
        )


@dataclass
class _Channels:
    """What each wanted stream is called in one file."""

    by_id: dict[int, str] = field(default_factory=dict)  # channel id -> kind
    found: dict[str, str] = field(default_factory=dict)  # kind -> topic


def _select_channels(channels: Mapping[int, Channel], layout: LogLayout) -> _Channels:
    topics = {c.topic for c in channels.values()}
    image = next((t for t in layout.image if t in topics), None)
    wanted = {"image": image, "ft": layout.ft, "tactile": layout.tactile, "events": layout.events}
    sel = _Channels()
    for cid, ch in channels.items():
        for kind, topic in wanted.items():
            if topic is not None and ch.topic == topic:
                sel.by_id[cid] = kind
                sel.found[kind] = topic
    return sel


# log time, sequence, channel id, payload, offset of its chunk (-1: not to be read again), and
# the payload's offset in the chunk's data
_Item = tuple[int, int, int, memoryview, int, int]


class _Window:
    """Messages in log-time order, sorted within a window of ``slack_ns``: a message is passed
    on once one ``slack_ns`` newer has arrived. A message older than one already passed on goes
    to ``on_late(message, newest log time)`` instead (which may raise).

    Works a chunk at a time: a batch with no message that late is merged by one sort (the
    common case, in order or nearly so); otherwise message by message through a heap, which
    gives the same order and the same late messages.
    """

    def __init__(self, slack_ns: int, on_late: Callable[[_Item, int], None]) -> None:
        self.slack = slack_ns
        self.on_late = on_late
        self.held: list[_Item] = []  # sorted (a sorted list is also a heap)
        self.newest = -(2**63)
        self.released = -(2**63)

    def push(self, batch: list[_Item]) -> list[_Item]:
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

    def flush(self) -> list[_Item]:
        out = sorted(self.held)
        self.held = []
        return out


def _missing_topics(found: Mapping[str, str], layout: LogLayout, no_tactile: bool) -> list[str]:
    missing = []
    if "image" not in found:
        missing.append(" or ".join(layout.image) + " (camera)")
    if "ft" not in found:
        missing.append(f"{layout.ft} (force/torque)")
    if "tactile" not in found and not no_tactile:
        missing.append(f"{layout.tactile} (tactile; pass --no-tactile to convert without it)")
    if "events" not in found:
        missing.append(f"{layout.events} (exploration events)")
    return missing


class _Decoders:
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
                except (McapError, ValueError, KeyError, IndexError, NameError, TypeError) as e:
                    raise VtDataError(
                        f"topic {channel.topic}: schema {schema.name} cannot be parsed ({e})"
                    ) from None
                assert generic is not None

                def made(data: bytes | memoryview, generic: Any = generic) -> Any:
                    return generic(bytes(data))

            assert made is not None
            dec = self._cache[key] = made
        return dec


@dataclass(frozen=True)
class _FilePlan:
    """What a file's summary says: the wanted channels, their message count and start time.
    ``n_messages`` is None when the file has no summary statistics. ``summary_damage`` says why
    a damaged summary was set aside (``skip_bad`` only)."""

    file: _LogFile
    summary: Summary | None
    found: dict[str, str]
    schemas: dict[str, str]
    n_messages: int | None
    start_time: int
    summary_damage: str | None = None


def _plan_file(lf: _LogFile, layout: LogLayout, skip_bad: bool) -> _FilePlan:
    with open(lf.path, "rb") as f:
        mf = McapFile(lf.path, f, drop_bad_summary=True)
    if mf.summary_damage is not None and not skip_bad:
        raise VtDataError(
            f"{mf.summary_damage}: the file is damaged (or pass --skip-bad to read it without"
            " its summary)"
        )
    summary = mf.summary
    damage = mf.summary_damage
    if summary is None:
        return _FilePlan(lf, None, {}, {}, None, 0, damage)
    sel = _select_channels(summary.channels, layout)
    schemas: dict[str, str] = {}
    for cid, kind in sel.by_id.items():
        ch = summary.channels[cid]
        schema = summary.schemas.get(ch.schema_id)
        schemas.setdefault(kind, schema.name if schema else ch.message_encoding)
    stats = summary.statistics
    if stats is None:
        return _FilePlan(lf, summary, sel.found, schemas, None, 0)
    n = sum(stats.channel_message_counts.get(cid, 0) for cid in sel.by_id)
    return _FilePlan(lf, summary, sel.found, schemas, n, stats.message_start_time)


def _require_topics(
    path: Path, found: Mapping[str, str], layout: LogLayout, no_tactile: bool
) -> None:
    missing = _missing_topics(found, layout, no_tactile)
    if missing:
        raise VtDataError(
            f"{path}: the log has no {'; no '.join(missing)}: name the topics with --topics"
            " MAP.toml"
        )


class _NeedsMerge(Exception):
    """A file read in file order turned out to be out of log-time order beyond the slack."""


def _chunks_overlap(summary: Summary) -> bool:
    """Whether any two chunks of a file cover overlapping log-time ranges."""
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)
    return any(b.message_start_time < a.message_end_time for a, b in itertools.pairwise(chunks))


@dataclass
class _Pass:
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
    decoders: _Decoders
    found: dict[str, str]
    schemas_used: dict[str, str]
    progress: Progress | None
    total: int
    planned: bool  # progress counts messages (else bytes)
    merge_all: bool
    pool: Executor | None = None  # worker threads (--jobs N: N - 1 of them), or None
    rereader: ChunkRereader = field(default_factory=ChunkRereader)
    n_messages: int = 0
    done_bytes: int = 0
    _seen: int = -(2**63)  # newest log time read so far, in file order
    _open_gap: Gap | None = None  # a damaged chunk's gap, open until the next message
    _file_found: dict[str, str] = field(default_factory=dict)
    _seq: int = 0  # messages read, for a stable order among equal log times

    def run(self, plans: list[_FilePlan]) -> None:
        try:
            for plan in plans:
                self._stream(plan)
                self.done_bytes += plan.file.path.stat().st_size
            self.aligner.finish()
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
        kind = _kind_of(channel.topic, self.cfg.layout, self._file_found)
        if kind == "tactile" and self.cfg.calibration is None:
            return None  # --no-tactile: the topic is not read at all
        if kind is not None:
            self._file_found.setdefault(kind, channel.topic)
            self.found.setdefault(kind, channel.topic)
            schema = mf.schemas.get(channel.schema_id)
            self.schemas_used.setdefault(kind, schema.name if schema else channel.message_encoding)
        return kind

    def _wanted(self, mf: McapFile, batch: Batch, kinds: dict[int, str | None]) -> list[_Item]:
        """The batch's messages on wanted channels as :data:`_Item`; closes an open gap and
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

    def _stream(self, plan: _FilePlan) -> None:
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

        def release(items: list[_Item]) -> None:
            nonlocal first, n
            for t, _, cid, data, chunk, start in items:
                if first:
                    first = False
                    if self.aligner.now > t:  # an earlier recording: a break in time
                        self.aligner.reset()
                handler = handlers.get(cid)
                if handler is None:
                    channel = mf.channels[cid]
                    handler = handlers[cid] = _handler(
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
                mf = McapFile(path, f, drop_bad_summary=True)
                if plan.summary_damage is not None:
                    mf.summary = None
                summary = mf.summary
                indexed = summary is not None and bool(summary.chunk_indexes)
                merged = (
                    summary is not None and indexed and (self.merge_all or _chunks_overlap(summary))
                )

                def late(item: _Item, newest: int) -> None:
                    topic = mf.channels[item[2]].topic
                    if indexed:  # the chunks follow in time but their messages do not: merge
                        raise _NeedsMerge(f"{path}: {topic}")
                    t = item[0]
                    self.aligner.bad.reject(
                        f"{path}: {topic} at log time {t}: logged"
                        f" {(newest - t) / NS:.3f} s after newer messages (out of order by"
                        f" more than {REORDER_SLACK_S} s)"
                    )

                window = _Window(slack, late)
                for item in mf.merged() if merged else mf.file_order(self.pool):
                    if isinstance(item, BadChunk):
                        self._bad_chunk(mf, item, merged)
                        continue
                    wanted = self._wanted(mf, item, kinds)
                    release(wanted if merged else window.push(wanted))
                release(window.flush())
                if mf.outside_damage is not None:
                    self.aligner.bad.reject(mf.outside_damage)
                if mf.data_crc == "absent" and not mf.chunk_crcs_all:
                    log.warning("%s carries no CRCs: damage in it cannot be detected", path)
            except (VtDataError, _NeedsMerge):
                raise
            except (McapError, struct.error, EOFError, ValueError) as e:
                raise VtDataError(f"{path}: corrupt or truncated MCAP data ({e})") from None
        self.n_messages += n


def convert_mcap(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    topics: LogLayout | None = None,
    calibration: XelaCalibration | str | os.PathLike[str] | None = None,
    no_tactile: bool = False,
    skip_bad: bool = False,
    image_size: int = S.IMAGE_SIZE,
    tolerance_s: float = TOLERANCE_S,
    progress: Progress | None = None,
    *,
    name: str | None = None,
    pre_contact_s: float = PRE_CONTACT_S,
    history_s: float = HISTORY_S,
    max_image_age_s: float = MAX_IMAGE_AGE_S,
    jobs: int = 1,
) -> ConvertReport:
    """Convert ROS 2 MCAP logs (a file, a folder of files, or a rosbag2 folder) to a vt dataset
    at ``out`` (written atomically, ``source="mcap"``).

    One sample per exploration event, sliced as the module docstring says. ``calibration`` is a
    :class:`XelaCalibration` or a JSON path (default: the packaged nominal one); ``no_tactile``
    converts logs without the tactile topic, writing NaN. ``progress(done, total)`` counts
    messages, planned from each file's summary (bytes when a file has no statistics).
    Provenance holds the arguments, the calibration, the topics and schemas used, and the
    sha256 of every input file. ``jobs`` > 1 runs ``jobs - 1`` worker threads beside the reader
    (decompression and CRCs of the next chunks, resizing camera frames, hashing the inputs):
    the result is the same for every ``jobs``.
    """
    t_start = time.perf_counter()
    path = Path(path)
    out = Path(out)
    layout = topics or LogLayout()
    for label, v in (
        ("tolerance_s", tolerance_s),
        ("pre_contact_s", pre_contact_s),
        ("history_s", history_s),
        ("max_image_age_s", max_image_age_s),
    ):
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise VtDataError(f"{label} is {v!r}, expected a positive number of seconds")
    if image_size < 1:
        raise VtDataError(f"image_size is {image_size}, expected a positive number of pixels")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise VtDataError(f"jobs is {jobs!r}, expected a whole number >= 1")
    with contextlib.ExitStack() as stack:
        pool = None if jobs == 1 else stack.enter_context(ThreadPoolExecutor(jobs - 1))
        return _convert(
            path,
            out,
            layout,
            calibration,
            no_tactile,
            skip_bad,
            image_size,
            progress,
            name,
            (tolerance_s, pre_contact_s, history_s, max_image_age_s),
            pool,
            t_start,
        )


def _convert(
    path: Path,
    out: Path,
    layout: LogLayout,
    calibration: XelaCalibration | str | os.PathLike[str] | None,
    no_tactile: bool,
    skip_bad: bool,
    image_size: int,
    progress: Progress | None,
    name: str | None,
    times_s: tuple[float, float, float, float],
    pool: Executor | None,
    t_start: float,
) -> ConvertReport:
    tolerance_s, pre_contact_s, history_s, max_image_age_s = times_s
    calib: XelaCalibration | None = None
    calib_sha: str | None = None
    if not no_tactile:
        if isinstance(calibration, XelaCalibration):
            calib = calibration
        else:
            calib = load_calibration(calibration)
            if calibration is not None:
                calib_sha = file_sha256(calibration)
    files, extra = _log_files(path)
    for lf in files:
        _check_complete(lf.path)
    hashing = {
        lf.name: (pool.submit(file_sha256, lf.path) if pool is not None else None)
        for lf in files + extra
    }
    cfg = AlignSettings(
        layout=layout,
        calibration=calib,
        image_size=image_size,
        tolerance_ns=round(tolerance_s * NS),
        pre_contact_ns=round(pre_contact_s * NS),
        history_ns=round(history_s * NS),
        max_image_age_ns=round(max_image_age_s * NS),
        reorder_ns=round(REORDER_SLACK_S * NS),
    )
    plans = [_plan_file(lf, layout, skip_bad) for lf in files]
    planned = all(p.n_messages is not None for p in plans)
    found: dict[str, str] = {}
    schemas: dict[str, str] = {}
    for plan in plans:  # what the summaries say; the first file naming a stream wins
        for kind, topic in plan.found.items():
            found.setdefault(kind, topic)
        for kind, schema_name in plan.schemas.items():
            schemas.setdefault(kind, schema_name)
    if planned:
        _require_topics(path, found, layout, no_tactile)
        # files in time order (a folder of files need not be named in order)
        plans.sort(key=lambda p: (p.start_time, p.file.name))
        total = sum(p.n_messages or 0 for p in plans)
    else:
        total = sum(p.file.path.stat().st_size for p in plans)

    def one_pass(merge_all: bool) -> tuple[_Pass, BadRecords, SampleCollector]:
        bad = BadRecords(skip_bad)
        collector = SampleCollector(image_size=image_size)
        run = _Pass(
            cfg=cfg,
            aligner=Aligner(cfg, bad, collector),
            decoders=decoders,
            found=dict(found),
            schemas_used=dict(schemas),
            progress=progress,
            total=total,
            planned=planned,
            merge_all=merge_all,
            pool=pool,
        )
        run.run(plans)
        return run, bad, collector

    decoders = _Decoders()
    in_file_order = any(
        p.summary is not None and p.summary.chunk_indexes and not _chunks_overlap(p.summary)
        for p in plans
    )
    try:
        run, bad, collector = one_pass(merge_all=False)
    except _NeedsMerge as e:
        log.info("%s is not in log-time order within its chunks: reading it merged", e)
        run, bad, collector = one_pass(merge_all=True)
    except VtDataError:
        if not in_file_order:
            raise
        # A trial can fail because a message it needed came late in file order, before the
        # late message itself showed the disorder: confirm with the reader's merge (a genuine
        # error comes back the same).
        run, bad, collector = one_pass(merge_all=True)
    aligner, found, schemas_used, n_messages = (
        run.aligner,
        run.found,
        run.schemas_used,
        run.n_messages,
    )
    if not planned:
        _require_topics(path, found, layout, no_tactile)
    if aligner.n_events == 0:
        lost = f" that could be read ({bad.n_skipped} bad records skipped)" if bad.n_skipped else ""
        raise VtDataError(f"{path}: {layout.events} holds no exploration events{lost}")
    if collector.n_samples == 0:
        raise VtDataError(f"{path}: no trial could be converted ({bad.n_skipped} skipped)")

    inputs = {
        lf.name: file_sha256(lf.path) if (h := hashing[lf.name]) is None else h.result()
        for lf in files + extra
    }
    n_bytes = sum(lf.path.stat().st_size for lf in files + extra)
    provenance: dict[str, Any] = {
        "converter": "vt convert mcap",
        "vt_version": __version__,
        "args": {
            "path": str(path),
            "topics": layout.to_dict(),
            "no_tactile": no_tactile,
            "skip_bad": skip_bad,
            "image_size": image_size,
            "tolerance_s": tolerance_s,
            "pre_contact_s": pre_contact_s,
            "history_s": history_s,
            "max_image_age_s": max_image_age_s,
        },
        "calibration": None
        if calib is None
        else {
            "source": calib.source,
            "sha256": calib_sha,
            "counts_per_newton": list(calib.counts_per_newton),
        },
        "topics_used": found,
        "schemas_used": schemas_used,
        "n_events": aligner.n_events,
        "n_messages": n_messages,
    }
    default_name = path.stem if path.is_file() else path.resolve().name
    ds = collector.to_dataset(name or default_name or "mcap", "mcap", provenance)
    return write_and_report(ds, out, bad, inputs, n_bytes, t_start)
