"""Closed-loop throughput: plots per second at 10 and 50 targets with two radars.

``--rotating``: the same radars rotating (4.8 s per revolution, the second half a
revolution out of phase: each plot stamped when the beam crosses its target) with
``--clutter`` false plots per revolution each (default 20), for 600 s.

Two 3-D radars 1 km apart, asynchronous (the second half a period later),
biases of a few gate widths; the whole μ-DECA loop (compensate, predict,
gate, GNN, update, initiate/delete, GLS re-estimation every second) on one
core, at a 1 s plot period (ATC-like: two scans and one estimator update per
second of data) and a 0.1 s one (the paper's shipborne rate).  The issue's
target is 1e5 plots/s at 50 targets.

``--numpy``: the loop's numpy reference path instead of its compiled kernels
(:mod:`mudeca.tracker.compiled`; the same labels and estimates).  The kernels
are compiled once per installation (cached); the best of ``--repeat`` leaves
that out.

    python benchmarks/bench_loop.py [--duration 300] [--targets 10 50 200 1000]
                                    [--periods 1.0 0.1] [--repeat 3] [--estimator gls]
    python benchmarks/bench_loop.py --rotating [--clutter 20] [--targets 10 50]
    python benchmarks/bench_loop.py --numpy ...
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from mudeca.bias.loop import (
    loop_estimator,  # noqa: E402
    run_loop,  # noqa: E402
)
from mudeca.scenarios.simulation.scenario import scenario_from_string  # noqa: E402
from mudeca.scenarios.simulation.simulate import simulate  # noqa: E402
from mudeca.tracker import compiled  # noqa: E402

TEMPLATE = """
[scenario]
name = "bench"
description = "throughput benchmark"
duration = {duration}
seed = 1

[[sensor]]
id = "A"
position = [0.0, 0.0, 20.0]
sigma = {{ range = 15.0, azimuth = 0.1, elevation = 0.1 }}
reference = true
period = {period}
pd = 0.98
{rotation_a}

[[sensor]]
id = "B"
position = [1000.0, 0.0, 20.0]
sigma = {{ range = 20.0, azimuth = 0.12, elevation = 0.12 }}
period = {period}
phase = {phase}
pd = 0.98
bias = {{ range = 300.0, azimuth = 0.6, elevation = 0.4 }}
{rotation_b}

[targets]
count = {targets}
center = [0.0, 40000.0]
radius = 30000.0
altitude = [2000.0, 11000.0]
speed = [150.0, 280.0]
seed = 4
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--targets", type=int, nargs="+", default=[10, 50])
    ap.add_argument("--periods", type=float, nargs="+", default=[1.0, 0.1])
    ap.add_argument("--estimator", default="gls")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rotating", action="store_true",
                    help="rotating radars (4.8 s) with clutter instead of synchronous scans")
    ap.add_argument("--clutter", type=float, default=20.0,
                    help="false plots per revolution and radar with --rotating (default 20)")
    ap.add_argument("--numpy", action="store_true",
                    help="the numpy reference path instead of the compiled kernels")
    a = ap.parse_args()
    if a.numpy:
        compiled.USE = False
    rot = (f"rotating = true\nclutter = {a.clutter}\nmax_range = 120000.0"
           if a.rotating else "")
    periods = [4.8] if a.rotating else a.periods
    for period, n in [(p, n) for p in periods for n in a.targets]:
        duration = 600.0 if a.rotating else a.duration * min(1.0, period / 0.5)
        scen = scenario_from_string(TEMPLATE.format(duration=duration, targets=n, period=period,
                                                    phase=period / 2, rotation_a=rot,
                                                    rotation_b=rot), "bench")
        sim = simulate(scen, seed=1)
        plots = sim.plot_arrays()
        dt = np.inf
        for _ in range(a.repeat):  # best of a few: the machine may be shared
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = run_loop(plots, sim.sensors, loop_estimator(a.estimator, sim.sensors),
                               fuse=False)
            dt = min(dt, time.perf_counter() - t0)
        kind = f"rotating, {a.clutter:g} clutter/rev" if a.rotating else "synchronous"
        kind += ", numpy path" if a.numpy else ""
        print(f"{kind}, period {period:4.2f} s, {n:3d} targets: {len(plots):7d} plots in "
              f"{dt:6.2f} s = "
              f"{len(plots) / dt:9.0f} plots/s  ({(res.labels >= 0).mean():.1%} associated, "
              f"estimator {a.estimator})")


if __name__ == "__main__":
    main()
