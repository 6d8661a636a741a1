"""GLS throughput on 10^6 time-aligned pairs, one core.

Prints pairs per second for (a) GLS on 10^6 formed pairs ``(A, B, cov(V))``:
the whitened normal equations ``sum A^T W A``, ``sum A^T W B`` and the solve
(the issue's target is 5e6 pairs/s); (b) one GLS pass from plots, i.e. also
the measurement model (trigonometry, Jacobians, covariances) of both plots of
every pair; (c) the full iterated solve including the time alignment.

    python benchmarks/bench_gls.py [--pairs N]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from mudeca.bias.alignment import align  # noqa: E402
from mudeca.bias.model import solve_pairs  # noqa: E402
from mudeca.bias.solve import normal_equations, solve_normal, solve_relative_bias  # noqa: E402
from mudeca.tracker.measurement import cart_to_polar, wrap_azimuth  # noqa: E402
from mudeca.tracker.plots import PlotArrays, plot_geometry  # noqa: E402
from mudeca.tracker.sensors import SensorSet, make_sensor  # noqa: E402


def make_pairs(n_pairs: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    a = make_sensor("A", sigma=dict(range=10, azimuth=0.1, elevation=0.1), position=[0, 0, 0],
                    reference=True)
    b = make_sensor("B", sigma=dict(range=15, azimuth=0.15, elevation=0.15),
                    position=[40e3, 5e3, 30], orientation=[10, 1, -1])
    S = SensorSet((a, b))
    n_t = 1000
    n_tg = n_pairs // n_t
    t = np.tile(np.arange(n_t, dtype=float), n_tg)
    lab = np.repeat(np.arange(n_tg), n_t)
    p0 = rng.uniform([-30e3, 20e3, 2e3], [60e3, 80e3, 10e3], size=(n_tg, 3))[lab]
    v = rng.uniform([-200, -200, 0], [200, 200, 0], size=(n_tg, 3))[lab]
    q = p0 + t[:, None] * v
    mu = np.array([150.0, np.radians(0.4), np.radians(-0.25)])
    zs = []
    for k, s in enumerate(S):
        z = cart_to_polar(s.to_sensor(q)) + (mu if k == 1 else 0.0)
        zs.append(z + rng.normal(size=z.shape) * s.sigma)
    z = np.concatenate(zs)
    z[:, 1] = wrap_azimuth(z[:, 1])
    plots = PlotArrays.from_arrays(np.concatenate([t, t]), np.repeat([0, 1], t.size), z)
    return S, plots, np.concatenate([lab, lab])


def best(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=1_000_000)
    n = ap.parse_args().pairs
    S, plots, lab = make_pairs(n)
    al = align(plots.time, plots.sensor, lab, len(S))
    n_pairs = len(al)

    def one_pass():
        return solve_normal(normal_equations(plots, plots.z, al, S, "gls"))

    # the pairs themselves, formed once: A = R_i J_i, B = point difference, cov(V)
    geom = plot_geometry(plots, S)
    i, r = al.i0[:, 1], al.i0[:, 0]
    A_p = np.ascontiguousarray(geom.A[i])
    B_p = np.ascontiguousarray(geom.q[i] - geom.q[r])
    C_p = np.ascontiguousarray(geom.C[i] + geom.C[r])
    t_a, (x_a, _) = best(lambda: solve_pairs(A_p, B_p, C_p, "gls"))

    t_b, _ = best(one_pass)
    t_c, est = best(lambda: solve_relative_bias(plots, lab, S, "gls"), repeat=1)
    print(f"pairs: {n_pairs}")
    print(f"(a) GLS on formed pairs (A, B, cov(V)): sum A^T W A, A^T W B, solve       "
          f"{t_a:7.3f} s  {n_pairs / t_a:10.3e} pairs/s  (target 5e6)")
    print(f"(b) one GLS pass: measurement model of both plots, sum A^T W A, A^T W B, solve "
          f"{t_b:7.3f} s  {n_pairs / t_b:10.3e} pairs/s")
    print(f"(c) iterated solve to convergence, with time alignment         "
          f"{t_c:7.3f} s  {n_pairs / t_c:10.3e} pairs/s "
          f"(estimate B: {est.value('B')[0]:.2f} m)")


if __name__ == "__main__":
    main()
