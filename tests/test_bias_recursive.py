"""Streaming estimators: batch LS re-solved per batch, and recursive GLS with forgetting.

Truth: plots with known (constant or drifting) biases built in the test; the
recursive estimator without forgetting must agree with the batch GLS.
"""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.bias.protocol import AssociatedBatch, BiasEstimator
from mudeca.bias.registry import make_estimator
from mudeca.bias.solve import solve_relative_bias
from mudeca.tracker.plots import PlotArrays
from tests.synthetic import _err, _paths, _plots, _two


def _stream(est, plots, labels, dt=5.0):
    t = plots.time
    out = []
    for t0 in np.arange(t.min(), t.max() + dt, dt):
        m = (t >= t0) & (t < t0 + dt)
        if m.any():
            est.update(AssociatedBatch.of(plots.take(m), labels[m]))
            out.append(est.estimate())
    return out


@pytest.mark.parametrize("name", ["ls", "gls", "sliding", "rls"])
def test_every_estimator_satisfies_the_protocol_and_recovers_a_constant_bias(name):
    S = _two()
    mu = np.array([250.0, np.radians(0.6), np.radians(-0.4)])
    plots, lab = _plots(S, _paths(5), [np.zeros(3), mu], noise=True, seed=1)
    est = make_estimator(name, S)
    assert isinstance(est, BiasEstimator)
    _stream(est, plots, lab)
    final = est.estimate()
    z = _err(final, "B", mu) / final.sigma("B")
    assert np.all(np.abs(z) < 4.0), z
    est.reset()
    assert not est.estimate().determined.any()


def test_recursive_without_forgetting_equals_batch_gls():
    S = _two()
    mu = np.array([2000.0, np.radians(2.0), np.radians(1.0)])
    plots, lab = _plots(S, _paths(5), [np.zeros(3), mu], noise=True, seed=2)
    rls = make_estimator("rls", S, forgetting=None)
    _stream(rls, plots, lab, dt=10.0)
    batch = solve_relative_bias(plots, lab, S, "gls")
    r = rls.estimate()
    # the recursive form misses only the last few groups (waiting for brackets)
    assert np.all(np.abs(r.value("B") - batch.value("B")) < 0.5 * batch.sigma("B"))


def _drifting(S, rate_az, seed=0):
    """Azimuth bias drifting linearly: 0.5 deg + rate * t."""
    t = np.arange(0.0, 600.0, 1.0)
    paths = _paths(4, t=t, seed=seed)
    parts, labs = [], []
    for k in range(0, 600, 10):
        mu = np.array([100.0, np.radians(0.5 + rate_az * k), 0.0])
        p, lab = _plots(S, [(tt[k:k + 10], q[k:k + 10]) for tt, q in paths], [np.zeros(3), mu],
                        noise=True, seed=seed * 1000 + k)
        parts.append(p)
        labs.append(lab)
    from mudeca.bias.protocol import concat_plots

    return concat_plots(parts), np.concatenate(labs)


def test_forgetting_and_window_track_a_drift_that_the_constant_estimator_lags():
    S = _two()
    rate = 0.5 / 600.0  # 0.5 deg over 10 min
    plots, lab = _drifting(S, rate)
    truth_end = np.radians(0.5 + rate * 590)
    errs = {}
    for name, opts in [("gls", {}), ("rls", {"forgetting": 60.0}), ("sliding", {"window": 60.0})]:
        est = make_estimator(name, S, **opts)
        _stream(est, plots, lab, dt=10.0)
        errs[name] = abs(est.estimate().value("B")[1] - truth_end)
    assert errs["rls"] < errs["gls"] / 3
    assert errs["sliding"] < errs["gls"] / 3


def test_plots_arrays_are_not_modified_by_estimators():
    S = _two()
    plots, lab = _plots(S, _paths(2), [np.zeros(3), np.array([10.0, 0.001, 0.0])])
    z0 = plots.z.copy()
    est = make_estimator("rls", S)
    _stream(est, PlotArrays(plots.time, plots.sensor, plots.z, plots.altitude, plots.row), lab)
    np.testing.assert_array_equal(plots.z, z0)


@pytest.mark.parametrize("weighting", ["gls", "ls"])
def test_incremental_batch_matches_full_resolve_every_time(weighting):
    """Incremental between full re-solves ~ a full re-solve of the same data (growth=1).

    Between full solves the estimate uses the plots before ``data_until`` (the
    open segment waits); it must match a full re-solve of exactly those plots.
    """
    S = _two()
    mu = np.array([800.0, np.radians(1.2), np.radians(-0.7)])
    plots, lab = _plots(S, _paths(5), [np.zeros(3), mu], noise=True, seed=7)
    a = make_estimator(weighting, S)
    b = make_estimator(weighting, S, growth=1.0)
    t = plots.time
    n_incremental = 0
    for k, t0 in enumerate(np.arange(t.min(), t.max() + 3.0, 3.0)):
        m = (t >= t0) & (t < t0 + 3.0)
        if not m.any():
            continue
        a.update(AssociatedBatch.of(plots.take(m), lab[m]))
        ea = a.estimate()
        if k < 5:
            continue
        upto = (t < t0 + 3.0) & (t < a.data_until)
        n_incremental += a._full.n < a._n  # no full solve at this step
        b.reset()
        b.update(AssociatedBatch.of(plots.take(upto), lab[upto]))
        eb = b.finalize()  # a full solve of exactly those plots
        d = (ea.value("B") - eb.value("B")) / eb.sigma("B")
        assert np.all(np.abs(d) < 0.02), d
        np.testing.assert_allclose(ea.sigma("B"), eb.sigma("B"), rtol=0.01)
    assert n_incremental >= 20
    b.reset()
    b.update(AssociatedBatch.of(plots, lab))
    # the final answer: every plot, absorbed at the current linearisation point, equals a
    # full iterated solve of everything (b) to a hundredth of its sigma
    fa, fb = a.finalize(), b.finalize()
    d = (fa.value("B") - fb.value("B")) / fb.sigma("B")
    assert np.all(np.abs(d) < 1e-2), d
    np.testing.assert_allclose(fa.sigma("B"), fb.sigma("B"), rtol=1e-2)
    assert a.data_until == np.inf
