"""ADS-B sources in the sensors file and ADS-B rows in the plots table (CONTRACT.md section 6)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mudeca.scenarios.cli import main
from mudeca.scenarios.io import read_plots, read_sensors, sensors_from_dict, write_sensors
from mudeca.scenarios.io.errors import InputError

RADAR = {"id": "R1", "site": {"lat": 47.0, "lon": 8.0, "alt": 500.0},
         "sigma": {"range": 20.0, "azimuth": 0.1, "elevation": 0.1}, "reference": True}
ADSB = {"id": "ADSB", "kind": "adsb", "sigma": {"horizontal": 30.0, "vertical": 12.0},
        "period": 1.0, "sac": 3, "sic": 200}


def doc(**adsb) -> dict:
    return {"sensor": [RADAR, {**ADSB, **adsb}]}


def test_adsb_entry_parses_and_round_trips(tmp_path: Path):
    s = sensors_from_dict(doc(), "s.toml")
    a = s["ADSB"]
    assert a.is_adsb and not s["R1"].is_adsb and a.kind == "adsb"
    assert a.adsb_sigma == (30.0, 12.0) and a.period == 1.0
    assert a.extra == {"sac": 3, "sic": 200}
    np.testing.assert_array_equal(s.is_adsb, [False, True])
    write_sensors(s, tmp_path / "s.toml")
    back = read_sensors(tmp_path / "s.toml")
    assert back["ADSB"].adsb_sigma == (30.0, 12.0) and back["ADSB"].extra == a.extra
    assert 'kind = "adsb"' in (tmp_path / "s.toml").read_text()
    ref = sensors_from_dict({"sensor": [{**RADAR, "reference": False},
                                        {**ADSB, "reference": True}]}, "s.toml")
    assert ref.reference.id == "ADSB"


@pytest.mark.parametrize("extra, key", [
    ({"position": [0, 0, 0]}, "key 'position' is for radars"),
    ({"site": {"lat": 1, "lon": 2}}, "key 'site' is for radars"),
    ({"orientation": [0, 0, 0]}, "key 'orientation' is for radars"),
    ({"measures": ["range"]}, "key 'measures' is for radars"),
    ({"sigmma": 1}, "unknown key 'sigmma'"),
    ({"sigma": {"horizontal": 30.0}}, "sigma needs 'vertical'"),
    ({"sigma": {"range": 30.0, "horizontal": 1, "vertical": 1}}, "unknown key 'sigma.range'"),
    ({"sigma": {"horizontal": 0.0, "vertical": 1}}, "sigma.horizontal must be"),
    ({"kind": "lidar"}, "kind must be"),
    ({"reference": "yes"}, "reference must be true or false"),
    ({"sac": 3, "sic": 300}, "sic must be a whole number"),
])
def test_adsb_entry_errors_name_the_key(extra, key):
    with pytest.raises(InputError) as exc:
        sensors_from_dict(doc(**extra), "s.toml")
    msg = str(exc.value)
    assert key in msg and "sensor[1] 'ADSB'" in msg and "\n" not in msg


def test_adsb_needs_a_geodetic_frame():
    radar = {k: v for k, v in RADAR.items() if k != "site"} | {"position": [0, 0, 0]}
    with pytest.raises(InputError, match=r"sensor\[1\]: an ADS-B source reports WGS-84"):
        sensors_from_dict({"sensor": [radar, ADSB]}, "s.toml")


HEADER = "time,sensor,range,azimuth,elevation,lat,lon,alt,nacp,address"
ROWS = [
    "0.0,R1,10000,45,1.5,,,,,4b1a2c",
    "0.5,ADSB,,,,47.05,8.07,3000.0,9,4b1a2c",
    "1.0,ADSB,,,,47.10,8.10,3100.5,,4B1A2D",
    "1.5,R1,12000,46,1.4,,,,,",
]


@pytest.fixture
def sensors():
    return sensors_from_dict(doc(), "s.toml")


def write(tmp_path: Path, rows: list[str], header: str = HEADER) -> Path:
    p = tmp_path / "plots.csv"
    p.write_text("\n".join([header, *rows]) + "\n")
    return p


def test_adsb_rows_are_read_into_the_arrays(tmp_path, sensors):
    t = read_plots(write(tmp_path, ROWS), sensors)
    a = t.arrays
    assert t.valid.all() and a.has_adsb
    np.testing.assert_array_equal(a.sensor, [0, 1, 1, 0])
    np.testing.assert_allclose(a.lat, [np.nan, 47.05, 47.10, np.nan])
    np.testing.assert_allclose(a.alt, [np.nan, 3000.0, 3100.5, np.nan])
    np.testing.assert_allclose(a.nacp, [np.nan, 9.0, np.nan, np.nan])
    np.testing.assert_array_equal(a.address, [0x4B1A2C, 0x4B1A2C, 0x4B1A2D, -1])
    assert np.all(np.isnan(a.z[1:3])) and np.all(np.isfinite(a.z[[0, 3]]))
    assert list(t.frame["address"][:3]) == ["4b1a2c", "4b1a2c", "4B1A2D"]  # text, kept
    assert t.arrays.take(np.array([1])).lat[0] == 47.05


def test_radar_only_table_has_no_adsb_arrays(tmp_path, sensors):
    t = read_plots(write(tmp_path, [ROWS[0], ROWS[3]]), sensors)
    assert not t.arrays.has_adsb and t.arrays.nacp is None


@pytest.mark.parametrize("row, reason", [
    ("0.5,ADSB,,,,,8.07,3000.0,9,4b1a2c", "lat is empty"),
    ("0.5,ADSB,,,,95.0,8.07,3000.0,9,4b1a2c", "lat must be in [-90, 90] (got 95.0)"),
    ("0.5,ADSB,,,,47.0,-181,3000.0,9,4b1a2c", "lon must be in [-180, 180] (got -181.0)"),
    ("0.5,ADSB,,,,47.0,8.0,abc,9,4b1a2c", "alt is not a number ('abc')"),
    ("0.5,ADSB,,,,47.0,8.0,3000,12,4b1a2c", "nacp must be a whole number in [0, 11] (got 12"),
    ("0.5,ADSB,,,,47.0,8.0,3000,7.5,4b1a2c", "nacp must be a whole number in [0, 11]"),
    ("0.5,ADSB,,,,47.0,8.0,3000,8,4b1a2", "address must be six hex digits (got '4b1a2')"),
    ("0.5,ADSB,,,,47.0,8.0,3000,8,4e5zzz", "address must be six hex digits"),
])
def test_bad_adsb_rows_name_the_row(tmp_path, sensors, row, reason):
    p = write(tmp_path, [ROWS[0], row, ROWS[3]])
    with pytest.raises(InputError) as exc:
        read_plots(p, sensors)
    assert f"plots.csv: line 3: {reason}" in str(exc.value)
    t = read_plots(p, sensors, skip_invalid=True)
    assert [r["row"] for r in t.rejected] == [3] and reason in t.rejected[0]["reason"]
    assert len(t.arrays) == 2 and not t.arrays.has_adsb


def test_radar_rows_keep_their_rules(tmp_path, sensors):
    # a radar row's lat/nacp are not read; its range still is
    p = write(tmp_path, ["0.0,R1,10000,45,1.5,999,,,77,123", ROWS[1]])
    t = read_plots(p, sensors)
    assert t.valid.all() and np.isnan(t.arrays.lat[0]) and t.arrays.address[0] == -1
    with pytest.raises(InputError, match="line 2: range is empty"):
        read_plots(write(tmp_path, ["0.0,R1,,45,1.5,,,,,", ROWS[1]]), sensors)


def test_missing_position_column_is_a_file_error(tmp_path, sensors):
    p = write(tmp_path, ["0.5,ADSB,,,,47.0,8.0,9"],
              "time,sensor,range,azimuth,elevation,lat,lon,nacp")
    with pytest.raises(InputError, match="missing column 'alt' .*'ADSB'"):
        read_plots(p, sensors)


def test_parquet_adsb_rows(tmp_path, sensors):
    df = pd.DataFrame({"time": [0.0, 1.0], "sensor": ["R1", "ADSB"], "range": [1e4, np.nan],
                       "azimuth": [10.0, np.nan], "elevation": [1.0, np.nan],
                       "lat": [np.nan, 47.1], "lon": [np.nan, 8.1], "alt": [np.nan, 2e3],
                       "nacp": pd.array([None, 10], dtype="Int64"),
                       "address": [None, "abcdef"]})
    df.to_parquet(tmp_path / "p.parquet")
    t = read_plots(tmp_path / "p.parquet", sensors)
    assert t.arrays.nacp[1] == 10 and t.arrays.address[1] == 0xABCDEF


def test_cli_bad_adsb_entry_exits_2(tmp_path, capsys):
    (tmp_path / "s.toml").write_text(
        '[frame]\norigin = {lat = 47.0, lon = 8.0}\n'
        '[[sensor]]\nid = "R1"\nposition = [0.0, 0.0, 0.0]\nreference = true\n'
        'sigma = {range = 20.0, azimuth = 0.1, elevation = 0.1}\n'
        '[[sensor]]\nid = "A"\nkind = "adsb"\nposition = [0.0, 0.0, 0.0]\n'
        'sigma = {horizontal = 30.0, vertical = 10.0}\n')
    write(tmp_path, ROWS)
    rc = main(["estimate", str(tmp_path / "plots.csv"), "--sensors", str(tmp_path / "s.toml"),
               "--out", str(tmp_path / "r.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "key 'position' is for radars" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
