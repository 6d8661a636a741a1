"""The plots table, CSV or Parquet: read, validate, write (the contract's section 4).

:func:`read_plots` returns a :class:`PlotTable` (validated arrays in metres and
radians plus the rejected rows); :func:`column_labels` reads an ``--associate-by``
column; :func:`write_plots` writes a table.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.scenarios.io.checks import (
    PathArg,
    read_bytes,
    show,
    source_name,
)
from mudeca.scenarios.io.errors import InputError
from mudeca.tracker.measurement import wrap_azimuth, wrap_azimuth_deg
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import SensorSet

#: Columns every plots table must have.
PLOT_COLUMNS_REQUIRED: tuple[str, ...] = ("time", "sensor", "range", "azimuth")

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
# plots table (CONTRACT.md section 4)
# --------------------------------------------------------------------------

_PLOT_FORMATS = {".csv": "csv", ".parquet": "parquet", ".pq": "parquet"}


def _table_format(path: PathArg) -> str:
    ext = Path(path).suffix.lower()
    try:
        return _PLOT_FORMATS[ext]
    except KeyError:
        src = source_name(path)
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


def read_csv_table(raw: bytes, src: str) -> tuple[pd.DataFrame, NDArray[np.int64]]:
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
    src = source_name(path)
    fmt = _table_format(path)
    raw = read_bytes(path)
    if fmt == "csv":
        return read_csv_table(raw, src)
    try:
        df = pd.read_parquet(io.BytesIO(raw))
    except Exception as err:  # pyarrow raises many types for a bad file
        raise InputError(f"{src}: cannot read Parquet: {err}", path=src) from None
    df = df.reset_index(drop=True) if not isinstance(df.index, pd.RangeIndex) else df
    return df, np.arange(len(df), dtype=np.int64) + 2


def strings(series: pd.Series) -> tuple[NDArray[np.object_], NDArray[np.bool_]]:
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
            return f"{self.name} is not a number ({show(self.raw.iloc[i])})"
        v = float(self.values[i])
        if not math.isfinite(v):
            return f"{self.name} must be finite (got {v!r})"
        return None


def num_col(df: pd.DataFrame, name: str, src: str) -> _NumCol:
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
    src = source_name(path)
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

    sensor_str, sensor_missing = strings(df["sensor"])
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
                f"{src}: line {line[i]}: duplicate plot_id {show(pid.iloc[i])} "
                f"(first at line {line[j]})",
                path=src,
                line=int(line[i]),
                key="plot_id",
            )
    else:
        pid_missing = np.zeros(len(df), dtype=bool)

    # -- row-level checks, vectorised
    t = num_col(df, "time", src)
    r = num_col(df, "range", src)
    a = num_col(df, "azimuth", src)
    e = num_col(df, "elevation", src) if "elevation" in df.columns else None
    h = num_col(df, "altitude", src) if "altitude" in df.columns else None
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
    az = wrap_azimuth(np.radians(wrap_azimuth_deg(a.values[valid])))  # [0, 2 pi)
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
        src = source_name(path)
        raise InputError(f"{src}: cannot write file ({err.strerror or err})", path=src) from None


