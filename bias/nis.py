"""A filter's normalised innovation squared (NIS) against its chi-square reference.

The moments of a consistent filter's NIS behind a chi-square gate, and the
time-binned sums of Bar-Shalom's Monte Carlo consistency test, used by the
augmented EKF (:mod:`mudeca.bias.augmented`) and its tests.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mudeca.tracker.quantiles import chi2_cdf, chi2_ppf

Array = NDArray[np.float64]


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
    g = chi2_ppf(float(gate_probability), int(m))
    pg = chi2_cdf(g, m)
    mean = m * chi2_cdf(g, m + 2) / pg
    second = m * (m + 2) * chi2_cdf(g, m + 4) / pg
    return float(mean), float(second - mean**2)


def nis_bin_sums(nis: ArrayLike, dof: ArrayLike, time: ArrayLike, width: float = 1.0,
                 gate_probability: float | None = None, origin: float = 0.0) -> Array:
    """Sums per time bin ``[t0 + k w, t0 + (k + 1) w)`` for the time-resolved NIS test.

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
        the bin ``[t0 + k w, t0 + (k + 1) w)`` (``t0 = origin``, e.g. the scenario's
        start, so that runs line up), ``K = floor((max t - t0) / w) + 1``.
    """
    nis = np.asarray(nis, float)
    dof = np.asarray(dof, np.int64)
    time = np.asarray(time, float)
    if nis.size == 0:
        return np.zeros((4, 0))
    rel = (time - float(origin)) / float(width)
    if rel.min() < 0:
        raise ValueError(f"nis_bin_sums: times must be >= origin {origin}")
    if rel.max() > 1e7:
        raise ValueError(f"nis_bin_sums: times reach {rel.max():.3g} bins past origin {origin}"
                         " (give the data's start as origin)")
    k = np.floor(rel).astype(np.int64)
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
