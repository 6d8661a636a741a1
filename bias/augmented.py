"""Augmented-state EKF relative-bias estimator (``ekf``).

Each associated track gets its own extended Kalman filter whose state is the
target's position and velocity *augmented* with the relative biases of every
non-reference radar (the active slots of :func:`bias.model.active_slots`)::

    x = [p (3), v (3), b (p)]        CV motion for (p, v), random walk for b
    z_s = h_s(p) + E_s b + n_s       E_s picks radar s's slots (none for the reference)

The filters run on *raw* plots, so the bias states are absolute (the loop's
compensation only helps association), and keep the full joint covariance:
the target-bias cross-covariance is never dropped (dropping it, as Stone
Soup's unmerged bias updater does every scan, makes the estimate
confidently wrong).

Combining the tracks without counting information twice.  Many tracks share
one bias.  Each track's filter starts from a wide prior ``N(b0, P0)`` and
sees only its own plots, so given ``b`` the tracks are independent and their
likelihoods multiply.  The bias marginal of track ``k``'s posterior,
``N(m_k, P_k)``, therefore carries the information
``I_k = P_k^-1 - P0^-1``, ``i_k = P_k^-1 m_k - P0^-1 b0`` about ``b``, and

    I = sum_k I_k,    X = I^-1 sum_k i_k,    cov(X) = I^-1

is the fused estimate: each plot's information enters once, the priors are
removed, and no converged estimate is ever fed back as a prior.  With bias
process noise ``q_b`` (drifting biases) each track's marginal is predicted to
the estimate time first (``P_k + q_b dt``, and the prior likewise), so old
tracks weigh less.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bias.estimator import AssociatedBatch
from bias.least_squares import NormalEquations, relative_bias_from, solve_normal
from bias.model import active_slots
from bias.relative import RelativeBias
from tracker.ekf import measurement_function, measurement_jacobian
from tracker.measurement import wrap_angle
from tracker.motion import cv_process_noise_batch
from tracker.plots import PlotArrays, plot_geometry
from tracker.sensors import SensorSet

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


def gated_nis_moments(m: int, gate_probability: float | None = None) -> tuple[float, float]:
    """Mean and variance of a consistent filter's NIS (``m`` dof) behind a chi-square gate.

    Ungated, ``NIS ~ chi2(m)``: mean ``m``, variance ``2 m``.  Only plots with
    ``NIS <= gamma = chi2.ppf(P_G, m)`` pass a gate of probability ``P_G``;
    with ``F_k`` the chi-square cdf of ``k`` dof, ``E[X 1(X <= gamma)] = m F_{m+2}(gamma)``
    and ``E[X^2 1(X <= gamma)] = m (m + 2) F_{m+4}(gamma)``, so the truncated
    moments are those divided by ``F_m(gamma) = P_G``.

    Examples
    --------
    >>> round(gated_nis_moments(3, 0.99)[0], 3)
    2.894
    """
    if gate_probability is None:
        return float(m), 2.0 * m
    from scipy.stats import chi2

    g = chi2.ppf(gate_probability, m)
    pg = chi2.cdf(g, m)
    mean = m * chi2.cdf(g, m + 2) / pg
    second = m * (m + 2) * chi2.cdf(g, m + 4) / pg
    return float(mean), float(second - mean**2)


def nis_bin_sums(nis: ArrayLike, dof: ArrayLike, time: ArrayLike, width: float = 1.0,
                 gate_probability: float | None = None) -> Array:
    """Sums per time bin ``[k w, (k + 1) w)`` for the time-resolved NIS test.

    Bar-Shalom's Monte Carlo consistency test looks at the NIS averaged over
    runs *at each time*: ``mean_k = sum NIS / n_k`` against a consistent filter's
    ``E_k = sum E[NIS]`` and ``Var_k = sum Var[NIS]`` (the gated chi-square moments
    of :func:`gated_nis_moments` per update, the updates independent), so that
    ``mean_k`` lies within ``(E_k +- 1.96 sqrt(Var_k)) / n_k`` in about 95 % of the
    bins.  Runs add these sums; a pooled mean over all times hides where (and
    which way) a filter is inconsistent.

    Returns
    -------
    ndarray, shape (4, K)
        Rows: NIS sum, update count, expected sum, variance sum; column ``k`` is
        the bin ``[k w, (k + 1) w)``, ``K = floor(max t / w) + 1``.
    """
    nis = np.asarray(nis, float)
    dof = np.asarray(dof, np.int64)
    time = np.asarray(time, float)
    if nis.size == 0:
        return np.zeros((4, 0))
    k = np.floor(time / float(width)).astype(np.int64)
    if k.min() < 0:
        raise ValueError("nis_bin_sums: times must be >= 0")
    K = int(k.max()) + 1
    out = np.zeros((4, K))
    out[0] = np.bincount(k, nis, K)
    out[1] = np.bincount(k, minlength=K)
    for m in np.unique(dof):
        mean, var = gated_nis_moments(int(m), gate_probability)
        c = np.bincount(k[dof == m], minlength=K)
        out[2] += c * mean
        out[3] += c * var
    return out


class AugmentedEKF:
    """The ``ekf`` estimator: per-track augmented-state EKFs fused by information.

    Parameters
    ----------
    sensors : SensorSet
    prior_sigma : tuple of float
        1-sigma of each track's bias prior: range (m), azimuth (deg), elevation (deg).
        It must be wide compared with what one track learns, and its information
        is removed again when the tracks are combined.
    bias_noise : tuple of float
        Random-walk intensity of the bias states: range (m/sqrt(s)), azimuth and
        elevation (deg/sqrt(s)); zero for constant biases.
    accel_std : float
        White-noise acceleration of the targets, m/s^2.
    max_speed : float
        Initial velocity uncertainty, m/s (uniform-ish: sigma = max_speed / sqrt(3)).
    adapt_gain : float
        Per-track adaptation of the white-noise acceleration level to the
        target's manoeuvres (0: off, the fixed ``accel_std``).  After every
        update ``log q_k += adapt_gain (NIS / target - 1)`` (a Robbins-Monro
        step whose fixed point is the consistent filter's mean NIS, ``m``, or
        its gated value, see ``gate_probability``), with
        ``sqrt(q_k)`` kept within ``accel_bounds``: a straight-flying target
        gets a small level, a turning one a large one, each within about
        ``1 / adapt_gain`` updates.
    accel_bounds : tuple of float
        Range of the adapted acceleration level, m/s^2.
    gate_probability : float, optional
        The plots reach the filters through a chi-square gate of this
        probability (the closed loop's), so a consistent filter's NIS follows
        the truncated chi-square, whose mean ``m F_{m+2}(gamma) / F_m(gamma)``
        (``gamma`` the gate) is what the adaptation aims at; None: ungated
        plots, aim at ``m``.
    """

    name = "ekf"

    def __init__(
        self,
        sensors: SensorSet,
        *,
        prior_sigma: tuple[float, float, float] = (2000.0, 3.0, 3.0),
        bias_noise: tuple[float, float, float] = (0.0, 0.0, 0.0),
        accel_std: float = 20.0,
        max_speed: float = 700.0,
        adapt_gain: float = 0.05,
        accel_bounds: tuple[float, float] = (0.5, 80.0),
        gate_probability: float | None = None,
    ) -> None:
        self.sensors = sensors
        self.slots = active_slots(sensors)
        comp = self.slots % 3
        scale = np.where(comp == 0, 1.0, np.pi / 180.0)
        self._p0 = (np.asarray(prior_sigma, float)[comp] * scale) ** 2
        self._qb = (np.asarray(bias_noise, float)[comp] * scale) ** 2
        self.accel_std = float(accel_std)
        self.max_speed = float(max_speed)
        self.adapt_gain = float(adapt_gain)
        lo, hi = (float(a) for a in accel_bounds)
        if self.adapt_gain and not 0.0 < lo <= self.accel_std <= hi:
            raise ValueError(f"accel_bounds {accel_bounds} must bracket accel_std {accel_std}")
        self._lq_bounds = (2.0 * np.log(max(lo, 1e-9) / self.accel_std),
                           2.0 * np.log(max(hi, 1e-9) / self.accel_std))
        self.gate_probability = gate_probability
        # the NIS a consistent filter shows on the plots it is given, per dof count
        self._nis_target = {m: gated_nis_moments(m, gate_probability)[0] for m in (2, 3)}
        # columns of each sensor's bias slots in the bias block
        self._cols = {k: np.flatnonzero(self.slots // 3 == k) for k in range(len(sensors))}
        self.reset()

    # ---- state -------------------------------------------------------------

    @property
    def dim(self) -> int:
        return 6 + self.slots.size

    def reset(self) -> None:
        n = self.dim
        self._labels = np.zeros(0, dtype=np.int64)  # sorted track labels
        self.x = np.zeros((0, n))
        self.P = np.zeros((0, n, n))
        self.t = np.zeros(0)
        self._b0 = np.zeros((0, self.slots.size))
        self._t0 = np.zeros(0)
        self.log_q = np.zeros(0)  # per track: log of (acceleration level / accel_std)^2
        self._nis: list[Array] = []
        self._nis_m: list[Array] = []
        self._nis_t: list[Array] = []
        self._t_last = float("nan")

    def _add(self, labels: IntArray, plots: PlotArrays) -> None:
        """New filters started at their first plot (bias prior ``N(b0, P0)``)."""
        k = len(plots)
        n, p = self.dim, self.slots.size
        b0 = np.zeros((k, p))  # prior mean: zero relative bias
        geom = plot_geometry(plots, self.sensors)
        x0 = np.zeros((k, n))
        x0[:, :3] = geom.q
        P0 = np.zeros((k, n, n))
        P0[:, :3, :3] = geom.C
        P0[:, 3:6, 3:6] = np.eye(3) * self.max_speed**2 / 3.0
        P0[:, 6:, 6:] = np.diag(self._p0)
        # the plot's own bias: the position is off by -A_s delta_b  (cov(p, b) = -A_s P0_b)
        for s in np.unique(plots.sensor):
            cols = self._cols[int(s)]
            if cols.size == 0:
                continue
            m = plots.sensor == s
            A = geom.A[m][:, :, : cols.size]  # (km, 3, n_s)
            Pb = self._p0[cols]
            cross = -A * Pb  # cov(p, b_s) = -A P0_b
            P0[np.ix_(m, range(3), 6 + cols)] = cross
            P0[np.ix_(m, 6 + cols, range(3))] = cross.transpose(0, 2, 1)
            P0[np.ix_(m, range(3), range(3))] += np.einsum("kij,j,klj->kil", A, Pb, A)
        order = np.argsort(np.concatenate([self._labels, labels]), kind="stable")
        self._labels = np.concatenate([self._labels, labels])[order]
        self.x = np.concatenate([self.x, x0])[order]
        self.P = np.concatenate([self.P, P0])[order]
        self.t = np.concatenate([self.t, plots.time])[order]
        self._b0 = np.concatenate([self._b0, b0])[order]
        self._t0 = np.concatenate([self._t0, plots.time])[order]
        self.log_q = np.concatenate([self.log_q, np.zeros(k)])[order]

    # ---- filtering ---------------------------------------------------------

    def _predict(self, rows: IntArray, t: Array) -> None:
        """CV motion for (p, v), random walk for b: ``P = F P F^T + Q``."""
        dt = t - self.t[rows]
        x = self.x[rows]
        P = self.P[rows]
        x[:, :3] += dt[:, None] * x[:, 3:6]
        F = np.broadcast_to(np.eye(self.dim), P.shape).copy()
        F[:, :3, 3:6] = np.eye(3) * dt[:, None, None]
        P = F @ P @ F.transpose(0, 2, 1)
        P[:, :6, :6] += cv_process_noise_batch(dt, self.accel_std) * np.exp(
            self.log_q[rows])[:, None, None]
        P[:, 6:, 6:] += np.einsum("k,j->kj", np.abs(dt), self._qb)[:, :, None] * np.eye(
            self.slots.size)
        self.x[rows] = x
        self.P[rows] = 0.5 * (P + P.transpose(0, 2, 1))
        self.t[rows] = t

    def _update(self, rows: IntArray, z: Array, s: int) -> Array:
        """EKF update of ``rows`` with one raw plot each from sensor ``s`` (Joseph form)."""
        sensor = self.sensors[s]
        m = sensor.n_components
        x, P = self.x[rows], self.P[rows]
        cols = self._cols[s]
        H = np.zeros((rows.size, m, self.dim))
        H[:, :, :6] = measurement_jacobian(x[:, :6], sensor)
        zhat = measurement_function(x[:, :6], sensor)
        if cols.size:
            H[:, np.arange(cols.size), 6 + cols] = 1.0  # z = h(p) + b_s
            zhat = zhat + x[:, 6 + cols]
        nu = z[:, :m] - zhat
        nu[:, 1:] = wrap_angle(nu[:, 1:])  # nu = wrap(z - h(x))
        R = np.diag(sensor.sigma[:m] ** 2)
        PHt = P @ H.transpose(0, 2, 1)
        S = H @ PHt + R  # S = H P H^T + R
        S = 0.5 * (S + S.transpose(0, 2, 1))
        K = np.linalg.solve(S, PHt.transpose(0, 2, 1)).transpose(0, 2, 1)  # K = P H^T S^-1
        x = x + np.einsum("kij,kj->ki", K, nu)
        IKH = np.eye(self.dim) - K @ H
        P = IKH @ P @ IKH.transpose(0, 2, 1) + K @ R @ K.transpose(0, 2, 1)
        self.x[rows] = x
        self.P[rows] = 0.5 * (P + P.transpose(0, 2, 1))
        return np.einsum("ki,ki->k", nu, np.linalg.solve(S, nu[..., None])[..., 0])

    def update(self, batch: AssociatedBatch) -> None:
        """Run every track's filter over its new plots, scan by scan (vectorised over tracks)."""
        keep = batch.labels >= 0
        if not np.any(keep):
            return
        plots = batch.plots.take(keep)
        labels = batch.labels[keep]
        order = np.lexsort((labels, plots.sensor, plots.time))
        t, s, lab = plots.time[order], plots.sensor[order], labels[order]
        # steps: runs of one sensor at one time; a label appears once per step
        brk = np.flatnonzero((np.diff(t) != 0) | (np.diff(s) != 0) | (np.diff(lab) == 0)) + 1
        for idx in np.split(order, brk):
            lab_i = labels[idx]
            new = ~np.isin(lab_i, self._labels)
            if np.any(new):
                self._add(lab_i[new], plots.take(idx[new]))  # a filter starts at its first plot
            rows = np.searchsorted(self._labels, lab_i)
            upd = ~new
            if np.any(upd):
                r, ii = rows[upd], idx[upd]
                self._predict(r, plots.time[ii])
                s_i = int(plots.sensor[ii[0]])
                nis = self._update(r, plots.z[ii], s_i)
                self._nis.append(nis)
                self._nis_m.append(np.full(nis.size, self.sensors[s_i].n_components))
                self._nis_t.append(plots.time[ii])
                if self.adapt_gain:
                    self._adapt(r, nis, self.sensors[s_i].n_components)
        self._t_last = float(plots.time.max()) if np.isnan(self._t_last) else max(
            self._t_last, float(plots.time.max()))

    def _adapt(self, rows: IntArray, nis: Array, m: int) -> None:
        self.log_q[rows] = self.adapted_log_q(self.log_q[rows], nis, m)

    def adapted_log_q(self, log_q: ArrayLike, nis: ArrayLike, m: int) -> Array:
        """One adaptation step: ``log q + gain (NIS / target - 1)``, bounded (``adapt_gain``).

        Shared by the batched filters and the filterpy reference.
        """
        lo, hi = self._lq_bounds
        step = self.adapt_gain * (np.asarray(nis, float) / self._nis_target[m] - 1.0)
        return np.clip(np.asarray(log_q, float) + step, lo, hi)

    @property
    def accel_levels(self) -> Array:
        """Current white-noise acceleration level of each track, m/s^2."""
        return self.accel_std * np.exp(0.5 * self.log_q)

    # ---- combining the tracks ----------------------------------------------

    def estimate(self) -> RelativeBias:
        """Information fusion of the tracks' bias marginals, priors removed."""
        p = self.slots.size
        ne = NormalEquations.empty(self.slots)
        if self.x.shape[0] == 0:
            return RelativeBias.zero(self.sensors)
        now = self._t_last
        Pb = self.P[:, 6:, 6:] + (np.abs(now - self.t)[:, None] * self._qb)[:, :, None] * np.eye(p)
        P0 = np.diag(self._p0)[None] + (np.abs(now - self._t0)[:, None] * self._qb)[:, :, None] \
            * np.eye(p)
        Ipost = np.linalg.inv(Pb)
        I0 = np.linalg.inv(P0)
        m = self.x[:, 6:]
        Ik = Ipost - I0  # I_k = P_k^-1 - P0^-1
        ik = np.einsum("kij,kj->ki", Ipost, m) - np.einsum("kij,kj->ki", I0, self._b0)
        ne.H = 0.5 * (Ik.sum(0) + Ik.sum(0).T)
        ne.g = ik.sum(0)
        ne.n_groups = int(self.x.shape[0])
        ne.last_time = now
        sol, cov, det = solve_normal(ne)
        flat = np.zeros(3 * len(self.sensors))
        flat[self.slots[det]] = sol[det]
        X = flat.reshape(-1, 3)
        X[:, 1:] = wrap_angle(X[:, 1:])
        return relative_bias_from(self.sensors, X, ne, cov, det)

    @property
    def nis(self) -> Array:
        """NIS of every update so far (m dof each), for consistency checks."""
        return np.concatenate(self._nis) if self._nis else np.zeros(0)

    @property
    def nis_dof(self) -> NDArray[np.int64]:
        """Degrees of freedom ``m`` of each entry of :attr:`nis` (2 or 3)."""
        return np.concatenate(self._nis_m) if self._nis_m else np.zeros(0, dtype=np.int64)

    @property
    def nis_time(self) -> Array:
        """Time of each entry of :attr:`nis`, s."""
        return np.concatenate(self._nis_t) if self._nis_t else np.zeros(0)

    def nis_bin_sums(self, width: float = 1.0) -> Array:
        """The NIS binned in time, for the Monte Carlo consistency test against time.

        See :func:`nis_bin_sums`.
        """
        return nis_bin_sums(self.nis, self.nis_dof, self.nis_time, width, self.gate_probability)

    def nis_reference(self) -> tuple[float, float]:
        """What the NIS of these updates would sum to for a consistent filter, and its variance.

        Per update the (gated, see ``gate_probability``) chi-square moments of
        :func:`gated_nis_moments`, summed (updates are independent for a
        consistent filter); Monte Carlo runs add these up.
        """
        dofs, counts = np.unique(self.nis_dof, return_counts=True)
        mom = np.array([gated_nis_moments(int(m), self.gate_probability) for m in dofs])
        if mom.size == 0:
            return 0.0, 0.0
        return float(counts @ mom[:, 0]), float(counts @ mom[:, 1])

    def nis_expected(self) -> tuple[float, float]:
        """Mean NIS a consistent filter would show on these updates, and its 95 % half-width.

        From :meth:`nis_reference`: ``sum E / n`` and ``1.96 sqrt(sum var) / n``.
        """
        n = self.nis_dof.size
        if n == 0:
            return float("nan"), float("nan")
        total, var = self.nis_reference()
        return total / n, 1.96 * float(np.sqrt(var)) / n


class TrackAugmentedEKF:
    """One track's augmented-state filter on :class:`filterpy.kalman.ExtendedKalmanFilter`.

    The readable reference of :class:`AugmentedEKF`'s batched path (the same
    model, prior and Joseph-form update); tests show both give the same
    posterior.  ``x = [p, v, b]`` with ``b`` over ``active_slots(sensors)``.
    """

    def __init__(self, owner: AugmentedEKF, row: int) -> None:
        from filterpy.kalman import ExtendedKalmanFilter

        self.owner = owner
        n = owner.dim
        self.kf = ExtendedKalmanFilter(dim_x=n, dim_z=3)
        self.kf.x = owner.x[row].copy()
        self.kf.P = owner.P[row].copy()
        self.t = float(owner.t[row])
        self.log_q = float(owner.log_q[row])

    def predict_to(self, t: float) -> None:
        o = self.owner
        dt = t - self.t
        n = o.dim
        F = np.eye(n)
        F[:3, 3:6] = np.eye(3) * dt
        Q = np.zeros((n, n))
        Q[:6, :6] = cv_process_noise_batch(np.array([dt]), o.accel_std)[0] * np.exp(self.log_q)
        Q[6:, 6:] = np.diag(abs(dt) * o._qb)
        self.kf.F, self.kf.Q = F, Q
        self.kf.predict()  # x = F x, P = F P F^T + Q
        self.t = t

    def update(self, z: Array, s: int) -> None:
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

        self.kf.dim_z = m
        self.kf.update(np.asarray(z[:m], float), HJ, hx, R=np.diag(sensor.sigma[:m] ** 2),
                       residual=residual)
        self.kf.P = 0.5 * (self.kf.P + self.kf.P.T)
        if o.adapt_gain:  # the same adaptation of the acceleration level
            y = np.asarray(self.kf.y, float).reshape(-1)
            self.log_q = float(o.adapted_log_q(self.log_q, y @ np.linalg.solve(self.kf.S, y), m))
