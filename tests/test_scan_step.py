"""A synchronous scan in one compiled call (mudeca.bias.scan_step) against the separate kernels.

The loop's compiled path runs a scan as one call (predict and gate, the assignment
when no two gated pairs share a track or a plot, missed opportunities, update,
bookkeeping) and hands only the scans where tracks compete for plots to the
associator between two calls.  With that call switched off the loop takes the
kernels one by one; both must leave the same labels, compensated plots, estimate
and track table, to the bit, on built-in synchronous scenes (3-D and 2-D radars,
GNN and NN) where both branches occur.
"""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.association.assign import NearestNeighbour
from mudeca.bias import scan_step
from mudeca.bias.loop import LoopConfig
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker import compiled
from tests.one_call import step_matches_kernels
from tests.synthetic import SIG3, _rotating_plots, load_builtin

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba not available")


def _crowded_2d():
    """Two 2-D radars scanning synchronously (every plot of a scan at one time) over 30
    targets in a small area: tracks compete for plots."""
    from mudeca.tracker.sensors import SensorSet, make_sensor

    two_d = dict(measures=("range", "azimuth"))
    a = make_sensor("A", sigma=SIG3, position=[0, 0, 20], reference=True, period=4.0,
                    **two_d)
    b = make_sensor("B", sigma=dict(range=25.0, azimuth=0.12, elevation=0.12),
                    position=[30e3, 5e3, 30], period=5.0, **two_d)
    sensors = SensorSet((a, b))
    rng = np.random.default_rng(2)
    n = 30
    start = rng.uniform([-10e3, 30e3, 3e3], [20e3, 60e3, 11e3], size=(n, 3))
    sp, hd = rng.uniform(150.0, 300.0, n), rng.uniform(0, 2 * np.pi, n)
    vel = np.c_[sp * np.sin(hd), sp * np.cos(hd), np.zeros(n)]
    bias = [np.zeros(3), np.array([150.0, np.radians(0.4), 0.0])]
    plots, _ = _rotating_plots(sensors, start, vel, bias, (4.0, 5.0), (0.3, 2.1), 300.0,
                               simultaneous=True)
    return plots, sensors


@pytest.mark.parametrize("name,config", [("dense", None), ("crowded_2d", None),
                                         ("dense", LoopConfig(association=NearestNeighbour()))])
def test_one_call_is_the_separate_kernels(name, config, monkeypatch):
    if name == "crowded_2d":
        plots, sensors = _crowded_2d()
    else:
        sim = simulate(load_builtin(name), seed=3)
        plots, sensors = sim.plot_arrays(), sim.sensors
        keep = plots.time <= plots.time.min() + 120.0  # two minutes: enough of both branches
        plots = plots.take(np.flatnonzero(keep))
    labels = step_matches_kernels(monkeypatch, plots, sensors, config, scan_step, "scan_step",
                                  "assign_pairs", 1)
    assert (labels >= 0).mean() > 0.6  # the scene is tracked
