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
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.model import active_slots, iter_factors
from mudeca.bias.protocol import AssociatedBatch, concat_plots
from mudeca.bias.relative import RelativeBias
from mudeca.bias.solve import (
    NormalEquations,
    build_alignment,
    compensate,
    relative_bias_from,
    solve_normal,
)
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import SensorSet

Array = NDArray[np.float64]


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
    ) -> None:
        self.sensors = sensors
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
        self._X = np.zeros((S, 3))
        self._buffer: PlotArrays | None = None
        self._blabels = np.zeros(0, np.int64)
        self._done_until = -np.inf
        self._history: deque = deque()
        self._n = 0
        self._segment: float | None = None
        self._origin = float("nan")
        self._current = RelativeBias.zero(self.sensors)

    def _decay_to(self, t: float) -> None:
        if np.isnan(self._t_ref):
            self._t_ref = t
            return
        if self.forgetting is not None and self.window is None and t > self._t_ref:
            lam = np.exp(-(t - self._t_ref) / self.forgetting)
            self._H *= lam
            self._b *= lam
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
        S = len(self.sensors)
        from mudeca.bias.alignment import default_segment, median_intervals

        med = median_intervals(buf.time, buf.sensor, lab, S)
        if self.scheme == "segment" and self._segment is None:
            # fixed once, so that a segment is the same whatever the buffer holds
            self._segment = self.max_gap or default_segment(buf.time, buf.sensor, lab, S)
        gap = self._segment if self.scheme == "segment" else self.max_gap
        al = build_alignment(buf, lab, self.sensors, "joint", gap, self.scheme, self._origin)
        lag = self.lag if self.lag is not None else max(1.0, 2.0 * float(np.nanmax(
            np.append(med, 0.0))))
        t_new = float(buf.time.max())
        ready = (al.time > self._done_until) & (al.time <= t_new - lag)
        if np.any(ready):
            self._absorb(buf, al.restrict(ready), float(al.time[ready].max()))
            self._done_until = float(al.time[ready].max())
        # keep only what future groups can still need
        horizon = self._done_until - 4.0 * lag
        m = buf.time >= horizon
        self._buffer, self._blabels = buf.take(m), lab[m]

    def _absorb(self, buf: PlotArrays, al, t_last: float) -> None:
        self._decay_to(t_last)
        slots = self._slots
        X = self._X.copy()
        n = 0
        for _ in range(max(1, self.relinearise)):
            ne = NormalEquations.empty(slots)
            z = compensate(buf, X)
            for f in iter_factors(buf, z, al, self.sensors, "gls"):
                w = None
                if self.forgetting is not None and self.window is None:
                    w = np.exp(-(t_last - f.time) / self.forgetting)
                ne.add(f, w)
            xlin = X.reshape(-1)[slots]
            H_new = ne.H
            b_new = ne.H @ xlin + ne.g  # information about the absolute X
            n = ne.n_groups
            X = self._solve_into(self._H + H_new, self._b + b_new, X)
        self._H += H_new
        self._b += b_new
        self._n += n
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
        Xn[:, 1:] = wrap_angle(Xn[:, 1:])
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
