"""A day of a rotating two-radar terminal area through the streaming loop: memory and error.

A 2-D primary radar (4.8 s per revolution, 25 clutter plots per revolution, Pd 0.9,
the reference) and a co-located secondary radar (4.8 s, half a revolution out of
phase, Pd 0.97, a few false plots) watch straight-flying aircraft that cross the area
all day (``--aircraft`` in coverage on average, each for about 15 minutes), for
``--hours`` hours: about 2 x 10^6 plots a day.  The day is simulated an hour at a time
(the same aircraft, the same constant biases, a new noise seed per hour) and streamed
through one :class:`~mudeca.bias.loop.MuDecaLoop` in ``--chunk``-second batches;
nothing of an hour is kept after it.  At every hour mark the script prints the peak
resident memory (RSS), the live tracks, the largest track id, and each bias
component's error in units of the square root of the Cramer-Rao bound of all the
data so far (the Fisher information of the truth-associated plots adds up over
hours).  Acceptance (issue: a 24-hour soak): RSS grows by at most 50 MB from hour 1
to the end, and every error stays within 4 sqrt(CRLB).

    python benchmarks/soak_24h.py [--hours 24] [--aircraft 25] [--chunk 60] [--estimator gls]
"""

from __future__ import annotations

import argparse
import resource
import time
import warnings

import numpy as np

from mudeca.bias.crlb import fisher_information
from mudeca.bias.loop import MuDecaLoop
from mudeca.scenarios.evaluation.truth import noise_free_plots, relative_truth, truth_labels
from mudeca.scenarios.simulation.scenario import scenario_from_string
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.sensors import STRIDE

DAY = 86400.0

TEMPLATE = """
[scenario]
name = "soak"
description = "a day of a terminal area, one hour of it"
t0 = {t0}
duration = 3600.0
seed = {seed}

[[sensor]]
id = "PSR"
position = [0.0, 0.0, 25.0]
sigma = {{ range = 50.0, azimuth = 0.09 }}
measures = ["range", "azimuth"]
reference = true
period = 4.8
phase = 0.3
rotating = true
pd = 0.9
min_range = 1000.0
max_range = 90000.0
clutter = 25.0

[[sensor]]
id = "SSR"
position = [40.0, 10.0, 25.0]
sigma = {{ range = 30.0, azimuth = 0.07 }}
measures = ["range", "azimuth"]
period = 4.8
phase = 2.7
rotating = true
pd = 0.97
min_range = 1000.0
max_range = 110000.0
clutter = 2.0
bias = {{ range = 60.0, azimuth = 0.15 }}

{targets}
"""


def day_traffic(count: int, seed: int = 11) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The day's aircraft: straight flights through a 60 km disc about the radars.

    Returns the time each crosses its point of the disc (s), that point (m) and the
    velocity (m/s), uniform in the disc, the day, heading, speed 120-260 m/s and
    altitude 1-9 km.
    """
    rng = np.random.default_rng(seed)
    rho = 60e3 * np.sqrt(rng.random(count))
    th = rng.uniform(0.0, 2 * np.pi, count)
    p = np.c_[rho * np.sin(th), rho * np.cos(th), rng.uniform(1e3, 9e3, count)]
    hd = rng.uniform(0.0, 2 * np.pi, count)
    sp = rng.uniform(120.0, 260.0, count)
    v = np.c_[sp * np.sin(hd), sp * np.cos(hd), np.zeros(count)]
    return rng.uniform(0.0, DAY, count), p, v


def hour(h: int, traffic, first_seed: int):
    """Hour ``h`` of the day: only the aircraft within 120 km of the radars then."""
    t_cross, p, v = traffic
    t0 = h * 3600.0
    # within 120 km (the coverage is 110 km) at some time of the hour: at most 60 km
    # from the radars when crossing, so within 180 km / speed of the crossing time
    span = 180e3 / np.hypot(v[:, 0], v[:, 1])
    near = (t_cross + span >= t0) & (t_cross - span <= t0 + 3600.0)
    lines = []
    for k in np.flatnonzero(near):
        start = p[k] + v[k] * (t0 - t_cross[k])
        lines.append(f"[[target]]\nid = \"A{k}\"\nstart = [{start[0]:.3f}, {start[1]:.3f}, "
                     f"{start[2]:.3f}]\nvelocity = [{v[k, 0]:.6f}, {v[k, 1]:.6f}, 0.0]\n")
    text = TEMPLATE.format(t0=t0, seed=first_seed + h, targets="\n".join(lines))
    return simulate(scenario_from_string(text, "soak"))


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=int, default=24)
    ap.add_argument("--aircraft", type=float, default=25.0,
                    help="aircraft in coverage on average (default 25)")
    ap.add_argument("--chunk", type=float, default=60.0, help="seconds per batch (default 60)")
    ap.add_argument("--estimator", default="gls")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    # ~15 min in coverage each (a 60 km disc crossed at ~190 m/s, plus the coverage margin)
    count = int(round(a.aircraft * DAY / 900.0))
    traffic = day_traffic(count)
    loop = None
    info = None
    n_plots = 0
    t_start = time.perf_counter()
    print(f"{count} aircraft over the day; chunks of {a.chunk:g} s; estimator {a.estimator}")
    print(" hour    plots  plots/s  RSS (MB)  tracks  max id   err/sqrt(CRLB) range, azimuth")
    for h in range(a.hours):
        sim = hour(h, traffic, a.seed)
        plots = sim.plot_arrays()
        if loop is None:
            loop = MuDecaLoop(sim.sensors, a.estimator)
        t0 = time.perf_counter()
        edges = np.arange(h * 3600.0, (h + 1) * 3600.0 + a.chunk, a.chunk)
        cut = np.searchsorted(plots.time, edges[1:-1], side="left")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for idx in np.split(np.arange(len(plots)), cut):
                if idx.size:
                    loop.process(plots.take(idx))
        rate = len(plots) / (time.perf_counter() - t0)
        n_plots += len(plots)
        truth = relative_truth(sim)
        slots, H = fisher_information(noise_free_plots(sim), truth_labels(sim), sim.sensors,
                                      truth.matrix)
        info = H if info is None else info + H
        crlb = np.linalg.inv(info)
        est = loop.estimate
        err = (est.matrix - truth.matrix).reshape(-1)[slots]
        ang = np.isin(slots % STRIDE, (1, 2))
        err[ang] = wrap_angle(err[ang])
        z = err / np.sqrt(np.diag(crlb))
        tt = loop.tracks
        max_id = int(tt.track_id.max()) if len(tt) else -1
        print(f"{h + 1:5d} {n_plots:8d} {rate:8.0f} {rss_mb():9.1f} {len(tt):7d} {max_id:7d}   "
              + "  ".join(f"{v:+6.2f}" for v in z), flush=True)
        del sim, plots
    loop.finish()
    print(f"{n_plots} plots in {time.perf_counter() - t_start:.0f} s; "
          f"estimate history: {len(loop.history)} entries")


if __name__ == "__main__":
    main()
