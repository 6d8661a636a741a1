"""The text ``repr`` gives 64-bit floats, for a whole column at once.

``repr`` of a float (the text ``pandas.DataFrame.to_csv`` writes) is its
shortest round-trip decimal digits -- the fewest digits that read back as the
same float, the nearest such when there are several -- laid out by Python's
rule: positional (``297.0``, ``0.0001``, ``9999999999999998.0``) when the
decimal point falls within 16 digits, else with an exponent of at least two
digits (``1e+16``, ``1e-05``, ``1.5e+300``).

:func:`float_texts` takes the digits from Arrow's cast of float64 to string
(its shortest round-trip digits, with the same choice between equally near
digit strings as ``repr``: round half to even) and lays them out as Python
does in one compiled pass (:func:`_layout`, :mod:`mudeca.tracker.compiled`; it
releases the GIL, so that columns are laid out in threads side by side).
Arrow's own layout differs (``1`` for ``1.0``, ``1e-8``), its digits do not;
a fixed set of hard cases (ties, powers of two, subnormals, the bounds of the
positional layout) is checked against ``repr`` once per process, and where
they disagree -- another Arrow, or no numba -- every cell is ``repr``'s own.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.compiled import AVAILABLE, jit

__all__ = ["float_texts"]

#: Longest text of a float64 (``-1.2345678901234567e-308``), with room to spare.
_MAX_LEN = 26


@jit(nogil=True)
def _layout(offsets: NDArray[np.int64], data: NDArray[np.uint8], buf: NDArray[np.uint8],
            out: NDArray[np.uint8], out_offsets: NDArray[np.int64]) -> int:  # pragma: no cover
    """Arrow's float texts (``offsets``, ``data``) laid out as ``repr``; NaN as ``""``.

    Writes the texts one after another into ``out``, their ends in
    ``out_offsets[1:]``; returns the bytes written.  ``buf``: room for the
    longest text's digits.
    """
    n = offsets.shape[0] - 1
    pos = 0
    out_offsets[0] = 0
    for i in range(n):
        p = offsets[i]
        e = offsets[i + 1]
        neg = data[p] == 45  # '-'
        if neg:
            p += 1
        c = data[p]
        if c == 110:  # 'nan': missing, empty
            out_offsets[i + 1] = pos
            continue
        if neg:
            out[pos] = 45
            pos += 1
        if c == 105:  # 'inf'
            out[pos] = 105
            out[pos + 1] = 110
            out[pos + 2] = 102
            pos += 3
            out_offsets[i + 1] = pos
            continue
        nd = 0  # mantissa digits, leading and trailing zeros included
        int_len = -1  # digits before the point
        exp = 0
        q = p
        while q < e:
            ch = data[q]
            if ch == 46:  # '.'
                int_len = nd
            elif ch == 101 or ch == 69:  # 'e', 'E'
                q += 1
                sign = 1
                if data[q] == 45:
                    sign = -1
                    q += 1
                elif data[q] == 43:
                    q += 1
                while q < e:
                    exp = exp * 10 + (data[q] - 48)
                    q += 1
                exp *= sign
                break
            else:
                buf[nd] = ch
                nd += 1
            q += 1
        if int_len < 0:
            int_len = nd
        decpt = int_len + exp  # the point's place after the first digit of buf
        a = 0
        while a < nd and buf[a] == 48:  # leading zeros
            a += 1
            decpt -= 1
        b = nd
        while b > a and buf[b - 1] == 48:  # trailing zeros
            b -= 1
        if b == a:  # zero
            out[pos] = 48
            out[pos + 1] = 46
            out[pos + 2] = 48
            pos += 3
            out_offsets[i + 1] = pos
            continue
        k = b - a  # significant digits
        if decpt <= -4 or decpt > 16:  # d.ddde+XX
            out[pos] = buf[a]
            pos += 1
            if k > 1:
                out[pos] = 46
                pos += 1
                for j in range(a + 1, b):
                    out[pos] = buf[j]
                    pos += 1
            out[pos] = 101
            pos += 1
            x = decpt - 1
            if x < 0:
                out[pos] = 45
                x = -x
            else:
                out[pos] = 43
            pos += 1
            if x >= 100:
                out[pos] = 48 + x // 100
                pos += 1
            out[pos] = 48 + (x // 10) % 10
            out[pos + 1] = 48 + x % 10
            pos += 2
        elif decpt <= 0:  # 0.000ddd
            out[pos] = 48
            out[pos + 1] = 46
            pos += 2
            for _ in range(-decpt):
                out[pos] = 48
                pos += 1
            for j in range(a, b):
                out[pos] = buf[j]
                pos += 1
        elif decpt >= k:  # ddd000.0
            for j in range(a, b):
                out[pos] = buf[j]
                pos += 1
            for _ in range(decpt - k):
                out[pos] = 48
                pos += 1
            out[pos] = 46
            out[pos + 1] = 48
            pos += 2
        else:  # ddd.ddd
            for j in range(a, a + decpt):
                out[pos] = buf[j]
                pos += 1
            out[pos] = 46
            pos += 1
            for j in range(a + decpt, b):
                out[pos] = buf[j]
                pos += 1
        out_offsets[i + 1] = pos
    return pos


def _repr_texts(values: NDArray[np.float64]) -> list[str]:
    """``repr`` of each value, ``""`` for NaN (the reference of :func:`float_texts`)."""
    out = list(map(float.__repr__, values.tolist()))
    for i in np.flatnonzero(np.isnan(values)).tolist():
        out[i] = ""
    return out


def _arrow_texts(values: NDArray[np.float64]):
    """:func:`float_texts` through Arrow's digits and :func:`_layout`."""
    import pyarrow as pa
    import pyarrow.compute as pc

    arrow = pc.cast(pa.array(values, type=pa.float64()), pa.string())
    bufs = arrow.buffers()
    offsets = np.frombuffer(bufs[1], dtype=np.int32, count=len(arrow) + 1,
                            offset=arrow.offset * 4).astype(np.int64)
    data = (np.frombuffer(bufs[2], dtype=np.uint8) if bufs[2] is not None
            else np.zeros(1, np.uint8))
    longest = int(np.diff(offsets).max())
    out = np.empty(max(1, len(values) * max(_MAX_LEN, longest + 4)), np.uint8)
    out_offsets = np.empty(len(values) + 1, np.int64)
    end = _layout(offsets, data, np.empty(longest + 1, np.uint8), out, out_offsets)
    data_out = pa.py_buffer(out[:end].copy())
    if end < 2**31 - 1:
        return pa.StringArray.from_buffers(len(values), pa.py_buffer(out_offsets.astype(np.int32)),
                                           data_out)
    return pa.LargeStringArray.from_buffers(len(values), pa.py_buffer(out_offsets), data_out)


#: Floats whose text is easy to get wrong: ties between two shortest digit
#: strings, powers of two (an uneven rounding interval), subnormals, the
#: largest float, the bounds of the positional layout, signed zero.
_HARD = (
    2.0**50 + 0.25, 2.0**50 + 0.75, 2.0**50 + 1.25, 2.0**49 + 0.125, 2.0**49 + 0.375,
    2.0**49 + 0.625, 5e-324, 2.2250738585072014e-308, 2.225073858507201e-308,
    1.7976931348623157e308, 9007199254740993.0, 9999999999999998.0, 1e16, 1e15, 1e-4,
    9.999999999999999e-05, 1e-5, 0.1, 0.3, 2.0 / 3.0, 1e22, 1e23, -0.0, 0.0, 1.0, 297.0,
    123456789012345.0, 1.5e300, 1e-300, float("inf"), -float("inf"), float("nan"),
    *[2.0**k for k in range(-1074, 1024, 7)], *[-(2.0**k) * 3.0 for k in range(-1000, 1000, 13)],
)


@lru_cache(maxsize=1)
def _arrow_agrees() -> bool:
    """Arrow's digits laid out by :func:`_layout` give ``repr`` on :data:`_HARD` (once)."""
    if not AVAILABLE:
        return False
    try:
        v = np.array(_HARD, dtype=np.float64)
        return _arrow_texts(v).to_pylist() == _repr_texts(v)
    except Exception:  # pragma: no cover - an Arrow that formats otherwise
        return False


def float_texts(values: NDArray[np.float64], arrow: bool = False):
    """``repr`` of each float (``""`` where NaN): the text ``to_csv`` writes of each cell.

    Parameters
    ----------
    values : ndarray of float64
    arrow : bool
        Return an Arrow array of strings instead of a list.

    Returns
    -------
    list of str, or pyarrow.StringArray (LargeStringArray beyond 2 GB of text)
        One text per value, in order.
    """
    values = np.ascontiguousarray(values, dtype=np.float64)
    if values.size and _arrow_agrees():
        texts = _arrow_texts(values)
        return texts if arrow else texts.to_pylist()
    out = _repr_texts(values)
    if arrow:
        import pyarrow as pa

        return pa.array(out, type=pa.string())
    return out
