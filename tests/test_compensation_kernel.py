"""The compiled compensation of a scan (mudeca.bias.compensation.compensate_rows) against
:func:`~mudeca.bias.compensation.compensate`, the numpy path: bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.bias.compensation import compensate, compensate_rows
from mudeca.tracker import compiled
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import STRIDE

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba not available")


@pytest.mark.parametrize("gain", [False, True])
def test_compensate_rows_matches_compensate(gain):
    rng = np.random.default_rng(3)
    n, S = 200, 3
    sensor = rng.integers(0, S, n)
    z = np.c_[rng.uniform(1e3, 1e5, n), rng.uniform(0.0, 2 * np.pi, n),
              rng.uniform(-0.1, 0.5, n)]
    z[:5, 1] = [0.0, 1e-17, 2 * np.pi - 1e-16, 5e-3, 6.28]  # wraps both ways
    z[sensor == 2, 2] = np.nan  # a 2-D radar
    X = rng.normal(0.0, 1.0, (S, STRIDE)) * [300.0, 0.01, 0.01, 50.0, 0.5]
    X[0, 1] = 1e-17
    X[1, 2] = np.nan  # not determined: no compensation
    X[2, 1] = -0.01
    if not gain:
        X[:, 3] = 0.0
    X[1, 3] = np.nan
    plots = PlotArrays(np.arange(n, dtype=float), sensor, z, np.full(n, np.nan),
                       np.arange(n))
    for s in range(S):
        idx = np.flatnonzero(sensor == s)[::2]
        z_all, used = np.zeros((n, 3)), np.zeros((n, 3))
        got = compensate_rows(z, idx, X, s, z_all, used)
        ref = compensate(plots.take(idx), X)
        assert np.array_equal(got, ref, equal_nan=True)
        assert np.array_equal(z_all[idx], ref, equal_nan=True)
        assert np.array_equal(used[idx], np.broadcast_to(X[s, :3], (idx.size, 3)),
                              equal_nan=True)
        rest = np.setdiff1d(np.arange(n), idx)
        assert not z_all[rest].any() and not used[rest].any()
        assert ((got[:, 1] >= 0.0) & (got[:, 1] < 2 * np.pi)).all()
