"""The perception-action loop (paper III-B, IV-C): ``vt train location``, ``vt transitions``,
``vt train dqn`` and ``vt eval-policy``."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.table import Table

from vtdata.errors import VtError
from vtmodels.budgets import POLICY_BUDGETS

from .options import parse_ints, parse_optional_names
from .progress import progress_bar


def _threads(n: int) -> None:
    if n > 0:
        import torch

        torch.set_num_threads(n)


_PLAN_BUDGETS = "; ".join(f"{b.name}: {b.description}" for b in POLICY_BUDGETS.values())
THREADS_HELP = (
    "Torch CPU threads (default 0: torch's choice). On a shared 2-core machine 1 is often faster."
)


def train_location_cmd(
    dataset: Path = typer.Argument(..., help="A vt simulate dataset (.h5): its simulator renders."),
    output: Path = typer.Option(..., "-o", "--output", help="Run folder to write."),
    poses: int = typer.Option(160, "--poses", help="Rendered poses per training object."),
    points: int = typer.Option(
        32, "--points", help="Image positions per pose (half on the object, 1/4 on its rim)."
    ),
    test_poses: int = typer.Option(8, "--test-poses", help="Fresh poses per object for accuracy."),
    epochs: int = typer.Option(5, "--epochs", help="Passes over the training pairs."),
    batch_size: int = typer.Option(64, "--batch-size", help="Pairs per step."),
    lr: float = typer.Option(3e-4, "--lr", help="Adam learning rate (cosine decay to 0)."),
    grid_px: int = typer.Option(4, "--grid-px", help="Spacing of the location-map grid, px."),
    refine_px: int = typer.Option(
        2, "--refine-px", help="Finer grid on the map's region boundaries, px (0: off)."
    ),
    window_px: int = typer.Option(
        44, "--window-px", help="Image pixels across the 88 px input crop (44: 2x zoom)."
    ),
    augment: bool = typer.Option(
        True, "--augment/--no-augment", help="Random rotations and mirror images of the crops."
    ),
    balance_regions: bool = typer.Option(
        False, "--balance-regions", help="Object positions drawn evenly over its regions."
    ),
    test_objects: str = typer.Option(
        "",
        "--test-objects",
        help="Comma-separated objects held out of training (accuracy on unseen shapes).",
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of renders, positions and weights."),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
    threads: int = typer.Option(0, "--threads", help=THREADS_HELP),
) -> None:
    """Train the location classifier (AlexNet, untrained weights) on rendered image-position pairs
    labelled with the object's regions (background, end, straight, corner, junction, cross), and
    report its accuracy on held-out poses and held-out objects."""
    from vtmodels.rl.location import LocationConfig
    from vtmodels.rl.location_train import LocationTrainConfig, train_location_from_file

    _threads(threads)
    cfg = LocationTrainConfig(
        n_poses=poses,
        n_points=points,
        n_test_poses=test_poses,
        epochs=epochs,
        batch_size=batch_size,
        lr=lr,
        grid_px=grid_px,
        augment=augment,
        balance_regions=balance_regions,
        test_objects=parse_optional_names(test_objects) or (),
        seed=seed,
        device=device,
    )
    model = LocationConfig(window_px=window_px, refine_px=refine_px)
    with progress_bar("train location", "steps") as progress:
        run = train_location_from_file(dataset, output, cfg, model, progress=progress)
    import json

    meta = json.loads((run / "checkpoint.json").read_text())
    t = Table(title="location map (pixels; all-background scores in brackets)")
    for col in (
        "part",
        "objects",
        "accuracy",
        "object/background",
        "region on object",
        "mean IoU",
    ):
        t.add_column(col, justify="left" if col in ("part", "objects") else "right")
    for part, m in meta["metrics"].items():
        bg = m.get("all_background", {})
        t.add_row(
            part,
            ", ".join(m["per_object"]),
            f"{m['accuracy']:.3f} [{bg.get('accuracy', math.nan):.3f}]",
            f"{m['foreground_accuracy']:.3f}",
            f"{m['object_accuracy']:.3f} [0]",
            f"{m.get('mean_iou', math.nan):.3f} [{bg.get('mean_iou', math.nan):.3f}]",
        )
    con = Console()
    con.print(t)
    con.print(f"trained in {meta['train_s']:.0f} s")
    con.print(f"wrote {run}/checkpoint.json, {run}/model.safetensors", soft_wrap=True)


def transitions_cmd(
    dataset: Path = typer.Argument(..., help="A vt simulate dataset (.h5): its simulator scores."),
    output: Path = typer.Option(..., "-o", "--output", help="Transitions file to write (.h5)."),
    state: str = typer.Option(
        ..., "--state", help="t (T+RL), agn (AGN+RL: F/T, no tactile) or agn-t (AGN-T+RL)."
    ),
    affordance_model: Path | None = typer.Option(
        None, "--affordance-model", help="A vt train agn run (needed for states agn and agn-t)."
    ),
    location_model: Path | None = typer.Option(
        None,
        "--location-model",
        help="A vt train location run; default: the simulator's own region map (oracle).",
    ),
    grid_px: int = typer.Option(4, "--location-grid-px", help="Location-map grid spacing, px."),
    policy: str = typer.Option(
        "random", "--policy", help="Behaviour policy: random or eps-greedy."
    ),
    epsilon: float = typer.Option(0.3, "--epsilon", help="eps-greedy: share of random actions."),
    dqn: Path | None = typer.Option(
        None,
        "--dqn",
        help="eps-greedy: a DQN run to be greedy with (default: the best landing point on the"
        " object by the state's map, the peak's among them: with a map of the state's own, the"
        " peak action).",
    ),
    behaviour_model: Path | None = typer.Option(
        None,
        "--behaviour-model",
        help="eps-greedy in state t: a vt train agn run whose map the greedy moves follow (the"
        " state does not show it). Default: the location map's object pixels.",
    ),
    poses: int = typer.Option(10, "--poses", help="Random poses per configuration."),
    explorations: str = typer.Option(
        "1,2", "--explorations", help="Random explorations before the agent moves (each value)."
    ),
    budget: int = typer.Option(5, "--budget", help="Attempts per episode before it times out."),
    peak: bool = typer.Option(
        True,
        "--peak/--no-peak",
        help="Offer a 41st action beside the 40 moves: an attempt at the state's peak, the object"
        " pixel where its map is highest (state t: the centroid rule's pixel). --no-peak:"
        " the paper's 40 moves alone.",
    ),
    affordances: str | None = typer.Option(
        None, "--affordances", help="grasp and/or push_translate (default: what the data has)."
    ),
    splits: Path | None = typer.Option(
        None, "--splits", help="Split file whose test configurations form the test part."
    ),
    fold: int = typer.Option(0, "--fold", help="Fold of the split (default 0)."),
    setting: str = typer.Option("seen", "--setting", help="seen or unseen (default seen)."),
    cross_fit: Path | None = typer.Option(
        None,
        "--cross-fit",
        help="A five-fold vt eval folder (runs/MODEL/SETTING/foldF) holding the affordance"
        " model of every fold: each training configuration's map is read from the run of the"
        " fold that holds it out (needs --splits). Default: the --affordance-model's maps.",
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of poses, explorations and the policy."),
    threads: int = typer.Option(0, "--threads", help=THREADS_HELP),
) -> None:
    """Roll a behaviour policy in the simulator and log its transitions to HDF5 with d3rlpy /
    D4RL field names (observations, actions, rewards, terminals, timeouts, episode_ids), the
    episodes of the fold's test configurations under mask/test."""
    from vtmodels.rl.rollouts import TransitionsConfig, log_transitions
    from vtmodels.rl.transitions import load_transitions

    _threads(threads)
    cfg = TransitionsConfig(
        state=state,
        policy=policy,
        epsilon=epsilon,
        n_poses=poses,
        n_explorations=parse_ints(explorations, "--explorations", positive=True),
        budget=budget,
        affordances=parse_optional_names(affordances),
        seed=seed,
        peak_action=peak,
    )
    fitted = None
    if cross_fit is not None:
        from vtmodels.rl.plan import STATE_MODEL, fold_runs, state_fold_runs

        if splits is None or STATE_MODEL.get(state) is None:
            raise VtError("--cross-fit needs --splits and a state with a map (agn or agn-t)")
        fitted = state_fold_runs(fold_runs(cross_fit, setting, splits), state)
        if fitted is None:
            raise VtError(f"{cross_fit}: does not hold every fold of {setting} (runs/MODEL/...)")
    with progress_bar("transitions", "episodes") as progress:
        path = log_transitions(
            dataset,
            output,
            cfg,
            affordance_model=affordance_model,
            location_model=location_model,
            location_grid_px=grid_px,
            dqn_run=dqn,
            behaviour_model=behaviour_model,
            splits=splits,
            fold=fold,
            setting=setting,
            cross_fit=fitted,
            progress=progress,
        )
    data = load_transitions(path)
    n_ep = data.masks["train"].size + data.masks["test"].size
    Console().print(
        f"wrote {path}: {data.n_rows} transitions, {n_ep} episodes "
        f"({data.masks['train'].size} train, {data.masks['test'].size} test), "
        f"{int(data.terminals.sum())} successes; sha256 {data.sha256}",
        soft_wrap=True,
    )


def train_dqn_cmd(
    transitions: Path = typer.Argument(..., help="A vt transitions file (.h5)."),
    output: Path = typer.Option(..., "-o", "--output", help="Run folder to write."),
    algo: str = typer.Option(
        "cql",
        "--algo",
        help="cql: conservative Q-learning (TD loss + alpha x (logsumexp_a Q - Q of the logged"
        " action), Kumar et al. 2020); dqn: the TD loss alone (the paper's offline DQN).",
    ),
    cql_alpha: float = typer.Option(
        1.0, "--cql-alpha", help="cql: weight of the conservative term (d3rlpy's default 1)."
    ),
    cql_temperature: float = typer.Option(
        1.0,
        "--cql-temperature",
        help="cql: temperature tau of the term's log-sum-exp, tau x logsumexp(Q / tau), over the"
        " values before the bound (1: CQL(H) as published).",
    ),
    epochs: int = typer.Option(20, "--epochs", help="Passes over the training transitions."),
    max_updates: int | None = typer.Option(
        None, "--max-updates", help="Stop after this many updates (overrides --epochs)."
    ),
    batch_size: int = typer.Option(64, "--batch-size", help="Transitions per update."),
    lr: float = typer.Option(3e-4, "--lr", help="Adam learning rate."),
    gamma: float = typer.Option(0.9, "--gamma", help="Discount factor."),
    target_update: int = typer.Option(
        100, "--target-update", help="Copy the target network every N updates."
    ),
    huber: bool = typer.Option(False, "--huber", help="Huber instead of squared TD loss."),
    double: bool = typer.Option(True, "--double/--no-double", help="Double-DQN target."),
    input_pool: int = typer.Option(
        1, "--input-pool", help="Average-pool the 88x88 maps by this factor first (2: 44x44)."
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of the weights and the batch order."),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
    threads: int = typer.Option(0, "--threads", help=THREADS_HELP),
) -> None:
    """Train the three-branch Q network (Q = Q_s + Q_md + Q_ms, Double-DQN target, target
    network) offline from a transitions file, by conservative Q-learning (default) or the plain
    DQN; prints held-out TD error, initial-state value beside the behaviour's return, and
    action match per epoch."""
    from vtmodels.rl.dqn_train import DQNTrainConfig, load_dqn, train_dqn
    from vtmodels.rl.transitions import load_transitions

    _threads(threads)
    cfg = DQNTrainConfig(
        algo=algo,
        cql_alpha=cql_alpha,
        cql_temperature=cql_temperature,
        gamma=gamma,
        lr=lr,
        batch_size=batch_size,
        n_epochs=epochs,
        max_updates=max_updates,
        target_update_interval=target_update,
        double=double,
        huber=huber,
        seed=seed,
        device=device,
    )
    model_cfg = load_transitions(transitions).dqn_config(input_pool=input_pool)
    with progress_bar("train dqn", "updates") as progress:
        run = train_dqn(
            transitions,
            output,
            cfg,
            model_cfg,
            progress=progress,
        )
    _, meta = load_dqn(run)
    t = Table(title="offline metrics on held-out configurations")
    cols = (
        "epoch",
        "updates",
        "train loss",
        "TD error",
        "V(s0)",
        "behaviour return",
        "action match",
        "direction match",
    )
    for c in cols:
        t.add_column(c, justify="right")
    for m in meta["metrics"]:
        t.add_row(
            str(m["epoch"]),
            str(m["n_updates"]),
            *(
                _f(m[k])
                for k in (
                    "train_loss",
                    "td_error",
                    "initial_state_value",
                    "behaviour_return",
                    "action_match",
                    "direction_match",
                )
            ),
        )
    con = Console()
    con.print(t)
    con.print(f"learner: {meta['learner']}")
    con.print(f"wrote {run}/checkpoint.json, {run}/model.safetensors", soft_wrap=True)


def _f(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.4f}"


def eval_policy_cmd(
    run: Path = typer.Argument(
        ..., help="A DQN run, or a folder with baseline/ agn/ agn-t/ dqn-t/ dqn-agn/ dqn-agn-t/."
    ),
    dataset: Path = typer.Argument(..., help="The vt simulate dataset the runs were trained on."),
    output: Path = typer.Option(..., "-o", "--output", help="Results folder to write."),
    explorations: str = typer.Option("1,2,5", "--explorations", help="Numbers of explorations."),
    rl_explorations: str = typer.Option(
        "1,2", "--rl-explorations", help="Explorations at which RL frameworks run (paper: 1,2)."
    ),
    poses: int = typer.Option(
        10, "--poses", help="Poses per test configuration (at least; see --min-episodes)."
    ),
    min_episodes: int = typer.Option(
        300,
        "--min-episodes",
        help="Attempts per (framework, affordance, explorations) cell: --poses is raised to reach"
        " it, so that the 95 % Wilson intervals are a few points wide.",
    ),
    budget: int = typer.Option(5, "--budget", help="RL attempts for success_within_budget."),
    affordances: str = typer.Option(
        "grasp,push_translate", "--affordances", help="Affordances to evaluate."
    ),
    splits: Path | None = typer.Option(None, "--splits", help="Split file (test configurations)."),
    fold: int = typer.Option(0, "--fold", help="Fold of the split (default 0)."),
    setting: str = typer.Option("seen", "--setting", help="seen or unseen (default seen)."),
    seed: int = typer.Option(0, "--seed", help="Seed of poses and explorations."),
    threads: int = typer.Option(0, "--threads", help=THREADS_HELP),
) -> None:
    """Success rates (%) of the six frameworks (baseline / AGN / AGN-T: argmax of the map;
    T+RL / AGN+RL / AGN-T+RL: the DQN's move) after e explorations, on the same test
    configurations, poses and explorations for all; writes policy_results.json and
    policy_leaderboard.csv (metric success_rate) beside the paper's Table IV."""
    from vtmodels.rl.policy_eval import PolicyEvalConfig, eval_policy

    _threads(threads)
    cfg = PolicyEvalConfig(
        explorations=parse_ints(explorations, "--explorations", positive=True),
        rl_explorations=parse_ints(rl_explorations, "--rl-explorations", positive=True),
        n_poses=poses,
        min_episodes=min_episodes,
        budget=budget,
        affordances=parse_optional_names(affordances) or (),
        seed=seed,
    )
    with progress_bar("eval-policy", "attempts") as progress:
        results = eval_policy(
            run,
            dataset,
            output,
            cfg,
            splits=splits,
            fold=fold,
            setting=setting,
            progress=progress,
        )
    con = Console()
    print_policy_table(results, con)
    con.print(f"wrote {output}/policy_results.json, {output}/policy_leaderboard.csv")


def print_policy_table(results: dict[str, Any], con: Console) -> None:
    """The success rates of a policy results document beside the paper's Table IV, by
    affordance and e: the reference rows (random, oracle) around the six frameworks, and for
    each RL framework its learnt start-state value V(s0) beside the return its greedy policy
    got (same reward and discount)."""
    from vtmodels.rl.explore_env import ENV_AFFORDANCES
    from vtmodels.rl.policy_eval import REPORTED_TABLE_IV, ROWS

    paper = {(f, a, e): v for f, a, e, v in REPORTED_TABLE_IV}
    t = Table(
        title=f"success rate, % ({len(results['test_configs'])} test configurations x "
        f"{results['n_poses']} poses)"
    )
    for c in (
        "affordance",
        "e",
        "framework",
        "success %",
        "95 % Wilson",
        "sd over configs",
        "within budget %",
        "V(s0)",
        "greedy return",
        "paper %",
    ):
        t.add_column(c, justify="left" if c in ("affordance", "framework") else "right")
    by_metric: dict[str, dict[tuple[str, str, int], float]] = {}
    for m in results["metrics"]:
        key = (m["framework"], m["affordance"], m["explorations"])
        by_metric.setdefault(m["metric"], {})[key] = m["value"]
    rows = [m for m in results["metrics"] if m["metric"] == "success_rate"]
    rows.sort(
        key=lambda m: (
            ENV_AFFORDANCES.index(m["affordance"]),
            m["explorations"],
            ROWS.index(m["framework"]) if m["framework"] in ROWS else len(ROWS),
        )
    )
    for m in rows:
        key = (m["framework"], m["affordance"], m["explorations"])
        w = by_metric.get("success_within_budget", {}).get(key)
        v0 = by_metric.get("start_value", {}).get(key)
        ret = by_metric.get("greedy_return", {}).get(key)
        t.add_row(
            m["affordance"],
            str(m["explorations"]),
            m["framework"],
            f"{100 * m['value']:.1f}",
            f"{_pct(m['ci_low'])} - {_pct(m['ci_high'])}",
            _pct(m["std"]),
            "-" if w is None else f"{100 * w:.1f}",
            "-" if v0 is None else f"{v0:.3f}",
            "-" if ret is None else f"{ret:.3f}",
            "-" if key not in paper else f"{paper[key]:.2f}",
        )
    con.print(t)
    learners = {
        name: prov["learner"]
        for name, prov in results.get("frameworks", {}).items()
        if prov.get("learner")
    }
    for name, learner in learners.items():
        behaviour = results["frameworks"][name].get("behaviour") or {}
        eps = behaviour.get("epsilon")
        terms = [
            f"{label} {learner[key]:g}"
            for key, label in (("cql_alpha", "alpha"), ("cql_temperature", "temperature"))
            if learner.get(key) is not None
        ]
        con.print(
            f"{name}: learner {learner.get('algo')}"
            + (f" ({', '.join(terms)})" if terms else "")
            + f", gamma {learner.get('gamma')}; behaviour {behaviour.get('policy')}"
            + ("" if eps is None else f" (epsilon {eps:g})"),
            soft_wrap=True,
        )
    con.print(
        "random: where a random explorer tries; oracle: the object pixel of highest success"
        " probability for the true configuration (the ceiling)"
    )


def plan_cmd(
    dataset: Path = typer.Argument(..., help="A vt simulate dataset (.h5) with pushes (sim-vtgp)."),
    output: Path = typer.Option(..., "-o", "--output", help="Results folder to write."),
    budget: str = typer.Option("cpu", "--budget", help=f"Named policy budget. {_PLAN_BUDGETS}."),
    affordance_runs: Path | None = typer.Option(
        None,
        "--affordance-runs",
        help="Trained baseline, agn and agn-t: a vt eval results folder (its runs/MODEL/SETTING/"
        "foldF) or a folder with baseline/ agn/ agn-t/. Default: train them here for the one fold"
        " (into OUTPUT/affordance/, scored as by vt eval).",
    ),
    splits: Path | None = typer.Option(
        None,
        "--splits",
        help="Split file (default: the affordance runs' splits.json, or made with them).",
    ),
    fold: int = typer.Option(0, "--fold", help="Fold of the split (default 0)."),
    setting: str = typer.Option("seen", "--setting", help="seen or unseen (default seen)."),
    jobs: int = typer.Option(
        2, "--jobs", help="Processes for the three states' transitions and DQNs (default 2)."
    ),
    location_model: Path | None = typer.Option(
        None,
        "--location-model",
        help="A vt train location run; default: the simulator's own region map (oracle).",
    ),
    algo: str | None = typer.Option(
        None,
        "--algo",
        help="Offline learner of the three DQNs: cql or dqn (default: the budget's, cql).",
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of poses, explorations and weights."),
    cross_fit: bool = typer.Option(
        True,
        "--cross-fit/--no-cross-fit",
        help="Where --affordance-runs holds every fold (a five-fold vt eval folder), read the"
        " DQNs' training maps from the runs of the folds that hold each configuration out.",
    ),
) -> None:
    """The whole Table IV run under a named budget: the affordance models (given or trained),
    transitions and an offline DQN for each of T+RL, AGN+RL and AGN-T+RL, then the six
    frameworks' success rates at 1, 2 and 5 explorations for grasp and translational push (RL at
    1 and 2), with 95 % Wilson intervals; prints its wall time."""
    from vtmodels.rl.plan import PlanConfig, run_plan, with_budget

    con = Console()
    t0 = time.perf_counter()
    if jobs < 1:
        raise VtError(f"--jobs {jobs}: expected at least 1 process")
    loc = None if location_model is None else str(location_model)
    if algo is not None and algo not in ("cql", "dqn"):
        raise VtError(f"--algo {algo!r} is not one of cql, dqn")
    cfg = PlanConfig(
        fold=fold,
        setting=setting,
        jobs=jobs,
        seed=seed,
        location_model=loc,
        algo=algo,
        cross_fit=cross_fit,
    )
    cfg = with_budget(cfg, budget)
    results = run_plan(
        dataset,
        output,
        cfg,
        affordance_runs=affordance_runs,
        splits=splits,
        say=con.print,
        bar=progress_bar,
    )
    print_policy_table(results, con)
    con.print(f"wrote {output}/policy_results.json, {output}/policy_leaderboard.csv")
    con.print(f"took {time.perf_counter() - t0:.0f} s with --jobs {jobs} (budget {budget})")


def _pct(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{100 * v:.1f}"


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    groups["train"].command("location")(train_location_cmd)
    groups["train"].command("dqn")(train_dqn_cmd)
    app.command("transitions")(transitions_cmd)
    app.command("eval-policy")(eval_policy_cmd)
    app.command("plan")(plan_cmd)
