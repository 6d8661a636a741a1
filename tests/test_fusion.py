"""Plot fusion (bias.fusion) against independent truth built here.

Truth: known straight-line target paths, known polar biases and Gaussian noise,
observed through ``make_sensor`` + ``cart_to_polar`` (no scenario simulator).
Independent references: numpy's dense inverse for the fusion formula, the
rotation-invariant trace ``tr C = s_r^2 + (r cos e s_a)^2 + (r s_e)^2`` for the
weights of ref. [30], and the biased measurement model evaluated at the truth
for the reference radar's own systematic error.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from mudeca.bias.fusion import (
    FusedPlots,
    dynamic_weighted_fusion,
    weighted_fusion,
)
from mudeca.bias.solve import compensate
from mudeca.scenarios.evaluation.fused import truth_at
from mudeca.tracker.measurement import cart_to_polar, polar_to_cart
from mudeca.tracker.plots import PlotArrays, plot_geometry
from mudeca.tracker.sensors import SensorSet, make_sensor

DEG = np.pi / 180.0


class Truth:
    """Straight-line target paths ``p0 + v t``, sampled densely for ``truth_at``."""

    def __init__(self, p0: np.ndarray, v: np.ndarray, t_end: float):
        self.p0, self.v = np.atleast_2d(p0), np.atleast_2d(v)
        t = np.arange(0.0, t_end + 1.0, 1.0)
        K = len(self.p0)
        self.t = np.tile(t, K)
        self.lab = np.repeat(np.arange(K), t.size)
        self.xyz = self.p0[self.lab] + self.v[self.lab] * self.t[:, None]

    def at(self, t: np.ndarray, lab: np.ndarray) -> np.ndarray:
        return self.p0[lab] + self.v[lab] * np.asarray(t)[:, None]


def observe(sensors, truth, spec, seed):
    """Plots of every target: spec[s] = (period, phase, bias (m, deg, deg), keep(t) or None)."""
    rng = np.random.default_rng(seed)
    T, S, Z, L = [], [], [], []
    t_end = truth.t.max() - 1.0
    for s, (period, phase, bias, keep) in enumerate(spec):
        sen = sensors[s]
        t = np.arange(phase, t_end, period)
        for k in range(len(truth.p0)):
            tt = t if keep is None else t[keep(t, k)]
            z = cart_to_polar(sen.to_sensor(truth.at(tt, np.full(tt.size, k))))
            z = z + np.array([bias[0], bias[1] * DEG, bias[2] * DEG])
            z = z + rng.normal(size=z.shape) * sen.sigma
            T.append(tt)
            S.append(np.full(tt.size, s))
            Z.append(z)
            L.append(np.full(tt.size, k))
    z = np.concatenate(Z)
    z[:, 1] = np.mod(z[:, 1], 2 * np.pi)
    return PlotArrays.from_arrays(np.concatenate(T), np.concatenate(S), z), np.concatenate(L)


def errors(fused: FusedPlots, truth: Truth) -> np.ndarray:
    return fused.x - truth_at(fused.time, fused.label, truth.t, truth.lab, truth.xyz)


def mean_se(e: np.ndarray, lab: np.ndarray, time: np.ndarray, block: int = 10):
    """Mean of ``e`` (rows) and its standard error, by batch means within each target.

    The between-target spread of a position-dependent bias is not noise, so it
    is removed first (each target's mean is subtracted); blocks of ``block``
    consecutive rows absorb the correlation of neighbouring fused rows that
    share an interpolated plot.
    """
    dev2, n_blocks = np.zeros(e.shape[1]), 0
    for k in np.unique(lab):
        ek = e[lab == k][np.argsort(time[lab == k], kind="stable")]
        nb = len(ek) // block
        bm = ek[: nb * block].reshape(nb, block, -1).mean(axis=1)
        dev2 += ((bm - bm.mean(axis=0)) ** 2).sum(axis=0)
        n_blocks += nb - 1
    var_block = dev2 / n_blocks  # variance of a mean of `block` rows
    return e.mean(axis=0), np.sqrt(var_block * block / len(e))


SIG_A = dict(range=15.0, azimuth=0.10, elevation=0.10)
SIG_B = dict(range=30.0, azimuth=0.15, elevation=0.20)


def _separate():
    a = make_sensor("R1", sigma=SIG_A, position=[0.0, 0.0, 20.0], reference=True)
    b = make_sensor("R2", sigma=SIG_B, position=[30e3, -10e3, 40.0], orientation=[10, 0.5, -0.3])
    return SensorSet((a, b))


def _colocated(sig1=SIG_B, sig2=SIG_A):
    """R1 (to be registered) and R2 (reference) on one mast: relative bias = b1 - b2 exactly."""
    r1 = make_sensor("R1", sigma=sig1, position=[0.0, 0.0, 20.0])
    r2 = make_sensor("R2", sigma=sig2, position=[0.0, 0.0, 20.0], reference=True)
    return SensorSet((r1, r2))


def _random_paths(K, seed, speed, t_end):
    rng = np.random.default_rng(seed)
    ang = rng.uniform(0, 2 * np.pi, K)
    rr = rng.uniform(30e3, 60e3, K)
    p0 = np.stack([rr * np.sin(ang), rr * np.cos(ang), rng.uniform(2e3, 9e3, K)], axis=1)
    v = rng.uniform(-1, 1, (K, 3)) * np.array([speed, speed, 0.05 * speed])
    return Truth(p0, v, t_end)


# --------------------------------------------------------------------------------------


def test_unbiased_fusion_is_consistent_and_better_than_either_radar():
    sensors = _separate()
    truth = _random_paths(12, seed=1, speed=250.0, t_end=100.0)
    spec = [(1.0, 0.0, (0, 0, 0), None), (0.4, 0.13, (0, 0, 0), None)]
    plots, lab = observe(sensors, truth, spec, seed=2)
    fused = weighted_fusion(plots, lab, sensors, np.zeros((2, 3)))
    e = errors(fused, truth)
    two = fused.n_sensors == 2
    assert two.sum() > 1000
    eg, Cg = e[two], fused.cov[two]
    nees = np.einsum("fi,fij,fj->f", eg, np.linalg.inv(Cg), eg)
    tol = 4.0 * np.sqrt(2 * 3 / nees.size)
    assert abs(nees.mean() / 3 - 1) < tol, f"NEES/3 = {nees.mean() / 3:.3f} (tol {tol:.3f})"
    # Whitened errors: covariance ~ identity, mean ~ 0.
    L = np.linalg.cholesky(np.linalg.inv(Cg))
    wht = np.einsum("fji,fj->fi", L, eg)
    emp = np.cov(wht.T)
    assert np.allclose(emp, np.eye(3), atol=0.12), f"whitened covariance {np.round(emp, 3)}"
    mean = eg.mean(axis=0)
    se = eg.std(axis=0, ddof=1) / np.sqrt(len(eg))
    assert np.all(np.abs(mean) < 3.5 * se), f"mean {mean} m, se {se} m"
    # Singles (R2 between R1's plots) are consistent too.
    e1 = e[~two]
    nees1 = np.einsum("fi,fij,fj->f", e1, np.linalg.inv(fused.cov[~two]), e1).mean()
    assert abs(nees1 / 3 - 1) < 0.1, f"single-radar NEES/3 = {nees1 / 3:.3f}"
    # More accurate than either radar alone, row by row and empirically.
    geom = plot_geometry(plots, sensors)
    for s in range(2):
        assert np.all(np.trace(Cg, axis1=1, axis2=2)
                      < np.trace(geom.C[fused.i0[two, s]], axis1=1, axis2=2))
    raw = geom.q - truth.at(plots.time, lab)
    mse_f = (eg**2).sum(axis=1).mean()
    for s in range(2):
        mse_s = (raw[plots.sensor == s] ** 2).sum(axis=1).mean()
        assert mse_f < 0.7 * mse_s, f"fused MSE {mse_f:.0f} m^2 vs R{s + 1} alone {mse_s:.0f}"


def test_inverse_covariance_formula_matches_dense_computation():
    sensors = _separate()
    truth = _random_paths(3, seed=4, speed=200.0, t_end=20.0)
    spec = [(1.0, 0.0, (50, 0.2, -0.1), None), (1.0, 0.0, (0, 0, 0), None)]
    plots, lab = observe(sensors, truth, spec, seed=5)
    X = np.array([[50.0, 0.2 * DEG, -0.1 * DEG], [0.0, 0.0, 0.0]])
    fused = weighted_fusion(plots, lab, sensors, X)
    geom = plot_geometry(plots, sensors, compensate(plots, X))
    assert np.all(fused.n_sensors == 2) and np.all(fused.interp_w == 0)
    for f in range(0, len(fused), 7):
        i, j = fused.i0[f]
        Pi, Pj = np.linalg.inv(geom.C[i]), np.linalg.inv(geom.C[j])
        cov = np.linalg.inv(Pi + Pj)
        np.testing.assert_allclose(fused.cov[f], cov, rtol=1e-8)
        np.testing.assert_allclose(fused.x[f], cov @ (Pi @ geom.q[i] + Pj @ geom.q[j]),
                                   rtol=0, atol=1e-6)


def test_fused_plots_carry_the_reference_radars_bias():
    sensors = _colocated()
    b1, b2 = (-120.0, -0.30, 0.25), (40.0, 0.15, 0.10)  # m, deg, deg; R2 is the reference
    truth = _random_paths(8, seed=7, speed=200.0, t_end=60.0)
    spec = [(0.5, 0.2, b1, None), (0.5, 0.0, b2, None)]
    plots, lab = observe(sensors, truth, spec, seed=8)
    X = np.zeros((2, 3))
    X[0] = np.array(b1) - np.array(b2)  # the TRUE relative bias of R1 w.r.t. R2
    X[0, 1:] *= DEG
    fused = weighted_fusion(plots, lab, sensors, X)
    e = errors(fused, truth)
    # The reference radar's own systematic error, mapped to Cartesian at the truth.
    ref = sensors[1]
    tq = truth.at(fused.time, fused.label)
    zb = cart_to_polar(ref.to_sensor(tq)) + np.array([b2[0], b2[1] * DEG, b2[2] * DEG])
    e_ref = ref.to_common(polar_to_cart(zb)) - tq
    m, se = mean_se(e - e_ref, fused.label, fused.time)
    assert np.all(np.abs(m) < 3 * se), f"fused - reference bias: {m} m, se {se} m"
    mf, sef = mean_se(e, fused.label, fused.time)
    mr = e_ref.mean(axis=0)
    assert np.linalg.norm(mf) > 20 * np.linalg.norm(sef), (
        f"fused mean error {mf} m should be the reference's {mr} m, not zero (se {sef})")


DROP_B1, DROP_B2 = (-200.0, 0.80, -0.50), (40.0, 0.15, 0.10)  # m, deg, deg


def _dropout_case(seed=11):
    sensors = _colocated(dict(range=10.0, azimuth=0.05, elevation=0.06),
                         dict(range=8.0, azimuth=0.04, elevation=0.05))
    b1, b2 = DROP_B1, DROP_B2
    # Slowly moving targets (hovering): each one's Cartesian bias is ~constant.
    truth = _random_paths(6, seed=seed, speed=3.0, t_end=100.0)
    t_drop = 50.0
    spec = [(0.2, 0.0, b1, lambda t, k: t < t_drop),  # R1 stops reporting halfway
            (0.1, 0.0, b2, None)]
    plots, lab = observe(sensors, truth, spec, seed=seed + 1)
    X = np.zeros((2, 3))
    X[0] = np.array(b1) - np.array(b2)
    X[0, 1:] *= DEG
    return sensors, truth, plots, lab, X, t_drop


def _jumps(fused, truth, t_drop, window=40.0):
    """Per target: mean fused error after minus before the dropout, and its standard error."""
    e = errors(fused, truth)
    d, se = [], []
    for k in np.unique(fused.label):
        lk = fused.label == k
        before = lk & (fused.time >= t_drop - window) & (fused.time < t_drop)
        after = lk & (fused.time >= t_drop) & (fused.time < t_drop + window)
        mb, sb = mean_se(e[before], fused.label[before], fused.time[before])
        ma, sa = mean_se(e[after], fused.label[after], fused.time[after])
        d.append(ma - mb)
        se.append(np.hypot(sa, sb))
    return np.array(d), np.array(se)


def test_dropout_no_jump_with_compensation_but_jump_without():
    """Paper eq. (2): a radar's dropout moves the weight-averaged bias, unless compensated."""
    sensors, truth, plots, lab, X, t_drop = _dropout_case()
    comp = weighted_fusion(plots, lab, sensors, X)
    d, se = _jumps(comp, truth, t_drop)
    z = d / se
    chi2, dof = float((z**2).sum()), z.size
    # Under "no jump" every d/se is N(0, 1): the pooled chi-square has mean dof, sd sqrt(2 dof).
    assert chi2 < dof + 4 * np.sqrt(2 * dof), (
        f"compensated jumps (m) {np.round(d, 2).tolist()}, se {np.round(se, 2).tolist()}, "
        f"chi2 {chi2:.1f} on {dof} dof")
    assert np.all(np.abs(z) < 4), f"compensated |jump|/se per target/axis {np.round(z, 2)}"
    dyn = dynamic_weighted_fusion(plots, lab, sensors)
    d2, se2 = _jumps(dyn, truth, t_drop)
    z2 = np.linalg.norm(d2, axis=1) / np.linalg.norm(se2, axis=1)
    chi2_dyn = float(((d2 / se2) ** 2).sum())
    assert np.all(z2 > 10) and chi2_dyn > 100 * dof, (
        f"uncompensated |jump| per target {np.round(np.linalg.norm(d2, axis=1), 1)} m, "
        f"|jump|/se {np.round(z2, 1)}, chi2 {chi2_dyn:.0f} on {dof} dof")
    # Eq. (2) quantitatively: before, e = w1 e1 + w2 e2 on fused rows (e2 on R2-only
    # rows); after, e = e2.  Predicted jump per target from the weights and the biases
    # mapped to Cartesian at the truth.
    tq = truth.at(dyn.time, dyn.label)
    eb = []
    for s, b in enumerate((DROP_B1, DROP_B2)):
        zb = cart_to_polar(sensors[s].to_sensor(tq)) + np.array([b[0], b[1] * DEG, b[2] * DEG])
        eb.append(sensors[s].to_common(polar_to_cart(zb)) - tq)
    pred = []
    for k in np.unique(dyn.label):
        before = (dyn.label == k) & (dyn.time >= t_drop - 40.0) & (dyn.time < t_drop)
        wk = dyn.weights[before]
        e_b = wk[:, :1] * eb[0][before] + wk[:, 1:] * eb[1][before]
        pred.append((eb[1][before] - e_b).mean(axis=0))
    pred = np.array(pred)
    assert np.all(np.abs(d2 - pred) < 4 * se2), (
        f"uncompensated jump {np.round(d2, 1).tolist()} m vs eq. (2) {np.round(pred, 1).tolist()}")
    n_comp, n_dyn = np.linalg.norm(d, axis=1), np.linalg.norm(d2, axis=1)
    assert np.all(n_comp < 0.1 * n_dyn), f"|jump| compensated {n_comp} m vs {n_dyn} m"
    # Before the dropout R1 really is fused, after it only R2 reports.
    assert np.all(comp.n_sensors[comp.time >= t_drop + 0.5] == 1)
    assert (comp.n_sensors[comp.time < t_drop] == 2).sum() > 1000


def test_every_plot_is_accounted_for_exactly_once():
    sig = dict(range=20.0, azimuth=0.1, elevation=0.1)
    sensors = SensorSet((
        make_sensor("R1", sigma=sig, position=[0, 0, 10], reference=True),
        make_sensor("R2", sigma=sig, position=[20e3, 5e3, 30]),
        make_sensor("R3", sigma=sig, position=[-15e3, 25e3, 50], orientation=[30, 0, 0]),
    ))
    truth = _random_paths(5, seed=21, speed=220.0, t_end=60.0)
    rng = np.random.default_rng(22)
    miss = {s: rng.uniform(size=(5, 1000)) < 0.15 for s in range(3)}

    def keep(s, extra=None):
        def f(t, k):
            ok = ~miss[s][k, : t.size]
            return ok if extra is None else ok & extra(t, k)
        return f

    spec = [(1.0, 0.0, (0, 0, 0), keep(0)),
            (0.45, 0.2, (30, 0.1, 0), keep(1, lambda t, k: (t < 20) | (t > 35))),
            (2.0, 0.7, (0, -0.2, 0.1), keep(2, lambda t, k: np.full(t.size, k != 3)))]
    plots, lab = observe(sensors, truth, spec, seed=23)
    lab = lab.copy()
    lab[rng.uniform(size=lab.size) < 0.05] = -1  # unassociated plots are not fused
    fused = weighted_fusion(plots, lab, sensors, None)
    N, F = len(plots), len(fused)
    labelled = lab >= 0
    acc = fused.accounted_by
    assert np.all(acc[~labelled] == -1) and np.all((acc[labelled] >= 0) & (acc[labelled] < F))
    counts = np.bincount(acc[labelled], minlength=F)
    assert counts.sum() == labelled.sum() and np.all(counts >= 1)
    # Inputs of each row: the plots in i0/i1.
    rows = np.repeat(np.arange(F), 3)
    for col in (fused.i0.ravel(), fused.i1.ravel()):
        ok = col >= 0
        assert np.all(lab[col[ok]] == fused.label[rows[ok]])
        assert np.all(plots.sensor[col[ok]] == np.tile(np.arange(3), F)[ok])
    used = np.zeros(N, dtype=bool)
    used[fused.i0[fused.i0 >= 0]] = True
    used[fused.i1[fused.i1 >= 0]] = True
    assert np.array_equal(used, labelled)
    # A plot is accounted for by a row it entered.
    r = acc[labelled]
    p = np.flatnonzero(labelled)
    s = plots.sensor[p]
    assert np.all((fused.i0[r, s] == p) | (fused.i1[r, s] == p))
    # Brackets straddle the row time; n_sensors matches the inputs.
    pres = fused.i0 >= 0
    t0 = np.where(pres, plots.time[np.clip(fused.i0, 0, None)], -np.inf)
    t1 = np.where(pres, plots.time[np.clip(fused.i1, 0, None)], np.inf)
    assert np.all((t0 <= fused.time[:, None] + 1e-9) & (fused.time[:, None] <= t1 + 1e-9))
    assert np.array_equal(fused.n_sensors, pres.sum(axis=1))
    assert np.array_equal(fused.sensors_mask, pres)
    assert set(np.unique(fused.n_sensors)) == {1, 2, 3}
    # Single-radar rows: that plot, at its own time, its own point and covariance.
    one = fused.n_sensors == 1
    pi = fused.i0[one].max(axis=1)
    geom = plot_geometry(plots, sensors)
    np.testing.assert_array_equal(fused.time[one], plots.time[pi])
    np.testing.assert_allclose(fused.x[one], geom.q[pi], atol=1e-6)
    np.testing.assert_allclose(fused.cov[one], geom.C[pi], rtol=1e-8, atol=1e-9)
    # Output ordered by time.
    assert np.all(np.diff(fused.time) >= 0)
    # The baseline uses the same grid and accounting.
    dyn = dynamic_weighted_fusion(plots, lab, sensors)
    np.testing.assert_array_equal(dyn.accounted_by, acc)
    np.testing.assert_array_equal(dyn.n_sensors, fused.n_sensors)


def test_dynamic_weights_follow_the_geometry():
    sig = dict(range=20.0, azimuth=0.12, elevation=0.12)
    sensors = SensorSet((
        make_sensor("R1", sigma=sig, position=[0, 0, 10], reference=True),
        make_sensor("R2", sigma=sig, position=[80e3, 0, 10]),
    ))
    # One target flying from near R1 to near R2.
    truth = Truth(np.array([[5e3, 10e3, 6e3]]), np.array([[250.0, 0.0, 0.0]]), 300.0)
    spec = [(1.0, 0.0, (0, 0, 0), None), (1.0, 0.0, (0, 0, 0), None)]
    plots, lab = observe(sensors, truth, spec, seed=31)
    dyn = dynamic_weighted_fusion(plots, lab, sensors)
    w = dyn.weights
    assert w is not None and np.all(dyn.n_sensors == 2)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)
    # Independent: tr C is rotation invariant, s_r^2 + (r cos e s_a)^2 + (r s_e)^2.
    z = plots.z[dyn.i0]  # (F, 2, 3)
    sg = sensors.sigmas
    tr = sg[:, 0] ** 2 + (z[..., 0] * np.cos(z[..., 2]) * sg[:, 1]) ** 2 \
        + (z[..., 0] * sg[:, 2]) ** 2
    expect = (1 / tr) / (1 / tr).sum(axis=1, keepdims=True)
    np.testing.assert_allclose(w, expect, rtol=1e-9)
    rng_ = z[..., 0]
    nearer = np.argmin(rng_, axis=1)
    clear = np.abs(np.log(rng_[:, 0] / rng_[:, 1])) > 0.1
    assert np.all(w[clear, :].argmax(axis=1) == nearer[clear])
    assert w[:, 0].max() > 0.9 and w[:, 0].min() < 0.1, f"w1 range {w[:, 0].min():.3f}.."
    # Fused point = sum of weighted points.
    q = np.stack([sensors[s].to_common(polar_to_cart(z[:, s])) for s in range(2)], axis=1)
    np.testing.assert_allclose(dyn.x, np.einsum("fs,fsi->fi", w, q), atol=1e-6)


def test_truth_at_interpolates_per_label():
    tt = np.array([0.0, 10.0, 0.0, 5.0, 10.0, 20.0])
    tl = np.array([7, 7, 3, 3, 3, 3])
    tx = np.array([[0, 0, 0], [10, 20, 30], [1, 1, 1], [6, 1, 1], [6, 11, 1], [6, 11, 21]],
                  dtype=float)
    q_t = np.array([5.0, 2.5, 12.5, 10.0, 0.0, 11.0, 1.0, -1.0])
    q_l = np.array([7, 3, 3, 3, 7, 7, 99, 3])
    out = truth_at(q_t, q_l, tt, tl, tx)
    expect = np.array([[5, 10, 15], [3.5, 1, 1], [6, 11, 6], [6, 11, 1], [0, 0, 0],
                       [np.nan] * 3, [np.nan] * 3, [np.nan] * 3])
    np.testing.assert_allclose(out, expect)


def test_to_frame_and_two_d_radar():
    sensors = SensorSet((
        make_sensor("R1", sigma=SIG_A, position=[0, 0, 20], reference=True),
        make_sensor("R2", sigma=dict(range=40.0, azimuth=0.2), position=[10e3, 0, 20],
                    measures=["range", "azimuth"]),
    ))
    truth = _random_paths(2, seed=41, speed=150.0, t_end=20.0)
    plots, lab = observe(sensors, truth, [(1.0, 0.0, (0, 0, 0), None),
                                          (1.0, 0.0, (0, 0, 0), None)], seed=42)
    z = plots.z.copy()
    z[plots.sensor == 1, 2] = np.nan  # 2-D radar: no elevation, no altitude
    plots = PlotArrays.from_arrays(plots.time, plots.sensor, z)
    fused = weighted_fusion(plots, lab, sensors, np.zeros((2, 3)))
    assert np.all(np.isfinite(fused.x)) and np.all(np.isfinite(fused.cov))
    assert np.all(np.linalg.eigvalsh(fused.cov) > -1e-6)
    df = fused.to_frame()
    assert isinstance(df, pd.DataFrame)
    assert list(df.columns) == ["time", "track", "x", "y", "z", "sigma_x", "sigma_y",
                                "sigma_z", "n_sensors", "sensors"]
    assert set(df["sensors"]) == {"R1+R2"} and len(df) == len(fused)
    np.testing.assert_allclose(df["sigma_y"], np.sqrt(fused.cov[:, 1, 1]))
    # Nothing labelled: nothing fused, every plot unaccounted.
    none = weighted_fusion(plots, np.full(len(plots), -1), sensors, None)
    assert len(none) == 0 and np.all(none.accounted_by == -1)
    assert list(none.to_frame().columns) == list(df.columns)


def test_the_direct_inverse_of_well_conditioned_covariances_is_the_pseudo_inverse():
    """``_pinv_sym``: the adjugate where the covariance is well conditioned (a 3-D radar's
    plot), numpy's pinv where not (a 2-D radar's, singular along the elevation): the same
    matrices as pinv of them all, to rounding."""
    from mudeca.bias.fusion import PINV_RCOND, _pinv_sym

    rng = np.random.default_rng(3)
    Q = np.linalg.qr(rng.normal(size=(400, 3, 3)))[0]
    lam = np.exp(rng.uniform(0.0, np.log(300.0), size=(400, 3))) * 15.0**2
    lam[:100, 2] = 0.0  # singular: 2-D radars' plots
    lam[100:150, 2] = lam[100:150, 0] * 1e-9  # nearly singular: pinv's cut-off decides
    M = np.einsum("nij,nj,nkj->nik", Q, lam, Q)
    ref = np.linalg.pinv(0.5 * (M + M.transpose(0, 2, 1)), rcond=PINV_RCOND, hermitian=True)
    got = _pinv_sym(M)
    scale = np.abs(ref).max(axis=(1, 2), keepdims=True)
    np.testing.assert_allclose(got / scale, ref / scale, rtol=0, atol=1e-11)
    np.testing.assert_array_equal(got[:150], ref[:150])  # those went to pinv itself
