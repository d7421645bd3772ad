"""Cross-validated evaluation: budgets, scoring a run, `vt eval --folds 5` end to end (CSV columns
and row count), determinism, resuming an interrupted evaluation, `--emit-jobs` + `--collect`."""

from __future__ import annotations

import csv
import json
import re
import shlex
import shutil
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from tests.test_leaderboard import DESIGN_COLUMNS
from tests.test_metrics import build_result
from vtdata.errors import VtError
from vtdata.fewshot.episodes import EpisodeList
from vtdata.schema import AFFORDANCES
from vtdata.sim import simulate
from vtdata.splits import load_splits, make_splits, write_splits
from vtdata.store import file_sha256, load_dataset, write_dataset
from vtmodels.budgets import BUDGETS
from vtmodels.evaluation.eval_config import EvalConfig, episode_seed, run_dir_for
from vtmodels.evaluation.eval_jobs import emit_jobs
from vtmodels.evaluation.evaluate import FoldTask, _train_config, evaluate, finished
from vtmodels.evaluation.scoring import score_run
from vtmodels.results import VtResultsError, load_result, result_file_name, write_result
from vtmodels.training.train import train
from vtmodels.training.train_config import TrainConfig

K = 3  # supports per episode: small, so the tests run fast
FAST = {"budget": "custom", "epochs": 1, "max_steps_per_epoch": 2, "batch_size": 4, "ks": (K,)}


@pytest.fixture(scope="module")
def data_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """sim-vtgp at scale 0.05 (5 objects x 3 configurations), thinned to 6 grasps and 6 pushes
    per configuration so that every fold scores a few dozen episodes."""
    ds = simulate("sim-vtgp", seed=0, scale=0.05)
    keep = []
    for c in range(len(ds.config_names)):
        for action in (0, 1):
            keep += np.flatnonzero((ds.config == c) & (ds.action == action))[:6].tolist()
    path = tmp_path_factory.mktemp("data") / "sim-vtgp.h5"
    write_dataset(ds.subset(np.sort(np.asarray(keep))), path)
    return path


@pytest.fixture(scope="module")
def ycb_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """sim-ycbusr at scale 0.05: grasps only, F/T but no tactile."""
    path = tmp_path_factory.mktemp("data") / "sim-ycbusr.h5"
    return write_dataset(simulate("sim-ycbusr", seed=0, scale=0.05), path)


def _vt(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, *args: str
) -> tuple[int, str, str]:
    """Run the ``vt`` console entry point in this process: (exit code, stdout, stderr)."""
    from vtcli.app import main

    monkeypatch.setattr(sys, "argv", ["vt", *args])
    code: int | str | None = 0
    try:
        main()
    except SystemExit as e:
        code = e.code
    out = capsys.readouterr()
    # stdout with its whitespace collapsed: rich wraps lines at the console's width
    return (code if isinstance(code, int) else 1), " ".join(out.out.split()), out.err


def _figures(folder: Path) -> dict[str, list[tuple[str, int, float, int]]]:
    """Every results file's per-episode (affordance, k, score, label), by file name."""
    return {
        p.name: [(e["affordance"], e["k"], e["score"], e["label"]) for e in r["per_episode"]]
        for p in sorted(folder.glob("*.result.json"))
        for r in [load_result(p)]
    }


# --------------------------------------------------------------------------------------------
# Fast unit tests


def test_budgets_resolve_and_are_recorded() -> None:
    assert set(BUDGETS) == {"quick", "cpu", "paper"}
    assert BUDGETS["paper"].epochs == 1000 and BUDGETS["paper"].max_steps_per_epoch is None
    q = EvalConfig(budget="quick").resolved()
    assert (q.budget, q.epochs, q.max_steps_per_epoch) == (
        "quick",
        BUDGETS["quick"].epochs,
        BUDGETS["quick"].max_steps_per_epoch,
    )
    c = EvalConfig(budget="cpu", epochs=BUDGETS["cpu"].epochs + 1).resolved()
    assert c.budget == "custom" and c.epochs == BUDGETS["cpu"].epochs + 1
    assert c.max_steps_per_epoch == BUDGETS["cpu"].max_steps_per_epoch
    uncapped = EvalConfig(budget="quick", max_steps=0).resolved()
    assert uncapped.max_steps is None and uncapped.budget == "custom"
    capped = EvalConfig(budget="cpu", max_steps_per_epoch=7).resolved()
    assert capped.max_steps_per_epoch == 7 and capped.budget == "custom"
    one = EvalConfig(only_folds=(0,), settings=("seen",))
    assert one.fold_ids == (0,) and EvalConfig().fold_ids == (0, 1, 2, 3, 4)
    with pytest.raises(VtError, match=r"expected indices in 0\.\.4"):
        EvalConfig(only_folds=(5,))
    # the cpu budget: 400 steps in all with the narrow recipe; the paper budget: the paper's
    cpu = EvalConfig(budget="cpu").resolved()
    assert (cpu.budget, cpu.max_steps, cpu.recipe) == ("cpu", 400, "narrow")
    assert EvalConfig(budget="paper").resolved().recipe == "paper"
    longer = EvalConfig(budget="cpu", max_steps=1500).resolved()
    assert (longer.budget, longer.max_steps, longer.epochs) == ("custom", 1500, 1000)
    other = EvalConfig(budget="cpu", recipe="paper").resolved()
    assert (other.budget, other.recipe) == ("custom", "paper")
    train = _train_config(cpu, "agn", "seen", 0)
    assert (train.max_steps, train.recipe) == (400, "narrow")
    assert EvalConfig(ks=(4, 5)).train_k == 5


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"models": ("agn", "nope")}, "unknown model 'nope'"),
        ({"budget": "huge"}, "budget 'huge' is unknown"),
        ({"settings": ("both",)}, "setting 'both' is unknown"),
        ({"ks": (-1,)}, "expected one or more k >= 0"),
        ({"jobs": 0}, "--jobs 0"),
    ],
)
def test_bad_config_is_a_clear_error(kwargs: dict, message: str) -> None:
    with pytest.raises(VtError, match=message):
        EvalConfig(**kwargs)


def test_episode_seed_depends_on_setting_fold_k_only() -> None:
    assert episode_seed(0, "seen", 1, 5) == episode_seed(0, "seen", 1, 5)
    seeds = {episode_seed(0, s, f, k) for s in ("seen", "unseen") for f in range(5) for k in (4, 5)}
    assert len(seeds) == 20
    assert episode_seed(1, "seen", 1, 5) != episode_seed(0, "seen", 1, 5)


def test_finished_refuses_a_result_of_another_budget(tmp_path: Path) -> None:
    cfg = EvalConfig(models=("agn",), **FAST).resolved()  # type: ignore[arg-type]
    task = FoldTask("d.h5", "s.json", str(tmp_path), "agn", "seen", 0, cfg)

    class _Splits:
        sha256 = "s" * 64

    r = build_result("agn", "seen", 0, ks=(K,))  # budget "quick", epochs 1, 4 steps
    assert not finished(task, _Splits(), r["episodes_sha256"])  # type: ignore[arg-type]
    write_result(r, task.result_path)
    with pytest.raises(VtResultsError, match=r"budget='quick' \(asked 'custom'\)"):
        finished(task, _Splits(), r["episodes_sha256"])  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# Scoring one trained run


def test_score_run_scores_the_fixed_episodes(data_file: Path, tmp_path: Path) -> None:
    ds = load_dataset(data_file)
    doc = make_splits(ds, n_folds=5, seed=0, dataset_sha256=file_sha256(data_file))
    splits = load_splits(write_splits(doc, tmp_path / "splits.json"), ds)
    runs = {}
    for model in ("baseline", "agn-t"):
        cfg = TrainConfig(
            model=model, setting="seen", fold=1, k=K, epochs=1, max_steps=1, batch_size=4,
            tiny=True, eval_every=0,
        )  # fmt: skip
        runs[model] = train(ds, splits, cfg, tmp_path / model)
    out = tmp_path / "results"
    r = score_run(runs["agn-t"], ds, splits, 1, "seen", (2, K), out_dir=out)
    lists = {k: EpisodeList.load(out / "episodes" / f"seen_fold1_k{k}.json") for k in (2, K)}
    index = set(splits.sample_index(ds, "seen", 1, "test").tolist())
    for k, episodes in lists.items():
        assert {e["query"] for e in episodes.episodes} <= index
        assert all(len(e["supports"]) == k for e in episodes.episodes)
    # AGN-T answers every affordance: one record per episode of each list, labels from the data
    assert len(r["per_episode"]) == sum(len(e) for e in lists.values())
    assert r["model"] == "agn-t" and r["tiny"] is True and r["train_k"] == K
    for rec, ep in zip(r["per_episode"], lists[2].episodes + lists[K].episodes, strict=True):
        q = ep["query"]
        a = AFFORDANCES.index(ep["affordance"])
        success = int(ds.outcome[q]) == (1 if a == 0 else a)  # grasp stable; push outcome = a
        assert rec["query"] == q and rec["label"] == int(success)
        assert 0.0 <= rec["score"] <= 1.0
    for m in r["metrics"]:
        eps = [
            e for e in r["per_episode"] if (e["affordance"], e["k"]) == (m["affordance"], m["k"])
        ]
        labels = [e["label"] for e in eps]
        if 0 < sum(labels) < len(labels):
            assert m["value"] == roc_auc_score(labels, [e["score"] for e in eps])
        else:
            assert np.isnan(m["value"])
    # the baseline answers grasp only, on the same (saved) grasp episodes
    b = score_run(runs["baseline"], ds, splits, 1, "seen", K, out_dir=out)
    grasp = [e for e in lists[K].episodes if e["affordance"] == "grasp"]
    assert [e["query"] for e in b["per_episode"]] == [e["query"] for e in grasp]
    assert b["episodes_sha256"] == lists[K].sha256
    with pytest.raises(VtError, match=r"checkpoint\.json has fold = 1"):
        score_run(runs["baseline"], ds, splits, 2, "seen", K, out_dir=out)


# --------------------------------------------------------------------------------------------
# End to end


@pytest.mark.slow
def test_vt_eval_end_to_end_resume_and_determinism(
    data_file: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    out = tmp_path / "results"
    args = [
        "eval", "--folds", "5", str(data_file), "--models", "baseline,agn-t",
        "--settings", "seen,unseen", "--k", str(K), "--budget", "custom", "--epochs", "1",
        "--max-steps-per-epoch", "2", "--batch-size", "4", "--tiny", "-o", str(out),
    ]  # fmt: skip
    code, stdout, err = _vt(capsys, monkeypatch, *args)
    assert code == 0, err
    assert re.search(r"took \d+ s with --jobs 1", stdout), stdout[-300:]
    with (out / "leaderboard.csv").open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][: len(DESIGN_COLUMNS)] == DESIGN_COLUMNS
    # baseline: grasp x 2 settings; agn-t: 4 affordances x 2 settings; one k; and the reference
    # rows of every affordance and setting: chance, centroid, supports, visible-oracle and oracle,
    # and in the seen setting taught-oracle
    models = [r[0] for r in rows[1:]]
    assert len([m for m in models if m in ("baseline", "agn-t")]) == 2 + 8
    assert sorted(set(models) - {"baseline", "agn-t"}) == [
        "centroid", "chance", "oracle", "supports", "taught-oracle", "visible-oracle",
    ]  # fmt: skip
    assert len(models) == 2 + 8 + 6 * 4 + 5 * 4
    assert len(list(out.glob("*.result.json"))) == (2 + 6) * 5 + (2 + 5) * 5
    assert sorted(p.name for p in out.glob("roc_*.png")) == [
        "roc_sim-vtgp_seen.png",
        "roc_sim-vtgp_unseen.png",
    ]
    agn_t = next(r for r in rows[1:] if r[0] == "agn-t" and r[4] == "grasp" and r[3] == "seen")
    assert agn_t[DESIGN_COLUMNS.index("display")] in stdout  # the summary table shows our rows
    first = _figures(out)
    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("*.result.json")}

    # run again: nothing is recomputed, the files are untouched
    code, stdout, _ = _vt(capsys, monkeypatch, *args)
    assert code == 0 and "20 already finished" in stdout
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.result.json")} == stamps

    # folds lost mid-way are redone to the same figures, the others are not touched: one lost
    # with its whole run (trained again from scratch: determinism), one with its last checkpoint
    retrained = result_file_name("agn-t", "unseen", 3)
    rescored = result_file_name("baseline", "seen", 1)
    (out / retrained).unlink()
    shutil.rmtree(run_dir_for(out, "agn-t", "unseen", 3))
    (out / rescored).unlink()
    for name in ("checkpoint.json", "model.safetensors"):
        (run_dir_for(out, "baseline", "seen", 1) / name).unlink()
    code, stdout, _ = _vt(capsys, monkeypatch, *args)
    assert code == 0 and "18 already finished" in stdout
    assert _figures(out) == first
    changed = {p.name for p in out.glob("*.result.json") if stamps[p.name] != p.stat().st_mtime_ns}
    assert changed == {retrained, rescored}

    # an evaluation interrupted (Ctrl-C) after one of two missing folds resumes where it stopped
    lost = {("baseline", "seen", 0), ("agn-t", "seen", 4)}
    for model, setting, fold in lost:
        (out / result_file_name(model, setting, fold)).unlink()
        shutil.rmtree(run_dir_for(out, model, setting, fold))
    cfg = EvalConfig(models=("baseline", "agn-t"), tiny=True, **FAST)  # type: ignore[arg-type]

    def interrupt(done: int, total: int) -> None:
        if done == total - 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        evaluate(data_file, out, cfg, progress=interrupt)
    assert sum((out / result_file_name(*t)).exists() for t in lost) == 1
    summary = evaluate(data_file, out, cfg)
    assert len(summary.skipped) == 19 and not summary.missing
    assert _figures(out) == first

    # asked for one more k (same training k), the folds are scored again without training again
    ckpt = run_dir_for(out, "agn-t", "seen", 2) / "checkpoint.json"
    ckpt_stamp = ckpt.stat().st_mtime_ns
    more = evaluate(data_file, out, replace(cfg, models=("agn-t",), settings=("seen",), ks=(2, K)))
    assert not more.skipped and len(more.results) == 5 and ckpt.stat().st_mtime_ns == ckpt_stamp
    for name, records in _figures(out).items():
        if name.startswith("agn-t_seen"):
            assert {k for _, k, _, _ in records} == {2, K}
            assert [r for r in records if r[1] == K] == first[name]

    # the same folder asked for another budget is refused, naming the file
    code, _, err = _vt(capsys, monkeypatch, *[a if a != "2" else "3" for a in args])
    assert code == 2 and "max_steps_per_epoch=2 (asked 3)" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_emit_jobs_commands_reproduce_evaluate(
    data_file: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    cfg = EvalConfig(
        models=("agn-t",),
        settings=("unseen",),
        n_folds=5,
        **FAST,  # type: ignore[arg-type]
    )
    jobs = tmp_path / "jobs"
    pairs = emit_jobs(data_file, jobs, cfg)
    assert len(pairs) == 5
    train_cmd, score_cmd = pairs[0]
    assert train_cmd.startswith("vt train agn-t ") and score_cmd.startswith("vt score ")
    for cmd in (train_cmd, score_cmd):
        code, _, err = _vt(capsys, monkeypatch, *shlex.split(cmd)[1:])
        assert code == 0, err
    code, stdout, _ = _vt(capsys, monkeypatch, "eval", "--collect", "-o", str(jobs))
    assert code == 0 and "4 planned results missing" in stdout
    plan = json.loads((jobs / "eval.json").read_text())
    assert plan["config"]["models"] == ["agn-t"]
    # the emitted pair gives the figures evaluate gives for the same fold
    direct = tmp_path / "direct"
    task = FoldTask(
        str(data_file), str(jobs / "splits.json"), str(direct), "agn-t", "unseen", 0,
        cfg.resolved(),
    )  # fmt: skip
    ds = load_dataset(data_file)
    evaluate_one = __import__("vtmodels.evaluation.evaluate", fromlist=["run_task"]).run_task
    direct.mkdir()
    evaluate_one(task, ds, load_splits(jobs / "splits.json", ds))
    name = result_file_name("agn-t", "unseen", 0)
    a, b = load_result(jobs / name), load_result(direct / name)
    assert a["per_episode"] == b["per_episode"] and a["budget"] == b["budget"] == "custom"
    assert a["episodes_sha256"] == b["episodes_sha256"]
    # an emitted job that was run is not emitted again
    assert len(emit_jobs(data_file, jobs, cfg)) == 4


@pytest.mark.slow
def test_parallel_jobs_give_the_same_figures(data_file: Path, tmp_path: Path) -> None:
    # The paper recipe (no batch norm): with batch norm over 4-episode batches, the last-bit
    # differences of one thread against two grow to ~5e-5 within two steps.
    cfg = EvalConfig(
        models=("agn-t",),
        settings=("unseen",),
        n_folds=2,
        tiny=True,
        recipe="paper",
        **FAST,  # type: ignore[arg-type]
    )
    one = evaluate(data_file, tmp_path / "one", cfg)
    two = evaluate(data_file, tmp_path / "two", replace(cfg, jobs=2))
    assert [p.name for p in one.results] == [p.name for p in two.results]
    for a, b in zip(one.results, two.results, strict=True):
        ra, rb = load_result(a), load_result(b)
        # one torch thread per process instead of two: sums may differ in the last float bits,
        # and training carries them into the weights. The registered pathway's rule term, read
        # at every pixel through the mass estimate, moves the scores by up to 6e-5 so (measured
        # on this test); the AUROC figures agree to the same precision.
        sa = np.array([e["score"] for e in ra["per_episode"]])
        sb = np.array([e["score"] for e in rb["per_episode"]])
        assert np.abs(sa - sb).max() < 1e-4
        fa = {(m["affordance"], m["k"]): m["value"] for m in ra["metrics"]}
        fb = {(m["affordance"], m["k"]): m["value"] for m in rb["metrics"]}
        assert fa.keys() == fb.keys()
        assert all(abs(fa[key] - fb[key]) < 1e-4 for key in fa)
        assert [e["label"] for e in ra["per_episode"]] == [e["label"] for e in rb["per_episode"]]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["eval", "{data}", "--models", "agn,nope", "-o", "{out}"], "unknown model 'nope'"),
        (["eval", "{data}", "--k", "4,x", "-o", "{out}"], "--k '4,x': expected integers"),
        (["eval", "{tmp}/missing.h5", "-o", "{out}"], "missing.h5: no such file"),
        (["eval", "{ycb}", "--models", "agn-t", "-o", "{out}"], "--models agn-t: dataset"),
        (["eval", "--collect", "-o", "{out}"], "eval.json: no such file"),
        (["leaderboard", "export", "{tmp}", "-o", "{out}.csv"], "holds no *.result.json"),
        (
            ["score", "{tmp}", "{data}", "--splits", "{tmp}/s.json", "--fold", "0",
             "--setting", "seen", "-o", "{out}"],
            "no such split file",
        ),
    ],
)  # fmt: skip
def test_bad_input_exits_2_with_one_line_and_no_output(
    args: list[str],
    message: str,
    data_file: Path,
    ycb_file: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    out = tmp_path / "results"
    fill = {"data": str(data_file), "out": str(out), "tmp": str(tmp_path), "ycb": str(ycb_file)}
    code, _, err = _vt(capsys, monkeypatch, *[a.format(**fill) for a in args])
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in err
    assert not out.exists() and not Path(f"{out}.csv").exists()
