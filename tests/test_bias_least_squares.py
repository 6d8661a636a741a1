"""Batch LS/GLS relative-bias estimation against known simulated biases.

Truth: biases put into noise-free (or noisy) plots built here from known
target paths; the estimate must give them back.  Also the rank-deficiency
rule (null with a warning, never a made-up number), 2-D radars, geodetic
sites, and the chain solve over radars with no target in common with the
reference.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mudeca.bias.relative import RankDeficientWarning
from mudeca.bias.solve import SolveReport, solve_relative_bias
from mudeca.tracker.sensors import STRIDE, SensorSet, make_sensor
from tests.synthetic import SIG3, _err, _paths, _plots, _two


@pytest.mark.parametrize("weighting", ["gls", "ls"])
def test_noise_free_recovers_small_bias_exactly(weighting):
    S = _two()
    mu = np.array([120.0, np.radians(0.3), np.radians(-0.2)])
    plots, lab = _plots(S, _paths(5), [np.zeros(3), mu])
    est = solve_relative_bias(plots, lab, S, weighting)
    np.testing.assert_allclose(_err(est, "B", mu), 0.0, atol=1e-6)
    assert est.determined[1, :3].all() and not est.determined[0].any()


def test_large_bias_needs_iterations_single_pass_does_not_suffice():
    """2 km / 2 deg / 1 deg: one linearised pass is far off, Gauss-Newton converges in <= 5."""
    S = _two()
    mu = np.array([2000.0, np.radians(2.0), np.radians(1.0)])
    plots, lab = _plots(S, _paths(5), [np.zeros(3), mu])
    one = solve_relative_bias(plots, lab, S, "gls", max_iter=1)
    rep: list[SolveReport] = []
    it = solve_relative_bias(plots, lab, S, "gls", max_iter=10, report=rep)
    assert np.abs(_err(one, "B", mu)[0]) > 5.0  # metres of linearisation error
    np.testing.assert_allclose(_err(it, "B", mu), 0.0, atol=1e-6)
    assert rep[0].converged and rep[0].iterations <= 5


def test_azimuth_bias_across_north_wraps():
    S = _two()
    mu = np.array([10.0, np.radians(-0.5), 0.0])
    paths = [(t, np.c_[np.full(t.size, 45e3 - 1000 + 20 * t), np.full(t.size, 60e3),
                       np.full(t.size, 8e3)]) for t in [np.arange(0.0, 100.0)]]
    plots, lab = _plots(S, paths + _paths(3), [np.zeros(3), mu])
    est = solve_relative_bias(plots, lab, S, "gls")
    np.testing.assert_allclose(_err(est, "B", mu), 0.0, atol=1e-6)


def test_noisy_estimate_is_within_its_reported_sigma():
    S = _two()
    mu = np.array([300.0, np.radians(0.5), np.radians(-0.3)])
    errs = []
    for seed in range(20):
        plots, lab = _plots(S, _paths(4), [np.zeros(3), mu], noise=True, seed=seed)
        est = solve_relative_bias(plots, lab, S, "gls")
        errs.append(_err(est, "B", mu) / est.sigma("B"))
    z = np.array(errs)
    assert np.all(np.abs(z) < 4.5)
    assert 0.5 < np.sqrt((z**2).mean()) < 1.5


def test_two_d_radars_have_range_and_azimuth_only():
    sig2 = dict(range=40.0, azimuth=0.08)
    a = make_sensor("PSR", sigma=sig2, position=[0, 0, 30], measures=["range", "azimuth"],
                    reference=True)
    b = make_sensor("SSR", sigma=dict(range=25.0, azimuth=0.06), position=[0, 0, 30],
                    measures=["range", "azimuth"])
    S = SensorSet((a, b))
    mu = np.array([200.0, np.radians(0.3), 0.0])
    plots, lab = _plots(S, _paths(6), [np.zeros(3), mu], phase=[0.0, 0.3])
    est = solve_relative_bias(plots, lab, S, "gls")
    np.testing.assert_allclose(_err(est, "SSR", mu)[:2], 0.0, atol=0.05)
    assert np.isnan(est.value("SSR")[2])
    d = est.to_dict(S)
    assert d["SSR"]["elevation"] is None and d["SSR"]["sigma"]["elevation"] is None
    assert d["PSR"]["elevation"] is None


def test_three_d_radar_against_two_d_reference():
    a = make_sensor("PSR", sigma=dict(range=40.0, azimuth=0.08), position=[0, 0, 30],
                    measures=["range", "azimuth"], reference=True)
    b = make_sensor("R3D", sigma=SIG3, position=[200.0, 100.0, 25.0])
    S = SensorSet((a, b))
    mu = np.array([-80.0, np.radians(0.2), np.radians(0.15)])
    plots, lab = _plots(S, _paths(6), [np.zeros(3), mu])
    est = solve_relative_bias(plots, lab, S, "gls")
    np.testing.assert_allclose(_err(est, "R3D", mu), 0.0, atol=1e-3)


def test_geodetic_sites_far_apart_tilt_is_not_mistaken_for_bias():
    origin = (51.0, -1.0, 0.0)
    a = make_sensor("A", sigma=SIG3, site=dict(lat=51.0, lon=-1.0, alt=50.0), origin=origin,
                    reference=True)
    b = make_sensor("B", sigma=SIG3, site=dict(lat=51.9, lon=-0.2, alt=80.0), origin=origin)
    S = SensorSet((a, b))
    mu = np.array([50.0, np.radians(0.2), np.radians(-0.1)])
    t = np.arange(0.0, 200.0, 2.0)
    rng = np.random.default_rng(5)
    paths = [(t, rng.uniform([-10e3, 30e3, 5e3], [60e3, 80e3, 11e3])
              + np.outer(t, rng.uniform([-200, -200, 0], [200, 200, 0]))) for _ in range(5)]
    plots, lab = _plots(S, paths, [np.zeros(3), mu])
    est = solve_relative_bias(plots, lab, S, "gls")
    np.testing.assert_allclose(_err(est, "B", mu), 0.0, atol=1e-6)


def test_radar_without_common_targets_is_null_with_a_warning():
    a = make_sensor("A", sigma=SIG3, position=[0, 0, 0], reference=True)
    b = make_sensor("B", sigma=SIG3, position=[30e3, 0, 0])
    c = make_sensor("C", sigma=SIG3, position=[60e3, 0, 0])
    S = SensorSet((a, b, c))
    mu = [np.zeros(3), np.array([50.0, 0.004, 0.002]), np.array([-30.0, 0.003, -0.002])]
    # C shares no target with anyone
    plots, lab = _plots(S, _paths(4), mu, coverage=[{0, 1}, {0, 1}, {2}, {2}])
    with pytest.warns(RankDeficientWarning, match=r"C\.range, C\.azimuth, C\.elevation"):
        est = solve_relative_bias(plots, lab, S, "gls")
    assert np.all(np.isnan(est.value("C")))
    assert est.to_dict(S)["C"]["range"] is None
    np.testing.assert_allclose(_err(est, "B", mu[1]), 0.0, atol=1e-6)


def test_chain_registers_a_radar_that_never_sees_a_target_with_the_reference():
    a = make_sensor("A", sigma=SIG3, position=[0, 0, 0], reference=True)
    b = make_sensor("B", sigma=SIG3, position=[30e3, 5e3, 0], orientation=[10, 0, 0])
    c = make_sensor("C", sigma=SIG3, position=[60e3, -5e3, 0], orientation=[-15, 0, 0])
    S = SensorSet((a, b, c))
    mu = [np.zeros(3), np.array([50.0, 0.004, 0.002]), np.array([-30.0, 0.003, -0.002])]
    cov = [{0, 1}, {0, 1}, {1, 2}, {1, 2}, {0, 1, 2}]
    plots, lab = _plots(S, _paths(4), mu, coverage=cov[:4])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RankDeficientWarning)
        est = solve_relative_bias(plots, lab, S, "gls", mode="joint")
    np.testing.assert_allclose(_err(est, "C", mu[2]), 0.0, atol=1e-6)
    np.testing.assert_allclose(_err(est, "B", mu[1]), 0.0, atol=1e-6)
    # each-against-the-reference cannot register C
    with pytest.warns(RankDeficientWarning):
        est_r = solve_relative_bias(plots, lab, S, "gls", mode="reference")
    assert np.all(np.isnan(est_r.value("C")))
    # all three on common targets: groups of three, exact
    plots3, lab3 = _plots(S, _paths(5), mu, coverage=cov[4:] * 5)
    est3 = solve_relative_bias(plots3, lab3, S, "gls", mode="joint")
    np.testing.assert_allclose(_err(est3, "C", mu[2]), 0.0, atol=1e-6)


def test_chain_noisy_consistency():
    """Joint solve with groups of three radars: errors consistent with the reported covariance."""
    a = make_sensor("A", sigma=SIG3, position=[0, 0, 0], reference=True)
    b = make_sensor("B", sigma=SIG3, position=[30e3, 5e3, 0])
    c = make_sensor("C", sigma=SIG3, position=[60e3, -5e3, 0])
    S = SensorSet((a, b, c))
    mu = [np.zeros(3), np.array([50.0, 0.004, 0.002]), np.array([-30.0, 0.003, -0.002])]
    nees = []
    for seed in range(30):
        plots, lab = _plots(S, _paths(4), mu, noise=True, seed=seed)
        est = solve_relative_bias(plots, lab, S, "gls")
        e = np.concatenate([_err(est, "B", mu[1]), _err(est, "C", mu[2])])
        idx = np.r_[STRIDE : STRIDE + 3, 2 * STRIDE : 2 * STRIDE + 3]
        P = est.covariance[np.ix_(idx, idx)]
        nees.append(e @ np.linalg.solve(P, e))
    from mudeca.bias.crlb import anees_band

    lo, hi = anees_band(30, 6, 0.99)
    assert lo < np.mean(nees) < hi


def test_sliding_window_tracks_a_step_change():
    S = _two()
    mu1 = np.array([100.0, np.radians(0.3), 0.0])
    mu2 = np.array([160.0, np.radians(0.6), np.radians(0.1)])
    t = np.arange(0.0, 120.0, 1.0)
    paths = _paths(5, t=t)
    p1, l1 = _plots(S, [(tt[:60], q[:60]) for tt, q in paths], [np.zeros(3), mu1])
    p2, l2 = _plots(S, [(tt[60:], q[60:]) for tt, q in paths], [np.zeros(3), mu2])
    from mudeca.bias.protocol import concat_plots

    plots, lab = concat_plots([p1, p2]), np.concatenate([l1, l2])
    win = solve_relative_bias(plots, lab, S, "gls", window=30.0)
    allt = solve_relative_bias(plots, lab, S, "gls")
    np.testing.assert_allclose(_err(win, "B", mu2), 0.0, atol=1e-6)
    assert np.abs(_err(allt, "B", mu2)[0]) > 10.0
    fg = solve_relative_bias(plots, lab, S, "gls", forgetting=5.0)
    assert np.abs(_err(fg, "B", mu2)[0]) < 1.0


def test_compensate_into_a_buffer_is_the_same_compensation():
    from mudeca.bias.solve import compensate
    from mudeca.tracker.plots import PlotArrays

    z = np.array([[1e4, 1e-4, 0.1], [2e4, 6.28, 0.2], [3e4, 3.0, np.nan]])
    plots = PlotArrays(np.zeros(3), np.array([1, 1, 0]), z, np.full(3, np.nan), np.arange(3))
    X = np.array([[5.0, -0.01, np.nan], [-20.0, 0.001, 0.002]])
    out = np.empty((3, 3))
    got = compensate(plots, X, out=out)
    assert got is out
    np.testing.assert_array_equal(out, compensate(plots, X))
    np.testing.assert_allclose(out[0], [1e4 + 20.0, 2 * np.pi + 1e-4 - 0.001, 0.098])
    assert 0.0 <= out[:, 1].min() and out[:, 1].max() < 2 * np.pi


def _half_hour_stream():
    """Two radars, six targets over 30 min, B biased: sensors, bias, plots in time order."""
    S = _two()
    mu = np.array([300.0, np.radians(0.5), np.radians(-0.3)])
    plots, lab = _plots(S, _paths(6, t=np.arange(0.0, 1800.0, 2.0)), [np.zeros(3), mu],
                        noise=True, seed=5, phase=[0.0, 0.7])
    order = np.argsort(plots.time, kind="stable")
    return S, mu, plots.take(order), lab[order]


def test_a_long_stream_runs_in_bounded_memory_with_the_same_estimate():
    """``max_stored``: a streamed GLS that drops the plots already in its estimate (keeping
    their normal equations) ends where the one that keeps every plot does, while storing
    a bounded number of plots."""
    from mudeca.bias.least_squares import BatchLeastSquares
    from mudeca.bias.protocol import AssociatedBatch

    S, mu, plots, lab = _half_hour_stream()
    ests = {}
    for cap in (None, 2000):
        est = BatchLeastSquares(S, "gls", max_stored=cap, outlier_probability=0.999)
        most = 0
        edges = np.searchsorted(plots.time, np.arange(10.0, 1800.0, 10.0))
        for idx in np.split(np.arange(len(plots)), edges):
            est.update(AssociatedBatch(plots.take(idx), lab[idx], float(plots.time[idx].max())))
            est.estimate()
            most = max(most, sum(len(p) for p in est._parts))
        ests[cap] = (est.finalize(), most, est.retired_plots)
    full, capped = ests[None], ests[2000]
    assert full[2] == 0 and capped[2] > 0.6 * len(plots)  # dropped most of them
    assert capped[1] <= 2 * 2000 < full[1]  # the stored plots stay bounded
    diff = (capped[0].value("B") - full[0].value("B")) / full[0].sigma("B")
    assert np.all(np.abs(diff) < 0.1), diff
    assert np.all(np.abs(_err(capped[0], "B", mu) / capped[0].sigma("B")) < 4.0)


def test_plots_stay_bounded_after_the_first_retirement_whatever_the_estimate_does(monkeypatch):
    """Once plots are retired no full re-solve runs again, so later retirements must not
    wait for the linearisation-point test (on a long recording it fails for good as the
    sigma shrinks, and every plot was then kept): with the test failing after the first
    retirement, the stored plots stay bounded and the estimate is the same."""
    from mudeca.bias.least_squares import BatchLeastSquares
    from mudeca.bias.protocol import AssociatedBatch

    S, mu, plots, lab = _half_hour_stream()
    edges = np.searchsorted(plots.time, np.arange(10.0, 1800.0, 10.0))
    out = {}
    for fails in (False, True):
        est = BatchLeastSquares(S, "gls", max_stored=2000, outlier_probability=0.999)
        if fails:  # the test passes until the first retirement, then fails for good
            def failing(e=est, real=est._at_linearisation_point):
                return real() and not e._retired

            monkeypatch.setattr(est, "_at_linearisation_point", failing)
        most = 0
        for idx in np.split(np.arange(len(plots)), edges):
            est.update(AssociatedBatch(plots.take(idx), lab[idx], float(plots.time[idx].max())))
            est.estimate()
            most = max(most, sum(len(p) for p in est._parts))
        out[fails] = (est.finalize(), most, est.retired_plots)
    assert out[True][1] <= 2 * 2000 and out[True][2] > 0.6 * len(plots)
    np.testing.assert_array_equal(out[True][0].vector, out[False][0].vector)


def test_segments_waiting_to_be_absorbed_stay_under_max_stored():
    """``absorb_fraction`` waits for 5 % of the plots in the estimate, which grows with the
    recording; with ``max_stored`` the wait ends at half that many plots at the latest, so
    the plots held stay under it (here 200 of 10 800; 492 with the 5 % alone), the estimate
    within a tenth of sigma of the one that keeps everything."""
    from mudeca.bias.least_squares import BatchLeastSquares
    from mudeca.bias.protocol import AssociatedBatch

    S, mu, plots, lab = _half_hour_stream()
    edges = np.searchsorted(plots.time, np.arange(10.0, 1800.0, 10.0))
    out = {}
    for cap in (None, 200):
        est = BatchLeastSquares(S, "gls", max_stored=cap, outlier_probability=0.999)
        most = 0
        for idx in np.split(np.arange(len(plots)), edges):
            est.update(AssociatedBatch(plots.take(idx), lab[idx], float(plots.time[idx].max())))
            est.estimate()
            most = max(most, sum(len(p) for p in est._parts))
        out[cap] = (est.finalize(), most)
    assert out[200][1] <= 200 < 0.05 * len(plots)
    diff = (out[200][0].value("B") - out[None][0].value("B")) / out[None][0].sigma("B")
    assert np.all(np.abs(diff) < 0.1), diff


def test_a_radar_joining_a_warm_start_is_fitted_not_rejected():
    """A warm start (B known) where C's bias is not determined yet (NaN): C's groups are
    all far from X_C = 0, several noise widths; rejected as outliers there, C would never be
    fitted.  They are kept until C is fitted, and rejection applies from then on."""
    a = make_sensor("A", sigma=SIG3, position=[0, 0, 20], reference=True)
    b = make_sensor("B", sigma=dict(range=25.0, azimuth=0.15, elevation=0.15),
                    position=[45e3, 8e3, 40])
    c = make_sensor("C", sigma=dict(range=25.0, azimuth=0.15, elevation=0.15),
                    position=[-30e3, 20e3, 40])
    S = SensorSet((a, b, c))
    mu_b = np.array([200.0, np.radians(0.4), np.radians(0.2)])
    mu_c = np.array([-400.0, np.radians(-0.8), np.radians(0.5)])
    plots, lab = _plots(S, _paths(6), [np.zeros(3), mu_b, mu_c], noise=True, seed=2)
    warm = np.vstack([np.zeros(3), mu_b, np.full(3, np.nan)])
    est = solve_relative_bias(plots, lab, S, "gls", initial=warm, outlier_probability=0.999,
                              warn=False)
    assert est.determined[2, :3].all()
    assert np.all(np.abs(_err(est, "C", mu_c) / est.sigma("C")) < 4.0)
    # the same start with C taken as known to be 0: its groups all reject it (more than a
    # quarter of all groups), so the solve starts again from zero and C is fitted after all
    zero = np.vstack([np.zeros(3), mu_b, np.zeros(3)])
    rep: list[SolveReport] = []
    again = solve_relative_bias(plots, lab, S, "gls", initial=zero, outlier_probability=0.999,
                                warn=False, report=rep)
    assert np.all(np.abs(_err(again, "C", mu_c) / again.sigma("C")) < 4.0)
    assert rep[-1].normal.meta["rejected"] < 0.05 * rep[-1].normal.n_groups
