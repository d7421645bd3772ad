"""Where things are in a ROS 2 robot log: default topics, the converter's timing defaults,
the :class:`LogLayout` a ``--topics MAP.toml`` describes, and the camera crop."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from vtdata.convert.imaging import DEFAULT_IMAGE_FIT, Window, check_fit, image_window
from vtdata.convert.toml_maps import check_keys, read_toml, string_table
from vtdata.errors import VtDataError

CAMERA_TOPIC = "/camera/color/image_raw"
COMPRESSED_CAMERA_TOPIC = CAMERA_TOPIC + "/compressed"
FT_TOPIC = "/robotiq_ft_wrench"
TACTILE_TOPIC = "/xServTopic"
EVENTS_TOPIC = "/vt/exploration"

# Converter defaults (also what the writer's timing is built around).
TOLERANCE_S = 0.02  # nearest message within 20 ms: two periods of a 100 Hz stream
PRE_CONTACT_S = 0.2  # tare over the 0.2 s before contact (20 frames at 100 Hz)
HISTORY_S = 10.0  # an event may be logged up to this long after its pre-contact window
MAX_IMAGE_AGE_S = 5.0  # the sample image is at most this old at contact
MAX_TRIAL_S = 60.0  # t_end - t_contact above this is a bad event
REORDER_SLACK_S = 0.5  # messages may arrive this far out of log-time order

NS = 1_000_000_000  # nanoseconds per second: log times are integer ns

# --------------------------------------------------------------------------------------------
# Layout of a log


@dataclass(frozen=True)
class LogLayout:
    """Which topics hold what, which tactile sensor to read, and the camera crop.

    ``image`` lists candidate topics, the first one present is used. ``tactile_sensor_pos``
    picks a sensor of the ``SensStream`` by its ``sensor_pos`` (None: the first listed).
    ``crop`` = (x0, y0, side) in camera pixels; None applies ``fit``, the image rule of
    :mod:`vtdata.convert.imaging` (``crop``: the centred square, ``stretch``: the whole frame;
    set by ``--image-fit``). From TOML
    (``--topics MAP.toml``)::

        [topics]
        image = "/camera/color/image_raw/compressed"
        ft = "/ft_sensor/wrench"
        tactile = "/xServTopic"
        events = "/vt/exploration"
        [tactile]
        sensor_pos = 1
        [image]
        crop = [80, 0, 480]
    """

    image: tuple[str, ...] = (CAMERA_TOPIC, COMPRESSED_CAMERA_TOPIC)
    ft: str = FT_TOPIC
    tactile: str = TACTILE_TOPIC
    events: str = EVENTS_TOPIC
    tactile_sensor_pos: int | None = None
    crop: tuple[int, int, int] | None = None
    fit: str = DEFAULT_IMAGE_FIT

    def __post_init__(self) -> None:
        check_fit(self.fit)

    def window(self, width: int, height: int) -> Window:
        """The part of a ``width`` x ``height`` camera frame that becomes the sample image."""
        if self.crop is not None:
            x0, y0, side = self.crop
            return Window(x0, y0, side, side)
        return image_window(width, height, self.fit)

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> LogLayout:
        """Read a topic map; unknown keys are errors naming the file and the key."""
        data = read_toml(path)
        check_keys(path, data, ("topics", "tactile", "image"), "the top level")
        topics = string_table(path, data.get("topics", {}), "[topics]")
        check_keys(path, topics, ("image", "ft", "tactile", "events"), "[topics]")
        tactile = data.get("tactile", {})
        image = data.get("image", {})
        if not isinstance(tactile, Mapping) or not isinstance(image, Mapping):
            raise VtDataError(f"{path}: [tactile] and [image] must be tables")
        check_keys(path, tactile, ("sensor_pos",), "[tactile]")
        check_keys(path, image, ("crop",), "[image]")
        pos = tactile.get("sensor_pos")
        if pos is not None and (isinstance(pos, bool) or not isinstance(pos, int) or pos < 0):
            raise VtDataError(f"{path}: [tactile] sensor_pos is {pos!r}, expected an integer")
        crop = image.get("crop")
        if crop is not None:
            if (
                not isinstance(crop, list)
                or len(crop) != 3
                or not all(isinstance(c, int) and not isinstance(c, bool) for c in crop)
                or crop[0] < 0
                or crop[1] < 0
                or crop[2] < 1
            ):
                raise VtDataError(
                    f"{path}: [image] crop is {crop!r}, expected [x0, y0, side] in camera pixels"
                )
            crop = (crop[0], crop[1], crop[2])
        base = cls()
        return cls(
            image=(topics["image"],) if "image" in topics else base.image,
            ft=topics.get("ft", base.ft),
            tactile=topics.get("tactile", base.tactile),
            events=topics.get("events", base.events),
            tactile_sensor_pos=pos,
            crop=crop,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "image": list(self.image),
            "ft": self.ft,
            "tactile": self.tactile,
            "events": self.events,
            "tactile_sensor_pos": self.tactile_sensor_pos,
            "crop": None if self.crop is None else list(self.crop),
            "fit": self.fit,
        }


def centred_square(width: int, height: int) -> tuple[int, int, int]:
    """The largest centred square of a ``width`` x ``height`` image: (x0, y0, side) px."""
    w = image_window(width, height, "crop")
    return (w.x0, w.y0, w.width)
