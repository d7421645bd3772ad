"""Image geometry shared by the converters and the raw writers.

**The image rule** (one for both converters). A raw frame of any size becomes the dataset's
square image through a *window*, the part of the frame kept, chosen by the fit:

* ``crop`` (the default): the largest centred square, ``side = min(W, H)`` at
  ``x0 = (W - side) // 2``, ``y0 = (H - side) // 2``. The aspect ratio is kept and a point maps
  as ``x' = (x - x0 + 0.5) * S / side - 0.5`` (likewise ``y``); angles are unchanged. A point
  outside the square has no image to land in: a bad record.
* ``stretch``: the whole frame. Columns and rows scale apart (``S / W`` and ``S / H``), so shapes
  and angles change with the aspect ratio, ``a' = atan2(sy sin a, sx cos a)``; every point
  of the frame is kept.

The window is then resized to ``S x S`` with area interpolation (:func:`sample_image`), points by
:func:`sample_points`, angles by :func:`sample_angle`.

Pixel coordinates follow OpenCV: pixel centres sit at integer coordinates, ``x`` is the column and
``y`` the row, and the image spans ``[-0.5, W - 0.5]`` horizontally. Resizing a ``W``-wide image
to ``w`` columns maps a point as ``x' = (x + 0.5) * w / W - 0.5``, the same correspondence
``cv2.resize`` uses between pixel centres.

The converters downscale with OpenCV's area interpolation (DESIGN section 4). The raw writers go
the other way: :func:`area_preimage` builds a larger image whose area downscale gives back the
dataset's image, so that a round trip through a raw layout loses as little as the 8-bit rounding
of the larger image allows.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import cast

import numpy as np

from vtdata.errors import VtDataError

IMAGE_FITS = ("crop", "stretch")
DEFAULT_IMAGE_FIT = "crop"

# The rule in words, for data cards and help pages.
FIT_DESCRIPTIONS = {
    "crop": "the largest centred square of each raw image is cut out (aspect ratio kept) and"
    " resized to the stored size with OpenCV's area interpolation; the point is shifted by the"
    " square's corner and scaled with it, angles are unchanged",
    "stretch": "each whole raw image is resized to the stored size with OpenCV's area"
    " interpolation, changing its aspect ratio; the point's x and y are scaled apart and angles"
    " turned with them",
}


@dataclass(frozen=True)
class Window:
    """The part of a frame that becomes the sample image: columns ``x0 .. x0 + width - 1`` and
    rows ``y0 .. y0 + height - 1`` (px)."""

    x0: int
    y0: int
    width: int
    height: int

    def contains(self, x: float, y: float) -> bool:
        """Whether the point (x = column, y = row, px in the frame) lies in the window (pixel
        edges included)."""
        return (
            self.x0 - 0.5 <= x <= self.x0 + self.width - 0.5
            and self.y0 - 0.5 <= y <= self.y0 + self.height - 0.5
        )

    def describe(self) -> str:
        return f"x0={self.x0}, y0={self.y0}, {self.width}x{self.height} px"


def check_fit(fit: str) -> str:
    """``fit`` itself when it is one of :data:`IMAGE_FITS`, else a VtDataError naming them."""
    if fit not in IMAGE_FITS:
        raise VtDataError(f"image fit {fit!r} is unknown: expected {' or '.join(IMAGE_FITS)}")
    return fit


def image_window(width: int, height: int, fit: str = DEFAULT_IMAGE_FIT) -> Window:
    """The window of a ``width`` x ``height`` frame that ``fit`` keeps (module docstring)."""
    if check_fit(fit) == "stretch":
        return Window(0, 0, width, height)
    side = min(width, height)
    return Window((width - side) // 2, (height - side) // 2, side, side)


def sample_image(image: np.ndarray, window: Window, size: int) -> np.ndarray:
    """The window of ``image`` (uint8 [H, W] or [H, W, C]) resized to ``size`` x ``size`` with
    area interpolation. A window that leaves the image raises ValueError."""
    h, w = image.shape[:2]
    x0, y0 = window.x0, window.y0
    if x0 + window.width > w or y0 + window.height > h:
        raise ValueError(f"the image window ({window.describe()}) exceeds the {w}x{h} px frame")
    part = image[y0 : y0 + window.height, x0 : x0 + window.width]
    return resize_area(part, (size, size))  # OpenCV reads the window in place (row stride)


def sample_points(points: np.ndarray, window: Window, size: int) -> np.ndarray:
    """Points (x, y px in the frame, float [..., 2]) in the ``size`` x ``size`` sample image:
    shifted by the window's origin, then scaled as :func:`scale_points`; float64."""
    p = np.asarray(points, dtype=np.float64) - np.array([window.x0, window.y0])
    return scale_points(p, (window.height, window.width), (size, size))


def sample_angle(angle: np.ndarray | float, window: Window, size: int) -> np.ndarray:
    """Direction angles (rad, image frame) in the sample image (:func:`scale_angle`)."""
    return scale_angle(np.asarray(angle), (window.height, window.width), (size, size))


def resize_area(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize ``image`` (uint8 [H, W] or [H, W, C]) to ``size`` = (rows, columns) with OpenCV's
    area interpolation (pixel-area averaging when shrinking)."""
    import cv2  # here, not at the top: the CLI reads this module's names for its --help

    rows, cols = size
    if image.shape[0] == rows and image.shape[1] == cols:
        return np.ascontiguousarray(image)
    return cv2.resize(image, (cols, rows), interpolation=cv2.INTER_AREA)


def scale_points(
    points: np.ndarray, src_size: tuple[int, int], dst_size: tuple[int, int]
) -> np.ndarray:
    """Map points (x = column, y = row, px) from an image of ``src_size`` = (rows, columns) to the
    same image resized to ``dst_size``: ``x' = (x + 0.5) * W' / W - 0.5``, likewise for ``y``.

    ``points`` is float [..., 2]; the result is float64 of the same shape.
    """
    p = np.asarray(points, dtype=np.float64)
    scale = np.array([dst_size[1] / src_size[1], dst_size[0] / src_size[0]])
    return (p + 0.5) * scale - 0.5


def scale_angle(
    angle: np.ndarray, src_size: tuple[int, int], dst_size: tuple[int, int]
) -> np.ndarray:
    """Direction angles (rad, image frame) after resizing ``src_size`` to ``dst_size``.

    A direction (cos a, sin a) becomes (sx cos a, sy sin a) with sx, sy the column and row scale
    factors, so ``a' = atan2(sy sin a, sx cos a)``; equal factors leave the angle unchanged.
    """
    a = np.asarray(angle, dtype=np.float64)
    sx = dst_size[1] / src_size[1]
    sy = dst_size[0] / src_size[0]
    if np.isclose(sx, sy, rtol=1e-12, atol=0.0):
        return a
    return np.arctan2(sy * np.sin(a), sx * np.cos(a))


@lru_cache(maxsize=16)
def _area_weights(n_src: int, n_dst: int) -> np.ndarray:
    """OpenCV's area-interpolation weights from ``n_src`` to ``n_dst`` samples, float64
    [n_dst, n_src] (each row sums to 1), read off by resizing an identity matrix."""
    import cv2

    eye = np.eye(n_src, dtype=np.float32)
    resized = cv2.resize(eye, (n_dst, n_src), interpolation=cv2.INTER_AREA)  # [n_src, n_dst]
    return resized.T.astype(np.float64)


@lru_cache(maxsize=16)
def _area_inverse(n_src: int, n_dst: int) -> np.ndarray:
    """Minimum-norm right inverse of the area weights D [n_dst, n_src]: U = Dᵀ (D Dᵀ)⁻¹,
    float32 [n_src, n_dst], so that D U = I."""
    d = _area_weights(n_src, n_dst)
    return (d.T @ np.linalg.inv(d @ d.T)).astype(np.float32)


def _matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """float32 matrix product through OpenCV."""
    import cv2

    gemm = cast(Callable[..., np.ndarray], cv2.gemm)
    return np.asarray(gemm(a, b, 1.0, None, 0.0))


def area_preimage(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """An upscaled copy of ``image`` (uint8 [h, w, C]) of ``size`` = (rows, columns) whose OpenCV
    area downscale back to (h, w) reproduces ``image``.

    Area downscaling is the separable linear map ``x = Dr u Dcᵀ``; the preimage is the
    minimum-norm solution ``u = Ur x Ucᵀ`` with ``U = Dᵀ (D Dᵀ)⁻¹``, rounded and clipped to
    [0, 255]. Rounding alone moves the downscaled value by less than half a level, so it comes
    back exact; only where the solution leaves [0, 255] (a hard edge between near-black and
    near-white) does clipping leave an error, a few levels at those pixels.
    """
    rows, cols = size
    h, w = image.shape[:2]
    if (h, w) == (rows, cols):
        return np.ascontiguousarray(image)
    if rows < h or cols < w:
        raise ValueError(f"area_preimage upscales only: {(h, w)} -> {(rows, cols)}")
    ur = _area_inverse(rows, h)  # [rows, h]
    uc = _area_inverse(cols, w)  # [cols, w]
    x = image.astype(np.float32).reshape(h, w, -1)
    # cv2.gemm rather than numpy's BLAS: these products are small, and a threaded BLAS on a
    # busy machine spends more time synchronising than multiplying.
    tall = _matmul(ur, x.reshape(h, -1)).reshape(rows, w, -1)  # (rows, w, C)
    uct = np.ascontiguousarray(uc.T)
    up = np.stack(
        [_matmul(np.ascontiguousarray(tall[:, :, c]), uct) for c in range(tall.shape[2])], axis=-1
    )  # (rows, cols, C)
    out = np.clip(np.rint(up), 0, 255).astype(np.uint8)
    return out.reshape((rows, cols, *image.shape[2:]))
