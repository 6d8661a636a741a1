"""The simulator (``simulation.simulate``) and its trajectories (``simulation.trajectories``).

Truth used here: the applied biases and noise recovered statistically from
the plots, the report-time grid, the trajectories' own geometry (constant
speed in a turn, a closed circle after 360 deg, finite differences), and the
contract's 2-D placement (``mudeca.tracker.plots.plot_geometry``) reproducing the
true positions from the ``altitude`` column.
"""

from __future__ import annotations

import dataclasses
import math
import time
import tomllib
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from mudeca.scenarios.evaluation.truth import truth_labels
from mudeca.scenarios.simulation.library import list_scenarios, load_scenario
from mudeca.scenarios.simulation.rotation import CROSSING_TOLERANCE
from mudeca.scenarios.simulation.scenario import Scenario, parse_scenario, scenario_from_string
from mudeca.scenarios.simulation.simulate import PLOT_COLUMNS, SimulationResult, simulate
from mudeca.scenarios.simulation.trajectories import Leg, Trajectory, random_crossing_targets
from mudeca.tracker.measurement import cart_to_polar, wrap_angle
from mudeca.tracker.plots import plot_geometry
from tests.synthetic import load_builtin

BUILTINS = [name for name, _ in list_scenarios()]


@cache
def run(name: str, seed: int | None = None) -> SimulationResult:
    return simulate(load_builtin(name), seed=seed)


def residuals(res: SimulationResult) -> np.ndarray:
    """Measured minus true polar, angles wrapped (radians)."""
    z = res.plot_arrays().z
    d = z - res.z_true
    d[:, 1:] = wrap_angle(d[:, 1:])
    return d


# --- built-in scenarios --------------------------------------------------------


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_bias_and_noise_are_as_applied(name: str) -> None:
    res = run(name)
    d = residuals(res)
    for k, sensor in enumerate(res.sensors):
        m = (res.sensor_index == k) & ~res.clutter  # clutter has no true position
        n = int(m.sum())
        assert n > 500
        if sensor.is_adsb:  # no polar measurement: tests/test_simulate_adsb.py
            continue
        for c in range(sensor.n_components):
            sigma = sensor.sigma[c]
            se = sigma / math.sqrt(n)
            emp = d[m, c].mean()
            applied = res.bias_true[m, c].mean()
            assert abs(emp - applied) < 4 * se, (sensor.id, c, emp, applied, se)
            noise_std = np.std(d[m, c] - res.bias_true[m, c])
            assert noise_std == pytest.approx(sigma, rel=0.10), (sensor.id, c)
        if not sensor.is_3d:
            assert np.all(res.bias_true[m, 2] == 0.0)


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_table_follows_the_contract(name: str) -> None:
    res = run(name)
    p = res.plots
    adsb_cols = ["lat", "lon", "alt", "nacp", "address"]
    if res.sensors.is_adsb.any():  # ADS-B rows: tests/test_simulate_adsb.py
        assert list(p.columns) == [*PLOT_COLUMNS[:6], *adsb_cols, *PLOT_COLUMNS[6:]]
    else:
        assert list(p.columns) == list(PLOT_COLUMNS)
    assert len(p) <= 50_000
    assert np.all(np.diff(p["time"].to_numpy()) >= 0.0)
    np.testing.assert_array_equal(p["plot_id"].to_numpy(), np.arange(len(p)))
    radar = ~res.sensors.is_adsb[res.sensor_index]
    seen_all = set(p["sensor"])
    p, res = p[radar], _rows(res, radar)
    az = p["azimuth"].to_numpy()
    assert np.all((az >= 0.0) & (az < 360.0))
    assert np.all(p["range"] > 0.0)
    is3 = res.sensors.is_3d[res.sensor_index]
    target = ~res.clutter  # a 2-D radar's clutter has no altitude (a PSR has no Mode C)
    assert np.all(np.isfinite(p["elevation"][is3])) and np.all(np.isnan(p["altitude"][is3]))
    assert np.all(np.isnan(p["elevation"][~is3]))
    assert np.all(np.isfinite(p["altitude"][~is3 & target]))
    assert np.all(np.isnan(p["altitude"][~is3 & ~target]))
    assert seen_all == set(res.sensors.ids)
    np.testing.assert_array_equal(res.clutter, p["truth_id"].isna().to_numpy())
    seen, targets = set(p["truth_id"][target]), {t.id for t in res.scenario.targets}
    # real traffic (opensky) includes aircraft that never come within range of the radars
    assert seen <= targets if name == "opensky" else seen == targets
    for arr in (res.bias_true, res.z_true, res.z_rate):
        assert arr.shape == (len(p), 3)
    assert len(res.bias_models) == len(res.sensors) == len(res.time_varying)


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_is_fast(name: str) -> None:
    sc = load_builtin(name)
    best = min(_timed(sc) for _ in range(3))
    assert best < (0.5 if name == "two_site" else 1.0)


def _rows(res: SimulationResult, keep: np.ndarray) -> SimulationResult:
    """``res`` with only the rows ``keep`` (for the radar-row checks)."""
    from dataclasses import replace

    return replace(res, sensor_index=res.sensor_index[keep], clutter=res.clutter[keep],
                   bias_true=res.bias_true[keep], z_true=res.z_true[keep],
                   z_rate=res.z_rate[keep])


def _timed(sc: Scenario) -> float:
    t = time.perf_counter()
    simulate(sc)
    return time.perf_counter() - t


def test_truth_columns_and_two_d_altitude_reproduce_the_geometry() -> None:
    """The contract's placement of the noise-free plots lands on the truth,
    also for 2-D radars through the ``altitude`` column."""
    for name in ("atc", "shipborne"):
        res = run(name)
        z = res.z_true.copy()
        z[~res.sensors.is_3d[res.sensor_index], 2] = np.nan
        q = plot_geometry(res.plot_arrays(), res.sensors, z=z).q
        truth = res.plots[["truth_x", "truth_y", "truth_z"]].to_numpy()
        np.testing.assert_allclose(q, truth, atol=1e-4)


def test_z_rate_is_the_derivative_of_z_true() -> None:
    res = run("shipborne")
    sc = res.scenario
    h = 1e-4
    for k, sensor in enumerate(sc.sensors):
        for trj in sc.targets:
            m = (res.sensor_index == k) & (res.plots["truth_id"].to_numpy() == trj.id)
            t = res.plots["time"].to_numpy()[m][:50]
            zp = cart_to_polar(sensor.to_sensor(trj.position(t + h)))
            zm = cart_to_polar(sensor.to_sensor(trj.position(t - h)))
            fd = (zp - zm) / (2 * h)
            fd[:, 1] = wrap_angle(zp[:, 1] - zm[:, 1]) / (2 * h)
            np.testing.assert_allclose(res.z_rate[m][:50], fd, rtol=1e-5, atol=1e-9)


def test_asynchronous_periods_and_phases_are_honoured() -> None:
    for name in ("atc", "shipborne", "short_baseline"):
        res = run(name)
        sc = res.scenario
        for k, (sensor, sim) in enumerate(zip(sc.sensors, sc.simulation, strict=True)):
            t = res.plots["time"].to_numpy()[res.sensor_index == k]
            n = (t - sc.t0 - sim.phase) / sensor.period
            np.testing.assert_allclose(n, np.round(n), atol=1e-6)
            assert t.min() >= sc.t0 + sim.phase - 1e-9 and t.max() <= sc.t_end + 1e-9
    atc = run("atc")
    ssr = atc.plots[atc.plots["sensor"] == "SSR"]["time"].to_numpy()
    np.testing.assert_allclose(np.mod(ssr, 1.0), 0.3, atol=1e-9)


def test_two_site_is_synchronous_and_fully_seen() -> None:
    res = run("two_site")
    p = res.plots
    keys = {s: set(zip(g["time"], g["truth_id"], strict=True)) for s, g in p.groupby("sensor")}
    assert keys["R1"] == keys["R2"]
    assert len(keys["R1"]) == 301 * len(res.scenario.targets)
    ref = res.sensors.reference_index
    assert np.all(res.bias_true[res.sensor_index == ref] == 0.0)
    assert not res.time_varying.any()


def test_reproducible_for_a_seed_and_different_otherwise() -> None:
    sc = load_scenario("shipborne")
    a, b = simulate(sc, seed=7), simulate(sc, seed=7)
    pd.testing.assert_frame_equal(a.plots, b.plots)
    np.testing.assert_array_equal(a.bias_true, b.bias_true)
    c = simulate(sc, seed=8)
    assert len(c.plots) != len(a.plots) or not np.allclose(c.plots["range"], a.plots["range"])
    pd.testing.assert_frame_equal(simulate(sc).plots, simulate(sc, seed=sc.seed).plots)
    assert c.seed == 8


# --- custom scenarios: time-varying biases, pd, range limits ------------------

CUSTOM = """
[scenario]
name = "custom"
description = "test"
duration = 200.0
seed = 5
t0 = 1000.0

[[sensor]]
id = "A"
position = [0.0, 0.0, 0.0]
sigma = {{ range = 10.0, azimuth = 0.1, elevation = 0.1 }}
reference = true
period = 1.0
pd = {pd}
max_range = {max_range}
min_range = {min_range}

[[sensor]]
id = "B"
position = [2000.0, 0.0, 0.0]
orientation = [3.0, 1.0, 0.5]
sigma = {{ range = 5.0, azimuth = 0.05, elevation = 0.05 }}
period = 0.5
phase = 0.2
bias = {{ range = 50.0 }}
[[sensor.bias_model]]
type = "drift"
component = "azimuth"
start = 0.5
end = 1.0
[[sensor.bias_model]]
type = "lag"
component = "azimuth"
k = 0.8
[[sensor.bias_model]]
type = "scan"
component = "elevation"
cos = [0.1]
sin = [0.0, 0.05]
[[sensor.bias_model]]
type = "random_walk"
component = "range"
sigma = 2.0
step = 5.0
[[sensor.bias_model]]
type = "periodic"
component = "elevation"
amplitude = 0.05
period = 60.0

[targets]
count = 20
radius = 30000.0
altitude = [2000.0, 9000.0]
speed = [150.0, 300.0]
"""


def custom(pd: float = 1.0, max_range: float = 1e9, min_range: float = 0.0) -> Scenario:
    return scenario_from_string(
        CUSTOM.format(pd=pd, max_range=max_range, min_range=min_range), "custom.toml"
    )


def test_time_varying_biases_are_applied_per_plot() -> None:
    res = simulate(custom())
    m = res.sensor_index == 1
    assert res.time_varying.tolist() == [False, True]
    t = res.plots["time"].to_numpy()[m]
    expected = res.bias_models[1].evaluate(t, res.z_true[m], res.z_rate[m])
    np.testing.assert_array_equal(res.bias_true[m], expected)
    # The drift goes 0.5 -> 1.0 deg over the run, the lag adds 0.8 da/dt.
    drift = np.radians(0.5 + 0.5 * (t - 1000.0) / 200.0)
    np.testing.assert_allclose(
        res.bias_true[m, 1], drift + 0.8 * res.z_rate[m, 1], rtol=1e-12, atol=1e-15
    )
    d = residuals(res)
    noise = d[m] - res.bias_true[m]
    np.testing.assert_allclose(np.std(noise, axis=0), res.sensors["B"].sigma, rtol=0.1)
    assert np.all(np.abs(noise.mean(axis=0)) < 4 * res.sensors["B"].sigma / math.sqrt(m.sum()))
    # Random-walk bias changes with the run seed.
    other = simulate(custom(), seed=6)
    assert not np.allclose(
        other.bias_models[1].evaluate(t[:5], res.z_true[m][:5], res.z_rate[m][:5]),
        expected[:5],
    )


def test_targets_do_not_change_with_the_run_seed() -> None:
    a, b = simulate(custom(), seed=1), simulate(custom(), seed=2)
    for ta, tb in zip(a.scenario.targets, b.scenario.targets, strict=True):
        np.testing.assert_array_equal(ta.start, tb.start)


def test_detection_probability_is_honoured() -> None:
    sc = custom(pd=0.6)
    res = simulate(sc)
    n_reports = 201 * len(sc.targets)
    n_a = int((res.sensor_index == 0).sum())
    # Binomial(n_reports, 0.6): 4 standard deviations.
    assert abs(n_a - 0.6 * n_reports) < 4 * math.sqrt(n_reports * 0.6 * 0.4)
    n_b = int((res.sensor_index == 1).sum())
    assert n_b == 400 * len(sc.targets)  # pd = 1 for B: every report, 0.2 .. 199.7 s


def test_range_window_is_honoured() -> None:
    full = simulate(custom())
    limited = simulate(custom(max_range=40000.0, min_range=15000.0))
    for res in (full, limited):
        assert res.plots["truth_id"].nunique() == 20
    r_full = full.z_true[full.sensor_index == 0, 0]
    r_lim = limited.z_true[limited.sensor_index == 0, 0]
    assert r_full.max() > 40000.0 and r_full.min() < 15000.0  # the window does cut
    assert r_lim.max() <= 40000.0 and r_lim.min() >= 15000.0
    assert np.sum((r_full >= 15000.0) & (r_full <= 40000.0)) == len(r_lim)


# --- trajectories --------------------------------------------------------------


def _heading(v: np.ndarray) -> np.ndarray:
    return np.arctan2(v[..., 0], v[..., 1])


def test_coordinated_turn_keeps_speed_and_turns_by_rate_times_time() -> None:
    w = math.radians(3.0)
    trj = Trajectory("T", [1000.0, 2000.0, 500.0], [0.0, 250.0, 0.0], (Leg(120.0, w),))
    t = np.linspace(0.0, 120.0, 241)
    p, v = trj.state(t)
    np.testing.assert_allclose(np.hypot(v[:, 0], v[:, 1]), 250.0, rtol=1e-12)
    np.testing.assert_allclose(wrap_angle(_heading(v) - w * t), 0.0, atol=1e-12)
    # Radius s / w about a fixed centre; a full 360 deg returns to the start.
    centre = np.array([1000.0 + 250.0 / w, 2000.0])
    np.testing.assert_allclose(np.hypot(*(p[:, :2] - centre).T), 250.0 / w, rtol=1e-10)
    np.testing.assert_allclose(p[-1], p[0], atol=1e-6)
    np.testing.assert_allclose(p[:, 2], 500.0)


def test_positions_continuous_across_legs_and_velocity_is_the_derivative() -> None:
    trj = Trajectory(
        "T",
        [0.0, 0.0, 1000.0],
        [200.0, 100.0, 5.0],
        (
            Leg(30.0),
            Leg(40.0, math.radians(-2.0), 20.0),
            Leg(25.0, math.radians(4.0)),
            Leg(10.0, 0.0, -30.0),
        ),
        t_start=10.0,
    )
    for tb in (40.0, 80.0, 105.0, 115.0):
        before, after = trj.position([tb - 1e-9])[0], trj.position([tb + 1e-9])[0]
        np.testing.assert_allclose(before, after, atol=1e-5)
    t = np.linspace(11.0, 140.0, 517)
    h = 1e-4
    t = t[np.min(np.abs(t[:, None] - [40.0, 80.0, 105.0, 115.0]), axis=1) > 2 * h]  # kinks
    _, v = trj.state(t)
    fd = (trj.position(t + h) - trj.position(t - h)) / (2 * h)
    np.testing.assert_allclose(v, fd, rtol=1e-6, atol=1e-5)
    # Climb rates: 5 m/s initially, 20 m/s on leg 2, kept on leg 3, -30 m/s on leg 4.
    z = trj.position([10.0, 40.0, 80.0, 105.0, 115.0, 125.0])[:, 2]
    np.testing.assert_allclose(np.diff(z), [150.0, 800.0, 500.0, -300.0, -300.0])


def test_random_crossing_targets_cross_the_region() -> None:
    rng = np.random.default_rng(3)
    trjs = random_crossing_targets(
        40, rng, radius=5000.0, center=(10000.0, -3000.0), cross_time=(50.0, 150.0), t0=0.0
    )
    assert len({t.id for t in trjs}) == 40
    t = np.linspace(0.0, 200.0, 4001)
    for trj in trjs:
        p = trj.position(t)
        dist = np.hypot(p[:, 0] - 10000.0, p[:, 1] + 3000.0)
        assert dist.min() <= 5000.0 + 1.0
        assert 1000.0 <= p[np.argmin(dist), 2] <= 10000.0
        assert 150.0 <= trj.speed <= 300.0
    again = random_crossing_targets(
        40, np.random.default_rng(3), radius=5000.0, center=(10000.0, -3000.0),
        cross_time=(50.0, 150.0),
    )
    np.testing.assert_array_equal(again[7].start, trjs[7].start)


# --- rotating antennas and clutter ---------------------------------------------------

ROTATING = Path(__file__).parent / "scenarios" / "rotating.toml"


def rotating(**sensor_keys: object) -> Scenario:
    """The tests' rotating scenario, with ``sensor_keys`` set on every sensor."""
    doc = tomllib.loads(ROTATING.read_text(encoding="utf-8"))
    for tbl in doc["sensor"]:
        tbl.update(sensor_keys)
    return parse_scenario(doc, "rotating.toml")


def scan_start(t: np.ndarray, sc: Scenario, k: int) -> np.ndarray:
    """Start of the revolution each time falls in: t0 + phase + n period."""
    p, phase = sc.sensors[k].period, sc.simulation[k].phase
    return sc.t0 + phase + np.floor((t - sc.t0 - phase) / p) * p


def true_azimuth_deg(sensor, q: np.ndarray) -> np.ndarray:
    """Sensor-frame azimuth clockwise from north, from the rotation matrix (CONTRACT section 1)."""
    u = (q - sensor.position) @ sensor.rotation
    return np.mod(np.degrees(np.arctan2(u[:, 0], u[:, 1])), 360.0)


def test_rotating_plot_time_is_when_the_beam_crosses_the_target() -> None:
    """(time - scan start) * 360 / period is the target's true azimuth at that time, and the
    plot's truth is the trajectory's position at its stamped time."""
    res = simulate(rotating())
    sc, p = res.scenario, res.plots
    by_id = {t.id: t for t in sc.targets}
    for k, sensor in enumerate(sc.sensors):
        m = (res.sensor_index == k) & ~res.clutter
        t = p["time"].to_numpy()[m]
        beam = (t - scan_start(t, sc, k)) * 360.0 / sensor.period
        q = p[["truth_x", "truth_y", "truth_z"]].to_numpy()[m]
        d = np.degrees(wrap_angle(np.radians(beam - true_azimuth_deg(sensor, q))))
        assert np.abs(d).max() <= math.degrees(CROSSING_TOLERANCE), sensor.id  # 5.7e-8 deg
        for tid in ("NORTH", "CLOSE", "R3"):
            mt = p["truth_id"].to_numpy()[m] == tid
            np.testing.assert_allclose(q[mt], by_id[tid].position(t[mt]), atol=1e-6)
        # measured azimuth: the true one plus bias and noise
        e = np.degrees(wrap_angle(np.radians(p["azimuth"].to_numpy()[m] - beam)))
        bias = math.degrees(res.bias_true[m, 1][0])
        assert abs(e.mean() - bias) < 4 * math.degrees(sensor.sigma[1]) / math.sqrt(m.sum())


def _crossings_brute_force(trj, sensor, sc: Scenario, k: int) -> np.ndarray:
    """Beam crossings found on a fine grid: the beam's continuous angle minus the target's
    unwrapped azimuth passes a multiple of 360 deg (independent of the simulator's solver)."""
    period, phase = sensor.period, sc.simulation[k].phase
    s0 = sc.t0 + phase
    t = np.arange(s0, sc.t_end + period, period / 4000.0)
    az = np.unwrap(np.radians(true_azimuth_deg(sensor, trj.position(t))))
    d = (2 * np.pi * (t - s0) / period - az) / (2 * np.pi)
    assert np.all(np.diff(d) > 0)  # the beam outruns the target's azimuth
    j = np.flatnonzero(np.floor(d[1:]) > np.floor(d[:-1]))
    n = np.floor(d[j + 1])
    return t[j] + (n - d[j]) / (d[j + 1] - d[j]) * (t[j + 1] - t[j])


def test_rotating_sensor_reports_every_beam_crossing_once() -> None:
    """With pd = 1, a target's plots are exactly the crossings found by brute force
    (in the run and the range window), also for targets that pass the radar's north."""
    res = simulate(rotating(pd=1.0, clutter=0.0))
    sc, p = res.scenario, res.plots
    assert not res.clutter.any()
    twice = 0
    for k, sensor in enumerate(sc.sensors):
        sim = sc.simulation[k]
        for trj in sc.targets:
            tc = _crossings_brute_force(trj, sensor, sc, k)
            r = np.linalg.norm(sensor.to_sensor(trj.position(tc)), axis=1)
            tc = tc[(tc >= sc.t0) & (tc <= sc.t_end) & (r >= sim.min_range)
                    & (r <= sim.max_range)]
            m = (res.sensor_index == k) & (p["truth_id"].to_numpy() == trj.id)
            t = p["time"].to_numpy()[m]
            assert t.size == tc.size, (sensor.id, trj.id)
            np.testing.assert_allclose(t, tc, atol=1e-5)
            twice += int(np.sum(np.diff(scan_start(t, sc, k)) == 0))
    assert twice > 0  # some target crossed north and was seen twice in one revolution


def test_rotating_crossings_at_unix_epoch_times() -> None:
    """Times near 1.6e9 s resolve to 2.4e-7 s only: the same scenario shifted there reports
    the same crossings (none dropped by the solver's tolerance), to that resolution."""
    a = simulate(rotating(pd=1.0, clutter=0.0))
    doc = tomllib.loads(ROTATING.read_text(encoding="utf-8"))
    doc["scenario"]["t0"] = 1626098400.0
    for tbl in doc["sensor"]:
        tbl.update(pd=1.0, clutter=0.0)
    b = simulate(parse_scenario(doc, "epoch.toml"))
    assert len(b.plots) == len(a.plots)
    np.testing.assert_allclose(b.plots["time"] - 1626098400.0, a.plots["time"] - 100.0,
                               atol=1e-6)


def test_rotating_detection_probability_is_honoured() -> None:
    full = simulate(rotating(pd=1.0))
    res = simulate(rotating())
    for k, sim in enumerate(res.scenario.simulation):
        n = int(((full.sensor_index == k) & ~full.clutter).sum())
        got = int(((res.sensor_index == k) & ~res.clutter).sum())
        assert sim.pd < 1.0
        # Binomial(n, pd): 4 standard deviations
        assert abs(got - sim.pd * n) < 4 * math.sqrt(n * sim.pd * (1 - sim.pd)), k


def test_clutter_does_not_change_the_target_plots() -> None:
    """Clutter has its own random stream: the target plots are those of the run without it."""
    a, b = simulate(rotating()), simulate(rotating(clutter=0.0))
    target = a.plots[~a.clutter].drop(columns="plot_id").reset_index(drop=True)
    pd.testing.assert_frame_equal(target, b.plots.drop(columns="plot_id"))


def test_clutter_plots_carry_no_truth() -> None:
    res = simulate(rotating())
    p, c = res.plots, res.clutter
    assert 3000 < c.sum() < 4000
    np.testing.assert_array_equal(c, p["truth_id"].isna().to_numpy())
    assert p["mode_s"][c].isna().all() and p["mode_s"][~c].notna().all()
    assert np.all(np.isnan(p.loc[c, ["truth_x", "truth_y", "truth_z"]].to_numpy()))
    assert np.all(truth_labels(res)[c] == -1) and np.all(truth_labels(res)[~c] >= 0)
    assert np.all(res.bias_true[c] == 0.0) and np.all(res.z_rate[c] == 0.0)
    is3 = res.sensors.is_3d[res.sensor_index]
    # a 2-D radar's clutter has neither elevation nor altitude (a PSR has no Mode C)
    assert p.loc[c & ~is3, ["elevation", "altitude"]].isna().all().all()
    assert p.loc[~c & ~is3, "altitude"].notna().all()
    assert p.loc[c & is3, "elevation"].between(1.0, 15.0).all()  # ENR's clutter_elevation
    assert np.all(np.diff(p["time"].to_numpy()) >= 0)
    np.testing.assert_array_equal(p["plot_id"].to_numpy(), np.arange(len(p)))
    # rotating: each clutter plot is stamped when the beam points at its azimuth
    for k, sensor in enumerate(res.sensors):
        m = c & (res.sensor_index == k)
        t = p["time"].to_numpy()[m]
        beam = (t - scan_start(t, res.scenario, k)) * 360.0 / sensor.period
        np.testing.assert_allclose(beam, p["azimuth"].to_numpy()[m], atol=1e-6)


CLUTTER_ONLY = """
[scenario]
name = "clutter"
description = "test"
duration = {duration}
seed = 9
t0 = 50.0

[[sensor]]
id = "A"
position = [0.0, 0.0, 0.0]
sigma = {{ range = 10.0, azimuth = 0.1, elevation = 0.1 }}
reference = true
period = {period}
phase = 0.7
rotating = {rotating}
min_range = 2000.0
max_range = 60000.0
clutter = {clutter}

[[target]]
start = [1000000.0, 0.0, 1000.0]
velocity = [0.0, 0.0, 0.0]
"""


def clutter_run(rotating: bool, clutter: float = 30.0, period: float = 4.0,
                revolutions: int = 1500) -> tuple[SimulationResult, np.ndarray]:
    """A sensor that sees only clutter; returns the run and each plot's revolution index."""
    sc = scenario_from_string(CLUTTER_ONLY.format(
        duration=period * revolutions, period=period, rotating=str(rotating).lower(),
        clutter=clutter), "clutter.toml")
    res = simulate(sc)
    assert res.clutter.all()
    t = res.plots["time"].to_numpy()
    return res, np.floor((t - sc.t0 - 0.7) / period + 1e-9).astype(int)


@pytest.mark.parametrize("rotating", [True, False])
def test_clutter_count_per_revolution_is_poisson(rotating: bool) -> None:
    res, rev = clutter_run(rotating)
    n_rev = 1499  # complete revolutions (the run ends 0.7 s into the last one)
    counts = np.bincount(rev, minlength=n_rev)[:n_rev]
    mean, var = counts.mean(), counts.var(ddof=1)
    # Poisson(30): sd of the mean sqrt(30 / n); of the sample variance sqrt((mu + 2 mu^2) / n)
    assert abs(mean - 30.0) < 4 * math.sqrt(30.0 / n_rev)
    assert abs(var - 30.0) < 4 * math.sqrt((30.0 + 2 * 30.0**2) / n_rev)
    if not rotating:  # stamped at the report times
        t = res.plots["time"].to_numpy()
        np.testing.assert_allclose(t, 50.7 + 4.0 * rev, atol=1e-9)


def test_clutter_is_uniform_in_azimuth_range_and_elevation() -> None:
    res, _ = clutter_run(True)
    p = res.plots
    for col, lo, hi in (("azimuth", 0.0, 360.0), ("range", 2000.0, 60000.0),
                        ("elevation", 0.5, 20.0)):
        x = p[col].to_numpy()
        assert x.min() >= lo and x.max() < hi
        observed = np.histogram(x, bins=36, range=(lo, hi))[0]
        # chi-square against the uniform, 35 degrees of freedom (fixed seed)
        assert stats.chisquare(observed).pvalue > 1e-3, col


def test_clutter_in_the_sensor_s_reporting_window_only() -> None:
    doc = tomllib.loads(CLUTTER_ONLY.format(duration=400.0, period=4.0, rotating="true",
                                            clutter=20.0))
    doc["sensor"][0].update(start_time=100.0, stop_time=300.0)
    t = simulate(parse_scenario(doc, "w.toml")).plots["time"].to_numpy()
    assert t.min() >= 100.0 and t.max() <= 300.0 and t.size > 900


# --- the built-ins with rotating radars ------------------------------------------------

ROTATING_BUILTINS = ("terminal", "enroute", "opensky", "network")


def shortened(name: str, duration: float) -> Scenario:
    """A built-in cut to its first ``duration`` seconds (the tests stay fast)."""
    return dataclasses.replace(load_builtin(name), duration=duration)


@pytest.mark.parametrize("name", ROTATING_BUILTINS)
def test_rotating_builtins_stamp_plots_over_the_revolution_and_add_clutter(name: str) -> None:
    """Every radar rotates: its target plots' times fall all over the revolution (at the
    beam's crossing of each target, not at one report time), its clutter plots carry no
    truth, and the clutter comes at the file's rate per revolution."""
    sc = shortened(name, 240.0)
    res = simulate(sc)
    p = res.plots
    t = p["time"].to_numpy()
    assert t.max() <= sc.t_end and np.all(np.diff(t) >= 0.0)
    for k, (sensor, sim) in enumerate(zip(sc.sensors, sc.simulation, strict=True)):
        assert sim.rotating and 4.0 <= sensor.period <= 12.0, sensor.id
        m = (res.sensor_index == k) & ~res.clutter
        phase = np.mod(t[m] - sc.t0 - sim.phase, sensor.period) / sensor.period
        assert np.unique(np.round(t[m], 6)).size > 0.9 * m.sum(), sensor.id  # no shared times
        # stamped when the beam points at the plot: its time in the revolution is its
        # azimuth (measured: off by the bias and the noise), and the plots fill the turn
        beam = np.degrees(wrap_angle(np.radians(phase * 360.0 - p["azimuth"].to_numpy()[m])))
        assert np.abs(beam).max() < 2.0, sensor.id
        assert np.sum(np.histogram(phase, bins=10, range=(0.0, 1.0))[0] > 0) >= 5, sensor.id
        c = res.clutter & (res.sensor_index == k)
        assert sim.clutter > 0.0, sensor.id
        n_rev = sc.duration / sensor.period
        expected = sim.clutter * n_rev
        assert abs(c.sum() - expected) < 4 * math.sqrt(expected) + sim.clutter, sensor.id
    c = res.clutter
    assert p["truth_id"][c].isna().all() and p["truth_id"][~c].notna().all()
    assert np.all(truth_labels(res)[c] == -1)


def test_terminal_is_a_co_located_psr_and_ssr() -> None:
    sc = load_builtin("terminal")
    psr, ssr = sc.sensors[sc.sensors.index("PSR")], sc.sensors[sc.sensors.index("SSR")]
    assert np.linalg.norm(psr.position - ssr.position) < 20.0
    assert not psr.is_3d and not ssr.is_3d and ssr.reference
    sims = dict(zip(sc.sensors.ids, sc.simulation, strict=True))
    assert 4.0 <= psr.period <= 5.0 and 4.0 <= ssr.period <= 5.0
    assert sims["PSR"].clutter >= 20.0 and sims["SSR"].clutter <= 5.0
    assert sims["PSR"].pd == pytest.approx(0.85) and sims["SSR"].pd == pytest.approx(0.97)
    assert len(sc.targets) >= 20 and sc.duration >= 900.0
    # every aircraft stays within the PSR's coverage while it flies
    t = np.arange(sc.t0, sc.t_end, 5.0)
    for trj in sc.targets:
        q = trj.position(t[trj.active(t)])
        r = np.linalg.norm(psr.to_sensor(q), axis=1)
        assert r.max() <= sims["PSR"].max_range, trj.id
    assert any(leg.turn_rate != 0.0 for trj in sc.targets for leg in trj.legs)


def test_enroute_radars_are_far_apart_and_share_the_traffic() -> None:
    sc = load_builtin("enroute")
    a, b = sc.sensors
    assert a.is_3d and b.is_3d and {a.period, b.period} == {10.0, 12.0}
    assert np.linalg.norm(a.position - b.position) > 100e3
    assert sc.duration >= 1800.0
    assert all(s.clutter > 0.0 for s in sc.simulation)
    t = np.arange(sc.t0, sc.t_end, 10.0)
    common = 0
    for trj in sc.targets:
        q = trj.position(t)
        seen = [np.linalg.norm(s.to_sensor(q), axis=1) <= m.max_range
                for s, m in zip(sc.sensors, sc.simulation, strict=True)]
        common += bool(np.any(seen[0] & seen[1]))
    assert common >= 20
    assert any(abs(leg.turn_rate) == pytest.approx(math.radians(3.0))
               for trj in sc.targets for leg in trj.legs)
