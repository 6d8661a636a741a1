"""Wrong associations: swapped plots are screened out, and the rejection starts robustly.

Truth: synthetic plots with a known constant bias (:mod:`tests.synthetic`);
5 % of the labels are then given to another target.
"""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.bias.alignment import screen_labels
from mudeca.bias.protocol import AssociatedBatch
from mudeca.bias.registry import make_estimator
from tests.synthetic import _err, _paths, _plots, _two

MU = np.array([250.0, np.radians(0.6), np.radians(-0.4)])


def _swapped(lab, fraction=0.05, seed=7):
    rng = np.random.default_rng(seed)
    out = lab.copy()
    pick = rng.choice(lab.size, int(fraction * lab.size), replace=False)
    targets = np.unique(lab)
    out[pick] = targets[(np.searchsorted(targets, lab[pick]) + rng.integers(
        1, targets.size, pick.size)) % targets.size]
    return out


def _data():
    S = _two()
    plots, lab = _plots(S, _paths(5), [np.zeros(3), MU], noise=True, seed=1)
    return S, plots, lab, _swapped(lab)


def test_screen_finds_the_swapped_plots_and_keeps_the_good_ones():
    S, plots, lab, bad = _data()
    sigma = np.array([s.sigma for s in S])
    for causal in (False, True):
        out = screen_labels(plots.time, plots.sensor, plots.z, bad, sigma, causal=causal)
        wrong = bad != lab
        assert np.all(out[wrong] < 0)  # every swapped plot is out
        assert np.mean(out[~wrong] < 0) < 0.03  # few good ones with it
    # clean data: (almost) nothing is left out
    clean = screen_labels(plots.time, plots.sensor, plots.z, lab, sigma)
    assert np.mean(clean < 0) < 0.005


def test_the_compiled_screen_decides_as_the_numpy_one(monkeypatch):
    """bias/screen_kernel.py: the compiled lines give the numpy form's chi-squares (to
    rounding) and so the same decisions, causal or not, 3-D and 2-D plots."""
    from mudeca.bias import screen_kernel

    if not screen_kernel.AVAILABLE:
        pytest.skip("numba is not installed")
    S, plots, lab, bad = _data()
    sigma = np.array([s.sigma for s in S])
    z2 = plots.z.copy()
    z2[plots.sensor == 1, 2] = np.nan  # B as a 2-D radar
    for z, sig in ((plots.z, sigma), (z2, sigma * [1.0, 1.0, 0.0])):
        for causal in (False, True):
            monkeypatch.setattr(screen_kernel, "COMPILED", True)
            a = screen_labels(plots.time, plots.sensor, z, bad, sig, causal=causal)
            monkeypatch.setattr(screen_kernel, "COMPILED", False)
            b = screen_labels(plots.time, plots.sensor, z, bad, sig, causal=causal)
            np.testing.assert_array_equal(a, b)
            assert (a < 0).sum() > (bad < 0).sum()  # something was screened
    o = np.lexsort((plots.time, plots.sensor, lab))
    args = (plots.time[o], plots.sensor[o], lab[o], plots.z[o], sigma[plots.sensor[o]],
            np.ones(o.size, bool), ((-2, -1), (-1, 1), (1, 2)), 1.0, 1e-6)
    monkeypatch.setattr(screen_kernel, "COMPILED", True)
    c = screen_kernel.best_line_chi2(*args)
    monkeypatch.setattr(screen_kernel, "COMPILED", False)
    d = screen_kernel.best_line_chi2(*args)
    np.testing.assert_allclose(c, d, rtol=1e-10)


@pytest.mark.parametrize("name", ["ls", "gls", "sliding", "rls", "ekf"])
def test_every_estimator_stands_5_percent_of_swapped_labels(name):
    S, plots, lab, bad = _data()
    est = make_estimator(name, S)
    est.update(AssociatedBatch.of(plots, bad))
    e = est.finalize()
    z = _err(e, "B", MU) / e.sigma("B")
    assert np.all(np.abs(z) < 4.0), z


def test_the_robust_start_alone_rejects_the_wrong_groups():
    """Without the screen (groups spoilt by swapped plots), the median-scaled start still holds."""
    from mudeca.bias.solve import build_alignment, solve_relative_bias

    S, plots, lab, bad = _data()
    al = build_alignment(plots, bad, S)  # not screened: a quarter of the groups are wrong
    rep = []
    e = solve_relative_bias(plots, bad, S, "gls", outlier_probability=0.999, alignment=al,
                            report=rep, warn=False)
    assert rep[0].normal.meta["rejected"] > 0.1 * len(al)
    z = _err(e, "B", MU) / e.sigma("B")
    assert np.all(np.abs(z) < 4.0), z
    plain = solve_relative_bias(plots, bad, S, "gls", alignment=al, warn=False)
    assert np.max(np.abs(_err(plain, "B", MU) / plain.sigma("B"))) > 10.0  # what it fixes
