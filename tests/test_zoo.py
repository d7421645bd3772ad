"""The model zoo: exactly the registered models, their registered configs, the paper's figures,
and the best local results recomputed from the results files. ``zoo`` is the whole zoo of
``vt zoo`` (:mod:`vtmodels.rl.zoo`); :mod:`vtmodels.zoo` holds the affordance models alone."""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

import pytest
from sklearn.metrics import roc_auc_score
from vtcli.app import main

from tests.test_metrics import build_result
from vtdata.errors import VtError
from vtmodels import zoo as affordance_zoo
from vtmodels.registry import MODELS, config_to_dict
from vtmodels.results import result_file_name, write_result
from vtmodels.rl import zoo
from vtmodels.rl.explore_env import STATES
from vtmodels.rl.policy_eval import success_metrics, write_policy_results


def expected_names() -> set[str]:
    """Every registry entry: affordance models, the location classifier, one DQN per state."""
    return set(MODELS) | {"location"} | {f"dqn-{s}" for s in STATES}


def run_vt(
    args: list[str], capsys: pytest.CaptureFixture[str], monkeypatch
) -> tuple[int, str, str]:
    """``vt ARGS`` in this process through the console entry point: (exit code, out, err)."""
    monkeypatch.setattr(sys, "argv", ["vt", *args])
    monkeypatch.setenv("COLUMNS", "240")  # one table row per line
    code = 0
    try:
        main()
    except SystemExit as e:
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def table_names(text: str) -> list[str]:
    """First cells of a rich table's body rows."""
    names = []
    for line in text.splitlines():
        if line.startswith("│"):
            first = line.split("│")[1].strip()
            if first:
                names.append(first)
    return names


def test_zoo_list_names_every_registry_entry_and_nothing_else(capsys, monkeypatch) -> None:
    code, out, _ = run_vt(["zoo", "list"], capsys, monkeypatch)
    assert code == 0
    names = table_names(out)
    assert len(names) == len(set(names))
    assert set(names) == expected_names()
    code, out, _ = run_vt(["zoo", "list", "--json"], capsys, monkeypatch)
    assert code == 0
    assert {r["name"] for r in json.loads(out)} == expected_names()


def test_every_registered_model_has_a_recipe() -> None:
    assert zoo.unlisted_models() == []
    assert set(zoo.recipes()) == expected_names()


def test_the_affordance_zoo_knows_only_the_affordance_models() -> None:
    assert affordance_zoo.unlisted_models() == []
    assert list(affordance_zoo.recipes()) == list(MODELS)
    with pytest.raises(VtError, match="no recipe 'dqn-agn-t'"):
        affordance_zoo.recipe("dqn-agn-t")
    rows = affordance_zoo.reported_figures("agn")
    # Tables I-III only: the success rates of Table IV belong to the motion-planning loop.
    assert set(rows.metric) == {"auroc"} and len(rows) == 4 + 2 + 6
    full = zoo.reported_figures("agn")
    auroc = full[full.metric == "auroc"]
    assert rows["display"].tolist() == auroc["display"].tolist()
    assert rows["reference"].tolist() == auroc["reference"].tolist()


def test_registered_model_without_recipe_is_reported_and_recipe_without_model_hidden(
    monkeypatch,
) -> None:
    monkeypatch.setitem(MODELS, "agn-extra", MODELS["agn"])
    monkeypatch.setitem(zoo.NOTES, "ghost", zoo.NOTES["agn"])
    assert zoo.unlisted_models() == ["agn-extra"]
    assert "ghost" not in zoo.recipes()
    assert "agn-extra" not in zoo.recipes()


def test_configs_come_from_the_registries() -> None:
    for name, (_, config) in MODELS.items():
        assert zoo.recipe(name).config == config_to_dict(config)
    assert zoo.recipe("agn-t").config["modality"] == "ft+tactile"
    # T+RL has no affordance map and 2 x 48 tactile differences; AGN+RL reads the 6-D F/T.
    assert zoo.recipe("dqn-t").config["has_affordance_map"] is False
    assert zoo.recipe("dqn-t").config["touch_dim"] == 96
    assert zoo.recipe("dqn-agn").config["has_affordance_map"] is True
    assert zoo.recipe("dqn-agn").config["touch_dim"] == 6
    assert zoo.recipe("dqn-agn-t").config["touch_dim"] == 96
    assert "hidden" in zoo.recipe("location").config


def test_reported_figures_are_the_papers() -> None:
    rows = zoo.reported_figures("agn-t")
    seen = rows[(rows.dataset == "vtgp") & (rows.setting == "seen") & (rows.affordance == "grasp")]
    assert seen["display"].tolist() == ["0.792 ± 0.03"]  # Table II
    assert seen["reference"].tolist() == ["Table II"]
    tactile = zoo.reported_figures("agn-tactile")
    assert sorted(tactile["display"]) == ["0.756 ± 0.04", "0.803 ± 0.04"]  # IV-B text
    assert len(zoo.reported_figures("agn-vision")) == 0
    agn = zoo.reported_figures("agn")
    # Table I: seen/unseen x k 4/5; Table II: seen/unseen; Table III: 3 pushes x seen/unseen
    assert (agn.metric == "auroc").sum() == 4 + 2 + 6
    # Table IV: grasp at 1, 2, 5 explorations, translational push at 1, 2, 5
    assert (agn.metric == "success_rate").sum() == 3 + 3


def _fold_auroc(result: dict, affordance: str, k: int) -> float:
    eps = [e for e in result["per_episode"] if e["affordance"] == affordance and e["k"] == k]
    return float(roc_auc_score([e["label"] for e in eps], [e["score"] for e in eps]))


def test_best_local_result_is_the_higher_mean_run(tmp_path: Path, capsys, monkeypatch) -> None:
    runs = {}
    for budget, seed in (("quick", 0), ("full", 50)):
        folds = []
        for fold in range(3):
            r = build_result("agn", "seen", fold, seed=seed + fold)
            r["budget"] = budget
            write_result(r, tmp_path / budget / result_file_name("agn", "seen", fold))
            folds.append(r)
        runs[budget] = statistics.mean(_fold_auroc(r, "grasp", 5) for r in folds)
    other = build_result("agn-t", "seen", 0, seed=7)
    write_result(other, tmp_path / result_file_name("agn-t", "seen", 0))

    best = zoo.local_results("agn", tmp_path)
    row = best[(best.affordance == "grasp") & (best.k == 5)]
    assert len(row) == 1
    want = max(runs, key=lambda b: runs[b])
    assert row["budget"].iloc[0] == want
    assert row["mean"].iloc[0] == pytest.approx(runs[want], abs=1e-12)
    assert row["n_folds"].iloc[0] == 3
    assert len(zoo.local_results("agn-vision", tmp_path)) == 0

    code, out, _ = run_vt(["zoo", "show", "agn", "--results", str(tmp_path)], capsys, monkeypatch)
    assert code == 0
    assert f"{runs[want]:.3f}" in out
    assert "Table I" in out and "0.938 ± 0.03" in out  # the paper's YCBUSR figure for AGN


@pytest.mark.parametrize(
    "args",
    [["zoo", "show", "agn-xl"], ["zoo", "show", "agn", "--results", "/nonexistent/results"]],
)
def test_zoo_show_bad_input_is_one_line_exit_2(args, capsys, monkeypatch) -> None:
    code, out, err = run_vt(args, capsys, monkeypatch)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("vt: error: ")
    assert out == ""


def test_policy_recipes_carry_table_iv_and_local_success_rates(tmp_path: Path) -> None:
    rows = zoo.reported_figures("dqn-agn-t")
    grasp1 = rows[(rows.affordance == "grasp") & (rows.k == 1)]
    assert grasp1["display"].tolist() == ["60.77 %"]  # Table IV, AGN-T+RL, one exploration
    assert set(rows["reference"]) == {"Table IV"}
    assert "44.48 %" in zoo.reported_figures("baseline")["display"].tolist()

    rates = {}
    for run, budget, successes in (("a", 4, [1, 0, 0, 1]), ("b", 5, [1, 1, 0, 1])):
        per_episode = [
            {
                "framework": "agn-t+rl",
                "affordance": "grasp",
                "explorations": 1,
                "config": f"T/w{i % 2}",
                "success": s,
                "success_within_budget": s,
            }
            for i, s in enumerate(successes)
        ]
        results = {
            "metrics": success_metrics(per_episode),
            "config": {"seed": 0},
            "run": {"dataset": "sim-vtgp", "setting": "unseen", "fold": 0, "budget": budget},
            "eval_s": {},
        }
        write_policy_results(results, tmp_path / run)
        rates[run] = sum(successes) / len(successes)
    best = zoo.local_results("dqn-agn-t", tmp_path)
    row = best[(best.metric == "success_rate") & (best.k == 1)]
    assert row["mean"].tolist() == [rates["b"]] and row["budget"].tolist() == [5]
    assert len(zoo.local_results("dqn-t", tmp_path)) == 0
