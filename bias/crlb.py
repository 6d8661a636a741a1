"""The Cramer-Rao bound of the linearised relative-bias model, and consistency checks.

For independent time-aligned groups the Fisher information of the residual
bias is ``sum A^T W A`` with ``W`` the inverse pair covariance (CONTRACT.md
section 2), so the bound is ``(sum A^T W A)^-1``.  Evaluate it at the true,
noise-free geometry (e.g. the simulator's true measurements plus their
biases) and with truth-associated labels to obtain the bound an efficient
estimator should reach.

Also the average normalised estimation error squared (ANEES) and its
two-sided chi-square band, used to check that a reported covariance is
honest.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.solve import (
    build_alignment,
    compensate,
    full_matrix,
    normal_equations,
    solve_normal,
)
from mudeca.bias.velocity import with_label_velocity
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.quantiles import chi2_ppf
from mudeca.tracker.sensors import STRIDE, SensorSet

Array = NDArray[np.float64]


def fisher_information(
    plots: PlotArrays,
    labels: NDArray,
    sensors: SensorSet,
    bias_matrix: Array | None = None,
    *,
    mode: str = "joint",
    max_gap: float | None = None,
    t_end: float | None = None,
) -> tuple[NDArray[np.int64], Array]:
    """Fisher information ``sum A^T W A`` over the active slots.

    Parameters
    ----------
    plots : PlotArrays
        Plots (ideally noise-free: true measurement plus bias).
    labels : ndarray of int
        True target labels.
    sensors : SensorSet
    bias_matrix : ndarray, shape (S, STRIDE) or (S, 3), optional
        Bias at which to linearise (the plots are compensated by it first).
        The clock columns use ``plots.velocity`` (give the true velocities),
        else :func:`mudeca.bias.velocity.label_velocity`.
    t_end : float, optional
        Use only groups up to this time.

    Returns
    -------
    slots : ndarray of int
        Global slots ``STRIDE s + c`` of the rows/columns.
    info : ndarray, shape (p, p)
    """
    S = len(sensors)
    X = np.zeros((S, STRIDE)) if bias_matrix is None else np.nan_to_num(
        full_matrix(bias_matrix, S))
    plots = with_label_velocity(plots, labels, sensors)
    al = build_alignment(plots, np.asarray(labels, np.int64), sensors, mode, max_gap)
    if t_end is not None:
        al = al.restrict(al.time <= t_end)
    ne = normal_equations(plots, compensate(plots, X, sensors=sensors), al, sensors, "gls")
    return ne.slots, ne.H


def crlb(
    plots: PlotArrays,
    labels: NDArray,
    sensors: SensorSet,
    bias_matrix: Array | None = None,
    **kwargs,
) -> Array:
    """The bound ``(sum A^T W A)^-1`` as a full ``(STRIDE S, STRIDE S)`` covariance.

    Slots of the reference are zero; of 2-D elevations and undetermined
    directions NaN.  Keyword arguments as :func:`fisher_information`.
    """
    from mudeca.bias.solve import NormalEquations

    slots, H = fisher_information(plots, labels, sensors, bias_matrix, **kwargs)
    S = len(sensors)
    ne = NormalEquations(slots, H, np.zeros(slots.size), None, 0, 0.0)
    _, cov_loc, det = solve_normal(ne)
    out = np.full((STRIDE * S, STRIDE * S), np.nan)
    ref = sensors.reference_index
    out[STRIDE * ref : STRIDE * ref + STRIDE, :] = 0.0
    out[:, STRIDE * ref : STRIDE * ref + STRIDE] = 0.0
    d = slots[det]
    out[np.ix_(d, d)] = cov_loc[np.ix_(det, det)]
    return out


def nees(error: Array, cov: Array) -> float:
    """Normalised estimation error squared ``e^T P^-1 e`` (NaN entries dropped)."""
    e = np.asarray(error, float)
    m = np.isfinite(e) & np.isfinite(np.diag(cov))
    e = e[m]
    P = np.asarray(cov, float)[np.ix_(m, m)]
    return float(e @ np.linalg.solve(P, e))


def anees_band(n_runs: int, dof: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided chi-square band for the ANEES of ``n_runs`` runs of ``dof`` dimensions.

    ``n_runs * ANEES ~ chi2(n_runs * dof)`` for a consistent estimator.
    """
    a = (1.0 - confidence) / 2.0
    k = n_runs * dof
    return chi2_ppf(float(a), int(k)) / n_runs, chi2_ppf(1.0 - a, int(k)) / n_runs
