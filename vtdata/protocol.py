"""How a dataset's actions were aimed: the closing axis and the push direction.

An affordance map has one value per pixel and no axis, so a pixel's label is a function of
(configuration, pose, pixel) only when the explorer aims every action by a fixed rule (DESIGN 5).
The simulator's rule is written into the dataset's provenance under ``"explorer"``:

* ``closing_axis_rad``: every grasp closes along this one axis of the image frame (the camera
  rides on the hand, paper III-B); for a suction cup, which has no axis, the tool frame's x axis;
* ``push_direction``: ``"inward normal"``, a push goes along the inward normal of the face it
  touches, so its direction is a function of its point.

Converted robot logs carry their recorded angles instead and no such rule: :func:`closing_axis`
returns None for them, and the map then assumes what the recording did.
"""

from __future__ import annotations

import math
from typing import Any

EXPLORER_KEY = "explorer"
PUSH_INWARD_NORMAL = "inward normal"


def explorer_provenance(closing_axis_rad: float, has_push: bool) -> dict[str, Any]:
    """The ``"explorer"`` provenance entry of a simulated dataset."""
    return {
        "closing_axis_rad": float(closing_axis_rad),
        "push_direction": PUSH_INWARD_NORMAL if has_push else None,
    }


def closing_axis(ds: Any) -> float | None:
    """The dataset's fixed grasp axis (rad, image frame), or None when its grasps keep their
    recorded angles (converted data)."""
    prov = getattr(ds, "provenance", None) or {}
    explorer = prov.get(EXPLORER_KEY) if isinstance(prov, dict) else None
    if not isinstance(explorer, dict):
        return None
    axis = explorer.get("closing_axis_rad")
    return float(axis) if isinstance(axis, int | float) and math.isfinite(axis) else None


def suction(ds: Any) -> bool:
    """Whether the dataset's grasps are a suction cup's (a YCBUSR release, or a simulated
    profile with a cup): the grasp then turns on the mass's distance from the cup, not on its
    lever arm about a closing axis."""
    if getattr(ds, "source", None) == "ycbusr":
        return True
    prov = getattr(ds, "provenance", None) or {}
    params = prov.get("parameters") if isinstance(prov, dict) else None
    return isinstance(params, dict) and isinstance(params.get("suction"), dict)


def describe(ds: Any) -> str:
    """One line for ``vt info`` and the data cards."""
    axis = closing_axis(ds)
    if axis is None:
        return "angles as recorded (no fixed closing axis)"
    text = f"grasps close along a fixed image axis of {math.degrees(axis):.1f} deg"
    prov = getattr(ds, "provenance", None) or {}
    if prov.get(EXPLORER_KEY, {}).get("push_direction") == PUSH_INWARD_NORMAL:
        text += "; pushes go along the inward normal of the touched face"
    return text
