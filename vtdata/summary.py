"""What ``vt info`` reports about a dataset file: counts, success rates, sensors, checksum."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vtdata import schema as S
from vtdata.protocol import describe
from vtdata.store import affordance_labels, file_sha256, load_dataset, open_dataset


@dataclass(frozen=True)
class Summary:
    path: Path
    name: str
    source: str
    sha256: str
    n_samples: int
    image_size: tuple[int, int]
    per_object: list[dict[str, Any]]  # object, n_configs, n_grasp, n_push, grasp_success
    per_config: list[dict[str, Any]]  # config, object, n_grasp, n_push, grasp_success, outcomes
    per_action: dict[str, dict[str, int]]  # action -> outcome name -> count
    success_rate: dict[str, float]  # affordance -> share of its samples that succeed
    sensors: dict[str, str]  # sensor -> "present" | "partial" | "absent"
    angles: str  # how the actions were aimed (vtdata.protocol.describe)
    verdict: str


def _sensor_state(values: np.ndarray) -> str:
    if values.size == 0:
        return "absent"
    finite = np.isfinite(values.reshape(values.shape[0], -1)).all(axis=1)
    if finite.all():
        return "present"
    return "partial" if finite.any() else "absent"


def summarize(path: str | os.PathLike[str]) -> Summary:
    """Validate ``path`` and summarise it. Raises :class:`VtDataError` on an invalid file."""
    info = open_dataset(path)
    ds = load_dataset(path)
    labels = affordance_labels(ds.action, ds.outcome)
    obj = ds.sample_object
    per_action = {
        S.ACTIONS[a]: {
            name: int(((ds.action == a) & (ds.outcome == o)).sum())
            for o, name in enumerate(S.OUTCOMES[a])
        }
        for a in (S.ACTION_GRASP, S.ACTION_PUSH)
        if (ds.action == a).any()
    }
    success = {}
    for j, name in enumerate(S.AFFORDANCES):
        applicable = labels[:, j] >= 0
        if applicable.any():
            success[name] = float(labels[applicable, j].mean())

    def grasp_rate(sel: np.ndarray) -> float | None:
        g = sel & (ds.action == S.ACTION_GRASP)
        return float((ds.outcome[g] == 1).mean()) if g.any() else None

    per_object = []
    for o, oname in enumerate(ds.object_names):
        sel = obj == o
        per_object.append(
            {
                "object": oname,
                "n_configs": int((ds.config_object == o).sum()),
                "n_grasp": int((sel & (ds.action == S.ACTION_GRASP)).sum()),
                "n_push": int((sel & (ds.action == S.ACTION_PUSH)).sum()),
                "grasp_success": grasp_rate(sel),
            }
        )
    per_config = []
    for c, cname in enumerate(ds.config_names):
        sel = ds.config == c
        push = sel & (ds.action == S.ACTION_PUSH)
        per_config.append(
            {
                "config": cname,
                "object": ds.object_names[int(ds.config_object[c])],
                "n_grasp": int((sel & (ds.action == S.ACTION_GRASP)).sum()),
                "n_push": int(push.sum()),
                "grasp_success": grasp_rate(sel),
                "push_outcomes": {
                    name: int((ds.outcome[push] == o).sum())
                    for o, name in enumerate(S.PUSH_OUTCOMES)
                },
            }
        )
    sensors = {
        "image": "present",
        "ft": _sensor_state(ds.ft),
        "tactile": _sensor_state(ds.tactile),
        "mask": "present" if info.has_mask else "absent (disk of 5 px around the point)",
        "pose": _sensor_state(ds.pose),
    }
    return Summary(
        path=info.path,
        name=ds.name,
        source=ds.source,
        sha256=file_sha256(path),
        n_samples=ds.n_samples,
        image_size=info.image_size,
        per_object=per_object,
        per_config=per_config,
        per_action=per_action,
        success_rate=success,
        sensors=sensors,
        angles=describe(ds),
        verdict=f"valid (vt_format {S.FORMAT_VERSION}, every field checked)",
    )
