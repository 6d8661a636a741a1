"""The compiled sector gate (mudeca.tracker.sector_kernel) against the numpy reference.

The kernel replaces ``sector_pairs`` + ``pair_nis`` in the closed loop; here both
paths run on the same tracks and plots (3-D and 2-D radars), and the whole loop
runs once with the kernel and once on the numpy path, on a rotating scene with
clutter: the same pairs, the same NIS (to rounding), the same labels and estimate.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mudeca.bias.loop import run_loop
from mudeca.tracker import compiled, sector_kernel
from mudeca.tracker.beams import BeamSweep
from mudeca.tracker.ekf import BatchEKF, measurement_noise
from mudeca.tracker.sectors import pair_nis, sector_pairs
from mudeca.tracker.sensors import SensorSet, make_sensor
from mudeca.tracker.tracks import TrackTable
from tests.synthetic import SIG3, _rotating_plots

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba not available")

MU = np.array([150.0, np.radians(0.4), np.radians(-0.3)])


def _sensors(two_d: bool = False) -> SensorSet:
    a = make_sensor("A", sigma=SIG3, position=[0, 0, 20], reference=True, period=4.8)
    kw = dict(measures=("range", "azimuth")) if two_d else {}
    b = make_sensor("B", sigma=dict(range=25.0, azimuth=0.12, elevation=0.12),
                    position=[30e3, 5e3, 30], period=6.0, **kw)
    return SensorSet((a, b))


def _scene(sensors, n=12, duration=240.0, clutter=(15.0, 15.0)):
    rng = np.random.default_rng(5)
    start = rng.uniform([-40e3, 20e3, 3e3], [60e3, 90e3, 11e3], size=(n, 3))
    sp, hd = rng.uniform(150.0, 300.0, n), rng.uniform(0, 2 * np.pi, n)
    vel = np.c_[sp * np.sin(hd), sp * np.cos(hd), np.zeros(n)]
    plots, truth = _rotating_plots(sensors, start, vel, [np.zeros(3), MU], (4.8, 6.0),
                                   (0.3, 2.1), duration, clutter=clutter)
    return plots, truth


@pytest.mark.parametrize("two_d,still", [(False, False), (True, False), (False, True)])
def test_kernel_matches_sector_pairs_and_pair_nis(two_d, still):
    sensors = _sensors(two_d)
    plots, _ = _scene(sensors, duration=40.0)
    s, sen = 1, sensors[1]
    m = sen.n_components
    sweep = BeamSweep([4.8, 6.0])
    mine = plots.sensor == s
    sweep.observe(s, plots.time[mine], plots.z[mine, 1])
    assert sweep.rotating(s)
    # tracks: every plot of sensor A of the first 20 s, states a little off
    first = np.flatnonzero((plots.sensor == 0) & (plots.time < 20.0))
    tt = TrackTable(20.0, revisit=[4.8, 6.0])
    tt.initiate(plots.take(first), sensors)
    rng = np.random.default_rng(1)
    tt._ekf.x[:, 3:] += rng.normal(0, 200.0, (len(tt), 3))
    if still:  # some tracks at rest (a clutter plot's tentative track)
        tt._ekf.x[::3, 3:] = 0.0
    # the sector: sensor B's plots of a quarter revolution
    t_lo = 24.0
    sec = np.flatnonzero(mine & (plots.time >= t_lo) & (plots.time < t_lo + 1.5))
    sub = plots.take(sec)
    t_hi = float(sub.time[-1])
    z = sub.z[:, :m] - MU[:m]
    noise = measurement_noise(sen) + np.diag([300.0**2, 1e-4, 1e-4][:m])
    args = (16.3, 25.0, np.radians(10.0))
    rows, cols, seen = sector_pairs(tt, sweep, s, sen, sub.time, sub.z[:, 1], t_hi, *args)
    nis = pair_nis(BatchEKF(), tt, sen, noise, sub.time, z, rows, cols, 25.0)
    kr, kc, knis, kseen = sector_kernel.sector_gate(tt, sweep, s, sen, sub.time, sub.z[:, 1],
                                                    z, t_hi, *args, noise)
    assert rows.size > 20
    # the kernel leaves out pairs whose NIS is certainly above the gate (its pre-tests):
    # the rest are the reference's pairs, in their order, with their NIS
    keep = np.flatnonzero(np.isin(rows * 10**6 + cols, kr * 10**6 + kc))
    assert keep.size == kr.size < rows.size
    assert (nis[np.setdiff1d(np.arange(rows.size), keep)] > args[0]).all()
    assert (nis[keep] <= args[0]).sum() == (nis <= args[0]).sum() > 5
    np.testing.assert_array_equal(kr, rows[keep])
    np.testing.assert_array_equal(kc, cols[keep])
    np.testing.assert_allclose(knis, nis[keep], rtol=1e-9, atol=0)
    np.testing.assert_allclose(kseen, seen, rtol=1e-12, atol=0)


@pytest.mark.parametrize("two_d", [False, True])
def test_loop_with_kernel_matches_numpy_path(two_d, monkeypatch):
    sensors = _sensors(two_d)
    plots, truth = _scene(sensors)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fast = run_loop(plots, sensors, "gls", fuse=False)
        monkeypatch.setattr(compiled, "USE", False)
        ref = run_loop(plots, sensors, "gls", fuse=False)
    assert (ref.labels[truth >= 0] >= 0).mean() > 0.6  # the scene is tracked
    np.testing.assert_array_equal(fast.labels, ref.labels)
    np.testing.assert_allclose(fast.estimate.vector, ref.estimate.vector, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fast.z_compensated, ref.z_compensated, rtol=1e-9, atol=1e-9)




def _first_tracks(two_d: bool):
    """A scene's plots, its second radar (and its number of components), and tracks started
    from the first radar's first 10 s: one table for the kernel, a copy for the reference."""
    import copy

    sensors = _sensors(two_d)
    plots, _ = _scene(sensors, duration=30.0)
    sen = sensors[1]
    first = np.flatnonzero((plots.sensor == 0) & (plots.time < 10.0))
    tt = TrackTable(20.0, revisit=[4.8, 6.0])
    tt.initiate(plots.take(first), sensors)
    return plots, sen, sen.n_components, tt, copy.deepcopy(tt)


@pytest.mark.parametrize("two_d", [False, True])
def test_predict_update_matches_table_predict_and_update(two_d):
    plots, sen, m, tt, ref = _first_tracks(two_d)
    rng = np.random.default_rng(3)
    rows = np.sort(rng.choice(len(tt), size=len(tt) // 2, replace=False))
    time = tt.t[rows] + rng.uniform(-1.0, 6.0, rows.size)
    z = ref.measurement_prediction(sen, rows=rows).zhat + rng.normal(0, 1e-3, (rows.size, m))
    noise = measurement_noise(sen) * 2.0
    ref.predict(time, rows=rows, accel_std=25.0, continuous=True)
    ref.update(rows, z, ref.measurement_prediction(sen, noise, rows=rows), aligned=True)
    sector_kernel.predict_update(tt, rows, time, z, sen, noise, 25.0)
    np.testing.assert_allclose(tt.x, ref.x, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(tt.P, ref.P, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(tt.t, ref.t)
    assert tt.time == ref.time


@pytest.mark.parametrize("two_d", [False, True])
def test_scan_kernels_match_predict_gate_and_update(two_d):
    from mudeca.association.gating import polar_nis_within
    from mudeca.tracker import scan_kernel

    plots, sen, m, tt, ref = _first_tracks(two_d)
    zs = plots.z[(plots.sensor == 1) & (plots.time > 10.0)][:40, :m]
    noise = measurement_noise(sen) * 3.0
    ref.predict(12.5, accel_std=20.0)
    rp = ref.measurement_prediction(sen, noise)
    rd2 = polar_nis_within(rp.zhat, zs, rp.S, rp.S_inv, 16.3)
    kp, kr, kc, knis = scan_kernel.scan_gate(tt, 12.5, sen, noise, zs, 16.3, 20.0)
    rr, rc = np.nonzero(np.isfinite(rd2))
    assert rr.size > 10
    np.testing.assert_array_equal(kr, rr)
    np.testing.assert_array_equal(kc, rc)
    np.testing.assert_allclose(knis, rd2[rr, rc], rtol=1e-9)
    np.testing.assert_allclose(kp.zhat, rp.zhat, rtol=1e-12)
    np.testing.assert_allclose(kp.Hp, rp.Hp, rtol=1e-12, atol=1e-18)
    for a, b in ((kp.S, rp.S), (kp.S_inv, rp.S_inv)):  # in units of sqrt(S_ii S_jj)
        d = np.sqrt(np.abs(np.einsum("kii->ki", b)))
        scale = d[:, :, None] * d[:, None, :]
        np.testing.assert_allclose(a / scale, b / scale, rtol=0, atol=1e-12)
    rows = np.arange(0, len(tt), 3)
    z = rp.zhat[rows] + 1e-3
    ref.update(rows, z, rp)
    scan_kernel.scan_update(tt, rows, z, kp)
    np.testing.assert_allclose(tt.x, ref.x, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(tt.P, ref.P, rtol=1e-9, atol=1e-9)
    assert tt.time == ref.time


@pytest.mark.parametrize("name", ["atc", "shipborne"])
def test_synchronous_loop_with_kernels_matches_numpy_path(name, monkeypatch):
    from mudeca.scenarios.simulation.library import load_scenario
    from mudeca.scenarios.simulation.simulate import simulate

    sim = simulate(load_scenario(name), seed=0)
    plots = sim.plot_arrays()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fast = run_loop(plots, sim.sensors, "gls")
        monkeypatch.setattr(compiled, "USE", False)
        ref = run_loop(plots, sim.sensors, "gls")
    assert (ref.labels >= 0).mean() > 0.5
    np.testing.assert_array_equal(fast.labels, ref.labels)
    np.testing.assert_allclose(fast.estimate.vector, ref.estimate.vector, rtol=1e-9, atol=1e-12)


def test_initial_state_kernel_matches_numpy(monkeypatch):
    from mudeca.tracker.track_rules import Initiator

    sensors = _sensors()
    plots, _ = _scene(sensors, duration=20.0)
    ini = Initiator()
    x0, P0, t0 = ini.initial_state(plots, sensors)
    monkeypatch.setattr(compiled, "USE", False)
    rx, rP, rt = ini.initial_state(plots, sensors)
    np.testing.assert_allclose(x0, rx, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(P0, rP, rtol=1e-9, atol=1e-12 * np.abs(rP).max())
    np.testing.assert_array_equal(t0, rt)


def test_record_scan_kernel_matches_numpy(monkeypatch):
    import copy

    from mudeca.tracker.tracks import TrackTable as Table

    sensors = _sensors()
    plots, _ = _scene(sensors, duration=30.0)
    first = np.flatnonzero(plots.time < 12.0)
    tt = Table(20.0, revisit=[4.8, 6.0])
    tt.initiate(plots.take(first), sensors, speed_gate=True, confirm_m=2)
    rng = np.random.default_rng(4)
    tt._ekf.x[:, 3:5] = rng.normal(0, 250.0, (len(tt), 2))  # some beyond max_speed
    ref = copy.deepcopy(tt)
    for k in range(6):
        perm = rng.permutation(len(tt))
        hit, miss = np.sort(perm[: len(tt) // 3]), np.sort(perm[len(tt) // 3: len(tt) // 2])
        s = [0, 1, None][k % 3]
        tt.record_scan(hit, miss, s)
        with monkeypatch.context() as mp:
            mp.setattr(compiled, "USE", False)
            ref.record_scan(hit, miss, s)
        for name in Table._META:
            np.testing.assert_array_equal(getattr(tt, name), getattr(ref, name), err_msg=name)
        np.testing.assert_array_equal(tt.ever_confirmed(np.arange(len(tt))),
                                      ref.ever_confirmed(np.arange(len(tt))))
        # the loop's confirmed labels: live, deleted-looking (beyond the ids given) and -1
        ids = rng.integers(-1, len(tt) + 5, 50)
        from mudeca.tracker.book_kernel import confirmed_labels

        np.testing.assert_array_equal(confirmed_labels(tt, ids),
                                      np.where(ref.ever_confirmed(ids), ids, -1))
    assert 0 < tt.confirmed.sum() < len(tt)


def test_prune_kernel_matches_numpy(monkeypatch):
    import copy

    from mudeca.tracker.tracks import TrackTable as Table

    sensors = _sensors()
    plots, _ = _scene(sensors, duration=40.0)
    rng = np.random.default_rng(6)
    tt = Table(20.0, revisit=[4.8, np.nan])
    for t0 in (0.0, 10.0, 20.0, 30.0):  # tracks started at four times
        tt.initiate(plots.take(np.flatnonzero((plots.time >= t0) & (plots.time < t0 + 3))),
                    sensors)
    for _ in range(3):  # hits, misses and some confirmations
        perm = rng.permutation(len(tt))
        tt.record_scan(np.sort(perm[:len(tt) // 2]), np.sort(perm[len(tt) // 2:][:5]),
                       int(rng.integers(2)))
    for now in (12.0, 25.0, 40.0, 60.0, 90.0):
        ref = copy.deepcopy(tt)
        got = tt.prune(now)
        with monkeypatch.context() as mp:
            mp.setattr(compiled, "USE", False)
            want = ref.prune(now)
        np.testing.assert_array_equal(got, want)
        for name in Table._META:
            np.testing.assert_array_equal(getattr(tt, name), getattr(ref, name), err_msg=name)
        np.testing.assert_array_equal(tt.x, ref.x)
    assert len(tt) < 20


def test_kernel_grows_its_pairs():
    """Many more pairs than the kernel first makes room for (every track started 30
    times over from the sector's own plots): all of them, as the reference."""
    sensors = _sensors()
    plots, _ = _scene(sensors, duration=40.0)
    s, sen = 1, sensors[1]
    sweep = BeamSweep([4.8, 6.0])
    mine = plots.sensor == s
    sweep.observe(s, plots.time[mine], plots.z[mine, 1])
    sec = np.flatnonzero(mine & (plots.time >= 24.0) & (plots.time < 25.5))
    sub = plots.take(sec)
    tt = TrackTable(20.0, revisit=[4.8, 6.0])
    tt.initiate(plots.take(np.tile(sec, 30)), sensors)
    t_hi = float(sub.time[-1])
    noise = measurement_noise(sen) + np.diag([300.0**2, 1e-4, 1e-4])
    args = (16.3, 25.0, np.radians(10.0))
    rows, cols, _ = sector_pairs(tt, sweep, s, sen, sub.time, sub.z[:, 1], t_hi, *args)
    nis = pair_nis(BatchEKF(), tt, sen, noise, sub.time, sub.z, rows, cols, 25.0)
    kr, kc, knis, _ = sector_kernel.sector_gate(tt, sweep, s, sen, sub.time, sub.z[:, 1],
                                                sub.z, t_hi, *args, noise)
    inside = nis <= args[0]
    assert inside.sum() > 16 * len(sub) + 64
    keep = np.flatnonzero(np.isin(rows * 10**6 + cols, kr * 10**6 + kc))
    assert (nis[keep] <= args[0]).sum() == inside.sum()
    np.testing.assert_array_equal(kr, rows[keep])
    np.testing.assert_array_equal(kc, cols[keep])
    np.testing.assert_allclose(knis, nis[keep], rtol=1e-9, atol=0)
