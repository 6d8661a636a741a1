"""Read a plots table in chunks, each validated as :func:`~mudeca.scenarios.io.plots.read_plots`
validates a whole table, so that memory does not grow with the file.

:func:`iter_plot_chunks` yields one :class:`~mudeca.scenarios.io.plots.PlotTable`
per chunk of about :func:`chunk_rows` rows, with the file's own line numbers
(header = line 1).  CSV is cut into pieces of whole records (a cut never falls
inside a quoted field: an even number of ``"`` before it), each parsed with the
file's header by the same reader as a whole file
(:func:`~mudeca.scenarios.io.table_text.read_csv_table`), so that every cell
reads exactly as it would in one piece: the same NA strings, label columns as
text (``4e5000``), blank lines and quoted newlines numbered as in the file.
Parquet is read a batch of rows at a time
(:meth:`pyarrow.parquet.ParquetFile.iter_batches`, one row group at a time: an
iterator over the whole file keeps every row group's buffers until it ends,
about the file's size).  What spans chunks is
checked through :class:`~mudeca.scenarios.io.plot_chunks.ChunkChecks`.

A problem in a later chunk that the reader itself reports (a ragged row,
unbalanced quotes, a corrupt Parquet page) is reported as the whole file's
reader reports it: the file is then read whole to give the same message.
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from mudeca.scenarios.io.checks import PathArg, read_bytes, source_name
from mudeca.scenarios.io.errors import InputError
from mudeca.scenarios.io.plot_chunks import ChunkChecks
from mudeca.scenarios.io.plots import (
    PlotTable,
    _check_label_column,
    _Read,
    _read_any_table,
    _table_format,
    _validate,
    require_columns,
)
from mudeca.scenarios.io.table_text import SourceCells, read_csv_table, strip_bom
from mudeca.tracker.sensors import SensorSet

__all__ = ["CHUNK_ROWS_ENV", "DEFAULT_CHUNK_ROWS", "chunk_rows", "iter_plot_chunks",
           "iter_table_chunks", "table_size"]

#: Rows per chunk unless :data:`CHUNK_ROWS_ENV` says otherwise.
DEFAULT_CHUNK_ROWS = 100_000
#: Environment variable giving the rows per chunk (tests force many small chunks).
CHUNK_ROWS_ENV = "MUDECA_CHUNK_ROWS"


def chunk_rows(rows: int | None = None) -> int:
    """Rows per chunk: ``rows`` if given, else ``$MUDECA_CHUNK_ROWS``, else the default.

    Raises
    ------
    InputError
        ``$MUDECA_CHUNK_ROWS`` is not a positive whole number.
    """
    if rows is not None:
        return max(1, int(rows))
    text = os.environ.get(CHUNK_ROWS_ENV)
    if text is None or not text.strip():
        return DEFAULT_CHUNK_ROWS
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v <= 0:
        raise InputError(f"{CHUNK_ROWS_ENV}={text!r}: expected a positive whole number of rows")
    return v


def table_size(path: PathArg) -> tuple[int, str]:
    """How much there is to read, for a progress bar: ``(bytes, "B")`` or ``(rows, "plots")``."""
    try:
        if _table_format(path) == "parquet":
            import pyarrow.parquet as pq

            return int(pq.ParquetFile(path).metadata.num_rows), "plots"
        return int(Path(path).stat().st_size), "B"
    except Exception:  # the reader reports what is wrong with the file
        return 0, "B"


def _csv_pieces(f: io.BufferedReader, target: int) -> Iterator[bytes]:
    """Pieces of whole records (each ends with a newline outside quotes, bar the last)."""
    buf = b""
    while True:
        data = f.read(target)
        if not data:
            if buf:
                yield buf
            return
        buf += data
        cut = buf.rfind(b"\n") + 1
        quotes = b'"' in buf
        while cut > 0 and quotes and buf.count(b'"', 0, cut) % 2:  # inside quotes: earlier
            cut = buf.rfind(b"\n", 0, cut - 1) + 1
        if cut > 0:
            yield buf[:cut]
            buf = buf[cut:]


def _header_line(raw: bytes) -> bytes | None:
    """The first non-blank line of ``raw`` (the header), if ``raw`` holds a whole one."""
    start = 0
    while True:
        end = raw.find(b"\n", start)
        if end < 0:
            return None
        ln = raw[start:end]
        if ln.strip():
            return ln.rstrip(b"\r")
        start = end + 1


def _csv_chunks(path: PathArg, rows: int, text_columns: tuple[str, ...]
                ) -> Iterator[tuple[_Read, int]]:
    src = source_name(path)
    try:
        f = open(path, "rb")  # noqa: SIM115 (closed below)
    except OSError:
        read_bytes(path)  # the one-line message of the whole-file reader
        raise
    with f:
        head = f.read(1 << 16)
        f.seek(0)
        n_lines = max(1, head.count(b"\n"))
        target = max(4096, rows * max(16, len(head) // n_lines))
        pending = b""  # the start of the file until it holds the header and a newline
        header: bytes | None = None
        line0 = 1  # file line number of the piece's first line
        for piece in _csv_pieces(f, target):
            if header is None:
                pending += piece
                header = _header_line(strip_bom(pending))
                if header is None and piece.endswith(b"\n"):
                    continue
                r = read_csv_table(pending, src, text_columns)
                line0 += pending.count(b"\n")
                yield _Read(r.frame, r.line, r.not_utf8, r.cells), len(pending)
                continue
            first = line0
            line0 += piece.count(b"\n")
            if not piece.strip():
                yield _Read(pd.DataFrame(), np.zeros(0, np.int64), {}, SourceCells("csv", b"")), \
                    len(piece)
                continue
            synthetic = header + b"\n" + piece
            try:
                r = read_csv_table(synthetic, src, text_columns)
            except InputError:
                read_csv_table(read_bytes(path), src, text_columns)  # the whole file's message
                raise
            shift = first - 2  # synthetic line k is file line k - 2 + first
            yield _Read(r.frame, r.line + shift, {k + shift: v for k, v in r.not_utf8.items()},
                        r.cells), len(piece)
        if header is None:  # an empty file, or blank lines only: the whole file's message
            r = read_csv_table(pending, src, text_columns)
            yield _Read(r.frame, r.line, r.not_utf8, r.cells), len(pending)


def _parquet_chunks(path: PathArg, rows: int) -> Iterator[tuple[_Read, int]]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    src = source_name(path)
    try:
        pf = pq.ParquetFile(path)
        schema = pf.schema_arrow

        def each_group():  # one iterator per row group: pyarrow frees its buffers after it
            for g in range(pf.metadata.num_row_groups):
                yield from pf.iter_batches(batch_size=rows, row_groups=[g])

        batches = each_group()
    except Exception:
        _read_any_table(path)  # the whole-file reader's message
        raise
    offset = 0
    while True:
        try:
            batch = next(batches)
        except StopIteration:
            return
        except Exception:
            _read_any_table(path)
            raise
        table = pa.Table.from_batches([batch], schema=schema)
        df = table.to_pandas()
        if not isinstance(df.index, pd.RangeIndex):
            df = df.reset_index(drop=True)
        else:
            df.index = pd.RangeIndex(len(df))
        if not all(isinstance(c, str) for c in df.columns) or df.columns.duplicated().any():
            raise InputError(f"{src}: column names must be distinct strings "
                             f"(got {', '.join(map(repr, df.columns))})", path=src)
        cells = SourceCells("parquet", b"")
        for c in df.columns:  # why a missing cell is missing, for messages
            cells._null[c] = _arrow_nulls(table, c, len(df))
        line = np.arange(len(df), dtype=np.int64) + offset + 2
        offset += len(df)
        yield _Read(df, line, {}, cells), len(df)


def _arrow_nulls(table, column: str, n: int) -> np.ndarray:
    """Null (not NaN) cells of a Parquet column."""
    try:
        return table.column(column).is_null().to_numpy(zero_copy_only=False)
    except KeyError:
        return np.zeros(n, dtype=bool)


def iter_table_chunks(path: PathArg, rows: int | None = None,
                      text_columns: tuple[str, ...] = ()) -> Iterator[tuple[_Read, int]]:
    """The table's chunks as read, before validation, each with how much of the file it took.

    Parameters
    ----------
    path : str or path-like
        A CSV or Parquet plots table.
    rows : int, optional
        Rows per chunk (default :func:`chunk_rows`).
    text_columns : tuple of str
        Columns read as text.

    Yields
    ------
    read : _Read
        The chunk's frame, line numbers, non-UTF-8 lines and cells.
    advance : int
        Bytes (CSV) or rows (Parquet) of the file it took, for a progress bar.
    """
    n = chunk_rows(rows)
    if _table_format(path) == "csv":
        yield from _csv_chunks(path, n, text_columns)
    else:
        yield from _parquet_chunks(path, n)


def iter_plot_chunks(
    path: PathArg,
    sensors: SensorSet,
    skip_invalid: bool = False,
    label_column: str | None = None,
    allow_truth: bool = False,
    rows: int | None = None,
    advance: Callable[[int], object] | None = None,
) -> Iterator[PlotTable]:
    """Read and validate a plots table chunk by chunk (see :func:`read_plots`).

    Each chunk is a :class:`PlotTable` of its own rows, with the file's line
    numbers; the rows rejected in it (``skip_invalid``) are in its
    ``rejected``.  With ``label_column``, ``labels`` are codes over the whole
    file.  The checks of the whole file (no data rows, every row rejected,
    elevations on 2-D sensors) run after the last chunk; the epochs of the
    times are checked by :class:`~mudeca.scenarios.io.time_batches.TimeBatcher`.

    Parameters
    ----------
    path, sensors, skip_invalid, label_column, allow_truth
        As :func:`~mudeca.scenarios.io.plots.read_plots`.
    rows : int, optional
        Rows per chunk (default :func:`chunk_rows`).
    advance : callable, optional
        Called with the bytes (CSV) or rows (Parquet) of each chunk read.

    Yields
    ------
    PlotTable

    Raises
    ------
    InputError
        As :func:`~mudeca.scenarios.io.plots.read_plots`, naming the file's line.
    """
    src = source_name(path)
    text_columns = (label_column,) if label_column is not None else ()
    checks = ChunkChecks(src, sensors.ids)
    for read, took in iter_table_chunks(path, rows, text_columns):
        if advance is not None:
            advance(took)
        if len(read.frame) == 0:
            _check_columns(read.frame, src)
            continue
        if label_column is not None:
            _check_label_column(read.frame, label_column, src, allow_truth)
        yield _validate(read, src, sensors, skip_invalid, label_column, allow_truth, checks)
    checks.finish()


def _check_columns(frame: pd.DataFrame, src: str) -> None:
    """The required columns of a chunk without rows (a header alone says what is missing)."""
    if len(frame.columns) == 0:
        return
    require_columns(frame, src)
