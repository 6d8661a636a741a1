"""Sensors TOML (CONTRACT.md section 3): validation, defaults and round trip."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w

from mudeca.scenarios.io import (
    parse_sensor_table,
    read_sensors,
    sensors_from_dict,
    sensors_to_dict,
    write_sensors,
)
from mudeca.scenarios.io.errors import InputError
from mudeca.tracker.sensors import SensorSet, make_sensor


def assert_input_error(excinfo: pytest.ExceptionInfo[InputError], *parts: str) -> str:
    """The error is one line and names every part (file, row/key, reason)."""
    msg = str(excinfo.value)
    assert "\n" not in msg and msg == msg.strip()
    for p in parts:
        assert p in msg, f"{p!r} not in {msg!r}"
    return msg


def base_doc() -> dict[str, Any]:
    return {
        "sensor": [
            {
                "id": "R1",
                "position": [0.0, 0.0, 25.0],
                "sigma": {"range": 15.0, "azimuth": 0.15, "elevation": 0.15},
                "reference": True,
            },
            {
                "id": "R2",
                "position": [100_000.0, 20_000.0, 30.0],
                "orientation": [1.0, 0.5, -0.25],
                "sigma": {"range": 20, "azimuth": 0.2, "elevation": 0.3},
                "period": 4.0,
            },
            {
                "id": "R3",
                "position": [-50_000.0, 60_000.0, 10.0],
                "sigma": {"range": 50.0, "azimuth": 0.3},
                "measures": ["range", "azimuth"],
            },
        ]
    }


def write_doc(tmp_path: Path, doc: dict[str, Any], name: str = "sensors.toml") -> Path:
    p = tmp_path / name
    p.write_text(tomli_w.dumps(doc))
    return p


def test_reads_valid_file(tmp_path: Path) -> None:
    s = read_sensors(write_doc(tmp_path, base_doc()))
    assert s.ids == ("R1", "R2", "R3")
    assert s.reference.id == "R1"
    assert list(s.is_3d) == [True, True, False]
    assert s.origin is None
    np.testing.assert_allclose(s["R1"].position, [0, 0, 25])
    np.testing.assert_allclose(s["R1"].rotation, np.eye(3))
    np.testing.assert_allclose(s["R2"].sigma, [20.0, np.radians(0.2), np.radians(0.3)])
    assert s["R3"].sigma[2] == 0.0
    assert s["R2"].period == 4.0 and s["R1"].period is None
    assert s["R1"].orientation_deg == (0.0, 0.0, 0.0)


def test_measures_any_order_and_default_3d(tmp_path: Path) -> None:
    doc = base_doc()
    doc["sensor"][2]["measures"] = ["azimuth", "range"]
    doc["sensor"][1]["measures"] = ["elevation", "range", "azimuth"]
    s = read_sensors(write_doc(tmp_path, doc))
    assert not s["R3"].is_3d and s["R2"].is_3d and s["R1"].is_3d


def _set(path: str, value: Any) -> Any:
    """A mutation setting ``doc[path] = value`` (dotted path, ints index arrays)."""

    def mutate(doc: dict[str, Any]) -> None:
        keys: list[Any] = [int(k) if k.isdigit() else k for k in path.split(".")]
        obj: Any = doc
        for k in keys[:-1]:
            obj = obj[k]
        obj[keys[-1]] = value

    return mutate


def _del(path: str) -> Any:
    def mutate(doc: dict[str, Any]) -> None:
        keys: list[Any] = [int(k) if k.isdigit() else k for k in path.split(".")]
        obj: Any = doc
        for k in keys[:-1]:
            obj = obj[k]
        del obj[keys[-1]]

    return mutate


def _frame(frame: Any) -> Any:
    return _set("frame", frame)


BAD = {
    "top_unknown": (_set("sensors", []), ["unknown key 'sensors'"]),
    "frame_unknown": (_frame({"orign": {"lat": 1.0, "lon": 2.0}}), ["unknown key 'frame.orign'"]),
    "origin_unknown": (
        _frame({"origin": {"lat": 1.0, "lon": 2.0, "height": 3.0}}),
        ["unknown key 'frame.origin.height'"],
    ),
    "origin_lat": (_frame({"origin": {"lat": 91.0, "lon": 2.0}}), ["frame.origin.lat", "91.0"]),
    "origin_no_lon": (_frame({"origin": {"lat": 1.0}}), ["frame.origin needs 'lon'"]),
    "origin_type": (_frame({"origin": [1.0, 2.0]}), ["frame.origin must be a table"]),
    "sensor_unknown": (
        _set("sensor.2.sigmma", 1.0),
        ["sensor[2] 'R3'", "unknown key 'sigmma'", "did you mean 'sigma'"],
    ),
    "sigma_unknown": (_set("sensor.0.sigma.rang", 1.0), ["sensor[0] 'R1'", "'sigma.rang'"]),
    "site_unknown": (
        lambda d: (
            d["sensor"][1].pop("position"),
            d["sensor"][1].update(site={"lat": 1.0, "lon": 2.0, "altitude": 3.0}),
        ),
        ["sensor[1] 'R2'", "unknown key 'site.altitude'"],
    ),
    "no_id": (_del("sensor.1.id"), ["sensor[1]", "missing key 'id'"]),
    "empty_id": (_set("sensor.1.id", ""), ["sensor[1]", "id must be a non-empty string"]),
    "blank_id": (_set("sensor.1.id", "  "), ["sensor[1]", "id must be a non-empty string"]),
    "padded_id": (_set("sensor.1.id", " R2"), ["sensor[1]", "whitespace"]),
    "number_id": (_set("sensor.1.id", 2), ["sensor[1]", "id must be a non-empty string"]),
    "duplicate_id": (_set("sensor.2.id", "R1"), ["sensor[2]", "duplicate id 'R1'", "sensor[0]"]),
    "no_position": (_del("sensor.1.position"), ["sensor[1] 'R2'", "'position'", "'site'"]),
    "both_position_site": (
        _set("sensor.1.site", {"lat": 1.0, "lon": 2.0}),
        ["sensor[1] 'R2'", "not both"],
    ),
    "position_len": (_set("sensor.1.position", [1.0, 2.0]), ["'R2'", "position", "2 values"]),
    "position_type": (_set("sensor.1.position", "here"), ["'R2'", "position must be an array"]),
    "position_str": (_set("sensor.1.position", [1.0, "2", 3.0]), ["position[1] must be a number"]),
    "position_bool": (_set("sensor.1.position", [True, 2, 3.0]), ["position[0]", "boolean"]),
    "position_nan": (
        _set("sensor.1.position", [1.0, float("nan"), 3.0]),
        ["position[1]", "finite"],
    ),
    "orientation_len": (_set("sensor.1.orientation", [1.0]), ["'R2'", "orientation"]),
    "orientation_str": (_set("sensor.1.orientation", [1.0, 0, "x"]), ["orientation[2]"]),
    "no_sigma": (_del("sensor.0.sigma"), ["sensor[0] 'R1'", "missing key 'sigma'"]),
    "sigma_type": (_set("sensor.0.sigma", 15.0), ["'R1'", "sigma must be a table"]),
    "sigma_no_range": (_del("sensor.0.sigma.range"), ["'R1'", "sigma needs 'range'"]),
    "sigma_no_azimuth": (_del("sensor.2.sigma.azimuth"), ["'R3'", "sigma needs 'azimuth'"]),
    "sigma_no_elevation_3d": (_del("sensor.1.sigma.elevation"), ["'R2'", "'elevation'"]),
    "sigma_elevation_2d": (
        _set("sensor.2.sigma.elevation", 0.2),
        ["'R3'", "sigma.elevation", "2-D"],
    ),
    "sigma_negative": (
        _set("sensor.0.sigma.range", -1.0),
        ["'R1'", "sigma.range must be > 0 (got -1.0)"],
    ),
    "sigma_zero": (_set("sensor.0.sigma.azimuth", 0), ["'R1'", "sigma.azimuth must be > 0"]),
    "sigma_inf": (_set("sensor.0.sigma.elevation", float("inf")), ["sigma.elevation", "finite"]),
    "sigma_string": (
        _set("sensor.0.sigma.range", "15"),
        ["'R1'", "sigma.range must be a number", "string '15'"],
    ),
    "measures_1d": (_set("sensor.1.measures", ["range"]), ["'R2'", "measures must be"]),
    "measures_other": (
        _set("sensor.1.measures", ["range", "azimuth", "doppler"]),
        ["'R2'", "measures must be", "doppler"],
    ),
    "measures_dup": (
        _set("sensor.1.measures", ["range", "azimuth", "azimuth"]),
        ["'R2'", "measures must be"],
    ),
    "measures_type": (_set("sensor.1.measures", "range,azimuth"), ["'R2'", "measures must be"]),
    "reference_type": (_set("sensor.0.reference", "yes"), ["'R1'", "reference must be true"]),
    "no_reference": (_del("sensor.0.reference"), ["no reference sensor", "--reference"]),
    "two_references": (
        _set("sensor.2.reference", True),
        ["2 sensors have reference = true", "'R1'", "'R3'"],
    ),
    "period_zero": (_set("sensor.1.period", 0.0), ["'R2'", "period must be > 0"]),
    "period_negative": (_set("sensor.1.period", -4), ["'R2'", "period must be > 0"]),
    "period_string": (_set("sensor.1.period", "4 s"), ["'R2'", "period must be a number"]),
    "site_no_lat": (
        lambda d: (d["sensor"][1].pop("position"), d["sensor"][1].update(site={"lon": 2.0})),
        ["'R2'", "site needs 'lat'"],
    ),
    "site_lon_range": (
        lambda d: (
            d["sensor"][1].pop("position"),
            d["sensor"][1].update(site={"lat": 1.0, "lon": 200.0}),
        ),
        ["'R2'", "site.lon must be in [-180, 180]", "200.0"],
    ),
    "site_alt_string": (
        lambda d: (
            d["sensor"][0].pop("position"),
            d["sensor"][0].update(site={"lat": 1.0, "lon": 2.0, "alt": "high"}),
        ),
        ["'R1'", "site.alt must be a number"],
    ),
    "site_without_origin_after_position": (
        lambda d: (
            d["sensor"][1].pop("position"),
            d["sensor"][1].update(site={"lat": 1.0, "lon": 2.0}),
        ),
        ["sensor[1] 'R2'", "site", "sensor[0] 'R1'", "[frame] origin"],
    ),
    "sensor_not_array": (_set("sensor", {"id": "R1"}), ["[[sensor]]"]),
    "no_sensors": (_set("sensor", []), ["no sensors"]),
    "sensor_not_table": (_set("sensor.1", "R2"), ["sensor[1]", "must be a table"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_validation_rules(tmp_path: Path, case: str) -> None:
    mutate, parts = BAD[case]
    doc = copy.deepcopy(base_doc())
    mutate(doc)
    path = write_doc(tmp_path, doc)
    with pytest.raises(InputError) as excinfo:
        read_sensors(path)
    assert_input_error(excinfo, "sensors.toml", *parts)


def test_site_unknown_key_named(tmp_path: Path) -> None:
    doc = base_doc()
    del doc["sensor"][1]["position"]
    doc["frame"] = {"origin": {"lat": 1.0, "lon": 2.0}}
    doc["sensor"][1]["site"] = {"lat": 1.0, "lon": 2.0, "altitude": 3.0}
    with pytest.raises(InputError) as excinfo:
        read_sensors(write_doc(tmp_path, doc))
    assert_input_error(excinfo, "sensors.toml", "sensor[1] 'R2'", "unknown key 'site.altitude'")


def test_syntax_error_names_file_and_line(tmp_path: Path) -> None:
    p = tmp_path / "sensors.toml"
    p.write_text('[[sensor]]\nid = "R1"\nposition = [0, 0,\nsigma = 3\n')
    with pytest.raises(InputError) as excinfo:
        read_sensors(p)
    assert_input_error(excinfo, "sensors.toml", "TOML syntax error", "line 4")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError) as excinfo:
        read_sensors(tmp_path / "nope.toml")
    assert_input_error(excinfo, "nope.toml", "no such file")


def test_not_utf8(tmp_path: Path) -> None:
    p = tmp_path / "sensors.toml"
    p.write_bytes(b'[[sensor]]\nid = "\xff"\n')
    with pytest.raises(InputError) as excinfo:
        read_sensors(p)
    assert_input_error(excinfo, "sensors.toml", "UTF-8")


def test_reference_argument_overrides(tmp_path: Path) -> None:
    doc = base_doc()
    p = write_doc(tmp_path, doc)
    s = read_sensors(p, reference="R2")
    assert s.reference.id == "R2" and [x.reference for x in s] == [False, True, False]
    # works without any flag, and with several flags
    del doc["sensor"][0]["reference"]
    assert read_sensors(write_doc(tmp_path, doc, "a.toml"), reference="R3").reference.id == "R3"
    doc["sensor"][0]["reference"] = doc["sensor"][1]["reference"] = True
    assert read_sensors(write_doc(tmp_path, doc, "b.toml"), reference="R1").reference.id == "R1"


def test_reference_argument_unknown(tmp_path: Path) -> None:
    with pytest.raises(InputError) as excinfo:
        read_sensors(write_doc(tmp_path, base_doc()), reference="R9")
    assert_input_error(excinfo, "sensors.toml", "'R9'", "'R1'")


def test_geodetic_origin_defaults_to_first_site(tmp_path: Path) -> None:
    doc = base_doc()
    for k, (lat, lon, alt) in enumerate([(32.0, 118.0, 20.0), (33.0, 118.0, 40.0)]):
        del doc["sensor"][k]["position"]
        doc["sensor"][k]["site"] = {"lat": lat, "lon": lon, "alt": alt}
    del doc["sensor"][1]["orientation"]
    doc["sensor"][2]["site"] = {"lat": 32.0, "lon": 119.0}  # alt defaults to 0
    del doc["sensor"][2]["position"]
    s = read_sensors(write_doc(tmp_path, doc))
    assert s.origin == (32.0, 118.0, 20.0)
    np.testing.assert_allclose(s["R1"].position, 0.0, atol=1e-6)
    np.testing.assert_allclose(s["R1"].rotation, np.eye(3), atol=1e-12)
    assert 110_000 < s["R2"].position[1] < 112_000  # one degree north
    assert s["R3"].site == (32.0, 119.0, 0.0)
    # tangent frame 1 degree away is tilted by about 1 degree
    tilt = np.degrees(np.arccos(np.clip(s["R2"].rotation[2, 2], -1, 1)))
    assert 0.9 < tilt < 1.1


def test_position_with_geodetic_origin(tmp_path: Path) -> None:
    doc = base_doc()
    doc["frame"] = {"origin": {"lat": 32.05, "lon": 118.78, "alt": 12.0}}
    del doc["sensor"][1]["position"]
    doc["sensor"][1]["site"] = {"lat": 32.5, "lon": 118.78, "alt": 30.0}
    s = read_sensors(write_doc(tmp_path, doc))
    assert s.origin == (32.05, 118.78, 12.0)
    np.testing.assert_allclose(s["R1"].position, [0, 0, 25])
    assert s["R1"].altitude == pytest.approx(37.0)  # position z + origin alt
    assert s["R2"].site == (32.5, 118.78, 30.0)


def _same_sets(a: SensorSet, b: SensorSet) -> None:
    assert a.ids == b.ids and a.origin == b.origin
    assert a.reference.id == b.reference.id
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x.position, y.position, rtol=0, atol=1e-9)
        np.testing.assert_allclose(x.rotation, y.rotation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(x.sigma, y.sigma, rtol=1e-12, atol=1e-15)
        assert (x.is_3d, x.reference, x.period, x.site) == (y.is_3d, y.reference, y.period, y.site)
        assert x.orientation_deg == pytest.approx(y.orientation_deg)
        assert x.altitude == pytest.approx(y.altitude)


def test_round_trip_positions(tmp_path: Path) -> None:
    a = read_sensors(write_doc(tmp_path, base_doc()))
    write_sensors(a, tmp_path / "out.toml")
    _same_sets(a, read_sensors(tmp_path / "out.toml"))


def test_round_trip_geodetic(tmp_path: Path) -> None:
    origin = (32.05, 118.78, 12.0)
    sensors = SensorSet(
        (
            make_sensor(
                "A",
                site={"lat": 32.1, "lon": 118.7, "alt": 50.0},
                origin=origin,
                orientation=(10.0, 0.3, -0.2),
                sigma={"range": 12.5, "azimuth": 0.123456789, "elevation": 0.2},
                period=0.1,
            ),
            make_sensor(
                "1",
                position=(1000.0, -2000.0, 5.5),
                origin=origin,
                sigma={"range": 40.0, "azimuth": 0.25},
                measures=("range", "azimuth"),
                reference=True,
            ),
        ),
        origin=origin,
    )
    write_sensors(sensors, tmp_path / "geo.toml")
    back = read_sensors(tmp_path / "geo.toml")
    _same_sets(sensors, back)
    assert sensors_from_dict(sensors_to_dict(sensors)).ids == ("A", "1")


def test_parse_sensor_table_extra_keys() -> None:
    tbl = {
        "id": "R2",
        "position": [0, 0, 0],
        "sigma": {"range": 10, "azimuth": 0.1, "elevation": 0.1},
        "bias": {"range": 100.0},
        "pd": 0.9,
    }
    s, extra = parse_sensor_table(
        tbl, "scen.toml: sensor[1]", None, extra_keys=("bias", "pd", "phase")
    )
    assert s.id == "R2" and extra == {"bias": {"range": 100.0}, "pd": 0.9}
    assert dict(s.extra) == extra
    with pytest.raises(InputError) as excinfo:
        parse_sensor_table(tbl, "scen.toml: sensor[1]", None)
    assert_input_error(excinfo, "scen.toml: sensor[1] 'R2': unknown key 'bias'")


def test_integers_accepted(tmp_path: Path) -> None:
    doc = base_doc()
    doc["sensor"][0]["position"] = [0, 0, 25]
    doc["sensor"][0]["sigma"] = {"range": 15, "azimuth": 1, "elevation": 1}
    s = read_sensors(write_doc(tmp_path, doc))
    assert s["R1"].sigma[1] == pytest.approx(np.radians(1.0))
