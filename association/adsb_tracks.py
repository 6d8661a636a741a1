"""Which ADS-B aircraft each radar track is: track-to-ADS-B association by position.

A radar without Mode S gives no address, so its tracks (the closed loop's
labels) are matched to the ADS-B aircraft by where they are, the way radar
assessment tools associate ADS-B with radar tracks.  For track ``L`` and
aircraft ``a`` the horizontal distance of every plot ``i`` of ``L`` from
``a``'s ADS-B position at the plot's time (interpolated,
:func:`mudeca.tracker.adsb.adsb_at`),

    d_i = | (q_i - q_a(t_i))_{east, north} |,

is summarised by the plots within ``gate`` of the aircraft (``n`` of them) and
their median distance ``m``.  ``L`` is ``a`` when

- ``n >= min_points`` and ``n`` is at least ``min_share`` of ``L``'s plots
  within ``a``'s reporting span (a brief crossing is not an association);
- ``m`` is the smallest of ``L``'s candidates and the second smallest is more
  than ``m / ambiguity`` (else ``L`` is ambiguous and left out);
- no other track with a smaller ``m`` is ``a`` over an overlapping time span
  (one aircraft, one track at a time; a track that breaks gives successive
  tracks of one aircraft, which may overlap by :data:`OVERLAP` of the shorter).

A track whose plots carry addresses (a Mode S radar's) is the aircraft of the
majority of them, whatever the positions say: the radar's own association (and
when that aircraft has no ADS-B, the track has none either).

The gate is loose on purpose (5 km by default): the positions are those of
plots compensated only *relative* to one radar at first, so the whole
picture is still off by that radar's absolute bias (hundreds of metres to a
kilometre at long range), and a transponder with a faulty position source
must still be associated with its track so that the estimator can find and
exclude it (:mod:`mudeca.bias.adsb_check`), not silently lose it.  Deciding
by the median over the track's life, with the ratio test, keeps aircraft that
pass each other apart; aircraft flying closer than the remaining bias for
their whole overlap are ambiguous and left out.

A tracker can swap two tracks where aircraft cross; a swapped track is two
aircraft, one before the swap and one after.  So the units associated are
pieces of tracks (:func:`segment_labels`, :data:`SEGMENT` seconds each by
default), not whole tracks: each piece gets its own aircraft.

Candidate pairs come from a k-d tree over ADS-B reports in space and time
(:func:`_candidate_pairs`), and each aircraft's reports are sorted once, so the
cost grows with the plots and the reports, not with their product.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.adsb import AdsbPoints, adsb_at

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["OVERLAP", "SEGMENT", "TrackAddresses", "segment_labels", "track_addresses"]

#: Default length of the pieces of a track associated on their own (s).
SEGMENT = 120.0

#: Two tracks of one aircraft may overlap in time by this share of the shorter one.
OVERLAP = 0.25


@dataclass(frozen=True, eq=False)
class TrackAddresses:
    """The ADS-B aircraft of each associated track (see :func:`track_addresses`).

    Attributes
    ----------
    label : ndarray of int, shape (k,)
        Track labels that were associated.
    address : ndarray of int, shape (k,)
        Their aircraft's 24-bit address.
    n_points : ndarray of int, shape (k,)
        Plots of the track within the gate of the aircraft (for tracks
        associated by their own addresses: the plots carrying that address).
    distance : ndarray, shape (k,)
        Median horizontal distance of those plots from the aircraft's ADS-B, m.
    by_address : ndarray of bool, shape (k,)
        Associated by the radar's Mode S addresses rather than by position.
    n_ambiguous : int
        Tracks left out because two aircraft were about equally close.
    """

    label: IntArray
    address: IntArray
    n_points: IntArray
    distance: Array
    by_address: NDArray[np.bool_]
    n_ambiguous: int = 0

    def __len__(self) -> int:
        return int(self.label.size)

    def of(self, labels: NDArray) -> IntArray:
        """The address of each entry of ``labels`` (-1 for unassociated tracks and -1)."""
        lab = np.asarray(labels, dtype=np.int64)
        out = np.full(lab.shape, -1, dtype=np.int64)
        if self.label.size:
            order = np.argsort(self.label)
            keys = self.label[order]
            j = np.clip(np.searchsorted(keys, lab), 0, keys.size - 1)
            hit = (keys[j] == lab) & (lab >= 0)
            out[hit] = self.address[order][j[hit]]
        return out


def segment_labels(time: Array, labels: IntArray, length: float = SEGMENT) -> IntArray:
    """One label per piece of ``length`` seconds of each track (-1 stays -1).

    Piece ``k`` of track ``L`` holds its plots with ``t - t_L`` in ``[k length,
    (k + 1) length)``, ``t_L`` the track's first plot; the labels are numbered
    from 0 in the order of ``(L, k)``.
    """
    t = np.asarray(time, dtype=float)
    lab = np.asarray(labels, dtype=np.int64)
    if not (np.isfinite(length) and length > 0):
        raise ValueError(f"the segment length must be a positive number, got {length!r}")
    out = np.full(lab.shape, -1, dtype=np.int64)
    has = np.flatnonzero(lab >= 0)
    if has.size == 0:
        return out
    u, inv = np.unique(lab[has], return_inverse=True)
    first = np.full(u.size, np.inf)
    np.minimum.at(first, inv, t[has])
    k = np.floor((t[has] - first[inv]) / length).astype(np.int64)
    _, out[has] = np.unique(np.column_stack((inv, k)), axis=0, return_inverse=True)
    return out


def _group_median(keys: IntArray, values: Array) -> tuple[IntArray, IntArray, Array]:
    """Unique ``keys``, their counts and the median of ``values`` per key (vectorised)."""
    order = np.lexsort((values, keys))
    k, v = keys[order], values[order]
    uniq, start, count = np.unique(k, return_index=True, return_counts=True)
    lo = start + (count - 1) // 2
    hi = start + count // 2
    return uniq, count, 0.5 * (v[lo] + v[hi])


def _mode_s_tracks(labels: IntArray, plot_address: IntArray | None
                   ) -> tuple[IntArray, IntArray, IntArray]:
    """Tracks whose plots carry addresses: the majority address of each, and its count."""
    if plot_address is None:
        e = np.zeros(0, np.int64)
        return e, e, e
    has = (labels >= 0) & (plot_address >= 0)
    if not has.any():
        e = np.zeros(0, np.int64)
        return e, e, e
    pair = np.unique(np.stack((labels[has], plot_address[has])), axis=1, return_counts=True)
    (lab, addr), cnt = pair
    order = np.lexsort((-cnt, lab))  # per label, the most frequent address first
    lab, addr, cnt = lab[order], addr[order], cnt[order]
    first = np.flatnonzero(np.diff(lab, prepend=lab[0] - 1))
    return lab[first], addr[first], cnt[first]


def track_addresses(
    time: Array,
    q: Array,
    labels: IntArray,
    points: AdsbPoints,
    *,
    plot_address: IntArray | None = None,
    gate: float = 5000.0,
    min_points: int = 8,
    min_share: float = 0.5,
    ambiguity: float = 0.5,
    max_gap: float = 5.0,
) -> TrackAddresses:
    """Associate radar tracks with ADS-B aircraft (see the module docstring).

    Parameters
    ----------
    time : ndarray, shape (n,)
        Radar plot times, s.
    q : ndarray, shape (n, 3)
        Their common-frame positions (bias-compensated as well as known), m.
    labels : ndarray of int, shape (n,)
        Their track (-1: none; not associated).
    points : AdsbPoints
        The ADS-B reports (:func:`mudeca.tracker.adsb.adsb_points`); only
        usable reports with an address take part.
    plot_address : ndarray of int, shape (n,), optional
        The radar plots' own addresses (-1: none).
    gate : float
        Largest horizontal distance of a plot from an aircraft to count, m.
    min_points, min_share, ambiguity : see the module docstring.
    max_gap : float
        Largest gap between an aircraft's reports to interpolate across, s.

    Returns
    -------
    TrackAddresses
    """
    t = np.asarray(time, dtype=float)
    lab = np.asarray(labels, dtype=np.int64)
    if not (0.0 < ambiguity <= 1.0):
        raise ValueError(f"ambiguity must be in (0, 1], got {ambiguity!r}")
    ms_lab, ms_addr, ms_cnt = _mode_s_tracks(lab, plot_address)
    use = points.usable & (points.address >= 0)
    # (a track with an address is that aircraft, equipped or not: never matched by position)
    cand = np.flatnonzero((lab >= 0) & ~np.isin(lab, ms_lab) & np.isfinite(q[:, :2]).all(axis=1))
    equipped = np.isin(ms_addr, points.address[use])
    ms_lab, ms_addr, ms_cnt = ms_lab[equipped], ms_addr[equipped], ms_cnt[equipped]
    res_lab, res_addr, res_n, res_d = [ms_lab], [ms_addr], [ms_cnt], [np.full(ms_lab.size, np.nan)]
    n_amb = 0
    if use.any() and cand.size:
        rep = np.flatnonzero(use)
        rep = rep[np.lexsort((points.time[rep], points.address[rep]))]  # by aircraft, time
        pair = _candidate_pairs(points, rep, t, q, cand, gate, max_gap)
        uaddr, first = np.unique(points.address[rep], return_index=True)
        last = np.r_[first[1:], rep.size]
        pair = pair[np.argsort(pair[:, 1], kind="stable")]
        cut = np.flatnonzero(np.diff(pair[:, 1])) + 1
        L, A, N, D = [], [], [], []
        for block in np.split(pair, cut):  # (one per aircraft near a track)
            if block.size == 0:
                continue
            a, plots = int(block[0, 1]), block[:, 0]
            j = int(np.searchsorted(uaddr, a))
            qa, _, have = adsb_at(_subset(points, rep[first[j]:last[j]]), a, t[plots], max_gap)
            d = np.hypot(q[plots, 0] - qa[:, 0], q[plots, 1] - qa[:, 1])
            inside = have & (d <= gate)
            if not inside.any():
                continue
            u, cnt, med = _group_median(lab[plots][inside], d[inside])
            L.append(u)
            A.append(np.full(u.size, a, dtype=np.int64))
            N.append(cnt)
            D.append(med)
        if L:
            L, A, N, D = (np.concatenate(x) for x in (L, A, N, D))
            keep = N >= min_points
            L, A, N, D = L[keep], A[keep], N[keep], D[keep]
            span = _spans(points, A)
            keep = N >= min_share * _plots_within(t, lab, L, span)
            L, A, N, D = L[keep], A[keep], N[keep], D[keep]
            L, A, N, D, n_amb = _best_per_track(L, A, N, D, ambiguity)
            L, A, N, D = _one_track_at_a_time(t, lab, L, A, N, D, ms_lab, ms_addr)
            res_lab += [L]
            res_addr += [A]
            res_n += [N]
            res_d += [D]
    by = np.concatenate([np.ones(ms_lab.size, bool)] + [np.zeros(x.size, bool)
                                                         for x in res_lab[1:]])
    return TrackAddresses(np.concatenate(res_lab).astype(np.int64),
                          np.concatenate(res_addr).astype(np.int64),
                          np.concatenate(res_n).astype(np.int64),
                          np.concatenate(res_d).astype(float), by, n_amb)


#: Radar plots per k-d tree query (bounds the ``(plots, neighbours)`` index array).
QUERY_CHUNK = 65536

#: Nearest reports asked per plot and ADS-B source; an aircraft has a few in the query's
#: reach (at 1 s reports), so this leaves room for about ten aircraft within the gate of
#: one plot.
NEIGHBOURS = 64


def _candidate_pairs(points: AdsbPoints, rep: IntArray, t: Array, q: Array, cand: IntArray,
                     gate: float, max_gap: float) -> IntArray:
    """Unique ``(plot, address)`` pairs with a report near the plot in space and time.

    A k-d tree over ``(east, north, s time)`` with ``s = gate / (max_gap / 2)``
    and the reach ``sqrt(2) gate``: a report at the plot's time counts up to
    ``sqrt(2) gate`` away, one at the same place up to ``max_gap / sqrt(2)``
    seconds away (the exact distance decides later).
    """
    from scipy.spatial import cKDTree  # (only ADS-B needs it: not at every start-up)

    s = gate / (0.5 * max_gap)
    tree = cKDTree(np.column_stack((points.q[rep, :2], s * points.time[rep])))
    reach = np.sqrt(2.0) * gate
    # (several ADS-B sources report one aircraft several times over)
    k = int(min(rep.size, NEIGHBOURS * np.unique(points.sensor[rep]).size))
    out = []
    for c0 in range(0, cand.size, QUERY_CHUNK):
        c = cand[c0:c0 + QUERY_CHUNK]
        _, nb = tree.query(np.column_stack((q[c, :2], s * t[c])), k=k,
                           distance_upper_bound=reach)
        nb = np.asarray(nb).reshape(c.size, k)
        ok = nb < rep.size
        rows = np.repeat(np.arange(c.size), k)[ok.reshape(-1)]
        out.append(np.unique(np.column_stack((c[rows], points.address[rep[nb[ok]]])), axis=0))
    return np.concatenate(out) if out else np.zeros((0, 2), np.int64)


def _subset(points: AdsbPoints, idx: IntArray) -> AdsbPoints:
    """The reports ``idx`` of ``points`` (one aircraft's, for :func:`adsb_at`)."""
    return AdsbPoints(points.index[idx], points.sensor[idx], points.time[idx], points.q[idx],
                      points.C[idx], points.sigma_h[idx], points.sigma_v[idx],
                      points.usable[idx], points.address[idx])


def _spans(points: AdsbPoints, address: IntArray) -> Array:
    """First and last usable report time of each of ``address``, shape (k, 2)."""
    use = points.usable & (points.address >= 0)
    a, t = points.address[use], points.time[use]
    u, inv = np.unique(a, return_inverse=True)
    lo = np.full(u.size, np.inf)
    hi = np.full(u.size, -np.inf)
    np.minimum.at(lo, inv, t)
    np.maximum.at(hi, inv, t)
    j = np.searchsorted(u, address)
    return np.column_stack((lo[j], hi[j]))


def _plots_within(t: Array, lab: IntArray, L: IntArray, span: Array) -> IntArray:
    """Plots of each track ``L[j]`` with time in ``span[j]``."""
    has = lab >= 0
    order = np.lexsort((t[has], lab[has]))
    ls, ts = lab[has][order], t[has][order]
    start = np.searchsorted(ls, L, side="left")
    stop = np.searchsorted(ls, L, side="right")
    out = np.empty(L.size, dtype=np.int64)
    for j in range(L.size):  # (one per candidate pair, not per plot)
        seg = ts[start[j]:stop[j]]
        out[j] = np.searchsorted(seg, span[j, 1], "right") - np.searchsorted(seg, span[j, 0])
    return out


def _best_per_track(L, A, N, D, ambiguity: float):
    """Each track's closest aircraft, when the second closest is clearly farther."""
    if L.size == 0:
        return L, A, N, D, 0
    order = np.lexsort((D, L))
    L, A, N, D = L[order], A[order], N[order], D[order]
    first = np.flatnonzero(np.diff(L, prepend=L[0] - 1))
    nxt = first + 1
    has_second = np.zeros(first.size, bool)
    has_second[:-1] = nxt[:-1] < first[1:]
    has_second[-1] = nxt[-1] < L.size
    second = np.where(has_second, D[np.minimum(nxt, L.size - 1)], np.inf)
    clear = D[first] < ambiguity * second
    pick = first[clear]
    return L[pick], A[pick], N[pick], D[pick], int((~clear).sum())


def _one_track_at_a_time(t: Array, lab: IntArray, L, A, N, D, given_L=None, given_A=None):
    """Per aircraft, the closest tracks that do not overlap in time (nor the tracks
    ``given_L`` that their own addresses ``given_A`` associate)."""
    if L.size == 0:
        return L, A, N, D
    has = lab >= 0
    u, inv = np.unique(lab[has], return_inverse=True)
    lo = np.full(u.size, np.inf)
    hi = np.full(u.size, -np.inf)
    np.minimum.at(lo, inv, t[has])
    np.maximum.at(hi, inv, t[has])
    j = np.searchsorted(u, L)
    t0, t1 = lo[j], hi[j]
    gL = np.zeros(0, np.int64) if given_L is None else np.asarray(given_L, np.int64)
    gA = np.zeros(0, np.int64) if given_A is None else np.asarray(given_A, np.int64)
    g = np.searchsorted(u, gL)
    keep = np.zeros(L.size, bool)
    for a in np.unique(A):  # (one per aircraft)
        idx = np.flatnonzero(A == a)
        idx = idx[np.argsort(D[idx], kind="stable")]
        taken: list[tuple[float, float]] = [(float(lo[i]), float(hi[i])) for i in g[gA == a]]
        for i in idx:
            # (a track that breaks and its successor may overlap by a few revolutions)
            if all(min(t1[i], s1) - max(t0[i], s0) <= OVERLAP * min(t1[i] - t0[i], s1 - s0)
                   for s0, s1 in taken):
                keep[i] = True
                taken.append((t0[i], t1[i]))
    return L[keep], A[keep], N[keep], D[keep]
