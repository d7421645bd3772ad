"""Every trainable affordance model, by name: a literal dict ``name -> (class, config)``.

``vt train NAME``, ``vt zoo``, checkpoints and the leaderboard all use these names. A variant is
a new entry, never a flag that switches code inside a model.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

import torch

from vtdata.errors import VtError
from vtmodels.nets.agn import AGN, AGNConfig
from vtmodels.nets.baseline import Baseline, BaselineConfig

ModelConfig = AGNConfig | BaselineConfig
AffordanceModel = AGN | Baseline  # both: .config, .affordances, forward(batch), loss(batch)

# The registered support pathway of the default AGNs (vtmodels.nets.mass_belief): push maps drawn
# from the moment arms about the mass estimate alone, the grasp's rule about its closing axis.
REGISTERED: dict[str, Any] = dict(
    support_pathway="registered", push_head="geometry", push_inputs="mass", grasp_rule="axis"
)

MODELS: dict[str, tuple[type[AffordanceModel], ModelConfig]] = {
    "baseline": (Baseline, BaselineConfig()),
    "agn": (AGN, AGNConfig(modality="ft", **REGISTERED)),
    "agn-t": (AGN, AGNConfig(modality="ft+tactile", **REGISTERED)),
    "agn-peb": (AGN, AGNConfig(modality="ft")),
    "agn-t-peb": (AGN, AGNConfig(modality="ft+tactile")),
    "agn-tactile": (AGN, AGNConfig(modality="tactile")),
    "agn-vision": (AGN, AGNConfig(modality="none")),
    "agn-t-k5": (
        AGN,
        AGNConfig(modality="ft+tactile", query_pathway="spatial", upsample_kernel=5),
    ),
    "agn-t-interp": (AGN, AGNConfig(modality="ft+tactile", channel_reduction="interpolate")),
    "agn-t-onemap": (AGN, AGNConfig(modality="ft+tactile", affordance_heads=False)),
    "agn-t-keypoints": (
        AGN,
        AGNConfig(modality="ft+tactile", keypoints=4, keypoint_lines=8, keypoint_anchor=1.0),
    ),
    "baseline-spatial": (Baseline, BaselineConfig(query_pathway="spatial")),
    "agn-spatial": (AGN, AGNConfig(modality="ft", query_pathway="spatial")),
    "agn-t-spatial": (AGN, AGNConfig(modality="ft+tactile", query_pathway="spatial")),
    "baseline-tiled": (Baseline, BaselineConfig(query_pathway="tiled")),
    "agn-tiled": (AGN, AGNConfig(modality="ft", query_pathway="tiled", affordance_heads=False)),
    "agn-t-tiled": (
        AGN,
        AGNConfig(modality="ft+tactile", query_pathway="tiled", affordance_heads=False),
    ),
}


def model_entry(name: str) -> tuple[type[AffordanceModel], ModelConfig]:
    """The registered (class, default config) of ``name``; an unknown name raises VtError."""
    try:
        return MODELS[name]
    except KeyError:
        raise VtError(f"unknown model {name!r}; known models: {', '.join(MODELS)}") from None


def build_model(name: str, *, seed: int = 0, **overrides: Any) -> AffordanceModel:
    """Build ``name`` with its registered config, fields replaced by ``overrides``; weights are
    initialised from ``torch.Generator().manual_seed(seed)``."""
    cls, config = model_entry(name)
    config = replace_config(config, overrides)
    return cls(config, generator=torch.Generator().manual_seed(seed))  # type: ignore[arg-type]


def build_tiny(name: str, *, seed: int = 0, **overrides: Any) -> AffordanceModel:
    """``name`` at its ``tiny()`` size (a handful of channels) for tests."""
    cls, config = model_entry(name)
    config = replace_config(config.tiny(), overrides)
    return cls(config, generator=torch.Generator().manual_seed(seed))  # type: ignore[arg-type]


def replace_config(config: ModelConfig, overrides: dict[str, Any]) -> ModelConfig:
    """``dataclasses.replace`` with a VtError naming the fields on an unknown key."""
    names = {f.name for f in dataclasses.fields(config)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise VtError(
            f"{type(config).__name__} has no field {', '.join(unknown)}; fields: "
            f"{', '.join(sorted(names))}"
        )
    return dataclasses.replace(config, **overrides)


def config_to_dict(config: ModelConfig) -> dict[str, Any]:
    """The config as plain JSON values (tuples become lists)."""
    return {
        k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(config).items()
    }


def config_from_dict(name: str, values: dict[str, Any]) -> ModelConfig:
    """The config of registered model ``name`` from JSON/TOML values; an unknown key, a missing
    model or a value of the wrong type raises VtError."""
    _, default = model_entry(name)
    hints = typing.get_type_hints(type(default))
    fixed: dict[str, Any] = {}
    for key, value in values.items():
        hint = hints.get(key)
        if hint is not None and typing.get_origin(hint) is tuple and isinstance(value, list):
            value = tuple(value)
        fixed[key] = value
    try:
        return replace_config(default, fixed)
    except TypeError as e:
        raise VtError(f"config of model {name!r}: {e}") from None


def canonical_name(name: str, config: ModelConfig) -> str:
    """The registry name whose entry is exactly (class of ``name``, ``config``), at full or tiny
    size, else ``name``: ``agn``'s config with ``modality="ft+tactile"`` is ``agn-t``."""
    cls, _ = model_entry(name)
    for other, (other_cls, other_config) in MODELS.items():
        if other_cls is cls and config in (other_config, other_config.tiny()):
            return other
    return name
