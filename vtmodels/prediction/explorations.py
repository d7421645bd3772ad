"""The explorations file of ``vt predict`` (EXP.json): its format, its reader with one clear
error per bad field, and example files written from a dataset (``vt explorations``).

**EXP.json** (format 1) lists the previous explorations of the object shown in IMAGE::

    {"vt_explorations": 1,                       # optional; 1 when given
     "explorations": [
       {"image": "exp/0001.png",                 # required: the view the exploration was made in
        "point": [212.0, 148.5],                 # required: [x = column, y = row] in px of that
                                                 #   image (pixel centres at integers)
        "success": true,                         # required: did it succeed for the affordance
                                                 #   asked with --affordance (JSON true/false)
        "ft": [0.1, -0.3, 4.2, 0.01, 0.0, 0.002],   # Fx Fy Fz [N], Tx Ty Tz [N·m], tared
        "tactile": [[...48...], [...48...], [...48...]],  # [3, 48] frames (contact, mid, end)
                                                 #   or [48] (the mid frame), N, 4x4 taxels
                                                 #   row-major x (x, y, z), baseline-subtracted
        "angle": 0.52},                          # optional: gripper axis / push direction, rad
       ...],
     "source": {...}}                            # optional, free-form: where they came from

``image`` paths that are not absolute resolve against the folder of EXP.json. ``ft`` is needed
by checkpoints of modality ``ft`` and ``ft+tactile``, ``tactile`` by ``tactile`` and
``ft+tactile`` (the mid frame is the model's 48-d input,
:data:`vtdata.fewshot.touch.TACTILE_FRAME`); a reading the checkpoint does not use may be left out.
Any other key is an error (a misspelt ``sucess`` would otherwise be ignored silently). Images of any
size and format OpenCV reads are resized to 88 x 88 with area interpolation and their points mapped
with ``x' = (x + 0.5) * 88 / W - 0.5`` (as the converters do, :mod:`vtdata.convert.imaging`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vtdata import schema as S
from vtdata.atomic import write_text_atomic
from vtdata.contact_sheet import config_index
from vtdata.convert.imaging import resize_area, scale_points
from vtdata.errors import VtError
from vtdata.fewshot.touch import TACTILE_FRAME
from vtdata.jsonfile import read_json
from vtdata.store import Dataset, affordance_labels
from vtmodels.prediction import overlay

EXPLORATIONS_FORMAT = 1
TOP_LEVEL_FIELDS = ("vt_explorations", "explorations", "source")
REQUIRED_FIELDS = ("image", "point", "success")
OPTIONAL_FIELDS = ("ft", "tactile", "angle")
FIELD_HELP = (
    "image (path), point [x, y] px, success true/false, ft [6] (N, N·m), "
    "tactile [3, 48] or [48] (N), angle (rad, optional)"
)
NEEDS_FT = ("ft", "ft+tactile")
NEEDS_TACTILE = ("tactile", "ft+tactile")


class VtPredictError(VtError):
    """An input of ``vt predict`` (image, explorations, affordance) is missing or malformed."""


# --------------------------------------------------------------------------------------------
# Inputs


def read_image(path: str | os.PathLike[str], what: str = "image") -> np.ndarray:
    """An image file as RGB uint8 ``[H, W, 3]`` (grey and alpha images are converted, 16-bit
    scaled to 8 bits by OpenCV); VtPredictError when it is missing or not an image."""
    p = Path(path)
    if not p.is_file():
        raise VtPredictError(f"{p}: no such {what} file")
    data = np.fromfile(str(p), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None or image.ndim != 3 or image.shape[0] < 1 or image.shape[1] < 1:
        raise VtPredictError(
            f"{p}: not a readable {what} (expected an image file OpenCV decodes: PNG, JPEG, ...)"
        )
    return np.ascontiguousarray(image[..., ::-1])


def to_model_size(image: np.ndarray) -> np.ndarray:
    """``image`` resized to 88 x 88 with OpenCV's area interpolation (as the converters)."""
    return resize_area(image, (S.IMAGE_SIZE, S.IMAGE_SIZE))


@dataclass(frozen=True)
class Exploration:
    """One previous exploration, on the model's 88 x 88 grid.

    ``image`` uint8 [88, 88, 3] RGB; ``point`` float32 [2] (x, y) px; ``success`` for the queried
    affordance; ``ft`` float32 [6] or None; ``tactile`` float32 [3, 48] (NaN frames where only the
    mid frame was given) or None; ``angle`` rad; ``source`` names it in messages.
    """

    image: np.ndarray
    point: np.ndarray
    success: bool
    ft: np.ndarray | None = None
    tactile: np.ndarray | None = None
    angle: float = 0.0
    source: str = "exploration"


def _numbers(value: Any, shape: tuple[int, ...], where: str, unit: str) -> np.ndarray:
    """``value`` as a finite float32 array of ``shape``, or a VtPredictError naming ``where``."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != shape or not np.isfinite(arr).all():
        dims = " x ".join(str(n) for n in shape)
        raise VtPredictError(f"{where} is {_short(value)}, expected {dims} finite numbers ({unit})")
    return arr.astype(np.float32)


def _short(value: Any, n: int = 60) -> str:
    text = json.dumps(value) if not isinstance(value, np.ndarray) else str(value.tolist())
    return text if len(text) <= n else text[: n - 3] + "..."


def _tactile(value: Any, where: str) -> np.ndarray:
    """``[3, 48]`` frames, or one ``[48]`` frame placed as the mid frame (others NaN)."""
    arr = np.asarray(value, dtype=object)
    if arr.shape == (S.TACTILE_DIM,):
        frames = np.full((S.N_TACTILE_FRAMES, S.TACTILE_DIM), np.nan, dtype=np.float32)
        frames[TACTILE_FRAME] = _numbers(value, (S.TACTILE_DIM,), where, "N")
        return frames
    return _numbers(value, (S.N_TACTILE_FRAMES, S.TACTILE_DIM), where, "N")


def parse_exploration(
    entry: Any, where: str, folder: Path, images: dict[Path, np.ndarray] | None = None
) -> Exploration:
    """One EXP.json entry (see the module docstring) as an :class:`Exploration`. ``images``
    caches decoded files by resolved path."""
    if not isinstance(entry, dict):
        raise VtPredictError(f"{where} is {_short(entry)}, expected an object with {FIELD_HELP}")
    unknown = sorted(set(entry) - set(REQUIRED_FIELDS) - set(OPTIONAL_FIELDS))
    if unknown:
        raise VtPredictError(
            f"{where} has unknown field {unknown[0]!r}; the fields are {FIELD_HELP}"
        )
    for name in REQUIRED_FIELDS:
        if entry.get(name) is None:
            raise VtPredictError(
                f"{where} has no field {name!r}; every exploration has {FIELD_HELP}"
            )
    if not isinstance(entry["image"], str) or not entry["image"]:
        raise VtPredictError(f"{where}.image is {_short(entry['image'])}, expected a file path")
    path = Path(entry["image"])
    path = path if path.is_absolute() else folder / path
    cache = images if images is not None else {}
    key = path.resolve()
    if key not in cache:
        cache[key] = read_image(path, what=f"image of {where}")
    full = cache[key]
    h, w = full.shape[:2]
    point = _numbers(entry["point"], (2,), f"{where}.point", "px, [x = column, y = row]")
    if not (-0.5 <= point[0] <= w - 0.5 and -0.5 <= point[1] <= h - 0.5):
        raise VtPredictError(
            f"{where}.point [{point[0]:g}, {point[1]:g}] lies outside its image {path.name} of "
            f"{w} x {h} px (x = column in [0, {w - 1}], y = row in [0, {h - 1}])"
        )
    if not isinstance(entry["success"], bool):
        raise VtPredictError(
            f"{where}.success is {_short(entry['success'])}, expected true or false"
        )
    ft = entry.get("ft")
    tactile = entry.get("tactile")
    angle = entry.get("angle")
    if angle is not None:
        angle = float(_numbers(angle, (), f"{where}.angle", "rad"))
    small = scale_points(point, (h, w), (S.IMAGE_SIZE, S.IMAGE_SIZE)).astype(np.float32)
    return Exploration(
        image=to_model_size(full),
        point=small,
        success=entry["success"],
        ft=None if ft is None else _numbers(ft, (len(S.FT_COMPONENTS),), f"{where}.ft", "N, N·m"),
        tactile=None if tactile is None else _tactile(tactile, f"{where}.tactile"),
        angle=0.0 if angle is None else angle,
        source=where,
    )


def read_explorations(path: str | os.PathLike[str]) -> list[Exploration]:
    """The explorations of an EXP.json file (schema in the module docstring), in file order."""
    p = Path(path)
    doc = read_json(p, "explorations file", error=VtPredictError)
    if not isinstance(doc, dict) or not isinstance(doc.get("explorations"), list):
        raise VtPredictError(
            f'{p}: expected {{"explorations": [...]}}, a list of objects with {FIELD_HELP}'
        )
    version = doc.get("vt_explorations", EXPLORATIONS_FORMAT)
    if version != EXPLORATIONS_FORMAT:
        raise VtPredictError(
            f"{p}: field vt_explorations is {version!r}, expected {EXPLORATIONS_FORMAT}"
        )
    unknown = sorted(set(doc) - set(TOP_LEVEL_FIELDS))
    if unknown:
        raise VtPredictError(
            f"{p}: unknown top-level field {unknown[0]!r}; expected {', '.join(TOP_LEVEL_FIELDS)}"
        )
    if not doc["explorations"]:
        raise VtPredictError(f"{p}: explorations is empty; the model needs at least one")
    images: dict[Path, np.ndarray] = {}
    return [
        parse_exploration(e, f"{p.name}: explorations[{i}]", p.parent, images)
        for i, e in enumerate(doc["explorations"])
    ]


def check_readings(explorations: Sequence[Exploration], modality: str, model: str) -> None:
    """Raise VtPredictError when an exploration lacks a reading that ``modality`` needs."""
    for e in explorations:
        for name, needed, value in (
            ("ft", modality in NEEDS_FT, e.ft),
            ("tactile", modality in NEEDS_TACTILE, e.tactile),
        ):
            if not needed:
                continue
            if value is None:
                raise VtPredictError(
                    f"{e.source} has no field {name!r}, but the checkpoint ({model}, modality "
                    f"{modality}) needs {_readings(modality)} for every exploration: add them, "
                    f"or use a checkpoint whose modality leaves {name} out"
                )
            if name == "tactile" and not np.isfinite(value[TACTILE_FRAME]).all():
                raise VtPredictError(f"{e.source}.tactile: the mid frame is not finite")


def _readings(modality: str) -> str:
    parts = []
    if modality in NEEDS_FT:
        parts.append("ft [6]")
    if modality in NEEDS_TACTILE:
        parts.append("tactile [3, 48] or [48]")
    return " and ".join(parts)


# --------------------------------------------------------------------------------------------
# Example inputs from a dataset


@dataclass(frozen=True)
class ExampleFiles:
    """What :func:`export_explorations` wrote: the query image, EXP.json and the samples used."""

    query_image: Path
    explorations: Path
    query_sample: int
    exploration_samples: list[int]
    n_successful: int


def export_explorations(
    ds: Dataset,
    config: str,
    out_dir: str | os.PathLike[str],
    *,
    affordance: str = "grasp",
    k: int = 5,
    seed: int = 0,
) -> ExampleFiles:
    """Write a ``vt predict`` input from ``k + 1`` samples of configuration ``config`` whose
    action is the affordance's, drawn with ``numpy.random.default_rng(seed)``: the first as
    ``out_dir/query.png``, the others as ``out_dir/views/sample_NNNNNN.png`` listed in
    ``out_dir/exp.json`` with their point, success for ``affordance``, F/T, tactile (left out
    where not recorded) and angle. The query's own point and outcome go in ``source``."""
    if affordance not in S.AFFORDANCES:
        raise VtPredictError(
            f"affordance {affordance!r} is unknown: expected one of {', '.join(S.AFFORDANCES)}"
        )
    if k < 1:
        raise VtPredictError(f"k = {k}: the model needs at least one exploration")
    action = S.AFFORDANCE_RULES[affordance][0]
    c = config_index(ds, config)
    pool = np.flatnonzero((ds.config == c) & (ds.action == action))
    if pool.size < k + 1:
        raise VtPredictError(
            f"{ds.name}: configuration {config!r} has {pool.size} {S.ACTIONS[action]} samples, "
            f"a query and k = {k} explorations need {k + 1}: choose a smaller k"
        )
    chosen = np.random.default_rng(seed).choice(pool, size=k + 1, replace=False)
    query, supports = int(chosen[0]), [int(i) for i in chosen[1:]]
    labels = affordance_labels(ds.action[chosen], ds.outcome[chosen])[
        :, S.AFFORDANCES.index(affordance)
    ]
    out = Path(out_dir)
    (out / "views").mkdir(parents=True, exist_ok=True)
    entries = []
    for i, label in zip(supports, labels[1:].tolist(), strict=True):
        name = f"views/sample_{i:06d}.png"
        (out / name).write_bytes(overlay.encode_png(ds.image[i]))
        entry: dict[str, Any] = {
            "image": name,
            "point": _float32_list(ds.point[i]),
            "success": bool(label),
        }
        if np.isfinite(ds.ft[i]).all():
            entry["ft"] = _float32_list(ds.ft[i])
        if np.isfinite(ds.tactile[i]).all():
            entry["tactile"] = [_float32_list(frame) for frame in ds.tactile[i]]
        entry["angle"] = _float32_list(ds.angle[i : i + 1])[0]
        entries.append(entry)
    doc = {
        "vt_explorations": EXPLORATIONS_FORMAT,
        "explorations": entries,
        "source": {
            "dataset": ds.name,
            "config": config,
            "affordance": affordance,
            "seed": seed,
            "query_sample": query,
            "query_point": _float32_list(ds.point[query]),
            "query_success": bool(labels[0]),
            "exploration_samples": supports,
        },
    }
    query_png = out / "query.png"
    query_png.write_bytes(overlay.encode_png(ds.image[query]))
    exp = out / "exp.json"
    write_text_atomic(exp, _exploration_json(doc))
    return ExampleFiles(query_png, exp, query, supports, int(labels[1:].sum()))


def _float32_list(values: np.ndarray) -> list[float]:
    """float32 values as the shortest decimals that read back to the same float32 (9 digits)."""
    return [float(f"{float(v):.9g}") for v in np.asarray(values, dtype=np.float32).reshape(-1)]


def _exploration_json(doc: dict[str, Any]) -> str:
    """EXP.json text with one exploration per line (readable and diffable)."""
    rows = ",\n  ".join(json.dumps(e) for e in doc["explorations"])
    head = json.dumps({k: v for k, v in doc.items() if k not in ("explorations", "source")})
    return (
        f'{head[:-1]},\n "explorations": [\n  {rows}\n ],\n'
        f' "source": {json.dumps(doc["source"])}}}\n'
    )
