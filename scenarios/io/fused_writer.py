"""Write the ``fuse`` output table chunk by chunk: Parquet row groups, or fast CSV.

The same table as :func:`mudeca.scenarios.io.fused.fused_table` written by
:func:`mudeca.scenarios.io.plots.write_plots` -- the same columns, types and
text -- without holding it in memory: :func:`write_fused` reads the input
table again chunk by chunk (a table of one chunk is not read again: the loop's
chunk is kept, :class:`ChunkWatch`; its columns carried through as
:func:`~mudeca.scenarios.io.fused.carried_columns` carries them), adds each
valid row's compensation and track from the loop's run
(:class:`~mudeca.scenarios.io.stream_loop.StreamedLoop`), writes the chunk,
then writes the fused plots in chunks.

``.parquet``/``.pq``: a :class:`pyarrow.parquet.ParquetWriter`, one row group
per chunk, the schema fixed before the first: from a CSV input the carried
columns' types are decided over the whole file first (one more read of the
input: a column whose chunks disagree is carried as text, as for the whole
table).  Otherwise CSV: :mod:`mudeca.scenarios.io.csv_text`; from a CSV input
a chunk whose lines are plain (no quotes, no space after a comma, no CR, every
line with every field) is carried through line by line as it is in the file,
which is the text the whole-table writer gives (it carries a CSV's cells as
their exact text).

Threads (:class:`~mudeca.scenarios.io.background.Background`; none with
``MUDECA_IO_THREADS=0``): the carried columns' checks and the first chunk's
work that needs no loop result run beside the loop; the writing (texts, Arrow
tables, the file) runs on a worker thread beside the fusion; the fused rows'
CSV text is made half on each thread.  A failure on a thread is raised in the
main thread as it was raised, and the output is not left behind.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np
import pandas as pd

from mudeca.scenarios.io.background import Background
from mudeca.scenarios.io.checks import PathArg, atomic_output
from mudeca.scenarios.io.csv_text import frame_csv, header_csv, int_texts, join_rows
from mudeca.scenarios.io.float_text import float_texts
from mudeca.scenarios.io.fused import (
    RawRows,
    carried_columns,
    compensated_columns,
    nullable_ints,
    plot_rows,
)
from mudeca.scenarios.io.plot_stream import iter_table_chunks
from mudeca.scenarios.io.plots import _table_format
from mudeca.scenarios.io.spilled_fusion import SpilledFusion
from mudeca.scenarios.io.stream_loop import (
    StreamedLoop,
    fused_frame,
    fused_groups,
    release_memory,
    sorted_concat,
)
from mudeca.scenarios.io.table_text import data_lines, space_starts_field
from mudeca.tracker.sensors import SensorSet

__all__ = ["CarriedKinds", "ChunkWatch", "write_fused"]

_ADDED = ("kind", "range_compensated", "azimuth_compensated", "elevation_compensated", "track")
#: Fused rows written per chunk.
FUSED_ROWS_PER_CHUNK = 250_000


def _plain_lines(data: bytes, n_rows: int, n_cols: int) -> Any:
    """The lines of a plain CSV piece (see the module) as Arrow strings, or ``None``."""
    import pyarrow as pa
    import pyarrow.compute as pc

    if b'"' in data or b"\r" in data or space_starts_field(data):
        return None
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        return None
    if data and not data.endswith(b"\n"):
        data += b"\n"
    arr = np.frombuffer(data, dtype=np.uint8)
    if np.count_nonzero(arr == 10) != n_rows:
        return None  # blank lines
    # every line n_cols - 1 commas: among the commas and newlines, every n_cols-th a newline
    seps = np.flatnonzero((arr == 44) | (arr == 10))
    if n_cols < 1 or len(seps) != n_rows * n_cols:
        return None
    nl = seps[n_cols - 1::n_cols]
    if not np.all(arr[nl] == 10):
        return None
    offsets = np.zeros(n_rows + 1, dtype=np.int64)
    offsets[1:] = nl + 1
    lines = pa.LargeStringArray.from_buffers(n_rows, pa.py_buffer(offsets), pa.py_buffer(data))
    return pc.utf8_slice_codeunits(lines, 0, -1)  # without the newline


class _Plan:
    """The output's columns and, for Parquet, their types."""

    def __init__(self, input_cols: list[str], fused: pd.DataFrame) -> None:
        plot_cols = ["kind", *[c for c in input_cols if c != "kind"]]
        plot_cols += [c for c in _ADDED[1:] if c not in plot_cols]
        self.plot_cols = plot_cols
        self.columns = plot_cols + [c for c in fused.columns if c not in plot_cols]
        self.fused_only = len(self.columns) - len(plot_cols)
        self.fast_csv = not (set(_ADDED) & set(input_cols))
        self.dtypes: dict[str, Any] | None = None

    def fix_types(self, plot_part: pd.DataFrame, fused: pd.DataFrame) -> None:
        """The types of the whole table's concatenation, from a sample of each part."""
        sample = pd.concat([nullable_ints(plot_part.head(2)), nullable_ints(fused.head(2))],
                           ignore_index=True, sort=False)
        both = set(plot_part.columns) & set(fused.columns)
        dtypes = {}
        for c in self.columns:
            dt = sample[c].dtype
            if str(dt) in ("Int64", "UInt64") and (c in both or len(fused) == 0) \
                    and not sample[c].isna().any():
                dt = np.dtype(str(dt).lower())
            dtypes[c] = dt
        self.dtypes = dtypes

    def cast(self, frame: pd.DataFrame) -> pd.DataFrame:
        out = frame.reindex(columns=self.columns)
        for c, dt in (self.dtypes or {}).items():
            if out[c].dtype != dt:
                out[c] = out[c].astype(dt)
        return out


class CarriedKinds:
    """The type each input column is carried with, decided over every chunk of a CSV.

    :func:`~mudeca.scenarios.io.fused.carried_columns` decides per table whether a
    column keeps its type (its values written back give the file's text) or is
    carried as text; over chunks, a column whose chunks disagree is text (as it
    is for the whole table: a column that holds ``1.5`` in one chunk and ``297``
    in another is text there too).  Give :meth:`add` each chunk as it is read
    (``stream_loop(..., inspect=kinds.add)``), then ``write_fused(..., kinds=kinds)``:
    the chunks written then need no check of their own.
    """

    def __init__(self) -> None:
        self._seen: dict[str, set[str]] = {}
        self._bg: Background | None = None  # the chunks' checks, beside the loop

    def reset(self) -> None:
        """Forget the chunks seen (the table is read again)."""
        self.close()
        self._seen = {}

    def add(self, read: Any) -> None:
        """Take a chunk (an object with ``frame`` and ``cells``), checked on a worker thread."""
        self.submit(self._add, read.frame, read.cells)

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run ``fn(*args)`` on the checks' thread, after the chunks' checks (a Future)."""
        if self._bg is None:
            self._bg = Background(depth=2, name="mudeca-kinds")
        return self._bg.submit(fn, *args)

    def _add(self, frame: pd.DataFrame, cells: Any) -> None:
        for c, s in carried_columns(RawRows(frame, cells)).items():
            self._seen.setdefault(str(c), set()).add(str(s.dtype))

    def close(self, cancel: bool = False) -> None:
        """Wait for the checks of the chunks taken (raising a check's exception); with
        ``cancel`` (the read failed), drop those not started instead."""
        bg, self._bg = self._bg, None
        if bg is not None:
            try:
                if not cancel:
                    bg.wait()
            finally:
                bg.close(cancel=True)

    def kinds(self) -> dict[str, str]:
        """Per column, the carried type (``object``: carried as text)."""
        self.close()
        return self.seen()

    def seen(self) -> dict[str, str]:
        """:meth:`kinds` of the chunks checked so far (on the checks' thread: no wait)."""
        out = {}
        for c, ks in self._seen.items():
            if len(ks) == 1:
                out[c] = next(iter(ks))
            elif ks <= {"int64", "Int64"}:
                out[c] = "Int64"
            else:
                out[c] = "object"
        return out


class ChunkWatch:
    """Watches the chunks the loop reads, for :func:`write_fused`: their carried types and,
    while the table is one chunk, the chunk itself.

    Give :meth:`add` each chunk as it is read (``stream_loop(..., inspect=watch.add)``,
    :meth:`reset` before the table is read again); then
    ``write_fused(..., kinds=watch.kinds, chunks=watch.chunks())`` writes a table
    of one chunk without reading it again (a longer table is read again chunk
    by chunk: only its first chunk is ever held here, until the second comes).

    With ``out`` (the output table), the writer's work on the first chunk that
    needs no loop result (its carried columns, or its lines as they are in the
    file) is done on a worker thread while the loop runs (:meth:`prepared`).

    Parameters
    ----------
    kinds : CarriedKinds, optional
        Also shown every chunk (CSV to Parquet).
    out : str or path-like, optional
        The output table.
    """

    def __init__(self, kinds: CarriedKinds | None = None, out: PathArg | None = None) -> None:
        self.kinds = kinds
        self._chunk: Any = None
        self._seen = 0
        self._fmt = None if out is None else _table_format(out)
        self._prep: Any = None  # the first chunk's writer work (a Future)
        self._bg: Background | None = None

    def reset(self) -> None:
        """Forget the chunks seen (the table is read again)."""
        if self.kinds is not None:
            self.kinds.reset()
        self.close(cancel=True)
        self._chunk, self._seen = None, 0

    def add(self, read: Any) -> None:
        """Take a chunk (an object with ``frame`` and ``cells``)."""
        if self.kinds is not None:
            self.kinds.add(read)
        self._seen += 1
        self._chunk = read if self._seen == 1 else None
        self._prep = None
        if self._seen == 1 and self._fmt is not None and len(read.frame):
            if self.kinds is not None:  # after the chunk's check, on its thread
                self._prep = self.kinds.submit(self._prepare, read)
            else:
                self._bg = Background(depth=1, name="mudeca-prepare")
                self._prep = self._bg.submit(self._prepare, read)

    def _prepare(self, read: Any) -> tuple[str, Any]:
        if self._fmt == "parquet":
            return "frame", _carried(read, None if self.kinds is None else self.kinds.seen())
        lines = None
        cells = read.cells
        if not set(_ADDED) & {str(c) for c in read.frame.columns} and cells is not None \
                and cells.fmt == "csv":
            lines = _plain_lines(data_lines(cells.data), len(read.frame), read.frame.shape[1])
        return ("lines", lines) if lines is not None else ("frame", _carried(read, None))

    def prepared(self) -> tuple[str, Any] | None:
        """The writer's work on the table's one chunk (``("lines", Arrow strings)`` or
        ``("frame", carried columns)``), or None; raises that work's exception."""
        prep, self._prep = self._prep, None
        try:
            return prep.result() if prep is not None and self.chunks() is not None else None
        finally:
            self.close()

    def close(self, cancel: bool = False) -> None:
        """Stop the worker thread of :meth:`prepared` (``cancel``: without its work)."""
        bg, self._bg = self._bg, None
        if cancel:
            self._prep = None
        if bg is not None:
            bg.close(cancel=cancel)

    def chunks(self) -> list[Any] | None:
        """The table's one chunk, or None (more than one: read the table again)."""
        return [self._chunk] if self._seen == 1 and len(self._chunk.frame) else None


def _carried(read: Any, kinds: dict[str, str] | None) -> pd.DataFrame:
    """A chunk's carried columns; with ``kinds``, typed as decided over the file."""
    if kinds is None:
        return carried_columns(RawRows(read.frame, read.cells))
    frame = read.frame.copy()
    text = None
    for c, k in kinds.items():
        if k == "object":
            if text is None:
                text = read.cells.text()
            raw = text[c].to_numpy(dtype=object)
            frame[c] = pd.Series(np.where(raw == "", None, raw), index=frame.index,
                                 dtype=object)
        elif str(frame[c].dtype) != k:
            frame[c] = frame[c].astype(k)
    return frame


def _fused_template(run: StreamedLoop, sensors: SensorSet) -> pd.DataFrame:
    """Fused rows of one track (or none): the fused columns and their types."""
    labels = run.labels
    good = np.flatnonzero(labels >= 0)
    idx = good[labels[good] == labels[good[0]]] if good.size else good
    return fused_frame(run.plots.take(idx), labels[idx].astype(np.int64), sensors)


def write_fused(
    out: PathArg,
    source: PathArg,
    run: StreamedLoop,
    sensors: SensorSet,
    *,
    rows: int | None = None,
    chunks: Iterable[Any] | None = None,
    kinds: CarriedKinds | None = None,
    advance: Callable[[int], object] | None = None,
    release: bool = False,
    prepared: tuple[str, Any] | None = None,
) -> int:
    """Write the ``fuse`` table of a run to ``out`` (CSV or Parquet by extension).

    Parameters
    ----------
    out : str or path-like
        The output table.
    source : str or path-like
        The input plots table, read again chunk by chunk.
    run : StreamedLoop
        The loop's run on it, with ``keep=True``.
    sensors : SensorSet
    rows : int, optional
        Rows per chunk.
    chunks : iterable, optional
        The input's rows already read (objects with ``frame`` and ``cells``),
        instead of reading ``source`` again.
    kinds : CarriedKinds, optional
        From a CSV to Parquet: the carried columns' types, collected while the
        loop read the table (otherwise the table is read once more for them).
    advance : callable, optional
        Progress: called with the plot rows written.
    prepared : tuple, optional
        With ``chunks`` of one chunk: :meth:`ChunkWatch.prepared`, the writer's
        work on it done already.
    release : bool
        When the run has no fused rows yet (``stream_loop(..., fuse=False)``):
        drop its plots and labels once they are fused (``run.plots`` and
        ``run.labels`` become ``None``), before the fused rows are written.

    Returns
    -------
    int
        Rows written.
    """
    spill = run.spill
    spilled = None if spill is None else SpilledFusion(spill, sensors)
    try:
        return _write_fused(out, source, run, sensors, rows, chunks, kinds, advance, release,
                            prepared, spilled)
    finally:
        if spilled is not None:
            spilled.close()
        if spill is not None:
            spill.close()


def _write_fused(out: PathArg, source: PathArg, run: StreamedLoop, sensors: SensorSet,
                 rows: int | None, chunks: Iterable[Any] | None, kinds: CarriedKinds | None,
                 advance: Callable[[int], object] | None, release: bool,
                 prepared: tuple[str, Any] | None, spilled: SpilledFusion | None) -> int:
    spill = run.spill
    if spilled is not None:
        assert spill is not None
        fused, template = None, spilled.template
    else:
        assert run.plots is not None and run.labels is not None and run.valid is not None
        fused = run.fused
        template = fused if fused is not None else _fused_template(run, sensors)
    parquet = _table_format(out) == "parquet"

    def reads() -> Iterator[Any]:
        if chunks is not None:
            yield from chunks
            return
        for read, _ in iter_table_chunks(source, rows):
            if len(read.frame):
                yield read

    if not parquet:
        kinds = None  # CSV to CSV: the text is the file's whatever the types
    elif kinds is None and _table_format(source) == "csv":  # decided over the whole file
        seen = CarriedKinds()
        for read in reads():
            seen.add(read)
        kinds = seen.kinds()
    elif kinds is not None:
        kinds = kinds.kinds()
    def results(row0: int, n: int, pos: int) -> tuple[Any, ...]:
        """Rows ``row0:row0 + n``'s validity and their valid plots' results, from ``pos``."""
        if spill is not None:
            valid = spill.read("valid", row0, row0 + n)
            k = int(valid.sum())
            p, lab = spill.plots(pos, pos + k)
            return valid, k, p.z, lab, sensors.is_3d[p.sensor]
        valid = run.valid[row0:row0 + n]
        k = int(valid.sum())
        return (valid, k, run.plots.z[pos:pos + k], run.labels[pos:pos + k],
                sensors.is_3d[run.plots.sensor[pos:pos + k]])

    written = 0
    with atomic_output(out) as tmp:
        sink = _ParquetSink(tmp) if parquet else _CsvSink(tmp)
        try:
            # the sink's work (texts, Arrow tables, the file) on the worker thread, the
            # fusion here meanwhile; the fused rows' CSV text half here, half there
            with Background(depth=2) as bg:
                row0 = pos = 0
                plan: _Plan | None = None
                for read in reads():
                    n = len(read.frame)
                    valid, k, zc, lab, i3 = results(row0, n, pos)
                    row0, pos = row0 + n, pos + k
                    if plan is None:
                        plan = _Plan([str(c) for c in read.frame.columns], template)
                        sink.prep = prepared if chunks is not None else None
                        bg.submit(sink.begin, plan, read, template, kinds, valid, zc, lab, i3)
                    bg.submit(sink.plots, plan, read, kinds, valid, zc, lab, i3)
                    written += n
                    if advance is not None:
                        advance(n)
                assert plan is not None, "no rows"
                if spilled is not None:  # merged from the runs on disk, a part at a time
                    run.n_fused = spilled.n_rows
                    for part in spilled.parts(FUSED_ROWS_PER_CHUNK):
                        _put_fused(bg, sink, plan, part, parquet)
                        written += len(part)
                    return written
                if fused is None:  # fused now, after the plot rows: the smaller peak of memory
                    groups = fused_groups(run.plots, run.labels, sensors, threads=True)
                    if release:  # the kept plots are fused: gone before the groups are joined
                        n_kept = len(run.labels)
                        run.plots = run.labels = None
                        release_memory(n_kept)
                    fused = groups[0] if len(groups) == 1 else sorted_concat(groups)
                run.n_fused = len(fused)
                for a in range(0, len(fused), FUSED_ROWS_PER_CHUNK):
                    part = fused.iloc[a:a + FUSED_ROWS_PER_CHUNK]
                    _put_fused(bg, sink, plan, part, parquet)
                    written += len(part)
        finally:
            sink.close()
    return written


def _put_fused(bg: Background, sink: Any, plan: _Plan, part: pd.DataFrame, parquet: bool
               ) -> None:
    """Hand a part of the fused rows to the sink (a CSV's text half here, half there)."""
    if parquet or len(part) < 2:
        bg.submit(sink.fused, plan, part)
    else:
        half = len(part) // 2
        bg.submit(sink.fused, plan, part.iloc[:half])
        bg.submit(sink.put, _CsvSink.text(plan, part.iloc[half:]))


class _CsvSink:
    def __init__(self, path: Any) -> None:
        self._f = open(path, "wb")  # noqa: SIM115 (closed by close())
        self.prep: tuple[str, Any] | None = None  # the first chunk's, prepared

    def begin(self, plan: _Plan, read: Any, *_: Any) -> None:
        self._f.write(header_csv(plan.columns))

    def plots(self, plan: _Plan, read: Any, kinds: Any, valid: np.ndarray, zc: np.ndarray,
              lab: np.ndarray, is3: np.ndarray) -> None:
        n = len(read.frame)
        lines = carried = None
        cells = read.cells
        prep, self.prep = self.prep, None
        if prep is not None:  # ChunkWatch.prepared
            lines, carried = (prep[1], None) if prep[0] == "lines" else (None, prep[1])
        elif plan.fast_csv and cells is not None and cells.fmt == "csv":
            lines = _plain_lines(data_lines(cells.data), n, read.frame.shape[1])
        if lines is None:
            frame = plot_rows(carried if carried is not None else _carried(read, None), valid,
                              zc, lab, is3)
            frame = frame.reindex(columns=plan.columns)
            self._f.write(frame_csv(frame))
            return
        r, az, el, track = compensated_columns(n, valid, zc, lab, is3)
        cols = ["plot", lines, *(float_texts(v, arrow=True) for v in (r, az, el)),
                int_texts(track), *[""] * plan.fused_only]
        self._f.write(join_rows(cols, n))

    @staticmethod
    def text(plan: _Plan, part: pd.DataFrame) -> bytes:
        """Fused rows as CSV lines."""
        return frame_csv(part.reindex(columns=plan.columns))

    def fused(self, plan: _Plan, part: pd.DataFrame) -> None:
        self._f.write(self.text(plan, part))

    def put(self, data: bytes) -> None:
        self._f.write(data)

    def close(self) -> None:
        self._f.close()


class _ParquetSink:
    def __init__(self, path: Any) -> None:
        self._path = path
        self._w = None
        self._schema = None
        self._first: pd.DataFrame | None = None
        self.prep: tuple[str, Any] | None = None  # the first chunk's, prepared

    def begin(self, plan: _Plan, read: Any, fused: pd.DataFrame, kinds: Any, valid: np.ndarray,
              zc: np.ndarray, lab: np.ndarray, is3: np.ndarray) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        prep, self.prep = self.prep, None
        carried = prep[1] if prep is not None else _carried(read, kinds)
        first = nullable_ints(plot_rows(carried, valid, zc, lab, is3))
        self._first = first
        plan.fix_types(first, fused)
        template = plan.cast(pd.concat([nullable_ints(first.head(2)), nullable_ints(fused.head(2))],
                                       ignore_index=True, sort=False))
        self._schema = pa.Schema.from_pandas(template, preserve_index=False)
        self._w = pq.ParquetWriter(self._path, self._schema)

    def _write(self, plan: _Plan, frame: pd.DataFrame) -> None:
        import pyarrow as pa

        table = pa.Table.from_pandas(plan.cast(frame), schema=self._schema, preserve_index=False)
        self._w.write_table(table)

    def plots(self, plan: _Plan, read: Any, kinds: Any, valid: np.ndarray, zc: np.ndarray,
              lab: np.ndarray, is3: np.ndarray) -> None:
        if self._first is not None:  # built by begin()
            frame, self._first = self._first, None
        else:
            frame = nullable_ints(plot_rows(_carried(read, kinds), valid, zc, lab, is3))
        self._write(plan, frame)

    def fused(self, plan: _Plan, part: pd.DataFrame) -> None:
        self._write(plan, nullable_ints(part.reset_index(drop=True)))

    def close(self) -> None:
        if self._w is not None:
            self._w.close()
