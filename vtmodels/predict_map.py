"""One affordance map for one image: a checkpoint, previous explorations and a query image.

What ``vt predict RUN/ IMAGE --affordance grasp --explorations EXP.json -o MAP.png`` does
(paper section III-A: "given an object with unknown configuration", the map is predicted from the
query image, the affordance type and the previous explorations of the same object).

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
``ft+tactile`` (the mid frame is the model's 48-d input, :data:`vtdata.episodes.TACTILE_FRAME`);
a reading the checkpoint does not use may be left out. Any other key is an error (a misspelt
``sucess`` would otherwise be ignored silently). Images of any size and format OpenCV reads are
resized to 88 x 88 with area interpolation and their points mapped with
``x' = (x + 0.5) * 88 / W - 0.5`` (as the converters do, :mod:`vtdata.convert.imaging`).

**The model's input** is built by the episode loader itself: the query and the explorations
become a small in-memory :class:`vtdata.store.Dataset` (one configuration, the affordance's
action, each exploration's outcome the one that counts as success or failure for the
affordance), and :class:`vtdata.episodes.EpisodeDataset` with the checkpoint's touch statistics
assembles the one episode (support disks green/red, masks, standardised touch, affordance
one-hot) exactly as in training and scoring, without flips.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from vtdata import schema as S
from vtdata.atomic import temp_beside, write_text_atomic
from vtdata.contact_sheet import config_index
from vtdata.convert.imaging import resize_area, scale_points
from vtdata.episodes import EpisodeDataset, EpisodeList, episode_loader
from vtdata.errors import VtError
from vtdata.jsonfile import read_json
from vtdata.store import Dataset, affordance_labels
from vtdata.touch import TACTILE_FRAME, TOUCH_DIM, TouchStats
from vtmodels import overlay
from vtmodels.checkpoint import META_FILE, VtCheckpointError, checkpoint_folder, load_checkpoint
from vtmodels.registry import MODELS, AffordanceModel

log = logging.getLogger(__name__)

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
# Outcome codes that count as failure for every affordance: grasp 0 = fail, push 0 = mixed.
FAILURE_OUTCOME = 0

Batch = dict[str, torch.Tensor]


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
# The episode


def episode_dataset(
    query_image: np.ndarray, explorations: Sequence[Exploration], affordance: str
) -> Dataset:
    """The query (sample 0) and the explorations (samples 1..k) as one configuration of one
    object, every sample of the affordance's action; an exploration's outcome is the one that
    counts as success for ``affordance``, or 0 (a failure for every affordance). The query's own
    outcome, point and readings are placeholders the model does not read."""
    action, success_outcome = S.AFFORDANCE_RULES[affordance]
    n = 1 + len(explorations)
    nan_ft = np.full(len(S.FT_COMPONENTS), np.nan, np.float32)
    nan_tactile = np.full((S.N_TACTILE_FRAMES, S.TACTILE_DIM), np.nan, np.float32)
    ft = np.stack(
        [np.zeros_like(nan_ft)] + [nan_ft if e.ft is None else e.ft for e in explorations]
    )
    tactile = np.stack(
        [np.zeros_like(nan_tactile)]
        + [nan_tactile if e.tactile is None else e.tactile for e in explorations]
    )
    return Dataset(
        name="explorations",
        source="sim",  # a valid source code; these samples are the user's, see provenance
        object_names=["query"],
        config_object=np.zeros(1, np.int16),
        config_names=["query/explored"],
        config_com=np.full((1, 2), np.nan, np.float32),
        image=np.stack([query_image] + [e.image for e in explorations]).astype(np.uint8),
        config=np.zeros(n, np.int16),
        action=np.full(n, action, np.int8),
        point=np.stack([np.zeros(2, np.float32)] + [e.point for e in explorations]).astype(
            np.float32
        ),
        angle=np.array([0.0] + [e.angle for e in explorations], np.float32),
        outcome=np.array(
            [FAILURE_OUTCOME]
            + [success_outcome if e.success else FAILURE_OUTCOME for e in explorations],
            np.int8,
        ),
        ft=ft.astype(np.float32),
        tactile=tactile.astype(np.float32),
        pose=np.full((n, 3), np.nan, np.float32),
        provenance={"generator": "vtmodels.predict_map.episode_dataset"},
    )


def episode_batch(
    query_image: np.ndarray,
    explorations: Sequence[Exploration],
    affordance: str,
    modality: str,
    stats: TouchStats,
) -> Batch:
    """The one episode (query, every exploration as a support, ``affordance``) as a Batch of
    size 1, assembled by :class:`vtdata.episodes.EpisodeDataset` and :func:`episode_loader`
    with ``stats`` (the checkpoint's touch statistics) and no flips."""
    ds = episode_dataset(query_image, explorations, affordance)
    k = len(explorations)
    episodes = EpisodeList(
        episodes=[{"query": 0, "supports": list(range(1, k + 1)), "affordance": affordance}],
        k=k,
    )
    data = EpisodeDataset(
        ds,
        np.arange(ds.n_samples),
        k=k,
        modality=modality,
        stats=stats,
        affordances=[affordance],
        augment=False,
        episodes=episodes,
    )
    return next(iter(episode_loader(data, batch_size=1, shuffle=False, seed=0)))


@torch.no_grad()
def run_model(model: AffordanceModel, batch: Batch) -> np.ndarray:
    """The model's map for a batch of one, float32 [88, 88] in [0, 1] (eval mode, fp32)."""
    model.eval()
    device = next(model.parameters()).device
    out = model({k: v.to(device) for k, v in batch.items()})["map"]  # (1, 1, 88, 88)
    return out[0, 0].float().cpu().numpy().astype(np.float32)


# --------------------------------------------------------------------------------------------
# The checkpoint


def load_affordance_model(
    run: str | os.PathLike[str], device: str = "cpu"
) -> tuple[AffordanceModel, dict[str, Any], TouchStats]:
    """(model, checkpoint.json, touch statistics) of an affordance-model checkpoint; a run of
    another kind (location classifier, DQN) or a folder that is no checkpoint raises VtError."""
    if device not in ("cpu", "cuda"):
        raise VtPredictError(f"--device {device!r}: expected cpu or cuda")
    if device == "cuda" and not torch.cuda.is_available():
        raise VtPredictError("--device cuda: no CUDA device is available here; use --device cpu")
    try:
        model, meta = load_checkpoint(run, device=device)
    except VtCheckpointError:
        other = _other_model(run)
        if other is not None and other not in MODELS:
            raise VtPredictError(
                f"{run}: is a {other!r} run; vt predict needs an affordance model checkpoint "
                f"({', '.join(MODELS)}) written by vt train"
            ) from None
        raise
    modality = model.config.modality
    try:
        stats = TouchStats.from_dict(meta.get("touch_stats", {"mean": [], "std": []}))
    except VtError as e:
        raise VtCheckpointError(f"{run}: {META_FILE}: field touch_stats: {e}") from None
    if stats.dim != TOUCH_DIM[modality]:
        raise VtCheckpointError(
            f"{run}: {META_FILE}: field touch_stats has {stats.dim} components, the model's "
            f"modality {modality!r} has {TOUCH_DIM[modality]}"
        )
    return model, meta, stats


def _other_model(run: str | os.PathLike[str]) -> str | None:
    """The ``model`` field of a checkpoint.json at ``run`` that load_checkpoint refused."""
    try:
        folder = checkpoint_folder(run)
        meta = json.loads((folder / META_FILE).read_text(encoding="utf-8"))
    except (VtError, OSError, UnicodeDecodeError, ValueError):
        return None
    name = meta.get("model") if isinstance(meta, dict) else None
    return name if isinstance(name, str) else None


def checkpoint_affordances(model: AffordanceModel, meta: dict[str, Any]) -> list[str]:
    """The affordances a checkpoint answers: those it was trained on (checkpoint.json
    ``affordances``), narrowed to the model's own (the baseline has one)."""
    trained = meta.get("affordances")
    names = [a for a in trained if a in S.AFFORDANCES] if isinstance(trained, list) else []
    names = names or list(S.AFFORDANCES)
    own = model.affordances
    return [a for a in names if own is None or a in own] or list(own or ())


def choose_affordance(requested: str | None, available: Sequence[str], run: str) -> str:
    """``requested`` checked against the schema and the checkpoint; None: the first available."""
    if requested is None:
        return available[0]
    if requested not in S.AFFORDANCES:
        raise VtPredictError(
            f"--affordance {requested!r} is unknown: expected one of {', '.join(S.AFFORDANCES)}"
        )
    if requested not in available:
        raise VtPredictError(
            f"--affordance {requested}: the checkpoint {run} was trained for "
            f"{', '.join(available)} only: choose one of those"
        )
    return requested


# --------------------------------------------------------------------------------------------
# Prediction


@dataclass
class AffordancePrediction:
    """A predicted map and what it was predicted from.

    ``map`` float32 [88, 88] in [0, 1]; ``argmax`` (x, y) px of its highest value (first in
    row-major order on ties) and ``peak`` that value; ``query_image`` uint8 [88, 88, 3] as the
    model saw it; ``support_images`` uint8 [k, 88, 88, 3] as the model saw them (disks drawn);
    ``explorations`` the parsed inputs; ``same_view`` per exploration, whether its 88 x 88 image
    is the query's (then it is marked on the overlay); ``notes`` things worth telling the user.
    """

    map: np.ndarray
    argmax: tuple[int, int]
    peak: float
    affordance: str
    model_name: str
    modality: str
    query_image: np.ndarray
    support_images: np.ndarray
    explorations: list[Exploration]
    same_view: list[bool]
    notes: list[str] = field(default_factory=list)


def predict_explorations(
    model: AffordanceModel,
    stats: TouchStats,
    query_image: np.ndarray,
    explorations: Sequence[Exploration],
    affordance: str,
    model_name: str = "",
) -> AffordancePrediction:
    """The map of ``model`` for ``query_image`` (uint8 [88, 88, 3]) given ``explorations``."""
    modality = model.config.modality
    check_readings(explorations, modality, model_name or type(model).__name__)
    batch = episode_batch(query_image, explorations, affordance, modality, stats)
    amap = run_model(model, batch)
    row, col = np.unravel_index(int(np.argmax(amap)), amap.shape)
    supports = batch["support_image"][0].permute(0, 2, 3, 1).numpy()  # (k, 88, 88, 3) in [0, 1]
    return AffordancePrediction(
        map=amap,
        argmax=(int(col), int(row)),
        peak=float(amap[row, col]),
        affordance=affordance,
        model_name=model_name,
        modality=modality,
        query_image=query_image,
        support_images=np.rint(supports * 255.0).astype(np.uint8),
        explorations=list(explorations),
        same_view=[bool(np.array_equal(e.image, query_image)) for e in explorations],
    )


def predict_map(
    run: str | os.PathLike[str],
    image: str | os.PathLike[str],
    explorations: str | os.PathLike[str],
    affordance: str | None = None,
    device: str = "cpu",
) -> AffordancePrediction:
    """Load the checkpoint at ``run``, read the query ``image`` and the EXP.json file
    ``explorations``, and predict the map of ``affordance`` (default: the checkpoint's first).

    Checked before anything runs: the checkpoint (VtCheckpointError), the affordance, the image
    and every exploration (VtPredictError), each with one line naming the file and the field.
    """
    model, meta, stats = load_affordance_model(run, device)
    name = str(meta.get("model", ""))
    chosen = choose_affordance(affordance, checkpoint_affordances(model, meta), str(run))
    query = to_model_size(read_image(image, what="query image"))
    found = read_explorations(explorations)
    pred = predict_explorations(model, stats, query, found, chosen, model_name=name)
    trained_k = meta.get("k")
    if isinstance(trained_k, int) and trained_k != len(found):
        pred.notes.append(
            f"the checkpoint was trained with k = {trained_k} explorations; this map uses "
            f"{len(found)}"
        )
    if not math.isfinite(pred.peak):
        raise VtError(f"{run}: the model's map is not finite (a corrupt checkpoint?)")
    return pred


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


# --------------------------------------------------------------------------------------------
# Files


@dataclass(frozen=True)
class PredictionFiles:
    """What :func:`write_prediction` wrote: the overlay PNG, the raw map, the supports PNG."""

    overlay: Path
    raw_map: Path
    supports: Path
    size: tuple[int, int]  # overlay (width, height) px


def output_paths(out: str | os.PathLike[str]) -> tuple[Path, Path, Path]:
    """``MAP.png`` -> (``MAP.png``, ``MAP.npy``, ``MAP.explorations.png``)."""
    png = Path(out)
    if png.suffix.lower() != ".png":
        raise VtPredictError(f"{png}: the output must be a .png file name (e.g. map.png)")
    if png.is_dir():
        raise VtPredictError(f"{png}: is a folder, expected a .png file name")
    return png, png.with_suffix(".npy"), png.with_name(f"{png.stem}.explorations.png")


def render_overlay(
    pred: AffordancePrediction,
    scale: int = 4,
    alpha: float = overlay.ALPHA,
    normalize: bool = False,
) -> np.ndarray:
    """The overlay picture of :mod:`vtmodels.overlay` for ``pred``: uint8 [88 s, 88 s, 3] RGB,
    argmax ringed in white, explorations made on the query's own view ringed green/red."""
    marks = [
        (float(e.point[0]), float(e.point[1]), e.success)
        for e, same in zip(pred.explorations, pred.same_view, strict=True)
        if same
    ]
    return overlay.affordance_overlay(
        pred.query_image,
        pred.map,
        scale=scale,
        alpha=alpha,
        normalize=normalize,
        argmax=pred.argmax,
        explorations=marks,
        radius=float(S.MASK_RADIUS_PX),
    )


def write_prediction(
    pred: AffordancePrediction,
    out: str | os.PathLike[str],
    scale: int = 4,
    alpha: float = overlay.ALPHA,
    normalize: bool = False,
) -> PredictionFiles:
    """Write ``MAP.png`` (the overlay, :func:`render_overlay`), ``MAP.npy`` (the raw float32
    [88, 88] map) and ``MAP.explorations.png`` (the support images as the model saw them, side by
    side at the same scale). All three are written to temporary files first and renamed only
    when every one is complete."""
    if scale < 1 or scale > 64:
        raise VtPredictError(f"--scale {scale}: expected an integer from 1 to 64")
    if not 0.0 <= alpha <= 1.0:
        raise VtPredictError(f"--alpha {alpha}: expected a weight in [0, 1]")
    png, npy, strip = output_paths(out)
    picture = render_overlay(pred, scale, alpha, normalize)
    blobs = {
        png: overlay.encode_png(picture),
        strip: overlay.encode_png(overlay.tile_row(list(pred.support_images), scale)),
    }
    png.parent.mkdir(parents=True, exist_ok=True)
    temps: dict[Path, Path] = {}
    try:
        for final, data in blobs.items():
            temps[final] = temp_beside(final)
            temps[final].write_bytes(data)
        temps[npy] = temp_beside(npy)
        with temps[npy].open("wb") as f:
            np.save(f, pred.map.astype(np.float32), allow_pickle=False)
        for final, tmp in temps.items():
            os.replace(tmp, final)
    except BaseException:
        for tmp in temps.values():
            tmp.unlink(missing_ok=True)
        raise
    return PredictionFiles(png, npy, strip, (picture.shape[1], picture.shape[0]))
