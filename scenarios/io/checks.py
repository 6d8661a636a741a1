"""Shared boundary checks: file access and typed access to parsed TOML/JSON values.

Every failure raises :class:`~mudeca.scenarios.io.errors.InputError` with one line
naming the file and the key or row at fault.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from mudeca.scenarios.io.errors import InputError

PathArg = str | PathLike[str]
Origin = tuple[float, float, float]


def source_name(path: PathArg) -> str:
    """The file name as it appears in messages (the path as given)."""
    return str(path)


def read_bytes(path: PathArg) -> bytes:
    src = source_name(path)
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError(f"{src}: no such file", path=src) from None
    except IsADirectoryError:
        raise InputError(f"{src}: is a directory, not a file", path=src) from None
    except OSError as err:
        raise InputError(f"{src}: cannot read file ({err.strerror or err})", path=src) from None


def write_text(path: PathArg, text: str) -> None:
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as err:
        src = source_name(path)
        raise InputError(f"{src}: cannot write file ({err.strerror or err})", path=src) from None


def show(v: Any) -> str:
    """``repr`` of a value for a message, without numpy's ``np.float64(...)`` wrapper."""
    if isinstance(v, np.generic):
        v = v.item()
    return repr(v)


def describe(v: Any) -> str:
    """What a wrong-typed TOML/JSON value is, for a message."""
    if isinstance(v, bool):
        return f"boolean {str(v).lower()}"
    if isinstance(v, str):
        return f"string {v!r}"
    if isinstance(v, Mapping):
        return "a table"
    if isinstance(v, list | tuple):
        return "an array"
    if v is None:
        return "null"
    return f"{type(v).__name__} {v!r}"


def is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def suggest(key: str, allowed: Iterable[str]) -> str:
    close = difflib.get_close_matches(key, list(allowed), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_keys(
    table: Mapping[str, Any], allowed: Iterable[str], where: str, prefix: str = ""
) -> None:
    allowed = tuple(allowed)
    for key in table:
        if key not in allowed:
            full = [prefix + a for a in allowed]
            raise InputError(
                f"{where}: unknown key {prefix + key!r}{suggest(prefix + key, full)}", key=key
            )


def toml_number(
    v: Any,
    where: str,
    key: str,
    *,
    positive: bool = False,
    lo: float | None = None,
    hi: float | None = None,
) -> float:
    """A finite TOML number (int or float, not bool), optionally > 0 or in [lo, hi]."""
    if not is_number(v):
        raise InputError(f"{where}: {key} must be a number (got {describe(v)})", key=key)
    x = float(v)
    if not math.isfinite(x):
        raise InputError(f"{where}: {key} must be finite (got {x!r})", key=key)
    if positive and x <= 0.0:
        raise InputError(f"{where}: {key} must be > 0 (got {x!r})", key=key)
    if lo is not None and hi is not None and not lo <= x <= hi:
        raise InputError(f"{where}: {key} must be in [{lo:g}, {hi:g}] (got {x!r})", key=key)
    return x


def toml_vector3(v: Any, where: str, key: str) -> tuple[float, float, float]:
    if not isinstance(v, list | tuple) or len(v) != 3:
        got = f"{len(v)} values" if isinstance(v, list | tuple) else describe(v)
        raise InputError(f"{where}: {key} must be an array of 3 numbers (got {got})", key=key)
    x, y, z = (toml_number(c, where, f"{key}[{k}]") for k, c in enumerate(v))
    return (x, y, z)


def toml_table(v: Any, where: str, key: str) -> Mapping[str, Any]:
    if not isinstance(v, Mapping):
        raise InputError(f"{where}: {key} must be a table (got {describe(v)})", key=key)
    return v


