"""The flips of an episode: horizontal and vertical mirrors of the whole scene (paper III-A),
applied to points, angles, the wrist F/T and the rotational affordances alike, and the quarter
turns of push episodes. The rules and why they hold are in :mod:`vtdata.fewshot.episodes`;
``tests/test_mirror.py`` checks them on mirrored and turned scenes.
"""

from __future__ import annotations

import numpy as np

from vtdata import schema as S

# The wrist F/T (Fx Fy Fz Tx Ty Tz, tool frame) of the mirrored scene, tool x mirrored with it.
FT_MIRROR = np.array([1, -1, 1, -1, 1, -1], dtype=np.float32)
# The same wrench read by the tool turned by pi about its z axis (x and y reversed).
FT_TURN = np.array([-1, -1, 1, -1, -1, 1], dtype=np.float32)
# One flip swaps the rotational affordances: index of each affordance in the mirrored scene.
MIRRORED_AFFORDANCE = np.array(
    [S.AFFORDANCES.index(a) for a in ("grasp", "push_translate", "push_ccw", "push_cw")]
)
# --------------------------------------------------------------------------------------------
# Flips


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to ``[-pi, pi)``, float32."""
    a = np.asarray(angle, dtype=np.float64)
    return (np.mod(a + np.pi, 2 * np.pi) - np.pi).astype(np.float32)


def flip_points(
    points: np.ndarray,
    horizontal: bool | np.ndarray,
    vertical: bool | np.ndarray,
    size: tuple[int, int],
) -> np.ndarray:
    """Points ``[..., 2]`` (x = column, y = row) after the flips: ``x -> W-1-x``, ``y -> H-1-y``.

    ``horizontal``/``vertical``: one bool, or bools broadcastable to ``points[..., 0]``. float32.
    """
    h, w = size
    p = np.array(points, dtype=np.float32, copy=True)
    p[..., 0] = np.where(horizontal, (w - 1) - p[..., 0], p[..., 0])
    p[..., 1] = np.where(vertical, (h - 1) - p[..., 1], p[..., 1])
    return p


def flip_angles(
    angle: np.ndarray, horizontal: bool | np.ndarray, vertical: bool | np.ndarray
) -> np.ndarray:
    """Angles (rad) after the flips: horizontal ``a -> pi - a``, vertical ``a -> -a``, wrapped to
    ``[-pi, pi)``. ``horizontal``/``vertical``: bools broadcastable to ``angle``. float32."""
    a = np.asarray(angle, dtype=np.float64)
    a = np.where(horizontal, np.pi - a, a)
    a = np.where(vertical, -a, a)
    return wrap_angle(a)


def single_flips_keep_axis(axis: float | None) -> bool:
    """Whether one horizontal or one vertical flip maps a fixed closing axis onto itself (the
    axis lies at a multiple of pi/2); True without a fixed axis (angles are then flipped)."""
    if axis is None:
        return True
    q = float(axis) / (np.pi / 2)
    return abs(q - round(q)) < 1e-6


def onto_axis(
    angle: np.ndarray, grasp: bool | np.ndarray, axis: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """Flipped grasp angles back onto the dataset's fixed closing ``axis`` (None: unchanged).

    A flip that reverses the axis gives the same grasp with the tool turned by pi. Returns
    (turned: bool ``[...]``, the grasps at that turn; angles float32 ``[...]``, grasps at
    ``axis``)."""
    angle = np.asarray(angle, dtype=np.float32)
    grasp = np.broadcast_to(np.asarray(grasp, dtype=bool), angle.shape)
    if axis is None:
        return np.zeros(angle.shape, dtype=bool), angle
    off = np.abs(wrap_angle(angle.astype(np.float64) - axis))  # 0 or pi for a kept axis
    turned = grasp & (off > np.pi / 2)
    return turned, np.where(grasp, wrap_angle(np.array(axis)), angle).astype(np.float32)


def ft_flip_signs(odd: bool | np.ndarray, turned: bool | np.ndarray) -> np.ndarray:
    """Per-component signs ``[..., 6]`` that take the recorded F/T to the flipped episode's:
    :data:`FT_MIRROR` where the scene was mirrored (``odd``: one flip, not two), times
    :data:`FT_TURN` where the grasp was turned back onto its fixed axis (:func:`onto_axis`)."""
    odd = np.asarray(odd, dtype=bool)[..., None]
    turned = np.asarray(turned, dtype=bool)[..., None]
    one = np.ones(6, dtype=np.float32)
    return np.where(odd, FT_MIRROR, one) * np.where(turned, FT_TURN, one)


# --------------------------------------------------------------------------------------------
# Quarter turns of push episodes

TURNED_FIELDS = (
    "query_image",
    "support_image",
    "support_mask",
    "query_table",
    "query_object",
    "support_object",
)


def turn_points(points: np.ndarray, k: int, size: tuple[int, int]) -> np.ndarray:
    """Points ``[..., 2]`` (x = column, y = row) after ``k`` quarter turns of a square image as
    ``np.rot90(image, k)`` makes them: each turn ``(x, y) -> (y, W-1-x)``. float32."""
    h, w = size
    if h != w:
        raise ValueError(f"quarter turns need a square image, got {h}x{w}")
    p = np.asarray(points, dtype=np.float64)
    for _ in range(k % 4):
        p = np.stack([p[..., 1], (w - 1) - p[..., 0]], axis=-1)
    return p.astype(np.float32)


def turn_episodes(batch: dict[str, np.ndarray], turns: np.ndarray, size: tuple[int, int]) -> None:
    """Turn the episodes of an assembled batch in place, episode ``b`` by ``turns[b]`` quarter
    turns: the images, masks and the table mask (``np.rot90`` over the last two axes), the
    query's point, and every angle (``a -> a - k pi / 2``: a turn maps +x onto -y). Labels and
    touch stay: pushing is the same physics in any direction, and the wrist F/T and the tactile
    pad are read in the push's own frame (``tests/test_mirror.py`` tries turned scenes)."""
    for k in (1, 2, 3):
        on = turns == k
        if not on.any():
            continue
        for key in TURNED_FIELDS:
            if key in batch:
                batch[key][on] = np.rot90(batch[key][on], k, axes=(-2, -1))
        for key in ("query_point", "support_point"):
            if key in batch:
                batch[key][on] = turn_points(batch[key][on], k, size)
        for key in ("query_angle", "support_angle"):
            batch[key][on] = wrap_angle(batch[key][on] - k * np.pi / 2)
