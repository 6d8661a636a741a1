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
(:mod:`bias.model`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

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
        pres = self.present
        if len(pres) == 0:
            return []
        codes = pres.astype(np.int64) @ (1 << np.arange(pres.shape[1], dtype=np.int64))
        out = []
        for code in np.unique(codes):
            members = tuple(int(s) for s in np.flatnonzero((code >> np.arange(pres.shape[1])) & 1))
            out.append((members, np.flatnonzero(codes == code)))
        return out

    def restrict(self, mask: NDArray[np.bool_]) -> Alignment:
        """Only the groups where ``mask`` is True."""
        return Alignment(self.anchor[mask], self.time[mask], self.i0[mask], self.i1[mask],
                         self.w[mask])


def _keys(label_rank: IntArray, t: NDArray[np.float64], t0: float, stride: float) -> NDArray:
    """A sortable scalar key per (target, time)."""
    return label_rank * stride + (t - t0)


def median_intervals(
    time: NDArray[np.float64], sensor: IntArray, labels: IntArray, n_sensors: int
) -> NDArray[np.float64]:
    """Median time between consecutive plots of one target, per sensor (NaN if none)."""
    out = np.full(n_sensors, np.nan)
    ok = labels >= 0
    for s in range(n_sensors):
        m = ok & (sensor == s)
        if m.sum() < 2:
            continue
        lab, t = labels[m], time[m]
        order = np.lexsort((t, lab))
        lab, t = lab[order], t[order]
        dt = np.diff(t)[np.diff(lab) == 0]
        dt = dt[dt > TIME_TOLERANCE]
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
    med = median_intervals(time, sensor, np.where(use, labels, -1), S)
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
