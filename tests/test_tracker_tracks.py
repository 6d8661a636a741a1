"""Track management: initiation, M-of-N confirmation, deletion, stable ids, a short run."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from mudeca.tracker.ekf import measurement_function, measurement_residual
from mudeca.tracker.measurement import (
    altitude_from_elevation,
    cart_to_polar,
    elevation_from_altitude,
    polar_to_cart,
)
from mudeca.tracker.plots import PlotArrays, plot_geometry
from mudeca.tracker.sensors import SensorSet, make_sensor
from mudeca.tracker.tracks import Deleter, Initiator, TrackStatus, TrackTable

R3 = make_sensor(
    "R3",
    sigma=dict(range=20.0, azimuth=0.1, elevation=0.1),
    position=[0.0, 0.0, 30.0],
    orientation=[5.0, 0.3, 0.0],
    reference=True,
    period=4.0,
)
R2 = make_sensor(
    "R2",
    sigma=dict(range=30.0, azimuth=0.15),
    position=[40e3, 0.0, 80.0],
    measures=["range", "azimuth"],
)
SENSORS = SensorSet((R3, R2))


def _plots_of(points, sensor_index, t, with_altitude=True, rng=None):
    """Noise-free (or noisy) plots of common-frame points by one sensor."""
    sen = SENSORS[sensor_index]
    z = cart_to_polar(sen.to_sensor(np.atleast_2d(points)))
    alt = np.full(len(z), np.nan)
    if not sen.is_3d:
        if with_altitude:
            alt = altitude_from_elevation(z[:, 0], z[:, 2], sen.altitude)
        z[:, 2] = np.nan
    if rng is not None:
        z[:, :2] += rng.standard_normal((len(z), 2)) * sen.sigma[:2]
        if sen.is_3d:
            z[:, 2] += rng.standard_normal(len(z)) * sen.sigma[2]
        z[:, 1] = np.mod(z[:, 1], 2 * np.pi)
    n = len(z)
    return PlotArrays.from_arrays(np.broadcast_to(t, (n,)), np.full(n, sensor_index), z, alt)


def _numeric_cov(sensor, z3, S):
    """Common-frame covariance of polar noise S at z3 by central differences (independent)."""
    J = np.zeros((3, 3))
    for j in range(3):
        d = np.zeros(3)
        d[j] = 1e-3 if j == 0 else 1e-7
        J[:, j] = (
            sensor.to_common(polar_to_cart(z3 + d)) - sensor.to_common(polar_to_cart(z3 - d))
        ) / (2 * d[j])
    return J @ S @ J.T


# ------------------------------------------------------------------ initiation


def test_initiation_3d_plots_position_and_covariance():
    pts = np.array([[10e3, 50e3, 6e3], [-30e3, 40e3, 9e3], [5e3, 80e3, 3e3]])
    plots = _plots_of(pts, 0, 12.5)
    table = TrackTable()
    ids = table.initiate(plots, SENSORS)
    np.testing.assert_array_equal(ids, [0, 1, 2])
    assert np.all(table.status == TrackStatus.TENTATIVE)
    np.testing.assert_allclose(table.x[:, :3], pts, atol=1e-6)
    np.testing.assert_array_equal(table.x[:, 3:], 0.0)
    np.testing.assert_array_equal(table.t, 12.5)
    np.testing.assert_array_equal(table.init_sensor, 0)
    np.testing.assert_array_equal(table.hits, 1)
    for k in range(3):
        C = _numeric_cov(R3, plots.z[k], R3.noise_cov)
        np.testing.assert_allclose(table.P[k, :3, :3], C, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(table.P[:, 3:, 3:], np.tile(np.eye(3) * 700.0**2 / 3, (3, 1, 1)))
    np.testing.assert_array_equal(table.P[:, :3, 3:], 0.0)
    # a precomputed geometry (e.g. of bias-compensated values) is what the tracks start from
    z_comp = plots.z - [100.0, 0.0, 0.0]
    other = TrackTable()
    other.initiate(plots, SENSORS, plot_geometry(plots, SENSORS, z_comp))
    np.testing.assert_allclose(
        other.x[:, :3], R3.to_common(polar_to_cart(z_comp)), rtol=0, atol=1e-6
    )


def test_initiation_2d_plots_height_from_altitude_or_wide():
    pts = np.array([[10e3, 60e3, 8e3]])
    # with an altitude: placed at the implied elevation, height std = altitude_std
    p_alt = _plots_of(pts, 1, 0.0, with_altitude=True)
    # without: zero elevation (slant range as ground range), height std = vertical_std_2d
    p_no = _plots_of(pts, 1, 0.0, with_altitude=False)
    init = Initiator(altitude_std=40.0, vertical_std_2d=3000.0)
    table = TrackTable(initiator=init)
    table.initiate(p_alt, SENSORS)
    table.initiate(p_no, SENSORS)
    np.testing.assert_allclose(table.x[0, :3], pts[0], atol=1e-3)
    z_no = p_no.z[0, :2]
    q_no = R2.to_common(polar_to_cart([z_no[0], z_no[1], 0.0]))
    np.testing.assert_allclose(table.x[1, :3], q_no, atol=1e-6)
    assert table.x[1, 2] == pytest.approx(R2.position[2])
    # covariance: q(r, a, h) with h the reported altitude, noise diag(sr^2, sa^2, sh^2)
    z_alt, h = p_alt.z[0, :2], p_alt.altitude[0]

    def q_of(w):
        e, _ = elevation_from_altitude(w[0], w[2], R2.altitude)
        return R2.to_common(polar_to_cart([w[0], w[1], e]))

    w0, step = np.array([*z_alt, h]), np.array([1e-2, 1e-8, 1e-2])
    J = np.column_stack([(q_of(w0 + d) - q_of(w0 - d)) / (2 * d.sum()) for d in np.diag(step)])
    C_alt = J @ np.diag([30.0**2, np.radians(0.15) ** 2, 40.0**2]) @ J.T
    np.testing.assert_allclose(table.P[0, :3, :3], C_alt, rtol=1e-4, atol=1e-2)
    assert np.sqrt(table.P[0, 2, 2]) == pytest.approx(40.0, rel=0.05)
    assert np.sqrt(table.P[1, 2, 2]) == pytest.approx(3000.0, rel=1e-3)
    S_no = np.diag([30.0**2, np.radians(0.15) ** 2, (3000.0 / z_no[0]) ** 2])
    np.testing.assert_allclose(
        table.P[1, :3, :3], _numeric_cov(R2, np.array([*z_no, 0.0]), S_no), rtol=1e-4, atol=1e-2
    )


# ------------------------------------------------- confirmation and deletion


def _one_target_table(**kw):
    table = TrackTable(**kw)
    q = np.array([[10e3, 50e3, 6e3]])
    table.initiate(_plots_of(q, 0, 0.0), SENSORS)
    return table, q


def _hit(table, q, t):
    table.predict(t)
    z = _plots_of(q, 0, t).z
    table.update([0], z, table.measurement_prediction(R3))


def test_confirmed_after_m_of_n_hits():
    table, q = _one_target_table()
    _hit(table, q, 4.0)
    assert table.status[0] == TrackStatus.TENTATIVE
    _hit(table, q, 8.0)  # 3 hits of 3 opportunities (the initiating plot counts)
    assert table.status[0] == TrackStatus.CONFIRMED
    np.testing.assert_array_equal(table.hits, [3])
    assert table.last_update[0] == 8.0


def test_m_of_n_with_a_miss_and_two_point():
    table, q = _one_target_table()
    table.predict(4.0)
    table.miss([0])
    _hit(table, q, 8.0)
    assert table.status[0] == TrackStatus.TENTATIVE  # 2 of 3
    assert table.prune().size == 0
    _hit(table, q, 12.0)
    assert table.status[0] == TrackStatus.CONFIRMED  # 3 of 4
    two_point, q = _one_target_table(initiator=Initiator(confirm_m=2, confirm_n=2))
    _hit(two_point, q, 4.0)
    assert two_point.status[0] == TrackStatus.CONFIRMED


def test_per_track_confirm_m_and_speed_gate():
    """``initiate(confirm_m=...)`` asks more hits of its tracks; ``speed_gate`` confirms
    a track only while its estimated horizontal speed is at most ``max_speed``."""
    table = TrackTable()
    q = np.array([[10e3, 50e3, 6e3]])
    table.initiate(_plots_of(q, 0, 0.0), SENSORS, confirm_m=4)
    table.initiate(_plots_of(q + [0.0, 0.0, 3e3], 0, 0.0), SENSORS)
    np.testing.assert_array_equal(table.confirm_m, [4, 3])
    for t in (4.0, 8.0):
        table.predict(t)
        pred = table.measurement_prediction(R3)
        z = np.vstack([_plots_of(q, 0, t).z, _plots_of(q + [0.0, 0.0, 3e3], 0, t).z])
        table.update([0, 1], z, pred)
    np.testing.assert_array_equal(table.status, [TrackStatus.TENTATIVE, TrackStatus.CONFIRMED])
    _hit(table, q, 12.0)
    assert table.status[0] == TrackStatus.CONFIRMED  # 4 of 4
    # a chain of plots 1 km/s apart: three hits, but too fast to be an aircraft
    fast = TrackTable(initiator=Initiator(max_speed=700.0))
    slow = TrackTable(initiator=Initiator(max_speed=700.0))
    for tab, gate in ((fast, True), (slow, False)):
        tab.initiate(_plots_of(q, 0, 0.0), SENSORS, speed_gate=gate)
        for t in (4.0, 8.0):
            tab.predict(t)
            z = _plots_of(q + [1000.0 * t, 0.0, 0.0], 0, t).z
            tab.update([0], z, tab.measurement_prediction(R3))
        assert np.hypot(*tab.x[0, 3:5]) > 700.0
    assert fast.status[0] == TrackStatus.TENTATIVE and fast.speed_gated[0]
    assert slow.status[0] == TrackStatus.CONFIRMED and not slow.speed_gated[0]


def test_tentative_deleted_after_two_misses():
    table, _ = _one_target_table()
    table.predict(4.0)
    table.miss([0])
    assert table.prune().size == 0
    table.predict(8.0)
    table.miss([0])
    np.testing.assert_array_equal(table.prune(), [0])
    assert len(table) == 0 and table.x.shape == (0, 6) and table.status.shape == (0,)
    assert not table.ever_confirmed([0])[0]  # deleted while tentative


def test_tentative_not_confirmed_in_n_opportunities_is_deleted():
    table, q = _one_target_table(initiator=Initiator(confirm_m=4, confirm_n=5))
    pattern = [False, True, False]  # (init) h, m h m, then h: 3 of 5 < 4
    for k, hit in enumerate(pattern):
        t = 4.0 * (k + 1)
        if hit:
            _hit(table, q, t)
        else:
            table.predict(t)
            table.miss([0])
        assert table.prune().size == 0
    _hit(table, q, 16.0)
    np.testing.assert_array_equal(table.prune(), [0])


def test_confirmed_deleted_after_max_misses_or_coast():
    deleter = Deleter(max_misses=5, max_coast=30.0)
    table, q = _one_target_table(deleter=deleter)
    for t in (1.0, 2.0):
        _hit(table, q, t)
    assert table.confirmed[0]
    for k in range(4):
        table.predict(3.0 + k)
        table.miss([0])
        assert table.prune().size == 0
    table.predict(7.0)
    table.miss([0])
    np.testing.assert_array_equal(table.prune(), [0])
    # a confirmed track stays "ever confirmed" after its deletion; unknown ids do not
    np.testing.assert_array_equal(table.ever_confirmed([0, -1, 7]), [True, False, False])
    # coasting: no update for more than max_coast seconds, even without recorded misses
    table, q = _one_target_table()  # default max_coast = 10 s
    for t in (4.0, 8.0):
        _hit(table, q, t)
    table.predict(18.0)
    assert table.prune().size == 0
    table.predict(18.5)
    np.testing.assert_array_equal(table.prune(), [0])


def test_ids_never_reused_and_rows_of():
    table = TrackTable()
    pts = np.array([[10e3, 50e3, 6e3], [-10e3, 50e3, 6e3], [0.0, 70e3, 6e3]])
    np.testing.assert_array_equal(table.initiate(_plots_of(pts, 0, 0.0), SENSORS), [0, 1, 2])
    table.predict(4.0)
    table.update([1], _plots_of(pts[1], 0, 4.0).z, table.measurement_prediction(R3))
    table.miss([0, 2])
    table.predict(8.0)
    table.miss([0, 2])
    np.testing.assert_array_equal(table.prune(), [0, 2])
    np.testing.assert_array_equal(table.ids, [1])
    new = table.initiate(_plots_of(pts[[0, 2]], 0, 8.0), SENSORS)
    np.testing.assert_array_equal(new, [3, 4])
    np.testing.assert_array_equal(table.ids, [1, 3, 4])
    np.testing.assert_array_equal(table.rows_of([4, 1]), [2, 0])
    np.testing.assert_allclose(table.x[table.rows_of([3])[0], :3], pts[0], atol=1e-6)
    with pytest.raises(KeyError):
        table.rows_of([0])


def test_measurement_prediction():
    table = TrackTable()
    pts = np.array([[10e3, 50e3, 6e3], [-10e3, 150e3, 6e3]])
    table.initiate(_plots_of(pts, 0, 0.0), SENSORS)
    zhat, H, S0, S0_inv = table.measurement_prediction(R2)
    assert zhat.shape == (2, 2) and H.shape == (2, 2, 3) and S0.shape == (2, 2, 2)
    np.testing.assert_allclose(zhat, measurement_function(table.x, R2))


# --------------------------------------------------------- multi-target run


def test_three_targets_one_radar_with_clutter():
    """3 CV targets, one 3-D radar, clutter; the test associates by truth."""
    rng = np.random.default_rng(5)
    p0 = np.array([[20e3, 40e3, 8e3], [-30e3, 60e3, 10e3], [5e3, 90e3, 6e3]])
    v = np.array([[-180.0, 60.0, 0.0], [150.0, -20.0, 2.0], [10.0, -230.0, -3.0]])
    period, n_scans = 4.0, 30
    table = TrackTable(accel_std=1.0)
    truth_of_track: dict[int, int] = {}
    pos_nees = []
    for k in range(n_scans):
        t_scan = k * period
        # plots of one scan: each target at its own time within the rotation
        phase = np.array([0.3, 1.7, 3.1])
        tp = t_scan + phase
        q = p0 + tp[:, None] * v
        plots = _plots_of(q, 0, 0.0, rng=rng)
        plots = PlotArrays.from_arrays(tp, plots.sensor, plots.z, plots.altitude)
        clutter = _plots_of(rng.uniform([-60e3, 20e3, 1e3], [60e3, 120e3, 12e3], (2, 3)), 0,
                            t_scan + 2.0, rng=rng)
        if len(table):
            table.predict(t_scan)
            rows = np.arange(len(table))
            zhat = table.measurement_prediction(R3).zhat  # what the loop would gate on
            assert zhat.shape == (len(table), 3)
            # association by truth (test only): track rows of the targets' tracks
            ids = table.ids
            tgt = np.array([truth_of_track.get(int(i), -1) for i in ids])
            rows_a = np.flatnonzero(tgt >= 0)
            plots_a = tgt[rows_a]
            table.predict(tp[plots_a], rows_a)  # to each plot's own time
            pred = table.measurement_prediction(R3)
            nu = measurement_residual(plots.z[plots_a], pred.zhat[rows_a])
            nis = np.einsum("ki,kij,kj->k", nu, pred.S_inv[rows_a], nu)
            table.update(rows_a, plots.z[plots_a], pred, missed=np.setdiff1d(rows, rows_a))
            assert np.all(nis < chi2.ppf(0.9999, 3))
            new_plots = clutter
        else:
            new_plots = PlotArrays.from_arrays(
                np.concatenate((plots.time, clutter.time)),
                np.concatenate((plots.sensor, clutter.sensor)),
                np.vstack((plots.z, clutter.z)),
            )
        new_ids = table.initiate(new_plots, SENSORS)
        if k == 0:
            truth_of_track.update({int(new_ids[j]): j for j in range(3)})
        table.prune()
        # position errors of the target tracks against their covariance (evaluation only)
        rows_t = table.rows_of(list(truth_of_track))
        tt = table.t[rows_t]
        e = table.x[rows_t, :3] - (p0 + tt[:, None] * v)
        Pp = table.P[rows_t, :3, :3]
        pos_nees.append(np.einsum("ni,ni->n", e, np.linalg.solve(Pp, e[..., None])[..., 0]))
    assert np.all(table.confirmed == np.isin(table.ids, list(truth_of_track)))
    assert table.confirmed.sum() == 3
    assert len(table) <= 3 + 4  # clutter tracks live at most two scans
    pos_nees = np.array(pos_nees[2:])
    # "within 3 sigma" of a 3-D Gaussian: chi2(3) at 99.73 %
    assert np.mean(pos_nees < chi2.ppf(0.9973, 3)) >= 0.9
    assert 1.5 < pos_nees.mean() < 4.5


def test_record_scan_books_hits_and_misses_of_a_scan():
    """One call books a scan: hits, misses, M-of-N history, opportunities, last update,
    the sensor's bit and confirmation (3 of 5), against hand-computed values."""
    rng = np.random.default_rng(2)
    table, _ = _one_target_table()
    for _ in range(5):  # five more tracks, all initiated by sensor 0 at t = 0
        x0 = table.x[0].copy()
        x0[:3] += rng.normal(0, 5000, 3)
        table.initiate(_plots_of(x0[None, :3], 0, 0.0), SENSORS)
    table.predict(4.0)
    table.record_scan(np.array([0, 2, 3]), np.array([1, 4]), 1)
    np.testing.assert_array_equal(table.hits, [2, 1, 2, 2, 1, 1])
    np.testing.assert_array_equal(table.misses, [0, 1, 0, 0, 1, 0])
    np.testing.assert_array_equal(table.history, [0b11, 0b10, 0b11, 0b11, 0b10, 0b1])
    np.testing.assert_array_equal(table.opportunities, [2, 2, 2, 2, 2, 1])
    np.testing.assert_array_equal(table.last_update, [4.0, 0.0, 4.0, 4.0, 0.0, 0.0])
    np.testing.assert_array_equal(table.seen_by, [0b11, 0b01, 0b11, 0b11, 0b01, 0b01])
    assert not table.confirmed.any()
    table.predict(8.0)
    table.record_scan(np.array([0, 2, 5]), np.array([3]), 0)
    np.testing.assert_array_equal(table.history, [0b111, 0b10, 0b111, 0b110, 0b10, 0b11])
    np.testing.assert_array_equal(table.misses, [0, 1, 0, 1, 1, 0])
    np.testing.assert_array_equal(table.confirmed, [True, False, True, False, False, False])
    np.testing.assert_array_equal(table.ever_confirmed(table.track_id), table.confirmed)
    # update() and miss() book through the same call
    before = {name: getattr(table, name).copy() for name in TrackTable._META}
    table.miss([1])
    assert table.misses[1] == before["misses"][1] + 1
    assert table.history[1] == (before["history"][1] << 1) & 0b11111
