"""Nothing lost, nothing silently wrong: malformed variants of valid inputs.

Each test reproduces one way a new user's file went wrong (a traceback, a
silently wrong result, or an unclear message) and checks the one-line
message, the rejected row or the exact text that now comes out instead.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mudeca.bias.protocol import batch_cuts
from mudeca.scenarios.io import column_labels, read_plots, read_sensors, write_plots
from mudeca.scenarios.io.errors import InputError, InputWarning
from mudeca.scenarios.io.plot_checks import MAX_TIME_GAP
from mudeca.tracker.sensors import SensorSet, make_sensor

SIG3 = {"range": 10.0, "azimuth": 0.1, "elevation": 0.1}
SIG2 = {"range": 10.0, "azimuth": 0.1}
HEADER = "time,sensor,range,azimuth,elevation,altitude,note"
ROWS = ["5.0,R1,1000,10,1,,a", "2.0,R2,1000,10,1,,b", "3.0,R1,2000,20,2,,c",
        "1.0,R1,3000,30,3,,d"]
CLI = [sys.executable, "-m", "mudeca.scenarios.cli"]


@pytest.fixture
def sensors() -> SensorSet:
    return SensorSet(
        (
            make_sensor("R1", position=(0, 0, 0), sigma=SIG3, reference=True),
            make_sensor("R2", position=(1e5, 0, 0), sigma=SIG3),
            make_sensor("1", position=(0, 1e5, 0), sigma=SIG2, measures=("range", "azimuth")),
        )
    )


def write_csv(tmp_path: Path, rows: list[str], header: str = HEADER,
              name: str = "plots.csv") -> Path:
    p = tmp_path / name
    p.write_text("\n".join([header, *rows]) + "\n")
    return p


def to_parquet(csv: Path) -> Path:
    p = csv.with_suffix(".parquet")
    pd.read_csv(csv).to_parquet(p, index=False)
    return p


def error_of(path: Path, sensors: SensorSet, **kw) -> InputError:
    with pytest.raises(InputError) as excinfo:
        read_plots(path, sensors, **kw)
    msg = str(excinfo.value)
    assert "\n" not in msg and msg == msg.strip() and str(path.name) in msg
    return excinfo.value


def mudeca(*args):
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, timeout=300)


def one_line_error(r, *parts: str) -> str:
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and "Warning:" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    for p in parts:
        assert p in lines[0], lines[0]
    return lines[0]


# ----------------------------------------------------------------------------- epochs


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_unix_time_among_relative_times_is_an_epoch_error(tmp_path, sensors, fmt):
    rows = [*ROWS[:2], "1.7e9,R1,2000,20,2,,c", ROWS[3]]
    p = write_csv(tmp_path, rows)
    p = to_parquet(p) if fmt == "parquet" else p
    for skip in (False, True):  # no row can be blamed: an error either way
        err = error_of(p, sensors, skip_invalid=skip)
        assert "the time column mixes epochs: line 4 has time 1.7e+09 s but line 2 has 5 s" \
            in str(err)
        assert err.line == 4


def test_times_spanning_more_than_a_year_are_an_error(tmp_path, sensors):
    step = MAX_TIME_GAP * 0.9
    rows = [f"{k * step!r},R1,1000,{k},1,,x" for k in range(5)]
    err = error_of(write_csv(tmp_path, rows), sensors)
    assert "the times span 3.6e+07 s (line 2 to line 6), more than a year" in str(err)


def _reference_cuts(t: np.ndarray, dt: float) -> list[int]:
    """The batching as it was: every edge of np.arange laid out."""
    cuts = np.searchsorted(t, np.arange(t[0] + dt, t[-1] + dt, dt), side="right")
    out, start = [], 0
    for c in cuts:
        if c > start:
            out.append(int(c))
            start = c
    return out


def test_batch_cuts_equal_the_arange_batches_and_do_not_grow_with_the_span(monkeypatch):
    import mudeca.bias.protocol as protocol

    rng = np.random.default_rng(3)
    for dt in (1.0, 0.37, 2.5):
        t = np.sort(np.concatenate([rng.uniform(0, 300, 500), np.arange(0.0, 300.0, dt)]))
        assert batch_cuts(t, dt).tolist() == _reference_cuts(t, dt)
        monkeypatch.setattr(protocol, "_MAX_EDGES", 10)  # the sparse path, same batches
        assert batch_cuts(t, dt).tolist() == _reference_cuts(t, dt)
        monkeypatch.undo()
    # 1.7e9 s at 1 s batches: was a 12.7 GiB np.arange, now one cut per non-empty batch
    t = np.array([0.0, 1.0, 2.5, 1.7e9])
    assert batch_cuts(t, 1.0).tolist() == [2, 3, 4]
    with pytest.raises(ValueError, match="below the resolution"):
        batch_cuts(np.array([1.7e9, 1.7e9 + 1]), 1e-9)


# ----------------------------------------------------------------------------- labels as text


ADDR_HEADER = "time,sensor,range,azimuth,elevation,address"
ADDR_ROWS = ["0,R1,1000,10,1,4e5000", "0,R2,1000,10,1,5e5000", "1,R1,1100,10,1,4e5000",
             "1,R2,1100,10,1,000123", "2,R1,1200,10,1,123", "2,R2,1200,10,1,5E5000"]


def test_mode_s_addresses_are_text_not_numbers(tmp_path, sensors):
    p = write_csv(tmp_path, ADDR_ROWS, ADDR_HEADER)
    t = read_plots(p, sensors, label_column="address")
    np.testing.assert_array_equal(t.labels, [0, 1, 0, 2, 3, 4])  # 4e5000 != 5e5000 != inf
    assert list(t.frame["address"]) == ["4e5000", "5e5000", "4e5000", "000123", "123", "5E5000"]
    plain = read_plots(p, sensors)  # read without the label column: labels still from the text
    np.testing.assert_array_equal(column_labels(plain, "address"), [0, 1, 0, 2, 3, 4])


def test_label_missing_values_are_named(tmp_path, sensors):
    rows = [*ADDR_ROWS[:2], "1,R1,1100,10,1,NaN", "1,R2,1100,10,1,"]
    p = write_csv(tmp_path, rows, ADDR_HEADER)
    err = error_of(p, sensors, label_column="address")
    assert "line 4: address is NaN" in str(err)
    t = read_plots(p, sensors, label_column="address", skip_invalid=True)
    assert t.rejected == [{"row": 4, "reason": "address is NaN"},
                          {"row": 5, "reason": "address is empty"}]
    with pytest.raises(InputError, match="line 4: address is NaN"):
        column_labels(read_plots(p, sensors), "address")


def test_parquet_numeric_labels_become_their_text(tmp_path, sensors):
    df = pd.DataFrame({"time": [0.0, 0.0, 1.0, 1.0], "sensor": ["R1", "R2", "R1", "R2"],
                       "range": [1e3] * 4, "azimuth": [10.0] * 4, "elevation": [1.0] * 4,
                       "track": [7.0, 8.0, 7.0, 2.5], "id": [2**60, 2**60 + 1, 2**60, 5]})
    df.to_parquet(tmp_path / "p.parquet")
    t = read_plots(tmp_path / "p.parquet", sensors, label_column="track")
    np.testing.assert_array_equal(t.labels, [0, 1, 0, 2])
    np.testing.assert_array_equal(column_labels(t, "id"), [0, 1, 0, 2])  # no 2**53 rounding


# ----------------------------------------------------------------------------- duplicates


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_exact_duplicate_rows_name_both_lines(tmp_path, sensors, fmt):
    rows = [*ROWS, ROWS[0], ROWS[2]]
    p = write_csv(tmp_path, rows)
    p = to_parquet(p) if fmt == "parquet" else p
    err = error_of(p, sensors)
    assert str(err).endswith(
        "line 6: duplicate of line 2 (the same plot twice: every column equal)")
    t = read_plots(p, sensors, skip_invalid=True)
    assert [(x["row"], x["reason"][:22]) for x in t.rejected] == [
        (6, "duplicate of line 2 (t"), (7, "duplicate of line 4 (t")]
    assert len(t) == 4 and len(t.frame) == 6


def test_rows_differing_in_one_column_are_not_duplicates(tmp_path, sensors):
    rows = [*ROWS, ROWS[0].replace(",a", ",other")]
    assert len(read_plots(write_csv(tmp_path, rows), sensors)) == 5


# ----------------------------------------------------------------------------- 2-D with elevations


def test_2d_sensor_with_elevations_warns_once_naming_sensor_and_count(tmp_path, sensors):
    rows = [*ROWS, "4,1,1000,10,2.5,,x", "6,1,1000,10,3.5,,x", "7,1,1000,10,,,x"]
    with pytest.warns(InputWarning) as rec:
        t = read_plots(write_csv(tmp_path, rows), sensors)
    msgs = [str(w.message) for w in rec if issubclass(w.category, InputWarning)]
    assert len(msgs) == 1 and "\n" not in msgs[0]
    assert "sensor '1' is 2-D in the sensors file" in msgs[0]
    assert "2 of its 3 plots carry an elevation" in msgs[0]
    assert np.isnan(t.arrays.z[t.arrays.sensor == 2, 2]).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_plots(write_csv(tmp_path, [*ROWS, "7,1,1000,10,,,x"]), sensors)  # no warning


# ----------------------------------------------------------------------------- physical limits


LIMIT_ROWS = {
    "time": ("1e300,R1,1000,10,1,,x", "time must be within +-1e+10 s (got 1e+300)"),
    "time_2e10": ("-2e10,R1,1000,10,1,,x", "time must be within +-1e+10 s (got -20000000000.0)"),
    "range": ("1.0,R1,1e300,10,1,,x", "range must be <= 1e+08 m (got 1e+300)"),
    "azimuth": ("1.0,R1,1000,1e300,1,,x", "azimuth must be within +-1e+06 degrees (got 1e+300)"),
    "altitude": ("1.0,1,1000,10,,1e300,x", "altitude must be within +-1e+06 m (got 1e+300)"),
    "altitude_low": ("1.0,1,1000,10,,-2e6,x", "altitude must be within +-1e+06 m (got -2000000.0)"),
}


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
@pytest.mark.parametrize("case", sorted(LIMIT_ROWS))
def test_impossible_magnitudes_are_row_errors(tmp_path, sensors, case, fmt):
    bad, reason = LIMIT_ROWS[case]
    p = write_csv(tmp_path, [*ROWS[:2], bad, ROWS[3]])
    p = to_parquet(p) if fmt == "parquet" else p
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy overflow warning on the way
        err = error_of(p, sensors)
        assert str(err).endswith(f"line 4: {reason}")
        assert err.line == 4
        t = read_plots(p, sensors, skip_invalid=True)
    assert [x["row"] for x in t.rejected] == [4] and reason in t.rejected[0]["reason"]


def test_limits_accept_real_values(tmp_path, sensors):
    rows = ["1.7e9,R1,4.5e5,359.9,89.9,,x", "1.7e9,R2,1,-359.9,-89.9,,x",
            "1700000001,1,3e5,720,,15000,x", "1700000002,1,3e5,720,,-400,x"]
    assert len(read_plots(write_csv(tmp_path, rows), sensors)) == 4


SENSOR_TOML = ('[[sensor]]\nid = "A"\nposition = [0.0, 0.0, 0.0]\nreference = true\n'
               'sigma = {{ range = {r}, azimuth = 0.1, elevation = 0.1 }}\n'
               '[[sensor]]\nid = "B"\n{where}\n'
               'sigma = {{ range = 10.0, azimuth = {a}, elevation = 0.1 }}\n')


@pytest.mark.parametrize(
    ("fields", "needle"),
    [
        ({"r": "1e300"}, "sensor[0] 'A': sigma.range must be <= 100000 (got 1e+300)"),
        ({"a": "1e300"}, "sensor[1] 'B': sigma.azimuth must be <= 90 (got 1e+300)"),
        ({"where": "position = [1e300, 0.0, 0.0]"},
         "sensor[1] 'B': position[0] must be in [-1e+08, 1e+08] (got 1e+300)"),
        ({"where": "position = [0.0, 0.0, 0.0]\norientation = [0.0, 1e300, 0.0]"},
         "orientation[1] must be in [-360, 360]"),
        ({"where": "position = [0.0, 0.0, 0.0]\nperiod = 1e300"},
         "period must be <= 100000 (got 1e+300)"),
    ],
)
def test_sensors_file_limits_name_the_key(tmp_path, fields, needle):
    text = SENSOR_TOML.format(**({"r": "10.0", "a": "0.1", "where": "position = [1.0, 0, 0]"}
                                 | fields))
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(InputError) as excinfo:
        read_sensors(tmp_path / "s.toml")
    assert needle in str(excinfo.value) and "s.toml" in str(excinfo.value)


def test_site_altitude_limit(tmp_path):
    text = ('[frame]\norigin = { lat = 1.0, lon = 2.0, alt = 0.0 }\n'
            '[[sensor]]\nid = "A"\nsite = { lat = 1.0, lon = 2.0, alt = 1e300 }\n'
            'reference = true\nsigma = { range = 1.0, azimuth = 0.1, elevation = 0.1 }\n')
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(InputError, match=r"sensor\[0\] 'A': site.alt must be in "
                                         r"\[-1e\+06, 1e\+06\] \(got 1e\+300\)"):
        read_sensors(tmp_path / "s.toml")


# ----------------------------------------------------------------------------- text, encoding


@pytest.mark.parametrize(("sep", "word"), [(";", "';'"), ("\t", "tabs"), ("|", "'|'")])
def test_other_delimiters_are_named(tmp_path, sensors, sep, word):
    p = write_csv(tmp_path, [r.replace(",", sep) for r in ROWS], HEADER.replace(",", sep))
    err = error_of(p, sensors)
    assert str(err) == f"{p}: line 1: fields are separated by {word}, not commas"


def test_byte_order_marks(tmp_path, sensors):
    p = tmp_path / "plots.csv"
    p.write_bytes(b"\xef\xbb\xbf" + ("\n".join([HEADER, *ROWS]) + "\n").encode())
    assert len(read_plots(p, sensors)) == 4
    s = tmp_path / "s.toml"
    s.write_bytes(b"\xef\xbb\xbf" + SENSOR_TOML.format(r="10.0", a="0.1",
                                                       where="position = [1.0, 0, 0]").encode())
    assert read_sensors(s).ids == ("A", "B")
    p.write_bytes(("\n".join([HEADER, *ROWS]) + "\n").encode("utf-16"))
    assert "UTF-16" in str(error_of(p, sensors))


def test_a_non_utf8_byte_rejects_only_its_line(tmp_path, sensors):
    p = tmp_path / "plots.csv"
    lines = [HEADER, *ROWS]
    lines[3] = "3.0,R1,2000,20,2,,caf\xe9"  # line 4, Latin-1 in the note column
    p.write_bytes(("\n".join(lines) + "\n").encode("latin-1"))
    err = error_of(p, sensors)
    assert str(err) == f"{p}: line 4: not UTF-8 text (byte 0xe9 at column 22)"
    t = read_plots(p, sensors, skip_invalid=True)
    assert t.rejected == [{"row": 4, "reason": "not UTF-8 text (byte 0xe9 at column 22)"}]
    np.testing.assert_array_equal(t.arrays.row, [2, 3, 5])
    p.write_bytes(("\n".join(["time,sensor,range,azimuth,\xe9l", *ROWS]) + "\n")
                  .encode("latin-1"))
    assert str(error_of(p, sensors, skip_invalid=True)).endswith(
        "line 1: not UTF-8 text (byte 0xe9 at column 27)")


def test_non_utf8_toml_names_line_and_column(tmp_path):
    p = tmp_path / "s.toml"
    p.write_bytes(b'[[sensor]]\nid = "\xff"\n')
    with pytest.raises(InputError) as excinfo:
        read_sensors(p)
    assert str(excinfo.value) == f"{p}: line 2: not UTF-8 text (byte 0xff at column 7)"


def test_parquet_nan_and_null_are_told_apart(tmp_path, sensors):
    df = pd.DataFrame({"time": [0.0, np.nan, None, 3.0], "sensor": ["R1"] * 4,
                       "range": [1e3, 2e3, 3e3, 4e3], "azimuth": [1.0, 2.0, 3.0, 4.0],
                       "elevation": [1.0] * 4})
    import pyarrow as pa
    import pyarrow.parquet as pq

    tbl = pa.table({c: df[c] for c in df.columns})
    tbl = tbl.set_column(0, "time", pa.array([0.0, float("nan"), None, 3.0], pa.float64()))
    pq.write_table(tbl, tmp_path / "p.parquet")
    t = read_plots(tmp_path / "p.parquet", sensors, skip_invalid=True)
    assert t.rejected == [{"row": 3, "reason": "time is NaN"},
                          {"row": 4, "reason": "time is empty (null)"}]


# ----------------------------------------------------------------------------- command line


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    r = mudeca("simulate", "shipborne", "--out", d, "--seed", 7)
    assert r.returncode == 0, r.stderr
    return d


def test_cli_epoch_mix_with_update_interval_is_one_line(sim, tmp_path):
    df = pd.read_csv(sim / "plots.csv")
    df["track"] = df["truth_id"]
    df.loc[40, "time"] = 1.7e9
    df.to_csv(tmp_path / "p.csv", index=False)
    r = mudeca("estimate", tmp_path / "p.csv", "--sensors", sim / "sensors.toml",
               "--associate-by", "track", "--update-interval", 1, "--out", tmp_path / "r.json")
    one_line_error(r, "p.csv", "the time column mixes epochs", "line 42")


def test_cli_addresses_that_look_like_numbers_keep_targets_apart(sim, tmp_path):
    df = pd.read_csv(sim / "plots.csv")
    codes = {k: f"{n + 4}e5000" for n, k in enumerate(sorted(df["truth_id"].unique()))}
    df["address"] = df["truth_id"].map(codes)  # 4e5000, 5e5000, ...: all inf as floats
    df.to_csv(tmp_path / "p.csv", index=False)
    r = mudeca("estimate", tmp_path / "p.csv", "--sensors", sim / "sensors.toml",
               "--associate-by", "address", "--out", tmp_path / "r.json")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "r.json").read_text())
    truth = json.loads((sim / "truth.json").read_text())
    for c in ("range", "azimuth", "elevation"):
        est, sig = res["biases"]["R1"][c], res["biases"]["R1"]["sigma"][c]
        assert abs(est - truth["biases"]["R1"][c]) < 5 * sig, c


@pytest.mark.parametrize("out_name", ["fused.csv", "fused.parquet"])
def test_cli_fuse_keeps_ids_and_integer_text_exact(sim, tmp_path, out_name):
    df = pd.read_csv(sim / "plots.csv").head(3000)
    df["plot_id"] = np.arange(len(df), dtype=np.uint64) * 3 + 2**60  # beyond 2**53
    df.to_csv(tmp_path / "p.csv", index=False)
    text = (tmp_path / "p.csv").read_text().splitlines()
    # a Mode 3/A code with leading zeros and a column with an 'NA' text
    text = [text[0] + ",mode3a,callsign"] + [
        ln + (",0123,NA" if k % 2 else ",7700,BAW12") for k, ln in enumerate(text[1:])]
    (tmp_path / "p.csv").write_text("\n".join(text) + "\n")
    out = tmp_path / out_name
    r = mudeca("fuse", tmp_path / "p.csv", "--sensors", sim / "sensors.toml", "--out", out)
    assert r.returncode == 0, r.stderr
    if out_name.endswith(".csv"):
        back = pd.read_csv(out, dtype=str, keep_default_na=False)
    else:
        back = pd.read_parquet(out)
        assert str(back["plot_id"].dtype) == "Int64" and str(back["n_sensors"].dtype) == "Int64"
        back = back.astype(object).where(back.notna(), "").astype(str)
    plots, fused = back[back.kind == "plot"], back[back.kind == "fused"]
    src = pd.read_csv(tmp_path / "p.csv", dtype=str, keep_default_na=False)
    assert plots["plot_id"].tolist() == src["plot_id"].tolist()
    assert plots["plot_id"].nunique() == len(src)
    assert plots["mode3a"].tolist() == src["mode3a"].tolist()
    assert plots["callsign"].tolist() == src["callsign"].tolist()
    assert set(fused["n_sensors"]) <= {"1", "2"} and set(plots["n_sensors"]) == {""}


def test_cli_every_row_twice_is_an_error(sim, tmp_path):
    df = pd.read_csv(sim / "plots.csv").drop(columns=["plot_id"])
    pd.concat([df, df]).to_csv(tmp_path / "p.csv", index=False)
    r = mudeca("estimate", tmp_path / "p.csv", "--sensors", sim / "sensors.toml",
               "--out", tmp_path / "r.json")
    one_line_error(r, "p.csv", f"line {len(df) + 2}: duplicate of line 2")


def test_cli_3d_radar_declared_2d_warns(sim, tmp_path):
    text = (sim / "sensors.toml").read_text()
    first, rest = text.split("[[sensor]]\nid = \"R2\"", 1)
    first = first.replace('    "elevation",\n', "").replace("elevation = 0.1\n", "")
    (tmp_path / "s.toml").write_text(first + "[[sensor]]\nid = \"R2\"" + rest)
    n_r1 = int((pd.read_csv(sim / "plots.csv")["sensor"] == "R1").sum())
    r = mudeca("estimate", sim / "plots.csv", "--sensors", tmp_path / "s.toml",
               "--out", tmp_path / "r.json")
    assert r.returncode == 0, r.stderr
    warns = [ln for ln in r.stderr.splitlines() if "2-D in the sensors file" in ln]
    assert len(warns) == 1 and warns[0].startswith("mudeca: warning: ")
    assert "sensor 'R1' is 2-D" in warns[0] and f"{n_r1} of its {n_r1} plots" in warns[0]


def test_cli_huge_values_rejected_without_numpy_warnings(sim, tmp_path):
    df = pd.read_csv(sim / "plots.csv")
    df.loc[3, "range"] = 1e300
    df.loc[8, "time"] = 1e300
    df.to_csv(tmp_path / "p.csv", index=False)
    r = mudeca("estimate", tmp_path / "p.csv", "--sensors", sim / "sensors.toml",
               "--skip-invalid", "--out", tmp_path / "r.json")
    assert r.returncode == 0, r.stderr
    assert "RuntimeWarning" not in r.stderr and "overflow" not in r.stderr
    rej = json.loads((tmp_path / "r.json").read_text())["rejected"]
    assert [x["row"] for x in rej] == [5, 10]
    assert "range must be <= 1e+08 m" in rej[0]["reason"]
    assert "time must be within +-1e+10 s" in rej[1]["reason"]


def test_write_plots_round_trip_unchanged(tmp_path, sensors):
    """The checks leave a valid table's arrays as they were."""
    df = pd.DataFrame({"time": [0.0, 1.5], "sensor": ["R1", "R2"], "range": [1e3, 2e3],
                       "azimuth": [10.0, 20.0], "elevation": [1.0, 2.0]})
    write_plots(df, tmp_path / "p.csv")
    t = read_plots(tmp_path / "p.csv", sensors)
    np.testing.assert_array_equal(t.arrays.time, [0.0, 1.5]) and t.rejected == []


def test_header_problems_are_named(tmp_path, sensors):
    p = write_csv(tmp_path, ["1,R1,1000,10,1", "2,R1,1000,10,2"],
                  "time,sensor,range,time,elevation")
    assert str(error_of(p, sensors)).endswith("line 1: column 'time' appears twice in the header")
    # one field too many on the first row: pandas would take the first column as an index
    p = write_csv(tmp_path, ["1,R1,1000,10,1,9", "2,R1,1000,10,2"],
                  "time,sensor,range,azimuth,elevation")
    assert str(error_of(p, sensors)).endswith(
        "line 2: more fields than the header's 5 (a comma too many?)")


def test_cli_update_interval_below_time_resolution_is_one_line(tmp_path):
    (tmp_path / "s.toml").write_text(
        SENSOR_TOML.format(r="10.0", a="0.1", where="position = [1000.0, 0, 0]"))
    rows = [f"{1.7e9 + k},{s},{1e4 + k},{10 + k * 0.01},1,,{k % 2}" for k in range(20)
            for s in ("A", "B")]
    p = write_csv(tmp_path, rows)
    r = mudeca("estimate", p, "--sensors", tmp_path / "s.toml", "--associate-by", "note",
               "--update-interval", "1e-9", "--out", tmp_path / "r.json")
    one_line_error(r, "--update-interval 1e-09 s is below the resolution of the plot times")


def test_line_numbers_follow_quoted_fields_over_several_lines(tmp_path, sensors):
    rows = ['5.0,R1,1000,10,1,,"two\nlines"', "", '2.0,R2,1000,10,1,,"x"',
            "3.0,R1,-5,20,2,,c"]
    p = write_csv(tmp_path, rows)
    assert str(error_of(p, sensors)).endswith("line 6: range must be > 0 (got -5.0)")
    t = read_plots(p, sensors, skip_invalid=True)
    np.testing.assert_array_equal(t.arrays.row, [2, 5])
