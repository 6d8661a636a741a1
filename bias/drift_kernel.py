"""The random-walk test's likelihood grid compiled: scalar Kalman filters over the blocks.

:func:`mudeca.bias.recursive.random_walk_tests` runs, for every bias component and
every point of a grid of random-walk intensities ``q`` and noise scales ``s``, a
scalar Kalman filter over the block estimates and sums its innovations'
log-likelihood.  In numpy that is some fifteen array operations per block on arrays
of a few hundred entries, most of the time in their overhead; the drift monitor of
the ``ekf`` runs it at every block it closes.  :func:`random_walk_loglik` computes the
same numbers: the recursion compiled (:func:`_recursion`: per grid point the same
operations in the same order), the logarithms of all the innovation variances by one
``np.log`` (numpy's, as the loop takes them, element by element the same), and the sum
over the blocks in block order (:func:`_accumulate`).  The test compares it with the
loop.  :func:`median_rows` is the test's ``np.median`` by one sort.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker import compiled

Array = NDArray[np.float64]

__all__ = ["COMPILED", "median_rows", "random_walk_loglik", "random_walk_loglik_numpy"]

#: Run the compiled recursion (numba there and not ``MUDECA_NUMBA=0``).
COMPILED = compiled.AVAILABLE


def median_rows(a: Array) -> Array:
    """``np.median(a, axis=-1)`` by one sort: the middle entry, or the mean of the two middle
    ones, the same numbers (``np.median`` itself where ``a`` is not all finite).

    Parameters
    ----------
    a : ndarray

    Returns
    -------
    ndarray or float
        The median along the last axis.
    """
    if not np.isfinite(a).all():
        return np.median(a, axis=-1)
    s = np.sort(a, axis=-1)
    n = s.shape[-1]
    if n % 2:
        return s[..., n // 2]
    return (s[..., n // 2 - 1] + s[..., n // 2]) / 2.0


def random_walk_loglik_numpy(x: Array, c: Array, dt: Array, qs: Array, ss: Array) -> Array:
    """:func:`random_walk_loglik` in numpy (the reference): per block ``k`` the scalar
    filters' prediction ``P + q dt``, innovation variance ``S = P + s c_k``, the
    log-likelihood term ``-(ln S + nu^2 / S) / 2`` and the update, on the whole grid."""
    K = x.shape[1]
    m = np.repeat(np.repeat(x[:, :1, None], qs.shape[1], axis=1), ss.size, axis=2)
    P = ss * c[:, :1, None]
    ll = np.zeros(m.shape)
    for k in range(1, K):
        Pp = P + qs[:, :, None] * dt[k - 1]
        S = Pp + ss * c[:, k, None, None]
        nu = x[:, k, None, None] - m
        ll -= 0.5 * (np.log(S) + nu * nu / S)
        G = Pp / S
        m = m + G * nu
        P = (1.0 - G) * Pp
    return ll


def random_walk_loglik(x: Array, c: Array, dt: Array, qs: Array, ss: Array) -> Array:
    """Log-likelihood of each component's estimates on the ``(q, s)`` grid (diffuse start).

    Parameters
    ----------
    x, c : ndarray, shape (p, K)
        Each component's block estimates and their variances.
    dt : ndarray, shape (K - 1,)
        Time between successive blocks, s.
    qs : ndarray, shape (p, A)
        Each component's random-walk intensities.
    ss : ndarray, shape (B,)
        Noise scales (of ``c``).

    Returns
    -------
    ndarray, shape (p, A, B)
        ``-1/2 sum_k (log S_k + nu_k^2 / S_k)`` over the blocks ``k = 1 .. K - 1``
        of the filter started at ``N(x_0, s c_0)``.
    """
    x, c = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(c, dtype=float)
    p, K = x.shape
    A, B = qs.shape[1], ss.size
    S = np.empty((K - 1, p, A, B))
    R = np.empty((K - 1, p, A, B))
    _recursion(x, c, np.ascontiguousarray(dt, dtype=float), np.ascontiguousarray(qs, dtype=float),
               np.ascontiguousarray(ss, dtype=float), S, R)
    ll = np.zeros((p, A, B))
    _accumulate(np.log(S), R, ll)
    return ll


def _recursion(x, c, dt, qs, ss, S_all, R_all):  # pragma: no cover - compiled
    """Innovation variances ``S`` and ``nu^2 / S`` of every block, grid point by grid point:
    ``Pp = P + q dt``, ``S = Pp + s c_k``, ``nu = x_k - m``, ``m += (Pp / S) nu``,
    ``P = (1 - Pp / S) Pp``."""
    p, K = x.shape
    A, B = qs.shape[1], ss.size
    m = np.empty((p, A, B))
    P = np.empty((p, A, B))
    for j in range(p):
        for a in range(A):
            for b in range(B):
                m[j, a, b] = x[j, 0]
                P[j, a, b] = ss[b] * c[j, 0]
    for k in range(1, K):
        d = dt[k - 1]
        for j in range(p):
            ck, xk = c[j, k], x[j, k]
            for a in range(A):
                qd = qs[j, a] * d
                for b in range(B):
                    Pp = P[j, a, b] + qd
                    S = Pp + ss[b] * ck
                    nu = xk - m[j, a, b]
                    S_all[k - 1, j, a, b] = S
                    R_all[k - 1, j, a, b] = nu * nu / S
                    G = Pp / S
                    m[j, a, b] = m[j, a, b] + G * nu
                    P[j, a, b] = (1.0 - G) * Pp


def _accumulate(L, R, ll):  # pragma: no cover - compiled
    """``ll -= 0.5 (L_k + R_k)`` block after block."""
    K1, p, A, B = L.shape
    for k in range(K1):
        for j in range(p):
            for a in range(A):
                for b in range(B):
                    ll[j, a, b] = ll[j, a, b] - 0.5 * (L[k, j, a, b] + R[k, j, a, b])


if COMPILED:
    _recursion = compiled.jit(_recursion)
    _accumulate = compiled.jit(_accumulate)
