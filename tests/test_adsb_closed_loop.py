"""The closed loop with ADS-B as the reference: tracks associated with ADS-B aircraft.

Unit tests of the track-to-ADS-B association on hand-made geometry (the right
aircraft, ambiguity, brief crossings, swapped tracks, Mode S addresses), then the
whole loop on the ``adsb`` scenario with the radars' addresses removed: every
track associated by position, the association checked against the simulator's
labels (which only the test reads), the absolute biases against the bound, and the
command line.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from mudeca.association.adsb_tracks import segment_labels, track_addresses
from mudeca.bias.adsb_registration import TRACK_LABEL_BASE, adsb_closed_loop
from mudeca.bias.crlb import crlb
from mudeca.bias.fixed import FixedBias, radar_estimate
from mudeca.bias.loop import run_loop
from mudeca.bias.solve import compensate, solve_relative_bias
from mudeca.scenarios.evaluation.truth import (
    absolute_bias_matrix,
    absolute_bias_table,
    noise_free_plots,
    truth_labels,
)
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.adsb import AdsbPoints
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.radar_subset import radar_subset
from mudeca.tracker.sensors import STRIDE

# ---- the association on hand-made geometry ------------------------------------------


def _reports(paths: dict[int, np.ndarray], t: np.ndarray, sigma: float = 10.0) -> AdsbPoints:
    """ADS-B reports of each address along ``paths[address]`` (positions at ``t``)."""
    addr = np.concatenate([np.full(t.size, a) for a in paths])
    q = np.concatenate(list(paths.values()))
    n = q.shape[0]
    C = np.tile(np.diag([sigma**2, sigma**2, 25.0]), (n, 1, 1))
    return AdsbPoints(np.arange(n), np.zeros(n, np.int64), np.tile(t, len(paths)), q, C,
                      np.full(n, sigma), np.full(n, 5.0), np.ones(n, bool), addr)


def _line(t, start, velocity):
    return np.asarray(start, float) + np.outer(t, velocity)


T_ADSB = np.arange(0.0, 600.0, 1.0)
T_RADAR = np.arange(0.5, 600.0, 6.0)


def test_each_track_gets_its_aircraft_despite_an_offset_of_the_whole_picture():
    # two aircraft 8 km apart on parallel courses; the radar picture is 700 m off
    # (a reference radar's absolute bias), more than the noise, less than the spacing
    a = {0xABC001: _line(T_ADSB, [0, 0, 9000], [230, 0, 0]),
         0xABC002: _line(T_ADSB, [0, 8000, 9500], [230, 0, 0])}
    pts = _reports(a, T_ADSB)
    off = np.array([500.0, -490.0, 0.0])
    rng = np.random.default_rng(1)
    q = np.concatenate([_line(T_RADAR, [0, 0, 9000], [230, 0, 0]),
                        _line(T_RADAR, [0, 8000, 9500], [230, 0, 0])]) + off
    q += rng.normal(0, 80, q.shape)
    lab = np.repeat([7, 3], T_RADAR.size)
    res = track_addresses(np.tile(T_RADAR, 2), q, lab, pts)
    got = dict(zip(res.label.tolist(), res.address.tolist(), strict=True))
    assert got == {7: 0xABC001, 3: 0xABC002}
    assert not res.by_address.any()
    assert np.all(np.abs(res.distance - 700.0) < 60.0)
    assert res.of(np.array([3, 7, -1, 5])).tolist() == [0xABC002, 0xABC001, -1, -1]


def test_two_aircraft_about_equally_close_are_ambiguous_and_left_out():
    a = {0xA1: _line(T_ADSB, [0, 0, 9000], [230, 0, 0]),
         0xA2: _line(T_ADSB, [0, 1200, 9000], [230, 0, 0])}
    q = _line(T_RADAR, [0, 600, 9000], [230, 0, 0])  # half way between them
    res = track_addresses(T_RADAR, q, np.zeros(T_RADAR.size, np.int64), _reports(a, T_ADSB))
    assert len(res) == 0 and res.n_ambiguous == 1


def test_a_brief_crossing_is_not_an_association():
    # the track's aircraft has no ADS-B; an equipped one crosses its path once
    a = {0xB1: _line(T_ADSB, [69000, -69000, 9000], [0, 230, 0])}
    q = _line(T_RADAR, [0, 0, 9000], [230, 0, 0])
    res = track_addresses(T_RADAR, q, np.zeros(T_RADAR.size, np.int64), _reports(a, T_ADSB))
    assert len(res) == 0


def test_a_track_that_swapped_aircraft_is_right_on_both_sides_of_the_swap():
    a = {0xC1: _line(T_ADSB, [0, 0, 9000], [230, 0, 0]),
         0xC2: _line(T_ADSB, [0, 20000, 9000], [230, 0, 0])}
    half = T_RADAR < 300
    q1 = np.where(half[:, None], _line(T_RADAR, [0, 0, 9000], [230, 0, 0]),
                  _line(T_RADAR, [0, 20000, 9000], [230, 0, 0]))
    lab = np.zeros(T_RADAR.size, np.int64)
    whole = track_addresses(T_RADAR, q1, lab, _reports(a, T_ADSB))
    assert len(whole) == 0  # as one track: half of it is each aircraft
    units = segment_labels(T_RADAR, lab, 100.0)
    assert np.unique(units).size == 6
    res = track_addresses(T_RADAR, q1, units, _reports(a, T_ADSB))
    addr = res.of(units)
    assert np.all(addr[half] == 0xC1) and np.all(addr[~half] == 0xC2)


def test_one_aircraft_is_one_track_at_a_time_and_mode_s_decides_for_its_tracks():
    a = {0xD1: _line(T_ADSB, [0, 0, 9000], [230, 0, 0]),
         0xD2: _line(T_ADSB, [0, 30000, 9000], [230, 0, 0])}
    pts = _reports(a, T_ADSB)
    good = _line(T_RADAR, [0, 0, 9000], [230, 0, 0])
    near = good + [0.0, 3000.0, 0.0]  # another (unequipped) aircraft 3 km away, all along
    q = np.concatenate([good, near, good + [0.0, 30000.0, 0.0]])
    t = np.tile(T_RADAR, 3)
    lab = np.repeat([0, 1, 2], T_RADAR.size)
    res = track_addresses(t, q, lab, pts)
    assert dict(zip(res.label.tolist(), res.address.tolist(), strict=True)) == {0: 0xD1, 2: 0xD2}
    # a Mode S radar's addresses: track 2's plots say it is 0xD1 (the radar knows better)
    addr = np.where(lab == 2, 0xD1, -1)
    res = track_addresses(t, q, lab, pts, plot_address=addr)
    got = dict(zip(res.label.tolist(), res.address.tolist(), strict=True))
    assert got[2] == 0xD1 and res.by_address[res.label == 2].all()
    assert 0 not in got  # 0xD1 is track 2 over the same time: not track 0 as well


def test_segment_labels_number_pieces_of_each_track():
    t = np.array([0.0, 50.0, 130.0, 10.0, 500.0, 5.0])
    lab = np.array([4, 4, 4, 9, 9, -1])
    u = segment_labels(t, lab, 100.0)
    assert u[-1] == -1
    assert u[0] == u[1] != u[2]
    assert u[3] != u[4] and len(set(u[:5])) == 4
    with pytest.raises(ValueError):
        segment_labels(t, lab, 0.0)


# ---- the whole loop on the adsb scenario ---------------------------------------------


@pytest.fixture(scope="module")
def scene():
    """Seed 4 of ``adsb`` with no address on any radar plot: association by position only."""
    sim = simulate(load_scenario("adsb"), seed=4)
    S = sim.sensors
    P = sim.plot_arrays()
    P = replace(P, address=np.where(S.is_adsb[P.sensor], P.address, -1))
    cl = adsb_closed_loop(P, S)
    return sim, S, P, cl


def test_the_tracks_are_associated_with_the_right_aircraft(scene):
    sim, S, P, cl = scene
    tru = truth_labels(sim)
    radar = ~S.is_adsb[P.sensor]
    # the target of each ADS-B address, from the simulator's labels of its reports
    rep = S.is_adsb[P.sensor] & (tru >= 0)
    owner = pd.Series(tru[rep]).groupby(P.address[rep]).agg(lambda x: x.mode()[0]).to_dict()
    linked = radar & (cl.labels >= 0) & (cl.labels < TRACK_LABEL_BASE)
    aircraft_of_plot = np.array([owner.get(int(a), -9) for a in cl.labels[linked]])
    right = np.mean(aircraft_of_plot == tru[linked])
    assert right > 0.97, right
    # nearly every equipped aircraft that the radars tracked is found
    equipped = set(owner.values())
    seen = set(np.unique(tru[radar & (cl.track_labels >= 0) & (tru >= 0)]).tolist())
    assert len(equipped & seen) >= 14
    assert cl.association.n_aircraft >= len(equipped & seen) - 1


def test_absolute_biases_at_the_bound_and_the_faulty_aircraft_excluded(scene):
    sim, S, P, cl = scene
    est = solve_relative_bias(P, cl.labels, S, "gls", outlier_probability=0.999)
    assert est.excluded_adsb == tuple(sim.faulty_adsb)
    X = absolute_bias_matrix(sim)
    ab = absolute_bias_table(sim)  # (the matrix is the table's, in radians)
    np.testing.assert_allclose(np.degrees(X[0, 1]), ab["ERA"]["azimuth"])
    sd = np.sqrt(np.diag(crlb(noise_free_plots(sim), truth_labels(sim), S, X)))
    for k, s in enumerate(S):
        if s.is_adsb:
            continue
        j = slice(STRIDE * k, STRIDE * k + 3)
        d = est.vector[j] - X[k, :3]
        d[1:] = wrap_angle(d[1:])
        assert np.all(np.abs(d / sd[j]) < 4.0), (s.id, d / sd[j])
        r = est.sigma(s.id) / sd[j]
        assert np.all((r > 0.8) & (r < 1.3)), r


def test_the_second_loop_compensates_with_the_absolute_registration(scene):
    sim, S, P, cl = scene
    sub = radar_subset(P, S)
    # the last loop ran with the first round's registration, from its first plot
    given = cl.compensation
    assert given.sensor_ids == sub.sensors.ids and given.reference == "ERA"
    a = radar_estimate(cl.association.estimate, S, sub.sensors)
    np.testing.assert_array_equal(a.vector, cl.association.estimate.vector[:2 * STRIDE])
    res = run_loop(sub.plots, sub.sensors, FixedBias(given), fuse=False, initial=given)
    assert np.allclose(res.bias_used[:, :2], given.matrix[sub.plots.sensor, :2])
    np.testing.assert_allclose(res.z_compensated[:, 0],
                               compensate(sub.plots, given.matrix)[:, 0])
    np.testing.assert_array_equal(res.labels, cl.loop.labels)


def test_estimate_registers_absolutely_by_the_closed_loop(tmp_path):
    d = tmp_path / "sim"
    cmd = [sys.executable, "-m", "mudeca.scenarios.cli"]
    subprocess.run([*cmd, "simulate", "adsb", "--out", str(d), "--seed", "4"], check=True,
                   capture_output=True)
    df = pd.read_csv(d / "plots.csv", dtype=str, keep_default_na=False)
    df.loc[df["sensor"] != "ADSB", "address"] = ""  # no Mode S: association by position
    df.to_csv(d / "plots.csv", index=False)
    truth = json.loads((d / "truth.json").read_text())
    p = subprocess.run([*cmd, "estimate", str(d / "plots.csv"), "--sensors",
                        str(d / "sensors.toml"), "--out", str(tmp_path / "r.json"),
                        "--history", str(tmp_path / "h.csv"), "--report",
                        str(tmp_path / "rep")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["reference"] == "ADSB"
    assert r["adsb_excluded"] == truth["truth_faulty_adsb"]
    for radar in ("ERA", "ERB"):
        b, tru = r["biases"][radar], truth["biases"][radar]
        for c in ("range", "azimuth", "elevation"):
            assert abs(b[c] - tru[c]) < 4 * b["sigma"][c], (radar, c)
    assert "associated with" in p.stdout and "by position" in p.stdout
    assert "adsb_plots_ignored" not in r
    h = pd.read_csv(tmp_path / "h.csv")
    assert set(h["sensor"]) >= {"ERA", "ERB"}
    page = (tmp_path / "rep" / "index.html").read_text()
    assert "ADSB" in page and "by position" in page


def test_fuse_compensates_every_radar_absolutely(tmp_path, capsys):
    from mudeca.scenarios.cli import main

    d = tmp_path / "sim"
    assert main(["simulate", "adsb", "--out", str(d), "--seed", "4"]) == 0
    truth = json.loads((d / "truth.json").read_text())["biases"]
    capsys.readouterr()
    assert main(["fuse", str(d / "plots.csv"), "--sensors", str(d / "sensors.toml"), "--out",
                 str(tmp_path / "f.parquet")]) == 0
    out = capsys.readouterr().out
    assert "associated with" in out and "excluded as faulty" in out
    f = pd.read_parquet(tmp_path / "f.parquet")
    plots = f[f["kind"] == "plot"]
    for radar in ("ERA", "ERB"):  # the former reference radar is compensated too
        r = plots[(plots["sensor"] == radar) & (plots["track"] >= 0)]
        assert len(r) > 1000
        shift = np.median(r["range"] - r["range_compensated"])
        assert abs(shift - truth[radar]["range"]) < 10.0, (radar, shift)
    assert (plots.loc[plots["sensor"] == "ADSB", "track"] == -1).all()
    assert (f["kind"] == "fused").sum() > 1000
    # the file carries the estimate that estimate gives (and fuse prints)
    assert main(["estimate", str(d / "plots.csv"), "--sensors", str(d / "sensors.toml"),
                 "--out", str(tmp_path / "r.json")]) == 0
    est = json.loads((tmp_path / "r.json").read_text())["biases"]
    for radar in ("ERA", "ERB"):
        r = plots[plots["sensor"] == radar]
        shift = (r["range"] - r["range_compensated"]).to_numpy()
        np.testing.assert_allclose(shift, est[radar]["range"], rtol=0, atol=1e-6)
        da = ((r["azimuth"] - r["azimuth_compensated"] + 180.0) % 360.0 - 180.0).to_numpy()
        np.testing.assert_allclose(da, est[radar]["azimuth"], rtol=0, atol=1e-9)


def test_no_aircraft_found_or_every_aircraft_excluded_is_said(tmp_path, capsys, scene):
    from mudeca.bias.adsb_check import AdsbWarning, warn_no_adsb_left
    from mudeca.scenarios.cli import main

    sim, S, P, cl = scene
    addrs = [f"{int(a):06x}" for a in np.unique(P.address[S.is_adsb[P.sensor]])]
    with pytest.warns(AdsbWarning, match="all 16 ADS-B aircraft"):
        warn_no_adsb_left(P, cl.labels, S, addrs)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_no_adsb_left(P, cl.labels, S, addrs[:3])  # some left: nothing to say
    # ADS-B rows without addresses: nothing to associate them by
    d = tmp_path / "sim"
    assert main(["simulate", "adsb", "--out", str(d), "--seed", "4"]) == 0
    df = pd.read_csv(d / "plots.csv", dtype=str, keep_default_na=False)
    df["address"] = ""
    df.to_csv(d / "plots.csv", index=False)
    capsys.readouterr()
    assert main(["estimate", str(d / "plots.csv"), "--sensors", str(d / "sensors.toml"),
                 "--out", str(tmp_path / "r.json")]) == 0
    err = capsys.readouterr().err
    assert "no track was associated with an ADS-B aircraft" in err
    assert "no ADS-B report has both an address" in err


def test_an_initial_registration_is_checked():
    from mudeca.bias.loop import MuDecaLoop
    from mudeca.bias.loop_config import open_loop
    from mudeca.bias.relative import RelativeBias

    sim = simulate(load_scenario("adsb"), seed=4)
    sub = radar_subset(sim.plot_arrays(), sim.sensors)
    with pytest.raises(ValueError, match="loop's sensors"):
        MuDecaLoop(sub.sensors, "gls", initial=RelativeBias.zero(sim.sensors))
    with pytest.raises(ValueError, match="closed loop"):
        MuDecaLoop(sub.sensors, "gls", open_loop(), initial=RelativeBias.zero(sub.sensors))
