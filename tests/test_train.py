"""Training: the loss falls, runs are deterministic, resume equals an uninterrupted run."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from tests.conftest import make_dataset
from tests.test_models import one_torch_thread
from vtdata.errors import VtError
from vtdata.fewshot.episodes import EpisodeDataset, episode_loader
from vtdata.fewshot.touch import TouchStats
from vtdata.protocol import suction
from vtdata.sim import simulate
from vtdata.splits import Splits, make_splits, splits_from_dict
from vtdata.store import Dataset, affordance_labels, write_dataset
from vtmodels.checkpoint import epoch_folders, load_checkpoint
from vtmodels.nets.agn import AGNConfig
from vtmodels.prediction.predict import predict_batches, predict_maps
from vtmodels.registry import MODELS
from vtmodels.training.recipes import RECIPES
from vtmodels.training.train import resolve_model, train, train_from_files
from vtmodels.training.train_config import TrainConfig
from vtmodels.training.train_loop import evaluate_loss, train_one_epoch

pytestmark = pytest.mark.usefixtures(one_torch_thread.__name__)
ONE_THREAD = {**os.environ, "OMP_NUM_THREADS": "1"}  # for the vt processes the tests start


def learnable_dataset(n_per_config: int = 8, seed: int = 0) -> Dataset:
    """The conftest dataset, with outcomes a network can learn from the image: a grasp holds
    when its point lies in the left half (x < 44 px), a push translates in the top half."""
    ds = make_dataset(n_per_config=n_per_config, seed=seed)
    left = ds.point[:, 0] < 44
    top = ds.point[:, 1] < 44
    ds.outcome[:] = np.where(ds.action == 0, left, np.where(top, 1, 0)).astype(np.int8)
    return ds


def two_fold(ds: Dataset) -> Splits:
    return splits_from_dict(make_splits(ds, n_folds=2, seed=0))


def tiny_cfg(**kw) -> TrainConfig:
    base = dict(
        model="agn-t",
        k=3,
        epochs=2,
        batch_size=4,
        max_steps_per_epoch=2,
        tiny=True,
        eval_every=0,
    )
    base.update(kw)
    return TrainConfig(**base)  # type: ignore[arg-type]


def weights(run: Path) -> dict[str, torch.Tensor]:
    return load_file(str(run / "model.safetensors"))


def assert_same_weights(a: Path, b: Path) -> None:
    wa, wb = weights(a), weights(b)
    assert wa.keys() == wb.keys()
    for key in wa:
        assert torch.equal(wa[key], wb[key]), key
    assert (a / "model.safetensors").read_bytes() == (b / "model.safetensors").read_bytes()


def test_narrow_recipe_halves_the_widths_but_a_tiny_model_keeps_its_own() -> None:
    """The narrow recipe sets CNN widths 8, 16 and 32 with the fast recipe's batch norm; the
    registered widths are 16, 32, 64, and a tiny model (tests) keeps 4, 8, 16 under any recipe."""
    name, config, model = resolve_model(tiny_cfg(tiny=False, recipe="narrow"))
    assert name == "agn-t" and (config.conv_channels, config.feature_dim) == ((8, 16), 32)
    assert config.norm == "batch" and config.table_weight == 1.0
    first = next(m for m in model.query_cnn.modules() if isinstance(m, torch.nn.Conv2d))
    assert first.out_channels == 8
    head = [m for m in model.usb.modules() if isinstance(m, torch.nn.Conv2d)][-1]
    assert head.in_channels == 32 // 2
    _, full, _ = resolve_model(tiny_cfg(tiny=False, recipe="fast"))
    assert (full.conv_channels, full.feature_dim) == ((16, 32), 64)
    _, tiny, _ = resolve_model(tiny_cfg(recipe="narrow"))
    assert (tiny.conv_channels, tiny.feature_dim, tiny.norm) == ((4, 8), 16, "batch")


def test_recipe_fields_apply_where_the_model_has_them() -> None:
    """The fast recipes supervise every decided map of an AGN; the baseline (one affordance, one
    map) has no such field and is built without it; the paper recipe keeps eq. 1."""
    _, agn, _ = resolve_model(tiny_cfg(recipe="narrow"))
    assert isinstance(agn, AGNConfig) and agn.label_all_maps is True
    _, paper, _ = resolve_model(tiny_cfg(recipe="paper"))
    assert isinstance(paper, AGNConfig) and paper.label_all_maps is False
    assert paper.norm == "none"
    _, base, _ = resolve_model(tiny_cfg(model="baseline", recipe="narrow", affordances=("grasp",)))
    assert not hasattr(base, "label_all_maps") and base.table_weight == 1.0


def test_the_grasp_rule_follows_the_gripper_of_the_data() -> None:
    """Two fingers turn a grasp on the lever arm about the closing axis; a suction cup on the
    mass's distance from the cup (DESIGN 5). The simulator's profiles say which they use."""
    fingers = simulate("sim-vtgp", seed=0, scale=0.02)
    cup = simulate("sim-ycbusr", seed=0, scale=0.02)
    assert not suction(fingers) and suction(cup)
    assert suction(types.SimpleNamespace(source="ycbusr", provenance={}))

    def rule(cfg: TrainConfig, ds: Dataset) -> str:
        config = resolve_model(cfg, ds=ds)[1]
        assert isinstance(config, AGNConfig)
        return config.grasp_rule

    assert rule(tiny_cfg(), fingers) == "axis"
    assert rule(tiny_cfg(), cup) == "distance"
    chosen = tiny_cfg(model_overrides=(("grasp_rule", "axis"),))
    assert rule(chosen, cup) == "axis"  # a chosen rule stays


def test_every_recipe_field_is_a_field_of_some_model() -> None:
    """resolve_model skips a recipe field the model lacks; a misspelt one would be skipped by
    every model, so each must name a field of at least one registered config."""
    fields = {f.name for _, config in MODELS.values() for f in dataclasses.fields(config)}
    for recipe in RECIPES.values():
        for name, _ in recipe.model_overrides:
            assert name in fields, (recipe.name, name)


def test_tiny_agn_t_loss_falls_on_a_tiny_sim_dataset() -> None:
    ds = simulate("sim-vtgp", seed=0, scale=0.05)  # 284 samples, F/T and tactile
    splits = splits_from_dict(make_splits(ds, n_folds=5, seed=0))
    index = splits.sample_index(ds, "seen", 0, "train")
    _, config, model = resolve_model(tiny_cfg())
    stats = TouchStats.fit(ds, index, config.modality)
    data = EpisodeDataset(
        ds, index, k=3, modality=config.modality, stats=stats, affordances=["grasp"], seed=0
    )
    fixed = [next(iter(episode_loader(data, 32, shuffle=False, seed=0)))]  # kept fixed
    optimizer = torch.optim.Adam(model.parameters(), lr=5e-3)
    device = torch.device("cpu")
    before = evaluate_loss(model, fixed, device=device)
    for epoch in range(3):
        data.set_epoch(epoch)
        train_one_epoch(model, episode_loader(data, 8, True, 0), optimizer, device=device)
    data.set_epoch(0)
    after = evaluate_loss(model, fixed, device=device)
    assert after["loss"] < before["loss"] - 0.05
    assert after["bce"] < before["bce"] - 0.02


def test_attention_map_learns_the_exploration_disk(tmp_path: Path) -> None:
    """Under the fast recipe the attention map ranks the supports' disk pixels above the rest on
    the fold's test episodes (its AUROC, recorded in the history). The saturated all-zero map
    that the unnormalised network falls into scores about 0.45 here."""
    ds = simulate("sim-vtgp", seed=0, scale=0.1)
    cfg = tiny_cfg(
        k=3, batch_size=16, epochs=3, max_steps_per_epoch=40, eval_every=3, augment=False
    )
    run = train(ds, splits_from_dict(make_splits(ds, n_folds=5, seed=0)), cfg, tmp_path / "r")
    last = json.loads((run / "history.json").read_text())[-1]
    assert last["step"] == 120 and last["test_attention_auroc"] >= 0.75, last


def test_same_command_same_weights(tmp_path: Path) -> None:
    ds = learnable_dataset()
    splits = two_fold(ds)
    a = train(ds, splits, tiny_cfg(epochs=2), tmp_path / "a")
    b = train(ds, splits, tiny_cfg(epochs=2), tmp_path / "b")
    assert_same_weights(a, b)
    c = train(ds, splits, tiny_cfg(epochs=2, seed=1), tmp_path / "c")
    assert not torch.equal(weights(a)["query_fc.weight"], weights(c)["query_fc.weight"])


class Killed(Exception):
    """Stands for SIGKILL in the middle of an epoch."""


def test_resume_after_a_kill_equals_an_uninterrupted_run(tmp_path: Path) -> None:
    ds = learnable_dataset()
    splits = two_fold(ds)
    full = train(ds, splits, tiny_cfg(), tmp_path / "full")

    def kill_in_epoch_2(m: dict[str, float]) -> None:
        if m["epoch"] == 2 and m["step"] == 3:
            raise Killed

    with pytest.raises(Killed):
        train(ds, splits, tiny_cfg(), tmp_path / "killed", on_metrics=kill_in_epoch_2)
    assert [p.name for p in epoch_folders(tmp_path / "killed")] == ["epoch_0001"]
    with pytest.raises(VtError, match="--resume"):
        train(ds, splits, tiny_cfg(), tmp_path / "killed")
    resumed = train(ds, splits, tiny_cfg(resume=True), tmp_path / "killed")
    assert_same_weights(full, resumed)

    # Stopped by max_steps inside an epoch, then continued: the same weights again.
    train(ds, splits, tiny_cfg(max_steps=3), tmp_path / "capped")
    meta = json.loads((tmp_path / "capped" / "checkpoint.json").read_text())
    assert meta["step"] == 3 and meta["epoch"] == 1 and not meta["epoch_complete"]
    continued = train(ds, splits, tiny_cfg(resume=True), tmp_path / "capped")
    assert_same_weights(full, continued)

    def losses(run: Path) -> list[dict[str, float]]:  # the curve, without wall-clock times
        history = json.loads((run / "history.json").read_text())
        return [{k: v for k, v in h.items() if k != "train_s"} for h in history]

    assert losses(continued) == losses(full) == losses(resumed)


def test_resume_with_other_options_is_refused(tmp_path: Path) -> None:
    ds = learnable_dataset()
    splits = two_fold(ds)
    train(ds, splits, tiny_cfg(epochs=1), tmp_path / "run")
    with pytest.raises(VtError, match=r"lr=None \(now 0.001\)"):
        train(ds, splits, tiny_cfg(epochs=2, lr=1e-3, resume=True), tmp_path / "run")
    # A longer schedule is a valid continuation.
    train(ds, splits, tiny_cfg(epochs=2, resume=True), tmp_path / "run")
    assert json.loads((tmp_path / "run" / "checkpoint.json").read_text())["epoch"] == 2


def test_checkpoint_metadata_curve_and_predictions(tmp_path: Path) -> None:
    ds = learnable_dataset()
    splits = two_fold(ds)
    run = train(ds, splits, tiny_cfg(epochs=2, eval_every=1), tmp_path / "run")
    model, meta = load_checkpoint(run)
    for key in (
        "model", "config", "touch_stats", "modality", "k", "split_sha256", "fold", "setting",
        "dataset_sha256", "vt_version", "git_commit", "epoch", "metrics", "seed",
    ):  # fmt: skip
        assert key in meta, key
    assert meta["model"] == "agn-t" and meta["modality"] == "ft+tactile" and meta["epoch"] == 2
    assert meta["split_sha256"] == splits.sha256
    assert set(meta["metrics"]) >= {"train_loss", "test_loss", "train_bce", "test_bce"}
    assert (run / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(json.loads((run / "history.json").read_text())) == 2

    index = splits.sample_index(ds, "seen", 0, "test")
    stats = TouchStats.from_dict(meta["touch_stats"])
    data = EpisodeDataset(ds, index, k=3, modality="ft+tactile", stats=stats)
    loader = episode_loader(data, 5, shuffle=False, seed=0)
    maps = predict_maps(model, loader)
    assert maps.shape == (len(data), 88, 88) and maps.dtype == np.float32
    _, scores, labels = predict_batches(model, loader)
    for i in (0, len(data) - 1):
        item = data[i]
        x, y = (int(np.floor(v + 0.5)) for v in item["query_point"].tolist())
        assert scores[i] == maps[i, y, x]
        assert labels[i] == float(item["label"])
        with torch.no_grad():
            one = model({k: v[None] for k, v in item.items()})["map"][0, 0].numpy()
        np.testing.assert_allclose(one, maps[i], atol=1e-6)


def test_baseline_trains_on_one_affordance(tmp_path: Path) -> None:
    ds = learnable_dataset()
    splits = two_fold(ds)
    run = train(ds, splits, tiny_cfg(model="baseline", epochs=1), tmp_path / "base")
    meta = json.loads((run / "checkpoint.json").read_text())
    assert meta["affordances"] == ["grasp"] and meta["modality"] == "ft"
    run = train(
        ds, splits, tiny_cfg(model="baseline", epochs=1, affordances=("push_cw",)), tmp_path / "b2"
    )
    assert json.loads((run / "checkpoint.json").read_text())["config"]["affordance"] == "push_cw"
    with pytest.raises(VtError, match="one affordance"):
        train(
            ds,
            splits,
            tiny_cfg(model="baseline", affordances=("grasp", "push_cw")),
            tmp_path / "b3",
        )


def test_bf16_channels_last_trains(tmp_path: Path) -> None:
    ds = learnable_dataset()
    splits = two_fold(ds)
    run = train(ds, splits, tiny_cfg(epochs=1, precision="bf16"), tmp_path / "bf16")
    meta = json.loads((run / "checkpoint.json").read_text())
    assert meta["precision"] == "bf16" and np.isfinite(meta["metrics"]["train_loss"])
    assert all(t.dtype == torch.float32 for t in weights(run).values() if t.is_floating_point())


def test_agn_with_ft_tactile_is_recorded_as_agn_t(tmp_path: Path) -> None:
    ds = learnable_dataset()
    run = train(
        ds, two_fold(ds), tiny_cfg(model="agn", modality="ft+tactile", epochs=1), tmp_path / "r"
    )
    assert json.loads((run / "checkpoint.json").read_text())["model"] == "agn-t"


def test_train_from_files_makes_and_records_the_split(tmp_path: Path) -> None:
    ds = learnable_dataset()
    data = write_dataset(ds, tmp_path / "tiny.h5")
    # 4 configurations and 2 objects: the default 5 folds cannot be made, 2 can.
    run = train_from_files(data, None, tiny_cfg(epochs=1), tmp_path / "run", n_folds=2)
    recorded = json.loads((run / "splits.json").read_text())
    meta = json.loads((run / "checkpoint.json").read_text())
    assert meta["split_sha256"] == recorded["sha256"] and recorded["n_folds"] == 2
    assert meta["dataset_sha256"] == recorded["dataset_sha256"] != ""


def test_labels_of_the_learnable_dataset() -> None:
    ds = learnable_dataset()
    labels = affordance_labels(ds.action, ds.outcome)
    grasp = ds.action == 0
    assert np.array_equal(labels[grasp, 0] == 1, ds.point[grasp, 0] < 44)


@pytest.mark.slow
def test_vt_train_command_end_to_end(tmp_path: Path) -> None:
    ds = learnable_dataset()
    data = write_dataset(ds, tmp_path / "tiny.h5")
    from vtdata.splits import write_splits
    from vtdata.store import file_sha256

    split_file = write_splits(
        make_splits(ds, n_folds=2, seed=0, dataset_sha256=file_sha256(data)), tmp_path / "s.json"
    )
    argv = [
        sys.executable, "-m", "vtcli.app", "train", "agn", str(data), "--modality", "ft+tactile",
        "--splits", str(split_file), "--fold", "1", "--setting", "unseen", "--k", "3",
        "--epochs", "2", "--max-steps", "3", "--batch-size", "4", "-o", str(tmp_path / "run"),
    ]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300, env=ONE_THREAD)
    assert done.returncode == 0, done.stderr
    assert "agn-t: step 3, 0/2 epochs complete: train_loss" in done.stdout
    meta = json.loads((tmp_path / "run" / "checkpoint.json").read_text())
    assert (meta["fold"], meta["setting"], meta["k"], meta["step"]) == (1, "unseen", 3, 3)
    again = subprocess.run(argv, capture_output=True, text=True, timeout=300, env=ONE_THREAD)
    assert again.returncode == 2 and again.stderr.count("\n") == 1
    assert again.stderr.startswith("vt: error:") and "--resume" in again.stderr
