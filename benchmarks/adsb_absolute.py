"""Absolute registration against ADS-B on the ``adsb`` scenario, one faulty transponder.

The radars' plots are associated with the ADS-B reports by target (here the
simulator's labels, standing in for an association by Mode S address or an external
tracker: ``mudeca estimate --associate-by address`` on the Mode S radar), then the
GLS solve with ADS-B as the reference gives every radar's absolute biases.  Per
seed: error / sqrt(CRLB) of each radar's range, azimuth and elevation, whether the
faulty aircraft was excluded, and the same solve without any outlier handling.

    python benchmarks/adsb_absolute.py --seeds 20
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
import pandas as pd

from mudeca.bias.crlb import crlb
from mudeca.bias.solve import solve_relative_bias
from mudeca.scenarios.evaluation.truth import absolute_bias_table, noise_free_plots, truth_labels
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.sensors import STRIDE


def one(seed: int) -> tuple[list[dict], bool]:
    sim = simulate(load_scenario("adsb"), seed=seed)
    S, lab = sim.sensors, truth_labels(sim)
    ab = absolute_bias_table(sim)
    nf = noise_free_plots(sim)
    X = np.zeros((len(S), STRIDE))
    for k, s in enumerate(S):
        if not s.is_adsb:
            X[k, :3] = [ab[s.id]["range"], np.radians(ab[s.id]["azimuth"]),
                        np.radians(ab[s.id]["elevation"])]
    sd = np.sqrt(np.diag(crlb(nf, lab, S, X)))
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est = solve_relative_bias(sim.plot_arrays(), lab, S, "gls", outlier_probability=0.999)
        raw = solve_relative_bias(sim.plot_arrays(), lab, S, "gls")
    for k, s in enumerate(S):
        if s.is_adsb:
            continue
        for c, name in enumerate(("range", "azimuth", "elevation")):
            j = STRIDE * k + c
            for what, e in (("excluded", est), ("no outlier handling", raw)):
                d = e.vector[j] - X[k, c]
                d = float(wrap_angle(d)) if c else float(d)
                rows.append({"seed": seed, "run": what, "radar": s.id, "component": name,
                             "z": d / sd[j], "s": e.sigma(s.id)[c] / sd[j]})
    return rows, set(est.excluded_adsb) == set(sim.faulty_adsb)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    a = ap.parse_args()
    rows, hits = [], 0
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        r, ok = one(seed)
        rows += r
        hits += ok
        z = [f"{x['radar']} {x['component'][:2]} {x['z']:+.2f}" for x in r
             if x["run"] == "excluded"]
        print(f"seed {seed}: faulty excluded (and nothing else): {ok}; " + ", ".join(z),
              flush=True)
    df = pd.DataFrame(rows)
    g = df.groupby(["run", "radar", "component"])
    print(g["z"].agg(rms=lambda z: float(np.sqrt(np.mean(z**2))), mean="mean",
                     max_abs=lambda z: float(np.max(np.abs(z))),
                     beyond_3=lambda z: int(np.sum(np.abs(z) > 3)))
          .join(g["s"].median().rename("sigma_over_sqrt_crlb")).round(3).to_string())
    print(f"\nthe faulty aircraft alone excluded on {hits} of {a.seeds} seeds")


if __name__ == "__main__":
    main()
