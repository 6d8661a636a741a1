"""The linearised pair model and its normal equations against independent computations.

Truth here: numpy's dense inverse, an explicit stacked least-squares solve of
the paper's eq. (17), the two-sensor pair formula of contract section 2, and
finite differences of the common-frame point with respect to the bias.
"""

from __future__ import annotations

import numpy as np
import pytest

from bias.alignment import align
from bias.model import _group_terms, _pair_terms, group_information, inv3
from tracker.measurement import cart_to_polar
from tracker.plots import PlotArrays, plot_geometry
from tracker.sensors import SensorSet, make_sensor


def _sensors(n=3):
    sig = dict(range=20.0, azimuth=0.1, elevation=0.12)
    ss = [make_sensor("R0", sigma=sig, position=[0, 0, 10], reference=True)]
    for k in range(1, n):
        ss.append(make_sensor(f"R{k}", sigma=dict(range=10.0 * k, azimuth=0.15, elevation=0.1),
                              position=[30000.0 * k, 5000.0 * k, 30.0],
                              orientation=[5.0 * k, 1.0, -0.5 * k]))
    return SensorSet(tuple(ss))


def _synchronous_plots(sensors, n_targets=4, n_times=50, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for tgt in range(n_targets):
        p0 = rng.uniform([-20e3, 20e3, 2e3], [60e3, 80e3, 10e3])
        v = rng.uniform([-200, -200, -5], [200, 200, 5])
        t = np.arange(n_times, dtype=float)
        q = p0 + np.outer(t, v)
        for s, sen in enumerate(sensors):
            z = cart_to_polar(sen.to_sensor(q))
            z = z + rng.normal(size=z.shape) * sen.sigma
            rows.append((t, np.full(t.size, s), z, np.full(t.size, tgt)))
    t, s, z, lab = (np.concatenate(x) for x in zip(*rows, strict=True))
    z[:, 1] = np.mod(z[:, 1], 2 * np.pi)
    return PlotArrays.from_arrays(t, s, z), lab


def test_inv3_matches_numpy():
    rng = np.random.default_rng(1)
    M = rng.normal(size=(200, 3, 3)) + 3 * np.eye(3)
    np.testing.assert_allclose(inv3(M), np.linalg.inv(M), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("gls", [True, False])
def test_group_elimination_equals_pair_formula_for_two_sensors(gls):
    """Eliminating the target position from two points is the contract's pair model."""
    sensors = _sensors(2)
    plots, lab = _synchronous_plots(sensors)
    al = align(plots.time, plots.sensor, lab, 2)
    geom = plot_geometry(plots, sensors)
    members = (0, 1)
    ys = [geom.q[al.i0[:, s]] for s in members]
    Cs = [geom.C[al.i0[:, s]] for s in members]
    As = [np.zeros((len(al), 3, 3)), geom.A[al.i0[:, 1]]]
    Hp, gp, Kp, _ = _pair_terms([ys[1], ys[0]], [As[1], As[0]], [Cs[1], Cs[0]], gls)
    Hg, gg, Kg, _ = _group_terms(ys, As, Cs, gls)
    if gls:
        np.testing.assert_allclose(Hg, Hp, rtol=1e-7)
        np.testing.assert_allclose(gg, gp, rtol=1e-7, atol=1e-9 * np.abs(gp).max())
    else:
        # LS: the pair formula uses W = I, the elimination W = I/2; the estimate is the same
        np.testing.assert_allclose(2 * Hg, Hp, rtol=1e-9)
        np.testing.assert_allclose(2 * gg, gp, rtol=1e-9, atol=1e-9 * np.abs(gp).max())
        np.testing.assert_allclose(4 * Kg, Kp, rtol=1e-9)


def test_single_pass_ls_is_the_papers_equation_17():
    """X = (A^T A)^-1 A^T B over the stacked pairs, with A = R_i J_i and B the point difference."""
    sensors = _sensors(2)
    plots, lab = _synchronous_plots(sensors)
    al = align(plots.time, plots.sensor, lab, 2)
    geom = plot_geometry(plots, sensors)
    (info,) = group_information(geom, al, sensors, "ls")
    X_ours = np.linalg.solve(info.H.sum(0), info.g.sum(0))
    i, r = al.i0[:, 1], al.i0[:, 0]
    A = geom.A[i].reshape(-1, 3)
    B = (geom.q[i] - geom.q[r]).reshape(-1)
    X_paper, *_ = np.linalg.lstsq(A, B, rcond=None)
    np.testing.assert_allclose(X_ours, X_paper, rtol=1e-9)


def test_A_moves_the_point_as_the_bias_does():
    """B(mu) ~ A mu: the common-frame point of z - mu differs from that of z by -A mu."""
    sensors = _sensors(2)
    plots, _ = _synchronous_plots(sensors)
    geom = plot_geometry(plots, sensors)
    mu = np.array([1.0, 1e-5, -1e-5])
    z2 = plots.z - mu
    geom2 = plot_geometry(plots, sensors, z2)
    np.testing.assert_allclose(geom.q - geom2.q, np.einsum("nij,j->ni", geom.A, mu),
                               rtol=0, atol=1e-3)


def test_gls_information_is_pair_fisher_information():
    """For a pair, H = A^T (C_i + C_r)^-1 A computed densely."""
    sensors = _sensors(2)
    plots, lab = _synchronous_plots(sensors, n_targets=1, n_times=5)
    al = align(plots.time, plots.sensor, lab, 2)
    geom = plot_geometry(plots, sensors)
    (info,) = group_information(geom, al, sensors, "gls")
    for g in range(len(al)):
        i, r = al.i0[g, 1], al.i0[g, 0]
        W = np.linalg.inv(geom.C[i] + geom.C[r])
        np.testing.assert_allclose(info.H[g], geom.A[i].T @ W @ geom.A[i], rtol=1e-8)
