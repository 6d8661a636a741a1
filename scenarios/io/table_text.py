"""A CSV table as text: encoding, delimiter, parsing, and the exact text of its cells.

:func:`read_csv_table` turns the bytes of a CSV file into a pandas frame (the
types pandas infers; the ``sensor`` and label columns as strings), the file
line number of every row, the lines that are not UTF-8 text, and a
:class:`SourceCells` that gives back the exact text of any cell when a message
or a carried-through column needs it.  :func:`utf8_problems` serves the TOML
readers too.

The problems found here are one-line :class:`~mudeca.scenarios.io.errors.InputError`
messages naming the file and line, e.g.
``plots.csv: line 1: fields are separated by ';', not commas`` or
``plots.csv: line 7: not UTF-8 text (byte 0xe9 at column 12)``.
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.scenarios.io.errors import InputError

__all__ = [
    "NA_STRINGS",
    "CsvRead",
    "SourceCells",
    "data_lines",
    "missing_word",
    "read_csv_table",
    "space_starts_field",
    "strip_bom",
    "utf8_problems",
]

#: pandas' default NA strings: a numeric cell holding one of them is missing.
#: The ``sensor`` column uses only ``""`` so that a sensor may be called "NA".
NA_STRINGS: tuple[str, ...] = (
    "", "#N/A", "#N/A N/A", "#NA", "-1.#IND", "-1.#QNAN", "-NaN", "-nan", "1.#IND",
    "1.#QNAN", "<NA>", "N/A", "NA", "NULL", "NaN", "None", "n/a", "nan", "null",
)
#: The NA strings that spell a floating-point NaN (reported as "is NaN").
_NAN_STRINGS = frozenset({"-1.#IND", "-1.#QNAN", "-NaN", "-nan", "1.#IND", "1.#QNAN", "NaN",
                          "nan"})
_STRING_COLUMNS = ("sensor",)
_BOM = b"\xef\xbb\xbf"
_DELIMITERS = {";": "';'", "\t": "tabs", "|": "'|'"}
_SURROGATE = re.compile("[\udc80-\udcff]")


def strip_bom(raw: bytes) -> bytes:
    """The bytes without a leading UTF-8 byte-order mark."""
    return raw[len(_BOM):] if raw.startswith(_BOM) else raw


def missing_word(text: str) -> str:
    """How a missing cell's text is described: ``empty``, ``NaN`` or ``'NA' (a missing value)``."""
    if not text.strip():
        return "empty"
    if text.strip() in _NAN_STRINGS:
        return "NaN"
    return f"{text!r} (a missing value)"


def utf8_problems(raw: bytes, src: str) -> dict[int, str]:
    """The lines of ``raw`` that are not UTF-8 text: ``{line: reason}`` (empty when all are).

    The reason names the first bad byte of the line and its column (in
    characters, 1-based), e.g. ``not UTF-8 text (byte 0xe9 at column 12)``.

    Raises
    ------
    InputError
        The file starts with a UTF-16 byte-order mark (it is not UTF-8 at all).
    """
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise InputError(f"{src}: the file is UTF-16 text, not UTF-8: save it as UTF-8",
                         path=src)
    try:
        raw.decode("utf-8")
        return {}
    except UnicodeDecodeError:
        pass
    text = raw.decode("utf-8", "surrogateescape")
    out: dict[int, str] = {}
    line, pos = 1, 0
    for m in _SURROGATE.finditer(text):  # error path: one step per bad byte
        line += text.count("\n", pos, m.start())
        pos = m.start()
        if line not in out:
            col = m.start() - (text.rfind("\n", 0, m.start()) + 1) + 1
            out[line] = f"not UTF-8 text (byte 0x{ord(m.group()) - 0xDC00:02x} at column {col})"
    return out


def _first_lines(raw: bytes):
    """The lines of ``raw`` one by one, without splitting the whole file."""
    start = 0
    while start < len(raw):
        end = raw.find(b"\n", start)
        end = len(raw) if end < 0 else end
        yield raw[start:end].rstrip(b"\r")
        start = end + 1


def _check_header(raw: bytes, src: str) -> None:
    """The header line: separated by commas (not ``;``, tabs or ``|``), no name twice."""
    for k, ln in enumerate(_first_lines(raw)):
        if not ln.strip():
            continue
        header = ln.decode("utf-8", "replace")
        if "," not in header:
            counts = {d: header.count(d) for d in _DELIMITERS}
            d = max(counts, key=lambda c: counts[c])
            if counts[d]:
                raise InputError(
                    f"{src}: line {k + 1}: fields are separated by {_DELIMITERS[d]}, not commas",
                    path=src, line=k + 1)
        try:
            names = next(csv.reader([header], skipinitialspace=True))
        except (csv.Error, StopIteration):
            return  # pandas reports it
        seen: set[str] = set()
        for name in names:
            if name in seen and name:
                raise InputError(f"{src}: line {k + 1}: column {name!r} appears twice in the "
                                 "header", path=src, line=k + 1, key=name)
            seen.add(name)
        return


def _line_numbers(raw: bytes, n_rows: int) -> NDArray[np.int64]:
    """File line numbers (1-based) of the data rows of a CSV read by pandas.

    pandas skips blank (whitespace-only) lines; the numbers here skip them
    too so that messages point at the right line.  A row with a quoted field
    that spans lines is numbered by the line it starts on.  If the count
    still does not match, rows are numbered by position (+2).
    """
    fallback = np.arange(n_rows, dtype=np.int64) + 2
    n_lines = raw.count(b"\n") + (0 if raw.endswith(b"\n") or not raw else 1)
    if n_lines == n_rows + 1 and (b"\r" not in raw or raw.count(b"\r") == raw.count(b"\r\n")):
        return fallback  # no blank lines: the common, fast case
    nonblank = np.array(
        [k + 1 for k, ln in enumerate(raw.splitlines()) if ln.strip()], dtype=np.int64
    )
    if len(nonblank) == n_rows + 1:
        return nonblank[1:]
    if b'"' in raw:  # quoted fields over several lines: follow the records
        starts, prev = [], 0
        try:
            reader = csv.reader(io.StringIO(strip_bom(raw).decode("utf-8", "replace"),
                                            newline=""), skipinitialspace=True)
            for rec in reader:
                if any(f.strip() for f in rec):
                    starts.append(prev + 1)
                prev = reader.line_num
        except csv.Error:
            return fallback
        if len(starts) == n_rows + 1:
            return np.array(starts[1:], dtype=np.int64)
    return fallback


def data_lines(raw: bytes) -> bytes:
    """The bytes after a CSV's header line (and the blank lines before it)."""
    start = 0
    while True:
        end = raw.find(b"\n", start)
        if end < 0:
            return b""
        if raw[start:end].strip():
            return raw[end + 1:]
        start = end + 1


def _plain_body(data: bytes, n_cols: int) -> bool:
    """Whether ``data`` may be lines that a split at commas reads as pandas does.

    No quote, CR or tab, no space at the start of a field, two columns or
    more; :func:`_plain_table` then requires ``n_cols`` fields on every line
    (no blank line either) and as many rows as pandas read.
    """
    return not (n_cols < 2 or not data or any(t in data for t in (b'"', b"\r", b"\t"))
                or space_starts_field(data))


def space_starts_field(data: bytes) -> bool:
    """Whether a field of CSV text ``data`` starts with a space (at its start, after a comma
    or a newline); a scan for a space first, the pairs only when there is one."""
    return b" " in data and (data.startswith(b" ") or b", " in data or b"\n " in data)


def _plain_table(raw: bytes, rows: int | None) -> Any:
    """The cells of a CSV of plain lines (:func:`_plain_body`) as text, by Arrow; else None.

    A :class:`pyarrow.Table` of strings named as pandas names the header's
    columns (repeated ones numbered), as :func:`read_csv_table` reads it;
    ``rows``: the rows pandas read (None: unknown, not read here).
    """
    if rows is None:
        return None
    import pyarrow as pa
    import pyarrow.csv as pcsv

    try:
        names = [str(c) for c in pd.read_csv(io.BytesIO(raw), nrows=0, dtype=str,
                                             skipinitialspace=True).columns]
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError):
        return None
    body = data_lines(raw)
    if len(set(names)) != len(names) or not _plain_body(body, len(names)):
        return None
    keys = [f"c{k}" for k in range(len(names))]
    try:  # a line of another number of fields is an error here
        table = pcsv.read_csv(
            pa.py_buffer(body),
            read_options=pcsv.ReadOptions(column_names=keys),
            parse_options=pcsv.ParseOptions(quote_char=False, double_quote=False,
                                            escape_char=False, ignore_empty_lines=False),
            convert_options=pcsv.ConvertOptions(column_types=dict.fromkeys(keys, pa.string()),
                                                strings_can_be_null=False, check_utf8=True))
    except (pa.ArrowInvalid, UnicodeDecodeError):
        return None
    if table.num_rows != rows:
        return None
    return table.rename_columns(names)


@dataclass(eq=False)
class SourceCells:
    """The cells of a table as the file holds them, read only when asked.

    Parameters
    ----------
    fmt : str
        ``"csv"`` or ``"parquet"``.
    data : bytes
        The file's bytes (for CSV, as given to pandas).
    rows : int, optional
        The data rows pandas read in them.
    """

    fmt: str
    data: bytes = field(repr=False)
    rows: int | None = None
    _text: pd.DataFrame | None = field(default=None, init=False, repr=False)
    _null: dict[str, NDArray[np.bool_]] = field(default_factory=dict, init=False, repr=False)
    _plain: Any = field(default=None, init=False, repr=False)

    def _arrow(self) -> Any:
        """The plain lines' cells as an Arrow table of strings (:func:`_plain_table`), or None."""
        if self._plain is None:
            table = _plain_table(self.data, self.rows) if self.fmt == "csv" else None
            self._plain = False if table is None else table
        return self._plain if self._plain is not False else None

    def arrow_column(self, column: str) -> Any:
        """A CSV column's exact text as a :class:`pyarrow.ChunkedArray` of strings when its
        lines are plain (:meth:`text`), else None."""
        table = self._arrow()
        if table is None or column not in table.column_names:
            return None
        return table.column(column)

    def column_text(self, column: str) -> NDArray[np.object_] | None:
        """A CSV column's cells as their exact text (:meth:`text`); ``None`` for Parquet."""
        if self.fmt != "csv":
            return None
        col = self.arrow_column(column) if self._text is None else None
        if col is not None:
            return col.to_numpy()
        return self.text()[column].to_numpy(dtype=object)

    def text(self) -> pd.DataFrame | None:
        """Every cell of a CSV as its exact text (``""`` when empty); ``None`` for Parquet.

        Plain lines (no quotes, CR, tabs or spaces at a field's start, every
        line with every field) are split by Arrow's CSV reader; any other text
        by pandas' reader as the table was read.
        """
        if self.fmt != "csv":
            return None
        if self._text is None and self._arrow() is not None:
            table = self._arrow()
            self._text = pd.DataFrame(
                {c: table.column(c).to_numpy() for c in table.column_names},
                index=pd.RangeIndex(table.num_rows), dtype=object, copy=False)
        if self._text is None:
            df = pd.read_csv(io.BytesIO(self.data), dtype=str, keep_default_na=False,
                             na_filter=False, skipinitialspace=True)
            self._text = df.astype(object).fillna("")
        return self._text

    def missing_word(self, column: str, i: int) -> str:
        """Why the missing cell of ``column`` at row position ``i`` is missing (see above).

        Parquet cells are ``empty (null)`` or ``NaN``.
        """
        text = self.text()
        if text is not None:
            return missing_word(str(text[column].iloc[i]))
        if column not in self._null:
            import pyarrow.parquet as pq

            col = pq.read_table(io.BytesIO(self.data), columns=[column]).column(0)
            self._null[column] = col.is_null().to_numpy(zero_copy_only=False)
        return "empty (null)" if self._null[column][i] else "NaN"


@dataclass(frozen=True, eq=False)
class CsvRead:
    """What :func:`read_csv_table` read.

    Attributes
    ----------
    frame : pandas.DataFrame
        The table, types as pandas infers them (``sensor`` and the text columns
        as strings).
    line : ndarray of int
        Each row's file line number (header = line 1).
    not_utf8 : dict of int to str
        ``{line: reason}`` of the data lines that are not UTF-8 text (their bad
        bytes read as U+FFFD); the header is never among them (it is an error).
    cells : SourceCells
        The exact text of the cells.
    """

    frame: pd.DataFrame
    line: NDArray[np.int64]
    not_utf8: dict[int, str]
    cells: SourceCells


def read_csv_table(raw: bytes, src: str, text_columns: Iterable[str] = ()) -> CsvRead:
    """Read the bytes of a CSV plots table.

    Parameters
    ----------
    raw : bytes
        The file's content (a UTF-8 byte-order mark is allowed).
    src : str
        The file name, for messages.
    text_columns : iterable of str
        Columns to read as strings whatever they hold (``--associate-by``
        labels: ``4e5000`` is an address, not a number); an NA string (empty,
        ``NaN``, ``NA``...) is missing there.

    Returns
    -------
    CsvRead

    Raises
    ------
    InputError
        Empty file, UTF-16 text, a header that is not UTF-8 or is separated by
        ``;``, tabs or ``|``, or a line pandas cannot parse (ragged rows,
        unbalanced quotes).
    """
    bad = utf8_problems(raw, src)
    if bad:
        first = min(bad)
        header_line = next((k + 1 for k, ln in enumerate(raw.splitlines()) if ln.strip()), 1)
        if first <= header_line:
            raise InputError(f"{src}: line {first}: {bad[first]}", path=src, line=first)
        raw = raw.decode("utf-8", "replace").encode("utf-8")
    _check_header(strip_bom(raw), src)
    text_columns = tuple(text_columns)
    try:
        header = pd.read_csv(io.BytesIO(raw), nrows=0, skipinitialspace=True).columns
        na = {c: ([""] if c in _STRING_COLUMNS else list(NA_STRINGS)) for c in header}
        dtype = {c: str for c in (*_STRING_COLUMNS, *text_columns) if c in header}
        df = pd.read_csv(io.BytesIO(raw), dtype=dtype, skipinitialspace=True,
                         keep_default_na=False, na_values=na)
    except pd.errors.EmptyDataError:
        raise InputError(f"{src}: the file is empty (no header line)", path=src) from None
    except (pd.errors.ParserError, ValueError, OverflowError) as err:
        msg = " ".join(str(err).split())
        raise InputError(f"{src}: cannot parse CSV: {msg}", path=src) from None
    line = _line_numbers(raw, len(df))
    if not df.index.equals(pd.RangeIndex(len(df))):  # pandas took column 1 as an index
        raise InputError(f"{src}: line {line[0]}: more fields than the header's {len(header)} "
                         "(a comma too many?)", path=src, line=int(line[0]))
    return CsvRead(df, line, bad, SourceCells("csv", raw, len(df)))
