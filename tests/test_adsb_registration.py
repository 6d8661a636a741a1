"""Absolute registration against an ADS-B reference (CONTRACT.md section 6).

The ``adsb`` scenario: two biased rotating radars, 60 % of the aircraft broadcasting
ADS-B (NACp 8-10), one with a faulty position source 1.8 km off.  Association by the
simulator's target labels here (the test may read them); the command line's
``--associate-by address`` path on the Mode S radar below.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from mudeca.bias.crlb import crlb
from mudeca.bias.solve import solve_relative_bias
from mudeca.scenarios.evaluation.truth import absolute_bias_table, noise_free_plots, truth_labels
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.sensors import STRIDE


@pytest.fixture(scope="module")
def run():
    sim = simulate(load_scenario("adsb"), seed=4)
    S, lab = sim.sensors, truth_labels(sim)
    ab = absolute_bias_table(sim)
    X = np.zeros((len(S), STRIDE))
    for k, s in enumerate(S):
        if not s.is_adsb:
            X[k, :3] = [ab[s.id]["range"], np.radians(ab[s.id]["azimuth"]),
                        np.radians(ab[s.id]["elevation"])]
    sd = np.sqrt(np.diag(crlb(noise_free_plots(sim), lab, S, X)))
    return sim, S, lab, X, sd


def _z(est, S, X, sd):
    out = []
    for k, s in enumerate(S):
        if s.is_adsb:
            continue
        d = est.vector[STRIDE * k : STRIDE * k + 3] - X[k, :3]
        d[1:] = wrap_angle(d[1:])
        out.append(d / sd[STRIDE * k : STRIDE * k + 3])
    return np.concatenate(out)


def test_every_radar_is_registered_absolutely_and_the_faulty_aircraft_excluded(run):
    sim, S, lab, X, sd = run
    assert S.reference.is_adsb
    est = solve_relative_bias(sim.plot_arrays(), lab, S, "gls", outlier_probability=0.999)
    assert est.excluded_adsb == tuple(sim.faulty_adsb)  # that one, and no other
    z = _z(est, S, X, sd)
    assert np.all(np.abs(z) < 4.0), z
    # reported sigma at the bound
    for k, s in enumerate(S):
        if not s.is_adsb:
            r = est.sigma(s.id) / sd[STRIDE * k : STRIDE * k + 3]
            assert np.all((r > 0.9) & (r < 1.15)), r


def test_without_outlier_handling_the_faulty_aircraft_biases_every_radar(run):
    sim, S, lab, X, sd = run
    est = solve_relative_bias(sim.plot_arrays(), lab, S, "gls")
    assert est.excluded_adsb == ()
    assert np.max(np.abs(_z(est, S, X, sd))) > 10.0


def test_estimate_associates_by_address_and_reports_the_excluded(tmp_path):
    d = tmp_path / "sim"
    cmd = [sys.executable, "-m", "mudeca.scenarios.cli"]
    subprocess.run([*cmd, "simulate", "adsb", "--out", str(d), "--seed", "4"], check=True,
                   capture_output=True)
    truth = json.loads((d / "truth.json").read_text())
    p = subprocess.run([*cmd, "estimate", str(d / "plots.csv"), "--sensors",
                        str(d / "sensors.toml"), "--associate-by", "address", "--out",
                        str(tmp_path / "r.json")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["reference"] == "ADSB"
    assert r["adsb_excluded"] == truth["truth_faulty_adsb"]
    # ERA (Mode S) is registered against ADS-B; ERB gives no address: null and a warning
    era, tru = r["biases"]["ERA"], truth["biases"]["ERA"]
    for c in ("range", "azimuth", "elevation"):
        assert abs(era[c] - tru[c]) < 4 * era["sigma"][c]
    assert r["biases"]["ERB"]["range"] is None
    assert "ERB.range" in p.stderr and "excluded as faulty" in p.stdout


def test_a_long_stream_against_adsb_keeps_the_retired_plots_in_its_final_estimate(run):
    """``max_stored`` with an ADS-B reference: once plots are retired, the final estimate
    still holds them (their normal equations), as without retirement; a full solve at the
    end would see the stored tail only (a larger sigma, another value)."""
    from mudeca.bias.least_squares import BatchLeastSquares
    from mudeca.bias.protocol import AssociatedBatch

    sim, S, lab, X, sd = run
    plots = sim.plot_arrays()
    order = np.argsort(plots.time, kind="stable")
    plots, lab = plots.take(order), lab[order]
    edges = np.searchsorted(plots.time, np.arange(30.0, plots.time.max(), 30.0))
    ests = {}
    for cap in (None, 6000):
        est = BatchLeastSquares(S, "gls", max_stored=cap, outlier_probability=0.999)
        for idx in np.split(np.arange(len(plots)), edges):
            est.update(AssociatedBatch(plots.take(idx), lab[idx], float(plots.time[idx].max())))
            est.estimate()
        ests[cap] = (est.finalize(), est.retired_plots)
    (full, n0), (capped, n1) = ests[None], ests[6000]
    assert n0 == 0 and n1 > len(plots) / 2
    for s in S:
        if s.is_adsb:
            continue
        r = capped.sigma(s.id) / full.sigma(s.id)
        assert np.all(np.abs(r - 1.0) < 0.1), (s.id, r)
        d = (capped.value(s.id) - full.value(s.id)) / full.sigma(s.id)
        assert np.all(np.abs(d) < 0.5), (s.id, d)
    assert tuple(sim.faulty_adsb) == capped.excluded_adsb


def test_sliding_registers_against_adsb_and_rls_ekf_say_they_cannot(run):
    from mudeca.bias.labelled import estimate_labelled
    from mudeca.bias.registry import make_estimator

    sim, S, lab, X, sd = run
    for name in ("rls", "ekf"):
        with pytest.raises(ValueError, match="radar plots only"):
            make_estimator(name, S)
    est = estimate_labelled(sim.plot_arrays(), lab, S, "sliding", window=600.0).estimate
    assert est.excluded_adsb == tuple(sim.faulty_adsb)
    for k, s in enumerate(S):
        if s.is_adsb:
            continue
        j = slice(STRIDE * k, STRIDE * k + 3)
        d = est.vector[j] - X[k, :3]
        d[1:] = wrap_angle(d[1:])
        assert np.all(np.abs(d) < 4 * est.sigma(s.id)), (s.id, d / est.sigma(s.id))
