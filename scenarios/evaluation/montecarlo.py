"""Seeded Monte Carlo of the batch estimators against the Cramer-Rao bound.

Each run simulates a scenario with a new seed, associates plots by the
simulator's truth labels (this is an *evaluation* of the estimator, not of
association), solves, and records the error against the true relative bias
and the reported covariance.  The summary gives, per sensor and component,
``RMSE``, ``sqrt(CRLB)``, their ratio, and the ANEES with its 95 % band.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.bias.crlb import anees_band, crlb, nees
from mudeca.bias.model import active_slots
from mudeca.bias.solve import solve_relative_bias
from mudeca.scenarios.evaluation.truth import (
    noise_free_plots,
    relative_truth,
    true_velocity,
    truth_labels,
)
from mudeca.scenarios.simulation.radar_view import radar_only
from mudeca.scenarios.simulation.scenario import Scenario
from mudeca.scenarios.simulation.simulate import SimulationResult, simulate
from mudeca.tracker.measurement import wrap_angle, wrap_azimuth
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import BIAS_COMPONENTS, STRIDE

Array = NDArray[np.float64]


@dataclass
class MonteCarloResult:
    """Errors and covariances of ``runs`` seeded runs.

    Attributes
    ----------
    errors : ndarray, shape (runs, STRIDE S)
        Estimate minus truth (m, rad, rad, ppm, s).
    covariances : ndarray, shape (runs, STRIDE S, STRIDE S)
        Reported covariances.
    bound : ndarray, shape (STRIDE S, STRIDE S)
        CRLB from truth-associated noise-free plots.
    sensor_ids : tuple of str
    slots : ndarray of int
        The slots that are unknowns (non-reference, measured).
    """

    errors: Array
    covariances: Array
    bound: Array
    sensor_ids: tuple[str, ...]
    slots: NDArray[np.int64]

    def summary(self) -> pd.DataFrame:
        """Per slot: RMSE, sqrt(CRLB), ratio (user units); ANEES per sensor."""
        rows = []
        runs = self.errors.shape[0]
        for k in self.slots:
            s, c = divmod(int(k), STRIDE)
            scale = 180.0 / np.pi if c in (1, 2) else 1.0
            e = self.errors[:, k]
            rmse = float(np.sqrt(np.nanmean(e**2)))
            sb = float(np.sqrt(self.bound[k, k]))
            rows.append({"sensor": self.sensor_ids[s], "component": BIAS_COMPONENTS[c],
                         "rmse": rmse * scale, "sqrt_crlb": sb * scale, "ratio": rmse / sb,
                         "runs": runs})
        return pd.DataFrame(rows)

    def anees(self) -> tuple[float, tuple[float, float]]:
        """ANEES over all unknown slots with the reported covariances, and its 95 % band."""
        sl = self.slots
        vals = [nees(e[sl], P[np.ix_(sl, sl)]) for e, P in zip(self.errors, self.covariances,
                                                               strict=True)]
        return float(np.mean(vals)), anees_band(len(vals), sl.size)


def shift_bias(sim: SimulationResult, new_bias: Array) -> PlotArrays:
    """The run's plots with their (constant) bias replaced by ``new_bias`` ``(S, 3)``.

    Noise is kept, so a run can be re-used with a different bias.
    """
    p = sim.plot_arrays()
    z = p.z - sim.bias_true + np.asarray(new_bias, float)[p.sensor]
    z[:, 1] = wrap_azimuth(z[:, 1])
    return PlotArrays(p.time, p.sensor, z, p.altitude, p.row)


def run_montecarlo(
    scenario: Scenario,
    runs: int,
    weighting: str = "gls",
    *,
    max_iter: int = 10,
    bias: Array | None = None,
    first_seed: int = 0,
    progress: bool = False,
) -> MonteCarloResult:
    """Monte Carlo of the batch (iterated) LS/GLS estimator on a constant-bias scenario.

    Parameters
    ----------
    scenario : Scenario
        Built-in or loaded scenario (constant biases).
    runs : int
        Number of seeds ``first_seed, first_seed + 1, ...``.
    weighting : {"gls", "ls"}
    max_iter : int
        Re-linearisations (1 is the paper's single pass).
    bias : ndarray, shape (S, 3), optional
        Replace the scenario's absolute biases by these (m, rad, rad).
    progress : bool
        Show a progress bar.
    """
    from tqdm import tqdm

    errors, covs = [], []
    bound = None
    truth_vec = None
    slots = None
    it = range(first_seed, first_seed + runs)
    for seed in tqdm(it, disable=not progress, desc=f"{weighting} x{max_iter}"):
        sim = radar_only(simulate(scenario, seed=seed))[0]  # radars only
        labels = truth_labels(sim)
        # the truth is the noise-free fit to this run's plots (with missed detections the
        # plots, and so a geometry-dependent relative bias, differ from run to run)
        if bias is not None:
            p = sim.plot_arrays()
            z = sim.z_true + np.asarray(bias, float)[p.sensor]
            z[:, 1] = wrap_azimuth(z[:, 1])
            z[~sim.sensors.is_3d[p.sensor], 2] = np.nan
            nf = PlotArrays(p.time, p.sensor, z, p.altitude, p.row,
                            velocity=true_velocity(sim))
            truth = solve_relative_bias(nf, labels, sim.sensors, "gls", max_iter=30,
                                        tol=1e-9, warn=False)
        else:
            nf = noise_free_plots(sim)
            truth = relative_truth(sim)
        truth_vec = truth.vector
        if bound is None:
            bound = crlb(nf, labels, sim.sensors, truth.matrix)
            slots = active_slots(sim.sensors)
        plots = sim.plot_arrays() if bias is None else shift_bias(sim, bias)
        est = solve_relative_bias(plots, labels, sim.sensors, weighting, max_iter=max_iter,
                                  warn=False)
        e = est.vector - truth_vec
        e3 = e.reshape(-1, STRIDE)
        e3[:, 1:3] = wrap_angle(e3[:, 1:3])
        errors.append(e3.reshape(-1))
        covs.append(est.covariance)
    return MonteCarloResult(np.array(errors), np.array(covs), bound, sim.sensors.ids, slots)
