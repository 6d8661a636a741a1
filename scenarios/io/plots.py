"""The plots table, CSV or Parquet: read, validate, write (the contract's section 4).

:func:`read_plots` returns a :class:`PlotTable` (validated arrays in metres and
radians plus the rejected rows); :func:`column_labels` reads an ``--associate-by``
column; :func:`write_plots` writes a table.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.scenarios.io.adsb_rows import adsb_columns
from mudeca.scenarios.io.checks import (
    PathArg,
    atomic_output,
    read_bytes,
    show,
    source_name,
)
from mudeca.scenarios.io.errors import InputError
from mudeca.scenarios.io.plot_checks import (
    beyond_limit,
    check_epochs,
    duplicate_rows,
    elevation_on_2d,
    limit_reason,
)
from mudeca.scenarios.io.plot_chunks import ChunkChecks
from mudeca.scenarios.io.table_columns import label_text, missing_label_word, num_col, strings
from mudeca.scenarios.io.table_text import SourceCells, read_csv_table
from mudeca.tracker.measurement import wrap_azimuth, wrap_azimuth_deg
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import SensorSet

#: Columns every plots table must have.
PLOT_COLUMNS_REQUIRED: tuple[str, ...] = ("time", "sensor", "range", "azimuth")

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
        untouched, original order).  The ``sensor`` column of a CSV, and
        the ``label_column`` when given, are read as strings.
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
    cells : SourceCells or None
        The file's cells as written (a CSV's exact text), for messages and
        for carrying columns through unchanged
        (:func:`mudeca.scenarios.io.fused.fused_table`).
    """

    source: str
    frame: pd.DataFrame
    arrays: PlotArrays
    valid: NDArray[np.bool_]
    line: NDArray[np.int64]
    rejected: list[dict[str, Any]]
    plot_id: NDArray[Any]
    labels: NDArray[np.int64] | None = None
    cells: SourceCells | None = field(default=None, repr=False)

    def __len__(self) -> int:
        """Number of valid plots."""
        return len(self.arrays)


@dataclass(frozen=True, eq=False)
class _Read:
    """A table as read, before validation: frame, line numbers, non-UTF-8 lines, cells."""

    frame: pd.DataFrame
    line: NDArray[np.int64]
    not_utf8: dict[int, str]
    cells: SourceCells


def _read_any_table(path: PathArg, text_columns: tuple[str, ...] = ()) -> _Read:
    src = source_name(path)
    fmt = _table_format(path)
    raw = read_bytes(path)
    if fmt == "csv":
        r = read_csv_table(raw, src, text_columns)
        return _Read(r.frame, r.line, r.not_utf8, r.cells)
    try:
        df = pd.read_parquet(io.BytesIO(raw))
    except Exception as err:  # pyarrow raises many types for a bad file
        msg = " ".join(str(err).split())
        raise InputError(f"{src}: cannot read Parquet: {msg}", path=src) from None
    df = df.reset_index(drop=True) if not isinstance(df.index, pd.RangeIndex) else df
    if not all(isinstance(c, str) for c in df.columns) or df.columns.duplicated().any():
        raise InputError(f"{src}: column names must be distinct strings "
                         f"(got {', '.join(map(repr, df.columns))})", path=src)
    return _Read(df, np.arange(len(df), dtype=np.int64) + 2, {}, SourceCells("parquet", raw))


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
            f"{src}: no column {column!r} to associate by "
            f"(columns: {', '.join(map(str, frame.columns))})",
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
        Missing file, unknown extension, unreadable table (a CSV header that
        is not UTF-8 or separated by ``;``, tabs or ``|``), a required column
        missing (``elevation`` only when some row belongs to a 3-D sensor), no
        data rows, duplicate ``plot_id``, every row rejected, times that mix
        epochs (:func:`~mudeca.scenarios.io.plot_checks.check_epochs`), or --
        without ``skip_invalid`` -- the first unusable row: a line that is not
        UTF-8 text; unknown or empty sensor; empty, NaN, non-numeric or
        non-finite time, range, azimuth (or elevation of a 3-D sensor); range
        <= 0; elevation outside [-90, 90]; altitude non-numeric or infinite;
        time, range, azimuth or altitude beyond its physical limit
        (:data:`~mudeca.scenarios.io.plot_checks.PLOT_LIMITS`); empty
        ``plot_id`` or label; a row equal in every column to an earlier row
        (the message names both lines; with ``skip_invalid`` the later copy
        is rejected); for a row of an ADS-B sensor (``kind = "adsb"``) instead
        of range/azimuth/elevation: ``lat``, ``lon``, ``alt`` empty or out of
        range, ``nacp`` not a whole number in [0, 11], ``address`` not six hex
        digits (:mod:`~mudeca.scenarios.io.adsb_rows`; a missing ``lat``,
        ``lon`` or ``alt`` column is a file-level error).

    Warns
    -----
    InputWarning
        One per 2-D sensor whose plots carry elevations (they are ignored).

    Notes
    -----
    Azimuths in any range are wrapped to ``[0, 360)`` degrees.  The
    ``elevation`` of a 2-D sensor's row is ignored (stored as NaN), whatever
    it holds.  ``altitude`` may be empty (NaN).  CSV values may have spaces
    after the commas.  ``label_column`` is read as text: from a CSV as its
    cells' exact text (``4e5000`` is an address, not a number); from Parquet,
    a string column as is, an integer column (or a float column holding only
    whole numbers) as decimal integers (``7`` -> ``"7"``) and any other
    float as its shortest round-trip text (``2.5`` -> ``"2.5"``).
    Validation is vectorised; messages are built only for rejected rows.
    """
    src = source_name(path)
    text_columns = (label_column,) if label_column is not None else ()
    read = _read_any_table(path, text_columns)
    return _validate(read, src, sensors, skip_invalid, label_column, allow_truth)


def require_columns(frame: pd.DataFrame, src: str) -> None:
    """A one-line error naming the first required plots column (CONTRACT.md section 4)
    that ``frame`` lacks."""
    for col in PLOT_COLUMNS_REQUIRED:
        if col not in frame.columns:
            raise InputError(
                f"{src}: missing required column {col!r} "
                f"(columns: {', '.join(map(str, frame.columns))})",
                path=src,
                key=col,
            )


def _validate(
    read: _Read,
    src: str,
    sensors: SensorSet,
    skip_invalid: bool,
    label_column: str | None,
    allow_truth: bool,
    chunk: ChunkChecks | None = None,
) -> PlotTable:
    """Validate a table as read (the whole file, or one chunk of it with ``chunk``).

    With ``chunk`` (:class:`~mudeca.scenarios.io.plot_chunks.ChunkChecks`) the
    checks that span chunks (duplicate ``plot_id`` and rows, label codes) go
    through it, and those of the whole file (no rows, every row rejected, the
    epochs, elevations on 2-D sensors) are left to it.
    """
    df, line, cells = read.frame, read.line, read.cells

    # -- file-level checks
    require_columns(df, src)
    if len(df) == 0 and chunk is None:
        raise InputError(f"{src}: the table has no plots (no data rows)", path=src)
    if label_column is not None:
        _check_label_column(df, label_column, src, allow_truth)

    sensor_str, sensor_missing = strings(df["sensor"])
    index_of = {sid: k for k, sid in enumerate(sensors.ids)}
    sidx = pd.Series(sensor_str, dtype=object).map(index_of).to_numpy(dtype=float, na_value=np.nan)
    sensor_unknown = np.isnan(sidx) & ~sensor_missing
    known = ~np.isnan(sidx)
    sidx_int = np.where(known, sidx, 0).astype(np.int64)
    row_adsb = known & sensors.is_adsb[sidx_int]  # ADS-B rows: scenarios/io/adsb_rows.py
    radar = ~row_adsb
    row_3d = known & sensors.is_3d[sidx_int] & radar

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
        earlier = chunk.earlier_plot_ids(pid, pid_missing, dup, line) if chunk else None
        if earlier is not None and (earlier >= 0).any():
            dup = dup | (earlier >= 0)
        if dup.any():
            i = int(np.argmax(dup))
            j = int(np.argmax((pid == pid.iloc[i]).to_numpy()))
            first = int(earlier[i]) if earlier is not None and earlier[i] >= 0 else line[j]
            raise InputError(
                f"{src}: line {line[i]}: duplicate plot_id {show(pid.iloc[i])} "
                f"(first at line {first})",
                path=src,
                line=int(line[i]),
                key="plot_id",
            )
    else:
        pid_missing = np.zeros(len(df), dtype=bool)

    # -- row-level checks, vectorised
    not_utf8 = np.isin(line, np.fromiter(read.not_utf8, dtype=np.int64))
    lost = sorted(set(read.not_utf8) - set(line[not_utf8].tolist()))
    if lost:  # a bad byte on a line that is no row of its own (inside a quoted field)
        raise InputError(f"{src}: line {lost[0]}: {read.not_utf8[lost[0]]}", path=src,
                         line=lost[0])
    t = num_col(df, "time", src, cells)
    r = num_col(df, "range", src, cells)
    a = num_col(df, "azimuth", src, cells)
    e = num_col(df, "elevation", src, cells) if "elevation" in df.columns else None
    h = num_col(df, "altitude", src, cells) if "altitude" in df.columns else None
    if label_column is not None:
        lab_str, lab_missing = label_text(df, label_column, src)
    else:
        lab_str, lab_missing = None, np.zeros(len(df), dtype=bool)
    no_row = np.zeros(len(df), dtype=bool)
    t_far = beyond_limit("time", t.values)
    r_far = beyond_limit("range", r.values)
    a_far = beyond_limit("azimuth", a.values)
    h_far = beyond_limit("altitude", h.values) if h is not None else no_row
    row_dup, first_copy = duplicate_rows(df)
    adsb = adsb_columns(df, src, cells, row_adsb,
                        [i for i, b in zip(sensors.ids, sensors.is_adsb, strict=True) if b])
    r_far &= radar
    a_far &= radar
    first_line = line[first_copy]
    if chunk is not None:
        row_dup, first_line = chunk.earlier_rows(df, row_dup, first_line, t.values)

    with np.errstate(invalid="ignore"):
        r_nonpos = r.finite & (r.values <= 0.0) & radar
        e_bad = no_row
        e_out = no_row
        if e is not None:
            e_bad = row_3d & ~e.finite
            e_out = row_3d & e.finite & (np.abs(e.values) > 90.0)
        h_bad = (h.notnum | np.isinf(h.values)) if h is not None else no_row
    bad = (
        not_utf8
        | sensor_missing
        | sensor_unknown
        | ~t.finite
        | t_far
        | (~r.finite & radar)
        | r_nonpos
        | r_far
        | (~a.finite & radar)
        | a_far
        | adsb.bad
        | e_bad
        | e_out
        | h_bad
        | h_far
        | pid_missing
        | lab_missing
        | row_dup
    )

    def reasons(i: int) -> str:
        if not_utf8[i]:  # the other cells of the line are not to be trusted
            return read.not_utf8[int(line[i])]
        out: list[str] = []
        if sensor_missing[i]:
            out.append("sensor is empty")
        elif sensor_unknown[i]:
            out.append(f"unknown sensor {sensor_str[i]!r}")
        for col, far in ((t, t_far), (r, r_far), (a, a_far)):
            if row_adsb[i] and col is not t:  # an ADS-B row has no range or azimuth
                continue
            p = col.problem(i)
            if p:
                out.append(p)
            elif far[i]:
                out.append(limit_reason(col.name, float(col.values[i])))
        if r_nonpos[i]:
            out.append(f"range must be > 0 (got {float(r.values[i])!r})")
        out.extend(adsb.reasons(i))
        if e is not None and e_bad[i]:
            out.append(e.problem(i) or "elevation is empty")
        if e is not None and e_out[i]:
            out.append(f"elevation must be in [-90, 90] degrees (got {float(e.values[i])!r})")
        if h is not None and h_bad[i]:
            out.append(h.problem(i, allow_missing=True) or "altitude is invalid")
        if h is not None and h_far[i]:
            out.append(limit_reason("altitude", float(h.values[i])))
        if pid_missing[i]:
            out.append("plot_id is empty")
        if lab_missing[i]:
            out.append(f"{label_column} is {missing_label_word(df, cells, label_column, i)}")
        if row_dup[i]:
            out.append(f"duplicate of line {first_line[i]} (the same plot twice: "
                       "every column equal)")
        return "; ".join(out)

    rejected: list[dict[str, Any]] = []
    if bad.any():
        bad_idx = np.flatnonzero(bad)
        if not skip_invalid:
            i = int(bad_idx[0])
            raise InputError(f"{src}: line {line[i]}: {reasons(i)}", path=src, line=int(line[i]))
        rejected = [{"row": int(line[i]), "reason": reasons(int(i))} for i in bad_idx]
        if len(rejected) == len(df) and chunk is None:
            first = rejected[0]
            raise InputError(
                f"{src}: no usable plots: all {len(df)} rows rejected "
                f"(first: line {first['row']}: {first['reason']})",
                path=src,
            )
    valid = ~bad
    if chunk is not None:
        chunk.count(len(df), rejected)
        if e is not None:
            chunk.elevations_on_2d(sidx_int[valid], (known & ~row_3d & radar)[valid],
                                   ~e.missing[valid])
    else:
        check_epochs(t.values[valid], line[valid], src)
        if e is not None:
            elevation_on_2d(src, sensors.ids, sidx_int[valid], (known & ~row_3d & radar)[valid],
                            ~e.missing[valid])

    # -- arrays of the valid rows, in computation units
    az = wrap_azimuth(np.radians(wrap_azimuth_deg(a.values[valid])))  # [0, 2 pi)
    el = np.full(int(valid.sum()), np.nan)
    if e is not None:
        v3 = row_3d[valid]
        el[v3] = np.radians(e.values[valid][v3])
    z = np.column_stack((r.values[valid], az, el))
    alt = h.values[valid] if h is not None else np.full(len(z), np.nan)
    z[row_adsb[valid]] = np.nan
    has_adsb = bool(row_adsb[valid].any())
    arrays = PlotArrays(
        time=t.values[valid].copy(),
        sensor=sidx_int[valid],
        z=z,
        altitude=np.asarray(alt, dtype=float).copy(),
        row=line[valid].copy(),
        lat=adsb.lat[valid] if has_adsb else None,
        lon=adsb.lon[valid] if has_adsb else None,
        alt=adsb.alt[valid] if has_adsb else None,
        nacp=adsb.nacp[valid] if has_adsb else None,
        address=adsb.address[valid] if adsb.address is not None else None,
    )
    plot_id = df["plot_id"].to_numpy()[valid] if "plot_id" in df.columns else line[valid].copy()
    labels = None
    if lab_str is not None:
        labels = (chunk.label_codes(lab_str[valid]) if chunk is not None
                  else pd.factorize(lab_str[valid])[0].astype(np.int64))
    return PlotTable(
        source=src,
        frame=df,
        arrays=arrays,
        valid=valid,
        line=line,
        rejected=rejected,
        plot_id=plot_id,
        labels=labels,
        cells=cells,
    )


def column_labels(table: PlotTable, column: str, allow_truth: bool = False) -> NDArray[np.int64]:
    """Integer codes of ``column`` for the valid plots (``--associate-by COLUMN``).

    Plots with equal values get equal codes (``0, 1, 2, ...`` in order of
    first appearance); the codes line up with ``table.arrays``.  Values are
    compared as text, as :func:`read_plots` reads a ``label_column``: in a
    CSV ``4e5000`` and ``5e5000`` are two addresses, and ``7`` and ``7.0``
    are two labels.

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
    vals, missing = label_text(table.frame, column, table.source, table.cells)
    vals, missing = vals[table.valid], missing[table.valid]
    if np.any(missing):
        k = int(np.argmax(missing))
        ln = int(table.line[table.valid][k])
        word = missing_label_word(table.frame, table.cells, column,
                                   int(np.flatnonzero(table.valid)[k]))
        raise InputError(
            f"{table.source}: line {ln}: {column} is {word} (needed to associate by it)",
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
    with atomic_output(path) as tmp:  # complete under its name, or not there
        if fmt == "csv":
            df.to_csv(tmp, index=False)
        else:
            df.to_parquet(tmp, index=False)


