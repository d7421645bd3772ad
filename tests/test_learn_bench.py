"""``bench/learn.py --within``: the test part is a fifth of every configuration's samples, the
training part the rest, and ``--objects`` keeps only those objects' samples."""

from __future__ import annotations

import numpy as np
import pytest

from tests.bench_support import load_bench
from vtdata.sim.simulate import simulate


def test_within_holds_out_a_fifth_of_every_configuration() -> None:
    learn = load_bench("learn")
    ds = simulate("sim-vtgp", seed=0, scale=0.05)
    train, test = learn.within_configurations(ds, None, 123)
    assert np.intersect1d(train, test).size == 0
    np.testing.assert_array_equal(np.union1d(train, test), np.arange(ds.n_samples))
    for c in np.unique(ds.config):
        n = int((ds.config == c).sum())
        assert int((ds.config[test] == c).sum()) == n // 5
        assert int((ds.config[train] == c).sum()) == n - n // 5
    again = learn.within_configurations(ds, None, 123)
    np.testing.assert_array_equal(again[1], test)
    other = learn.within_configurations(ds, None, 124)[1]
    assert other.size == test.size and not np.array_equal(other, test)


def test_within_objects_keeps_only_those_objects() -> None:
    learn = load_bench("learn")
    ds = simulate("sim-vtgp", seed=0, scale=0.05)
    train, test = learn.within_configurations(ds, ["L", "T"], 123)
    objects = ds.config_object[ds.config]
    wanted = np.flatnonzero(np.isin(objects, [ds.object_names.index(o) for o in ("L", "T")]))
    np.testing.assert_array_equal(np.union1d(train, test), wanted)
    assert 0 < test.size < train.size
    with pytest.raises(SystemExit, match="not among"):
        learn.within_configurations(ds, ["L", "Q"], 123)
