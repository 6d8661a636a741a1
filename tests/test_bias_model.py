"""The linearised pair model and its normal equations against independent computations.

Truth here: numpy's dense inverse and Cholesky, an explicit stacked
least-squares solve of the paper's eq. (17), the two-sensor pair formula of
contract section 2 computed densely per pair, and finite differences of the
common-frame point with respect to the bias.
"""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.bias.alignment import align
from mudeca.bias.model import cholesky3, group_factors, inv3, iter_factors, pair_factors
from mudeca.bias.solve import normal_equations
from mudeca.tracker.plots import plot_geometry
from mudeca.tracker.sensors import SensorSet, make_sensor
from tests.synthetic import _paths, _plots


def _sensors(n=3):
    sig = dict(range=20.0, azimuth=0.1, elevation=0.12)
    ss = [make_sensor("R0", sigma=sig, position=[0, 0, 10], reference=True)]
    for k in range(1, n):
        ss.append(make_sensor(f"R{k}", sigma=dict(range=10.0 * k, azimuth=0.15, elevation=0.1),
                              position=[30000.0 * k, 5000.0 * k, 30.0],
                              orientation=[5.0 * k, 1.0, -0.5 * k]))
    return SensorSet(tuple(ss))


def _noisy(sensors, n_targets=4, seed=0):
    return _plots(sensors, _paths(n_targets, t=np.arange(50.0)), [np.zeros(3)] * len(sensors),
                  noise=True, seed=seed)


def test_inv3_matches_numpy():
    rng = np.random.default_rng(1)
    M = rng.normal(size=(200, 3, 3)) + 3 * np.eye(3)
    np.testing.assert_allclose(inv3(M), np.linalg.inv(M), rtol=1e-10, atol=1e-12)


def test_cholesky3_matches_numpy():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(50, 3, 3))
    C = X @ X.transpose(0, 2, 1) + 0.1 * np.eye(3)
    l00, l10, l20, l11, l21, l22 = cholesky3(C.transpose(1, 2, 0))
    L = np.linalg.cholesky(C)
    np.testing.assert_allclose(np.stack([l00, l10, l20, l11, l21, l22], 1),
                               L[:, [0, 1, 2, 1, 2, 2], [0, 0, 0, 1, 1, 2]], rtol=1e-10)


def _member_inputs(sensors, plots, lab):
    al = align(plots.time, plots.sensor, lab, len(sensors))
    geom = plot_geometry(plots, sensors)
    i = al.i0[:, 1]
    r = al.i0[:, 0]
    y = [geom.qc[:, r], geom.qc[:, i]]
    A = [None, geom.Ac[:, :, i]]
    C = [geom.Cc[:, :, r], geom.Cc[:, :, i]]
    return al, geom, y, A, C


@pytest.mark.parametrize("gls", [True, False])
def test_group_elimination_equals_pair_formula_for_two_sensors(gls):
    """Eliminating the target position from two points is the contract's pair model."""
    sensors = _sensors(2)
    plots, lab = _noisy(sensors)
    _, _, y, A, C = _member_inputs(sensors, plots, lab)
    Lp, Rp, rp, Kp, _ = pair_factors([y[1], y[0]], [A[1], A[0]], [C[1], C[0]], gls)
    Lg, Rg, rg, Kg, _ = group_factors(y, A, C, gls)
    Hp = np.einsum("mpg,mqg->pq", Lp, Rp)
    Hg = np.einsum("mpg,mqg->pq", Lg, Rg)
    gp = np.einsum("mpg,mg->p", Lp, rp)
    gg = np.einsum("mpg,mg->p", Lg, rg)
    # GLS: identical; LS: the pair form uses W = I, the elimination W = I/2 (same estimate)
    k = 1.0 if gls else 2.0
    np.testing.assert_allclose(k * Hg, Hp, rtol=1e-7, atol=1e-12 * np.abs(Hp).max())
    np.testing.assert_allclose(k * gg, gp, rtol=1e-6, atol=1e-9 * np.abs(gp).max())
    if not gls:
        Kpp = np.einsum("mpg,mqg->pq", Kp, Kp)
        Kgg = np.einsum("mpg,mqg->pq", Kg, Kg)
        np.testing.assert_allclose(4 * Kgg, Kpp, rtol=1e-7, atol=1e-12 * np.abs(Kpp).max())


def test_single_pass_ls_is_the_papers_equation_17():
    """X = (A^T A)^-1 A^T B over the stacked pairs, with A = R_i J_i and B the point difference."""
    sensors = _sensors(2)
    plots, lab = _noisy(sensors)
    al, geom, *_ = _member_inputs(sensors, plots, lab)
    ne = normal_equations(plots, plots.z, al, sensors, "ls")
    X_ours = np.linalg.solve(ne.H, ne.g)
    i, r = al.i0[:, 1], al.i0[:, 0]
    A = geom.A[i].reshape(-1, 3)
    B = (geom.q[i] - geom.q[r]).reshape(-1)
    X_paper, *_ = np.linalg.lstsq(A, B, rcond=None)
    np.testing.assert_allclose(X_ours, X_paper, rtol=1e-9)


def test_A_moves_the_point_as_the_bias_does():
    """B(mu) ~ A mu: the common-frame point of z - mu differs from that of z by -A mu."""
    sensors = _sensors(2)
    plots, _ = _noisy(sensors)
    geom = plot_geometry(plots, sensors)
    mu = np.array([1.0, 1e-5, -1e-5])
    geom2 = plot_geometry(plots, sensors, plots.z - mu)
    np.testing.assert_allclose(geom.q - geom2.q, np.einsum("nij,j->ni", geom.A, mu),
                               rtol=0, atol=1e-3)


def test_gls_information_is_pair_fisher_information():
    """Per pair, H = A^T (C_i + C_r)^-1 A and g = A^T (C_i + C_r)^-1 B computed densely."""
    sensors = _sensors(2)
    plots, lab = _noisy(sensors, n_targets=1)
    al, geom, *_ = _member_inputs(sensors, plots, lab)
    (f,) = list(iter_factors(plots, plots.z, al, sensors, "gls"))
    H, g = f.group_H(), f.group_g()
    for k in range(len(al)):
        i, r = al.i0[k, 1], al.i0[k, 0]
        W = np.linalg.inv(geom.C[i] + geom.C[r])
        np.testing.assert_allclose(H[k], geom.A[i].T @ W @ geom.A[i], rtol=1e-8)
        np.testing.assert_allclose(g[k], geom.A[i].T @ W @ (geom.q[i] - geom.q[r]), rtol=1e-6,
                                   atol=1e-12)


def test_chunking_does_not_change_the_sums():
    sensors = _sensors(3)
    plots, lab = _noisy(sensors, n_targets=6)
    al = align(plots.time, plots.sensor, lab, 3)
    big = list(iter_factors(plots, plots.z, al, sensors, "gls"))
    small = list(iter_factors(plots, plots.z, al, sensors, "gls", chunk=7))
    assert len(small) > len(big)
    Hb = sum(np.einsum("mpg,mqg->pq", f.L, f.R) for f in big if f.slots.size == 6)
    Hs = sum(np.einsum("mpg,mqg->pq", f.L, f.R) for f in small if f.slots.size == 6)
    np.testing.assert_allclose(Hs, Hb, rtol=1e-10)


@pytest.mark.parametrize("weighting", ["gls", "ls"])
def test_solve_pairs_matches_dense_weighted_least_squares(weighting):
    rng = np.random.default_rng(3)
    G = 500
    A = rng.normal(size=(G, 3, 3)) * [1.0, 1e4, 1e4]
    X = rng.normal(size=(G, 3, 3))
    cov = X @ X.transpose(0, 2, 1) * 100 + np.eye(3)
    x_true = np.array([100.0, 0.01, -0.005])
    noise = np.einsum("gij,gj->gi", np.linalg.cholesky(cov), rng.normal(size=(G, 3)))
    B = np.einsum("gij,j->gi", A, x_true) + noise
    from mudeca.bias.model import solve_pairs

    x, P = solve_pairs(A, B, cov, weighting)
    W = np.linalg.inv(cov) if weighting == "gls" else np.broadcast_to(np.eye(3), (G, 3, 3))
    H = np.einsum("gji,gjk,gkl->il", A, W, A)
    gg = np.einsum("gji,gjk,gk->i", A, W, B)
    np.testing.assert_allclose(x, np.linalg.solve(H, gg), rtol=1e-8)
    if weighting == "gls":
        np.testing.assert_allclose(P, np.linalg.inv(H), rtol=1e-8)


def test_shared_noise_covariance_is_H_without_sharing_and_larger_with_it():
    """Synchronous pairs share no plot: K = sum A^T W A.  Interpolated asynchronous pairs
    share plots between neighbouring groups, and K exceeds H by the correlation."""
    from mudeca.bias.model import shared_noise_covariance

    sensors = _sensors(2)
    plots, lab = _noisy(sensors)
    al = align(plots.time, plots.sensor, lab, 2)
    H = normal_equations(plots, plots.z, al, sensors, "gls").H
    K = shared_noise_covariance(plots, plots.z, al, sensors, "gls")
    np.testing.assert_allclose(K, H, rtol=1e-8, atol=1e-10 * np.abs(H).max())
    shifted = plots.time + np.where(plots.sensor == 1, 0.5, 0.0)  # half-period offset
    from mudeca.tracker.plots import PlotArrays

    asyn = PlotArrays(shifted, plots.sensor, plots.z, plots.altitude, plots.row)
    al2 = align(asyn.time, asyn.sensor, lab, 2)
    H2 = normal_equations(asyn, asyn.z, al2, sensors, "gls").H
    K2 = shared_noise_covariance(asyn, asyn.z, al2, sensors, "gls")
    ratio = np.diag(np.linalg.inv(H2) @ K2 @ np.linalg.inv(H2)) / np.diag(np.linalg.inv(H2))
    assert np.all(ratio > 1.05), ratio
