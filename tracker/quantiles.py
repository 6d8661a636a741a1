"""Chi-square and normal quantiles from :mod:`scipy.special`, light to import.

The gates, the outlier tests and the drift monitor need a few quantiles; taking
them from :mod:`scipy.stats` costs every command the import of that package (about
0.7 s).  These are the very expressions ``scipy.stats`` evaluates (the same
numbers, to the bit):

- ``chi2.ppf(p, k) = 2 gammaincinv(k / 2, p)``,
- ``chi2.isf(q, k) = chdtri(k, q)``,
- ``chi2.cdf(x, k) = chdtr(k, x)``,
- ``norm.isf(q) = -ndtri(q)``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import chdtr, chdtri, gammaincinv, ndtri

__all__ = ["chi2_cdf", "chi2_isf", "chi2_ppf", "chi2_ppf_array", "norm_isf"]


@lru_cache(maxsize=256)
def chi2_ppf(probability: float, dof: int) -> float:
    """``scipy.stats.chi2.ppf(probability, dof)``: the chi-square quantile (cached)."""
    return float(2.0 * gammaincinv(0.5 * dof, probability))


def chi2_ppf_array(probability: float, dof: ArrayLike) -> NDArray[np.float64]:
    """:func:`chi2_ppf` for an array of degrees of freedom."""
    return 2.0 * gammaincinv(0.5 * np.asarray(dof, dtype=float), probability)


def chi2_isf(q: float, dof: int) -> float:
    """``scipy.stats.chi2.isf(q, dof)``: the value exceeded with probability ``q``."""
    return float(chdtri(dof, q))


def chi2_cdf(x: ArrayLike, dof: ArrayLike) -> NDArray[np.float64]:
    """``scipy.stats.chi2.cdf(x, dof)``."""
    return chdtr(dof, x)


def norm_isf(q: float) -> float:
    """``scipy.stats.norm.isf(q)``: the standard normal value exceeded with probability ``q``."""
    return float(-ndtri(q))
