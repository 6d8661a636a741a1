"""Association cost per sensor scan: innovations + NIS + gate + assignment.

For T tracks and T plots per scan (each plot the noisy measurement of one
track, shuffled), prints the best-of-repeats time in microseconds per scan of

* ``nis``:  ``innovations`` + ``nis_matrix`` (with ``log det S``) + ``gate``,
* ``gnn``:  ``global_nearest_neighbour`` on that gated matrix,
* ``nn``:   ``nearest_neighbour`` on that gated matrix,
* ``associate(gnn)`` / ``associate(nn)``: the whole chain as called per scan.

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
    associate,
    gate,
    gate_threshold,
    global_nearest_neighbour,
    innovations,
    nearest_neighbour,
    nis_matrix,
)

DEG = np.pi / 180.0


def make_scan(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Predicted measurements (n, 3), innovation covariances (n, 3, 3), shuffled plots (n, 3)."""
    rng = np.random.default_rng(seed)
    zhat = np.column_stack(
        [rng.uniform(5e3, 150e3, n), rng.uniform(0.0, 2 * np.pi, n), rng.uniform(0.0, 0.3, n)]
    )
    S = np.tile(np.diag([36.0, 0.18 * DEG, 0.18 * DEG]) ** 2, (n, 1, 1))
    z = zhat + rng.normal(size=zhat.shape) @ np.linalg.cholesky(S[0]).T
    z[:, 1] = np.mod(z[:, 1], 2 * np.pi)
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
    for n in args.tracks:
        zhat, S, z = make_scan(n)

        def nis(zhat=zhat, S=S, z=z):
            d2, ld = nis_matrix(innovations(zhat, z), S, return_logdet=True)
            return gate(d2, gamma)

        d2 = nis_matrix(innovations(zhat, z), S)
        g = gate(d2, gamma)
        row = [
            best_us(nis, args.repeat),
            best_us(lambda d2=d2, g=g: global_nearest_neighbour(d2, g), args.repeat),
            best_us(lambda d2=d2, g=g: nearest_neighbour(d2, g), args.repeat),
            best_us(lambda zhat=zhat, S=S, z=z: associate(zhat, S, z), args.repeat),
            best_us(lambda zhat=zhat, S=S, z=z: associate(zhat, S, z, method="nn"), args.repeat),
        ]
        print(
            f"{f'{n} x {n}':>10} {row[0]:9.1f} {row[1]:9.1f} {row[2]:9.1f} {row[3]:11.1f} "
            f"{row[4]:10.1f}"
        )


if __name__ == "__main__":
    main()
