"""One affordance map for one image: a checkpoint, previous explorations and a query image.

What ``vt predict RUN/ IMAGE --affordance grasp --explorations EXP.json -o MAP.png`` does
(paper section III-A: "given an object with unknown configuration", the map is predicted from the
query image, the affordance type and the previous explorations of the same object).

**EXP.json** lists the previous explorations of the object shown in IMAGE; its format and
reader are in :mod:`vtmodels.prediction.explorations`.

**The model's input** is built by the episode loader itself: the query and the explorations
become a small in-memory :class:`vtdata.store.Dataset` (one configuration, the affordance's
action, each exploration's outcome the one that counts as success or failure for the
affordance), and :class:`vtdata.fewshot.episodes.EpisodeDataset` with the checkpoint's touch
statistics assembles the one episode (support disks green/red, masks, standardised touch, affordance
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

import numpy as np
import torch

from vtdata import schema as S
from vtdata.atomic import temp_beside
from vtdata.errors import VtError
from vtdata.fewshot.episodes import EpisodeDataset, EpisodeList, episode_loader
from vtdata.fewshot.touch import TOUCH_DIM, TouchStats
from vtdata.store import Dataset
from vtmodels.checkpoint import META_FILE, VtCheckpointError, checkpoint_folder, load_checkpoint
from vtmodels.prediction import overlay
from vtmodels.prediction.explorations import (
    Exploration,
    VtPredictError,
    check_readings,
    read_explorations,
    read_image,
    to_model_size,
)
from vtmodels.registry import MODELS, AffordanceModel

log = logging.getLogger(__name__)

# Outcome codes that count as failure for every affordance: grasp 0 = fail, push 0 = mixed.
FAILURE_OUTCOME = 0

Batch = dict[str, torch.Tensor]


# --------------------------------------------------------------------------------------------
# The episode


def episode_dataset(
    query_image: np.ndarray, explorations: Sequence[Exploration], affordance: str
) -> Dataset:
    """The query (sample 0) and the explorations (samples 1..k) as one configuration of one
    object, every sample of the affordance's action; an exploration's outcome is the one that
    counts as success for ``affordance``, or 0 (a failure for every affordance). The query's own
    outcome, point and readings are placeholders the model does not read; its angle is the
    explorations' first (grasps close along one image axis, which the grasp map's rule reads)
    or 0 without any."""
    action, success_outcome = S.AFFORDANCE_RULES[affordance]
    query_angle = float(explorations[0].angle) if explorations else 0.0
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
        angle=np.array([query_angle] + [e.angle for e in explorations], np.float32),
        outcome=np.array(
            [FAILURE_OUTCOME]
            + [success_outcome if e.success else FAILURE_OUTCOME for e in explorations],
            np.int8,
        ),
        ft=ft.astype(np.float32),
        tactile=tactile.astype(np.float32),
        pose=np.full((n, 3), np.nan, np.float32),
        provenance={"generator": "vtmodels.prediction.predict_map.episode_dataset"},
    )


def episode_batch(
    query_image: np.ndarray,
    explorations: Sequence[Exploration],
    affordance: str,
    modality: str,
    stats: TouchStats,
) -> Batch:
    """The one episode (query, every exploration as a support, ``affordance``) as a Batch of
    size 1, assembled by :class:`vtdata.fewshot.episodes.EpisodeDataset` and :func:`episode_loader`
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
    explorations: str | os.PathLike[str] | None,
    affordance: str | None = None,
    device: str = "cpu",
) -> AffordancePrediction:
    """Load the checkpoint at ``run``, read the query ``image`` and the EXP.json file
    ``explorations`` (None: no explorations, the map from the image alone), and predict the map
    of ``affordance`` (default: the checkpoint's first).

    Checked before anything runs: the checkpoint (VtCheckpointError), the affordance, the image
    and every exploration (VtPredictError), each with one line naming the file and the field.
    """
    model, meta, stats = load_affordance_model(run, device)
    name = str(meta.get("model", ""))
    chosen = choose_affordance(affordance, checkpoint_affordances(model, meta), str(run))
    query = to_model_size(read_image(image, what="query image"))
    found = [] if explorations is None else read_explorations(explorations)
    pred = predict_explorations(model, stats, query, found, chosen, model_name=name)
    trained_k, k_min = meta.get("k"), meta.get("k_min", meta.get("k"))
    if isinstance(trained_k, int) and not (
        (k_min if isinstance(k_min, int) else trained_k) <= len(found) <= trained_k
    ):
        trained = f"{k_min}..{trained_k}" if k_min != trained_k else f"{trained_k}"
        pred.notes.append(
            f"the checkpoint was trained with k = {trained} explorations; this map uses "
            f"{len(found)}"
        )
    if not math.isfinite(pred.peak):
        raise VtError(f"{run}: the model's map is not finite (a corrupt checkpoint?)")
    return pred


# --------------------------------------------------------------------------------------------
# Files


@dataclass(frozen=True)
class PredictionFiles:
    """What :func:`write_prediction` wrote: the overlay PNG, the raw map, the supports PNG."""

    overlay: Path
    raw_map: Path
    supports: Path | None  # None: no explorations, nothing to show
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
    """The overlay picture of :mod:`vtmodels.prediction.overlay` for ``pred``: uint8 [88 s, 88 s, 3]
    RGB, argmax ringed in white, explorations made on the query's own view ringed green/red."""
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
    side at the same scale; not written without explorations). All are written to temporary
    files first and renamed only when every one is complete."""
    if scale < 1 or scale > 64:
        raise VtPredictError(f"--scale {scale}: expected an integer from 1 to 64")
    if not 0.0 <= alpha <= 1.0:
        raise VtPredictError(f"--alpha {alpha}: expected a weight in [0, 1]")
    png, npy, strip = output_paths(out)
    picture = render_overlay(pred, scale, alpha, normalize)
    blobs = {png: overlay.encode_png(picture)}
    if len(pred.support_images):
        blobs[strip] = overlay.encode_png(overlay.tile_row(list(pred.support_images), scale))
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
    shown = strip if strip in blobs else None
    return PredictionFiles(png, npy, shown, (picture.shape[1], picture.shape[0]))
