"""The plot screen's inner loop compiled: each plot's best straight-line prediction.

:func:`mudeca.bias.alignment.screen_labels` predicts every plot of a track in one
radar from pairs of its neighbours on the same track (the straight line through
them) and keeps the smallest noise-normalised residual over the pairs.  The
``ekf`` runs it on every batch the loop hands over, a few hundred plots each, where
numpy's per-call overhead is most of the time; :func:`best_line_chi2` runs the same
arithmetic plot by plot, compiled with numba (:data:`COMPILED`), or the numpy form (the
test compares the two).
"""

from __future__ import annotations

import numpy as np

from mudeca.tracker import compiled

__all__ = ["AVAILABLE", "COMPILED", "best_line_chi2", "plot_line_chi2"]

#: numba is there (:mod:`mudeca.tracker.compiled`, ``MUDECA_NUMBA=0`` switches it off).
AVAILABLE = compiled.AVAILABLE

#: Use the compiled loop (when numba is there); False: the numpy form.
COMPILED = AVAILABLE


def best_line_chi2(t, s, lab, zz, sig, m3, pairs, acceleration: float, tol: float):
    """Each plot's smallest chi-square over the straight lines through its neighbour ``pairs``.

    Parameters
    ----------
    t, s, lab : ndarray, shape (n,)
        Times, sensors and labels, sorted by ``(label, sensor, time)``.
    zz : ndarray, shape (n, 3)
        The plots (m, rad, rad; NaN elevation for 2-D).
    sig : ndarray, shape (n, 3)
        Each plot's radar's noise sigmas.
    m3 : ndarray of bool, shape (n,)
        Whether the elevation counts.
    pairs : sequence of (int, int)
        Offsets of the two neighbours of each line (same track and radar only).
    acceleration : float
        Allowed acceleration, m/s^2 (the lines' prediction error).
    tol : float
        Smallest time between the two neighbours, s.

    Returns
    -------
    ndarray, shape (n,)
        ``min`` over the lines of ``r^T V^-1 r`` (see
        :func:`mudeca.bias.alignment.screen_labels`); ``inf`` where no line exists.
    """
    if COMPILED:
        pa, pb = (np.array(p, dtype=np.int64) for p in zip(*pairs, strict=True))
        return _compiled(np.ascontiguousarray(t, float), np.ascontiguousarray(s, np.int64),
                         np.ascontiguousarray(lab, np.int64), np.ascontiguousarray(zz, float),
                         np.ascontiguousarray(sig, float), np.ascontiguousarray(m3), pa, pb,
                         float(acceleration), float(tol))
    n = t.size
    same = np.zeros((n, 7), dtype=bool)  # neighbour at offset -3..3 on the same track
    for j, off in enumerate(range(-3, 4)):
        k = np.arange(n) + off
        ok = (k >= 0) & (k < n)
        kk = np.clip(k, 0, n - 1)
        same[:, j] = ok & (lab[kk] == lab) & (s[kk] == s)
    best = np.full(n, np.inf)
    scale_r = np.maximum(np.abs(zz[:, 0]), 1.0)  # range, for angles in metres
    for a, b in pairs:
        ok = same[:, a + 3] & same[:, b + 3]
        ia = np.clip(np.arange(n) + a, 0, n - 1)
        ib = np.clip(np.arange(n) + b, 0, n - 1)
        dt = t[ib] - t[ia]
        ok &= np.abs(dt) > tol
        lam = np.where(ok, (t - t[ia]) / np.where(ok, dt, 1.0), 0.0)
        d = zz[ib] - zz[ia]
        d[:, 1] = np.remainder(d[:, 1] + np.pi, 2.0 * np.pi) - np.pi
        pred = zz[ia] + lam[:, None] * d
        r = zz - pred
        r[:, 1] = np.remainder(r[:, 1] + np.pi, 2.0 * np.pi) - np.pi
        var = sig**2 * (1.0 + (1.0 - lam) ** 2 + lam**2)[:, None]
        mot = (0.5 * acceleration * np.abs(t - t[ia]) * np.abs(t - t[ib])) ** 2
        var = var + mot[:, None] / np.stack([np.ones(n), scale_r**2, scale_r**2], axis=1)
        c2 = r[:, 0] ** 2 / var[:, 0] + r[:, 1] ** 2 / var[:, 1]
        c2 = c2 + np.where(m3, np.nan_to_num(r[:, 2]) ** 2 / np.where(m3, var[:, 2], 1.0), 0.0)
        best = np.where(ok, np.minimum(best, c2), best)
    return best


def _wrap(x):  # pragma: no cover - compiled
    return np.remainder(x + np.pi, 2.0 * np.pi) - np.pi


def plot_line_chi2(i: int, t, s, lab, zz, sig, m3, pa, pb, acceleration: float,
                   tol: float) -> float:  # pragma: no cover - compiled
    """One entry of :func:`best_line_chi2` (compiled), for callers that need some plots only.

    Parameters
    ----------
    i : int
        The plot's position in the arrays.
    t, s, lab, zz, sig, m3
        As for :func:`best_line_chi2` (sorted by label, sensor and time).
    pa, pb : ndarray of int
        Offsets of the two neighbours of each line.
    acceleration, tol : float
        As for :func:`best_line_chi2`.

    Returns
    -------
    float
        Plot ``i``'s smallest chi-square over the lines through ``(i + pa[q], i + pb[q])``
        (same track and radar), ``inf`` where none exists.
    """
    n = t.size
    best = np.inf
    sr = max(abs(zz[i, 0]), 1.0)
    for q in range(pa.size):
        ia, ib = i + pa[q], i + pb[q]
        if ia < 0 or ib < 0 or ia >= n or ib >= n:
            continue
        if lab[ia] != lab[i] or lab[ib] != lab[i] or s[ia] != s[i] or s[ib] != s[i]:
            continue
        dt = t[ib] - t[ia]
        if not abs(dt) > tol:
            continue
        lam = (t[i] - t[ia]) / dt
        w = 1.0 + (1.0 - lam) ** 2 + lam ** 2
        mot = (0.5 * acceleration * abs(t[i] - t[ia]) * abs(t[i] - t[ib])) ** 2
        r0 = zz[i, 0] - (zz[ia, 0] + lam * (zz[ib, 0] - zz[ia, 0]))
        r1 = _wrap(zz[i, 1] - (zz[ia, 1] + lam * _wrap(zz[ib, 1] - zz[ia, 1])))
        c2 = r0 * r0 / (sig[i, 0] ** 2 * w + mot) + r1 * r1 / (sig[i, 1] ** 2 * w
                                                              + mot / (sr * sr))
        if m3[i]:
            r2 = zz[i, 2] - (zz[ia, 2] + lam * (zz[ib, 2] - zz[ia, 2]))
            if np.isfinite(r2):  # (a neighbour without elevation: none counted, as numpy)
                c2 += r2 * r2 / (sig[i, 2] ** 2 * w + mot / (sr * sr))
        if c2 < best:
            best = c2
    return best


def _best_line_chi2(t, s, lab, zz, sig, m3, pa, pb, acceleration, tol):  # pragma: no cover
    n = t.size
    best = np.full(n, np.inf)
    for i in range(n):
        best[i] = plot_line_chi2(i, t, s, lab, zz, sig, m3, pa, pb, acceleration, tol)
    return best


if AVAILABLE:
    _wrap = compiled.jit(_wrap)
    plot_line_chi2 = compiled.jit(plot_line_chi2)
    _compiled = compiled.jit(_best_line_chi2)
else:  # pragma: no cover
    _compiled = None
