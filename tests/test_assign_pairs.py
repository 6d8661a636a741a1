"""Sparse assignment (assign_pairs, assign_pairs_confirmed_first) against the dense associators.

The closed loop hands the associators only the track-plot pairs that may gate;
GNN then solves each connected component of the pairs on its own.  On random
scenes with conflicts (clusters of tracks and plots) both must give exactly the
dense answer.
"""

from __future__ import annotations

import numpy as np
import pytest

import mudeca.association.assign as assign_module
from mudeca.association.assign import (
    GlobalNearestNeighbour,
    NearestNeighbour,
    assign_confirmed_first,
    assign_pairs,
    assign_pairs_confirmed_first,
)

GAMMA = 11.345


def _scene(seed, T=60, P=50):
    """A sparse NIS matrix: tracks and plots in clusters, so that gates overlap."""
    rng = np.random.default_rng(seed)
    tr = rng.uniform(0, 40, (T, 2))
    pl = np.concatenate((tr[rng.choice(T, P - 10, replace=False)] + rng.normal(0, 1.0, (P - 10, 2)),
                         rng.uniform(0, 40, (10, 2))))
    d2 = ((tr[:, None] - pl[None]) ** 2).sum(-1) * rng.uniform(0.5, 2.0, (T, 1))
    d2[d2 > 1.5 * GAMMA] = np.inf  # the pairs outside the widest gate
    rows, cols = np.nonzero(np.isfinite(d2))
    return d2, rows, cols, d2[rows, cols], rng.random(T) < 0.7


@pytest.mark.parametrize("cells", [0, 4096])  # GNN by components / on the compact matrix
@pytest.mark.parametrize("assoc", [GlobalNearestNeighbour(), NearestNeighbour(),
                                   GlobalNearestNeighbour(unassigned_cost=GAMMA / 2)])
@pytest.mark.parametrize("seed", range(8))
def test_assign_pairs_is_the_dense_assignment(assoc, seed, cells, monkeypatch):
    monkeypatch.setattr(assign_module, "_COMPACT_CELLS", cells)
    d2, rows, cols, nis, _ = _scene(seed)
    a = assoc.assign(d2, d2 <= GAMMA)
    r, c, ft, fp = assign_pairs(assoc, rows, cols, nis, d2.shape, GAMMA)
    assert len(a) > 10
    np.testing.assert_array_equal(r, a.track_rows)
    np.testing.assert_array_equal(c, a.plot_cols)
    np.testing.assert_array_equal(ft, a.unassigned_tracks)
    np.testing.assert_array_equal(fp, a.unassigned_plots)


@pytest.mark.parametrize("cells", [0, 4096])
@pytest.mark.parametrize("assoc", [GlobalNearestNeighbour(), NearestNeighbour()])
@pytest.mark.parametrize("seed", range(8))
def test_assign_pairs_confirmed_first_is_the_dense_one(assoc, seed, cells, monkeypatch):
    monkeypatch.setattr(assign_module, "_COMPACT_CELLS", cells)
    d2, rows, cols, nis, confirmed = _scene(seed)
    want = assign_confirmed_first(assoc, d2, GAMMA, confirmed)
    got = assign_pairs_confirmed_first(assoc, rows, cols, nis, d2.shape, GAMMA, confirmed)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


def test_conflicts_take_the_component_path():
    d2, rows, cols, nis, _ = _scene(0)
    g = nis <= GAMMA
    assert np.unique(rows[g]).size < g.sum()  # some track has two gated plots


@pytest.mark.parametrize("assoc", [GlobalNearestNeighbour(), NearestNeighbour()])
def test_one_to_one_fast_path_matches_numpy_path(assoc, monkeypatch):
    """The compiled one-to-one path (mudeca.association.pairs_kernel) gives the numpy path's
    answer, whether it applies (spread-out scenes) or hands over (conflicts)."""
    from mudeca.association import pairs_kernel
    from mudeca.tracker import compiled

    if not compiled.AVAILABLE:
        pytest.skip("numba not available")
    taken = 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        T, P = int(rng.integers(0, 30)), int(rng.integers(0, 25))
        spread = 400.0 if seed % 2 else 60.0  # mostly one-to-one / some conflicts
        tr, pl = rng.uniform(0, spread, (T, 2)), rng.uniform(0, spread, (P, 2))
        d2 = ((tr[:, None] - pl[None]) ** 2).sum(-1)
        d2[d2 > 3 * GAMMA] = np.inf
        rows, cols = np.nonzero(np.isfinite(d2))
        nis = d2[rows, cols]
        if nis.size:
            nis[rng.random(nis.size) < 0.05] = np.nan
        confirmed = rng.random(T) < 0.5
        fast = pairs_kernel.one_to_one_confirmed_first(rows, cols, nis, (T, P), GAMMA,
                                                       confirmed)
        taken += fast is not None
        got = assign_pairs_confirmed_first(assoc, rows, cols, nis, (T, P), GAMMA, confirmed)
        with monkeypatch.context() as mp:
            mp.setattr(compiled, "USE", False)
            want = assign_pairs_confirmed_first(assoc, rows, cols, nis, (T, P), GAMMA,
                                                confirmed)
        for g, w in zip(got, want, strict=True):
            assert g.dtype == w.dtype
            np.testing.assert_array_equal(g, w)
    assert 5 < taken < 40
