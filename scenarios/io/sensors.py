"""The sensors file (TOML): read, validate, write (the contract's section 3).

:func:`read_sensors` / :func:`write_sensors` go through :func:`sensors_from_dict` /
:func:`sensors_to_dict`; :func:`parse_sensor_table`, :func:`parse_frame` and
:func:`resolve_origin` validate single pieces and serve the scenario files too.
What they return is in computation units (metres, radians).
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import tomli_w

from mudeca.scenarios.io.adsb_sensors import adsb_sensor_dict, parse_adsb_table, sensor_kind
from mudeca.scenarios.io.checks import (
    PathArg,
    check_keys,
    describe,
    read_bytes,
    source_name,
    toml_number,
    toml_table,
    toml_text,
    toml_vector3,
    write_text,
)
from mudeca.scenarios.io.errors import InputError
from mudeca.tracker.sensors import BIAS_COMPONENTS, COMPONENTS, Sensor, SensorSet, make_sensor

Origin = tuple[float, float, float]

#: Keys allowed in one ``[[sensor]]`` table of the sensors file.
SENSOR_KEYS: tuple[str, ...] = (
    "id",
    "position",
    "site",
    "orientation",
    "sigma",
    "measures",
    "reference",
    "period",
    "sac",
    "sic",
    "estimate",
    "kind",
)
#: The keys naming a sensor's ASTERIX data source (both or neither), 0-255 each.
SOURCE_KEYS: tuple[str, str] = ("sac", "sic")
_TOP_KEYS = ("frame", "sensor")
_FRAME_KEYS = ("origin",)
_GEODETIC_KEYS = ("lat", "lon", "alt")
#: Sane limits of the sensors file's numbers (a value beyond is a unit or typing
#: mistake): ``|position[k]| <= 1e8`` m, ``|alt| <= 1e6`` m (``site`` and
#: ``[frame] origin``), ``|orientation[k]| <= 360`` degrees, ``sigma.range <=
#: 1e5`` m, ``sigma.azimuth`` and ``sigma.elevation <= 90`` degrees, ``period <=
#: 1e5`` s.
SENSOR_LIMITS: dict[str, float] = {
    "position": 1e8,
    "alt": 1e6,
    "orientation": 360.0,
    "sigma.range": 1e5,
    "sigma.azimuth": 90.0,
    "sigma.elevation": 90.0,
    "period": 1e5,
}
_MEASURES_3D = frozenset(COMPONENTS)
_MEASURES_2D = frozenset(COMPONENTS[:2])


# --------------------------------------------------------------------------
# sensors file (CONTRACT.md section 3)
# --------------------------------------------------------------------------


def _at_most(x: float, where: str, key: str) -> float:
    """``x`` checked against its :data:`SENSOR_LIMITS` upper limit."""
    hi = SENSOR_LIMITS[key]
    if x > hi:
        raise InputError(f"{where}: {key} must be <= {hi:g} (got {x!r})", key=key)
    return x


def parse_geodetic(v: Any, where: str, key: str) -> Origin:
    """A geodetic point ``{lat, lon, alt}`` (degrees, metres; ``alt`` optional, default 0).

    Parameters
    ----------
    v : Any
        The parsed table.
    where, key : str
        Message prefix (file and table) and the key's name.

    Returns
    -------
    tuple of float
        ``(lat, lon, alt)``, latitude in [-90, 90] and longitude in [-180, 180].
    """
    tbl = toml_table(v, where, key)
    check_keys(tbl, _GEODETIC_KEYS, where, prefix=f"{key}.")
    for k in ("lat", "lon"):
        if k not in tbl:
            raise InputError(f"{where}: {key} needs '{k}'", key=f"{key}.{k}")
    lat = toml_number(tbl["lat"], where, f"{key}.lat", lo=-90.0, hi=90.0)
    lon = toml_number(tbl["lon"], where, f"{key}.lon", lo=-180.0, hi=180.0)
    lim = SENSOR_LIMITS["alt"]
    alt = toml_number(tbl.get("alt", 0.0), where, f"{key}.alt", lo=-lim, hi=lim)
    return (lat, lon, alt)


def parse_frame(value: Any, where: str, key: str = "frame") -> Origin | None:
    """Validate a ``[frame]`` table and return its geodetic origin.

    Parameters
    ----------
    value : Any
        The parsed ``[frame]`` value (should be a table with at most the key
        ``origin = {lat, lon, alt}``).
    where : str
        Message prefix naming the file, e.g. ``"sensors.toml"``.
    key : str
        The table's name in messages.

    Returns
    -------
    tuple of float or None
        ``(lat, lon, alt)`` (degrees, metres), or ``None`` when no origin is
        given.

    Raises
    ------
    InputError
        Unknown keys, wrong types, latitude/longitude out of range.
    """
    tbl = toml_table(value, where, key)
    check_keys(tbl, _FRAME_KEYS, where, prefix=f"{key}.")
    if "origin" not in tbl:
        return None
    return parse_geodetic(tbl["origin"], where, f"{key}.origin")


def resolve_origin(
    frame_origin: Origin | None,
    sensor_tables: Sequence[Mapping[str, Any]],
    where: str,
    table_name: str = "sensor",
) -> Origin | None:
    """The common frame's geodetic origin (CONTRACT.md section 1).

    ``[frame] origin`` when given; otherwise, when any sensor has a ``site``,
    the *first* sensor's site.  If the first sensor is given by ``position``
    while a later one has a ``site``, there is no default and this is an
    error (the positions would have no defined frame).

    Parameters
    ----------
    frame_origin : tuple or None
        Result of :func:`parse_frame`.
    sensor_tables : sequence of mapping
        The raw ``[[sensor]]`` tables (not yet validated).
    where : str
        Message prefix naming the file.
    table_name : str
        The array-of-tables name in messages (``sensor``).

    Returns
    -------
    tuple of float or None
        ``(lat, lon, alt)``, or ``None`` for a purely Cartesian set.
    """
    if frame_origin is not None:
        return frame_origin
    with_site = [k for k, t in enumerate(sensor_tables) if isinstance(t, Mapping) and "site" in t]
    if not with_site:
        return None

    def name(k: int) -> str:
        sid = sensor_tables[k].get("id") if isinstance(sensor_tables[k], Mapping) else None
        return f"{table_name}[{k}]" + (f" {sid!r}" if isinstance(sid, str) and sid else "")

    if with_site[0] != 0:
        raise InputError(
            f"{where}: {name(with_site[0])} gives a geodetic 'site' but {name(0)} gives "
            "'position': add [frame] origin = {lat, lon, alt} to fix the common frame",
            key="frame.origin",
        )
    return parse_geodetic(sensor_tables[0]["site"], f"{where}: {name(0)}", "site")


def parse_sensor_table(
    table: Any,
    where: str,
    origin: Origin | None,
    extra_keys: Iterable[str] = (),
) -> tuple[Sensor, dict[str, Any]]:
    """Validate ONE ``[[sensor]]`` table and build its :class:`Sensor`.

    Shared by :func:`read_sensors` and by other TOML readers whose sensor
    tables carry more keys (the scenario files' ``bias``, ``pd``, ...).

    Parameters
    ----------
    table : mapping
        The parsed table.
    where : str
        Message prefix naming the file and table, e.g.
        ``"scen.toml: sensor[1]"``; the sensor's id is appended once known
        (``"scen.toml: sensor[1] 'R2': sigma.range must be > 0 (got -1.0)"``).
    origin : tuple of float or None
        The common frame's geodetic origin ``(lat, lon, alt)`` (see
        :func:`resolve_origin`).  A ``site`` with ``origin=None`` becomes its
        own origin (as in :func:`mudeca.tracker.sensors.make_sensor`).
    extra_keys : iterable of str
        Keys allowed beyond :data:`SENSOR_KEYS`.  They are *not* validated
        here: they are returned for the caller to check.

    Returns
    -------
    sensor : Sensor
        With ``reference`` as the table says (default ``False``) and
        ``extra`` set to the extra-key mapping below.
    extras : dict
        ``{key: value}`` of the ``extra_keys`` present in the table.

    Raises
    ------
    InputError
        Any rule of CONTRACT.md section 3: unknown keys (here and in
        ``sigma``/``site``), id not a non-empty string, both or neither of
        ``position``/``site``, non-finite or wrong-typed numbers, latitude or
        longitude out of range, ``measures`` not one of the two allowed sets,
        ``sigma`` components missing, extra (elevation for a 2-D sensor) or
        not > 0, ``reference`` not a boolean, ``period`` not > 0, only one
        of ``sac``/``sic`` or either not a whole number in [0, 255], or a
        number beyond its sane limit (:data:`SENSOR_LIMITS`; the message
        names the key, e.g. ``sigma.range must be <= 100000 (got
        1e+300)``).

    Examples
    --------
    >>> tbl = {"id": "R1", "position": [0, 0, 25], "sigma": {"range": 15, "azimuth": 0.15,
    ...        "elevation": 0.15}, "bias": {"range": 100}}
    >>> s, extra = parse_sensor_table(tbl, "scen.toml: sensor[0]", None, extra_keys=("bias",))
    >>> s.id, extra
    ('R1', {'bias': {'range': 100}})
    """
    extra_keys = tuple(extra_keys)
    if not isinstance(table, Mapping):
        raise InputError(f"{where}: must be a table (got {describe(table)})")
    tbl = table
    # -- id first, so that later messages can name the sensor
    if "id" not in tbl:
        raise InputError(f"{where}: missing key 'id'", key="id")
    sid = tbl["id"]
    if not isinstance(sid, str) or not sid.strip():
        raise InputError(f"{where}: id must be a non-empty string (got {describe(sid)})", key="id")
    if sid != sid.strip():
        raise InputError(f"{where}: id {sid!r} must not start or end with whitespace", key="id")
    w = f"{where} {sid!r}"
    if sensor_kind(tbl, w) == "adsb":  # an ADS-B source: scenarios/io/adsb_sensors.py
        extras = {k: tbl[k] for k in extra_keys if k in tbl}
        adsb = parse_adsb_table(tbl, w, extra_keys)
        return replace(adsb, extra={**extras, **_data_source(tbl, w)}), extras
    check_keys(tbl, SENSOR_KEYS + extra_keys, w)

    # -- where it is
    has_pos, has_site = "position" in tbl, "site" in tbl
    if has_pos and has_site:
        raise InputError(f"{w}: give either 'position' or 'site', not both", key="position")
    if not (has_pos or has_site):
        raise InputError(f"{w}: needs 'position' (metres, common frame) or 'site'", key="position")
    position = (toml_vector3(tbl["position"], w, "position", SENSOR_LIMITS["position"])
                if has_pos else None)
    site = parse_geodetic(tbl["site"], w, "site") if has_site else None
    orientation = toml_vector3(tbl.get("orientation", [0.0, 0.0, 0.0]), w, "orientation",
                               SENSOR_LIMITS["orientation"])

    # -- what it measures, and how noisily
    measures = tbl.get("measures", list(COMPONENTS))
    if not isinstance(measures, list | tuple) or not all(isinstance(m, str) for m in measures):
        raise InputError(
            f"{w}: measures must be an array of strings (got {describe(measures)})",
            key="measures",
        )
    mset = frozenset(measures)
    if len(mset) != len(measures) or mset not in (_MEASURES_3D, _MEASURES_2D):
        raise InputError(
            f'{w}: measures must be ["range", "azimuth", "elevation"] or '
            f'["range", "azimuth"] (got {list(measures)!r})',
            key="measures",
        )
    is_3d = mset == _MEASURES_3D
    if "sigma" not in tbl:
        raise InputError(f"{w}: missing key 'sigma' (1-sigma noise)", key="sigma")
    sig_tbl = toml_table(tbl["sigma"], w, "sigma")
    check_keys(sig_tbl, COMPONENTS, w, prefix="sigma.")
    needed = COMPONENTS if is_3d else COMPONENTS[:2]
    for comp in needed:
        if comp not in sig_tbl:
            raise InputError(f"{w}: sigma needs '{comp}'", key=f"sigma.{comp}")
    if not is_3d and "elevation" in sig_tbl:
        raise InputError(
            f"{w}: sigma.elevation given but the sensor is 2-D (measures has no 'elevation')",
            key="sigma.elevation",
        )
    sigma = {c: _at_most(toml_number(sig_tbl[c], w, f"sigma.{c}", positive=True), w,
                         f"sigma.{c}") for c in needed}

    # -- flags
    ref = tbl.get("reference", False)
    if not isinstance(ref, bool):
        raise InputError(
            f"{w}: reference must be true or false (got {describe(ref)})", key="reference"
        )
    period = tbl.get("period")
    if period is not None:
        period = _at_most(toml_number(period, w, "period", positive=True), w, "period")

    estimate = _estimate_key(tbl, w, is_3d)
    source = _data_source(tbl, w)
    extras = {k: tbl[k] for k in extra_keys if k in tbl}
    try:
        sensor = make_sensor(
            sid,
            sigma=sigma,
            position=position,
            site=site,
            origin=origin,
            orientation=orientation,
            measures=COMPONENTS if is_3d else COMPONENTS[:2],
            reference=ref,
            period=period,
            estimate=estimate,
        )
    except (ValueError, ArithmeticError) as err:  # pragma: no cover - validated above
        raise InputError(f"{w}: {err}") from None
    return replace(sensor, extra={**extras, **source}), extras


def _estimate_key(tbl: Mapping[str, Any], w: str, is_3d: bool) -> list[str] | None:
    """The optional ``estimate`` list (CONTRACT.md section 6, "More bias components")."""
    if "estimate" not in tbl:
        return None
    est = tbl["estimate"]
    if not isinstance(est, list | tuple) or not all(isinstance(c, str) for c in est):
        raise InputError(f"{w}: estimate must be an array of strings (got {describe(est)})",
                         key="estimate")
    for c in est:
        if c not in BIAS_COMPONENTS:
            raise InputError(f"{w}: estimate: unknown bias component {c!r} (known: "
                             f"{', '.join(BIAS_COMPONENTS)})", key="estimate")
    if len(set(est)) != len(est):
        raise InputError(f"{w}: estimate lists a component twice ({list(est)!r})",
                         key="estimate")
    if "elevation" in est and not is_3d:
        raise InputError(f"{w}: estimate has 'elevation' but the sensor is 2-D",
                         key="estimate")
    return list(est)


def _data_source(tbl: Mapping[str, Any], w: str) -> dict[str, int]:
    """The ``sac``/``sic`` pair of a sensor table (``{}`` when neither is given)."""
    given = [k for k in SOURCE_KEYS if k in tbl]
    if not given:
        return {}
    if len(given) == 1:
        other = SOURCE_KEYS[1 - SOURCE_KEYS.index(given[0])]
        raise InputError(f"{w}: {given[0]} given without {other} (an ASTERIX data source "
                         "needs both)", key=other)
    out = {}
    for k in SOURCE_KEYS:
        v = tbl[k]
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 255:
            raise InputError(f"{w}: {k} must be a whole number in [0, 255] (got {describe(v)})",
                             key=k)
        out[k] = int(v)
    return out


def sensors_from_dict(
    data: Mapping[str, Any], source: str = "<sensors>", reference: str | None = None
) -> SensorSet:
    """Validate a parsed sensors document and build the :class:`SensorSet`.

    Parameters
    ----------
    data : mapping
        The document as parsed from TOML: ``{"frame": {...}, "sensor": [...]}``.
    source : str
        File name for messages.
    reference : str, optional
        Reference sensor id (``--reference``).  When given it must exist and
        it overrides every ``reference`` flag in the file; otherwise exactly
        one sensor must have ``reference = true``.

    Returns
    -------
    SensorSet
        In file order, with ``origin`` from ``[frame]`` or, when sites are
        geodetic, the first sensor's site (:func:`resolve_origin`).

    Raises
    ------
    InputError
        See :func:`parse_sensor_table`; also unknown top-level keys, no
        sensors, duplicate ids and the reference rules.
    """
    if not isinstance(data, Mapping):
        raise InputError(f"{source}: must be a TOML document (got {describe(data)})")
    check_keys(data, _TOP_KEYS, source)
    frame_origin = parse_frame(data["frame"], source) if "frame" in data else None
    tables = data.get("sensor")
    if tables is None:
        raise InputError(f"{source}: no sensors: add one [[sensor]] table per radar", key="sensor")
    if isinstance(tables, Mapping):
        raise InputError(
            f"{source}: 'sensor' must be an array of tables: write [[sensor]], not [sensor]",
            key="sensor",
        )
    if not isinstance(tables, list) or not tables:
        raise InputError(f"{source}: no sensors: add one [[sensor]] table per radar", key="sensor")
    try:
        origin = resolve_origin(frame_origin, tables, source)
    except InputError:
        # Report a table's own mistakes first: they may be the cause.
        for k, tbl in enumerate(tables):
            parse_sensor_table(tbl, f"{source}: sensor[{k}]", (0.0, 0.0, 0.0))
        raise

    if origin is None:
        adsb = [k for k, t in enumerate(tables)
                if isinstance(t, Mapping) and t.get("kind") == "adsb"]
        if adsb:
            raise InputError(f"{source}: sensor[{adsb[0]}]: an ADS-B source reports WGS-84 "
                             "positions: add [frame] origin = {lat, lon, alt} (or give the radars "
                             "geodetic sites)", key="frame.origin")
    sensors: list[Sensor] = []
    seen: dict[str, int] = {}
    sources: dict[tuple[Any, Any], int] = {}
    for k, tbl in enumerate(tables):
        s, _ = parse_sensor_table(tbl, f"{source}: sensor[{k}]", origin)
        if s.id in seen:
            raise InputError(
                f"{source}: sensor[{k}]: duplicate id {s.id!r} (also sensor[{seen[s.id]}])",
                key="id",
            )
        seen[s.id] = k
        src = (s.extra.get("sac"), s.extra.get("sic"))
        if src[0] is not None:
            if src in sources:
                raise InputError(
                    f"{source}: sensor[{k}] {s.id!r}: data source sac = {src[0]}, sic = {src[1]}"
                    f" is also sensor[{sources[src]}]'s", key="sic")
            sources[src] = k
        sensors.append(s)

    if reference is not None:
        if reference not in seen:
            known = ", ".join(repr(i) for i in seen)
            raise InputError(
                f"{source}: reference sensor {reference!r} is not in the file (sensors: {known})",
                key="reference",
            )
        sensors = [replace(s, reference=(s.id == reference)) for s in sensors]
    else:
        refs = [s.id for s in sensors if s.reference]
        if not refs:
            raise InputError(
                f"{source}: no reference sensor: set reference = true on exactly one "
                "[[sensor]] (or pass --reference ID)",
                key="reference",
            )
        if len(refs) > 1:
            listed = ", ".join(repr(i) for i in refs)
            raise InputError(
                f"{source}: {len(refs)} sensors have reference = true ({listed}): "
                "mark exactly one (or pass --reference ID)",
                key="reference",
            )
    return SensorSet(tuple(sensors), origin=origin)


def read_sensors(path: PathArg, reference: str | None = None) -> SensorSet:
    """Read and validate a sensors file (CONTRACT.md section 3).

    Parameters
    ----------
    path : str or path-like
        The TOML file.
    reference : str, optional
        Reference sensor id; overrides the file's ``reference`` flags (the
        CLI's ``--reference``).

    Returns
    -------
    SensorSet
        Sensors in file order; ``sigma`` in metres and radians inside.

    Raises
    ------
    InputError
        Missing/unreadable file, a line that is not UTF-8 text (a leading
        byte-order mark is allowed), TOML syntax error (with its line and
        column), or any validation rule (see :func:`sensors_from_dict`).
    """
    src = source_name(path)
    raw = read_bytes(path)
    text = toml_text(raw, src)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"{src}: TOML syntax error: {err}", path=src) from None
    return sensors_from_dict(data, src, reference)


def _sensor_dict(s: Sensor) -> dict[str, Any]:
    d: dict[str, Any] = adsb_sensor_dict(s) if s.is_adsb else {"id": s.id}
    if s.is_adsb:
        _source_keys(s, d)
        return d
    if s.site is not None:
        d["site"] = {"lat": float(s.site[0]), "lon": float(s.site[1]), "alt": float(s.site[2])}
    else:
        d["position"] = [float(v) for v in s.position]
    d["orientation"] = [float(v) for v in s.orientation_deg]
    sigma = {"range": float(s.sigma[0]), "azimuth": float(np.degrees(s.sigma[1]))}
    if s.is_3d:
        sigma["elevation"] = float(np.degrees(s.sigma[2]))
    d["sigma"] = sigma
    d["measures"] = list(s.components)
    if s.estimate is not None:
        d["estimate"] = list(s.estimate)
    d["reference"] = bool(s.reference)
    if s.period is not None:
        d["period"] = float(s.period)
    _source_keys(s, d)
    return d


def _source_keys(s: Sensor, d: dict[str, Any]) -> None:
    for k in SOURCE_KEYS:
        if s.extra.get(k) is not None:
            d[k] = int(s.extra[k])  # type: ignore[call-overload]


def sensors_to_dict(sensors: SensorSet) -> dict[str, Any]:
    """The sensors-file document of a :class:`SensorSet` (degrees, metres).

    A sensor given geodetically is written with its ``site``, otherwise with
    its common-frame ``position``; ``[frame] origin`` is written when the set
    has one.  Of ``Sensor.extra`` only the data source (``sac``, ``sic``) is written.
    """
    doc: dict[str, Any] = {}
    if sensors.origin is not None:
        lat, lon, alt = (float(v) for v in sensors.origin)
        doc["frame"] = {"origin": {"lat": lat, "lon": lon, "alt": alt}}
    doc["sensor"] = [_sensor_dict(s) for s in sensors]
    return doc


def write_sensors(sensors: SensorSet, path: PathArg) -> None:
    """Write a sensors file that :func:`read_sensors` reads back to the same set.

    Parameters
    ----------
    sensors : SensorSet
        The sensors (positions, rotations and sigma round-trip to ~1e-12).
    path : str or path-like
        Output TOML file.
    """
    write_text(path, tomli_w.dumps(sensors_to_dict(sensors)))


