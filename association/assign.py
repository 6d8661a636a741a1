"""Plot-to-track assignment for one sensor scan: greedy NN and global NN (GNN).

The closed loop holds an *associator*, passed in like its estimator: anything
with the :class:`Associator` protocol, ``assign(cost, gated) -> Assignment``.
Two are provided, :class:`GlobalNearestNeighbour` (the default) and
:class:`NearestNeighbour`, over the functions :func:`global_nearest_neighbour`
and :func:`nearest_neighbour`.

Input is a cost matrix over ``T`` tracks (rows) and ``P`` plots (columns) --
the NIS ``d2 = nu^T S^-1 nu`` of :func:`mudeca.association.gating.polar_nis_within`
in the loop, or any other cost such as the likelihood cost ``d2 + log det S``
-- and a gate mask. Both methods return a one-to-one assignment that uses only
gated pairs: each plot goes to at most one track and each track takes at
most one plot per scan (radars report asynchronously; a scan comes from one
sensor).

What each method guarantees (and the tests check against brute-force
enumeration):

* :func:`nearest_neighbour` (greedy): repeatedly take the globally cheapest
  remaining gated pair and remove its track and plot. Ties are broken by
  track index, then plot index.
* :func:`global_nearest_neighbour`, default (``unassigned_cost=None``):
  among all assignments that use only gated pairs, one with the **maximum
  number of pairs**, and among those one of **minimum total cost**.
* :func:`global_nearest_neighbour` with ``unassigned_cost=u``: among all
  assignments that use only gated pairs, one minimising
  ``sum(cost of assigned pairs) + u * (unassigned tracks + unassigned plots)``.
  Pairing ``(t, p)`` beats leaving both free iff ``cost < 2 u``; with the
  NIS cost and ``u = gamma / 2`` every gated pair on its own is worth
  taking, but unlike the default the solver may still give up a pair (e.g.
  ``A-2`` alone instead of ``A-1`` plus ``B-2``) when that lowers the pair
  costs by more than ``2 u``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from mudeca.association import gnn_kernel, pairs_kernel
from mudeca.tracker import compiled

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

__all__ = [
    "Assignment",
    "Associator",
    "assign_confirmed_first",
    "assign_pairs",
    "assign_pairs_confirmed_first",
    "GlobalNearestNeighbour",
    "NearestNeighbour",
    "global_nearest_neighbour",
    "takes_every_pair",
    "nearest_neighbour",
]


def _readonly(a: ArrayLike, dtype: type) -> NDArray:
    out = np.array(a, dtype=dtype)  # a copy: the caller's array stays its own
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class Assignment:
    """One scan's plot-to-track assignment (index arrays into the inputs).

    Attributes
    ----------
    track_rows : ndarray of int, shape (k,)
        Assigned tracks (row indices), ascending.
    plot_cols : ndarray of int, shape (k,)
        ``plot_cols[i]`` is the plot assigned to track ``track_rows[i]``.
    cost : ndarray of float, shape (k,)
        Cost of each assigned pair (the NIS, or ``d2 + log det S`` for the
        likelihood cost).
    unassigned_tracks : ndarray of int
        Tracks without a plot this scan, ascending.
    unassigned_plots : ndarray of int
        Plots assigned to no track (candidates for new tracks), ascending.
    """

    track_rows: IntArray
    plot_cols: IntArray
    cost: Array
    unassigned_tracks: IntArray
    unassigned_plots: IntArray

    def __post_init__(self) -> None:
        for name in ("track_rows", "plot_cols", "unassigned_tracks", "unassigned_plots"):
            object.__setattr__(self, name, _readonly(getattr(self, name), np.intp))
        object.__setattr__(self, "cost", _readonly(self.cost, np.float64))
        if not self.track_rows.shape == self.plot_cols.shape == self.cost.shape:
            raise ValueError("track_rows, plot_cols and cost must have the same length")

    def __len__(self) -> int:
        return int(self.track_rows.size)

    @property
    def n_tracks(self) -> int:
        """Number of tracks ``T`` in the problem."""
        return int(self.track_rows.size + self.unassigned_tracks.size)

    @property
    def n_plots(self) -> int:
        """Number of plots ``P`` in the problem."""
        return int(self.plot_cols.size + self.unassigned_plots.size)

    @property
    def total_cost(self) -> float:
        """Sum of the assigned pairs' costs."""
        return float(self.cost.sum())

    def plot_of_track(self) -> IntArray:
        """Array of shape ``(T,)``: the plot assigned to each track, ``-1`` if none."""
        out = np.full(self.n_tracks, -1, dtype=np.intp)
        out[self.track_rows] = self.plot_cols
        return out

    def track_of_plot(self) -> IntArray:
        """Array of shape ``(P,)``: the track each plot is assigned to, ``-1`` if none."""
        out = np.full(self.n_plots, -1, dtype=np.intp)
        out[self.plot_cols] = self.track_rows
        return out


def _make_assignment(rows: ArrayLike, cols: ArrayLike, cost: Array, T: int, P: int) -> Assignment:
    rows = np.asarray(rows, dtype=np.intp)
    cols = np.asarray(cols, dtype=np.intp)
    order = np.argsort(rows, kind="stable")
    rows, cols = rows[order], cols[order]
    used_t = np.zeros(T, dtype=bool)
    used_t[rows] = True
    used_p = np.zeros(P, dtype=bool)
    used_p[cols] = True
    return Assignment(
        track_rows=rows,
        plot_cols=cols,
        cost=cost[rows, cols] if rows.size else np.empty(0),
        unassigned_tracks=np.flatnonzero(~used_t),
        unassigned_plots=np.flatnonzero(~used_p),
    )


def _prepare(cost: ArrayLike, gated: ArrayLike) -> tuple[Array, BoolArray]:
    """Cost matrix ``C`` and the effective gate (gated and finite cost)."""
    C = np.asarray(cost, dtype=float)
    gated = np.asarray(gated, dtype=bool)
    if C.ndim != 2:
        raise ValueError(f"cost must have shape (T, P), got {C.shape}")
    if gated.shape != C.shape:
        raise ValueError(f"gated has shape {gated.shape}, cost has {C.shape}")
    return C, gated & np.isfinite(C)


def nearest_neighbour(cost: ArrayLike, gated: ArrayLike) -> Assignment:
    """Greedy nearest-neighbour assignment.

    Repeatedly assign the globally cheapest remaining gated pair and remove
    its track and plot, until no gated pair is left. Ties are broken by
    track index, then plot index.

    Implementation: the gated pairs are sorted once by ``(cost, track,
    plot)``; then, in vectorised rounds, every remaining pair that comes
    first both among its track's and among its plot's remaining pairs is
    accepted (exactly the pairs greedy would accept next, since each is the
    cheapest for both its ends), and pairs touching an accepted track or
    plot are dropped. Each round accepts at least one pair; typical scenes
    need a handful of rounds.

    Parameters
    ----------
    cost : array_like, shape (T, P)
        Cost of each pair (the NIS, or e.g. ``d2 + log det S``).
    gated : array_like of bool, shape (T, P)
        Gate mask; only these pairs may be assigned.

    Returns
    -------
    Assignment
    """
    C, g = _prepare(cost, gated)
    T, P = C.shape
    rows, cols = np.nonzero(g)
    order = np.lexsort((cols, rows, C[rows, cols]))  # by cost, then track, then plot
    rows, cols = rows[order], cols[order]
    acc_r: list[IntArray] = []
    acc_c: list[IntArray] = []
    while rows.size:
        first_r = np.zeros(rows.size, dtype=bool)
        first_r[np.unique(rows, return_index=True)[1]] = True
        first_c = np.zeros(cols.size, dtype=bool)
        first_c[np.unique(cols, return_index=True)[1]] = True
        ok = first_r & first_c  # cheapest remaining pair of both its track and its plot
        ar, ac = rows[ok], cols[ok]
        acc_r.append(ar)
        acc_c.append(ac)
        free_t = np.ones(T, dtype=bool)
        free_t[ar] = False
        free_p = np.ones(P, dtype=bool)
        free_p[ac] = False
        keep = free_t[rows] & free_p[cols]
        rows, cols = rows[keep], cols[keep]
    r = np.concatenate(acc_r) if acc_r else np.empty(0, dtype=np.intp)
    c = np.concatenate(acc_c) if acc_c else np.empty(0, dtype=np.intp)
    return _make_assignment(r, c, C, T, P)


def global_nearest_neighbour(
    cost: ArrayLike, gated: ArrayLike, unassigned_cost: float | None = None
) -> Assignment:
    """Global nearest-neighbour assignment (``scipy.optimize.linear_sum_assignment``).

    Guarantee (default, ``unassigned_cost=None``): among all one-to-one
    assignments using only gated pairs, the result has the maximum number
    of pairs, and among those the minimum total cost ``sum C[t, p]``.
    Solved as one rectangular assignment over the tracks and plots that
    have at least one gated pair, with the costs shifted to ``C - min C``
    and forbidden pairs given the finite cost ``k * (max C - min C) + 1``
    (``k = min(T', P')``): one forbidden pair more then always costs more
    than any saving on gated pairs, so the solver first minimises the
    number of forbidden pairs (maximises the gated pairs), then the cost.
    Forbidden pairs are dropped from the result.

    With ``unassigned_cost = u`` it instead minimises

        sum_{assigned} C[t, p] + u * (#unassigned tracks + #unassigned plots)

    over assignments using only gated pairs (the usual augmented
    ``(T + P) x (P + T)`` matrix with dummy rows and columns of cost ``u``;
    forbidden pairs are ``inf``). ``u = gamma / 2`` makes every gated pair
    at least as good as leaving its two ends free.

    Parameters
    ----------
    cost : array_like, shape (T, P)
        Cost of each pair (``T`` or ``P`` may be zero; rectangular is fine):
        the NIS, or the likelihood cost ``d2 + log det S`` (``-2 log`` of the
        Gaussian likelihood up to a constant; it prefers, at equal NIS, the
        track with the tighter covariance).
    gated : array_like of bool, shape (T, P)
        Gate mask; only these pairs may be assigned.
    unassigned_cost : float, optional
        Cost ``u`` of leaving a track or a plot unassigned; see above.

    Returns
    -------
    Assignment
    """
    C, g = _prepare(cost, gated)
    T, P = C.shape
    if T == 0 or P == 0:
        return _make_assignment([], [], C, T, P)
    per_track = np.count_nonzero(g, axis=1)
    per_plot = np.count_nonzero(g, axis=0)
    if unassigned_cost is None and per_track.max() <= 1 and per_plot.max() <= 1:
        # the gated pairs already form a one-to-one matching (or there are none): it is
        # the only assignment with the most gated pairs (the common case of separated
        # targets; no solver needed)
        r, c = g.nonzero()  # row-major: sorted by track
        return Assignment(track_rows=r, plot_cols=c, cost=C[r, c],
                          unassigned_tracks=(per_track == 0).nonzero()[0],
                          unassigned_plots=(per_plot == 0).nonzero()[0])
    # Only tracks and plots with a gated pair take part; the rest stay unassigned.
    ti = np.flatnonzero(per_track)
    pi = np.flatnonzero(per_plot)
    if ti.size == 0:
        return _make_assignment([], [], C, T, P)
    if ti.size == T and pi.size == P:
        Cs, gs = C, g
    else:
        Cs, gs = C[np.ix_(ti, pi)], g[np.ix_(ti, pi)]
    if unassigned_cost is None:
        vals = Cs[gs]
        lo = vals.min()
        span = vals.max() - lo
        big = min(ti.size, pi.size) * span + 1.0
        M = np.where(gs, Cs - lo, big)
        r, c = linear_sum_assignment(M)
        keep = gs[r, c]
        r, c = r[keep], c[keep]
    else:
        u = float(unassigned_cost)
        if not np.isfinite(u):
            raise ValueError(f"unassigned_cost must be finite, got {unassigned_cost!r}")
        nt, npl = ti.size, pi.size
        M = np.full((nt + npl, npl + nt), np.inf)
        M[:nt, :npl] = np.where(gs, Cs, np.inf)
        M[np.arange(nt), npl + np.arange(nt)] = u  # track t left unassigned
        M[nt + np.arange(npl), np.arange(npl)] = u  # plot p left unassigned
        M[nt:, npl:] = 0.0  # dummy-dummy
        r, c = linear_sum_assignment(M)
        keep = (r < nt) & (c < npl)
        r, c = r[keep], c[keep]
    return _make_assignment(ti[r], pi[c], C, T, P)


@runtime_checkable
class Associator(Protocol):
    """What the closed loop needs of an associator: one scan's assignment.

    ``assign(cost, gated)`` takes the ``(T, P)`` cost matrix of the scan's
    tracks and plots (the loop passes the NIS) and the gate mask, and returns
    an :class:`Assignment` that uses only gated pairs, one-to-one.
    """

    def assign(self, cost: ArrayLike, gated: ArrayLike) -> Assignment:
        """The scan's one-to-one assignment over gated pairs."""
        ...


@dataclass(frozen=True)
class GlobalNearestNeighbour:
    """Global nearest neighbour per scan (:func:`global_nearest_neighbour`).

    Parameters
    ----------
    unassigned_cost : float, optional
        Cost of leaving a track or a plot unassigned (default: none, the
        assignment with the most gated pairs, then the least cost).
    """

    unassigned_cost: float | None = None

    def assign(self, cost: ArrayLike, gated: ArrayLike) -> Assignment:
        """:func:`global_nearest_neighbour` of ``cost`` over the ``gated`` pairs."""
        return global_nearest_neighbour(cost, gated, self.unassigned_cost)


@dataclass(frozen=True)
class NearestNeighbour:
    """Greedy nearest neighbour per scan (:func:`nearest_neighbour`)."""

    def assign(self, cost: ArrayLike, gated: ArrayLike) -> Assignment:
        """:func:`nearest_neighbour` of ``cost`` over the ``gated`` pairs."""
        return nearest_neighbour(cost, gated)


def assign_confirmed_first(
    associator: Associator, cost: ArrayLike, gamma: float, confirmed: ArrayLike
) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """Assign a scan to the confirmed tracks first, then the plots left to the tentative ones.

    A tentative track's gate is wide (its velocity is barely known), so on the
    NIS alone it would take a target's plot from the target's confirmed track
    whenever a clutter plot started it nearby; here it only gets the plots no
    confirmed track wanted (the closed loop does this for rotating radars,
    whose clutter starts tentative tracks every revolution).

    Parameters
    ----------
    associator : Associator
        Assigns each of the two stages.
    cost : array_like, shape (T, P)
        NIS of every track-plot pair (inf outside the widest gate).
    gamma : float
        The gate on ``cost``.
    confirmed : array_like of bool, shape (T,)
        Which tracks are confirmed.

    Returns
    -------
    track_rows, plot_cols : ndarray of int
        The assigned pairs, by ascending track row.
    unassigned_tracks, unassigned_plots : ndarray of int
        Ascending.
    """
    d2 = np.asarray(cost, dtype=float)
    confirmed = np.asarray(confirmed, dtype=bool)
    conf, tent = np.flatnonzero(confirmed), np.flatnonzero(~confirmed)
    a1 = associator.assign(d2[conf], d2[conf] <= gamma)
    left = a1.unassigned_plots
    d2t = d2[np.ix_(tent, left)]
    a2 = associator.assign(d2t, d2t <= gamma)
    rows = np.concatenate((conf[a1.track_rows], tent[a2.track_rows]))
    cols = np.concatenate((a1.plot_cols, left[a2.plot_cols]))
    order = np.argsort(rows, kind="stable")
    free_t = np.sort(np.concatenate((conf[a1.unassigned_tracks], tent[a2.unassigned_tracks])))
    return rows[order], cols[order], free_t, left[a2.unassigned_plots]



#: Largest compact matrix (tracks x plots of some gated pair) GNN solves whole; beyond,
#: component by component (the graph search costs more than a small solve).
_COMPACT_CELLS = 4096


def _pairs_assignment(associator: Associator, r: IntArray, c: IntArray,
                      cost: Array) -> tuple[IntArray, IntArray]:
    """The associator's assignment over the gated pairs ``(r, c)`` alone, by ascending row.

    :class:`GlobalNearestNeighbour` (without an unassigned cost) solves each
    connected component of the pairs' bipartite graph on its own: its
    criterion (the most pairs, then the least cost) adds up over components,
    and a component of one pair is taken as it is.  Anything else gets the
    compact matrix of the tracks and plots of some pair (rows and columns in
    their order; ``inf`` elsewhere), and so does GNN on a small problem (at most
    ``_COMPACT_CELLS`` cells: exactly the matrix :func:`global_nearest_neighbour`
    itself would solve).
    """
    if r.size == 0:
        return r, c
    gnn = _plain_gnn(associator)
    if takes_every_pair(associator) and _one_to_one(r, c):
        return r, c  # both take every pair
    ur, ir = np.unique(r, return_inverse=True)
    uc, ic = np.unique(c, return_inverse=True)
    if not gnn or ur.size * uc.size <= _COMPACT_CELLS:
        C = np.full((ur.size, uc.size), np.inf)
        C[ir, ic] = cost
        a = associator.assign(C, np.isfinite(C))
        return ur[a.track_rows], uc[a.plot_cols]
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    nr = ur.size
    graph = coo_matrix((np.ones(r.size), (ir, nr + ic)), shape=(nr + uc.size,) * 2)
    _, comp = connected_components(graph, directed=False)
    comp = comp[ir]  # per pair
    lone = np.bincount(comp)[comp] == 1
    out_r, out_c = [r[lone]], [c[lone]]  # a component of one pair: that pair
    multi = np.flatnonzero(~lone)
    order = multi[np.argsort(comp[multi], kind="stable")]
    cuts = np.flatnonzero(np.diff(comp[order])) + 1
    for grp in np.split(order, cuts) if order.size else ():
        gr, jr = np.unique(r[grp], return_inverse=True)
        gc, jc = np.unique(c[grp], return_inverse=True)
        C = np.full((gr.size, gc.size), np.inf)
        C[jr, jc] = cost[grp]
        a = global_nearest_neighbour(C, np.isfinite(C))
        out_r.append(gr[a.track_rows])
        out_c.append(gc[a.plot_cols])
    rr, cc = np.concatenate(out_r), np.concatenate(out_c)
    order = np.argsort(rr, kind="stable")
    return rr[order], cc[order]


def takes_every_pair(associator: Associator) -> bool:
    """Whether ``associator`` takes every gated pair of a one-to-one set of pairs (GNN
    without an unassigned cost, and NN: the compiled one-to-one paths apply)."""
    return _plain_gnn(associator) or isinstance(associator, NearestNeighbour)


def _plain_gnn(associator: Associator) -> bool:
    """Whether ``associator`` is GNN without an unassigned cost (the most pairs, then
    the least cost: :mod:`~mudeca.association.gnn_kernel` sets up its solve)."""
    return isinstance(associator, GlobalNearestNeighbour) and associator.unassigned_cost is None


def _one_to_one(r: IntArray, c: IntArray) -> bool:
    """Rows strictly ascending (so, distinct) and columns distinct."""
    if r.size < 2:
        return True
    if not (r[1:] > r[:-1]).all():
        return False
    cs = np.sort(c)
    return bool((cs[1:] != cs[:-1]).all())


def _free(used: IntArray, n: int) -> IntArray:
    free = np.ones(n, dtype=bool)
    free[used] = False
    return np.flatnonzero(free)


def assign_pairs(
    associator: Associator, rows: ArrayLike, cols: ArrayLike, cost: ArrayLike,
    shape: tuple[int, int], gamma: float,
) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """``associator.assign(d2, d2 <= gamma)`` of a sparse cost: the pairs ``(rows, cols)`` only.

    The cost matrix ``d2`` is ``cost`` at the pairs and ``inf`` elsewhere.
    For :class:`GlobalNearestNeighbour` and :class:`NearestNeighbour` (which
    look at gated pairs only) the answer is theirs on the whole matrix, at the
    cost of the pairs rather than of ``T x P`` (:func:`_pairs_assignment`).

    Parameters
    ----------
    associator : Associator
    rows, cols : array_like of int, shape (k,)
        Track rows and plot columns of the pairs, each pair at most once.
    cost : array_like, shape (k,)
        The pairs' costs (NIS).
    shape : (int, int)
        ``(T, P)``: the tracks and plots of the scan.
    gamma : float
        The gate on ``cost``.

    Returns
    -------
    track_rows, plot_cols, unassigned_tracks, unassigned_plots : ndarray of int
        The assigned pairs by ascending track row; the rest, ascending.
    """
    T, P = shape
    rows = np.asarray(rows, dtype=np.intp)
    cols = np.asarray(cols, dtype=np.intp)
    cost = np.asarray(cost, dtype=float)
    if compiled.USE and _plain_gnn(associator):  # (the set-up compiled, scipy's solve)
        fast = gnn_kernel.gnn_pairs(rows, cols, cost, shape, gamma, _COMPACT_CELLS)
        if fast is not None:
            return fast
    g = cost <= gamma
    r, c = _pairs_assignment(associator, rows[g], cols[g], cost[g])
    return r, c, _free(r, T), _free(c, P)


def assign_pairs_confirmed_first(
    associator: Associator, rows: ArrayLike, cols: ArrayLike, cost: ArrayLike,
    shape: tuple[int, int], gamma: float, confirmed: ArrayLike,
) -> tuple[IntArray, IntArray, IntArray, IntArray]:
    """:func:`assign_confirmed_first` of a sparse cost: the pairs ``(rows, cols)`` only.

    As :func:`assign_pairs`, in two stages: the confirmed tracks first, then
    the tentative ones with the plots left.

    Parameters
    ----------
    associator : Associator
    rows, cols : array_like of int, shape (k,)
        Track rows and plot columns of the pairs, each pair at most once.
    cost : array_like, shape (k,)
        The pairs' costs (NIS).
    shape : (int, int)
        ``(T, P)``: the tracks and plots of the scan.
    gamma : float
        The gate on ``cost``.
    confirmed : array_like of bool, shape (T,)

    Returns
    -------
    track_rows, plot_cols, unassigned_tracks, unassigned_plots : ndarray of int
        As :func:`assign_confirmed_first`, in the whole scan's indices.
    """
    T, P = shape
    rows = np.asarray(rows, dtype=np.intp)
    cols = np.asarray(cols, dtype=np.intp)
    cost = np.asarray(cost, dtype=float)
    if compiled.USE and takes_every_pair(associator):  # (one-to-one stages: one pass)
        fast = pairs_kernel.one_to_one_confirmed_first(rows, cols, cost, shape, gamma,
                                                       np.asarray(confirmed, dtype=bool))
        if fast is not None:
            return fast
        if _plain_gnn(associator):  # (tracks compete: the set-up compiled, scipy's solve)
            fast = gnn_kernel.gnn_confirmed_first(rows, cols, cost, shape, gamma,
                                                  np.asarray(confirmed, dtype=bool),
                                                  _COMPACT_CELLS)
            if fast is not None:
                return fast
    conf = np.asarray(confirmed, dtype=bool)[rows]
    g = cost <= gamma
    s1 = g & conf
    r1, c1 = _pairs_assignment(associator, rows[s1], cols[s1], cost[s1])
    taken = np.zeros(P, dtype=bool)
    taken[c1] = True
    s2 = g & ~conf & ~taken[cols]
    r2, c2 = _pairs_assignment(associator, rows[s2], cols[s2], cost[s2])
    r, c = np.concatenate((r1, r2)), np.concatenate((c1, c2))
    order = np.argsort(r, kind="stable")
    r, c = r[order], c[order]
    return r, c, _free(r, T), _free(c, P)
