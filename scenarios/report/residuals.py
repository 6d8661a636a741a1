"""Residuals between radars: how far a radar's plots sit from the reference's, per plot.

For every plot of a non-reference radar ``i`` associated with a track that the
reference radar ``r`` also saw, the reference's position of that target at the
plot's time is interpolated linearly between the reference's two consecutive
plots of the same track that bracket it (both in the common frame,
``q = R_r g(z_r) + p_r``, the contract's section 2 and the paper's eqs. 10, 12
of DOI 10.12178/1001-0548.2020117), and expressed in radar ``i``'s polar
coordinates::

    zhat_i = h(R_i^T (q_r(t) - p_i))        residual = wrap(z_i - zhat_i)

Computed from the raw plots, the residual's mean is the relative bias of radar
``i`` (the bias that, subtracted from its plots, makes them agree with the
reference's uncompensated plots; the paper's eqs. 15-17); from the compensated
plots it is what the registration left over, zero on average when it worked.
Its spread is the two radars' noise (and the interpolation's error on
manoeuvres).  Nothing here reads truth: only the plots and the loop's track
labels.

With an ADS-B source as the reference (CONTRACT.md section 6) its reports of
the plot's aircraft take the reference's place (``q_r`` their reported
positions, the labels joint over tracks and aircraft), so the residuals are
each radar's against ADS-B: raw, their mean is the radar's absolute bias.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.adsb import adsb_points
from mudeca.tracker.measurement import cart_to_polar, wrap_angle
from mudeca.tracker.plots import PlotArrays, plot_geometry
from mudeca.tracker.sensors import SensorSet

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Bracketing reference plots further apart than this many times the reference's
#: typical revisit of a track (the median over its tracks) are not interpolated.
MAX_GAP_REVISITS = 3.0


@dataclass(frozen=True, eq=False)
class Residuals:
    """Residuals of one table of plots against the reference radar.

    Attributes
    ----------
    plot : ndarray of int, shape (n,)
        Index of the non-reference plot of each residual (into the plots given).
    sensor : ndarray of int, shape (n,)
        Its sensor (index into the :class:`~mudeca.tracker.sensors.SensorSet`).
    z : ndarray, shape (n, 3)
        That plot's ``(range m, azimuth rad, elevation rad)`` as used (NaN
        elevation for a 2-D radar).
    residual : ndarray, shape (n, 3)
        ``wrap(z_i - zhat_i)``: range (m), azimuth and elevation (rad); NaN
        elevation when radar ``i`` is 2-D.
    gap : ndarray, shape (n,)
        Time between the two bracketing reference plots (s).
    max_gap : float
        The largest bracket accepted (s).
    """

    plot: IntArray
    sensor: IntArray
    z: Array
    residual: Array
    gap: Array
    max_gap: float

    def __len__(self) -> int:
        return int(self.plot.size)

    def of(self, sensor: int) -> Residuals:
        """The residuals of one radar."""
        m = self.sensor == sensor
        return Residuals(self.plot[m], self.sensor[m], self.z[m], self.residual[m],
                         self.gap[m], self.max_gap)


def typical_revisit(time: Array, labels: IntArray) -> float:
    """Median time between consecutive plots of one track (s); NaN with none.

    Parameters
    ----------
    time : ndarray, shape (n,)
        Plot times (s) of one radar.
    labels : ndarray of int, shape (n,)
        Their track labels (``>= 0``).
    """
    if time.size < 2:
        return float("nan")
    order = np.lexsort((time, labels))
    dt = np.diff(time[order])
    same = labels[order][1:] == labels[order][:-1]
    dt = dt[same & (dt > 0)]
    return float(np.median(dt)) if dt.size else float("nan")


def between_radars(
    plots: PlotArrays,
    z: Array,
    labels: IntArray,
    sensors: SensorSet,
    max_gap: float | None = None,
) -> Residuals:
    """Residuals of every non-reference plot against the reference's plots of its track.

    Vectorised: the reference's plots are sorted by ``(track, time)`` and each
    non-reference plot finds its bracketing pair with one ``searchsorted``.

    Parameters
    ----------
    plots : PlotArrays
        The plots (their ``time``, ``sensor`` and ``altitude`` are used).
    z : ndarray, shape (N, 3)
        Polar values to use: ``plots.z`` (before compensation) or the
        compensated values (after).
    labels : ndarray of int, shape (N,)
        Track of each plot, ``-1`` for none.
    sensors : SensorSet
    max_gap : float, optional
        Largest time between the two bracketing reference plots (s); default
        :data:`MAX_GAP_REVISITS` times the reference's typical revisit.

    Returns
    -------
    Residuals
        Empty when no track has plots of the reference and another radar.
    """
    labels = np.asarray(labels, dtype=np.int64)
    ref = sensors.reference_index
    is_ref = (plots.sensor == ref) & (labels >= 0)
    other = (plots.sensor != ref) & (labels >= 0)
    empty = Residuals(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)),
                      np.zeros((0, 3)), np.zeros(0), float("nan"))
    if not is_ref.any() or not other.any():
        return empty
    if max_gap is None:
        max_gap = MAX_GAP_REVISITS * typical_revisit(plots.time[is_ref], labels[is_ref])
    if not np.isfinite(max_gap):
        return empty
    ri = np.flatnonzero(is_ref)
    oi = np.flatnonzero(other)
    # one sort key for (track, time): tracks apart by more than the whole time span
    t0 = float(plots.time.min())
    span = float(plots.time.max()) - t0 + 1.0
    key_r = labels[ri] * span + (plots.time[ri] - t0)
    order = np.argsort(key_r, kind="stable")
    ri, key_r = ri[order], key_r[order]
    key_o = labels[oi] * span + (plots.time[oi] - t0)
    hi = np.searchsorted(key_r, key_o, side="left")
    ok = (hi > 0) & (hi < ri.size)
    hi = np.where(ok, hi, 1)
    lo = hi - 1
    a, b = ri[lo], ri[hi]
    ok &= (labels[a] == labels[oi]) & (labels[b] == labels[oi])
    gap = plots.time[b] - plots.time[a]
    ok &= gap <= max_gap
    oi, a, b, gap = oi[ok], a[ok], b[ok], gap[ok]
    if oi.size == 0:
        return empty
    pair = np.concatenate((a, b))
    if sensors.reference.is_adsb:  # the reports' WGS-84 positions in the common frame
        q = adsb_points(plots.take(pair), sensors).q
    else:
        q = plot_geometry(plots.take(pair), sensors, z[pair]).q  # (2n, 3), common frame
    qa, qb = q[: a.size], q[a.size :]
    w = np.where(gap > 0, (plots.time[oi] - plots.time[a]) / np.where(gap > 0, gap, 1.0), 0.5)
    q_ref = qa + w[:, None] * (qb - qa)
    res = np.full((oi.size, 3), np.nan)
    zi = z[oi]
    for k, sen in enumerate(sensors):
        m = plots.sensor[oi] == k
        if not m.any():
            continue
        zhat = cart_to_polar(sen.to_sensor(q_ref[m]))
        d = zi[m] - zhat
        d[:, 1:] = wrap_angle(d[:, 1:])
        if not sen.is_3d:
            d[:, 2] = np.nan
        res[m] = d
    return Residuals(oi.astype(np.int64), plots.sensor[oi].astype(np.int64), zi, res, gap,
                     float(max_gap))


def residual_summary(res: Residuals) -> tuple[Array, Array, Array]:
    """Mean, its standard error and the median of each component (m, rad, rad).

    Returns
    -------
    mean, sem, median : ndarray, shape (3,)
        NaN for a component with no finite residual.
    """
    mean, sem, med = (np.full(3, np.nan) for _ in range(3))
    for c in range(3):
        v = res.residual[:, c]
        v = v[np.isfinite(v)]
        if v.size:
            mean[c], med[c] = float(v.mean()), float(np.median(v))
            sem[c] = float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else np.nan
    return mean, sem, med
