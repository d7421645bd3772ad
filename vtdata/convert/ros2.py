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

import contextlib
import heapq
import io
import itertools
import logging
import math
import os
import struct
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Channel, Message, Schema
from mcap.summary import Summary
from mcap_ros2.decoder import DecoderFactory

from vtdata import __version__
from vtdata import schema as S
from vtdata.convert import ros2_messages as M
from vtdata.convert.calibration import XelaCalibration, load_calibration
from vtdata.convert.imaging import sample_image
from vtdata.convert.report import BadRecords, ConvertReport, write_and_report
from vtdata.convert.ros2_align import Aligner, AlignSettings, Frame, Lazy, parse_event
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
)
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


def _intake(
    aligner: Aligner,
    decoders: _Decoders,
    kind: str,
    schema: Schema | None,
    channel: Channel,
    data: bytes,
    t: int,
    where: str,
    cfg: AlignSettings,
) -> None:
    """Hand one message to the aligner: events parsed now, camera frames cropped and resized
    now (raw frames are large), F/T and tactile messages kept undecoded until needed."""
    if kind == "events":
        try:
            msg = None
            if channel.message_encoding != "json":
                msg = decoders.get(schema, channel)(data)
            payload = M.event_payload(msg, data, channel.message_encoding)
        except (ValueError, AttributeError, TypeError, IndexError, struct.error) as e:
            aligner.bad.reject(f"{where}: {e}")
            return
        parsed = parse_event(payload, where, t)
        if isinstance(parsed, str):
            aligner.bad.reject(parsed)
            return
        aligner.add_event(t, parsed)
        return
    decode = decoders.get(schema, channel)
    type_name = schema.name if schema is not None else ""
    if kind == "image":
        if type_name.endswith("CompressedImage"):
            lazy = Lazy(data, decode, M.compressed_image_rgb)
            aligner.add(kind, t, Frame(width=0, height=0, lazy=lazy), where)
            return
        if not type_name.endswith("/Image"):
            raise VtDataError(
                f"{where}: type {type_name}, expected sensor_msgs/msg/Image or CompressedImage"
            )
        try:
            rgb = M.image_rgb(decode(data))
        except (ValueError, AttributeError, TypeError, IndexError, struct.error) as e:
            aligner.add(kind, t, Frame(width=0, height=0, error=str(e)), where)
            return
        h, w = rgb.shape[:2]
        window = cfg.layout.window(w, h)
        try:
            frame = Frame(width=w, height=h, small=sample_image(rgb, window, cfg.image_size))
        except ValueError as e:
            frame = Frame(width=w, height=h, error=str(e))
        aligner.add(kind, t, frame, where)
        return
    if kind == "ft":
        aligner.add(kind, t, Lazy(data, decode, M.wrench_values), where)
        return
    pos = cfg.layout.tactile_sensor_pos
    aligner.add(kind, t, Lazy(data, decode, lambda m: M.taxel_counts(m, pos)), where)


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


def _reordered(
    messages: Iterator[tuple[Schema | None, Channel, Message]],
    slack_ns: int,
    on_late: Callable[[tuple[Schema | None, Channel, Message], int], None],
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """``messages`` in log-time order, sorted within a window of ``slack_ns``: a message is
    passed on once one ``slack_ns`` newer has arrived. A message older than one already passed
    on goes to ``on_late(message, newest log time)`` instead (which may raise)."""
    heap: list[tuple[int, int, tuple[Schema | None, Channel, Message]]] = []
    newest = -(2**63)
    released = -(2**63)
    for seq, item in enumerate(messages):
        t = item[2].log_time
        if t < released:
            on_late(item, newest)
            continue
        newest = max(newest, t)
        heapq.heappush(heap, (t, seq, item))
        while heap[0][0] < newest - slack_ns:
            released = heap[0][0]
            yield heapq.heappop(heap)[2]
    while heap:
        yield heapq.heappop(heap)[2]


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
        self._cache: dict[tuple[str, bytes], Callable[[bytes], Any]] = {}

    def get(self, schema: Schema | None, channel: Channel) -> Callable[[bytes], Any]:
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
            # Two known layouts decode without the generic decoder: the Robotiq message with
            # ROS 1 field names (which ROS 2 parsers refuse) and the 100 Hz XELA stream.
            made = M.robotiq_ft_decoder(text) or M.xela_stream_decoder(text)
            if made is None:
                # mcap-ros2-support caches decoders by schema id, which is only unique within
                # one file: give each distinct schema an id of its own
                unique = Schema(
                    id=len(self._cache) + 1, name=key[0], encoding="ros2msg", data=key[1]
                )
                try:
                    # its parser prints the failing line before raising; the error says it
                    with contextlib.redirect_stderr(io.StringIO()):
                        made = self._factory.decoder_for("cdr", unique)
                except (McapError, ValueError, KeyError, IndexError, NameError, TypeError) as e:
                    raise VtDataError(
                        f"topic {channel.topic}: schema {schema.name} cannot be parsed ({e})"
                    ) from None
            assert made is not None
            dec = self._cache[key] = made
        return dec


@dataclass(frozen=True)
class _FilePlan:
    """What a file's summary says: the wanted channels, their message count and start time.
    ``n_messages`` is None when the file has no summary statistics."""

    file: _LogFile
    summary: Summary | None
    found: dict[str, str]
    schemas: dict[str, str]
    n_messages: int | None
    start_time: int


def _plan_file(lf: _LogFile, layout: LogLayout) -> _FilePlan:
    with open(lf.path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except (McapError, struct.error, ValueError, EOFError) as e:
            raise VtDataError(f"{lf.path}: corrupt MCAP summary ({e})") from None
    if summary is None:
        return _FilePlan(lf, None, {}, {}, None, 0)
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
    n_messages: int = 0
    done_bytes: int = 0

    def run(self, plans: list[_FilePlan]) -> None:
        for plan in plans:
            self._stream(plan)
            self.done_bytes += plan.file.path.stat().st_size
        self.aligner.finish()
        if self.progress is not None:
            self.progress(self.total, self.total)

    def _ordered(
        self, f: Any, plan: _FilePlan, topics: list[str] | None
    ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        summary = plan.summary
        indexed = summary is not None and bool(summary.chunk_indexes)
        if summary is not None and indexed and (self.merge_all or _chunks_overlap(summary)):
            return make_reader(f).iter_messages(topics=topics, log_time_order=True)
        # File order through the stream reader: it decompresses one chunk at a time. (The
        # seeking reader's file-order mode queues every chunk before the first message, so it
        # would hold the whole file.)
        stream = NonSeekingReader(f).iter_messages(topics=topics, log_time_order=False)

        def late(item: tuple[Schema | None, Channel, Message], newest: int) -> None:
            if indexed:  # the chunks follow in time but their messages do not: merge instead
                raise _NeedsMerge(f"{plan.file.path}: {item[1].topic}")
            t = item[2].log_time
            self.aligner.bad.reject(
                f"{plan.file.path}: {item[1].topic} at log time {t}: logged"
                f" {(newest - t) / NS:.3f} s after newer messages (out of order by more than"
                f" {REORDER_SLACK_S} s)"
            )

        return _reordered(stream, self.cfg.reorder_ns, late)

    def _stream(self, plan: _FilePlan) -> None:
        """Feed one file's wanted messages to the aligner."""
        cfg = self.cfg
        layout = cfg.layout
        path = plan.file.path
        file_found: dict[str, str] = {}
        kinds: dict[int, str | None] = {}
        skip_tactile = cfg.calibration is None  # --no-tactile: the topic is not read at all
        topics = None
        if plan.summary is not None:
            wanted = {t for k, t in plan.found.items() if not (k == "tactile" and skip_tactile)}
            topics = sorted(wanted)
        first = True
        n = 0
        with open(path, "rb") as f:
            try:
                for schema, channel, message in self._ordered(f, plan, topics):
                    if channel.id not in kinds:
                        kind = _kind_of(channel.topic, layout, file_found)
                        kinds[channel.id] = kind
                        if kind is not None:
                            file_found.setdefault(kind, channel.topic)
                            self.found.setdefault(kind, channel.topic)
                            self.schemas_used.setdefault(
                                kind, schema.name if schema else channel.message_encoding
                            )
                    kind = kinds[channel.id]
                    if kind is None or (kind == "tactile" and skip_tactile):
                        continue
                    t = int(message.log_time)
                    if first:
                        first = False
                        if self.aligner.now > t:  # an earlier recording: a break in time
                            self.aligner.reset()
                    where = f"{path}: {channel.topic} at log time {t}"
                    _intake(
                        self.aligner,
                        self.decoders,
                        kind,
                        schema,
                        channel,
                        message.data,
                        t,
                        where,
                        cfg,
                    )
                    n += 1
                    if self.progress is not None and n % 256 == 0:
                        done = self.n_messages + n if self.planned else self.done_bytes + f.tell()
                        self.progress(min(self.total, done), self.total)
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
) -> ConvertReport:
    """Convert ROS 2 MCAP logs (a file, a folder of files, or a rosbag2 folder) to a vt dataset
    at ``out`` (written atomically, ``source="mcap"``).

    One sample per exploration event, sliced as the module docstring says. ``calibration`` is a
    :class:`XelaCalibration` or a JSON path (default: the packaged nominal one); ``no_tactile``
    converts logs without the tactile topic, writing NaN. ``progress(done, total)`` counts
    messages, planned from each file's summary (bytes when a file has no statistics).
    Provenance holds the arguments, the calibration, the topics and schemas used, and the
    sha256 of every input file.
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
    plans = [_plan_file(lf, layout) for lf in files]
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
        raise VtDataError(f"{path}: {layout.events} holds no exploration events")
    if collector.n_samples == 0:
        raise VtDataError(f"{path}: no trial could be converted ({bad.n_skipped} skipped)")

    inputs = {lf.name: file_sha256(lf.path) for lf in files + extra}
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
