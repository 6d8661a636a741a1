"""Seeded Monte Carlo (200 runs) of the batch estimators against the Cramer-Rao bound.

Truth: the simulator's biases and the bound ``(sum A^T W A)^-1`` evaluated on
truth-associated, noise-free plots of the ``two_site`` scenario (two 3-D
radars 50 km apart).  GLS must be efficient (RMSE / sqrt(CRLB) in
[0.9, 1.1]) with an honest covariance (ANEES inside its 95 % band); the
paper's unweighted LS is reported against the same bound; with 2 km / 2 deg /
1 deg biases the iterated solve is as efficient within 5 iterations while a
single linearised pass is not.
"""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.scenarios.evaluation.montecarlo import run_montecarlo
from mudeca.scenarios.simulation.library import load_scenario

RUNS = 200
LARGE = np.array([[0.0, 0.0, 0.0], [2000.0, np.radians(2.0), np.radians(1.0)]])


#: Seeded Monte Carlo against the bound: seconds per test.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("two_site")


@pytest.fixture(scope="module")
def gls(scenario):
    return run_montecarlo(scenario, RUNS, "gls")


def test_gls_reaches_the_crlb(gls):
    table = gls.summary()
    print("\n" + table.to_string())
    assert table["ratio"].between(0.9, 1.1).all(), table


def test_gls_covariance_is_consistent(gls):
    anees, (lo, hi) = gls.anees()
    print(f"\nANEES {anees:.3f} in [{lo:.3f}, {hi:.3f}]")
    assert lo <= anees <= hi


def test_papers_ls_against_the_same_bound(scenario, gls):
    ls = run_montecarlo(scenario, RUNS, "ls")
    t_ls, t_gls = ls.summary(), gls.summary()
    print("\nLS (eq. 17):\n" + t_ls.to_string())
    # LS cannot beat the bound, and here (unequal geometry) it is measurably worse than GLS
    assert (t_ls["ratio"] > 0.9).all()
    assert t_ls["ratio"].mean() > t_gls["ratio"].mean()
    # its sandwich covariance is still honest
    anees, (lo, hi) = ls.anees()
    assert 0.8 * lo <= anees <= 1.2 * hi


def test_large_biases_iterated_is_efficient_single_pass_is_not(scenario):
    it = run_montecarlo(scenario, RUNS, "gls", max_iter=5, bias=LARGE)
    one = run_montecarlo(scenario, RUNS, "gls", max_iter=1, bias=LARGE)
    print("\niterated (5):\n" + it.summary().to_string())
    print("single pass:\n" + one.summary().to_string())
    assert it.summary()["ratio"].between(0.9, 1.1).all()
    assert one.summary()["ratio"].max() > 3.0
