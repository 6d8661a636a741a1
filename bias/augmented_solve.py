"""The ``ekf``'s fused estimate: its summed bias information solved into a :class:`RelativeBias`.

:meth:`mudeca.bias.augmented.AugmentedEKF.estimate` runs on every flush of the
closed loop, with a handful of bias slots: :func:`~mudeca.bias.solve.solve_normal`
and :func:`~mudeca.bias.solve.relative_bias_from` then cost more in numpy's per-call
overhead than in arithmetic.  :class:`FusedSolver` gives the same numbers with
less of it:

* the sensors' layout (reference slots, ids) is worked out once;
* ``solve_normal`` decides which slots are determined by an eigen-decomposition of
  the normalised information ``Hn = D^-1/2 H D^-1/2`` (``D = diag H``): a slot is
  dropped while ``lambda_min(Hn) <= RANK_TOLERANCE lambda_max(Hn)``.  The inverse
  of ``H`` is needed anyway, and it bounds both eigenvalues,
  ``lambda_min >= 1 / ||Hn^-1||_F`` and ``lambda_max <= ||Hn||_F``; when the bounds
  pass the test with a wide margin (a factor 2, far beyond the rounding of either
  computation) nothing is dropped and the eigen-decomposition is skipped.  Otherwise
  (near rank deficiency, a singular ``H``) ``solve_normal`` itself decides.

The inverse, the solution and the covariance are computed as ``solve_normal`` does
(the same LAPACK inverse of the same matrix, the same product with ``g``), so the
estimate is the same bit for bit.  Compiled (:data:`COMPILED`), the bookkeeping around
those two numpy calls (the weak slots, the bounds, the placement into the sensors'
layout) is one kernel call before and one after.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.relative import RelativeBias
from mudeca.bias.solve import RANK_TOLERANCE, NormalEquations, relative_bias_from, solve_normal
from mudeca.tracker import compiled
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.sensors import STRIDE, SensorSet

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["COMPILED", "FusedSolver"]

#: Run the bookkeeping compiled (numba there and not ``MUDECA_NUMBA=0``).
COMPILED = compiled.AVAILABLE


class FusedSolver:
    """Solve summed information ``(H, g)`` over active bias slots into a :class:`RelativeBias`.

    The same estimate as zeroing the weak slots' rows and columns (``floor``), filling a
    :class:`~mudeca.bias.solve.NormalEquations` with ``H``, ``g``, ``n_groups`` and
    ``last_time``, solving it with :func:`~mudeca.bias.solve.solve_normal`, wrapping the
    angle components and building the result with
    :func:`~mudeca.bias.solve.relative_bias_from`.

    Parameters
    ----------
    sensors : SensorSet
    slots : ndarray of int, shape (p,)
        The active slots (:func:`mudeca.bias.model.active_slots`), ascending.
    floor : ndarray, shape (p,), optional
        A slot whose information ``H[a, a]`` is below ``floor[a]`` carries none
        (rounding): its row, column and ``g[a]`` are zeroed, it stays undetermined.
    """

    def __init__(self, sensors: SensorSet, slots: IntArray, floor: Array | None = None) -> None:
        self.sensors = sensors
        self.slots = np.asarray(slots, dtype=np.int64)
        p = self.slots.size
        self.floor = (np.full(p, -np.inf) if floor is None
                      else np.ascontiguousarray(floor, dtype=float))
        S = len(sensors)
        ref = sensors.reference_index
        self._ids = sensors.ids
        self._ref_id = sensors[ref].id
        vec = np.full(STRIDE * S, np.nan)
        cov = np.full((STRIDE * S, STRIDE * S), np.nan)
        vec[STRIDE * ref: STRIDE * ref + STRIDE] = 0.0
        cov[STRIDE * ref: STRIDE * ref + STRIDE, :] = 0.0
        cov[:, STRIDE * ref: STRIDE * ref + STRIDE] = 0.0
        self._vec0, self._cov0 = vec, cov
        comp = self.slots % STRIDE
        self._angle = (comp == 1) | (comp == 2)
        self._angle_slots = self.slots[self._angle]
        self._S = S

    def solve(self, H: Array, g: Array) -> tuple[Array, Array, NDArray[np.bool_]]:
        """:func:`~mudeca.bias.solve.solve_normal` of ``H d = g`` (GLS: no ``K``), the same numbers.

        Parameters
        ----------
        H : ndarray, shape (p, p)
            Symmetric information.
        g : ndarray, shape (p,)

        Returns
        -------
        step : ndarray, shape (p,)
            Solution (NaN in undetermined slots).
        cov : ndarray, shape (p, p)
            ``H^-1`` on the determined slots (NaN elsewhere).
        determined : ndarray of bool, shape (p,)
        """
        p = g.size
        d = H.diagonal()
        keep = d > 0
        if not keep.any():
            return np.full(p, np.nan), np.full((p, p), np.nan), keep
        idx = np.flatnonzero(keep)
        Hr = H[idx[:, None], idx]
        with np.errstate(all="ignore"):
            try:
                Hinv = np.linalg.inv(Hr)
            except np.linalg.LinAlgError:
                Hinv = None
            if Hinv is None or not self._settled(Hr, Hinv, d[idx]):
                return self._general(H, g)
        Hinv = 0.5 * (Hinv + Hinv.T)
        step = np.full(p, np.nan)
        cov = np.full((p, p), np.nan)
        step[idx] = Hinv @ g[idx]
        cov[idx[:, None], idx] = Hinv
        return step, cov, keep

    @staticmethod
    def _settled(Hr: Array, Hinv: Array, d: Array) -> bool:
        """Whether the eigenvalue bounds put ``Hn`` clear of ``solve_normal``'s rank test."""
        sq = np.sqrt(d)
        # ||Hn||_F and ||Hn^-1||_F, Hn = Hr / outer(sq, sq), Hn^-1 = Hinv * outer(sq, sq)
        upper = np.sqrt(np.sum((Hr / np.outer(sq, sq)) ** 2))
        inv_norm = np.sqrt(np.sum((Hinv * np.outer(sq, sq)) ** 2))
        lower = 1.0 / inv_norm
        return bool(np.isfinite(upper) and np.isfinite(inv_norm)
                    and lower > 2.0 * RANK_TOLERANCE * upper + 1e-12)

    def _general(self, H: Array, g: Array) -> tuple[Array, Array, NDArray[np.bool_]]:
        ne = NormalEquations.empty(self.slots)
        ne.H, ne.g = H, g
        return solve_normal(ne)

    def estimate(self, H: Array, g: Array, n_groups: int, time: float) -> RelativeBias:
        """The relative bias of the information ``(H, g)`` (``H`` symmetric; both are
        overwritten).

        Parameters
        ----------
        H : ndarray, shape (p, p)
        g : ndarray, shape (p,)
        n_groups : int
            The estimate's ``n_pairs``.
        time : float
            The estimate's time, s.

        Returns
        -------
        RelativeBias
            As ``relative_bias_from`` builds it, the angles wrapped to ``(-pi, pi]``.
        """
        if COMPILED:
            return self._estimate_compiled(H, g, n_groups, time)
        weak = H.diagonal() < self.floor
        if weak.any():
            H[weak, :] = 0.0
            H[:, weak] = 0.0
            g[weak] = 0.0
        sol, cov_loc, det = self.solve(H, g)
        return self._result(sol, cov_loc, det, n_groups, time)

    def _result(self, sol: Array, cov_loc: Array, det: NDArray[np.bool_], n_groups: int,
                time: float) -> RelativeBias:
        d = self.slots[det]
        vec = self._vec0.copy()
        cov = self._cov0.copy()
        x = sol[det]
        ang = self._angle[det]
        if ang.any():
            x[ang] = wrap_angle(x[ang])
        vec[d] = x
        cov[d[:, None], d] = cov_loc[det][:, det]
        determined = np.zeros((self._S, STRIDE), dtype=bool)
        determined.reshape(-1)[d] = True
        return RelativeBias(self._ids, self._ref_id, vec, cov, determined, time=time,
                            n_pairs=n_groups)

    def _estimate_compiled(self, H: Array, g: Array, n_groups: int, time: float
                           ) -> RelativeBias:
        p = g.size
        Hr = np.empty((p, p))
        idx = np.empty(p, np.int64)
        n = _prepare(H, g, self.floor, Hr, idx)
        Hinv = None
        if n:
            Hr = Hr if n == p else Hr[:n, :n].copy()
            try:
                Hinv = np.linalg.inv(Hr)
            except np.linalg.LinAlgError:
                pass
        Hs = np.empty((n, n))
        if n == 0 or Hinv is None or not _settled(Hr, Hinv, RANK_TOLERANCE, Hs):
            return self._result(*self._general(H, g), n_groups, time)
        ii = idx[:n]
        step = Hs @ g[ii]  # (Hs: 0.5 (Hinv + Hinv^T))
        vec = self._vec0.copy()
        cov = self._cov0.copy()
        determined = np.zeros((self._S, STRIDE), dtype=bool)
        if not _place(self.slots, ii, Hs, step, self._angle, vec, cov, determined.reshape(-1)):
            a = self._angle_slots  # (an angle beyond [-pi, pi): wrapped here, unwrapped there)
            vec[a] = wrap_angle(vec[a])  # (NaN where undetermined: stays NaN)
        return RelativeBias(self._ids, self._ref_id, vec, cov, determined, time=time,
                            n_pairs=n_groups)

    def reference_estimate(self, H: Array, g: Array, n_groups: int, time: float) -> RelativeBias:
        """:meth:`estimate` the long way, through ``solve_normal`` and ``relative_bias_from``
        (for tests)."""
        H, g = H.copy(), g.copy()
        weak = H.diagonal() < self.floor
        if weak.any():
            H[weak, :] = 0.0
            H[:, weak] = 0.0
            g[weak] = 0.0
        ne = NormalEquations.empty(self.slots)
        ne.H, ne.g, ne.n_groups, ne.last_time = H, g, int(n_groups), time
        sol, cov, det = solve_normal(ne)
        flat = np.zeros(STRIDE * self._S)
        flat[self.slots[det]] = sol[det]
        X = flat.reshape(-1, STRIDE)
        X[:, 1:3] = wrap_angle(X[:, 1:3])
        return relative_bias_from(self.sensors, X, ne, cov, det)


def _prepare(H, g, floor, Hr, idx):  # pragma: no cover - compiled
    """Zero the weak slots of ``H``, ``g``; the slots with information (``idx[:n]``) and
    their block of ``H`` (``Hr[:n, :n]``); returns ``n``."""
    p = g.size
    weak = np.empty(p, np.bool_)
    for a in range(p):
        weak[a] = H[a, a] < floor[a]
    for a in range(p):
        if weak[a]:
            for b in range(p):
                H[a, b] = 0.0
                H[b, a] = 0.0
            g[a] = 0.0
    n = 0
    for a in range(p):
        if H[a, a] > 0:
            idx[n] = a
            n += 1
    for i in range(n):
        for j in range(n):
            Hr[i, j] = H[idx[i], idx[j]]
    return n


def _settled(Hr, Hinv, tol, Hs):  # pragma: no cover - compiled
    """:meth:`FusedSolver._settled` (``d`` the diagonal of ``Hr``); ``Hs`` gets
    ``0.5 (Hinv + Hinv^T)``."""
    n = Hr.shape[0]
    upper = 0.0
    inv_norm = 0.0
    for i in range(n):
        for j in range(n):
            s_ = np.sqrt(Hr[i, i]) * np.sqrt(Hr[j, j])
            upper += (Hr[i, j] / s_) ** 2
            inv_norm += (Hinv[i, j] * s_) ** 2
            Hs[i, j] = 0.5 * (Hinv[i, j] + Hinv[j, i])
    if not (np.isfinite(upper) and np.isfinite(inv_norm)) or inv_norm == 0.0:
        return False
    return 1.0 / np.sqrt(inv_norm) > 2.0 * tol * np.sqrt(upper) + 1e-12


def _place(slots, ii, Hinv, step, angle, vec, cov, det):  # pragma: no cover - compiled
    """The solution and covariance of the slots ``slots[ii]`` into the sensors' layout,
    the angles (``angle``) wrapped as ``wrap_angle`` does when all lie in ``[-pi, pi)``:
    there ``np.mod(x + pi, 2 pi) = x + pi`` exactly.  Returns whether they did (else
    they are left as they are)."""
    n = ii.size
    inside = True
    for i in range(n):
        if angle[ii[i]]:
            y = step[i] + np.pi
            inside = inside and 0.0 <= y < 2.0 * np.pi
    for i in range(n):
        a = slots[ii[i]]
        v = step[i]
        if inside and angle[ii[i]]:
            v = (v + np.pi) - np.pi
            if v == -np.pi:
                v = np.pi
        vec[a] = v
        det[a] = True
        for j in range(n):
            cov[a, slots[ii[j]]] = Hinv[i, j]
    return inside


if COMPILED:
    _prepare = compiled.jit(_prepare)
    _settled = compiled.jit(_settled)
    _place = compiled.jit(_place)
