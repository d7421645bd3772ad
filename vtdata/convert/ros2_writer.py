"""Writing a dataset as ROS 2 MCAP logs (``vt simulate --mcap``), the way a robot records them.

One trial after the other: the arm waits at its viewpoint (camera at 30 Hz, 640x480 rgb8),
approaches with the sensors at rest, touches at ``t_contact``, reaches ``t_mid`` (grasp: closed
and lifted; push: half way) and ``t_end``, and retreats; F/T (WrenchStamped) and tactile (XELA
SensStream, two sensors, one per finger) stream at 100 Hz throughout; the exploration event is
published on a JSON channel once the outcome is known.

Values are chosen so that :func:`vtdata.convert.ros2.convert_mcap` gives the dataset back: the
wrench nearest ``t_mid`` is the pre-contact baseline plus the sample's F/T, the pre-contact noise
averages to zero over the converter's default window, and the tactile frames at the three times
are the baseline plus the sample's newtons in whole counts.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2._dynamic import serialize_dynamic

from vtdata import __version__
from vtdata import schema as S
from vtdata.atomic import atomic_path
from vtdata.convert import ros2_messages as M
from vtdata.convert.calibration import XelaCalibration, load_calibration
from vtdata.convert.imaging import area_preimage, scale_points
from vtdata.convert.ros2_layout import (
    CAMERA_TOPIC,
    EVENTS_TOPIC,
    FT_TOPIC,
    NS,
    PRE_CONTACT_S,
    TACTILE_TOPIC,
    centred_square,
)
from vtdata.errors import VtDataError
from vtdata.store import Dataset

Progress = Callable[[int, int], None]

CAMERA_HZ = 30.0
FT_HZ = 100.0
TACTILE_HZ = 100.0
CAMERA_SIZE = (480, 640)  # rows, columns: the D435 colour stream at 640x480
VIEW_S = 0.1  # the arm holds at its viewpoint this long (3 frames at 30 Hz)
APPROACH_S = 0.5
MID_AFTER_CONTACT_S = {S.ACTION_GRASP: 1.0, S.ACTION_PUSH: 0.5}  # close + lift / half the push
END_AFTER_MID_S = 0.5
RETREAT_S = 0.3
EVENT_DELAY_S = 0.05  # the event is published once the outcome is known, after t_end
LOG_START_NS = 1_700_000_000 * NS
# Sensor behaviour at rest (of the order of the FT 300's specified signal noise).
FT_NOISE = np.array([0.1, 0.1, 0.1, 0.005, 0.005, 0.005])  # N, N·m (1 sd)
GRIPPER_WEIGHT_N = 0.925 * 9.81  # Robotiq 2F-85 (0.925 kg) hanging below the sensor
TACTILE_NOISE_COUNTS = 1
TACTILE_OFFSET_COUNTS = 1500  # per-taxel rest values scatter this far around 32768


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _zero_mean_integer_noise(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    """Integer noise in {-1, 0, 1} [n, dim] whose column sums are exactly zero."""
    half = rng.integers(-TACTILE_NOISE_COUNTS, TACTILE_NOISE_COUNTS + 1, (n // 2, dim))
    noise = np.concatenate([half, -half, np.zeros((n % 2, dim), dtype=half.dtype)])
    for j in range(dim):
        rng.shuffle(noise[:, j])
    return noise


_COMPRESSION = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}

FT_PERIOD_NS = round(NS / FT_HZ)
TACTILE_PERIOD_NS = round(NS / TACTILE_HZ)
CAMERA_PERIOD_NS = NS / CAMERA_HZ


@dataclass
class _Recording:
    """One MCAP file being written, with the state its sensors keep between trials: offsets
    re-zeroed when a recording starts, the phases of the 100 Hz grids, message counters."""

    writer: McapWriter
    channels: dict[str, int]
    encode_image: Callable[[Any], bytes]
    with_tactile: bool
    calib: XelaCalibration
    rng: np.random.Generator
    n_view: int  # camera frames per trial at the viewpoint
    camera_noise: float  # grey levels, standard deviation of each pixel's noise in each frame
    ft_base: np.ndarray  # [6] N, N·m: gripper weight and sensor offsets
    tac_base: list[np.ndarray]  # per sensor [48] rest counts
    ft_phase: int
    tac_phase: int
    tac_seq: int = 0

    @classmethod
    def open(
        cls,
        f: Any,
        with_tactile: bool,
        calib: XelaCalibration,
        rng: np.random.Generator,
        n_view: int,
        compression: CompressionType,
        camera_noise: float = 0.0,
        data_crc: bool = True,
    ) -> _Recording:
        # chunk and summary CRCs, as ros2 bag writes them, and the data section's if asked
        w = McapWriter(
            f,
            chunk_size=4 << 20,
            compression=compression,
            enable_crcs=True,
            enable_data_crcs=data_crc,
        )
        w.start(profile="ros2", library=f"vt {__version__}")
        channels: dict[str, int] = {}
        defs = [
            (CAMERA_TOPIC, M.IMAGE_TYPE, M.IMAGE_MSGDEF),
            (FT_TOPIC, M.WRENCH_TYPE, M.WRENCH_MSGDEF),
        ]
        if with_tactile:
            defs.append((TACTILE_TOPIC, M.SENS_STREAM_TYPE, M.SENS_STREAM_MSGDEF))
        for topic, type_name, msgdef in defs:
            sid = w.register_schema(type_name, "ros2msg", msgdef.encode())
            channels[topic] = w.register_channel(topic, "cdr", sid)
        sid = w.register_schema(M.EVENT_SCHEMA_NAME, "jsonschema", M.event_json_schema_bytes())
        channels[EVENTS_TOPIC] = w.register_channel(EVENTS_TOPIC, "json", sid)
        ft_base = rng.normal(0.0, [1.5, 1.5, 1.5, 0.05, 0.05, 0.05])
        ft_base[2] -= GRIPPER_WEIGHT_N
        tac_base = [
            calib.baseline_counts
            + rng.integers(-TACTILE_OFFSET_COUNTS, TACTILE_OFFSET_COUNTS + 1, S.TACTILE_DIM)
            for _ in range(2)
        ]
        ft_phase = int(rng.integers(0, FT_PERIOD_NS))
        return cls(
            writer=w,
            channels=channels,
            encode_image=serialize_dynamic(M.IMAGE_TYPE, M.IMAGE_MSGDEF)[M.IMAGE_TYPE],
            with_tactile=with_tactile,
            calib=calib,
            rng=rng,
            n_view=n_view,
            camera_noise=camera_noise,
            ft_base=ft_base,
            tac_base=tac_base,
            ft_phase=ft_phase,
            # a third of a period apart: an F/T and a tactile frame never share a time
            tac_phase=(ft_phase + FT_PERIOD_NS // 3) % TACTILE_PERIOD_NS,
        )

    def write_trial(
        self, ds: Dataset, i: int, t0: int, object_name: str, cam_point: np.ndarray
    ) -> int:
        """Write trial ``i`` starting at ``t0`` (ns); returns the time the next trial starts."""
        rng = self.rng
        action = int(ds.action[i])
        tac_phase, tac_period = self.tac_phase, TACTILE_PERIOD_NS
        pre_ns = round(PRE_CONTACT_S * NS)

        # Key times snap to tactile frames: the converter finds a frame exactly there.
        def snap(t_ns: float) -> int:
            return int(tac_phase + tac_period * round((t_ns - tac_phase) / tac_period))

        view_end = t0 + self.n_view * CAMERA_PERIOD_NS
        t_contact = snap(view_end + APPROACH_S * NS + rng.uniform(-0.05, 0.05) * NS)
        t_mid = snap(t_contact + MID_AFTER_CONTACT_S[action] * NS * rng.uniform(0.9, 1.1))
        t_end = snap(t_mid + END_AFTER_MID_S * NS * rng.uniform(0.9, 1.1))
        t_stop = int(t_end + RETREAT_S * NS)

        messages: list[tuple[int, str, bytes]] = []
        # Camera: the arm at its viewpoint, the scene still.
        frame = _camera_frame(ds.image[i])
        rows, cols = CAMERA_SIZE
        data = frame.tobytes()
        for j in range(self.n_view):
            tc = int(t0 + j * CAMERA_PERIOD_NS + rng.uniform(0, 0.002) * NS)
            if self.camera_noise > 0:
                data = _with_noise(frame, self.camera_noise, rng)
            msg = {
                "header": {
                    "stamp": _stamp(tc - 8_000_000),
                    "frame_id": "camera_color_optical_frame",
                },
                "height": rows,
                "width": cols,
                "encoding": "rgb8",
                "is_bigendian": 0,
                "step": cols * 3,
                "data": data,
            }
            messages.append((tc, CAMERA_TOPIC, self.encode_image(msg)))

        # F/T at 100 Hz: rest, ramp to the sample's wrench at t_mid, hold, release.
        ft_t = _grid(t0, t_stop, self.ft_phase, FT_PERIOD_NS)
        ft_t = ft_t + rng.integers(-200_000, 200_001, ft_t.size)  # ±0.2 ms jitter
        drift = rng.normal(0.0, [0.05, 0.05, 0.05, 0.002, 0.002, 0.002])
        base = self.ft_base + drift
        target = ds.ft[i].astype(np.float64)
        s = np.where(
            ft_t < t_contact,
            0.0,
            np.where(
                ft_t < t_mid,
                _smoothstep((ft_t - t_contact) / max(1, t_mid - t_contact)),
                np.where(ft_t <= t_end, 1.0, 1.0 - _smoothstep((ft_t - t_end) / (RETREAT_S * NS))),
            ),
        )
        values = base + s[:, None] * target + rng.normal(0.0, 1.0, (ft_t.size, 6)) * FT_NOISE
        pre = (ft_t >= t_contact - pre_ns) & (ft_t < t_contact)
        values[pre] -= values[pre].mean(axis=0) - base  # the tare window averages to the baseline
        mid = int(np.argmin(np.abs(ft_t - t_mid)))
        values[mid] = base + target
        for tf, v in zip(ft_t.tolist(), values, strict=True):
            data = M.encode_wrench_stamped(tf - 1_000_000, "robotiq_ft_frame_id", v)
            messages.append((tf, FT_TOPIC, data))

        # Tactile at 100 Hz: whole counts, exact at the three key frames.
        if self.with_tactile:
            tac_t = _grid(t0, t_stop, tac_phase, tac_period)
            keys = [int(np.flatnonzero(tac_t == tk)[0]) for tk in (t_contact, t_mid, t_end)]
            tac_t = tac_t + rng.integers(-300_000, 300_001, tac_t.size)
            tac_t[keys] = (t_contact, t_mid, t_end)
            frames_n = ds.tactile[i].astype(np.float64)  # [3, 48] N
            # the other finger sees the mirrored contact: columns reversed, shear x reversed
            mirrored = frames_n.reshape(3, 4, 4, 3)[:, :, ::-1, :].copy()
            mirrored[..., 0] *= -1
            counts_per_sensor = []
            for sensor, frames in enumerate((frames_n, mirrored.reshape(3, S.TACTILE_DIM))):
                key_counts = self.calib.to_counts(frames, 0.0)  # [3, 48] whole counts above rest
                level = np.zeros((tac_t.size, S.TACTILE_DIM))
                for a, b, va, vb in (
                    (keys[0], keys[1], key_counts[0], key_counts[1]),
                    (keys[1], keys[2], key_counts[1], key_counts[2]),
                ):
                    w = np.linspace(0.0, 1.0, b - a + 1)[:, None]
                    level[a : b + 1] = va + w * (vb - va)
                after = np.arange(keys[2] + 1, tac_t.size)
                if after.size:
                    fade = 1.0 - _smoothstep((tac_t[after] - t_end) / (RETREAT_S * NS))
                    level[after] = key_counts[2] * fade[:, None]
                noise = np.asarray(
                    rng.integers(-TACTILE_NOISE_COUNTS, TACTILE_NOISE_COUNTS + 1, level.shape)
                )
                pre_idx = np.flatnonzero((tac_t >= t_contact - pre_ns) & (tac_t < t_contact))
                noise[pre_idx] = _zero_mean_integer_noise(rng, pre_idx.size, S.TACTILE_DIM)
                noise[keys] = 0
                drift_counts = rng.integers(-3, 4, S.TACTILE_DIM)
                counts = self.tac_base[sensor] + drift_counts + np.rint(level) + noise
                _tactile_counts_range_check(counts, ds.name, i)
                counts_per_sensor.append(counts.astype(np.uint16))
            for j, tt in enumerate(tac_t.tolist()):
                server_time = (tt - 2_000_000) / NS
                sensors = [
                    (
                        self.tac_seq & 0xFFFFFFFF,
                        server_time,
                        "XR1944",
                        pos + 1,
                        counts_per_sensor[pos][j],
                    )
                    for pos in range(2)
                ]
                messages.append((tt, TACTILE_TOPIC, M.encode_sens_stream(sensors)))
                self.tac_seq += 1

        action_name = S.ACTIONS[action]
        event = {
            "trial": i,
            "object": object_name,
            "config": ds.config_names[int(ds.config[i])],
            "action": action_name,
            "point": [float(cam_point[0]), float(cam_point[1])],
            "angle": float(ds.angle[i]),
            "outcome": S.OUTCOMES[action][int(ds.outcome[i])],
            "t_contact": t_contact,
            "t_mid": t_mid,
            "t_end": t_end,
        }
        t_event = int(t_end + EVENT_DELAY_S * NS)
        messages.append((t_event, EVENTS_TOPIC, json.dumps(event).encode()))

        messages.sort(key=lambda m: m[0])
        for tm, topic, payload in messages:
            self.writer.add_message(
                self.channels[topic], log_time=tm, publish_time=tm, data=payload
            )
        return t_stop


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": int(t_ns // NS), "nanosec": int(t_ns % NS)}


def _camera_frame(image: np.ndarray) -> np.ndarray:
    """The camera's 640x480 view holding the sample image in its centred square: the area
    preimage of the 88x88 image, side bands continuing its edge columns."""
    rows, cols = CAMERA_SIZE
    x0, _, side = centred_square(cols, rows)
    square = area_preimage(image, (side, side))
    return cv2.copyMakeBorder(square, 0, 0, x0, cols - side - x0, cv2.BORDER_REPLICATE)


def _with_noise(frame: np.ndarray, sigma: float, rng: np.random.Generator) -> bytes:
    """The frame's bytes with Gaussian noise of ``sigma`` grey levels on every pixel and
    channel, rounded and clipped to 0..255 (a real sensor's: zstd then compresses it ~2x, not
    the ~20x of the noise-free rendering)."""
    noisy = rng.standard_normal(frame.shape, dtype=np.float32)
    noisy *= sigma
    noisy += frame
    np.clip(noisy, 0, 255, out=noisy)
    return np.rint(noisy).astype(np.uint8).tobytes()


def _tactile_counts_range_check(counts: np.ndarray, ds_name: str, i: int) -> None:
    if counts.min() < 0 or counts.max() > 65535:
        raise VtDataError(
            f"dataset {ds_name!r}: sample {i}'s tactile values exceed the XELA 16-bit count range"
            " at the calibration's scale: pass a calibration with fewer counts per newton"
        )


def write_mcap_logs(
    ds: Dataset,
    out_dir: str | os.PathLike[str],
    seed: int = 0,
    trials_per_file: int = 500,
    progress: Progress | None = None,
    *,
    idle_s: float = 0.0,
    calibration: XelaCalibration | None = None,
    compression: str = "zstd",
    camera_noise: float = 0.0,
    data_crc: bool = True,
) -> list[Path]:
    """Write ``ds`` as ROS 2 MCAP logs in ``out_dir``, ``trials_per_file`` trials per file.

    Deterministic in ``seed`` (sensor noise, offsets, timing jitter). ``idle_s`` adds time at
    the viewpoint before each trial, with the camera streaming (a longer log for the same
    trials). Tactile counts use ``calibration`` (default: the packaged nominal one); a dataset
    without tactile data (all NaN) gets no tactile topic. Every file is written to a temporary
    name and renamed when complete. ``compression`` is the chunk compression: ``"zstd"``, or
    ``"none"`` (what ``ros2 bag record`` writes by default). ``camera_noise`` adds Gaussian
    noise of that many grey levels (standard deviation) to every camera frame, each frame its
    own. ``data_crc`` False leaves the data-section CRC out (0), as ``ros2 bag record`` does
    (the C++ writer's default): the chunks' CRCs are then the only ones over the messages.
    Returns the files in time order.
    """
    out_dir = Path(out_dir)
    if trials_per_file < 1:
        raise VtDataError(f"trials_per_file is {trials_per_file}, expected at least 1")
    if idle_s < 0:
        raise VtDataError(f"idle_s is {idle_s}, expected >= 0 seconds")
    if not (math.isfinite(camera_noise) and camera_noise >= 0):
        raise VtDataError(f"camera_noise is {camera_noise}, expected >= 0 grey levels")
    if compression not in _COMPRESSION:
        raise VtDataError(
            f"compression is {compression!r}, expected one of {', '.join(_COMPRESSION)}"
        )
    if not np.isfinite(ds.ft).all():
        raise VtDataError(
            f"dataset {ds.name!r}: some samples have no F/T reading; an MCAP log needs one per"
            " trial"
        )
    tactile_finite = np.isfinite(ds.tactile.reshape(ds.n_samples, -1)).all(axis=1)
    with_tactile = bool(tactile_finite.all()) and ds.n_samples > 0
    if tactile_finite.any() and not with_tactile:
        raise VtDataError(
            f"dataset {ds.name!r}: only some samples have tactile readings; a log has the"
            " tactile topic for all trials or for none"
        )
    calib = calibration or load_calibration(None)
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", ds.name) or "log"
    n_files = max(1, math.ceil(ds.n_samples / trials_per_file))
    obj = ds.sample_object
    rows, cols = CAMERA_SIZE
    crop = centred_square(cols, rows)
    cam_points = scale_points(ds.point, ds.image.shape[1:3], (crop[2], crop[2]))
    cam_points[:, 0] += crop[0]
    cam_points[:, 1] += crop[1]
    n_view = max(1, round((VIEW_S + idle_s) * CAMERA_HZ))
    t = LOG_START_NS + int(rng.integers(0, NS))
    paths: list[Path] = []
    for k in range(n_files):
        path = out_dir / f"{stem}_{k:04d}.mcap"
        with atomic_path(path) as tmp, tmp.open("wb") as f:
            rec = _Recording.open(
                f,
                with_tactile,
                calib,
                rng,
                n_view,
                _COMPRESSION[compression],
                camera_noise,
                data_crc,
            )
            first = k * trials_per_file
            for i in range(first, min(ds.n_samples, first + trials_per_file)):
                t = rec.write_trial(ds, i, t, ds.object_names[obj[i]], cam_points[i])
                if progress is not None:
                    progress(i + 1, ds.n_samples)
            rec.writer.finish()
        paths.append(path)
        t += NS  # the next file starts a second later
    return paths


def _grid(start: int, stop: int, phase: int, period: int) -> np.ndarray:
    """Nominal times phase + j * period (ns) inside [start, stop)."""
    j0 = -(-(start - phase) // period)
    j1 = -(-(stop - phase) // period)
    return phase + period * np.arange(j0, j1, dtype=np.int64)
