"""Augmented-state EKF relative-bias estimator (``ekf``).

Each associated track gets its own filter whose state is the target's
position and velocity *augmented* with the relative biases of every
non-reference radar (the active slots of :func:`mudeca.bias.model.active_slots`)::

    x = [p (3), v (3), b (p)]        CV motion for (p, v), random walk for b
    z_s = h_s(p - v tau_s) + E_s b + r g_s 1e-6 e_r + n_s
                                     E_s picks radar s's polar offsets (none for the
                                     reference); a clock offset tau_s and a range gain
                                     g_s (ppm) when the radar estimates them

The track filter is an interacting multiple model (IMM) of such extended
Kalman filters that differ only in the targets' white-noise acceleration
level (a quiet mode for straight flight, a manoeuvre mode), with Markov
switching; each track's bias posterior is the modes' moment-matched mixture.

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

A moving bias, without tuning (``adaptive``): the increments of ``(I, i)`` over
10-s blocks, each block's information alone, go to a
:class:`~mudeca.bias.recursive.DriftMonitor`; for the components it finds moving
(random-walk intensity ``q``) the estimate is the random-walk information filter
over the blocks (``I <- (I^-1 + q dt)^-1`` between them), not ``q`` added to every
track's bias states (which would count the one walk the tracks share once per track).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mudeca.bias.augmented_kernel import AVAILABLE as KERNEL_AVAILABLE
from mudeca.bias.augmented_kernel import compiled_update, fused_information
from mudeca.bias.augmented_screen import CausalScreen
from mudeca.bias.augmented_solve import FusedSolver
from mudeca.bias.model import active_slots, chi2_quantile
from mudeca.bias.nis import gated_nis_moments, nis_bin_sums
from mudeca.bias.protocol import AssociatedBatch
from mudeca.bias.recursive import DriftMonitor, monitor_block
from mudeca.bias.relative import RelativeBias
from mudeca.tracker.ekf import measurement_model
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.motion import cv_process_noise_batch
from mudeca.tracker.plots import PlotArrays, plot_geometry
from mudeca.tracker.sensors import RANGE_GAIN, STRIDE, TIME, SensorSet

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


#: Fused information of a bias slot below this fraction of its prior information
#: is the rounding of removing the priors (``P_k^-1 - P0^-1``), not data.
INFO_FLOOR = 1e-6


class AugmentedEKF:
    """The ``ekf`` estimator: per-track augmented-state IMM filters fused by information.

    Each track runs an interacting multiple model (IMM) filter: one
    augmented-state EKF per motion mode, every mode a nearly-constant-velocity
    model with its own white-noise acceleration level, and Markov switching
    between them.  The scenario's (and real) targets fly straight most of the
    time, where the matched process noise is close to zero and any larger
    level makes the filter conservative; they also turn, dive and accelerate,
    where a small level lags.  A quiet mode (``0.02 m/s^2``) and a manoeuvre
    mode (``60 m/s^2``, about 6 g) cover both; the mode probabilities follow the plots'
    likelihoods.  The bias states are common to every mode.

    Parameters
    ----------
    sensors : SensorSet
    prior_sigma : tuple of float
        1-sigma of each track's bias prior: range (m), azimuth (deg), elevation (deg),
        and, for radars that estimate them, range gain (ppm) and clock offset (s).
        It must be wide compared with what one track learns, and its information
        is removed again when the tracks are combined.
    bias_noise : tuple of float
        Random-walk intensity of the bias states: range (m/sqrt(s)), azimuth and
        elevation (deg/sqrt(s)); zero for constant biases.
    accel_modes : tuple of float
        White-noise acceleration level of each motion mode, m/s^2.  One level:
        a single CV filter per track (no switching).
    mode_sojourn : tuple of float
        Mean time spent in each mode before switching, s (one per mode): the
        Markov chain's prior.  The defaults, 300 s quiet and 10 s manoeuvring,
        keep the manoeuvre mode's probability near 1 % on straight flight.
    max_speed : float
        Initial velocity uncertainty, m/s (uniform-ish: sigma = max_speed / sqrt(3)).
    gate_probability : float, optional
        The plots reach the filters through a chi-square gate of this
        probability (the closed loop's), so a consistent filter's NIS follows
        the truncated chi-square (:func:`gated_nis_moments`), the reference of
        :meth:`nis_reference`; None: ungated plots.
    adaptive : bool
        Notice a moving bias (default on; only with ``bias_noise`` zero), see the
        module's docstring.
    drift_block, drift_false_alarm : float
        The monitor's block length (s) and false-alarm probability.
    outlier_probability : float, optional
        Against wrong associations (None: off): plots that do not fit their own track
        are left out (:meth:`_screen`, counted in :attr:`screened`), and a track update
        whose NIS exceeds this quantile is not made (counted in :attr:`rejected`).

    Attributes
    ----------
    x, P : ndarray, shapes (K M, n) and (K M, n, n)
        Every mode's state and covariance, track-major: row ``k M + j`` is
        mode ``j`` of the ``k``-th track of :attr:`labels`.
    t : ndarray, shape (K M,)
        Time of each row's last update.
    mu : ndarray, shape (K, M)
        Mode probabilities (see :attr:`mode_probabilities`).

    Notes
    -----
    One IMM cycle (Blom and Bar-Shalom, 1988) per track and plot: with
    ``Pi(dt)`` the mode transition probabilities (:meth:`transition`), the
    predicted mode probabilities ``c_j = sum_i Pi_ij mu_i`` and mixing weights
    ``mu_{i|j} = Pi_ij mu_i / c_j`` give each mode's starting point
    ``x0_j = sum_i mu_{i|j} x_i``, ``P0_j = sum_i mu_{i|j} (P_i + (x_i - x0_j)(.)^T)``;
    each mode then predicts with its own level and updates on the raw plot
    (Joseph form), and ``mu_j ~ c_j N(nu_j; 0, S_j)``.  The per-track bias
    posterior is the modes' moment-matched mixture (:meth:`bias_marginals`),
    fused over the tracks as above.
    """

    name = "ekf"

    def __init__(
        self,
        sensors: SensorSet,
        *,
        prior_sigma: tuple[float, ...] = (2000.0, 3.0, 3.0, 1000.0, 2.0),
        bias_noise: tuple[float, float, float] = (0.0, 0.0, 0.0),
        accel_modes: tuple[float, ...] = (0.02, 60.0),
        mode_sojourn: tuple[float, ...] = (300.0, 10.0),
        max_speed: float = 700.0,
        gate_probability: float | None = None,
        adaptive: bool = True,
        drift_block: float = 10.0,
        drift_false_alarm: float = 1e-3,
        outlier_probability: float | None = 0.999,
    ) -> None:
        self.sensors = sensors
        self.outlier_probability = outlier_probability
        self._sigma = np.array([s_.sigma for s_ in sensors])
        self.slots = active_slots(sensors)
        comp = self.slots % STRIDE
        scale = np.where((comp == 1) | (comp == 2), np.pi / 180.0, 1.0)
        prior = np.asarray(tuple(prior_sigma) + (1000.0, 2.0)[len(prior_sigma) - 3:], float)
        noise = np.zeros(STRIDE)
        noise[: len(bias_noise)] = bias_noise
        self._p0 = (prior[comp] * scale) ** 2
        self._qb = (noise[comp] * scale) ** 2
        self.adaptive = bool(adaptive) and not np.any(self._qb > 0)
        self.drift_block = float(drift_block)
        self.drift_false_alarm = float(drift_false_alarm)
        self.accel_modes = tuple(float(a) for a in np.atleast_1d(accel_modes))
        M = len(self.accel_modes)
        if M == 0 or min(self.accel_modes) < 0:
            raise ValueError(f"accel_modes {accel_modes}: give one or more levels >= 0 (m/s^2)")
        self.n_modes = M
        self._q_mode = np.asarray(self.accel_modes) ** 2  # acceleration variance per mode
        sojourn = np.atleast_1d(np.asarray(mode_sojourn, float))
        if M > 1 and (sojourn.size != M or not np.all(sojourn > 0)):
            raise ValueError(f"mode_sojourn {mode_sojourn}: give {M} positive mean times (s)")
        self.mode_sojourn = tuple(sojourn) if M > 1 else ()
        if M > 1:
            lam = 1.0 / sojourn
            G = (lam[:, None] / (M - 1)) * (1.0 - np.eye(M)) - np.diag(lam)  # generator
            w, V = np.linalg.eig(G)  # real: G is similar to a symmetric matrix
            self._gen = (w.real, V.real, np.linalg.inv(V).real)
            # start: the chain's stationary probabilities (sojourn-weighted)
            self._mu0 = sojourn / sojourn.sum()
        else:
            self._mu0 = np.ones(1)
        self.max_speed = float(max_speed)
        self.gate_probability = gate_probability
        # columns of each sensor's bias slots in the bias block
        self._cols = {k: np.flatnonzero(self.slots // STRIDE == k) for k in range(len(sensors))}
        self._comp = comp
        #: Run the filtering compiled (:func:`mudeca.bias.augmented_kernel.compiled_update`;
        #: the same numbers as :meth:`_imm_step` to rounding), when numba is there.
        self.compiled = KERNEL_AVAILABLE
        self._sens: tuple | None = None  # the sensors' arrays for the compiled pass
        self._solver = FusedSolver(sensors, self.slots, INFO_FLOOR / self._p0)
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
        self.q = np.zeros(0)  # per row (track x mode): acceleration variance, m^2/s^4
        self.mu = np.zeros((0, self.n_modes))  # per track: mode probabilities
        self._nis: list[Array] = []
        self._nis_m: list[Array] = []
        self._nis_t: list[Array] = []
        self._t_last = float("nan")
        self.rejected = 0  # updates gated out (NIS beyond the outlier quantile)
        self.screened = 0  # plots left out by screen_labels
        self._screener = (CausalScreen(self._sigma, self.outlier_probability)
                          if self.outlier_probability is not None else None)
        p = self.slots.size
        self.monitor = (DriftMonitor(self.slots, monitor_block(self.sensors, self.drift_block),
                                     false_alarm=self.drift_false_alarm)
                        if self.adaptive else None)
        self._snap = (np.zeros((p, p)), np.zeros(p))  # fused information at the last block edge
        self._snap_k: int | None = None
        self._snap_t = self._block_t0 = float("nan")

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
            # (km, 3, n_s): the polar columns, the gain's along range; a clock's is -v, and v
            # is not known at the first plot: zero (the prior velocity's mean)
            comp = self._comp[cols]
            A = np.zeros((int(m.sum()), 3, cols.size))
            polar = comp < 3
            A[:, :, polar] = geom.A[m][:, :, comp[polar]]
            A[:, :, comp == RANGE_GAIN] = (geom.A[m][:, :, 0] * plots.z[m, :1] * 1e-6)[:, :, None]
            Pb = self._p0[cols]
            cross = -A * Pb  # cov(p, b_s) = -A P0_b
            P0[np.ix_(m, range(3), 6 + cols)] = cross
            P0[np.ix_(m, 6 + cols, range(3))] = cross.transpose(0, 2, 1)
            P0[np.ix_(m, range(3), range(3))] += np.einsum("kij,j,klj->kil", A, Pb, A)
        M = self.n_modes
        order = np.argsort(np.concatenate([self._labels, labels]), kind="stable")
        rows = (order[:, None] * M + np.arange(M)).ravel()  # every mode's row, track order
        self._labels = np.concatenate([self._labels, labels])[order]
        self.x = np.concatenate([self.x, np.repeat(x0, M, axis=0)])[rows]
        self.P = np.concatenate([self.P, np.repeat(P0, M, axis=0)])[rows]
        self.t = np.concatenate([self.t, np.repeat(plots.time, M)])[rows]
        self._b0 = np.concatenate([self._b0, b0])[order]
        self._t0 = np.concatenate([self._t0, plots.time])[order]
        self.q = np.concatenate([self.q, np.tile(self._q_mode, k)])[rows]
        self.mu = np.concatenate([self.mu, np.tile(self._mu0, (k, 1))])[order]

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
        P[:, :6, :6] += cv_process_noise_batch(dt, 1.0) * self.q[rows][:, None, None]
        P[:, 6:, 6:] += np.einsum("k,j->kj", np.abs(dt), self._qb)[:, :, None] * np.eye(
            self.slots.size)
        self.x[rows] = x
        self.P[rows] = 0.5 * (P + P.transpose(0, 2, 1))
        self.t[rows] = t

    def _update(self, rows: IntArray, z: Array, s: int) -> tuple[Array, Array, Array]:
        """EKF update of ``rows`` with one raw plot each from sensor ``s`` (Joseph form).

        Returns each row's NIS, innovation ``nu`` and its covariance ``S``.
        """
        sensor = self.sensors[s]
        m = sensor.n_components
        x, P = self.x[rows], self.P[rows]
        cols = self._cols[s]
        comp = self._comp[cols]
        H = np.zeros((rows.size, m, self.dim))
        seen = x[:, :6]
        clock = cols[comp == TIME]
        if clock.size:  # where the target was tau before the stamp: p - v tau
            seen = seen.copy()
            seen[:, :3] -= x[:, 3:6] * x[:, 6 + clock]
        zhat, Hp = measurement_model(seen, sensor)
        H[:, :, :3] = Hp
        polar = cols[comp < 3]
        if polar.size:
            H[:, comp[comp < 3], 6 + polar] = 1.0  # z = h(p) + b_s
            zhat = zhat + x[:, 6 + polar]
        if clock.size:
            H[:, :, 3:6] = -Hp * x[:, 6 + clock][:, :, None]  # d/dv of h(p - v tau)
            H[:, :, 6 + clock[0]] = -np.einsum("kmi,ki->km", Hp, x[:, 3:6])  # d/dtau
        gain = cols[comp == RANGE_GAIN]
        if gain.size:  # r (1 + g 1e-6)
            H[:, 0, 6 + gain[0]] = zhat[:, 0] * 1e-6
            zhat = zhat.copy()
            zhat[:, 0] += zhat[:, 0] * x[:, 6 + gain[0]] * 1e-6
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
        return np.einsum("ki,ki->k", nu, np.linalg.solve(S, nu[..., None])[..., 0]), nu, S

    @property
    def mode_probabilities(self) -> Array:
        """Each track's mode probabilities ``(K, n_modes)``, in :attr:`labels` order."""
        return self.mu.copy()

    @property
    def labels(self) -> IntArray:
        """Track labels of the filters, sorted (the row order of per-track arrays)."""
        return self._labels.copy()

    def transition(self, dt: ArrayLike) -> Array:
        """Mode transition probabilities over ``dt``: ``Pi[k, i, j] = P(j at t + dt | i at t)``.

        A continuous-time Markov chain: mode ``i`` lasts ``mode_sojourn[i]`` on
        average and then switches to any other mode alike (generator ``G``),
        ``Pi(dt) = expm(G dt)``, whatever the (irregular) update intervals.
        """
        w, V, Vi = self._gen
        e = np.exp(np.multiply.outer(np.abs(np.asarray(dt, float)), w))  # (k, M)
        return np.einsum("ij,kj,jl->kil", V, e, Vi)

    def _imm_step(self, tracks: IntArray, t: Array, z: Array, s: int) -> Array:
        """One IMM cycle of ``tracks`` at their plots ``z`` (times ``t``): mix, predict, update.

        Returns the NIS of the mixture's prediction, ``nu^T S^-1 nu`` with
        ``nu = sum_j c_j nu_j`` and ``S = sum_j c_j (S_j + (nu_j - nu)(nu_j - nu)^T)``, the
        predicted mode probabilities ``c``: the exact mean and covariance of the
        mixture predicting the plot, so a consistent IMM's NIS averages ``m``.
        """
        M, k, n = self.n_modes, tracks.size, self.dim
        rows = (tracks[:, None] * M + np.arange(M)).ravel()
        Pi = self.transition(t - self.t[rows[::M]])
        mu = self.mu[tracks]
        c = np.einsum("kij,ki->kj", Pi, mu)  # predicted mode probabilities
        w = Pi * mu[:, :, None] / np.maximum(c[:, None, :], 1e-300)  # mu_{i|j}
        x = self.x[rows].reshape(k, M, n)
        P = self.P[rows].reshape(k, M, n, n)
        x0 = np.einsum("kij,kin->kjn", w, x)  # mixed means per mode j
        d = x[:, :, None, :] - x0[:, None, :, :]  # (k, i, j, n)
        P0 = np.einsum("kij,kinm->kjnm", w, P) + np.einsum("kij,kijn,kijm->kjnm", w, d, d)
        self.x[rows] = x0.reshape(-1, n)
        self.P[rows] = P0.reshape(-1, n, n)
        self._predict(rows, np.repeat(t, M))
        nis_j, nu, S = self._update(rows, np.repeat(z, M, axis=0), s)
        m = nu.shape[1]
        nu, S, nis_j = nu.reshape(k, M, m), S.reshape(k, M, m, m), nis_j.reshape(k, M)
        # mode probabilities: mu_j ~ c_j N(nu_j; 0, S_j)
        logl = -0.5 * (nis_j + np.linalg.slogdet(S)[1])
        logl += np.log(np.maximum(c, 1e-300)) - logl.max(axis=1, keepdims=True)
        post = np.exp(logl)
        self.mu[tracks] = post / post.sum(axis=1, keepdims=True)
        nu_c = np.einsum("kj,kjm->km", c, nu)
        dn = nu - nu_c[:, None, :]
        S_c = np.einsum("kj,kjab->kab", c, S) + np.einsum("kj,kja,kjb->kab", c, dn, dn)
        return np.einsum("ka,ka->k", nu_c, np.linalg.solve(S_c, nu_c[..., None])[..., 0])

    def update(self, batch: AssociatedBatch) -> None:
        """Run every track's filter over its new plots, scan by scan (vectorised over tracks)."""
        labels = batch.labels
        if self.outlier_probability is not None:  # wrong associations, plot by plot
            labels = self._screen(batch.plots, labels)
        keep = np.flatnonzero(labels >= 0)
        if not keep.size:
            return
        if self.compiled and self.n_modes > 1:  # (the batch's arrays as they are, by index)
            p = batch.plots
            order = keep[np.lexsort((labels[keep], p.sensor[keep], p.time[keep]))]
            compiled_update(self, p, labels, order)
            return
        plots = batch.plots.take(keep)
        labels = labels[keep]
        order = np.lexsort((labels, plots.sensor, plots.time))
        t, s, lab = plots.time[order], plots.sensor[order], labels[order]
        # steps: runs of one sensor at one time; a label appears once per step
        brk = np.flatnonzero((np.diff(t) != 0) | (np.diff(s) != 0) | (np.diff(lab) == 0)) + 1
        for idx in np.split(order, brk):
            if self.monitor is not None:
                self._block_edge(float(plots.time[idx[0]]))
            lab_i = labels[idx]
            new = ~np.isin(lab_i, self._labels)
            if np.any(new):
                self._add(lab_i[new], plots.take(idx[new]))  # a filter starts at its first plot
            tracks = np.searchsorted(self._labels, lab_i)
            upd = ~new
            if np.any(upd):
                r, ii = tracks[upd], idx[upd]
                s_i = int(plots.sensor[ii[0]])
                M = self.n_modes
                rows = (r[:, None] * M + np.arange(M)).ravel()
                saved = (self.x[rows], self.P[rows], self.t[rows], self.mu[r])
                if self.n_modes > 1:
                    nis = self._imm_step(r, plots.time[ii], plots.z[ii], s_i)
                else:
                    self._predict(r, plots.time[ii])
                    nis = self._update(r, plots.z[ii], s_i)[0]
                m_s = self.sensors[s_i].n_components
                ok = np.ones(nis.size, dtype=bool)
                if self.outlier_probability is not None:
                    ok = nis <= chi2_quantile(self.outlier_probability, m_s)
                    if not ok.all():  # gated out: the track stays as it was
                        bad = np.repeat(~ok, M)
                        self.x[rows[bad]], self.P[rows[bad]] = saved[0][bad], saved[1][bad]
                        self.t[rows[bad]], self.mu[r[~ok]] = saved[2][bad], saved[3][~ok]
                        self.rejected += int(np.count_nonzero(~ok))
                self._nis.append(nis[ok])
                self._nis_m.append(np.full(int(ok.sum()), m_s))
                self._nis_t.append(plots.time[ii][ok])
            self._snap_t = float(plots.time[idx[0]])
        self._t_last = float(plots.time.max()) if np.isnan(self._t_last) else max(
            self._t_last, float(plots.time.max()))

    def _screen(self, plots: PlotArrays, labels: IntArray) -> IntArray:
        """``labels`` with the plots that do not follow their track set to -1.

        :func:`~mudeca.bias.alignment.screen_labels` in its causal form, with the
        last three plots of every track and radar from earlier batches as context,
        so that the decisions do not depend on how the plots are cut into batches
        (:class:`~mudeca.bias.augmented_screen.CausalScreen`).
        """
        out = self._screener.screen(plots, labels)
        self.screened += int(np.count_nonzero((out < 0) & (labels >= 0)))
        return out

    @property
    def accel_levels(self) -> Array:
        """Each track's white-noise acceleration level, m/s^2: ``sqrt(sum_j mu_j a_j^2)``.

        Near the quiet mode's level on straight flight, rising towards the
        manoeuvre mode's while the target turns, dives or accelerates.
        """
        q = self.q.reshape(-1, self.n_modes)
        return np.sqrt(np.einsum("kj,kj->k", self.mu, q))

    # ---- combining the tracks ----------------------------------------------

    def bias_marginals(self) -> tuple[Array, Array, Array]:
        """Each track's bias posterior: mean ``(K, p)``, covariance ``(K, p, p)``, time ``(K,)``.

        With several modes, the moment-matched mixture over the mode
        probabilities ``mu``: ``m = sum_j mu_j m_j``,
        ``P = sum_j mu_j (P_j + (m_j - m)(m_j - m)^T)``.
        """
        M, K, p = self.n_modes, self._labels.size, self.slots.size
        xb = self.x[:, 6:].reshape(K, M, p)
        Pb = self.P[:, 6:, 6:].reshape(K, M, p, p)
        m = np.einsum("kj,kja->ka", self.mu, xb)
        d = xb - m[:, None, :]
        P = np.einsum("kj,kjab->kab", self.mu, Pb) + np.einsum("kj,kja,kjb->kab", self.mu, d, d)
        return m, P, self.t[::M]

    def finalize(self) -> RelativeBias:
        """The estimate at the end of the data: :meth:`estimate` (nothing is deferred)."""
        return self.estimate()

    def _fused_information(self, now: float) -> tuple[Array, Array]:
        """``(sum_k I_k, sum_k i_k)`` at ``now``: the tracks' bias information, priors removed."""
        p = self.slots.size
        if self.compiled:  # (bias/augmented_kernel.py: the same sums, track by track)
            H, g = np.empty((p, p)), np.empty(p)
            fused_information(self.x, self.P, self.mu, self.t, self._t0, self._b0, self._p0,
                              self._qb, float(now), H, g)
            return 0.5 * (H + H.T), g
        m, Pb, t = self.bias_marginals()
        Pb = Pb + (np.abs(now - t)[:, None] * self._qb)[:, :, None] * np.eye(p)
        P0 = np.diag(self._p0)[None] + (np.abs(now - self._t0)[:, None] * self._qb)[:, :, None] \
            * np.eye(p)
        Ipost = np.linalg.inv(Pb)
        I0 = np.zeros_like(P0)  # (the prior is diagonal)
        i = np.arange(p)
        I0[:, i, i] = 1.0 / P0[:, i, i]
        Ik = Ipost - I0  # I_k = P_k^-1 - P0^-1
        ik = np.einsum("kij,kj->ki", Ipost, m) - np.einsum("kij,kj->ki", I0, self._b0)
        return 0.5 * (Ik.sum(0) + Ik.sum(0).T), ik.sum(0)

    def track_information(self) -> tuple[IntArray, Array, Array]:
        """Each track's bias information, its prior removed: what :meth:`estimate` sums.

        Returns
        -------
        labels : ndarray of int, shape (K,)
            The tracks (:attr:`labels`).
        I, i : ndarray, shapes (K, p, p) and (K, p)
            ``I_k = P_k^-1 - P0^-1`` and ``i_k = P_k^-1 m_k - P0^-1 b0`` over the active
            slots, each track's marginal (and prior) predicted to the last plot's time
            when the biases drift (``bias_noise``).
        """
        p = self.slots.size
        m, Pb, t = self.bias_marginals()
        now = self._t_last
        Pb = Pb + (np.abs(now - t)[:, None] * self._qb)[:, :, None] * np.eye(p)
        d0 = self._p0[None] + np.abs(now - self._t0)[:, None] * self._qb  # (a diagonal prior)
        Ipost = np.linalg.inv(Pb) if Pb.shape[0] else Pb
        Ik = Ipost - np.eye(p)[None] / d0[:, :, None]
        ik = np.einsum("kij,kj->ki", Ipost, m) - self._b0 / d0
        return self._labels.copy(), 0.5 * (Ik + Ik.transpose(0, 2, 1)), ik

    @property
    def information_floor(self) -> Array:
        """Per active slot, fused information below which a slot is undetermined (rounding)."""
        return INFO_FLOOR / self._p0

    def _block_edge(self, t: float) -> None:
        """Before a plot at ``t``: on entering a new block, hand the last one's information on."""
        mon = self.monitor
        if np.isnan(mon.origin):
            mon.origin = t
        k = mon.block_index(t)
        if self._snap_k is None:
            self._snap_k, self._block_t0 = k, t
        elif k > self._snap_k and self.x.shape[0]:
            H, g = self._fused_information(self._snap_t)
            mon.add(self._snap_t, H - self._snap[0], g - self._snap[1], self._block_t0)
            self._snap, self._snap_k, self._block_t0 = (H, g), k, t

    def estimate(self) -> RelativeBias:
        """Information fusion of the tracks' bias marginals, priors removed (moving: see above)."""
        if self.x.shape[0] == 0:
            return RelativeBias.zero(self.sensors)
        now = self._t_last
        H, g = self._fused_information(now)
        if self.monitor is not None and self.monitor.moving:
            H, g = self.monitor.tracked(now, H - self._snap[0], g - self._snap[1])
        # P_k^-1 - P0^-1 cancels to rounding where a track saw nothing of a slot:
        # information below INFO_FLOOR of the prior's is that rounding, not data,
        # and the slot stays undetermined (else sigma ~ 1e10 m would pass as an estimate);
        # then solve_normal and relative_bias_from, the same numbers (bias/augmented_solve.py)
        return self._solver.estimate(H, g, int(self._labels.size), now)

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

    def nis_bin_sums(self, width: float = 1.0, origin: float = 0.0) -> Array:
        """The NIS binned in time from ``origin``, for the Monte Carlo test against time.

        See :func:`nis_bin_sums`.
        """
        return nis_bin_sums(self.nis, self.nis_dof, self.nis_time, width, self.gate_probability,
                            origin)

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
