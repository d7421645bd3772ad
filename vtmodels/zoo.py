"""The affordance model zoo: one named recipe per registered affordance model, with what a user
needs to start from it. The motion-planning loop's recipes (location classifier, offline DQN)
and its success rates join these in :mod:`vtmodels.rl.zoo`, the zoo ``vt zoo`` shows.

A recipe says what the model is (description), how it is configured (its registered default
config), where it comes from (paper reference and section), how to train it (the ``vt`` commands),
what the paper reported for it, and what the best local runs measured.

One source of truth for each part:

* **names and configs** come from the registry :data:`vtmodels.registry.MODELS`. A model
  without a registry entry is never listed; :func:`unlisted_models` names registered models that
  lack a recipe (a test keeps it empty);
* **descriptions** of the affordance models are :data:`vtmodels.registry.DESCRIPTIONS`;
* **training recipes** of the affordance models are :data:`vtmodels.training.recipes.RECIPES`: each
  entry names the one ``vt train`` uses by default (``training_recipe``) and says in its ``train``
  line what it is and how to get the paper's;
* **the paper's figures** are :func:`vtmodels.evaluation.leaderboard.reported_rows` (AUROC, Tables
  I-III), matched on the recipe's name;
* **local results** are the results files written by :mod:`vtmodels.results` under a folder,
  folded over folds by :func:`vtmodels.evaluation.leaderboard.rows_from_results`; the best run per
  (dataset, setting, affordance, k, metric) is the one with the highest mean.

The paper is Liang, Fang, Acar, Toh, Sun, Xu and Wu, "Visuo-Tactile Manipulation Planning Using
Reinforcement Learning with Affordance Representation"; its comparison model is Veres et al.,
"Incorporating Object Intrinsic Features Within Deep Grasp Affordance Prediction", RA-L 2020.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import pandas as pd

from vtdata.errors import VtError
from vtmodels.catalogue import DESCRIPTIONS
from vtmodels.evaluation import leaderboard
from vtmodels.registry import MODELS, config_to_dict
from vtmodels.results import find_results, load_result
from vtmodels.training.recipes import DEFAULT_RECIPE, RECIPES

PAPER = (
    'Liang, Fang, Acar, Toh, Sun, Xu, Wu: "Visuo-Tactile Manipulation Planning Using '
    'Reinforcement Learning with Affordance Representation"'
)
VERES_2020 = (
    'Veres et al.: "Incorporating Object Intrinsic Features Within Deep Grasp Affordance '
    'Prediction", IEEE RA-L 2020'
)
KIND_AFFORDANCE = "affordance"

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

# Keyed by recipe name; every registered model needs an entry (see unlisted_models).
NOTES: dict[str, RecipeNotes] = {
    "baseline": RecipeNotes(
        "baseline",
        "IV-A, IV-B (Tables I-II)",
        VERES_2020 + ", as reconstructed in vtmodels.nets.baseline",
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
    "agn-peb": RecipeNotes(
        "",
        "III-A (the literal Previous Explorations Block alone, ablation)",
        PAPER,
        _TRAIN_AGN.format(name="agn-peb"),
    ),
    "agn-t-peb": RecipeNotes(
        "",
        "III-A (the literal Previous Explorations Block alone, ablation)",
        PAPER,
        _TRAIN_AGN.format(name="agn-t-peb"),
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
    "agn-t-onemap": RecipeNotes(
        "",
        "III-A (one map for every affordance, ablation)",
        PAPER,
        _TRAIN_AGN.format(name="agn-t-onemap"),
    ),
    "agn-t-keypoints": RecipeNotes(
        "",
        "III-A (learned keypoints and lines through them in the dense head, variant)",
        PAPER,
        _TRAIN_AGN.format(name="agn-t-keypoints"),
    ),
    "baseline-spatial": RecipeNotes(
        "",
        "III-A (11x11 query map and up-sampling block, ablation)",
        VERES_2020 + ", as reconstructed in vtmodels.nets.baseline",
        _TRAIN_AGN.format(name="baseline-spatial") + " --affordance grasp",
    ),
    "agn-spatial": RecipeNotes(
        "",
        "III-A (11x11 query map and up-sampling block, ablation)",
        PAPER,
        _TRAIN_AGN.format(name="agn-spatial"),
    ),
    "agn-t-spatial": RecipeNotes(
        "",
        "III-A (11x11 query map and up-sampling block, ablation)",
        PAPER,
        _TRAIN_AGN.format(name="agn-t-spatial"),
    ),
    "baseline-tiled": RecipeNotes(
        "",
        "III-A (literal query pathway, ablation)",
        VERES_2020 + ", as reconstructed in vtmodels.nets.baseline",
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
    # The vtmodels.training.recipes.RECIPES name vt train uses ("" for other kinds).
    training_recipe: str = ""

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


def registered_configs() -> dict[str, tuple[str, dict[str, Any]]]:
    """Every registered affordance model name -> (kind, default config as JSON values), registry
    order."""
    return {name: (KIND_AFFORDANCE, config_to_dict(config)) for name, (_, config) in MODELS.items()}


def unlisted_models() -> list[str]:
    """Registered models that have no recipe notes (each one is a gap in the zoo)."""
    return [name for name in registered_configs() if name not in NOTES]


def make_recipes(
    configs: Mapping[str, tuple[str, dict[str, Any]]], notes: Mapping[str, RecipeNotes]
) -> dict[str, Recipe]:
    """One :class:`Recipe` per entry of ``configs`` (name -> (kind, config)) that has ``notes``,
    in the order of ``configs``."""
    out = {}
    for name, (kind, config) in configs.items():
        note = notes.get(name)
        if note is None:
            continue
        affordance = kind == KIND_AFFORDANCE
        out[name] = Recipe(
            name=name,
            kind=kind,
            description=DESCRIPTIONS.get(name, note.description),
            paper_name=note.paper_name,
            section=note.section,
            reference=note.reference,
            train=note.train + (_RECIPE_NOTE if affordance else ""),
            config=config,
            training_recipe=DEFAULT_RECIPE if affordance else "",
        )
    return out


def recipes() -> dict[str, Recipe]:
    """The affordance zoo: one :class:`Recipe` per registered model that has notes, registry
    order."""
    return make_recipes(registered_configs(), NOTES)


def find_recipe(known: Mapping[str, Recipe], name: str) -> Recipe:
    """The recipe called ``name`` among ``known``; an unknown name raises VtError listing them."""
    try:
        return known[name]
    except KeyError:
        raise VtError(f"no recipe {name!r} in the zoo; known: {', '.join(known)}") from None


def recipe(name: str) -> Recipe:
    """The recipe called ``name``; an unknown name raises VtError listing the known ones."""
    return find_recipe(recipes(), name)


def _table_of(reference: str) -> str:
    """``"<paper>, section IV-B, Table II"`` -> ``"Table II"``: the part a reader needs beside
    each figure (every paper row's reference ends with its table or text)."""
    return reference.rsplit(", ", 1)[-1] if reference else reference


def select_reported(rows: pd.DataFrame, names: set[str]) -> pd.DataFrame:
    """The rows of published figures ``rows`` whose model is one of ``names``, columns
    :data:`REPORTED_COLUMNS`, ``reference`` cut to the table it names."""
    rows = rows[rows["model"].isin(names)][list(REPORTED_COLUMNS)]
    rows = rows.reset_index(drop=True)
    rows["reference"] = [_table_of(str(r)) for r in rows["reference"]]
    return rows


def reported_figures(name: str) -> pd.DataFrame:
    """The paper's published AUROC rows for recipe ``name``: Tables I-III and the text
    (:func:`leaderboard.reported_rows`). Columns :data:`REPORTED_COLUMNS`, ``reference`` naming
    the table; empty when the paper has none."""
    recipe(name)
    return select_reported(leaderboard.reported_rows(), {name})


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


def best_results(results: Iterable[Mapping[str, Any]], names: set[str]) -> pd.DataFrame:
    """The best local rows of the models ``names`` among loaded results dicts
    (:mod:`vtmodels.results` files): folded over folds (:func:`leaderboard.rows_from_results`,
    one row per run and key), then :func:`best_rows`."""
    mine = [r for r in results if r.get("model") in names]
    if not mine:
        return pd.DataFrame(columns=list(LOCAL_COLUMNS))
    return best_rows(leaderboard.rows_from_results(mine))


def local_auroc(results_dir: str | os.PathLike[str], names: set[str]) -> pd.DataFrame:
    """:func:`best_results` of the models ``names`` over every results file under
    ``results_dir`` (recursively); a missing folder or a malformed file raises
    :class:`vtmodels.results.VtResultsError`."""
    return best_results([load_result(p) for p in find_results(results_dir)], names)


def local_results(name: str, results_dir: str | os.PathLike[str]) -> pd.DataFrame:
    """The best local AUROC results of recipe ``name`` under ``results_dir`` (recursively): the
    results files of :mod:`vtmodels.results`, best run per (dataset, setting, affordance, k,
    metric). A folder without results gives an empty frame; a missing folder or a malformed
    file raises :class:`vtmodels.results.VtResultsError`."""
    recipe(name)
    return local_auroc(results_dir, {name})
