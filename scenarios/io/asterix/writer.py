"""Writing a plots table as an ASTERIX recording (``mudeca simulate --format asterix``).

Each radar plot (a row with a range) becomes a CAT048 record of its sensor's
data source: I010, I140 (``time`` modulo one day), I020 TYP, I040 (range,
azimuth), I090 flight level when the row has an ``altitude`` (metres / 30.48
m per FL), I110 3-D height for 3-D radars (the 4/3-earth altitude of the
plot's range and elevation at the sensor's altitude, the inverse of what
``convert`` does), I220 from ``address`` (from the simulator's ``mode_s`` labels
only in a table without an ``address`` column) and I070 from ``mode3a`` when
those columns hold a value.  I020 TYP is the
row's ``plot_type`` when the table has one; otherwise a plot with an address
is a Mode S roll-call report (``+ PSR`` for a 3-D radar) and one without is a
single PSR detection.  A row with ``lat``/``lon`` and no range is an ADS-B
report: a CAT021 record (I071, I131, I140 from ``alt``, I080, I090 NACp).
North markers (CAT034, with the revolution period in I041) are given per
sensor by the caller.  Records go out in time order (north markers before
plots of the same time), in data blocks of up to :data:`BLOCK_RECORDS`
records of one category and data source.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from mudeca.scenarios.io.asterix.cat021 import Cat021Report, encode_cat021
from mudeca.scenarios.io.asterix.cat034 import NORTH_MARKER, Cat034Message, encode_cat034
from mudeca.scenarios.io.asterix.cat048 import PLOT_TYPES, Cat048Report, encode_cat048
from mudeca.scenarios.io.asterix.fields import EncodeError
from mudeca.scenarios.io.asterix.sources import sensor_source
from mudeca.scenarios.io.asterix.specs import FT, NM, spec
from mudeca.scenarios.io.checks import PathArg, atomic_output
from mudeca.scenarios.io.errors import InputError
from mudeca.tracker.measurement import altitude_from_elevation
from mudeca.tracker.sensors import SensorSet

__all__ = ["BLOCK_RECORDS", "encode_plots", "write_recording"]

#: Most records in one data block.
BLOCK_RECORDS = 64
_TYP_OF = {v: k for k, v in PLOT_TYPES.items()}


Columns = Mapping[str, np.ndarray]


def _cell(frame: Columns, column: str, i: int) -> Any:
    if column not in frame:
        return None
    v = frame[column][i]
    return None if v is None or (not isinstance(v, str) and pd.isna(v)) else v


def _address(frame: Columns, i: int) -> int | None:
    # A table with an ``address`` column says which plots have one (a Mode S radar's, an
    # ADS-B report's); only a table without it takes the simulator's ``mode_s`` labels.
    text = _cell(frame, "address" if "address" in frame else "mode_s", i)
    if text is None:
        return None
    try:
        return int(str(text), 16)
    except ValueError:
        raise EncodeError(f"address must be hexadecimal (got {text!r})") from None


def _finite(v: Any) -> float | None:
    return None if v is None or not np.isfinite(float(v)) else float(v)


def _record(frame: Columns, i: int, sensors: SensorSet, k: int) -> tuple[int, Any]:
    s = sensors[k]
    src = sensor_source(s)
    if src is None:
        raise EncodeError(f"sensor {s.id!r} has no data source (sac, sic)")
    t = float(frame["time"][i])
    address = _address(frame, i)
    mode3a = _cell(frame, "mode3a", i)
    r = _finite(_cell(frame, "range", i))
    if r is None and _finite(_cell(frame, "lat", i)) is not None:
        alt = _finite(_cell(frame, "alt", i))
        nacp = _cell(frame, "nacp", i)
        return 21, encode_cat021(Cat021Report(
            src[0], src[1], t, float(_cell(frame, "lat", i)), float(_cell(frame, "lon", i)),
            None if alt is None else alt / FT, address,
            None if nacp is None else int(nacp), None if mode3a is None else str(mode3a)))
    if r is None:
        raise EncodeError("a radar plot needs a range")
    height = None
    if s.is_3d:
        e = _finite(_cell(frame, "elevation", i))
        if e is None:
            raise EncodeError(f"a plot of the 3-D radar {s.id!r} needs an elevation")
        height = float(altitude_from_elevation(r, np.radians(e), s.altitude)) / FT
    alt = _finite(_cell(frame, "altitude", i))
    typ_text = _cell(frame, "plot_type", i)
    if typ_text is not None:
        if typ_text not in _TYP_OF:
            raise EncodeError(f"unknown plot_type {typ_text!r} (one of {', '.join(_TYP_OF)})")
        typ = _TYP_OF[typ_text]
    else:
        typ = (7 if s.is_3d else 5) if address is not None else 1
    return 48, encode_cat048(Cat048Report(
        src[0], src[1], t, r / NM, float(frame["azimuth"][i]), typ,
        None if alt is None else alt / FT / 100.0, height, address,
        None if mode3a is None else str(mode3a)))


def encode_plots(
    plots: pd.DataFrame,
    sensors: SensorSet,
    north_markers: Mapping[str, tuple[Sequence[float], float]] | None = None,
    source: str = "plots",
) -> bytes:
    """The ASTERIX bytes of a plots table (and north markers).

    Parameters
    ----------
    plots : pandas.DataFrame
        Columns of the plots table (CONTRACT.md sections 4 and 6): ``time``,
        ``sensor``, ``range``, ``azimuth``, ``elevation`` (3-D radars),
        optional ``altitude``, ``address`` (or ``mode_s``), ``mode3a``,
        ``plot_type``; ADS-B rows ``lat``, ``lon``, ``alt``, ``nacp``.
        Times are seconds of any epoch; each record carries its time modulo
        one day.
    sensors : SensorSet
        Every sensor in ``plots`` must name its data source (``sac``/``sic``,
        see :func:`~mudeca.scenarios.io.asterix.sources.assign_sources`).
    north_markers : mapping, optional
        ``{sensor id: (times, revolution period)}``: a CAT034 north marker per
        time, with the period in I034/041.
    source : str
        The table's name, for messages.

    Returns
    -------
    bytes

    Raises
    ------
    InputError
        A row whose values an item cannot carry (a range beyond 256 NM, a
        sensor without a data source, ...); the message names the row.
    """
    index_of = {sid: k for k, sid in enumerate(sensors.ids)}
    columns = {str(c): plots[c].to_numpy() for c in plots.columns}
    order = np.argsort(plots["time"].to_numpy(dtype=float), kind="stable")
    events: list[tuple[float, int, int, Any]] = []  # (time, 0 marker / 1 plot, row, ...)
    for i in order:
        sid = str(columns["sensor"][i])
        try:
            if sid not in index_of:
                raise EncodeError(f"unknown sensor {sid!r}")
            events.append((float(columns["time"][i]), 1, int(i),
                           _record(columns, int(i), sensors, index_of[sid])))
        except EncodeError as err:
            raise InputError(f"{source}: row {i}: {err}") from None
    for sid, (times, period) in (north_markers or {}).items():
        src = sensor_source(sensors[sid])
        if src is None:
            raise InputError(f"{source}: sensor {sid!r} has no data source (sac, sic)")
        for t in times:
            try:
                rec = encode_cat034(Cat034Message(src[0], src[1], NORTH_MARKER, float(t),
                                                  float(period)))
            except EncodeError as err:
                raise InputError(f"{source}: north marker of {sid!r}: {err}") from None
            events.append((float(t), 0, -1, (34, rec)))
    events.sort(key=lambda e: (e[0], e[1], e[2]))
    return _blocks([(e[3][0], _source_of(e[3][1]), e[3][1]) for e in events])


def _source_of(record: Any) -> tuple[int, int]:
    item = record.get_item("010")
    return (int(item.variation.get_item("SAC").as_uint()),
            int(item.variation.get_item("SIC").as_uint()))


def _blocks(records: list[tuple[int, tuple[int, int], Any]]) -> bytes:
    out: list[bytes] = []
    run: list[Any] = []
    key = None
    for cat, src, rec in records:
        if (cat, src) != key or len(run) >= BLOCK_RECORDS:
            if run:
                out.append(spec(key[0]).create(run).unparse().to_bytes())
            run, key = [], (cat, src)
        run.append(rec)
    if run:
        out.append(spec(key[0]).create(run).unparse().to_bytes())
    return b"".join(out)


def write_recording(path: PathArg, data: bytes) -> None:
    """Write ASTERIX bytes to ``path`` atomically (complete under its name, or not there)."""
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)
