"""A rotating sector in one compiled call (mudeca.bias.sector_step) against the five kernels.

The loop's compiled path runs a sector as one call (gate, one-to-one assignment,
missed crossings, predict-update, bookkeeping) and hands only the sectors where
tracks compete for plots to scipy's solver between two calls.  With that call
switched off the loop takes the five kernels one by one; both must leave the same
labels, compensated plots, estimate and track table, to the bit, on crowded
rotating scenes with clutter (3-D and 2-D radars) where both branches occur.
"""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.bias import sector_step
from mudeca.tracker import compiled
from tests.one_call import step_matches_kernels
from tests.synthetic import SIG3, _rotating_plots

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba not available")


def _scene(two_d: bool):
    from mudeca.tracker.sensors import SensorSet, make_sensor

    a = make_sensor("A", sigma=SIG3, position=[0, 0, 20], reference=True, period=4.8)
    kw = dict(measures=("range", "azimuth")) if two_d else {}
    b = make_sensor("B", sigma=dict(range=25.0, azimuth=0.12, elevation=0.12),
                    position=[30e3, 5e3, 30], period=6.0, **kw)
    sensors = SensorSet((a, b))
    rng = np.random.default_rng(11)
    n = 30  # crowded: tracks compete for plots in some sectors
    start = rng.uniform([-20e3, 30e3, 3e3], [30e3, 70e3, 11e3], size=(n, 3))
    sp, hd = rng.uniform(150.0, 300.0, n), rng.uniform(0, 2 * np.pi, n)
    vel = np.c_[sp * np.sin(hd), sp * np.cos(hd), np.zeros(n)]
    bias = [np.zeros(3), np.array([150.0, np.radians(0.4), np.radians(-0.3)])]
    plots, truth = _rotating_plots(sensors, start, vel, bias, (4.8, 6.0), (0.3, 2.1), 300.0,
                                   clutter=(20.0, 20.0))
    return plots, truth, sensors


@pytest.mark.parametrize("two_d", [False, True])
def test_one_call_is_the_five_kernels(two_d, monkeypatch):
    plots, truth, sensors = _scene(two_d)
    labels = step_matches_kernels(monkeypatch, plots, sensors, None, sector_step,
                                  "sector_step", "assign_pairs_confirmed_first", 6)
    assert (labels[truth >= 0] >= 0).mean() > 0.6  # the scene is tracked
