"""A rotating radar's sector of plots against the tracks: which pairs may gate, and their NIS.

A rotating radar stamps each plot when its beam crosses the target, so the plots
of one sector of beam travel (the closed loop's ``LoopConfig.sector``) carry
different times.  :func:`sector_pairs` finds the track-plot pairs that may fall
in a gate -- from where the beam saw each track -- and :func:`pair_nis` gates
each of them with the track predicted to *that plot's* time, with the continuous
white-noise acceleration model (whose process noise adds up exactly over any
cut of a time span, so that a track's prediction does not depend on how many
other plots came in between).  Nothing here changes the tracks.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.beams import TWO_PI, BeamSweep
from mudeca.tracker.ekf import BatchEKF, predict_inplace, predicted_measurements
from mudeca.tracker.measurement import polar_measurement, wrap_angle, wrap_angle_inplace
from mudeca.tracker.sensors import Sensor
from mudeca.tracker.tracks import TrackTable

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = ["pair_nis", "sector_pairs"]


def sector_pairs(
    tracks: TrackTable, sweep: BeamSweep, s: int, sensor: Sensor, time: Array,
    azimuth: Array, t_hi: float, gamma: float, accel: float, margin: float,
) -> tuple[IntArray, IntArray, Array]:
    """The track-plot pairs of a rotating radar's sector that may gate, and where the
    radar's beam saw every track.

    Each track's azimuth as sensor ``s`` sees it when its beam crossed it:
    ``t = t0 + T (az(p(t)) + psi) / 2 pi + n T``
    (:meth:`BeamSweep.last_crossing <mudeca.tracker.beams.BeamSweep.last_crossing>`,
    the latest not after ``t_hi`` plus the gate's half-width), with
    ``p(t) = p + v (t - t_state)``, by fixed-point steps (the azimuth moves a
    fraction of a degree while the beam sweeps to it).  A pair may gate when the
    plot's azimuth is within the track's gate half-width of it: ``sqrt(gamma)``
    position sigmas (the covariance predicted to ``t_hi`` with the continuous
    process noise ``accel^2``) over the range, plus ``margin`` for the bias and
    the noise.  A tentative track's gate (its velocity barely known) may span
    the whole sector.

    Parameters
    ----------
    tracks : TrackTable
    sweep : BeamSweep
        Knows that sensor ``s`` rotates, and its beam phase.
    s : int
        The sensor's index; ``sensor`` the sensor.
    time, azimuth : ndarray, shape (P,)
        The sector's plots: times (s) and azimuths (rad).
    t_hi : float
        The sector's last plot time.
    gamma : float
        The widest gate (chi-square threshold) the caller uses.
    accel : float
        Square root of the acceleration spectral density, m/s^1.5.
    margin : float
        Added to every gate's angular half-width, rad.

    Returns
    -------
    rows, cols : ndarray of int
        Track rows and plot columns of the pairs.
    seen_as : ndarray, shape (T, 2)
        Range and azimuth of every track at its crossing (m, rad).
    """
    T = sweep.periods[s]
    x, P, t_state = tracks.x, tracks.P, tracks.t
    dt = t_hi - t_state
    tr = (np.trace(P[:, :3, :3], axis1=1, axis2=2)
          + dt * dt * np.trace(P[:, 3:, 3:], axis1=1, axis2=2)
          + 2.0 * dt * np.trace(P[:, :3, 3:], axis1=1, axis2=2))
    sigma = np.sqrt(np.maximum(tr, 0.0) + accel**2 * np.abs(dt) ** 3)  # + 3 q |dt|^3 / 3
    t_c = t_state
    half = np.zeros(len(t_state))
    for k in range(3):  # the state's azimuth, then two refinements
        u = sensor.to_sensor(x[:, :3] + (t_c - t_state)[:, None] * x[:, 3:])
        seen_as, _ = polar_measurement(u, 2, jacobian=False)
        if k == 0:
            half = np.minimum(np.sqrt(gamma) * sigma / np.maximum(seen_as[:, 0], 1.0) + margin,
                              np.pi)
        t_c = sweep.last_crossing(s, seen_as[:, 1], t_hi + T * half / TWO_PI)
    daz = wrap_angle(np.asarray(azimuth)[None, :] - seen_as[:, None, 1])
    rows, cols = np.nonzero(np.abs(daz) <= half[:, None])
    return rows, cols, seen_as


def pair_nis(
    track_filter: BatchEKF, tracks: TrackTable, sensor: Sensor, noise: Array, time: Array,
    z: Array, rows: IntArray, cols: IntArray, accel: float,
) -> Array:
    """NIS ``nu^T S^-1 nu`` of the pairs ``(rows, cols)``, each track predicted to its
    plot's own time (continuous white noise ``accel^2``).

    Parameters
    ----------
    track_filter : BatchEKF
        An empty filter (of the tracks' kind) the pairs are predicted in: the
        tracks' own states are not changed.
    tracks : TrackTable
    sensor : Sensor
    noise : ndarray, shape (m, m)
        The plots' noise covariance (the loop's ``R + P_X``).
    time : ndarray, shape (P,)
        The plots' times.
    z : ndarray, shape (P, m)
        The plots (compensated), m and rad.
    rows, cols : ndarray of int
        The pairs (:func:`sector_pairs`).
    accel : float

    Returns
    -------
    ndarray, shape (len(rows),)
    """
    if type(track_filter) is BatchEKF:  # its arithmetic on copies of the pairs' rows
        x, P = tracks.x[rows], tracks.P[rows]
        predict_inplace(x, P, time[cols] - tracks.t[rows], accel, continuous=True)
        pr = predicted_measurements(x, P, sensor, noise)
    else:
        track_filter.add(tracks.x[rows], tracks.P[rows], tracks.t[rows])
        track_filter.predict(time[cols], accel_std=accel, continuous=True)
        pr = track_filter.measurement_prediction(sensor, noise)
    nu = z[cols] - pr.zhat
    wrap_angle_inplace(nu[:, 1])
    return np.einsum("ki,kij,kj->k", nu, pr.S_inv, nu)
