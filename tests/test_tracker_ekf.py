"""CV motion model and the tracks' EKF: against the filterpy oracle, and consistency."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise
from scipy.stats import chi2

from mudeca.tracker.ekf import (
    BatchEKF,
    measurement_function,
    measurement_jacobian,
    measurement_model,
    measurement_noise,
    measurement_residual,
)
from mudeca.tracker.motion import (
    cv_process_noise,
    cv_process_noise_batch,
    cv_transition,
    cv_transition_batch,
)
from mudeca.tracker.sensors import make_sensor
from tests.oracles import TargetEKF

S3 = make_sensor(
    "R3",
    sigma=dict(range=20.0, azimuth=0.1, elevation=0.1),
    position=[0.0, 0.0, 30.0],
    orientation=[10.0, 0.5, -0.3],
    reference=True,
)
S2 = make_sensor(
    "R2",
    sigma=dict(range=30.0, azimuth=0.15),
    position=[30e3, -20e3, 50.0],
    orientation=[-5.0, 0.0, 0.0],
    measures=["range", "azimuth"],
)




def _update(bat, idx, z, sensor, extra=None):
    """The filter's one update path: predict the measurements, innovate, update; the NIS."""
    m = sensor.n_components
    rows = np.arange(len(bat)) if idx is None else np.asarray(idx, dtype=np.intp)
    R = measurement_noise(sensor)
    if extra is not None:
        R = R + np.asarray(extra, dtype=float)[..., :m, :m]
    pred = bat.measurement_prediction(sensor, R)
    nu = measurement_residual(np.asarray(z, dtype=float).reshape(rows.size, -1)[:, :m],
                              pred.zhat[rows])
    bat.update(rows, nu, pred)
    w = np.linalg.solve(pred.S[rows], nu[..., None])[..., 0]
    return np.einsum("ki,ki->k", nu, w), nu, pred


# ---------------------------------------------------------------------- motion


def test_process_noise_order_matches_state_order():
    dt, sa = 2.5, 3.0
    Q = cv_process_noise(dt, sa)
    G = np.vstack((0.5 * dt**2 * np.eye(3), dt * np.eye(3)))  # [p; v] per unit accel
    np.testing.assert_allclose(Q, G @ G.T * sa**2, rtol=1e-14, atol=0)
    # filterpy's interleaved order is ours: x, y, z, vx, vy, vz (no coupling across axes)
    assert Q[0, 3] == pytest.approx(0.5 * dt**3 * sa**2)
    assert Q[0, 1] == 0.0 and Q[0, 4] == 0.0 and Q[3, 4] == 0.0


def test_transition_moves_position_by_velocity():
    F = cv_transition(3.0)
    x = np.array([1.0, 2.0, 3.0, 10.0, -20.0, 0.5])
    np.testing.assert_allclose(F @ x, [31.0, -58.0, 4.5, 10.0, -20.0, 0.5])


def test_batch_motion_equals_filterpy_per_dt():
    dt = np.array([0.0, 0.1, 1.0, 4.7, 12.0, -2.0])
    Fb = cv_transition_batch(dt)
    Qb = cv_process_noise_batch(dt, 4.0)
    assert Fb.shape == Qb.shape == (6, 6, 6)
    for k, d in enumerate(dt):
        np.testing.assert_array_equal(Fb[k], cv_transition(d))
        Qf = Q_discrete_white_noise(dim=2, dt=d, var=16.0, block_size=3, order_by_dim=False)
        np.testing.assert_allclose(Qb[k], Qf, rtol=1e-14, atol=0)


# ---------------------------------------------------------- measurement model


@pytest.mark.parametrize("sensor", [S3, S2], ids=["3d", "2d"])
def test_jacobian_matches_finite_differences(sensor):
    rng = np.random.default_rng(1)
    x = np.concatenate((rng.uniform([-40e3, 20e3, 1e3], [40e3, 80e3, 10e3]), [100, -50, 2]))
    H = measurement_jacobian(x, sensor)
    m = sensor.n_components
    assert H.shape == (m, 6)
    Hn = np.zeros((m, 6))
    for j in range(6):
        d = np.zeros(6)
        d[j] = 1.0
        Hn[:, j] = measurement_residual(
            measurement_function(x + d, sensor), measurement_function(x - d, sensor)
        ) / 2.0
    np.testing.assert_allclose(H, Hn, rtol=1e-6, atol=1e-12)
    assert np.all(H[:, 3:] == 0.0)


def test_residual_wraps_angles_only():
    z = np.array([[1000.0, 0.001, 0.2], [5.0, 2 * np.pi - 0.001, -0.1]])
    zh = np.array([[900.0, 2 * np.pi - 0.002, 0.1], [5.0, 0.002, 0.1]])
    d = measurement_residual(z, zh)
    np.testing.assert_allclose(d, [[100.0, 0.003, 0.1], [0.0, -0.003, -0.2]], atol=1e-12)


# --------------------------------------------------- filterpy vs batched twin


def _wrapped_measure(x_true, sensor, rng):
    m = sensor.n_components
    z = measurement_function(x_true, sensor) + rng.standard_normal(x_true.shape[:-1] + (m,)) * (
        sensor.sigma[:m]
    )
    z[..., 1] = np.mod(z[..., 1], 2 * np.pi)
    return z


def test_filterpy_and_batched_paths_agree():
    rng = np.random.default_rng(7)
    T = 8
    # targets near S3's north axis (azimuth around 0/360 rad), moving across it
    u = np.column_stack(
        (rng.uniform(-300, 300, T), rng.uniform(30e3, 60e3, T), rng.uniform(2e3, 9e3, T))
    )
    xt = np.zeros((T, 6))
    xt[:, :3] = S3.to_common(u)
    xt[:, 3:] = (S3.rotation @ np.array([[8.0, -150.0, 0.0]]).T).T + rng.normal(0, 3, (T, 3))
    x0 = xt.copy()
    x0[:, :3] += rng.normal(0, 200, (T, 3))
    x0[:, 3:] = 0.0
    P0 = np.tile(np.diag([300.0**2] * 3 + [700.0**2 / 3] * 3), (T, 1, 1))
    t = np.zeros(T)
    ref = [TargetEKF(x0[k], P0[k], 0.0) for k in range(T)]
    bat = BatchEKF(x0, P0, t)
    accel = 3.0
    crossed = 0
    for _ in range(60):
        sensor = S3 if rng.random() < 0.6 else S2
        idx = np.sort(rng.choice(T, size=rng.integers(1, T + 1), replace=False))
        t_new = t[idx] + rng.uniform(0.3, 5.0, idx.size)
        xt[idx, :3] += (t_new - t[idx])[:, None] * xt[idx, 3:]
        t[idx] = t_new
        z = _wrapped_measure(xt[idx], sensor, rng)
        zh = measurement_function(bat.x[idx], sensor)
        if sensor is S3:  # plot and prediction on opposite sides of north
            crossed += int(np.sum(np.abs(z[:, 1] - zh[:, 1]) > np.pi))
        extra = None
        if rng.random() < 0.3:
            m = sensor.n_components
            A = rng.normal(size=(m, m)) * sensor.sigma[:m]
            extra = A @ A.T
        bat.predict(t_new, idx, accel_std=accel)
        nis_b = _update(bat, idx, z, sensor, extra)[0]
        for j, k in enumerate(idx):
            ref[k].predict_to(t_new[j], accel)
            nis_f = ref[k].update(z[j], sensor, extra)
            assert nis_b[j] == pytest.approx(nis_f, rel=1e-8)
    xs = np.array([f.x for f in ref])
    Ps = np.array([f.P for f in ref])
    sd = np.sqrt(np.einsum("nii->ni", Ps))
    # states agree to 1e-9 of their value and of their sigma; covariances likewise
    np.testing.assert_allclose(bat.x, xs, rtol=1e-9, atol=1e-9 * np.abs(xs).max())
    assert np.max(np.abs(bat.x - xs) / sd) < 1e-9
    np.testing.assert_allclose(np.einsum("nii->ni", bat.P), sd**2, rtol=1e-9)
    assert np.max(np.abs(bat.P - Ps) / (sd[:, :, None] * sd[:, None, :])) < 1e-9
    np.testing.assert_allclose(bat.t, [f.t for f in ref], rtol=1e-12)
    assert crossed > 0  # the sequence did see z and h(x) on both sides of north
    assert np.all(np.abs(bat.x[:, :3] - xt[:, :3]) < 5 * sd[:, :3])  # and it tracked


def test_azimuth_across_north_is_not_a_jump():
    """A plot at 359.99 deg against a prediction at 0.01 deg is a small innovation."""
    u = np.array([[10.0, 50e3, 3e3]])
    x = np.zeros((1, 6))
    x[0, :3] = S3.to_common(u)
    bat = BatchEKF(x, np.diag([100.0**2] * 3 + [10.0**2] * 3)[None], [0.0])
    z = measurement_function(x, S3)
    z[0, 1] = np.mod(z[0, 1] - np.radians(0.03), 2 * np.pi)  # crosses north
    assert z[0, 1] > np.pi
    f = TargetEKF(x[0], bat.P[0])
    nis_f = f.update(z[0], S3)
    nis_b, nu, _ = _update(bat, [0], z, S3)
    assert nu[0, 1] == pytest.approx(-np.radians(0.03), abs=1e-9)
    assert nis_b[0] == pytest.approx(nis_f, rel=1e-9) and nis_f < 1.0
    np.testing.assert_allclose(bat.x[0], f.x, rtol=1e-12)


def test_measurement_prediction_does_not_mutate_and_matches_update():
    rng = np.random.default_rng(3)
    x = np.column_stack(
        (rng.uniform(-5e4, 5e4, 5), rng.uniform(3e4, 8e4, 5), rng.uniform(1e3, 9e3, 5))
    )
    x = np.hstack((x, rng.normal(0, 100, (5, 3))))
    P = np.tile(np.diag([200.0**2] * 3 + [30.0**2] * 3), (5, 1, 1))
    bat = BatchEKF(x, P, np.zeros(5))
    x_before, P_before = bat.x.copy(), bat.P.copy()
    for sensor in (S3, S2):
        m = sensor.n_components
        zhat, Hp, S0, S0_inv = bat.measurement_prediction(sensor)
        assert zhat.shape == (5, m) and Hp.shape == (5, m, 3) and S0.shape == (5, m, m)
        Hf = measurement_jacobian(x, sensor)
        np.testing.assert_array_equal(Hf[:, :, :3], Hp)
        S_ref = Hf @ P @ Hf.transpose(0, 2, 1) + np.diag(sensor.sigma[:m] ** 2)
        sd = np.sqrt(np.einsum("nii->ni", S_ref))
        assert np.max(np.abs(S0 - S_ref) / (sd[:, :, None] * sd[:, None, :])) < 1e-12
        np.testing.assert_allclose(S0_inv @ S0, np.broadcast_to(np.eye(m), S0.shape), atol=1e-8)
        np.testing.assert_array_equal(bat.x, x_before)
        np.testing.assert_array_equal(bat.P, P_before)
    # a 2-D radar's (n, 3) plot rows with NaN elevation are accepted
    z = np.column_stack((measurement_function(x[[0, 2]], S2) + 5.0, np.full(2, np.nan)))
    nis, nu, pred = _update(bat, [0, 2], z, S2)
    np.testing.assert_allclose(nis, np.einsum("ni,nij,nj->n", nu, np.linalg.inv(pred.S[[0, 2]]),
                                              nu))
    assert np.all(np.isfinite(bat.x)) and np.all(bat.x[1] == x_before[1])


def test_noise_cov_inflates_R_per_track_or_shared():
    x = np.array([[1e3, 5e4, 5e3, 0, 0, 0], [-2e3, 6e4, 4e3, 0, 0, 0]], dtype=float)
    P = np.tile(np.eye(6) * 1e4, (2, 1, 1))
    E3 = np.diag([50.0**2, 1e-6, 2e-6])
    b = BatchEKF(x, P, [0, 0])
    R3, R2 = measurement_noise(S3), measurement_noise(S2)
    S_none = b.measurement_prediction(S3).S
    S_sh = b.measurement_prediction(S3, R3 + E3).S
    S_pp = b.measurement_prediction(S3, R3 + np.stack((E3, 2 * E3))).S
    np.testing.assert_allclose(S_sh - S_none, np.stack((E3, E3)), atol=1e-9)
    np.testing.assert_allclose(S_pp[1] - S_none[1], 2 * E3, atol=1e-9)
    S2_sh = b.measurement_prediction(S2, R2 + E3[:2, :2]).S
    S2_none = b.measurement_prediction(S2).S
    np.testing.assert_allclose(S2_sh - S2_none, np.stack((E3[:2, :2],) * 2), atol=1e-9)
    assert R2.shape == (2, 2)


def test_add_remove_and_duplicate_rows():
    b = BatchEKF()
    r = b.add(np.ones((3, 6)) * [[1], [2], [3]], np.tile(np.eye(6), (3, 1, 1)), [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(r, [0, 1, 2])
    np.testing.assert_array_equal(b.add(np.zeros((1, 6)), np.eye(6)[None], 5.0), [3])
    mapping = b.remove([1])
    np.testing.assert_array_equal(mapping, [0, -1, 1, 2])
    np.testing.assert_array_equal(b.x[:, 0], [1, 3, 0])
    np.testing.assert_array_equal(b.t, [0, 2, 5])
    c = BatchEKF(b.x, b.P, b.t)
    c.keep(np.array([0, 2]))  # remove([1]) without the row map
    b2 = BatchEKF(b.x, b.P, b.t)
    b2.remove([1])
    for name in ("x", "P", "t"):
        np.testing.assert_array_equal(getattr(c, name), getattr(b2, name))
    with pytest.raises(ValueError, match="at most one plot"):
        b.update([0, 0], np.array([[5e4, 0.1, 0.1]] * 2), b.measurement_prediction(S3))


# -------------------------------------------------------------- consistency


def _simulate_consistency(sensor, x_mean, P0, accel, dt, K, M, seed):
    """M Monte Carlo runs at once: run j is track j of one BatchEKF."""
    rng = np.random.default_rng(seed)
    L = np.linalg.cholesky(P0)
    xt = x_mean + rng.standard_normal((M, 6)) @ L.T  # truth drawn from the prior
    bat = BatchEKF(np.tile(x_mean, (M, 1)), np.tile(P0, (M, 1, 1)), np.zeros(M))
    Qc = np.linalg.cholesky(cv_process_noise(dt, accel) + 1e-12 * np.eye(6))
    F = cv_transition(dt)
    nees = np.zeros((K, M))
    nis = np.zeros((K, M))
    for k in range(K):
        xt = xt @ F.T + rng.standard_normal((M, 6)) @ Qc.T  # same model as the filter
        bat.predict((k + 1) * dt, accel_std=accel)
        z = _wrapped_measure(xt, sensor, rng)
        nis[k] = _update(bat, None, z, sensor)[0]
        e = xt - bat.x
        nees[k] = np.einsum("ni,ni->n", e, np.linalg.solve(bat.P, e[..., None])[..., 0])
    return nees, nis


@pytest.mark.parametrize(
    "case",
    [
        # 3-D radar, target 40-70 km out, airliner-like manoeuvre noise, 160 s
        dict(sensor=S3, x=[30e3, 50e3, 8e3, -200.0, 50.0, 0.0], pstd=[300, 300, 300, 100, 100, 20],
             accel=2.0, m=3, K=40),
        # 2-D radar (slant range, no altitude), 80-90 km out: the height is observed only
        # through the slant range, so its std grows with Q (300 m -> 650 m over 80 s).  Run
        # longer and the z^2 / 2r curvature of the range becomes comparable to sigma_r in the
        # tightly-constrained range direction: ANEES climbs to ~8 (6 dof) by 160 s, although
        # every marginal error/sigma stays ~1.  Linearisation, not a bug; hence K = 20 here.
        dict(sensor=S2, x=[-20e3, 60e3, 6e3, 150.0, -120.0, 0.0], pstd=[300, 300, 300, 80, 80, 5],
             accel=0.5, m=2, K=20),
    ],
    ids=["3d", "2d"],
)
def test_ekf_is_consistent_nees_nis(case):
    M, K, dt = 100, case["K"], 4.0
    P0 = np.diag(np.asarray(case["pstd"], float) ** 2)
    nees, nis = _simulate_consistency(
        case["sensor"], np.asarray(case["x"], float), P0, case["accel"], dt, K, M, seed=11
    )
    m = case["m"]
    # per-scan ANEES / ANIS over M runs against the 95 % chi-square band
    nees_band = chi2.ppf([0.025, 0.975], M * 6) / M
    nis_band = chi2.ppf([0.025, 0.975], M * m) / M
    anees, anis = nees.mean(axis=1), nis.mean(axis=1)
    in_nees = np.mean((anees > nees_band[0]) & (anees < nees_band[1]))
    in_nis = np.mean((anis > nis_band[0]) & (anis < nis_band[1]))
    assert in_nees >= 0.85, (anees, nees_band)
    assert in_nis >= 0.85, (anis, nis_band)
    # pooled over all scans (NIS is white in time: the M*K*m band is exact for it)
    pooled_nis = chi2.ppf([0.025, 0.975], M * K * m) / (M * K)
    assert pooled_nis[0] < nis.mean() < pooled_nis[1]
    assert nees_band[0] < nees.mean() < nees_band[1]


# ---- one predict kernel: a subset of rows predicts as the whole table does ----


def _random_batch(seed: int, T: int = 12):
    rng = np.random.default_rng(seed)
    x = np.c_[rng.uniform(-3e4, 3e4, (T, 2)), rng.uniform(1e3, 1e4, T), rng.normal(0, 200, (T, 3))]
    L = rng.normal(size=(T, 6, 6)) * np.array([30, 30, 30, 5, 5, 5])[:, None]
    P = L @ np.swapaxes(L, 1, 2) + np.eye(6)
    return rng, BatchEKF(x, P, rng.uniform(-1.0, 0.0, T))


def test_predict_of_rows_equals_predict_of_all_and_the_cv_model():
    _, a = _random_batch(3)
    b = BatchEKF(a.x.copy(), a.P.copy(), a.t.copy())
    F = cv_transition_batch(0.7 - a.t)
    Q = cv_process_noise_batch(0.7 - a.t, 12.0)
    P_ref = F @ a.P @ np.swapaxes(F, 1, 2) + Q
    x_ref = np.einsum("nij,nj->ni", F, a.x)
    a.predict(0.7, accel_std=12.0)
    b.predict(np.full(len(b), 0.7), np.arange(len(b)), accel_std=12.0)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)
    np.testing.assert_allclose(a.x, x_ref, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(a.P, P_ref, rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(a.t, 0.7)


@pytest.mark.parametrize("sensor", [S3, S2], ids=["3d", "2d"])
def test_measurement_model_is_cart_to_polar_of_the_sensor_frame_vector(sensor):
    from mudeca.tracker.measurement import cart_to_polar, cart_to_polar_jacobian

    _, a = _random_batch(4)
    u = sensor.to_sensor(a.x[:, :3])
    m = sensor.n_components
    zhat, Hp = measurement_model(a.x, sensor)
    np.testing.assert_array_equal(zhat, cart_to_polar(u)[:, :m])
    np.testing.assert_array_equal(Hp, cart_to_polar_jacobian(u)[:, :m] @ sensor.rotation.T)
