"""A fast CSV writer that writes exactly what ``pandas.DataFrame.to_csv(index=False)`` writes.

:func:`frame_csv` turns a frame into CSV bytes column by column, with one
C-level call per cell at most: 64-bit floats as their shortest round-trip
text (``repr``, which is what pandas writes: ``1.0``, ``1e-05``; a column at a
time, :func:`~mudeca.scenarios.io.float_text.float_texts`), integers,
nullable integers and booleans as pandas writes them, missing cells empty, and
a cell quoted only when it holds a comma, a quote or a line break (the quote
doubled), as the :mod:`csv` module's minimal quoting does.  A column of any
other type (32-bit floats, dates, ...) makes pandas write the frame.
:func:`join_rows` joins columns of text into lines.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np
import pandas as pd

from mudeca.scenarios.io.float_text import float_texts

__all__ = ["column_text", "frame_csv", "header_csv", "join_rows", "quote"]

_SPECIAL = re.compile('[,"\r\n]')


def quote(cells: list[str]) -> list[str]:
    """Quote the cells that need it (comma, quote, CR or LF), doubling their quotes."""
    if not _SPECIAL.search("".join(cells)):
        return cells
    return ['"' + c.replace('"', '""') + '"' if _SPECIAL.search(c) else c for c in cells]


def column_text(s: pd.Series) -> list[str] | None:
    """The cells of a column as ``to_csv`` writes them (``None``: a type left to pandas)."""
    dt = s.dtype
    if isinstance(dt, np.dtype):
        if dt == np.float64:
            return float_texts(s.to_numpy())
        if dt.kind in "iub":
            return list(map(str, s.to_numpy().tolist()))
        if dt.kind == "O":
            v = s.to_numpy()
            missing = pd.isna(v)
            if not all(isinstance(x, str) for x in v[~missing].tolist()):
                return None
            return quote(["" if m else x for x, m in zip(v.tolist(), missing.tolist(),
                                                         strict=True)])
        return None
    if str(dt) in ("Int64", "UInt64", "Int32", "boolean"):
        arr = s.array
        return ["" if m else str(x) for x, m in zip(np.asarray(arr._data).tolist(),
                                                    np.asarray(arr._mask).tolist(), strict=True)]
    if pd.api.types.is_string_dtype(dt):
        return quote(s.to_numpy(dtype=object, na_value="").tolist())
    return None


def join_rows(cols: Sequence[Sequence[str]]) -> bytes:
    """Lines of comma-separated cells, each ending with a newline, from columns of text."""
    if not cols or not len(cols[0]):
        return b""
    return ("\n".join(map(",".join, zip(*cols, strict=True))) + "\n").encode("utf-8")


def header_csv(columns: Sequence[str]) -> bytes:
    """The header line as ``to_csv`` writes it."""
    return (",".join(quote([str(c) for c in columns])) + "\n").encode("utf-8")


def frame_csv(frame: pd.DataFrame, header: bool = False) -> bytes:
    """``frame.to_csv(index=False, header=header)`` as bytes, faster (see the module)."""
    cols = [column_text(frame[c]) for c in frame.columns]
    if len(frame) == 0 or any(c is None for c in cols) or frame.shape[1] < 2:
        return frame.to_csv(index=False, header=header, lineterminator="\n").encode("utf-8")
    body = join_rows(cols)  # type: ignore[arg-type]
    return (header_csv(list(frame.columns)) if header else b"") + body
