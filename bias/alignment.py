"""Time alignment: which plots of the same target, from different radars, go together.

Radars report asynchronously, so the paper's pair ``B(k) = A(k) X + V(k)``
(eq. 16) needs plots of one target brought to a common time.  We form
*groups*: an *anchor* plot and, for every other radar that saw the same
target around that time, its plots bracketing the anchor's time, to be
interpolated linearly (in the Cartesian sensor frame) to that time.

Anchors come from the slowest radar first (largest median interval between
plots of one target): the faster radar is the one interpolated, so each of
its plots enters few groups and the groups stay nearly independent.  Where
the slowest radar does not see the target, the next radar's plots become
anchors, so that a chain of radars with no target in common with the
reference still gets groups (``mode="joint"``).  Plots with a negative label
(unassociated) are ignored.

A partner that reports (mostly) at the anchor's times but missed one is not
interpolated across the miss: its bracketing plots are already exact partners
of the neighbouring groups, and re-using them would correlate the groups.
Between asynchronous radars of equal rate, each interpolated plot still
serves two consecutive groups (weights ``w`` and ``1 - w``); that correlation
(about 0.1-0.2 between neighbouring groups) is not modelled by the
independent-pair GLS and makes its covariance, and the pairwise bound, about
10-15 % optimistic.

Only labels, times and sensor numbers are read here; the geometry comes later
(:mod:`mudeca.bias.model`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mudeca.bias.screen_kernel import best_line_chi2
from mudeca.bias.segments_kernel import segment_groups
from mudeca.tracker import compiled
from mudeca.tracker.quantiles import chi2_ppf

IntArray = NDArray[np.int64]

#: Two plots closer in time than this (s) are taken as simultaneous.
TIME_TOLERANCE = 1e-6

#: Default bracketing interval, in units of the partner radar's median interval
#: (2.5: one missed detection is bridged, two are not).
DEFAULT_GAP_FACTOR = 2.5


@dataclass(frozen=True, eq=False)
class Alignment:
    """Groups of time-aligned plots.

    Attributes
    ----------
    anchor : ndarray of int, shape (G,)
        Plot index of each group's anchor.
    time : ndarray, shape (G,)
        The anchor's time.
    i0, i1 : ndarray of int, shape (G, S)
        For each sensor, the plot indices bracketing the anchor time (equal
        when the sensor has a plot at that time; the anchor itself in the
        anchor's column); -1 when the sensor is not in the group.
    w : ndarray, shape (G, S)
        Interpolation weight of ``i1``: the sensor's point at the anchor time
        is ``(1 - w) u[i0] + w u[i1]``.
    """

    anchor: IntArray
    time: NDArray[np.float64]
    i0: IntArray
    i1: IntArray
    w: NDArray[np.float64]

    @property
    def present(self) -> NDArray[np.bool_]:
        """``(G, S)``: which sensors are in each group."""
        return self.i0 >= 0

    def __len__(self) -> int:
        return int(self.anchor.shape[0])

    def patterns(self) -> list[tuple[tuple[int, ...], IntArray]]:
        """Groups sorted by membership: ``[(members, group indices), ...]``."""
        return _patterns(self.present)

    def entries(self, gidx: IntArray, s: int) -> tuple[IntArray, NDArray, IntArray]:
        """``(plot index, coefficient, position in gidx)`` of sensor ``s`` in groups ``gidx``.

        An exact partner or the anchor is one entry with coefficient 1; an
        interpolated partner two, with ``1 - w`` and ``w``.
        """
        i0, i1, w = self.i0[gidx, s], self.i1[gidx, s], self.w[gidx, s]
        pos = np.arange(gidx.size)
        two = (i0 != i1) & (w > 0)
        return (np.concatenate([i0, i1[two]]), np.concatenate([1.0 - np.where(two, w, 0.0),
                                                               w[two]]),
                np.concatenate([pos, pos[two]]))

    def used_plots(self) -> IntArray:
        """Indices of the plots that enter some group."""
        return np.unique(np.concatenate([self.i0[self.i0 >= 0], self.i1[self.i1 >= 0]]))

    def restrict(self, mask: NDArray[np.bool_]) -> Alignment:
        """Only the groups where ``mask`` is True."""
        return Alignment(self.anchor[mask], self.time[mask], self.i0[mask], self.i1[mask],
                         self.w[mask])


def _keys(label_rank: IntArray, t: NDArray[np.float64], t0: float, stride: float) -> NDArray:
    """A sortable scalar key per (target, time)."""
    return label_rank * stride + (t - t0)


def plot_intervals(
    time: NDArray[np.float64], sensor: IntArray, labels: IntArray, s: int
) -> NDArray[np.float64]:
    """Times between consecutive plots of one target from sensor ``s`` (longer than
    :data:`TIME_TOLERANCE`), target by target: what :func:`median_intervals` takes the
    median of."""
    m = (labels >= 0) & (sensor == s)
    if m.sum() < 2:
        return np.zeros(0)
    lab, t = labels[m], time[m]
    order = np.lexsort((t, lab))
    lab, t = lab[order], t[order]
    dt = np.diff(t)[np.diff(lab) == 0]
    return dt[dt > TIME_TOLERANCE]


def median_intervals(
    time: NDArray[np.float64], sensor: IntArray, labels: IntArray, n_sensors: int
) -> NDArray[np.float64]:
    """Median time between consecutive plots of one target, per sensor (NaN if none)."""
    out = np.full(n_sensors, np.nan)
    for s in range(n_sensors):
        dt = plot_intervals(time, sensor, labels, s)
        if dt.size:
            out[s] = float(np.median(dt))
    return out


def align(
    time: NDArray[np.float64],
    sensor: IntArray,
    labels: IntArray,
    n_sensors: int,
    max_gap: float | None = None,
    sensors_allowed: NDArray[np.bool_] | None = None,
    intervals: NDArray[np.float64] | None = None,
) -> Alignment:
    """Form groups of time-aligned plots of the same target.

    Parameters
    ----------
    time, sensor, labels : ndarray, shape (N,)
        Plot times (s), sensor indices and target labels (negative: unused).
    n_sensors : int
        Number of sensors ``S``.
    max_gap : float, optional
        Longest bracketing interval (s) across which a partner radar is
        interpolated.  Default: 2.5 times that radar's median interval.
    sensors_allowed : ndarray of bool, shape (S,), optional
        Use only these sensors (for pairwise, each-against-the-reference solves).
    intervals : ndarray, shape (S,), optional
        Each sensor's median plot interval (:func:`median_intervals`), when
        computed over more plots than these (the same groups for a subset of
        the targets as for all of them); default: from these plots.

    Returns
    -------
    Alignment
        Groups with at least two sensors.
    """
    time = np.asarray(time, dtype=float)
    sensor = np.asarray(sensor, dtype=np.int64)
    labels = np.asarray(labels, dtype=np.int64)
    S = n_sensors
    use = labels >= 0
    if sensors_allowed is not None:
        use &= np.asarray(sensors_allowed, dtype=bool)[sensor]
    empty = Alignment(
        np.zeros(0, np.int64), np.zeros(0), np.zeros((0, S), np.int64),
        np.zeros((0, S), np.int64), np.zeros((0, S)),
    )
    if use.sum() < 2:
        return empty
    med = (median_intervals(time, sensor, np.where(use, labels, -1), S) if intervals is None
           else np.asarray(intervals, dtype=float))
    gaps = np.where(np.isfinite(med), DEFAULT_GAP_FACTOR * med, np.inf)
    if max_gap is not None:
        gaps = np.full(S, float(max_gap))
    _, label_rank = np.unique(labels, return_inverse=True)
    label_rank = label_rank.astype(np.int64)
    t_min, t_max = float(time[use].min()), float(time[use].max())
    stride = (t_max - t_min) + 10.0 * float(np.nanmax(np.append(med, 1.0))) + 10.0
    keys = _keys(label_rank, time, t_min, stride)

    # Per-sensor plot lists sorted by (target, time).
    per_sensor: list[IntArray] = []
    for s in range(S):
        idx = np.flatnonzero(use & (sensor == s))
        per_sensor.append(idx[np.argsort(keys[idx], kind="stable")])

    # Greedy anchors: slowest sensor first, then fill in what it does not cover.
    half = 0.5 * np.where(np.isfinite(med), med, 0.0)
    order = sorted(range(S), key=lambda s: (-(med[s] if np.isfinite(med[s]) else -1.0), s))
    anchors: list[IntArray] = []
    acc_keys = np.zeros(0)
    acc_half = np.zeros(0)
    for s in order:
        cand = per_sensor[s]
        if cand.size == 0:
            continue
        if acc_keys.size:
            ck = keys[cand]
            pos = np.searchsorted(acc_keys, ck)
            covered = np.zeros(cand.size, dtype=bool)
            for nb in (pos - 1, pos):
                ok = (nb >= 0) & (nb < acc_keys.size)
                nbc = np.clip(nb, 0, acc_keys.size - 1)
                d = np.abs(acc_keys[nbc] - ck)
                covered |= ok & (d < acc_half[nbc] + TIME_TOLERANCE)
            cand = cand[~covered]
        anchors.append(cand)
        acc_keys = np.concatenate([acc_keys, keys[cand]])
        acc_half = np.concatenate([acc_half, np.full(cand.size, half[s])])
        o = np.argsort(acc_keys, kind="stable")
        acc_keys, acc_half = acc_keys[o], acc_half[o]
    anchor = np.concatenate(anchors) if anchors else np.zeros(0, np.int64)
    anchor = anchor[np.argsort(time[anchor], kind="stable")]
    G = anchor.size
    ak, at, alab = keys[anchor], time[anchor], labels[anchor]
    i0 = np.full((G, S), -1, dtype=np.int64)
    i1 = np.full((G, S), -1, dtype=np.int64)
    w = np.zeros((G, S))
    asens = sensor[anchor]
    for s in range(S):
        own = asens == s
        i0[own, s] = anchor[own]
        i1[own, s] = anchor[own]
        idx = per_sensor[s]
        if idx.size == 0:
            continue
        sk, st, slab = keys[idx], time[idx], labels[idx]
        other = ~own
        pos = np.searchsorted(sk, ak - TIME_TOLERANCE)
        n = idx.size
        pc = np.clip(pos, 0, n - 1)
        exact = other & (pos < n) & (slab[pc] == alab) & (np.abs(st[pc] - at) <= TIME_TOLERANCE)
        lo = np.clip(pos - 1, 0, n - 1)
        bracket = (
            other & ~exact & (pos >= 1) & (pos < n)
            & (slab[lo] == alab) & (slab[pc] == alab)
            & (st[pc] - st[lo] <= gaps[s] + TIME_TOLERANCE)
        )
        i0[exact, s] = idx[pc[exact]]
        i1[exact, s] = idx[pc[exact]]
        # A mostly synchronous partner that missed a detection: interpolating across
        # the miss would re-use plots that are exact partners of neighbouring groups
        # (correlated groups, overconfident covariance) -- leave that partner out.
        used = np.zeros(n, dtype=bool)
        used[pc[exact]] = True
        used[np.searchsorted(sk, ak[own])] = True  # the sensor's own anchors
        bracket &= ~(used[lo] | used[pc])
        i0[bracket, s] = idx[lo[bracket]]
        i1[bracket, s] = idx[pc[bracket]]
        span = st[pc[bracket]] - st[lo[bracket]]
        w[bracket, s] = (at[bracket] - st[lo[bracket]]) / span
    keep = (i0 >= 0).sum(axis=1) >= 2
    return Alignment(anchor[keep], at[keep], i0[keep], i1[keep], w[keep])


#: Default segment length, in units of the slowest radar's median plot interval.
SEGMENT_FACTOR = 3.0

#: Fraction of a segment within which a time below a boundary counts as on it:
#: above the rounding of times near 1.7e9 s (2.4e-7 s) for segments down to 0.3 s.
SEGMENT_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class Segments:
    """Groups of plots of one target in one short time segment (each plot used once).

    Within a segment each radar's plots are reduced to one point, the
    least-squares straight-line fit through them evaluated at the group
    time ``t*`` (a target moves at nearly constant velocity over a segment):
    ``y = sum_j c_j q_j`` with ``c_j = 1/n + (t* - tbar)(t_j - tbar) / S_tt``.
    Because no plot serves two groups, the groups are independent and the
    pairwise information ``sum A^T W A`` is the bound of the data, also for
    asynchronous radars of equal rate (where interpolation would share plots
    between neighbouring groups).

    Attributes
    ----------
    time : ndarray, shape (G,)
        Group times ``t*``.
    present : ndarray of bool, shape (G, S)
        Which radars are in each group.
    e_group, e_sensor, e_plot : ndarray of int, shape (E,)
        One entry per plot used: its group, sensor and plot index, sorted by
        (group, sensor).
    e_coef : ndarray, shape (E,)
        Its coefficient ``c_j`` (coefficients of one member sum to 1).
    """

    time: NDArray[np.float64]
    present: NDArray[np.bool_]
    e_group: IntArray
    e_sensor: IntArray
    e_plot: IntArray
    e_coef: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def patterns(self) -> list[tuple[tuple[int, ...], IntArray]]:
        """Groups sorted by membership: ``[(members, group indices), ...]``."""
        return _patterns(self.present)

    def restrict(self, mask: NDArray[np.bool_]) -> Segments:
        """Only the groups where ``mask`` is True."""
        mask = np.asarray(mask, dtype=bool)
        new = np.cumsum(mask) - 1
        keep = mask[self.e_group]
        return Segments(self.time[mask], self.present[mask], new[self.e_group[keep]],
                        self.e_sensor[keep], self.e_plot[keep], self.e_coef[keep])

    def entries(self, gidx: IntArray, s: int) -> tuple[IntArray, NDArray, IntArray]:
        """``(plot index, coefficient, position in gidx)`` of sensor ``s`` in groups ``gidx``
        (ascending, distinct)."""
        ptr = self.__dict__.get("_ptr")
        if ptr is None:
            ptr = np.searchsorted(self.e_group, np.arange(len(self) + 1))
            object.__setattr__(self, "_ptr", ptr)
        if gidx.size == len(self) and ptr[-1] == self.e_group.size:
            # every group, in order (one membership pattern): every entry, as below
            sel = self.e_sensor == s
            return self.e_plot[sel], self.e_coef[sel], self.e_group[sel]
        starts, lens = ptr[gidx], ptr[gidx + 1] - ptr[gidx]
        offs = np.cumsum(lens) - lens
        idx = np.arange(lens.sum()) - np.repeat(offs - starts, lens)
        pos = np.repeat(np.arange(gidx.size), lens)
        sel = self.e_sensor[idx] == s
        return self.e_plot[idx[sel]], self.e_coef[idx[sel]], pos[sel]

    def used_plots(self) -> IntArray:
        """Indices of the plots that enter some group."""
        return np.unique(self.e_plot)

    @staticmethod
    def concat(parts: list[Segments]) -> Segments:
        """Groups of several segmentations, one after the other (re-sorted by time)."""
        off = np.cumsum([0] + [len(p) for p in parts[:-1]])
        time = np.concatenate([p.time for p in parts])
        present = np.concatenate([p.present for p in parts])
        eg = np.concatenate([p.e_group + o for p, o in zip(parts, off, strict=True)])
        es = np.concatenate([p.e_sensor for p in parts])
        ep = np.concatenate([p.e_plot for p in parts])
        ec = np.concatenate([p.e_coef for p in parts])
        o = np.argsort(time, kind="stable")
        inv = np.empty_like(o)
        inv[o] = np.arange(o.size)
        eg = inv[eg]
        order = np.lexsort((ep, es, eg))
        return Segments(time[o], present[o], eg[order], es[order], ep[order], ec[order])


def _patterns(pres: NDArray[np.bool_]) -> list[tuple[tuple[int, ...], IntArray]]:
    if len(pres) == 0:
        return []
    if pres.all():  # (one pattern, every sensor: as below)
        return [(tuple(range(pres.shape[1])), np.arange(len(pres)))]
    codes = pres.astype(np.int64) @ (1 << np.arange(pres.shape[1], dtype=np.int64))
    out = []
    for code in np.unique(codes):
        members = tuple(int(s) for s in np.flatnonzero((code >> np.arange(pres.shape[1])) & 1))
        out.append((members, np.flatnonzero(codes == code)))
    return out


def segment_index(time: ArrayLike, segment: float, origin: float = 0.0) -> IntArray:
    """Index ``k`` of the segment ``[origin + k segment, origin + (k + 1) segment)`` of each time.

    The grid is anchored to the data (``origin``: the first plot's time), so
    that shifting every time by a constant changes nothing.  The one rounding
    rule (a plot on a boundary, up to the rounding of epoch-sized times --
    ``SEGMENT_TOLERANCE`` of a segment -- belongs to the later segment) shared
    by :func:`align_segments` and the streaming estimators that cut data at
    segment boundaries.
    """
    rel = (np.asarray(time, dtype=float) - origin) / segment
    return np.floor(rel + SEGMENT_TOLERANCE).astype(np.int64)


def default_segment(
    time: NDArray[np.float64], sensor: IntArray, labels: IntArray, n_sensors: int
) -> float | None:
    """:data:`SEGMENT_FACTOR` times the largest median plot interval (None without data).

    Rounded to the microsecond: intervals taken between epoch-sized times
    (1.7e9 s) carry their rounding (2.4e-7 s), which a segment grid of a few
    hundred segments would add up across its boundaries.
    """
    med = median_intervals(time, sensor, labels, n_sensors)
    if not np.any(np.isfinite(med)):
        return None
    return round(SEGMENT_FACTOR * float(np.nanmax(med)), 6)


def align_segments(
    time: NDArray[np.float64],
    sensor: IntArray,
    labels: IntArray,
    n_sensors: int,
    segment: float | None = None,
    sensors_allowed: NDArray[np.bool_] | None = None,
    origin: float | None = None,
) -> Segments:
    """Cut each target's plots into segments and form one group per segment.

    Parameters
    ----------
    time, sensor, labels : ndarray, shape (N,)
        Plot times (s), sensor indices and target labels (negative: unused).
    n_sensors : int
    segment : float, optional
        Segment length (s); segments are ``[k segment, (k + 1) segment)``.
        Default: :data:`SEGMENT_FACTOR` times the largest median plot interval,
        so the slowest radar has about three plots per segment.
    sensors_allowed : ndarray of bool, shape (S,), optional
        Use only these sensors.
    origin : float, optional
        Start of the segment grid (s); default the earliest of ``time``.  A
        streaming caller passes the first time it saw, so that every subset of
        its data is cut on the same grid.

    Returns
    -------
    Segments
        Groups with at least two radars, each with at least two plots at
        distinct times in the segment (a radar's lone plot in a segment is
        not used).
    """
    time = np.asarray(time, dtype=float)
    sensor = np.asarray(sensor, dtype=np.int64)
    labels = np.asarray(labels, dtype=np.int64)
    S = n_sensors
    use = labels >= 0
    if sensors_allowed is not None:
        use &= np.asarray(sensors_allowed, dtype=bool)[sensor]
    empty = Segments(np.zeros(0), np.zeros((0, S), bool), np.zeros(0, np.int64),
                     np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    idx = np.flatnonzero(use)
    if idx.size < 4:
        return empty
    if segment is None:
        segment = default_segment(time, sensor, np.where(use, labels, -1), S)
        if segment is None:
            return empty
    # boundaries origin + k segment: the same plots fall in the same segment whatever
    # subset of the data is aligned (streaming passes its origin)
    t0 = float(time.min()) if origin is None else float(origin)
    if compiled.USE:  # (the same in one compiled pass)
        got = segment_groups(time, sensor, labels, idx, S, segment, t0, SEGMENT_TOLERANCE,
                             TIME_TOLERANCE)
        if got is not None:
            return Segments(*got) if got else empty
    t, s, lab = time[idx], sensor[idx], labels[idx]
    seg = segment_index(t, segment, t0)
    t = t - t0  # centroids and line fits in time since the origin: exact for epoch times
    seg -= seg.min()
    span = int(seg.max()) + 1
    # cells: (target, segment, sensor), in the order of the labels (their ranks when the
    # labels themselves would overflow the key)
    lab_r = (lab if int(lab.max()) < (1 << 62) // (span * S)
             else np.unique(lab, return_inverse=True)[1])
    cell_key = (lab_r * span + seg) * S + s
    cells, cell = np.unique(cell_key, return_inverse=True)
    n = np.bincount(cell).astype(float)
    tbar = np.bincount(cell, weights=t) / n
    dev = t - tbar[cell]
    stt = np.bincount(cell, weights=dev * dev)
    ok_cell = (n >= 2) & (stt > TIME_TOLERANCE**2)
    group_key = cells // S  # (ascending, as the cells: its unique inverse is a running count)
    grp_of_cell = np.zeros(cells.size, dtype=np.int64)
    np.cumsum(group_key[1:] != group_key[:-1], out=grp_of_cell[1:])
    n_grp = grp_of_cell[-1] + 1
    n_members = np.bincount(grp_of_cell, weights=ok_cell.astype(float), minlength=n_grp)
    good_grp = n_members >= 2
    ok_cell &= good_grp[grp_of_cell]
    if not np.any(ok_cell):
        return empty
    # group time: mean of its members' centroid times
    t_star = (np.bincount(grp_of_cell, weights=np.where(ok_cell, tbar, 0.0), minlength=n_grp)
              / np.maximum(n_members, 1))
    keep_g = np.flatnonzero(good_grp)
    new_g = np.full(n_grp, -1, dtype=np.int64)
    new_g[keep_g] = np.arange(keep_g.size)
    # entries
    e_ok = ok_cell[cell]
    ecell = cell[e_ok]
    eg = new_g[grp_of_cell[ecell]]
    ts = t_star[grp_of_cell[ecell]]
    coef = 1.0 / n[ecell] + (ts - tbar[ecell]) * dev[e_ok] / stt[ecell]
    es = s[e_ok]
    ep = idx[e_ok]
    present = np.zeros((keep_g.size, S), dtype=bool)
    present[eg, es] = True
    # groups in time order
    gt = t_star[keep_g]
    o = np.argsort(gt, kind="stable")
    inv = np.empty_like(o)
    inv[o] = np.arange(o.size)
    eg = inv[eg]
    # sorted by (group, sensor, plot): the plots are ascending already (each used once)
    order = np.argsort(eg * S + es, kind="stable")
    return Segments(gt[o] + t0, present[o], eg[order], es[order], ep[order], coef[order])


#: Along-track acceleration allowed for in :func:`screen_labels` (m/s^2): a manoeuvre,
#: or the curvature of a straight flight seen in polar coordinates close to a radar.
SCREEN_ACCELERATION = 30.0


def screen_labels(
    time: NDArray[np.float64],
    sensor: IntArray,
    z: NDArray[np.float64],
    labels: IntArray,
    sigma: NDArray[np.float64],
    probability: float = 0.999,
    acceleration: float = SCREEN_ACCELERATION,
    causal: bool = False,
    return_order: bool = False,
) -> IntArray | tuple[IntArray, IntArray]:
    """Labels with the plots that do not fit their own track in their radar removed (-1).

    A wrong association (a plot of another aircraft, or clutter, given this
    target's label) spoils the whole segment it falls in, and with it the
    group, which the chi-square rejection of the solve then leaves out with
    all its good plots.  Checked here instead, plot by plot: each plot of a
    target in one radar is predicted from its neighbours in time on the same
    track, by the straight lines through ``(i-2, i-1)``, ``(i-1, i+1)`` and
    ``(i+1, i+2)`` (those that exist), and left out when *no* prediction
    comes within the chi-square quantile ``probability`` (2 or 3 dof) of the
    residual's variance: the noise of the three plots
    (``sigma^2 (1 + c_a^2 + c_b^2)`` for the line's coefficients) and the
    prediction error of an ``acceleration`` over the interval,
    ``(a |t - t_a| |t - t_b| / 2)^2`` in metres (angles times the range).  A
    good plot is predicted by a line through two good neighbours unless both
    its direct neighbours are wrong; a wrong one by none.  Tracks of fewer
    than three plots are not checked, and a track more than a third of whose
    plots fail (revisits too sparse for straight lines, say) is left as it is.

    ``causal``: each plot is judged by its predecessors only, the lines through
    ``(i-2, i-1)``, ``(i-3, i-1)`` and ``(i-3, i-2)`` (one wrong predecessor
    leaves one good line), and the third-of-a-track rule is not applied, so
    that a streaming caller that keeps the last three plots of every track as
    context gets the same decisions whatever the batches (the ``ekf``).

    Parameters
    ----------
    time, sensor : ndarray, shape (N,)
        Plot times (s) and sensor indices.
    z : ndarray, shape (N, 3)
        Polar plots (m, rad, rad); NaN elevation for 2-D radars.
    labels : ndarray of int, shape (N,)
        Target labels (negative: unused).
    sigma : ndarray, shape (S, 3)
        Each radar's noise standard deviations (m, rad, rad).
    probability : float
        Quantile of the test.
    acceleration : float
        Allowed acceleration, m/s^2.
    return_order : bool
        Also return the indices of the labelled plots by label, sensor and time.

    Returns
    -------
    ndarray of int
        A copy of ``labels`` with the plots that fail set to -1 (and, with
        ``return_order``, that order).
    """
    labels = np.asarray(labels, dtype=np.int64)
    out = labels.copy()
    idx = np.flatnonzero(labels >= 0)
    order = idx[np.lexsort((time[idx], sensor[idx], labels[idx]))]
    if idx.size < 3:
        return (out, order) if return_order else out
    t, s, lab = time[order], sensor[order], labels[order]
    zz = z[order]
    sig = np.asarray(sigma, float)[s]
    m3 = np.isfinite(zz[:, 2]) & (sig[:, 2] > 0)
    pairs = ((-2, -1), (-3, -1), (-3, -2)) if causal else ((-2, -1), (-1, 1), (1, 2))
    best = best_line_chi2(t, s, lab, zz, sig, m3, pairs, acceleration, TIME_TOLERANCE)
    thr = np.where(m3, chi2_ppf(float(probability), 3), chi2_ppf(float(probability), 2))
    checked = np.isfinite(best)
    bad = checked & (best > thr)
    if not bad.any() or causal:
        out[order[bad]] = -1
        return (out, order) if return_order else out
    # tracks where the straight lines do not fit (too many fail) are left alone
    key = lab * (int(s.max()) + 1) + s
    _, tr = np.unique(key, return_inverse=True)
    n_chk = np.bincount(tr, weights=checked.astype(float))
    n_bad = np.bincount(tr, weights=bad.astype(float))
    bad &= (n_bad <= n_chk / 3.0)[tr]
    out[order[bad]] = -1
    return (out, order) if return_order else out
