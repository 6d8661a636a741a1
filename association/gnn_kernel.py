"""Compiled (numba) set-up of the global-nearest-neighbour assignment of gated pairs.

:func:`~mudeca.association.assign.assign_pairs` and
:func:`~mudeca.association.assign.assign_pairs_confirmed_first` hand
:class:`~mudeca.association.assign.GlobalNearestNeighbour` the few gated pairs of
a scan or a rotating radar's sector.  When tracks compete for plots, numpy builds
the compact cost matrix of the competing tracks and plots and
``scipy.optimize.linear_sum_assignment`` solves it; for the handful of pairs of a
sector the solve takes a few microseconds and numpy's small-array set-up around
it (unique rows and columns, the matrix, the shifted costs, the result's
bookkeeping) twenty times as long.  Here that set-up is compiled; the solve
stays scipy's, on exactly the matrix
:func:`~mudeca.association.assign.global_nearest_neighbour` would give it, so the
answer is the same pair for pair (ties included)::

    M[t, p] = C[t, p] - min C          (gated pairs)
    M[t, p] = k (max C - min C) + 1    (the others; k = min(rows, columns))

One forbidden pair more then costs more than any saving on gated pairs: the solve
maximises the number of gated pairs, then minimises their total cost (the GNN
criterion).  A problem above ``max_cells`` cells is left to the caller (which
splits it into connected components).  ``tests/test_gnn_kernel.py`` compares
the result with the numpy path's.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from mudeca.association.pairs_kernel import pairs_and_rest
from mudeca.tracker.compiled import jit

IntArray = NDArray[np.intp]

__all__ = ["gnn_confirmed_first", "gnn_pairs"]

#: :func:`_stage`'s outcomes: the stage's answer as it stands, a matrix to solve, too big.
_DONE, _SOLVE, _LARGE = 0, 1, 2


def _stage(rows, cols, cost, gamma, confirmed, stage, taken_cols, T, P,
           max_cells):  # pragma: no cover - compiled
    """One stage's gated pairs: ``stage`` -1 every track, 0 the confirmed ones, 1 the
    tentative ones on the plots not in ``taken_cols``.

    Returns ``(outcome, r, c, M, gated, ur, uc)``: ``_DONE`` with the assigned pairs
    ``(r, c)`` by ascending row (no two pairs share a track or a plot: every pair);
    ``_SOLVE`` with the shifted cost matrix ``M`` over the rows ``ur`` and columns
    ``uc`` of some pair, and which of its cells are pairs; ``_LARGE``.
    """
    n = rows.size
    taken = np.zeros(P, dtype=np.bool_)
    for k in range(taken_cols.size):
        taken[taken_cols[k]] = True
    sr = np.empty(n, dtype=np.intp)
    sc = np.empty(n, dtype=np.intp)
    sv = np.empty(n, dtype=np.float64)
    m = 0
    for k in range(n):
        r, c = rows[k], cols[k]
        if not cost[k] <= gamma:
            continue
        if stage == 0 and not confirmed[r]:
            continue
        if stage == 1 and (confirmed[r] or taken[c]):
            continue
        sr[m], sc[m], sv[m] = r, c, cost[k]
        m += 1
    no_m = np.zeros((0, 0), dtype=np.float64)
    no_g = np.zeros((0, 0), dtype=np.bool_)
    none = np.zeros(0, dtype=np.intp)
    # every pair when the rows ascend and no plot repeats (assign._one_to_one)
    used = np.zeros(P, dtype=np.bool_)
    simple = True
    for k in range(m):
        if (k > 0 and sr[k] <= sr[k - 1]) or used[sc[k]]:
            simple = False
            break
        used[sc[k]] = True
    if simple:
        return _DONE, sr[:m].copy(), sc[:m].copy(), no_m, no_g, none, none
    # the compact matrix over the rows and columns of some pair, both ascending
    row_at = np.full(T, -1, dtype=np.intp)
    col_at = np.full(P, -1, dtype=np.intp)
    for k in range(m):
        row_at[sr[k]] = 0
        col_at[sc[k]] = 0
    nr = 0
    for r in range(T):
        if row_at[r] == 0:
            row_at[r] = nr
            nr += 1
    nc = 0
    for c in range(P):
        if col_at[c] == 0:
            col_at[c] = nc
            nc += 1
    if nr * nc > max_cells:
        return _LARGE, none, none, no_m, no_g, none, none
    ur = np.empty(nr, dtype=np.intp)
    uc = np.empty(nc, dtype=np.intp)
    for r in range(T):
        if row_at[r] >= 0:
            ur[row_at[r]] = r
    for c in range(P):
        if col_at[c] >= 0:
            uc[col_at[c]] = c
    C = np.full((nr, nc), np.inf)
    for k in range(m):  # (a repeated pair: the last, as numpy's assignment)
        C[row_at[sr[k]], col_at[sc[k]]] = sv[k]
    per_row = np.zeros(nr, dtype=np.intp)
    per_col = np.zeros(nc, dtype=np.intp)
    lo, hi = np.inf, -np.inf
    for i in range(nr):
        for j in range(nc):
            v = C[i, j]
            if v < np.inf:
                per_row[i] += 1
                per_col[j] += 1
                lo = min(lo, v)
                hi = max(hi, v)
    if per_row.max() <= 1 and per_col.max() <= 1:  # one-to-one after all: every pair
        q = 0
        for i in range(nr):
            for j in range(nc):
                if C[i, j] < np.inf:
                    sr[q], sc[q] = ur[i], uc[j]
                    q += 1
        return _DONE, sr[:q].copy(), sc[:q].copy(), no_m, no_g, none, none
    big = min(nr, nc) * (hi - lo) + 1.0
    M = np.empty((nr, nc))
    gated = np.empty((nr, nc), dtype=np.bool_)
    for i in range(nr):
        for j in range(nc):
            gated[i, j] = C[i, j] < np.inf
            M[i, j] = C[i, j] - lo if gated[i, j] else big
    return _SOLVE, none, none, M, gated, ur, uc


def _solved(i, j, gated, ur, uc):  # pragma: no cover - compiled
    """The solver's gated pairs ``(i, j)`` (rows ascending) in the scan's indices."""
    keep = 0
    r = np.empty(i.size, dtype=np.intp)
    c = np.empty(i.size, dtype=np.intp)
    for k in range(i.size):
        if gated[i[k], j[k]]:
            r[keep], c[keep] = ur[i[k]], uc[j[k]]
            keep += 1
    return r[:keep].copy(), c[:keep].copy()


def _merge(r1, c1, r2, c2, T, P):  # pragma: no cover - compiled
    """Both stages' pairs by ascending row, and the tracks and plots left, ascending."""
    col_of = np.full(T, -1, dtype=np.intp)
    used = np.zeros(P, dtype=np.bool_)
    for k in range(r1.size):
        col_of[r1[k]] = c1[k]
        used[c1[k]] = True
    for k in range(r2.size):
        col_of[r2[k]] = c2[k]
        used[c2[k]] = True
    return pairs_and_rest(col_of, used)


_stage = jit(_stage)
_solved = jit(_solved)
_merge = jit(_merge)


def _one_stage(rows, cols, cost, gamma, confirmed, stage, taken, T, P, max_cells):
    """One stage's GNN pairs by ascending row, or None when the problem is too big."""
    out, r, c, M, gated, ur, uc = _stage(rows, cols, cost, gamma, confirmed, stage, taken,
                                         T, P, max_cells)
    if out == _LARGE:
        return None
    if out == _SOLVE:
        i, j = linear_sum_assignment(M)
        r, c = _solved(i.astype(np.intp), j.astype(np.intp), gated, ur, uc)
    return r, c


def _arrays(rows, cols, cost, confirmed):
    c = np.ascontiguousarray
    return (c(rows, dtype=np.intp), c(cols, dtype=np.intp), c(cost, dtype=float),
            c(confirmed, dtype=np.bool_))


def gnn_confirmed_first(
    rows: IntArray, cols: IntArray, cost: NDArray[np.float64], shape: tuple[int, int],
    gamma: float, confirmed: NDArray[np.bool_], max_cells: int,
) -> tuple[IntArray, IntArray, IntArray, IntArray] | None:
    """GNN's confirmed-first assignment of the gated pairs (the confirmed tracks first,
    then the tentative ones on the plots left).

    Parameters
    ----------
    rows, cols, cost, shape, gamma, confirmed
        As :func:`~mudeca.association.assign.assign_pairs_confirmed_first`.
    max_cells : int
        Largest compact matrix (rows x columns of some pair) solved here.

    Returns
    -------
    (track_rows, plot_cols, unassigned_tracks, unassigned_plots) or None
        :func:`~mudeca.association.assign.assign_pairs_confirmed_first`'s answer
        with :class:`~mudeca.association.assign.GlobalNearestNeighbour`; None when a
        stage's matrix has more than ``max_cells`` cells (the caller solves it by
        components).
    """
    T, P = shape
    rows, cols, cost, confirmed = _arrays(rows, cols, cost, confirmed)
    first = _one_stage(rows, cols, cost, float(gamma), confirmed, 0, cols[:0], T, P, max_cells)
    if first is None:
        return None
    second = _one_stage(rows, cols, cost, float(gamma), confirmed, 1, first[1], T, P,
                        max_cells)
    if second is None:
        return None
    return _merge(first[0], first[1], second[0], second[1], T, P)


def gnn_pairs(
    rows: IntArray, cols: IntArray, cost: NDArray[np.float64], shape: tuple[int, int],
    gamma: float, max_cells: int,
) -> tuple[IntArray, IntArray, IntArray, IntArray] | None:
    """GNN's assignment of the gated pairs (one stage, every track).

    As :func:`gnn_confirmed_first` for :func:`~mudeca.association.assign.assign_pairs`.
    """
    T, P = shape
    rows, cols, cost, confirmed = _arrays(rows, cols, cost, np.zeros(T, dtype=np.bool_))
    only = _one_stage(rows, cols, cost, float(gamma), confirmed, -1, cols[:0], T, P, max_cells)
    if only is None:
        return None
    return _merge(only[0], only[1], cols[:0], cols[:0], T, P)
