"""Compiled (numba) kernels of one synchronous scan: gate (:func:`scan_gate`) and update
(:func:`scan_update`).

:func:`scan_gate` is :meth:`TrackTable.predict <mudeca.tracker.tracks.TrackTable.predict>`
of every track to the scan time (discrete white noise),
:meth:`~mudeca.tracker.tracks.TrackTable.measurement_prediction` and
:func:`~mudeca.association.gating.polar_nis_within` in one pass; :func:`scan_update`
is the filter part of :meth:`TrackTable.update
<mudeca.tracker.tracks.TrackTable.update>` (the bookkeeping,
:meth:`~mudeca.tracker.tracks.TrackTable.record_scan`, stays the caller's).  The
numpy functions are the reference and document the model; the kernels follow
them operation for operation (the switch: :mod:`mudeca.tracker.compiled`);
``tests/test_sector_kernel.py`` checks them against it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.compiled import AVAILABLE, jit
from mudeca.tracker.ekf import MeasurementPrediction
from mudeca.tracker.sector_kernel import (
    _cv_transition,
    _innovation_cov,
    _inverse,
    _kalman_update,
    _polar_model,
    _wrap_azimuth,
    _wrap_diff,
)
from mudeca.tracker.sensors import Sensor
from mudeca.tracker.tracks import TrackTable

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = ["scan_gate", "scan_update"]


def _scan_gate(x, P, t, t_scan, pos, rot, noise, z, bound, accel):  # pragma: no cover
    nt, npl, m = x.shape[0], z.shape[0], z.shape[1]
    var = accel * accel
    zhat = np.empty((nt, m))
    Hp = np.empty((nt, m, 3))
    S = np.empty((nt, m, m))
    Si = np.empty((nt, m, m))
    count = 0
    order = np.argsort(z[:, 0])
    zr = z[order, 0]  # the plots' ranges, ascending
    lo = np.empty(nt, dtype=np.intp)
    hi = np.empty(nt, dtype=np.intp)
    u = np.empty(3)
    J = np.zeros((3, 3))
    HP = np.empty((3, 3))
    Pn = np.empty((3, 3))
    nu = np.empty(3)
    for i in range(nt):
        dt = t_scan - t[i]
        # predict (BatchEKF.predict, discrete white noise)
        _cv_transition(x, P, i, dt, Pn)
        dt2 = dt * dt
        for c in range(3):
            P[i, c, c] += (dt2 * dt2) * (var * 0.25)
            P[i, c, c + 3] += (dt2 * dt) * (var * 0.5)
            P[i, c + 3, c] += (dt2 * dt) * (var * 0.5)
            P[i, c + 3, c + 3] += dt2 * (var * 1.0)
        t[i] = t_scan
        # measurement prediction (predicted_measurements)
        r, rho = _polar_model(x[i, :3], pos, rot, m, u, J, Hp[i])
        zhat[i, 0] = r
        zhat[i, 1] = _wrap_azimuth(math.atan2(u[0], u[1]))
        if m == 3:
            zhat[i, 2] = math.atan2(u[2], rho)
        _innovation_cov(Hp[i], P[i], noise, m, HP, S[i])
        _inverse(S[i], Si[i], m)
        lo[i], hi[i], n_i = _window(zr, order, z, zhat[i, 0], bound * S[i, 0, 0])
        count += n_i
    rows = np.empty(count, dtype=np.intp)
    cols = np.empty(count, dtype=np.intp)
    nis = np.empty(count)
    buf = np.empty(npl, dtype=np.intp)
    k = 0
    for i in range(nt):
        lim = bound * S[i, 0, 0]
        n_i = 0
        for q in range(lo[i], hi[i]):  # the plots whose range difference may pass, ...
            j = order[q]
            dr = z[j, 0] - zhat[i, 0]
            if dr * dr <= lim:
                buf[n_i] = j
                n_i += 1
        cand = np.sort(buf[:n_i])  # ... by plot, as numpy's nonzero
        for q in range(n_i):
            j = cand[q]
            nu[0] = z[j, 0] - zhat[i, 0]
            nu[1] = _wrap_diff(z[j, 1] - zhat[i, 1])
            if m == 3:
                nu[2] = z[j, 2] - zhat[i, 2]
            acc = 0.0
            for c in range(m):
                for e in range(m):
                    acc += nu[c] * Si[i, c, e] * nu[e]
            rows[k] = i
            cols[k] = j
            nis[k] = acc
            k += 1
    return zhat, Hp, S, Si, rows, cols, nis


def _window(zr, order, z, r, lim):  # pragma: no cover - compiled
    """Plots (positions in ``order``) whose range difference to ``r`` may have a square
    of at most ``lim``: a window a little wider than ``sqrt(lim)`` on the sorted
    ranges ``zr``, then the exact test (``polar_nis_within``'s) counts them."""
    w = math.sqrt(lim) * (1.0 + 1e-9) + 1e-9 if lim >= 0.0 else 0.0
    lo = np.searchsorted(zr, r - w, side="left")
    hi = np.searchsorted(zr, r + w, side="right")
    n = 0
    for q in range(lo, hi):
        dr = z[order[q], 0] - r
        if dr * dr <= lim:
            n += 1
    return lo, hi, n


def _scan_update(x, P, rows, z, zhat, Hp, S, Si):  # pragma: no cover - compiled
    m = z.shape[1]
    nu = np.empty(m)
    for k in range(rows.size):
        i = rows[k]
        nu[0] = z[k, 0] - zhat[i, 0]
        nu[1] = _wrap_diff(z[k, 1] - zhat[i, 1])
        if m == 3:
            nu[2] = z[k, 2] - zhat[i, 2]
        _kalman_update(x, P, i, nu, Hp[i], S[i], Si[i], m)


_window = jit(_window)
_scan_gate = jit(_scan_gate)
_scan_update = jit(_scan_update)


def scan_gate(
    tracks: TrackTable, t: float, sensor: Sensor, noise: Array, z: Array, bound: float,
    accel: float,
) -> tuple[MeasurementPrediction, IntArray, IntArray, Array]:
    """Predict every track to ``t``, predict its plot by ``sensor`` and gate the scan ``z``.

    Parameters
    ----------
    tracks : TrackTable
        Predicted in place (``accel`` the discrete white-noise acceleration std).
    t : float
        The scan time, s.
    sensor : Sensor
    noise : ndarray, shape (m, m)
        The plots' noise covariance (the loop's ``R + P_X``).
    z : ndarray, shape (P, m)
        The scan's plots (compensated), m and rad.
    bound : float
        As :func:`~mudeca.association.gating.polar_nis_within`.
    accel : float

    Returns
    -------
    MeasurementPrediction
        Of every track.
    rows, cols : ndarray of int
        The pairs (track row, plot) where
        :func:`~mudeca.association.gating.polar_nis_within` is finite, by row then plot.
    nis : ndarray
        Their NIS (``polar_nis_within`` there).
    """
    if not AVAILABLE:  # pragma: no cover
        raise RuntimeError("numba is not available")
    zhat, Hp, S, Si, rows, cols, nis = _scan_gate(
        tracks.x, tracks.P, tracks.t, float(t), np.asarray(sensor.position, dtype=float),
        np.ascontiguousarray(sensor.rotation, dtype=float),
        np.ascontiguousarray(noise, dtype=float), np.ascontiguousarray(z, dtype=float),
        float(bound), float(accel))
    tracks.time = max(tracks.time, float(t))
    return MeasurementPrediction(zhat, Hp, S, Si), rows, cols, nis


def scan_update(tracks: TrackTable, rows: IntArray, z: Array,
                prediction: MeasurementPrediction) -> None:
    """The filter part of :meth:`TrackTable.update
    <mudeca.tracker.tracks.TrackTable.update>`: rows ``rows`` take the plots ``z``.

    Parameters
    ----------
    tracks : TrackTable
        Updated in place (no bookkeeping: :meth:`~mudeca.tracker.tracks.TrackTable.record_scan`
        is the caller's).
    rows : ndarray of int, shape (k,)
        Distinct track rows.
    z : ndarray, shape (k, m)
        Their plots, m and rad.
    prediction : MeasurementPrediction
        :func:`scan_gate`'s, of every track.
    """
    if not AVAILABLE:  # pragma: no cover
        raise RuntimeError("numba is not available")
    rows = np.asarray(rows, dtype=np.intp)
    if rows.size == 0:
        return
    m = prediction.zhat.shape[1]
    _scan_update(tracks.x, tracks.P, rows, np.ascontiguousarray(np.asarray(z)[:, :m], dtype=float),
                 prediction.zhat, prediction.Hp, prediction.S, prediction.S_inv)
