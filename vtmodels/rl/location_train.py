"""Training and scoring the location classifier of :mod:`vtmodels.rl.location`: rendered
image-position pairs, the map's accuracy and IoU against the simulator's regions, the training
loop, and the run folder (``model.safetensors`` + ``checkpoint.json``, nothing pickled).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from vtdata import schema as S
from vtdata.atomic import atomic_path, write_text_atomic
from vtdata.errors import VtError
from vtmodels.rl.location import (
    CROP,
    MODEL_NAME,
    N_REGIONS,
    REGIONS,
    LocationClassifier,
    LocationConfig,
    RegionLabeler,
    RenderingSimulator,
    build_classifier,
    crops_at,
)

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------------
# Data, training, evaluation


@dataclass(frozen=True)
class LocationTrainConfig:
    """Training pairs: ``n_poses`` rendered poses per object, ``n_points`` positions per image
    (half on the object, uniform over its pixels or, with ``balance_regions``, over its regions
    first; ``near_share`` on the background within ``near_px`` of the object; the rest uniform
    over the image). ``augment``: random rotations and mirror images of the crops;
    ``recolour``: their RGB channels shuffled (:func:`shuffle_channels`); ``cosine``:
    the learning rate decays to 0 over the run. ``test_objects`` are held out of training
    entirely (accuracy on unseen shapes); every object also gets ``n_test_poses`` fresh poses
    for the held-out-pose accuracy."""

    n_poses: int = 160
    n_points: int = 32
    n_test_poses: int = 8
    epochs: int = 5
    batch_size: int = 64
    lr: float = 3e-4
    weight_decay: float = 1e-4
    grid_px: int = 4
    near_share: float = 0.25
    near_px: int = 8
    balance_regions: bool = False
    augment: bool = True
    recolour: bool = False
    cosine: bool = True
    test_objects: tuple[str, ...] = ()
    seed: int = 0
    device: str = "cpu"

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["test_objects"] = list(self.test_objects)
        return d


@dataclass
class LocationSamples:
    """Image-position pairs: images uint8 [P, 88, 88, 3], per pair the image index, the point
    (x, y px) and the region label."""

    images: np.ndarray
    image_index: np.ndarray
    points: np.ndarray
    labels: np.ndarray
    objects: list[str] = field(default_factory=list)


def make_location_samples(
    sim: RenderingSimulator,
    objects: Sequence[str],
    n_poses: int,
    n_points: int,
    rng: np.random.Generator,
    near_share: float = 0.0,
    near_px: int = 8,
    balance_regions: bool = False,
) -> LocationSamples:
    """Render each object at ``n_poses`` random poses and label ``n_points`` positions each:
    half on the object (uniform over its pixels, or over its regions first when
    ``balance_regions``), ``near_share`` on the background within ``near_px`` of the object
    (where the object's outline must be found), the rest uniform over the image."""
    labeler = RegionLabeler(sim)
    images, index, points, labels, names = [], [], [], [], []
    for name in objects:
        for _ in range(n_poses):
            pose = np.asarray(sim.sample_pose(rng), dtype=np.float32)
            image = np.asarray(sim.render(name, pose, rng))
            regions = labeler.region_map(name, pose)
            on = np.argwhere(regions > 0)  # (row, col)
            n_on = n_points // 2 if on.size else 0
            if balance_regions and n_on:
                present = np.unique(regions[regions > 0])
                which = present[rng.integers(0, present.size, n_on)]
                pick = np.zeros((n_on, 2), int)
                for r in present:
                    cand = np.argwhere(regions == r)
                    sel = which == r
                    pick[sel] = cand[rng.integers(0, len(cand), int(sel.sum()))]
            else:
                pick = on[rng.integers(0, len(on), n_on)] if n_on else np.zeros((0, 2), int)
            n_near = round(near_share * n_points) if n_on else 0
            band = np.argwhere(_near_band(regions > 0, near_px))
            n_near = n_near if band.size else 0
            near = band[rng.integers(0, len(band), n_near)] if n_near else np.zeros((0, 2), int)
            pts_on = np.concatenate([pick, near])[:, ::-1].astype(np.float32)
            n_any = n_points - len(pts_on)
            pts_any = rng.integers(0, S.IMAGE_SIZE, (n_any, 2)).astype(np.float32)
            pts = np.concatenate([pts_on, pts_any])
            rc = pts.astype(int)
            images.append(image)
            index.append(np.full(len(pts), len(images) - 1))
            points.append(pts)
            labels.append(regions[rc[:, 1], rc[:, 0]].astype(np.int64))
            names.append(name)
    return LocationSamples(
        images=np.stack(images),
        image_index=np.concatenate(index),
        points=np.concatenate(points),
        labels=np.concatenate(labels),
        objects=names,
    )


def shuffle_channels(crops: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """Each crop [n, 3, H, W] with its RGB channels in a random order (one of the 6, uniform):
    an unseen object comes in an unseen colour, and a region's type does not depend on it."""
    perm = torch.from_numpy(np.argsort(rng.random((crops.shape[0], 3)), axis=1))
    return torch.take_along_dim(crops, perm[:, :, None, None], dim=1)


def _near_band(on: np.ndarray, near_px: int) -> np.ndarray:
    """Background pixels within ``near_px`` (Chebyshev) of an object pixel: bool [H, W]."""
    import cv2

    k = 2 * near_px + 1
    grown = cv2.dilate(on.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    return grown & ~on


def region_iou(confusion: np.ndarray) -> dict[str, float | None]:
    """Intersection over union of every region from a confusion matrix ``[truth, predicted]``:
    ``TP / (TP + FP + FN)``; None for a region neither true nor predicted anywhere."""
    conf = np.asarray(confusion, dtype=np.float64)
    tp = np.diag(conf)
    union = conf.sum(axis=0) + conf.sum(axis=1) - tp
    return {REGIONS[i]: (float(tp[i] / union[i]) if union[i] else None) for i in range(len(tp))}


def mean_iou(confusion: np.ndarray) -> float:
    """Mean of :func:`region_iou` over the regions that occur (in truth or prediction)."""
    values = [v for v in region_iou(confusion).values() if v is not None]
    return float(np.mean(values)) if values else float("nan")


def evaluate_location(
    model: LocationClassifier,
    sim: RenderingSimulator,
    objects: Sequence[str],
    n_poses: int,
    rng: np.random.Generator,
    grid_px: int = 4,
) -> dict[str, Any]:
    """Accuracy of the location map against the true region map, over every pixel of
    ``n_poses`` fresh renders per object: ``accuracy`` (all pixels), ``object_accuracy``
    (region label right on object pixels), ``foreground_accuracy`` (object vs background
    right), ``mean_iou`` (:func:`mean_iou` over the regions), ``per_region`` recall and IoU, the
    same per object, and ``all_background``: what a map that labels every pixel background
    scores on the same renders (``accuracy`` near 0.9, ``object_accuracy`` 0, ``mean_iou`` the
    background's IoU over the number of regions present), the floor a useful map must clear."""
    labeler = RegionLabeler(sim)
    per_object = {}
    tot = np.zeros(4)
    conf = np.zeros((N_REGIONS, N_REGIONS), dtype=np.int64)
    for name in objects:
        acc = np.zeros(4)
        for _ in range(n_poses):
            pose = np.asarray(sim.sample_pose(rng), dtype=np.float32)
            image = np.asarray(sim.render(name, pose, rng))
            truth = labeler.region_map(name, pose).astype(np.int64)
            pred = model.location_map(image, grid_px).astype(np.int64)
            on = truth > 0
            acc += [
                float((pred == truth).sum()),
                float(((pred > 0) == on).sum()),
                float((pred == truth)[on].sum()),
                float(on.sum()),
            ]
            np.add.at(conf, (truth.ravel(), pred.ravel()), 1)
        n_px = n_poses * S.IMAGE_SIZE * S.IMAGE_SIZE
        per_object[name] = {
            "accuracy": acc[0] / n_px,
            "foreground_accuracy": acc[1] / n_px,
            "object_accuracy": acc[2] / max(acc[3], 1),
        }
        tot += acc
    n_px = max(len(objects), 1) * n_poses * S.IMAGE_SIZE * S.IMAGE_SIZE
    recall = {
        REGIONS[i]: (float(conf[i, i] / conf[i].sum()) if conf[i].sum() else None)
        for i in range(N_REGIONS)
    }
    background = np.zeros_like(conf)
    background[:, 0] = conf.sum(axis=1)  # the same truth, every pixel predicted background
    return {
        "accuracy": tot[0] / n_px,
        "foreground_accuracy": tot[1] / n_px,
        "object_accuracy": tot[2] / max(tot[3], 1),
        "mean_iou": mean_iou(conf),
        "per_region_iou": region_iou(conf),
        "all_background": {
            "accuracy": float(conf[0].sum() / max(conf.sum(), 1)),
            "object_accuracy": 0.0,
            "mean_iou": mean_iou(background),
        },
        "per_region_recall": recall,
        "per_object": per_object,
        "n_poses": n_poses,
        "grid_px": grid_px,
    }


def train_location(
    sim: RenderingSimulator,
    out_dir: str | Path,
    train: LocationTrainConfig = LocationTrainConfig(),
    config: LocationConfig = LocationConfig(),
    provenance: dict[str, Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Train the classifier on rendered image-position pairs; evaluate on held-out poses (all
    objects) and held-out objects (``train.test_objects``); write the run folder."""
    unknown = sorted(set(train.test_objects) - set(sim.object_names))
    if unknown:
        raise VtError(
            f"--test-objects {unknown} are not objects of this dataset; objects are "
            + ", ".join(sim.object_names)
        )
    if config.window_px < 1 or config.refine_px < 0:
        raise VtError(
            f"location window {config.window_px} px must be >= 1 and refinement grid "
            f"{config.refine_px} px >= 0"
        )
    if not 0.0 <= train.near_share <= 0.5:
        raise VtError(f"near_share {train.near_share} must lie in [0, 0.5] (half is on the object)")
    train_objects = [o for o in sim.object_names if o not in train.test_objects]
    if not train_objects:
        raise VtError("every object is held out: leave at least one object for training")
    rng = np.random.default_rng(train.seed)
    samples = make_location_samples(
        sim,
        train_objects,
        train.n_poses,
        train.n_points,
        rng,
        train.near_share,
        train.near_px,
        train.balance_regions,
    )
    device = torch.device(train.device)
    model = build_classifier(config, train.seed).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=train.lr, weight_decay=train.weight_decay)
    gen = torch.Generator().manual_seed(train.seed)
    n = samples.labels.shape[0]
    steps_per_epoch = (n + train.batch_size - 1) // train.batch_size
    total = steps_per_epoch * train.epochs
    sched = (
        torch.optim.lr_scheduler.CosineAnnealingLR(opt, total) if train.cosine and total else None
    )
    aug_rng = np.random.default_rng([train.seed, 2])
    history = []
    done = 0
    t_start = time.perf_counter()
    for epoch in range(train.epochs):
        model.train()
        order = torch.randperm(n, generator=gen).numpy()
        losses, correct = [], 0
        for i in range(0, n, train.batch_size):
            rows = order[i : i + train.batch_size]
            angles = flips = None
            if train.augment:
                angles = aug_rng.uniform(-np.pi, np.pi, rows.size)
                flips = aug_rng.random(rows.size) < 0.5
            images = samples.images[samples.image_index[rows]]
            x = crops_at(images, samples.points[rows], config.window_px, angles, flips)
            if train.recolour:
                x = shuffle_channels(x, aug_rng)
            x = x.to(device)
            y = torch.from_numpy(samples.labels[rows]).to(device)
            logits = model(x)
            loss = F.cross_entropy(logits, y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if sched is not None:
                sched.step()
            losses.append(float(loss.detach()))
            correct += int((logits.argmax(1) == y).sum())
            done += 1
            if progress is not None:
                progress(done, total)
        history.append(
            {"epoch": epoch, "loss": float(np.mean(losses)), "train_accuracy": correct / n}
        )
        log.info("location epoch %d: %s", epoch, history[-1])
    train_s = time.perf_counter() - t_start
    eval_rng = np.random.default_rng([train.seed, 1])
    metrics = {
        "held_out_poses": evaluate_location(
            model, sim, train_objects, train.n_test_poses, eval_rng, train.grid_px
        ),
    }
    if train.test_objects:
        metrics["held_out_objects"] = evaluate_location(
            model, sim, list(train.test_objects), train.n_test_poses, eval_rng, train.grid_px
        )
    return save_location(model, out_dir, train, history, metrics, train_s, provenance or {})


def save_location(
    model: LocationClassifier,
    out_dir: str | Path,
    train: LocationTrainConfig,
    history: list[dict[str, Any]],
    metrics: dict[str, Any],
    train_s: float,
    provenance: dict[str, Any],
) -> Path:
    """Write ``model.safetensors`` + ``checkpoint.json`` to ``out_dir``."""
    from safetensors.torch import save_file

    from vtdata import __version__

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    with atomic_path(out / "model.safetensors") as tmp:
        save_file(state, str(tmp))
    meta = {
        "model": MODEL_NAME,
        "config": model.config.to_dict(),
        "train_config": train.to_dict(),
        "regions": list(REGIONS),
        "history": history,
        "metrics": metrics,
        "train_s": train_s,
        "provenance": provenance,
        "vt_version": __version__,
        "seed": train.seed,
    }
    write_text_atomic(out / "checkpoint.json", json.dumps(meta, indent=1, sort_keys=True))
    return out


def load_location(run_dir: str | Path, device: str = "cpu") -> tuple[LocationClassifier, dict]:
    """Load a run folder written by :func:`save_location` (safetensors + JSON, no pickle)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from vtmodels.checkpoint import read_run_folder

    meta, weights = read_run_folder(
        run_dir, MODEL_NAME, "location-classifier", "; make one with vt train location"
    )
    # runs from before zoom and refinement were options: full-size crops, no refinement
    old = {"window_px": CROP, "refine_px": 0}
    try:
        config = LocationConfig(**{**old, **meta["config"]})
    except TypeError as e:
        raise VtError(f"{weights.parent / 'checkpoint.json'}: bad config ({e})") from None
    model = LocationClassifier(config)
    try:
        model.load_state_dict(load_file(str(weights)))
    except (SafetensorError, RuntimeError) as e:
        raise VtError(
            f"{weights}: tensors do not match the config in checkpoint.json ({e})"
        ) from None
    return model.to(device).eval(), meta


def train_location_from_file(
    dataset: str | Path,
    out_dir: str | Path,
    train: LocationTrainConfig = LocationTrainConfig(),
    config: LocationConfig = LocationConfig(),
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """``vt train location``: the simulator of a ``vt simulate`` dataset renders the training
    pairs (:func:`train_location`); the run records the dataset's path and sha256."""
    from vtdata.store import file_sha256, load_dataset
    from vtmodels.rl.explore_env import simulator_of

    ds = load_dataset(dataset)
    sim = simulator_of(ds)
    prov = {
        "dataset": str(Path(dataset).resolve()),
        "dataset_name": ds.name,
        "dataset_sha256": file_sha256(dataset),
    }
    return train_location(sim, out_dir, train, config, prov, progress)
