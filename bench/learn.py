"""Time to quality: test AUROC against training CPU-seconds (DESIGN section 7, ``fast`` recipe).

    .venv/bin/python bench/learn.py [--profiles sim-ycbusr,sim-vtgp] [--scale 1.0]
        [--models baseline,agn,agn-t] [--settings seen,unseen] [--fold 0] [--recipe fast]
        [--steps 450] [--eval-every 150] [--precision auto] [--threads 1] [--png learn.png]
        [--lr X] [--warmup N] [--set field=value ...] [--json curve.json] [--train-auroc]
        [--seed 0] [--within [--objects L,T] [--within-seed 123]] [--probe-supports]
        [--true-centre]

For each simulated dataset (built in memory from its profile, seed 0), setting and model, it
trains on fold 0's training part (the 5-fold split of seed 0; fresh supports and flips every
epoch, batch 32, k = 5, as ``vt train``) and, every ``--eval-every`` steps, scores the fold's
fixed evaluation episodes (:func:`vtdata.fewshot.episodes.make_eval_episodes`, k = 5, seed 0; the
score of an episode is the map at the query's point, as ``vt eval``). One line per evaluation:

    dataset setting model step cpu_s s/step  auroc (mean over affordances)  per affordance
    attention AUROC (AGN: the attention map's AUROC for the supports' exploration-disk pixels)

``cpu_s`` is the process CPU time spent in training steps only (``time.process_time``; scoring
excluded), so the figure does not depend on what else runs on a shared machine; ``s/step`` is
that time per step over the last interval (it shows a slow start, if any). ``--recipe``,
``--lr``, ``--warmup`` and ``--set`` (model config fields, e.g. ``--set norm=none``) choose
what is measured; every figure for a recipe choice in :data:`vtmodels.training.recipes.RECIPES`
comes from this script. After each dataset and setting the reference scorers of
:mod:`vtmodels.evaluation.reference` (chance, centroid, oracle) are printed on the same episodes,
and the curves are drawn into ``--png`` (one panel per dataset and setting, mean AUROC over the
model's affordances against CPU-seconds, the baseline's being grasp alone; the references' mean over
every affordance as dashed lines).

``--within`` trains and tests on the *same* configurations instead of a fold: a random fifth of
each configuration's samples (``numpy.random.default_rng(--within-seed)``, configurations in
index order) is the test part, the rest the training part, both settings alike; ``--objects``
keeps only the named objects' samples. Look-alike configurations of one object are then told
apart by the supports alone, so it asks whether a model's support pathway can carry that at all.
``--probe-supports`` also scores, at every evaluation, the test episodes with every support's
label inverted and with no supports (``bench/supports.py``'s ``inverted`` and ``no supports``),
printed on the lines below. Inverting the labels shows whether a map reads the outcomes;
removing the supports also shows whether it reads anything else of them (the touch that tells a
configuration apart).

``--true-centre`` (a ceiling, not a model; keypoint models only) hands the map the exact mass:
the first keypoint is the query's true centre of mass, in training and test
(``bench/true_centre.py``).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from supports import ProbedEpisodes  # bench/supports.py, beside this script
from true_centre import TrueCentre, give_true_centre  # bench/true_centre.py

from vtdata.fewshot.episodes import EpisodeDataset, episode_loader, make_eval_episodes
from vtdata.fewshot.touch import TouchStats
from vtdata.schema import AFFORDANCES, IMAGE_SIZE
from vtdata.sim import simulate
from vtdata.splits import make_splits, splits_from_dict
from vtdata.store import Dataset, affordance_labels
from vtmodels.evaluation import reference
from vtmodels.evaluation.evaluate import fastest_precision
from vtmodels.metrics import auroc
from vtmodels.nets.map_loss import pixel_auroc, table_margin
from vtmodels.prediction.predict import predict_scores
from vtmodels.training.train import make_optimizer, resolve_model
from vtmodels.training.train_config import TrainConfig
from vtmodels.training.train_loop import autocast, is_channels_last, to_device, train_one_epoch

K = 5
PROBES = ("inverted", "no supports")  # --probe-supports: bench/supports.py's modes
FOLD_SEED = 0


def parse_value(text: str) -> Any:
    """``--set`` values: JSON where it parses (numbers, lists, true), else the string."""
    try:
        return json.loads(text)
    except ValueError:
        return text


@torch.no_grad()
def attention_auroc(model: torch.nn.Module, loader: Any, precision: str) -> float:
    """AUROC of the attention map for the supports' exploration-mask pixels, over the first
    batches of ``loader`` (at most 8 x batch episodes); NaN for a model without attention."""
    model.eval()
    device = next(model.parameters()).device
    maps, masks = [], []
    for batch in itertools.islice(loader, 8):
        batch = to_device(batch, device, is_channels_last(model))
        with autocast(device, precision):
            out = model(batch)
        if "attention" not in out:
            return float("nan")
        maps.append(out["attention"].float())
        masks.append(batch["support_mask"])
    return pixel_auroc(torch.cat(maps), torch.cat(masks))


def test_auroc(model: torch.nn.Module, data: EpisodeDataset, precision: str) -> dict[str, float]:
    """Test AUROC per affordance of the fixed episodes (sklearn, via vtmodels.metrics)."""
    scores, labels = predict_scores(
        model,  # type: ignore[arg-type]
        episode_loader(data, 64, False, 0),
        precision=precision,
    )
    affordance = np.array([data.episode(i)["affordance"] for i in range(len(data))])
    return {
        a: auroc(labels[affordance == a], scores[affordance == a]) for a in sorted(set(affordance))
    }


def within_configurations(
    ds: Dataset, objects: list[str] | None, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """(train, test) sample indices of ``--within`` (module docstring)."""
    keep = np.ones(ds.n_samples, dtype=bool)
    if objects is not None:
        unknown = sorted(set(objects) - set(ds.object_names))
        if unknown:
            raise SystemExit(f"--objects: {unknown} not among {ds.object_names}")
        wanted = [ds.object_names.index(o) for o in objects]
        keep = np.isin(ds.config_object[ds.config], wanted)
    rng = np.random.default_rng(seed)
    test = np.zeros(ds.n_samples, dtype=bool)
    for c in np.unique(ds.config[keep]):
        members = np.flatnonzero(ds.config == c)
        test[rng.choice(members, size=members.size // 5, replace=False)] = True
    return np.flatnonzero(keep & ~test), np.flatnonzero(keep & test)


def parts(ds: Dataset, setting: str, args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray]:
    """(train, test) sample indices: fold ``args.fold`` of ``setting``, or ``--within``."""
    if args.within:
        return within_configurations(ds, args.objects, args.within_seed)
    splits = splits_from_dict(make_splits(ds, n_folds=5, seed=FOLD_SEED))
    return (
        splits.sample_index(ds, setting, args.fold, "train"),
        splits.sample_index(ds, setting, args.fold, "test"),
    )


class CentredEpisodes(TrueCentre, EpisodeDataset):
    """Training episodes with the query's true centre of mass (``--true-centre``)."""


class CentredProbedEpisodes(TrueCentre, ProbedEpisodes):
    """Test episodes with the query's true centre of mass (``--true-centre``)."""


def run_curve(
    ds: Dataset, profile: str, setting: str, model_name: str, args: argparse.Namespace
) -> list[dict[str, Any]]:
    """Train one model on fold ``args.fold`` of ``setting`` (or ``--within``) and return its
    curve points."""
    train_index, test_index = parts(ds, setting, args)
    cfg = TrainConfig(
        model=model_name,
        setting=setting,
        fold=args.fold,
        k=K,
        recipe=args.recipe,
        lr=args.lr,
        model_overrides=tuple(args.overrides.items()),
        precision=args.precision,
        seed=args.seed,
    )
    recipe = cfg.training_recipe
    if args.warmup is not None:
        recipe = dataclasses.replace(recipe, warmup_steps=args.warmup)
    name, config, model = resolve_model(cfg)
    training, testing = EpisodeDataset, ProbedEpisodes
    if args.true_centre:
        give_true_centre(model, IMAGE_SIZE)
        training, testing = CentredEpisodes, CentredProbedEpisodes
    affordances = list(model.affordances or args.affordances or ds.affordances)
    stats = TouchStats.fit(ds, train_index, config.modality)
    train_set = training(
        ds,
        train_index,
        k=K,
        modality=config.modality,
        stats=stats,
        affordances=affordances,
        augment=not args.no_augment,
        seed=args.seed,
        table_margin=table_margin(config),
        turns=not args.no_augment and not args.no_turns,
        k_min=0,  # as vt train: k drawn per episode from 0 to K
    )
    episodes = make_eval_episodes(ds, test_index, k=K, affordances=affordances, seed=0)
    test_set = testing(
        ds, test_index, k=K, modality=config.modality, stats=stats, episodes=episodes
    )
    train_check = None
    if args.train_auroc:  # fixed episodes of the training part, its first 1000 (no flips)
        fixed = make_eval_episodes(ds, train_index, k=K, affordances=affordances, seed=1)
        fixed = dataclasses.replace(fixed, episodes=fixed.episodes[:1000])
        train_check = EpisodeDataset(
            ds, train_index, k=K, modality=config.modality, stats=stats, episodes=fixed
        )
    model = model.to(memory_format=torch.channels_last)
    optimizer = make_optimizer(model, recipe)
    device = torch.device("cpu")
    points: list[dict[str, Any]] = []
    step, epoch, cpu_s = 0, 0, 0.0
    batches: Any = iter(())
    while step < args.steps:
        n = min(args.eval_every, args.steps - step)
        chunk: list[Any] = []
        while len(chunk) < n:  # the next n batches, across epoch boundaries
            got = list(itertools.islice(batches, n - len(chunk)))
            if not got:
                train_set.set_epoch(epoch)
                batches = iter(episode_loader(train_set, args.batch, True, args.seed))
                epoch += 1
            chunk += got
        t0 = time.process_time()
        train_one_epoch(
            model,
            chunk,
            optimizer,
            device=device,
            precision=args.precision,
            lr_at=recipe.lr_at,
            first_step=step,
        )
        dt = time.process_time() - t0
        cpu_s += dt
        step += n
        per = test_auroc(model, test_set, args.precision)
        point = {
            "dataset": profile,
            "setting": setting,
            "model": run_label(name, args.overrides) + (" true-centre" if args.true_centre else ""),
            "recipe": recipe.name,
            "step": step,
            "cpu_s": cpu_s,
            "s_per_step": dt / n,
            "auroc": float(np.nanmean(list(per.values()))),
            "per_affordance": per,
            "attention_auroc": attention_auroc(
                model, episode_loader(test_set, 32, False, 0), args.precision
            ),
        }
        if train_check is not None:
            point["train_per_affordance"] = test_auroc(model, train_check, args.precision)
        if args.probe_supports:
            for mode in PROBES:
                test_set.mode = mode
                point[f"{mode}_per_affordance"] = test_auroc(model, test_set, args.precision)
            test_set.mode = "recorded"
        points.append(point)
        print(format_point(point), flush=True)
    return points


def run_label(name: str, overrides: dict[str, Any]) -> str:
    """The registry name a run's config matches, with the ``--set`` fields it was given: a run
    of ``--models agn-t --set modality=none`` is ``agn-t[modality=none]``, not ``agn-t``."""
    if not overrides:
        return name
    shown = (f"{k}={v if isinstance(v, str) else json.dumps(v)}" for k, v in overrides.items())
    return f"{name}[{','.join(shown)}]"


def per_text(per: dict[str, float]) -> str:
    """``affordance auroc`` pairs, two spaces apart."""
    return "  ".join(f"{a} {v:.3f}" for a, v in per.items())


def format_point(p: dict[str, Any]) -> str:
    att = "" if np.isnan(p["attention_auroc"]) else f"  attention {p['attention_auroc']:.3f}"
    if "train_per_affordance" in p:
        att += f"  train ({per_text(p['train_per_affordance'])})"
    line = (
        f"{p['dataset']:10s} {p['setting']:6s} {p['model']:14s} step {p['step']:5d}"
        f"  cpu {p['cpu_s']:7.1f} s  {p['s_per_step']:.3f} s/step  auroc {p['auroc']:.3f}"
        f"  ({per_text(p['per_affordance'])}){att}"
    )
    for mode in PROBES:
        if f"{mode}_per_affordance" in p:
            line += f"\n{'':54s}{mode} ({per_text(p[f'{mode}_per_affordance'])})"
    return line


def reference_rows(
    ds: Dataset, profile: str, setting: str, args: argparse.Namespace
) -> list[dict[str, Any]]:
    """The reference scorers' (:mod:`vtmodels.evaluation.reference`) test AUROC per affordance on
    the same episodes as the models."""
    train_index, test_index = parts(ds, setting, args)
    episodes = make_eval_episodes(ds, test_index, k=K, seed=0).episodes
    queries = np.array([e["query"] for e in episodes])
    supports = np.array([e["supports"] for e in episodes])
    affordance = np.array([e["affordance"] for e in episodes])
    cols = np.array([AFFORDANCES.index(a) for a in affordance])
    labels = affordance_labels(ds.action[queries], ds.outcome[queries])[np.arange(cols.size), cols]
    rows = []
    for name in reference.references_for(ds, setting):
        scores = reference.reference_scores(
            name, ds, queries, list(affordance), supports=supports, train_index=train_index
        )
        per = {
            a: auroc(labels[affordance == a], scores[affordance == a])
            for a in sorted(set(affordance))
        }
        rows.append({"dataset": profile, "setting": setting, "model": name, "per_affordance": per})
    return rows


def plot(points: list[dict[str, Any]], refs: list[dict[str, Any]], path: Path, part: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(p["dataset"], p["setting"]) for p in points})
    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 3.8), squeeze=False)
    for ax, (dataset, setting) in zip(axes[0], panels, strict=True):
        mine = [p for p in points if (p["dataset"], p["setting"]) == (dataset, setting)]
        for model in dict.fromkeys(p["model"] for p in mine):
            curve = [(p["cpu_s"], p["auroc"]) for p in mine if p["model"] == model]
            ax.plot(*zip(*curve, strict=True), marker="o", label=model)
        for r in refs:
            if (r["dataset"], r["setting"]) == (dataset, setting):
                value = float(np.nanmean(list(r["per_affordance"].values())))
                ax.axhline(value, linestyle="--", linewidth=1, color="grey")
                ax.annotate(
                    r["model"],
                    (0.01, value),
                    xycoords=("axes fraction", "data"),
                    fontsize=7,
                    color="grey",
                    va="bottom",
                )
        ax.set_title(f"{dataset} {setting}, {part}")
        ax.set_xlabel("training CPU-seconds")
        ax.set_ylabel("test AUROC (mean over affordances)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--profiles", default="sim-ycbusr,sim-vtgp")
    p.add_argument("--scale", type=float, default=1.0, help="vt simulate --scale")
    p.add_argument("--models", default="baseline,agn,agn-t")
    p.add_argument("--settings", default="seen,unseen")
    p.add_argument("--fold", type=int, default=0)
    p.add_argument("--recipe", default="fast")
    p.add_argument("--lr", type=float, default=None, help="replaces the recipe's learning rate")
    p.add_argument("--warmup", type=int, default=None, help="replaces the recipe's warm-up steps")
    p.add_argument("--set", action="append", default=[], help="model config field=value")
    p.add_argument("--steps", type=int, default=450)
    p.add_argument("--eval-every", type=int, default=150)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--seed", type=int, default=0, help="seed of weights, supports, flips, order")
    p.add_argument(
        "--precision",
        default="auto",
        help="fp32, bf16, or auto (bf16 where the CPU has bf16 kernels)",
    )
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--no-augment", action="store_true")
    p.add_argument("--no-turns", action="store_true", help="flips only: no quarter turns")
    p.add_argument("--affordance", action="append", dest="affordances", help="train on these only")
    p.add_argument("--train-auroc", action="store_true", help="also score 1000 training episodes")
    p.add_argument("--within", action="store_true", help="same configurations, a fifth held out")
    p.add_argument("--objects", type=lambda s: s.split(","), help="with --within: only these")
    p.add_argument("--within-seed", type=int, default=123, help="draws --within's test part")
    p.add_argument("--probe-supports", action="store_true", help="score inverted, no supports")
    p.add_argument(
        "--true-centre", action="store_true", help="first keypoint: the true CoM (a ceiling)"
    )
    p.add_argument("--png", type=Path, default=Path("learn.png"))
    p.add_argument("--json", type=Path, default=None, help="also write the curve points here")
    args = p.parse_args()
    if args.objects is not None and not args.within:
        p.error("--objects needs --within")
    args.overrides = dict((k, parse_value(v)) for k, v in (item.split("=", 1) for item in args.set))
    torch.set_num_threads(args.threads)
    if args.precision == "auto":
        args.precision = fastest_precision()
    print(
        f"recipe {args.recipe} lr {args.lr or 'recipe'} warmup {args.warmup or 'recipe'}"
        f" overrides {args.overrides} precision {args.precision} threads {args.threads}"
        f" batch {args.batch} k {K} scale {args.scale}",
        flush=True,
    )
    points: list[dict[str, Any]] = []
    refs: list[dict[str, Any]] = []
    for profile in args.profiles.split(","):
        ds = simulate(profile, seed=0, scale=args.scale)
        for setting in args.settings.split(","):
            for model in args.models.split(","):
                points += run_curve(ds, profile, setting, model, args)
            # The reference rows (chance / centroid / oracle), on the same test episodes.
            for r in reference_rows(ds, profile, setting, args):
                refs.append(r)
                print(
                    f"{profile:10s} {setting:6s} {r['model']:14s} reference"
                    f"  ({per_text(r['per_affordance'])})"
                )
    part = "same configurations" if args.within else f"fold {args.fold}"
    plot(points, refs, args.png, part)
    print(f"wrote {args.png}")
    if args.json is not None:
        args.json.write_text(json.dumps({"points": points, "references": refs}, indent=1))


if __name__ == "__main__":
    main()
