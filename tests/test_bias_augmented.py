"""The augmented-state EKF estimator (``ekf``) against independent truth.

Truth: plots built here with known biases (tests.synthetic) and the
simulator's; filterpy's ExtendedKalmanFilter as the reference for the batched
filter; chi-square bands for the ANEES of the fused bias and the tracks' NIS.
"""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.bias.augmented import AugmentedEKF
from mudeca.bias.crlb import anees_band, nees
from mudeca.bias.protocol import AssociatedBatch, BiasEstimator
from mudeca.bias.registry import make_estimator
from mudeca.scenarios.evaluation.truth import relative_truth, truth_labels
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.sensors import STRIDE, SensorSet, make_sensor
from tests.oracles import TrackAugmentedEKF
from tests.synthetic import SIG3, _err, _paths, _plots, _two


@pytest.mark.parametrize("modes", [{}, {"accel_modes": (20.0,)},
                                   {"accel_modes": (0.1, 5.0, 40.0), "mode_sojourn": (60, 20, 5)}])
def test_batched_filter_equals_filterpy_reference(modes):
    """The vectorised IMM (default two modes, a single CV filter, three modes) against one
    track written out with filterpy filters: every mode's mean and covariance, the mode
    probabilities and the mixture's NIS, update by update."""
    S = _two()
    mu = np.array([300.0, np.radians(0.5), np.radians(-0.3)])
    plots, lab = _plots(S, _paths(1, t=np.arange(0.0, 20.0)), [np.zeros(3), mu], noise=True)
    order = np.lexsort((plots.sensor, plots.time))
    est = AugmentedEKF(S, **modes)
    first = order[:1]
    est.update(AssociatedBatch.of(plots.take(first), lab[first]))
    ref = TrackAugmentedEKF(est, 0)
    M = est.n_modes
    for k in order[1:]:
        est.update(AssociatedBatch.of(plots.take(np.array([k])), lab[[k]]))
        ref.predict_to(float(plots.time[k]))
        ref.update(plots.z[k], int(plots.sensor[k]))
        np.testing.assert_allclose(est.nis[-1], ref.nis, rtol=1e-7)
        np.testing.assert_allclose(est.mode_probabilities[0], ref.mu, rtol=1e-7, atol=1e-12)
    for j, kf in enumerate(ref.filters):
        np.testing.assert_allclose(est.x[j], kf.x, rtol=1e-9, atol=1e-9)
        sd = np.sqrt(np.diag(kf.P))
        np.testing.assert_allclose(est.P[j] / np.outer(sd, sd), kf.P / np.outer(sd, sd),
                                   atol=1e-8)
    assert est.x.shape[0] == M and np.isclose(ref.mu.sum(), 1.0)
    if M > 1:  # straight flight: the quiet mode wins
        assert ref.mu[0] > 0.5


def test_protocol_and_constant_bias_recovered_with_honest_sigma():
    S = _two()
    mu = np.array([2000.0, np.radians(2.0), np.radians(1.0)])  # large: additive in the state
    zs = []
    for seed in range(10):
        plots, lab = _plots(S, _paths(4), [np.zeros(3), mu], noise=True, seed=seed)
        est = make_estimator("ekf", S)
        assert isinstance(est, BiasEstimator)
        est.update(AssociatedBatch.of(plots, lab))
        e = est.estimate()
        zs.append(_err(e, "B", mu) / e.sigma("B"))
    zs = np.array(zs)
    assert np.all(np.abs(zs) < 4.0), zs
    assert 0.5 < np.sqrt((zs**2).mean()) < 1.5


def test_streaming_in_batches_equals_one_batch():
    S = _two()
    mu = np.array([100.0, np.radians(0.2), np.radians(0.1)])
    plots, lab = _plots(S, _paths(3), [np.zeros(3), mu], noise=True, seed=3)
    a = make_estimator("ekf", S)
    a.update(AssociatedBatch.of(plots, lab))
    b = make_estimator("ekf", S)
    order = np.argsort(plots.time, kind="stable")
    for chunk in np.array_split(order, 7):
        b.update(AssociatedBatch.of(plots.take(chunk), lab[chunk]))
    np.testing.assert_allclose(a.estimate().vector, b.estimate().vector, rtol=1e-9, atol=1e-12)


def test_two_d_and_chain_of_radars():
    psr = make_sensor("PSR", sigma=dict(range=40.0, azimuth=0.08), position=[0, 0, 30],
                      measures=["range", "azimuth"], reference=True)
    ssr = make_sensor("SSR", sigma=dict(range=25.0, azimuth=0.06), position=[0, 0, 30],
                      measures=["range", "azimuth"])
    S2 = SensorSet((psr, ssr))
    mu = np.array([200.0, np.radians(0.3), 0.0])
    plots, lab = _plots(S2, _paths(6), [np.zeros(3), mu], noise=True, seed=4, phase=[0.0, 0.3])
    est = make_estimator("ekf", S2)
    est.update(AssociatedBatch.of(plots, lab))
    e = est.estimate()
    assert np.all(np.abs(_err(e, "SSR", mu)[:2] / e.sigma("SSR")[:2]) < 4.0)
    assert np.isnan(e.value("SSR")[2])
    # chain: C never sees a target with the reference
    a = make_sensor("A", sigma=SIG3, position=[0, 0, 0], reference=True)
    b = make_sensor("B", sigma=SIG3, position=[30e3, 5e3, 0])
    c = make_sensor("C", sigma=SIG3, position=[60e3, -5e3, 0])
    S3 = SensorSet((a, b, c))
    mus = [np.zeros(3), np.array([50.0, 0.004, 0.002]), np.array([-30.0, 0.003, -0.002])]
    plots, lab = _plots(S3, _paths(4), mus, noise=True, seed=5,
                        coverage=[{0, 1}, {0, 1}, {1, 2}, {1, 2}])
    est = make_estimator("ekf", S3)
    est.update(AssociatedBatch.of(plots, lab))
    e = est.estimate()
    for sid, m in (("B", mus[1]), ("C", mus[2])):
        assert e.determined[S3.index(sid), :3].all()
        assert np.all(np.abs(_err(e, sid, m) / e.sigma(sid)) < 4.0)


def test_a_radar_no_track_saw_stays_undetermined():
    """No plot of C at all: removing the priors cancels to rounding, and C is null, not a number."""
    a = make_sensor("A", sigma=SIG3, position=[0, 0, 0], reference=True)
    b = make_sensor("B", sigma=SIG3, position=[30e3, 5e3, 0])
    c = make_sensor("C", sigma=SIG3, position=[60e3, -5e3, 0])
    S3 = SensorSet((a, b, c))
    mus = [np.zeros(3), np.array([50.0, 0.004, 0.002]), np.zeros(3)]
    plots, lab = _plots(S3, _paths(4), mus, noise=True, seed=5, coverage=[{0, 1}] * 4)
    est = make_estimator("ekf", S3)
    est.update(AssociatedBatch.of(plots, lab))
    e = est.estimate()
    assert e.determined[S3.index("B"), :3].all() and not e.determined[S3.index("C")].any()
    assert np.all(np.isnan(e.value("C"))) and np.all(np.isnan(e.sigma("C")))


@pytest.mark.slow
def test_monte_carlo_consistency_on_two_site():
    """30 runs: bias ANEES inside its 95 % band, tracks' mean NIS at most its dof."""
    scen = load_scenario("two_site")
    nees_v, nis_v = [], []
    for seed in range(500, 530):
        sim = simulate(scen, seed=seed)
        est = make_estimator("ekf", sim.sensors)
        est.update(AssociatedBatch.of(sim.plot_arrays(), truth_labels(sim)))
        e = est.estimate()
        tr = relative_truth(sim)
        sl = est.slots
        err = (e.vector - tr.vector)[sl]
        err[np.isin(sl % STRIDE, (1, 2))] = wrap_angle(err[np.isin(sl % STRIDE, (1, 2))])
        nees_v.append(nees(err, e.covariance[np.ix_(sl, sl)]))
        nis_v.append(est.nis)
    lo, hi = anees_band(30, 3)
    anees = float(np.mean(nees_v))
    nis = float(np.concatenate(nis_v).mean())
    print(f"\nekf on two_site: ANEES {anees:.2f} in [{lo:.2f}, {hi:.2f}]; "
          f"mean NIS {nis:.2f} (3 dof)")
    assert lo <= anees <= hi
    # the CV model's 20 m/s^2 process noise is generous for straight flights: NIS <= 3
    assert 2.0 < nis < 3.3


@pytest.mark.parametrize("rate", [0.5 / 600.0])
def test_bias_process_noise_tracks_a_drift(rate):
    from tests.test_bias_recursive import _drifting

    S = _two()
    plots, lab = _drifting(S, rate)
    truth_end = np.radians(0.5 + rate * 590)
    const = make_estimator("ekf", S, adaptive=False)  # the constant-bias model
    drift = make_estimator("ekf", S, bias_noise=(0.0, 0.01, 0.0))
    for est in (const, drift):
        est.update(AssociatedBatch.of(plots, lab))
    e_c = abs(const.estimate().value("B")[1] - truth_end)
    e_d = abs(drift.estimate().value("B")[1] - truth_end)
    assert e_d < e_c / 3, (np.degrees(e_c), np.degrees(e_d))


def test_gated_nis_moments_match_a_truncated_chi_square():
    from mudeca.bias.augmented import gated_nis_moments

    rng = np.random.default_rng(0)
    for m in (2, 3):
        assert gated_nis_moments(m) == (m, 2.0 * m)
        x = rng.chisquare(m, 400_000)
        from scipy.stats import chi2

        x = x[x <= chi2.ppf(0.99, m)]
        mean, var = gated_nis_moments(m, 0.99)
        assert abs(x.mean() - mean) < 0.01 and abs(x.var() - var) < 0.05


def test_imm_switches_to_the_manoeuvre_mode_and_back():
    """shipborne with truth association: the manoeuvre mode's probability stays small for the
    straight airliner (A1), rises while the fighter turns at 3 deg/s (A2, 20-50 s) and when
    the missile dives (M2, 25 s), and the fighter's falls again once it flies straight."""
    sim = simulate(load_scenario("shipborne"), seed=3)
    plots, lab = sim.plot_arrays(), truth_labels(sim)
    est = make_estimator("ekf", sim.sensors)
    ids = [t.id for t in sim.scenario.targets]
    hist = []
    for t1 in np.arange(1.0, 61.0):
        m = (plots.time >= t1 - 1.0) & (plots.time < t1)
        est.update(AssociatedBatch.of(plots.take(m), lab[m]))
        hist.append(dict(zip(ids, est.mode_probabilities[:, 1], strict=True)))  # labels: targets
    hi = {k: np.array([h[k] for h in hist]) for k in ids}
    t = np.arange(1.0, 61.0)
    assert hi["A1"][t > 5].max() < 0.2
    assert hi["A2"][(t > 20) & (t <= 50)].max() > 0.8 and hi["A2"][-1] < 0.2
    assert hi["M2"][(t > 25) & (t <= 30)].max() > 0.8
    assert est.accel_levels[ids.index("A1")] < 10.0


def test_nis_bin_sums_by_hand():
    from mudeca.bias.augmented import gated_nis_moments, nis_bin_sums

    nis = np.array([1.0, 2.0, 4.0, 8.0])
    dof = np.array([3, 2, 3, 3])
    t = np.array([0.2, 0.9, 2.5, 2.99])
    out = nis_bin_sums(nis, dof, t, 1.0, 0.99)
    m2, v2 = gated_nis_moments(2, 0.99)
    m3, v3 = gated_nis_moments(3, 0.99)
    np.testing.assert_allclose(out[0], [3.0, 0.0, 12.0])
    np.testing.assert_allclose(out[1], [2, 0, 2])
    np.testing.assert_allclose(out[2], [m2 + m3, 0.0, 2 * m3])
    np.testing.assert_allclose(out[3], [v2 + v3, 0.0, 2 * v3])
    assert nis_bin_sums([], [], []).shape == (4, 0)
    with pytest.raises(ValueError, match="origin"):
        nis_bin_sums([1.0], [3], [-0.5])
    with pytest.raises(ValueError, match="origin"):  # epoch times need their origin
        nis_bin_sums([1.0], [3], [1.6e9])
    np.testing.assert_allclose(nis_bin_sums(nis, dof, t + 1.6e9, 1.0, 0.99, origin=1.6e9), out)


def test_nis_against_time_flags_a_conservative_filter():
    """Chi-square NIS: about 95 % of the bins inside; the same NIS 5 % low: most bins out."""
    from mudeca.bias.augmented import nis_bin_sums
    from mudeca.scenarios.evaluation.compare import nis_against_time

    rng = np.random.default_rng(7)
    sums, low = [], []
    for _ in range(10):  # runs
        t = rng.uniform(0.0, 200.0, 20_000)
        x = rng.chisquare(3, t.size)
        sums.append(nis_bin_sums(x, np.full(t.size, 3), t))
        low.append(nis_bin_sums(0.95 * x, np.full(t.size, 3), t))
    good, bad = nis_against_time(sums), nis_against_time(low)
    assert len(good) == 200 and (good.n >= 100).all()
    assert 0.9 <= good.inside.mean() <= 0.99
    assert bad.inside.mean() < 0.5
    assert (good.lo < good.expected).all() and (good.expected == 3.0).all()


@pytest.mark.slow
def test_track_filters_consistent_against_time_where_the_model_holds():
    """two_site's straight flights, truth association, a near-zero acceleration level (the
    matched model: the trajectories are deterministic): the pooled NIS lies in its 95 % band
    and the NIS against time inside its band in about 95 % of the 1 s bins.  A single CV
    filter at 20 m/s^2 is conservative there, and the test can tell.  The default IMM sits
    between: its prior expects manoeuvres that never come, and at 1 s updates the mixing
    leaks the manoeuvre mode's velocity uncertainty into the quiet mode (~3 % low)."""
    from mudeca.scenarios.evaluation.compare import nis_against_time

    scen = load_scenario("two_site")
    res = {}
    for accel in ((0.01,), (20.0,), None):
        sums, tot, ref, var = [], 0.0, 0.0, 0.0
        for seed in range(500, 510):
            sim = simulate(scen, seed=seed)
            est = AugmentedEKF(sim.sensors, **({} if accel is None else {"accel_modes": accel}))
            est.update(AssociatedBatch.of(sim.plot_arrays(), truth_labels(sim)))
            sums.append(est.nis_bin_sums(1.0))
            e, v = est.nis_reference()
            tot, ref, var = tot + est.nis.sum(), ref + e, var + v
        n = sum(s[1].sum() for s in sums)
        res[accel] = (tot / n, ref / n, 1.96 * np.sqrt(var) / n,
                      nis_against_time(sums).inside.mean())
    print("\npooled NIS, expected, half-width, bins inside:", res)
    mean, exp, half, inside = res[(0.01,)]
    assert abs(mean - exp) <= half and inside >= 0.9
    mean, exp, half, inside = res[(20.0,)]
    assert mean < exp - half and inside < 0.6
    assert res[(20.0,)][0] < res[None][0] < exp and res[None][0] > 0.95 * exp


@pytest.mark.parametrize("name", ["clock", "atc"])
def test_the_compiled_imm_cycle_gives_the_numpy_cycles_numbers(name):
    """``AugmentedEKF.compiled`` (bias/augmented_kernel.py) against the numpy cycle
    (``_imm_step``) on the same plots: 3-D radars with range gain and clock offset
    (``clock``), a 2-D pair (``atc``); states, mode probabilities, NIS and the estimate
    agree to rounding."""
    from mudeca.bias.augmented_kernel import AVAILABLE
    from mudeca.bias.protocol import AssociatedBatch
    from mudeca.scenarios.evaluation.truth import truth_labels
    from mudeca.scenarios.simulation.library import load_scenario
    from mudeca.scenarios.simulation.simulate import simulate

    if not AVAILABLE:
        pytest.skip("numba is not installed")
    sim = simulate(load_scenario(name), seed=1)
    P, lab = sim.plot_arrays(), truth_labels(sim)
    keep = P.time <= P.time.min() + 400.0
    P, lab = P.take(keep), lab[keep]
    order = np.argsort(P.time, kind="stable")
    P, lab = P.take(order), lab[order]
    edges = np.searchsorted(P.time, np.arange(P.time.min() + 5.0, P.time.max(), 5.0))
    out = {}
    for compiled in (False, True):
        e = AugmentedEKF(sim.sensors)
        e.compiled = compiled
        for idx in np.split(np.arange(len(P)), edges):
            if idx.size:
                e.update(AssociatedBatch(P.take(idx), lab[idx], float(P.time[idx].max())))
        out[compiled] = (e.finalize(), e.x.copy(), e.P.copy(), e.mu.copy(), e.nis)
    (a, xa, Pa, ma, na), (b, xb, Pb, mb, nb) = out[False], out[True]
    assert na.size > 500
    # (rounding differs, and accumulates over some 80 cycles of each filter)
    np.testing.assert_allclose(xb, xa, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(Pb, Pa, rtol=1e-6, atol=1e-10 * np.abs(Pa).max())
    np.testing.assert_allclose(mb, ma, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(nb, na, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(np.nan_to_num(b.vector), np.nan_to_num(a.vector), rtol=1e-8,
                               atol=1e-12)
