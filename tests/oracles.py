"""Test oracles: readable filterpy filters that the batched product filters are checked against.

- :class:`TargetEKF`: one target's EKF on :class:`filterpy.kalman.ExtendedKalmanFilter`
  (the reference of :class:`mudeca.tracker.ekf.BatchEKF`);
- :class:`TrackAugmentedEKF`: one track's IMM of augmented-state filters on
  filterpy (the reference of :class:`mudeca.bias.augmented.AugmentedEKF`).

Both use the product's measurement model (:mod:`mudeca.tracker.ekf`) and
filterpy's own predict and Joseph-form update.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import ArrayLike, NDArray

from mudeca.bias.augmented import AugmentedEKF
from mudeca.tracker.ekf import (
    measurement_function,
    measurement_jacobian,
    measurement_noise,
    measurement_residual,
)
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.motion import DIM_X, cv_process_noise, cv_process_noise_batch, cv_transition
from mudeca.tracker.sensors import Sensor

Array = NDArray[np.float64]


def _symmetrise(P: Array) -> Array:
    return 0.5 * (P + np.swapaxes(P, -1, -2))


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


class TrackAugmentedEKF:
    """One track's IMM of augmented-state filters on :class:`filterpy.kalman.ExtendedKalmanFilter`.

    The readable reference of :class:`AugmentedEKF`'s batched path: the same
    model, prior and Joseph-form update, one filterpy filter per mode, the
    IMM's mixing, mode probabilities and mixture NIS written out mode by mode,
    the transition probabilities from :func:`scipy.linalg.expm` of the chain's
    generator and the likelihoods from :mod:`scipy.stats`.  Tests show both
    give the same posterior.  ``x = [p, v, b]`` with ``b`` over
    ``active_slots(sensors)``.
    """

    def __init__(self, owner: AugmentedEKF, track: int) -> None:
        self.owner = owner
        M, n = owner.n_modes, owner.dim
        self.filters = []
        for j in range(M):
            kf = ExtendedKalmanFilter(dim_x=n, dim_z=3)
            kf.x = owner.x[track * M + j].copy()
            kf.P = owner.P[track * M + j].copy()
            self.filters.append(kf)
        self.mu = owner.mu[track].copy()
        self.t = float(owner.t[track * M])
        self._c = self.mu.copy()
        self.nis = float("nan")

    def predict_to(self, t: float) -> None:
        """Mix the modes' estimates, then predict each mode with its acceleration level."""
        from scipy.linalg import expm

        o = self.owner
        dt = t - self.t
        M, n = o.n_modes, o.dim
        if M > 1:
            lam = 1.0 / np.asarray(o.mode_sojourn)
            G = np.array([[-lam[i] if i == j else lam[i] / (M - 1) for j in range(M)]
                          for i in range(M)])
            Pi = expm(G * abs(dt))
            c = Pi.T @ self.mu  # c_j = sum_i Pi_ij mu_i
            xs = [kf.x.copy() for kf in self.filters]
            Ps = [kf.P.copy() for kf in self.filters]
            for j, kf in enumerate(self.filters):
                w = Pi[:, j] * self.mu / c[j]  # mu_{i|j}
                x0 = sum(w[i] * xs[i] for i in range(M))
                kf.x = x0
                kf.P = sum(w[i] * (Ps[i] + np.outer(xs[i] - x0, xs[i] - x0)) for i in range(M))
            self._c = c
        F = np.eye(n)
        F[:3, 3:6] = np.eye(3) * dt
        for j, kf in enumerate(self.filters):
            Q = np.zeros((n, n))
            Q[:6, :6] = cv_process_noise_batch(np.array([dt]), o.accel_modes[j])[0]
            Q[6:, 6:] = np.diag(abs(dt) * o._qb)
            kf.F, kf.Q = F, Q
            kf.predict()  # x = F x, P = F P F^T + Q
        self.t = t

    def update(self, z: Array, s: int) -> None:
        """Update every mode; mode probabilities from the likelihoods; the mixture's NIS."""
        from scipy.stats import multivariate_normal

        o = self.owner
        sensor = o.sensors[s]
        m = sensor.n_components
        cols = o._cols[s]

        def hx(x):
            zh = measurement_function(x[:6], sensor)
            if cols.size:
                zh = zh + x[6 + cols]
            return zh

        def HJ(x):
            H = np.zeros((m, o.dim))
            H[:, :6] = measurement_jacobian(x[:6], sensor)
            if cols.size:
                H[np.arange(cols.size), 6 + cols] = 1.0
            return H

        def residual(a, b):
            d = np.asarray(a, float) - np.asarray(b, float)
            d[1:] = wrap_angle(d[1:])
            return d

        ys, Ss, like = [], [], []
        for kf in self.filters:
            kf.dim_z = m
            kf.update(np.asarray(z[:m], float), HJ, hx, R=np.diag(sensor.sigma[:m] ** 2),
                      residual=residual)
            kf.P = 0.5 * (kf.P + kf.P.T)
            y = np.asarray(kf.y, float).reshape(-1)
            ys.append(y)
            Ss.append(np.asarray(kf.S, float))
            like.append(multivariate_normal.pdf(y, mean=np.zeros(m), cov=kf.S))
        c = self._c
        post = c * np.asarray(like)
        self.mu = post / post.sum()
        y = sum(c[j] * ys[j] for j in range(len(ys)))
        S = sum(c[j] * (Ss[j] + np.outer(ys[j] - y, ys[j] - y)) for j in range(len(ys)))
        self.nis = float(y @ np.linalg.solve(S, y))

    @property
    def x(self) -> Array:
        """The modes' combined mean."""
        return sum(mu * kf.x for mu, kf in zip(self.mu, self.filters, strict=True))
