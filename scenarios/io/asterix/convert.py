"""From a decoded recording to the plots table (``mudeca convert``).

Time of day plus the recording's date gives Unix seconds (UTC): the times of
all records, in file order, are unwrapped at midnight (a time of day that
falls by more than half a day from one record to the next is the next day;
one that rises by more than half a day is a late record of the day before),
so ``--date`` is the UTC date of the first record.

CAT048 -> one radar plot per record of a sensor's data source: ``range`` =
rho (m), ``azimuth`` = theta (deg), ``elevation`` (3-D radars) from the I110
3-D height by the 4/3-earth model at the sensor's altitude, ``altitude`` =
the I090 flight level in metres (100 ft per FL: a *pressure* altitude, used
as is by the 2-D radars' 4/3-earth placement, with no QNH or temperature
correction), ``address`` (six hex digits), ``mode3a`` (four octal digits)
and ``plot_type`` (I020 TYP, :data:`~.cat048.PLOT_TYPES`).  CAT021 -> rows of
``lat, lon, alt, nacp`` (and ``address``, ``mode3a``) for sensors of kind
``adsb`` (``kind = "adsb"`` in the sensors file; CAT021 records of other data
sources are skipped as of an unknown data source).  CAT034 north markers ->
each radar's revolution period.
"""

from __future__ import annotations

import datetime as dt
import warnings
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from mudeca.scenarios.io.asterix.cat034 import NORTH_MARKER
from mudeca.scenarios.io.asterix.cat048 import PLOT_TYPES
from mudeca.scenarios.io.asterix.reader import Recording
from mudeca.scenarios.io.asterix.sources import source_map, source_text
from mudeca.scenarios.io.asterix.specs import FT, NM, SECONDS_PER_DAY
from mudeca.scenarios.io.errors import InputError, InputWarning
from mudeca.tracker.measurement import elevation_from_altitude
from mudeca.tracker.sensors import SensorSet

__all__ = ["ADSB_COLUMNS", "CONVERT_COLUMNS", "LISTED_INVALID", "PERIOD_TOLERANCE",
           "ConvertSummary", "recording_to_plots", "summary_lines", "unix_midnight"]

#: Columns of ``convert``'s output, in order (``ADSB_COLUMNS`` follow ``mode3a`` when
#: the output has CAT021 rows).
CONVERT_COLUMNS: tuple[str, ...] = ("time", "sensor", "range", "azimuth", "elevation",
                                    "altitude", "address", "mode3a", "plot_type", "plot_id")
ADSB_COLUMNS: tuple[str, ...] = ("lat", "lon", "alt", "nacp")
#: Malformed data blocks listed one per line in the summary (the rest are counted).
LISTED_INVALID = 20
#: Relative difference between the north markers' period and the sensors file's
#: ``period`` beyond which ``convert`` warns.
PERIOD_TOLERANCE = 0.01


def unix_midnight(date: dt.date) -> float:
    """Unix seconds of 00:00 UTC on ``date``."""
    return float((date - dt.date(1970, 1, 1)).days * SECONDS_PER_DAY)


@dataclass
class ConvertSummary:
    """What ``convert`` made of a recording.

    Attributes
    ----------
    plots : collections.Counter
        Rows written per sensor id.
    skipped : collections.Counter
        Records left out per reason (e.g. ``"CAT048 without a measured
        position (I040)"``).
    unknown_sources : collections.Counter
        Records of data sources not in the sensors file, per ``(category,
        "SAC/SIC")``.
    periods : dict
        Per sensor id with north markers: ``(markers, median period s,
        I034/041 period s or None)``.
    """

    plots: Counter = field(default_factory=Counter)
    skipped: Counter = field(default_factory=Counter)
    unknown_sources: Counter = field(default_factory=Counter)
    periods: dict[str, tuple[int, float | None, float | None]] = field(default_factory=dict)


def _times(rec: Recording, midnight: float) -> dict[int, np.ndarray]:
    """Unix seconds of every record with a time of day, per category (NaN without)."""
    parts = [(c, t["record"].to_numpy(), t["time_of_day"].to_numpy(dtype=float))
             for c, t in rec.tables.items()]
    rec_idx = np.concatenate([p[1] for p in parts]).astype(np.int64)
    tod = np.concatenate([p[2] for p in parts])
    order = np.argsort(rec_idx, kind="stable")
    has = ~np.isnan(tod[order])
    unwrapped = np.full(len(tod), np.nan)
    seq = order[has]
    if seq.size:
        unwrapped[seq] = np.unwrap(tod[seq], period=SECONDS_PER_DAY)
    out, start = {}, 0
    for c, idx, _ in parts:
        out[c] = midnight + unwrapped[start:start + len(idx)]
        start += len(idx)
    return out


def _source_index(table: pd.DataFrame, sources: dict[tuple[int, int], int]) -> np.ndarray:
    """Sensor index per row (-1: no I010, -2: a data source not in the sensors file)."""
    out = np.full(len(table), -2, dtype=np.int64)
    sac, sic = table["sac"].to_numpy(dtype=float), table["sic"].to_numpy(dtype=float)
    for i in range(len(table)):
        if np.isnan(sac[i]) or np.isnan(sic[i]):
            out[i] = -1
        else:
            out[i] = sources.get((int(sac[i]), int(sic[i])), -2)
    return out


def _count_unknown(summary: ConvertSummary, cat: int, table: pd.DataFrame, mask) -> None:
    for sac, sic in zip(table["sac"][mask], table["sic"][mask], strict=True):
        summary.unknown_sources[(cat, source_text(int(sac), int(sic)))] += 1


def _text(values, fmt) -> np.ndarray:
    return np.array([None if v is None or (isinstance(v, float) and np.isnan(v)) else fmt(v)
                     for v in values], dtype=object)


def _radar_rows(rec: Recording, sensors: SensorSet, times: np.ndarray,
                sources: dict, summary: ConvertSummary) -> pd.DataFrame:
    t = rec.tables[48]
    radar = ~sensors.is_adsb
    sidx = _source_index(t, sources)
    sidx = np.where((sidx >= 0) & ~radar[np.maximum(sidx, 0)], -2, sidx)
    _count_unknown(summary, 48, t, sidx == -2)
    rho = t["rho_nm"].to_numpy(dtype=float)
    height = t["height_ft"].to_numpy(dtype=float)
    is3d = np.array([s.is_3d for s in sensors])[np.maximum(sidx, 0)]
    reasons = (
        (sidx == -1, "CAT048 without a data source (I010)"),
        (np.isnan(times), "CAT048 without a time of day (I140)"),
        (np.isnan(rho), "CAT048 without a measured position (I040)"),
        (rho == 0.0, "CAT048 at zero range"),
        (is3d & np.isnan(height), "CAT048 of a 3-D radar without a 3-D height (I110)"),
    )
    keep = sidx >= 0
    for mask, why in reasons:
        hit = keep & mask
        if hit.any():
            summary.skipped[why] += int(hit.sum())
        keep &= ~mask
    t, k = t[keep], sidx[keep]
    r = rho[keep] * NM
    alt_sensor = np.array([s.altitude for s in sensors])[k]
    el = np.full(len(t), np.nan)
    three = is3d[keep]
    if three.any():
        el[three] = np.degrees(elevation_from_altitude(
            r[three], height[keep][three] * FT, alt_sensor[three])[0])
    return pd.DataFrame({
        "time": times[keep], "sensor": np.array(sensors.ids, dtype=object)[k], "range": r,
        "azimuth": t["theta_deg"].to_numpy(dtype=float), "elevation": el,
        "altitude": t["flight_level"].to_numpy(dtype=float) * 100.0 * FT,
        "address": _text(t["address"], lambda v: f"{int(v):06x}"),
        "mode3a": _text(t["mode3a"], str),
        "plot_type": _text(t["typ"], lambda v: PLOT_TYPES[int(v)]),
        "plot_id": t["record"].to_numpy(dtype=np.int64),
    })


def _adsb_rows(rec: Recording, sensors: SensorSet, times: np.ndarray,
               sources: dict, summary: ConvertSummary) -> pd.DataFrame:
    t = rec.tables[21]
    adsb = sensors.is_adsb
    sidx = _source_index(t, sources)
    sidx = np.where((sidx >= 0) & ~adsb[np.maximum(sidx, 0)], -2, sidx)
    _count_unknown(summary, 21, t, sidx == -2)
    lat = t["lat"].to_numpy(dtype=float)
    keep = sidx >= 0
    for mask, why in ((sidx == -1, "CAT021 without a data source (I010)"),
                      (np.isnan(times), "CAT021 without a time (I071 or I073)"),
                      (np.isnan(lat), "CAT021 without a position (I130 or I131)")):
        if (keep & mask).any():
            summary.skipped[why] += int((keep & mask).sum())
        keep &= ~mask
    t, k = t[keep], sidx[keep]
    return pd.DataFrame({
        "time": times[keep], "sensor": np.array(sensors.ids, dtype=object)[k],
        "address": _text(t["address"], lambda v: f"{int(v):06x}"),
        "mode3a": _text(t["mode3a"], str),
        "lat": t["lat"].to_numpy(dtype=float), "lon": t["lon"].to_numpy(dtype=float),
        "alt": t["geometric_height_ft"].to_numpy(dtype=float) * FT,
        "nacp": pd.array(t["nacp"], dtype="Int64"),
        "plot_id": t["record"].to_numpy(dtype=np.int64),
    })


def _north_markers(rec: Recording, sensors: SensorSet, times: np.ndarray,
                   sources: dict, summary: ConvertSummary) -> None:
    t = rec.tables[34]
    sidx = _source_index(t, sources)
    _count_unknown(summary, 34, t, sidx == -2)
    north = (t["message_type"].to_numpy(dtype=float) == NORTH_MARKER) & ~np.isnan(times)
    others = int(((sidx >= 0) & ~north).sum())
    if others:
        summary.skipped["CAT034 other than a timed north marker (not used)"] += others
    for k, s in enumerate(sensors):
        mine = north & (sidx == k)
        if not mine.any():
            continue
        tt = np.sort(times[mine])
        period = float(np.median(np.diff(tt))) if tt.size > 1 else None
        i041 = t["rotation_period"].to_numpy(dtype=float)[mine]
        i041 = i041[~np.isnan(i041)]
        summary.periods[s.id] = (int(mine.sum()), period,
                                 float(np.median(i041)) if i041.size else None)
        if period is not None and s.period is not None and abs(
                period - s.period) > PERIOD_TOLERANCE * s.period:
            warnings.warn(InputWarning(
                f"{rec.source}: sensor {s.id!r}: revolution period from its north markers "
                f"{period:.3f} s disagrees with the sensors file's period {s.period:g} s"),
                stacklevel=2)


def recording_to_plots(rec: Recording, sensors: SensorSet, date: dt.date,
                       sensors_source: str = "the sensors file"
                       ) -> tuple[pd.DataFrame, ConvertSummary]:
    """The plots table of a decoded recording.

    Parameters
    ----------
    rec : Recording
        From :func:`~mudeca.scenarios.io.asterix.reader.read_recording`.
    sensors : SensorSet
        Sensors naming their data sources (``sac``, ``sic``).
    date : datetime.date
        UTC date of the recording's first record.
    sensors_source : str
        The sensors file's name, for messages.

    Returns
    -------
    plots : pandas.DataFrame
        :data:`CONVERT_COLUMNS` (with :data:`ADSB_COLUMNS` when there are
        CAT021 rows), one row per plot, in file order.
    summary : ConvertSummary

    Raises
    ------
    InputError
        No sensor names a data source, or no record gives a plot.

    Warns
    -----
    InputWarning
        A sensor without ``sac``/``sic``; a revolution period from north
        markers that differs from the sensor's ``period`` by more than
        :data:`PERIOD_TOLERANCE`.
    """
    sources = source_map(sensors)
    if not sources:
        raise InputError(f"{sensors_source}: no sensor names its ASTERIX data source: "
                         "add sac = N, sic = N to each [[sensor]]", path=sensors_source)
    for s in sensors:
        if s.extra.get("sac") is None:
            warnings.warn(InputWarning(f"{sensors_source}: sensor {s.id!r} has no sac/sic: no "
                                       "record of the recording can be assigned to it"),
                          stacklevel=2)
    summary = ConvertSummary()
    times = _times(rec, unix_midnight(date))
    _north_markers(rec, sensors, times[34], sources, summary)
    parts = [_radar_rows(rec, sensors, times[48], sources, summary)]
    adsb = _adsb_rows(rec, sensors, times[21], sources, summary)
    columns = list(CONVERT_COLUMNS)
    if len(adsb):
        parts.append(adsb)
        columns[8:8] = ADSB_COLUMNS
    plots = pd.concat([p for p in parts if len(p)] or parts[:1], ignore_index=True)
    plots = plots.reindex(columns=columns).sort_values("plot_id", kind="stable")
    plots = plots.reset_index(drop=True)
    summary.plots.update(plots["sensor"].tolist())
    if plots.empty:
        raise InputError(f"{rec.source}: no plots of the sensors in {sensors_source} "
                         f"({_skip_text(rec, summary) or 'no CAT048 records'})", path=rec.source)
    return plots, summary


def _skip_text(rec: Recording, summary: ConvertSummary) -> str:
    """One line of what was skipped (for the summary and the no-plots error)."""
    parts = []
    by_cat: Counter = Counter()
    for (cat, _), n in summary.unknown_sources.items():
        by_cat[cat] += n
    for cat, n in sorted(by_cat.items(), reverse=True):
        srcs = ", ".join(f"{s}: {m}" for (c, s), m in sorted(summary.unknown_sources.items())
                         if c == cat)
        parts.append(f"{n} CAT{cat:03d} records of data sources not in the sensors file "
                     f"(SAC/SIC {srcs})")
    parts += [f"{n} {why}" for why, n in summary.skipped.items()]
    other = rec.other_categories
    if other:
        cats = ", ".join(f"CAT{c:03d}: {n}" for c, n in other.items())
        parts.append(f"{sum(other.values())} data blocks of other categories ({cats})")
    return "; ".join(parts)


def summary_lines(rec: Recording, summary: ConvertSummary, out: str) -> list[str]:
    """The human summary ``convert`` prints (a few lines)."""
    n48, n34, n21 = (len(rec.tables[c]) for c in (48, 34, 21))
    lines = [f"{rec.source}: {rec.n_records} records in {sum(rec.blocks.values())} data blocks "
             f"(CAT048 {n48}, CAT034 {n34}, CAT021 {n21})"]
    per = ", ".join(f"{s} {n}" for s, n in summary.plots.items())
    lines.append(f"{sum(summary.plots.values())} plots ({per}); wrote {out}")
    for sid, (n, period, i041) in summary.periods.items():
        p = "n/a (one marker)" if period is None else f"{period:.3f} s"
        extra = "" if i041 is None else f", I034/041 {i041:.3f} s"
        lines.append(f"{sid}: {n} north markers, revolution period {p}{extra}")
    skipped = _skip_text(rec, summary)
    if skipped:
        lines.append(f"skipped: {skipped}")
    if rec.invalid:
        lines.append(f"invalid data blocks skipped (--skip-invalid): {len(rec.invalid)}")
        lines += [f"  byte {b['offset']}: {b['reason']}" for b in rec.invalid[:LISTED_INVALID]]
        if len(rec.invalid) > LISTED_INVALID:
            lines.append(f"  ... and {len(rec.invalid) - LISTED_INVALID} more")
    return lines
