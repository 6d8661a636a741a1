"""File formats: sensors TOML, plots tables, estimate JSON and history CSV.

This module is the validating boundary between user files and the numerical
core (CONTRACT.md sections 3-5).  Everything it reads is checked here, once;
what it returns is in computation units (metres, radians) and trusted
downstream.  Every user mistake raises :class:`~scenarios.errors.InputError`
with a one-line message naming the file and the row (line number) or key.

Readers and writers
-------------------
:func:`read_sensors` / :func:`write_sensors`
    The sensors file (CONTRACT.md section 3), via :func:`sensors_from_dict`
    / :func:`sensors_to_dict`.  :func:`parse_sensor_table`,
    :func:`parse_frame` and :func:`resolve_origin` validate single pieces
    and are meant for reuse by other TOML readers (the scenario files).
:func:`read_plots` / :func:`write_plots`
    The plots table, CSV or Parquet (CONTRACT.md section 4), into a
    :class:`PlotTable`; :func:`column_labels` for ``--associate-by``.
:func:`write_result_json` / :func:`read_result_json`
    The estimate JSON (``result.json``, ``truth.json``).
:func:`write_history_csv` / :func:`read_history_csv`
    The estimate history (``--history``, ``truth_history.csv``).

Units at every file boundary are metres, seconds and degrees.
"""

from __future__ import annotations

import difflib
import io
import json
import math
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import tomli_w
from numpy.typing import NDArray

from scenarios.errors import InputError
from tracker.measurement import wrap_azimuth_deg
from tracker.plots import PlotArrays
from tracker.sensors import COMPONENTS, Sensor, SensorSet, make_sensor

__all__ = [
    "HISTORY_COLUMNS",
    "PLOT_COLUMNS_REQUIRED",
    "SENSOR_KEYS",
    "PlotTable",
    "column_labels",
    "parse_frame",
    "parse_sensor_table",
    "read_history_csv",
    "read_plots",
    "read_result_json",
    "read_sensors",
    "resolve_origin",
    "sensors_from_dict",
    "sensors_to_dict",
    "write_history_csv",
    "write_plots",
    "write_result_json",
    "write_sensors",
]

PathArg = str | PathLike[str]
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
)
_TOP_KEYS = ("frame", "sensor")
_FRAME_KEYS = ("origin",)
_GEODETIC_KEYS = ("lat", "lon", "alt")
_MEASURES_3D = frozenset(COMPONENTS)
_MEASURES_2D = frozenset(COMPONENTS[:2])

#: Columns every plots table must have.
PLOT_COLUMNS_REQUIRED: tuple[str, ...] = ("time", "sensor", "range", "azimuth")

#: Columns of the estimate history CSV, in order.
HISTORY_COLUMNS: tuple[str, ...] = (
    "time",
    "sensor",
    "range",
    "azimuth",
    "elevation",
    "sigma_range",
    "sigma_azimuth",
    "sigma_elevation",
)

# pandas' default NA strings; the ``sensor`` column uses only "" so that a
# sensor may be called "NA" or "None".
_NA_STRINGS = [
    "",
    "#N/A",
    "#N/A N/A",
    "#NA",
    "-1.#IND",
    "-1.#QNAN",
    "-NaN",
    "-nan",
    "1.#IND",
    "1.#QNAN",
    "<NA>",
    "N/A",
    "NA",
    "NULL",
    "NaN",
    "None",
    "n/a",
    "nan",
    "null",
]
_STRING_COLUMNS = ("sensor",)


# --------------------------------------------------------------------------
# small shared helpers
# --------------------------------------------------------------------------


def _source(path: PathArg) -> str:
    """The file name as it appears in messages (the path as given)."""
    return str(path)


def _read_bytes(path: PathArg) -> bytes:
    src = _source(path)
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError(f"{src}: no such file", path=src) from None
    except IsADirectoryError:
        raise InputError(f"{src}: is a directory, not a file", path=src) from None
    except OSError as err:
        raise InputError(f"{src}: cannot read file ({err.strerror or err})", path=src) from None


def _write_text(path: PathArg, text: str) -> None:
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as err:
        src = _source(path)
        raise InputError(f"{src}: cannot write file ({err.strerror or err})", path=src) from None


def _show(v: Any) -> str:
    """``repr`` of a value for a message, without numpy's ``np.float64(...)`` wrapper."""
    if isinstance(v, np.generic):
        v = v.item()
    return repr(v)


def _describe(v: Any) -> str:
    """What a wrong-typed TOML/JSON value is, for a message."""
    if isinstance(v, bool):
        return f"boolean {str(v).lower()}"
    if isinstance(v, str):
        return f"string {v!r}"
    if isinstance(v, Mapping):
        return "a table"
    if isinstance(v, list | tuple):
        return "an array"
    if v is None:
        return "null"
    return f"{type(v).__name__} {v!r}"


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _suggest(key: str, allowed: Iterable[str]) -> str:
    close = difflib.get_close_matches(key, list(allowed), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_keys(
    table: Mapping[str, Any], allowed: Iterable[str], where: str, prefix: str = ""
) -> None:
    allowed = tuple(allowed)
    for key in table:
        if key not in allowed:
            full = [prefix + a for a in allowed]
            raise InputError(
                f"{where}: unknown key {prefix + key!r}{_suggest(prefix + key, full)}", key=key
            )


def _number(
    v: Any,
    where: str,
    key: str,
    *,
    positive: bool = False,
    lo: float | None = None,
    hi: float | None = None,
) -> float:
    """A finite TOML number (int or float, not bool), optionally > 0 or in [lo, hi]."""
    if not _is_number(v):
        raise InputError(f"{where}: {key} must be a number (got {_describe(v)})", key=key)
    x = float(v)
    if not math.isfinite(x):
        raise InputError(f"{where}: {key} must be finite (got {x!r})", key=key)
    if positive and x <= 0.0:
        raise InputError(f"{where}: {key} must be > 0 (got {x!r})", key=key)
    if lo is not None and hi is not None and not lo <= x <= hi:
        raise InputError(f"{where}: {key} must be in [{lo:g}, {hi:g}] (got {x!r})", key=key)
    return x


def _vector3(v: Any, where: str, key: str) -> tuple[float, float, float]:
    if not isinstance(v, list | tuple) or len(v) != 3:
        got = f"{len(v)} values" if isinstance(v, list | tuple) else _describe(v)
        raise InputError(f"{where}: {key} must be an array of 3 numbers (got {got})", key=key)
    x, y, z = (_number(c, where, f"{key}[{k}]") for k, c in enumerate(v))
    return (x, y, z)


def _table(v: Any, where: str, key: str) -> Mapping[str, Any]:
    if not isinstance(v, Mapping):
        raise InputError(f"{where}: {key} must be a table (got {_describe(v)})", key=key)
    return v


# --------------------------------------------------------------------------
# sensors file (CONTRACT.md section 3)
# --------------------------------------------------------------------------


def _parse_geodetic(v: Any, where: str, key: str) -> Origin:
    """``{lat, lon, alt}`` (degrees, metres; alt optional, default 0)."""
    tbl = _table(v, where, key)
    _check_keys(tbl, _GEODETIC_KEYS, where, prefix=f"{key}.")
    for k in ("lat", "lon"):
        if k not in tbl:
            raise InputError(f"{where}: {key} needs '{k}'", key=f"{key}.{k}")
    lat = _number(tbl["lat"], where, f"{key}.lat", lo=-90.0, hi=90.0)
    lon = _number(tbl["lon"], where, f"{key}.lon", lo=-180.0, hi=180.0)
    alt = _number(tbl.get("alt", 0.0), where, f"{key}.alt")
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
    tbl = _table(value, where, key)
    _check_keys(tbl, _FRAME_KEYS, where, prefix=f"{key}.")
    if "origin" not in tbl:
        return None
    return _parse_geodetic(tbl["origin"], where, f"{key}.origin")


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
    return _parse_geodetic(sensor_tables[0]["site"], f"{where}: {name(0)}", "site")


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
        own origin (as in :func:`tracker.sensors.make_sensor`).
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
        not > 0, ``reference`` not a boolean, ``period`` not > 0.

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
        raise InputError(f"{where}: must be a table (got {_describe(table)})")
    tbl = table
    # -- id first, so that later messages can name the sensor
    if "id" not in tbl:
        raise InputError(f"{where}: missing key 'id'", key="id")
    sid = tbl["id"]
    if not isinstance(sid, str) or not sid.strip():
        raise InputError(f"{where}: id must be a non-empty string (got {_describe(sid)})", key="id")
    if sid != sid.strip():
        raise InputError(f"{where}: id {sid!r} must not start or end with whitespace", key="id")
    w = f"{where} {sid!r}"
    _check_keys(tbl, SENSOR_KEYS + extra_keys, w)

    # -- where it is
    has_pos, has_site = "position" in tbl, "site" in tbl
    if has_pos and has_site:
        raise InputError(f"{w}: give either 'position' or 'site', not both", key="position")
    if not (has_pos or has_site):
        raise InputError(f"{w}: needs 'position' (metres, common frame) or 'site'", key="position")
    position = _vector3(tbl["position"], w, "position") if has_pos else None
    site = _parse_geodetic(tbl["site"], w, "site") if has_site else None
    orientation = _vector3(tbl.get("orientation", [0.0, 0.0, 0.0]), w, "orientation")

    # -- what it measures, and how noisily
    measures = tbl.get("measures", list(COMPONENTS))
    if not isinstance(measures, list | tuple) or not all(isinstance(m, str) for m in measures):
        raise InputError(
            f"{w}: measures must be an array of strings (got {_describe(measures)})",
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
    sig_tbl = _table(tbl["sigma"], w, "sigma")
    _check_keys(sig_tbl, COMPONENTS, w, prefix="sigma.")
    needed = COMPONENTS if is_3d else COMPONENTS[:2]
    for comp in needed:
        if comp not in sig_tbl:
            raise InputError(f"{w}: sigma needs '{comp}'", key=f"sigma.{comp}")
    if not is_3d and "elevation" in sig_tbl:
        raise InputError(
            f"{w}: sigma.elevation given but the sensor is 2-D (measures has no 'elevation')",
            key="sigma.elevation",
        )
    sigma = {c: _number(sig_tbl[c], w, f"sigma.{c}", positive=True) for c in needed}

    # -- flags
    ref = tbl.get("reference", False)
    if not isinstance(ref, bool):
        raise InputError(
            f"{w}: reference must be true or false (got {_describe(ref)})", key="reference"
        )
    period = tbl.get("period")
    if period is not None:
        period = _number(period, w, "period", positive=True)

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
        )
    except (ValueError, ArithmeticError) as err:  # pragma: no cover - validated above
        raise InputError(f"{w}: {err}") from None
    return replace(sensor, extra=dict(extras)), extras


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
        raise InputError(f"{source}: must be a TOML document (got {_describe(data)})")
    _check_keys(data, _TOP_KEYS, source)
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

    sensors: list[Sensor] = []
    seen: dict[str, int] = {}
    for k, tbl in enumerate(tables):
        s, _ = parse_sensor_table(tbl, f"{source}: sensor[{k}]", origin)
        if s.id in seen:
            raise InputError(
                f"{source}: sensor[{k}]: duplicate id {s.id!r} (also sensor[{seen[s.id]}])",
                key="id",
            )
        seen[s.id] = k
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
        Missing/unreadable file, TOML syntax error (with its line and
        column), or any validation rule (see :func:`sensors_from_dict`).
    """
    src = _source(path)
    raw = _read_bytes(path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise InputError(f"{src}: not UTF-8 text (byte {err.start})", path=src) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"{src}: TOML syntax error: {err}", path=src) from None
    return sensors_from_dict(data, src, reference)


def _sensor_dict(s: Sensor) -> dict[str, Any]:
    d: dict[str, Any] = {"id": s.id}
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
    d["reference"] = bool(s.reference)
    if s.period is not None:
        d["period"] = float(s.period)
    return d


def sensors_to_dict(sensors: SensorSet) -> dict[str, Any]:
    """The sensors-file document of a :class:`SensorSet` (degrees, metres).

    A sensor given geodetically is written with its ``site``, otherwise with
    its common-frame ``position``; ``[frame] origin`` is written when the set
    has one.  ``Sensor.extra`` is not written.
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
    _write_text(path, tomli_w.dumps(sensors_to_dict(sensors)))


# --------------------------------------------------------------------------
# plots table (CONTRACT.md section 4)
# --------------------------------------------------------------------------

_PLOT_FORMATS = {".csv": "csv", ".parquet": "parquet", ".pq": "parquet"}


def _table_format(path: PathArg) -> str:
    ext = Path(path).suffix.lower()
    try:
        return _PLOT_FORMATS[ext]
    except KeyError:
        src = _source(path)
        raise InputError(
            f"{src}: unknown table format {ext or '(no extension)'!r}: use .csv, .parquet or .pq",
            path=src,
        ) from None


@dataclass(frozen=True, eq=False)
class PlotTable:
    """A validated plots table.

    Attributes
    ----------
    source : str
        The file name, for messages.
    frame : pandas.DataFrame
        The table as read: every row and column (extras carried through
        untouched, original order).  The ``sensor`` column of a CSV is read
        as strings.
    arrays : tracker.plots.PlotArrays
        The *valid* rows only, in file order, in computation units: range
        (m), azimuth (rad, wrapped to ``[0, 2 pi)``), elevation (rad; NaN
        for 2-D sensors), altitude (m, NaN when absent), ``row`` = line
        number.
    valid : ndarray of bool, shape (len(frame),)
        Which rows of ``frame`` are in ``arrays``.
    line : ndarray of int, shape (len(frame),)
        Each row's line number in the file (header = line 1; for Parquet,
        row position + 2).
    rejected : list of dict
        ``{"row": line, "reason": str}`` per invalid row (only with
        ``skip_invalid``; otherwise invalid rows raise).
    plot_id : ndarray, shape (n_valid,)
        Ids of the valid rows: the ``plot_id`` column when present, else the
        line number.
    labels : ndarray of int or None
        With ``label_column``: integer codes of that column for the valid
        rows (see :func:`column_labels`).
    """

    source: str
    frame: pd.DataFrame
    arrays: PlotArrays
    valid: NDArray[np.bool_]
    line: NDArray[np.int64]
    rejected: list[dict[str, Any]]
    plot_id: NDArray[Any]
    labels: NDArray[np.int64] | None = None

    def __len__(self) -> int:
        """Number of valid plots."""
        return len(self.arrays)


def _csv_line_numbers(raw: bytes, n_rows: int) -> NDArray[np.int64]:
    """File line numbers (1-based) of the data rows of a CSV read by pandas.

    pandas skips blank (whitespace-only) lines; the numbers here skip them
    too so that messages point at the right line.  Multi-line quoted fields
    are not tracked: if the count does not match, rows are numbered by
    position (+2).
    """
    fallback = np.arange(n_rows, dtype=np.int64) + 2
    n_lines = raw.count(b"\n") + (0 if raw.endswith(b"\n") or not raw else 1)
    if n_lines == n_rows + 1 and raw.count(b"\r") == raw.count(b"\r\n"):
        return fallback  # no blank lines: the common, fast case
    nonblank = np.array(
        [k + 1 for k, ln in enumerate(raw.splitlines()) if ln.strip()], dtype=np.int64
    )
    if len(nonblank) == n_rows + 1:
        return nonblank[1:]
    return fallback


def _read_csv_table(raw: bytes, src: str) -> tuple[pd.DataFrame, NDArray[np.int64]]:
    """Read CSV bytes with string ``sensor`` ids; returns the frame and line numbers."""
    try:
        header = pd.read_csv(io.BytesIO(raw), nrows=0, skipinitialspace=True).columns
        na = {c: ([""] if c in _STRING_COLUMNS else _NA_STRINGS) for c in header}
        dtype = {c: str for c in _STRING_COLUMNS if c in header}
        df = pd.read_csv(
            io.BytesIO(raw),
            dtype=dtype,
            skipinitialspace=True,
            keep_default_na=False,
            na_values=na,
        )
    except pd.errors.EmptyDataError:
        raise InputError(f"{src}: the file is empty (no header line)", path=src) from None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as err:
        raise InputError(f"{src}: cannot parse CSV: {err}", path=src) from None
    return df, _csv_line_numbers(raw, len(df))


def _read_any_table(path: PathArg) -> tuple[pd.DataFrame, NDArray[np.int64]]:
    src = _source(path)
    fmt = _table_format(path)
    raw = _read_bytes(path)
    if fmt == "csv":
        return _read_csv_table(raw, src)
    try:
        df = pd.read_parquet(io.BytesIO(raw))
    except Exception as err:  # pyarrow raises many types for a bad file
        raise InputError(f"{src}: cannot read Parquet: {err}", path=src) from None
    df = df.reset_index(drop=True) if not isinstance(df.index, pd.RangeIndex) else df
    return df, np.arange(len(df), dtype=np.int64) + 2


def _strings(series: pd.Series) -> tuple[NDArray[np.object_], NDArray[np.bool_]]:
    """A column as Python strings (``None`` where missing) and its missing mask.

    Integer columns (Parquet) become ``"1"``, ``"2"``...; integral floats
    likewise, so that sensor ids ``"1"`` match.
    """
    missing = series.isna().to_numpy()
    if pd.api.types.is_float_dtype(series.dtype):
        vals = series.to_numpy(dtype=float, na_value=np.nan)
        fin = vals[~missing]
        if np.all(fin == np.round(fin)):
            series = series.astype("Int64")
    all_str = pd.api.types.infer_dtype(series, skipna=True) in ("string", "empty")
    out = np.where(missing, None, series.astype(object).to_numpy())
    if not all_str:  # mixed objects (Parquet): format the non-strings
        needs = ~missing & np.array([not isinstance(v, str) for v in out], dtype=bool)
        out[needs] = [str(v) for v in out[needs]]
    return out, missing


@dataclass(frozen=True)
class _NumCol:
    """A numeric column: float values, missing and not-a-number masks, raw values."""

    name: str
    values: NDArray[np.float64]
    missing: NDArray[np.bool_]
    notnum: NDArray[np.bool_]
    raw: pd.Series

    @property
    def finite(self) -> NDArray[np.bool_]:
        return np.isfinite(self.values)

    def problem(self, i: int, allow_missing: bool = False) -> str | None:
        """Why row ``i`` is not a usable number (``None`` when it is)."""
        if self.missing[i]:
            return None if allow_missing else f"{self.name} is empty"
        if self.notnum[i]:
            return f"{self.name} is not a number ({_show(self.raw.iloc[i])})"
        v = float(self.values[i])
        if not math.isfinite(v):
            return f"{self.name} must be finite (got {v!r})"
        return None


def _num_col(df: pd.DataFrame, name: str, src: str) -> _NumCol:
    s = df[name]
    if (
        pd.api.types.is_bool_dtype(s.dtype)
        or pd.api.types.is_datetime64_any_dtype(s.dtype)
        or (pd.api.types.is_timedelta64_dtype(s.dtype))
    ):
        raise InputError(
            f"{src}: column {name!r} must hold numbers (got {s.dtype})", path=src, key=name
        )
    missing = s.isna().to_numpy()
    if pd.api.types.is_numeric_dtype(s.dtype):
        vals = s.to_numpy(dtype=float, na_value=np.nan)
        notnum = np.zeros(len(s), dtype=bool)
    else:
        conv = pd.to_numeric(s, errors="coerce")
        vals = conv.to_numpy(dtype=float, na_value=np.nan)
        notnum = np.isnan(vals) & ~missing
    return _NumCol(name, vals, missing, notnum, s)


def _check_label_column(frame: pd.DataFrame, column: str, src: str, allow_truth: bool) -> None:
    if column.startswith("truth_") and not allow_truth:
        raise InputError(
            f"{src}: column {column!r} is ground truth, for evaluation only "
            "(CONTRACT.md section 4): it cannot be used for association",
            path=src,
            key=column,
        )
    if column not in frame.columns:
        raise InputError(
            f"{src}: no column {column!r} to associate by (columns: {', '.join(frame.columns)})",
            path=src,
            key=column,
        )


def read_plots(
    path: PathArg,
    sensors: SensorSet,
    skip_invalid: bool = False,
    label_column: str | None = None,
    allow_truth: bool = False,
) -> PlotTable:
    """Read and validate a plots table (CONTRACT.md section 4).

    CSV or Parquet by extension (``.csv``; ``.parquet`` or ``.pq``).  Rows
    need not be sorted; the output keeps file order.

    Parameters
    ----------
    path : str or path-like
        The table.
    sensors : SensorSet
        The sensors its ``sensor`` column refers to (by id, compared as
        strings).
    skip_invalid : bool
        ``False`` (default): the first unusable row raises.  ``True``: every
        unusable row is left out of ``arrays`` and listed in ``rejected``
        with its line number and reason (the CLI's ``--skip-invalid``).
    label_column : str, optional
        Column giving the association (``--associate-by``): it becomes a
        required field (an empty value makes the row unusable) and its
        integer codes are returned in ``labels``.
    allow_truth : bool
        Allow ``label_column`` to be a ``truth_*`` column (oracle
        association, for evaluation only).

    Returns
    -------
    PlotTable

    Raises
    ------
    InputError
        Missing file, unknown extension, unreadable table, a required column
        missing (``elevation`` only when some row belongs to a 3-D sensor),
        no data rows, duplicate ``plot_id``, every row rejected, or -- without
        ``skip_invalid`` -- the first unusable row: unknown or empty sensor;
        empty, non-numeric or non-finite time, range, azimuth (or elevation
        of a 3-D sensor); range <= 0; elevation outside [-90, 90]; altitude
        non-numeric or infinite; empty ``plot_id`` or label.

    Notes
    -----
    Azimuths in any range are wrapped to ``[0, 360)`` degrees.  The
    ``elevation`` of a 2-D sensor's row is ignored (stored as NaN), whatever
    it holds.  ``altitude`` may be empty (NaN).  CSV values may have spaces
    after the commas.  Validation is vectorised; messages are built only for
    rejected rows.
    """
    src = _source(path)
    df, line = _read_any_table(path)

    # -- file-level checks
    for col in PLOT_COLUMNS_REQUIRED:
        if col not in df.columns:
            raise InputError(
                f"{src}: missing required column {col!r} "
                f"(columns: {', '.join(map(str, df.columns))})",
                path=src,
                key=col,
            )
    if len(df) == 0:
        raise InputError(f"{src}: the table has no plots (no data rows)", path=src)
    if label_column is not None:
        _check_label_column(df, label_column, src, allow_truth)

    sensor_str, sensor_missing = _strings(df["sensor"])
    index_of = {sid: k for k, sid in enumerate(sensors.ids)}
    sidx = pd.Series(sensor_str, dtype=object).map(index_of).to_numpy(dtype=float, na_value=np.nan)
    sensor_unknown = np.isnan(sidx) & ~sensor_missing
    known = ~np.isnan(sidx)
    sidx_int = np.where(known, sidx, 0).astype(np.int64)
    row_3d = known & sensors.is_3d[sidx_int]

    if "elevation" not in df.columns and row_3d.any():
        names = sorted({sensors.ids[k] for k in np.unique(sidx_int[row_3d])})
        raise InputError(
            f"{src}: missing column 'elevation' (needed by the 3-D sensors "
            f"{', '.join(map(repr, names))})",
            path=src,
            key="elevation",
        )

    if "plot_id" in df.columns:
        pid = df["plot_id"]
        pid_missing = pid.isna().to_numpy()
        dup = pid.duplicated(keep="first").to_numpy() & ~pid_missing
        if dup.any():
            i = int(np.argmax(dup))
            j = int(np.argmax((pid == pid.iloc[i]).to_numpy()))
            raise InputError(
                f"{src}: line {line[i]}: duplicate plot_id {_show(pid.iloc[i])} "
                f"(first at line {line[j]})",
                path=src,
                line=int(line[i]),
                key="plot_id",
            )
    else:
        pid_missing = np.zeros(len(df), dtype=bool)

    # -- row-level checks, vectorised
    t = _num_col(df, "time", src)
    r = _num_col(df, "range", src)
    a = _num_col(df, "azimuth", src)
    e = _num_col(df, "elevation", src) if "elevation" in df.columns else None
    h = _num_col(df, "altitude", src) if "altitude" in df.columns else None
    lab_missing = (
        df[label_column].isna().to_numpy()
        if label_column is not None
        else np.zeros(len(df), dtype=bool)
    )

    with np.errstate(invalid="ignore"):
        r_nonpos = r.finite & (r.values <= 0.0)
        e_bad = np.zeros(len(df), dtype=bool)
        e_out = np.zeros(len(df), dtype=bool)
        if e is not None:
            e_bad = row_3d & ~e.finite
            e_out = row_3d & e.finite & (np.abs(e.values) > 90.0)
        h_bad = (h.notnum | np.isinf(h.values)) if h is not None else np.zeros(len(df), dtype=bool)
    bad = (
        sensor_missing
        | sensor_unknown
        | ~t.finite
        | ~r.finite
        | r_nonpos
        | ~a.finite
        | e_bad
        | e_out
        | h_bad
        | pid_missing
        | lab_missing
    )

    def reasons(i: int) -> str:
        out: list[str] = []
        if sensor_missing[i]:
            out.append("sensor is empty")
        elif sensor_unknown[i]:
            out.append(f"unknown sensor {sensor_str[i]!r}")
        for col in (t, r, a):
            p = col.problem(i)
            if p:
                out.append(p)
        if r_nonpos[i]:
            out.append(f"range must be > 0 (got {float(r.values[i])!r})")
        if e is not None and e_bad[i]:
            out.append(e.problem(i) or "elevation is empty")
        if e is not None and e_out[i]:
            out.append(f"elevation must be in [-90, 90] degrees (got {float(e.values[i])!r})")
        if h is not None and h_bad[i]:
            out.append(h.problem(i, allow_missing=True) or "altitude is invalid")
        if pid_missing[i]:
            out.append("plot_id is empty")
        if lab_missing[i]:
            out.append(f"{label_column} is empty")
        return "; ".join(out)

    rejected: list[dict[str, Any]] = []
    if bad.any():
        bad_idx = np.flatnonzero(bad)
        if not skip_invalid:
            i = int(bad_idx[0])
            raise InputError(f"{src}: line {line[i]}: {reasons(i)}", path=src, line=int(line[i]))
        rejected = [{"row": int(line[i]), "reason": reasons(int(i))} for i in bad_idx]
        if len(rejected) == len(df):
            first = rejected[0]
            raise InputError(
                f"{src}: no usable plots: all {len(df)} rows rejected "
                f"(first: line {first['row']}: {first['reason']})",
                path=src,
            )
    valid = ~bad

    # -- arrays of the valid rows, in computation units
    az = np.radians(wrap_azimuth_deg(a.values[valid]))
    az[az >= 2.0 * np.pi] = 0.0
    el = np.full(int(valid.sum()), np.nan)
    if e is not None:
        v3 = row_3d[valid]
        el[v3] = np.radians(e.values[valid][v3])
    z = np.column_stack((r.values[valid], az, el))
    alt = h.values[valid] if h is not None else np.full(len(z), np.nan)
    arrays = PlotArrays(
        time=t.values[valid].copy(),
        sensor=sidx_int[valid],
        z=z,
        altitude=np.asarray(alt, dtype=float).copy(),
        row=line[valid].copy(),
    )
    plot_id = df["plot_id"].to_numpy()[valid] if "plot_id" in df.columns else line[valid].copy()
    labels = None
    if label_column is not None:
        labels = pd.factorize(df[label_column].to_numpy()[valid])[0].astype(np.int64)
    return PlotTable(
        source=src,
        frame=df,
        arrays=arrays,
        valid=valid,
        line=line,
        rejected=rejected,
        plot_id=plot_id,
        labels=labels,
    )


def column_labels(table: PlotTable, column: str, allow_truth: bool = False) -> NDArray[np.int64]:
    """Integer codes of ``column`` for the valid plots (``--associate-by COLUMN``).

    Plots with equal values get equal codes (``0, 1, 2, ...`` in order of
    first appearance); the codes line up with ``table.arrays``.

    Parameters
    ----------
    table : PlotTable
        From :func:`read_plots`.
    column : str
        Any column of the table, e.g. a Mode S address or track number.
    allow_truth : bool
        Allow a ``truth_*`` column (oracle association, evaluation only).

    Returns
    -------
    ndarray of int, shape (n_valid,)

    Raises
    ------
    InputError
        The column is missing, is a ``truth_*`` column (unless
        ``allow_truth``), or is empty in a valid row (naming its line; to
        reject such rows instead, pass ``label_column`` to
        :func:`read_plots` with ``skip_invalid``).
    """
    _check_label_column(table.frame, column, table.source, allow_truth)
    vals = table.frame[column].to_numpy()[table.valid]
    missing = pd.isna(vals)
    if np.any(missing):
        ln = int(table.line[table.valid][np.argmax(missing)])
        raise InputError(
            f"{table.source}: line {ln}: {column} is empty (needed to associate by it)",
            path=table.source,
            line=ln,
            key=column,
        )
    return pd.factorize(vals)[0].astype(np.int64)


def write_plots(df: pd.DataFrame, path: PathArg) -> None:
    """Write a plots table as CSV or Parquet (by extension), without the index.

    Floats are written with full (round-trip) precision; NaN is written as an
    empty CSV cell.
    """
    fmt = _table_format(path)
    try:
        if fmt == "csv":
            df.to_csv(path, index=False)
        else:
            df.to_parquet(path, index=False)
    except OSError as err:
        src = _source(path)
        raise InputError(f"{src}: cannot write file ({err.strerror or err})", path=src) from None


# --------------------------------------------------------------------------
# results: estimate JSON and history CSV (CONTRACT.md section 5)
# --------------------------------------------------------------------------

_RESULT_KEYS = ("reference", "estimator", "biases", "plots_used", "rejected")


def _clean_number(v: Any, what: str) -> float | None:
    """A JSON number or ``None``: NaN/inf and ``None`` become ``None``."""
    if v is None:
        return None
    if isinstance(v, bool | np.bool_) or not isinstance(v, int | float | np.integer | np.floating):
        raise TypeError(f"{what} must be a number or None (got {type(v).__name__})")
    x = float(v)
    return x if math.isfinite(x) else None


def _jsonable(obj: Any, what: str) -> Any:
    """``obj`` as plain JSON data (numpy scalars/arrays unpacked, NaN -> null)."""
    if isinstance(obj, np.ndarray):
        obj = obj.tolist()
    if isinstance(obj, np.generic):
        obj = obj.item()
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v, f"{what}.{k}") for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v, f"{what}[{k}]") for k, v in enumerate(obj)]
    raise TypeError(f"{what}: cannot write {type(obj).__name__} to JSON")


def _clean_bias(sid: str, b: Mapping[str, Any]) -> dict[str, Any]:
    if not isinstance(b, Mapping):
        raise TypeError(f"biases[{sid!r}] must be a mapping")
    unknown = set(b) - {*COMPONENTS, "sigma"}
    if unknown:
        raise ValueError(f"biases[{sid!r}]: unknown keys {sorted(unknown)}")
    for k in ("range", "azimuth", "sigma"):
        if k not in b:
            raise ValueError(f"biases[{sid!r}] needs {k!r}")
    sig = b["sigma"]
    if not isinstance(sig, Mapping):
        raise TypeError(f"biases[{sid!r}]['sigma'] must be a mapping")
    if set(sig) - set(COMPONENTS) or not {"range", "azimuth"} <= set(sig):
        raise ValueError(f"biases[{sid!r}]['sigma'] needs keys range, azimuth[, elevation]")
    out: dict[str, Any] = {
        c: _clean_number(b.get(c), f"biases[{sid!r}][{c!r}]") for c in COMPONENTS
    }
    out["sigma"] = {
        c: _clean_number(sig.get(c), f"biases[{sid!r}]['sigma'][{c!r}]") for c in COMPONENTS
    }
    return out


def write_result_json(
    path: PathArg,
    reference: str,
    estimator: str,
    biases: Mapping[str, Mapping[str, Any]],
    plots_used: int,
    rejected: Sequence[Mapping[str, Any]],
    extra: Mapping[str, Any] | None = None,
) -> None:
    """Write the estimate JSON (CONTRACT.md section 5) -- also ``truth.json``.

    Parameters
    ----------
    path : str or path-like
        Output file.
    reference : str
        Reference sensor id; must be a key of ``biases``.
    estimator : str
        Estimator name (``ls``, ``gls``, ``ekf``, ... or ``truth``).
    biases : mapping
        ``{sensor_id: {"range": m, "azimuth": deg, "elevation": deg or None,
        "sigma": {"range": m, "azimuth": deg, "elevation": deg or None}}}``.
        ``elevation`` may be omitted (2-D sensor: written as ``null``).  NaN
        and inf are written as ``null`` (an undetermined component), never
        as NaN.
    plots_used : int
        Number of plots used.
    rejected : sequence of mapping
        ``{"row": line, "reason": str}`` (e.g. ``PlotTable.rejected``).
    extra : mapping, optional
        More top-level keys (the contract allows additions); must not clash
        with the schema's keys.

    Raises
    ------
    TypeError, ValueError
        The arguments do not fit the schema (a programming error, not user
        input).
    InputError
        The file cannot be written.
    """
    if not isinstance(reference, str) or reference not in biases:
        raise ValueError(f"reference {reference!r} must be a sensor id present in biases")
    if isinstance(plots_used, bool) or not isinstance(plots_used, int | np.integer):
        raise TypeError("plots_used must be an int")
    if plots_used < 0:
        raise ValueError("plots_used must be >= 0")
    rej = []
    for k, item in enumerate(rejected):
        if not isinstance(item, Mapping) or set(item) != {"row", "reason"}:
            raise ValueError(f"rejected[{k}] must be {{'row': int, 'reason': str}}")
        rej.append({"row": int(item["row"]), "reason": str(item["reason"])})
    doc: dict[str, Any] = {
        "reference": reference,
        "estimator": str(estimator),
        "biases": {str(sid): _clean_bias(str(sid), b) for sid, b in biases.items()},
        "plots_used": int(plots_used),
        "rejected": rej,
    }
    for k, v in (extra or {}).items():
        if k in doc:
            raise ValueError(f"extra key {k!r} clashes with the schema")
        doc[str(k)] = _jsonable(v, str(k))
    _write_text(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")


def _json_number(v: Any, src: str, key: str, nonneg: bool = False) -> float | None:
    if v is None:
        return None
    if not _is_number(v):
        raise InputError(f"{src}: {key} must be a number or null (got {_describe(v)})", key=key)
    x = float(v)
    if nonneg and x < 0.0:
        raise InputError(f"{src}: {key} must be >= 0 (got {x!r})", key=key)
    return x


def read_result_json(path: PathArg) -> dict[str, Any]:
    """Read and validate an estimate JSON (``result.json`` or ``truth.json``).

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    dict
        ``{"reference", "estimator", "biases", "plots_used", "rejected", ...}``
        with numbers as floats and ``None`` for null; extra top-level keys and
        extra keys in a sensor's entry are kept as they are.

    Raises
    ------
    InputError
        Missing file, invalid JSON (with line and column; NaN/Infinity are
        not JSON), a missing key, a wrong type, a negative sigma, or a
        reference that is not among the biases.
    """
    src = _source(path)
    raw = _read_bytes(path)

    def no_constants(name: str) -> Any:
        raise InputError(f"{src}: {name} is not valid JSON (write null)", path=src)

    try:
        doc = json.loads(raw.decode("utf-8"), parse_constant=no_constants)
    except UnicodeDecodeError as err:
        raise InputError(f"{src}: not UTF-8 text (byte {err.start})", path=src) from None
    except json.JSONDecodeError as err:
        raise InputError(f"{src}: invalid JSON: {err}", path=src) from None
    if not isinstance(doc, dict):
        raise InputError(f"{src}: must be a JSON object (got {_describe(doc)})", path=src)
    for k in _RESULT_KEYS:
        if k not in doc:
            raise InputError(f"{src}: missing key {k!r}", path=src, key=k)
    for k in ("reference", "estimator"):
        if not isinstance(doc[k], str) or not doc[k]:
            raise InputError(
                f"{src}: {k} must be a non-empty string (got {_describe(doc[k])})",
                path=src,
                key=k,
            )
    pu = doc["plots_used"]
    if not isinstance(pu, int) or isinstance(pu, bool) or pu < 0:
        raise InputError(
            f"{src}: plots_used must be an integer >= 0 (got {_describe(pu)})",
            path=src,
            key="plots_used",
        )
    biases = doc["biases"]
    if not isinstance(biases, dict) or not biases:
        raise InputError(f"{src}: biases must be a non-empty object", path=src, key="biases")
    out_b: dict[str, Any] = {}
    for sid, b in biases.items():
        key = f"biases.{sid}"
        if not isinstance(b, dict):
            raise InputError(f"{src}: {key} must be an object (got {_describe(b)})", key=key)
        for c in (*COMPONENTS, "sigma"):
            if c not in b:
                raise InputError(f"{src}: {key} is missing {c!r}", path=src, key=f"{key}.{c}")
        entry = dict(b)
        for c in COMPONENTS:
            entry[c] = _json_number(b[c], src, f"{key}.{c}")
        sig = b["sigma"]
        if not isinstance(sig, dict):
            raise InputError(
                f"{src}: {key}.sigma must be an object (got {_describe(sig)})", key=f"{key}.sigma"
            )
        _check_keys(sig, COMPONENTS, src, prefix=f"{key}.sigma.")
        for c in COMPONENTS:
            if c not in sig:
                raise InputError(f"{src}: {key}.sigma is missing {c!r}", key=f"{key}.sigma.{c}")
        entry["sigma"] = {
            c: _json_number(sig[c], src, f"{key}.sigma.{c}", nonneg=True) for c in COMPONENTS
        }
        out_b[sid] = entry
    if doc["reference"] not in out_b:
        raise InputError(
            f"{src}: reference {doc['reference']!r} is not among the biases",
            path=src,
            key="reference",
        )
    rej = doc["rejected"]
    if not isinstance(rej, list):
        raise InputError(f"{src}: rejected must be an array", path=src, key="rejected")
    for k, item in enumerate(rej):
        if (
            not isinstance(item, dict)
            or set(item) != {"row", "reason"}
            or not isinstance(item["row"], int)
            or isinstance(item["row"], bool)
            or not isinstance(item["reason"], str)
        ):
            raise InputError(
                f'{src}: rejected[{k}] must be {{"row": int, "reason": string}}',
                path=src,
                key=f"rejected[{k}]",
            )
    out = dict(doc)
    out["biases"] = out_b
    return out


def write_history_csv(path: PathArg, rows: pd.DataFrame | Any) -> None:
    """Write the estimate history CSV (CONTRACT.md section 5).

    Parameters
    ----------
    path : str or path-like
        Output file.
    rows : pandas.DataFrame or anything ``pandas.DataFrame`` accepts
        Exactly the columns :data:`HISTORY_COLUMNS` (any order; written in
        contract order): metres and degrees, one row per non-reference
        sensor per update.  NaN (a 2-D sensor's elevation, an undetermined
        component) is written as an empty cell.

    Raises
    ------
    ValueError
        Columns missing or extra (a programming error).
    InputError
        The file cannot be written.
    """
    df = rows if isinstance(rows, pd.DataFrame) else pd.DataFrame(rows)
    missing = [c for c in HISTORY_COLUMNS if c not in df.columns]
    extra = [c for c in df.columns if c not in HISTORY_COLUMNS]
    if missing or extra:
        raise ValueError(
            f"history columns must be {list(HISTORY_COLUMNS)}: missing {missing}, extra {extra}"
        )
    out = df[list(HISTORY_COLUMNS)].copy()
    out["sensor"] = out["sensor"].astype(str)
    try:
        out.to_csv(path, index=False, na_rep="")
    except OSError as err:
        src = _source(path)
        raise InputError(f"{src}: cannot write file ({err.strerror or err})", path=src) from None


def read_history_csv(path: PathArg) -> pd.DataFrame:
    """Read and validate an estimate history CSV.

    Parameters
    ----------
    path : str or path-like
        The file (``--history`` output or ``truth_history.csv``).

    Returns
    -------
    pandas.DataFrame
        The :data:`HISTORY_COLUMNS` first (``sensor`` as strings, the rest
        floats with NaN for empty cells), then any further columns as read.

    Raises
    ------
    InputError
        Missing file or column; a row with an empty sensor, a non-finite
        time, or a non-numeric value (naming its line).
    """
    src = _source(path)
    if Path(path).suffix.lower() != ".csv":
        raise InputError(f"{src}: a history file must be .csv", path=src)
    raw = _read_bytes(path)
    df, line = _read_csv_table(raw, src)
    for c in HISTORY_COLUMNS:
        if c not in df.columns:
            raise InputError(f"{src}: missing required column {c!r}", path=src, key=c)
    sensor, smiss = _strings(df["sensor"])
    if smiss.any():
        i = int(np.argmax(smiss))
        raise InputError(f"{src}: line {line[i]}: sensor is empty", path=src, line=int(line[i]))
    out = df.copy()
    out["sensor"] = sensor.astype(str) if len(df) else df["sensor"].astype(object)
    for c in HISTORY_COLUMNS[2:] + ("time",):
        col = _num_col(df, c, src)
        check: Callable[[int], str | None] = (
            col.problem if c == "time" else (lambda i, col=col: col.problem(i, True))
        )
        bad = col.notnum | (~col.finite if c == "time" else np.isinf(col.values))
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(
                f"{src}: line {line[i]}: {check(i)}", path=src, line=int(line[i]), key=c
            )
        out[c] = col.values
    rest = [c for c in out.columns if c not in HISTORY_COLUMNS]
    return out[list(HISTORY_COLUMNS) + rest]
