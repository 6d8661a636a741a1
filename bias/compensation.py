"""Bias compensation: the plots as they would be without the estimated bias.

The compensation step of the paper's closed loop (Fig. 1): a bias is measured
minus true (eq. 3), so the compensated plot is ``z - mu``; with the components
of CONTRACT.md section 6 the range gain divides the range and a clock offset
moves the plot along its target's velocity.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.compiled import jit
from mudeca.tracker.measurement import cart_to_polar, polar_to_cart, wrap_azimuth_inplace
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sector_kernel import _wrap_azimuth
from mudeca.tracker.sensors import RANGE_GAIN, STRIDE, TIME, SensorSet

Array = NDArray[np.float64]


def compensate(plots: PlotArrays, matrix: Array, *, out: Array | None = None,
               sensors: SensorSet | None = None) -> Array:
    """Compensated polar values (azimuth wrapped to ``[0, 2 pi)``).

    The compensation of the paper's closed loop (Fig. 1): a bias is measured
    minus true (eq. 3), so the compensated plot is ``z - mu``.  With the
    components of CONTRACT.md section 6: the range is ``(r - mu_r) / (1 + g
    1e-6)`` for a range gain ``g`` (ppm), and a clock offset ``tau`` (s: the
    plot shows the target ``tau`` seconds before its stamp) moves the plot on
    along its target's velocity, ``u + R^T v tau`` in the sensor frame (plots
    without a velocity are not moved).

    Parameters
    ----------
    plots : PlotArrays
        Raw plots.
    matrix : ndarray, shape (S, 3) or (S, STRIDE)
        Bias per sensor ``(m, rad, rad[, ppm, s])``, angles of less than a turn;
        NaN entries count as zero.
    out : ndarray, shape (n, 3), optional
        Where to write the result (the closed loop compensates each scan into
        its own buffer); a new array by default.
    sensors : SensorSet, optional
        Needed only to compensate a clock offset (its rotation ``R``).

    Returns
    -------
    ndarray, shape (n, 3)
        ``out`` when given.
    """
    X = np.asarray(matrix, dtype=float)
    if np.isnan(X).any():
        X = np.nan_to_num(X, nan=0.0)
    z = np.subtract(plots.z, X[plots.sensor, :3], out=out)
    if X.shape[1] > RANGE_GAIN and np.any(X[:, RANGE_GAIN]):
        z[:, 0] /= 1.0 + X[plots.sensor, RANGE_GAIN] * 1e-6
    if X.shape[1] > TIME and np.any(X[:, TIME]) and plots.velocity is not None:
        if sensors is None:
            raise ValueError("compensating a clock offset needs the sensors")
        _move_on(z, plots, X[:, TIME], sensors)
    wrap_azimuth_inplace(z[:, 1])
    return z


def full_matrix(X: Array, n_sensors: int) -> Array:
    """A bias matrix as ``(S, STRIDE)``: a polar ``(S, 3)`` one padded with NaN (not
    determined yet)."""
    X = np.array(X, dtype=float).reshape(n_sensors, -1)
    if X.shape[1] == STRIDE:
        return X
    out = np.full((n_sensors, STRIDE), np.nan)
    out[:, : X.shape[1]] = X
    return out


def _move_on(z: Array, plots: PlotArrays, tau: Array, sensors: SensorSet) -> None:
    """Move each plot ``tau`` seconds along its target's velocity, in place.

    The clock-offset compensation of :func:`compensate`: the sensor-frame point
    ``u + R^T v tau``, converted back to polar exactly for a 3-D radar; for a
    2-D radar (no elevation) its range and azimuth to first order.
    """
    v = np.nan_to_num(plots.velocity)
    for k, sen in enumerate(sensors):
        if not tau[k]:
            continue
        idx = np.flatnonzero(plots.sensor == k)
        if idx.size == 0:
            continue
        du = (v[idx] @ sen.rotation) * tau[k]  # R^T v tau, rows
        r, a = z[idx, 0], z[idx, 1]
        if sen.is_3d:
            z[idx] = cart_to_polar(polar_to_cart(z[idx]) + du)
            continue
        sa, ca = np.sin(a), np.cos(a)
        z[idx, 0] = r + du[:, 0] * sa + du[:, 1] * ca
        z[idx, 1] = a + (du[:, 0] * ca - du[:, 1] * sa) / np.maximum(r, 1e-9)


def _finite(v: float) -> float:
    """``np.nan_to_num`` of one value."""
    if math.isnan(v):
        return 0.0
    if math.isinf(v):
        return 1.7976931348623157e308 if v > 0.0 else -1.7976931348623157e308
    return v


def _rows(z, idx, X, s, z_all, used_all):  # pragma: no cover - compiled
    n = idx.shape[0]
    out = np.empty((n, 3))
    gain = False
    if X.shape[1] > RANGE_GAIN:
        for k in range(X.shape[0]):
            if _finite(X[k, RANGE_GAIN]) != 0.0:
                gain = True
    d = 1.0 + _finite(X[s, RANGE_GAIN]) * 1e-6 if gain else 1.0
    x0, x1, x2 = _finite(X[s, 0]), _finite(X[s, 1]), _finite(X[s, 2])
    for k in range(n):
        i = idx[k]
        r = z[i, 0] - x0
        if gain:
            r /= d
        a = _wrap_azimuth(z[i, 1] - x1)
        e = z[i, 2] - x2
        out[k, 0], out[k, 1], out[k, 2] = r, a, e
        z_all[i, 0], z_all[i, 1], z_all[i, 2] = r, a, e
        for c in range(3):
            used_all[i, c] = X[s, c]
    return out


_finite = jit(_finite)
_rows = jit(_rows)


def compensate_rows(z: Array, idx: NDArray[np.intp], matrix: Array, s: int, z_all: Array,
                    used_all: Array) -> Array:
    """:func:`compensate` of the plots ``z[idx]``, all of sensor ``s`` and without a
    velocity, in one compiled pass (the closed loop's scans): also written to
    ``z_all[idx]``, and the bias applied, ``matrix[s, :3]``, to ``used_all[idx]``.

    Parameters
    ----------
    z : ndarray, shape (N, 3)
        Raw plots.
    idx : ndarray of int, shape (n,)
        The rows compensated.
    matrix : ndarray, shape (S, STRIDE)
        As :func:`compensate`'s (a clock offset does not move plots without velocity).
    s : int
    z_all, used_all : ndarray, shape (N, 3)
        Written at ``idx``.

    Returns
    -------
    ndarray, shape (n, 3)
        The compensated plots (as :func:`compensate` returns them).
    """
    return _rows(z, np.ascontiguousarray(idx, dtype=np.intp),
                 np.ascontiguousarray(matrix, dtype=float), int(s), z_all, used_all)
