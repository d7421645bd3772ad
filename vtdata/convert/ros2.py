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

**Damaged files.** Every CRC the files carry is checked (:mod:`vtdata.convert.ros2_reader`): the
summary's on open, the data section's as it is read and, where that one is absent or fails,
each chunk's. A damaged chunk is a bad record naming the file and the chunk's offset; with
``skip_bad`` the trials that needed any of its messages are skipped too (a sample is never built
from what is left), and the trials whose events it held are lost with it.

:func:`write_mcap_logs` (in :mod:`vtdata.convert.ros2_writer`) writes such logs from a dataset.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
from collections.abc import Mapping
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.records import Channel

from vtdata import __version__
from vtdata import schema as S
from vtdata.convert.calibration import XelaCalibration, load_calibration
from vtdata.convert.report import BadRecords, ConvertReport, write_and_report
from vtdata.convert.ros2_align import (
    Aligner,
    AlignSettings,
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
)
from vtdata.convert.ros2_reader import ChunksUnchecked, McapFile
from vtdata.convert.ros2_stream import (
    Decoders,
    FilePlan,
    LogFile,
    NeedsMerge,
    Progress,
    StreamPass,
    chunks_overlap,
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

MCAP_MAGIC = b"\x89MCAP0\r\n"


# --------------------------------------------------------------------------------------------
# Inputs


def _log_files(path: Path) -> tuple[list[LogFile], list[LogFile]]:
    """The MCAP files to read, in order, and any other input files (rosbag2 metadata)."""
    if path.is_file():
        if path.name == "metadata.yaml":
            return _log_files(path.parent)
        return [LogFile(path, path.name)], []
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
            files.append(LogFile(p, str(r)))
        if not files:
            raise VtDataError(f"{meta}: lists no files")
        return files, [LogFile(meta, "metadata.yaml")]
    files = [LogFile(p, p.name) for p in sorted(path.glob("*.mcap"))]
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


def _plan_file(lf: LogFile, layout: LogLayout, skip_bad: bool) -> FilePlan:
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
        return FilePlan(lf, None, {}, {}, None, 0, damage)
    sel = _select_channels(summary.channels, layout)
    schemas: dict[str, str] = {}
    for cid, kind in sel.by_id.items():
        ch = summary.channels[cid]
        schema = summary.schemas.get(ch.schema_id)
        schemas.setdefault(kind, schema.name if schema else ch.message_encoding)
    stats = summary.statistics
    if stats is None:
        return FilePlan(lf, summary, sel.found, schemas, None, 0)
    n = sum(stats.channel_message_counts.get(cid, 0) for cid in sel.by_id)
    return FilePlan(lf, summary, sel.found, schemas, n, stats.message_start_time)


def _require_topics(
    path: Path, found: Mapping[str, str], layout: LogLayout, no_tactile: bool
) -> None:
    missing = _missing_topics(found, layout, no_tactile)
    if missing:
        raise VtDataError(
            f"{path}: the log has no {'; no '.join(missing)}: name the topics with --topics"
            " MAP.toml"
        )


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
    (decompressing and checking the next chunks, hashing the inputs, cropping and resizing the
    camera frames the trials take): the result is the same for every ``jobs``.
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

    def one_pass(merge_all: bool) -> tuple[StreamPass, BadRecords, SampleCollector]:
        try:
            return attempt(merge_all, check_every_chunk=False)
        except ChunksUnchecked as e:  # damage somewhere: find which chunks, trial by trial
            log.info("%s: reading again with every chunk's CRC checked", e)
            return attempt(merge_all, check_every_chunk=True)

    def attempt(
        merge_all: bool, check_every_chunk: bool
    ) -> tuple[StreamPass, BadRecords, SampleCollector]:
        bad = BadRecords(skip_bad)
        collector = SampleCollector(image_size=image_size)
        run = StreamPass(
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
            check_every_chunk=check_every_chunk,
        )
        run.run(plans)
        return run, bad, collector

    decoders = Decoders()
    in_file_order = any(
        p.summary is not None and p.summary.chunk_indexes and not chunks_overlap(p.summary)
        for p in plans
    )
    try:
        run, bad, collector = one_pass(merge_all=False)
    except NeedsMerge as e:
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
