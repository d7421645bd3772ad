"""AUROC per fold, mean ± sd across folds, and results files whose figures recompute from their
per-episode scores with scikit-learn."""

from __future__ import annotations

import json
import logging
import math
import statistics
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from vtmodels.metrics import DDOF, auroc, format_mean_sd, summarize_folds
from vtmodels.results import (
    RESULTS_FORMAT,
    VtResultsError,
    combined_episodes_sha256,
    episode_records,
    load_result,
    metrics_from_episodes,
    result_file_name,
    write_result,
)


def build_result(
    model: str,
    setting: str,
    fold: int,
    seed: int = 0,
    n: int = 60,
    affordances: tuple[str, ...] = ("grasp", "push_translate"),
    ks: tuple[int, ...] = (4, 5),
    dataset: str = "sim-vtgp",
    one_class: tuple[str, int] | None = None,
) -> dict[str, Any]:
    """A complete results dict with random scores that carry some signal."""
    rng = np.random.default_rng(seed)
    affs, kk, scores, labels, queries = [], [], [], [], []
    for a in affordances:
        for k in ks:
            y = rng.integers(0, 2, n)
            if one_class == (a, k):
                y[:] = 1
            s = np.clip(0.5 + 0.25 * (y - 0.5) + rng.normal(0, 0.2, n), 0, 1).astype(np.float32)
            affs += [a] * n
            kk += [k] * n
            scores += s.tolist()
            labels += y.tolist()
            queries += rng.integers(0, 1000, n).tolist()
    per_episode = episode_records(affs, kk, scores, labels, queries)
    return {
        "vt_results": RESULTS_FORMAT,
        "model": model,
        "dataset": dataset,
        "dataset_sha256": "d" * 64,
        "split_sha256": "s" * 64,
        "setting": setting,
        "fold": fold,
        "n_folds": 5,
        "episodes_sha256": combined_episodes_sha256({k: f"{k}" * 64 for k in ks}),
        "episodes": [],
        "per_episode": per_episode,
        "metrics": metrics_from_episodes(per_episode),
        "train_s": 10.0 + fold,
        "eval_s": 1.0,
        "checkpoint": {"model": model, "epoch": 1},
        "budget": "quick",
        "epochs": 1,
        "max_steps_per_epoch": 4,
        "train_k": max(ks),
        "seed": 0,
        "precision": "fp32",
        "device": "cpu",
        "torch_version": "2.x",
        "vt_version": "0.1.0",
        "git_commit": "abc",
        "config_sha256": "c" * 64,
        "timestamp_utc": f"2024-01-0{fold + 1}T00:00:00Z",
    }


def test_auroc_matches_hand_count_with_ties() -> None:
    # positives 0.35, 0.8 vs negatives 0.1, 0.4: pairs won 0.35>0.1, 0.8>0.1, 0.8>0.4 -> 3 of 4
    assert auroc([0, 0, 1, 1], [0.1, 0.4, 0.35, 0.8]) == pytest.approx(0.75)
    # a tie counts one half
    assert auroc([0, 1], [0.5, 0.5]) == pytest.approx(0.5)
    assert auroc([0, 1, 1], [0.2, 0.2, 0.9]) == pytest.approx((0.5 + 1.0) / 2)


def test_auroc_one_class_is_nan_not_an_error(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO, logger="vtmodels.metrics"):
        assert math.isnan(auroc([1, 1, 1], [0.1, 0.2, 0.3]))
        assert math.isnan(auroc([], []))
    assert "one class" in caplog.text


def test_auroc_agrees_with_sklearn_on_random_data() -> None:
    rng = np.random.default_rng(3)
    y = rng.integers(0, 2, 500)
    s = rng.random(500) + 0.3 * y
    assert auroc(y, s) == pytest.approx(roc_auc_score(y, s), abs=1e-15)


def test_fold_summary_sample_sd_and_nan_folds() -> None:
    values = [0.8, 0.9, 0.7, 0.85, 0.75]
    s = summarize_folds(values)
    assert DDOF == 1 and s.ddof == 1
    assert s.mean == pytest.approx(0.8)
    # hand: squared deviations 0 + .01 + .01 + .0025 + .0025 = .025, / (5 - 1) -> sqrt(.00625)
    assert s.std == pytest.approx(math.sqrt(0.00625))
    assert s.std == pytest.approx(statistics.stdev(values))
    assert summarize_folds(values, ddof=0).std == pytest.approx(statistics.pstdev(values))
    s = summarize_folds([0.8, math.nan, 0.6])
    assert (s.n_folds, s.n_undefined) == (2, 1)
    assert s.mean == pytest.approx(0.7)
    assert s.std == pytest.approx(statistics.stdev([0.8, 0.6]))
    one = summarize_folds([0.8])
    assert one.mean == pytest.approx(0.8) and math.isnan(one.std)
    assert math.isnan(summarize_folds([math.nan]).mean)


def test_display_format() -> None:
    assert format_mean_sd(0.84249, 0.0131) == "0.842 ± 0.013"
    assert format_mean_sd(0.8, math.nan) == "0.800 ± n/a"
    assert format_mean_sd(math.nan, math.nan) == "n/a"


def test_results_file_auroc_recomputes_with_sklearn(tmp_path: Path) -> None:
    r = build_result("agn-t", "seen", 2, seed=7, one_class=("push_translate", 4))
    path = write_result(r, tmp_path / result_file_name("agn-t", "seen", 2))
    assert path.name == "agn-t_seen_fold2.result.json"
    text = path.read_text()
    assert "NaN" not in text  # JSON has no NaN: the undefined AUROC is null
    back = load_result(path)
    groups: dict[tuple[str, int], tuple[list[int], list[float]]] = {}
    for e in back["per_episode"]:
        y, s = groups.setdefault((e["affordance"], e["k"]), ([], []))
        y.append(e["label"])
        s.append(e["score"])
    assert len(back["metrics"]) == len(groups) == 4
    for m in back["metrics"]:
        y, s = groups[(m["affordance"], m["k"])]
        assert m["metric"] == "auroc" and m["n_episodes"] == len(y)
        if (m["affordance"], m["k"]) == ("push_translate", 4):
            assert math.isnan(m["value"])
            assert json.loads(text)["metrics"][m_index(back, m)]["value"] is None
        else:
            assert m["value"] == roc_auc_score(y, s)
            assert 0.5 < m["value"] < 1.0  # the fake scores carry signal


def m_index(result: dict[str, Any], m: dict[str, Any]) -> int:
    return [(x["affordance"], x["k"]) for x in result["metrics"]].index((m["affordance"], m["k"]))


def test_scores_round_trip_float32_exactly() -> None:
    s = np.float32(0.123456789)
    rec = episode_records(["grasp"], [5], [float(s)], [1], [0])[0]
    assert np.float32(rec["score"]) == s


def test_write_result_rejects_missing_key_and_leaves_nothing(tmp_path: Path) -> None:
    r = build_result("agn", "seen", 0)
    del r["episodes_sha256"]
    with pytest.raises(VtResultsError, match="episodes_sha256"):
        write_result(r, tmp_path / "x.result.json")
    assert list(tmp_path.iterdir()) == []


def test_load_result_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.result.json"
    bad.write_text("{not json")
    with pytest.raises(VtResultsError, match=r"bad\.result\.json"):
        load_result(bad)
    with pytest.raises(VtResultsError, match="no such results file"):
        load_result(tmp_path / "missing.result.json")


def test_combined_episode_sha() -> None:
    assert combined_episodes_sha256({5: "a" * 64}) == "a" * 64
    two = combined_episodes_sha256({5: "b" * 64, 4: "a" * 64})
    assert two == combined_episodes_sha256({4: "a" * 64, 5: "b" * 64})
    assert two != combined_episodes_sha256({4: "b" * 64, 5: "a" * 64})


@pytest.mark.parametrize(("k", "n"), [(0, 10), (3, 10), (10, 10), (18, 30), (133, 300), (1, 1)])
def test_wilson_interval_matches_scipy(k: int, n: int) -> None:
    from scipy.stats import binomtest

    from vtmodels.metrics import wilson_interval

    ci = binomtest(k, n).proportion_ci(0.95, method="wilson")
    assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_wilson_interval_by_hand() -> None:
    from vtmodels.metrics import wilson_interval

    # p = 0.6, n = 30, z = 1.95996: centre 0.58865, half-width 0.16545
    low, high = wilson_interval(18, 30)
    assert (round(low, 4), round(high, 4)) == (0.4232, 0.7541)
