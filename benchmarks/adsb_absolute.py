"""Absolute registration against ADS-B on the ``adsb`` scenario, one faulty transponder.

The radars' plots are associated with the ADS-B reports by target (here the
simulator's labels, standing in for an association by Mode S address or an external
tracker: ``mudeca estimate --associate-by address`` on the Mode S radar), then the
GLS solve with ADS-B as the reference gives every radar's absolute biases.  Per
seed: error / sqrt(CRLB) of each radar's range, azimuth and elevation, whether the
faulty aircraft was excluded, and the same solve without any outlier handling.

    python benchmarks/adsb_absolute.py --seeds 20
    python benchmarks/adsb_absolute.py --seeds 20 --with-clock   # + clocks and a range gain

``--closed-loop mode-s`` associates without the truth: the closed loop on the radar plots,
then its tracks with the ADS-B aircraft (by ERA's Mode S addresses and by position,
:mod:`mudeca.bias.adsb_registration`); ``--closed-loop none`` strips ERA's addresses too, so
every track is associated by position.  The bound is that of the true association.

    python benchmarks/adsb_absolute.py --seeds 20 --closed-loop none

``--with-clock`` gives ERA a clock offset of -0.2 s and ERB one of 0.4 s and a range gain
of 60 ppm, and both radars estimate them (absolute, against ADS-B).
"""

from __future__ import annotations

import argparse
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from mudeca.bias.crlb import crlb
from mudeca.bias.solve import solve_relative_bias
from mudeca.scenarios.evaluation.truth import absolute_bias_matrix, noise_free_plots, truth_labels
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.scenario import scenario_from_string
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.sensors import BIAS_COMPONENTS, STRIDE

#: ``--with-clock``: (scenario line, replacement).
CLOCKS = {
    "ERA": ("bias = { range = 120.0, azimuth = -0.15, elevation = 0.08 }",
            'bias = { range = 120.0, azimuth = -0.15, elevation = 0.08, time = -0.2 }\n'
            'estimate = ["range", "azimuth", "elevation", "time"]'),
    "ERB": ("bias = { range = 250.0, azimuth = 0.3, elevation = -0.35 }",
            'bias = { range = 250.0, azimuth = 0.3, elevation = -0.35, range_gain = 60.0, '
            'time = 0.4 }\nestimate = ["range", "azimuth", "elevation", "range_gain", "time"]'),
}


def scenario(with_clock: bool):
    if not with_clock:
        return load_scenario("adsb")
    text = (Path(__file__).resolve().parents[1] / "scenarios" / "simulation" / "builtin"
            / "adsb.toml").read_text()
    for old, new in CLOCKS.values():
        assert old in text
        text = text.replace(old, new)
    return scenario_from_string(text, "adsb_clock.toml")


def closed_loop_labels(sim, mode_s: bool):
    """Joint labels from the closed loop and the track-to-ADS-B association (no truth)."""
    from mudeca.bias.adsb_registration import adsb_closed_loop

    P, S = sim.plot_arrays(), sim.sensors
    if not mode_s and P.address is not None:
        P = replace(P, address=np.where(S.is_adsb[P.sensor], P.address, -1))
    return P, adsb_closed_loop(P, S).labels


def one(sc, seed: int, loop: str | None = None) -> tuple[list[dict], bool]:
    sim = simulate(sc, seed=seed)
    S, lab = sim.sensors, truth_labels(sim)
    X = absolute_bias_matrix(sim)  # (ADS-B is unbiased: the absolute biases are the truth)
    nf = noise_free_plots(sim)
    sd = np.sqrt(np.diag(crlb(nf, lab, S, X)))
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        P, L = sim.plot_arrays(), lab
        if loop is not None:
            P, L = closed_loop_labels(sim, loop == "mode-s")
        est = solve_relative_bias(P, L, S, "gls", outlier_probability=0.999)
        raw = solve_relative_bias(P, L, S, "gls")
    for k, s in enumerate(S):
        if s.is_adsb:
            continue
        for c in s.bias_index:
            j = STRIDE * k + c
            for what, e in (("excluded", est), ("no outlier handling", raw)):
                d = e.vector[j] - X[k, c]
                d = float(wrap_angle(d)) if c in (1, 2) else float(d)
                rows.append({"seed": seed, "run": what, "radar": s.id,
                             "component": BIAS_COMPONENTS[c], "z": d / sd[j],
                             "s": e.sigma(s.id, full=True)[c] / sd[j]})
    return rows, set(est.excluded_adsb) == set(sim.faulty_adsb)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--with-clock", action="store_true")
    ap.add_argument("--closed-loop", choices=("mode-s", "none"), default=None,
                    help="associate by the closed loop and the track-to-ADS-B association "
                         "instead of the truth; 'none': ERA's plots without addresses too")
    a = ap.parse_args()
    sc = scenario(a.with_clock)
    rows, hits = [], 0
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        r, ok = one(sc, seed, a.closed_loop)
        rows += r
        hits += ok
        z = [f"{x['radar']} {x['component'][:4]} {x['z']:+.2f}" for x in r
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
