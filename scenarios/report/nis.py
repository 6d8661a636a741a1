"""Track-filter NIS: each track's compensated plots re-filtered after the run.

The closed loop does not keep its innovations, so the report re-runs a track
filter (:class:`~mudeca.tracker.ekf.BatchEKF`, the loop's own) over each
associated track's compensated plots in time order and records, for every plot
after a short start, the normalised innovation squared

    NIS = nu^T S^-1 nu,   nu = wrap(z - h(x)),   S = H P H^T + R

with ``R`` the radar's stated noise alone.  When the compensated plots of all
radars agree with each other and with their stated noise, and the target moves
as the model allows, NIS follows a chi-square law with ``m`` degrees of
freedom (``m = 3`` for a 3-D radar, 2 for a 2-D one): its mean is ``m``.  A
residual bias between radars, a wrong noise figure or manoeuvres beyond the
model show as NIS above the band.

The filter is vectorised over tracks: step ``k`` updates the ``k``-th plot of
every track at once (grouped by radar), so the cost is linear in the number of
plots with a Python overhead per step and radar.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from mudeca.tracker.ekf import BatchEKF, measurement_noise, measurement_residual
from mudeca.tracker.plots import PlotArrays, plot_geometry
from mudeca.tracker.sensors import SensorSet
from mudeca.tracker.track_rules import Initiator

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Plots at the start of each track whose NIS is not recorded (the velocity is
#: still being learnt from the first plots).
BURN_IN = 5

#: Square root of the acceleration spectral density of the re-filtering, m/s^1.5
#: (continuous white noise: the same for any spacing of the plots in time).
ACCEL_PSD = 25.0


@dataclass(frozen=True, eq=False)
class TrackNIS:
    """NIS of the re-filtered tracks, one value per recorded plot.

    Attributes
    ----------
    plot : ndarray of int, shape (n,)
        Index of the plot (into the plots given).
    sensor : ndarray of int, shape (n,)
        Its radar.
    time : ndarray, shape (n,)
        Its time (s).
    nis : ndarray, shape (n,)
        ``nu^T S^-1 nu``.
    dof : ndarray of int, shape (n,)
        Degrees of freedom: the radar's number of measured components.
    """

    plot: IntArray
    sensor: IntArray
    time: Array
    nis: Array
    dof: IntArray

    def __len__(self) -> int:
        return int(self.plot.size)


def chi2_band(dof: int, probability: float = 0.95) -> tuple[float, float]:
    """Two-sided ``probability`` interval of a chi-square variable with ``dof`` dof."""
    a = 0.5 * (1.0 - probability)
    return float(stats.chi2.ppf(a, dof)), float(stats.chi2.ppf(1.0 - a, dof))


def mean_band(dof: int, n: int | NDArray, probability: float = 0.95) -> tuple[Array, Array]:
    """Two-sided interval of the mean of ``n`` independent chi-square(``dof``) values.

    ``n * mean`` is chi-square with ``n * dof`` degrees of freedom, so the
    band is ``chi2.ppf((1 -+ p) / 2, n dof) / n``.
    """
    n = np.maximum(np.asarray(n, dtype=float), 1.0)
    a = 0.5 * (1.0 - probability)
    return stats.chi2.ppf(a, n * dof) / n, stats.chi2.ppf(1.0 - a, n * dof) / n


def track_nis(
    plots: PlotArrays,
    z: Array,
    labels: IntArray,
    sensors: SensorSet,
    *,
    accel_psd: float = ACCEL_PSD,
    burn_in: int = BURN_IN,
) -> TrackNIS:
    """Re-filter every track's plots in time order and record each plot's NIS.

    Parameters
    ----------
    plots : PlotArrays
        The plots (times, radars, altitudes).
    z : ndarray, shape (N, 3)
        Their compensated polar values (m, rad, rad).
    labels : ndarray of int, shape (N,)
        Track of each plot, ``-1`` for none (not filtered).
    sensors : SensorSet
    accel_psd : float
        Square root of the acceleration spectral density of the constant-velocity
        model (continuous white noise), m/s^1.5.
    burn_in : int
        Plots at the start of each track that update the filter without their
        NIS being recorded (at least 1: the first plot starts the track).

    Returns
    -------
    TrackNIS
    """
    labels = np.asarray(labels, dtype=np.int64)
    idx = np.flatnonzero(labels >= 0)
    out_empty = TrackNIS(*(np.zeros(0, np.int64),) * 2, np.zeros(0), np.zeros(0),
                         np.zeros(0, np.int64))
    if idx.size == 0:
        return out_empty
    idx = idx[np.lexsort((plots.time[idx], labels[idx]))]
    lab = labels[idx]
    start = np.r_[True, lab[1:] != lab[:-1]]
    track = np.cumsum(start) - 1  # 0..T-1, the filter's row of each plot
    first = np.flatnonzero(start)
    rank = np.arange(idx.size) - first[track]
    # the first plot of each track starts its filter
    sub = plots.take(idx[first])
    geom = plot_geometry(sub, sensors, z[idx[first]])
    x0, P0, t0 = Initiator().initial_state(sub, sensors, geom)
    ekf = BatchEKF(x0, P0, t0)
    by_rank = np.argsort(rank, kind="stable")
    cuts = np.flatnonzero(np.diff(rank[by_rank])) + 1
    rec_plot, rec_nis = [], []
    for step in np.split(by_rank, cuts)[1:]:  # rank 0 started the tracks
        for s, sen in enumerate(sensors):
            k = step[plots.sensor[idx[step]] == s]
            if k.size == 0:
                continue
            rows = track[k]
            f = BatchEKF()
            f.x, f.P, f.t = ekf.x[rows], ekf.P[rows], ekf.t[rows]
            f.predict(plots.time[idx[k]], accel_std=accel_psd, continuous=True)
            pred = f.measurement_prediction(sen, measurement_noise(sen))
            m = sen.n_components
            nu = measurement_residual(z[idx[k], :m], pred.zhat)
            nis = np.einsum("ki,kij,kj->k", nu, pred.S_inv, nu)  # nu^T S^-1 nu
            f.update(np.arange(k.size), nu, pred)
            ekf.x[rows], ekf.P[rows], ekf.t[rows] = f.x, f.P, f.t
            keep = rank[k] >= burn_in
            rec_plot.append(idx[k[keep]])
            rec_nis.append(nis[keep])
    if not rec_plot:
        return out_empty
    p = np.concatenate(rec_plot).astype(np.int64)
    order = np.argsort(plots.time[p], kind="stable")
    p, v = p[order], np.concatenate(rec_nis)[order]
    s = plots.sensor[p].astype(np.int64)
    dof = np.where(sensors.is_3d[s], 3, 2).astype(np.int64)
    return TrackNIS(p, s, plots.time[p], v, dof)
