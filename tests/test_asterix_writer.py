"""Writing plots tables as ASTERIX: which category, items and blocks each row becomes.

Truth used here: hand-made rows with known values, read back through the
reader (whose decoding ``test_asterix_codec`` checks against bytes written
from the specification), and the items' resolutions.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from mudeca.scenarios.io import sensors_from_dict
from mudeca.scenarios.io.asterix import assign_sources, encode_plots, read_recording
from mudeca.scenarios.io.asterix.blocks import iter_blocks, parse_records
from mudeca.scenarios.io.asterix.specs import FT, RESOLUTION
from mudeca.scenarios.io.errors import InputError

DOC = {"sensor": [
    {"id": "P", "position": [0.0, 0.0, 20.0], "sigma": {"range": 30.0, "azimuth": 0.1},
     "measures": ["range", "azimuth"], "reference": True},
    {"id": "V", "position": [5e3, 0.0, 40.0],
     "sigma": {"range": 30.0, "azimuth": 0.1, "elevation": 0.1}, "sac": 0, "sic": 1},
    {"id": "A", "position": [0.0, 0.0, 0.0], "sigma": {"range": 30.0, "azimuth": 0.1},
     "measures": ["range", "azimuth"]},
]}


def _sensors():
    return assign_sources(sensors_from_dict(DOC, "s.toml"))


def test_default_sources_skip_pairs_already_taken() -> None:
    got = [(s.extra["sac"], s.extra["sic"]) for s in _sensors()]
    assert got == [(0, 2), (0, 1), (0, 3)]


def test_rows_become_cat048_cat021_and_north_markers_in_time_order() -> None:
    plots = pd.DataFrame({
        "time": [10.0, 10.0, 11.0, 12.5],
        "sensor": ["P", "V", "A", "P"],
        "range": [1e4, 2e4, np.nan, 3e4],
        "azimuth": [10.0, 20.0, np.nan, 30.0],
        "elevation": [np.nan, 3.0, np.nan, np.nan],
        "altitude": [3000.0, np.nan, np.nan, np.nan],
        "address": ["4ca2b1", None, "abcdef", None],
        "mode3a": ["1234", None, None, "7000"],
        "plot_type": [None, "ssr+psr", None, None],
        "lat": [np.nan, np.nan, 51.25, np.nan],
        "lon": [np.nan, np.nan, -0.75, np.nan],
        "alt": [np.nan, np.nan, 10000.0, np.nan],
        "nacp": [None, None, 9, None],
    })
    raw = encode_plots(plots, _sensors(), {"P": ([10.0, 14.0], 4.0)})
    order = [b.category for b in iter_blocks(raw)]
    assert order == [34, 48, 48, 21, 48, 34]  # marker first at t = 10, one source per block
    rec = read_recording(raw, "w.ast")
    p = rec.tables[48]
    assert p["typ"].tolist() == [5, 3, 1]  # address -> Mode S roll-call; given; none -> PSR
    assert p["mode3a"].fillna("-").tolist() == ["1234", "-", "7000"]
    assert p["address"].tolist()[0] == 0x4CA2B1
    assert abs(p["flight_level"].iloc[0] * 100 * FT - 3000.0) <= RESOLUTION["flight_level_m"] / 2
    a = rec.tables[21].iloc[0]
    assert (a["sac"], a["sic"], a["address"], a["nacp"]) == (0, 3, 0xABCDEF, 9)
    assert abs(a["lat"] - 51.25) <= RESOLUTION["latlon_hr_deg"] and a["time_of_day"] == 11.0
    assert abs(a["geometric_height_ft"] * FT - 10000.0) <= RESOLUTION["geometric_height_m"] / 2
    m = rec.tables[34]
    assert m["time_of_day"].tolist() == [10.0, 14.0] and m["rotation_period"].tolist() == [4.0,
                                                                                            4.0]


def test_blocks_hold_at_most_64_records() -> None:
    n = 150
    plots = pd.DataFrame({"time": np.arange(n) * 0.1, "sensor": ["P"] * n,
                          "range": np.full(n, 1e4), "azimuth": np.linspace(0, 359, n)})
    raw = encode_plots(plots, _sensors())
    sizes = [len(parse_records(b)) for b in iter_blocks(raw)]
    assert sizes == [64, 64, 22]


@pytest.mark.parametrize("row, words", [
    ({"range": 500e3}, "row 0: I048/040 rho 269.978 NM is outside the item's range"),
    ({"sensor": "X"}, "row 0: unknown sensor 'X'"),
    ({"sensor": "V", "elevation": np.nan}, "needs an elevation"),
    ({"address": "zz"}, "address must be hexadecimal"),
    ({"plot_type": "radar"}, "unknown plot_type 'radar'"),
])
def test_values_that_asterix_cannot_carry_name_the_row(row, words) -> None:
    base = {"time": 1.0, "sensor": "P", "range": 1e4, "azimuth": 1.0, "elevation": 1.0}
    with pytest.raises(InputError, match="plots: ") as err:
        encode_plots(pd.DataFrame([{**base, **row}]), _sensors())
    assert words in str(err.value)
