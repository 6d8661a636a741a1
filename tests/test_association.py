"""Association (``gating``, ``assign`` of ``mudeca.association``) against independent truth.

Truth used here: tabulated chi-square quantiles; a per-pair
``np.linalg.solve`` loop for the NIS and ``np.linalg.slogdet`` for
``log det S``; hand-picked angle pairs across north; brute-force enumeration
of every one-to-one assignment of small problems (for GNN) and a literal
"take the global minimum, remove, repeat" loop (for greedy NN); and truth
labels of simulated plots that only the tests hold.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator

import numpy as np
import pytest

from mudeca.association import (
    Assignment,
    Associator,
    GlobalNearestNeighbour,
    NearestNeighbour,
    gate_threshold,
    global_nearest_neighbour,
    nearest_neighbour,
    polar_nis_within,
)
from mudeca.tracker.measurement import cart_to_polar, wrap_angle

DEG = math.pi / 180.0


# --------------------------------------------------------------------------- helpers


def innovations(zhat: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Reference innovations ``nu[t, p] = z[p] - zhat[t]``, angles wrapped by ``wrap_angle``."""
    nu = np.asarray(z, float)[None, :, :] - np.asarray(zhat, float)[:, None, :]
    nu[..., 1:] = wrap_angle(nu[..., 1:])
    return nu


def nis_reference(nu: np.ndarray, S: np.ndarray) -> np.ndarray:
    """``nu^T S^-1 nu`` pair by pair with ``np.linalg.solve``."""
    T, P, _ = nu.shape
    return np.array([[nu[t, p] @ np.linalg.solve(S[t], nu[t, p]) for p in range(P)]
                     for t in range(T)]).reshape(T, P)


def associate(zhat, S, z, probability: float = 0.99, method: str = "gnn") -> Assignment:
    """One scan as the closed loop runs it: NIS, chi-square gate, the associator."""
    zhat, z, S = np.asarray(zhat, float), np.asarray(z, float), np.asarray(S, float)
    m = zhat.shape[1]
    d2 = polar_nis_within(zhat, z, S, np.linalg.inv(S) if len(S) else S, np.inf)
    associator = {"gnn": GlobalNearestNeighbour(), "nn": NearestNeighbour()}[method]
    assert isinstance(associator, Associator)
    return associator.assign(d2, d2 <= gate_threshold(probability, m))


def random_spd(rng: np.random.Generator, shape: tuple[int, ...], m: int) -> np.ndarray:
    """Random well-conditioned SPD matrices with very different scales per axis."""
    A = rng.normal(size=shape + (m, m))
    scale = np.array([30.0, 2e-3, 2e-3, 1.0])[:m]
    S = A @ np.swapaxes(A, -1, -2) + 0.5 * np.eye(m)
    return S * scale[:, None] * scale[None, :]


def matchings(gated: np.ndarray) -> Iterator[list[tuple[int, int]]]:
    """Every one-to-one assignment using only gated pairs (including the empty one)."""
    T, P = gated.shape

    def rec(t: int, used: frozenset[int]) -> Iterator[list[tuple[int, int]]]:
        if t == T:
            yield []
            return
        yield from rec(t + 1, used)  # track t unassigned
        for p in range(P):
            if gated[t, p] and p not in used:
                for rest in rec(t + 1, used | {p}):
                    yield [(t, p), *rest]

    yield from rec(0, frozenset())


def greedy_reference(C: np.ndarray, gated: np.ndarray) -> set[tuple[int, int]]:
    """Literal greedy NN: take the global minimum (cost, track, plot), remove, repeat."""
    pairs = {(float(C[t, p]), t, p) for t, p in zip(*np.nonzero(gated), strict=True)}
    out = set()
    while pairs:
        _, t, p = min(pairs)
        out.add((t, p))
        pairs = {q for q in pairs if q[1] != t and q[2] != p}
    return out


def check_valid(a: Assignment, gated: np.ndarray) -> None:
    T, P = gated.shape
    assert a.n_tracks == T and a.n_plots == P
    assert len(set(a.track_rows.tolist())) == len(a)
    assert len(set(a.plot_cols.tolist())) == len(a)
    assert np.all(gated[a.track_rows, a.plot_cols])
    assert set(a.track_rows.tolist()) | set(a.unassigned_tracks.tolist()) == set(range(T))
    assert set(a.plot_cols.tolist()) | set(a.unassigned_plots.tolist()) == set(range(P))
    assert not set(a.track_rows.tolist()) & set(a.unassigned_tracks.tolist())
    assert not set(a.plot_cols.tolist()) & set(a.unassigned_plots.tolist())


# --------------------------------------------------------------------------- gating


@pytest.mark.parametrize(
    ("probability", "dof", "table"),
    [(0.99, 3, 11.34), (0.99, 2, 9.21), (0.999, 3, 16.27), (0.95, 1, 3.84), (0.95, 3, 7.81)],
)
def test_gate_threshold_matches_chi2_table(probability: float, dof: int, table: float) -> None:
    assert gate_threshold(probability, dof) == pytest.approx(table, abs=0.005)


def test_gate_threshold_defaults_and_validation() -> None:
    assert gate_threshold() == pytest.approx(11.345, abs=1e-3)
    for bad in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(ValueError):
            gate_threshold(bad, 3)
    with pytest.raises(ValueError):
        gate_threshold(0.99, 0)


# --------------------------------------------------------------------------- assignment


def random_problem(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    T, P = int(rng.integers(0, 6)), int(rng.integers(0, 6))
    if rng.random() < 0.3:  # integer costs: many exact ties
        C = rng.integers(0, 4, size=(T, P)).astype(float)
    else:
        C = rng.uniform(0.0, 11.34, size=(T, P))
    gated = rng.random((T, P)) < rng.uniform(0.15, 1.0)
    return C, gated


def test_gnn_is_max_cardinality_then_min_cost_by_brute_force() -> None:
    rng = np.random.default_rng(2024)
    for _ in range(400):
        C, gated = random_problem(rng)
        a = global_nearest_neighbour(C, gated)
        check_valid(a, gated)
        all_m = list(matchings(gated))
        kmax = max(len(mm) for mm in all_m)
        best = min(sum(C[t, p] for t, p in mm) for mm in all_m if len(mm) == kmax)
        assert len(a) == kmax
        assert a.total_cost == pytest.approx(best, rel=1e-12, abs=1e-9)
        np.testing.assert_array_equal(a.cost, C[a.track_rows, a.plot_cols])


def test_gnn_with_unassigned_cost_minimises_penalised_total_by_brute_force() -> None:
    rng = np.random.default_rng(7)
    for i in range(400):
        C, gated = random_problem(rng)
        C = C - 3.0 * (i % 2)  # negative costs too (likelihood costs can be)
        T, P = C.shape
        u = float(rng.uniform(0.5, 6.0))

        def objective(pairs: list[tuple[int, int]], C=C, T=T, P=P, u=u) -> float:
            return sum(C[t, p] for t, p in pairs) + u * (T + P - 2 * len(pairs))

        a = global_nearest_neighbour(C, gated, unassigned_cost=u)
        check_valid(a, gated)
        got = objective(list(zip(a.track_rows, a.plot_cols, strict=True)))
        best = min(objective(mm) for mm in matchings(gated))
        assert got == pytest.approx(best, rel=1e-12, abs=1e-9)


def test_nn_equals_literal_greedy() -> None:
    rng = np.random.default_rng(99)
    for _ in range(400):
        C, gated = random_problem(rng)
        a = nearest_neighbour(C, gated)
        check_valid(a, gated)
        assert set(zip(a.track_rows.tolist(), a.plot_cols.tolist(), strict=True)) == (
            greedy_reference(C, gated)
        )


def test_nn_dense_chain_needs_many_rounds() -> None:
    # Costs increasing along a chain: each greedy step unlocks the next pair.
    n = 30
    C = np.add.outer(np.arange(n), np.arange(n)).astype(float) + 0.001 * np.arange(n)[:, None]
    gated = np.ones((n, n), dtype=bool)
    a = nearest_neighbour(C, gated)
    assert set(zip(a.track_rows.tolist(), a.plot_cols.tolist(), strict=True)) == (
        greedy_reference(C, gated)
    )


@pytest.mark.parametrize("shape", [(0, 0), (0, 4), (3, 0)])
def test_empty_problems(shape: tuple[int, int]) -> None:
    C = np.zeros(shape)
    g = np.ones(shape, dtype=bool)
    for a in (
        global_nearest_neighbour(C, g),
        global_nearest_neighbour(C, g, unassigned_cost=1.0),
        nearest_neighbour(C, g),
    ):
        assert len(a) == 0
        np.testing.assert_array_equal(a.unassigned_tracks, np.arange(shape[0]))
        np.testing.assert_array_equal(a.unassigned_plots, np.arange(shape[1]))
    T, P = shape
    zhat = np.ones((T, 3)) * [1e4, 0.1, 0.1]
    z = np.ones((P, 3)) * [1e4, 0.1, 0.1]
    a = associate(zhat, np.tile(np.eye(3), (T, 1, 1)), z)
    assert len(a) == 0 and a.n_tracks == T and a.n_plots == P


def test_nothing_gated() -> None:
    C = np.ones((3, 4))
    g = np.zeros((3, 4), dtype=bool)
    for a in (global_nearest_neighbour(C, g), nearest_neighbour(C, g)):
        assert len(a) == 0
        assert a.unassigned_tracks.tolist() == [0, 1, 2]
        assert a.unassigned_plots.tolist() == [0, 1, 2, 3]


def test_assignment_helpers_and_immutability() -> None:
    C = np.array([[1.0, 5.0, 9.0], [2.0, 1.5, 9.0]])
    a = global_nearest_neighbour(C, C < 9.0)
    assert a.track_rows.tolist() == [0, 1] and a.plot_cols.tolist() == [0, 1]
    assert a.plot_of_track().tolist() == [0, 1]
    assert a.track_of_plot().tolist() == [0, 1, -1]
    assert a.unassigned_plots.tolist() == [2]
    assert a.total_cost == pytest.approx(2.5)
    with pytest.raises(ValueError):
        a.track_rows[0] = 1
    with pytest.raises(AttributeError):
        a.cost = np.zeros(2)  # type: ignore[misc]


def test_likelihood_cost_prefers_tighter_track() -> None:
    # One plot, two tracks. NIS slightly favours the broad track B, but B's
    # covariance is 100x larger in each axis: -2 log N favours A.
    S = np.stack([np.eye(3), 100.0 * np.eye(3)])
    nu = np.array([[[1.2, 1.2, 1.2]], [[10.0, 10.0, 10.0]]])  # d2_A = 4.32, d2_B = 3.0
    d2 = nis_reference(nu, S)
    ld = np.linalg.slogdet(S)[1][:, None]
    g = d2 <= gate_threshold()
    assert global_nearest_neighbour(d2, g).track_rows.tolist() == [1]
    assert GlobalNearestNeighbour().assign(d2 + ld, g).track_rows.tolist() == [0]
    assert NearestNeighbour().assign(d2 + ld, g).track_rows.tolist() == [0]


# --------------------------------------------------------------------------- scenes


def test_crossing_targets_gnn_right_where_greedy_fails() -> None:
    """Two targets 2 sigma apart in range; both plots pushed towards the other by noise."""
    sr, sa, se = 20.0, 0.1 * DEG, 0.1 * DEG
    S = np.tile(np.diag([sr**2, sa**2, se**2]), (2, 1, 1))
    az, el = 30.0 * DEG, 2.0 * DEG
    zhat = np.array([[50_000.0, az, el], [50_000.0 + 2 * sr, az, el]])  # tracks A, B
    plot_a = [50_000.0 + 1.3 * sr, az + 0.2 * sa, el]  # from A, 0.7 sigma from B
    plot_b = [50_000.0 + 3.0 * sr, az - 0.3 * sa, el]  # from B, 3.0 sigma from A (gated)
    z = np.array([plot_b, plot_a])
    truth_track_of_plot = np.array([1, 0])  # held by the test only

    gnn = associate(zhat, S, z, method="gnn")
    nn = associate(zhat, S, z, method="nn")
    assert len(gnn) == len(nn) == 2
    np.testing.assert_array_equal(gnn.track_of_plot(), truth_track_of_plot)
    assert np.all(nn.track_of_plot() != truth_track_of_plot)  # greedy swaps both
    assert gnn.total_cost < nn.total_cost


SIG_R = np.diag([30.0, 0.15 * DEG, 0.15 * DEG]) ** 2  # plot noise R
SIG_P = np.diag([20.0, 0.10 * DEG, 0.10 * DEG]) ** 2  # prediction error, measurement space


def simulate_scene(n_scans: int = 200, n_targets: int = 10, seed: int = 5):
    """Per scan: truth polar (T, 3), predicted zhat, shuffled plots and their truth labels."""
    rng = np.random.default_rng(seed)
    pos = np.column_stack(
        [rng.uniform(-80e3, 80e3, (n_targets, 2)), rng.uniform(1e3, 10e3, n_targets)]
    )
    heading = rng.uniform(0, 2 * math.pi, n_targets)
    speed = rng.uniform(100.0, 300.0, n_targets)
    vel = np.column_stack([speed * np.sin(heading), speed * np.cos(heading), np.zeros(n_targets)])
    Lr, Lp = np.linalg.cholesky(SIG_R), np.linalg.cholesky(SIG_P)
    for k in range(n_scans):
        truth = cart_to_polar(pos + 4.0 * k * vel)
        zhat = truth + rng.normal(size=truth.shape) @ Lp.T
        zhat[:, 1] = np.mod(zhat[:, 1], 2 * math.pi)
        z = truth + rng.normal(size=truth.shape) @ Lr.T
        z[:, 1] = np.mod(z[:, 1], 2 * math.pi)
        perm = rng.permutation(n_targets)
        yield zhat, z[perm], perm  # plot j came from target (= track) perm[j]


def score(bias: np.ndarray | None = None, probability: float = 0.99, method: str = "gnn"):
    S = np.tile(SIG_R + SIG_P, (10, 1, 1))
    gamma = gate_threshold(probability, 3)
    n = correct = assigned = in_gate = 0
    true_nis = []
    for zhat, z, label in simulate_scene():
        if bias is not None:
            z = z + bias
        a = associate(zhat, S, z, probability=probability, method=method)
        got = a.track_of_plot()
        n += label.size
        correct += int(np.sum(got == label))
        assigned += len(a)
        d2 = nis_reference(innovations(zhat, z), S)[label, np.arange(label.size)]
        true_nis.append(d2)
        in_gate += int(np.sum(d2 <= gamma))
    return correct / n, correct / max(assigned, 1), in_gate / n, np.concatenate(true_nis)


def test_synthetic_scene_accuracy_with_consistent_covariances() -> None:
    accuracy, precision, in_gate, nis = score()
    # The innovation covariance is exact, so the true-pair NIS is chi2(3): mean 3.
    assert nis.mean() == pytest.approx(3.0, abs=0.25)  # sd of the mean is 0.055 (n=2000)
    # The 99 % gate keeps 99 % of the true plots (binomial sd 0.22 % for n = 2000) ...
    assert 0.98 <= in_gate <= 0.997
    # ... and what is assigned is right; the only losses are true plots outside the gate.
    assert precision >= 0.995
    assert accuracy >= 0.98
    # With a 99.9 % gate the per-plot accuracy is >= 99 %.
    acc999, _, _, _ = score(probability=0.999)
    assert acc999 >= 0.99


def test_synthetic_scene_bias_breaks_association_and_compensation_restores_it() -> None:
    # ~8 sigma in range and ~5.5 sigma in azimuth: NIS ~ 100, three gate radii out.
    bias = np.array([300.0, 1.0 * DEG, 0.0])
    accuracy, _, in_gate, nis = score(bias=bias)
    assert np.median(nis) > 5 * gate_threshold()
    assert in_gate < 0.05
    assert accuracy < 0.1  # from >= 98 %: this is what the closed loop must fix
    # Subtract the (estimated, here exact) bias from the plots: the gate works again.
    acc_comp, _, _, _ = score(bias=bias - bias)
    assert acc_comp >= 0.98


def test_synthetic_scene_nn_also_good_when_targets_are_separated() -> None:
    accuracy, precision, _, _ = score(method="nn")
    assert precision >= 0.995 and accuracy >= 0.98


def test_all_assignments_enumerator_is_complete() -> None:
    # Guard for the brute force itself: a full 3 x 3 gate has sum_k C(3,k)^2 k! matchings.
    g = np.ones((3, 3), dtype=bool)
    expected = sum(math.comb(3, k) ** 2 * math.factorial(k) for k in range(4))
    assert sum(1 for _ in matchings(g)) == expected == 34
    assert sum(1 for _ in itertools.islice(matchings(np.zeros((2, 2), bool)), 5)) == 1


# ---- hot-path kernels of the closed loop ----


def test_gnn_matching_shortcut_equals_the_solver():
    """Gated pairs that already form a matching: the shortcut gives the solver's answer
    (the solver path forced by a huge cost of leaving a track or plot unassigned)."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        T, P = (int(v) for v in rng.integers(1, 12, size=2))
        d2 = rng.uniform(0, 20, (T, P))
        k = min(T, P)
        r, c = rng.permutation(T)[:k], rng.permutation(P)[:k]
        keep = rng.random(k) < 0.7
        g = np.zeros((T, P), dtype=bool)
        g[r[keep], c[keep]] = True
        a = global_nearest_neighbour(d2, g)
        b = global_nearest_neighbour(d2, g, unassigned_cost=1e6)
        np.testing.assert_array_equal(a.track_rows, b.track_rows)
        np.testing.assert_array_equal(a.plot_cols, b.plot_cols)
        np.testing.assert_array_equal(a.unassigned_plots, b.unassigned_plots)
        assert a.track_rows.size == int(keep.sum())


@pytest.mark.parametrize("m", [2, 3])
def test_polar_nis_within_is_exact_inside_its_bound_and_inf_only_outside(m):
    from mudeca.association.gating import polar_nis_within

    rng = np.random.default_rng(10 + m)
    T, P = 30, 25
    zhat = np.c_[rng.uniform(1e3, 5e4, T), rng.uniform(0, 2 * np.pi, T), rng.uniform(0, 0.4, T)]
    z = zhat[rng.integers(0, T, P)] + rng.normal(0, 1, (P, 3)) * [40.0, 0.004, 0.004]
    z[:, 1] = np.mod(z[:, 1], 2 * np.pi)
    zhat[0, 1], z[0, 1] = 2 * np.pi - 1e-4, 1e-4  # a pair across north
    z[0, 0] = zhat[0, 0]
    zhat, z = zhat[:, :m], z[:, :m]
    L = rng.normal(size=(T, m, m)) * np.array([30.0, 0.003, 0.003])[:m]
    S = L @ np.swapaxes(L, 1, 2) + np.diag(np.array([400.0, 4e-6, 4e-6])[:m])
    S_inv = np.linalg.inv(S)
    nu = innovations(zhat, z)
    ref = np.einsum("tpi,tij,tpj->tp", nu, S_inv, nu)  # every pair, densely
    for bound in (9.21, 21.1):
        got = polar_nis_within(zhat, z, S, S_inv, bound)
        inside = ref <= bound
        assert inside.any() and (~inside).any()
        np.testing.assert_allclose(got[inside], ref[inside], rtol=1e-9, atol=1e-9)
        assert np.all(got[~inside] > bound)  # inf, or the exact value above the bound
        fin = np.isfinite(got)
        np.testing.assert_allclose(got[fin], ref[fin], rtol=1e-9, atol=1e-9)
