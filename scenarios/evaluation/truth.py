"""True relative biases of a simulated run (for ``truth.json`` and scoring).

The relative bias of radar ``i`` is, by CONTRACT.md section 1, the bias that
subtracted from its plots makes them agree in the common frame, on average,
with the reference's uncompensated plots.  When the reference is unbiased
it is simply radar ``i``'s absolute bias; when both are biased it depends on
geometry (co-located, aligned radars: ``mu_i - mu_r`` exactly).  We compute
it by that definition: an iterated GLS fit (:mod:`mudeca.bias.solve`) to
*noise-free* plots carrying the true biases frozen at time ``t``, associated
by the true target labels.  This module is for evaluation only; nothing in
the estimation loop imports it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.bias.crlb import crlb
from mudeca.bias.relative import RelativeBias
from mudeca.bias.solve import solve_relative_bias
from mudeca.scenarios.simulation.simulate import SimulationResult
from mudeca.tracker.measurement import wrap_azimuth
from mudeca.tracker.plots import PlotArrays

Array = NDArray[np.float64]


def truth_labels(sim: SimulationResult) -> NDArray[np.int64]:
    """Integer codes of the simulator's ``truth_id`` (evaluation only); -1 for clutter."""
    codes, _ = pd.factorize(sim.plots["truth_id"])
    return codes.astype(np.int64)


def noise_free_plots(sim: SimulationResult, t: float | None = None) -> PlotArrays:
    """Plots with the true bias and no noise; the bias frozen at time ``t`` if given.

    2-D radars' elevations are NaN (placed by altitude, as real plots are).  Their
    ``velocity`` is the targets' true velocity (:func:`true_velocity`), which the
    clock-offset model of the fit and of the bound uses.
    """
    z = sim.z_true.copy()
    if t is None:
        z = z + sim.bias_true
    else:
        for k, model in enumerate(sim.bias_models):
            m = sim.sensor_index == k
            if np.any(m):
                z[m] = z[m] + model.evaluate(np.full(int(m.sum()), float(t)), sim.z_true[m],
                                             sim.z_rate[m])
    z[:, 1] = wrap_azimuth(z[:, 1])
    is3 = sim.sensors.is_3d[sim.sensor_index]
    z[~is3, 2] = np.nan
    base = sim.plot_arrays()
    return replace(base, z=z, velocity=true_velocity(sim))  # (ADS-B columns as they are)


def true_velocity(sim: SimulationResult) -> Array:
    """Each plot's true target velocity in the common frame ``(N, 3)``, m/s (0 for clutter).

    ``v = R_i J(z) dz/dt`` with ``J`` the polar-to-Cartesian Jacobian at the true
    measurement (the simulator's ``z_true``, ``z_rate``).
    """
    r, a, e = sim.z_true.T
    rd, ad, ed = sim.z_rate.T
    sa, ca, se, ce = np.sin(a), np.cos(a), np.sin(e), np.cos(e)
    u = np.column_stack([
        ce * sa * rd + r * ce * ca * ad - r * se * sa * ed,
        ce * ca * rd - r * ce * sa * ad - r * se * ca * ed,
        se * rd + r * ce * ed,
    ])
    rot = sim.sensors.rotations[sim.sensor_index]
    return np.einsum("nij,nj->ni", rot, u)


def relative_truth(sim: SimulationResult, t: float | None = None) -> RelativeBias:
    """True relative bias of every radar, with the biases frozen at time ``t``.

    Parameters
    ----------
    sim : SimulationResult
        A simulated run.
    t : float, optional
        Time at which to freeze time-varying biases; default: the end of the run.

    Returns
    -------
    RelativeBias
        Value of the noise-free fit; its covariance is zero.
    """
    if t is None:
        t = float(sim.plots["time"].max())
    plots = noise_free_plots(sim, t)
    est = solve_relative_bias(plots, truth_labels(sim), sim.sensors, "gls", max_iter=30,
                              tol=1e-9, warn=False)
    return RelativeBias(est.sensor_ids, est.reference, est.vector,
                        np.where(np.isnan(est.covariance), np.nan, 0.0), est.determined,
                        time=t, n_pairs=est.n_pairs)


def truth_crlb(sim: SimulationResult, t_end: float | None = None, **kwargs) -> Array:
    """The Cramer-Rao bound ``(sum A^T W A)^-1`` from truth-associated, noise-free plots.

    Returns the full ``(3 S, 3 S)`` covariance (see :func:`mudeca.bias.crlb.crlb`).
    """
    truth = relative_truth(sim)
    return crlb(noise_free_plots(sim), truth_labels(sim), sim.sensors, truth.matrix,
                t_end=t_end, **kwargs)


def absolute_bias_table(sim: SimulationResult, t: float | None = None) -> dict[str, dict]:
    """Each radar's absolute bias (measured minus true) at time ``t``, in metres and degrees.

    ADS-B sources (no polar bias) are not in the table.

    Geometry-dependent factors (scan, lag) are averaged over the radar's target plots.
    A range gain (ppm) and a clock offset (s) are components of their own
    (CONTRACT.md section 6): given as ``range_gain`` and ``time`` when the radar
    has them, and not folded into the polar offsets.
    """
    from mudeca.scenarios.simulation.error_models import ClockBias, RangeGainBias, SensorBias

    if t is None:
        t = float(sim.plots["time"].max())
    out: dict[str, dict] = {}
    for k, s in enumerate(sim.sensors):
        if s.is_adsb:  # an ADS-B source has no polar bias
            continue
        models = sim.bias_models[k].models
        polar = SensorBias(tuple(mo for mo in models
                                 if not isinstance(mo, ClockBias | RangeGainBias)))
        m = (sim.sensor_index == k) & ~sim.clutter
        if np.any(m):
            b = polar.evaluate(np.full(int(m.sum()), float(t)), sim.z_true[m],
                               sim.z_rate[m]).mean(axis=0)
        else:
            b = np.zeros(3)
        out[s.id] = {
            "range": float(b[0]),
            "azimuth": float(np.degrees(b[1])),
            "elevation": float(np.degrees(b[2])) if s.is_3d else None,
        }
        gain = [mo.ppm for mo in models if isinstance(mo, RangeGainBias)]
        clock = {mo.offset for mo in models if isinstance(mo, ClockBias)}
        if gain:
            out[s.id]["range_gain"] = float(sum(gain))
        if clock:
            out[s.id]["time"] = float(clock.pop())
    return out


def absolute_bias_matrix(sim: SimulationResult, t: float | None = None) -> Array:
    """:func:`absolute_bias_table` as a bias matrix ``(S, STRIDE)`` (m, rad, rad, ppm, s).

    ADS-B sources' rows, and components a radar does not have, are zero.
    """
    from mudeca.tracker.sensors import STRIDE

    ab = absolute_bias_table(sim, t)
    X = np.zeros((len(sim.sensors), STRIDE))
    for k, s in enumerate(sim.sensors):
        if s.id in ab:
            b = ab[s.id]
            X[k] = [b["range"], np.radians(b["azimuth"]), np.radians(b["elevation"] or 0.0),
                    b.get("range_gain", 0.0), b.get("time", 0.0)]
    return X


def truth_series(sim: SimulationResult, times: Array, max_points: int = 60) -> Array:
    """True relative-bias vectors ``(len(times), 3 S)`` at ``times``.

    Constant biases: the end-of-run truth everywhere.  Time-varying biases:
    the noise-free fit with the biases frozen, at up to ``max_points`` times,
    linearly interpolated in between (angles unwrapped first).
    """
    times = np.asarray(times, dtype=float)
    final = relative_truth(sim)
    if not np.any(sim.time_varying) or times.size == 0:
        return np.tile(final.vector, (times.size, 1))
    knots = np.unique(np.linspace(times.min(), times.max(), min(max_points, times.size)))
    vals = np.array([relative_truth(sim, float(t)).vector for t in knots])
    out = np.empty((times.size, vals.shape[1]))
    for j in range(vals.shape[1]):
        col = vals[:, j]
        out[:, j] = np.nan if np.all(np.isnan(col)) else np.interp(times, knots, col)
    return out
