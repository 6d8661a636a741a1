"""A rotating radar's sector against the tracks (mudeca.tracker.sectors), and the
continuous white-noise prediction it relies on.

Truth: every pair's NIS computed by brute force (each track predicted to each plot's
time in a filter of its own), and the continuous model's exact additivity over time.
"""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.tracker.beams import TWO_PI, BeamSweep
from mudeca.tracker.ekf import BatchEKF, measurement_noise
from mudeca.tracker.measurement import cart_to_polar
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sectors import pair_nis, sector_pairs
from mudeca.tracker.sensors import SensorSet, make_sensor
from mudeca.tracker.tracks import TrackTable


def test_continuous_white_noise_adds_up_over_any_cut_of_the_time():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(4, 6, 6))
    P0 = A @ A.transpose(0, 2, 1) + np.eye(6)
    x0 = rng.normal(size=(4, 6)) * 100.0
    one = BatchEKF(x0, P0, np.zeros(4))
    one.predict(12.0, accel_std=7.0, continuous=True)
    steps = BatchEKF(x0, P0, np.zeros(4))
    for t in (0.3, 4.0, 4.1, 9.5, 12.0):
        steps.predict(t, accel_std=7.0, continuous=True)
    np.testing.assert_allclose(steps.x, one.x, rtol=1e-12)
    np.testing.assert_allclose(steps.P, one.P, rtol=1e-10)
    # the discrete model does not add up: cut into steps, it spreads less
    d_one, d_steps = BatchEKF(x0, P0, np.zeros(4)), BatchEKF(x0, P0, np.zeros(4))
    d_one.predict(12.0, accel_std=7.0)
    for t in (3.0, 6.0, 9.0, 12.0):
        d_steps.predict(t, accel_std=7.0)
    assert np.all(d_steps.P[:, 0, 0] < 0.5 * d_one.P[:, 0, 0])
    # q |dt|^3 / 3 of position variance per axis from a zero covariance
    z = BatchEKF(np.zeros((1, 6)), np.zeros((1, 6, 6)), [0.0])
    z.predict(-5.0, accel_std=2.0, continuous=True)  # backwards as forwards, cross term flipped
    assert z.P[0, 0, 0] == pytest.approx(4.0 * 125.0 / 3.0)
    assert z.P[0, 0, 3] == pytest.approx(-4.0 * 25.0 / 2.0)
    assert z.P[0, 3, 3] == pytest.approx(4.0 * 5.0)


def _scene(seed=3, n_tracks=40, n_plots=60, period=12.0):
    sensor = make_sensor("A", sigma=dict(range=50.0, azimuth=0.1, elevation=0.15),
                         position=[0, 0, 20], reference=True, period=period)
    S = SensorSet((sensor,))
    rng = np.random.default_rng(seed)
    sweep = BeamSweep([period])
    tb = np.arange(40) * 0.3 + 100.0  # a coherent beam phase: t0 = 100 s at north
    sweep.observe(0, tb, np.mod(TWO_PI * (tb - 100.0) / period, TWO_PI))
    tt = TrackTable(5.0, revisit=[period])
    # tracks all around, some confirmed-like (tight), some tentative (a wide velocity prior)
    az = rng.uniform(0, TWO_PI, n_tracks)
    rng_ = rng.uniform(5e3, 120e3, n_tracks)
    pos = np.c_[rng_ * np.sin(az), rng_ * np.cos(az), rng.uniform(1e3, 1e4, n_tracks)]
    vel = rng.normal(size=(n_tracks, 3)) * [150.0, 150.0, 0.0]
    x0 = np.c_[pos, vel]
    sd = np.where(rng.random(n_tracks) < 0.5, 30.0, 300.0)
    P0 = np.zeros((n_tracks, 6, 6))
    for k in range(n_tracks):
        P0[k] = np.diag([sd[k] ** 2] * 3 + [(sd[k] / 2) ** 2] * 3)
    t_state = 100.0 + rng.uniform(0.0, 12.0, n_tracks)
    tt._ekf.add(x0, P0, t_state)
    # a quarter revolution of plots: near tracks (as the beam sees them) and clutter
    t_p = np.sort(rng.uniform(112.0, 115.0, n_plots))
    beam = np.mod(TWO_PI * (t_p - 100.0) / period, TWO_PI)
    z = np.c_[rng.uniform(5e3, 120e3, n_plots), beam + np.radians(rng.normal(0, 0.1, n_plots)),
              np.radians(rng.uniform(0.5, 10, n_plots))]
    # and each track whose azimuth the beam sweeps then gets a plot near where it is
    for k in range(n_tracks):
        t_c = t_state[k]
        for _ in range(4):
            zk = cart_to_polar(sensor.to_sensor(pos[k] + vel[k] * (t_c - t_state[k])))
            t_c = 100.0 + (np.floor((115.0 - 100.0) / period - zk[1] / TWO_PI)
                           + zk[1] / TWO_PI) * period
        if 112.0 <= t_c <= 115.0:
            t_p = np.r_[t_p, t_c]
            z = np.r_[z, (zk + rng.normal(size=3) * [100.0, 0.003, 0.003])[None]]
    n = len(t_p)
    return S, sensor, sweep, tt, PlotArrays.from_arrays(t_p, np.zeros(n, int), z,
                                                         np.full(n, np.nan))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_sector_pairs_keep_every_pair_inside_the_gate(seed):
    """The coarse angular test drops no pair whose exact NIS is inside the gate."""
    S, sensor, sweep, tt, plots = _scene(seed)
    noise = measurement_noise(sensor)
    gamma, accel = 16.0, 25.0
    rows_all, cols_all = np.meshgrid(np.arange(len(tt)), np.arange(len(plots)), indexing="ij")
    rows_all, cols_all = rows_all.ravel(), cols_all.ravel()
    d2_all = pair_nis(BatchEKF(), tt, sensor, noise, plots.time, plots.z, rows_all, cols_all,
                      accel)
    inside = set(zip(rows_all[d2_all <= gamma].tolist(), cols_all[d2_all <= gamma].tolist(),
                     strict=True))
    rows, cols, seen_as = sector_pairs(tt, sweep, 0, sensor, plots.time, plots.z[:, 1],
                                       float(plots.time.max()), gamma, accel, np.radians(10.0))
    kept = set(zip(rows.tolist(), cols.tolist(), strict=True))
    assert len(inside) >= 5  # the tracks' own plots at least
    assert inside <= kept
    assert len(kept) < 0.5 * rows_all.size  # and it is a real filter
    assert seen_as.shape == (len(tt), 2)


def test_pair_nis_predicts_each_pair_to_its_plots_time():
    S, sensor, sweep, tt, plots = _scene(4, n_tracks=5, n_plots=7)
    noise = measurement_noise(sensor)
    rows = np.array([0, 0, 3, 4])
    cols = np.array([1, 6, 2, 2])
    d2 = pair_nis(BatchEKF(), tt, sensor, noise, plots.time, plots.z, rows, cols, 9.0)
    x_before = tt.x.copy()
    for k, (r, c) in enumerate(zip(rows, cols, strict=True)):
        f = BatchEKF(tt.x[[r]], tt.P[[r]], tt.t[[r]])
        f.predict(plots.time[c], accel_std=9.0, continuous=True)
        pr = f.measurement_prediction(sensor, noise)
        nu = plots.z[c] - pr.zhat[0]
        nu[1] = (nu[1] + np.pi) % TWO_PI - np.pi
        assert d2[k] == pytest.approx(float(nu @ pr.S_inv[0] @ nu), rel=1e-9)
    np.testing.assert_array_equal(tt.x, x_before)  # the tracks are not changed
