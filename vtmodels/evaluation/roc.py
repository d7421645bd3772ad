"""ROC curve pictures of a results folder: one PNG per (dataset, setting).

Each PNG has one panel per (affordance, k); in a panel, each model's folds are drawn as thin lines
and their vertical average (true positive rate interpolated on a common false positive rate grid,
then averaged over the folds whose ROC is defined) as a thick line, labelled with the mean ± sd
AUROC of the folds (the leaderboard's figure, not the area under the averaged curve).

Drawn with matplotlib's object API on an Agg canvas, so no global backend is switched.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import rcParams
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from vtdata import schema as S
from vtdata.atomic import atomic_path
from vtmodels.evaluation.leaderboard import MODEL_ORDER, SETTING_ORDER
from vtmodels.metrics import auroc, roc_points, summarize_folds

FPR_GRID = np.linspace(0.0, 1.0, 101)


def _model_key(m: str) -> tuple[int, str]:
    return (MODEL_ORDER.index(m) if m in MODEL_ORDER else len(MODEL_ORDER), m)


def roc_file_name(dataset: str, setting: str) -> str:
    """``roc_sim-vtgp_seen.png``."""
    return f"roc_{dataset}_{setting}.png"


def plot_roc_curves(
    results: Sequence[Mapping[str, Any]], out_dir: str | os.PathLike[str], dpi: int = 110
) -> list[Path]:
    """Write one ROC PNG per (dataset, setting) of ``results`` into ``out_dir``; returns paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # (dataset, setting) -> (affordance, k) -> model -> [(fold, labels, scores)]
    tree: dict[tuple[str, str], dict[tuple[str, int], dict[str, list[Any]]]] = {}
    for r in results:
        panels = tree.setdefault((str(r["dataset"]), str(r["setting"])), {})
        grouped: dict[tuple[str, int], tuple[list[int], list[float]]] = {}
        for e in r["per_episode"]:
            y, s = grouped.setdefault((str(e["affordance"]), int(e["k"])), ([], []))
            y.append(int(e["label"]))
            s.append(float(e["score"]))
        for key, (y, s) in grouped.items():
            panels.setdefault(key, {}).setdefault(str(r["model"]), []).append(
                (int(r["fold"]), np.asarray(y), np.asarray(s))
            )
    paths = []
    for (dataset, setting), panels in sorted(
        tree.items(), key=lambda kv: (kv[0][0], SETTING_ORDER.index(kv[0][1]))
    ):
        keys = sorted(
            panels,
            key=lambda p: (S.AFFORDANCES.index(p[0]) if p[0] in S.AFFORDANCES else 99, p[1]),
        )
        fig, axes, colors = _panels(len(keys), {m for by in panels.values() for m in by}, dpi)
        for ax, (affordance, k) in zip(axes, keys, strict=True):
            _draw_panel(ax, panels[(affordance, k)], colors)
            ax.set_title(f"{affordance}, k = {k}", fontsize=10)
        fig.suptitle(f"{dataset}, {setting}: ROC per fold (thin) and fold average", fontsize=10)
        fig.tight_layout()
        path = out / roc_file_name(dataset, setting)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
        paths.append(path)
    return paths


def _panels(n: int, models: set[str], dpi: int) -> tuple[Figure, Any, dict[str, str]]:
    """A figure of ``n`` panels side by side on an Agg canvas, and one colour per model across
    them."""
    cycle = rcParams["axes.prop_cycle"].by_key()["color"]
    ordered = sorted(models, key=_model_key)
    colors = {m: cycle[i % len(cycle)] for i, m in enumerate(ordered)}
    fig = Figure(figsize=(3.4 * n, 3.6), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(1, n, squeeze=False)[0], colors


def _draw_panel(ax: Any, by_model: Mapping[str, list[Any]], colors: Mapping[str, str]) -> None:
    ax.plot([0, 1], [0, 1], color="0.7", lw=0.8, ls="--")
    for model in sorted(by_model, key=_model_key):
        color = colors[model]
        tprs, aucs = [], []
        for _fold, y, s in sorted(by_model[model], key=lambda t: t[0]):
            aucs.append(auroc(y, s))
            pts = roc_points(y, s)
            if pts is None:
                continue
            fpr, tpr = pts
            ax.plot(fpr, tpr, color=color, lw=0.6, alpha=0.35)
            tprs.append(np.interp(FPR_GRID, fpr, tpr))
        summary = summarize_folds(aucs)
        if tprs:
            mean_tpr = np.mean(tprs, axis=0)
            mean_tpr[0] = 0.0
            ax.plot(FPR_GRID, mean_tpr, color=color, lw=2.0, label=f"{model} {summary.display}")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.01)
    ax.set_xlabel("false positive rate")
    ax.set_ylabel("true positive rate")
    ax.set_aspect("equal")
    ax.legend(loc="lower right", fontsize=7)


def k_curve_file_name(dataset: str, setting: str) -> str:
    """``auroc_k_sim-vtgp_seen.png``."""
    return f"auroc_k_{dataset}_{setting}.png"


def plot_k_curves(
    results: Sequence[Mapping[str, Any]], out_dir: str | os.PathLike[str], dpi: int = 110
) -> list[Path]:
    """Write one PNG per (dataset, setting) of ``results`` that draws AUROC against k (the
    number of previous explorations): one panel per affordance, one line per model or
    reference row at the mean over its folds, the band its fold sd. Only a (dataset, setting)
    scored at two or more k is drawn; returns the paths."""
    out = Path(out_dir)
    # (dataset, setting) -> affordance -> model -> k -> [AUROC per fold]
    tree: dict[tuple[str, str], dict[str, dict[str, dict[int, list[float]]]]] = {}
    for r in results:
        panels = tree.setdefault((str(r["dataset"]), str(r["setting"])), {})
        for m in r["metrics"]:
            if m.get("metric", "auroc") != "auroc":
                continue
            by_k = panels.setdefault(str(m["affordance"]), {}).setdefault(str(r["model"]), {})
            by_k.setdefault(int(m["k"]), []).append(float(m["value"]))
    paths = []
    for (dataset, setting), panels in sorted(
        tree.items(), key=lambda kv: (kv[0][0], SETTING_ORDER.index(kv[0][1]))
    ):
        ks = {k for by_model in panels.values() for by_k in by_model.values() for k in by_k}
        if len(ks) < 2:
            continue
        affordances = sorted(panels, key=lambda a: S.AFFORDANCES.index(a))
        models = {m for by_model in panels.values() for m in by_model}
        fig, axes, colors = _panels(len(affordances), models, dpi)
        for ax, affordance in zip(axes, affordances, strict=True):
            for model in sorted(panels[affordance], key=_model_key):
                by_k = panels[affordance][model]
                xs = sorted(by_k)
                mean = np.array([np.nanmean(by_k[k]) for k in xs])
                sd = np.array([np.nanstd(by_k[k], ddof=1) if len(by_k[k]) > 1 else 0 for k in xs])
                ax.plot(xs, mean, marker="o", ms=3, color=colors[model], label=model)
                ax.fill_between(xs, mean - sd, mean + sd, color=colors[model], alpha=0.12)
            ax.set_title(affordance, fontsize=10)
            ax.set_xlabel("k (previous explorations)")
            ax.set_ylabel("AUROC (mean over folds)")
            ax.set_xticks(sorted(ks))
            ax.legend(loc="lower right", fontsize=7)
        sep = "\n" if len(affordances) == 1 else " "  # one panel is too narrow for one line
        fig.suptitle(f"{dataset}, {setting}:{sep}AUROC against k, fold sd shaded", fontsize=10)
        fig.tight_layout()
        path = out / k_curve_file_name(dataset, setting)
        out.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
        paths.append(path)
    return paths
