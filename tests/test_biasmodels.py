"""Simulated bias factors (``simulation.error_models``): each factor of the paper's eq. (1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mudeca.scenarios.simulation.error_models import (
    MODEL_KEYS,
    ConstantBias,
    DriftBias,
    LagBias,
    PeriodicBias,
    RandomWalkBias,
    ScanBias,
    SensorBias,
    bias_model_from_spec,
)

RNG = np.random.default_rng(0)
N = 7
Z = np.column_stack(
    (RNG.uniform(1e3, 5e4, N), RNG.uniform(0, 2 * np.pi, N), RNG.uniform(0, 0.5, N))
)
ZDOT = RNG.normal(size=(N, 3)) * [100.0, 0.01, 0.005]
T = np.linspace(0.0, 60.0, N)


def test_constant() -> None:
    np.testing.assert_array_equal(ConstantBias(0, 150.0).evaluate(T, Z, ZDOT), np.full(N, 150.0))
    assert not ConstantBias(1, 0.1).time_varying


def test_drift_rate_and_endpoints() -> None:
    d = DriftBias(1, start=0.01, rate=0.001, t_ref=10.0)
    np.testing.assert_allclose(d.evaluate([10.0, 20.0, 0.0], Z[:3], ZDOT[:3]), [0.01, 0.02, 0.0])
    e = DriftBias.from_endpoints(2, start=1.0, end=3.0, t_start=100.0, t_end=200.0)
    np.testing.assert_allclose(e.evaluate([100.0, 150.0, 200.0], Z[:3], ZDOT[:3]), [1.0, 2.0, 3.0])
    assert d.time_varying and not DriftBias(0, 5.0, 0.0).time_varying


def test_random_walk_is_a_pure_seeded_function() -> None:
    a = RandomWalkBias(1, sigma=1e-3, t_start=0.0, t_end=100.0, seed=5, step=2.0)
    b = RandomWalkBias(1, sigma=1e-3, t_start=0.0, t_end=100.0, seed=5, step=2.0)
    c = RandomWalkBias(1, sigma=1e-3, t_start=0.0, t_end=100.0, seed=6, step=2.0)
    t = np.array([0.0, 3.0, 51.7, 99.9, 100.0])
    z, zd = Z[:5], ZDOT[:5]
    np.testing.assert_array_equal(a.evaluate(t, z, zd), b.evaluate(t, z, zd))
    assert not np.allclose(a.evaluate(t, z, zd)[1:], c.evaluate(t, z, zd)[1:])
    # Same value whatever else is evaluated alongside (no hidden state).
    np.testing.assert_array_equal(a.evaluate(t[::-1], z, zd)[::-1], a.evaluate(t, z, zd))
    # Starts at its initial value, interpolates linearly between grid points,
    # and holds its end values outside the grid.
    assert a.evaluate(0.0, Z[:1], ZDOT[:1])[0] == 0.0
    v2, v4 = a.values[1], a.values[2]
    assert a.evaluate(3.0, Z[:1], ZDOT[:1])[0] == pytest.approx(0.5 * (v2 + v4))
    assert a.evaluate(1e6, Z[:1], ZDOT[:1])[0] == a.values[-1]
    assert a.grid[0] == 0.0 and a.grid[-1] >= 100.0


def test_random_walk_increment_statistics() -> None:
    w = RandomWalkBias(0, sigma=2.0, t_start=0.0, t_end=40000.0, seed=1, step=4.0)
    inc = np.diff(w.values)
    # Increments N(0, sigma^2 step): std 2 * sqrt(4) = 4 (20 000 samples: ~0.5 % s.e.).
    assert np.std(inc) == pytest.approx(4.0, rel=0.03)
    assert abs(np.mean(inc)) < 4 * 4.0 / math.sqrt(len(inc))


def test_periodic_hand_values() -> None:
    p = PeriodicBias(1, amplitude=0.002, period=40.0)
    np.testing.assert_allclose(
        p.evaluate([0.0, 10.0, 20.0, 40.0], Z[:4], ZDOT[:4]), [0.002, 0.0, -0.002, 0.002],
        atol=1e-15,
    )
    q = PeriodicBias(0, amplitude=10.0, period=40.0, phase=math.pi / 2)
    np.testing.assert_allclose(q.evaluate([0.0, 10.0], Z[:2], ZDOT[:2]), [0.0, -10.0], atol=1e-12)


def test_scan_harmonics_of_true_azimuth() -> None:
    s = ScanBias(1, cos=(0.01, 0.002), sin=(0.003,))
    az = np.array([0.0, np.pi / 2, np.pi, 1.0])
    z = np.column_stack((np.full(4, 1e4), az, np.zeros(4)))
    expected = [
        0.01 + 0.002,  # az = 0: a1 + a2
        0.003 - 0.002,  # az = 90 deg: b1 + a2 cos(180 deg)
        -0.01 + 0.002,  # az = 180 deg
        0.01 * math.cos(1.0) + 0.002 * math.cos(2.0) + 0.003 * math.sin(1.0),
    ]
    np.testing.assert_allclose(s.evaluate(0.0, z, ZDOT[:4]), expected, atol=1e-15)
    assert s.time_varying and not ScanBias(1).time_varying


@pytest.mark.parametrize("component", [0, 1, 2])
def test_lag_uses_the_same_component_rate(component: int) -> None:
    lag = LagBias(component, k=-0.3)
    np.testing.assert_allclose(lag.evaluate(T, Z, ZDOT), -0.3 * ZDOT[:, component])


def test_sensor_bias_sums_per_component_and_freezes_time() -> None:
    sb = SensorBias(
        (
            ConstantBias(0, 150.0),
            ConstantBias(1, 0.007),
            DriftBias(1, 0.0, 1e-4),
            LagBias(2, 0.5),
        )
    )
    out = sb.evaluate(T, Z, ZDOT)
    assert out.shape == (N, 3)
    np.testing.assert_allclose(out[:, 0], 150.0)
    np.testing.assert_allclose(out[:, 1], 0.007 + 1e-4 * T)
    np.testing.assert_allclose(out[:, 2], 0.5 * ZDOT[:, 2])
    # A scalar time freezes it over arbitrary geometry.
    frozen = sb.evaluate(30.0, Z, ZDOT)
    np.testing.assert_allclose(frozen, sb.evaluate(np.full(N, 30.0), Z, ZDOT))
    assert sb.time_varying
    assert not SensorBias((ConstantBias(0, 1.0),)).time_varying
    np.testing.assert_array_equal(SensorBias().evaluate(T, Z, ZDOT), np.zeros((N, 3)))


# --- construction from scenario-file tables ----------------------------------

SPAN = {"t_start": 100.0, "t_end": 160.0}


def test_spec_units_degrees_for_angles_metres_for_range() -> None:
    az = bias_model_from_spec({"type": "constant", "component": "azimuth", "value": 0.4}, **SPAN)
    rg = bias_model_from_spec({"type": "constant", "component": "range", "value": 0.4}, **SPAN)
    assert az.evaluate(0.0, Z[:1], ZDOT[:1])[0] == pytest.approx(math.radians(0.4))
    assert rg.evaluate(0.0, Z[:1], ZDOT[:1])[0] == pytest.approx(0.4)


def test_spec_drift_start_end_spans_the_run() -> None:
    d = bias_model_from_spec(
        {"type": "drift", "component": "azimuth", "start": 0.5, "end": 1.0}, **SPAN
    )
    got = d.evaluate([100.0, 130.0, 160.0], Z[:3], ZDOT[:3])
    np.testing.assert_allclose(got, np.radians([0.5, 0.75, 1.0]))
    r = bias_model_from_spec(
        {"type": "drift", "component": "range", "start": 10.0, "rate": 2.0}, **SPAN
    )
    np.testing.assert_allclose(r.evaluate([100.0, 110.0], Z[:2], ZDOT[:2]), [10.0, 30.0])


def test_spec_periodic_phase_in_degrees_and_scan_lag() -> None:
    p = bias_model_from_spec(
        {"type": "periodic", "component": "elevation", "amplitude": 0.1, "period": 20.0,
         "phase": 90.0},
        **SPAN,
    )
    assert p.evaluate(5.0, Z[:1], ZDOT[:1])[0] == pytest.approx(-math.radians(0.1))
    s = bias_model_from_spec({"type": "scan", "component": "azimuth", "cos": [0.2]}, **SPAN)
    z = np.array([[1e4, 0.0, 0.0]])
    assert s.evaluate(0.0, z, ZDOT[:1])[0] == pytest.approx(math.radians(0.2))
    lag = bias_model_from_spec({"type": "lag", "component": "azimuth", "k": 0.2}, **SPAN)
    assert lag.evaluate(0.0, Z[:1], ZDOT[:1])[0] == pytest.approx(0.2 * ZDOT[0, 1])


def test_spec_random_walk_seed_rules() -> None:
    spec = {"type": "random_walk", "component": "range", "sigma": 1.0}
    a = bias_model_from_spec(spec, **SPAN, seed=[1, 2])
    b = bias_model_from_spec(spec, **SPAN, seed=[1, 3])
    own = {**spec, "seed": 9}
    c = bias_model_from_spec(own, **SPAN, seed=[1, 2])
    d = bias_model_from_spec(own, **SPAN, seed=[1, 3])
    assert not np.array_equal(a.values, b.values)
    np.testing.assert_array_equal(c.values, d.values)  # its own seed wins


@pytest.mark.parametrize(
    ("spec", "fragment"),
    [
        ({"component": "range", "value": 1.0}, "missing key 'type'"),
        ({"type": "wobble", "component": "range"}, "type must be one of"),
        ({"type": "constant", "component": "range", "value": 1.0, "vlaue": 2}, "'vlaue'"),
        ({"type": "constant", "component": "range"}, "missing key 'value'"),
        ({"type": "constant", "value": 1.0}, "missing key 'component'"),
        ({"type": "constant", "component": "doppler", "value": 1.0}, "component must be one of"),
        ({"type": "constant", "component": "range", "value": "1"}, "value must be a number"),
        ({"type": "drift", "component": "range", "start": 0.0}, "'end' or 'rate'"),
        ({"type": "drift", "component": "range", "start": 0, "end": 1, "rate": 1}, "'end' or"),
        ({"type": "periodic", "component": "range", "amplitude": 1, "period": 0},
         "period must be > 0"),
        ({"type": "random_walk", "component": "range", "sigma": -1.0}, "sigma must be >= 0"),
        ({"type": "scan", "component": "range", "cos": 1.0}, "cos must be an array of numbers"),
        ({"type": "random_walk", "component": "range", "sigma": 1.0, "step": 1e-6},
         "step: 1e-06 s gives more than"),
    ],
)
def test_spec_errors_name_the_key(spec: dict, fragment: str) -> None:
    with pytest.raises(ValueError) as info:
        bias_model_from_spec(spec, **SPAN)
    msg = str(info.value)
    assert fragment in msg and "\n" not in msg


def test_model_keys_cover_every_type() -> None:
    assert set(MODEL_KEYS) == {"constant", "drift", "random_walk", "periodic", "scan", "lag",
                               "range_gain", "clock"}
