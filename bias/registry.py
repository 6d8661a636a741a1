"""The estimator registry: build a relative-bias estimator by name.

==========  ================================================================
name        estimator
==========  ================================================================
``ls``      batch least squares, the paper's eq. (17) (:mod:`~mudeca.bias.least_squares`)
``gls``     batch generalised least squares, weighted by the pair covariance
``sliding`` GLS over a sliding window (``window`` s, default 60)
``rls``     recursive GLS with exponential forgetting (``forgetting`` s, default 120)
``ekf``     bias states augmented into each track's IMM-EKF (:mod:`~mudeca.bias.augmented`)
==========  ================================================================
"""

from __future__ import annotations

from mudeca.bias.augmented import AugmentedEKF
from mudeca.bias.least_squares import BatchLeastSquares
from mudeca.bias.protocol import BiasEstimator
from mudeca.bias.recursive import RecursiveGLS
from mudeca.tracker.sensors import SensorSet


def make_estimator(name: str, sensors: SensorSet, **options) -> BiasEstimator:
    """Build an estimator by name.

    Parameters
    ----------
    name : {"ls", "gls", "sliding", "rls", "ekf"}
        ``ls``: batch least squares (eq. 17); ``gls``: batch generalised least
        squares; ``sliding``: GLS over a sliding window (``window`` s, default
        60); ``rls``: recursive GLS with exponential forgetting
        (``forgetting`` s, default 120); ``ekf``: bias states augmented into
        each track's EKF, fused by information (:mod:`mudeca.bias.augmented`).
    sensors : SensorSet
    **options
        Passed to the estimator's constructor.  ``ls``, ``gls``, ``sliding`` and
        ``rls`` reject outliers at the chi-square quantile 0.999 unless told
        otherwise (``outlier_probability``; None: every group counts), robustly
        started (:func:`mudeca.bias.solve.solve_relative_bias`); the ``ekf`` gates
        each track's plots at the same quantile.

    Raises
    ------
    ValueError
        An unknown name, or ``rls``/``ekf`` with an ADS-B source among the
        sensors (their models take radar plots only).
    """
    if name in ("rls", "ekf") and sensors.is_adsb.any():
        ids = ", ".join(s.id for s in sensors if s.is_adsb)
        raise ValueError(f"the {name} estimator takes radar plots only, not those of the ADS-B "
                         f"source {ids}: use ls, gls or sliding, or the radars alone "
                         "(mudeca.tracker.radar_subset)")
    if name in ("ls", "gls", "sliding", "rls"):
        options.setdefault("outlier_probability", OUTLIER_PROBABILITY)
    if name in ("ls", "gls"):
        return BatchLeastSquares(sensors, name, **options)
    if name == "sliding":
        options.setdefault("window", 60.0)
        return BatchLeastSquares(sensors, "gls", **options)
    if name == "rls":
        options.setdefault("forgetting", 120.0)
        return RecursiveGLS(sensors, **options)
    if name == "ekf":
        return AugmentedEKF(sensors, **options)
    raise ValueError(f"unknown estimator {name!r}; choose from {ESTIMATORS}")


#: Default chi-square quantile of the outlier rejection (wrong associations).
OUTLIER_PROBABILITY = 0.999

#: Estimator names accepted by :func:`make_estimator` and the command line.
ESTIMATORS = ("ls", "gls", "sliding", "rls", "ekf")
