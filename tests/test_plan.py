"""``vt plan``: the whole Table IV run in one command, on a tiny sim-vtgp dataset with tiny
models and a tiny policy budget (the named budgets' sizes are measured, not tested)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pandas as pd
import pytest

from tests.conftest import run_vt
from tests.test_policy_eval import _checkpoint
from vtmodels.budgets import BUDGETS, POLICY_BUDGETS, PolicyBudget
from vtmodels.rl.plan import STATES, PlanConfig, _guide_run, find_affordance_runs, run_plan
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
    t_behaviour_model="agn-t",  # the guided log of state t (the named budgets follow t's peak)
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
        # state t's log follows its own peak, not a map its state does not show
        assert b.t_behaviour_model is None
        assert _guide_run({"agn-t": Path("runs/agn-t")}, "t", b) is None
    assert POLICY_BUDGETS["cpu"].affordance_budget == "cpu"
    assert _guide_run({"agn-t": Path("runs/agn-t")}, "t", TINY) == "runs/agn-t"
    assert _guide_run({"agn-t": Path("runs/agn-t")}, "agn-t", TINY) is None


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


def _eval_folder(root: Path, ds_path: Path, folds: range = range(5)) -> Path:
    """A five-fold ``vt eval`` folder of tiny checkpoints (runs/MODEL/seen/foldF) and its split."""
    from vtdata.splits import make_splits, write_splits
    from vtdata.store import file_sha256, load_dataset

    for f in folds:
        for name in ("baseline", "agn", "agn-t"):
            _checkpoint(root / "runs" / name / "seen" / f"fold{f}", name, ds_path, fold=f)
    split = make_splits(load_dataset(ds_path), 5, 0, file_sha256(ds_path))
    write_splits(split, root / "splits.json")
    return root


def test_cross_fitted_maps_read_each_configuration_from_the_fold_that_holds_it_out(
    vtgp: Path, tmp_path: Path
) -> None:
    from vtdata.errors import VtError
    from vtdata.splits import load_splits
    from vtmodels.rl.explore_env import ModelAffordanceMap
    from vtmodels.rl.plan import fold_runs
    from vtmodels.rl.rollouts import CrossFittedMaps, cross_fitted_maps

    root = _eval_folder(tmp_path / "ev", vtgp)
    folds = fold_runs(root, "seen", root / "splits.json")
    assert folds is not None and sorted(folds) == [0, 1, 2, 3, 4]
    own = ModelAffordanceMap.from_run(folds[0]["agn"])
    fitted, prov = cross_fitted_maps(
        own, {f: r["agn"] for f, r in folds.items()}, root / "splits.json", "seen", 0
    )
    splits = load_splits(root / "splits.json")
    # Every training configuration of fold 0 is read by the fold that tests it; fold 0's own
    # test configurations keep fold 0's model.
    for f in range(1, 5):
        for c in splits.fold("seen", f).test_configs:
            assert fitted.by_config[c].meta["fold"] == f
            assert c in prov[str(f)]["configs"]
    assert not set(fitted.by_config) & set(splits.fold("seen", 0).test_configs)
    assert set(fitted.by_config) == set(splits.fold("seen", 0).train_configs)

    # The routing itself, with stand-in models that answer with their own constant.
    class Const:
        def __init__(self, v: float) -> None:
            self.v, self.name, self.modality = v, "agn", "ft"
            self.meta: dict[str, Any] = {}

        def answers(self, affordance: str) -> bool:
            return True

        def __call__(self, image: Any, explorations: Any, affordance: str) -> np.ndarray:
            return np.full((88, 88), self.v, np.float32)

    class Env:
        episode = SimpleNamespace(start=SimpleNamespace(config_name="a"))

    maps = CrossFittedMaps(Const(0.0), {"a": Const(1.0)})
    maps.env = Env()  # type: ignore[assignment]
    assert float(maps(np.zeros((88, 88, 3), np.uint8), [], "grasp").mean()) == 1.0
    Env.episode.start.config_name = "b"
    assert float(maps(np.zeros((88, 88, 3), np.uint8), [], "grasp").mean()) == 0.0

    # A run of another fold than its key, or of another model, is refused.
    wrong = {f: r["agn"] for f, r in folds.items()}
    wrong[2] = folds[3]["agn"]
    with pytest.raises(VtError, match=r"trained on seen fold 2 .* on seen fold 3"):
        cross_fitted_maps(own, wrong, root / "splits.json", "seen", 0)
    with pytest.raises(VtError, match="must be 'agn'"):
        cross_fitted_maps(own, {1: folds[1]["agn-t"]}, root / "splits.json", "seen", 0)
    # A folder missing a fold: no cross-fitting.
    partial = _eval_folder(tmp_path / "partial", vtgp, range(3))
    assert fold_runs(partial, "seen", partial / "splits.json") is None


@pytest.mark.slow
def test_plan_cross_fits_the_training_maps_of_a_five_fold_folder(
    vtgp: Path, tmp_path: Path
) -> None:
    root = _eval_folder(tmp_path / "ev", vtgp)
    out = tmp_path / "out"
    cfg = PlanConfig(budget=TINY, explorations=(1,), rl_explorations=(1,), affordances=("grasp",))
    said: list[str] = []
    res = run_plan(vtgp, out, cfg, affordance_runs=root, say=said.append)
    assert res["run"]["plan"]["cross_fit_folds"] == [0, 1, 2, 3, 4]
    # Every RL row names the runs its training maps came from.
    assert set(res["frameworks"]["agn-t+rl"]["cross_fit"]) == {"1", "2", "3", "4"}
    assert res["frameworks"]["t+rl"]["cross_fit"] is None
    assert any("cross-fitted training maps" in s for s in said)
    for state, model in (("agn", "agn"), ("agn-t", "agn-t")):
        prov = load_transitions(out / "transitions" / f"{state}.h5").provenance()["provenance"]
        assert prov["cross_fit"]["1"]["run"] == str(root / "runs" / model / "seen" / "fold1")
        assert prov["affordance_model"]["run"] == str(root / "runs" / model / "seen" / "fold0")
    assert (
        load_transitions(out / "transitions" / "t.h5").provenance()["provenance"]["cross_fit"]
        is None
    )
    off = run_plan(vtgp, tmp_path / "off", replace(cfg, cross_fit=False), affordance_runs=root)
    assert off["run"]["plan"]["cross_fit_folds"] is None
