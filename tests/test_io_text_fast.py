"""The fast text paths of the I/O give exactly the slow paths' text.

:func:`~mudeca.scenarios.io.float_text.float_texts` is ``repr`` of every
float (``""`` for NaN) -- on random bit patterns over the whole range, ties
between two shortest digit strings, powers of ten and two, the bounds of the
positional layout -- and the plain-lines reader of
:meth:`~mudeca.scenarios.io.table_text.SourceCells.text` gives pandas' cells,
and declines any text it does not read the same way.
"""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mudeca.scenarios.io import float_text
from mudeca.scenarios.io.float_text import _repr_texts, float_texts
from mudeca.scenarios.io.table_text import _plain_table, read_csv_table


def _cases() -> np.ndarray:
    rng = np.random.default_rng(5)
    bits = rng.integers(0, 2**63, 200_000, dtype=np.uint64)
    bits |= rng.integers(0, 2, bits.size, dtype=np.uint64) << np.uint64(63)
    parts = [bits.view(np.float64),
             rng.standard_normal(50_000) * 10.0 ** rng.integers(-30, 30, 50_000),
             np.round(rng.standard_normal(20_000) * 1e4, 3),
             rng.integers(-10**9, 10**9, 20_000).astype(np.float64),
             rng.integers(0, 2**53, 20_000).astype(np.float64) + 0.25,  # ties above 2**50
             np.array([10.0**k for k in range(-323, 309)]),
             np.array([9.999999999999999 * 10.0**k for k in range(-320, 300)]),
             np.array(float_text._HARD)]
    for e in range(-60, 60, 7):
        m = rng.integers(2**52, 2**53, 5_000, dtype=np.int64).astype(np.float64)
        parts.append(np.ldexp(m, e))
    v = np.concatenate(parts)
    return np.concatenate([v, -v])


def test_float_texts_are_repr():
    v = _cases()
    want = ["" if x != x else repr(x) for x in v.tolist()]
    assert float_texts(v) == want
    assert float_texts(v, arrow=True).to_pylist() == want
    assert float_texts(v[:0]) == [] and float_texts(v[:0], arrow=True).to_pylist() == []


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=50))
def test_float_texts_are_repr_for_any_floats(xs):
    v = np.array(xs, dtype=np.float64)
    assert float_texts(v) == ["" if x != x else repr(x) for x in xs]


def test_float_texts_without_arrow_digits_are_repr(monkeypatch):
    monkeypatch.setattr(float_text, "_arrow_agrees", lambda: False)
    v = np.array([1.0, np.nan, 1e-5, 1e16, -0.0])
    assert float_texts(v) == _repr_texts(v) == ["1.0", "", "1e-05", "1e+16", "-0.0"]


def _pandas_text(raw: bytes) -> pd.DataFrame:
    df = pd.read_csv(io.BytesIO(raw), dtype=str, keep_default_na=False, na_filter=False,
                     skipinitialspace=True)
    return df.astype(object).fillna("")


PLAIN = ("\ufeffa,b,c,d\n1,NA,007,\n2.50,null,x y ,4e5000\n,,,\n")


@pytest.mark.parametrize("text, plain", [
    (PLAIN, True),
    ("\n\na,b\n1,2\n3,4", True),  # blank lines before the header, no final newline
    ("a,b\n1,2\n\n3,4\n", False),  # a blank line
    ("a,b\n1, 2\n", False),  # a space after a comma
    ("a,b\n 1,2\n", False),
    ("a,b\n\"1\",2\n", False),  # quotes
    ("a,b\r\n1,2\r\n", False),
    ("a,b\n1\t,2\n", False),
    ("a,b\n1,2\n3\n", False),  # a short line
    ("a\n1\n2\n", False),  # one column
])
def test_plain_lines_read_as_pandas_reads_them(text, plain):
    raw = text.encode()
    r = read_csv_table(raw, "p.csv")
    got = _plain_table(raw, r.cells.rows)
    assert (got is not None) == plain
    want = _pandas_text(raw)
    pd.testing.assert_frame_equal(r.cells.text(), want)
    for c in want.columns:
        assert r.cells.column_text(c).tolist() == want[c].tolist()
        assert r.cells.column_text(c).dtype == object
    if got is not None:
        assert got.column_names == list(want.columns)
        assert {c: got.column(c).to_pylist() for c in got.column_names} == \
            {c: want[c].tolist() for c in want.columns}
    assert _plain_table(raw, None) is None


def test_frame_csv_writes_what_pandas_writes_for_every_kind_of_column():
    from mudeca.scenarios.io.csv_text import frame_csv, join_rows

    n = 60
    rng = np.random.default_rng(3)
    df = pd.DataFrame({
        "u": rng.integers(0, 2**63, n, dtype=np.uint64) + np.uint64(2**63 - 1),
        "i": rng.integers(-2**62, 2**62, n),
        "i8": rng.integers(-100, 100, n).astype(np.int8),
        "b": rng.integers(0, 2, n).astype(bool),
        "B": pd.array([True, None, False] * (n // 3), dtype="boolean"),
        "I32": pd.array([1, None, -7] * (n // 3), dtype="Int32"),
        "U": pd.array([2**64 - 1, None, 0] * (n // 3), dtype="UInt64"),
        "nan": np.full(n, np.nan),
        "f": _cases()[:n],
        "o": pd.Series(["", None, "a\r\nb", 'say "hi"'] * (n // 4), dtype=object),
    })
    assert frame_csv(df, header=True) == df.to_csv(index=False).encode()
    assert frame_csv(df) == df.to_csv(index=False, header=False).encode()
    assert join_rows(["a", "b"], 3) == b"a,b\na,b\na,b\n"
    assert join_rows([["x", "y"], "k"]) == b"x,k\ny,k\n"
    assert join_rows([[], "k"]) == b""


def test_join_rows_joins_runs_of_constant_cells():
    import pyarrow as pa

    from mudeca.scenarios.io.csv_text import join_rows

    a, b = pa.array(["1", "22"]), ["x", ""]
    assert join_rows([a, "", "", b, "k", ""]) == b"1,,,x,k,\n22,,,,k,\n"
    assert join_rows(["p", a, b]) == b"p,1,x\np,22,\n"
    assert join_rows([a]) == b"1\n22\n"
    assert join_rows(["", ""], 2) == b",\n,\n"
