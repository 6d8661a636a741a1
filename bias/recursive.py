"""Recursive generalised least squares with exponential forgetting or a sliding window.

For time-varying biases (the drift, random-walk and periodic factors of the
paper's eq. 1) the batch solution over all data lags behind.  This estimator
keeps the normal equations of the *absolute* relative bias,

    H(t) = lambda H(t') + sum_k H_k,          lambda = exp(-(t - t') / tau)
    b(t) = lambda b(t') + sum_k (H_k X_k + g_k),

where group ``k`` was linearised at the compensation ``X_k`` in force when it
arrived and ``(H_k, g_k)`` are its GLS terms for the residual (:mod:`mudeca.bias.model`),
and reports ``X(t) = H(t)^-1 b(t)``.  New groups are re-linearised a few
times at the updated estimate (Gauss-Newton on the new data), so large
initial biases carry no linearisation error.  With ``window`` the
contributions older than the window are subtracted instead of decayed.

Groups are formed on a buffer of recent plots; a group is taken once the
data bracketing it are complete (its time is more than ``lag`` seconds
before the newest plot).

Noticing a moving bias (:class:`DriftMonitor`).  The estimators of a
time-varying bias (``rls``, ``sliding``, ``ekf``) hand the information of
their new groups to a monitor that cuts it into blocks of 10 s, solves each
block on its own and tests, per bias component, whether the block estimates
scatter as a constant bias does or move (a random-walk likelihood-ratio test
and a slope test, :func:`random_walk_test`); when they move it estimates the random-walk
intensity ``q`` and the estimator widens accordingly: ``rls`` adds the process
noise ``q dt`` to its information (:func:`random_walk_information`), ``ekf``
reports the random-walk filter over the blocks, ``sliding`` adds to its
covariance what a random walk of that intensity moves within its window.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mudeca.bias import drift_kernel
from mudeca.bias.drift_kernel import median_rows
from mudeca.bias.model import active_slots, chi2_quantile, iter_factors
from mudeca.bias.protocol import AssociatedBatch, concat_plots
from mudeca.bias.relative import RelativeBias
from mudeca.bias.solve import (
    NormalEquations,
    _chi2_dof,
    _robust_scale,
    build_alignment,
    compensate,
    relative_bias_from,
    robust_scale,
    solve_normal,
)
from mudeca.bias.velocity import with_label_velocity
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.quantiles import chi2_isf, norm_isf
from mudeca.tracker.sensors import STRIDE, SensorSet

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Gauss-Newton passes at most of the robust (cold) start of :class:`RecursiveGLS`.
ROBUST_PASSES = 20


def random_walk_information(H: Array, b: Array, q_dt: Array) -> tuple[Array, Array]:
    """Information ``(H, b)`` after the state takes a random-walk step of covariance ``diag(q_dt)``.

    The prediction step of the information filter: ``(H^-1 + Q)^-1`` by
    Woodbury on the slots with ``q_dt > 0`` (``E`` selects them),
    ``H' = H - H E (Q_E^-1 + E^T H E)^-1 E^T H`` and ``b' = b - H E (.)^-1 E^T b``
    (the mean ``H^-1 b`` is unchanged), valid for a singular ``H`` (undetermined
    slots) too.  ``q_dt`` all zero returns the input.
    """
    e = np.flatnonzero(np.asarray(q_dt) > 0)
    if e.size == 0:
        return H, b
    M = np.diag(1.0 / q_dt[e]) + H[np.ix_(e, e)]
    HE = H[:, e]
    Hn = H - HE @ np.linalg.solve(M, HE.T)
    bn = b - HE @ np.linalg.solve(M, b[e])
    return 0.5 * (Hn + Hn.T), bn


def random_walk_test(t: Array, x: Array, c: Array, false_alarm: float = 1e-3) -> float:
    """Random-walk intensity ``q`` of a sequence of independent estimates, or 0 if it stands still.

    The model: ``x_k = theta(t_k) + e_k``, ``e_k ~ N(0, s c_k)``, ``theta`` a random walk
    of intensity ``q`` (``Var(theta(t') - theta(t)) = q |t' - t|``, the random-walk factor of
    the paper's eq. 1).  Two tests of ``q = 0`` (a constant bias), each at half the
    false-alarm probability:

    * the likelihood ratio of the random walk, ``2 (l(q, s) - l(0, s))`` maximised over a
      grid of ``q`` (relative to ``median(c) / median(dt)``, 1e-3 to 1e3) and of the noise
      scale ``s`` (0.5 to 3, so that a mis-scaled ``c`` is not taken for a moving bias:
      only the random walk correlates successive errors), against its null distribution
      (half chi-square with 1 dof, at the boundary); the likelihood is that of a scalar
      Kalman filter's innovations from a diffuse start;
    * the weighted least-squares slope of ``x`` against ``t`` in units of its standard
      error (``c`` scaled up by the fit's residual chi-square per dof when above 1), the
      most powerful test against a steady drift.

    When either rejects, the maximum-likelihood ``q > 0`` is returned (a linear drift
    of rate ``r`` over blocks ``dt`` apart gives about ``r^2 dt``).

    Parameters
    ----------
    t, x, c : ndarray, shape (K,)
        Times (s, increasing), estimates and their variances (> 0).
    false_alarm : float
        Probability that a sequence of constant-bias estimates is declared moving.

    Returns
    -------
    float
        ``q`` (units of ``x`` squared per second); 0 when no movement is detected or
        ``K < 4``.
    """
    return float(random_walk_tests(t, np.asarray(x, float)[None], np.asarray(c, float)[None],
                                   false_alarm)[0])


def random_walk_tests(t: Array, x: Array, c: Array, false_alarm: float = 1e-3) -> Array:
    """:func:`random_walk_test` of several sequences at the same times, at once (row by row
    the same numbers).

    Parameters
    ----------
    t : ndarray, shape (K,)
        Times (s, increasing).
    x, c : ndarray, shape (p, K)
        One sequence of estimates and their variances per row.
    false_alarm : float

    Returns
    -------
    ndarray, shape (p,)
        Each row's ``q``.
    """
    x, c = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(c, dtype=float)
    p, K = x.shape
    if K < 4:
        return np.zeros(p)
    dt = np.diff(t)
    scale = median_rows(c) / max(float(median_rows(dt)), 1e-9)
    qs = np.concatenate((np.zeros((p, 1)), scale[:, None] * np.logspace(-3.0, 3.0, 31)), axis=1)
    ss = np.linspace(0.5, 3.0, 11)  # (the grids: q along axis 1, the noise scale along 2)
    loglik = (drift_kernel.random_walk_loglik if drift_kernel.COMPILED  # (the same numbers)
              else drift_kernel.random_walk_loglik_numpy)
    ll = loglik(x, c, dt, qs, ss)
    lr = 2.0 * (ll[:, 1:].reshape(p, -1).max(axis=1) - ll[:, 0].max(axis=1))
    moving = lr > chi2_isf(false_alarm, 1)
    if not moving.all():  # the slope test
        w = 1.0 / c
        tm = np.sum(w * t, axis=1)[:, None] / w.sum(axis=1)[:, None]
        xm = np.sum(w * x, axis=1)[:, None] / w.sum(axis=1)[:, None]
        stt = np.sum(w * (t - tm) ** 2, axis=1)
        slope = np.sum(w * (t - tm) * (x - xm), axis=1) / stt
        res = np.sum(w * (x - xm - slope[:, None] * (t - tm)) ** 2, axis=1) / (K - 2)
        z = slope * np.sqrt(stt / np.where(res > 1.0, res, 1.0))
        moving |= np.abs(z) > norm_isf(false_alarm / 4.0)
    q = np.zeros(p)
    for j in np.flatnonzero(moving):
        iq, _ = np.unravel_index(np.argmax(ll[j, 1:]), ll[j, 1:].shape)
        q[j] = qs[j, 1 + iq]
    return q


def _well_conditioned_inverse(H: Array, limit: float) -> Array | None:
    """``inv(H)`` if ``cond(H) < limit``, else None: ``cond`` (an SVD) only when the bound
    ``cond_2 <= ||H||_F ||H^-1||_F`` of the inverse does not settle it with a factor 2."""
    try:
        with np.errstate(all="ignore"):
            C = np.linalg.inv(H)
            bound = np.linalg.norm(H) * np.linalg.norm(C)
    except np.linalg.LinAlgError:
        C, bound = None, np.inf
    if C is not None and bound < 0.5 * limit:
        return C
    return np.linalg.inv(H) if np.linalg.cond(H) < limit else None


def monitor_block(sensors, drift_block: float) -> float:
    """The drift monitor's block length (s): ``drift_block``, and at least five revisits
    of the slowest radar (its ``period``), so that every block holds several looks at
    each target (with one look per 10 s block of a 12 s radar the block estimates are
    not the independent ones the tests assume, and constant biases read as moving).
    """
    periods = [float(s.period) for s in sensors if s.period]
    return max(float(drift_block), 5.0 * max(periods, default=0.0))


class DriftMonitor:
    """Detects a moving bias, and estimates how fast it moves, from independent block estimates.

    The estimators feed the information of their new groups (absolute form,
    ``H = sum A^T W A``, ``b = H X + g``, the terms of the paper's eqs. 16-17)
    as it arrives; it is summed into blocks of ``block`` seconds, and each
    block's GLS solution ``x_k = H_k^-1 b_k`` (marginal variance ``c_k``) is an
    estimate of the bias at that time, independent of the other blocks.  Per
    bias component, :func:`random_walk_test` over the blocks of the last
    ``horizon`` seconds gives the random-walk intensity ``q`` that explains
    their scatter, or 0 when a constant bias explains it: :attr:`q`.  The test runs at
    every block, at the false-alarm probability ``false_alarm`` split over the
    components (Bonferroni), so that a constant bias is declared moving in about
    ``false_alarm`` of the blocks whatever the number of radars.  A linear drift of rate
    ``r`` shows as ``q`` of about ``r^2 block``.

    It also keeps the random-walk information filter over the blocks with the
    current ``q`` (:meth:`tracked`): the blocks older than ``horizon`` folded into
    a base state, the recent ones re-filtered whenever ``q`` changes.

    Parameters
    ----------
    slots : ndarray of int
        Active bias slots (:func:`mudeca.bias.model.active_slots`).
    block : float
        Block length, seconds of data.
    horizon : float
        The test looks at the blocks of the last ``horizon`` seconds.
    false_alarm : float
        False-alarm probability per block, all components together (see
        :func:`random_walk_test`).
    """

    def __init__(self, slots: IntArray, block: float = 10.0, horizon: float = 600.0,
                 false_alarm: float = 1e-3) -> None:
        self.slots = np.asarray(slots)
        self.block = float(block)
        self.horizon = float(horizon)
        self.false_alarm = float(false_alarm)
        p = self.slots.size
        self.q = np.zeros(p)
        self._acc_H, self._acc_b = np.zeros((p, p)), np.zeros(p)
        self._acc_k: int | None = None
        self._acc_t = self._acc_t0 = float("nan")
        self.origin = float("nan")
        self._blocks: list[tuple[float, Array, Array, Array, Array]] = []
        self._base_H, self._base_b = np.zeros((p, p)), np.zeros(p)
        self._base_t = float("nan")
        self.detections = 0  # times the monitor went from still to moving
        self.events: list[tuple[float, Array]] = []  # (block time, q) at each of them

    @property
    def moving(self) -> bool:
        """Whether any component is currently detected moving (``q > 0``)."""
        return bool((self.q > 0).any())

    def block_of(self, t: ArrayLike) -> NDArray[np.int64]:
        """Index of the block holding time ``t``: ``floor((t - origin) / block)``."""
        o = 0.0 if np.isnan(self.origin) else self.origin
        return np.floor((np.asarray(t, float) - o) / self.block).astype(np.int64)

    def block_index(self, t: float) -> int:
        """:meth:`block_of` of one time, the same arithmetic in Python floats (cheaper).

        Parameters
        ----------
        t : float
            Time, s.

        Returns
        -------
        int
            ``floor((t - origin) / block)``.
        """
        o = 0.0 if self.origin != self.origin else self.origin
        return math.floor((float(t) - o) / self.block)

    def add(self, t: float, H: Array, b: Array, t_first: float | None = None) -> None:
        """Add the information of new groups whose latest time is ``t`` (earliest ``t_first``), s.

        A block's estimate is dated at the middle of its groups' times.

        Blocks lie on the grid ``origin + k block`` (``origin``: the first ``t`` unless
        set); information of a later block closes the one accumulated so far, so a
        caller splits its groups at the grid (:meth:`block_of`).
        """
        if not np.isfinite(t):
            return
        if np.isnan(self.origin):
            self.origin = float(t)
        k = int(self.block_of(t))
        if self._acc_k is not None and k > self._acc_k:
            self._close()
        if self._acc_k is None or k > self._acc_k:
            self._acc_k = k
        self._acc_H = self._acc_H + H
        self._acc_b = self._acc_b + b
        self._acc_t = t if np.isnan(self._acc_t) else max(self._acc_t, t)
        t0 = t if t_first is None else min(float(t_first), t)
        self._acc_t0 = t0 if np.isnan(self._acc_t0) else min(self._acc_t0, t0)

    def _close(self) -> None:
        H, b, t = self._acc_H, self._acc_b, 0.5 * (self._acc_t0 + self._acc_t)
        p = self.slots.size
        self._acc_H, self._acc_b = np.zeros((p, p)), np.zeros(p)
        self._acc_k, self._acc_t, self._acc_t0 = None, float("nan"), float("nan")
        d = np.diag(H)
        ok = d > 0
        x, c = np.zeros(p), np.full(p, np.inf)
        if ok.any():
            idx = np.flatnonzero(ok)
            Hr = H[np.ix_(idx, idx)]
            C = _well_conditioned_inverse(Hr, 1e12)
            if C is not None:
                x[idx] = C @ b[idx]
                c[idx] = np.diag(C)
        self._blocks.append((t, H, b, x, c))
        t_min = t - self.horizon
        while len(self._blocks) > 1 and self._blocks[0][0] < t_min:
            tb, Hb, bb, _, _ = self._blocks.pop(0)
            self._base_H, self._base_b = self._propagate(self._base_H, self._base_b,
                                                         self._base_t, tb)
            self._base_H, self._base_b = self._base_H + Hb, self._base_b + bb
            self._base_t = tb
        before = self.moving
        tt = np.array([blk[0] for blk in self._blocks])
        xs = np.array([blk[3] for blk in self._blocks])
        cs = np.array([blk[4] for blk in self._blocks])
        fa = self.false_alarm / max(1, p)  # split over the components (Bonferroni)
        m = np.isfinite(cs) & (cs > 0)
        if p and (m == m[:, :1]).all():  # the same blocks for every component: all at once
            self.q[:] = random_walk_tests(tt[m[:, 0]], xs[m[:, 0]].T, cs[m[:, 0]].T, fa)
        else:
            for j in range(p):
                self.q[j] = random_walk_test(tt[m[:, j]], xs[m[:, j], j], cs[m[:, j], j], fa)
        if self.moving and not before:
            self.detections += 1
            self.events.append((t, self.q.copy()))

    def _propagate(self, H: Array, b: Array, t0: float, t1: float) -> tuple[Array, Array]:
        if np.isnan(t0) or not t1 > t0:
            return H, b
        return random_walk_information(H, b, self.q * (t1 - t0))

    def tracked(self, t: float, H_extra: Array | None = None,
                b_extra: Array | None = None) -> tuple[Array, Array]:
        """Information ``(H, b)`` about the bias at ``t`` of the random-walk filter over the blocks.

        The filter with the current :attr:`q`: ``H <- (H^-1 + q dt)^-1`` between blocks
        (:func:`random_walk_information`), ``H <- H + H_k`` at each; the
        groups of the still open block and ``H_extra``, ``b_extra`` (information not yet
        given to :meth:`add`) are added at ``t``.  With ``q = 0`` it is the sum of all the
        information.
        """
        H, b, tp = self._base_H.copy(), self._base_b.copy(), self._base_t
        for tb, Hb, bb, _, _ in self._blocks:
            H, b = self._propagate(H, b, tp, tb)
            H, b, tp = H + Hb, b + bb, tb
        if self._acc_k is not None:
            ta = 0.5 * (self._acc_t0 + self._acc_t)
            H, b = self._propagate(H, b, tp, ta)
            H, b, tp = H + self._acc_H, b + self._acc_b, ta
        H, b = self._propagate(H, b, tp, t)
        if H_extra is not None:
            H, b = H + H_extra, b + b_extra
        return H, b


class RecursiveGLS:
    """Recursive GLS relative-bias estimator (``rls``).

    Parameters
    ----------
    sensors : SensorSet
        The radars.
    forgetting : float, optional
        Time constant ``tau`` (s) of the exponential forgetting; None: none.
    window : float, optional
        Sliding window (s) instead of forgetting.
    max_gap : float, optional
        Longest interpolation interval (s).
    lag : float, optional
        How long (s) to wait for bracketing plots before a group is taken
        (default: 2 x the longest median plot interval seen, at least 1 s).
    relinearise : int
        Gauss-Newton passes over each batch of new groups.
    scheme : {"segment", "interpolate"}
        Time alignment (:func:`mudeca.bias.solve.build_alignment`).
    adaptive : bool
        Notice a moving bias (default on): the new groups' information goes to a
        :class:`DriftMonitor` (blocks of ``drift_block`` s); for the components it finds
        moving, with random-walk intensity ``q``, the stored information takes the
        random-walk prediction ``H <- (H^-1 + q dt)^-1`` (:func:`random_walk_information`)
        between absorptions, on top of the forgetting, so that the estimate follows the
        bias and its covariance covers what the bias moved.  A constant bias leaves
        ``q = 0`` (up to the test's false-alarm probability ``drift_false_alarm``) and
        the estimator as without.  Not with ``window`` (the subtraction of old
        contributions assumes no prediction in between).
    drift_block, drift_false_alarm : float
        The monitor's block length (s) and false-alarm probability.
    outlier_probability : float, optional
        Leave out groups whose residual chi-square exceeds this quantile (wrong
        associations), the first ones absorbed from a robust start (:meth:`_absorb`);
        before the alignment, plots that do not fit their own track are left out
        (:func:`mudeca.bias.alignment.screen_labels`).  None: every group counts.
    """

    def __init__(
        self,
        sensors: SensorSet,
        *,
        forgetting: float | None = 120.0,
        window: float | None = None,
        max_gap: float | None = None,
        lag: float | None = None,
        relinearise: int = 3,
        scheme: str = "segment",
        adaptive: bool = True,
        drift_block: float = 10.0,
        drift_false_alarm: float = 1e-3,
        outlier_probability: float | None = None,
    ) -> None:
        self.sensors = sensors
        self.outlier_probability = outlier_probability
        self.adaptive = bool(adaptive) and window is None
        self.drift_block = float(drift_block)
        self.drift_false_alarm = float(drift_false_alarm)
        self.forgetting = forgetting
        self.window = window
        self.max_gap = max_gap
        self.lag = lag
        self.relinearise = relinearise
        self.scheme = scheme
        self.name = "rls"
        self.reset()

    def reset(self) -> None:
        S = len(self.sensors)
        self._slots = active_slots(self.sensors)
        p = self._slots.size
        self._H = np.zeros((p, p))
        self._b = np.zeros(p)
        self._t_ref = float("nan")
        self._X = np.zeros((S, STRIDE))
        self._buffer: PlotArrays | None = None
        self._blabels = np.zeros(0, np.int64)
        self._done_until = -np.inf
        self._history: deque = deque()
        self._n = 0
        self._segment: float | None = None
        self._origin = float("nan")
        self._current = RelativeBias.zero(self.sensors)
        self.rejected = 0  # groups left out as outliers
        self.monitor = (DriftMonitor(self._slots, monitor_block(self.sensors, self.drift_block),
                                     false_alarm=self.drift_false_alarm)
                        if self.adaptive else None)

    def _decay_to(self, t: float) -> None:
        if np.isnan(self._t_ref):
            self._t_ref = t
            return
        if self.forgetting is not None and self.window is None and t > self._t_ref:
            lam = np.exp(-(t - self._t_ref) / self.forgetting)
            self._H *= lam
            self._b *= lam
        if self.monitor is not None and t > self._t_ref and self.monitor.moving:
            self._H, self._b = random_walk_information(self._H, self._b,
                                                       self.monitor.q * (t - self._t_ref))
        self._t_ref = max(self._t_ref, t)

    def update(self, batch: AssociatedBatch) -> None:
        if np.isnan(self._origin) and len(batch.plots):
            self._origin = float(batch.plots.time.min())  # the segment grid's start
        keep = batch.labels >= 0
        new = batch.plots.take(keep)
        if len(new) == 0:
            return
        if self._buffer is None:
            self._buffer, self._blabels = new, batch.labels[keep]
        else:
            self._buffer = concat_plots([self._buffer, new])
            self._blabels = np.concatenate([self._blabels, batch.labels[keep]])
        buf, lab = self._buffer, self._blabels
        buf = with_label_velocity(buf, lab, self.sensors)  # the clock model's velocities
        S = len(self.sensors)
        from mudeca.bias.alignment import default_segment, median_intervals

        med = median_intervals(buf.time, buf.sensor, lab, S)
        if self.scheme == "segment" and self._segment is None:
            # fixed once, so that a segment is the same whatever the buffer holds
            self._segment = self.max_gap or default_segment(buf.time, buf.sensor, lab, S)
        gap = self._segment if self.scheme == "segment" else self.max_gap
        al = build_alignment(buf, lab, self.sensors, "joint", gap, self.scheme, self._origin,
                             screen_probability=self.outlier_probability)
        lag = self.lag if self.lag is not None else max(1.0, 2.0 * float(np.nanmax(
            np.append(med, 0.0))))
        t_new = float(buf.time.max())
        ready = (al.time > self._done_until) & (al.time <= t_new - lag)
        if np.any(ready):
            if self.monitor is None:
                self._absorb(buf, al.restrict(ready), float(al.time[ready].max()))
            else:  # block by block, so that the monitor sees each block on its own
                if np.isnan(self.monitor.origin):
                    self.monitor.origin = self._origin
                blk = self.monitor.block_of(al.time)
                for k in np.unique(blk[ready]):
                    m = ready & (blk == k)
                    self._absorb(buf, al.restrict(m), float(al.time[m].max()))
            self._done_until = float(al.time[ready].max())
        # keep only what future groups can still need
        horizon = self._done_until - 4.0 * lag
        m = buf.time >= horizon
        self._buffer, self._blabels = buf.take(m), lab[m]

    def _absorb(self, buf: PlotArrays, al, t_last: float) -> None:
        """Absorb the groups ``al`` (Gauss-Newton passes on them, outliers rejected).

        With ``outlier_probability`` the groups whose residual chi-square exceeds
        its quantile are left out (:attr:`rejected` counts them).  The first
        absorption starts cold, from zero: its threshold is widened by the
        residuals' robust scale (:func:`mudeca.bias.solve.robust_scale`), recomputed
        at each pass until the passes converge, as in the batch solve's robust start.
        """
        self._decay_to(t_last)
        slots = self._slots
        X = self._X.copy()
        n = 0
        p_out = self.outlier_probability
        cold = self._n == 0 and p_out is not None
        scale = (robust_scale(buf, compensate(buf, X, sensors=self.sensors), al, self.sensors,
                              "gls") if cold else 1.0)
        plain = max(1, self.relinearise)
        ne0 = NormalEquations.empty(slots)  # unweighted, for the monitor
        robust, n_robust, n_plain = cold, 0, 0
        while True:
            ne = NormalEquations.empty(slots)
            ne0 = NormalEquations.empty(slots)
            z = compensate(buf, X, sensors=self.sensors)
            u, rejected = [], 0
            factor = max(1.0, scale) if robust else 1.0
            for f in iter_factors(buf, z, al, self.sensors, "gls"):
                w = None
                if self.forgetting is not None and self.window is None:
                    w = np.exp(-(t_last - f.time) / self.forgetting)
                ok = None
                if p_out is not None:
                    dof = _chi2_dof(f)
                    u.append(f.chi2 / chi2_quantile(0.5, dof))
                    ok = f.chi2 <= factor * chi2_quantile(p_out, dof)
                    rejected += int(ok.size - ok.sum())
                    w = ok.astype(float) if w is None else w * ok
                ne.add(f, w)
                if self.monitor is not None:
                    ne0.add(f, None if ok is None else ok.astype(float))
            xlin = X.reshape(-1)[slots]
            H_new = ne.H
            b_new = ne.H @ xlin + ne.g  # information about the absolute X
            n = ne.n_groups
            X_old = X
            X = self._solve_into(self._H + H_new, self._b + b_new, X)
            if robust:
                n_robust += 1
                scale = _robust_scale(u)
                sd = np.sqrt(np.clip(np.diag(self._cov)[self._det], 1e-300, None))
                step = (X - X_old).reshape(-1)[slots][self._det]
                if (not np.isfinite(scale) or n_robust >= ROBUST_PASSES
                        or np.all(np.abs(step) < 1e-3 * sd)):
                    robust = False  # converged from the cold start: the plain passes follow
            else:
                n_plain += 1
                if n_plain >= plain:
                    break
        self.rejected += rejected
        self._H += H_new
        self._b += b_new
        self._n += n
        if self.monitor is not None and ne0.n_groups:
            self.monitor.add(t_last, ne0.H, ne0.H @ xlin + ne0.g, float(al.time.min()))
        if self.window is not None:
            self._history.append((t_last, H_new.copy(), b_new.copy()))
            while self._history and self._history[0][0] <= t_last - self.window:
                _, Ho, bo = self._history.popleft()
                self._H -= Ho
                self._b -= bo
        self._X = self._solve_into(self._H, self._b, X)
        self._t_last = t_last

    def _solve_into(self, H: Array, b: Array, X: Array) -> Array:
        ne = NormalEquations(self._slots, H, b, None, self._n, 0.0)
        sol, cov, det = solve_normal(ne)
        flat = np.zeros(X.size)
        d = self._slots[det]
        flat[d] = sol[det]
        Xn = flat.reshape(X.shape)
        Xn[:, 1:3] = wrap_angle(Xn[:, 1:3])
        self._cov, self._det = cov, det
        return Xn

    def finalize(self) -> RelativeBias:
        """The estimate at the end of the data: :meth:`estimate` (nothing is deferred)."""
        return self.estimate()

    def estimate(self) -> RelativeBias:
        if self._n == 0:
            return RelativeBias.zero(self.sensors)
        ne = NormalEquations(self._slots, self._H, self._b, None, self._n, 0.0,
                             last_time=getattr(self, "_t_last", float("nan")))
        return relative_bias_from(self.sensors, self._X, ne, self._cov, self._det)
