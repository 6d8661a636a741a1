"""Simulated ADS-B sources, the radar-only closed loop on them, and their ASTERIX round trip."""

from __future__ import annotations

import datetime as dt
import json
import math

import numpy as np
import pandas as pd
import pytest

from mudeca.scenarios.cli import main
from mudeca.scenarios.io import read_plots, read_sensors
from mudeca.scenarios.io.asterix import (
    assign_sources,
    encode_plots,
    read_recording,
    recording_to_plots,
)
from mudeca.scenarios.io.errors import InputError
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.radar_view import radar_only
from mudeca.scenarios.simulation.scenario import scenario_from_string
from mudeca.scenarios.simulation.simulate import mode_s_addresses, simulate
from mudeca.tracker.adsb import EPU_TO_SIGMA, adsb_points

HEAD = """
[scenario]
name = "small_adsb"
description = "two radars and ADS-B"
duration = 240.0
seed = 3

[frame]
origin = { lat = 48.0, lon = 9.0, alt = 0.0 }

[[sensor]]
id = "R1"
position = [0.0, 0.0, 30.0]
sigma = { range = 30.0, azimuth = 0.1, elevation = 0.1 }
period = 4.0
mode_s = true
bias = { range = 80.0, azimuth = 0.2, elevation = 0.05 }

[[sensor]]
id = "R2"
position = [40000.0, 10000.0, 60.0]
sigma = { range = 40.0, azimuth = 0.12, elevation = 0.12 }
period = 5.0
phase = 1.3
bias = { range = -60.0, azimuth = -0.1, elevation = 0.1 }

[targets]
count = 10
radius = 40000.0
center = [20000.0, 5000.0]
altitude = [3000.0, 9000.0]
cross_time = [100.0, 140.0]
seed = 4
"""
ADSB = """
[[sensor]]
id = "ADSB"
kind = "adsb"
sigma = { horizontal = 40.0, vertical = 12.0 }
reference = true
period = 1.0
equipped = 0.6
nacp = [8, 10]
faulty = { count = 1, offset = [1500.0, -800.0, 0.0] }
"""


def scen(adsb: str = ADSB):
    """The small scenario; without the ADS-B source (the reference) R1 is the reference."""
    text = HEAD + adsb if adsb else HEAD.replace("mode_s = true\n",
                                                 "mode_s = true\nreference = true\n", 1)
    return scenario_from_string(text, "small.toml")


@pytest.fixture(scope="module")
def sim():
    return simulate(scen())


def test_equipped_nacp_addresses_and_update_interval(sim):
    p = sim.plots
    a = p[p["sensor"] == "ADSB"]
    ids = sorted(set(a["truth_id"]))
    assert len(ids) == round(0.6 * 10)  # 60 % of the aircraft, exactly
    per = a.groupby("truth_id")
    assert (per["nacp"].nunique() == 1).all()  # one NACp per aircraft
    assert set(a["nacp"]) <= {8, 9, 10}
    assert (per["address"].nunique() == 1).all() and a["address"].nunique() == len(ids)
    np.testing.assert_array_equal(a["address"], a["mode_s"])  # the aircraft's one address
    gaps = per["time"].apply(lambda t: np.diff(np.sort(t.to_numpy())))
    np.testing.assert_allclose(np.concatenate(gaps.to_list()), 1.0, atol=1e-9)
    assert a[["range", "azimuth", "elevation", "altitude"]].isna().all().all()
    assert np.all(np.isfinite(a[["lat", "lon", "alt", "truth_x"]].to_numpy()))
    # the Mode S radar's target plots carry the address; the other radar's do not
    r1 = p[(p["sensor"] == "R1") & p["truth_id"].notna()]
    np.testing.assert_array_equal(r1["address"], r1["mode_s"])
    assert p[p["sensor"] == "R2"]["address"].isna().all()
    assert p[p["sensor"] != "ADSB"][["lat", "lon", "alt", "nacp"]].isna().all().all()


def test_equipage_is_stable_per_seed_and_changes_with_it(sim):
    def equipped(s):
        return set(s.plots[s.plots["sensor"] == "ADSB"]["truth_id"])

    assert equipped(simulate(scen(), seed=3)) == equipped(sim)
    assert any(equipped(simulate(scen(), seed=s)) != equipped(sim) for s in (4, 5, 6))


def test_noise_follows_nacp_and_the_faulty_offset(sim):
    pa = sim.plot_arrays()
    pts = adsb_points(pa, sim.sensors)
    a = sim.plots.iloc[pts.index]
    d = pts.q - a[["truth_x", "truth_y", "truth_z"]].to_numpy()
    faulty = np.isin(a["address"].to_numpy(), sim.faulty_adsb)
    assert len(sim.faulty_adsb) == 1 and faulty.sum() > 100
    np.testing.assert_allclose(d[faulty].mean(axis=0), [1500.0, -800.0, 0.0], atol=15.0)
    good = ~faulty
    nees = np.einsum("ni,nij,nj->n", d[good], np.linalg.inv(pts.C[good]), d[good])
    assert nees.mean() == pytest.approx(3.0, rel=0.05)  # the covariance is the noise's
    sh = pts.sigma_h[good]
    nacp = a["nacp"].to_numpy(dtype=float)[good]
    np.testing.assert_allclose(sh[nacp == 9], 30.0 / EPU_TO_SIGMA)
    assert np.std(d[good, 2]) == pytest.approx(12.0, rel=0.05)


def test_adding_adsb_changes_no_radar_plot(sim):
    radar_only_scen = simulate(scen(adsb=""))
    p = sim.plots[sim.plots["sensor"] != "ADSB"].reset_index(drop=True)
    q = radar_only_scen.plots
    pd.testing.assert_frame_equal(p[["time", "sensor", "range", "azimuth", "elevation"]],
                                  q[["time", "sensor", "range", "azimuth", "elevation"]])


@pytest.mark.parametrize("key, words", [
    ("pd = 0.9", "key 'pd' is for radars"),
    ("bias = { range = 1.0 }", "key 'bias' is for radars"),
    ("position = [0.0, 0.0, 0.0]", "key 'position' is for radars"),
    ("equipped = 1.5", "equipped must be in (0, 1]"),
    ("nacp = [10, 8]", "nacp must be a whole number in [0, 11] or [lo, hi]"),
    ("nacp = 12", "nacp must be a whole number"),
])
def test_scenario_adsb_keys_are_checked(key, words):
    text = HEAD + ADSB.replace("equipped = 0.6\n", "").replace("nacp = [8, 10]\n", "") + key
    with pytest.raises(InputError) as exc:
        scenario_from_string(text + "\n", "small.toml")
    assert words in str(exc.value) and "sensor[2]" in str(exc.value)


def test_radar_keys_and_adsb_keys_stay_apart():
    with pytest.raises(InputError, match=r"sensor\[0\].*key 'equipped' is for ADS-B"):
        scenario_from_string(HEAD.replace("mode_s = true", "equipped = 0.5") + ADSB, "s.toml")
    with pytest.raises(InputError, match="faulty.*missing key 'offset'"):
        scenario_from_string(HEAD + ADSB.replace(", offset = [1500.0, -800.0, 0.0]", ""),
                             "s.toml")


def test_radar_only_view(sim):
    view, note = radar_only(sim)
    assert view.sensors.ids == ("R1", "R2") and view.sensors.reference.id == "R1"
    n_adsb = int((sim.plots["sensor"] == "ADSB").sum())
    assert note.startswith(f"{n_adsb} ADS-B plots of 'ADSB' ignored")
    assert len(view.plots) == len(sim.plots) - n_adsb and "lat" not in view.plots
    np.testing.assert_array_equal(view.plots["plot_id"], np.arange(len(view.plots)))
    assert radar_only(view) == (view, None)


def test_simulate_writes_adsb_truth_and_sensors(tmp_path, capsys):
    path = tmp_path / "small.toml"
    path.write_text(HEAD + ADSB)
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "from 2 radars and 1 ADS-B source" in out
    truth = json.loads((tmp_path / "o" / "truth.json").read_text())
    assert truth["reference"] == "ADSB"
    assert truth["biases"]["R1"]["range"] == pytest.approx(80.0)
    assert truth["biases"]["R2"]["azimuth"] == pytest.approx(-0.1)
    assert truth["biases"]["ADSB"]["range"] == 0.0
    assert len(truth["truth_faulty_adsb"]) == 1
    assert "ADSB" not in truth["absolute"]
    sensors = read_sensors(tmp_path / "o" / "sensors.toml")
    assert sensors["ADSB"].is_adsb and sensors.reference.id == "ADSB"
    t = read_plots(tmp_path / "o" / "plots.csv", sensors)
    assert t.arrays.has_adsb and t.valid.all()


def test_with_a_radar_reference_estimate_and_fuse_ignore_adsb_rows_and_say_so(tmp_path, capsys):
    """A radar reference (``--reference R1``): the ADS-B rows are left out, and said so.

    (With the ADS-B source as the reference the closed loop registers against it:
    ``tests/test_adsb_closed_loop.py``.)
    """
    path = tmp_path / "small.toml"
    path.write_text(HEAD + ADSB)
    o = tmp_path / "o"
    assert main(["simulate", str(path), "--out", str(o)]) == 0
    plots = pd.read_csv(o / "plots.csv", dtype={"address": str, "mode_s": str})
    n_adsb = int((plots["sensor"] == "ADSB").sum())
    capsys.readouterr()
    args = ["--sensors", str(o / "sensors.toml"), "--estimator", "ls", "--reference", "R1"]
    assert main(["estimate", str(o / "plots.csv"), *args, "--out", str(o / "r.json")]) == 0
    cap = capsys.readouterr()
    assert f"mudeca: note: {n_adsb} ADS-B plots of 'ADSB' ignored" in cap.err
    assert f"{n_adsb} ADS-B plots ignored" in cap.out
    with_adsb = json.loads((o / "r.json").read_text())
    assert with_adsb["adsb_plots_ignored"] == n_adsb and with_adsb["reference"] == "R1"
    # the same estimate as from the radar rows alone, with R1 the reference
    radar = plots[plots["sensor"] != "ADSB"]
    radar.to_csv(o / "radar.csv", index=False)
    s_text = (o / "sensors.toml").read_text().replace("reference = true", "reference = false")
    (o / "radar.toml").write_text(s_text.split('[[sensor]]\nid = "ADSB"')[0])
    assert main(["estimate", str(o / "radar.csv"), "--sensors", str(o / "radar.toml"),
                 "--reference", "R1", "--estimator", "ls", "--out", str(o / "r2.json")]) == 0
    alone = json.loads((o / "r2.json").read_text())
    assert alone["biases"] == with_adsb["biases"] and "adsb_plots_ignored" not in alone
    assert main(["fuse", str(o / "plots.csv"), *args, "--out", str(o / "f.csv")]) == 0
    cap = capsys.readouterr()
    assert "ADS-B plots of 'ADSB' ignored" in cap.err and f"{n_adsb} ADS-B plots ignored" in cap.out
    fused = pd.read_csv(o / "f.csv", low_memory=False)
    rows = fused[(fused["kind"] == "plot") & (fused["sensor"] == "ADSB")]
    assert len(rows) == n_adsb and (rows["track"] == -1).all()
    # --associate-by takes the same path
    assert main(["estimate", str(o / "plots.csv"), *args, "--associate-by", "mode_s",
                 "--out", str(o / "r3.json")]) == 0
    assert json.loads((o / "r3.json").read_text())["adsb_plots_ignored"] == n_adsb


def test_only_adsb_rows_is_an_error(tmp_path, capsys, sim):
    o = tmp_path
    sim.plots[sim.plots["sensor"] == "ADSB"].to_csv(o / "p.csv", index=False)
    from mudeca.scenarios.io import write_sensors

    write_sensors(sim.sensors, o / "s.toml")
    rc = main(["estimate", str(o / "p.csv"), "--sensors", str(o / "s.toml"), "--out",
               str(o / "r.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "no radar plots" in err and "Traceback" not in err


def test_run_on_the_builtin_adsb_scenario_scores_the_absolute_registration(tmp_path, capsys):
    assert main(["run", "adsb", "--estimator", "ls", "--out", str(tmp_path / "r"),
                 "--no-figures"]) == 0
    cap = capsys.readouterr()
    assert "ADS-B plots serve the absolute registration against ADSB" in cap.err
    assert "absolute bias against ADS-B" in cap.out
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())["adsb_absolute"]
    assert m["excluded"] == m["faulty_truth"] and len(m["excluded"]) == 1
    assert m["association_accuracy"] > 0.97
    for sid in ("ERA", "ERB"):
        for c in ("range", "azimuth", "elevation"):
            assert m["sensors"][sid][c]["error_over_sqrt_crlb"] < 4.0, (sid, c)
    ab = json.loads((tmp_path / "r" / "absolute.json").read_text())
    assert ab["reference"] == "ADSB" and ab["adsb_excluded"] == m["excluded"]
    # an estimator that does not register against ADS-B: the radars alone, said so
    assert main(["run", "adsb", "--no-figures", "--estimator", "rls"]) == 0
    cap = capsys.readouterr()
    assert "ADS-B plots of 'ADSB' ignored" in cap.err and "absolute bias" not in cap.out
    s = load_scenario("adsb")
    assert [x.id for x in s.sensors if x.is_adsb] == ["ADSB"] and s.sensors.reference.is_adsb
    ad = s.simulation[2].adsb
    assert ad.equipped == 0.6 and ad.nacp == (8, 10) and ad.faulty_count == 1
    assert math.hypot(*ad.faulty_offset[:2]) > 1000.0
    assert all(x.period is not None and 4.0 <= x.period <= 12.0 for x in s.sensors
               if not x.is_adsb)


def test_asterix_round_trip_of_adsb_rows(sim):
    """CAT021 written by libasterix and read back: within the ASTERIX resolutions."""
    sensors = assign_sources(sim.sensors)
    raw = encode_plots(sim.plots, sensors)
    rec = read_recording(raw, "sim.ast")
    back, summary = recording_to_plots(rec, sensors, dt.date(1970, 1, 1))
    a = sim.plots[sim.plots["sensor"] == "ADSB"].sort_values(["time", "address"])
    b = back[back["sensor"] == "ADSB"].sort_values(["time", "address"])
    assert len(a) == len(b) == summary.plots["ADSB"]
    np.testing.assert_allclose(b["time"], a["time"], atol=0.5 / 128)
    np.testing.assert_allclose(b["lat"], a["lat"], atol=0.5 * 180 / 2**30)
    np.testing.assert_allclose(b["lon"], a["lon"], atol=0.5 * 180 / 2**30)
    np.testing.assert_allclose(b["alt"], a["alt"], atol=0.5 * 6.25 * 0.3048 + 1e-9)
    np.testing.assert_array_equal(b["nacp"].to_numpy(int), a["nacp"].to_numpy(int))
    np.testing.assert_array_equal(b["address"], a["address"])
    # radar plots of the Mode S radar keep their address through CAT048 I220
    r1 = back[back["sensor"] == "R1"]
    assert set(r1["address"].dropna()) <= set(mode_s_addresses(10))


def test_simulate_asterix_then_convert_on_the_command_line(tmp_path, capsys):
    path = tmp_path / "small.toml"
    path.write_text(HEAD + ADSB)
    o = tmp_path / "o"
    assert main(["simulate", str(path), "--out", str(o), "--format", "asterix"]) == 0
    capsys.readouterr()
    assert main(["convert", str(o / "plots.ast"), "--sensors", str(o / "sensors.toml"),
                 "--date", "1970-01-01", "--out", str(o / "conv.csv")]) == 0
    out = capsys.readouterr().out
    sensors = read_sensors(o / "sensors.toml")
    conv = read_plots(o / "conv.csv", sensors)
    orig = read_plots(o / "plots.csv", sensors)
    n = int((orig.frame["sensor"] == "ADSB").sum())
    assert f"ADSB {n}" in out and conv.valid.all()
    a, b = orig.arrays, conv.arrays
    ka, kb = np.lexsort((a.address, a.time)), np.lexsort((b.address, b.time))
    ad = sensors.is_adsb[a.sensor[ka]]
    np.testing.assert_allclose(b.lat[kb][ad], a.lat[ka][ad], atol=0.5 * 180 / 2**30)
    np.testing.assert_array_equal(b.nacp[kb][ad], a.nacp[ka][ad])
    pa, pb = adsb_points(a, sensors), adsb_points(b, sensors)
    assert np.max(np.abs(np.sort(pa.q, axis=0) - np.sort(pb.q, axis=0))) < 1.5  # m


def test_compare_runs_on_the_radars_and_says_so(tmp_path, capsys):
    path = tmp_path / "small.toml"
    path.write_text(HEAD + ADSB)
    assert main(["compare", str(path), "--runs", "1", "--estimators", "ls"]) == 0
    assert "the ADS-B plots of ADSB are ignored in every run" in capsys.readouterr().err


def test_address_pairs_of_the_mode_s_radar(sim):
    from mudeca.tracker.adsb import address_pairs

    p = sim.plot_arrays()
    pairs = address_pairs(p, sim.sensors)
    ids = sim.sensors.ids
    assert len(pairs) > 100
    assert set(np.array(ids)[p.sensor[pairs.index]]) == {"R1"}  # the only Mode S radar
    truth = sim.plots[["truth_x", "truth_y", "truth_z"]].to_numpy()[pairs.index]
    d = pairs.q - truth
    good = ~np.isin([f"{a:06x}" for a in pairs.address], sim.faulty_adsb)
    nees = np.einsum("ni,nij,nj->n", d[good], np.linalg.inv(pairs.C[good]), d[good])
    assert nees.mean() == pytest.approx(3.0, rel=0.1)  # C(t) is the interpolated error's
    np.testing.assert_allclose(d[~good].mean(axis=0), [1500.0, -800.0, 0.0], atol=20.0)
