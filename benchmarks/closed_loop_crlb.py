"""Closed-loop estimate against the Cramer-Rao bound over many seeds.

For each scenario and seed: simulate, run the μ-DECA loop on the unlabelled
plots, and compare the final estimate with the true relative bias in units
of sqrt(CRLB) (the bound from truth-associated plots).  Prints per scenario
and component: RMSE / sqrt(CRLB), the largest |error| / sqrt(CRLB), the draws
beyond 3 and 4 sqrt(CRLB), and the reported sigma / sqrt(CRLB) (its smallest
and largest over the seeds).  On the closed loop it also scores the
association after convergence, as ``mudeca run`` does
(:func:`mudeca.scenarios.evaluation.run.settling` and
:func:`~mudeca.scenarios.evaluation.run.association_score`): per scenario over
the seeds, target plots on their main track, clutter plots on confirmed tracks,
confirmed false tracks per hour and track breaks per target-hour (the worst
seed beside the mean; ``--per-seed`` lists every seed).

    python benchmarks/closed_loop_crlb.py [--seeds 20] [--estimator gls] [scenario ...]
    python benchmarks/closed_loop_crlb.py shipborne --seeds 300 --first-seed 0 --truth-association
    python benchmarks/closed_loop_crlb.py opensky --seeds 12 --first-seed 1
    python benchmarks/closed_loop_crlb.py shipborne --truth-association --swap-labels 0.05
    python benchmarks/closed_loop_crlb.py terminal enroute --seeds 20 --first-seed 0 --per-seed
    python benchmarks/closed_loop_crlb.py drift --estimator ekf --no-adaptive

``--swap-labels F``: with ``--truth-association``, a fraction ``F`` of the plots
is labelled with another target (wrong associations the estimator must reject).
``--associate-by``: with ``--truth-association``, the labels go through the
``mudeca estimate --associate-by`` path (:func:`mudeca.bias.labelled.estimate_labelled`,
batches of its default update interval) instead of one batch.

    python benchmarks/closed_loop_crlb.py shipborne short_baseline --seeds 20 --first-seed 0 \
        --truth-association --associate-by --swap-labels 0.05 --estimator gls
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
import pandas as pd
from scipy import stats
from tqdm import tqdm

from mudeca.bias.labelled import estimate_labelled
from mudeca.bias.loop import loop_estimator, run_loop
from mudeca.bias.protocol import AssociatedBatch
from mudeca.scenarios.evaluation.run import association_score, settling
from mudeca.scenarios.evaluation.truth import relative_truth, truth_crlb, truth_labels
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.sensors import BIAS_COMPONENTS, STRIDE


def swapped_labels(labels: np.ndarray, fraction: float, seed: int) -> np.ndarray:
    """``labels`` with a ``fraction`` of the labelled plots given another target's label."""
    rng = np.random.default_rng([seed, 5])
    out = labels.copy()
    targets = np.unique(labels[labels >= 0])
    if fraction <= 0.0 or targets.size < 2:
        return out
    idx = np.flatnonzero(labels >= 0)
    pick = rng.choice(idx, size=int(round(fraction * idx.size)), replace=False)
    shift = rng.integers(1, targets.size, size=pick.size)  # never the own target
    pos = np.searchsorted(targets, labels[pick])
    out[pick] = targets[(pos + shift) % targets.size]
    return out


def closed_loop_errors(name: str, seeds, estimator: str = "gls",
                       trajectories: str | None = None,
                       truth_association: bool = False, swap: float = 0.0,
                       associate_by: bool = False, **options
                       ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per seed, sensor and component: error / sqrt(CRLB) and sigma / sqrt(CRLB); and
    (closed loop only, else empty) per seed the association scored after convergence.

    ``truth_association``: instead of the loop, the batch estimator fed the
    simulator's true association of every plot (what the loop is up against).
    """
    rows, tracking = [], []
    scen = load_scenario(name, trajectories if name == "opensky" else None)
    for seed in tqdm(seeds, desc=name, leave=False):
        sim = simulate(scen, seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if truth_association and associate_by:
                labels = swapped_labels(truth_labels(sim), swap, seed)
                final = estimate_labelled(sim.plot_arrays(), labels, sim.sensors, estimator,
                                          **options).estimate
            elif truth_association:
                est = loop_estimator(estimator, sim.sensors, **options)
                labels = swapped_labels(truth_labels(sim), swap, seed)
                est.update(AssociatedBatch.of(sim.plot_arrays(), labels))
                final = est.finalize()
            else:
                closed = run_loop(sim.plot_arrays(), sim.sensors,
                                  loop_estimator(estimator, sim.sensors, **options),
                                  fuse=False)
                final = closed.estimate
                tracking.append(_tracking_row(name, seed, sim, closed))
        truth = relative_truth(sim)
        sd = np.sqrt(np.diag(truth_crlb(sim)))
        for k, s in enumerate(sim.sensors):
            if s.reference:
                continue
            sigma = final.sigma(s.id, full=True)
            for c in s.bias_index:
                j = STRIDE * k + c
                e = final.vector[j] - truth.vector[j]
                e = float(wrap_angle(e)) if c in (1, 2) else float(e)
                rows.append({"scenario": name, "seed": seed, "sensor": s.id,
                             "component": BIAS_COMPONENTS[c], "z": e / sd[j],
                             "s": float(sigma[c]) / sd[j]})
    return pd.DataFrame(rows), pd.DataFrame(tracking)


def _tracking_row(name: str, seed: int, sim, closed) -> dict:
    """The closed loop's association after convergence, as ``mudeca run`` scores it."""
    settled = settling(sim, closed)
    t = sim.plot_arrays().time
    a = association_score(closed.labels, truth_labels(sim), t, settled.after)
    q = a.tracking
    return {"scenario": name, "seed": seed, "plots": int(t.size),
            "scored_after_s": settled.after - float(t.min()),
            "accuracy": a.accuracy, "clutter_on_tracks": q.clutter_on_tracks_fraction,
            "false_tracks": q.false_tracks, "false_tracks_per_hour": q.false_tracks_per_hour,
            "breaks": q.track_breaks,
            "breaks_per_10_target_hours": 10.0 * q.track_breaks_per_target_hour}


def tracking_summary(tr: pd.DataFrame) -> pd.DataFrame:
    """Per scenario over the seeds: the mean and the worst seed of every tracking figure."""
    g = tr.groupby("scenario")
    return pd.DataFrame({
        "runs": g.size(),
        "accuracy_mean": g.accuracy.mean(), "accuracy_min": g.accuracy.min(),
        "clutter_on_tracks_mean": g.clutter_on_tracks.mean(),
        "clutter_on_tracks_max": g.clutter_on_tracks.max(),
        "false_tracks_per_hour_mean": g.false_tracks_per_hour.mean(),
        "false_tracks_per_hour_max": g.false_tracks_per_hour.max(),
        "breaks_per_10_target_h_mean": g.breaks_per_10_target_hours.mean(),
        "breaks_per_10_target_h_max": g.breaks_per_10_target_hours.max(),
        "scored_after_s_max": g.scored_after_s.max(),
    })


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenarios", nargs="*", default=["shipborne", "short_baseline", "atc"])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--estimator", default="gls")
    ap.add_argument("--trajectories", help="OpenSky state-vector CSV for the opensky scenario")
    ap.add_argument("--truth-association", action="store_true",
                    help="batch estimator on the true association instead of the closed loop")
    ap.add_argument("--swap-labels", type=float, default=0.0, metavar="F",
                    help="with --truth-association: give this fraction of the plots another "
                         "target's label (default: 0)")
    ap.add_argument("--per-seed", action="store_true",
                    help="also list every seed's errors and (closed loop) association")
    ap.add_argument("--associate-by", action="store_true",
                    help="with --truth-association: through estimate_labelled, the "
                         "`estimate --associate-by` path, in batches")
    ap.add_argument("--no-adaptive", action="store_true",
                    help="rls/sliding/ekf: without the drift monitor (adaptive=False)")
    a = ap.parse_args()
    opts = {"adaptive": False} if a.no_adaptive else {}
    seeds = range(a.first_seed, a.first_seed + a.seeds)
    parts = [closed_loop_errors(n, seeds, a.estimator, a.trajectories,
                                a.truth_association, a.swap_labels, a.associate_by, **opts)
             for n in a.scenarios]
    df = pd.concat([p[0] for p in parts])
    g = df.groupby(["scenario", "sensor", "component"])
    z = g.z
    out = pd.DataFrame({"runs": z.size(), "rmse_over_sqrt_crlb": z.apply(lambda z: np.sqrt(
        np.mean(z**2))), "mean_over_sqrt_crlb": z.mean(), "max_abs_over_sqrt_crlb":
        z.apply(lambda z: np.abs(z).max()),
        "beyond_3": z.apply(lambda z: int(np.sum(np.abs(z) > 3.0))),
        "beyond_4": z.apply(lambda z: int(np.sum(np.abs(z) > 4.0))),
        "sigma_over_sqrt_crlb_min": g.s.min(), "sigma_over_sqrt_crlb_max": g.s.max()})
    # an efficient estimator's error exceeds 3 sigma with probability 0.27 % per draw
    out["expected_beyond_3"] = (out.runs * 2.0 * stats.norm.sf(3.0)).round(2)
    with pd.option_context("display.width", 250, "display.max_columns", 30):
        print(out.round(3).to_string())
        print(f"\nall draws: {len(df)}, beyond 3 sqrt(CRLB): {int((df.z.abs() > 3).sum())}, "
              f"beyond 4: {int((df.z.abs() > 4).sum())}")
        tr = pd.concat([p[1] for p in parts if len(p[1])]) if any(len(p[1]) for p in parts) \
            else pd.DataFrame()
        if len(tr):
            print("\nassociation after convergence (closed loop), over the seeds:")
            print(tracking_summary(tr).round(4).to_string())
        if a.per_seed:
            print("\nper seed: error / sqrt(CRLB) and sigma / sqrt(CRLB)")
            print(df.pivot_table(index=["scenario", "seed"], columns=["sensor", "component"],
                                 values=["z", "s"]).round(2).to_string())
            if len(tr):
                print("\nper seed: association after convergence")
                print(tr.set_index(["scenario", "seed"]).round(4).to_string())


if __name__ == "__main__":
    main()
