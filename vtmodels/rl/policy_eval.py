"""Success rates of the paper's six manipulation frameworks (section IV-C, Table IV; DESIGN 8).

Frameworks: ``baseline``, ``agn``, ``agn-t`` (no RL: the robot attempts the argmax of the
model's affordance map) and ``t+rl``, ``agn+rl``, ``agn-t+rl`` (the offline DQN moves from the
last exploration). For every test configuration (held-out in the sense of the fold the models
were trained on), ``n_poses`` poses and every number of explorations ``e``:

1. the same ``e`` random explorations are drawn and tried (:class:`ExplorationEnv` with the same
   episode seed for every framework, so every framework sees the same object, pose, image noise,
   explorations and trial noise);
2. the framework makes **one attempt**: the argmax of its map over the object's pixels (as the
   location map sees them) after the ``e`` explorations, or the DQN's first move from the last
   exploration, tried with the explorer's angle there (the fixed closing axis; a push along the
   inward normal of the nearest face);
3. ``success_rate`` is the share of those attempts that succeed for the affordance (``grasp``:
   stable; ``push_translate``: translation).

So all six frameworks use ``e`` explorations and one attempt. For the RL frameworks the DQN is
also allowed to go on for the rest of its budget: ``success_within_budget`` is the share of
episodes that succeed within ``budget`` attempts, reported beside (not instead of) the rate.
Every rate comes with its 95 % Wilson interval over the attempts (``ci_low``, ``ci_high``), and
each cell holds at least ``min_episodes`` attempts (``n_poses`` is raised to reach it); the
standard deviation is over the test configurations' rates (ddof 1). The simulator scores every
location exactly (no nearest-logged-location fallback).

Beside the six, on the same starts and at every e, the reference rows of
:mod:`vtmodels.rl.frameworks`: ``random`` (one attempt where a random explorer tries, the floor)
and ``oracle`` (one attempt at the object pixel of highest success probability for the true
configuration, the ceiling). Each RL cell also carries ``start_value``, the DQN's mean
``max_a Q(s_0, a)`` over its starts, and ``greedy_return``, the mean discounted return its greedy
policy got from them (same reward and discount): their gap is the learner's overestimation.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vtdata.atomic import write_text_atomic
from vtdata.errors import VtError
from vtdata.jsonfile import read_json
from vtmodels.metrics import wilson_interval
from vtmodels.rl.explore_env import ENV_AFFORDANCES
from vtmodels.rl.frameworks import (
    NON_RL,
    REFERENCES,
    RL,
    Framework,
    non_rl_framework,
    oracle_framework,
    random_framework,
    rl_framework,
)

log = logging.getLogger(__name__)

POLICY_RESULTS_FORMAT = 1
METRIC_SUCCESS = "success_rate"
METRIC_WITHIN_BUDGET = "success_within_budget"
CI_NAME = "wilson 95 %"
CI_MEAN = "normal 95 % of the mean"
PAPER_TABLE_IV = (
    "Liang, Fang et al., Visuo-Tactile Manipulation Planning Using Reinforcement Learning"
    " with Affordance Representation, section IV-C, Table IV"
)
METRIC_START_VALUE = "start_value"  # RL: the DQN's max_a Q(s_0, a), mean over the starts
METRIC_GREEDY_RETURN = "greedy_return"  # RL: the discounted return its greedy policy got
FRAMEWORKS = (*NON_RL, *RL)
ROWS = (*REFERENCES[:1], *FRAMEWORKS, *REFERENCES[1:])  # table order: random ... oracle
# Conventional folder names inside a policy folder: RUN/baseline, RUN/agn, RUN/agn-t (vt train),
# RUN/dqn-t, RUN/dqn-agn, RUN/dqn-agn-t (vt train dqn).
RUN_FOLDERS = {
    "baseline": "baseline",
    "agn": "agn",
    "agn-t": "agn-t",
    "t+rl": "dqn-t",
    "agn+rl": "dqn-agn",
    "agn-t+rl": "dqn-agn-t",
}
RL_STATE = {"t+rl": "t", "agn+rl": "agn", "agn-t+rl": "agn-t"}

# Paper Table IV (success rates, %), "-" omitted: (framework, affordance, explorations, value).
REPORTED_TABLE_IV: tuple[tuple[str, str, int, float], ...] = (
    ("baseline", "grasp", 1, 44.48),
    ("agn", "grasp", 1, 46.13),
    ("agn-t", "grasp", 1, 50.93),
    ("t+rl", "grasp", 1, 53.57),
    ("agn+rl", "grasp", 1, 52.31),
    ("agn-t+rl", "grasp", 1, 60.77),
    ("baseline", "grasp", 2, 47.52),
    ("agn", "grasp", 2, 51.57),
    ("agn-t", "grasp", 2, 55.32),
    ("t+rl", "grasp", 2, 76.96),
    ("agn+rl", "grasp", 2, 76.23),
    ("agn-t+rl", "grasp", 2, 83.08),
    ("baseline", "grasp", 5, 71.94),
    ("agn", "grasp", 5, 74.37),
    ("agn-t", "grasp", 5, 76.22),
    ("agn", "push_translate", 1, 37.58),
    ("agn-t", "push_translate", 1, 72.24),
    ("t+rl", "push_translate", 1, 80.50),
    ("agn+rl", "push_translate", 1, 62.50),
    ("agn-t+rl", "push_translate", 1, 82.50),
    ("agn", "push_translate", 2, 39.22),
    ("agn-t", "push_translate", 2, 75.63),
    ("t+rl", "push_translate", 2, 85.50),
    ("agn+rl", "push_translate", 2, 76.04),
    ("agn-t+rl", "push_translate", 2, 88.54),
    ("agn", "push_translate", 5, 43.41),
    ("agn-t", "push_translate", 5, 82.64),
)


@dataclass(frozen=True)
class PolicyEvalConfig:
    """``explorations``: the e values; ``rl_explorations``: the e values at which RL frameworks
    are evaluated (the paper's Table IV has RL at 1 and 2 only); ``n_poses`` per test
    configuration, raised so that every (framework, affordance, explorations) cell holds at least
    ``min_episodes`` attempts; ``budget``: attempts for ``success_within_budget``;
    ``references``: add the ``random`` and ``oracle`` rows (evaluated at every e)."""

    explorations: tuple[int, ...] = (1, 2, 5)
    rl_explorations: tuple[int, ...] = (1, 2)
    n_poses: int = 10
    min_episodes: int = 300
    budget: int = 5
    affordances: tuple[str, ...] = ENV_AFFORDANCES
    seed: int = 0
    references: bool = True

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.__dict__.items()}


@dataclass
class PolicyRuns:
    """Where each framework's trained runs are: affordance checkpoints for the non-RL
    frameworks, DQN runs for the RL ones (each DQN run names its own affordance model and
    location source in its transitions provenance)."""

    runs: dict[str, Path]

    @classmethod
    def from_folder(cls, root: str | os.PathLike[str]) -> PolicyRuns:
        """A single DQN run folder, or a folder holding the conventional subfolders
        (:data:`RUN_FOLDERS`); a DQN run also contributes its affordance model's framework."""
        root = Path(root)
        if not root.is_dir():
            raise VtError(f"{root}: no such run folder")
        runs: dict[str, Path] = {}
        meta = _json(root / "checkpoint.json")
        if meta is not None and meta.get("model") == "dqn":
            _add_dqn(runs, root, meta)
        else:
            for framework, name in RUN_FOLDERS.items():
                sub = root / name
                if not sub.is_dir():
                    continue
                sub_meta = _json(sub / "checkpoint.json")
                if framework in RL:
                    if sub_meta is None or sub_meta.get("model") != "dqn":
                        raise VtError(f"{sub}: expected a DQN run (vt train dqn -o {sub})")
                    _add_dqn(runs, sub, sub_meta, expect=framework)
                else:
                    runs[framework] = sub
        if not runs:
            raise VtError(
                f"{root}: holds no runs: expected a DQN run folder or subfolders "
                + ", ".join(f"{n}/" for n in RUN_FOLDERS.values())
            )
        return cls(runs)


def _json(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    obj = read_json(path, "run's checkpoint.json")
    return obj if isinstance(obj, dict) else None


def _add_dqn(
    runs: dict[str, Path], run: Path, meta: Mapping[str, Any], expect: str | None = None
) -> None:
    state = meta.get("transitions", {}).get("state")
    framework = {v: k for k, v in RL_STATE.items()}.get(str(state))
    if framework is None:
        raise VtError(
            f"{run}/checkpoint.json: transitions.state is {state!r}, expected t|agn|agn-t"
        )
    if expect is not None and framework != expect:
        raise VtError(f"{run}: a DQN of state {state!r} ({framework}), expected {expect}")
    runs[framework] = run
    model = meta["transitions"].get("provenance", {}).get("affordance_model")
    if model and expect is None:
        name = str(model.get("model"))
        if name in NON_RL:
            runs.setdefault(name, Path(model["run"]))


# --------------------------------------------------------------------------------------------
# The evaluation


def evaluate_policies(
    sim: Any,
    runs: PolicyRuns,
    test_configs: Sequence[str],
    cfg: PolicyEvalConfig = PolicyEvalConfig(),
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Success rates of every framework in ``runs`` over the same test starts (module doc).

    Returns the results document: ``per_episode`` rows ``{framework, affordance, explorations,
    config, pose, success, success_within_budget, attempts}`` and ``metrics`` rows
    ``{framework, affordance, explorations, metric, value, std, ddof, n, per_config}``.
    """
    from vtmodels.rl.rollouts import episode_starts

    unknown = sorted(set(test_configs) - set(sim.config_names))
    if unknown:
        raise VtError(f"test configurations {unknown} are not configurations of this simulator")
    if not test_configs:
        raise VtError("no test configurations to evaluate on")
    frameworks: list[Framework] = []
    for name in FRAMEWORKS:
        if name in RL and name in runs.runs:
            frameworks.append(rl_framework(sim, name, runs.runs[name], cfg.budget))
    # The non-RL frameworks find the object with the RL frameworks' location source.
    location = next(
        (fw.provenance["location"] for fw in frameworks if fw.provenance["location"]),
        {"kind": "oracle"},
    )
    for name in NON_RL:
        if name in runs.runs:
            frameworks.append(non_rl_framework(sim, name, runs.runs[name], location))
    if cfg.references:
        frameworks += [random_framework(sim), oracle_framework(sim)]
    frameworks.sort(key=lambda fw: ROWS.index(fw.name))
    possible = [a for a in cfg.affordances if a in ENV_AFFORDANCES]
    jobs: list[tuple[Framework, str, int]] = []
    for fw in frameworks:
        es = cfg.rl_explorations if fw.name in RL else cfg.explorations
        for aff in possible:
            if aff not in fw.affordances:
                continue
            for e in sorted(set(es) & set(cfg.explorations)) if fw.name in RL else es:
                jobs.append((fw, aff, int(e)))
    # The same poses and seeds for every framework, affordance and e.
    n_poses = max(cfg.n_poses, math.ceil(cfg.min_episodes / len(test_configs)))
    starts = {
        (aff, e): episode_starts(
            list(test_configs), lambda rng: sim.sample_pose(rng), [aff], n_poses, [e], cfg.seed
        )
        for aff in possible
        for e in cfg.explorations
    }
    total = sum(len(starts[(a, e)]) for _, a, e in jobs)
    done = 0
    per_episode: list[dict[str, Any]] = []
    timings: dict[str, float] = {}
    for fw, aff, e in jobs:
        t0 = time.perf_counter()
        for j, start in enumerate(starts[(aff, e)]):
            a = fw.attempt(start)
            row = {
                "framework": fw.name,
                "affordance": aff,
                "explorations": e,
                "config": start.config_name,
                "pose": j % n_poses,
                "success": bool(a.success),
                "success_within_budget": bool(a.within_budget),
                "attempts": a.attempts,
            }
            if a.start_value is not None:
                row.update(start_value=a.start_value, greedy_return=a.greedy_return)
            per_episode.append(row)
            done += 1
            if progress is not None:
                progress(done, total)
        timings[f"{fw.name}/{aff}/{e}"] = time.perf_counter() - t0
    return {
        "vt_policy_results": POLICY_RESULTS_FORMAT,
        "config": cfg.to_dict(),
        "n_poses": n_poses,
        "test_configs": list(test_configs),
        "frameworks": {fw.name: fw.provenance for fw in frameworks},
        "per_episode": per_episode,
        "metrics": success_metrics(per_episode, [fw.name for fw in frameworks]),
        "eval_s": timings,
    }


def success_metrics(
    per_episode: Sequence[Mapping[str, Any]], order: Sequence[str] = ROWS
) -> list[dict[str, Any]]:
    """Per (framework, affordance, explorations): ``success_rate`` (and, for RL,
    ``success_within_budget``), the mean over attempts with its 95 % Wilson interval; for RL,
    also ``start_value`` (the mean learnt ``V(s_0)``) and ``greedy_return`` (the mean discounted
    return of the greedy policy from the same starts), with a normal 95 % interval of the mean.
    ``std`` is the sd over test configurations (ddof 1)."""
    groups: dict[tuple[str, str, int], list[Mapping[str, Any]]] = {}
    for r in per_episode:
        groups.setdefault((r["framework"], r["affordance"], int(r["explorations"])), []).append(r)
    rows = []
    for (fw, aff, e), rs in sorted(
        groups.items(),
        key=lambda kv: (
            list(order).index(kv[0][0]) if kv[0][0] in order else 99,
            ENV_AFFORDANCES.index(kv[0][1]),
            kv[0][2],
        ),
    ):
        metrics = [METRIC_SUCCESS] + ([METRIC_WITHIN_BUDGET] if fw in RL else [])
        if all(r.get("start_value") is not None for r in rs):
            metrics += [METRIC_START_VALUE, METRIC_GREEDY_RETURN]
        for metric in metrics:
            key = "success" if metric == METRIC_SUCCESS else metric
            key = "success_within_budget" if metric == METRIC_WITHIN_BUDGET else key
            values = np.array([float(r[key]) for r in rs])
            per_config: dict[str, list[float]] = {}
            for r, v in zip(rs, values, strict=True):
                per_config.setdefault(r["config"], []).append(float(v))
            rates = [float(np.mean(v)) for v in per_config.values()]
            std = float(np.std(rates, ddof=1)) if len(rates) > 1 else math.nan
            row: dict[str, Any] = {
                "framework": fw,
                "affordance": aff,
                "explorations": e,
                "metric": metric,
                "value": float(values.mean()),
                "std": std,
                "ddof": 1,
                "n": len(rs),
            }
            if metric in (METRIC_SUCCESS, METRIC_WITHIN_BUDGET):
                successes = int(values.sum())
                low, high = wilson_interval(successes, len(rs))
                row.update(successes=successes, ci=CI_NAME)
            else:
                half = 1.96 * float(values.std(ddof=1)) / math.sqrt(len(rs)) if len(rs) > 1 else 0
                low, high = float(values.mean()) - half, float(values.mean()) + half
                row["ci"] = CI_MEAN
            row.update(
                ci_low=low,
                ci_high=high,
                per_config={c: float(np.mean(v)) for c, v in per_config.items()},
            )
            rows.append(row)
    return rows


# --------------------------------------------------------------------------------------------
# Results and leaderboard rows


def leaderboard_rows(results: Mapping[str, Any], include_reported: bool = False) -> Any:
    """Leaderboard rows (the columns of :mod:`vtmodels.evaluation.leaderboard`) for the
    ``success_rate`` metrics of every row (the reference rows ``random`` and ``oracle``
    included) and the RL frameworks' ``start_value`` and ``greedy_return``: ``model`` =
    framework, ``k`` = explorations, ``setting`` = the fold's setting; ``fold_0`` carries the
    value (one fold), ``std`` the sd over test configurations. With ``include_reported``, the
    paper's Table IV rows (``source = "paper"``) are added."""
    import pandas as pd

    from vtmodels.evaluation.leaderboard import (
        COLUMNS,
        EXTRA_COLUMNS,
        N_FOLD_COLUMNS,
        paper_dataset,
    )

    info = results.get("run", {})
    rows = []
    for m in results["metrics"]:
        if m["metric"] not in (METRIC_SUCCESS, METRIC_START_VALUE, METRIC_GREEDY_RETURN):
            continue
        if m["metric"] == METRIC_SUCCESS:
            low, high = 100 * m["ci_low"], 100 * m["ci_high"]
            display = f"{100 * m['value']:.1f} % [{low:.1f}, {high:.1f}]"
        else:
            display = f"{m['value']:.3f} [{m['ci_low']:.3f}, {m['ci_high']:.3f}]"
        row: dict[str, Any] = dict.fromkeys((*COLUMNS, *EXTRA_COLUMNS), None)
        row.update(
            model=m["framework"],
            dataset=info.get("dataset"),
            source="vt",
            setting=info.get("setting"),
            affordance=m["affordance"],
            k=m["explorations"],
            metric=m["metric"],
            mean=m["value"],
            std=m["std"],
            ddof=m["ddof"],
            n_folds=1,
            display=display,
            ci_low=m["ci_low"],
            ci_high=m["ci_high"],
            seed=results["config"]["seed"],
            dataset_sha256=info.get("dataset_sha256"),
            split_sha256=info.get("split_sha256"),
            vt_version=info.get("vt_version"),
            torch_version=info.get("torch_version"),
            device="cpu",
            git_commit=info.get("git_commit"),
            timestamp_utc=info.get("timestamp_utc"),
            eval_s=sum(
                v
                for k, v in results.get("eval_s", {}).items()
                if k.startswith(f"{m['framework']}/")
            ),
            n_episodes=m["n"],
            n_folds_split=info.get("n_folds"),
            budget=info.get("budget"),
            reference=_row_note(results.get("frameworks", {}).get(m["framework"], {})),
        )
        for i in range(N_FOLD_COLUMNS):
            row[f"fold_{i}"] = m["value"] if i == info.get("fold", 0) else math.nan
        rows.append(row)
    if include_reported:
        dataset = paper_dataset(str(info.get("dataset", "sim-vtgp")))
        for fw, aff, e, pct in REPORTED_TABLE_IV:
            row = dict.fromkeys((*COLUMNS, *EXTRA_COLUMNS), None)
            row.update(
                model=fw,
                dataset=dataset if dataset == "vtgp" else "vtgp",
                source="paper",
                affordance=aff,
                k=e,
                metric=METRIC_SUCCESS,
                mean=pct / 100,
                display=f"{pct:.2f} %",
                reference=PAPER_TABLE_IV,
            )
            for i in range(N_FOLD_COLUMNS):
                row[f"fold_{i}"] = math.nan
            rows.append(row)
    df = pd.DataFrame(rows, columns=[*COLUMNS, *EXTRA_COLUMNS])
    for col in (
        "k",
        "ddof",
        "n_folds",
        "n_folds_split",
        "n_episodes",
        "budget",
    ):  # budget: attempts
        df[col] = pd.to_numeric(df[col]).astype("Int64")  # counts stay integers beside NaN
    return df


def _row_note(provenance: Mapping[str, Any]) -> str:
    """The ``reference`` column of one of our rows: what a reference row is, or the learner and
    the behaviour policy of an RL framework (``cql alpha=1; eps-greedy eps=0.3``)."""
    if provenance.get("reference"):
        return str(provenance["reference"])
    learner, behaviour = provenance.get("learner"), provenance.get("behaviour") or {}
    if not learner:
        return ""
    parts = [str(learner.get("algo"))]
    if learner.get("cql_alpha") is not None:
        parts[0] += f" alpha={learner['cql_alpha']:g}"
    if learner.get("cql_temperature") is not None:
        parts[0] += f" tau={learner['cql_temperature']:g}"
    if behaviour.get("policy"):
        eps = behaviour.get("epsilon")
        parts.append(str(behaviour["policy"]) + ("" if eps is None else f" eps={eps:g}"))
    return "; ".join(parts)


def write_policy_results(
    results: Mapping[str, Any], out_dir: str | os.PathLike[str], include_reported: bool = True
) -> tuple[Path, Path]:
    """Write ``policy_results.json`` and ``policy_leaderboard.csv`` to ``out_dir`` atomically."""
    from vtmodels.evaluation.leaderboard import write_csv

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "policy_results.json"

    def clean(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        if isinstance(v, float) and not math.isfinite(v):
            return None
        return v

    write_text_atomic(path, json.dumps(clean(dict(results)), indent=1, allow_nan=False) + "\n")
    csv = out / "policy_leaderboard.csv"
    write_csv(leaderboard_rows(results, include_reported), csv)
    return path, csv


def eval_policy(
    run_root: str | os.PathLike[str] | PolicyRuns,
    dataset: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    cfg: PolicyEvalConfig = PolicyEvalConfig(),
    *,
    splits: str | os.PathLike[str] | None = None,
    fold: int = 0,
    setting: str = "seen",
    progress: Callable[[int, int], None] | None = None,
    run_info: Mapping[str, Any] | None = None,
    started: float | None = None,
) -> dict[str, Any]:
    """``vt eval-policy``: find the runs (a folder, or :class:`PolicyRuns` as they are), take
    the fold's test configurations, evaluate every framework, write the results and leaderboard
    rows; returns the results document. ``run_info`` is added to its ``run`` record, beside
    ``wall_s``: the seconds since ``started`` (a ``time.perf_counter()`` reading), by default
    since this call began."""
    import torch

    from vtdata import __version__
    from vtdata.store import file_sha256, load_dataset
    from vtmodels.results import git_commit, utc_now
    from vtmodels.rl.explore_env import simulator_of
    from vtmodels.rl.rollouts import held_out_configs

    t0 = time.perf_counter()
    runs = run_root if isinstance(run_root, PolicyRuns) else PolicyRuns.from_folder(run_root)
    ds = load_dataset(dataset)
    sha = file_sha256(dataset)
    sim = simulator_of(ds)
    from vtmodels.checkpoint import read_meta

    metas = []
    for name, run in runs.runs.items():
        if name in NON_RL:
            meta = read_meta(run)[1]
            metas.append(meta)
            made_on = meta.get("dataset_sha256")
        else:
            made_on = _json(run / "checkpoint.json") or {}
            made_on = made_on.get("transitions", {}).get("provenance", {}).get("dataset_sha256")
        if made_on and made_on != sha:
            raise VtError(
                f"{run}: was trained on dataset {made_on[:12]}, not {Path(dataset).name} "
                f"({sha[:12]}): evaluate it on the dataset it was trained on"
            )
    held = held_out_configs(ds, sha, splits, fold, setting, metas)
    results = evaluate_policies(sim, runs, held.test_configs, cfg, progress)
    results["run"] = {
        "dataset": ds.name,
        "dataset_sha256": sha,
        "split_sha256": held.split_sha256,
        "setting": held.setting,
        "fold": held.fold,
        "n_folds": 5,
        "budget": cfg.budget,
        "vt_version": __version__,
        "torch_version": torch.__version__,
        "git_commit": git_commit(),
        "timestamp_utc": utc_now(),
        **(run_info or {}),
        "wall_s": time.perf_counter() - (t0 if started is None else started),
    }
    write_policy_results(results, out_dir)
    return results


__all__ = [
    "FRAMEWORKS",
    "METRIC_GREEDY_RETURN",
    "METRIC_START_VALUE",
    "METRIC_SUCCESS",
    "REPORTED_TABLE_IV",
    "ROWS",
    "PolicyEvalConfig",
    "PolicyRuns",
    "eval_policy",
    "evaluate_policies",
    "leaderboard_rows",
    "success_metrics",
    "write_policy_results",
]
