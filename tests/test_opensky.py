"""Real-aircraft targets from OpenSky state vectors.

Truth: the shared OpenSky sample (tests may read it; the package does not
need it): the spline passes through every state and its velocity is the
derivative of its position; the closed loop on the ``opensky`` scenario
recovers the simulated bias within 3 sqrt(CRLB).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from mudeca.bias.loop import loop_estimator, run_loop
from mudeca.scenarios.evaluation.truth import relative_truth, truth_crlb
from mudeca.scenarios.io.errors import InputError
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.opensky import (
    SampledTrajectory,
    read_states,
    trajectories_from_states,
)
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.measurement import wrap_angle

from tests.synthetic import OPENSKY_DATA

DATA = OPENSKY_DATA
needs_data = pytest.mark.skipif(not DATA.exists(), reason="shared OpenSky sample not present")


def test_sampled_trajectory_interpolates_and_differentiates():
    t = np.arange(0.0, 100.0, 10.0)
    q = np.c_[200.0 * t, 1000.0 + 5.0 * t + 0.2 * t**2, 9000.0 + 0 * t]
    trj = SampledTrajectory("x", t, q)
    np.testing.assert_allclose(trj.position(t), q, atol=1e-6)
    tt = np.linspace(5.0, 85.0, 17)
    p, v = trj.state(tt)
    h = 1e-3
    fd = (trj.position(tt + h) - trj.position(tt - h)) / (2 * h)
    np.testing.assert_allclose(v, fd, rtol=1e-6, atol=1e-6)
    assert trj.active(np.array([-1.0, 0.0, 90.0, 91.0])).tolist() == [False, True, True, False]


def test_read_states_errors_are_one_line(tmp_path):
    with pytest.raises(InputError, match="no such trajectory file"):
        read_states(tmp_path / "missing.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("time,icao24,lat\n1,abc,51.0\n")
    with pytest.raises(InputError, match="'lon'") as e:
        read_states(bad)
    assert "\n" not in str(e.value)


def test_opensky_scenario_needs_the_file():
    with pytest.raises(InputError, match="--trajectories"):
        load_scenario("opensky")


@needs_data
def test_states_become_trajectories_through_wgs84():
    states = read_states(DATA)
    assert states.attrs["left_out"] == 0
    trj = trajectories_from_states(states, (51.47, -0.45, 0.0), 1626098400.0, 1626099600.0,
                                   min_states=6)
    assert len(trj) > 50
    speeds = np.array([np.linalg.norm(t.state(t.t[len(t.t) // 2])[1]) for t in trj])
    assert 30.0 < np.median(speeds) < 300.0  # airliners, m/s


@needs_data
@pytest.mark.parametrize("seed", range(1, 13))
def test_closed_loop_on_real_traffic_is_within_3_sqrt_crlb(seed):
    sim = simulate(load_scenario("opensky", DATA), seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_loop(sim.plot_arrays(), sim.sensors, loop_estimator("gls", sim.sensors),
                       fuse=False)
    truth = relative_truth(sim)
    sd = np.sqrt(np.diag(truth_crlb(sim)))
    k = sim.sensors.index("LGW")
    e = res.estimate.vector[3 * k : 3 * k + 3] - truth.vector[3 * k : 3 * k + 3]
    e[1:] = wrap_angle(e[1:])
    z = e / sd[3 * k : 3 * k + 3]
    print(f"\nopensky seed {seed}: error/sqrt(CRLB) {np.round(z, 2)}")
    assert np.all(np.abs(z) < 3.0)
