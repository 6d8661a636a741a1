"""The ``mudeca`` command line end to end (CONTRACT.md section 5).

Runs the real console entry point in a subprocess: ``scenarios``,
``simulate`` and ``estimate --associate-by`` write what the contract says;
every bad-input rule exits 2 with one line on stderr naming the file and the
row or key, and no traceback.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mudeca.scenarios.io import read_history_csv, read_result_json

CLI = [sys.executable, "-m", "mudeca.scenarios.cli"]


def mudeca(*args, cwd=None):
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("shipborne")
    r = mudeca("simulate", "shipborne", "--out", d, "--seed", 7)
    assert r.returncode == 0, r.stderr
    df = pd.read_csv(d / "plots.csv")
    df["track"] = df["truth_id"]  # a cooperative label, as a Mode S address would be
    df.to_csv(d / "labelled.csv", index=False)
    return d


def test_scenarios_lists_builtins_one_line_each():
    r = mudeca("scenarios")
    assert r.returncode == 0
    names = [line.split()[0] for line in r.stdout.strip().splitlines()]
    assert {"shipborne", "atc", "short_baseline", "two_site"} <= set(names)


def test_simulate_writes_plots_sensors_truth(sim_dir):
    df = pd.read_csv(sim_dir / "plots.csv")
    for col in ("time", "sensor", "range", "azimuth", "elevation", "truth_id", "truth_x",
                "truth_y", "truth_z"):
        assert col in df.columns
    assert df["azimuth"].between(0, 360, inclusive="left").all()
    truth = read_result_json(sim_dir / "truth.json")
    assert truth["reference"] == "R2"
    assert truth["biases"]["R2"]["range"] == 0.0
    assert (sim_dir / "sensors.toml").exists()


@pytest.mark.slow
def test_simulate_time_varying_writes_truth_history(tmp_path):
    r = mudeca("simulate", "drift", "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    h = read_history_csv(tmp_path / "truth_history.csv")
    assert (h.sensor == "R2").all() and len(h) >= 50
    assert h.azimuth.is_monotonic_increasing
    assert h.azimuth.iloc[0] == pytest.approx(0.5, abs=0.02)
    assert h.azimuth.iloc[-1] == pytest.approx(1.0, abs=1e-6)
    assert read_result_json(tmp_path / "truth.json")["biases"]["R2"]["azimuth"] == pytest.approx(
        1.0, abs=1e-6)


@pytest.mark.parametrize("estimator", ["ls", "gls", "sliding", "rls", "ekf"])
def test_estimate_associate_by_recovers_truth(sim_dir, tmp_path, estimator):
    out, hist = tmp_path / "result.json", tmp_path / "history.csv"
    r = mudeca("estimate", sim_dir / "labelled.csv", "--sensors", sim_dir / "sensors.toml",
               "--associate-by", "track", "--estimator", estimator, "--out", out,
               "--history", hist)
    assert r.returncode == 0, r.stderr
    res = read_result_json(out)
    truth = read_result_json(sim_dir / "truth.json")
    assert res["estimator"] == estimator and res["reference"] == "R2"
    assert res["plots_used"] > 1000 and res["rejected"] == []
    for c in ("range", "azimuth", "elevation"):
        est, sig = res["biases"]["R1"][c], res["biases"]["R1"]["sigma"][c]
        assert abs(est - truth["biases"]["R1"][c]) < 5 * sig + (1e-9 if c == "range" else 0)
    h = read_history_csv(hist)
    assert list(h.columns[:8]) == ["time", "sensor", "range", "azimuth", "elevation",
                                   "sigma_range", "sigma_azimuth", "sigma_elevation"]
    assert (h["sensor"] == "R1").all() and h["time"].is_monotonic_increasing and len(h) > 10


def test_estimate_two_d_gives_null_elevation(tmp_path):
    d = tmp_path / "atc"
    assert mudeca("simulate", "atc", "--out", d).returncode == 0
    df = pd.read_csv(d / "plots.csv")
    df["mode_s"] = df["truth_id"]
    df.to_csv(d / "lab.csv", index=False)
    r = mudeca("estimate", d / "lab.csv", "--sensors", d / "sensors.toml", "--associate-by",
               "mode_s", "--out", d / "r.json")
    assert r.returncode == 0, r.stderr
    raw = json.loads((d / "r.json").read_text())
    (sid,) = [k for k, v in raw["biases"].items() if v["range"] != 0.0]
    assert raw["biases"][sid]["elevation"] is None
    assert raw["biases"][sid]["sigma"]["elevation"] is None


def test_skip_invalid_reports_rejected_rows(sim_dir, tmp_path):
    df = pd.read_csv(sim_dir / "labelled.csv")
    df.loc[5, "range"] = -1.0
    df.loc[9, "sensor"] = "R9"
    df.to_csv(tmp_path / "bad.csv", index=False)
    r = mudeca("estimate", tmp_path / "bad.csv", "--sensors", sim_dir / "sensors.toml",
               "--associate-by", "track", "--skip-invalid", "--out", tmp_path / "r.json")
    assert r.returncode == 0, r.stderr
    rej = read_result_json(tmp_path / "r.json")["rejected"]
    assert [x["row"] for x in rej] == [7, 11]
    assert "range" in rej[0]["reason"] and "R9" in rej[1]["reason"]


def test_rank_deficient_sensor_is_null_with_warning(sim_dir, tmp_path):
    sensors = (sim_dir / "sensors.toml").read_text()
    sensors += ('\n[[sensor]]\nid = "R3"\nposition = [0.0, 0.0, 0.0]\n'
                'sigma = { range = 10.0, azimuth = 0.1, elevation = 0.1 }\n')
    (tmp_path / "s3.toml").write_text(sensors)
    r = mudeca("estimate", sim_dir / "labelled.csv", "--sensors", tmp_path / "s3.toml",
               "--associate-by", "track", "--out", tmp_path / "r.json")
    assert r.returncode == 0, r.stderr
    assert "warning" in r.stderr and "R3" in r.stderr
    b = read_result_json(tmp_path / "r.json")["biases"]["R3"]
    assert b["range"] is None and b["azimuth"] is None and b["elevation"] is None


# ----------------------------------------------------------------------------- bad input


def _bad_sensors(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad_sensors.toml"
    p.write_text(text)
    return p


SENSOR_CASES = {
    "unknown key": ('[[sensor]]\nid = "A"\nposition = [0, 0, 0]\nreference = true\n'
                    'sigma = { range = 1.0, azimuth = 0.1, elevation = 0.1 }\nsigmma = 1\n',
                    "sigmma"),
    "no reference": ('[[sensor]]\nid = "A"\nposition = [0, 0, 0]\n'
                     'sigma = { range = 1.0, azimuth = 0.1, elevation = 0.1 }\n', "reference"),
    "negative sigma": ('[[sensor]]\nid = "A"\nposition = [0, 0, 0]\nreference = true\n'
                       'sigma = { range = -1.0, azimuth = 0.1, elevation = 0.1 }\n', "range"),
    "toml syntax": ('[[sensor]\nid = "A"\n', "line"),
}


@pytest.mark.parametrize("case", SENSOR_CASES)
def test_bad_sensors_file_exits_2_with_one_line(sim_dir, tmp_path, case):
    text, needle = SENSOR_CASES[case]
    p = _bad_sensors(tmp_path, text)
    r = mudeca("estimate", sim_dir / "labelled.csv", "--sensors", p, "--associate-by", "track",
               "--out", tmp_path / "r.json")
    _assert_one_line_error(r, "bad_sensors.toml", needle)


def _bad_plots(sim_dir, tmp_path, mutate):
    df = pd.read_csv(sim_dir / "labelled.csv").head(50)
    mutate(df)
    p = tmp_path / "bad_plots.csv"
    df.to_csv(p, index=False)
    return p


PLOT_CASES = {
    "unknown sensor": (lambda d: d.__setitem__("sensor", d["sensor"].where(d.index != 3, "R9")),
                       "line 5"),
    "nan range": (lambda d: d.__setitem__("range", d["range"].where(d.index != 0, np.nan)),
                  "line 2"),
    "non-positive range": (lambda d: d.__setitem__("range", d["range"].where(d.index != 7, 0.0)),
                           "line 9"),
    "elevation out of range": (
        lambda d: d.__setitem__("elevation", d["elevation"].where(d.index != 10, 91.0)),
        "line 12"),
    "missing column": (lambda d: d.pop("azimuth"), "azimuth"),
    "empty label": (lambda d: d.__setitem__("track", d["track"].where(d.index != 4, np.nan)),
                    "line 6"),
}


@pytest.mark.parametrize("case", PLOT_CASES)
def test_bad_plots_exit_2_with_one_line(sim_dir, tmp_path, case):
    mutate, needle = PLOT_CASES[case]
    p = _bad_plots(sim_dir, tmp_path, mutate)
    r = mudeca("estimate", p, "--sensors", sim_dir / "sensors.toml", "--associate-by", "track",
               "--out", tmp_path / "r.json")
    _assert_one_line_error(r, "bad_plots.csv", needle)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["simulate", "no_such_scenario", "--out", "x"], "no_such_scenario"),
        (["simulate", "shipborne", "--out", "x", "--seed", "abc"], "--seed"),
        (["estimate", "missing.csv", "--sensors", "missing.toml", "--associate-by", "t"],
         "missing.toml"),
        (["estimate", "p.csv", "--sensors", "s.toml", "--estimator", "nope"], "--estimator"),
        (["run"], "run"),
        (["run", "shipborne", "--bias-prior", "1,2"], "--bias-prior"),
        (["run", "shipborne", "--gate", "1.5"], "--gate"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(tmp_path, args, needle):
    _assert_one_line_error(mudeca(*args, cwd=tmp_path), None, needle)


def test_associate_by_missing_column_names_it(sim_dir, tmp_path):
    r = mudeca("estimate", sim_dir / "labelled.csv", "--sensors", sim_dir / "sensors.toml",
               "--associate-by", "no_such_col", "--out", tmp_path / "r.json")
    _assert_one_line_error(r, "labelled.csv", "no_such_col")


def test_estimate_without_association_runs_the_closed_loop(sim_dir, tmp_path):
    """Unlabelled plots: the closed loop associates them; truth columns are ignored."""
    df = pd.read_csv(sim_dir / "plots.csv")
    df["truth_id"] = "garbage"  # nothing may read it
    df["truth_x"] = 0.0
    df = df.drop(columns=["mode_s"])
    df.to_csv(tmp_path / "unlabelled.csv", index=False)
    out, hist = tmp_path / "r.json", tmp_path / "h.csv"
    r = mudeca("estimate", tmp_path / "unlabelled.csv", "--sensors", sim_dir / "sensors.toml",
               "--out", out, "--history", hist)
    assert r.returncode == 0, r.stderr
    assert "closed loop" in r.stdout
    res = read_result_json(out)
    truth = read_result_json(sim_dir / "truth.json")
    for c in ("range", "azimuth", "elevation"):
        est, sig = res["biases"]["R1"][c], res["biases"]["R1"]["sigma"][c]
        assert abs(est - truth["biases"]["R1"][c]) < 5 * sig
    assert len(read_history_csv(hist)) > 30


def test_fuse_writes_plots_with_compensation_and_track_and_fused_rows(sim_dir, tmp_path):
    out = tmp_path / "fused.csv"
    r = mudeca("fuse", sim_dir / "plots.csv", "--sensors", sim_dir / "sensors.toml",
               "--out", out)
    assert r.returncode == 0, r.stderr
    df = pd.read_csv(out)
    plots = df[df.kind == "plot"]
    fused = df[df.kind == "fused"]
    src = pd.read_csv(sim_dir / "plots.csv")
    assert len(plots) == len(src)
    for col in ("range_compensated", "azimuth_compensated", "elevation_compensated", "track"):
        assert col in df.columns
    assert (plots.track >= 0).mean() > 0.95
    assert plots.azimuth_compensated.between(0, 360).all()
    # the reference radar's plots are not compensated; R1's are, by about its relative bias
    ref = plots[plots.sensor == "R2"]
    np.testing.assert_allclose(ref.range_compensated, ref["range"])
    r1 = plots[plots.sensor == "R1"]
    assert abs((r1["range"] - r1.range_compensated).median() - 130.0) < 5.0
    assert len(fused) > 100 and fused[["x", "y", "z"]].notna().all().all()


@pytest.mark.slow
def test_run_writes_metrics_history_and_figures(tmp_path):
    out = tmp_path / "run"
    r = mudeca("run", "short_baseline", "--out", out, "--seed", 2)
    assert r.returncode == 0, r.stderr
    assert "association accuracy" in r.stdout and "sqrtCRLB" in r.stdout
    text = (out / "metrics.json").read_text()
    m = json.loads(text)
    assert m["scenario"] == "short_baseline" and m["seed"] == 2
    comp = m["sensors"]["S"]["components"]
    assert set(comp) == {"range", "azimuth", "elevation"}
    for c in comp.values():
        assert c["error_over_sqrt_crlb"] < 4.0
    assert {"estimate_m", "truth_m", "error_m", "sigma_m", "sqrt_crlb_m"} <= set(comp["range"])
    assert {"estimate_deg", "error_deg", "sqrt_crlb_deg"} <= set(comp["azimuth"])
    conv = m["sensors"]["S"]["convergence_3sigma"]
    assert conv["time_s"] == max(conv["component_time_s"].values())
    assert m["association"]["closed_after_convergence"]["accuracy"] > 0.98
    assert m["association"]["closed_after_convergence"]["targets"] > 0
    assert len(m["fused_error"]["mu_deca"]["rms_enu_m"]) == 3
    assert set(m["absolute_bias"]["S"]) == {"range_m", "azimuth_deg", "elevation_deg"}
    # no float noise: every number has at most 6 significant digits
    for tok in re.findall(r"-?\d+\.\d+(?:e-?\d+)?", text):
        digits = tok.lstrip("-").split("e")[0].replace(".", "").lstrip("0")
        assert len(digits) <= 6, tok
    # per-sensor values once per sensor, not on every component row
    assert r.stdout.count("(all components)") == 1
    assert "confirmed tracks for" in r.stdout and "duplicate" in r.stdout
    files = ("metrics.json", "history.csv", "result.json", "truth.json",
             "fig2_measurement_errors.png", "fig3_bias.png", "fig4_fused_error.png",
             "fig5_range_error_pdf.png")
    for f in files:
        assert (out / f).stat().st_size > 0, f
        assert f in r.stdout, f
    read_history_csv(out / "history.csv")
    read_result_json(out / "result.json")


def _assert_one_line_error(r, filename, needle):
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    if filename:
        assert filename in lines[0], lines[0]
    assert needle in lines[0], lines[0]


def test_bare_mudeca_prints_usage_and_commands():
    r = mudeca()
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stdout.startswith("usage: mudeca")
    for name in ("scenarios", "simulate", "estimate", "fuse", "run", "compare"):
        assert f"    {name} " in r.stdout, name


def test_version_prints_the_package_version():
    import mudeca as pkg

    r = mudeca("--version")
    assert r.returncode == 0
    assert r.stdout.strip() == f"mudeca {pkg.__version__}"


def _subparsers():
    import argparse

    from mudeca.scenarios.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return parser, sub.choices


def test_every_option_has_help_and_shows_its_default():
    import argparse

    parser, commands = _subparsers()
    assert set(commands) == {"scenarios", "simulate", "convert", "estimate", "fuse", "run",
                             "compare"}
    for name, sp in [("mudeca", parser), *commands.items()]:
        formatter = sp._get_formatter()
        for action in sp._actions:
            if isinstance(action, argparse._SubParsersAction):
                continue
            what = f"{name} {'/'.join(action.option_strings) or action.dest}"
            assert action.help and action.help.strip(), what
            shown = formatter._expand_help(action)
            assert "default: None" not in shown and "default: False" not in shown, what
            if (action.option_strings and not action.required
                    and action.default not in (None, False, argparse.SUPPRESS)):
                assert "default" in shown, what


def test_update_interval_help_fits_each_command():
    _, commands = _subparsers()
    for name in ("run", "fuse", "compare", "estimate"):
        act = next(a for a in commands[name]._actions if "--update-interval" in a.option_strings)
        assert "closed loop" in act.help, name
        assert ("--associate-by" in act.help) == (name == "estimate"), name


def test_simulate_prints_the_true_bias_with_units(sim_dir):
    r = mudeca("simulate", "shipborne", "--out", sim_dir / "again", "--seed", 7)
    assert r.returncode == 0, r.stderr
    assert "true bias" in r.stdout and "estimate" not in r.stdout and "sigma" not in r.stdout
    rows = [ln.split() for ln in r.stdout.splitlines() if ln.startswith("R1 ")]
    assert [row[1] for row in rows] == ["range", "azimuth", "elevation"]
    assert [row[-1] for row in rows] == ["m", "deg", "deg"]
    assert abs(float(rows[0][2]) - 130.0) < 1.0 and float(rows[0][3]) == 150.0
