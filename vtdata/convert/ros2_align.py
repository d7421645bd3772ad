"""Slicing sensor streams by exploration events while streaming through a log (DESIGN section 4).

:class:`Aligner` receives messages in log-time order (small disorder, up to ``REORDER_SLACK_S``, is
absorbed) and keeps, per stream, only the last ``history_s`` seconds plus what the trials still
waiting for their end will need, so memory does not grow with the log. A trial is sliced once the
log has passed its ``t_end`` (plus tolerance and slack):

* image: the last camera frame before ``t_contact`` (at most ``max_image_age_s`` older), already
  cropped and resized on arrival;
* ``ft`` = wrench nearest ``t_mid`` - mean wrench over ``[t_contact - pre_contact_s, t_contact)``;
* ``tactile[k]`` = (counts nearest ``t_contact``, ``t_mid``, ``t_end`` - mean pre-contact counts)
  / counts per newton.

Missing data, times out of order, a point outside the crop: a bad record (error or counted skip).
"""

from __future__ import annotations

import bisect
import math
import struct
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vtdata import schema as S
from vtdata.convert import ros2_messages as M
from vtdata.convert.calibration import XelaCalibration
from vtdata.convert.imaging import Window, sample_angle, sample_image, sample_points
from vtdata.convert.report import BadRecords
from vtdata.convert.ros2_layout import (
    MAX_TRIAL_S,
    NS,
    REORDER_SLACK_S,
    LogLayout,
)
from vtdata.convert.samples import SampleCollector


@dataclass(frozen=True)
class Event:
    where: str
    trial: int | None
    object_name: str
    config_name: str
    action: int
    point: tuple[float, float]
    angle: float
    outcome: int
    t_contact: int
    t_mid: int
    t_end: int
    logged_at: int


def parse_event(payload: dict[str, Any], where: str, logged_at: int) -> Event | str:
    """Validate an event against DESIGN section 4; a reason string when it is bad."""
    for key in M.EVENT_JSON_SCHEMA["required"]:
        if key not in payload:
            return f"{where}: the event has no {key!r}"
    trial = payload.get("trial")
    if trial is not None and (isinstance(trial, bool) or not isinstance(trial, int)):
        return f"{where}: trial is {trial!r}, expected an integer"
    where = where if trial is None else f"{where} (trial {trial})"
    names = []
    for key in ("object", "config"):
        v = payload[key]
        if not isinstance(v, str) or not v.strip():
            return f"{where}: {key} is {v!r}, expected a name"
        names.append(v.strip())
    action_name = payload["action"]
    if action_name not in S.ACTIONS:
        return f"{where}: action is {action_name!r}, expected one of {', '.join(S.ACTIONS)}"
    action = S.ACTIONS.index(action_name)
    outcomes = S.OUTCOMES[action]
    if payload["outcome"] not in outcomes:
        return (
            f"{where}: outcome is {payload['outcome']!r}, expected one of"
            f" {', '.join(outcomes)} for a {action_name}"
        )
    point = payload["point"]
    if (
        not isinstance(point, list)
        or len(point) != 2
        or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in point)
        or not all(math.isfinite(c) for c in point)
    ):
        return f"{where}: point is {point!r}, expected [x, y] in camera pixels"
    angle = payload["angle"]
    if isinstance(angle, bool) or not isinstance(angle, int | float) or not math.isfinite(angle):
        return f"{where}: angle is {angle!r}, expected a finite number in radians"
    times = []
    for key in ("t_contact", "t_mid", "t_end"):
        v = payload[key]
        if isinstance(v, bool) or not isinstance(v, int):
            return f"{where}: {key} is {v!r}, expected an integer log time in nanoseconds"
        times.append(v)
    tc, tm, te = times
    if tc > tm:
        return f"{where}: times out of order, t_contact {tc} > t_mid {tm}"
    if tm > te:
        return f"{where}: times out of order, t_mid {tm} > t_end {te}"
    if te - tc > MAX_TRIAL_S * NS:
        return f"{where}: the trial lasts {(te - tc) / NS:.1f} s, more than {MAX_TRIAL_S} s"
    return Event(
        where=where,
        trial=trial,
        object_name=names[0],
        config_name=names[1],
        action=action,
        point=(float(point[0]), float(point[1])),
        angle=float(angle),
        outcome=outcomes.index(payload["outcome"]),
        t_contact=tc,
        t_mid=tm,
        t_end=te,
        logged_at=logged_at,
    )


TRIM_EVERY_NS = NS // 4  # buffers are trimmed after this much log time (or a resolved trial)


class _Buffer:
    """Messages of one stream in log-time order, trimmed from the front."""

    def __init__(self) -> None:
        self.times: list[int] = []
        self.items: list[Any] = []
        self.start = 0  # entries before this index are dropped

    def add(self, t: int, item: Any) -> None:
        if not self.times or t >= self.times[-1]:
            self.times.append(t)
            self.items.append(item)
        else:  # slightly late: keep the order
            j = bisect.bisect_right(self.times, t, lo=self.start)
            self.times.insert(j, t)
            self.items.insert(j, item)

    @property
    def last_time(self) -> int | None:
        return self.times[-1] if len(self.times) > self.start else None

    def trim(self, keep_from: int) -> None:
        start = bisect.bisect_left(self.times, keep_from, lo=self.start)
        for j in range(self.start, start):
            self.items[j] = None  # free the message now; the list slot goes at compaction
        self.start = start
        if self.start > 1024 and self.start * 2 > len(self.times):
            del self.times[: self.start]
            del self.items[: self.start]
            self.start = 0

    def last_before(self, t: int, not_before: int) -> int | None:
        j = bisect.bisect_left(self.times, t, lo=self.start) - 1
        return j if j >= self.start and self.times[j] >= not_before else None

    def between(self, a: int, b: int) -> range:
        """Indices of the messages with a <= t < b."""
        return range(
            bisect.bisect_left(self.times, a, lo=self.start),
            bisect.bisect_left(self.times, b, lo=self.start),
        )

    def nearest(self, t: int, tolerance: int) -> int | None:
        j = bisect.bisect_left(self.times, t, lo=self.start)
        best = None
        for c in (j - 1, j):
            if self.start <= c < len(self.times):
                d = abs(self.times[c] - t)
                if d <= tolerance and (best is None or d < abs(self.times[best] - t)):
                    best = c
        return best


@dataclass(slots=True)
class Lazy:
    """A message kept undecoded until a trial needs it."""

    data: bytes
    decode: Callable[[bytes], Any]
    convert: Callable[[Any], np.ndarray]
    value: np.ndarray | None = None
    error: str | None = None

    def get(self) -> np.ndarray:
        if self.value is None and self.error is None:
            try:
                self.value = self.convert(self.decode(self.data))
            except (ValueError, AttributeError, TypeError, IndexError, struct.error) as e:
                self.error = str(e) or type(e).__name__
        if self.error is not None:
            raise ValueError(self.error)
        assert self.value is not None
        return self.value


@dataclass(slots=True)
class Frame:
    """A camera frame: the image, its size, kept at full size only until it is cropped."""

    width: int
    height: int
    small: np.ndarray | None = None  # cropped and resized, uint8 [S, S, 3]
    lazy: Lazy | None = None  # compressed frames are decoded on use
    error: str | None = None
    pending: Future[Frame] | None = None  # being cropped and resized in a worker thread


@dataclass
class Gap:
    """Log times ``[lo, hi]`` (ns) whose messages were lost in a damaged chunk (``hi`` None:
    not known yet, up to the end)."""

    lo: int
    hi: int | None
    where: str


@dataclass(frozen=True)
class AlignSettings:
    layout: LogLayout
    calibration: XelaCalibration | None  # None with no_tactile
    image_size: int
    tolerance_ns: int
    pre_contact_ns: int
    history_ns: int
    max_image_age_ns: int
    reorder_ns: int


@dataclass
class Aligner:
    """Slices the sensor streams by each trial's times while streaming through the log."""

    cfg: AlignSettings
    bad: BadRecords
    collector: SampleCollector
    buffers: dict[str, _Buffer] = field(
        default_factory=lambda: {k: _Buffer() for k in ("image", "ft", "tactile")}
    )
    pending: list[Event] = field(default_factory=list)
    gaps: list[Gap] = field(default_factory=list)
    now: int = -(2**62)
    n_events: int = 0
    # called with the camera frame an event's trial will take, as the event arrives (the
    # reader may start cropping it in a worker thread; the trial checks its frame again)
    prefetch: Callable[[Frame], None] | None = None
    _next_trim: int = -(2**62)
    _wait: int = 0  # tolerance + reorder slack: a trial resolves once the log is this past t_end

    def __post_init__(self) -> None:
        self._wait = self.cfg.tolerance_ns + self.cfg.reorder_ns

    # -- intake

    def add(self, kind: str, t: int, item: Any, where_topic: str) -> None:
        """Add one message of stream ``kind`` at log time ``t``; ``where_topic`` names the file
        and topic for an error."""
        buf = self.buffers[kind]
        times = buf.times
        if len(times) > buf.start and t < times[-1] - self.cfg.reorder_ns:
            self.bad.reject(
                f"{where_topic} at log time {t}: logged after a message"
                f" {(times[-1] - t) / NS:.3f} s newer on the same topic (out of order by more"
                f" than {REORDER_SLACK_S} s)"
            )
            return
        buf.add(t, item)
        if t > self.now:
            self.now = t
        # most messages resolve nothing and trim nothing: skip the call then
        if self.now >= self._next_trim or (
            self.pending and self.pending[0].t_end + self._wait < self.now
        ):
            self._advance(t)

    def add_gap(self, lo: int, hi: int | None, where: str) -> Gap:
        """Messages from ``lo`` to ``hi`` are lost: a trial that needs any of them is a bad
        record (its sample would silently differ)."""
        gap = Gap(lo, hi, where)
        self.gaps.append(gap)
        return gap

    def add_event(self, t: int, event: Event) -> None:
        self.n_events += 1
        bisect.insort(self.pending, event, key=lambda e: e.t_end)
        if self.prefetch is not None:
            cam = self.buffers["image"]
            j = cam.last_before(event.t_contact, event.t_contact - self.cfg.max_image_age_ns)
            if j is not None:
                self.prefetch(cam.items[j])
        self._advance(t)

    def _advance(self, t: int) -> None:
        if t > self.now:
            self.now = t
        wait = self.cfg.tolerance_ns + self.cfg.reorder_ns
        resolved = False
        while self.pending and self.pending[0].t_end + wait < self.now:
            self._resolve(self.pending.pop(0))
            resolved = True
        if not resolved and self.now < self._next_trim:
            return  # trimming a few times per second of log keeps memory flat, and is cheap
        self._next_trim = self.now + TRIM_EVERY_NS
        keep_from = self.now - self.cfg.history_ns
        if self.pending:  # keep what the waiting trials will need
            lookback = max(self.cfg.max_image_age_ns, self.cfg.pre_contact_ns)
            keep_from = min(keep_from, min(e.t_contact for e in self.pending) - lookback)
        for buf in self.buffers.values():
            buf.trim(keep_from)

    def finish(self) -> None:
        """Resolve the trials still waiting (end of the log, or a break in time)."""
        while self.pending:
            self._resolve(self.pending.pop(0))

    def reset(self) -> None:
        """A new, earlier recording starts: resolve what is pending and forget the streams."""
        self.finish()
        for k in self.buffers:
            self.buffers[k] = _Buffer()
        self.gaps = []
        self.now = -(2**62)
        self._next_trim = -(2**62)

    # -- slicing one trial

    def _values(self, kind: str, idx: Sequence[int] | range) -> np.ndarray:
        buf = self.buffers[kind]
        return np.stack([buf.items[j].get() for j in idx])

    def _resolve(self, e: Event) -> None:
        cfg = self.cfg
        # the messages the sample depends on: the sensors' windows, and the time from the
        # camera frame it takes (else the whole image window) to contact, since a lost frame
        # there would have been the last before contact
        cam = self.buffers["image"]
        j = cam.last_before(e.t_contact, e.t_contact - cfg.max_image_age_ns)
        image_from = e.t_contact - cfg.max_image_age_ns if j is None else cam.times[j]
        lo = min(image_from, e.t_contact - max(cfg.pre_contact_ns, cfg.tolerance_ns))
        hi = e.t_end + cfg.tolerance_ns
        for gap in self.gaps:
            if gap.lo <= hi and (gap.hi is None or lo <= gap.hi):
                self.bad.reject(f"{e.where}: needs messages lost in the damaged {gap.where}")
                return
        try:
            sample = self._slice(e)
        except _TrialError as err:
            self.bad.reject(f"{e.where}: {err}")
            return
        owner = self.collector.config_conflict(e.object_name, e.config_name)
        if owner is not None:
            self.bad.reject(
                f"{e.where}: configuration {e.config_name!r} belongs to object {owner!r} in an"
                f" earlier trial, not {e.object_name!r}"
            )
            return
        self.collector.add(**sample)

    def _slice(self, e: Event) -> dict[str, Any]:
        cfg = self.cfg
        topics = cfg.layout
        # image
        cam = self.buffers["image"]
        j = cam.last_before(e.t_contact, e.t_contact - cfg.max_image_age_ns)
        if j is None:
            self._check_kept(e, e.t_contact - cfg.max_image_age_ns)
            raise _TrialError(
                f"no camera frame in the {cfg.max_image_age_ns / NS:g} s before contact"
                f" (t_contact {e.t_contact})"
            )
        self._check_kept(e, cam.times[j])
        frame: Frame = cam.items[j]
        small, window = self._frame_image(frame)
        px, py = e.point
        if not window.contains(px, py):
            cropped = topics.crop is None and topics.fit == "crop"
            raise _TrialError(
                f"point ({px}, {py}) lies outside the camera crop ({window.describe()})"
                + (": --image-fit stretch keeps the whole frame" if cropped else "")
            )
        point = sample_points(np.array([px, py]), window, cfg.image_size)
        angle = float(sample_angle(e.angle, window, cfg.image_size))
        # force/torque
        ft = self._at(e, "ft", [("t_mid", e.t_mid)], topics.ft)[0] - self._pre_contact(
            "ft", e, topics.ft
        )
        # tactile
        if cfg.calibration is None:
            tactile = np.full((S.N_TACTILE_FRAMES, S.TACTILE_DIM), np.nan)
        else:
            times = [("t_contact", e.t_contact), ("t_mid", e.t_mid), ("t_end", e.t_end)]
            baseline = self._pre_contact("tactile", e, topics.tactile)
            counts = self._at(e, "tactile", times, topics.tactile)
            tactile = cfg.calibration.to_newtons(counts, baseline)
        return {
            "image": small,
            "object_name": e.object_name,
            "config_name": e.config_name,
            "action": e.action,
            "point": point,
            "angle": angle,
            "outcome": e.outcome,
            "ft": ft,
            "tactile": tactile,
        }

    def _frame_image(self, frame: Frame) -> tuple[np.ndarray, Window]:
        if frame.pending is not None:
            done = frame.pending.result()
            frame.width, frame.height, frame.small, frame.error = (
                done.width,
                done.height,
                done.small,
                done.error,
            )
            frame.pending = None
        window = self.cfg.layout.window(frame.width, frame.height)
        if frame.small is None:
            if frame.error is None and frame.lazy is not None:
                try:
                    rgb = frame.lazy.get()
                    frame.height, frame.width = rgb.shape[:2]
                    window = self.cfg.layout.window(frame.width, frame.height)
                    frame.small = sample_image(rgb, window, self.cfg.image_size)
                except ValueError as err:
                    frame.error = str(err)
            if frame.error is not None:
                raise _TrialError(f"the camera frame before contact is unusable: {frame.error}")
        assert frame.small is not None
        return frame.small, window

    def _check_kept(self, e: Event, since: int) -> None:
        """Raise when the trial needs messages from ``since`` on, more than ``history_s``
        before its event was logged: the converter keeps only that much (so that memory does
        not grow with the log), whatever else happens to be still in memory."""
        if since < e.logged_at - self.cfg.history_ns:
            raise _TrialError(
                f"the event was logged {(e.logged_at - e.t_contact) / NS:.1f} s after its"
                f" contact, and the messages it needs are older than the"
                f" {self.cfg.history_ns / NS:g} s the converter keeps (raise --history)"
            )

    def _pre_contact(self, kind: str, e: Event, topic: str) -> np.ndarray:
        start = e.t_contact - self.cfg.pre_contact_ns
        self._check_kept(e, start)
        idx = self.buffers[kind].between(start, e.t_contact)
        if len(idx) == 0:
            raise _TrialError(
                f"no message on {topic} in the {self.cfg.pre_contact_ns / NS:g} s before"
                f" contact (t_contact {e.t_contact}), nothing to tare against"
            )
        try:
            return self._values(kind, idx).mean(axis=0)
        except ValueError as err:
            raise _TrialError(f"{topic}: {err}") from None

    def _at(self, e: Event, kind: str, times: Sequence[tuple[str, int]], topic: str) -> np.ndarray:
        """The messages nearest each (name, time), within the tolerance."""
        buf = self.buffers[kind]
        idx = []
        for name, t in times:
            self._check_kept(e, t - self.cfg.tolerance_ns)
            j = buf.nearest(t, self.cfg.tolerance_ns)
            if j is None:
                raise _TrialError(
                    f"no message on {topic} within {self.cfg.tolerance_ns / NS * 1e3:g} ms of"
                    f" {name} {t}"
                )
            idx.append(j)
        try:
            return self._values(kind, idx)
        except ValueError as err:
            raise _TrialError(f"{topic}: {err}") from None


class _TrialError(Exception):
    """Why one trial cannot be converted (becomes a bad record)."""
