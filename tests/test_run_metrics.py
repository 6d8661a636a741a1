"""The typed run metrics: convergence per component and sensor, association with clutter,
false tracks and track breaks, and the metrics.json form."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mudeca.scenarios.evaluation.metrics import (
    association_accuracy,
    convergence,
    track_quality,
)
from mudeca.scenarios.evaluation.run import measurement_errors, run_scenario, summary_table
from mudeca.scenarios.evaluation.run_metrics import AssociationScore, rounded
from mudeca.scenarios.simulation.scenario import load_scenario_file, scenario_from_string


def _frames():
    t = np.arange(1.0, 11.0)
    # range settles from t = 4, azimuth from t = 7; elevation never (last update outside)
    err = pd.DataFrame({"time": t, "sensor": "A",
                        "range": np.where(t < 4, 5.0, 0.5),
                        "azimuth": np.where(t < 7, 5.0, 1.5),
                        "elevation": np.where(t == 10, 9.0, 0.1)})
    two_d = err.assign(sensor="B", elevation=np.nan)
    bound = pd.DataFrame({"time": [0.0], "sensor": ["A"], "range": [1.0], "azimuth": [1.0],
                          "elevation": [1.0]})
    bound_b = bound.assign(sensor="B", elevation=np.nan)
    return pd.concat([err, two_d]), pd.concat([bound, bound_b])


def test_convergence_per_component_and_sensor():
    errors, bound = _frames()
    c = convergence(errors, bound, k=2.0, t0=1.0)
    a, b = c["A"], c["B"]
    assert a.component_time_s == {"range": 3.0, "azimuth": 6.0, "elevation": None}
    assert a.time_s is None and a.max_ratio_after is None
    # a 2-D sensor has no elevation; it converges when its azimuth does
    assert b.component_time_s == {"range": 3.0, "azimuth": 6.0}
    assert b.time_s == 6.0 and b.max_ratio_after == pytest.approx(1.5)


def test_rounded_to_six_significant_digits():
    doc = rounded({"a": 0.7250000000000001, "b": [np.float64(1 / 3), np.int64(7)],
                   "c": float("nan"), "d": None, "e": True})
    assert json.dumps(doc) == '{"a": 0.725, "b": [0.333333, 7], "c": null, "d": null, "e": true}'


# --- association with clutter, false tracks, track breaks (hand-made labels) ----------


def _labelled():
    """Targets A, B, C and clutter (None) with known answers.

    A (t = 0..9): track 0, then track 1 from t = 5 (one break); B (t = 0..9): track 2;
    C (t = 0..3): two plots on track 4, which has three clutter plots (a false track);
    clutter: t = 0, 1, 2 on track 3 (clutter only: false), t = 3 and 5 unlabelled,
    t = 4 on A's track 0 (which stays A's: 5 of A's plots against 1 clutter plot).
    """
    t = np.arange(10.0)
    truth = ["A"] * 10 + ["B"] * 10 + ["C"] * 4 + [None] * 6 + [None] * 3
    time = np.concatenate((t, t, t[:4], t[:6], [0.5, 1.5, 2.5]))
    labels = np.concatenate(([0] * 5 + [1] * 5, [2] * 10, [4, 4, -1, -1],
                             [3, 3, 3, -1, 0, -1], [4, 4, 4]))
    return labels, np.array(truth, dtype=object), time


def test_association_counts_target_plots_only():
    labels, truth, time = _labelled()
    a = association_accuracy(labels, truth, time)
    # C has no main track (its only track is false): its plots are not associable
    assert a["associable"] == 20 and a["correct"] == 20 and a["accuracy"] == 1.0
    assert a["tracks"] == 5 and a["false_tracks"] == 2 and a["duplicates"] == 0
    assert a["targets"] == 3 and a["targets_tracked"] == 2
    # C's two plots on the false track are impure
    assert a["purity"] == pytest.approx(20 / 22)
    codes = pd.factorize(truth)[0]  # clutter as -1 codes gives the same answer
    assert association_accuracy(labels, codes, time) == a


def test_track_quality_on_known_labels():
    labels, truth, time = _labelled()
    q = track_quality(labels, truth, time)
    assert (q.clutter_plots, q.clutter_on_tracks) == (9, 7)
    assert q.clutter_on_tracks_fraction == pytest.approx(7 / 9)
    assert q.false_tracks == 2 and q.scored_time_s == 9.0
    assert q.false_tracks_per_hour == pytest.approx(2 * 3600 / 9)
    # one break (A: track 0 -> 1); target time 9 + 9 + 3 s
    assert q.track_breaks == 1 and q.target_time_s == 21.0
    assert q.track_breaks_per_target_hour == pytest.approx(3600 / 21)


def test_track_quality_after_a_time():
    labels, truth, time = _labelled()
    q = track_quality(labels, truth, time, after=4.5)
    # scored: t > 4.5; A only on track 1 then, no false track has a plot then
    assert (q.clutter_plots, q.clutter_on_tracks) == (1, 0)
    assert q.false_tracks == 0 and q.false_tracks_per_hour == 0.0 and q.scored_time_s == 4.5
    assert q.track_breaks == 0 and q.target_time_s == 8.0


def test_gaps_and_returns_of_the_main_track():
    """A gap without a main track followed by the same track is no break; a track that
    comes back after another one was the main track is two breaks."""
    t = np.arange(12.0)
    truth = np.array(["D"] * 12, dtype=object)
    # track 5 at t = 0..11 except 3 and 4 (a gap: still its main track there);
    q = track_quality(np.array([5, 5, 5, -1, -1] + [5] * 7), truth, t)
    assert q.track_breaks == 0 and q.clutter_plots == 0
    assert math.isnan(q.clutter_on_tracks_fraction)
    # a shorter track 7 inside track 6's span: track 6 (7 plots) stays the main track
    q = track_quality(np.array([6, 6, 7, 7, 7, 7, 7, 6, 6, 6, 6, 6]), truth, t)
    assert q.track_breaks == 0
    # a longer one takes over and hands back: track 7 (8 plots) is the main one at t = 2..9
    q = track_quality(np.array([6, 6, 7, 7, 7, 7, 7, 7, 7, 7, 6, 6]), truth, t)
    assert q.track_breaks == 2


def test_no_clutter_no_tracks():
    q = track_quality(np.full(4, -1), np.array(["A"] * 4, dtype=object), np.arange(4.0))
    assert q.false_tracks == 0 and q.track_breaks == 0 and q.target_time_s == 3.0
    assert q.track_breaks_per_target_hour == 0.0


def test_tracking_metrics_are_serialised_with_unit_suffixes():
    labels, truth, time = _labelled()
    score = AssociationScore(**association_accuracy(labels, truth, time),
                             tracking=track_quality(labels, truth, time))
    doc = rounded(score.to_json())
    assert doc["false_tracks"] == 2 and score.successions == 1  # A's track 1
    assert doc["tracking"] == {
        "clutter_plots": 9, "clutter_on_tracks": 7, "clutter_on_tracks_fraction": 0.777778,
        "false_tracks": 2, "scored_time_s": 9.0, "false_tracks_per_hour": 800.0,
        "track_breaks": 1, "target_time_s": 21.0, "track_breaks_per_target_hour": 171.429}


# --- mudeca run with clutter, end to end ------------------------------------------------

DENSE_CLUTTER = """
[scenario]
name = "dense_clutter"
description = "two radars, 60 clutter plots each per 1 s report"
duration = 120.0
seed = 3

[[sensor]]
id = "A"
position = [0.0, 0.0, 20.0]
sigma = { range = 15.0, azimuth = 0.1, elevation = 0.1 }
reference = true
period = 1.0
pd = 0.95
max_range = 50000.0
clutter = 60.0

[[sensor]]
id = "B"
position = [1500.0, 300.0, 30.0]
sigma = { range = 20.0, azimuth = 0.12, elevation = 0.12 }
period = 1.0
phase = 0.5
pd = 0.9
max_range = 50000.0
clutter = 60.0
bias = { range = 100.0, azimuth = 0.3, elevation = 0.2 }

[targets]
count = 6
radius = 15000.0
center = [0.0, 35000.0]
altitude = [3000.0, 9000.0]
speed = [150.0, 250.0]
seed = 4
"""


def test_run_scores_clutter_false_tracks_and_breaks(tmp_path):
    rep = run_scenario(scenario_from_string(DENSE_CLUTTER, "dense_clutter.toml"),
                       out=tmp_path, figures=False)
    sim, m = rep.sim, rep.metrics
    a = m.association.closed_all
    assert a.targets == 6  # clutter is no target
    q = a.tracking
    assert q.clutter_plots == int(sim.clutter.sum()) > 10_000
    assert q.clutter_on_tracks == int(((rep.closed.labels >= 0) & sim.clutter).sum())
    assert q.false_tracks_per_hour == pytest.approx(q.false_tracks * 3600 / q.scored_time_s)
    assert q.scored_time_s == pytest.approx(np.ptp(sim.plots["time"]))
    # every target plot is scored as before: associable ones are target plots only
    assert a.associable <= int((~sim.clutter).sum())
    doc = json.loads((tmp_path / "metrics.json").read_text())
    tracking = doc["association"]["closed_after_convergence"]["tracking"]
    assert set(tracking) == {
        "clutter_plots", "clutter_on_tracks", "clutter_on_tracks_fraction", "false_tracks",
        "scored_time_s", "false_tracks_per_hour", "track_breaks", "target_time_s",
        "track_breaks_per_target_hour"}
    table = summary_table(m)
    assert "clutter plots on confirmed tracks" in table and "false tracks per hour" in table
    assert "track breaks per target-hour" in table
    assert max(len(line) for line in table.splitlines()) <= 100


@pytest.mark.slow
def test_run_on_the_rotating_test_scenario_writes_its_files(tmp_path):
    """Rotating radars with clutter end to end: registered, the clutter counted, no
    truth-less plot in the figures' data."""
    sc = load_scenario_file(Path(__file__).parent / "scenarios" / "rotating.toml")
    rep = run_scenario(sc, out=tmp_path)
    for c in rep.metrics.sensors["ENR"].components.values():
        assert abs(c.error_over_sqrt_crlb) < 4.0
    after = rep.metrics.association.closed_after_convergence
    assert after.accuracy >= 0.97 and after.tracking.clutter_on_tracks_fraction <= 0.01
    # tentative tracks never outbid confirmed ones, a rotating radar's tracks confirm on
    # 4 of 5 at an aircraft's speed and are predicted for manoeuvres (measured: 99.7 %,
    # no false track, no break; before, 97.4 %, 18.8 false tracks per hour, 4.1 breaks
    # per target-hour)
    assert after.accuracy >= 0.99
    assert after.tracking.false_tracks_per_hour <= 1.0
    assert after.tracking.track_breaks_per_target_hour <= 1.0
    assert rep.metrics.association.closed_all.targets == 11
    assert rep.metrics.association.closed_all.tracking.clutter_plots == rep.sim.clutter.sum()
    assert len(measurement_errors(rep.sim)) == int((~rep.sim.clutter).sum())
    assert (tmp_path / "metrics.json").is_file() and (tmp_path / "fig2_measurement_errors.png"
                                                     ).is_file()
