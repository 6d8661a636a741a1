"""Tracking a drifting bias with default settings: coverage of the reported +-2 sigma.

For each estimator and seed: simulate a scenario (default ``drift``: R2's
azimuth bias 0.5 -> 1.0 deg over 10 min), feed the estimator the plots with
the true association in batches (``--truth-association``, default) or run the
closed loop, and compare every estimate in the history after ``--after``
seconds with the truth at the estimate's time (:func:`truth_series`).
Prints per estimator and component: the fraction of estimates whose +-2 sigma
covers the truth, the RMS error, the mean reported sigma, and the final error
in sigma.  On a constant-bias scenario the same table shows whether the
adaptive rules widen sigma when they should not (coverage should be ~95 %,
sigma near the constant-bias one).

    python benchmarks/drift_tracking.py [--seeds 5] [--estimators ekf rls sliding]
    python benchmarks/drift_tracking.py --closed-loop --seeds 3
    python benchmarks/drift_tracking.py --scenario shipborne --seeds 5
    python benchmarks/drift_tracking.py --no-adaptive        # the rules off, for comparison
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
import pandas as pd

from mudeca.bias.loop import loop_estimator, run_loop
from mudeca.bias.protocol import AssociatedBatch, batch_cuts
from mudeca.scenarios.evaluation.truth import truth_labels, truth_series
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.sensors import BIAS_COMPONENTS, STRIDE, bias_scale


def labelled_history(sim, estimator: str, batch: float, **options) -> list:
    """Estimates after every ``batch`` seconds of truth-associated plots."""
    est = loop_estimator(estimator, sim.sensors, **options)
    plots, labels = sim.plot_arrays(), truth_labels(sim)
    order = np.argsort(plots.time, kind="stable")
    hist, start = [], 0
    for cut in batch_cuts(plots.time[order], batch):
        idx = order[start:cut]
        est.update(AssociatedBatch.of(plots.take(idx), labels[idx]))
        hist.append(est.estimate())
        start = cut
    if start < len(order):
        idx = order[start:]
        est.update(AssociatedBatch.of(plots.take(idx), labels[idx]))
    hist.append(est.finalize())
    return hist


def coverage_rows(sim, hist, after: float, name: str, seed: int) -> list[dict]:
    """Per estimate after ``after`` s and measured component: error, sigma, covered."""
    t0 = float(sim.plots["time"].min())
    hist = [h for h in hist if np.isfinite(h.time) and h.time - t0 >= after]
    if not hist:
        return []
    times = np.array([h.time for h in hist])
    truth = truth_series(sim, times)
    rows = []
    for k, s in enumerate(sim.sensors):
        if s.reference:
            continue
        for c in s.bias_index:
            j = STRIDE * k + c
            e = np.array([h.vector[j] for h in hist]) - truth[:, j]
            if c in (1, 2):
                e = wrap_angle(e)
            sd = np.sqrt(np.array([h.covariance[j, j] for h in hist]))
            scale = bias_scale(c)
            ok = np.isfinite(e) & np.isfinite(sd)
            rows.append({"estimator": name, "seed": seed, "sensor": s.id,
                         "component": BIAS_COMPONENTS[c], "n": int(ok.sum()),
                         "covered": float(np.mean(np.abs(e[ok]) <= 2.0 * sd[ok]))
                         if ok.any() else np.nan,
                         "rms": float(np.sqrt(np.mean(e[ok] ** 2))) * scale,
                         "sigma": float(np.mean(sd[ok])) * scale,
                         "final_z": float(e[-1] / sd[-1]) if ok[-1] else np.nan})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="drift")
    ap.add_argument("--estimators", nargs="*", default=["ekf", "rls", "sliding"])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--after", type=float, default=120.0,
                    help="score estimates this many seconds after the start (default 120)")
    ap.add_argument("--batch", type=float, default=5.0,
                    help="seconds per batch with truth association (default 5)")
    ap.add_argument("--closed-loop", action="store_true",
                    help="run the closed loop instead of the true association")
    ap.add_argument("--no-adaptive", action="store_true", help="adaptive=False")
    a = ap.parse_args()
    opts = {"adaptive": False} if a.no_adaptive else {}
    scen = load_scenario(a.scenario)
    rows = []
    for name in a.estimators:
        t_start = time.perf_counter()
        for seed in range(a.first_seed, a.first_seed + a.seeds):
            sim = simulate(scen, seed=seed)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                if a.closed_loop:
                    res = run_loop(sim.plot_arrays(), sim.sensors,
                                   loop_estimator(name, sim.sensors, **opts), fuse=False)
                    hist = [*res.history, res.estimate]
                else:
                    hist = labelled_history(sim, name, a.batch, **opts)
            rows += coverage_rows(sim, hist, a.after, name, seed)
        print(f"{name}: {time.perf_counter() - t_start:.1f} s", flush=True)
    df = pd.DataFrame(rows)
    g = df.groupby(["estimator", "sensor", "component"], sort=False)
    out = pd.DataFrame({
        "seeds": g.size(),
        "coverage_2sigma": g.apply(lambda d: np.average(d.covered, weights=d.n)),
        "worst_seed_coverage": g.covered.min(),
        "rms_error": g.apply(lambda d: np.sqrt(np.average(d.rms**2, weights=d.n))),
        "mean_sigma": g.sigma.mean(),
        "final_err_over_sigma_rms": g.final_z.apply(lambda z: np.sqrt(np.mean(z**2))),
    })
    print(f"scenario {a.scenario}, {'closed loop' if a.closed_loop else 'truth association'},"
          f" after {a.after:g} s (range m, angles deg)")
    print(out.round(4).to_string())


if __name__ == "__main__":
    main()
