"""The model zoo: one named recipe per registered model, with what a user needs to start from it.

A recipe says what the model is (description), how it is configured (its registered default
config), where it comes from (paper reference and section), how to train it (the ``vt`` commands),
what the paper reported for it, and what the best local runs measured.

One source of truth for each part:

* **names and configs** come from the registries: :data:`vtmodels.registry.MODELS` (the
  affordance models), :data:`vtmodels.rl.location.MODEL_NAME` with :class:`LocationConfig`, and one
  offline DQN per state of :data:`vtmodels.rl.explore_env.STATES` (``dqn-t``, ``dqn-agn``,
  ``dqn-agn-t``: T+RL, AGN+RL, AGN-T+RL) with the :class:`DQNConfig` that state implies. A model
  without a registry entry is never listed; :func:`unlisted_models` names registered models that
  lack a recipe (a test keeps it empty);
* **descriptions** of the affordance models are :data:`vtmodels.registry.DESCRIPTIONS`;
* **training recipes** of the affordance models are :data:`vtmodels.recipes.RECIPES`: each entry
  names the one ``vt train`` uses by default (``training_recipe``) and says in its ``train``
  line what it is and how to get the paper's;
* **the paper's figures** are :func:`vtmodels.leaderboard.reported_rows` (AUROC, Tables I-III)
  and the Table IV success rates of :mod:`vtmodels.rl.policy_eval`, matched on the recipe's names
  in those rows (:func:`board_names`: ``dqn-agn-t`` is the paper's AGN-T+RL, ``agn-t+rl``);
* **local results** are the results files written by :mod:`vtmodels.results` under a folder,
  folded over folds by :func:`vtmodels.leaderboard.rows_from_results`, and the
  ``policy_results.json`` files of ``vt eval-policy``; the best run per (dataset, setting,
  affordance, k, metric) is the one with the highest mean.

The paper is Liang, Fang, Acar, Toh, Sun, Xu and Wu, "Visuo-Tactile Manipulation Planning Using
Reinforcement Learning with Affordance Representation"; its comparison model is Veres et al.,
"Incorporating Object Intrinsic Features Within Deep Grasp Affordance Prediction", RA-L 2020.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from vtdata.errors import VtError
from vtmodels import leaderboard
from vtmodels.catalogue import DESCRIPTIONS
from vtmodels.recipes import DEFAULT_RECIPE, RECIPES
from vtmodels.registry import MODELS, config_to_dict
from vtmodels.results import VtResultsError, find_results, load_result
from vtmodels.rl import explore_env, policy_eval
from vtmodels.rl.dqn import DQNConfig
from vtmodels.rl.location import MODEL_NAME as LOCATION_MODEL
from vtmodels.rl.location import LocationConfig

PAPER = (
    'Liang, Fang, Acar, Toh, Sun, Xu, Wu: "Visuo-Tactile Manipulation Planning Using '
    'Reinforcement Learning with Affordance Representation"'
)
VERES_2020 = (
    'Veres et al.: "Incorporating Object Intrinsic Features Within Deep Grasp Affordance '
    'Prediction", IEEE RA-L 2020'
)
DQN_PREFIX = "dqn-"
KIND_AFFORDANCE = "affordance"
KIND_LOCATION = "location"
KIND_POLICY = "policy"

# The columns of the reported and local tables, in display order.
REPORTED_COLUMNS = ("dataset", "setting", "affordance", "k", "metric", "display", "reference")
LOCAL_COLUMNS = (
    "dataset",
    "setting",
    "affordance",
    "k",
    "metric",
    "display",
    "mean",
    "n_folds",
    "n_folds_split",
    "epochs",
    "budget",
    "seed",
    "git_commit",
    "timestamp_utc",
)
_GROUP = ("dataset", "setting", "affordance", "k", "metric")
POLICY_RESULTS_FILE = "policy_results.json"  # what vt eval-policy writes (vtmodels.rl.policy_eval)


@dataclass(frozen=True)
class RecipeNotes:
    """What the registries cannot say about a model: its place in the paper and its commands."""

    paper_name: str  # what the paper calls it ("" when the paper does not have it)
    section: str  # paper section(s), e.g. "III-A, IV-B (Tables II-III)"
    reference: str  # the publication the model comes from
    train: str  # the vt commands that train it (DATA.h5, RUN/ are placeholders)
    description: str = ""  # for models outside vtmodels.registry (its DESCRIPTIONS otherwise)


_TRAIN_AGN = "vt train {name} DATA.h5 --fold F --setting seen|unseen -o RUN/"
_RECIPE_NOTE = (
    f" (training recipe {DEFAULT_RECIPE}: {RECIPES[DEFAULT_RECIPE].description}; --recipe paper:"
    f" {RECIPES['paper'].description})"
)
_TRAIN_DQN = "vt transitions DATA.h5 --state {state}{model} -o T.h5 && vt train dqn T.h5 -o RUN/"

# Keyed by recipe name; every registered model needs an entry (see unlisted_models).
NOTES: dict[str, RecipeNotes] = {
    "baseline": RecipeNotes(
        "baseline",
        "IV-A, IV-B (Tables I-II)",
        VERES_2020 + ", as reconstructed in vtmodels.baseline",
        _TRAIN_AGN.format(name="baseline") + " --affordance grasp",
    ),
    "agn": RecipeNotes(
        "AGN",
        "III-A, IV-B (Tables I-III)",
        PAPER,
        _TRAIN_AGN.format(name="agn"),
    ),
    "agn-t": RecipeNotes(
        "AGN-T",
        "III-A, IV-B (Tables II-III)",
        PAPER,
        _TRAIN_AGN.format(name="agn-t"),
    ),
    "agn-tactile": RecipeNotes(
        "AGN, tactile only",
        "IV-B (text)",
        PAPER,
        _TRAIN_AGN.format(name="agn-tactile"),
    ),
    "agn-vision": RecipeNotes(
        "",
        "III-A (ablation)",
        PAPER,
        _TRAIN_AGN.format(name="agn-vision"),
    ),
    "agn-t-k5": RecipeNotes(
        "",
        "III-A (USB variant)",
        PAPER,
        _TRAIN_AGN.format(name="agn-t-k5"),
    ),
    "agn-t-interp": RecipeNotes(
        "",
        "III-A (USB variant)",
        PAPER,
        _TRAIN_AGN.format(name="agn-t-interp"),
    ),
    "baseline-tiled": RecipeNotes(
        "",
        "III-A (literal query pathway, ablation)",
        VERES_2020 + ", as reconstructed in vtmodels.baseline",
        _TRAIN_AGN.format(name="baseline-tiled") + " --affordance grasp",
    ),
    "agn-tiled": RecipeNotes(
        "",
        "III-A (literal query pathway, ablation)",
        PAPER,
        _TRAIN_AGN.format(name="agn-tiled"),
    ),
    "agn-t-tiled": RecipeNotes(
        "",
        "III-A (literal query pathway, ablation)",
        PAPER,
        _TRAIN_AGN.format(name="agn-t-tiled"),
    ),
    LOCATION_MODEL: RecipeNotes(
        "location classifier",
        "III",
        PAPER + "; AlexNet: Krizhevsky, Sutskever, Hinton, NeurIPS 2012",
        "vt train location DATA.h5 -o RUN/",
        description="AlexNet (torchvision, untrained weights) labelling image positions by "
        "object region: the policy's location map",
    ),
    DQN_PREFIX + "t": RecipeNotes(
        "T+RL",
        "III-B, IV-C (Table IV)",
        PAPER,
        _TRAIN_DQN.format(state="t", model=""),
        description="Offline DQN: location map + tactile differences, no affordance map",
    ),
    DQN_PREFIX + "agn": RecipeNotes(
        "AGN+RL",
        "III-B, IV-C (Table IV)",
        PAPER,
        _TRAIN_DQN.format(state="agn", model=" --affordance-model AGN_RUN/"),
        description="Offline DQN: AGN affordance map + location map + F/T",
    ),
    DQN_PREFIX + "agn-t": RecipeNotes(
        "AGN-T+RL",
        "III-B, IV-C (Table IV)",
        PAPER,
        _TRAIN_DQN.format(state="agn-t", model=" --affordance-model AGN_T_RUN/"),
        description="Offline DQN: AGN-T map + location map + tactile differences (the paper's "
        "full framework)",
    ),
}


@dataclass(frozen=True)
class Recipe:
    """One zoo entry. ``config`` is the registered default config as JSON values."""

    name: str
    kind: str
    description: str
    paper_name: str
    section: str
    reference: str
    train: str
    config: dict[str, Any]
    training_recipe: str = ""  # vtmodels.recipes.RECIPES name vt train uses ("" for other kinds)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "description": self.description,
            "paper_name": self.paper_name,
            "section": self.section,
            "reference": self.reference,
            "train": self.train,
            "config": self.config,
            "training_recipe": self.training_recipe,
        }


def dqn_config(state: str) -> DQNConfig:
    """The DQN config that state ``state`` (``t``, ``agn``, ``agn-t``) implies: an affordance map
    except for ``t``, and the state's touch vector length."""
    return DQNConfig(has_affordance_map=state != "t", touch_dim=explore_env.TOUCH_DIMS[state])


def registered_configs() -> dict[str, tuple[str, dict[str, Any]]]:
    """Every registered model name -> (kind, default config as JSON values), registry order:
    the affordance models, the location classifier, the DQN per state."""
    out: dict[str, tuple[str, dict[str, Any]]] = {
        name: (KIND_AFFORDANCE, config_to_dict(config)) for name, (_, config) in MODELS.items()
    }
    out[LOCATION_MODEL] = (KIND_LOCATION, LocationConfig().to_dict())
    for state in explore_env.STATES:
        out[DQN_PREFIX + state] = (KIND_POLICY, dqn_config(state).to_dict())
    return out


def unlisted_models() -> list[str]:
    """Registered models that have no recipe notes (each one is a gap in the zoo)."""
    return [name for name in registered_configs() if name not in NOTES]


def recipes() -> dict[str, Recipe]:
    """The zoo: one :class:`Recipe` per registered model that has notes, registry order."""
    out = {}
    for name, (kind, config) in registered_configs().items():
        notes = NOTES.get(name)
        if notes is None:
            continue
        affordance = kind == KIND_AFFORDANCE
        out[name] = Recipe(
            name=name,
            kind=kind,
            description=DESCRIPTIONS.get(name, notes.description),
            paper_name=notes.paper_name,
            section=notes.section,
            reference=notes.reference,
            train=notes.train + (_RECIPE_NOTE if affordance else ""),
            config=config,
            training_recipe=DEFAULT_RECIPE if affordance else "",
        )
    return out


def recipe(name: str) -> Recipe:
    """The recipe called ``name``; an unknown name raises VtError listing the known ones."""
    known = recipes()
    try:
        return known[name]
    except KeyError:
        raise VtError(f"no recipe {name!r} in the zoo; known: {', '.join(known)}") from None


def board_names(name: str) -> set[str]:
    """The names recipe ``name`` has in leaderboard rows: its own, and its framework name in the
    success-rate rows (:data:`vtmodels.rl.policy_eval.RUN_FOLDERS`: ``dqn-agn-t`` is
    ``agn-t+rl``)."""
    return {name} | {fw for fw, folder in policy_eval.RUN_FOLDERS.items() if folder == name}


def _table_of(reference: str) -> str:
    """``"<paper>, section IV-B, Table II"`` -> ``"Table II"``: the part a reader needs beside
    each figure (every paper row's reference ends with its table or text)."""
    return reference.rsplit(", ", 1)[-1] if reference else reference


def reported_figures(name: str) -> pd.DataFrame:
    """The paper's published rows for recipe ``name``: the AUROC rows of Tables I-III and the
    text (:func:`leaderboard.reported_rows`) and the success rates of Table IV
    (:func:`policy_eval.leaderboard_rows` with ``include_reported``), matched on
    :func:`board_names`. Columns :data:`REPORTED_COLUMNS`, ``reference`` naming the table;
    empty when the paper has none."""
    recipe(name)
    table_iv = policy_eval.leaderboard_rows({"metrics": []}, include_reported=True)
    rows = pd.concat([leaderboard.reported_rows(), table_iv], ignore_index=True)
    rows = rows[rows["model"].isin(board_names(name))][list(REPORTED_COLUMNS)]
    rows = rows.reset_index(drop=True)
    rows["reference"] = [_table_of(str(r)) for r in rows["reference"]]
    return rows


def _mean_key(v: Any) -> float:
    return -math.inf if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def best_rows(rows: pd.DataFrame) -> pd.DataFrame:
    """For each (dataset, setting, affordance, k, metric) of leaderboard ``rows``, the row with
    the highest mean (an undefined mean ranks last; the first row wins a tie), columns
    :data:`LOCAL_COLUMNS`."""
    rows = rows.reset_index(drop=True)
    best: dict[tuple[Any, ...], int] = {}
    for i in range(len(rows)):
        key = tuple(rows.at[i, c] for c in _GROUP)
        if key not in best or _mean_key(rows.at[i, "mean"]) > _mean_key(rows.at[best[key], "mean"]):
            best[key] = i
    kept = rows.loc[sorted(best.values())]
    return kept.reindex(columns=list(LOCAL_COLUMNS)).reset_index(drop=True)


def best_results(results: Iterable[Mapping[str, Any]], name: str) -> pd.DataFrame:
    """The best local rows of recipe ``name`` among loaded results dicts (:mod:`vtmodels.results`
    files): folded over folds (:func:`leaderboard.rows_from_results`, one row per run and key),
    then :func:`best_rows`."""
    mine = [r for r in results if r.get("model") in board_names(name)]
    if not mine:
        return pd.DataFrame(columns=list(LOCAL_COLUMNS))
    return best_rows(leaderboard.rows_from_results(mine))


def load_policy_rows(path: str | os.PathLike[str]) -> pd.DataFrame:
    """The success-rate leaderboard rows of one ``policy_results.json`` (``vt eval-policy``)."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
        for m in doc["metrics"]:
            for key in ("value", "std"):
                if m.get(key) is None:
                    m[key] = math.nan  # written as null, read back as NaN
        return policy_eval.leaderboard_rows(doc)
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise VtResultsError(f"{p}: not a readable policy results file ({e})") from None
    except (KeyError, TypeError, AttributeError) as e:
        raise VtResultsError(
            f"{p}: not a policy results file of vt eval-policy (missing or malformed {e})"
        ) from None


def local_results(name: str, results_dir: str | os.PathLike[str]) -> pd.DataFrame:
    """The best local results of recipe ``name`` under ``results_dir`` (recursively): the AUROC
    results files of :mod:`vtmodels.results` and the success rates of every
    ``policy_results.json``, best run per (dataset, setting, affordance, k, metric). A folder
    without results gives an empty frame; a missing folder or a malformed file raises
    :class:`vtmodels.results.VtResultsError`."""
    recipe(name)
    auroc = best_results([load_result(p) for p in find_results(results_dir)], name)
    policy = [load_policy_rows(p) for p in sorted(Path(results_dir).rglob(POLICY_RESULTS_FILE))]
    policy = [df[df["model"].isin(board_names(name))] for df in policy]
    policy = [df for df in policy if len(df)]
    if not policy:
        return auroc
    success = best_rows(pd.concat(policy, ignore_index=True))
    return pd.concat([auroc, success], ignore_index=True) if len(auroc) else success
