"""``vt convert mcap``'s fast message decoders and encoders against the generic ones of
mcap-ros2-support, and that only the camera frames a trial takes are decoded."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

from tests.convert_support import (
    NS,
)
from vtdata.convert import ros2_messages as M
from vtdata.convert.ros2 import convert_mcap, write_mcap_logs
from vtdata.sim import simulate
from vtdata.store import load_dataset


def test_fast_encoders_match_mcap_ros2_support() -> None:
    rng = np.random.default_rng(0)
    sens = serialize_dynamic(M.SENS_STREAM_TYPE, M.SENS_STREAM_MSGDEF)[M.SENS_STREAM_TYPE]
    counts = [rng.integers(0, 65536, 48) for _ in range(2)]
    sensors = [(7, 1.25, "XR1944", 1, counts[0]), (8, -3.5, "uSPa44x", 2, counts[1])]
    generic = {
        "sensors": [
            {
                "message": m,
                "time": t,
                "model": model,
                "sensor_pos": pos,
                "taxels": [
                    {"x": int(a), "y": int(b), "z": int(c)} for a, b, c in cs.reshape(16, 3)
                ],
                "forces": [],
            }
            for m, t, model, pos, cs in sensors
        ]
    }
    assert M.encode_sens_stream(sensors) == sens(generic)
    wrench = serialize_dynamic(M.WRENCH_TYPE, M.WRENCH_MSGDEF)[M.WRENCH_TYPE]
    v = rng.normal(0, 5, 6)
    t = 1_700_000_123_456_789_012
    msg = {
        "header": {"stamp": {"sec": t // NS, "nanosec": t % NS}, "frame_id": "ft_frame"},
        "wrench": {
            "force": {"x": v[0], "y": v[1], "z": v[2]},
            "torque": {"x": v[3], "y": v[4], "z": v[5]},
        },
    }
    assert M.encode_wrench_stamped(t, "ft_frame", v) == wrench(msg)


@pytest.mark.parametrize("taxel_type", ["uint16", "int16"])
def test_fast_xela_decoder_matches_the_generic_one(taxel_type: str) -> None:
    msgdef = M.SENS_STREAM_MSGDEF.replace("uint16", taxel_type)
    encode = serialize_dynamic(M.SENS_STREAM_TYPE, msgdef)[M.SENS_STREAM_TYPE]
    generic = DecoderFactory().decoder_for(
        "cdr", Schema(id=1, name=M.SENS_STREAM_TYPE, encoding="ros2msg", data=msgdef.encode())
    )
    fast = M.xela_stream_decoder(msgdef)
    assert generic is not None and fast is not None
    rng = np.random.default_rng(1)
    lo, hi = (0, 65536) if taxel_type == "uint16" else (-32768, 32768)
    sensors = []
    for pos, model, n_forces in ((3, "XR1944", 2), (1, "uSPa44-long-name", 0)):
        counts = rng.integers(lo, hi, (16, 3))
        sensors.append(
            {
                "message": int(rng.integers(0, 2**32)),
                "time": float(rng.normal()),
                "model": model,
                "sensor_pos": pos,
                "taxels": [{"x": int(a), "y": int(b), "z": int(c)} for a, b, c in counts],
                "forces": [{"x": 0.5, "y": -1.0, "z": 2.0}] * n_forces,
            }
        )
    data = encode({"sensors": sensors})
    a, b = fast(data), generic(data)
    for sa, sb in zip(a.sensors, b.sensors, strict=True):
        assert (sa.sensor_pos, sa.model, sa.message, sa.time) == (
            sb.sensor_pos,
            sb.model,
            sb.message,
            sb.time,
        )
    for pos in (3, 1):
        np.testing.assert_array_equal(M.taxel_counts(a, pos), M.taxel_counts(b, pos))
    assert M.xela_stream_decoder(msgdef.replace("uint8 sensor_pos", "uint16 sensor_pos")) is None
    with pytest.raises(ValueError, match="cut short"):
        fast(data[:-8])


@pytest.mark.parametrize("big_endian", [False, True])
def test_fast_image_and_wrench_decoders_match_the_generic_ones(big_endian: bool) -> None:
    def generic(type_name: str, msgdef: str) -> Any:
        schema = Schema(id=1, name=type_name, encoding="ros2msg", data=msgdef.encode())
        return DecoderFactory().decoder_for("cdr", schema)

    def big(data: bytes, layout: list[tuple[int, int]]) -> bytes:
        """The same message in big-endian CDR: swap each (offset, size) field."""
        b = bytearray(data)
        b[1] = 0
        for off, size in layout:
            b[off : off + size] = b[off : off + size][::-1]
        return bytes(b)

    rng = np.random.default_rng(4)
    pixels = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    image = {
        "header": {"stamp": {"sec": 12, "nanosec": 345}, "frame_id": "camera_frame"},
        "height": 5,
        "width": 7,
        "encoding": "rgb8",
        "is_bigendian": 0,
        "step": 21,
        "data": pixels.tobytes(),
    }
    data = serialize_dynamic(M.IMAGE_TYPE, M.IMAGE_MSGDEF)[M.IMAGE_TYPE](image)
    wrench = rng.normal(0, 3, 6)
    wdata = M.encode_wrench_stamped(1_700_000_000_123_456_789, "ft_frame", wrench)
    if big_endian:
        # sec, nanosec, frame_id length; "camera_frame" + NUL ends at 29: height at 32
        data = big(data, [(4, 4), (8, 4), (12, 4), (32, 4), (36, 4), (40, 4), (52, 4), (56, 4)])
        # frame_id "ft_frame" + NUL ends at 25: the doubles start 8-aligned at 28
        wdata = big(wdata, [(4, 4), (8, 4), (12, 4), *((28 + 8 * k, 8) for k in range(6))])
    fast_image = M.image_decoder(M.IMAGE_MSGDEF)
    fast_wrench = M.wrench_stamped_decoder(M.WRENCH_MSGDEF)
    assert fast_image is not None and fast_wrench is not None
    a, b = fast_image(data), generic(M.IMAGE_TYPE, M.IMAGE_MSGDEF)(data)
    assert (a.height, a.width, a.encoding, a.step) == (b.height, b.width, b.encoding, b.step)
    np.testing.assert_array_equal(M.image_rgb(a), M.image_rgb(b))
    np.testing.assert_array_equal(M.image_rgb(a), pixels)
    a, b = fast_wrench(wdata), generic(M.WRENCH_TYPE, M.WRENCH_MSGDEF)(wdata)
    np.testing.assert_array_equal(M.wrench_values(a), M.wrench_values(b))
    np.testing.assert_array_equal(M.wrench_values(a), wrench)
    # a schema with another layout goes to the generic decoder
    assert M.image_decoder(M.IMAGE_MSGDEF.replace("uint32 step", "uint16 step")) is None
    assert M.wrench_stamped_decoder(M.WRENCH_MSGDEF.replace("float64 z", "float32 z")) is None
    with pytest.raises(ValueError, match="holds less than"):
        fast_image(data[:-10])


def test_only_the_frames_trials_take_are_decoded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the camera streams between trials (idle_s): many frames, one taken per trial
    sim = simulate("sim-vtgp", seed=2, scale=0.05).subset(np.arange(4))
    (log,) = write_mcap_logs(sim, tmp_path / "logs", seed=2, idle_s=1.0)
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    camera = next(c for c in summary.channels.values() if c.topic == "/camera/color/image_raw")
    n_frames = summary.statistics.channel_message_counts[camera.id]
    decoded: list[int] = []
    real = M.image_rgb

    def counting(msg: Any) -> np.ndarray:
        decoded.append(1)
        return real(msg)

    monkeypatch.setattr(M, "image_rgb", counting)
    convert_mcap(log, tmp_path / "out.h5")
    assert n_frames >= 30 * sim.n_samples and len(decoded) == sim.n_samples
    back = load_dataset(tmp_path / "out.h5")
    err = np.abs(back.image.astype(int) - sim.image.astype(int))
    assert (err > 0).mean() <= 5e-3 and err.max() <= 16  # the frames the trials saw
