"""A rotating sector in one compiled call (mudeca.bias.sector_step) against the five kernels.

The loop's compiled path runs a sector as one call (gate, one-to-one assignment,
missed crossings, predict-update, bookkeeping) and hands only the sectors where
tracks compete for plots to scipy's solver between two calls.  With that call
switched off the loop takes the five kernels one by one; both must leave the same
labels, compensated plots, estimate and track table, to the bit, on crowded
rotating scenes with clutter (3-D and 2-D radars) where both branches occur.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mudeca.bias.loop as loop_module
from mudeca.bias import sector_step
from mudeca.bias.loop import MuDecaLoop
from mudeca.tracker import compiled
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


def _run(plots, sensors):
    loop = MuDecaLoop(sensors, "gls")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        labels, zc, _ = loop.process(plots)
        est = loop.finish()
    return loop, labels, zc, est


@pytest.mark.parametrize("two_d", [False, True])
def test_one_call_is_the_five_kernels(two_d, monkeypatch):
    plots, truth, sensors = _scene(two_d)
    calls = {"step": 0, "solved": 0}
    step, assign = sector_step.sector_step, sector_step.assign_pairs_confirmed_first

    def counted_step(*a, **k):
        calls["step"] += 1
        return step(*a, **k)

    def counted_assign(*a, **k):
        calls["solved"] += 1
        return assign(*a, **k)

    monkeypatch.setattr(loop_module, "sector_step", counted_step)
    monkeypatch.setattr(sector_step, "assign_pairs_confirmed_first", counted_assign)
    fast, lab_f, zc_f, est_f = _run(plots, sensors)
    assert calls["step"] > 50 and calls["solved"] > 5  # both branches ran
    monkeypatch.undo()
    monkeypatch.setattr(loop_module, "takes_every_pair", lambda associator: False)
    ref, lab_r, zc_r, est_r = _run(plots, sensors)
    assert (lab_r[truth >= 0] >= 0).mean() > 0.6  # the scene is tracked
    np.testing.assert_array_equal(lab_f, lab_r)
    np.testing.assert_array_equal(zc_f, zc_r)
    np.testing.assert_array_equal(est_f.vector, est_r.vector)
    a, b = fast.tracks, ref.tracks
    assert len(a) == len(b)
    for name in ("x", "P", "t", "track_id", "status", "hits", "misses", "history",
                 "opportunities", "last_update", "seen_by", "last_seen", "last_checked"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
