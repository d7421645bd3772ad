"""The whole model zoo ``vt zoo`` shows: the affordance recipes of :mod:`vtmodels.zoo` and the
motion-planning loop's, with the paper's success rates and the local policy results beside them.

* **names and configs**: the affordance models of :data:`vtmodels.registry.MODELS`, then
  :data:`vtmodels.rl.location.MODEL_NAME` with :class:`LocationConfig`, and one offline DQN per
  state of :data:`vtmodels.rl.explore_env.STATES` (``dqn-t``, ``dqn-agn``, ``dqn-agn-t``: T+RL,
  AGN+RL, AGN-T+RL) with the :class:`DQNConfig` that state implies. A model without a registry
  entry is never listed; :func:`unlisted_models` names registered models that lack a recipe (a
  test keeps it empty);
* **the paper's figures**: the AUROC rows of :func:`vtmodels.zoo.reported_figures` and the
  Table IV success rates of :mod:`vtmodels.rl.policy_eval`, matched on the recipe's names in
  those rows (:func:`board_names`: ``dqn-agn-t`` is the paper's AGN-T+RL, ``agn-t+rl``);
* **local results**: the AUROC results files (:func:`vtmodels.zoo.local_auroc`) and the
  ``policy_results.json`` files of ``vt eval-policy``; the best run per (dataset, setting,
  affordance, k, metric) is the one with the highest mean.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import pandas as pd

from vtmodels import zoo as affordance_zoo
from vtmodels.evaluation import leaderboard
from vtmodels.results import VtResultsError
from vtmodels.rl import explore_env, policy_eval
from vtmodels.rl.dqn import DQNConfig
from vtmodels.rl.location import MODEL_NAME as LOCATION_MODEL
from vtmodels.rl.location import LocationConfig
from vtmodels.zoo import PAPER, Recipe, RecipeNotes, best_rows, find_recipe, make_recipes

DQN_PREFIX = "dqn-"
KIND_LOCATION = "location"
KIND_POLICY = "policy"
POLICY_RESULTS_FILE = "policy_results.json"  # what vt eval-policy writes (vtmodels.rl.policy_eval)

_TRAIN_DQN = "vt transitions DATA.h5 --state {state}{model} -o T.h5 && vt train dqn T.h5 -o RUN/"

# Keyed by recipe name: the affordance models' notes, then the motion-planning loop's.
NOTES: dict[str, RecipeNotes] = {
    **affordance_zoo.NOTES,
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


def dqn_config(state: str) -> DQNConfig:
    """The DQN config that state ``state`` (``t``, ``agn``, ``agn-t``) implies: an affordance map
    except for ``t``, and the state's touch vector length."""
    return DQNConfig(has_affordance_map=state != "t", touch_dim=explore_env.TOUCH_DIMS[state])


def registered_configs() -> dict[str, tuple[str, dict[str, Any]]]:
    """Every registered model name -> (kind, default config as JSON values), registry order:
    the affordance models, the location classifier, the DQN per state."""
    out = affordance_zoo.registered_configs()
    out[LOCATION_MODEL] = (KIND_LOCATION, LocationConfig().to_dict())
    for state in explore_env.STATES:
        out[DQN_PREFIX + state] = (KIND_POLICY, dqn_config(state).to_dict())
    return out


def unlisted_models() -> list[str]:
    """Registered models that have no recipe notes (each one is a gap in the zoo)."""
    return [name for name in registered_configs() if name not in NOTES]


def recipes() -> dict[str, Recipe]:
    """The zoo: one :class:`Recipe` per registered model that has notes, registry order."""
    return make_recipes(registered_configs(), NOTES)


def recipe(name: str) -> Recipe:
    """The recipe called ``name``; an unknown name raises VtError listing the known ones."""
    return find_recipe(recipes(), name)


def board_names(name: str) -> set[str]:
    """The names recipe ``name`` has in leaderboard rows: its own, and its framework name in the
    success-rate rows (:data:`vtmodels.rl.policy_eval.RUN_FOLDERS`: ``dqn-agn-t`` is
    ``agn-t+rl``)."""
    return {name} | {fw for fw, folder in policy_eval.RUN_FOLDERS.items() if folder == name}


def reported_figures(name: str) -> pd.DataFrame:
    """The paper's published rows for recipe ``name``: the AUROC rows of Tables I-III and the
    text (:func:`leaderboard.reported_rows`) and the success rates of Table IV
    (:func:`policy_eval.leaderboard_rows` with ``include_reported``), matched on
    :func:`board_names`. Columns :data:`vtmodels.zoo.REPORTED_COLUMNS`, ``reference`` naming
    the table; empty when the paper has none."""
    recipe(name)
    table_iv = policy_eval.leaderboard_rows({"metrics": []}, include_reported=True)
    rows = pd.concat([leaderboard.reported_rows(), table_iv], ignore_index=True)
    return affordance_zoo.select_reported(rows, board_names(name))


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
    names = board_names(name)
    auroc = affordance_zoo.local_auroc(results_dir, names)
    policy = [load_policy_rows(p) for p in sorted(Path(results_dir).rglob(POLICY_RESULTS_FILE))]
    policy = [df[df["model"].isin(names)] for df in policy]
    policy = [df for df in policy if len(df)]
    if not policy:
        return auroc
    success = best_rows(pd.concat(policy, ignore_index=True))
    return pd.concat([auroc, success], ignore_index=True) if len(auroc) else success
