"""The ``fuse`` output table: every input plot compensated and labelled, then the fused plots.

One table, written by :func:`mudeca.scenarios.io.plots.write_plots` (CSV or
Parquet).  Rows of ``kind = "plot"`` are the input rows in file order with
every input column carried through (integer and text columns with their exact
text, :func:`carried_columns`), plus ``range_compensated`` (m),
``azimuth_compensated`` (deg, in ``[0, 360)``), ``elevation_compensated``
(deg; empty for 2-D radars and unusable rows) and ``track`` (the confirmed
track's label, -1 when not associated or unusable).  Rows of
``kind = "fused"`` are the fused plots (:meth:`mudeca.bias.fusion.FusedPlots.to_frame`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
from numpy.typing import NDArray

from mudeca.scenarios.io.csv_text import int_texts
from mudeca.scenarios.io.float_text import float_texts
from mudeca.scenarios.io.plots import PlotTable
from mudeca.scenarios.io.table_text import SourceCells
from mudeca.tracker.measurement import wrap_azimuth_deg
from mudeca.tracker.sensors import SensorSet

if TYPE_CHECKING:
    from mudeca.bias.fusion import FusedPlots
    from mudeca.bias.loop import LoopResult


def fused_table(table: PlotTable, result: LoopResult, sensors: SensorSet) -> pd.DataFrame:
    """Build the ``fuse`` output table from the plots read and the closed loop's result.

    Parameters
    ----------
    table : PlotTable
        The plots as read (:func:`mudeca.scenarios.io.plots.read_plots`); the
        loop ran on ``table.arrays``, the usable rows.
    result : LoopResult
        The loop's result on those rows, with fused plots (``fuse=True``).
    sensors : SensorSet

    Returns
    -------
    pandas.DataFrame
        The plot rows (``kind = "plot"``) then the fused rows (``kind = "fused"``).
    """
    if result.fused is None:
        raise ValueError("the loop result has no fused plots (run the loop with fuse=True)")
    is3 = sensors.is_3d[table.arrays.sensor]
    frame = plot_rows(carried_columns(table), table.valid, result.z_compensated, result.labels,
                      is3)
    fused = fused_rows(result.fused)
    out = pd.concat([nullable_ints(frame), nullable_ints(fused)], ignore_index=True,
                    sort=False)
    for c in out.columns:  # integer columns with no gap stay plain integers
        dt = out[c].dtype
        if str(dt) in ("Int64", "UInt64") and not out[c].isna().any():
            out[c] = out[c].astype(str(dt).lower())
    return out


def plot_rows(frame: pd.DataFrame, valid: NDArray[np.bool_], z_compensated: NDArray[np.float64],
              labels: NDArray[np.int64], is_3d: NDArray[np.bool_]) -> pd.DataFrame:
    """The ``kind = "plot"`` rows: the carried columns, then the compensation and the track.

    Parameters
    ----------
    frame : pandas.DataFrame
        The input rows as carried (:func:`carried_columns`); changed in place.
    valid : ndarray of bool, shape (len(frame),)
        The rows the loop ran on.
    z_compensated : ndarray, shape (n_valid, 3)
        Their compensated range (m), azimuth and elevation (rad).
    labels : ndarray of int, shape (n_valid,)
        Their confirmed track labels.
    is_3d : ndarray of bool, shape (n_valid,)
        Which of them are 3-D sensors' plots.
    """
    r, az, el, track = compensated_columns(len(frame), valid, z_compensated, labels, is_3d)
    frame.insert(0, "kind", "plot")
    frame["range_compensated"] = r
    frame["azimuth_compensated"] = az
    frame["elevation_compensated"] = el
    frame["track"] = track
    return frame


def compensated_columns(n: int, valid: NDArray[np.bool_], z_compensated: NDArray[np.float64],
                        labels: NDArray[np.int64], is_3d: NDArray[np.bool_]
                        ) -> tuple[NDArray[np.float64], ...]:
    """``(range m, azimuth deg, elevation deg, track)`` of ``n`` rows, ``valid`` ones given.

    The other rows (and a 2-D plot's elevation) are NaN, their track -1; the
    azimuth is wrapped to ``[0, 360)`` (:func:`plot_rows`' columns, for every writer).
    """
    comp = np.full((n, 3), np.nan)
    track = np.full(n, -1, dtype=np.int64)
    idx = np.flatnonzero(valid)
    comp[idx] = z_compensated
    track[idx] = labels
    comp[idx[~is_3d], 2] = np.nan
    az = np.where(np.isnan(comp[:, 1]), np.nan, wrap_azimuth_deg(np.degrees(comp[:, 1])))
    return comp[:, 0], az, np.degrees(comp[:, 2]), track


def fused_rows(fused: FusedPlots) -> pd.DataFrame:
    """The ``kind = "fused"`` rows (:meth:`~mudeca.bias.fusion.FusedPlots.to_frame`)."""
    out = fused.to_frame()
    out.insert(0, "kind", "fused")
    return out


def nullable_ints(frame: pd.DataFrame) -> pd.DataFrame:
    """Integer columns as pandas' nullable integers, so that the concatenation keeps them whole.

    (A plain ``int64`` column that is absent from the other part would become
    ``float64``: ``297`` written as ``297.0``, ids above 2**53 rounded.)
    """
    out = frame.copy()
    for c in out.columns:
        dt = out[c].dtype
        if pd.api.types.is_integer_dtype(dt) and isinstance(dt, np.dtype):
            nullable = "UInt64" if pd.api.types.is_unsigned_integer_dtype(dt) else "Int64"
            out[c] = out[c].astype(nullable)
    return out


@dataclass(frozen=True, eq=False)
class RawRows:
    """Rows as read, not validated (one chunk): what :func:`carried_columns` reads."""

    frame: pd.DataFrame
    cells: SourceCells | None


def _written(series: pd.Series) -> NDArray[np.object_]:
    """The text pandas writes to a CSV for each cell of ``series`` (``""`` when missing).

    (``repr`` of a float is the text ``to_csv`` writes,
    :func:`~mudeca.scenarios.io.float_text.float_texts`; without building pandas
    strings.)
    """
    missing = series.isna().to_numpy()
    dt = series.dtype
    if dt == np.float64:
        out = np.array(float_texts(series.to_numpy()), dtype=object)
    elif isinstance(dt, np.dtype) and dt.kind in "iub":
        out = np.array(list(map(str, series.to_numpy().tolist())), dtype=object)
    else:
        out = np.array([str(x) for x in series.to_numpy(dtype=object).tolist()], dtype=object)
    out[missing] = ""
    return out


def carried_columns(table: PlotTable | RawRows) -> pd.DataFrame:
    """The input table's columns as ``fuse`` writes them back: integers and text exact.

    A CSV column whose values, written back, give exactly the text of the file
    keeps its type (an integer column as a nullable integer, so that the empty
    cells of the fused rows do not turn it into floats).  A float column that
    holds whole numbers written as such (``297``, with empty cells) becomes a
    nullable integer.  Any other column -- text that contains ``NA`` or
    ``null``, integers with leading zeros, ``4e5000`` read as a float -- is
    carried as the file's text, cell by cell.  Parquet columns keep their
    types (integers as nullable integers).

    Parameters
    ----------
    table : PlotTable
        As read by :func:`mudeca.scenarios.io.plots.read_plots`.

    Returns
    -------
    pandas.DataFrame
        Every row and column of ``table.frame``.
    """
    frame = table.frame.copy()
    cells = table.cells
    if cells is None or cells.fmt != "csv":
        return nullable_ints(frame)
    for c in frame.columns:
        s = frame[c]
        if _written_is_text(s, cells, str(c)):
            continue
        raw = cells.column_text(str(c))
        if pd.api.types.is_float_dtype(s.dtype):
            v = s.to_numpy(dtype=float, na_value=np.nan)
            fin = v[np.isfinite(v)]
            whole = (np.all(np.isfinite(v) | np.isnan(v)) and np.all(fin == np.round(fin))
                     and np.all(np.abs(fin) <= 2.0**53))
            if whole:
                as_int = s.astype("Int64")
                if np.array_equal(_written(as_int), raw):
                    frame[c] = as_int
                    continue
        frame[c] = pd.Series(np.where(raw == "", None, raw), index=frame.index, dtype=object)
    return frame


def _written_is_text(series: pd.Series, cells: SourceCells, column: str) -> bool:
    """Whether ``series`` written back (:func:`_written`) is the file's text of ``column``.

    Compared as Arrow strings when the file's lines are plain
    (:meth:`~mudeca.scenarios.io.table_text.SourceCells.arrow_column`) and
    Arrow writes the column as :func:`_written` does (:func:`_arrow_written`).
    """
    raw = cells.arrow_column(column)
    written = _arrow_written(series) if raw is not None else None
    if written is not None:
        if written.type != raw.type:
            written = written.cast(raw.type)
        return bool(raw.equals(pa.chunked_array([written], type=raw.type)))
    return bool(np.array_equal(_written(series), cells.column_text(column)))


def _arrow_written(series: pd.Series) -> Any:
    """:func:`_written` as Arrow strings for floats, integers, booleans and pandas strings
    (None for another type)."""
    dt = series.dtype
    if dt == np.float64:
        return float_texts(series.to_numpy(), arrow=True)
    if isinstance(dt, np.dtype):
        return int_texts(series.to_numpy()) if dt.kind in "iub" else None
    if isinstance(dt, pd.StringDtype):
        return pc.fill_null(pa.array(series, type=pa.large_string()), "")
    return None
