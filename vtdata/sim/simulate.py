"""The dataset generator: ``simulate(profile, seed, scale)`` -> a :class:`vtdata.store.Dataset`.

Layout: configuration-major; within a configuration its grasps, then its pushes. Counts at
scale 1 are the profile's ``n_grasp`` / ``n_push`` spread evenly over the configurations
(the first ones take the remainder); ``scale`` multiplies them, keeping every configuration
with at least ``MIN_PER_CONFIG_ACTION`` samples per action (k = 5 supports plus the query).

Randomness: trial ``i`` has three streams, ``SeedSequence(seed, spawn_key=(i, j))`` (what
``SeedSequence(seed).spawn(n)[i].spawn(3)[j]`` gives): j = 0 the explorer (pose, point,
angle), j = 1 the physics (:class:`~vtdata.sim.simulator.TrialNoise`), j = 2 the camera's
noise. None depends on the configuration, so the same object at the same pose looks the same
whatever its hidden weights. Poses, points and angles are rounded to float32 (what the file
stores) before the physics and the render, so a file's samples can be re-tried exactly.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vtdata import schema as S
from vtdata.errors import VtError
from vtdata.protocol import EXPLORER_KEY, explorer_provenance
from vtdata.sim.profiles import Profile, get_profile, profile_to_dict
from vtdata.sim.simulator import Simulator, TrialNoise
from vtdata.store import Dataset

MIN_PER_CONFIG_ACTION = 6  # k + 1 with k = 5 supports
STREAM_EXPLORE, STREAM_PHYSICS, STREAM_RENDER = 0, 1, 2
_PROGRESS_EVERY = 64


def trial_rng(seed: int, trial: int, stream: int) -> np.random.Generator:
    """Generator of stream ``stream`` (0 explore, 1 physics, 2 render) of trial ``trial``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(trial, stream)))


def per_config_counts(total: int, n_configs: int, scale: float) -> np.ndarray:
    """Samples of one action per configuration, int64 [C]: round(total x scale) spread evenly,
    at least ``MIN_PER_CONFIG_ACTION`` each (0 everywhere when ``total`` is 0)."""
    if total <= 0:
        return np.zeros(n_configs, dtype=np.int64)
    n = round(total * scale)
    counts = np.full(n_configs, n // n_configs, dtype=np.int64)
    counts[: n % n_configs] += 1
    return np.maximum(counts, MIN_PER_CONFIG_ACTION)


def trial_layout(profile: Profile, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """(config int16 [N], action int8 [N]) of every trial, configuration-major."""
    c = len(profile.configs)
    n_g = per_config_counts(profile.n_grasp, c, scale)
    n_p = per_config_counts(profile.n_push, c, scale)
    config, action = [], []
    for i in range(c):
        config += [i] * int(n_g[i] + n_p[i])
        action += [S.ACTION_GRASP] * int(n_g[i]) + [S.ACTION_PUSH] * int(n_p[i])
    return np.array(config, dtype=np.int16), np.array(action, dtype=np.int8)


def simulate(
    profile: str | Profile,
    seed: int = 0,
    scale: float = 1.0,
    progress: Callable[[int, int], None] | None = None,
) -> Dataset:
    """Generate a built-in dataset (``"sim-ycbusr"`` or ``"sim-vtgp"``, or a modified
    :class:`Profile`); deterministic in ``seed``. ``progress(done, total)`` is called as trials
    are generated and tried."""
    prof = get_profile(profile) if isinstance(profile, str) else profile
    if not scale > 0:
        raise VtError(f"scale must be > 0, got {scale}")
    sim = Simulator(prof)
    config, action = trial_layout(prof, scale)
    n = int(config.shape[0])
    size = prof.camera.image_size
    image = np.empty((n, size, size, 3), dtype=np.uint8)
    pose = np.empty((n, 3), dtype=np.float32)
    point = np.empty((n, 2), dtype=np.float32)
    angle = np.empty(n, dtype=np.float32)
    noises: list[TrialNoise] = []
    total = 2 * n  # exploring + rendering, then the physics
    for i in range(n):
        obj = sim.object_names[sim.config_object[int(config[i])]]
        explore = trial_rng(seed, i, STREAM_EXPLORE)
        pz = sim.sample_pose(explore, obj).astype(np.float32)
        pt, ang = sim.sample_exploration(obj, pz.astype(np.float64), int(action[i]), explore)
        pose[i] = pz
        point[i] = pt
        angle[i] = ang
        noises.append(TrialNoise.draw(trial_rng(seed, i, STREAM_PHYSICS)))
        image[i] = sim.render(obj, pz.astype(np.float64), trial_rng(seed, i, STREAM_RENDER))
        if progress is not None and (i + 1) % _PROGRESS_EVERY == 0:
            progress(i + 1, total)
    noise = TrialNoise.concat(noises) if noises else TrialNoise.zeros(0)
    outcome = np.empty(n, dtype=np.int8)
    ft = np.empty((n, 6), dtype=np.float32)
    tactile = np.empty((n, S.N_TACTILE_FRAMES, S.TACTILE_DIM), dtype=np.float32)
    done = n
    for c in range(len(prof.configs)):
        for a in sim.actions:
            idx = np.flatnonzero((config == c) & (action == a))
            if idx.size == 0:
                continue
            batch = sim.try_batch(
                c,
                a,
                pose[idx].astype(np.float64),
                point[idx].astype(np.float64),
                angle[idx].astype(np.float64),
                noise.take(idx),
            )
            outcome[idx] = batch.outcome
            ft[idx] = batch.ft
            tactile[idx] = batch.tactile
            done += idx.size
            if progress is not None:
                progress(done, total)
    if progress is not None:
        progress(total, total)
    counts = {
        "n_samples": n,
        "n_grasp": int((action == S.ACTION_GRASP).sum()),
        "n_push": int((action == S.ACTION_PUSH).sum()),
    }
    provenance = {
        "generator": "vtdata.sim.simulate",
        "profile": prof.name,
        "seed": int(seed),
        "scale": float(scale),
        "counts": counts,
        "streams": "trial i, stream j: numpy SeedSequence(seed, spawn_key=(i, j)); "
        "j = 0 explorer, 1 physics, 2 camera noise",
        "parameters": profile_to_dict(prof),
        EXPLORER_KEY: explorer_provenance(sim.closing_axis_rad, prof.push is not None),
    }
    return Dataset(
        name=prof.name,
        source="sim",
        object_names=list(sim.object_names),
        config_object=np.array(sim.config_object, dtype=np.int16),
        config_names=list(sim.config_names),
        config_com=sim.config_com(),
        image=image,
        config=config,
        action=action,
        point=point,
        angle=angle,
        outcome=outcome,
        ft=ft,
        tactile=tactile,
        pose=pose,
        mask=None,
        object_cells=sim.object_cells(),
        provenance=provenance,
    )
