"""Reading and writing single item values through libasterix, with range checks.

libasterix converts a quantity to its raw bits without checking the range:
a value too large for its bits wraps silently (300 NM in I048/040's 16 bits
of 1/256 NM comes back as 44 NM), and an ``int`` argument is taken as the
*raw* value, not as a quantity.  :func:`quantity_arg` checks the range and
always hands libasterix a ``(float, unit)`` pair.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = [
    "EncodeError",
    "address_text",
    "group_quantity",
    "group_uint",
    "item_quantity",
    "mode3a_arg",
    "quantity_arg",
    "uint_arg",
]


class EncodeError(ValueError):
    """A value that the ASTERIX item cannot carry (out of range, not finite, bad text)."""


def item_quantity(record: Any, item: str, unit: str) -> float | None:
    """The quantity of an element item (e.g. I048/140 in ``"s"``), ``None`` when absent."""
    nsp = record.get_item(item)
    if nsp is None:
        return None
    return float(nsp.variation.content.as_quantity(unit))


def group_quantity(record: Any, item: str, sub: str, unit: str) -> float | None:
    """The quantity of subitem ``sub`` of a group item, ``None`` when the item is absent."""
    nsp = record.get_item(item)
    if nsp is None:
        return None
    return float(nsp.variation.get_item(sub).variation.content.as_quantity(unit))


def group_uint(record: Any, item: str, sub: str) -> int | None:
    """The raw value of subitem ``sub`` of a group or extended item (``None`` when absent)."""
    nsp = record.get_item(item)
    if nsp is None:
        return None
    got = nsp.variation.get_item(sub)
    return None if got is None else int(got.as_uint())


def address_text(value: int | None) -> str | None:
    """A 24-bit address as six lower-case hex digits (the plots table's text)."""
    return None if value is None else f"{value:06x}"


def quantity_arg(value: float, lsb: float, bits: int, signed: bool, unit: str,
                 name: str) -> tuple[float, str]:
    """``(value, unit)`` for libasterix after checking that ``bits`` can hold it.

    Parameters
    ----------
    value : float
        In ``unit``.
    lsb : float
        The item's least significant bit, in ``unit``.
    bits : int
        Its width.
    signed : bool
        Two's complement (else unsigned).
    unit : str
        libasterix's unit name (``"NM"``, ``"°"``, ``"s"``, ``"FL"``, ``"ft"``).
    name : str
        For the message, e.g. ``"I048/040 rho"``.

    Raises
    ------
    EncodeError
        ``value`` not finite or beyond the item's range.
    """
    v = float(value)
    if not math.isfinite(v):
        raise EncodeError(f"{name} must be finite (got {v!r})")
    raw = round(v / lsb)
    lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)
    if not lo <= raw <= hi:
        raise EncodeError(f"{name} {v:g} {unit} is outside the item's range "
                          f"[{lo * lsb:g}, {hi * lsb:g}] {unit}")
    return (raw * lsb, unit)


def uint_arg(value: int, bits: int, name: str) -> int:
    """``value`` checked to fit ``bits`` unsigned bits (SAC, SIC, an address)."""
    v = int(value)
    if not 0 <= v < 2**bits:
        raise EncodeError(f"{name} must be in [0, {2**bits - 1}] (got {v})")
    return v


def mode3a_arg(code: str) -> str:
    """A Mode 3/A code checked to be four octal digits (I048/070, I021/070)."""
    if not isinstance(code, str) or len(code) != 4 or any(c not in "01234567" for c in code):
        raise EncodeError(f"Mode 3/A must be four octal digits (got {code!r})")
    return code
