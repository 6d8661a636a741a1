"""The closed loop's next scan or sector of a time-sorted batch, in one compiled pass.

:meth:`~mudeca.bias.loop.MuDecaLoop.process` walks a batch sorted by time and
takes, from its first plot not yet done, either that plot's scan (a slice of
one sensor's plots, none taken before) or, for a rotating radar, its sector:
the radar's plots not yet done within ``span`` seconds of beam travel.
:func:`next_group` is that selection (the numpy reference stays in
:meth:`~mudeca.bias.loop.MuDecaLoop.process`, which uses it without numba);
``tests/test_group_kernel.py`` compares the two.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.compiled import jit

IntArray = NDArray[np.intp]

__all__ = ["next_group"]


def _next(t, s, todo, a, b, span, sector, r):  # pragma: no cover - compiled
    n = t.size
    idx = np.empty(n - a, dtype=np.intp)
    m = 0
    if sector:
        si = s[a]
        limit = t[a] + span
        k = a
        while k < n and t[k] < limit:  # (t sorted: np.searchsorted(t, limit, "left"))
            if s[k] == si and todo[k]:
                idx[m] = k
                m += 1
            k += 1
    else:
        for k in range(a, b):
            if todo[k]:
                idx[m] = k
                m += 1
    r_max = -np.inf
    for q in range(m):
        todo[idx[q]] = False
        v = r[idx[q]]
        if not math.isnan(r_max) and (math.isnan(v) or v > r_max):  # (np.max's NaN)
            r_max = v
    nxt = a
    while nxt < n and not todo[nxt]:
        nxt += 1
    return idx[:m].copy(), nxt, r_max


_next = jit(_next)


def next_group(t: NDArray[np.float64], s: NDArray[np.int64], todo: NDArray[np.bool_], a: int,
               b: int, span: float, sector: bool, r: NDArray[np.float64],
               ) -> tuple[IntArray, int, float]:
    """The plots of the scan or sector that starts at ``a``; marks them done.

    Parameters
    ----------
    t, s : ndarray, shape (n,)
        The batch's times (ascending) and sensor indices.
    todo : ndarray of bool, shape (n,)
        Plots not done yet (``todo[a]`` is the first); updated in place.
    a, b : int
        The first plot not done and the end of its slice (``[a, b)``: one sensor's
        plots of one scan).
    span : float
        A sector's duration (s): the sensor's period times the sector's share of
        a revolution.
    sector : bool
        ``s[a]``'s plots of ``[t[a], t[a] + span)`` not done (a rotating radar's
        sector); else the slice's plots not done.
    r : ndarray, shape (n,)
        The plots' ranges (m).

    Returns
    -------
    idx : ndarray of int
        The plots taken, ascending.
    next : int
        The first plot not done after them (``n`` when none is left).
    r_max : float
        Their largest range (``np.max``'s: NaN if one is NaN).
    """
    return _next(t, s, todo, int(a), int(b), float(span), bool(sector), r)
