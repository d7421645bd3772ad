"""The state of a training run beyond its weights, and its run folder: Adam's moments as
safetensors + JSON, the trainer's position (epoch, step, history, partial sums), each epoch's
checkpoint folder with the training curve, and resuming from the newest one (see
:mod:`vtmodels.training.train`). Nothing is pickled.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from vtdata.atomic import atomic_path
from vtdata.errors import VtError
from vtmodels.checkpoint import (
    CHECKPOINTS_DIR,
    epoch_folders,
    load_checkpoint,
    publish_checkpoint,
    save_checkpoint,
    write_json_atomic,
)
from vtmodels.registry import (
    AffordanceModel,
)
from vtmodels.results import utc_now
from vtmodels.training.train_config import TrainConfig

log = logging.getLogger(__name__)


OPTIMIZER_FILE = "optimizer"  # optimizer.safetensors
TRAINER_FILE = "trainer"  # trainer.json


# --------------------------------------------------------------------------------------------
# Optimiser state as safetensors + JSON


def optimizer_state(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    """``optimizer.state_dict()`` split into tensors (``state.{param}.{key}``) and JSON."""
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, Any] = {}
    for idx, entry in sd["state"].items():
        for key, value in entry.items():
            if torch.is_tensor(value):
                tensors[f"state.{idx}.{key}"] = value
            else:
                scalars[f"state.{idx}.{key}"] = value
    groups = [
        {k: list(v) if isinstance(v, tuple) else v for k, v in g.items()}
        for g in sd["param_groups"]
    ]
    return tensors, {"param_groups": groups, "scalars": scalars}


def load_optimizer_state(
    optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict[str, Any]
) -> None:
    """Inverse of :func:`optimizer_state`; VtError when a moment does not fit its parameter."""
    params = [p for g in optimizer.param_groups for p in g["params"]]
    state: dict[int, dict[str, Any]] = {}
    for name, value in [*tensors.items(), *meta["scalars"].items()]:
        _, idx, key = name.split(".", 2)
        i = int(idx)
        if not 0 <= i < len(params) or (
            key.startswith("exp_avg") and tuple(value.shape) != tuple(params[i].shape)
        ):
            raise VtError(
                f"optimizer state {name} does not fit the model's parameters: the checkpoint is "
                "not from this run; start a new run"
            )
        state.setdefault(i, {})[key] = value
    groups = [
        {k: tuple(v) if k == "betas" else v for k, v in g.items()} for g in meta["param_groups"]
    ]
    optimizer.load_state_dict({"state": state, "param_groups": groups})


def weights_digest(model: torch.nn.Module) -> str:
    """sha256 over the model's parameters (names, shapes and fp32 bytes, in order)."""
    h = hashlib.sha256()
    for name, t in model.state_dict().items():
        h.update(name.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.detach().to("cpu", torch.float32).contiguous().numpy().tobytes())
    return h.hexdigest()


@dataclass
class TrainerState:
    """Where a run stands: ``epoch`` epochs complete, ``step_in_epoch`` batches of the next."""

    epoch: int = 0
    step_in_epoch: int = 0
    global_step: int = 0
    train_s: float = 0.0
    history: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    partial: dict[str, Any] = dataclasses.field(default_factory=dict)  # MetricSums of the epoch

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _read_trainer(folder: Path) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    try:
        trainer = json.loads((folder / f"{TRAINER_FILE}.json").read_text(encoding="utf-8"))
        tensors = load_file(str(folder / f"{OPTIMIZER_FILE}.safetensors"))
    except (OSError, ValueError, SafetensorError) as e:
        raise VtError(
            f"{folder}: cannot resume from this checkpoint ({e}); delete the folder to resume "
            "from the one before, or start a new run"
        ) from None
    return trainer, tensors


def _plot_curve(history: list[dict[str, Any]], path: Path, title: str) -> None:
    """Training and test loss per epoch as a PNG (matplotlib, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    epochs = [h["epoch"] for h in history]
    for key, style in (
        ("train_loss", "-"),
        ("test_loss", "-"),
        ("train_bce", ":"),
        ("test_bce", ":"),
    ):
        pts = [(e, h[key]) for e, h in zip(epochs, history, strict=True) if h.get(key) is not None]
        if pts:
            ax.plot(*zip(*pts, strict=True), style, label=key.replace("_", " "), marker=".")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def start_or_resume(
    out: Path,
    cfg: TrainConfig,
    identity: dict[str, Any],
    model: AffordanceModel,
    optimizer: torch.optim.Optimizer,
    device: torch.device,
) -> TrainerState:
    folders = epoch_folders(out)
    if not folders:
        return TrainerState()
    if not cfg.resume:
        raise VtError(
            f"{out}: already holds a training run ({CHECKPOINTS_DIR}/{folders[-1].name}): pass "
            "--resume to continue it, or choose another output folder"
        )
    folder = folders[-1]
    # Validated like any checkpoint: registered model, config, weights sha256, tensor shapes.
    saved, _ = load_checkpoint(folder)
    trainer, tensors = _read_trainer(folder)
    if trainer.get("identity") != identity:
        before, now = trainer.get("identity", {}), identity
        diffs = [
            f"{k}={before.get('train', {}).get(k)!r} (now {v!r})"
            for k, v in now["train"].items()
            if before.get("train", {}).get(k) != v
        ] + [
            f"{k} differs"
            for k in ("dataset_sha256", "split_sha256", "world_size")
            if before.get(k) != now[k]
        ]
        raise VtError(
            f"{folder}: this run was trained with other settings ({'; '.join(diffs) or 'format'}):"
            " resume with the same options, or choose another output folder"
        )
    model.load_state_dict(saved.state_dict())
    load_optimizer_state(
        optimizer, {k: v.to(device) for k, v in tensors.items()}, trainer["optimizer"]
    )
    s = trainer["state"]
    log.info("resuming %s at epoch %d, step %d", out, s["epoch"], s["global_step"])
    return TrainerState(**s)


def write_checkpoint(
    out: Path,
    model: AffordanceModel,
    optimizer: torch.optim.Optimizer,
    state: TrainerState,
    base_meta: dict[str, Any],
    record: dict[str, Any],
    identity: dict[str, Any],
    digests: list[str],
    cfg: TrainConfig,
) -> None:
    out.mkdir(parents=True, exist_ok=True)
    tensors, opt_meta = optimizer_state(optimizer)
    complete = state.step_in_epoch == 0
    label = state.epoch if complete else state.epoch + 1
    folder = out / CHECKPOINTS_DIR / f"epoch_{label:04d}"
    meta = {
        **base_meta,
        "epoch": state.epoch,
        "epoch_complete": complete,
        "step": state.global_step,
        "metrics": {k: v for k, v in record.items() if k not in ("epoch", "step")},
        "train_s": state.train_s,
        "rank_weights_sha256": digests,
        "created_utc": utc_now(),
    }
    trainer = {"identity": identity, "state": state.to_dict(), "optimizer": opt_meta}
    save_checkpoint(
        folder,
        model,
        meta,
        extra_tensors={OPTIMIZER_FILE: tensors},
        extra_json={TRAINER_FILE: trainer},
    )
    publish_checkpoint(folder, out)
    write_json_atomic(out / "history.json", state.history)
    if state.history:
        _plot_curve(
            state.history, out / "curve.png", f"{base_meta['model']} {cfg.setting} fold {cfg.fold}"
        )
    if cfg.keep_checkpoints:
        for old in epoch_folders(out)[: -cfg.keep_checkpoints]:
            shutil.rmtree(old, ignore_errors=True)
