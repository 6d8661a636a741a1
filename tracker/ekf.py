"""The tracks' extended Kalman filter: one batched EKF over many tracks.

State ``x = [x, y, z, vx, vy, vz]`` in the common ENU frame (m, m/s), moving
with the constant-velocity model of :mod:`mudeca.tracker.motion`.

Measurement model of a track seen by sensor ``s`` (CONTRACT.md section 1),
:func:`measurement_model`, built on
:func:`mudeca.tracker.measurement.polar_measurement`::

    u    = R_s^T (p - p_s)                       sensor-frame vector
    h(x) = cart_to_polar(u)[:m]                  (r, a, e) or (r, a) for 2-D
    H    = dh/dx = [cart_to_polar_jacobian(u)[:m] R_s^T,  0_(m x 3)]

with ``m = 3`` for a 3-D radar and ``m = 2`` for a 2-D radar, whose slant range
and azimuth update the full state through ``H`` (the height only through the
slant range).  Residuals wrap the angle components to ``(-pi, pi]``.

One scan with :class:`BatchEKF` (the path the closed loop runs, through
:class:`mudeca.tracker.tracks.TrackTable`)::

    ekf.predict(t)                         x = F x,  P = F P F^T + Q
    pred = ekf.measurement_prediction(sensor, R + R_extra)
                                           zhat = h(x),  H,  S = H P H^T + R + R_extra,  S^-1
    ...gate and assign with (zhat, S^-1)...
    ekf.update(rows, nu, pred)             K = P H^T S^-1,  x = x + K nu,  P = P - K S K^T

``R = diag(sigma^2)[:m, :m]`` (:func:`measurement_noise`); ``R_extra`` is the
caller's additional measurement covariance (the closed loop inflates ``R`` by
the relative-bias uncertainty); ``nu = wrap(z - h(x))``.  The optimal-gain
covariance update, in its symmetric form ``P - K S K^T``, equals filterpy's
Joseph form to rounding (the tests check this filter against filterpy's
``ExtendedKalmanFilter`` track by track).

The Jacobian is singular for a target straight above the sensor (``u`` on the
sensor's z axis); radar geometry never gets there.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mudeca.tracker.measurement import polar_measurement, wrap_angle
from mudeca.tracker.motion import DIM_X
from mudeca.tracker.sensors import Sensor

Array = NDArray[np.float64]
Index = NDArray[np.intp]


# --------------------------------------------------------------------------
# Measurement model
# --------------------------------------------------------------------------


def measurement_model(x: ArrayLike, sensor: Sensor) -> tuple[Array, Array]:
    """``h(x)`` and the position columns of ``H = dh/dx``, from one sensor-frame transform.

    Parameters
    ----------
    x : array_like, shape (..., 6) or (..., 3)
        Track states (only the position ``x[..., :3]`` matters).
    sensor : Sensor

    Returns
    -------
    zhat : ndarray, shape (..., m)
        ``(r, a, e)`` for a 3-D radar, ``(r, a)`` for a 2-D radar (m, rad;
        azimuth in ``[0, 2 pi)``).
    Hp : ndarray, shape (..., m, 3)
        ``dh/dp = J_h(u) R_s^T`` (the velocity columns of ``H`` are zero).
    """
    u = sensor.to_sensor(np.asarray(x, dtype=float)[..., :3])  # u = R^T (p - p_s)
    zhat, J = polar_measurement(u, sensor.n_components)
    return zhat, J @ sensor.rotation.T  # du/dp = R^T


def measurement_function(x: ArrayLike, sensor: Sensor) -> Array:
    """``h(x)``: the polar measurement of track states by ``sensor`` (:func:`measurement_model`).

    Returns
    -------
    ndarray, shape (..., m)
    """
    return measurement_model(x, sensor)[0]


def measurement_jacobian(x: ArrayLike, sensor: Sensor) -> Array:
    """``H = dh/dx = [J_h(u) R_s^T, 0]`` of :func:`measurement_function`.

    Returns
    -------
    ndarray, shape (..., m, 6)
        The position columns of :func:`measurement_model`, zero velocity columns.
    """
    x = np.asarray(x, dtype=float)
    Hp = measurement_model(x, sensor)[1]
    H = np.zeros(Hp.shape[:-1] + (DIM_X,))
    H[..., :3] = Hp
    return H


def measurement_residual(z: ArrayLike, zhat: ArrayLike) -> Array:
    """``z - zhat`` with the angle components (azimuth, elevation) wrapped to ``(-pi, pi]``.

    Broadcasts over leading axes; the last axis is ``(r, a[, e])``.  Without
    the wrap an azimuth across north goes wrong: 359.9 deg - 0.1 deg would be an
    innovation of 359.8 deg, not -0.2 deg.
    """
    d = np.asarray(z, dtype=float) - np.asarray(zhat, dtype=float)
    d[..., 1:] = wrap_angle(d[..., 1:])
    return d


def measurement_noise(sensor: Sensor) -> Array:
    """``R = diag(sigma^2)[:m, :m]``: the sensor's polar noise covariance, ``(m, m)``."""
    m = sensor.n_components
    return np.diag(sensor.sigma[:m] ** 2)


def _q_pattern() -> Array:
    """``(3, 36)``: how ``dt^4``, ``dt^3`` and ``dt^2`` (times the variance) enter ``Q``."""
    E = np.zeros((3, DIM_X, DIM_X))
    for k in range(3):
        E[0, k, k] = 0.25
        E[1, k, k + 3] = E[1, k + 3, k] = 0.5
        E[2, k + 3, k + 3] = 1.0
    return E.reshape(3, DIM_X * DIM_X)


_Q_PATTERN = _q_pattern()


def _symmetrise(P: Array) -> Array:
    return 0.5 * (P + P.swapaxes(-1, -2))


def _inv_sym(S: Array) -> Array:
    """Inverses of a stack of symmetric positive definite ``2 x 2`` or ``3 x 3`` matrices.

    The adjugate over the determinant: a handful of array operations instead
    of one LAPACK call per matrix (the closed loop inverts every track's
    ``S`` at every scan), and an exactly symmetric result.  Each cofactor is
    a minor of entries in consistent units, so the range/angle scale
    difference costs no accuracy; only a near-singular ``S`` (correlation
    near one) would.
    """
    out = np.empty_like(S)
    if S.shape[-1] == 2:
        a, b, d = S[:, 0, 0], S[:, 0, 1], S[:, 1, 1]
        det = a * d - b * b
        out[:, 0, 0] = d
        out[:, 1, 1] = a
        out[:, 0, 1] = out[:, 1, 0] = -b
    else:
        a, b, c = S[:, 0, 0], S[:, 0, 1], S[:, 0, 2]
        d, e, f = S[:, 1, 1], S[:, 1, 2], S[:, 2, 2]
        A = d * f - e * e
        B = c * e - b * f
        C = b * e - c * d
        det = a * A + b * B + c * C
        out[:, 0, 0] = A
        out[:, 0, 1] = out[:, 1, 0] = B
        out[:, 0, 2] = out[:, 2, 0] = C
        out[:, 1, 1] = a * f - c * c
        out[:, 1, 2] = out[:, 2, 1] = b * c - a * e
        out[:, 2, 2] = a * d - b * b
    out /= det[:, None, None]
    return out


# --------------------------------------------------------------------------
# The filter: T tracks
# --------------------------------------------------------------------------


class MeasurementPrediction(NamedTuple):
    """Predicted measurements of every track by one sensor.

    What :meth:`BatchEKF.measurement_prediction` returns.

    Attributes
    ----------
    zhat : ndarray, shape (T, m)
        ``h(x)``.
    Hp : ndarray, shape (T, m, 3)
        The position columns of ``H = dh/dx`` (the velocity columns are zero).
    S : ndarray, shape (T, m, m)
        ``H P H^T + noise_cov``.
    S_inv : ndarray, shape (T, m, m)
        ``S^-1``.
    """

    zhat: Array
    Hp: Array
    S: Array
    S_inv: Array


def predict_inplace(x: Array, P: Array, dt: Array, accel_std: float,
                    continuous: bool = False) -> None:
    """``x = F x``, ``P = F P F^T + Q`` of a stack of CV states, in place.

    The arithmetic of :meth:`BatchEKF.predict` (which calls it), for states
    held outside a filter (the closed loop predicts track-plot pairs this way).

    Parameters
    ----------
    x : ndarray, shape (k, 6)
        States, modified in place.
    P : ndarray, shape (k, 6, 6)
        Their (symmetric) covariances, modified in place.
    dt : ndarray, shape (k,)
        Time steps, s.
    accel_std : float
        White-noise acceleration std (``continuous``: the square root of its
        spectral density).
    continuous : bool
        The continuous white-noise model instead of the discrete one.
    """
    x[:, :3] += dt[:, None] * x[:, 3:]  # p = p + dt v
    d = dt[:, None, None]
    Ppv = P[:, :3, 3:]
    Pvv = P[:, 3:, 3:]
    P[:, :3, :3] += d * (Ppv + np.swapaxes(Ppv, 1, 2)) + (d * d) * Pvv
    Ppv += d * Pvv  # Ppv' = Ppv + dt Pvv (a view: P is updated)
    P[:, 3:, :3] = np.swapaxes(Ppv, 1, 2)
    var = float(accel_std) ** 2
    dt2 = dt * dt
    q = np.empty((dt.size, 3))
    if continuous:  # the pattern's 1/4, 1/2, 1 times (4/3 |dt|^3, dt |dt|, |dt|)
        adt = np.abs(dt)
        q[:, 0] = (4.0 / 3.0) * adt * dt2
        q[:, 1] = dt * adt
        q[:, 2] = adt
    else:
        q[:, 0] = dt2 * dt2
        q[:, 1] = dt2 * dt
        q[:, 2] = dt2
    P += (q @ (var * _Q_PATTERN)).reshape(-1, DIM_X, DIM_X)


def predicted_measurements(x: Array, P: Array, sensor: Sensor,
                           noise_cov: ArrayLike | None = None) -> MeasurementPrediction:
    """:meth:`BatchEKF.measurement_prediction` of states ``x (k, 6)``, covariances ``P``."""
    zhat, Hp = measurement_model(x, sensor)
    S = Hp @ P[:, :3, :3] @ Hp.transpose(0, 2, 1)
    S += measurement_noise(sensor) if noise_cov is None else noise_cov
    S = _symmetrise(S)  # symmetric up to rounding before: symmetric gains and NIS
    return MeasurementPrediction(zhat, Hp, S, _inv_sym(S))


class BatchEKF:
    """EKFs of many tracks held in arrays, predicted and updated in batches.

    Attributes
    ----------
    x : ndarray, shape (T, 6)
        States.
    P : ndarray, shape (T, 6, 6)
        Covariances.
    t : ndarray, shape (T,)
        Time of each track's state, seconds.

    Rows are positions in these arrays: :meth:`add` appends, :meth:`remove`
    compacts (keeping order) and returns the old-to-new row map, so a caller
    that needs stable identities keeps them alongside (as
    :class:`mudeca.tracker.tracks.TrackTable` does).  Every ``idx`` argument is an
    integer array of rows (``None``: all rows); an update takes each row at
    most once.
    """

    def __init__(
        self,
        x: ArrayLike | None = None,
        P: ArrayLike | None = None,
        t: ArrayLike | None = None,
    ) -> None:
        self.x: Array = np.zeros((0, DIM_X))
        self.P: Array = np.zeros((0, DIM_X, DIM_X))
        self.t: Array = np.zeros(0)
        if x is not None:
            x_arr = np.asarray(x, dtype=float).reshape(-1, DIM_X)
            self.add(x_arr, P, np.zeros(len(x_arr)) if t is None else t)

    def __len__(self) -> int:
        return int(self.x.shape[0])

    # ---- bookkeeping -------------------------------------------------------

    def _rows(self, idx: ArrayLike | None) -> Index:
        if idx is None:
            return np.arange(len(self), dtype=np.intp)
        rows = np.asarray(idx)
        if rows.dtype == bool:
            return np.flatnonzero(rows)
        return rows.astype(np.intp, copy=False).reshape(-1)

    def add(self, x0: ArrayLike, P0: ArrayLike, t0: ArrayLike) -> Index:
        """Append ``k`` tracks; return their rows.

        Parameters
        ----------
        x0 : array_like, shape (k, 6)
        P0 : array_like, shape (k, 6, 6)
        t0 : array_like, shape (k,) or scalar
        """
        x0 = np.asarray(x0, dtype=float).reshape(-1, DIM_X)
        k = len(x0)
        P0 = _symmetrise(np.asarray(P0, dtype=float).reshape(k, DIM_X, DIM_X))
        t0 = np.asarray(t0, dtype=float)
        if t0.shape != (k,):
            t0 = np.broadcast_to(t0, (k,))
        start = len(self)
        self.x = np.concatenate((self.x, x0))
        self.P = np.concatenate((self.P, P0))
        self.t = np.concatenate((self.t, t0))
        return np.arange(start, start + k, dtype=np.intp)

    def remove(self, idx: ArrayLike) -> Index:
        """Delete rows ``idx`` and compact the arrays (order kept).

        Returns
        -------
        ndarray of int, shape (T_old,)
            ``new_row[old_row]``, ``-1`` for removed rows.
        """
        keep = np.ones(len(self), dtype=bool)
        keep[self._rows(idx)] = False
        kept = np.flatnonzero(keep)  # (rows taken by index: cheaper than by mask)
        mapping = np.full(len(self), -1, dtype=np.intp)
        mapping[kept] = np.arange(kept.size, dtype=np.intp)
        self.keep(kept)
        return mapping

    def keep(self, rows: Index) -> None:
        """Keep only ``rows`` (ascending, distinct), compacted: :meth:`remove` of the others
        without the row map."""
        self.x, self.P, self.t = (self.x.take(rows, axis=0), self.P.take(rows, axis=0),
                                  self.t.take(rows))

    # ---- predict -----------------------------------------------------------

    def predict(self, t_new: ArrayLike, idx: ArrayLike | None = None, *,
                accel_std: float, continuous: bool = False) -> None:
        """Predict tracks ``idx`` (default all) to time ``t_new`` (scalar or one per track).

        With ``dt = t_new - t`` per track, ``x = F x`` and ``P = F P F^T + Q`` in
        block form (``F = [[I, dt I], [0, I]]``, ``P`` symmetric)::

            Ppp' = Ppp + dt (Ppv + Ppv^T) + dt^2 Pvv
            Ppv' = Ppv + dt Pvv,    Pvv' = Pvv
            + Q = var (dt^4/4 E_pp + dt^3/2 E_pv + dt^2 E_vv)   (discrete white noise)
            + Q = q (|dt|^3/3 E_pp + dt |dt|/2 E_pv + |dt| E_vv)  (continuous white noise)

        The discrete white-noise acceleration (a constant acceleration of
        variance ``var = accel_std^2`` over each step) suits regular scans; its
        ``Q`` depends on how a time span is cut into steps.  The continuous one
        (white acceleration of spectral density ``q = accel_std^2``, m^2/s^3)
        adds up exactly over any cut of the span, for tracks predicted at
        irregular times (a rotating radar's plots, each at its own time).

        All tracks are predicted on the stored arrays without copies (the
        closed loop's hot path); a subset on a copy of its rows.

        Parameters
        ----------
        t_new : float or array_like, shape (n,)
            Target time(s), seconds.
        idx : array_like of int, optional
            Rows to predict (default all).
        accel_std : float
            White-noise acceleration std of the CV model, m/s^2 (``continuous``:
            the square root of its spectral density, m/s^1.5).
        continuous : bool
            The continuous white-noise model instead of the discrete one.
        """
        if idx is None:
            x, P = self.x, self.P
        else:
            rows = self._rows(idx)
            x, P = self.x[rows], self.P[rows]
        if len(x) == 0:
            return
        t_old = self.t if idx is None else self.t[rows]
        predict_inplace(x, P, np.asarray(t_new, dtype=float) - t_old, accel_std, continuous)
        if idx is None:
            self.t[:] = t_new
        else:
            self.x[rows], self.P[rows], self.t[rows] = x, P, t_new

    # ---- measurement prediction and update ---------------------------------

    def measurement_prediction(
        self, sensor: Sensor, noise_cov: ArrayLike | None = None,
        rows: ArrayLike | None = None,
    ) -> MeasurementPrediction:
        """Predicted measurements of every track (or of ``rows``) by ``sensor`` (state
        not changed).

        One pass serves the gate, the assignment and the update of a scan:
        :func:`measurement_model`, the innovation covariance (symmetrised) and
        its inverse (closed form, exactly symmetric).

        Parameters
        ----------
        sensor : Sensor
        noise_cov : array_like, shape (m, m) or (T, m, m), optional
            The plots' noise, ``R`` plus anything added to it (the loop adds
            the bias uncertainty ``P_X``); default :func:`measurement_noise`.
        rows : array_like of int, optional
            Only these rows, in this order (row ``i`` of the result for ``rows[i]``;
            :meth:`update` with ``aligned=True``).  Default: every track.

        Returns
        -------
        MeasurementPrediction
            ``(zhat, Hp, S, S_inv)``.
        """
        if rows is None:
            return predicted_measurements(self.x, self.P, sensor, noise_cov)
        rows = self._rows(rows)
        return predicted_measurements(self.x[rows], self.P[rows], sensor, noise_cov)

    def update(self, idx: ArrayLike, nu: ArrayLike, prediction: MeasurementPrediction,
               aligned: bool = False) -> None:
        """Update rows ``idx`` with innovations ``nu`` against a :meth:`measurement_prediction`.

        ``K = P H^T S^-1``, ``x = x + K nu``, ``P = P - K S K^T`` (the optimal-gain
        update ``P - K H P`` in its symmetric form; equal to filterpy's Joseph
        form for this gain), with ``H``, ``S`` and ``S^-1`` the rows of the
        prediction made at the current state (nothing may change the rows in
        between).

        Parameters
        ----------
        idx : array_like of int, shape (k,)
            Rows to update, each at most once.
        nu : array_like, shape (k, m)
            Wrapped innovations ``z - h(x)``.
        prediction : MeasurementPrediction
            Of every track, made after the last prediction of rows ``idx``.
        aligned : bool
            ``prediction`` holds just the rows ``idx``, in their order
            (:meth:`measurement_prediction` with ``rows=idx``).
        """
        rows = self._rows(idx)
        if rows.size == 0:
            return
        if (rows[1:] <= rows[:-1]).any() and np.unique(rows).size != rows.size:
            raise ValueError("a track can take at most one plot per update call")
        if aligned:
            Hp, S, S_inv = prediction.Hp, prediction.S, prediction.S_inv
        else:
            Hp, S, S_inv = prediction.Hp[rows], prediction.S[rows], prediction.S_inv[rows]
        P = self.P[rows]
        PHt = P[:, :, :3] @ np.swapaxes(Hp, 1, 2)  # P H^T, (k, 6, m)
        K = PHt @ S_inv
        self.x[rows] += np.einsum("kim,km->ki", K, np.asarray(nu, dtype=float))
        P -= K @ S @ np.swapaxes(K, 1, 2)  # P - K S K^T = P - K H P
        self.P[rows] = _symmetrise(P)
