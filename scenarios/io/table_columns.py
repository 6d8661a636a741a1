"""Typed access to the columns of a table read from CSV or Parquet.

:func:`num_col` (a numeric column with its missing and not-a-number cells),
:func:`strings` (a column as Python strings) and :func:`label_text` (an
association label column as text), shared by the plots and history readers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.scenarios.io.checks import show
from mudeca.scenarios.io.errors import InputError
from mudeca.scenarios.io.table_text import NA_STRINGS, SourceCells

__all__ = ["label_text", "missing_label_word", "num_col", "strings"]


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
    cells: SourceCells | None = None

    @property
    def finite(self) -> NDArray[np.bool_]:
        return np.isfinite(self.values)

    def problem(self, i: int, allow_missing: bool = False) -> str | None:
        """Why row ``i`` is not a usable number (``None`` when it is).

        A missing cell "is empty", "is NaN" or "is 'NA' (a missing value)" as
        the file spells it (:meth:`SourceCells.missing_word`).
        """
        if self.missing[i]:
            if allow_missing:
                return None
            word = self.cells.missing_word(self.name, i) if self.cells is not None else "empty"
            return f"{self.name} is {word}"
        if self.notnum[i]:
            return f"{self.name} is not a number ({show(self.raw.iloc[i])})"
        v = float(self.values[i])
        if not math.isfinite(v):
            return f"{self.name} must be finite (got {v!r})"
        return None


def num_col(df: pd.DataFrame, name: str, src: str, cells: SourceCells | None = None) -> _NumCol:
    """Column ``name`` of ``df`` as floats, with its missing and not-a-number cells.

    Raises
    ------
    InputError
        The column holds booleans, dates, durations or complex numbers.
    """
    s = df[name]
    if (
        pd.api.types.is_bool_dtype(s.dtype)
        or pd.api.types.is_datetime64_any_dtype(s.dtype)
        or pd.api.types.is_timedelta64_dtype(s.dtype)
        or pd.api.types.is_complex_dtype(s.dtype)
    ):
        raise InputError(
            f"{src}: column {name!r} must hold numbers (got {s.dtype})", path=src, key=name
        )
    missing = s.isna().to_numpy()
    if pd.api.types.is_numeric_dtype(s.dtype):
        vals = s.to_numpy(dtype=float, na_value=np.nan)
        notnum = np.zeros(len(s), dtype=bool)
    else:
        try:
            conv = pd.to_numeric(s, errors="coerce")
        except (TypeError, ValueError):  # cells that are neither numbers nor text (Parquet)
            conv = pd.to_numeric(s.astype(str), errors="coerce")
        vals = conv.to_numpy(dtype=float, na_value=np.nan)
        notnum = np.isnan(vals) & ~missing
    return _NumCol(name, vals, missing, notnum, s, cells)


def label_text(
    frame: pd.DataFrame, column: str, src: str, cells: SourceCells | None = None
) -> tuple[NDArray[np.object_], NDArray[np.bool_]]:
    """A label column as text and its missing mask (see ``read_plots``, Notes).

    A CSV column read as anything but text is taken from ``cells`` (the
    file's exact text, NA strings missing).
    """
    s = frame[column]
    text = cells.text() if cells is not None else None
    if text is not None and not pd.api.types.is_string_dtype(s.dtype):
        raw = text[column].to_numpy(dtype=object)
        missing = np.isin(raw, NA_STRINGS)
        return np.where(missing, None, raw), missing
    try:
        return strings(s)
    except (TypeError, ValueError):  # cells Parquet holds as lists or the like
        raise InputError(f"{src}: column {column!r} cannot be read as labels "
                         f"(it holds {s.dtype} values)", path=src, key=column) from None


def missing_label_word(frame: pd.DataFrame, cells: SourceCells | None, column: str,
                       i: int) -> str:
    """How the missing label at row position ``i`` is spelled (``empty``, ``NaN``, ...)."""
    if cells is not None and cells.text() is not None:
        return cells.missing_word(column, i)
    return "empty"
