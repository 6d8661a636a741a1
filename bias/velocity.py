"""Target velocity per plot from the labelled plots, for the clock-offset model.

A clock offset ``tau`` of a radar (CONTRACT.md section 6: a plot stamped ``t``
shows the target where it was at ``t - tau``) moves its plots by ``-v tau``, so
the model's clock column is the target's velocity ``v`` at the plot
(:func:`mudeca.bias.model.member_jacobian`).  :func:`label_velocity` estimates
it from the plots of the same label, in the closed loop (its track labels) as
with plots associated by other means (``--associate-by``).  Not the loop's track
velocities: a track filter's velocity leans on its latest plots, the very plots
of the group it would multiply, and that correlation biased the clock offset by
1.3-3.9 sqrt(CRLB) on the ``clock`` scenario (six seeds, all positive), where
the fit over a window centred on the plot agrees with the true velocities to
0.08 sqrt(CRLB) (truth-associated, six seeds).

The estimate is the pooled within-sensor slope of a straight-line fit over
the plots of the label within ``window`` seconds centred on the plot: each
sensor's points are centred on their own mean, so a constant offset between
radars (their not yet compensated relative bias) does not tilt the slope, and
each radar's clock offset only shifts its own mean.  Points are weighted by
the inverse trace of their common-frame covariance.  In a turn at rate
``omega`` the slope shrinks the speed by about ``(omega window)^2 / 40``
(a 3 deg/s turn and a 20 s window: 3 %); the clock column errs by as much while the
target turns, which leaves the estimate unbiased as long as the errors of the
velocity do not correlate with the noise of the plot it multiplies (a fit over
many plots: the plot's own weight in it is small).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.adsb import adsb_points
from mudeca.tracker.plots import PlotArrays, plot_geometry
from mudeca.tracker.sensors import TIME, SensorSet

Array = NDArray[np.float64]

#: Default window of the fit, seconds (at least this, and 2.5 revolutions of the slowest
#: radar in the data).
VELOCITY_WINDOW = 20.0

#: A velocity below this many of its own standard deviations counts as zero.
SIGNIFICANCE = 3.0

#: Neighbours taken at most on each side of a plot (bounds the cost, ``O(N K)``).
MAX_NEIGHBOURS = 48


def default_window(plots: PlotArrays, labels: NDArray, sensors: SensorSet) -> float:
    """``max(VELOCITY_WINDOW, 2.5 x`` the slowest radar's median revisit of a target)."""
    from mudeca.bias.alignment import median_intervals

    med = median_intervals(plots.time, plots.sensor, np.asarray(labels), len(sensors))
    med = med[np.isfinite(med)]
    return float(max(VELOCITY_WINDOW, 2.5 * med.max())) if med.size else VELOCITY_WINDOW


def label_velocity(
    plots: PlotArrays,
    labels: NDArray,
    sensors: SensorSet,
    window: float | None = None,
    z: Array | None = None,
) -> Array:
    """Common-frame velocity ``(N, 3)`` (m/s) at every plot from its label's plots.

    Parameters
    ----------
    plots : PlotArrays
    labels : ndarray of int, shape (N,)
        Target labels (negative: unassociated, velocity NaN).
    sensors : SensorSet
    window : float, optional
        Fit window (s), centred on each plot; default :func:`default_window`.
    z : ndarray, shape (N, 3), optional
        Polar values to use (compensated plots); default ``plots.z``.

    Returns
    -------
    ndarray, shape (N, 3)
        NaN where the label has fewer than two plots of one sensor at distinct
        times within the window.
    """
    labels = np.asarray(labels, dtype=np.int64)
    n = len(plots)
    out = np.full((n, 3), np.nan)
    if n == 0:
        return out
    if window is None:
        window = default_window(plots, labels, sensors)
    q, tr = common_points(plots, sensors, z)
    bad = ~(np.isfinite(tr) & np.isfinite(q).all(axis=1))  # (an unusable ADS-B report)
    w = np.where(bad, 0.0, 1.0 / np.maximum(np.where(bad, 1.0, tr), 1e-12))
    q[bad] = 0.0
    use = np.flatnonzero(labels >= 0)
    if use.size < 2:
        return out
    order = use[np.lexsort((plots.time[use], labels[use]))]
    t, lab, s = plots.time[order], labels[order], plots.sensor[order]
    qq, ww = q[order], w[order]
    m, S = order.size, len(sensors)
    half = 0.5 * float(window)
    # weighted moments per (plot, sensor of the neighbour): w, w dt, w dt^2, w q, w dt q
    W = np.zeros((m, S))
    Wt = np.zeros((m, S))
    Wtt = np.zeros((m, S))
    Wq = np.zeros((m, S, 3))
    Wtq = np.zeros((m, S, 3))
    base = np.arange(m)
    for off in range(-MAX_NEIGHBOURS, MAX_NEIGHBOURS + 1):
        j = base + off
        ok = (j >= 0) & (j < m)
        i = base[ok]
        j = j[ok]
        dt = t[j] - t[i]
        ok = (lab[j] == lab[i]) & (np.abs(dt) <= half)
        if not ok.any():
            if off > 0:
                break
            continue
        i, j, dt = i[ok], j[ok], dt[ok]
        sj, wj = s[j], ww[j]
        W[i, sj] += wj
        Wt[i, sj] += wj * dt
        Wtt[i, sj] += wj * dt * dt
        Wq[i, sj] += wj[:, None] * qq[j]
        Wtq[i, sj] += (wj * dt)[:, None] * qq[j]
    with np.errstate(invalid="ignore", divide="ignore"):
        Wsafe = np.where(W > 0, W, 1.0)
        stt = Wtt - Wt * Wt / Wsafe  # per sensor, centred on its own mean
        stq = Wtq - Wt[..., None] * Wq / Wsafe[..., None]
        stt_tot = stt.sum(axis=1)
        v = stq.sum(axis=1) / stt_tot[:, None]
    good = stt_tot > 1e-9 * max(1.0, half * half)
    v[~good] = np.nan
    # a velocity not significant against its own noise (per axis about 1 / (3 stt_tot)
    # with these weights) is taken as zero: a plot of a (nearly) still target says
    # nothing about a clock offset, and noise must not pass for motion
    with np.errstate(invalid="ignore", divide="ignore"):
        still = np.einsum("ij,ij->i", v, v) < SIGNIFICANCE**2 / np.where(good, stt_tot, 1.0)
    v[good & still] = 0.0
    out[order] = v
    return out


def common_points(plots: PlotArrays, sensors: SensorSet, z: Array | None = None
                  ) -> tuple[Array, Array]:
    """Every plot in the common frame ``(N, 3)`` and the trace of its covariance ``(N,)``.

    Radar plots through the measurement model (at ``z``, default ``plots.z``),
    ADS-B reports at their reported positions (NaN for an unusable NACp 0).
    """
    n = len(plots)
    q = np.full((n, 3), np.nan)
    tr = np.full(n, np.nan)
    adsb = sensors.is_adsb[plots.sensor] if n else np.zeros(0, dtype=bool)
    radar = np.flatnonzero(~adsb)
    if radar.size:
        zz = plots.z if z is None else z
        sub = plots.take(radar)
        geo = plot_geometry(sub, sensors, zz[radar])
        q[radar] = geo.q
        tr[radar] = np.einsum("iin->n", geo.Cc)
    if adsb.any():
        pts = adsb_points(plots, sensors)
        q[pts.index] = pts.q
        tr[pts.index] = np.einsum("nii->n", pts.C)
    return q, tr


def needs_velocity(sensors: SensorSet) -> bool:
    """Whether some non-reference sensor estimates a clock offset."""
    return any("time" in s.bias_components for s in sensors if not s.reference)


def with_label_velocity(plots: PlotArrays, labels: NDArray, sensors: SensorSet,
                        matrix: Array | None = None) -> PlotArrays:
    """``plots`` with :func:`label_velocity` filled in where they have none.

    A no-op when no sensor estimates a clock offset; velocities already there
    (the loop's track velocities) are kept.  ``matrix``: the current bias
    estimate ``(S, STRIDE)``; the fit then uses the plots compensated for their
    polar offsets and range gain (a radar's azimuth offset turns the slope of its
    plots by as much, 0.1 deg: 0.4 m/s at 250 m/s).
    """
    if not needs_velocity(sensors):
        return plots
    lab = np.asarray(labels) >= 0
    if plots.velocity is not None and np.isfinite(plots.velocity[lab]).all():
        return plots
    z = None
    if matrix is not None:
        from mudeca.bias.compensation import compensate

        X = np.array(matrix, dtype=float)
        X[:, TIME:] = 0.0  # (a clock offset moves a radar's plots, not their slope)
        z = compensate(plots, X)
    v = label_velocity(plots, labels, sensors, z=z)
    if plots.velocity is not None:
        have = np.isfinite(plots.velocity).all(axis=1)
        v[have] = plots.velocity[have]
    return plots.with_velocity(v)
