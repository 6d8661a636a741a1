"""From decoded ASTERIX records to the plots table: sources, skips, times, heights, periods.

Truth used here: records built item by item (through the codec tested in
``test_asterix_codec``) with known values; the 4/3-earth law of cosines
written out independently; Unix time of a UTC date from :mod:`datetime`.
"""

from __future__ import annotations

import datetime as dt
import math
import warnings

import numpy as np
import pytest

from mudeca.scenarios.io import read_sensors, sensors_from_dict, write_sensors
from mudeca.scenarios.io.asterix import read_recording, recording_to_plots, summary_lines
from mudeca.scenarios.io.asterix.cat021 import Cat021Report, encode_cat021
from mudeca.scenarios.io.asterix.cat034 import Cat034Message, encode_cat034
from mudeca.scenarios.io.asterix.cat048 import Cat048Report, encode_cat048
from mudeca.scenarios.io.asterix.specs import spec
from mudeca.scenarios.io.errors import InputError, InputWarning

DATE = dt.date(2024, 3, 5)
MIDNIGHT = dt.datetime(2024, 3, 5, tzinfo=dt.UTC).timestamp()
R43 = 4.0 / 3.0 * 6_371_000.0


def _sensors(period: float | None = None, **extra):
    doc = {"sensor": [
        {"id": "R2D", "position": [0.0, 0.0, 30.0], "sigma": {"range": 30.0, "azimuth": 0.1},
         "measures": ["range", "azimuth"], "reference": True, "sac": 1, "sic": 2,
         **({"period": period} if period else {})},
        {"id": "R3D", "position": [1e4, 0.0, 100.0],
         "sigma": {"range": 30.0, "azimuth": 0.1, "elevation": 0.1}, "sac": 1, "sic": 3},
    ]}
    doc["sensor"][1].update(extra)
    return sensors_from_dict(doc, "sensors.toml")


def _block(cat: int, *records) -> bytes:
    return spec(cat).create(list(records)).unparse().to_bytes()


def _plot(sic=2, tod=100.0, **kw):
    return encode_cat048(Cat048Report(**{"sac": 1, "sic": sic, "time_of_day": tod,
                                         "rho_nm": 20.0, "theta_deg": 45.0, **kw}))


def _convert(raw: bytes, sensors=None, **kw):
    rec = read_recording(raw, "rec.ast", **kw)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InputWarning)
        plots, summary = recording_to_plots(rec, sensors or _sensors(), DATE)
    return rec, plots, summary, [str(w.message) for w in caught]


def test_columns_units_and_text_of_a_2d_plot() -> None:
    raw = _block(48, _plot(typ=3, flight_level=350.0, address=0x4CA2B1, mode3a="0715"))
    _, plots, summary, _ = _convert(raw)
    row = plots.iloc[0]
    assert list(plots.columns) == ["time", "sensor", "range", "azimuth", "elevation",
                                   "altitude", "address", "mode3a", "plot_type", "plot_id"]
    assert row["time"] == MIDNIGHT + 100.0 and row["sensor"] == "R2D"
    assert row["range"] == 20.0 * 1852.0 and row["azimuth"] == 45.0
    assert math.isnan(row["elevation"])
    assert row["altitude"] == pytest.approx(350 * 100 * 0.3048)
    assert (row["address"], row["mode3a"], row["plot_type"]) == ("4ca2b1", "0715", "ssr+psr")
    assert row["plot_id"] == 0 and summary.plots == {"R2D": 1}


def test_3d_height_gives_the_4_3_earth_elevation() -> None:
    raw = _block(48, _plot(sic=3, rho_nm=40.0, height_ft=20000.0))
    _, plots, _, _ = _convert(raw)
    r, h, hs = 40.0 * 1852.0, 20000.0 * 0.3048, 100.0
    c = R43 + hs
    expected = math.degrees(math.asin(((R43 + h) ** 2 - c * c - r * r) / (2.0 * r * c)))
    assert plots["elevation"].iloc[0] == pytest.approx(expected, abs=1e-9)


def test_unknown_sources_other_categories_and_records_without_position_are_counted() -> None:
    raw = (_block(48, _plot(), _plot(sic=9), _plot(sic=9), _plot(rho_nm=None, theta_deg=None))
           + bytes.fromhex("3e0003") + bytes.fromhex("01000401")
           + _block(48, _plot(sic=3))  # 3-D radar without I110
           + _block(21, encode_cat021(Cat021Report(sac=5, sic=5, time_of_day=1.0, lat=1.0,
                                                   lon=2.0))))
    rec, plots, summary, _ = _convert(raw)
    assert len(plots) == 1 and plots["plot_id"].tolist() == [0]
    assert summary.unknown_sources == {(48, "1/9"): 2, (21, "5/5"): 1}
    assert summary.skipped == {"CAT048 without a measured position (I040)": 1,
                               "CAT048 of a 3-D radar without a 3-D height (I110)": 1}
    assert rec.other_categories == {1: 1, 62: 1}
    text = "\n".join(summary_lines(rec, summary, "out.csv"))
    assert "2 CAT048 records of data sources not in the sensors file (SAC/SIC 1/9: 2)" in text
    assert "1 CAT021 records of data sources not in the sensors file (SAC/SIC 5/5: 1)" in text
    assert "2 data blocks of other categories (CAT001: 1, CAT062: 1)" in text
    assert "1 CAT048 without a measured position (I040)" in text


def test_time_of_day_rolls_over_at_midnight_in_both_directions() -> None:
    tods = [86399.5, 86399.875, 0.125, 86399.9375, 0.5, 2.0]  # the 4th arrives late
    raw = _block(48, *[_plot(tod=t) for t in tods])
    _, plots, _, _ = _convert(raw)
    expected = np.array([86399.5, 86399.875, 86400.125, 86399.9375, 86400.5, 86402.0])
    np.testing.assert_array_equal(plots["time"].to_numpy() - MIDNIGHT, expected)


def test_north_markers_give_the_period_and_warn_when_it_disagrees() -> None:
    markers = [encode_cat034(Cat034Message(1, 2, 1, 10.0 + 4.0 * k, 4.0)) for k in range(5)]
    sector = encode_cat034(Cat034Message(1, 2, 2, 11.0))
    raw = _block(34, *markers, sector) + _block(48, _plot())
    _, _, summary, warned = _convert(raw, _sensors(period=4.0))
    assert summary.periods == {"R2D": (5, 4.0, 4.0)} and not warned
    assert summary.skipped == {"CAT034 other than a timed north marker (not used)": 1}
    _, _, _, warned = _convert(raw, _sensors(period=4.8))
    assert len(warned) == 1 and "4.000 s disagrees with the sensors file's period 4.8 s" in \
        warned[0]


def test_no_plot_of_a_known_source_is_an_error() -> None:
    with pytest.raises(InputError, match="no plots of the sensors.*1/9: 1"):
        _convert(_block(48, _plot(sic=9)))
    with pytest.raises(InputError, match="no plots"):
        _convert(b"")


def test_sensors_without_data_sources_cannot_convert() -> None:
    doc = {"sensor": [{"id": "A", "position": [0, 0, 0], "reference": True,
                       "sigma": {"range": 1.0, "azimuth": 0.1, "elevation": 0.1}}]}
    with pytest.raises(InputError, match="sensors.toml: no sensor names its ASTERIX data"):
        recording_to_plots(read_recording(_block(48, _plot()), "rec.ast"),
                           sensors_from_dict(doc, "sensors.toml"), DATE, "sensors.toml")


@pytest.mark.parametrize("keys, words", [
    ({"sac": 1}, "sac given without sic"),
    ({"sic": 1}, "sic given without sac"),
    ({"sac": 1, "sic": 256}, "sic must be a whole number in [0, 255]"),
    ({"sac": -1, "sic": 2}, "sac must be a whole number in [0, 255]"),
    ({"sac": True, "sic": 2}, "sac must be a whole number"),
    ({"sac": 1.0, "sic": 2}, "sac must be a whole number"),
    ({"sac": 1, "sic": 2}, "data source sac = 1, sic = 2 is also sensor[0]'s"),
])
def test_sensors_file_checks_sac_and_sic(keys, words) -> None:
    doc = {"sensor": [
        {"id": "A", "position": [0, 0, 0], "reference": True, "sac": 1, "sic": 2,
         "sigma": {"range": 1.0, "azimuth": 0.1, "elevation": 0.1}},
        {"id": "B", "position": [0, 0, 0], "sigma": {"range": 1.0, "azimuth": 0.1,
                                                     "elevation": 0.1}, **keys},
    ]}
    with pytest.raises(InputError) as err:
        sensors_from_dict(doc, "s.toml")
    assert words in str(err.value) and str(err.value).startswith("s.toml: sensor[")


def test_sensors_file_writes_sac_and_sic_back(tmp_path) -> None:
    s = _sensors()
    write_sensors(s, tmp_path / "s.toml")
    back = read_sensors(tmp_path / "s.toml")
    assert [(x.extra["sac"], x.extra["sic"]) for x in back] == [(1, 2), (1, 3)]
