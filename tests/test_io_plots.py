"""Plots tables (CONTRACT.md section 4): CSV/Parquet reading, validation and round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mudeca.scenarios.io import PlotTable, column_labels, read_plots, write_plots
from mudeca.scenarios.io.errors import InputError
from mudeca.tracker.sensors import SensorSet, make_sensor

SIG3 = {"range": 10.0, "azimuth": 0.1, "elevation": 0.1}
SIG2 = {"range": 10.0, "azimuth": 0.1}

HEADER = "time,sensor,range,azimuth,elevation,altitude,note"
# Unsorted times on purpose; line numbers are 2..5.
GOOD_ROWS = [
    "3.0,R1,10000,45,1.5,,a",
    "1.0,R2,20000,-10,2.0,3000,b",
    "2.0,1,30000,370,,5000,c",
    "0.5,NA,40000,720,99,,d",
]


@pytest.fixture
def sensors() -> SensorSet:
    return SensorSet(
        (
            make_sensor("R1", position=(0, 0, 0), sigma=SIG3, reference=True),
            make_sensor("R2", position=(1e5, 0, 0), sigma=SIG3),
            make_sensor("1", position=(0, 1e5, 0), sigma=SIG2, measures=("range", "azimuth")),
            make_sensor("NA", position=(5e4, 5e4, 0), sigma=SIG2, measures=("range", "azimuth")),
        )
    )


def write_csv(tmp_path: Path, rows: list[str], header: str = HEADER, name: str = "plots.csv"):
    p = tmp_path / name
    p.write_text("\n".join([header, *rows]) + "\n")
    return p


def assert_input_error(excinfo: pytest.ExceptionInfo[InputError], *parts: str) -> str:
    msg = str(excinfo.value)
    assert "\n" not in msg and msg == msg.strip()
    for p in parts:
        assert p in msg, f"{p!r} not in {msg!r}"
    return msg


@pytest.mark.filterwarnings("ignore:.*is 2-D in the sensors file:UserWarning")
def test_reads_valid_csv(tmp_path: Path, sensors: SensorSet) -> None:
    t = read_plots(write_csv(tmp_path, GOOD_ROWS), sensors)
    assert isinstance(t, PlotTable) and len(t) == 4 and t.valid.all() and t.rejected == []
    a = t.arrays
    np.testing.assert_array_equal(a.time, [3.0, 1.0, 2.0, 0.5])  # file order kept
    np.testing.assert_array_equal(a.sensor, [0, 1, 2, 3])  # "1" and "NA" are ids
    np.testing.assert_array_equal(a.row, [2, 3, 4, 5])
    np.testing.assert_allclose(np.degrees(a.z[:, 1]), [45.0, 350.0, 10.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(a.z[:, 0], [1e4, 2e4, 3e4, 4e4])
    np.testing.assert_allclose(np.degrees(a.z[:2, 2]), [1.5, 2.0])
    # 2-D sensors: elevation NaN even when the file has a value (99 is ignored)
    assert np.isnan(a.z[2:, 2]).all()
    np.testing.assert_array_equal(a.altitude, [np.nan, 3000.0, 5000.0, np.nan])
    np.testing.assert_array_equal(t.plot_id, [2, 3, 4, 5])  # line numbers without plot_id
    # extras carried through, sensor ids read as strings
    assert list(t.frame.columns) == HEADER.split(",")
    assert list(t.frame["note"]) == ["a", "b", "c", "d"]
    assert list(t.frame["sensor"]) == ["R1", "R2", "1", "NA"]


@pytest.mark.parametrize(
    ("az", "expected"),
    [
        (-10.0, 350.0),
        (370.0, 10.0),
        (360.0, 0.0),
        (-360.0, 0.0),
        (-1e-300, 0.0),
        (-0.5, 359.5),
        (725.5, 5.5),
    ],
)
def test_azimuth_wrapping(tmp_path: Path, sensors: SensorSet, az: float, expected: float) -> None:
    t = read_plots(write_csv(tmp_path, [f"0,R1,1000,{az!r},0,,x"]), sensors)
    a = t.arrays.z[0, 1]
    assert 0.0 <= a < 2 * np.pi
    assert np.degrees(a) == pytest.approx(expected, abs=1e-9)


def test_elevation_column_optional_for_2d_only(tmp_path: Path, sensors: SensorSet) -> None:
    p = write_csv(tmp_path, ["0,1,1000,10", "1,NA,1000,20"], header="time,sensor,range,azimuth")
    t = read_plots(p, sensors)
    assert np.isnan(t.arrays.z[:, 2]).all() and np.isnan(t.arrays.altitude).all()
    p = write_csv(tmp_path, ["0,1,1000,10", "1,R2,1000,20"], header="time,sensor,range,azimuth")
    with pytest.raises(InputError) as excinfo:
        read_plots(p, sensors)
    assert_input_error(excinfo, "plots.csv", "missing column 'elevation'", "'R2'")


@pytest.mark.parametrize("column", ["time", "sensor", "range", "azimuth"])
def test_missing_required_column(tmp_path: Path, sensors: SensorSet, column: str) -> None:
    df = pd.DataFrame(
        {"time": [0.0], "sensor": ["R1"], "range": [1e3], "azimuth": [1.0], "elevation": [1.0]}
    )
    p = tmp_path / "plots.csv"
    write_plots(df.drop(columns=column), p)
    with pytest.raises(InputError) as excinfo:
        read_plots(p, sensors)
    assert_input_error(excinfo, "plots.csv", f"missing required column {column!r}")


# (bad row, reason); the bad row goes to line 4 of an unsorted table.
BAD_ROWS = {
    "unknown_sensor": ("1.0,R9,1000,10,1,,x", "unknown sensor 'R9'"),
    "empty_sensor": ("1.0,,1000,10,1,,x", "sensor is empty"),
    "empty_time": (",R1,1000,10,1,,x", "time is empty"),
    "nan_time": ("nan,R1,1000,10,1,,x", "time is NaN"),
    "na_time": ("NA,R1,1000,10,1,,x", "time is 'NA' (a missing value)"),
    "nan_range": ("1.0,R1,NaN,10,1,,x", "range is NaN"),
    "inf_time": ("inf,R1,1000,10,1,,x", "time must be finite (got inf)"),
    "text_time": ("noon,R1,1000,10,1,,x", "time is not a number ('noon')"),
    "text_range": ("1.0,R1,far,10,1,,x", "range is not a number ('far')"),
    "zero_range": ("1.0,R1,0,10,1,,x", "range must be > 0 (got 0.0)"),
    "negative_range": ("1.0,R1,-5,10,1,,x", "range must be > 0 (got -5.0)"),
    "empty_azimuth": ("1.0,R1,1000,,1,,x", "azimuth is empty"),
    "inf_azimuth": ("1.0,R1,1000,-inf,1,,x", "azimuth must be finite"),
    "elevation_high": ("1.0,R1,1000,10,95,,x", "elevation must be in [-90, 90] degrees (got 95.0)"),
    "elevation_low": ("1.0,R2,1000,10,-90.5,,x", "elevation must be in [-90, 90]"),
    "elevation_empty_3d": ("1.0,R2,1000,10,,,x", "elevation is empty"),
    "elevation_text_3d": ("1.0,R2,1000,10,up,,x", "elevation is not a number ('up')"),
    "altitude_text": ("1.0,1,1000,10,,high,x", "altitude is not a number ('high')"),
    "altitude_inf": ("1.0,1,1000,10,,inf,x", "altitude must be finite"),
}


@pytest.mark.parametrize("case", sorted(BAD_ROWS))
def test_invalid_row_raises_with_line(tmp_path: Path, sensors: SensorSet, case: str) -> None:
    bad, reason = BAD_ROWS[case]
    rows = ["5.0,R1,1000,10,1,,x", "2.0,R2,1000,10,1,,x", bad, "1.0,R1,1000,10,1,,x"]
    p = write_csv(tmp_path, rows)
    with pytest.raises(InputError) as excinfo:
        read_plots(p, sensors)
    assert_input_error(excinfo, "plots.csv: line 4: ", reason)
    assert excinfo.value.line == 4


def test_2d_elevation_ignored_whatever_it_holds(tmp_path: Path, sensors: SensorSet) -> None:
    with pytest.warns(UserWarning, match="is 2-D in the sensors file"):
        t = read_plots(write_csv(tmp_path, ["0,1,1000,10,up,,x", "1,NA,1000,10,200,,x"]),
                       sensors)
    assert t.valid.all() and np.isnan(t.arrays.z[:, 2]).all()


def test_skip_invalid_collects_every_bad_row(tmp_path: Path, sensors: SensorSet) -> None:
    rows = [
        "9.0,R1,1000,10,1,,ok",
        "8.0,R9,1000,10,1,,bad",
        "7.0,R2,1000,10,1,,ok",
        "6.0,R1,-1,10,95,,bad",
        "5.0,1,1000,10,,,ok",
        ",,,,,,bad",
    ]
    p = write_csv(tmp_path, rows)
    with pytest.raises(InputError) as excinfo:
        read_plots(p, sensors)
    assert_input_error(excinfo, "plots.csv: line 3: unknown sensor 'R9'")
    t = read_plots(p, sensors, skip_invalid=True)
    assert [r["row"] for r in t.rejected] == [3, 5, 7]
    assert t.rejected[0]["reason"] == "unknown sensor 'R9'"
    assert "range must be > 0 (got -1.0)" in t.rejected[1]["reason"]
    assert "elevation must be in [-90, 90]" in t.rejected[1]["reason"]
    assert (
        "sensor is empty" in t.rejected[2]["reason"] and "time is empty" in t.rejected[2]["reason"]
    )
    np.testing.assert_array_equal(t.valid, [True, False, True, False, True, False])
    np.testing.assert_array_equal(t.arrays.row, [2, 4, 6])
    np.testing.assert_array_equal(t.arrays.time, [9.0, 7.0, 5.0])
    assert len(t.frame) == 6 and list(t.frame["note"])[1] == "bad"  # nothing dropped
    assert all(set(r) == {"row", "reason"} and "\n" not in r["reason"] for r in t.rejected)


def test_all_rows_rejected_is_an_error(tmp_path: Path, sensors: SensorSet) -> None:
    p = write_csv(tmp_path, ["1,R9,1000,10,1,,x", "2,R8,1000,10,1,,x"])
    with pytest.raises(InputError) as excinfo:
        read_plots(p, sensors, skip_invalid=True)
    assert_input_error(excinfo, "plots.csv", "all 2 rows rejected", "line 2")


def test_line_numbers_with_blank_lines_and_spaces(tmp_path: Path, sensors: SensorSet) -> None:
    p = tmp_path / "plots.csv"
    p.write_text(
        "time, sensor, range, azimuth, elevation\r\n"
        "2.0, R1, 1000, 10, 1\r\n"
        "\r\n"
        "   \r\n"
        "1.0, R2, 2000, 20, 2\r\n"
        "3.0, R2, -3, 20, 2\r\n"
    )
    with pytest.raises(InputError) as excinfo:
        read_plots(p, sensors)
    assert_input_error(excinfo, "plots.csv: line 6: range must be > 0")
    t = read_plots(p, sensors, skip_invalid=True)
    np.testing.assert_array_equal(t.arrays.row, [2, 5])
    assert list(t.frame["sensor"]) == ["R1", "R2", "R2"]


def test_empty_tables(tmp_path: Path, sensors: SensorSet) -> None:
    with pytest.raises(InputError) as excinfo:
        read_plots(write_csv(tmp_path, []), sensors)
    assert_input_error(excinfo, "plots.csv", "no plots")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InputError) as excinfo:
        read_plots(tmp_path / "empty.csv", sensors)
    assert_input_error(excinfo, "empty.csv", "empty")


def test_bad_files(tmp_path: Path, sensors: SensorSet) -> None:
    with pytest.raises(InputError) as excinfo:
        read_plots(tmp_path / "missing.csv", sensors)
    assert_input_error(excinfo, "missing.csv", "no such file")
    (tmp_path / "plots.txt").write_text(HEADER + "\n")
    with pytest.raises(InputError) as excinfo:
        read_plots(tmp_path / "plots.txt", sensors)
    assert_input_error(excinfo, "plots.txt", "'.txt'", ".csv")
    (tmp_path / "bad.parquet").write_bytes(b"not parquet at all")
    with pytest.raises(InputError) as excinfo:
        read_plots(tmp_path / "bad.parquet", sensors)
    assert_input_error(excinfo, "bad.parquet", "Parquet")
    (tmp_path / "ragged.csv").write_text("time,sensor,range,azimuth\n1,R1,2,3\n1,R1,2,3,4,5\n")
    with pytest.raises(InputError) as excinfo:
        read_plots(tmp_path / "ragged.csv", sensors)
    assert_input_error(excinfo, "ragged.csv", "line 3")


def test_plot_id(tmp_path: Path, sensors: SensorSet) -> None:
    header = "plot_id,time,sensor,range,azimuth,elevation"
    p = write_csv(tmp_path, ["17,1,R1,1000,1,1", "4,0,R2,1000,1,1", "9,2,R9,1000,1,1"], header)
    t = read_plots(p, sensors, skip_invalid=True)
    np.testing.assert_array_equal(t.plot_id, [17, 4])
    p = write_csv(tmp_path, ["17,1,R1,1000,1,1", "4,0,R2,1000,1,1", "17,2,R1,1000,1,1"], header)
    with pytest.raises(InputError) as excinfo:
        read_plots(p, sensors, skip_invalid=True)
    assert_input_error(excinfo, "plots.csv: line 4: duplicate plot_id 17", "first at line 2")
    p = write_csv(tmp_path, ["17,1,R1,1000,1,1", ",0,R2,1000,1,1"], header)
    with pytest.raises(InputError) as excinfo:
        read_plots(p, sensors)
    assert_input_error(excinfo, "plots.csv: line 3: plot_id is empty")


def _frame() -> pd.DataFrame:
    rng = np.random.default_rng(1)
    n = 50
    return pd.DataFrame(
        {
            "time": rng.uniform(0, 100, n),
            "sensor": rng.choice(["R1", "R2", "1"], n),
            "range": rng.uniform(1e3, 2e5, n),
            "azimuth": rng.uniform(-360, 720, n),
            "elevation": rng.uniform(-5, 60, n),
            "plot_id": np.arange(n) * 3 + 1,
            "truth_id": rng.integers(0, 5, n),
            "truth_x": rng.normal(size=n),
            "mode_s": rng.choice(["a1b2c3", "ffee00"], n),
        }
    )


@pytest.mark.filterwarnings("ignore:.*is 2-D in the sensors file:UserWarning")
@pytest.mark.parametrize("name", ["plots.csv", "plots.parquet", "plots.pq"])
def test_round_trip_with_extra_columns(tmp_path: Path, sensors: SensorSet, name: str) -> None:
    df = _frame()
    write_plots(df, tmp_path / name)
    t = read_plots(tmp_path / name, sensors)
    assert list(t.frame.columns) == list(df.columns)
    pd.testing.assert_frame_equal(
        t.frame.astype({"sensor": object, "mode_s": object}),
        df.astype({"sensor": object, "mode_s": object}),
        check_exact=True,
    )
    np.testing.assert_array_equal(t.arrays.time, df["time"].to_numpy())
    np.testing.assert_array_equal(t.plot_id, df["plot_id"].to_numpy())
    np.testing.assert_allclose(
        np.degrees(t.arrays.z[:, 1]), np.mod(df["azimuth"].to_numpy(), 360.0), atol=1e-9
    )
    two_d = df["sensor"].to_numpy() == "1"
    assert np.isnan(t.arrays.z[two_d, 2]).all() and np.isfinite(t.arrays.z[~two_d, 2]).all()


def test_parquet_integer_sensor_ids(tmp_path: Path, sensors: SensorSet) -> None:
    df = pd.DataFrame(
        {"time": [0.0, 1.0], "sensor": [1, 1], "range": [1e3, 2e3], "azimuth": [10.0, 20.0]}
    )
    df.to_parquet(tmp_path / "plots.parquet")
    t = read_plots(tmp_path / "plots.parquet", sensors)
    np.testing.assert_array_equal(t.arrays.sensor, [2, 2])
    np.testing.assert_array_equal(t.arrays.row, [2, 3])
    df.loc[1, "range"] = -1.0
    df.to_parquet(tmp_path / "plots.parquet")
    with pytest.raises(InputError) as excinfo:
        read_plots(tmp_path / "plots.parquet", sensors)
    assert_input_error(excinfo, "plots.parquet: line 3: range must be > 0 (got -1.0)")


def test_column_labels(tmp_path: Path, sensors: SensorSet) -> None:
    header = "time,sensor,range,azimuth,elevation,track,truth_id"
    rows = ["0,R1,1e3,1,1,A7,1", "1,R2,1e3,1,1,B2,2", "2,R9,1e3,1,1,,3", "3,R1,1e3,1,1,A7,1"]
    t = read_plots(write_csv(tmp_path, rows, header), sensors, skip_invalid=True)
    codes = column_labels(t, "track")
    np.testing.assert_array_equal(codes, [0, 1, 0])
    assert codes.dtype == np.int64
    with pytest.raises(InputError) as excinfo:
        column_labels(t, "mode_s")
    assert_input_error(excinfo, "plots.csv", "'mode_s'")
    with pytest.raises(InputError) as excinfo:
        column_labels(t, "truth_id")
    assert_input_error(excinfo, "plots.csv", "'truth_id'", "evaluation only")
    np.testing.assert_array_equal(column_labels(t, "truth_id", allow_truth=True), [0, 1, 0])

    rows[2] = "2,R1,1e3,1,1,,3"
    p = write_csv(tmp_path, rows, header)
    t = read_plots(p, sensors)
    with pytest.raises(InputError) as excinfo:
        column_labels(t, "track")
    assert_input_error(excinfo, "plots.csv: line 4: track is empty")
    # as a required field of read_plots, an empty label is an ordinary invalid row
    with pytest.raises(InputError) as excinfo:
        read_plots(p, sensors, label_column="track")
    assert_input_error(excinfo, "plots.csv: line 4: track is empty")
    t = read_plots(p, sensors, skip_invalid=True, label_column="track")
    assert t.rejected == [{"row": 4, "reason": "track is empty"}]
    np.testing.assert_array_equal(t.labels, [0, 1, 0])
    with pytest.raises(InputError) as excinfo:
        read_plots(p, sensors, label_column="nope")
    assert_input_error(excinfo, "plots.csv", "'nope'")


def test_write_plots_unknown_extension(tmp_path: Path) -> None:
    with pytest.raises(InputError) as excinfo:
        write_plots(_frame(), tmp_path / "out.xlsx")
    assert_input_error(excinfo, "out.xlsx", "'.xlsx'")


@pytest.mark.filterwarnings("ignore:.*is 2-D in the sensors file:UserWarning")
def test_a_large_table_rejects_exactly_its_bad_rows(tmp_path: Path, sensors: SensorSet) -> None:
    rng = np.random.default_rng(0)
    n = 200_000
    df = pd.DataFrame(
        {
            "time": rng.uniform(0, 1e3, n),
            "sensor": rng.choice(["R1", "R2", "1"], n),
            "range": rng.uniform(1e3, 2e5, n),
            "azimuth": rng.uniform(0, 360, n),
            "elevation": rng.uniform(0, 10, n),
        }
    )
    df.loc[::1000, "range"] = -1.0
    write_plots(df, tmp_path / "big.parquet")
    t = read_plots(tmp_path / "big.parquet", sensors, skip_invalid=True)
    assert len(t.rejected) == 200 and len(t) == n - 200
