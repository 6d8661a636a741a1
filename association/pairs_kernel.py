"""A compiled (numba) fast path of :func:`~mudeca.association.assign.assign_pairs_confirmed_first`.

A rotating radar's sector gives a few gated pairs, and most of the time each
stage of the confirmed-first assignment (confirmed tracks, then tentative ones
with the plots left) is already one-to-one: each track gates one plot and each
plot one track.  The associators that look at gated pairs only
(:class:`~mudeca.association.assign.GlobalNearestNeighbour` without an
unassigned cost, :class:`~mudeca.association.assign.NearestNeighbour`) then take
every pair as it is.  :func:`one_to_one_confirmed_first` tells, in one pass,
whether that is the case and if so gives the answer; otherwise the caller
solves (numpy and the associator).  ``tests/test_assign_pairs.py`` checks the
two against each other.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.compiled import jit

IntArray = NDArray[np.intp]

__all__ = ["one_to_one_confirmed_first", "pairs_and_rest"]


def _stages(rows, cols, cost, confirmed, gamma, T, P):  # pragma: no cover - compiled
    n = rows.size
    col_of = np.full(T, -1, dtype=np.intp)
    taken = np.zeros(P, dtype=np.bool_)  # by the confirmed tracks' stage
    used = np.zeros(P, dtype=np.bool_)
    empty = np.zeros(0, dtype=np.intp)
    for stage in range(2):
        last = -1
        for k in range(n):
            r, c = rows[k], cols[k]
            if not cost[k] <= gamma or confirmed[r] != (stage == 0):
                continue
            if stage == 1 and taken[c]:
                continue  # (taken by a confirmed track)
            if r <= last or used[c]:
                return False, empty, empty, empty, empty  # not one-to-one: solve
            last = r
            used[c] = True
            col_of[r] = c
        if stage == 0:
            taken[:] = used
    tr, pc, ft, fp = pairs_and_rest(col_of, used)
    return True, tr, pc, ft, fp


def pairs_and_rest(col_of, used):  # pragma: no cover - compiled
    """The assigned pairs ``(row, col_of[row])`` by ascending row, then the rows without a
    column and the columns not ``used``, ascending (``col_of``: -1 for none)."""
    T, P = col_of.size, used.size
    na = 0
    for r in range(T):
        if col_of[r] >= 0:
            na += 1
    tr = np.empty(na, dtype=np.intp)
    pc = np.empty(na, dtype=np.intp)
    ft = np.empty(T - na, dtype=np.intp)
    fp = np.empty(P - na, dtype=np.intp)
    a = f = 0
    for r in range(T):
        if col_of[r] >= 0:
            tr[a] = r
            pc[a] = col_of[r]
            a += 1
        else:
            ft[f] = r
            f += 1
    f = 0
    for c in range(P):
        if not used[c]:
            fp[f] = c
            f += 1
    return tr, pc, ft, fp


pairs_and_rest = jit(pairs_and_rest)
_stages = jit(_stages)


def one_to_one_confirmed_first(
    rows: IntArray, cols: IntArray, cost: NDArray[np.float64], shape: tuple[int, int],
    gamma: float, confirmed: NDArray[np.bool_],
) -> tuple[IntArray, IntArray, IntArray, IntArray] | None:
    """The confirmed-first assignment of the gated pairs when each stage is one-to-one.

    Parameters
    ----------
    rows, cols, cost, shape, gamma, confirmed
        As :func:`~mudeca.association.assign.assign_pairs_confirmed_first`.

    Returns
    -------
    (track_rows, plot_cols, unassigned_tracks, unassigned_plots) or None
        Every pair within ``gamma`` of the confirmed tracks, then of the tentative
        ones on the plots left, by ascending track row, and the rest ascending;
        None when a stage's pairs share a track or a plot (the caller solves).
    """
    T, P = shape
    ok, tr, pc, ft, fp = _stages(np.ascontiguousarray(rows, dtype=np.intp),
                                 np.ascontiguousarray(cols, dtype=np.intp),
                                 np.ascontiguousarray(cost, dtype=float),
                                 np.ascontiguousarray(confirmed, dtype=np.bool_),
                                 float(gamma), int(T), int(P))
    return (tr, pc, ft, fp) if ok else None
