"""The ``ekf``'s per-flush shortcuts give the long way's numbers.

Truth: the long forms they replace, run here side by side -- ``screen_labels`` of the
context and the batch (the numpy :class:`CausalScreen`) for the compiled merge, and
``solve_normal`` with ``relative_bias_from`` for :class:`FusedSolver`; synthetic plots
with swapped labels (:mod:`tests.synthetic`).
"""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.bias import augmented_screen, augmented_solve
from mudeca.bias.augmented_screen import CausalScreen
from mudeca.bias.augmented_solve import FusedSolver
from mudeca.bias.model import active_slots
from mudeca.tracker.plots import PlotArrays
from tests.synthetic import _paths, _plots, _two

MU = np.array([250.0, np.radians(0.6), np.radians(-0.4)])


def _batches(two_d: bool):
    S = _two()
    plots, lab = _plots(S, _paths(6), [np.zeros(3), MU], noise=True, seed=2)
    rng = np.random.default_rng(5)
    bad = lab.copy()
    pick = rng.choice(lab.size, lab.size // 20, replace=False)
    bad[pick] = rng.permutation(bad[pick])  # some plots given to another target
    bad[rng.choice(lab.size, lab.size // 50, replace=False)] = -1  # and some to none
    z = plots.z.copy()
    if two_d:
        z[plots.sensor == 1, 2] = np.nan
    # a stamp shared by two plots of one track, and a plot late by a few scans
    t = plots.time.copy()
    t[3] = t[4]
    plots = PlotArrays(t, plots.sensor, z, plots.altitude, plots.row)
    order = np.argsort(plots.time + 3.5 * (np.arange(t.size) % 37 == 0), kind="stable")
    plots, bad = plots.take(order), bad[order]
    cuts = np.sort(rng.choice(np.arange(1, t.size), 40, replace=False))
    return S, [(plots.take(i), bad[i]) for i in np.split(np.arange(t.size), cuts)]


@pytest.mark.parametrize("two_d", [False, True])
def test_the_compiled_screen_decides_as_screen_labels_with_its_context(monkeypatch, two_d):
    """Batch by batch, the compiled merge leaves out the plots ``screen_labels`` of the
    context and the batch leaves out, and keeps the same context."""
    if not augmented_screen.COMPILED:
        pytest.skip("numba is not installed")
    S, batches = _batches(two_d)
    sigma = np.array([s.sigma for s in S]) * ([1.0, 1.0, 0.0] if two_d else 1.0)
    fast, slow = CausalScreen(sigma, 0.999), CausalScreen(sigma, 0.999)
    screened = 0
    for plots, lab in batches:
        monkeypatch.setattr(augmented_screen, "COMPILED", True)
        a = fast.screen(plots, lab)
        monkeypatch.setattr(augmented_screen, "COMPILED", False)
        b = slow.screen(plots, lab)
        np.testing.assert_array_equal(a, b)
        for x, y in zip(fast.context, slow.context, strict=True):
            np.testing.assert_array_equal(x, y)
        screened += int(np.count_nonzero((a < 0) & (lab >= 0)))
    assert screened > 5


def _solver():
    S = _two()
    slots = active_slots(S)
    return FusedSolver(S, slots), slots.size


def _same(a, b):
    for f in ("vector", "covariance", "determined"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert (a.time, a.n_pairs, a.sensor_ids, a.reference) == (b.time, b.n_pairs, b.sensor_ids,
                                                              b.reference)


@pytest.mark.parametrize("compiled", [False, True])
def test_the_fused_solve_equals_solve_normal_bit_for_bit(monkeypatch, compiled):
    """Full rank, an empty slot, a rank-deficient pair of slots (solve_normal decides),
    a singular matrix and no information, numpy and compiled bookkeeping: the same
    estimate as the long way."""
    if compiled and not augmented_solve.COMPILED:
        pytest.skip("numba is not installed")
    monkeypatch.setattr(augmented_solve, "COMPILED", compiled)
    solver, p = _solver()
    rng = np.random.default_rng(0)
    A = rng.normal(size=(3 * p, p)) * np.array([1e-2, 1e4, 1e4])[:p]
    H = A.T @ A
    g = rng.normal(size=p) * 10.0
    empty = H.copy()
    empty[0, :] = empty[:, 0] = 0.0
    deficient = H.copy()
    deficient[2, :] = deficient[1, :] * 1.0000000000001
    deficient[:, 2] = deficient[2, :]
    deficient[2, 2] = deficient[1, 1] * 1.0000000000002
    singular = np.ones((p, p))
    for case in (H, empty, deficient, singular, np.zeros((p, p))):
        case = 0.5 * (case + case.T)
        _same(solver.estimate(case.copy(), g.copy(), 7, 12.5),
              solver.reference_estimate(case, g, 7, 12.5))
    for angles in ([3.0, -2.0], [np.pi, -np.pi], [7.0, -0.1], [-3.5, 1.0]):  # wrapped or not
        gb = H @ np.r_[100.0, angles][:p]
        _same(solver.estimate(H.copy(), gb.copy(), 7, 12.5),
              solver.reference_estimate(H, gb, 7, 12.5))
    est = solver.estimate(H.copy(), g.copy(), 7, 12.5)
    assert est.determined[1, :p].all()
    assert not solver.estimate(np.zeros((p, p)), g.copy(), 7, 12.5).determined.any()
    # a floor: the slot below it is dropped, its row and column zeroed
    floored = FusedSolver(solver.sensors, solver.slots, np.r_[2.0 * H[0, 0], np.zeros(p - 1)])
    a = floored.estimate(H.copy(), g.copy(), 7, 12.5)
    _same(a, floored.reference_estimate(H, g, 7, 12.5))
    assert not a.determined[1, 0] and a.determined[1, 1:p].all()


def test_the_compiled_random_walk_grid_equals_the_loop_bit_for_bit(monkeypatch):
    """bias/drift_kernel.py against the scalar Kalman filters written out here with
    numpy, block by block, on the test's grid; and the drift test's decisions and
    intensities with and without it (constant, drifting and random-walking sequences)."""
    from mudeca.bias import drift_kernel, recursive

    if not drift_kernel.COMPILED:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(3)
    for K, p in ((4, 1), (17, 3), (40, 5)):
        t = np.cumsum(rng.uniform(8.0, 12.0, K))
        c = 10.0 ** rng.uniform(-10, 3, (p, 1)) * rng.uniform(0.5, 2.0, (p, K))
        x = rng.normal(size=(p, K)) * np.sqrt(c)
        x[0] += np.cumsum(rng.normal(size=K)) * np.sqrt(c[0]) * (K > 4)
        dt = np.diff(t)
        qs = np.concatenate((np.zeros((p, 1)), np.median(c, axis=1)[:, None]
                             * np.logspace(-3.0, 3.0, 31)), axis=1)
        ss = np.linspace(0.5, 3.0, 11)
        ll = drift_kernel.random_walk_loglik_numpy(x, c, dt, qs, ss)
        np.testing.assert_array_equal(drift_kernel.random_walk_loglik(x, c, dt, qs, ss), ll)
        x[1 % p] += 0.3 * np.sqrt(c[1 % p]) * np.arange(K)  # a steady drift
        q = {}
        for flag in (True, False):
            monkeypatch.setattr(drift_kernel, "COMPILED", flag)
            q[flag] = recursive.random_walk_tests(t, x, c, 1e-3)
        np.testing.assert_array_equal(q[True], q[False])
    assert (q[True] > 0).any()
    for n in range(1, 12):
        a = rng.normal(size=(2, n))
        np.testing.assert_array_equal(drift_kernel.median_rows(a), np.median(a, axis=1))
