"""The simulator's oracle: the success probability of a tried action, averaged over its noise.

For a sample tried at ``point`` with ``angle`` on configuration ``c`` at ``pose``, the oracle
re-tries the same action ``n_draws`` times with fresh per-trial draws of everything the
simulator leaves to chance (friction, grip force or vacuum; DESIGN 5) and returns, for each
affordance, the share of tries whose outcome counts as its success. It knows what no model is
shown (the configuration, the pose, the physics), so its AUROC against the recorded outcomes is
the ceiling any affordance model can reach on the same episodes.
"""

from __future__ import annotations

import numpy as np

from vtdata import schema as S
from vtdata.errors import VtError
from vtdata.sim.simulator import N_UNIFORM, Simulator, TrialNoise
from vtdata.store import Dataset

N_DRAWS = 64


def success_probability(
    sim: Simulator,
    ds: Dataset,
    index: np.ndarray,
    *,
    n_draws: int = N_DRAWS,
    seed: int = 0,
) -> np.ndarray:
    """Oracle success probability of every affordance for the samples at ``index``, float64
    ``[n, 4]`` in :data:`schema.AFFORDANCES` order (NaN where the affordance does not apply to
    the sample's action). Deterministic in ``seed``."""
    index = np.asarray(index, dtype=np.int64).reshape(-1)
    out = np.full((index.size, len(S.AFFORDANCES)), np.nan)
    if index.size == 0:
        return out
    if ds.pose is None or not np.isfinite(ds.pose[index]).all():
        raise VtError(
            f"dataset {ds.name!r}: the oracle needs every sample's pose (/samples/pose is NaN)"
        )
    rng = np.random.default_rng(seed)
    config = ds.config[index].astype(np.int64)
    action = ds.action[index].astype(np.int64)
    for c in np.unique(config):
        for a in np.unique(action[config == c]):
            rows = np.flatnonzero((config == c) & (action == a))
            at = index[rows]
            reps = np.repeat(np.arange(rows.size), n_draws)
            noise = TrialNoise.noise_free(rng.random((reps.size, N_UNIFORM)))
            batch = sim.try_batch(
                int(c),
                int(a),
                ds.pose[at][reps].astype(np.float64),
                ds.point[at][reps].astype(np.float64),
                ds.angle[at][reps].astype(np.float64),
                noise,
            )
            outcome = batch.outcome.reshape(rows.size, n_draws)
            for j, name in enumerate(S.AFFORDANCES):
                act, success = S.AFFORDANCE_RULES[name]
                if act == a:
                    out[rows, j] = (outcome == success).mean(axis=1)
    return out
