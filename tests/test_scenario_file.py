"""Scenario files (``simulation.scenario``, ``simulation.library``): schema, one-line errors."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from mudeca.scenarios.io import write_sensors
from mudeca.scenarios.io.errors import InputError
from mudeca.scenarios.simulation.library import list_scenarios, load_scenario
from mudeca.scenarios.simulation.scenario import (
    ScenarioError,
    load_scenario_file,
    scenario_from_string,
)
from mudeca.tracker.frames import geodetic_to_common
from mudeca.tracker.sensors import make_sensor

LIBRARY = Path(__file__).resolve().parents[1] / "scenarios" / "simulation" / "builtin"


def base() -> dict:
    """A small valid scenario document."""
    return {
        "scenario": {"name": "mine", "description": "a test", "duration": 10.0, "seed": 1},
        "sensor": [
            {
                "id": "A",
                "position": [0.0, 0.0, 10.0],
                "orientation": [5.0, 1.0, -1.0],
                "sigma": {"range": 10.0, "azimuth": 0.1, "elevation": 0.1},
                "measures": ["range", "azimuth", "elevation"],
                "reference": True,
                "period": 1.0,
                "bias": {"range": 5.0},
            },
            {
                "id": "B",
                "position": [1000.0, 0.0, 10.0],
                "sigma": {"range": 20.0, "azimuth": 0.2},
                "measures": ["range", "azimuth"],
                "period": 0.5,
                "phase": 0.25,
                "pd": 0.9,
                "max_range": 50000.0,
                "min_range": 100.0,
                "bias": {"range": 100.0, "azimuth": 0.3},
                "bias_model": [
                    {"type": "drift", "component": "azimuth", "start": 0.0, "end": 0.1},
                ],
            },
        ],
        "target": [
            {"start": [5000.0, 5000.0, 1000.0], "velocity": [100.0, 0.0, 0.0]},
            {
                "id": "X",
                "start": [-5000.0, 5000.0, 1000.0],
                "speed": 200.0,
                "heading": 90.0,
                "legs": [{"duration": 5.0}, {"duration": 5.0, "turn_rate": 3.0}],
            },
        ],
    }


def write(tmp_path: Path, doc: dict, name: str = "myscen.toml") -> Path:
    path = tmp_path / name
    path.write_text(tomli_w.dumps(doc), encoding="utf-8")
    return path


def test_valid_scenario_builds_contract_sensors(tmp_path: Path) -> None:
    sc = load_scenario_file(write(tmp_path, base()))
    assert sc.name == "mine" and sc.duration == 10.0 and sc.seed == 1 and sc.t0 == 0.0
    assert sc.sensors.ids == ("A", "B") and sc.sensors.reference.id == "A"
    want = make_sensor(
        "A",
        sigma={"range": 10.0, "azimuth": 0.1, "elevation": 0.1},
        position=[0.0, 0.0, 10.0],
        orientation=[5.0, 1.0, -1.0],
        reference=True,
        period=1.0,
    )
    got = sc.sensors["A"]
    np.testing.assert_allclose(got.rotation, want.rotation)
    np.testing.assert_allclose(got.sigma, want.sigma)
    assert not sc.sensors["B"].is_3d
    sim = sc.simulation[1]
    assert (sim.phase, sim.pd, sim.min_range, sim.max_range) == (0.25, 0.9, 100.0, 50000.0)
    assert sc.simulation[0].max_range == math.inf
    assert [t.id for t in sc.targets] == ["T1", "X"]
    np.testing.assert_allclose(sc.targets[1].velocity, [200.0, 0.0, 0.0], atol=1e-12)
    biases = sc.sensor_biases()
    assert not biases[0].time_varying and biases[1].time_varying


def test_geodetic_sites_and_targets(tmp_path: Path) -> None:
    doc = base()
    origin = {"lat": 32.0, "lon": 118.0, "alt": 5.0}
    doc["frame"] = {"origin": origin}
    doc["sensor"][1].pop("position")
    doc["sensor"][1]["site"] = {"lat": 32.1, "lon": 118.2, "alt": 30.0}
    doc["target"][0]["start"] = {"lat": 32.05, "lon": 118.1, "alt": 8000.0}
    sc = load_scenario_file(write(tmp_path, doc))
    o = (32.0, 118.0, 5.0)
    np.testing.assert_allclose(sc.sensors["B"].position, geodetic_to_common(32.1, 118.2, 30.0, o))
    np.testing.assert_allclose(sc.targets[0].start, geodetic_to_common(32.05, 118.1, 8000.0, o))
    assert sc.sensors.origin == o


def test_first_geodetic_site_is_the_default_origin(tmp_path: Path) -> None:
    doc = base()
    doc["sensor"][0].pop("position")
    doc["sensor"][0]["site"] = {"lat": 10.0, "lon": 20.0, "alt": 3.0}
    sc = load_scenario_file(write(tmp_path, doc))
    assert sc.sensors.origin == (10.0, 20.0, 3.0)
    np.testing.assert_allclose(sc.sensors["A"].position, 0.0, atol=1e-6)


def test_random_target_generator_is_seeded_by_the_file(tmp_path: Path) -> None:
    doc = base()
    doc["targets"] = {"count": 30, "radius": 20000.0, "center": [1000.0, 2000.0], "seed": 3}
    sc1 = load_scenario_file(write(tmp_path, doc))
    sc2 = load_scenario_file(write(tmp_path, doc))
    assert len(sc1.targets) == 32
    assert len({t.id for t in sc1.targets}) == 32
    for a, b in zip(sc1.targets, sc2.targets, strict=True):
        np.testing.assert_array_equal(a.start, b.start)
    doc["targets"]["seed"] = 4
    sc3 = load_scenario_file(write(tmp_path, doc))
    assert not np.allclose(sc3.targets[5].start, sc1.targets[5].start)


def test_rotation_and_clutter_keys_and_their_defaults(tmp_path: Path) -> None:
    doc = base()
    doc["sensor"][0].update(rotating=True, max_range=80000.0, clutter=12.5,
                            clutter_elevation=[1.0, 30.0])
    doc["sensor"][1].update(rotating=False, clutter=3)
    a, b = load_scenario_file(write(tmp_path, doc)).simulation
    assert (a.rotating, a.clutter, a.clutter_elevation) == (True, 12.5, (1.0, 30.0))
    assert (b.rotating, b.clutter) == (False, 3.0)
    plain = load_scenario_file(write(tmp_path, base())).simulation[0]
    assert (plain.rotating, plain.clutter, plain.clutter_elevation) == (False, 0.0, (0.5, 20.0))
    # simulation keys, not sensors-file keys: the sensors file written out has none of them
    write_sensors(load_scenario_file(write(tmp_path, doc)).sensors, tmp_path / "sensors.toml")
    text = (tmp_path / "sensors.toml").read_text()
    assert "period" in text and "rotating" not in text and "clutter" not in text


def test_the_tests_rotating_scenario_loads() -> None:
    sc = load_scenario_file(Path(__file__).parent / "scenarios" / "rotating.toml")
    assert [s.rotating for s in sc.simulation] == [True, True]
    assert [s.period for s in sc.sensors] == [4.8, 12.0]
    assert [s.clutter for s in sc.simulation] == [25.0, 8.0]


def _set(path: tuple, value: object) -> Callable[[dict], None]:
    def mutate(doc: dict) -> None:
        node = doc
        for p in path[:-1]:
            node = node[p]
        node[path[-1]] = value

    return mutate


def _drop(path: tuple) -> Callable[[dict], None]:
    def mutate(doc: dict) -> None:
        node = doc
        for p in path[:-1]:
            node = node[p]
        del node[path[-1]]

    return mutate


# The sensors' CONTRACT keys go through the sensors-file reader
# (scenarios.io), whose messages also name the sensor's id.
UNKNOWN_KEYS = [
    (_set(("sensors",), []), "unknown key 'sensors'"),
    (_set(("scenario", "durration"), 3.0), "scenario: unknown key 'durration'"),
    (_set(("frame",), {"orign": {"lat": 1.0, "lon": 2.0}}), "unknown key 'frame.orign'"),
    (_set(("sensor", 1, "sigmma"), 1.0), "sensor[1]: unknown key 'sigmma'"),
    (_set(("sensor", 0, "sigma", "rnage"), 1.0), "sensor[0] 'A': unknown key 'sigma.rnage'"),
    (_set(("sensor", 0, "bias", "azimut"), 1.0), "sensor[0].bias: unknown key 'azimut'"),
    (_set(("sensor", 1, "bias_model", 0, "ende"), 1.0), "bias_model[0]: unknown key 'ende'"),
    (_set(("target", 0, "velocty"), [0, 0, 0]), "target[0]: unknown key 'velocty'"),
    (_set(("target", 1, "legs", 1, "turn"), 1.0), "target[1].legs[1]: unknown key 'turn'"),
    (_set(("targets",), {"count": 2, "radius": 1.0, "cnt": 1}), "targets: unknown key 'cnt'"),
    (_set(("sensor", 1, "rotatin"), True), "sensor[1]: unknown key 'rotatin' (did you mean "
     "'rotating'?)"),
    # A 2-D sensor has no elevation sigma or bias (CONTRACT section 3).
    (_set(("sensor", 1, "sigma", "elevation"), 0.1), "sensor[1] 'B': sigma.elevation given"),
    (_set(("sensor", 1, "bias", "elevation"), 0.1), "sensor[1].bias: unknown key 'elevation'"),
]

BAD_VALUES = [
    (_set(("sensor", 0, "sigma", "range"), -1.0), "sensor[0] 'A': sigma.range must be > 0"),
    (_set(("sensor", 0, "sigma", "azimuth"), "0.1"), "'A': sigma.azimuth must be a"),
    (_set(("sensor", 1, "pd"), 0.0), "sensor[1]: pd must be in (0, 1] (got 0.0)"),
    (_set(("sensor", 1, "pd"), 1.5), "sensor[1]: pd must be in (0, 1] (got 1.5)"),
    (_set(("sensor", 1, "period"), 0.0), "sensor[1] 'B': period must be > 0"),
    (_set(("sensor", 1, "phase"), -1.0), "sensor[1]: phase must be >= 0"),
    (_set(("sensor", 1, "min_range"), 1e6), "sensor[1]: min_range must be < max_range"),
    (_set(("sensor", 1, "reference"), True), "2 sensors have reference = true"),
    (_set(("sensor", 0, "reference"), False), "no reference sensor"),
    (_set(("sensor", 0, "reference"), "yes"), "sensor[0] 'A': reference must be"),
    (_set(("sensor", 1, "id"), "A"), "sensor[1]: duplicate id 'A'"),
    (_set(("sensor", 0, "site"), {"lat": 1.0, "lon": 2.0}), "sensor[0] 'A': give either"),
    (_set(("sensor", 0, "position"), [0.0, 1.0]), "sensor[0] 'A': position must be"),
    (_set(("sensor", 0, "measures"), ["range"]), "sensor[0] 'A': measures must be"),
    (_set(("sensor", 1, "bias_model", 0, "component"), "elevation"),
     "bias_model[0]: component: sensor 'B' does not measure"),
    (_set(("sensor", 1, "bias_model", 0, "rate"), 1.0), "bias_model[0]: drift needs"),
    (_set(("sensor", 1, "bias_model", 0, "type"), "wobble"), "bias_model[0]: type must be one of"),
    (_set(("sensor", 1, "rotating"), "yes"), "sensor[1]: rotating must be true or false"),
    (_set(("sensor", 1, "rotating"), 1), "sensor[1]: rotating must be true or false"),
    (_set(("sensor", 1, "clutter"), -1.0), "sensor[1]: clutter must be >= 0 (got -1.0)"),
    (_set(("sensor", 1, "clutter"), "many"), "sensor[1]: clutter must be a number"),
    (_set(("sensor", 0, "clutter"), 5.0), "sensor[0]: clutter needs a finite max_range"),
    (_set(("sensor", 1, "clutter_elevation"), [1.0, 10.0]),
     "sensor[1]: clutter_elevation: sensor 'B' is 2-D"),
    (_set(("sensor", 0, "clutter_elevation"), [20.0, 5.0]),
     "sensor[0]: clutter_elevation must be [lo, hi]"),
    (_set(("sensor", 0, "clutter_elevation"), [-95.0, 5.0]),
     "sensor[0]: clutter_elevation must be [lo, hi] with -90 <= lo"),
    (_set(("sensor", 0, "clutter_elevation"), [0.0, 95.0]),
     "sensor[0]: clutter_elevation must be within [-90, 90]"),
    (_set(("sensor", 0, "clutter_elevation"), 3.0),
     "sensor[0]: clutter_elevation must be an array of 2 numbers"),
    (_set(("scenario", "duration"), -5.0), "scenario: duration must be > 0"),
    (_set(("scenario", "seed"), 1.5), "scenario: seed must be an integer >= 0"),
    (_set(("scenario", "description"), "two\nlines"), "scenario: description must be one line"),
    (_set(("target", 1, "legs", 0, "duration"), 0.0), "target[1].legs[0]: duration must be > 0"),
    (_set(("target", 0, "speed"), 100.0), "target[0]: speed: give either 'velocity'"),
    (_set(("target", 1, "id"), "T1"), "duplicate target id 'T1'"),
    (_set(("target", 0, "start"), {"lat": 1.0, "lon": 2.0}),
     "target[0]: start: a geodetic start needs [frame] origin"),
    (_set(("targets",), {"count": 0, "radius": 1.0}), "targets: count must be an integer >= 1"),
    (_set(("targets",), {"count": 2, "radius": 1.0, "speed": [3.0, 1.0]}),
     "targets: speed must be [lo, hi]"),
    (_drop(("scenario", "duration")), "scenario: missing key 'duration'"),
    (_drop(("sensor", 0, "sigma")), "sensor[0] 'A': missing key 'sigma'"),
    (_drop(("sensor", 0, "sigma", "elevation")), "sensor[0] 'A': sigma needs 'elevation'"),
    (_drop(("sensor", 0, "period")), "sensor[0]: missing key 'period'"),
    (_drop(("sensor", 1, "id")), "sensor[1]: missing key 'id'"),
    (_drop(("target", 0, "velocity")), "target[0]: missing key 'velocity'"),
    (_drop(("sensor",)), "no sensors"),
    (_drop(("target",)), "missing key 'target'"),
]


@pytest.mark.parametrize(("mutate", "fragment"), UNKNOWN_KEYS + BAD_VALUES)
def test_errors_are_one_line_naming_file_and_key(
    tmp_path: Path, mutate: Callable[[dict], None], fragment: str
) -> None:
    doc = copy.deepcopy(base())
    mutate(doc)
    path = write(tmp_path, doc)
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: ")
    assert fragment in msg
    assert isinstance(info.value, ValueError) and isinstance(info.value, InputError)


def test_unreadable_and_invalid_toml(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"missing\.toml: cannot read"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match=r"^broken\.toml: invalid TOML") as info:
        scenario_from_string("[scenario\nname = 1", "broken.toml")
    assert "\n" not in str(info.value)


def test_unknown_builtin_lists_the_builtins() -> None:
    with pytest.raises(ScenarioError, match="no such built-in") as info:
        load_scenario("nonesuch")
    assert "two_site" in str(info.value)


def test_builtins_are_listed_and_load() -> None:
    listed = dict(list_scenarios())
    files = {p.stem for p in LIBRARY.glob("*.toml")}
    assert set(listed) == files
    assert {"shipborne", "atc", "short_baseline", "two_site"} <= files
    for name, description in listed.items():
        if name == "opensky":  # needs its trajectory file: see tests/test_opensky.py
            continue
        sc = load_scenario(name)
        assert sc.name == name and sc.description == description
        assert description and "\n" not in description
        assert sc.source == f"{name}.toml"
        # Loading by path gives the same scenario.
        assert load_scenario(LIBRARY / f"{name}.toml").sensors.ids == sc.sensors.ids


def test_scenario_file_with_a_byte_order_mark_reads_as_without(tmp_path):
    from mudeca.scenarios.simulation.scenario import load_scenario_file

    body = (Path(__file__).parent / "scenarios" / "rotating.toml").read_bytes()
    plain, marked = tmp_path / "plain.toml", tmp_path / "marked.toml"
    plain.write_bytes(body)
    marked.write_bytes(b"\xef\xbb\xbf" + body)
    a, b = load_scenario_file(plain), load_scenario_file(marked)
    assert a.name == b.name and a.duration == b.duration
    assert [s.id for s in a.sensors] == [s.id for s in b.sensors]


def test_scenario_file_that_is_not_utf8_names_the_line(tmp_path):
    from mudeca.scenarios.simulation.scenario import ScenarioError, load_scenario_file

    f = tmp_path / "latin1.toml"
    f.write_bytes(b'[scenario]\nname = "caf\xe9"\nduration = 10.0\n')
    with pytest.raises(ScenarioError, match=r"latin1.toml: line 2: not UTF-8 text \(byte 0xe9"):
        load_scenario_file(f)
