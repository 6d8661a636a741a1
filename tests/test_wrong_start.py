"""A wrong early estimate must not lock the closed loop (bias/shared_tracks.py, bias/solve.py).

An estimate from one or two tracks can be kilometres off (one clutter plot in
one track) while its covariance says metres.  Two defences are tested here
against the simulator's truth: the loop applies a radar's estimate only once it
rests on several shared tracks, and a solve whose data mostly reject its warm
start solves again from zero.  Truth (labels, true biases, the Cramer-Rao
bound) is used only to judge.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mudeca.bias.least_squares import BatchLeastSquares
from mudeca.bias.loop import LoopConfig, run_loop
from mudeca.bias.protocol import AssociatedBatch
from mudeca.bias.shared_tracks import SharedTracks
from mudeca.bias.solve import solve_relative_bias
from mudeca.scenarios.evaluation.run import association_score
from mudeca.scenarios.evaluation.truth import relative_truth, truth_crlb, truth_labels
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import STRIDE


def test_shared_tracks_counts_tracks_that_hold_two_radars():
    st = SharedTracks(3, enough=2)
    st.add(np.array([0, 1, 0, 2]), np.array([5, 5, 7, -1]))  # track 5: radars 0 and 1
    assert st.count.tolist() == [1, 1, 0] and not st.ready(0)
    st.add(np.array([2, 2]), np.array([7, 9]))  # track 7 now holds 0 and 2; 9 only 2
    assert st.count.tolist() == [2, 1, 1] and st.ready(0) and not st.ready(1)
    st.add(np.array([1, 2, 1]), np.array([7, 9, 9]))
    assert st.count.tolist() == [2, 3, 2] and all(st.ready(k) for k in range(3))
    st.add(np.array([0]), np.array([11]))  # done: nothing more is kept
    assert st.ready(0) and st._labels.size == 0
    assert SharedTracks(2, enough=0).ready(1)


@pytest.fixture(scope="module")
def atc():
    sim = simulate(load_scenario("atc"), seed=4)
    return sim, sim.plot_arrays(), truth_labels(sim)


def _errors(sim, est) -> np.ndarray:
    """Error / sqrt(CRLB) of every determined non-reference component."""
    tru, sd = relative_truth(sim), np.sqrt(np.diag(truth_crlb(sim)))
    out = []
    for k, s in enumerate(sim.sensors):
        if s.reference:
            continue
        j = STRIDE * k + np.asarray(s.bias_index)
        out.append((est.vector[j] - tru.vector[j]) / sd[j])
    return np.concatenate(out)


def test_a_solve_started_kilometres_off_is_solved_again_from_zero(atc):
    """Warm-started 3 km off, every group is an outlier at the start; the solve must
    not keep the start (it used to: the rejection left out every group against it)."""
    sim, plots, labels = atc
    cold = solve_relative_bias(plots, labels, sim.sensors, outlier_probability=0.999,
                               warn=False)
    start = cold.matrix.copy()
    k = [i for i, s in enumerate(sim.sensors) if not s.reference][0]
    start[k, 0] += 3000.0
    warm = solve_relative_bias(plots, labels, sim.sensors, outlier_probability=0.999,
                               initial=start, warn=False)
    assert np.all(np.abs(_errors(sim, warm)) < 4.0), _errors(sim, warm)
    np.testing.assert_allclose(warm.vector, cold.vector, atol=1e-6)


def test_a_streaming_estimate_from_one_wrong_track_is_not_kept(atc):
    """The first data: one target's plots of the second radar 1.5 km off (a wrong
    association); then the rest, right.  The increments reject the right groups
    against the wrong estimate, which must then be solved again."""
    sim, plots, labels = atc
    order = np.argsort(plots.time, kind="stable")
    t = plots.time[order]
    first = order[t < t[0] + 20.0]
    ids = labels[first]
    one = first[ids == ids[ids >= 0].min()]
    z = plots.z.copy()
    ref = sim.sensors.reference_index
    z[one[plots.sensor[one] != ref], 0] += 1500.0
    bad = PlotArrays(plots.time, plots.sensor, z, plots.altitude, plots.row)
    est = BatchLeastSquares(sim.sensors, outlier_probability=0.999)
    est.update(AssociatedBatch.of(bad.take(one), labels[one]))
    assert abs(est.estimate().matrix[1 - ref, 0] - relative_truth(sim).matrix[1 - ref, 0]) > 500
    rest = order[t >= t[0] + 20.0]
    for idx in np.array_split(rest, 60):
        est.update(AssociatedBatch.of(plots.take(idx), labels[idx]))
        est.estimate()
    err = _errors(sim, est.finalize())
    assert np.all(np.abs(err) < 4.0), err


def test_network_seed_108_registers_every_radar():
    """A network seed whose first estimate of radar B rested on one track holding a
    clutter plot (1.4 km off, sigma 38 m): before, B's wrong registration narrowed its
    gates, no new pair corrected it, and B and C ended undetermined with 72 % of the
    target plots on their track."""
    sim = simulate(load_scenario("network"), seed=108)
    plots = sim.plot_arrays()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_loop(plots, sim.sensors, "gls", LoopConfig(), fuse=False)
    err = _errors(sim, res.estimate)
    assert np.all(np.isfinite(err)) and np.all(np.abs(err) < 4.0), err
    score = association_score(res.labels, truth_labels(sim), plots.time,
                              float(plots.time.min()) + 600.0)
    assert score.accuracy >= 0.98


ONE_AIRCRAFT = """
[scenario]
name = "one"
description = "a calibration flight: two radars, one aircraft"
duration = 600.0
seed = 1

[[sensor]]
id = "A"
position = [0.0, 0.0, 20.0]
sigma = { range = 15.0, azimuth = 0.1, elevation = 0.1 }
reference = true
period = 1.0

[[sensor]]
id = "B"
position = [1000.0, 0.0, 20.0]
sigma = { range = 20.0, azimuth = 0.12, elevation = 0.12 }
period = 1.0
phase = 0.5
bias = { range = 300.0, azimuth = 0.6, elevation = 0.4 }

[targets]
count = 1
center = [0.0, 40000.0]
radius = 30000.0
altitude = [2000.0, 11000.0]
speed = [150.0, 280.0]
seed = 4
"""


def test_one_aircraft_is_enough_to_compensate_with():
    """A single shared track never makes 3: its plots (30) do, so a calibration flight's
    radar is still compensated in the loop (and in ``fuse``'s plots), not left raw."""
    from mudeca.bias.loop import MuDecaLoop
    from mudeca.scenarios.simulation.scenario import scenario_from_string

    sim = simulate(scenario_from_string(ONE_AIRCRAFT), seed=1)
    loop = MuDecaLoop(sim.sensors, "gls")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, zc, used = loop.process(sim.plot_arrays())
        loop.finish()
    assert loop._shared.count[1] == 1
    assert np.all(np.abs(_errors(sim, loop.estimate)) < 4.0)
    late = sim.plot_arrays().time > sim.plot_arrays().time.min() + 300.0
    b = (sim.plot_arrays().sensor == 1) & late
    truth_b = relative_truth(sim).matrix[1, :3]
    np.testing.assert_allclose(used[b].mean(axis=0), truth_b, rtol=0.05)
