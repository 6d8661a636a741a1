"""Property tests of the readers: whatever the bytes, a result or one clear line.

The plots reader (CSV bytes, and small mutated valid tables as CSV and
Parquet) and the sensors TOML reader must return their result or raise
:class:`InputError` with a one-line message -- never another exception,
never a numpy warning.
"""

from __future__ import annotations

import math
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mudeca.scenarios.io import InputError, read_plots, read_sensors
from mudeca.scenarios.io.errors import InputWarning
from mudeca.tracker.sensors import SensorSet, make_sensor

SENSORS = SensorSet(
    (
        make_sensor("R1", position=(0, 0, 0), sigma={"range": 10.0, "azimuth": 0.1,
                                                     "elevation": 0.1}, reference=True),
        make_sensor("R2", position=(1e4, 0, 0), sigma={"range": 10.0, "azimuth": 0.1,
                                                       "elevation": 0.1}),
        make_sensor("S", position=(0, 1e4, 0), sigma={"range": 10.0, "azimuth": 0.1},
                    measures=("range", "azimuth")),
    )
)
BASE = pd.DataFrame({
    "time": [0.0, 0.5, 1.0, 1.5, 2.0],
    "sensor": ["R1", "R2", "S", "R1", "R2"],
    "range": [1e4, 2e4, 3e4, 1.1e4, 2.1e4],
    "azimuth": [10.0, 20.0, 30.0, 11.0, 21.0],
    "elevation": [1.0, 2.0, np.nan, 1.1, 2.1],
    "altitude": [np.nan, np.nan, 5000.0, np.nan, np.nan],
    "plot_id": [1, 2, 3, 4, 5],
    "address": ["4e5000", "a1b2c3", "000123", "4e5000", "a1b2c3"],
})
CSV_BYTES = BASE.to_csv(index=False).encode()
SETTINGS = settings(max_examples=120, deadline=2000, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])

_DIR = Path(tempfile.mkdtemp(prefix="mudeca-prop-"))


def _read_or_input_error(path: Path, **kw) -> None:
    """``read_plots`` gives a table or a one-line InputError, and no warning but InputWarning."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            t = read_plots(path, SENSORS, **kw)
        except InputError as err:
            msg = str(err)
            assert msg and "\n" not in msg and path.name in msg, msg
        else:
            assert len(t) == int(t.valid.sum()) > 0
            assert np.isfinite(t.arrays.time).all() and (t.arrays.z[:, 0] > 0).all()
            assert len(t.frame) == len(t.valid) == len(t.line)
            assert len(t.rejected) == int((~t.valid).sum())  # nothing silently dropped
    others = [w for w in caught if not issubclass(w.category, InputWarning)]
    assert not others, [f"{w.category.__name__}: {w.message}" for w in others]


def _mutate_bytes(data: bytes, edits: list[tuple[int, bytes]]) -> bytes:
    out = bytearray(data)
    for pos, chunk in edits:
        pos = pos % (len(out) + 1)
        out[pos:pos + len(chunk) // 2] = chunk  # replace a few bytes, or insert
    return bytes(out)


@SETTINGS
@given(st.binary(max_size=300), st.booleans())
def test_any_bytes_give_a_table_or_one_line(data, skip):
    p = _DIR / "plots.csv"
    p.write_bytes(data)
    _read_or_input_error(p, skip_invalid=skip)


@SETTINGS
@given(st.lists(st.tuples(st.integers(0, 10_000), st.binary(min_size=1, max_size=8)),
                min_size=1, max_size=4), st.booleans(), st.sampled_from([None, "address"]))
def test_mutated_csv_bytes_give_a_table_or_one_line(edits, skip, label):
    p = _DIR / "mutated.csv"
    p.write_bytes(_mutate_bytes(CSV_BYTES, edits))
    _read_or_input_error(p, skip_invalid=skip, label_column=label)


CELL_VALUES = st.one_of(
    st.none(),
    st.sampled_from(["", "nan", "NaN", "NA", "inf", "-inf", "1e300", "4e5000", "R1", "S", "x",
                     " ", "0", "-1", "95", "1.7e9", "null", "0x10", "1,5", "\"", "é"]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**63), 2**63 - 1),
    st.booleans(),
)
MUTATION = st.one_of(
    st.tuples(st.just("cell"), st.integers(0, 4), st.sampled_from(list(BASE.columns)),
              CELL_VALUES),
    st.tuples(st.just("drop"), st.sampled_from(list(BASE.columns))),
    st.tuples(st.just("dup"), st.integers(0, 4)),
    st.tuples(st.just("rename"), st.sampled_from(list(BASE.columns)),
              st.sampled_from(["Time", "time ", "sensor", "", "truth_id"])),
)


def _mutated_table(mutations) -> pd.DataFrame:
    df = BASE.astype(object).copy()
    for m in mutations:
        if m[0] == "cell" and m[2] in df.columns:
            df.loc[min(m[1], len(df) - 1), m[2]] = m[3]
        elif m[0] == "drop" and m[1] in df.columns:
            df = df.drop(columns=m[1])
        elif m[0] == "dup":
            df = pd.concat([df, df.iloc[[min(m[1], len(df) - 1)]]], ignore_index=True)
        elif m[0] == "rename" and m[1] in df.columns:
            df = df.rename(columns={m[1]: m[2]})
    return df


@SETTINGS
@given(st.lists(MUTATION, min_size=1, max_size=4), st.booleans(),
       st.sampled_from([None, "address"]))
def test_mutated_tables_give_a_table_or_one_line(mutations, skip, label):
    df = _mutated_table(mutations)
    p = _DIR / "table.csv"
    df.to_csv(p, index=False)
    _read_or_input_error(p, skip_invalid=skip, label_column=label)
    q = _DIR / "table.parquet"
    if df.columns.duplicated().any():
        return  # pandas cannot write duplicate column names to Parquet
    # typed columns where pandas can infer them, else text (Parquet needs one type a column)
    typed = df.infer_objects()
    for c in typed.columns:
        if typed[c].dtype == object:
            typed[c] = typed[c].map(lambda v: v if v is None else str(v))
    typed.to_parquet(q, index=False)
    _read_or_input_error(q, skip_invalid=skip, label_column=label)


# ----------------------------------------------------------------------------- sensors TOML


def _result_or_one_line(read, path: Path, allowed_warning: type | None = None):
    """``read(path)``, or None after a one-line InputError naming the file; no warning
    but ``allowed_warning``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            out = read(path)
        except InputError as err:
            msg = str(err)
            assert msg and "\n" not in msg and path.name in msg, msg
            out = None
    others = [w for w in caught
              if allowed_warning is None or not issubclass(w.category, allowed_warning)]
    assert not others, [f"{w.category.__name__}: {w.message}" for w in others]
    return out


def _read_sensors_or_input_error(path: Path) -> None:
    s = _result_or_one_line(read_sensors, path)
    if s is not None:
        assert len(s) >= 1 and sum(x.reference for x in s) == 1
        for x in s:
            assert np.isfinite(x.position).all() and np.isfinite(x.sigma).all()


BASE_DOC = {
    "frame": {"origin": {"lat": 52.0, "lon": -1.0, "alt": 10.0}},
    "sensor": [
        {"id": "R1", "position": [0.0, 0.0, 25.0], "orientation": [0.0, 1.0, -1.0],
         "sigma": {"range": 15.0, "azimuth": 0.15, "elevation": 0.15}, "reference": True,
         "period": 4.0},
        {"id": "R2", "site": {"lat": 52.1, "lon": -1.1, "alt": 30.0},
         "sigma": {"range": 10.0, "azimuth": 0.1}, "measures": ["range", "azimuth"]},
    ],
}
TOML_VALUES = st.recursive(
    st.one_of(st.booleans(), st.integers(-(2**63), 2**63 - 1), st.floats(), st.text(max_size=5)),
    lambda inner: st.one_of(st.lists(inner, max_size=3),
                            st.dictionaries(st.text(max_size=5), inner, max_size=3)),
    max_leaves=6,
)
KEYS = ["id", "position", "site", "orientation", "sigma", "measures", "reference", "period",
        "sigmma", "lat", "alt", "range", "azimuth", "elevation"]


def _set_somewhere(doc, path: list[int | str], value) -> None:
    """Set ``value`` at a point of ``doc`` chosen by ``path`` (indices wrap around)."""
    obj = doc
    for step in path[:-1]:
        if isinstance(obj, dict) and obj:
            keys = list(obj)
            nxt = obj[keys[step % len(keys)] if isinstance(step, int) else step] \
                if (isinstance(step, int) or step in obj) else None
        elif isinstance(obj, list) and obj:
            nxt = obj[(step if isinstance(step, int) else 0) % len(obj)]
        else:
            nxt = None
        if not isinstance(nxt, dict | list):
            break
        obj = nxt
    last = path[-1]
    if isinstance(obj, dict):
        obj[last if isinstance(last, str) else KEYS[last % len(KEYS)]] = value
    elif isinstance(obj, list) and obj:
        obj[(last if isinstance(last, int) else 0) % len(obj)] = value


@SETTINGS
@given(st.binary(max_size=300))
def test_any_bytes_give_sensors_or_one_line(data):
    p = _DIR / "sensors.toml"
    p.write_bytes(data)
    _read_sensors_or_input_error(p)


@SETTINGS
@given(st.lists(st.tuples(st.lists(st.one_of(st.integers(0, 20), st.sampled_from(KEYS)),
                                   min_size=1, max_size=4), TOML_VALUES),
                min_size=1, max_size=3))
def test_mutated_sensors_files_give_sensors_or_one_line(edits):
    import copy

    doc = copy.deepcopy(BASE_DOC)
    for path, value in edits:
        _set_somewhere(doc, path, value)
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return  # not representable in TOML
    p = _DIR / "mutated.toml"
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    _read_sensors_or_input_error(p)


def test_the_base_inputs_are_valid():
    """The seeds of the mutations above are themselves valid (so mutations mean something)."""
    p = _DIR / "base.csv"
    p.write_bytes(CSV_BYTES)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t = read_plots(p, SENSORS, label_column="address")
    assert len(t) == 5 and t.labels.tolist() == [0, 1, 2, 0, 1]
    q = _DIR / "base.toml"
    q.write_text(tomli_w.dumps(BASE_DOC))
    s = read_sensors(q)
    assert s.ids == ("R1", "R2") and math.isclose(s[0].period, 4.0)


SCENARIO_KEYS = ["scenario", "duration", "t0", "seed", "sensor", "period", "phase", "rotating",
                 "clutter", "clutter_elevation", "pd", "max_range", "min_range", "bias",
                 "target", "targets", "count", "radius", "legs", "turn_rate", "velocity",
                 "start", "speed", "heading", "altitude", "cross_time", "frame", "origin"]


def _scenario_doc() -> dict:
    import tomllib

    return tomllib.loads((Path(__file__).parent / "scenarios" / "rotating.toml").read_text())


def _load_scenario_or_input_error(p: Path) -> None:
    from mudeca.scenarios.simulation.scenario import load_scenario_file

    _result_or_one_line(load_scenario_file, p, InputWarning)


@SETTINGS
@given(st.binary(max_size=300))
def test_any_bytes_give_a_scenario_or_one_line(data):
    p = _DIR / "scenario.toml"
    p.write_bytes(data)
    _load_scenario_or_input_error(p)


@SETTINGS
@given(st.lists(st.tuples(st.lists(st.one_of(st.integers(0, 20),
                                             st.sampled_from(SCENARIO_KEYS)),
                                   min_size=1, max_size=4), TOML_VALUES),
                min_size=1, max_size=3))
def test_mutated_scenario_files_give_a_scenario_or_one_line(edits):
    import copy

    doc = copy.deepcopy(_scenario_doc())
    for path, value in edits:
        _set_somewhere(doc, path, value)
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return  # not representable in TOML
    p = _DIR / "mutated_scenario.toml"
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    _load_scenario_or_input_error(p)


# --------------------------------------------------------------------------- ASTERIX


AST_SENSORS_DOC = {"sensor": [
    {"id": "P", "position": [0.0, 0.0, 20.0], "sigma": {"range": 30.0, "azimuth": 0.1},
     "measures": ["range", "azimuth"], "reference": True, "sac": 1, "sic": 2, "period": 4.0},
    {"id": "V", "position": [5e3, 0.0, 40.0],
     "sigma": {"range": 30.0, "azimuth": 0.1, "elevation": 0.1}, "sac": 1, "sic": 3},
]}


def _asterix_bytes() -> bytes:
    """A small valid recording: both radars, an unknown source, markers, ADS-B, CAT062."""
    from mudeca.scenarios.io.asterix.cat021 import Cat021Report, encode_cat021
    from mudeca.scenarios.io.asterix.cat034 import Cat034Message, encode_cat034
    from mudeca.scenarios.io.asterix.cat048 import Cat048Report, encode_cat048
    from mudeca.scenarios.io.asterix.specs import spec

    def block(cat, recs):
        return spec(cat).create(recs).unparse().to_bytes()

    plots = [encode_cat048(Cat048Report(1, sic, 86398.0 + k, 10.0 + k, 30.0 * k, 5, 100.0,
                                        8000.0 if sic == 3 else None, 0x4CA000 + k, "1234"))
             for k in range(4) for sic in (2, 3, 9)]
    marks = [encode_cat034(Cat034Message(1, 2, 1, 86396.0 + 4.0 * k, 4.0)) for k in range(2)]
    adsb = [encode_cat021(Cat021Report(4, 4, 86399.5, 51.0, 0.5, 30000.0, 0x4CA001, 9))]
    return (block(34, marks[:1]) + block(48, plots[:6]) + bytes.fromhex("3e0003")
            + block(34, marks[1:]) + block(48, plots[6:]) + block(21, adsb))


AST_BYTES = _asterix_bytes()


def _convert_or_one_line(raw: bytes, skip: bool) -> None:
    """``mudeca convert``: exit 0 with a readable plots table, or exit 2 with one line."""
    import contextlib
    import io

    from mudeca.scenarios.cli import main

    rec, sensors, out = _DIR / "rec.ast", _DIR / "ast_sensors.toml", _DIR / "rec.csv"
    rec.write_bytes(raw)
    sensors.write_text(tomli_w.dumps(AST_SENSORS_DOC))
    out.unlink(missing_ok=True)
    err, std = io.StringIO(), io.StringIO()
    with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stderr(err), \
            contextlib.redirect_stdout(std):
        warnings.simplefilter("always")
        code = main(["convert", str(rec), "--sensors", str(sensors), "--date", "2024-01-01",
                     "--out", str(out)] + (["--skip-invalid"] if skip else []))
    stray = [w for w in caught if not issubclass(w.category, InputWarning)]
    assert not stray, [str(w.message) for w in stray]
    text = err.getvalue()
    assert "Traceback" not in text
    if code == 2:
        lines = text.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("mudeca convert: error: "), text
        assert not out.exists()
    else:
        assert code == 0, text
        assert all(ln.startswith("mudeca: warning: ") for ln in text.strip().splitlines()
                   if ln), text
        read_plots(out, read_sensors(sensors))


@SETTINGS
@given(st.binary(max_size=300), st.booleans())
def test_any_bytes_convert_or_give_one_line(data, skip):
    _convert_or_one_line(data, skip)


@SETTINGS
@given(st.lists(st.tuples(st.integers(0, 10_000), st.binary(min_size=1, max_size=8)),
                min_size=1, max_size=4), st.booleans(), st.integers(0, 10_000))
def test_mutated_asterix_bytes_convert_or_give_one_line(edits, skip, cut):
    data = _mutate_bytes(AST_BYTES, edits)
    _convert_or_one_line(data[:len(data) - cut % 8], skip)


def test_the_base_recording_converts():
    _convert_or_one_line(AST_BYTES, False)
    t = pd.read_csv(_DIR / "rec.csv", dtype={"address": str, "mode3a": str})
    assert t["sensor"].tolist() == ["P", "V"] * 4
    assert (t["time"] - 1704067200.0).tolist()[::2] == [86398.0, 86399.0, 86400.0, 86401.0]
