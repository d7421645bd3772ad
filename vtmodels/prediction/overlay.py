"""Pictures of an affordance map: a JET heat map over the image, as in the paper's figures.

Plain arrays in, plain arrays out (numpy and OpenCV only): an image uint8 ``[H, W, 3]`` RGB and a
map float ``[H, W]`` in ``[0, 1]`` on the same pixel grid.

Colour (paper section III-A: "visualized by applying COLORMAP_JET wherefrom red to blue correspond
to probability from high to low"): the map value ``v`` becomes the level ``round(255 v)`` and
OpenCV's ``COLORMAP_JET`` colour of that level, which is, to half a level,

    x = level / 255,  R = clip(1.5 - |4x - 3|),  G = clip(1.5 - |4x - 2|),  B = clip(1.5 - |4x - 1|)

(dark blue ``(0, 0, 128)`` at 0, green near 0.5, dark red ``(128, 0, 0)`` at 1). Values are the
model's probabilities as they are, so colours compare across images; ``normalize=True`` stretches
the map's own range to ``[0, 1]`` first.

Overlay: ``out = round((1 - alpha) * image + alpha * jet)`` per channel (``alpha`` 0.5 by
default), computed on the map's grid and then enlarged ``scale`` times by pixel repetition, so
each map pixel is a ``scale x scale`` block of one colour.

Marks, drawn after enlarging: the argmax as a white ring (on a black one 2 px wider) of radius
``(radius + 1) * scale`` around the argmax pixel's centre (its own block stays uncovered, so the
colour there is the map's); explorations on the same view as green (success) or red (failure)
rings of radius ``radius * scale``, the exploration disk of the paper. A pixel ``(x, y)`` of the
map grid has its centre at ``((x + 0.5) * scale - 0.5, (y + 0.5) * scale - 0.5)`` in the
enlarged picture.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

ALPHA = 0.5  # weight of the heat map in the blend
ARGMAX_RGB = (255, 255, 255)
OUTLINE_RGB = (0, 0, 0)
SUCCESS_RGB = (0, 255, 0)
FAILURE_RGB = (255, 0, 0)
_SHIFT = 4  # sub-pixel bits of cv2.circle centres


def map_levels(amap: np.ndarray, normalize: bool = False) -> np.ndarray:
    """The map as uint8 levels ``round(255 v)`` (``v`` clipped to ``[0, 1]``); with ``normalize``,
    ``v = (m - min) / (max - min)`` first (a constant map gives level 0)."""
    m = np.asarray(amap, dtype=np.float64)
    if normalize:
        lo, hi = float(m.min()), float(m.max())
        m = (m - lo) / (hi - lo) if hi > lo else np.zeros_like(m)
    return np.rint(np.clip(m, 0.0, 1.0) * 255.0).astype(np.uint8)


def jet_colours(levels: np.ndarray) -> np.ndarray:
    """OpenCV's ``COLORMAP_JET`` of uint8 ``levels [H, W]`` as RGB uint8 ``[H, W, 3]``."""
    bgr = cv2.applyColorMap(np.ascontiguousarray(levels, dtype=np.uint8), cv2.COLORMAP_JET)
    return np.ascontiguousarray(bgr[..., ::-1])


def blend(image: np.ndarray, colours: np.ndarray, alpha: float = ALPHA) -> np.ndarray:
    """``round((1 - alpha) * image + alpha * colours)``, uint8 ``[H, W, 3]``."""
    mixed = (1.0 - alpha) * image.astype(np.float64) + alpha * colours.astype(np.float64)
    return np.clip(np.rint(mixed), 0, 255).astype(np.uint8)


def enlarge(image: np.ndarray, scale: int) -> np.ndarray:
    """Each pixel repeated into a ``scale x scale`` block."""
    return np.ascontiguousarray(np.repeat(np.repeat(image, scale, axis=0), scale, axis=1))


def _centre(point: Sequence[float], scale: int) -> tuple[int, int]:
    """Fixed-point cv2 centre of map-grid point ``(x, y)`` in the enlarged picture."""
    one = 1 << _SHIFT
    return (
        round(((float(point[0]) + 0.5) * scale - 0.5) * one),
        round(((float(point[1]) + 0.5) * scale - 0.5) * one),
    )


def ring(
    picture: np.ndarray,
    point: Sequence[float],
    radius_px: float,
    rgb: tuple[int, int, int],
    scale: int,
    extra_width: int = 0,
) -> None:
    """Draw a ring of ``radius_px`` map pixels around map-grid ``point`` into ``picture`` (the
    enlarged RGB picture, modified in place); line width ``max(1, scale // 2) + extra_width``."""
    cv2.circle(
        picture,
        _centre(point, scale),
        round(radius_px * scale * (1 << _SHIFT)),
        rgb,
        thickness=max(1, scale // 2) + extra_width,
        lineType=cv2.LINE_AA,
        shift=_SHIFT,
    )


def affordance_overlay(
    image: np.ndarray,
    amap: np.ndarray,
    *,
    scale: int = 4,
    alpha: float = ALPHA,
    normalize: bool = False,
    argmax: Sequence[float] | None = None,
    explorations: Sequence[tuple[float, float, bool]] = (),
    radius: float = 5.0,
) -> np.ndarray:
    """The JET overlay of ``amap`` on ``image`` enlarged ``scale`` times, uint8
    ``[H * scale, W * scale, 3]`` RGB, with the marks of the module docstring: ``argmax``
    (x, y) and ``explorations`` as (x, y, success), in map-grid pixels; ``radius`` in map pixels."""
    if image.shape[:2] != amap.shape:
        raise ValueError(f"image {image.shape[:2]} and map {amap.shape} differ in size")
    if scale < 1:
        raise ValueError(f"scale {scale}: expected at least 1")
    picture = enlarge(blend(image, jet_colours(map_levels(amap, normalize)), alpha), scale)
    for x, y, success in explorations:
        ring(picture, (x, y), radius, SUCCESS_RGB if success else FAILURE_RGB, scale)
    if argmax is not None:
        # A dark ring under the white one keeps the mark visible on pale and on dark maps.
        ring(picture, argmax, radius + 1.0, OUTLINE_RGB, scale, extra_width=2)
        ring(picture, argmax, radius + 1.0, ARGMAX_RGB, scale)
    return picture


def tile_row(images: Sequence[np.ndarray], scale: int = 1) -> np.ndarray:
    """Images of one size side by side, each enlarged ``scale`` times, uint8."""
    if not images:
        raise ValueError("no images to tile")
    return np.concatenate([enlarge(im, scale) for im in images], axis=1)


def encode_png(rgb: np.ndarray) -> bytes:
    """PNG bytes of an RGB uint8 picture."""
    ok, png = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise ValueError("OpenCV could not encode the PNG")
    return png.tobytes()
