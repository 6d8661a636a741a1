"""``mudeca convert`` and ``mudeca simulate --format asterix``: the recording path end to end.

Truth used here: the simulator's own ``plots.csv`` (the same plots before
ASTERIX), the items' resolutions (1/128 s, 1/256 NM, 360/2^16 degrees, 25 ft
for the flight level and the 3-D height), and the estimate from the CSV.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mudeca.scenarios.cli import main
from mudeca.scenarios.io import read_plots, read_sensors
from mudeca.scenarios.io.asterix.specs import RESOLUTION
from mudeca.tracker.measurement import altitude_from_elevation, elevation_from_altitude

MIDNIGHT = Path(__file__).parent / "scenarios" / "midnight.toml"


def _run(capsys, *args) -> tuple[int, str, str]:
    try:
        code = main([str(a) for a in args])
    except SystemExit as stop:  # argparse's usage errors
        code = stop.code
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def midnight(tmp_path_factory):
    """The midnight scenario simulated with --format asterix and converted back."""
    d = tmp_path_factory.mktemp("midnight")
    assert main(["simulate", str(MIDNIGHT), "--out", str(d), "--format", "asterix"]) == 0
    assert main(["convert", str(d / "plots.ast"), "--sensors", str(d / "sensors.toml"),
                 "--date", "1970-01-01", "--out", str(d / "conv.csv")]) == 0
    return d


def _pairs(d: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The simulated plots in time order, and the converted CAT048 plots (the same order)."""
    a = pd.read_csv(d / "plots.csv", dtype={"mode_s": str})
    a = a.iloc[np.argsort(a["time"].to_numpy(), kind="stable")].reset_index(drop=True)
    b = pd.read_csv(d / "conv.csv", dtype={"address": str, "mode3a": str})
    return a, b


def _max_errors(a: pd.DataFrame, b: pd.DataFrame, sensors) -> dict[str, float]:
    """Largest error per column, each in units of its allowed error (half a resolution)."""
    assert len(a) == len(b) and (a["sensor"] == b["sensor"]).all()
    out = {}
    for col, half in (("time", RESOLUTION["time"] / 2), ("range", RESOLUTION["range"] / 2),
                      ("azimuth", RESOLUTION["azimuth"] / 2),
                      ("altitude", RESOLUTION["flight_level_m"] / 2)):
        d = b[col].to_numpy(float) - a[col].to_numpy(float)
        if col == "azimuth":
            d = (d + 180.0) % 360.0 - 180.0
        assert (np.isnan(d) == a[col].isna().to_numpy()).all(), col
        out[col] = float(np.nanmax(np.abs(d)) / half) if np.isfinite(d).any() else 0.0
    # elevation: half of 25 ft of height seen from the plot's range (dh = r cos e de), plus
    # the elevation change of half a range resolution at that height (4/3 earth: de/dr)
    three = np.array([sensors[s].is_3d for s in a["sensor"]])
    if three.any():
        r = a["range"].to_numpy(float)[three]
        e = np.radians(a["elevation"].to_numpy(float)[three])
        de = np.radians(b["elevation"].to_numpy(float)[three]) - e
        h_s = np.array([sensors[s].altitude for s in a["sensor"][three]])
        de_dr = elevation_from_altitude(r, altitude_from_elevation(r, e, h_s), h_s)[1]
        allowed = ((RESOLUTION["height_3d_m"] / 2) / (r * np.cos(e))
                   + np.abs(de_dr) * RESOLUTION["range"] / 2 + 1e-9)
        out["elevation"] = float(np.max(np.abs(de) / allowed))
    assert (a["mode_s"].fillna("") == b["address"].fillna("")).all()
    return out


def test_round_trip_across_midnight_with_2d_and_3d_rotating_radars(midnight) -> None:
    a, b = _pairs(midnight)
    sensors = read_sensors(midnight / "sensors.toml")
    errors = _max_errors(a, b, sensors)
    assert all(v <= 1.0 + 1e-6 for v in errors.values()), errors
    assert set(errors) == {"time", "range", "azimuth", "altitude", "elevation"}
    # the run crosses midnight of 1970-01-02: the times of day wrapped and were unwrapped
    assert a["time"].min() < 86400.0 < a["time"].max()
    assert b["time"].min() < 86400.0 < b["time"].max()
    # 2-D plots carry a flight level (altitude), 3-D plots an elevation
    assert b.loc[b["sensor"] == "ENR", "elevation"].notna().all()
    assert b.loc[(b["sensor"] == "TMA") & b["address"].notna(), "altitude"].notna().all()
    assert set(b["plot_type"]) == {"psr", "modes_rollcall", "modes_rollcall+psr"}


def test_simulate_asterix_names_data_sources_and_north_markers(midnight, capsys) -> None:
    sensors = read_sensors(midnight / "sensors.toml")
    assert [(s.extra["sac"], s.extra["sic"]) for s in sensors] == [(0, 1), (7, 12)]
    code, out, err = _run(capsys, "convert", midnight / "plots.ast", "--sensors",
                          midnight / "sensors.toml", "--date", "1970-01-01", "--out",
                          midnight / "again.parquet")
    assert code == 0 and err == ""
    assert "TMA: 15 north markers, revolution period 4.000 s" in out
    assert "ENR: 10 north markers, revolution period 6.000 s" in out
    back = pd.read_parquet(midnight / "again.parquet")
    assert back["address"].dropna().map(len).eq(6).all()


def test_converted_plots_are_read_and_estimated(midnight, capsys) -> None:
    sensors = read_sensors(midnight / "sensors.toml")
    table = read_plots(midnight / "conv.csv", sensors)
    assert len(table) == len(pd.read_csv(midnight / "conv.csv"))
    code, out, err = _run(capsys, "estimate", midnight / "conv.csv", "--sensors",
                          midnight / "sensors.toml", "--out", midnight / "r.json")
    assert code == 0, err
    assert json.loads((midnight / "r.json").read_text())["reference"] == "TMA"


def test_builtin_atc_round_trip_gives_the_same_estimate(tmp_path, capsys) -> None:
    """2-D radars with flight levels; the registration by address as from the CSV.

    atc's radars report at fixed phases (SSR at 0.3 s, not a multiple of 1/128 s),
    so I048/140 rounds every SSR time by the same -3.1 ms: a systematic clock
    offset of the recording (0.75 m along track at 240 m/s), not noise.  With the
    CSV's times rounded alike the estimates agree within 0.1 sigma; with the
    original times within 0.5 sigma.
    """
    assert main(["simulate", "atc", "--out", str(tmp_path), "--format", "asterix"]) == 0
    out = capsys.readouterr().out
    assert "--date 1970-01-01" in out
    code, _, err = _run(capsys, "convert", tmp_path / "plots.ast", "--sensors",
                        tmp_path / "sensors.toml", "--date", "1970-01-01", "--out",
                        tmp_path / "conv.csv")
    assert code == 0, err
    a, b = _pairs(tmp_path)
    errors = _max_errors(a, b, read_sensors(tmp_path / "sensors.toml"))
    assert all(v <= 1.0 + 1e-6 for v in errors.values()), errors
    rounded = pd.read_csv(tmp_path / "plots.csv", dtype={"mode_s": str})
    rounded["time"] = np.round(rounded["time"] * 128.0) / 128.0
    rounded.to_csv(tmp_path / "rounded.csv", index=False)
    est = {}
    for name, plots, col in (("csv", "plots.csv", "mode_s"), ("ast", "conv.csv", "address"),
                             ("rounded", "rounded.csv", "mode_s")):
        code, _, err = _run(capsys, "estimate", tmp_path / plots, "--sensors",
                            tmp_path / "sensors.toml", "--associate-by", col, "--out",
                            tmp_path / f"{name}.json")
        assert code == 0, err
        est[name] = json.loads((tmp_path / f"{name}.json").read_text())["biases"]["PSR"]
    for c in ("range", "azimuth"):
        sigma = est["csv"]["sigma"][c]
        assert abs(est["ast"][c] - est["rounded"][c]) <= 0.1 * sigma, (c, est)
        assert abs(est["ast"][c] - est["csv"][c]) <= 0.5 * sigma, (c, est)


def _bad_recording(tmp_path: Path, midnight: Path) -> Path:
    raw = (midnight / "plots.ast").read_bytes()
    # cut the 40th block's first record short: its FSPEC announces I010 but the block ends
    offsets, k = [], 0
    while k < len(raw):
        offsets.append(k)
        k += int.from_bytes(raw[k + 1:k + 3], "big")
    bad = offsets[40]
    broken = raw[:bad] + bytes([raw[bad], 0, 4, 0x80]) + raw[offsets[41]:]
    (tmp_path / "bad.ast").write_bytes(broken)
    return tmp_path / "bad.ast", bad


def test_malformed_block_is_exit_2_naming_its_byte_or_skipped_and_listed(midnight, tmp_path,
                                                                          capsys) -> None:
    path, bad = _bad_recording(tmp_path, midnight)
    args = ["convert", path, "--sensors", midnight / "sensors.toml", "--date", "1970-01-01",
            "--out", tmp_path / "out.csv"]
    code, out, err = _run(capsys, *args)
    assert code == 2 and out == ""
    assert err.startswith(f"mudeca convert: error: {path}: byte {bad + 3}: ")
    assert "an item runs past the end of the data block" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out.csv").exists()
    code, out, err = _run(capsys, *args, "--skip-invalid")
    assert code == 0, err
    assert "invalid data blocks skipped (--skip-invalid): 1\n" in out
    assert f"\n  byte {bad + 3}: CAT048 record 1 of the data block at byte {bad}: an item" in out
    n_conv = len(pd.read_csv(midnight / "conv.csv"))
    assert 0 < n_conv - len(pd.read_csv(tmp_path / "out.csv")) <= 64


@pytest.mark.parametrize("change, words", [
    ({"--date": "2024-13-01"}, "expected a date YYYY-MM-DD"),
    ({"--date": "24-1-1"}, "expected a date YYYY-MM-DD"),
    ({"--out": "x.txt"}, "unknown table format"),
    ({"recording": "missing.ast"}, "no such file"),
    ({"--out": "/nonexistent-folder/o.csv"}, "no such folder"),
])
def test_bad_arguments_exit_2_with_one_line(midnight, tmp_path, capsys, change, words) -> None:
    opts = {"recording": str(midnight / "plots.ast"), "--sensors": midnight / "sensors.toml",
            "--date": "1970-01-01", "--out": tmp_path / "o.csv", **change}
    if "/" not in str(opts["--out"]):
        opts["--out"] = tmp_path / opts["--out"]
    args = ["convert", opts.pop("recording")] + [x for kv in opts.items() for x in kv]
    code, _, err = _run(capsys, *args)
    assert code == 2 and words in err and len(err.strip().splitlines()) == 1, err


def test_sensor_file_without_sources_is_exit_2(midnight, tmp_path, capsys) -> None:
    text = (midnight / "sensors.toml").read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith(("sac", "sic"))]
    (tmp_path / "s.toml").write_text("\n".join(lines))
    code, _, err = _run(capsys, "convert", midnight / "plots.ast", "--sensors",
                        tmp_path / "s.toml", "--date", "1970-01-01", "--out", tmp_path / "o.csv")
    assert code == 2 and "no sensor names its ASTERIX data source" in err


def test_records_built_from_the_specification_convert_exactly(tmp_path, capsys) -> None:
    from tests.test_asterix_codec import HAND_CAT034, HAND_CAT048

    (tmp_path / "hand.ast").write_bytes(HAND_CAT034 + HAND_CAT048)
    (tmp_path / "s.toml").write_text(
        '[[sensor]]\nid = "SSR"\nposition = [0.0, 0.0, 0.0]\nmeasures = ["range", "azimuth"]\n'
        'sigma = { range = 30.0, azimuth = 0.06 }\nreference = true\nsac = 5\nsic = 17\n')
    code, out, err = _run(capsys, "convert", tmp_path / "hand.ast", "--sensors",
                          tmp_path / "s.toml", "--date", "2021-07-12", "--out",
                          tmp_path / "hand.csv")
    assert code == 0, err
    t = pd.read_csv(tmp_path / "hand.csv", dtype={"address": str, "mode3a": str})
    row = t.iloc[0]
    assert row["time"] == 1626048000.0 + 45296.5  # 2021-07-12 12:34:56.5 UTC
    assert row["range"] == 100.5 * 1852.0 and row["azimuth"] == 90.0
    assert (row["address"], row["mode3a"], row["plot_type"]) == ("4ca2b1", "1234",
                                                                 "modes_rollcall")
    assert row["altitude"] == 350 * 100 * 0.3048 and row["plot_id"] == 1
    assert "SSR: 1 north markers, revolution period n/a (one marker), I034/041 4.000 s" in out
