"""The compiled GNN set-up (mudeca.association.gnn_kernel) against the numpy path.

Both hand scipy's solver the same matrix, so every assigned pair, every
unassigned track and plot must be the same, on scenes where tracks compete for
plots (the case the kernel exists for), with ties in the costs, repeated values,
NaN costs, empty stages and problems above the compact-matrix size (handed back).
"""

from __future__ import annotations

import numpy as np
import pytest

import mudeca.association.assign as assign_module
from mudeca.association import gnn_kernel
from mudeca.association.assign import (
    GlobalNearestNeighbour,
    assign_pairs,
    assign_pairs_confirmed_first,
)
from mudeca.tracker import compiled

GAMMA = 11.345

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba not available")


def _scene(seed: int):
    rng = np.random.default_rng(seed)
    T, P = int(rng.integers(0, 25)), int(rng.integers(0, 25))
    spread = (15.0, 40.0, 200.0)[seed % 3]  # crowded / some conflicts / mostly apart
    tr, pl = rng.uniform(0, spread, (T, 2)), rng.uniform(0, spread, (P, 2))
    d2 = ((tr[:, None] - pl[None]) ** 2).sum(-1)
    if seed % 5 == 0:
        d2 = np.round(d2)  # ties
    d2[d2 > 2 * GAMMA] = np.inf
    rows, cols = np.nonzero(np.isfinite(d2))
    if seed % 4 == 1:  # the gate's pairs need not come row by row
        perm = rng.permutation(rows.size)
        rows, cols = rows[perm], cols[perm]
    nis = d2[rows, cols]
    if nis.size and seed % 7 == 3:
        nis[rng.random(nis.size) < 0.1] = np.nan
    return rows, cols, nis, (T, P), rng.random(T) < 0.6


def _numpy(fn, *args, monkeypatch):
    with monkeypatch.context() as mp:
        mp.setattr(compiled, "USE", False)
        return fn(*args)


def _same(got, want):
    assert len(got) == 4
    for g, w in zip(got, want, strict=True):
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)


def test_confirmed_first_is_the_numpy_answer(monkeypatch):
    solved = 0
    for seed in range(120):
        rows, cols, nis, shape, confirmed = _scene(seed)
        assoc = GlobalNearestNeighbour()
        want = _numpy(assign_pairs_confirmed_first, assoc, rows, cols, nis, shape, GAMMA,
                      confirmed, monkeypatch=monkeypatch)
        got = gnn_kernel.gnn_confirmed_first(rows, cols, nis, shape, GAMMA, confirmed, 4096)
        _same(got, want)
        _same(assign_pairs_confirmed_first(assoc, rows, cols, nis, shape, GAMMA, confirmed),
              want)
        g = nis <= GAMMA
        solved += np.unique(rows[g]).size < np.count_nonzero(g)  # tracks competed
    assert solved > 40


def test_one_stage_is_the_numpy_answer(monkeypatch):
    for seed in range(120):
        rows, cols, nis, shape, _ = _scene(seed)
        assoc = GlobalNearestNeighbour()
        want = _numpy(assign_pairs, assoc, rows, cols, nis, shape, GAMMA,
                      monkeypatch=monkeypatch)
        _same(gnn_kernel.gnn_pairs(rows, cols, nis, shape, GAMMA, 4096), want)
        _same(assign_pairs(assoc, rows, cols, nis, shape, GAMMA), want)


def test_large_problems_are_handed_back(monkeypatch):
    """Above the compact size the kernel declines; the caller's components give the answer."""
    rows, cols, nis, shape, confirmed = _scene(0)
    assert np.unique(rows).size * np.unique(cols).size > 4
    assert gnn_kernel.gnn_pairs(rows, cols, nis, shape, GAMMA, 4) is None
    monkeypatch.setattr(assign_module, "_COMPACT_CELLS", 4)
    want = _numpy(assign_pairs_confirmed_first, GlobalNearestNeighbour(), rows, cols, nis,
                  shape, GAMMA, confirmed, monkeypatch=monkeypatch)
    got = assign_pairs_confirmed_first(GlobalNearestNeighbour(), rows, cols, nis, shape, GAMMA,
                                       confirmed)
    _same(got, want)


def test_competing_tracks_get_the_cheaper_total():
    """Two tracks, two plots, both gate both: the pairing of least total NIS."""
    rows, cols = np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1])
    nis = np.array([1.0, 2.0, 1.5, 9.0])  # 0-1 + 1-0 = 3.5 < 0-0 + 1-1 = 10
    tr, pc, ft, fp = gnn_kernel.gnn_pairs(rows, cols, nis, (3, 3), GAMMA, 4096)
    np.testing.assert_array_equal(tr, [0, 1])
    np.testing.assert_array_equal(pc, [1, 0])
    np.testing.assert_array_equal(ft, [2])
    np.testing.assert_array_equal(fp, [2])
