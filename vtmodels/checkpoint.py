"""Checkpoints: a folder with ``model.safetensors`` and ``checkpoint.json`` (DESIGN section 8).

Nothing is pickled and nothing is unpickled on load: the weights are a safetensors file (a JSON
header and raw little-endian tensors) and everything else is JSON, so a checkpoint from a stranger
is data, never code, and reads with the ``safetensors`` and ``json`` packages alone.

``checkpoint.json`` (format 1)::

    {"vt_checkpoint": 1, "model": "agn-t", "config": {...AGNConfig fields...},
     "modality": "ft+tactile", "k": 5, "affordances": ["grasp", ...],
     "touch_stats": {"mean": [...], "std": [...]},
     "dataset": ..., "dataset_sha256": ..., "split_sha256": ..., "fold": 0, "setting": "seen",
     "seed": 0, "epoch": 12, "epochs": 1000, "step": 4800, "metrics": {...},
     "precision": "fp32", "train": {...TrainConfig...}, "train_s": ..., "vt_version": ...,
     "git_commit": ..., "torch_version": ..., "created_utc": ...,
     "weights_sha256": <sha256 of model.safetensors>}

A training run keeps, besides, ``optimizer.safetensors`` (Adam's moments and step counts) and
``trainer.json`` (its position and history) in each epoch's folder, for ``--resume``
(:mod:`vtmodels.training.train`); :func:`load_checkpoint` does not need them.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from vtdata.atomic import write_text_atomic
from vtdata.errors import VtError
from vtdata.jsonfile import read_json
from vtmodels.registry import AffordanceModel, config_from_dict, model_entry

CHECKPOINT_FORMAT = 1
WEIGHTS_FILE = "model.safetensors"
META_FILE = "checkpoint.json"
CHECKPOINTS_DIR = "checkpoints"  # RUN/checkpoints/epoch_0001/, epoch_0002/, ...


class VtCheckpointError(VtError):
    """A checkpoint folder is missing, malformed, or does not match its model's config."""


def bytes_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_json_atomic(path: Path, obj: Any) -> None:
    """JSON (sorted keys, indented) to ``path`` through a temporary file and a rename."""
    write_text_atomic(path, json.dumps(obj, sort_keys=True, indent=2, allow_nan=True) + "\n")


def replace_folder(tmp: Path, final: Path) -> None:
    """Move the complete folder ``tmp`` to ``final``, replacing any folder there; a crash leaves
    either the old or the new folder at ``final`` (or, between two renames, neither), never a
    partly written one."""
    old = None
    if final.exists():
        old = final.with_name(f".{final.name}.old")
        if old.exists():
            shutil.rmtree(old)
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def save_checkpoint(
    folder: str | os.PathLike[str],
    model: AffordanceModel,
    meta: Mapping[str, Any],
    extra_tensors: Mapping[str, Mapping[str, torch.Tensor]] | None = None,
    extra_json: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``folder`` atomically: ``model.safetensors`` (the model's state dict, fp32 CPU
    tensors), ``checkpoint.json`` (``meta`` plus the format and the weights' sha256), and for
    each ``extra_tensors[name]`` a ``name.safetensors``, each ``extra_json[name]`` a
    ``name.json``. Returns the folder."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}.", suffix=".tmp"))
    try:
        state = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
        save_file(state, str(tmp / WEIGHTS_FILE), metadata={"format": "pt"})
        for name, tensors in (extra_tensors or {}).items():
            save_file(
                {k: v.detach().to("cpu").contiguous() for k, v in tensors.items()},
                str(tmp / f"{name}.safetensors"),
            )
        for name, obj in (extra_json or {}).items():
            write_json_atomic(tmp / f"{name}.json", obj)
        full = dict(meta)
        full["vt_checkpoint"] = CHECKPOINT_FORMAT
        full["weights_sha256"] = bytes_sha256(tmp / WEIGHTS_FILE)
        write_json_atomic(tmp / META_FILE, full)
        replace_folder(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def publish_checkpoint(folder: Path, run_dir: Path) -> None:
    """Make ``run_dir/model.safetensors`` and ``run_dir/checkpoint.json`` those of ``folder``
    (hard links where the file system allows, else copies; each replaced atomically, the JSON
    last, so that its ``weights_sha256`` tells a half-finished publication on load)."""
    for name in (WEIGHTS_FILE, META_FILE):
        src, dst = folder / name, run_dir / name
        tmp = run_dir / f".{name}.tmp"
        tmp.unlink(missing_ok=True)
        try:
            os.link(src, tmp)
        except OSError:
            shutil.copyfile(src, tmp)
        os.replace(tmp, dst)


def epoch_folders(run_dir: str | os.PathLike[str]) -> list[Path]:
    """The complete epoch checkpoints of a run, oldest first."""
    root = Path(run_dir) / CHECKPOINTS_DIR
    if not root.is_dir():
        return []
    found = [p for p in root.glob("epoch_*") if p.is_dir() and (p / META_FILE).is_file()]
    return sorted(found, key=lambda p: p.name)


def checkpoint_folder(path: str | os.PathLike[str]) -> Path:
    """The folder holding ``checkpoint.json``: ``path`` itself, else the newest epoch folder of
    the run at ``path``; VtCheckpointError when there is none."""
    path = Path(path)
    if (path / META_FILE).is_file():
        return path
    folders = epoch_folders(path)
    if folders:
        return folders[-1]
    if not path.exists():
        raise VtCheckpointError(f"{path}: no such checkpoint folder")
    raise VtCheckpointError(
        f"{path}: holds no {META_FILE} (nor {CHECKPOINTS_DIR}/epoch_*/): "
        "expected a run folder written by vt train"
    )


def read_run_folder(
    run_dir: str | os.PathLike[str], model_name: str, kind: str, hint: str = ""
) -> tuple[dict[str, Any], Path]:
    """``(checkpoint.json as a dict, path of model.safetensors)`` of a one-model run folder (the
    location classifier's, the DQN's), checked to exist and to name ``model_name``. Errors say
    the folder is not a ``kind`` run, with ``hint`` on how to make one."""
    run = Path(run_dir)
    meta_path, weights = run / META_FILE, run / "model.safetensors"
    if not meta_path.is_file() or not weights.is_file():
        raise VtError(
            f"{run}: not a {kind} run folder (needs {META_FILE} and model.safetensors{hint})"
        )
    meta = read_json(meta_path, f"{kind} checkpoint")
    if not isinstance(meta, dict) or meta.get("model") != model_name:
        found = meta.get("model") if isinstance(meta, dict) else None
        raise VtError(f"{meta_path}: model is {found!r}, expected {model_name!r}")
    return meta, weights


def read_meta(path: str | os.PathLike[str]) -> tuple[Path, dict[str, Any]]:
    """``(folder, checkpoint.json as a dict)``, checked for format and required fields."""
    folder = checkpoint_folder(path)
    meta_path = folder / META_FILE
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise VtCheckpointError(f"{meta_path}: not readable JSON ({e})") from None
    if not isinstance(meta, dict):
        raise VtCheckpointError(f"{meta_path}: expected a JSON object")
    if meta.get("vt_checkpoint") != CHECKPOINT_FORMAT:
        raise VtCheckpointError(
            f"{meta_path}: field vt_checkpoint is {meta.get('vt_checkpoint')!r}, expected "
            f"{CHECKPOINT_FORMAT}"
        )
    for key, kind in (("model", str), ("config", dict), ("weights_sha256", str)):
        if not isinstance(meta.get(key), kind):
            raise VtCheckpointError(f"{meta_path}: field {key} is missing or not a {kind.__name__}")
    return folder, meta


def load_checkpoint(
    path: str | os.PathLike[str], device: str | torch.device = "cpu"
) -> tuple[AffordanceModel, dict[str, Any]]:
    """The model of a checkpoint folder (or of a run folder: its published or newest epoch
    checkpoint) in eval mode on ``device``, and its ``checkpoint.json``.

    Raises VtCheckpointError (a VtError: exit 2 in the CLI) naming the file and the field when
    the model name is not registered, the config has an unknown field or value, the weights file
    is missing, truncated or not the one the JSON describes, or a tensor is missing, unexpected,
    or of another shape or dtype than the config builds.
    """
    folder, meta = read_meta(path)
    meta_path = folder / META_FILE
    name = meta["model"]
    try:
        cls, _ = model_entry(name)
        config = config_from_dict(name, meta["config"])
    except VtError as e:
        raise VtCheckpointError(f"{meta_path}: {e}") from None
    weights = folder / WEIGHTS_FILE
    if not weights.is_file():
        raise VtCheckpointError(f"{weights}: missing (every checkpoint has {WEIGHTS_FILE})")
    if bytes_sha256(weights) != meta["weights_sha256"]:
        raise VtCheckpointError(
            f"{weights}: sha256 differs from weights_sha256 in {META_FILE}: the file is corrupt or"
            " its write was interrupted; resume the run (vt train ... --resume)"
        )
    try:
        tensors = load_file(str(weights))
    except (SafetensorError, OSError, ValueError) as e:
        raise VtCheckpointError(f"{weights}: not a readable safetensors file ({e})") from None
    try:
        model = cls(config)  # type: ignore[arg-type]
    except (TypeError, ValueError, RuntimeError) as e:
        raise VtCheckpointError(
            f"{meta_path}: field config does not build {name!r} ({e})"
        ) from None
    expected = model.state_dict()
    missing = [k for k in expected if k not in tensors]
    unexpected = [k for k in tensors if k not in expected]
    if missing or unexpected:
        what = f"lacks tensor {missing[0]!r}" if missing else f"has tensor {unexpected[0]!r}"
        raise VtCheckpointError(
            f"{weights}: {what}, which model {name!r} with the config in {META_FILE} "
            f"{'needs' if missing else 'does not have'} ({len(missing)} missing, "
            f"{len(unexpected)} unexpected)"
        )
    for key, want in expected.items():
        got = tensors[key]
        if got.shape != want.shape or got.dtype != want.dtype:
            raise VtCheckpointError(
                f"{weights}: tensor {key!r} is {got.dtype} {tuple(got.shape)}, but model "
                f"{name!r} with the config in {META_FILE} expects {want.dtype} {tuple(want.shape)}"
            )
    model.load_state_dict(tensors)
    return model.to(device).eval(), meta
