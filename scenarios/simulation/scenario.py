"""Scenario files: parse and validate a simulation scenario (TOML).

A scenario is a sensors file (CONTRACT.md section 3) plus what a simulation
needs: the run, each sensor's detection behaviour and true bias, and the
targets.  Schema (``[frame]``, ``[[target]]``, ``[targets]`` and
``[trajectories]`` optional, but at least one target; ``[targets]`` may also
be given several times as ``[[targets]]``)::

    [scenario]
    name = "two_site"                 # required
    description = "one line"          # required, one line
    duration = 300.0                  # s, required, > 0
    seed = 7                          # int >= 0, default 0
    t0 = 0.0                          # s, default 0

    [frame]
    origin = { lat = 32.05, lon = 118.78, alt = 12.0 }

    [[sensor]]
    # CONTRACT section 3 keys: id, position | site, orientation, sigma,
    # measures, reference, period (required here) -- plus simulation keys:
    phase = 0.3                       # s, first report at t0 + phase, default 0
    pd = 0.95                         # detection probability in (0, 1], default 1
    max_range = 150000.0              # m, default unlimited
    min_range = 500.0                 # m, default 0
    stop_time = 120.0                 # s, the radar stops reporting (dropout); also start_time
    rotating = true                   # a rotating antenna: period is the revolution, default false
    clutter = 20.0                    # mean false plots per revolution (per period), default 0
    clutter_elevation = [0.5, 20.0]   # deg, 3-D radars' clutter elevation band (this default)
    bias = { range = 150.0, azimuth = 0.4, elevation = -0.2 }   # constants
                                      # (also range_gain = ppm, time = s: a clock offset)
    mode_s = true                     # a Mode S radar: its target plots carry `address`
    [[sensor.bias_model]]             # any number, summed (eq. 1)
    type = "drift"                    # constant | drift | random_walk |
    component = "azimuth"             #   periodic | scan | lag
    start = 0.5                       # see simulation.error_models.bias_model_from_spec
    end = 1.0

    [[sensor]]                        # an ADS-B source (simulation.adsb_source)
    id = "ADSB"
    kind = "adsb"
    sigma = { horizontal = 30.0, vertical = 15.0 }
    period = 1.0                      # required: update interval
    equipped = 0.6                    # fraction of aircraft, default 1
    nacp = [8, 10]                    # per aircraft, default [8, 10]
    faulty = { count = 1, offset = [1500.0, -1000.0, 0.0] }

    [[target]]
    id = "T1"                         # optional (default T1, T2, ...)
    start = [20000.0, 30000.0, 5000.0]        # common ENU, m ...
    # start = { lat = 32.1, lon = 118.9, alt = 5000.0 }   # ... or geodetic
    velocity = [-100.0, -200.0, 0.0]          # m/s, or:
    # speed = 250.0  heading = 200.0 (deg from north)  climb_rate = 0.0
    legs = [ { duration = 20.0 }, { duration = 30.0, turn_rate = 3.0, climb_rate = 10.0 } ]
    start_time = 0.0                  # s, default t0; end_time default: never

    [targets]                         # seeded random crossing targets
    count = 30
    radius = 20000.0                  # m: they cross the disk about center
    center = [0.0, 0.0]
    altitude = [1000.0, 10000.0]      # m
    speed = [150.0, 300.0]            # m/s
    heading = [0.0, 360.0]            # deg
    climb_rate = [0.0, 0.0]           # m/s
    cross_time = [75.0, 225.0]        # s after t0; default the middle half
    seed = 3                          # default: the scenario seed
    id_prefix = "C"

    [trajectories]                    # real aircraft: an OpenSky state-vector CSV
    file = "states.csv"               # relative to the scenario file; or --trajectories FILE
    min_states = 6                    # aircraft with fewer states in the run are left out (>= 4)
    max_aircraft = 40                 # default: all

Angles are degrees and turn rates deg/s (positive = clockwise seen from
above).

A ``rotating`` sensor's ``period`` is its antenna revolution: revolution ``k``
starts at ``t0 + phase + k period`` with the beam at sensor-frame azimuth 0
(north) and turns clockwise at ``360 / period`` deg/s, and each plot is
stamped when the beam crosses the target (see
:mod:`mudeca.scenarios.simulation.rotation`).  A non-rotating sensor reports
every target at once at ``t0 + phase + k period``.  ``clutter = N`` adds
Poisson(N) false plots per revolution (per report time when not rotating),
uniform in azimuth over ``[0, 360)``, in range over ``[min_range, max_range]``
(so ``max_range`` must be finite) and, for 3-D radars, in elevation over
``clutter_elevation``; they carry no truth (see
:mod:`mudeca.scenarios.simulation.clutter`).

The sensors' CONTRACT keys are validated by the sensors-file reader
(:func:`mudeca.scenarios.io.sensors_from_dict`), so a scenario's sensors obey
exactly the sensors file's rules.  Every problem -- an unknown key anywhere,
a missing key, a bad value -- raises :class:`ScenarioError` with one line
naming the file and the key, e.g. ``myscen.toml: sensor[1]: unknown key
'sigmma' (did you mean 'sigma'?)`` (indices count from 0 in file order).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mudeca.scenarios.io import SENSOR_KEYS, sensors_from_dict
from mudeca.scenarios.io.checks import Where, describe, toml_text
from mudeca.scenarios.io.errors import InputError
from mudeca.scenarios.io.sensors import parse_geodetic
from mudeca.scenarios.simulation.adsb_source import (
    ADSB_SIM_KEYS,
    AdsbSimulation,
    parse_adsb_simulation,
)
from mudeca.scenarios.simulation.error_models import SensorBias, bias_model_from_spec
from mudeca.scenarios.simulation.trajectories import Leg, Trajectory, random_crossing_targets
from mudeca.tracker.frames import geodetic_to_common
from mudeca.tracker.sensors import Sensor, SensorSet

#: Default elevation band of a 3-D radar's clutter plots, degrees: low-angle
#: ground, sea and weather returns up to a typical search radar's upper beam.
DEFAULT_CLUTTER_ELEVATION: tuple[float, float] = (0.5, 20.0)


class ScenarioError(InputError):
    """A scenario file is invalid; the message is one line naming file and key.

    An :class:`~mudeca.scenarios.io.errors.InputError` (hence a ``ValueError``), so the
    command line reports it without a traceback.
    """


@dataclass(frozen=True)
class SensorSimulation:
    """Simulation-only properties of one sensor.

    Attributes
    ----------
    phase : float
        Time offset of the first report after ``t0``, seconds.
    pd : float
        Detection probability per target per report, in (0, 1].
    min_range, max_range : float
        Detection range window, metres.
    start_time, stop_time : float
        The radar reports only in ``[start_time, stop_time]`` (absolute seconds;
        a ``stop_time`` inside the run is a radar dropout, the paper's eq. 2).
    bias_specs : tuple of dict
        Validated ``bias_model`` tables (user units), constants included as
        ``type = "constant"`` entries.
    rotating : bool
        The antenna rotates: ``period`` is its revolution and every plot is
        stamped when the beam crosses its target (clockwise from north at
        each revolution's start, ``t0 + phase + k period``).
    clutter : float
        Mean number of false plots per revolution (per report time when not
        rotating), Poisson distributed; 0 for none.
    clutter_elevation : tuple of float
        The 3-D radars' clutter elevation band ``(lo, hi)``, degrees.
    mode_s : bool
        A Mode S (SSR) radar: its target plots carry the aircraft's
        ``address`` (scenario key ``mode_s = true``; default false).
    adsb : AdsbSimulation or None
        An ADS-B source's simulation (:mod:`~mudeca.scenarios.simulation.adsb_source`);
        ``None`` for a radar.
    """

    phase: float = 0.0
    pd: float = 1.0
    min_range: float = 0.0
    max_range: float = math.inf
    bias_specs: tuple[Mapping[str, Any], ...] = ()
    start_time: float = -math.inf
    stop_time: float = math.inf
    rotating: bool = False
    clutter: float = 0.0
    clutter_elevation: tuple[float, float] = DEFAULT_CLUTTER_ELEVATION
    mode_s: bool = False
    adsb: AdsbSimulation | None = None


@dataclass(frozen=True, eq=False)
class Scenario:
    """A parsed, validated scenario.

    Attributes
    ----------
    name, description : str
    duration, t0 : float
        The run covers ``[t0, t0 + duration]`` seconds.
    seed : int
        Default seed of :func:`mudeca.scenarios.simulation.simulate.simulate`.
    sensors : SensorSet
    simulation : tuple of SensorSimulation
        Per sensor, in the order of ``sensors``.
    targets : tuple of Trajectory
    source : str
        The file it came from (for messages).
    """

    name: str
    description: str
    duration: float
    seed: int
    t0: float
    sensors: SensorSet
    simulation: tuple[SensorSimulation, ...]
    targets: tuple[Trajectory, ...]
    source: str = "<scenario>"

    @property
    def t_end(self) -> float:
        """End of the run, ``t0 + duration``."""
        return self.t0 + self.duration

    def sensor_biases(self, seed: int | None = None) -> list[SensorBias]:
        """The true bias models of every sensor (eq. 1), for a run seed.

        Random-walk factors without a ``seed`` of their own are seeded from
        ``(seed, sensor index, factor index)``; every other factor is
        deterministic.  ``seed`` defaults to the scenario's.
        """
        run_seed = self.seed if seed is None else int(seed)
        out = []
        for k, sim in enumerate(self.simulation):
            models = tuple(
                bias_model_from_spec(
                    spec, t_start=self.t0, t_end=self.t_end, seed=[run_seed, 1, k, j]
                )
                for j, spec in enumerate(sim.bias_specs)
            )
            out.append(SensorBias(models))
        return out


# --- sections -----------------------------------------------------------------

#: Simulation-only keys of a scenario's ``[[sensor]]`` table, beyond CONTRACT section 3.
SENSOR_SIM_KEYS: tuple[str, ...] = (
    "phase", "pd", "max_range", "min_range", "start_time", "stop_time", "bias", "bias_model",
    "rotating", "clutter", "clutter_elevation", "mode_s", *ADSB_SIM_KEYS,
)


def _parse_sensors(
    top: Where, doc: Mapping[str, Any], t_span: tuple[float, float]
) -> tuple[SensorSet, tuple[SensorSimulation, ...]]:
    """The ``[frame]`` and ``[[sensor]]`` tables.

    The CONTRACT section 3 part is validated by the sensors-file reader
    (:func:`mudeca.scenarios.io.sensors_from_dict`: origin, ids, sigma, reference
    rules); the simulation keys are validated here.
    """
    tables = doc.get("sensor")
    contract_tables = tables
    if isinstance(tables, list):
        contract_tables = []
        for k, tbl in enumerate(tables):
            if isinstance(tbl, Mapping):
                top.sub(f"sensor[{k}]").table(tbl, SENSOR_KEYS + SENSOR_SIM_KEYS)
                tbl = {key: v for key, v in tbl.items() if key not in SENSOR_SIM_KEYS}
            contract_tables.append(tbl)
    sensor_doc = {"sensor": contract_tables} if contract_tables is not None else {}
    if "frame" in doc:
        sensor_doc["frame"] = doc["frame"]
    sensors = sensors_from_dict(sensor_doc, top.source)
    sims = tuple(
        _parse_simulation(top.sub(f"sensor[{k}]"), tbl, sensor, t_span)
        for k, (tbl, sensor) in enumerate(zip(tables, sensors, strict=True))
    )
    return sensors, sims


def _parse_simulation(
    where: Where, tbl: Mapping[str, Any], sensor: Sensor, t_span: tuple[float, float]
) -> SensorSimulation:
    """A sensor's simulation keys: reporting, detection and true bias."""
    if sensor.period is None:
        raise where.error("missing key 'period' (the simulator needs each sensor's period)")
    phase = where.number(tbl, "phase", 0.0, lo=0.0)
    if sensor.is_adsb:  # scenarios/simulation/adsb_source.py
        start, stop = (where.number(tbl, k, d, finite=False)
                       for k, d in (("start_time", -math.inf), ("stop_time", math.inf)))
        return SensorSimulation(phase, start_time=start, stop_time=stop,
                                adsb=parse_adsb_simulation(where, tbl))
    for key in ADSB_SIM_KEYS:
        if key in tbl:
            raise where.error(f"key {key!r} is for ADS-B sources (kind = \"adsb\")", key=key)
    comps = sensor.components
    pd = where.number(tbl, "pd", 1.0, lo=0.0, lo_open=True, hi=1.0)
    max_range = where.number(tbl, "max_range", math.inf, lo=0.0, lo_open=True, finite=False)
    min_range = where.number(tbl, "min_range", 0.0, lo=0.0)
    if min_range >= max_range:
        raise where.error(f"min_range must be < max_range (got {min_range:g})")
    start_time = where.number(tbl, "start_time", -math.inf, finite=False)
    stop_time = where.number(tbl, "stop_time", math.inf, finite=False)
    if start_time >= stop_time:
        raise where.error(f"stop_time must be > start_time (got {stop_time:g})")
    rotating = where.boolean(tbl, "rotating", False)
    clutter = where.number(tbl, "clutter", 0.0, lo=0.0)
    if clutter > 0.0 and not math.isfinite(max_range):
        raise where.error("clutter needs a finite max_range (clutter is uniform in range "
                          "over [min_range, max_range])", key="clutter")
    if "clutter_elevation" in tbl and not sensor.is_3d:
        raise where.error(f"clutter_elevation: sensor {sensor.id!r} is 2-D (no elevation)",
                          key="clutter_elevation")
    clutter_el = where.interval(tbl, "clutter_elevation", DEFAULT_CLUTTER_ELEVATION, lo=-90.0)
    if clutter_el[1] > 90.0:
        raise where.error(f"clutter_elevation must be within [-90, 90] deg (got "
                          f"{list(clutter_el)})", key="clutter_elevation")

    specs: list[dict[str, Any]] = []
    if "bias" in tbl:
        bw = where.sub("bias")
        btbl = bw.table(tbl["bias"], (*comps, "range_gain", "time"))
        for c in comps:
            if c in btbl:
                specs.append({"type": "constant", "component": c, "value": bw.number(btbl, c)})
        if "range_gain" in btbl:  # ppm
            specs.append({"type": "range_gain", "component": "range",
                          "value": bw.number(btbl, "range_gain")})
        if "time" in btbl:  # a clock offset (s) moves every measured component
            tau = bw.number(btbl, "time")
            specs.extend({"type": "clock", "component": c, "offset": tau} for c in comps)
    for j, spec in enumerate(where.array_of_tables(tbl, "bias_model")):
        mw = where.sub(f"bias_model[{j}]")
        if not isinstance(spec, Mapping):
            raise mw.error(f"must be a table (got {describe(spec)})")
        bias_model_from_spec(spec, t_start=t_span[0], t_end=t_span[1], where=mw)
        if spec["component"] not in comps:
            raise mw.error(
                f"component: sensor {sensor.id!r} does not measure {spec['component']}"
            )
        specs.append(dict(spec))
    return SensorSimulation(phase, pd, min_range, max_range, tuple(specs), start_time, stop_time,
                            rotating, clutter, clutter_el, where.boolean(tbl, "mode_s", False))


def _parse_target(
    where: Where, raw: object, default_id: str, origin: tuple | None, t0: float
) -> Trajectory:
    allowed = {
        "id", "start", "velocity", "speed", "heading", "climb_rate", "legs",
        "start_time", "end_time",
    }
    tbl = where.table(raw, allowed, {"start"})
    tid = tbl.get("id", default_id)
    if isinstance(tid, bool) or not isinstance(tid, str | int) or str(tid) == "":
        raise where.error(f"id must be a non-empty string or an integer (got {describe(tid)})")
    if isinstance(tbl["start"], Mapping):
        if origin is None:
            raise where.error("start: a geodetic start needs [frame] origin")
        start = geodetic_to_common(*parse_geodetic(tbl["start"], str(where), "start"), origin)
    else:
        start = np.array(where.vector(tbl, "start", 3))
    if "velocity" in tbl:
        for key in ("speed", "heading", "climb_rate"):
            if key in tbl:
                raise where.error(f"{key}: give either 'velocity' or speed/heading")
        velocity = np.array(where.vector(tbl, "velocity", 3))
    elif "speed" in tbl:
        speed = where.number(tbl, "speed", lo=0.0)
        heading = math.radians(where.number(tbl, "heading"))
        climb = where.number(tbl, "climb_rate", 0.0)
        velocity = np.array([speed * math.sin(heading), speed * math.cos(heading), climb])
    else:
        raise where.error("missing key 'velocity' (or 'speed' and 'heading')")

    legs = []
    for j, raw_leg in enumerate(where.array_of_tables(tbl, "legs")):
        lw = where.sub(f"legs[{j}]")
        leg = lw.table(raw_leg, {"duration", "turn_rate", "climb_rate"}, {"duration"})
        climb_leg = lw.number(leg, "climb_rate") if "climb_rate" in leg else None
        legs.append(
            Leg(
                lw.number(leg, "duration", lo=0.0, lo_open=True),
                math.radians(lw.number(leg, "turn_rate", 0.0)),
                climb_leg,
            )
        )
    t_start = where.number(tbl, "start_time", t0)
    t_end = where.number(tbl, "end_time", math.inf, finite=False)
    if t_end <= t_start:
        raise where.error(f"end_time must be > start_time (got {t_end:g})")
    return Trajectory(str(tid), start, velocity, tuple(legs), t_start, t_end)


def _parse_generator(
    where: Where, raw: object, seed: int, t0: float, duration: float
) -> list[Trajectory]:
    allowed = {
        "count", "radius", "center", "altitude", "speed", "heading", "climb_rate",
        "cross_time", "seed", "id_prefix",
    }
    tbl = where.table(raw, allowed, {"count", "radius"})
    count = where.integer(tbl, "count", 0, lo=1)
    radius = where.number(tbl, "radius", lo=0.0)
    center = where.vector(tbl, "center", 2) if "center" in tbl else [0.0, 0.0]
    cross = where.interval(tbl, "cross_time", (0.25 * duration, 0.75 * duration), lo=-math.inf)
    rng = np.random.default_rng([where.integer(tbl, "seed", seed, lo=0), 2])
    return random_crossing_targets(
        count,
        rng,
        radius=radius,
        center=center,
        altitude=where.interval(tbl, "altitude", (1000.0, 10000.0), lo=-math.inf),
        speed=where.interval(tbl, "speed", (150.0, 300.0), lo=0.0),
        heading_deg=where.interval(tbl, "heading", (0.0, 360.0), lo=-math.inf),
        climb_rate=where.interval(tbl, "climb_rate", (0.0, 0.0), lo=-math.inf),
        cross_time=(t0 + cross[0], t0 + cross[1]),
        t0=t0,
        id_prefix=where.string(tbl, "id_prefix", "C"),
    )


def _parse_trajectories(
    where: Where, raw: object, origin, t0: float, duration: float, trajectories, base: Path | None
) -> list:
    """``[trajectories]``: real aircraft from an OpenSky state-vector file (``--trajectories``)."""
    from mudeca.scenarios.simulation.opensky import read_states, trajectories_from_states

    tbl = where.table(raw, {"file", "min_states", "max_aircraft"}, set())
    path = trajectories
    if path is None and "file" in tbl:
        path = Path(where.string(tbl, "file"))
        if base is not None and not path.is_absolute():
            path = base / path
    if path is None:
        raise where.error("needs a trajectory file: give key 'file' or pass --trajectories FILE")
    if origin is None:
        raise where.error("needs a geodetic [frame] origin (or geodetic sensor sites)")
    states = read_states(path)
    out = trajectories_from_states(
        states, origin, t0, t0 + duration,
        min_states=where.integer(tbl, "min_states", 4, lo=4),
        max_aircraft=where.integer(tbl, "max_aircraft", 10**9, lo=1),
    )
    if not out:
        raise where.error(f"{path}: no aircraft with enough states in [t0, t0 + duration]")
    return out


def parse_scenario(
    data: Mapping[str, object],
    source: str = "<scenario>",
    trajectories: str | Path | None = None,
) -> Scenario:
    """Validate a decoded scenario TOML document and build the :class:`Scenario`.

    Parameters
    ----------
    data : mapping
        The document as returned by :func:`tomllib.loads`.
    source : str
        File name used in error messages.
    trajectories : path, optional
        OpenSky state-vector file for a ``[trajectories]`` table (overrides its
        ``file`` key; the command line's ``--trajectories``).

    Raises
    ------
    ScenarioError
        On any unknown key, missing key or bad value (one line).
    """
    try:
        return _parse_scenario(data, source, trajectories)
    except ScenarioError:
        raise
    except InputError as err:  # the shared validator's error, as this file's kind
        raise ScenarioError(str(err), path=source, key=err.key) from None


def _parse_scenario(
    data: Mapping[str, object], source: str, trajectories: str | Path | None
) -> Scenario:
    top = Where(source)
    doc = top.table(data, {"scenario", "frame", "sensor", "target", "targets", "trajectories"},
                    {"scenario"})

    sw = top.sub("scenario")
    head = sw.table(doc["scenario"], {"name", "description", "duration", "seed", "t0"},
                    {"name", "description", "duration"})
    name = sw.string(head, "name")
    description = sw.string(head, "description")
    if "\n" in description:
        raise sw.error("description must be one line", key="description")
    duration = sw.number(head, "duration", lo=0.0, lo_open=True)
    seed = sw.integer(head, "seed", 0, lo=0)
    t0 = sw.number(head, "t0", 0.0)

    sensors, sims = _parse_sensors(top, doc, (t0, t0 + duration))
    origin = sensors.origin

    targets = [
        _parse_target(top.sub(f"target[{j}]"), raw, f"T{j + 1}", origin, t0)
        for j, raw in enumerate(top.array_of_tables(doc, "target"))
    ]
    for g, raw in enumerate(top.array_of_tables(doc, "targets")):
        gw = top.sub("targets" if g == 0 and isinstance(doc["targets"], Mapping)
                     else f"targets[{g}]")
        targets.extend(_parse_generator(gw, raw, seed, t0, duration))
    if "trajectories" in doc:
        base = Path(source).parent if Path(source).is_file() else None
        targets.extend(_parse_trajectories(top.sub("trajectories"), doc["trajectories"], origin,
                                           t0, duration, trajectories, base))
    if not targets:
        raise top.error("missing key 'target' (give [[target]] entries or a [targets] table)")
    ids = [t.id for t in targets]
    dup = next((i for i in ids if ids.count(i) > 1), None)
    if dup is not None:
        raise top.error(f"target: duplicate target id {dup!r}")

    return Scenario(
        name=name,
        description=description,
        duration=duration,
        seed=seed,
        t0=t0,
        sensors=sensors,
        simulation=tuple(sims),
        targets=tuple(targets),
        source=source,
    )


def load_scenario_file(path: str | Path, trajectories: str | Path | None = None) -> Scenario:
    """Read and validate a scenario TOML file (see the module docstring).

    Raises
    ------
    ScenarioError
        When the file cannot be read, is not UTF-8 text (the message names the
        line and column; a leading byte-order mark is allowed), is not valid
        TOML, or fails validation; the one-line message starts with the file name.
    """
    source = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{source}: cannot read: {exc.strerror or exc}") from None
    try:
        text = toml_text(raw, source)
    except InputError as exc:
        raise ScenarioError(str(exc)) from None
    return scenario_from_string(text, source, trajectories)


def scenario_from_string(
    text: str, source: str = "<scenario>", trajectories: str | Path | None = None
) -> Scenario:
    """Parse scenario TOML text; ``source`` names it in error messages (a leading
    byte-order mark is dropped)."""
    try:
        data = tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: invalid TOML: {exc}") from None
    return parse_scenario(data, source, trajectories)


__all__ = [
    "Scenario",
    "ScenarioError",
    "SensorSimulation",
    "load_scenario_file",
    "parse_scenario",
    "scenario_from_string",
]
