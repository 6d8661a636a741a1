"""The ``ekf``'s tracks across chunk boundaries: stitched, and each filtered once, whole.

The ``ekf``'s estimate is a sum over tracks (:class:`~mudeca.bias.augmented.AugmentedEKF`:
``I = sum_k I_k``), and each track's term is its own filter's bias posterior over
the plots the loop gave that track.  A filter's answer depends on where it
starts: on 2-D radars a target's altitude and vertical velocity are hardly
observed (a plot's altitude places the filter at its first plot only), and a
filter may wander off in them, to the mirror altitude below the radar or beyond
(on the soak's terminal hour, 49 of 131 tracks end below the radar's plane), and
then lose the bias to the outlier gate.  A chunk's loop starts every track it
meets in its lead-in afresh; so did the first chunked ``ekf``, which summed each
chunk's tracks' information after the lead-in, and it differed from a single run
by 0.39 sqrt(CRLB) on the soak at 15-min chunks (truth labels: 0.41): its
restarted filters were other filters, with other information.  One aircraft's
track there was lost by the single run's filter 110 s after its start (altitude
from 5900 m to -6300 m, nearly half its plots gated out: no range information in the
next chunk), and kept by the chunk's restarted one (350 plots' worth).

So the tracks a boundary cuts are joined again, and each filtered once:

- a chunk's *edge* tracks are those the ekf was given plots of in the chunk's
  lead-in, or in the next chunk's lead-in (the last ``lead_in`` seconds of the
  chunk); the chunk hands back their plots and labels (:class:`TrackPieces`),
  and the information of its other tracks only;
- a track of chunk ``k`` with plots in its lead-in and the track of chunk
  ``k - 1`` that holds most of those plots are the same track when each is the
  other's most frequent partner there (:func:`stitch`);
- the stitched tracks take chunk ``k - 1``'s plots before chunk ``k`` begins and
  chunk ``k``'s after, as a single run's track would, and one more ``ekf`` filters
  them (:func:`edge_information`).

The chunks still run in parallel (only this last filtering, of the edge tracks'
plots, comes after them, and only the ``ekf``'s track filters run in it, not the
loop).  Given the same associations it gives the single run's numbers (to
rounding).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.protocol import AssociatedBatch, BiasEstimator
from mudeca.bias.solve import NormalEquations
from mudeca.tracker.plots import PlotArrays

__all__ = ["TrackPieces", "edge_information", "floored", "stitch", "track_equations"]


@dataclass(frozen=True)
class TrackPieces:
    """The plots a chunk's ``ekf`` was given on its edge tracks (see the module docstring).

    Attributes
    ----------
    index : ndarray of int, shape (n,)
        The plots' positions in the time-sorted recording, ascending.
    label : ndarray of int, shape (n,)
        The chunk's track label of each.
    """

    index: NDArray[np.int64]
    label: NDArray[np.int64]


def track_equations(labels: NDArray[np.int64], I: NDArray[np.float64],  # noqa: E741
                    i: NDArray[np.float64], slots: NDArray[np.int64], keep=None,
                    last_time: float = float("nan")) -> NormalEquations:
    """Sum tracks' bias information (:meth:`~mudeca.bias.augmented.AugmentedEKF.track_information`).

    Parameters
    ----------
    labels, I, i : ndarray
        Per track: label, information ``(K, p, p)`` and information vector ``(K, p)``.
    slots : ndarray of int
        The active slots the ``p`` columns stand for.
    keep : ndarray of bool, shape (K,), optional
        The tracks to sum (default all).
    last_time : float

    Returns
    -------
    NormalEquations
        ``H = sum I_k``, ``g = sum i_k``, ``n_groups`` the number of tracks summed.
    """
    keep = np.ones(len(labels), dtype=bool) if keep is None else np.asarray(keep, dtype=bool)
    ne = NormalEquations.empty(slots)
    ne.H = I[keep].sum(axis=0) if keep.any() else ne.H
    ne.g = i[keep].sum(axis=0) if keep.any() else ne.g
    ne.n_groups, ne.last_time = int(keep.sum()), float(last_time)
    return ne


def floored(ne: NormalEquations, floor: NDArray[np.float64]) -> NormalEquations:
    """``ne`` with the slots whose information ``H[a, a]`` is below ``floor[a]`` emptied.

    Removing the tracks' priors (``P_k^-1 - P0^-1``) leaves rounding where no
    track saw a slot; as the ``ekf``'s own estimate does, such a slot carries no
    information (its row, column and ``g`` zeroed) and stays undetermined.
    """
    weak = np.diagonal(ne.H) < floor
    out = NormalEquations.empty(ne.slots)
    out.H, out.g = ne.H.copy(), ne.g.copy()
    out.H[weak, :] = 0.0
    out.H[:, weak] = 0.0
    out.g[weak] = 0.0
    out.n_groups, out.last_time, out.chi2 = ne.n_groups, ne.last_time, ne.chi2
    return out


def _partners(a: NDArray[np.int64], b: NDArray[np.int64]) -> dict[int, int]:
    """For each label of ``a``, the label of ``b`` it shares most plots with (ties: the lower)."""
    pairs, counts = np.unique(np.c_[a, b], axis=0, return_counts=True)
    best: dict[int, tuple[int, int]] = {}
    for (x, y), n in zip(pairs.tolist(), counts.tolist(), strict=True):
        if n > best.get(x, (0, 0))[1]:  # (pairs ascending: the lower y wins a tie)
            best[x] = (y, n)
    return {x: y for x, (y, _) in best.items()}


def stitch(pieces: Sequence[TrackPieces | None], cuts: NDArray[np.int64], n: int
           ) -> NDArray[np.int64]:
    """One label per plot for the edge tracks, joined across the chunk boundaries.

    Parameters
    ----------
    pieces : sequence of TrackPieces or None
        Each chunk's (None: none).
    cuts : ndarray of int
        The chunks' first positions in the recording, and its length
        (:func:`~mudeca.scenarios.evaluation.chunked.chunk_cuts`).
    n : int
        Plots in the recording.

    Returns
    -------
    ndarray of int, shape (n,)
        A stitched track's label (0, 1, ... in the order of their first plots) on
        each plot it holds in its own chunk (before a chunk begins: the previous
        chunk's label, after: this one's); -1 elsewhere.
    """
    nodes: dict[tuple[int, int], int] = {}
    parent: list[int] = []

    def node(k: int, x: int) -> int:
        if (k, x) not in nodes:
            nodes[(k, x)] = len(parent)
            parent.append(len(parent))
        return nodes[(k, x)]

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    out = np.full(n, -1, dtype=np.int64)
    for k, pc in enumerate(pieces):
        if pc is None or pc.index.size == 0:
            continue
        own = (pc.index >= cuts[k]) & (pc.index < cuts[k + 1])
        out[pc.index[own]] = [node(k, x) for x in pc.label[own].tolist()]
        prev = pieces[k - 1] if k else None
        lead = ~own & (pc.index < cuts[k])
        if prev is None or not lead.any() or prev.index.size == 0:
            continue
        # the lead-in's plots that the previous chunk gave its own edge tracks too
        pos = np.searchsorted(prev.index, pc.index[lead])
        pos = np.minimum(pos, prev.index.size - 1)
        both = prev.index[pos] == pc.index[lead]
        mine, theirs = pc.label[lead][both], prev.label[pos[both]]
        if mine.size == 0:
            continue
        fwd, back = _partners(mine, theirs), _partners(theirs, mine)
        for x, y in fwd.items():
            if back.get(y) == x:  # each the other's most frequent partner: one track
                a, b = root(node(k, x)), root(node(k - 1, y))
                parent[max(a, b)] = min(a, b)
    held = out >= 0
    roots = np.array([root(a) for a in out[held].tolist()], dtype=np.int64)
    _, first = np.unique(roots, return_index=True)  # (held plots ascending: first plots)
    rank = np.empty(first.size, dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(first.size)
    out[held] = rank[np.unique(roots, return_inverse=True)[1]]
    return out


def edge_information(plots: PlotArrays, labels: NDArray[np.int64], cuts: NDArray[np.int64],
                     make_ekf: Callable[[], BiasEstimator]) -> list[NormalEquations]:
    """Filter the stitched edge tracks once; their information at the end of each chunk.

    Parameters
    ----------
    plots : PlotArrays
        The recording, time-sorted.
    labels : ndarray of int
        :func:`stitch`'s labels (-1: not an edge track's plot).
    cuts : ndarray of int
        The chunks' first positions, and the recording's length.
    make_ekf : callable
        Makes the (empty) ``ekf``, as a chunk's loop does.

    Returns
    -------
    list of NormalEquations
        Per chunk ``k``: the stitched tracks' information over their plots up to
        the end of chunk ``k`` (:func:`track_equations`, not floored).
    """
    ekf = make_ekf()
    out = []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        idx = a + np.flatnonzero(labels[a:b] >= 0)
        if idx.size:
            batch = plots.take(idx)
            ekf.update(AssociatedBatch(batch, labels[idx], float(batch.time[-1])))
        lab, I, i = ekf.track_information()  # noqa: E741
        out.append(track_equations(lab, I, i, ekf.slots,
                                   last_time=float(plots.time[max(b - 1, 0)])))
    return out
