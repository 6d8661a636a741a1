"""The ``ekf``'s plot screen, streaming: each batch judged against the last plots before it.

:meth:`mudeca.bias.augmented.AugmentedEKF.update` leaves out the plots that do not
follow their track (:func:`~mudeca.bias.alignment.screen_labels` in its causal form,
each plot predicted from its three predecessors on the same track and radar).  So
that the decisions do not depend on how the plots are cut into batches, the last
three plots of every track and radar of the earlier batches are kept as context:
:class:`CausalScreen` holds them, sorted by ``(label, sensor, time)``.

:meth:`CausalScreen.screen` is ``screen_labels`` of the context followed by the batch
(the numpy form, and the reference).  Compiled (:data:`COMPILED`), the same decisions
without re-sorting and re-judging the context at every batch: the batch's labelled
plots are sorted alone and merged into the context (a context plot first on equal
keys, as the stable sort of the concatenation puts it), only the batch's plots are
judged (:func:`~mudeca.bias.screen_kernel.plot_line_chi2`, the arithmetic of
``screen_labels``), and the new context is the last three plots of each key of the
merged sequence.  The test compares the two forms.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.alignment import SCREEN_ACCELERATION, TIME_TOLERANCE, screen_labels
from mudeca.bias.screen_kernel import plot_line_chi2
from mudeca.tracker import compiled
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.quantiles import chi2_ppf

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["COMPILED", "CausalScreen"]

#: Run the compiled merge and screen (numba there and not ``MUDECA_NUMBA=0``).
COMPILED = compiled.AVAILABLE

#: The causal lines: through the plot's predecessors (i-2, i-1), (i-3, i-1), (i-3, i-2).
_PA = np.array([-2, -3, -3], dtype=np.int64)
_PB = np.array([-1, -1, -2], dtype=np.int64)


class CausalScreen:
    """The streaming causal screen of one estimator's plots (see the module's docstring).

    Parameters
    ----------
    sigma : ndarray, shape (S, 3)
        Each radar's noise standard deviations (m, rad, rad).
    probability : float
        Quantile of the test (:func:`~mudeca.bias.alignment.screen_labels`).

    Attributes
    ----------
    context : tuple of ndarray
        ``(time, sensor, z, label)`` of the last three plots of every track and radar,
        sorted by ``(label, sensor, time)``.
    """

    def __init__(self, sigma: Array, probability: float) -> None:
        self.sigma = np.ascontiguousarray(sigma, dtype=float)
        self.probability = float(probability)
        self._thr = (float(chi2_ppf(self.probability, 2)), float(chi2_ppf(self.probability, 3)))
        self.context: tuple[Array, IntArray, Array, IntArray] = (
            np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0, np.int64))

    def screen(self, plots: PlotArrays, labels: IntArray) -> IntArray:
        """``labels`` with the batch's plots that do not follow their track set to -1.

        Parameters
        ----------
        plots : PlotArrays
            The batch.
        labels : ndarray of int
            Its labels (negative: not associated, left as they are).

        Returns
        -------
        ndarray of int
            The labels after the screen; the context moves on to include the batch.
        """
        labels = np.asarray(labels, dtype=np.int64)
        if COMPILED:
            return self._compiled(plots, labels)
        n0 = self.context[0].size
        new = (plots.time, plots.sensor, plots.z, labels)
        t, s, z, lab = (np.concatenate([c, x]) for c, x in zip(self.context, new, strict=True))
        out, o = screen_labels(t, s, z, lab, self.sigma, self.probability, causal=True,
                               return_order=True)
        out = out[n0:]
        # the new context: the last 3 plots of each track and radar (o: by track, radar, time)
        key = lab[o] * (int(s.max()) + 1) + s[o]
        keep = o[np.append(key[3:] != key[:-3], np.ones(min(3, o.size), dtype=bool))]
        self.context = (t[keep], s[keep], z[keep], lab[keep])
        return out

    def _compiled(self, plots: PlotArrays, labels: IntArray) -> IntArray:
        idx = np.flatnonzero(labels >= 0)
        t, s = plots.time, plots.sensor
        order = idx[np.lexsort((t[idx], s[idx], labels[idx]))]
        ct, cs, cz, clab = self.context
        out = labels.copy()
        n_keep = np.empty(1, np.int64)
        N = ct.size + order.size
        nt, ns, nz, nlab = (np.empty(N), np.empty(N, np.int64), np.empty((N, 3)),
                            np.empty(N, np.int64))
        _merge_screen(ct, cs, cz, clab, np.ascontiguousarray(t, dtype=float),
                      np.ascontiguousarray(s, dtype=np.int64), np.ascontiguousarray(plots.z),
                      order.astype(np.int64, copy=False), self.sigma, self._thr[0], self._thr[1],
                      SCREEN_ACCELERATION, TIME_TOLERANCE, _PA, _PB, out, nt, ns, nz, nlab,
                      n_keep)
        k = int(n_keep[0])
        self.context = (nt[:k], ns[:k], nz[:k], nlab[:k])
        return out


def _merge_screen(ct, cs, cz, clab, t, s, z, order, sigma, thr2, thr3, acceleration, tol,
                  pa, pb, out, nt, ns, nz, nlab, n_keep):  # pragma: no cover - compiled
    """Merge the batch's sorted plots ``order`` into the context, judge them, and write the
    new context (``nt``, ``ns``, ``nz``, ``nlab``, its size in ``n_keep``)."""
    nc, nb = ct.size, order.size
    N = nc + nb
    mt = np.empty(N)
    ms = np.empty(N, np.int64)
    ml = np.empty(N, np.int64)
    mz = np.empty((N, 3))
    src = np.empty(N, np.int64)  # -1: a context plot, else the batch index
    a = b = 0
    for i in range(N):
        take_ctx = b >= nb
        if a < nc and not take_ctx:
            j = order[b]
            la, lb = clab[a], out[j]
            if la != lb:
                take_ctx = la < lb
            elif cs[a] != s[j]:
                take_ctx = cs[a] < s[j]
            else:
                take_ctx = not (t[j] < ct[a])  # (equal keys: the context first)
        if take_ctx:
            mt[i], ms[i], ml[i] = ct[a], cs[a], clab[a]
            for c in range(3):
                mz[i, c] = cz[a, c]
            src[i] = -1
            a += 1
        else:
            j = order[b]
            mt[i], ms[i], ml[i] = t[j], s[j], out[j]
            for c in range(3):
                mz[i, c] = z[j, c]
            src[i] = j
            b += 1
    sig = np.empty((N, 3))
    m3 = np.empty(N, np.bool_)
    for i in range(N):
        for c in range(3):
            sig[i, c] = sigma[ms[i], c]
        m3[i] = np.isfinite(mz[i, 2]) and sig[i, 2] > 0
    if N >= 3:  # (fewer labelled plots: none is checked)
        for i in range(N):
            j = src[i]
            if j < 0:
                continue
            best = plot_line_chi2(i, mt, ms, ml, mz, sig, m3, pa, pb, acceleration, tol)
            if np.isfinite(best) and best > (thr3 if m3[i] else thr2):
                out[j] = -1
    k = 0
    for i in range(N):  # the last 3 of each (label, sensor)
        if i + 3 < N and ml[i + 3] == ml[i] and ms[i + 3] == ms[i]:
            continue
        nt[k], ns[k], nlab[k] = mt[i], ms[i], ml[i]
        for c in range(3):
            nz[k, c] = mz[i, c]
        k += 1
    n_keep[0] = k


if COMPILED:
    _merge_screen = compiled.jit(_merge_screen)
