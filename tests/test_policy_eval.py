"""Success-rate evaluation of the six frameworks: metrics by hand, the same starts and
explorations for every framework, leaderboard rows, and ``vt eval-policy`` end to end on a tiny
sim-vtgp dataset with tiny checkpoints."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binomtest
from typer.testing import CliRunner

from tests.test_transitions import FakeSimulator
from vtdata.errors import VtError
from vtmodels.rl.explore_env import (
    EnvConfig,
    EpisodeStart,
    ExplorationEnv,
    map_argmax,
    oracle_location_map,
)
from vtmodels.rl.policy_eval import (
    METRIC_SUCCESS,
    PolicyRuns,
    leaderboard_rows,
    success_metrics,
)
from vtmodels.rl.rollouts import episode_starts


def test_success_metrics_by_hand() -> None:
    rows = []
    # Configuration A: 3 of 4 succeed; B: 1 of 4.
    for config, wins in (("A", [1, 1, 1, 0]), ("B", [1, 0, 0, 0])):
        for j, w in enumerate(wins):
            rows.append(
                {
                    "framework": "agn",
                    "affordance": "grasp",
                    "explorations": 2,
                    "config": config,
                    "pose": j,
                    "success": bool(w),
                    "success_within_budget": bool(w),
                    "attempts": 1,
                }
            )
    (m,) = success_metrics(rows)
    assert m["metric"] == METRIC_SUCCESS and m["n"] == 8
    assert m["value"] == pytest.approx(4 / 8)
    # sd over the configurations' rates 0.75 and 0.25 with ddof 1: |0.75 - 0.25| / sqrt(2)
    assert m["std"] == pytest.approx(0.5 / math.sqrt(2)) and m["ddof"] == 1
    assert m["per_config"] == {"A": 0.75, "B": 0.25}
    # RL frameworks also get the within-budget rate.
    rl = [dict(r, framework="agn-t+rl", success_within_budget=True) for r in rows]
    metrics = {x["metric"]: x["value"] for x in success_metrics(rl)}
    assert metrics == {"success_rate": 0.5, "success_within_budget": 1.0}


def test_start_value_and_greedy_return_metrics_by_hand() -> None:
    rows = [
        {
            "framework": "agn-t+rl",
            "affordance": "grasp",
            "explorations": 1,
            "config": c,
            "pose": j,
            "success": False,
            "success_within_budget": True,
            "attempts": 2,
            "start_value": v,
            "greedy_return": g,
        }
        for j, (c, v, g) in enumerate((("A", 1.0, 0.5), ("A", 2.0, 0.0), ("B", 0.0, 1.0)))
    ]
    m = {x["metric"]: x for x in success_metrics(rows)}
    assert m["start_value"]["value"] == pytest.approx(1.0)
    assert m["greedy_return"]["value"] == pytest.approx(0.5)
    # sd over the configurations' means (A: 1.5, B: 0.0), ddof 1
    assert m["start_value"]["std"] == pytest.approx(1.5 / math.sqrt(2))
    # normal 95 % interval of the mean: 1.96 * sd(1, 2, 0; ddof 1) / sqrt(3) = 1.96 / sqrt(3)
    half = 1.96 * 1.0 / math.sqrt(3)
    assert (m["start_value"]["ci_low"], m["start_value"]["ci_high"]) == pytest.approx(
        (1.0 - half, 1.0 + half)
    )
    # The reference rows carry no values: only the success rate.
    ref = [dict(r, framework="oracle") for r in rows]
    for r in ref:
        del r["start_value"], r["greedy_return"]
    assert [x["metric"] for x in success_metrics(ref)] == ["success_rate"]


def test_oracle_point_is_the_best_pixel_and_scores_as_independent_trials() -> None:
    """The oracle's pixel for a grasp on sim-vtgp: fresh trials with full noise there succeed
    as often as its probability says, up to the binomial 99.9 % band over 200 trials and, below,
    the upward bias of a maximum over the object's pixels of 32-draw estimates (0.1); fresh
    trials where a random explorer tries succeed less often."""
    from scipy.stats import binom

    from vtdata.sim import Simulator
    from vtmodels.rl.frameworks import oracle_point

    sim = Simulator("sim-vtgp")
    config = sim.config_names[0]
    obj = sim.object_names[sim.config_object[0]]
    pose = sim.sample_pose(np.random.default_rng(1))
    point, prob = oracle_point(sim, config, pose, "grasp", np.random.default_rng(2), n_draws=32)
    cells = sim.cell_map(obj, pose)
    assert cells[int(point[1]), int(point[0])] >= 0  # on the object
    rng = np.random.default_rng(3)
    angle = sim.action_angle(obj, pose, 0, point)
    wins = sum(sim.try_action(config, pose, 0, point, angle, rng).outcome == 1 for _ in range(200))
    lo = binom.interval(0.999, 200, prob - 0.1)[0]
    assert lo <= wins <= binom.interval(0.999, 200, prob)[1], (wins, prob)
    random_wins = 0
    for _ in range(200):
        p, a = sim.sample_exploration(obj, pose, 0, rng)
        random_wins += sim.try_action(config, pose, 0, p, a, rng).outcome == 1
    assert random_wins < wins, (random_wins, wins)


def test_every_framework_sees_the_same_starts_and_explorations() -> None:
    sim = FakeSimulator()
    starts = episode_starts(sim.config_names, sim.sample_pose, ["grasp"], 3, [2], seed=5)
    again = episode_starts(sim.config_names, sim.sample_pose, ["grasp"], 3, [2], seed=5)
    assert [(s.config_name, s.pose.tolist(), s.seed) for s in starts] == [
        (s.config_name, s.pose.tolist(), s.seed) for s in again
    ]
    # Two environments with different state kinds (as two frameworks use) draw the same
    # explorations from the same start.
    a = ExplorationEnv(sim, "t", oracle_location_map(sim))
    b = ExplorationEnv(sim, "agn", oracle_location_map(sim), lambda i, e, f: np.zeros((88, 88)))
    for s in starts:
        a.reset(s)
        b.reset(s)
        ea, eb = a.initial_explorations(), b.initial_explorations()
        assert len(ea) == 2
        for x, y in zip(ea, eb, strict=True):
            assert x.point.tolist() == y.point.tolist() and x.outcome == y.outcome
            np.testing.assert_array_equal(x.tactile, y.tactile)


def test_argmax_attempt_scores_the_map_peak() -> None:
    sim = FakeSimulator()
    env = ExplorationEnv(sim, "t", oracle_location_map(sim), config=EnvConfig(budget=1))
    pose = np.array([44.0, 44.0, 0.0], dtype=np.float32)
    env.reset(EpisodeStart("bar/w3", pose, "grasp", seed=0))
    amap = np.zeros((88, 88), np.float32)
    amap[44, 58] = 1.0  # inside cell 3 (columns 54..63), the one that works for bar/w3
    assert map_argmax(amap).tolist() == [58.0, 44.0]
    assert env.try_at(map_argmax(amap)).success
    amap[44, 58], amap[44, 30] = 0.0, 1.0  # cell 0: fails
    assert not env.try_at(map_argmax(amap)).success


def test_leaderboard_rows_have_the_leaderboard_columns_and_table_iv() -> None:
    from vtmodels.evaluation.leaderboard import COLUMNS

    results = {
        "config": {"seed": 0},
        "run": {"dataset": "sim-vtgp", "setting": "seen", "fold": 0, "dataset_sha256": "d"},
        "metrics": [
            {
                "framework": "agn-t+rl",
                "affordance": "grasp",
                "explorations": 2,
                "metric": METRIC_SUCCESS,
                "value": 0.6,
                "std": 0.1,
                "ddof": 1,
                "n": 30,
                "ci_low": 0.4232,
                "ci_high": 0.7541,
            }
        ],
        "eval_s": {"agn-t+rl/grasp/2": 3.0},
    }
    df = leaderboard_rows(results, include_reported=True)
    assert list(df.columns[: len(COLUMNS)]) == list(COLUMNS)
    ours = df[df["source"] == "vt"].iloc[0]
    assert ours["model"] == "agn-t+rl" and ours["k"] == 2 and ours["mean"] == 0.6
    assert ours["fold_0"] == 0.6 and ours["display"] == "60.0 % [42.3, 75.4]"
    assert (ours["ci_low"], ours["ci_high"]) == (0.4232, 0.7541)
    paper = df[(df["source"] == "paper") & (df["model"] == "agn-t+rl") & (df["k"] == 2)]
    assert set(paper["mean"].round(4)) == {0.8308, 0.8854}  # Table IV: grasp, push


def test_policy_runs_need_runs(tmp_path: Path) -> None:
    with pytest.raises(VtError, match="holds no runs"):
        PolicyRuns.from_folder(tmp_path)


# --------------------------------------------------------------------------------------------
# End to end


def _checkpoint(folder: Path, name: str, ds_path: Path, fold: int = 0) -> None:
    """A tiny untrained checkpoint in the models' format, as vt train writes it (for ``fold``
    of the seen setting of the default split)."""
    from vtdata.fewshot.touch import TOUCH_DIM
    from vtdata.splits import make_splits
    from vtdata.store import file_sha256, load_dataset
    from vtmodels.checkpoint import save_checkpoint
    from vtmodels.registry import build_tiny, config_to_dict

    model = build_tiny(name)
    d = TOUCH_DIM[model.config.modality]
    split = make_splits(load_dataset(ds_path), 5, 0, file_sha256(ds_path))
    meta = {
        "model": name,
        "config": config_to_dict(model.config),
        "modality": model.config.modality,
        "touch_stats": {"mean": [0.0] * d, "std": [1.0] * d},
        "split_sha256": split["sha256"],
        "fold": fold,
        "setting": "seen",
    }
    save_checkpoint(folder, model, meta)


@pytest.mark.slow
def test_eval_policy_end_to_end(tmp_path: Path) -> None:
    from vtcli.app import app

    from vtdata.sim import simulate
    from vtdata.store import write_dataset

    ds_path = write_dataset(simulate("sim-vtgp", seed=0, scale=0.05), tmp_path / "d.h5")
    root = tmp_path / "runs"
    for name in ("baseline", "agn", "agn-t"):
        _checkpoint(root / name, name, ds_path)
    runner = CliRunner()
    for state, model in (("t", None), ("agn-t", root / "agn-t")):
        args = [
            "transitions",
            str(ds_path),
            "--state",
            state,
            "--poses",
            "1",
            "--explorations",
            "1",
            "--budget",
            "2",
            "--affordances",
            "grasp",
            "-o",
            str(tmp_path / f"{state}.h5"),
        ]
        if model is not None:
            args += ["--affordance-model", str(model)]
        r = runner.invoke(app, args)
        assert r.exit_code == 0, r.output
        r = runner.invoke(
            app,
            [
                "train",
                "dqn",
                str(tmp_path / f"{state}.h5"),
                "--max-updates",
                "4",
                "--batch-size",
                "8",
                "--input-pool",
                "4",
                "-o",
                str(root / f"dqn-{state}"),
            ],
        )
        assert r.exit_code == 0, r.output
    # What vt transitions wrote opens with plain h5py in d3rlpy's MDPDataset layout.
    from vtmodels.rl.transitions import d3rlpy_arrays

    kw = d3rlpy_arrays(tmp_path / "agn-t.h5")
    n = kw["actions"].shape[0]
    assert [o.shape for o in kw["observations"]] == [
        (n, 88, 88),
        (n, 88, 88),
        (n, 2),
        (n, 96),
        (n, 4),
        (n, 2),  # the peak action's point (vt transitions offers it by default)
    ]
    assert int(kw["actions"].max()) <= 40
    assert kw["rewards"].shape == (n, 1) and kw["terminals"].shape == (n,)
    out = tmp_path / "results"
    r = runner.invoke(
        app,
        [
            "eval-policy",
            str(root),
            str(ds_path),
            "--explorations",
            "1,2",
            "--poses",
            "2",
            "--min-episodes",
            "0",
            "--budget",
            "2",
            "--affordances",
            "grasp",
            "-o",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    res = json.loads((out / "policy_results.json").read_text())
    assert set(res["frameworks"]) == {
        "random",
        "baseline",
        "agn",
        "agn-t",
        "t+rl",
        "agn-t+rl",
        "oracle",
    }
    n_test = len(res["test_configs"])
    per = pd.DataFrame(res["per_episode"])
    # Every framework, affordance and e: the same (config, pose) list, once each.
    keys = {
        key: sorted(zip(g["config"], g["pose"], strict=True))
        for key, g in per.groupby(["framework", "affordance", "explorations"])
    }
    grasp = [v for (f, a, e), v in keys.items() if a == "grasp"]
    assert all(v == grasp[0] for v in grasp) and len(grasp[0]) == n_test * 2
    # RL frameworks run at e = 1, 2 (the paper's Table IV), the others at every e asked for.
    assert set(per[per["framework"] == "t+rl"]["explorations"]) == {1, 2}
    # Success rates recomputed from the episodes.
    for m in res["metrics"]:
        g = per[
            (per["framework"] == m["framework"])
            & (per["affordance"] == m["affordance"])
            & (per["explorations"] == m["explorations"])
        ]
        names = {"success_rate": "success", "success_within_budget": "success_within_budget"}
        col = names.get(m["metric"], m["metric"])
        assert m["value"] == pytest.approx(g[col].mean())
        if m["metric"] in ("success_rate", "success_within_budget"):
            # the 95 % Wilson interval, as scipy computes it
            ci = binomtest(int(g[col].sum()), len(g)).proportion_ci(0.95, method="wilson")
            assert (m["ci_low"], m["ci_high"]) == pytest.approx((ci.low, ci.high), abs=1e-9)
    # The greedy return by hand: gamma^(p-1) (1 + 1/(1+e^p)) after a success at attempt p.
    rl = per[per["framework"].isin(["t+rl", "agn-t+rl"])]
    p = rl["attempts"].to_numpy()
    by_hand = np.where(rl["success_within_budget"], 0.9 ** (p - 1) * (1 + 1 / (1 + np.exp(p))), 0)
    np.testing.assert_allclose(rl["greedy_return"], by_hand, rtol=1e-9)
    assert rl["start_value"].notna().all()
    csv = pd.read_csv(out / "policy_leaderboard.csv")
    ours = csv[csv["source"] == "vt"]
    assert set(ours["metric"]) == {"success_rate", "start_value", "greedy_return"}
    assert {"random", "oracle"} <= set(ours["model"])
    assert "success rate" in r.output
