"""Noticing a moving bias with default settings: the drift monitor of rls, sliding and ekf.

Truth: a linearly drifting azimuth bias built in the test (0.5 -> 1.0 deg over
10 min, the built-in ``drift`` scenario's), and the same plots with a constant
bias; the monitor's test is checked on synthetic block sequences.
"""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.bias.recursive import random_walk_information, random_walk_test
from mudeca.bias.registry import make_estimator
from mudeca.tracker.sensors import STRIDE
from tests.synthetic import _two
from tests.test_bias_recursive import _drifting, _stream

RATE = 0.5 / 600.0  # deg/s


def test_random_walk_information_is_the_covariance_prediction():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(5, 3))
    H = A.T @ A
    b = rng.normal(size=3)
    q = np.array([0.0, 0.3, 2.0])
    Hn, bn = random_walk_information(H, b, q)
    P = np.linalg.inv(H) + np.diag(q)
    np.testing.assert_allclose(Hn, np.linalg.inv(P), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.linalg.solve(Hn, bn), np.linalg.solve(H, b), rtol=1e-10)
    # a singular H (an undetermined slot) is fine
    Hs = H.copy()
    Hs[0, :] = Hs[:, 0] = 0.0
    Hn, _ = random_walk_information(Hs, b, q)
    assert np.all(np.isfinite(Hn)) and Hn[0, 0] == 0.0


def test_random_walk_test_flags_a_ramp_and_rarely_a_constant():
    rng = np.random.default_rng(0)
    t = np.arange(1.0, 31.0) * 20.0
    c = np.full(t.size, 1.0)
    false = sum(random_walk_test(t, rng.normal(size=t.size) * np.sqrt(c), c) > 0
                for _ in range(300))
    assert false <= 3  # 1e-3 per test, two tests: about 0.3 expected
    # a constant bias with noise twice as large as claimed is not a moving one either
    false_scaled = sum(random_walk_test(t, 1.4 * rng.normal(size=t.size), c) > 0
                       for _ in range(300))
    assert false_scaled <= 10
    ramp = 0.05 * t + rng.normal(size=t.size)  # 1 sigma per block
    q = random_walk_test(t[:8], ramp[:8], c[:8])
    assert q > 0
    assert 0.1 < q / (0.05**2 * 20.0) < 10.0  # about rate^2 x block
    assert random_walk_test(t[:3], ramp[:3], c[:3]) == 0.0  # too few blocks to tell


def _coverage(hist, after=200.0):
    t0 = hist[0].time
    ok = []
    for e in hist:
        if e.time - t0 < after:
            continue
        truth = np.radians(0.5 + RATE * np.floor(e.time / 10.0) * 10.0)
        ok.append(abs(e.value("B")[1] - truth) <= 2.0 * e.sigma("B")[1])
    return float(np.mean(ok))


@pytest.mark.parametrize("name", ["ekf", "rls", "sliding"])
def test_a_drifting_bias_is_tracked_and_covered_with_default_settings(name):
    S = _two()
    plots, lab = _drifting(S, RATE)
    est = make_estimator(name, S)
    hist = _stream(est, plots, lab, dt=10.0)
    assert est.monitor.moving
    # fewer targets than the built-in drift scenario: the drift is seen after 2.5 min
    # here (there after about 2 min; benchmarks/drift_tracking.py)
    assert _coverage(hist) >= 0.9
    off = make_estimator(name, S, adaptive=False)
    assert _coverage(_stream(off, plots, lab, dt=10.0)) < 0.5  # what the rule fixes


@pytest.mark.parametrize("name", ["ekf", "rls", "sliding"])
def test_a_constant_bias_is_not_widened(name):
    S = _two()
    plots, lab = _drifting(S, 0.0)
    on, off = make_estimator(name, S), make_estimator(name, S, adaptive=False)
    a, b = _stream(on, plots, lab, dt=10.0)[-1], _stream(off, plots, lab, dt=10.0)[-1]
    assert not on.monitor.moving and on.monitor.detections == 0
    # the same up to the linearisation points (rls absorbs block by block)
    sd = np.sqrt(np.diag(b.covariance))
    est = np.isfinite(b.vector)  # (the components not estimated are NaN in both)
    assert np.array_equal(est, np.isfinite(a.vector))
    assert np.all(np.abs(a.vector - b.vector)[est] <= 1e-3 * sd[est])
    np.testing.assert_allclose(np.sqrt(np.diag(a.covariance)), sd, rtol=1e-3)


def test_rls_with_a_window_has_no_monitor():
    est = make_estimator("rls", _two(), window=60.0)
    assert est.monitor is None


def test_the_monitor_blocks_hold_several_revisits_of_the_slowest_radar():
    from mudeca.bias.recursive import monitor_block
    from mudeca.tracker.sensors import SensorSet, make_sensor

    sig = dict(range=20.0, azimuth=0.1, elevation=0.1)
    fast = SensorSet((make_sensor("A", sigma=sig, position=[0, 0, 0], reference=True, period=1.0),
                      make_sensor("B", sigma=sig, position=[1e4, 0, 0], period=0.2)))
    slow = SensorSet((make_sensor("A", sigma=sig, position=[0, 0, 0], reference=True, period=10.0),
                      make_sensor("B", sigma=sig, position=[1e4, 0, 0], period=12.0)))
    assert monitor_block(fast, 10.0) == 10.0
    assert monitor_block(slow, 10.0) == 60.0


@pytest.mark.slow
def test_a_constant_bias_seen_at_12_s_revolutions_is_not_read_as_moving():
    """``enroute`` (10 s and 12 s radars), constant biases, the true association: with
    10 s blocks (one look per block) the ekf's monitor fired on range on this seed and the
    estimate ended 14.5 sqrt(CRLB) off; blocks of five revisits keep it constant."""
    from mudeca.bias.protocol import AssociatedBatch
    from mudeca.bias.registry import make_estimator
    from mudeca.scenarios.evaluation.truth import relative_truth, truth_crlb, truth_labels
    from mudeca.scenarios.simulation.library import load_scenario
    from mudeca.scenarios.simulation.simulate import simulate

    sim = simulate(load_scenario("enroute"), seed=0)
    S = sim.sensors
    k = [s.reference for s in S].index(False)
    est = make_estimator("ekf", S)
    est.update(AssociatedBatch.of(sim.plot_arrays(), truth_labels(sim)))
    e = est.finalize()
    sd = np.sqrt(np.diag(truth_crlb(sim)))[STRIDE * k:STRIDE * k + 3]
    z = (e.matrix[k, :3] - relative_truth(sim).matrix[k, :3]) / sd
    assert not est.monitor.moving
    assert np.all(np.abs(z) < 3.0), z
