"""A clock offset between two radars, estimated and ignored (the ``clock`` scenario).

Closed loop on unlabelled plots (rotating radars, clutter, Pd 0.92), seeded runs:

* ``--offset 0.3`` (and the scenario's own 0.5 s): APR-B estimates range, azimuth,
  elevation, range gain and clock offset; per component the error over sqrt(CRLB)
  (RMS over seeds, largest, how many beyond 3) and the reported sigma over
  sqrt(CRLB);
* ``--ignore``: the same plots, APR-B estimating only range, azimuth and elevation
  (its range gain and clock offset left out of the model), the polar errors
  against the truth and the bound of the full model.

    python benchmarks/clock_offset.py --seeds 20 --offset 0.3
    python benchmarks/clock_offset.py --seeds 20 --ignore
"""

from __future__ import annotations

import argparse
import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from mudeca.bias.loop import loop_estimator, run_loop
from mudeca.scenarios.evaluation.truth import relative_truth, truth_crlb
from mudeca.scenarios.simulation.scenario import scenario_from_string
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.sensors import BIAS_COMPONENTS, STRIDE, SensorSet

BUILTIN = Path(__file__).resolve().parents[1] / "scenarios" / "simulation" / "builtin"


def scenario(offset: float | None):
    text = (BUILTIN / "clock.toml").read_text()
    if offset is not None:
        text, n = re.subn(r"time = [0-9.]+ }", f"time = {offset} }}", text)
        assert n == 1
    return scenario_from_string(text, "clock.toml")


def polar_only(sensors: SensorSet) -> SensorSet:
    from dataclasses import replace

    return SensorSet(tuple(replace(s, estimate=None) for s in sensors), sensors.origin)


def run(seeds: range, offset: float | None, ignore: bool, estimator: str) -> pd.DataFrame:
    sc = scenario(offset)
    rows = []
    for seed in seeds:
        sim = simulate(sc, seed=seed)
        truth = relative_truth(sim)
        sd = np.sqrt(np.diag(truth_crlb(sim)))
        sensors = polar_only(sim.sensors) if ignore else sim.sensors
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = run_loop(sim.plot_arrays(), sensors, loop_estimator(estimator, sensors),
                           fuse=False)
        est = res.estimate
        for k, s in enumerate(sensors):
            if s.reference:
                continue
            sig = est.sigma(s.id, full=True)
            for c in s.bias_index:
                j = STRIDE * k + c
                e = est.vector[j] - truth.vector[j]
                e = float(wrap_angle(e)) if c in (1, 2) else float(e)
                rows.append({"seed": seed, "sensor": s.id, "component": BIAS_COMPONENTS[c],
                             "z": e / sd[j], "s": sig[c] / sd[j]})
        print(f"seed {seed}: " + " ".join(f"{r['component']} {r['z']:+.2f}"
                                          for r in rows if r["seed"] == seed), flush=True)
    return pd.DataFrame(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--offset", type=float, default=None,
                    help="APR-B's clock offset, s (default: the scenario's 0.5)")
    ap.add_argument("--ignore", action="store_true",
                    help="leave range gain and clock offset out of APR-B's model")
    ap.add_argument("--estimator", default="gls")
    a = ap.parse_args()
    df = run(range(a.first_seed, a.first_seed + a.seeds), a.offset, a.ignore, a.estimator)
    g = df.groupby("component", sort=False)
    table = pd.DataFrame({
        "rms_z": g["z"].apply(lambda z: float(np.sqrt(np.mean(z**2)))),
        "mean_z": g["z"].mean(),
        "max_abs_z": g["z"].apply(lambda z: float(np.max(np.abs(z)))),
        "beyond_3": g["z"].apply(lambda z: int(np.sum(np.abs(z) > 3))),
        "sigma_over_sqrt_crlb": g["s"].median(),
    })
    what = "ignored (range, azimuth, elevation only)" if a.ignore else "estimated"
    print(f"\nclock scenario, offset {a.offset or 0.5} s, {what}, {a.estimator}, "
          f"{a.seeds} seeds from {a.first_seed}: error / sqrt(CRLB of the full model)")
    print(table.round(3).to_string())


if __name__ == "__main__":
    main()
