"""``vt plan``: the whole Table IV run in one command, on a tiny sim-vtgp dataset with tiny
models and a tiny policy budget (the named budgets' sizes are measured, not tested)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from tests.conftest import run_vt
from tests.test_policy_eval import _checkpoint
from vtmodels.budgets import BUDGETS, POLICY_BUDGETS, PolicyBudget
from vtmodels.rl.plan import STATES, PlanConfig, find_affordance_runs, run_plan
from vtmodels.rl.policy_eval import ROWS
from vtmodels.rl.transitions import load_transitions

TINY = PolicyBudget(
    "tiny",
    affordance_budget="quick",
    transition_poses=1,
    dqn_updates=4,
    dqn_epochs=1,
    input_pool=4,
    min_episodes=0,
    description="smoke test",
)


@pytest.fixture(scope="module")
def vtgp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from vtdata.sim import simulate
    from vtdata.store import write_dataset

    root = tmp_path_factory.mktemp("plan")
    return write_dataset(simulate("sim-vtgp", seed=0, scale=0.05), root / "d.h5")


def _affordance_runs(root: Path, ds_path: Path) -> Path:
    from vtdata.splits import make_splits, write_splits
    from vtdata.store import file_sha256, load_dataset

    for name in ("baseline", "agn", "agn-t"):
        _checkpoint(root / name, name, ds_path)
    split = make_splits(load_dataset(ds_path), 5, 0, file_sha256(ds_path))
    write_splits(split, root / "splits.json")
    return root


def test_named_policy_budgets_train_their_models_with_a_named_training_budget() -> None:
    assert set(POLICY_BUDGETS) == {"cpu", "paper"}
    for b in POLICY_BUDGETS.values():
        assert b.affordance_budget in BUDGETS and b.min_episodes >= 300
        assert b.behaviour in ("random", "eps-greedy") and b.algo in ("cql", "dqn")
    assert POLICY_BUDGETS["cpu"].affordance_budget == "cpu"


@pytest.mark.slow
def test_plan_trains_three_dqns_on_the_given_models_and_scores_six_frameworks(
    vtgp: Path, tmp_path: Path
) -> None:
    runs = _affordance_runs(tmp_path / "models", vtgp)
    out = tmp_path / "out"
    cfg = PlanConfig(budget=TINY, explorations=(1, 2), affordances=("grasp",), attempts=2)
    said: list[str] = []
    res = run_plan(vtgp, out, cfg, affordance_runs=runs, say=said.append)
    assert set(res["frameworks"]) == set(ROWS)  # the six and the random and oracle rows
    plan = res["run"]["plan"]
    assert plan["budget"]["name"] == "tiny"
    assert plan["affordance_runs"] == {m: str(runs / m) for m in ("baseline", "agn", "agn-t")}
    # Each DQN learnt from its own state's transitions, the agn states from the given models.
    for state, model in zip(STATES, (None, "agn", "agn-t"), strict=True):
        meta = json.loads((out / "runs" / f"dqn-{state}" / "checkpoint.json").read_text())
        assert meta["transitions"]["state"] == state
        used = meta["transitions"]["provenance"].get("affordance_model")
        assert (used or {}).get("run") == (None if model is None else str(runs / model))
        data = load_transitions(out / "transitions" / f"{state}.h5")
        assert data.n_rows > 0
        # The budget's behaviour (eps-greedy on the map, epsilon in the file) and learner.
        assert data.policy == "eps-greedy" and data.attrs["epsilon"] == TINY.epsilon
        assert meta["learner"]["algo"] == "cql" and meta["learner"]["cql_alpha"] == 1.0
        guide = data.provenance()["provenance"]["behaviour_model"]
        assert (guide or {}).get("run") == (str(runs / "agn-t") if state == "t" else None)
    # The DQNs' logged episodes share starts: same number of train and test episodes.
    sizes = {
        s: tuple(
            load_transitions(out / "transitions" / f"{s}.h5").masks[p].size
            for p in ("train", "test")
        )
        for s in STATES
    }
    assert len(set(sizes.values())) == 1
    # Every framework scored the same (config, pose) list, once each.
    per = pd.DataFrame(res["per_episode"])
    keys = [
        sorted(zip(g["config"], g["pose"], strict=True))
        for _, g in per.groupby(["framework", "explorations"])
    ]
    assert all(k == keys[0] for k in keys) and len(keys) == 3 * 2 + 3 * 2 + 2 * 2
    # Each RL cell has the learnt start value beside the greedy policy's return.
    metrics = {(m["framework"], m["explorations"], m["metric"]) for m in res["metrics"]}
    for fw in ("t+rl", "agn+rl", "agn-t+rl"):
        assert {(fw, 1, "start_value"), (fw, 1, "greedy_return")} <= metrics
    assert res["frameworks"]["agn-t+rl"]["behaviour"]["epsilon"] == TINY.epsilon
    secs = plan["seconds"]  # jobs 1: the three states one after the other, inside the step
    per_state = sum(secs[f"dqn-{s}"] for s in STATES)
    assert res["run"]["wall_s"] >= secs["transitions_and_dqns"] >= per_state > 0
    # Which training made the maps is named beside every framework that reads them.
    assert {"recipe", "steps", "seed"} <= set(res["frameworks"]["agn"])
    assert {"recipe", "steps", "seed"} <= set(res["frameworks"]["agn-t+rl"]["affordance_model"])
    on_disk = json.loads((out / "policy_results.json").read_text())
    assert on_disk["run"]["plan"]["dqn_runs"]["agn-t+rl"] == str(out / "runs" / "dqn-agn-t")


@pytest.mark.slow
def test_vt_plan_prints_its_time_and_refuses_a_folder_without_the_models(
    vtgp: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    o = str(tmp_path / "o")
    code, _, err = run_vt(
        capsys, monkeypatch, "plan", str(vtgp), "--affordance-runs", str(empty), "-o", o
    )
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "no trained baseline, agn, agn-t for seen fold 0" in err
    assert not (tmp_path / "o").exists()
    code, _, err = run_vt(capsys, monkeypatch, "plan", str(vtgp), "--budget", "huge", "-o", o)
    assert code == 2 and "policy budget 'huge' is unknown" in err

    monkeypatch.setitem(POLICY_BUDGETS, "cpu", TINY)
    runs = _affordance_runs(tmp_path / "models", vtgp)
    out = tmp_path / "out"
    code, stdout, err = run_vt(
        capsys,
        monkeypatch,
        "plan",
        str(vtgp),
        "--affordance-runs",
        str(runs),
        "--jobs",
        "2",
        "-o",
        str(out),
    )
    assert code == 0, err
    assert "took " in stdout and " s with --jobs 2 (budget cpu)" in stdout
    res = json.loads((out / "policy_results.json").read_text())
    assert set(res["frameworks"]) == set(ROWS)
    assert {m["affordance"] for m in res["metrics"]} == {"grasp", "push_translate"}
    # The printed table and the leaderboard carry the reference rows.
    assert "oracle" in stdout and "random" in stdout and "V(s0)" in stdout
    csv = pd.read_csv(out / "policy_leaderboard.csv")
    ours = csv[csv["source"] == "vt"]
    assert {"random", "oracle"} <= set(ours[ours["metric"] == "success_rate"]["model"])
    assert set(ours[ours["metric"] == "start_value"]["model"]) == {"t+rl", "agn+rl", "agn-t+rl"}


def test_find_affordance_runs_reads_a_vt_eval_folder(tmp_path: Path) -> None:
    for m in ("baseline", "agn", "agn-t"):
        run = tmp_path / "runs" / m / "unseen" / "fold3"
        run.mkdir(parents=True)
        (run / "checkpoint.json").write_text("{}")
    found = find_affordance_runs(tmp_path, "unseen", 3)
    assert found == {
        m: tmp_path / "runs" / m / "unseen" / "fold3" for m in ("baseline", "agn", "agn-t")
    }
    from vtdata.errors import VtError

    with pytest.raises(VtError, match="no trained baseline, agn, agn-t for seen fold 3"):
        find_affordance_runs(tmp_path, "seen", 3)
