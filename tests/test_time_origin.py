"""Results do not depend on the time origin: every time shifted by a constant changes nothing.

Truth: the same plots with their times shifted by +1.7e9 s (Unix seconds) and by
-1e6 s; the estimate must be the same to 1e-3 of its sigma (the segment grid of
the time alignment is anchored to the data, not to multiples of its length).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mudeca.bias.labelled import estimate_labelled
from mudeca.bias.loop import run_loop
from mudeca.scenarios.evaluation.truth import truth_labels
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.plots import PlotArrays

SHIFTS = (1.7e9, -1e6, 0.37)


@pytest.fixture(scope="module")
def sim():
    return simulate(load_scenario("short_baseline"), seed=3)


def _shifted(plots: PlotArrays, dt: float) -> PlotArrays:
    return PlotArrays(plots.time + dt, plots.sensor, plots.z, plots.altitude, plots.row)


def _gap(a, b) -> float:
    d = np.abs(a.vector - b.vector)
    sig = np.sqrt(np.diag(a.covariance))
    ok = a.determined.reshape(-1) & (sig > 0)
    assert np.array_equal(a.determined, b.determined)
    return float(np.max(d[ok] / sig[ok]))


@pytest.mark.parametrize("estimator", ["gls", "ls", "rls", "ekf"])
def test_associated_estimate_is_the_same_whatever_the_time_origin(sim, estimator):
    plots, labels = sim.plot_arrays(), truth_labels(sim)
    base = estimate_labelled(plots, labels, sim.sensors, estimator).estimate
    for dt in SHIFTS:
        moved = estimate_labelled(_shifted(plots, dt), labels, sim.sensors, estimator).estimate
        assert _gap(base, moved) <= 1e-3, dt


def test_closed_loop_is_the_same_whatever_the_time_origin(sim):
    plots = sim.plot_arrays()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        base = run_loop(plots, sim.sensors, "gls", fuse=False)
        for dt in SHIFTS:
            moved = run_loop(_shifted(plots, dt), sim.sensors, "gls", fuse=False)
            np.testing.assert_array_equal(base.labels, moved.labels)
            assert _gap(base.estimate, moved.estimate) <= 1e-3, dt
