"""``bench/symmetry.py``'s taught oracle: the visible oracle averaged over the training part's
configurations of each sample's object, weighted by their sample counts, against the same
average formed by hand."""

from __future__ import annotations

import dataclasses

import numpy as np

from tests.bench_support import load_bench
from vtdata.sim.simulate import simulate
from vtdata.sim.simulator import Simulator


def test_taught_oracle_weights_the_training_configurations_by_their_counts() -> None:
    sym = load_bench("symmetry")
    ds = simulate("sim-vtgp", seed=0, scale=0.05)
    sim = Simulator.from_dataset(ds)
    obj = ds.config_object[ds.config]
    o = int(obj[0])
    c1, c2 = np.flatnonzero(ds.config_object == o)[:2]
    other = int(next(x for x in np.unique(obj) if x != o))
    train = np.concatenate(
        [np.flatnonzero(ds.config == c1)[:3], np.flatnonzero(ds.config == c2)[:1]]
    )
    query = np.array([np.flatnonzero(obj == o)[0], np.flatnonzero(obj == other)[0]])
    got = sym.taught_oracle(sim, ds, query, train)

    def as_config(c: int) -> np.ndarray:
        config = ds.config.copy()
        config[query[:1]] = c
        return sym.visible_oracle(sim, dataclasses.replace(ds, config=config), query[:1])[0]

    want = (3 * as_config(int(c1)) + 1 * as_config(int(c2))) / 4
    np.testing.assert_allclose(got[0], want, rtol=1e-12)
    assert np.isnan(got[1]).all()  # no training configuration of that object
    assert not np.allclose(as_config(int(c1)), as_config(int(c2)))  # the weights matter
