"""Drifting and periodic biases: the drift-tracking estimators follow the truth in the loop.

Truth: the simulator's bias models evaluated at each estimate time (the
reference radar is unbiased, so the relative bias is the other radar's own).
Each drift-tracking estimator (recursive GLS with forgetting, sliding-window
GLS, the EKF with bias process noise) must beat the constant-bias GLS by 3x
in RMS azimuth tracking error.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mudeca.bias.loop import loop_estimator, run_loop
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.simulate import simulate

# memory matched to the variation: a 10-minute drift, a 4-minute period
ESTIMATORS = {
    "drift": {"gls": {}, "rls": {"forgetting": 30.0}, "sliding": {"window": 60.0},
              "ekf": {"bias_noise": (0.0, 0.02, 0.0)}},
    "periodic": {"gls": {}, "rls": {"forgetting": 8.0}, "sliding": {"window": 16.0},
                 "ekf": {"bias_noise": (0.0, 0.05, 0.0)}},
}


def _tracking_errors(name: str) -> tuple[dict[str, float], dict[str, float]]:
    sim = simulate(load_scenario(name), seed=1)
    plots, sensors = sim.plot_arrays(), sim.sensors
    k = sensors.index("R2")
    model = sim.bias_models[k]
    out, cover = {}, {}
    for est, opts in ESTIMATORS[name].items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = run_loop(plots, sensors, loop_estimator(est, sensors, **opts), fuse=False)
        t = np.array([h.time for h in res.history])
        az = np.array([h.value("R2")[1] for h in res.history])
        truth = model.evaluate(t, np.zeros((t.size, 3)), np.zeros((t.size, 3)))[:, 1]
        late = t > 120.0
        out[est] = float(np.degrees(np.sqrt(np.mean((az[late] - truth[late]) ** 2))))
        sd = np.array([h.sigma("R2")[1] for h in res.history])
        cover[est] = float(np.mean(np.abs(az[late] - truth[late]) < 2.0 * sd[late]))
    return out, cover


@pytest.mark.slow
@pytest.mark.parametrize("name", ["drift", "periodic"])
def test_drift_tracking_estimators_beat_the_constant_one(name):
    rms, cover = _tracking_errors(name)
    print(f"\n{name}: RMS azimuth tracking error (deg) after 120 s: "
          + ", ".join(f"{k} {v:.4f}" for k, v in rms.items())
          + "; truth within 2 sigma: " + ", ".join(f"{k} {v:.0%}" for k, v in cover.items()))
    for est in ("rls", "sliding", "ekf"):
        assert rms[est] < rms["gls"] / 3.0, (est, rms)
    # the ekf's random-walk bias noise, chosen for the variation, keeps its sigma honest
    assert cover["ekf"] > 0.9, cover
