"""ROS 2 message definitions the MCAP logs use, as ``ros2msg`` schema text, and the decoding of
each message kind into plain arrays.

Definitions follow the ROS 2 interface packages: ``sensor_msgs/msg/Image`` and
``CompressedImage``, ``geometry_msgs/msg/WrenchStamped``, ``std_msgs/msg/String``, and the XELA
uSkin server's ``xela_server_ros2/msg/SensStream`` (modelled on the public ``xela_server_ros2``
package: a stream holds ``SensorFull`` records, each with its ``Taxel`` counts, x y z per taxel,
listed from the top-left row by row, and the server's optional ``Forces``). Its documentation
lists the taxel fields as int16 but shows raw counts above 32767 (e.g. 47295), so they are
written here as uint16; the converter decodes whatever the file's own schema says.

Decoding goes through ``mcap-ros2-support`` with the schema stored in each file, so nothing here
needs a ROS install. The functions below take a decoded message and return numpy arrays, or
raise ``ValueError`` with a short reason that the caller turns into a record error.
"""

from __future__ import annotations

import json
import math
import re
import struct
from collections.abc import Callable, Sequence
from types import SimpleNamespace
from typing import Any

import cv2
import numpy as np

from vtdata import schema as S

_NS_PER_S = 1_000_000_000

_SEP = "=" * 80 + "\n"
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"

IMAGE_TYPE = "sensor_msgs/msg/Image"
IMAGE_MSGDEF = (
    "std_msgs/Header header\n"
    "uint32 height\n"
    "uint32 width\n"
    "string encoding\n"
    "uint8 is_bigendian\n"
    "uint32 step\n"
    "uint8[] data\n" + _SEP + _HEADER + _SEP + _TIME
)
COMPRESSED_IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
COMPRESSED_IMAGE_MSGDEF = (
    "std_msgs/Header header\nstring format\nuint8[] data\n" + _SEP + _HEADER + _SEP + _TIME
)
WRENCH_TYPE = "geometry_msgs/msg/WrenchStamped"
WRENCH_MSGDEF = (
    "std_msgs/Header header\n"
    "Wrench wrench\n" + _SEP + _HEADER + _SEP + _TIME + _SEP + "MSG: geometry_msgs/Wrench\n"
    "Vector3 force\n"
    "Vector3 torque\n" + _SEP + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
)
ROBOTIQ_FT_TYPE = "robotiq_ft_sensor/msg/ft_sensor"
ROBOTIQ_FT_MSGDEF = "float32 Fx\nfloat32 Fy\nfloat32 Fz\nfloat32 Mx\nfloat32 My\nfloat32 Mz\n"
STRING_TYPE = "std_msgs/msg/String"
STRING_MSGDEF = "string data\n"
SENS_STREAM_TYPE = "xela_server_ros2/msg/SensStream"
SENS_STREAM_MSGDEF = (
    "SensorFull[] sensors\n" + _SEP + "MSG: xela_server_ros2/SensorFull\n"
    "uint32 message\n"
    "float64 time\n"
    "string model\n"
    "uint8 sensor_pos\n"
    "Taxel[] taxels\n"
    "Forces[] forces\n" + _SEP + "MSG: xela_server_ros2/Taxel\n"
    "uint16 x\n"
    "uint16 y\n"
    "uint16 z\n" + _SEP + "MSG: xela_server_ros2/Forces\n"
    "float32 x\n"
    "float32 y\n"
    "float32 z\n"
)

EVENT_SCHEMA_NAME = "vt/exploration"
EVENT_JSON_SCHEMA = {
    "$schema": "http://json-schema.org/draft-07/schema#",
    "title": "vt exploration event (one trial)",
    "type": "object",
    "required": [
        "object",
        "config",
        "action",
        "point",
        "angle",
        "outcome",
        "t_contact",
        "t_mid",
        "t_end",
    ],
    "properties": {
        "trial": {"type": "integer"},
        "object": {"type": "string"},
        "config": {"type": "string"},
        "action": {"enum": list(S.ACTIONS)},
        "point": {
            "type": "array",
            "items": {"type": "number"},
            "minItems": 2,
            "maxItems": 2,
            "description": "manipulation location in the camera image's pixels (x=col, y=row)",
        },
        "angle": {"type": "number", "description": "rad, image frame"},
        "outcome": {"enum": sorted({o for v in S.OUTCOMES.values() for o in v})},
        "t_contact": {"type": "integer", "description": "log time, ns"},
        "t_mid": {"type": "integer", "description": "log time, ns"},
        "t_end": {"type": "integer", "description": "log time, ns"},
    },
}

# Image encodings the converter reads: channels and whether the order is BGR.
RAW_ENCODINGS = {
    "rgb8": (3, False),
    "bgr8": (3, True),
    "mono8": (1, False),
    "rgba8": (4, False),
    "bgra8": (4, True),
}


def image_rgb(msg: Any) -> np.ndarray:
    """An ``Image`` (rgb8, bgr8, mono8, rgba8, bgra8) as uint8 RGB [H, W, 3]."""
    encoding = str(msg.encoding).lower()
    if encoding not in RAW_ENCODINGS:
        raise ValueError(
            f"image encoding {msg.encoding!r} is not supported (expected one of"
            f" {', '.join(RAW_ENCODINGS)})"
        )
    channels, bgr = RAW_ENCODINGS[encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = msg.data
    buf = (
        np.frombuffer(data, dtype=np.uint8)
        if isinstance(data, bytes | bytearray | memoryview)
        else np.asarray(data, dtype=np.uint8)
    )
    if h <= 0 or w <= 0 or step < w * channels or buf.size < step * h:
        raise ValueError(
            f"image of {w}x{h} px, step {step}, holds {buf.size} bytes: expected {step * h}"
        )
    img = buf[: step * h].reshape(h, step)[:, : w * channels].reshape(h, w, channels)
    if channels == 1:
        return np.repeat(img, 3, axis=2)
    if bgr:
        img = img[:, :, 2::-1] if channels == 3 else img[:, :, [2, 1, 0]]
    return np.ascontiguousarray(img[:, :, :3])


def compressed_image_rgb(msg: Any) -> np.ndarray:
    """A ``CompressedImage`` (jpeg or png) as uint8 RGB [H, W, 3]."""
    fmt = str(msg.format).lower()
    if "jpeg" not in fmt and "jpg" not in fmt and "png" not in fmt:
        raise ValueError(f"compressed image format {msg.format!r} is not jpeg or png")
    data = msg.data
    buf = np.frombuffer(bytes(data), dtype=np.uint8)
    bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
    if bgr is None:
        raise ValueError(f"compressed image ({msg.format}) cannot be decoded")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def wrench_values(msg: Any) -> np.ndarray:
    """A ``WrenchStamped`` or Robotiq ``ft_sensor`` as float64 [6]: Fx Fy Fz [N], Tx Ty Tz
    [N·m]."""
    if hasattr(msg, "wrench"):
        f, t = msg.wrench.force, msg.wrench.torque
        values = (f.x, f.y, f.z, t.x, t.y, t.z)
    elif hasattr(msg, "Fx"):
        values = (msg.Fx, msg.Fy, msg.Fz, msg.Mx, msg.My, msg.Mz)
    else:
        raise ValueError("message is neither a WrenchStamped nor a Robotiq ft_sensor")
    out = np.array(values, dtype=np.float64)
    if not all(math.isfinite(v) for v in out.tolist()):
        raise ValueError(f"wrench holds a non-finite value {out.tolist()}")
    return out


_ROBOTIQ_FIELD = re.compile(r"^(float32|float64)\s+([FfMm])([xyz])\s*$")


def robotiq_ft_decoder(schema_text: str) -> Callable[[bytes | memoryview], Any] | None:
    """A decoder for the Robotiq ``ft_sensor`` message when the schema is exactly its six
    fields (``float32 Fx Fy Fz Mx My Mz``), else None.

    The ROS 1 driver names the fields with capitals, which ROS 2 message parsers (and so
    mcap-ros2-support) refuse, yet ROS 1 bags converted to ROS 2 MCAP keep them. The CDR body
    is six floats after the 4-byte encapsulation header; byte 1 says the byte order.
    """
    lines = [ln.split("#", 1)[0].strip() for ln in schema_text.splitlines()]
    lines = [ln for ln in lines if ln]
    if len(lines) != 6:
        return None
    kinds = []
    for ln, want in zip(lines, ("fx", "fy", "fz", "mx", "my", "mz"), strict=True):
        m = _ROBOTIQ_FIELD.match(ln)
        if m is None or (m.group(2) + m.group(3)).lower() != want:
            return None
        kinds.append("f" if m.group(1) == "float32" else "d")
    if len(set(kinds)) != 1:
        return None
    code = kinds[0]
    size = struct.calcsize(code) * 6

    def decode(data: bytes | memoryview) -> Any:
        if len(data) < 4 + size:
            raise ValueError(f"ft_sensor message of {len(data)} bytes, expected {4 + size}")
        order = "<" if data[1] & 1 else ">"
        fx, fy, fz, mx, my, mz = struct.unpack_from(f"{order}6{code}", data, 4)
        return SimpleNamespace(Fx=fx, Fy=fy, Fz=fz, Mx=mx, My=my, Mz=mz)

    return decode


def _msgdef_sections(schema_text: str) -> dict[str, list[tuple[str, str]]]:
    """A concatenated ros2msg schema as {type: [(field type, field name)]}; the first section
    is keyed ``""``. Type names keep only their last component (``Taxel[]``), comments and
    blank lines are dropped."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current = ""
    sections[current] = []
    for raw in schema_text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line or set(line) == {"="}:
            continue
        if line.startswith("MSG:"):
            current = line[4:].strip().rsplit("/", 1)[-1]
            sections[current] = []
            continue
        parts = line.split()
        if len(parts) != 2:
            return {}  # constants or defaults: not the plain layout
        sections[current].append((parts[0].rsplit("/", 1)[-1], parts[1]))
    return sections


_XELA_LAYOUT = {
    "": [("SensorFull[]", "sensors")],
    "SensorFull": [
        ("uint32", "message"),
        ("float64", "time"),
        ("string", "model"),
        ("uint8", "sensor_pos"),
        ("Taxel[]", "taxels"),
        ("Forces[]", "forces"),
    ],
    "Forces": [("float32", "x"), ("float32", "y"), ("float32", "z")],
}


def xela_stream_decoder(schema_text: str) -> Callable[[bytes | memoryview], Any] | None:
    """A fast decoder for ``xela_server_ros2/msg/SensStream`` when the schema has exactly the
    package's layout (taxels uint16 or int16), else None.

    At 100 Hz the tactile stream is most of a log's messages; walking its CDR with numpy is
    far cheaper than the generic decoder, and gives the same values (tests compare the two).
    Each sensor comes back with ``counts`` [3 n_taxels] (taxel-major x y z) instead of
    ``taxels``.
    """
    sections = _msgdef_sections(schema_text)
    taxel = sections.pop("Taxel", None)
    if sections != _XELA_LAYOUT or taxel is None or [n for _, n in taxel] != ["x", "y", "z"]:
        return None
    kinds = {t for t, _ in taxel}
    if kinds not in ({"uint16"}, {"int16"}):
        return None
    taxel_code = "u2" if kinds == {"uint16"} else "i2"

    def decode(data: bytes | memoryview) -> Any:
        try:
            return walk(data)
        except (struct.error, ValueError, IndexError):
            raise ValueError(f"tactile message of {len(data)} bytes is cut short") from None

    def walk(data: bytes | memoryview) -> Any:
        order = "<" if data[1] & 1 else ">"
        u32 = struct.Struct(order + "I")
        f64 = struct.Struct(order + "d")
        off = 4

        def aligned(off: int, n: int) -> int:
            return off + (-(off - 4)) % n

        (n_sensors,) = u32.unpack_from(data, off)
        off += 4
        sensors = []
        for _ in range(n_sensors):
            off = aligned(off, 4)
            (message,) = u32.unpack_from(data, off)
            off = aligned(off + 4, 8)
            (t,) = f64.unpack_from(data, off)
            off += 8
            (n_chars,) = u32.unpack_from(data, off)
            model = bytes(data[off + 4 : off + 4 + max(0, n_chars - 1)]).decode("utf-8", "replace")
            off += 4 + n_chars
            pos = data[off]
            off = aligned(off + 1, 4)
            (n_taxels,) = u32.unpack_from(data, off)
            off = aligned(off + 4, 2)
            counts = np.frombuffer(data, dtype=order + taxel_code, count=3 * n_taxels, offset=off)
            off += 6 * n_taxels
            off = aligned(off, 4)
            (n_forces,) = u32.unpack_from(data, off)
            off += 4 + 12 * n_forces
            if off > len(data):
                raise ValueError(f"tactile message of {len(data)} bytes is cut short")
            sensors.append(
                SimpleNamespace(message=message, time=t, model=model, sensor_pos=pos, counts=counts)
            )
        return SimpleNamespace(sensors=sensors)

    return decode


_HEADER_LAYOUT = {
    "Header": [("Time", "stamp"), ("string", "frame_id")],
    "Time": [("int32", "sec"), ("uint32", "nanosec")],
}
_IMAGE_LAYOUT = {
    "": [
        ("Header", "header"),
        ("uint32", "height"),
        ("uint32", "width"),
        ("string", "encoding"),
        ("uint8", "is_bigendian"),
        ("uint32", "step"),
        ("uint8[]", "data"),
    ],
    **_HEADER_LAYOUT,
}
_WRENCH_LAYOUT = {
    "": [("Header", "header"), ("Wrench", "wrench")],
    "Wrench": [("Vector3", "force"), ("Vector3", "torque")],
    "Vector3": [("float64", "x"), ("float64", "y"), ("float64", "z")],
    **_HEADER_LAYOUT,
}


_U32_LE, _U32_BE = struct.Struct("<I"), struct.Struct(">I")
_6F64_LE, _6F64_BE = struct.Struct("<6d"), struct.Struct(">6d")


class _Cdr:
    """A cursor over one CDR message: alignment counts from the end of the 4-byte
    encapsulation header, whose second byte gives the byte order."""

    def __init__(self, data: bytes | memoryview) -> None:
        if len(data) < 4:
            raise ValueError(f"message of {len(data)} bytes is cut short")
        self.data = data
        self.order = "<" if data[1] & 1 else ">"
        self.off = 4

    def _align(self, n: int) -> None:
        self.off += (-(self.off - 4)) % n

    def u32(self) -> int:
        self._align(4)
        (v,) = struct.unpack_from(self.order + "I", self.data, self.off)
        self.off += 4
        return int(v)

    def u8(self) -> int:
        v = self.data[self.off]
        self.off += 1
        return int(v)

    def string(self) -> str:
        n = self.u32()
        end = self.off + n
        if n < 1 or end > len(self.data):
            raise ValueError("a string runs past the message")
        text = bytes(self.data[self.off : end - 1]).decode("utf-8", "replace")
        self.off = end
        return text

    def f64s(self, n: int) -> tuple[float, ...]:
        self._align(8)
        v = struct.unpack_from(f"{self.order}{n}d", self.data, self.off)
        self.off += 8 * n
        return tuple(float(x) for x in v)

    def header(self) -> None:
        self.u32()
        self.u32()
        self.string()


def image_decoder(schema_text: str) -> Callable[[bytes | memoryview], Any] | None:
    """A decoder for ``sensor_msgs/msg/Image`` when the schema has exactly its layout, else
    None. The pixels come back as a view of the message (no copy); the generic decoder copies
    them and walks every field in Python (tests compare the two)."""
    if _msgdef_sections(schema_text) != _IMAGE_LAYOUT:
        return None

    def decode(data: bytes | memoryview) -> Any:
        try:
            c = _Cdr(data)
            c.header()
            height, width = c.u32(), c.u32()
            encoding = c.string()
            is_bigendian = c.u8()
            step = c.u32()
            n = c.u32()
        except (struct.error, IndexError):
            raise ValueError(f"image message of {len(data)} bytes is cut short") from None
        if c.off + n > len(data):
            raise ValueError(f"image message of {len(data)} bytes holds less than its {n} pixels")
        pixels = memoryview(data)[c.off : c.off + n]
        return SimpleNamespace(
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=is_bigendian,
            step=step,
            data=pixels,
        )

    return decode


def wrench_stamped_decoder(schema_text: str) -> Callable[[bytes | memoryview], Any] | None:
    """A decoder for ``geometry_msgs/msg/WrenchStamped`` when the schema has exactly its
    layout, else None (the 100 Hz F/T stream; tests compare it with the generic decoder)."""
    if _msgdef_sections(schema_text) != _WRENCH_LAYOUT:
        return None

    def decode(data: bytes | memoryview) -> Any:
        # _Cdr's steps written out (at 100 Hz this is most of a trial's decoding): the header's
        # stamp (8 bytes) and frame_id (a string from offset 12), then 6 float64 aligned to 8
        if len(data) < 4:
            raise ValueError(f"message of {len(data)} bytes is cut short")
        little = data[1] & 1
        try:
            (n,) = (_U32_LE if little else _U32_BE).unpack_from(data, 12)
            end = 16 + n
            if n < 1 or end > len(data):
                raise ValueError("a string runs past the message")
            off = end + (-(end - 4)) % 8
            fx, fy, fz, tx, ty, tz = (_6F64_LE if little else _6F64_BE).unpack_from(data, off)
        except (struct.error, IndexError):
            raise ValueError(f"wrench message of {len(data)} bytes is cut short") from None
        force = SimpleNamespace(x=fx, y=fy, z=fz)
        torque = SimpleNamespace(x=tx, y=ty, z=tz)
        return SimpleNamespace(wrench=SimpleNamespace(force=force, torque=torque))

    return decode


def taxel_counts(msg: Any, sensor_pos: int | None) -> np.ndarray:
    """One sensor's taxel counts from a ``SensStream``, float64 [48] (taxel-major, x y z).

    ``sensor_pos`` picks the sensor by its ``sensor_pos`` field; ``None`` takes the first.
    """
    sensors = list(msg.sensors)
    if not sensors:
        raise ValueError("tactile message holds no sensors")
    if sensor_pos is None:
        sensor = sensors[0]
    else:
        found = [s for s in sensors if int(s.sensor_pos) == sensor_pos]
        if not found:
            have = sorted(int(s.sensor_pos) for s in sensors)
            raise ValueError(f"tactile message has no sensor_pos {sensor_pos} (has {have})")
        sensor = found[0]
    counts = getattr(sensor, "counts", None)
    if counts is None:
        counts = np.array([(t.x, t.y, t.z) for t in sensor.taxels], dtype=np.float64)
    counts = np.asarray(counts, dtype=np.float64).reshape(-1)
    if counts.size != S.TACTILE_DIM:
        raise ValueError(
            f"tactile sensor {sensor.model!r} has {counts.size // 3} taxels, expected"
            f" {S.N_TAXELS} (4x4, XELA XR1944)"
        )
    return counts


def event_payload(msg: Any | None, data: bytes, message_encoding: str) -> dict[str, Any]:
    """The exploration event as a dict: from a JSON channel (``data`` is the JSON) or from a
    decoded ``std_msgs/msg/String`` holding the same JSON."""
    if message_encoding == "json":
        text = bytes(data).decode("utf-8", errors="replace")
    elif msg is not None and hasattr(msg, "data") and isinstance(msg.data, str):
        text = msg.data
    else:
        raise ValueError("event is neither JSON nor a std_msgs/msg/String")
    try:
        payload = json.loads(text)
    except ValueError as e:
        raise ValueError(f"event is not valid JSON ({e})") from None
    if not isinstance(payload, dict):
        raise ValueError("event JSON is not an object")
    return payload


def event_json_schema_bytes() -> bytes:
    """The events channel's JSON schema, as stored in the file."""
    return json.dumps(EVENT_JSON_SCHEMA, sort_keys=True).encode()


# Fast encoders for the two high-rate streams the writer produces.


def _cdr_pad(out: bytearray, align: int) -> None:
    """Pad to ``align`` bytes, counted from the end of the 4-byte CDR encapsulation header."""
    out.extend(b"\x00" * ((-(len(out) - 4)) % align))


def encode_sens_stream(
    sensors: Sequence[tuple[int, float, str, int, np.ndarray]],
) -> bytes:
    """CDR (little endian) of a ``xela_server_ros2/msg/SensStream`` with empty ``forces``.

    Each sensor is (message, time, model, sensor_pos, counts uint16 [48]). Same bytes as
    mcap-ros2-support's generic encoder (tests check it), about 50x faster.
    """
    out = bytearray(b"\x00\x01\x00\x00")
    out += struct.pack("<I", len(sensors))
    for message, t, model, pos, counts in sensors:
        _cdr_pad(out, 4)
        out += struct.pack("<I", message)
        _cdr_pad(out, 8)
        out += struct.pack("<d", t)
        name = model.encode()
        out += struct.pack("<I", len(name) + 1) + name + b"\x00"
        out += struct.pack("<B", pos)
        _cdr_pad(out, 4)
        out += struct.pack("<I", S.N_TAXELS)
        out += np.asarray(counts, dtype="<u2").tobytes()
        _cdr_pad(out, 4)
        out += struct.pack("<I", 0)
    return bytes(out)


def encode_wrench_stamped(stamp_ns: int, frame_id: str, wrench: np.ndarray) -> bytes:
    """CDR (little endian) of a ``geometry_msgs/msg/WrenchStamped``: header, then force and
    torque as six float64. Same bytes as mcap-ros2-support's generic encoder (tests check it)."""
    out = bytearray(b"\x00\x01\x00\x00")
    name = frame_id.encode()
    out += (
        struct.pack("<iII", stamp_ns // _NS_PER_S, stamp_ns % _NS_PER_S, len(name) + 1)
        + name
        + b"\x00"
    )
    _cdr_pad(out, 8)
    out += struct.pack("<6d", *(float(v) for v in wrench))
    return bytes(out)
