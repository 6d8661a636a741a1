"""Streaming I/O: wall time, plots/s and peak RSS of ``mudeca estimate`` and ``mudeca fuse``.

Prints figures (it is not a test).  Two parts:

1. **Long recording**: ``--plots`` plots (default 10^7) of two 3-D radars and 50
   targets at a 0.1 s period (``benchmarks/bench_loop.py``'s scene) written once to
   Parquet (a 600 s simulation repeated end to end in time, so that a day of data
   costs one short simulation), then ``mudeca estimate`` and ``mudeca fuse``
   (``--out fused.parquet``) on it, each as its own process: wall time, plots/s and
   its peak RSS (``ru_maxrss`` of that process alone).  The target is a peak RSS of
   at most 1.5 GB each, whatever the length.
2. **Process-level throughput** at 60 000 plots, 50 targets (a 60 s simulation,
   ``plots.csv``): ``mudeca fuse plots.csv ... --out fused.parquet`` and with CSV
   output, and ``mudeca estimate``, best of ``--repeat``, start-up removed: the time
   of the same command on a file of the first 200 plots is subtracted.

    python benchmarks/bench_io.py [--plots 10000000] [--repeat 3] [--dir DIR]
                                  [--skip-long] [--skip-small]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

def _simulate(out: Path, duration: float, targets: int = 50) -> Path:
    """Simulate the scene into ``out`` (plots.csv, sensors.toml); return the folder."""
    from mudeca.scenarios.evaluation.simulated import write_simulation
    from mudeca.scenarios.simulation.scenario import scenario_from_string
    from mudeca.scenarios.simulation.simulate import simulate

    out.mkdir(parents=True, exist_ok=True)
    from bench_loop import TEMPLATE  # (the loop benchmark's scene, at its 0.1 s period)

    scen = scenario_from_string(TEMPLATE.format(duration=duration, targets=targets, period=0.1,
                                                phase=0.05, rotation_a="", rotation_b=""))
    write_simulation(simulate(scen, seed=1), out)
    return out


LONG = """
[scenario]
name = "bench_io_long"
description = "an hour of a long recording"
t0 = {t0}
duration = {duration}
seed = {seed}

[[sensor]]
id = "A"
position = [0.0, 0.0, 20.0]
sigma = {{ range = 15.0, azimuth = 0.1, elevation = 0.1 }}
reference = true
period = 0.1
pd = 0.98
max_range = 100000.0

[[sensor]]
id = "B"
position = [1000.0, 0.0, 20.0]
sigma = {{ range = 20.0, azimuth = 0.12, elevation = 0.12 }}
period = 0.1
phase = 0.05
pd = 0.98
max_range = 100000.0
bias = {{ range = 300.0, azimuth = 0.6, elevation = 0.4 }}

{targets}
"""


def _long_parquet(n_plots: int, path: Path, in_coverage: int = 50, seed: int = 11) -> int:
    """``n_plots`` plots of one continuous recording, simulated an hour at a time.

    Aircraft fly straight through a 60 km disc about the radars (100 km coverage) all
    along, about ``in_coverage`` of them in coverage at a time (the traffic of
    ``benchmarks/soak_24h.py``, at a 0.1 s period): the same aircraft and biases
    throughout, a new noise seed per hour, the hours written to Parquet as they come.
    """
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from mudeca.scenarios.simulation.scenario import scenario_from_string
    from mudeca.scenarios.simulation.simulate import simulate

    hours = n_plots / (2 * 0.98 * 10 * in_coverage) / 3600.0 + 1.0
    count = int(in_coverage * hours * 3600.0 / 900.0) + 1  # ~15 min in coverage each
    rng = np.random.default_rng(seed)
    rho = 60e3 * np.sqrt(rng.random(count))
    th = rng.uniform(0.0, 2 * np.pi, count)
    pos = np.c_[rho * np.sin(th), rho * np.cos(th), rng.uniform(1e3, 11e3, count)]
    hd, sp = rng.uniform(0.0, 2 * np.pi, count), rng.uniform(150.0, 280.0, count)
    vel = np.c_[sp * np.sin(hd), sp * np.cos(hd), np.zeros(count)]
    t_cross = rng.uniform(0.0, hours * 3600.0, count)
    writer, done, h, step = None, 0, 0, 600.0
    while done < n_plots:
        t0 = h * step
        span = 170e3 / sp
        near = (t_cross + span >= t0) & (t_cross - span <= t0 + step)
        lines = []
        for k in np.flatnonzero(near):
            st = pos[k] + vel[k] * (t0 - t_cross[k])
            lines.append(f"[[target]]\nid = \"A{k}\"\nstart = [{st[0]:.3f}, {st[1]:.3f}, "
                         f"{st[2]:.3f}]\nvelocity = [{vel[k, 0]:.6f}, {vel[k, 1]:.6f}, 0.0]\n")
        text = LONG.format(t0=t0, duration=step, seed=seed + h, targets="\n".join(lines))
        sim = simulate(scenario_from_string(text, "bench_io_long"))
        df = sim.plots_frame() if hasattr(sim, "plots_frame") else _frame(sim)
        df = df.iloc[: n_plots - done].copy()
        df["plot_id"] = np.arange(done, done + len(df), dtype=np.int64)
        table = pa.Table.from_pandas(df, preserve_index=False)
        if writer is None:
            writer = pq.ParquetWriter(path, table.schema)
        writer.write_table(table, row_group_size=250_000)
        done += len(df)
        h += 1
    writer.close()
    return done


def _frame(sim):
    """A simulation's plots table as ``mudeca simulate`` writes it."""
    import tempfile

    import pandas as pd

    from mudeca.scenarios.evaluation.simulated import write_simulation

    with tempfile.TemporaryDirectory() as d:
        write_simulation(sim, Path(d))
        return pd.read_csv(Path(d) / "plots.csv", dtype={"mode_s": str, "truth_id": str})


def _measure(cmd: list[str]) -> dict:
    """Run ``cmd`` in a child of a fresh process: its wall time and its own peak RSS."""
    probe = [sys.executable, __file__, "--probe", json.dumps(cmd)]
    r = subprocess.run(probe, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{r.stderr}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def _probe(cmd: list[str]) -> None:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    rss_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # kB on Linux
    if r.returncode != 0:
        print(r.stdout, r.stderr, file=sys.stderr)
        sys.exit(r.returncode)
    print(json.dumps({"wall": wall, "rss_mb": rss_kb / 1024.0, "stdout": r.stdout}))


def _mudeca(*args: object) -> list[str]:
    return [sys.executable, "-m", "mudeca.scenarios.cli", *map(str, args), "--quiet"]


def _long(work: Path, n_plots: int) -> None:
    base = _simulate(work / "block", 1.0)  # its sensors file
    path = work / "long.parquet"
    t0 = time.perf_counter()
    n = _long_parquet(n_plots, path)
    print(f"long recording: {n:.3g} plots, {path.stat().st_size / 1e6:.0f} MB Parquet "
          f"(written in {time.perf_counter() - t0:.0f} s)")
    sensors = base / "sensors.toml"
    for name, cmd in (
        ("estimate", _mudeca("estimate", path, "--sensors", sensors, "--out",
                             work / "long.json")),
        ("fuse", _mudeca("fuse", path, "--sensors", sensors, "--out",
                         work / "long_fused.parquet")),
    ):
        m = _measure(cmd)
        print(f"  mudeca {name:<8} {m['wall']:7.1f} s  {n / m['wall']:9.3g} plots/s  "
              f"peak RSS {m['rss_mb']:6.0f} MB  {'ok' if m['rss_mb'] <= 1536 else 'OVER'} "
              "(target <= 1.5 GB)")
    (work / "long_fused.parquet").unlink(missing_ok=True)


def _small(work: Path, repeat: int) -> None:
    import pandas as pd

    base = _simulate(work / "small", 60.0)
    plots, sensors = base / "plots.csv", base / "sensors.toml"
    n = len(pd.read_csv(plots, usecols=["time"]))
    tiny = base / "tiny.csv"
    pd.read_csv(plots, dtype=str, keep_default_na=False).head(200).to_csv(tiny, index=False)
    print(f"process level: {n} plots, 50 targets, two radars (best of {repeat}, start-up "
          "removed: minus the time of the first 200 plots)")
    runs = {
        "fuse --out fused.parquet": ("fuse", "--out", work / "fused.parquet"),
        "fuse --out fused.csv": ("fuse", "--out", work / "fused.csv"),
        "estimate": ("estimate", "--out", work / "r.json"),
    }
    for label, (cmd, *out) in runs.items():
        best = {}
        for f in (tiny, plots):
            walls = [_measure(_mudeca(cmd, f, "--sensors", sensors, *out))["wall"]
                     for _ in range(repeat)]
            best[f] = min(walls)
        net = best[plots] - best[tiny]
        print(f"  mudeca {label:<26} {best[plots]:6.2f} s (start-up {best[tiny]:.2f} s): "
              f"{n / net:9.3g} plots/s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plots", type=float, default=1e7, help="plots of the long recording")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dir", default=None, help="work folder (default: a temporary one)")
    ap.add_argument("--skip-long", action="store_true")
    ap.add_argument("--skip-small", action="store_true")
    ap.add_argument("--probe", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.probe is not None:
        _probe(json.loads(args.probe))
        return
    with tempfile.TemporaryDirectory(dir=args.dir) as d:
        work = Path(d)
        if not args.skip_small:
            _small(work, args.repeat)
        if not args.skip_long:
            _long(work, int(args.plots))


if __name__ == "__main__":
    main()
