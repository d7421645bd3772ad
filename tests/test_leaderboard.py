"""Leaderboard export: DESIGN section 8 columns in order, one row per (model, dataset, setting,
affordance, k, metric), fold values recomputed with scikit-learn, the paper's rows, ROC PNGs."""

from __future__ import annotations

import csv
import math
import re
import statistics
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from tests.test_metrics import build_result
from vtmodels.evaluation.leaderboard import (
    COLUMNS,
    EXTRA_COLUMNS,
    export,
    reported_rows,
    side_by_side,
    to_markdown,
    write_csv,
)
from vtmodels.evaluation.roc import plot_k_curves, plot_roc_curves
from vtmodels.results import VtResultsError, load_results, result_file_name, write_result

DESIGN_COLUMNS = (
    "model,dataset,source,setting,affordance,k,metric,mean,std,ddof,n_folds,fold_0,fold_1,fold_2,"
    "fold_3,fold_4,display,seed,epochs,git_commit,config_sha256,dataset_sha256,split_sha256,"
    "vt_version,torch_version,device,train_s,eval_s,timestamp_utc"
).split(",")

MODELS = ("baseline", "agn-t")
SETTINGS = ("seen", "unseen")


def _write_folder(root: Path, folds: range = range(5)) -> None:
    for i, model in enumerate(MODELS):
        for j, setting in enumerate(SETTINGS):
            for fold in folds:
                r = build_result(model, setting, fold, seed=100 * i + 10 * j + fold)
                write_result(r, root / result_file_name(model, setting, fold))


def test_columns_are_design_section_8_in_order(tmp_path: Path) -> None:
    assert list(COLUMNS) == DESIGN_COLUMNS
    _write_folder(tmp_path)
    df = export(tmp_path)
    assert list(df.columns[: len(DESIGN_COLUMNS)]) == DESIGN_COLUMNS
    assert list(df.columns) == [*DESIGN_COLUMNS, *EXTRA_COLUMNS]
    out = tmp_path / "lb" / "leaderboard.csv"
    write_csv(df, out)
    with out.open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == [*DESIGN_COLUMNS, *EXTRA_COLUMNS]
    # 2 models x 2 settings x 2 affordances x 2 k, one metric
    assert len(rows) - 1 == len(df) == 2 * 2 * 2 * 2


def test_fold_values_mean_and_sd_recompute_from_episodes(tmp_path: Path) -> None:
    _write_folder(tmp_path)
    df = export(tmp_path)
    results = load_results(tmp_path)
    row = df[
        (df.model == "agn-t") & (df.setting == "unseen") & (df.affordance == "grasp") & (df.k == 4)
    ].iloc[0]
    per_fold = []
    for fold in range(5):
        (r,) = [
            x
            for x in results
            if x["model"] == "agn-t" and x["setting"] == "unseen" and x["fold"] == fold
        ]
        eps = [e for e in r["per_episode"] if e["affordance"] == "grasp" and e["k"] == 4]
        per_fold.append(roc_auc_score([e["label"] for e in eps], [e["score"] for e in eps]))
        assert row[f"fold_{fold}"] == pytest.approx(per_fold[-1], abs=1e-12)
    assert row["mean"] == pytest.approx(statistics.mean(per_fold))
    assert row["std"] == pytest.approx(statistics.stdev(per_fold))
    assert row["ddof"] == 1 and row["n_folds"] == 5 and row["source"] == "vt"
    assert row["display"] == f"{statistics.mean(per_fold):.3f} ± {statistics.stdev(per_fold):.3f}"
    assert re.fullmatch(r"0\.\d{3} ± 0\.\d{3}", row["display"])
    assert row["train_s"] == pytest.approx(sum(10.0 + f for f in range(5)))
    assert row["timestamp_utc"] == "2024-01-05T00:00:00Z"
    assert row["dataset"] == "sim-vtgp" and row["epochs"] == "1" and row["budget"] == "quick"


def test_missing_fold_and_undefined_fold(tmp_path: Path) -> None:
    _write_folder(tmp_path, folds=range(4))
    r = build_result("agn", "seen", 0, one_class=("grasp", 5))
    write_result(r, tmp_path / result_file_name("agn", "seen", 0))
    df = export(tmp_path)
    row = df[(df.model == "baseline") & (df.setting == "seen")].iloc[0]
    assert row["n_folds"] == 4 and row["n_folds_split"] == 5 and math.isnan(row["fold_4"])
    row = df[(df.model == "agn") & (df.affordance == "grasp") & (df.k == 5)].iloc[0]
    assert row["n_folds"] == 0 and math.isnan(row["mean"]) and row["display"] == "n/a"


def test_duplicate_fold_is_an_error(tmp_path: Path) -> None:
    r = build_result("agn", "seen", 0)
    write_result(r, tmp_path / "a" / result_file_name("agn", "seen", 0))
    write_result(r, tmp_path / "b" / result_file_name("agn", "seen", 0))
    with pytest.raises(VtResultsError, match="fold 0"):
        export(tmp_path)


def test_empty_folder_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(VtResultsError, match=r"no .*result\.json files"):
        export(tmp_path)


def test_reported_rows_are_the_papers_tables() -> None:
    df = reported_rows()
    assert list(df.columns) == [*DESIGN_COLUMNS, *EXTRA_COLUMNS]
    assert (df.source == "paper").all() and (df.metric == "auroc").all()

    def value(dataset: str, model: str, setting: str, affordance: str, k: int) -> float:
        hit = df[
            (df.dataset == dataset)
            & (df.model == model)
            & (df.setting == setting)
            & (df.affordance == affordance)
            & (df.k == k)
        ]
        assert len(hit) == 1
        return float(hit.iloc[0]["mean"])

    # Table I: YCBUSR, baseline and AGN at k = 4 and 5
    ycb = df[df.dataset == "ycbusr"]
    assert len(ycb) == 8 and set(ycb.model) == {"baseline", "agn"} and set(ycb.k) == {4, 5}
    assert value("ycbusr", "agn", "seen", "grasp", 5) == 0.938
    assert value("ycbusr", "baseline", "unseen", "grasp", 4) == 0.898
    # Table II: grasp on the authors' set
    assert value("vtgp", "agn-t", "seen", "grasp", 5) == 0.792
    assert value("vtgp", "baseline", "unseen", "grasp", 5) == 0.721
    # Table III: push, AGN and AGN-T only
    push = df[df.affordance.str.startswith("push")]
    assert len(push) == 12 and set(push.model) == {"agn", "agn-t"}
    assert value("vtgp", "agn-t", "unseen", "push_ccw", 5) == 0.891
    assert value("vtgp", "agn", "seen", "push_translate", 5) == 0.448
    row = df[(df.dataset == "ycbusr") & (df.model == "agn") & (df.k == 4)].iloc[0]
    assert row["display"] in ("0.913 ± 0.03", "0.907 ± 0.03")
    assert "Table I" in row["reference"]
    assert df[[f"fold_{i}" for i in range(5)]].isna().all().all()


def test_include_reported_and_side_by_side(tmp_path: Path) -> None:
    _write_folder(tmp_path)
    df = export(tmp_path, include_reported=True)
    assert set(df.source) == {"vt", "paper"}
    assert len(df) == 16 + len(reported_rows())
    wide = side_by_side(df)
    assert "vtgp" not in set(wide.dataset)  # the paper's rows sit in sim-vtgp's rows
    row = wide[
        (wide.dataset == "sim-vtgp")
        & (wide.affordance == "grasp")
        & (wide.k == 5)
        & (wide.setting == "seen")
    ].iloc[0]
    assert row["agn-t paper"] == "0.792 ± 0.03"
    ycb = wide[wide.dataset == "ycbusr"]  # no rows of ours: the paper's dataset name
    assert len(ycb) == 4 and set(ycb["agn paper"]) >= {"0.938 ± 0.03"}
    ours = df[
        (df.source == "vt")
        & (df.model == "agn-t")
        & (df.affordance == "grasp")
        & (df.k == 5)
        & (df.setting == "seen")
    ].iloc[0]
    assert row["agn-t"] == ours["display"]


def test_markdown_table_shape(tmp_path: Path) -> None:
    _write_folder(tmp_path)
    df = export(tmp_path)[["model", "setting", "affordance", "k", "display"]]
    md = to_markdown(df)
    lines = md.strip().split("\n")
    assert lines[0] == "| model | setting | affordance | k | display |"
    assert lines[1] == "| --- | --- | --- | ---: | --- |"
    assert len(lines) == 2 + len(df)
    assert all(line.count("|") == 6 for line in lines)


def test_roc_png_per_dataset_and_setting(tmp_path: Path) -> None:
    _write_folder(tmp_path)
    paths = plot_roc_curves(load_results(tmp_path), tmp_path / "plots")
    assert [p.name for p in paths] == ["roc_sim-vtgp_seen.png", "roc_sim-vtgp_unseen.png"]
    img = matplotlib.image.imread(paths[0])
    # 4 panels (2 affordances x 2 k) side by side: wider than tall, and not blank
    assert img.shape[1] > 3 * img.shape[0]
    assert np.asarray(img[..., :3]).std() > 0.05
    assert not [p for p in (tmp_path / "plots").iterdir() if p.name.startswith(".")]


def test_auroc_against_k_png_per_dataset_and_setting(tmp_path: Path) -> None:
    _write_folder(tmp_path)  # k = 4 and 5
    results = load_results(tmp_path)
    paths = plot_k_curves(results, tmp_path / "plots")
    assert [p.name for p in paths] == [
        "auroc_k_sim-vtgp_seen.png",
        "auroc_k_sim-vtgp_unseen.png",
    ]
    img = matplotlib.image.imread(paths[0])
    assert img.shape[1] > 1.5 * img.shape[0]  # two affordances: two panels side by side
    assert np.asarray(img[..., :3]).std() > 0.05
    one_k = [
        {**r, "metrics": [m for m in r["metrics"] if m["k"] == 5]} for r in results
    ]  # a single k draws no curve
    assert plot_k_curves(one_k, tmp_path / "none") == []
