"""The leaderboard: results files folded into one row per (model, dataset, setting, affordance,
k, metric), with the paper's published rows beside ours (DESIGN section 8, paper Tables I-III).

Columns are :data:`COLUMNS` in that order (fixed by DESIGN section 8), then :data:`EXTRA_COLUMNS`.
For a row of ours (``source = "vt"``):

* ``fold_0`` .. ``fold_4``: the fold's AUROC (NaN where undefined or not run);
* ``mean``, ``std``: over the defined folds, ``std`` with ``ddof`` (see :mod:`vtmodels.metrics`);
  ``n_folds``: how many folds the mean is over; ``n_folds_split``: how many the split file has;
* ``display``: ``"0.842 ± 0.013"``;
* ``train_s``, ``eval_s``: wall seconds summed over the row's folds (one training per fold serves
  every affordance and k of that fold, so rows of one model and setting repeat the same total);
* ``seed``, ``epochs``, ``git_commit``, ...: the value shared by the row's folds (values that differ
  are joined with ``;``); ``timestamp_utc``: the latest fold's.

Paper rows (``source = "paper"``) carry the published mean and sd as printed, ``ddof`` empty (the
paper does not say), no per-fold values, and ``reference`` naming the table. Their ``dataset`` is
``ycbusr`` (YCBUSR, Veres et al. 2020) or ``vtgp`` (the authors' visuo-tactile grasp and push set);
our simulated stand-ins are ``sim-ycbusr`` and ``sim-vtgp`` (:func:`paper_dataset` maps them).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vtdata import schema as S
from vtdata.atomic import atomic_path
from vtmodels.metrics import DDOF, METRIC_AUROC, summarize_folds
from vtmodels.results import VtResultsError, load_results

N_FOLD_COLUMNS = 5
COLUMNS = (
    "model",
    "dataset",
    "source",
    "setting",
    "affordance",
    "k",
    "metric",
    "mean",
    "std",
    "ddof",
    "n_folds",
    *(f"fold_{i}" for i in range(N_FOLD_COLUMNS)),
    "display",
    "seed",
    "epochs",
    "git_commit",
    "config_sha256",
    "dataset_sha256",
    "split_sha256",
    "vt_version",
    "torch_version",
    "device",
    "train_s",
    "eval_s",
    "timestamp_utc",
)
# ci_low / ci_high: the 95 % Wilson interval of a success rate (policy rows; empty for AUROC).
EXTRA_COLUMNS = (
    "n_folds_split",
    "budget",
    "precision",
    "n_episodes",
    "ci_low",
    "ci_high",
    "reference",
)

SOURCE_VT = "vt"
SOURCE_PAPER = "paper"
PAPER = (
    "Liang, Fang et al., Visuo-Tactile Manipulation Planning Using Reinforcement Learning"
    " with Affordance Representation, section IV-B"
)
MODEL_ORDER = (
    "baseline",
    "agn",
    "agn-t",
    "agn-tactile",
    "agn-vision",
    "agn-t-k5",
    "agn-t-interp",
    "agn-t-onemap",
    "agn-t-keypoints",
    "baseline-spatial",
    "agn-spatial",
    "agn-t-spatial",
    "baseline-tiled",
    "agn-tiled",
    "agn-t-tiled",
    "chance",
    "centroid",
    "oracle",
)
SETTING_ORDER = ("seen", "unseen")

# Paper Tables I-III (and one figure quoted in the text of IV-B): (dataset, model, setting,
# affordance, k, mean, sd, reference). Tables II and III use five explorations ("the number of
# previous explorations for model benchmarking is mainly set as 5", section IV-A).
_REPORTED: tuple[tuple[str, str, str, str, int, float, float, str], ...] = (
    ("ycbusr", "baseline", "seen", "grasp", 4, 0.903, 0.03, "Table I"),
    ("ycbusr", "baseline", "seen", "grasp", 5, 0.910, 0.03, "Table I"),
    ("ycbusr", "agn", "seen", "grasp", 4, 0.913, 0.03, "Table I"),
    ("ycbusr", "agn", "seen", "grasp", 5, 0.938, 0.03, "Table I"),
    ("ycbusr", "baseline", "unseen", "grasp", 4, 0.898, 0.02, "Table I"),
    ("ycbusr", "baseline", "unseen", "grasp", 5, 0.905, 0.02, "Table I"),
    ("ycbusr", "agn", "unseen", "grasp", 4, 0.907, 0.03, "Table I"),
    ("ycbusr", "agn", "unseen", "grasp", 5, 0.930, 0.03, "Table I"),
    ("vtgp", "baseline", "seen", "grasp", 5, 0.743, 0.03, "Table II"),
    ("vtgp", "agn", "seen", "grasp", 5, 0.768, 0.03, "Table II"),
    ("vtgp", "agn-t", "seen", "grasp", 5, 0.792, 0.03, "Table II"),
    ("vtgp", "baseline", "unseen", "grasp", 5, 0.721, 0.04, "Table II"),
    ("vtgp", "agn", "unseen", "grasp", 5, 0.754, 0.03, "Table II"),
    ("vtgp", "agn-t", "unseen", "grasp", 5, 0.769, 0.03, "Table II"),
    ("vtgp", "agn-tactile", "seen", "grasp", 5, 0.803, 0.04, "section IV-B text"),
    ("vtgp", "agn-tactile", "unseen", "grasp", 5, 0.756, 0.04, "section IV-B text"),
    ("vtgp", "agn", "seen", "push_translate", 5, 0.448, 0.03, "Table III"),
    ("vtgp", "agn-t", "seen", "push_translate", 5, 0.863, 0.03, "Table III"),
    ("vtgp", "agn", "unseen", "push_translate", 5, 0.431, 0.04, "Table III"),
    ("vtgp", "agn-t", "unseen", "push_translate", 5, 0.846, 0.03, "Table III"),
    ("vtgp", "agn", "seen", "push_cw", 5, 0.512, 0.04, "Table III"),
    ("vtgp", "agn-t", "seen", "push_cw", 5, 0.845, 0.03, "Table III"),
    ("vtgp", "agn", "unseen", "push_cw", 5, 0.497, 0.03, "Table III"),
    ("vtgp", "agn-t", "unseen", "push_cw", 5, 0.812, 0.04, "Table III"),
    ("vtgp", "agn", "seen", "push_ccw", 5, 0.491, 0.03, "Table III"),
    ("vtgp", "agn-t", "seen", "push_ccw", 5, 0.843, 0.04, "Table III"),
    ("vtgp", "agn", "unseen", "push_ccw", 5, 0.462, 0.03, "Table III"),
    ("vtgp", "agn-t", "unseen", "push_ccw", 5, 0.891, 0.04, "Table III"),
)
PAPER_EPOCHS = 1000  # section III-A: "The model training epoch is 1000."


def paper_dataset(name: str) -> str:
    """The paper's dataset that ``name`` stands in for: ``sim-ycbusr`` -> ``ycbusr``."""
    return name[4:] if name.startswith("sim-") else name


def _empty_row() -> dict[str, Any]:
    return dict.fromkeys((*COLUMNS, *EXTRA_COLUMNS), None)


def reported_rows() -> pd.DataFrame:
    """The paper's published AUROC rows (Tables I-III), ``source = "paper"``, in :data:`COLUMNS`
    then :data:`EXTRA_COLUMNS` order. Per-fold values are not published: ``fold_*`` are NaN."""
    rows = []
    for dataset, model, setting, affordance, k, mean, sd, ref in _REPORTED:
        row = _empty_row()
        row.update(
            model=model,
            dataset=dataset,
            source=SOURCE_PAPER,
            setting=setting,
            affordance=affordance,
            k=k,
            metric=METRIC_AUROC,
            mean=mean,
            std=sd,
            n_folds=5,
            display=f"{mean:.3f} ± {sd:.2f}",
            epochs=str(PAPER_EPOCHS),
            reference=f"{PAPER}, {ref}",
            n_folds_split=5,
        )
        for i in range(N_FOLD_COLUMNS):
            row[f"fold_{i}"] = math.nan
        rows.append(row)
    return _frame(rows)


def _joined(values: Iterable[Any]) -> str:
    """The distinct values in first-seen order, joined with ``;``."""
    seen: list[str] = []
    for v in values:
        s = "" if v is None else str(v)
        if s not in seen:
            seen.append(s)
    return ";".join(seen)


def _group_key(r: Mapping[str, Any]) -> tuple[Any, ...]:
    # Results that differ in data, split or budget are different rows even for the same model.
    return (
        r["model"],
        r["dataset"],
        r["setting"],
        r["dataset_sha256"],
        r["split_sha256"],
        r["budget"],
        r["epochs"],
        r["precision"],
    )


def rows_from_results(results: Sequence[Mapping[str, Any]]) -> pd.DataFrame:
    """Leaderboard rows (``source = "vt"``) from loaded results dicts."""
    groups: dict[tuple[Any, ...], dict[int, Mapping[str, Any]]] = {}
    for r in results:
        by_fold = groups.setdefault(_group_key(r), {})
        fold = int(r["fold"])
        if fold in by_fold:
            raise VtResultsError(
                f"two results files for model {r['model']} {r['setting']} fold {fold} on "
                f"{r['dataset']} with the same split and budget: keep one"
            )
        by_fold[fold] = r
    rows = []
    for by_fold in groups.values():
        folds = [by_fold[f] for f in sorted(by_fold)]
        first = folds[0]
        n_split = int(first["n_folds"])
        values: dict[tuple[str, int, str], dict[int, float]] = {}
        n_episodes: dict[tuple[str, int, str], int] = {}
        for r in folds:
            for m in r["metrics"]:
                key = (str(m["affordance"]), int(m["k"]), str(m["metric"]))
                v = m["value"]
                values.setdefault(key, {})[int(r["fold"])] = math.nan if v is None else float(v)
                n_episodes[key] = n_episodes.get(key, 0) + int(m.get("n_episodes", 0))
        for (affordance, k, metric), per_fold in values.items():
            n_cols = max(N_FOLD_COLUMNS, n_split)
            fold_values = [per_fold.get(i, math.nan) for i in range(n_cols)]
            summary = summarize_folds(fold_values, ddof=DDOF)
            row = _empty_row()
            row.update(
                model=first["model"],
                dataset=first["dataset"],
                source=SOURCE_VT,
                setting=first["setting"],
                affordance=affordance,
                k=k,
                metric=metric,
                mean=summary.mean,
                std=summary.std,
                ddof=summary.ddof,
                n_folds=summary.n_folds,
                display=summary.display,
                seed=_joined(r["seed"] for r in folds),
                epochs=_joined(r["epochs"] for r in folds),
                git_commit=_joined(r["git_commit"] for r in folds),
                config_sha256=_joined(r.get("config_sha256") for r in folds),
                dataset_sha256=first["dataset_sha256"],
                split_sha256=first["split_sha256"],
                vt_version=_joined(r["vt_version"] for r in folds),
                torch_version=_joined(r["torch_version"] for r in folds),
                device=_joined(r["device"] for r in folds),
                train_s=float(sum(float(r["train_s"]) for r in folds)),
                eval_s=float(sum(float(r["eval_s"]) for r in folds)),
                timestamp_utc=max(str(r.get("timestamp_utc", "")) for r in folds),
                n_folds_split=n_split,
                budget=first["budget"],
                precision=first["precision"],
                n_episodes=n_episodes[(affordance, k, metric)],
                reference="",
            )
            for i, v in enumerate(fold_values):
                row[f"fold_{i}"] = v
            rows.append(row)
    return _frame(rows)


def _order(values: pd.Series, order: Sequence[str]) -> pd.Series:
    return values.map(lambda v: order.index(v) if v in order else len(order))


def _frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    fixed = [*COLUMNS, *EXTRA_COLUMNS]
    df = pd.DataFrame(rows)
    if df.empty:
        return pd.DataFrame(columns=fixed)
    extra_folds = sorted(
        (c for c in df.columns if c.startswith("fold_") and c not in fixed),
        key=lambda c: int(c[5:]),
    )
    df = df[[*fixed, *extra_folds]]
    return sort_rows(df)


def sort_rows(df: pd.DataFrame) -> pd.DataFrame:
    """Rows by dataset, affordance (schema order), k, setting, model (paper order), source."""
    if df.empty:
        return df
    keys = pd.DataFrame(
        {
            "d": df["dataset"].map(paper_dataset),
            "a": _order(df["affordance"], S.AFFORDANCES),
            "k": df["k"].astype(int),
            "s": _order(df["setting"], SETTING_ORDER),
            "m": _order(df["model"], MODEL_ORDER),
            "m2": df["model"],
            "src": _order(df["source"], (SOURCE_VT, SOURCE_PAPER)),
            "dn": df["dataset"],
        },
        index=df.index,
    )
    order = keys.sort_values(list(keys.columns), kind="stable").index
    return df.loc[order].reset_index(drop=True)


def export(results_dir: str | os.PathLike[str], include_reported: bool = False) -> pd.DataFrame:
    """The leaderboard of every results file under ``results_dir`` (recursively), optionally
    with the paper's rows; columns :data:`COLUMNS` then :data:`EXTRA_COLUMNS`."""
    df = rows_from_results(load_results(results_dir))
    if include_reported:
        df = sort_rows(pd.concat([df, reported_rows()], ignore_index=True))
    return df


def write_csv(df: pd.DataFrame, path: str | os.PathLike[str]) -> None:
    """Write the leaderboard CSV atomically (NaN as an empty field, floats at full precision)."""
    out = Path(path)
    with atomic_path(out) as tmp:
        df.to_csv(tmp, index=False, na_rep="")


SHOW_COLUMNS = ("model", "dataset", "source", "setting", "affordance", "k", "display", "n_folds")


def show_frame(df: pd.DataFrame, columns: Sequence[str] = SHOW_COLUMNS) -> pd.DataFrame:
    """The columns a reader looks at first, as strings (what ``vt leaderboard show`` renders)."""
    view = df[list(columns)].copy()
    return view.map(_cell) if hasattr(view, "map") else view.applymap(_cell)


def _cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, (float, np.floating)):
        return f"{v:.3f}"
    return str(v)


def side_by_side(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (dataset, affordance, k, setting), one column per model and source: ours
    (``agn-t``) beside the paper's (``agn-t paper``). A simulated dataset shares its rows with
    the paper dataset it stands in for (``sim-vtgp`` with ``vtgp``); ``dataset`` names ours
    where we have rows, else the paper's."""
    if df.empty:
        return pd.DataFrame()
    d = df.assign(paper_dataset=df["dataset"].map(paper_dataset))
    ours_names = (
        d[d["source"] == SOURCE_VT].groupby("paper_dataset")["dataset"].agg(_joined).to_dict()
    )
    models = sorted(
        d["model"].unique(),
        key=lambda m: (MODEL_ORDER.index(m) if m in MODEL_ORDER else len(MODEL_ORDER), m),
    )
    index_cols = ["paper_dataset", "affordance", "k", "setting"]
    out_rows = []
    for key, g in d.groupby(index_cols, sort=False):
        row: dict[str, Any] = dict(zip(index_cols, key, strict=True))
        row["paper_dataset"] = ours_names.get(key[0], key[0])
        for m in models:
            for source, suffix in ((SOURCE_VT, ""), (SOURCE_PAPER, " paper")):
                hit = g[(g["model"] == m) & (g["source"] == source)]
                if len(hit):
                    row[m + suffix] = _joined(hit["display"])
        out_rows.append(row)
    wide = pd.DataFrame(out_rows).fillna("").rename(columns={"paper_dataset": "dataset"})
    value_cols = [
        c for m in models for c in (m, m + " paper") if c in wide.columns and (wide[c] != "").any()
    ]
    return wide[["dataset", "affordance", "k", "setting", *value_cols]]


def to_markdown(df: pd.DataFrame) -> str:
    """A GitHub Markdown pipe table of ``df`` (cells as strings, ``|`` escaped)."""
    cols = [str(c) for c in df.columns]
    cells = [[_cell(v).replace("|", "\\|") for v in row] for row in df.itertuples(index=False)]
    numeric = [
        all(_is_number(r[j]) for r in cells if r[j]) and any(r[j] for r in cells)
        for j in range(len(cols))
    ]
    lines = [
        "| " + " | ".join(cols) + " |",
        "| " + " | ".join("---:" if n else "---" for n in numeric) + " |",
    ]
    lines += ["| " + " | ".join(r) + " |" for r in cells]
    return "\n".join(lines) + "\n"


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
