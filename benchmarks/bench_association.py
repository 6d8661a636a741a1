"""Association cost per sensor scan, as the closed loop runs it: NIS + gate + assignment.

For T tracks and T plots per scan (each plot the noisy measurement of one
track, shuffled), prints the best-of-repeats time in microseconds per scan of

* ``nis``:  ``polar_nis_within`` (up to the gate) + the gate mask,
* ``gnn``:  ``GlobalNearestNeighbour().assign`` on that gated matrix,
* ``nn``:   ``NearestNeighbour().assign`` on that gated matrix,
* ``assoc(gnn)`` / ``assoc(nn)``: the whole chain per scan.

    python benchmarks/bench_association.py [--tracks 10 50 200] [--repeat 7]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402

from mudeca.association import (  # noqa: E402
    GlobalNearestNeighbour,
    NearestNeighbour,
    gate_threshold,
    polar_nis_within,
)
from mudeca.tracker.measurement import wrap_azimuth  # noqa: E402

DEG = np.pi / 180.0


def make_scan(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Predicted measurements (n, 3), innovation covariances (n, 3, 3), shuffled plots (n, 3)."""
    rng = np.random.default_rng(seed)
    zhat = np.column_stack(
        [rng.uniform(5e3, 150e3, n), rng.uniform(0.0, 2 * np.pi, n), rng.uniform(0.0, 0.3, n)]
    )
    S = np.tile(np.diag([36.0, 0.18 * DEG, 0.18 * DEG]) ** 2, (n, 1, 1))
    z = zhat + rng.normal(size=zhat.shape) @ np.linalg.cholesky(S[0]).T
    z[:, 1] = wrap_azimuth(z[:, 1])
    return zhat, S, z[rng.permutation(n)]


def best_us(fn: Callable[[], object], repeat: int) -> float:
    """Best of ``repeat`` timings, each averaged over enough calls for ~20 ms."""
    fn()
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-7)
    number = max(1, int(0.02 / once))
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", type=int, nargs="+", default=[10, 50, 200])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()

    gamma = gate_threshold(0.99, 3)
    print(
        f"{'T x P':>10} {'nis':>9} {'gnn':>9} {'nn':>9} {'assoc(gnn)':>11} {'assoc(nn)':>10}"
        "   (us per scan, best of repeats)"
    )
    gnn, nn = GlobalNearestNeighbour(), NearestNeighbour()
    for n in args.tracks:
        zhat, S, z = make_scan(n)
        S_inv = np.linalg.inv(S)

        def nis(zhat=zhat, S=S, S_inv=S_inv, z=z):
            d2 = polar_nis_within(zhat, z, S, S_inv, gamma)
            return d2, d2 <= gamma

        def chain(associator, zhat=zhat, S=S, S_inv=S_inv, z=z):
            return associator.assign(*nis(zhat, S, S_inv, z))

        d2, g = nis()
        row = [
            best_us(nis, args.repeat),
            best_us(lambda d2=d2, g=g: gnn.assign(d2, g), args.repeat),
            best_us(lambda d2=d2, g=g: nn.assign(d2, g), args.repeat),
            best_us(lambda: chain(gnn), args.repeat),
            best_us(lambda: chain(nn), args.repeat),
        ]
        print(
            f"{f'{n} x {n}':>10} {row[0]:9.1f} {row[1]:9.1f} {row[2]:9.1f} {row[3]:11.1f} "
            f"{row[4]:10.1f}"
        )


if __name__ == "__main__":
    main()
