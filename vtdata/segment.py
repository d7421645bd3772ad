"""The object's pixels in a top-down image: the table is what the border shows.

Used by the ``centroid`` reference scorer (:mod:`vtmodels.evaluation.reference`) and by training,
where the table around the object is a place where no grasp or push succeeds
(:class:`vtdata.fewshot.episodes.EpisodeDataset`, ``table_margin``).
"""

from __future__ import annotations

import cv2
import numpy as np

# A pixel is the object's when its colour leaves the table's by more than this (8-bit counts)
# across the table colour's direction, or is this much brighter than the table; a shadow only
# darkens the table and passes neither test.
CHROMA_THRESHOLD = 30.0
BRIGHTER_RATIO = 1.12


def object_mask(image: np.ndarray) -> np.ndarray:
    """The object's pixels in an RGB image uint8 [H, W, 3], bool [H, W]: the largest connected
    region that differs from the table colour (the median of the image border)."""
    img = np.asarray(image, dtype=np.float64)
    border = np.concatenate([img[0], img[-1], img[:, 0], img[:, -1]])
    table = np.median(border, axis=0)
    unit = table / max(float(np.linalg.norm(table)), 1e-9)
    along = img @ unit  # brightness along the table colour
    chroma = np.linalg.norm(img - along[..., None] * unit, axis=-1)
    ratio = along / max(float(np.linalg.norm(table)), 1e-9)
    mask = (chroma > CHROMA_THRESHOLD) | (ratio > BRIGHTER_RATIO)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return mask
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return np.asarray(labels == largest)


def table_masks(images: np.ndarray, margin_px: int) -> np.ndarray:
    """Pixels of plain table in RGB images uint8 [n, H, W, 3], bool [n, H, W]: farther than
    ``margin_px`` (chessboard distance) from :func:`object_mask`."""
    objects = np.stack([object_mask(image) for image in images]).reshape(images.shape[:3])
    return tables_around(objects, margin_px)


def tables_around(objects: np.ndarray, margin_px: int) -> np.ndarray:
    """Pixels farther than ``margin_px`` (chessboard distance) from the objects bool [n, H, W]
    (:func:`object_mask` of each image), bool [n, H, W]."""
    kernel = np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8)
    out = np.empty(objects.shape, dtype=bool)
    for i, obj in enumerate(objects):
        out[i] = cv2.dilate(obj.astype(np.uint8), kernel) == 0
    return out
