"""A fast CSV writer that writes exactly what ``pandas.DataFrame.to_csv(index=False)`` writes.

:func:`frame_csv` turns a frame into CSV bytes column by column, without a
Python call per cell where Arrow can do it: 64-bit floats as their shortest
round-trip text (``repr``, which is what pandas writes: ``1.0``, ``1e-05``; a
column at a time, :func:`~mudeca.scenarios.io.float_text.float_texts`),
integers (Arrow's decimal text, which is ``str``'s), nullable integers and
booleans as pandas writes them, missing cells empty, and a cell quoted only
when it holds a comma, a quote or a line break (the quote doubled), as the
:mod:`csv` module's minimal quoting does.  A column of any other type (32-bit
floats, dates, ...) makes pandas write the frame.  :func:`join_rows` joins
columns of text into lines (Arrow's element-wise join).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from mudeca.scenarios.io.float_text import float_texts

__all__ = ["column_text", "frame_csv", "header_csv", "int_texts", "join_rows", "quote"]

_SPECIAL = re.compile('[,"\r\n]')


def quote(cells: list[str]) -> list[str]:
    """Quote the cells that need it (comma, quote, CR or LF), doubling their quotes."""
    if not _SPECIAL.search("".join(cells)):
        return cells
    return ['"' + c.replace('"', '""') + '"' if _SPECIAL.search(c) else c for c in cells]


def int_texts(values: np.ndarray, missing: np.ndarray | None = None) -> Any:
    """Integers (or booleans) as ``str`` writes them, ``""`` where ``missing``: Arrow strings."""
    import pyarrow as pa
    import pyarrow.compute as pc

    if values.dtype == np.bool_:
        text = pc.if_else(pa.array(values), "True", "False")
    else:
        text = pc.cast(pa.array(values), pa.string())
    if missing is not None and missing.any():
        text = pc.if_else(pa.array(missing), "", text)
    return text


def column_text(s: pd.Series) -> Any:
    """The cells of a column as ``to_csv`` writes them (``None``: a type left to pandas).

    An Arrow array of strings, a list of them, or one string for every cell (an
    empty float column: ``""``).
    """
    dt = s.dtype
    if isinstance(dt, np.dtype):
        if dt == np.float64:
            v = s.to_numpy()
            return "" if np.isnan(v).all() else float_texts(v, arrow=True)
        if dt.kind in "iub":
            return int_texts(s.to_numpy())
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
        return int_texts(np.asarray(arr._data), np.asarray(arr._mask))
    if pd.api.types.is_string_dtype(dt):
        return quote(s.to_numpy(dtype=object, na_value="").tolist())
    return None


def join_rows(cols: Sequence[Any], n: int | None = None) -> bytes:
    """Lines of comma-separated cells, each ending with a newline, from columns of text.

    Each column is an Arrow array of strings, a list of strings, or one string
    for every row; ``n``: the rows (default: the first column that is not one string's
    length).
    """
    import pyarrow as pa
    import pyarrow.compute as pc

    if n is None:
        n = next((len(c) for c in cols if not isinstance(c, str)), 0)
    if not cols or n == 0:
        return b""
    big = pa.large_string()
    args: list[Any] = []  # arrays, and runs of constant cells joined into one text
    for c in cols:
        if isinstance(c, str):
            if args and isinstance(args[-1], str):
                args[-1] += "," + c
            else:
                args.append(c)
            continue
        if len(c) != n:
            raise ValueError(f"columns of {len(c)} and {n} rows")
        args.append(c.cast(big) if isinstance(c, (pa.Array, pa.ChunkedArray))
                    else pa.array(c, type=big))
    if len(args) == 1 and isinstance(args[0], str):
        return ((args[0] + "\n") * n).encode("utf-8")
    newline = isinstance(args[-1], str)  # the newline ends the last constant cells
    if newline:
        args[-1] += "\n"
    line = pc.binary_join_element_wise(
        *[pa.scalar(a, big) if isinstance(a, str) else a for a in args], pa.scalar(",", big))
    if not newline:
        line = pc.binary_join_element_wise(line, pa.scalar("", big), pa.scalar("\n", big))
    if isinstance(line, pa.ChunkedArray):
        line = line.combine_chunks()
    offsets = np.frombuffer(line.buffers()[1], dtype=np.int64, count=n + 1, offset=8 * line.offset)
    return memoryview(line.buffers()[2])[int(offsets[0]):int(offsets[-1])].tobytes()


def header_csv(columns: Sequence[str]) -> bytes:
    """The header line as ``to_csv`` writes it."""
    return (",".join(quote([str(c) for c in columns])) + "\n").encode("utf-8")


def frame_csv(frame: pd.DataFrame, header: bool = False) -> bytes:
    """``frame.to_csv(index=False, header=header)`` as bytes, faster (see the module)."""
    cols = [column_text(frame[c]) for c in frame.columns]
    if len(frame) == 0 or any(c is None for c in cols) or frame.shape[1] < 2:
        return frame.to_csv(index=False, header=header, lineterminator="\n").encode("utf-8")
    body = join_rows(cols, len(frame))
    return (header_csv(list(frame.columns)) if header else b"") + body
