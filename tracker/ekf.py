"""Per-target extended Kalman filters: a filterpy reference and a batched numpy twin.

State ``x = [x, y, z, vx, vy, vz]`` in the common ENU frame (m, m/s), moving
with the constant-velocity model of :mod:`mudeca.tracker.motion`.

Measurement model of a track seen by sensor ``s`` (CONTRACT.md section 1)::

    u    = R_s^T (p - p_s)                       sensor-frame vector
    h(x) = cart_to_polar(u)[:m]                  (r, a, e) or (r, a) for 2-D
    H    = dh/dx = [cart_to_polar_jacobian(u)[:m] R_s^T,  0_(m x 3)]

with ``m = 3`` for a 3-D radar and ``m = 2`` for a 2-D radar, whose slant range
and azimuth update the full state through ``H`` (the height only through the
slant range).  Residuals wrap the angle components to ``(-pi, pi]``.

The update is the textbook EKF, Joseph form (as filterpy)::

    S = H P H^T + R + R_extra
    K = P H^T S^-1
    x = x + K nu,            nu = wrap(z - h(x))
    P = (I - K H) P (I - K H)^T + K (R + R_extra) K^T

``R = diag(sigma^2)[:m, :m]``; ``R_extra`` is the caller's additional
measurement covariance (the closed loop inflates ``R`` by the relative-bias
uncertainty).  ``P`` is symmetrised after every step.

:class:`TargetEKF` wraps :class:`filterpy.kalman.ExtendedKalmanFilter` (one
target; the readable reference).  :class:`BatchEKF` holds ``T`` tracks in
arrays and predicts/updates any subset of them at once (the fast path used by
:mod:`mudeca.tracker.tracks`).  Both give the same posterior to rounding.

The Jacobian is singular for a target straight above the sensor (``u`` on the
sensor's z axis); radar geometry never gets there.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from mudeca.tracker.measurement import cart_to_polar, cart_to_polar_jacobian, wrap_angle
from mudeca.tracker.motion import DIM_X, cv_process_noise, cv_process_noise_batch, cv_transition
from mudeca.tracker.sensors import Sensor
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
Index = NDArray[np.intp]


# --------------------------------------------------------------------------
# Measurement model
# --------------------------------------------------------------------------


def measurement_function(x: ArrayLike, sensor: Sensor) -> Array:
    """``h(x)``: the polar measurement of track states by ``sensor``.

    Parameters
    ----------
    x : array_like, shape (..., 6)
        Track states (only the position ``x[..., :3]`` matters).
    sensor : Sensor

    Returns
    -------
    ndarray, shape (..., m)
        ``(r, a, e)`` for a 3-D radar, ``(r, a)`` for a 2-D radar (m, rad;
        azimuth in ``[0, 2 pi)``).
    """
    x = np.asarray(x, dtype=float)
    u = sensor.to_sensor(x[..., :3])  # u = R^T (p - p_s)
    return cart_to_polar(u)[..., : sensor.n_components]


def measurement_jacobian(x: ArrayLike, sensor: Sensor) -> Array:
    """``H = dh/dx`` of :func:`measurement_function`.

    ``H = [J_h(u) R_s^T, 0]``: the polar Jacobian with respect to the sensor-
    frame vector, rotated into the common frame, and zero velocity columns.

    Parameters
    ----------
    x : array_like, shape (..., 6)
    sensor : Sensor

    Returns
    -------
    ndarray, shape (..., m, 6)
    """
    x = np.asarray(x, dtype=float)
    m = sensor.n_components
    u = sensor.to_sensor(x[..., :3])
    H = np.zeros(x.shape[:-1] + (m, DIM_X))
    H[..., :3] = cart_to_polar_jacobian(u)[..., :m, :] @ sensor.rotation.T  # du/dp = R^T
    return H


def measurement_residual(z: ArrayLike, zhat: ArrayLike) -> Array:
    """``z - zhat`` with the angle components (azimuth, elevation) wrapped to ``(-pi, pi]``.

    Broadcasts over leading axes; the last axis is ``(r, a[, e])``.  This is
    the ``residual=`` passed to filterpy (without it an azimuth across north
    goes wrong: 359.9 deg - 0.1 deg is an innovation of 359.8 deg, not -0.2 deg).
    """
    d = np.asarray(z, dtype=float) - np.asarray(zhat, dtype=float)
    d[..., 1:] = wrap_angle(d[..., 1:])
    return d


def measurement_noise(sensor: Sensor) -> Array:
    """``R = diag(sigma^2)[:m, :m]``: the sensor's polar noise covariance, ``(m, m)``."""
    m = sensor.n_components
    return np.diag(sensor.sigma[:m] ** 2)


def _measurement_cov(sensor: Sensor, extra_cov: ArrayLike | None, n: int | None = None) -> Array:
    """``R + R_extra``: ``(m, m)`` or, when ``extra_cov`` is per plot, ``(n, m, m)``.

    ``extra_cov`` may be given as ``3 x 3`` for a 2-D sensor; its leading
    ``m x m`` block is used.
    """
    R = measurement_noise(sensor)
    if extra_cov is None:
        return R
    m = R.shape[0]
    E = np.asarray(extra_cov, dtype=float)[..., :m, :m]
    if E.ndim == 3 and n is not None and E.shape[0] != n:
        raise ValueError(f"extra_cov has {E.shape[0]} matrices for {n} updates")
    return R + E


def _measurement_values(z: ArrayLike, m: int) -> Array:
    """Measurements as ``(..., m)``: a ``(..., 3)`` row of a 2-D plot (NaN elevation) is cut."""
    z = np.asarray(z, dtype=float)
    if z.shape[-1] < m:
        raise ValueError(f"measurement has {z.shape[-1]} components, the sensor needs {m}")
    return z[..., :m]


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
    return 0.5 * (P + np.swapaxes(P, -1, -2))


# --------------------------------------------------------------------------
# filterpy reference: one target
# --------------------------------------------------------------------------


class TargetEKF:
    """One target's EKF, a thin wrapper of :class:`filterpy.kalman.ExtendedKalmanFilter`.

    Everything is kept 1-D (``x`` of shape ``(6,)``, ``z`` of shape ``(m,)``):
    filterpy does not reshape ``z`` and mixing a column ``x`` with a 1-D ``z``
    silently broadcasts to ``(n, n)``.  ``F`` and ``Q`` are
    set before every ``predict`` and ``R`` is passed to every ``update``, so a
    2-D radar (``m = 2``) uses the same filter as a 3-D one.

    Parameters
    ----------
    x0 : array_like, shape (6,)
        Initial state ``[x, y, z, vx, vy, vz]``.
    P0 : array_like, shape (6, 6)
        Its covariance.
    t0 : float
        Time of the initial state, seconds.
    """

    def __init__(self, x0: ArrayLike, P0: ArrayLike, t0: float = 0.0) -> None:
        self.kf = ExtendedKalmanFilter(dim_x=DIM_X, dim_z=3)
        self.kf.x = np.array(x0, dtype=float).reshape(DIM_X)
        self.kf.P = _symmetrise(np.array(P0, dtype=float).reshape(DIM_X, DIM_X))
        self.t = float(t0)
        self.nis: float | None = None

    @property
    def x(self) -> Array:
        """State ``(6,)``."""
        return self.kf.x

    @property
    def P(self) -> Array:
        """Covariance ``(6, 6)``."""
        return self.kf.P

    def predict(self, dt: float, accel_std: float) -> None:
        """Predict ``dt`` seconds ahead: ``x = F x``, ``P = F P F^T + Q``."""
        self.kf.F = cv_transition(dt)
        self.kf.Q = cv_process_noise(dt, accel_std)
        self.kf.predict()
        self.kf.P = _symmetrise(self.kf.P)
        self.t += float(dt)

    def predict_to(self, t: float, accel_std: float) -> None:
        """Predict to time ``t`` (seconds)."""
        self.predict(float(t) - self.t, accel_std)

    def update(self, z: ArrayLike, sensor: Sensor, extra_cov: ArrayLike | None = None) -> float:
        """Update with one plot of ``sensor``.

        Parameters
        ----------
        z : array_like, shape (m,) or (3,)
            ``(r, a[, e])`` in metres and radians; the third entry of a 2-D
            radar's row (NaN) is ignored.
        sensor : Sensor
        extra_cov : array_like, shape (m, m), optional
            Added to ``R = diag(sigma^2)[:m, :m]``.

        Returns
        -------
        float
            The normalised innovation squared ``nu^T S^-1 nu`` (``m`` dof).
        """
        m = sensor.n_components
        zz = _measurement_values(z, m).reshape(m)
        R = _measurement_cov(sensor, extra_cov)
        self.kf.update(
            zz,
            HJacobian=lambda x: measurement_jacobian(x, sensor),
            Hx=lambda x: measurement_function(x, sensor),
            R=R,
            residual=measurement_residual,
        )  # S = H P H^T + R; K = P H^T S^-1; x += K y; P Joseph form
        self.kf.P = _symmetrise(self.kf.P)
        y = np.asarray(self.kf.y, dtype=float).reshape(m)
        self.nis = float(y @ np.linalg.solve(self.kf.S, y))
        return self.nis


# --------------------------------------------------------------------------
# Batched numpy twin: T tracks
# --------------------------------------------------------------------------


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
        t0 = np.broadcast_to(np.asarray(t0, dtype=float), (k,))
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
        mapping = np.full(len(self), -1, dtype=np.intp)
        mapping[keep] = np.arange(int(keep.sum()), dtype=np.intp)
        self.x, self.P, self.t = self.x[keep], self.P[keep], self.t[keep]
        return mapping

    # ---- predict -----------------------------------------------------------

    def predict_to(self, idx: ArrayLike | None, t_new: ArrayLike, accel_std: float) -> None:
        """Predict tracks ``idx`` to time ``t_new`` (scalar, or one time per track).

        With ``dt = t_new - t[idx]`` per track, ``x = F x`` and
        ``P = F P F^T + Q`` in block form (``F = [[I, dt I], [0, I]]``)::

            Ppp' = Ppp + dt (Ppv + Pvp) + dt^2 Pvv
            Ppv' = Ppv + dt Pvv,    Pvv' = Pvv        (then + Q)
        """
        rows = self._rows(idx)
        if rows.size == 0:
            return
        t_new = np.broadcast_to(np.asarray(t_new, dtype=float), rows.shape)
        dt = t_new - self.t[rows]
        d = dt[:, None, None]
        x = self.x[rows]
        x[:, :3] += dt[:, None] * x[:, 3:]  # p = p + dt v
        P = self.P[rows]
        Ppp, Ppv, Pvp, Pvv = P[:, :3, :3], P[:, :3, 3:], P[:, 3:, :3], P[:, 3:, 3:]
        Pn = np.empty_like(P)
        Pn[:, :3, :3] = Ppp + d * (Ppv + Pvp) + d * d * Pvv
        Pn[:, :3, 3:] = Ppv + d * Pvv
        Pn[:, 3:, :3] = Pvp + d * Pvv
        Pn[:, 3:, 3:] = Pvv
        Pn += cv_process_noise_batch(dt, accel_std)  # P = F P F^T + Q
        self.x[rows] = x
        self.P[rows] = _symmetrise(Pn)
        self.t[rows] = t_new

    def predict_all(self, t_new: float, accel_std: float) -> None:
        """Predict every track to the scalar time ``t_new``, in place.

        The same ``x = F x``, ``P = F P F^T + Q`` as :meth:`predict_to`, written
        on the stored arrays without copies (the closed loop's hot path; a
        test checks both give the same result).
        """
        if len(self) == 0:
            return
        dt = float(t_new) - self.t
        self.x[:, :3] += dt[:, None] * self.x[:, 3:]  # p = p + dt v
        P = self.P
        d = dt[:, None, None]
        Ppv = P[:, :3, 3:]
        Pvv = P[:, 3:, 3:]
        # Ppp' = Ppp + dt (Ppv + Ppv^T) + dt^2 Pvv  (P symmetric: Pvp = Ppv^T)
        P[:, :3, :3] += d * (Ppv + np.swapaxes(Ppv, 1, 2)) + (d * d) * Pvv
        Ppv += d * Pvv  # Ppv' = Ppv + dt Pvv (a view: P is updated)
        P[:, 3:, :3] = np.swapaxes(Ppv, 1, 2)
        var = float(accel_std) ** 2
        dt2 = dt * dt
        # + Q = var (dt^4/4 E_pp + dt^3/2 E_pv + dt^2 E_vv) (closed form of cv_process_noise_batch)
        q = np.stack((dt2 * dt2, dt2 * dt, dt2), axis=1)
        P += (q @ (var * _Q_PATTERN)).reshape(-1, DIM_X, DIM_X)
        self.t[:] = t_new

    # ---- measurement prediction and update ---------------------------------

    def predict_measurement(
        self, idx: ArrayLike | None, sensor: Sensor, extra_cov: ArrayLike | None = None
    ) -> tuple[Array, Array, Array]:
        """Predicted measurements of tracks ``idx`` by ``sensor`` (state not changed).

        Returns
        -------
        zhat : ndarray, shape (n, m)
            ``h(x)``.
        H : ndarray, shape (n, m, 6)
            ``dh/dx``.
        S0 : ndarray, shape (n, m, m)
            ``H P H^T + R`` (plus ``extra_cov`` when given) -- the innovation
            covariance to gate with.
        """
        rows = self._rows(idx)
        x = self.x[rows]
        zhat = measurement_function(x, sensor)
        H = measurement_jacobian(x, sensor)
        Hp = H[:, :, :3]
        # S = H P H^T + R   (H has zero velocity columns)
        S = Hp @ self.P[rows][:, :3, :3] @ np.swapaxes(Hp, 1, 2)
        S = _symmetrise(S + _measurement_cov(sensor, extra_cov, rows.size))
        return zhat, H, S

    def gating_prediction(
        self, sensor: Sensor, noise_cov: Array | None = None
    ) -> tuple[Array, Array, Array, Array]:
        """Predicted measurements of every track, with what an update needs again.

        One pass for gating and updating a scan: the polar prediction, its
        Jacobian and the innovation covariance and its inverse, all from one
        sensor-frame transform (the closed loop's hot path; equal to
        :meth:`predict_measurement`, test).

        Parameters
        ----------
        sensor : Sensor
        noise_cov : ndarray, shape (m, m), optional
            The plots' noise, ``R`` plus anything added to it (the loop adds
            the bias uncertainty ``P_X``); default :func:`measurement_noise`.

        Returns
        -------
        zhat : ndarray, shape (T, m)
            ``h(x)``.
        Hp : ndarray, shape (T, m, 3)
            The position columns of ``H = dh/dx`` (the velocity columns are zero).
        S : ndarray, shape (T, m, m)
            ``H P H^T + noise_cov``.
        S_inv : ndarray, shape (T, m, m)
            ``S^-1``.
        """
        m = sensor.n_components
        u = (self.x[:, :3] - sensor.position) @ sensor.rotation  # u = R^T (p - p_s)
        ux, uy, uz = u[:, 0], u[:, 1], u[:, 2]
        rho2 = ux * ux + uy * uy
        r2 = rho2 + uz * uz
        rho, r = np.sqrt(rho2), np.sqrt(r2)
        T = len(self)
        zhat = np.empty((T, m))
        zhat[:, 0] = r
        a = np.arctan2(ux, uy)
        a[a < 0.0] += 2.0 * np.pi
        a[a >= 2.0 * np.pi] = 0.0  # a tiny negative angle rounds up to 2 pi: [0, 2 pi)
        zhat[:, 1] = a
        J = np.empty((T, m, 3))  # dh/du (cart_to_polar_jacobian)
        J[:, 0] = u / r[:, None]
        J[:, 1, 0] = uy / rho2
        J[:, 1, 1] = -ux / rho2
        J[:, 1, 2] = 0.0
        if m == 3:
            zhat[:, 2] = np.arctan2(uz, rho)
            J[:, 2, :2] = u[:, :2] * (-uz / (r2 * rho))[:, None]
            J[:, 2, 2] = rho / r2
        Hp = J @ sensor.rotation.T  # du/dp = R^T
        S = Hp @ self.P[:, :3, :3] @ Hp.transpose(0, 2, 1)  # symmetric up to rounding
        S += measurement_noise(sensor) if noise_cov is None else noise_cov
        return zhat, Hp, S, np.linalg.inv(S)

    def update_predicted(self, idx: ArrayLike, nu: ArrayLike, Hp: Array, S_inv: Array) -> None:
        """Update rows ``idx`` with innovations ``nu`` against a :meth:`gating_prediction`.

        ``K = P H^T S^-1``, ``x = x + K nu``, ``P = P - K H P`` (the optimal-gain
        form, equal to the Joseph form of :meth:`update` for this gain), with
        ``Hp`` and ``S_inv`` the rows of the prediction made at the current
        state (nothing may change the rows in between).

        Parameters
        ----------
        idx : array_like of int, shape (k,)
        nu : array_like, shape (k, m)
            Wrapped innovations ``z - h(x)``.
        Hp : ndarray, shape (k, m, 3)
        S_inv : ndarray, shape (k, m, m)
        """
        rows = self._rows(idx)
        if rows.size == 0:
            return
        P = self.P[rows]
        PHt = P[:, :, :3] @ np.swapaxes(Hp, 1, 2)  # P H^T, (k, 6, m)
        K = PHt @ S_inv
        self.x[rows] += np.einsum("kim,km->ki", K, np.asarray(nu, dtype=float))
        P -= K @ np.swapaxes(PHt, 1, 2)  # P - K H P
        self.P[rows] = _symmetrise(P)

    def innovation(
        self,
        idx: ArrayLike | None,
        z: ArrayLike,
        sensor: Sensor,
        extra_cov: ArrayLike | None = None,
    ) -> tuple[Array, Array]:
        """Innovations of plots ``z`` (one per track in ``idx``), state not changed.

        Returns
        -------
        nu : ndarray, shape (n, m)
            ``wrap(z - h(x))``.
        S : ndarray, shape (n, m, m)
            ``H P H^T + R (+ extra_cov)``; the NIS is ``nu^T S^-1 nu``.
        """
        zhat, _, S = self.predict_measurement(idx, sensor, extra_cov)
        nu = measurement_residual(_measurement_values(z, sensor.n_components), zhat)
        return nu, S

    def update(
        self,
        idx: ArrayLike | None,
        z: ArrayLike,
        sensor: Sensor,
        extra_cov: ArrayLike | None = None,
    ) -> Array:
        """Update tracks ``idx`` with one plot each, all from ``sensor``.

        Parameters
        ----------
        idx : array_like of int, shape (n,)
            Rows to update, each at most once.
        z : array_like, shape (n, m) or (n, 3)
            Plots ``(r, a[, e])`` in metres and radians, row ``j`` for track
            ``idx[j]`` (a 2-D radar's NaN elevation column is ignored).
        sensor : Sensor
        extra_cov : array_like, shape (m, m) or (n, m, m), optional
            Added to ``R``.

        Returns
        -------
        ndarray, shape (n,)
            NIS ``nu^T S^-1 nu`` of each update (``m`` dof).
        """
        rows = self._rows(idx)
        m = sensor.n_components
        zz = _measurement_values(z, m).reshape(rows.size, m)
        if rows.size == 0:
            return np.zeros(0)
        if np.unique(rows).size != rows.size:
            raise ValueError("a track can take at most one plot per update call")
        x = self.x[rows]
        P = self.P[rows]
        zhat = measurement_function(x, sensor)
        H = measurement_jacobian(x, sensor)
        Rm = np.broadcast_to(_measurement_cov(sensor, extra_cov, rows.size), (rows.size, m, m))
        Ht = np.swapaxes(H, 1, 2)
        PHt = P @ Ht  # (n, 6, m)
        S = _symmetrise(H @ PHt + Rm)  # S = H P H^T + R
        nu = measurement_residual(zz, zhat)  # nu = wrap(z - h(x))
        Kt = np.linalg.solve(S, np.swapaxes(PHt, 1, 2))  # K^T = S^-1 H P
        K = np.swapaxes(Kt, 1, 2)  # K = P H^T S^-1, (n, 6, m)
        x = x + np.einsum("nij,nj->ni", K, nu)  # x = x + K nu
        I_KH = np.eye(DIM_X) - K @ H
        # P = (I - K H) P (I - K H)^T + K R K^T   (Joseph form)
        P = I_KH @ P @ np.swapaxes(I_KH, 1, 2) + K @ Rm @ Kt
        self.x[rows] = x
        self.P[rows] = _symmetrise(P)
        w = np.linalg.solve(S, nu[..., None])[..., 0]
        return np.einsum("ni,ni->n", nu, w)  # NIS = nu^T S^-1 nu
