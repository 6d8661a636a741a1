"""Chunked ``mudeca estimate --chunk`` against a single run: wall time and agreement.

Simulates a long recording, writes it as ``plots.csv`` + ``sensors.toml``, then times
the whole ``mudeca estimate`` process (start-up included) as a single run and in
chunks (``--chunk``, in this process, on ``--workers`` local processes, and on a local
Dask cluster of as many workers), and prints each chunked estimate's largest
difference from the single run in units of sqrt(CRLB) (the Cramer-Rao bound from
the simulator's truth labels and noise-free plots) and the speed-up.

``--scenario soak`` is one hour of ``benchmarks/soak_24h.py``'s terminal area (two
rotating 2-D radars at 4.8 s, 25 clutter plots per revolution, ``--aircraft`` in
coverage); any built-in name (``enroute``: 30 min, two rotating 3-D radars) works too.

    python benchmarks/bench_chunked.py [--scenario soak] [--chunk 15min] [--workers 2]
                                       [--estimator gls] [--no-dask]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from mudeca.scenarios.evaluation.simulated import write_simulation  # noqa: E402
from mudeca.scenarios.evaluation.truth import relative_truth, truth_crlb  # noqa: E402


def simulate_recording(name: str, aircraft: float):
    if name == "soak":
        from soak_24h import DAY, day_traffic, hour

        return hour(10, day_traffic(int(round(aircraft * DAY / 900.0))), 1)
    from mudeca.scenarios.simulation.library import load_scenario
    from mudeca.scenarios.simulation.simulate import simulate

    return simulate(load_scenario(name))


def timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed: {r.stderr}")
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="soak")
    ap.add_argument("--aircraft", type=float, default=25.0)
    ap.add_argument("--chunk", default="15min")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--estimator", default="gls")
    ap.add_argument("--no-dask", action="store_true")
    a = ap.parse_args()
    sim = simulate_recording(a.scenario, a.aircraft)
    sensors = sim.sensors
    bound = dataclasses.replace(relative_truth(sim), covariance=truth_crlb(sim))
    sd = bound.to_dict(sensors)  # sqrt(CRLB) per component, in m and deg
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        write_simulation(sim, d)
        base = [sys.executable, "-m", "mudeca.scenarios.cli", "estimate", str(d / "plots.csv"),
                "--sensors", str(d / "sensors.toml"), "--estimator", a.estimator]
        runs = {"single run": []}
        runs["chunks, this process"] = ["--chunk", a.chunk]
        runs[f"chunks, {a.workers} local processes"] = ["--chunk", a.chunk, "--workers",
                                                        str(a.workers)]
        if not a.no_dask:
            runs[f"chunks, local Dask cluster of {a.workers}"] = [
                "--chunk", a.chunk, "--scheduler", "local", "--workers", str(a.workers)]
        span = float(sim.plots["time"].max() - sim.plots["time"].min())
        print(f"{a.scenario}: {len(sim.plots)} plots over {span:.0f} s, {len(sensors)} radars; "
              f"estimator {a.estimator}, --chunk {a.chunk}")
        result, seconds = {}, {}
        for k, (what, extra) in enumerate(runs.items()):
            out = d / f"r{k}.json"
            seconds[what] = timed([*base, "--out", str(out), *extra])
            result[what] = json.loads(out.read_text())["biases"]
        one = result["single run"]
        for what in runs:
            worst = 0.0
            for s in sensors:
                if s.reference:
                    continue
                for c in s.components:
                    v, w = result[what][s.id][c], one[s.id][c]
                    if v is not None and w is not None:
                        worst = max(worst, abs(v - w) / sd[s.id]["sigma"][c])
            print(f"  {what:<36} {seconds[what]:6.1f} s  speed-up "
                  f"{seconds['single run'] / seconds[what]:4.2f}x  "
                  f"max |chunked - single| = {worst:.3f} sqrt(CRLB)")
    # where the time goes, in this process: the pilot, the chunks (parallel work), the combination
    from mudeca.bias.loop import run_loop
    from mudeca.scenarios.cli_args import parse_duration
    from mudeca.scenarios.evaluation.chunked import chunked_estimate

    plots = sim.plot_arrays()
    t0 = time.perf_counter()
    run_loop(plots, sensors, a.estimator, fuse=False)
    t_single = time.perf_counter() - t0
    ch = chunked_estimate(plots, sensors, a.estimator, chunk=parse_duration(a.chunk))
    each = [c.seconds for c in ch.chunks]
    path = ch.pilot_seconds + max(each) + ch.combine_seconds
    print(f"  loop alone: single {t_single:.1f} s; pilot ({ch.pilot:g} s of data) "
          f"{ch.pilot_seconds:.1f} s, chunks {', '.join(f'{x:.1f}' for x in each)} s, "
          f"combination {ch.combine_seconds:.1f} s: critical path {path:.1f} s on "
          f"{len(each)} free workers ({t_single / path:.2f}x)")


if __name__ == "__main__":
    main()
