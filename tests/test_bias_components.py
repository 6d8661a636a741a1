"""Range gain and clock offset (CONTRACT.md section 6, "More bias components").

The plots here are built without the simulator, from the contract's definitions
(``r_meas = r (1 + g 1e-6) + range``; a plot stamped ``t`` shows the target where it
was at ``t - time``), so they are independent truth for the model, the solve and the
estimators.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mudeca.bias.compensation import compensate
from mudeca.bias.crlb import crlb
from mudeca.bias.labelled import estimate_labelled
from mudeca.bias.model import member_jacobian
from mudeca.bias.relative import RankDeficientWarning, history_frame
from mudeca.bias.solve import solve_relative_bias
from mudeca.bias.velocity import label_velocity
from mudeca.scenarios.io.errors import InputError
from mudeca.scenarios.io.sensors import sensors_from_dict
from mudeca.tracker.measurement import cart_to_polar, wrap_angle
from mudeca.tracker.plots import PlotArrays, sensor_geometry
from mudeca.tracker.sensors import STRIDE, SensorSet, make_sensor

ALL = ["range", "azimuth", "elevation", "range_gain", "time"]
MU_B = np.array([60.0, np.radians(0.08), np.radians(-0.05), 150.0, 0.4])  # m, rad, rad, ppm, s


def _pair(estimate=ALL):
    a = make_sensor("A", sigma=dict(range=15.0, azimuth=0.08, elevation=0.08),
                    position=[0, 0, 20], reference=True, period=4.0)
    b = make_sensor("B", sigma=dict(range=20.0, azimuth=0.1, elevation=0.1),
                    position=[40e3, 10e3, 30], orientation=[15.0, 0.5, -0.5], period=4.0,
                    estimate=estimate)
    return SensorSet((a, b))


def _targets(n, seed=4, airway=False):
    rng = np.random.default_rng(seed)
    p0 = rng.uniform([-40e3, 10e3, 3e3], [80e3, 110e3, 11e3], size=(n, 3))
    v = rng.uniform([-250, -250, -2], [250, 250, 2], size=(n, 3))
    if airway:  # one direction of flight, as on an airway: north-east at 230 m/s
        v = np.c_[rng.normal(160.0, 10.0, n), rng.normal(160.0, 10.0, n), np.zeros(n)]
    return p0, v


def _plots(sensors, mu_b, n=8, duration=240.0, noise=True, seed=0, static=False,
           airway=False, b_first=False):
    """Both radars every 4 s (B 1.7 s later, or A with ``b_first``), straight flight; B
    biased by ``mu_b``."""
    rng = np.random.default_rng(seed)
    p0, v = _targets(n, airway=airway)
    if static:
        v = np.zeros_like(v)
    rows = []
    for s, sen in enumerate(sensors):
        t = np.arange(0.0, duration, 4.0) + (1.7 if bool(s) != b_first else 0.0)
        tt, k = (x.ravel() for x in np.meshgrid(t, np.arange(n), indexing="ij"))
        tau = mu_b[4] if s else 0.0
        q = p0[k] + v[k] * (tt - tau)[:, None]  # stamped tt, seen at tt - tau
        z = cart_to_polar(sen.to_sensor(q))
        if s:
            z[:, 0] = z[:, 0] * (1 + mu_b[3] * 1e-6) + mu_b[0]
            z[:, 1:] += mu_b[1:3]
        if noise:
            z += rng.normal(size=z.shape) * sen.sigma
        vel = np.broadcast_to(v[k], (tt.size, 3))
        rows.append((tt, np.full(tt.size, s), z, k, vel))
    t, s, z, lab, vel = (np.concatenate(x) for x in zip(*rows, strict=True))
    z[:, 1] = np.mod(z[:, 1], 2 * np.pi)
    plots = PlotArrays.from_arrays(t, s, z)
    return plots, lab, vel


def _err(est, k, mu):
    e = est.vector[STRIDE * k : STRIDE * k + STRIDE] - mu
    e[1:3] = wrap_angle(e[1:3])
    return e


def _bound(sensors, mu_b, vel, **kw):
    nf, lab, _ = _plots(sensors, mu_b, noise=False, **kw)
    return np.sqrt(np.diag(crlb(nf.with_velocity(vel), lab, sensors, _mu_matrix(mu_b))))


def _mu_matrix(mu_b):
    return np.vstack([np.zeros(STRIDE), mu_b])


# ---- the model --------------------------------------------------------------------


def test_range_gain_and_clock_columns_match_finite_differences():
    S = _pair()
    sen = S[1]
    p0, v = _targets(5)
    t, tau, g = 30.0, 0.4, 150.0

    def q_of(gain, clock):
        z = cart_to_polar(sen.to_sensor(p0 + v * (t - clock)))
        z[:, 0] *= 1 + gain * 1e-6
        return sensor_geometry(z, np.full(len(z), np.nan), sen, False)[2]

    z = cart_to_polar(sen.to_sensor(p0 + v * (t - tau)))
    z[:, 0] *= 1 + g * 1e-6
    _, _, _, A, _ = sensor_geometry(z, np.full(len(z), np.nan), sen)
    cols = member_jacobian(A, z, v, sen)  # (3, 5, n): range, az, el, gain, clock
    h = 1e-3
    d_gain = (q_of(g + h, tau) - q_of(g - h, tau)) / (2 * h)
    d_clock = (q_of(g, tau + h) - q_of(g, tau - h)) / (2 * h)
    # first order: the columns leave out the gain's product with the others (1.5e-4)
    np.testing.assert_allclose(cols[:, 3], d_gain, rtol=2e-4, atol=1e-9)
    np.testing.assert_allclose(cols[:, 4], d_clock, rtol=2e-4, atol=1e-6)


def test_compensating_a_clock_offset_moves_the_plot_along_its_velocity():
    S = _pair()
    plots, lab, vel = _plots(S, MU_B, noise=False)
    plots = plots.with_velocity(vel)
    X = _mu_matrix(MU_B)
    zc = compensate(plots, X, sensors=S)
    b = plots.sensor == 1
    p0, v = _targets(8)
    truth = cart_to_polar(S[1].to_sensor(p0[lab[b]] + v[lab[b]] * plots.time[b][:, None]))
    d = zc[b] - truth
    d[:, 1:] = wrap_angle(d[:, 1:])
    # first order in the clock offset: 100 m moves leave mm (range) and urad (angles)
    assert np.max(np.abs(d[:, 0])) < 0.05
    assert np.max(np.abs(d[:, 1:])) < 2e-6
    with pytest.raises(ValueError, match="needs the sensors"):
        compensate(plots, X)


def test_label_velocity_is_exact_on_straight_flight_and_ignores_radar_offsets():
    S = _pair()
    plots, lab, vel = _plots(S, MU_B, noise=False)
    v = label_velocity(plots, lab, S)
    # B's range offset shifts its points, not the pooled slope; its angle offsets turn
    # the slope of its plots by 0.08 deg (0.35 m/s at 250 m/s: the fit uses the plots
    # as they are) and its gain stretches it by 1.5e-4
    # a velocity within 3 sigma of its noise (the nominal noise: these plots have none)
    # counts as zero: slow targets, and a fast one's first and last plots (few plots)
    kept = np.any(v != 0.0, axis=1)
    assert kept.mean() > 0.8
    np.testing.assert_allclose(v[kept], vel[kept], atol=0.4)
    assert np.all(np.linalg.norm(vel[~kept], axis=1) < 100.0)
    a_only = plots.sensor == 0
    va = label_velocity(plots.take(a_only), lab[a_only], S)
    moving = va[:, 0] != 0.0
    np.testing.assert_allclose(va[moving], vel[a_only][moving], atol=1e-6)  # A: exact
    assert np.all(np.isnan(label_velocity(plots, np.full(len(plots), -1), S)))


# ---- the solve --------------------------------------------------------------------


@pytest.mark.parametrize("weighting", ["gls", "ls"])
def test_noise_free_plots_give_gain_and_clock_exactly(weighting):
    """Exact with the true velocities; within 0.1 sigma of a noisy run with fitted ones.

    (The fitted velocities of a track's first and last plots, from few plots, are below
    three of their own sigmas now and then and count as zero: those plots carry no
    clock information and are not moved, which leaves 0.01-0.08 sigma.)"""
    S = _pair()
    plots, lab, vel = _plots(S, MU_B, noise=False)
    est = solve_relative_bias(plots.with_velocity(vel), lab, S, weighting, max_iter=20,
                              tol=1e-9)
    assert est.determined[1].all() and not est.determined[0].any()
    e = _err(est, 1, MU_B)
    assert np.all(np.abs(e) < np.array([1e-3, 1e-8, 1e-8, 1e-3, 1e-5])), e
    fitted = solve_relative_bias(plots, lab, S, weighting, max_iter=20, tol=1e-9)
    sd = solve_relative_bias(_plots(S, MU_B)[0], lab, S, weighting).sigma("B", full=True)
    assert np.all(np.abs(_err(fitted, 1, MU_B)) < 0.1 * sd)


def test_gls_is_efficient_for_gain_and_clock_over_seeded_runs():
    """20 noisy runs: every component within 4 sqrt(CRLB), RMS over runs <= 1.3."""
    S = _pair()
    _, _, vel = _plots(S, MU_B, noise=False)
    sd = _bound(S, MU_B, vel)[STRIDE : 2 * STRIDE]
    z = []
    for seed in range(20):
        plots, lab, _ = _plots(S, MU_B, seed=seed)
        est = solve_relative_bias(plots, lab, S, "gls", warn=False)
        z.append(_err(est, 1, MU_B) / sd)
        # reported sigma near the bound
        ratio = est.sigma("B", full=True) / sd
        assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio
    z = np.array(z)
    assert np.all(np.abs(z) < 4.0), z
    rms = np.sqrt(np.mean(z**2, axis=0))
    assert np.all(rms < 1.3), rms


def test_an_ignored_clock_offset_biases_the_polar_estimate():
    """0.4 s of clock offset left out of the model moves the polar estimate by many sigma
    (traffic in one direction, as on an airway, where the clock's along-track shift looks
    like a constant offset)."""
    S = _pair()
    S3 = _pair(estimate=["range", "azimuth", "elevation"])
    plots, lab, _ = _plots(S, MU_B, n=16, duration=480.0, seed=1, airway=True)
    with_clock = solve_relative_bias(plots, lab, S, "gls")
    without = solve_relative_bias(plots, lab, S3, "gls")
    sd = with_clock.sigma("B", full=True)[:3]
    e_with = _err(with_clock, 1, MU_B)[:3] / sd
    # the model without clock and gain cannot fit B's plots: its azimuth (the clock's
    # cross-range part) and range (the gain) come out many sigma off
    e_without = (without.value("B") - MU_B[:3])
    e_without[1:] = wrap_angle(e_without[1:])
    assert np.all(np.abs(e_with) < 4.0)
    assert np.max(np.abs(e_without / sd)) > 10.0


def test_static_targets_leave_the_clock_undetermined_with_a_warning():
    S = _pair()
    plots, lab, _ = _plots(S, MU_B, static=True, seed=2)
    with pytest.warns(RankDeficientWarning, match="B.time"):
        est = solve_relative_bias(plots, lab, S, "gls")
    d = est.to_dict(S)["B"]
    assert d["time"] is None and d["sigma"]["time"] is None
    assert d["range_gain"] is not None  # the targets spread in range: the gain is seen


def test_one_range_leaves_gain_and_range_offset_undetermined():
    """Targets all at one range from B: range gain and range offset cannot be told apart.

    (With range noise the measured ranges spread by 20 m in 60 km, and the two are
    determined, with a sigma of kilometres: honest, if useless.)"""
    S = _pair(estimate=["range", "azimuth", "elevation", "range_gain"])
    sen = S[1]
    rows = []
    rng = np.random.default_rng(0)
    for s, se in enumerate(S):
        t = np.arange(0.0, 200.0, 4.0)
        for k, az in enumerate(np.radians([10.0, 70.0, 130.0, 200.0, 290.0])):
            # circles of radius 60 km around B at 8 km altitude
            u = np.c_[60e3 * np.sin(az + 1e-4 * t), 60e3 * np.cos(az + 1e-4 * t),
                      np.full(t.size, 8e3)]
            q = sen.to_common(u)
            z = cart_to_polar(se.to_sensor(q))
            if s:
                z[:, 0] = z[:, 0] * (1 + 150e-6) + 60.0
            z[:, 1:] += rng.normal(size=(t.size, 2)) * se.sigma[1:]  # (exactly one range)
            rows.append((t, np.full(t.size, s), z, np.full(t.size, k)))
    t, s, z, lab = (np.concatenate(x) for x in zip(*rows, strict=True))
    z[:, 1] = np.mod(z[:, 1], 2 * np.pi)
    with pytest.warns(RankDeficientWarning, match="B.range"):
        est = solve_relative_bias(PlotArrays.from_arrays(t, s, z), lab, S, "gls")
    d = est.to_dict(S)["B"]
    assert d["range"] is None or d["range_gain"] is None
    assert d["azimuth"] is not None


# ---- every estimator ----------------------------------------------------------------


@pytest.mark.parametrize("name", ["ls", "gls", "rls", "sliding", "ekf"])
def test_every_estimator_estimates_gain_and_clock(name):
    S = _pair()
    _, _, vel = _plots(S, MU_B, noise=False)
    sd = _bound(S, MU_B, vel)[STRIDE : 2 * STRIDE]
    plots, lab, _ = _plots(S, MU_B, seed=3)
    opts = {"window": 1e6} if name == "sliding" else {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficientWarning)
        res = estimate_labelled(plots, lab, S, name, **opts)
    z = _err(res.estimate, 1, MU_B) / sd
    assert res.estimate.determined[1].all()
    assert np.all(np.abs(z) < 4.0), (name, z)


def test_the_ekf_starts_a_track_on_a_plot_of_the_radar_with_gain_and_clock():
    """The first plot of every target from B: its filter's prior couples the position to
    B's polar offsets and gain (its clock column needs a velocity: none yet)."""
    S = _pair()
    _, _, vel = _plots(S, MU_B, noise=False, b_first=True)
    sd = _bound(S, MU_B, vel, b_first=True)[STRIDE : 2 * STRIDE]
    plots, lab, _ = _plots(S, MU_B, seed=5, b_first=True)
    res = estimate_labelled(plots, lab, S, "ekf")
    z = _err(res.estimate, 1, MU_B) / sd
    assert np.all(np.abs(z) < 4.0), z


# ---- files ----------------------------------------------------------------------------


def test_result_lists_gain_and_clock_only_for_the_sensors_that_estimate_them():
    S = _pair()
    plots, lab, _ = _plots(S, MU_B, seed=4)
    est = solve_relative_bias(plots, lab, S, "gls")
    d = est.to_dict(S)
    assert d["B"]["range_gain"] == pytest.approx(MU_B[3], abs=4 * d["B"]["sigma"]["range_gain"])
    assert d["B"]["time"] == pytest.approx(MU_B[4], abs=4 * d["B"]["sigma"]["time"])
    assert "range_gain" not in d["A"] and "time" not in d["A"]  # A estimates the default
    assert d["A"]["range"] == 0.0
    hist = history_frame([est], S)
    assert list(hist.columns) == ["time", "sensor", "range", "azimuth", "elevation",
                                  "range_gain", "time_bias", "sigma_range", "sigma_azimuth",
                                  "sigma_elevation", "sigma_range_gain", "sigma_time_bias"]
    assert hist["time_bias"].iloc[0] == pytest.approx(d["B"]["time"])
    S3 = _pair(estimate=None)
    assert "time_bias" not in history_frame([solve_relative_bias(plots, lab, S3, "gls")],
                                            S3).columns


def _sensor_table(**extra):
    return {"sensor": [
        {"id": "A", "position": [0, 0, 0], "reference": True,
         "sigma": {"range": 10.0, "azimuth": 0.1, "elevation": 0.1}},
        {"id": "B", "position": [1e4, 0, 0], "measures": ["range", "azimuth"],
         "sigma": {"range": 10.0, "azimuth": 0.1}, **extra},
    ]}


def test_sensors_file_estimate_key():
    S = sensors_from_dict(_sensor_table(estimate=["range", "azimuth", "time"]), "s.toml")
    assert S["B"].bias_components == ("range", "azimuth", "time")
    assert S["A"].bias_components == ("range", "azimuth", "elevation")
    for bad, msg in ((["range", "clock"], "unknown bias component 'clock'"),
                     (["range", "range"], "twice"),
                     (["range", "elevation"], "2-D"),
                     ("time", "array of strings")):
        with pytest.raises(InputError, match=msg) as info:
            sensors_from_dict(_sensor_table(estimate=bad), "s.toml")
        assert "s.toml" in str(info.value) and "\n" not in str(info.value)


# ---- the simulator ----------------------------------------------------------------

_SCENARIO = """
[scenario]
name = "gain_clock"
description = "one radar with a range gain and a clock offset"
duration = 60.0

[[sensor]]
id = "A"
position = [0.0, 0.0, 10.0]
sigma = { range = 1e-3, azimuth = 1e-6, elevation = 1e-6 }
reference = true
period = 2.0

[[sensor]]
id = "B"
position = [30000.0, 0.0, 10.0]
sigma = { range = 1e-3, azimuth = 1e-6, elevation = 1e-6 }
estimate = ["range", "azimuth", "elevation", "range_gain", "time"]
period = 2.0
bias = { range = 50.0, range_gain = 200.0, time = 0.5 }

[[target]]
start = [10000.0, 40000.0, 8000.0]
velocity = [200.0, -100.0, 0.0]
"""


def test_the_simulator_applies_gain_and_clock_as_the_contract_defines_them():
    from mudeca.scenarios.simulation.scenario import scenario_from_string
    from mudeca.scenarios.simulation.simulate import simulate

    sim = simulate(scenario_from_string(_SCENARIO, "gc.toml"), seed=0)
    p = sim.plots[sim.plots["sensor"] == "B"]
    t = p["time"].to_numpy()
    # where the target was 0.5 s before each stamp
    q = np.c_[10000.0 + 200.0 * (t - 0.5), 40000.0 - 100.0 * (t - 0.5), np.full(t.size, 8e3)]
    r_true = np.linalg.norm(q - [30000.0, 0.0, 10.0], axis=1)
    az_true = np.degrees(np.arctan2(q[:, 0] - 30000.0, q[:, 1])) % 360.0
    # first order in the clock offset (2nd order: (v tau)^2 / 2r, about 0.1 m here)
    np.testing.assert_allclose(p["range"], r_true * (1 + 200e-6) + 50.0, atol=0.2)
    np.testing.assert_allclose(p["azimuth"], az_true, atol=5e-4)
    assert sim.sensors["B"].bias_components == tuple(ALL)
    from mudeca.scenarios.evaluation.truth import relative_truth

    tr = relative_truth(sim).to_dict(sim.sensors)["B"]
    assert tr["range_gain"] == pytest.approx(200.0, abs=5.0)
    assert tr["time"] == pytest.approx(0.5, abs=2e-3)
    # (the first-order clock model's second-order remainder, ~0.1-0.3 m, goes to range)
    assert tr["range"] == pytest.approx(50.0, abs=0.5)
