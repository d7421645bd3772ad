"""``vt plan``: the whole Table IV run under one named budget (paper section IV-C, DESIGN 8).

One command from a simulated dataset to the six frameworks' success rates:

1. **Affordance models.** ``baseline``, ``agn`` and ``agn-t`` of one (setting, fold): taken from
   ``affordance_runs`` (a ``vt eval`` results folder, whose ``runs/MODEL/SETTING/foldF`` are
   used, or a folder holding ``baseline/``, ``agn/``, ``agn-t/``), or else trained here by
   :func:`vtmodels.evaluation.evaluate.evaluate` for that one fold with the budget's training
   budget (so
   they are also scored, and their AUROC is in ``OUT/affordance/leaderboard.csv``).
2. **Transitions.** For each RL state (``t``, ``agn``, ``agn-t``) the budget's behaviour policy
   (eps-greedy on the map, or random) is rolled in the simulator
   (:func:`vtmodels.rl.rollouts.log_transitions`) on the same poses and explorations, the agn
   states reading the maps of the step-1 models, the eps-greedy log of state ``t`` following its
   own peak (or the map of the budget's ``t_behaviour_model`` where it names one):
   ``OUT/transitions/STATE.h5``. Where the
   affordance runs hold every fold of the setting (a five-fold ``vt eval`` folder), the
   training configurations' maps are cross-fitted: each is read from the run of the fold that
   holds that configuration out (:class:`vtmodels.rl.rollouts.CrossFittedMaps`), so that the
   DQN learns from maps as reliable as the held-out ones it is scored with.
3. **DQNs.** One offline learner per state (:func:`vtmodels.rl.dqn_train.train_dqn`; the
   budget's ``algo``, CQL by default, or ``PlanConfig.algo``): ``OUT/runs/dqn-STATE``. Steps 2
   and 3 of the three states run in ``jobs`` processes.
4. **Success rates** of the six frameworks (:func:`vtmodels.rl.policy_eval.eval_policy`) at the
   budget's episodes per cell: ``OUT/policy_results.json`` and ``OUT/policy_leaderboard.csv``.

Everything is on the split of the affordance models (their ``splits.json``, or ``--splits``),
and the wall time of the whole run is recorded in the results (``run.plan``).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from vtdata.errors import VtError
from vtmodels.budgets import POLICY_BUDGETS, PolicyBudget
from vtmodels.evaluation.eval_config import run_dir_for
from vtmodels.rl.explore_env import STATES
from vtmodels.rl.policy_eval import NON_RL, RL_STATE, RUN_FOLDERS

FRAMEWORK = {state: framework for framework, state in RL_STATE.items()}  # t -> t+rl, ...
STATE_MODEL = {"t": None, "agn": "agn", "agn-t": "agn-t"}  # the affordance model of each state
Say = Callable[[str], None]
# bar(label, unit): a context manager yielding a progress(done, total) callback or None
Bar = Callable[[str, str], AbstractContextManager[Callable[[int, int], None] | None]]


def _no_bar(label: str, unit: str) -> AbstractContextManager[None]:
    return nullcontext()


@dataclass(frozen=True)
class PlanConfig:
    """What ``vt plan`` runs: the named ``budget`` (:data:`vtmodels.budgets.POLICY_BUDGETS`),
    the fold the affordance models belong to, processes, seed; ``tiny`` builds tiny affordance
    models when they are trained here (smoke tests only); ``location_model``, the location map
    of every framework (default: the simulator's own regions); ``algo``, the offline learner
    (``cql`` or ``dqn``; default the budget's); ``cross_fit``, read the DQNs' training maps from
    the other folds' runs where ``affordance_runs`` holds them (module docstring)."""

    budget: PolicyBudget = POLICY_BUDGETS["cpu"]
    fold: int = 0
    setting: str = "seen"
    affordances: tuple[str, ...] = ("grasp", "push_translate")
    explorations: tuple[int, ...] = (1, 2, 5)
    rl_explorations: tuple[int, ...] = (1, 2)
    attempts: int = 5  # attempts per logged episode and for success_within_budget
    jobs: int = 1
    seed: int = 0
    tiny: bool = False
    location_model: str | None = None  # a vt train location run; None: the simulator's regions
    algo: str | None = None  # the offline learner; None: the budget's
    cross_fit: bool = True  # cross-fitted training maps where the runs hold every fold


def find_affordance_runs(root: Path, setting: str, fold: int) -> dict[str, Path]:
    """``baseline``, ``agn``, ``agn-t`` run folders under ``root``: ``root/runs/MODEL/SETTING/
    foldF`` (a ``vt eval`` folder) or ``root/MODEL``; a VtError names what is missing."""
    found: dict[str, Path] = {}
    for model in NON_RL:
        for candidate in (run_dir_for(root, model, setting, fold), root / model):
            if (candidate / "checkpoint.json").is_file():
                found[model] = candidate
                break
    missing = [m for m in NON_RL if m not in found]
    if missing:
        raise VtError(
            f"{root}: no trained {', '.join(missing)} for {setting} fold {fold}: expected a vt"
            f" eval folder (runs/MODEL/{setting}/fold{fold}/) or MODEL/ run folders"
        )
    return found


def train_affordance_models(
    data: Path, out: Path, cfg: PlanConfig, splits: Path | None, bar: Bar = _no_bar
) -> tuple[dict[str, Path], Path]:
    """Step 1 when no runs are given: ``vt eval`` of the three models on the one fold, with the
    budget's training budget, into ``out``. Returns the runs and the split file."""
    from vtmodels.evaluation.eval_config import EvalConfig
    from vtmodels.evaluation.evaluate import SPLITS_FILE, evaluate

    ecfg = EvalConfig(
        models=NON_RL,
        settings=(cfg.setting,),
        only_folds=(cfg.fold,),
        budget=cfg.budget.affordance_budget,
        seed=cfg.seed,
        jobs=cfg.jobs,
        tiny=cfg.tiny,
    )
    with bar("affordance models", "folds") as progress:
        evaluate(data, out, ecfg, splits_path=splits, progress=progress)
    return find_affordance_runs(out, cfg.setting, cfg.fold), splits or out / SPLITS_FILE


def _state_chain(
    state: str,
    data: str,
    out: str,
    model_run: str | None,
    guide_run: str | None,
    splits: str,
    cfg: PlanConfig,
    n_threads: int,
    cross_fit: dict[int, str] | None = None,
) -> tuple[str, float]:
    """Steps 2 and 3 for one state (runs in a worker process): the transitions, then the DQN.
    Returns the DQN run folder and the seconds it took."""
    import torch

    from vtmodels.rl.dqn_train import DQNTrainConfig, train_dqn
    from vtmodels.rl.rollouts import TransitionsConfig, log_transitions
    from vtmodels.rl.transitions import load_transitions

    torch.set_num_threads(n_threads)
    t0 = time.perf_counter()
    b = cfg.budget
    path = log_transitions(
        data,
        Path(out) / "transitions" / f"{state}.h5",
        TransitionsConfig(
            state=state,
            policy=b.behaviour,
            epsilon=b.epsilon,
            n_poses=b.transition_poses,
            n_explorations=cfg.rl_explorations,
            budget=cfg.attempts,
            affordances=cfg.affordances,
            seed=cfg.seed,
        ),
        affordance_model=model_run,
        behaviour_model=guide_run,
        location_model=cfg.location_model,
        splits=splits,
        fold=cfg.fold,
        setting=cfg.setting,
        cross_fit=cross_fit,
    )
    train = DQNTrainConfig(
        algo=cfg.algo or b.algo,
        cql_alpha=b.cql_alpha,
        cql_temperature=b.cql_temperature,
        n_epochs=b.dqn_epochs,
        max_updates=b.dqn_updates,
        seed=cfg.seed,
    )
    model_cfg = load_transitions(path).dqn_config(input_pool=b.input_pool)
    run = train_dqn(path, Path(out) / "runs" / RUN_FOLDERS[FRAMEWORK[state]], train, model_cfg)
    return str(run), time.perf_counter() - t0


def run_plan(
    data: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    cfg: PlanConfig = PlanConfig(),
    *,
    affordance_runs: str | os.PathLike[str] | None = None,
    splits: str | os.PathLike[str] | None = None,
    say: Say | None = None,
    bar: Bar = _no_bar,
) -> dict[str, Any]:
    """``vt plan`` (see the module docstring); returns the policy results document, whose
    ``run.plan`` records the budget, the runs used and the seconds of every step."""
    from vtmodels.evaluation.evaluate import SPLITS_FILE
    from vtmodels.rl.policy_eval import PolicyEvalConfig, PolicyRuns, eval_policy

    t0 = time.perf_counter()
    data, out = Path(data), Path(out_dir)
    split_path = None if splits is None else Path(splits)
    seconds: dict[str, float] = {}
    tell = say or (lambda _msg: None)
    if affordance_runs is not None:
        root = Path(affordance_runs)
        if not root.is_dir():
            raise VtError(f"{root}: no such folder of affordance runs")
        models = find_affordance_runs(root, cfg.setting, cfg.fold)
        split_path = split_path or (root / SPLITS_FILE if (root / SPLITS_FILE).is_file() else None)
    else:
        tell(f"training baseline, agn, agn-t ({cfg.budget.affordance_budget} budget)")
        models, split_path = train_affordance_models(data, out / "affordance", cfg, split_path, bar)
        seconds["affordance_models"] = time.perf_counter() - t0
    if split_path is None:
        raise VtError(
            f"{affordance_runs}: holds no splits.json: pass --splits, the split file the"
            " affordance models were trained with"
        )
    folds = (
        fold_runs(Path(affordance_runs), cfg.setting, split_path)
        if affordance_runs is not None and cfg.cross_fit
        else None
    )
    if folds is not None:
        tell(f"cross-fitted training maps: the runs of folds {', '.join(map(str, sorted(folds)))}")
    t1 = time.perf_counter()
    tell(f"logging transitions and training the DQNs of states {', '.join(STATES)}")
    jobs = max(1, min(cfg.jobs, len(STATES)))
    n_threads = max(1, (os.cpu_count() or 1) // jobs)
    args = {
        s: (
            s,
            str(data),
            str(out),
            _model_run(models, s),
            _guide_run(models, s, cfg.budget),
            str(split_path),
            cfg,
            n_threads,
            state_fold_runs(folds, s),
        )
        for s in STATES
    }
    dqn_runs: dict[str, Path] = {}
    with bar("transitions and DQNs", "states") as progress:

        def finish(state: str, run: str, secs: float) -> None:
            dqn_runs[state], seconds[f"dqn-{state}"] = Path(run), secs
            if progress is not None:
                progress(len(dqn_runs), len(STATES))

        if jobs == 1:
            for s in STATES:
                finish(s, *_state_chain(*args[s]))
        else:
            with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
                futures = {pool.submit(_state_chain, *args[s]): s for s in STATES}
                for fut in as_completed(futures):
                    finish(futures[fut], *fut.result())
    seconds["transitions_and_dqns"] = time.perf_counter() - t1
    tell("scoring the six frameworks")
    runs = PolicyRuns({**models, **{FRAMEWORK[s]: dqn_runs[s] for s in STATES}})
    pcfg = PolicyEvalConfig(
        explorations=cfg.explorations,
        rl_explorations=cfg.rl_explorations,
        n_poses=1,  # raised to reach min_episodes
        min_episodes=cfg.budget.min_episodes,
        budget=cfg.attempts,
        affordances=cfg.affordances,
        seed=cfg.seed,
    )
    with bar("success rates", "attempts") as progress:
        results = eval_policy(
            runs,
            data,
            out,
            pcfg,
            splits=split_path,
            fold=cfg.fold,
            setting=cfg.setting,
            run_info={
                "plan": {
                    "budget": cfg.budget.to_dict(),
                    "algo": cfg.algo or cfg.budget.algo,
                    "jobs": cfg.jobs,
                    "affordance_runs": {k: str(v) for k, v in models.items()},
                    "dqn_runs": {FRAMEWORK[s]: str(dqn_runs[s]) for s in STATES},
                    "cross_fit_folds": None if folds is None else sorted(folds),
                    "seconds": seconds,
                }
            },
            started=t0,
            progress=progress,
        )
    return results


def fold_runs(root: Path, setting: str, splits: Path) -> dict[int, dict[str, Path]] | None:
    """The affordance runs of every fold of ``setting`` in a ``vt eval`` folder ``root``
    (``runs/MODEL/SETTING/foldF``; fold -> model -> run), or None when a fold is missing (then
    the DQNs read the fold's own maps)."""
    from vtdata.splits import load_splits

    out: dict[int, dict[str, Path]] = {}
    for f in range(load_splits(splits).n_folds):
        runs = {m: run_dir_for(root, m, setting, f) for m in NON_RL}
        if not all((r / "checkpoint.json").is_file() for r in runs.values()):
            return None
        out[f] = runs
    return out


def state_fold_runs(folds: dict[int, dict[str, Path]] | None, state: str) -> dict[int, str] | None:
    """The runs of ``state``'s affordance model in every fold of :func:`fold_runs` (fold ->
    run), the cross-fitting of its transitions; None without folds or for state ``t``."""
    model = STATE_MODEL[state]
    if folds is None or model is None:
        return None
    return {f: str(runs[model]) for f, runs in folds.items()}


def _model_run(models: dict[str, Path], state: str) -> str | None:
    model = STATE_MODEL[state]
    return None if model is None else str(models[model])


def _guide_run(models: dict[str, Path], state: str, budget: PolicyBudget) -> str | None:
    """The map an eps-greedy log of state ``t`` follows (the states agn, agn-t follow theirs)."""
    if state != "t" or budget.behaviour != "eps-greedy" or budget.t_behaviour_model is None:
        return None
    return str(models[budget.t_behaviour_model])


def with_budget(cfg: PlanConfig, name: str) -> PlanConfig:
    """``cfg`` with the policy budget called ``name``; an unknown name is a VtError."""
    if name not in POLICY_BUDGETS:
        raise VtError(
            f"policy budget {name!r} is unknown: expected one of {', '.join(POLICY_BUDGETS)}"
        )
    return replace(cfg, budget=POLICY_BUDGETS[name])


__all__ = [
    "STATES",
    "PlanConfig",
    "find_affordance_runs",
    "fold_runs",
    "run_plan",
    "state_fold_runs",
    "with_budget",
]
