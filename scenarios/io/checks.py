"""Shared boundary checks: file access and typed access to parsed TOML/JSON values.

Every failure raises :class:`~mudeca.scenarios.io.errors.InputError` with one line
naming the file and the key or row at fault.
"""

from __future__ import annotations

import difflib
import math
import os
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from mudeca.scenarios.io.errors import InputError

PathArg = str | PathLike[str]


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


@contextmanager
def atomic_output(path: PathArg) -> Iterator[Path]:
    """Write a file so that it is either complete or not there at all.

    Yields a temporary path in the same folder (``.<name>.<pid>.tmp``); when the
    block ends normally the file is renamed over ``path`` (``os.replace``, atomic
    on one file system), otherwise it is removed and ``path`` is left as it was.
    A run killed while writing leaves only the hidden temporary file, never a
    partial file under the real name.

    Raises
    ------
    InputError
        The folder does not exist or the file cannot be written (one line).
    """
    dest = Path(path)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, dest)
    except OSError as err:
        src = source_name(path)
        raise InputError(f"{src}: cannot write file ({err.strerror or err})", path=src) from None
    finally:
        if tmp.exists():
            tmp.unlink()


def check_writable(*paths: PathArg | None) -> None:
    """Fail before any work when an output cannot be written: its folder is missing,
    is not a folder, or is not writable, or the path is a folder (one-line InputError)."""
    for path in paths:
        if path is None:
            continue
        dest = Path(path)
        src = source_name(path)
        folder = dest.parent if str(dest.parent) else Path(".")
        if dest.is_dir():
            raise InputError(f"{src}: is a folder, not a file", path=src)
        if not folder.is_dir():
            raise InputError(f"{src}: no such folder {str(folder)!r}", path=src)
        if not os.access(folder, os.W_OK):
            raise InputError(f"{src}: folder {str(folder)!r} is not writable", path=src)


def write_text(path: PathArg, text: str) -> None:
    """Write UTF-8 text atomically (:func:`atomic_output`)."""
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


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


def _bound_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    return f"{'<' if hi_open else '<='} {hi:g}"


def toml_number(
    v: Any,
    where: str,
    key: str,
    *,
    positive: bool = False,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    finite: bool = True,
) -> float:
    """A TOML number (int or float, not bool), checked against its bounds.

    Parameters
    ----------
    v : Any
        The parsed value.
    where, key : str
        Message prefix (file and table) and the key's name.
    positive : bool
        Shorthand for ``lo=0, lo_open=True``.
    lo, hi : float, optional
        Bounds; ``lo_open`` / ``hi_open`` exclude them.
    finite : bool
        Reject ``inf`` (NaN is always rejected).

    Raises
    ------
    InputError
        ``"{where}: {key} must be <what> (got <value>)"``.
    """
    if positive:
        lo, lo_open = 0.0, True
    if not is_number(v):
        raise InputError(f"{where}: {key} must be a number (got {describe(v)})", key=key)
    x = float(v)
    if math.isnan(x) or (finite and not math.isfinite(x)):
        raise InputError(f"{where}: {key} must be finite (got {x!r})", key=key)
    below = lo is not None and (x < lo or (lo_open and x == lo))
    above = hi is not None and (x > hi or (hi_open and x == hi))
    if below or above:
        bounds = _bound_text(lo, hi, lo_open, hi_open)
        raise InputError(f"{where}: {key} must be {bounds} (got {x!r})", key=key)
    return x


def toml_vector(
    v: Any, where: str, key: str, n: int = 3, limit: float | None = None
) -> tuple[float, ...]:
    """An array of ``n`` finite numbers, each within ``[-limit, limit]`` when a limit is given."""
    if not isinstance(v, list | tuple) or len(v) != n:
        got = f"{len(v)} values" if isinstance(v, list | tuple) else describe(v)
        raise InputError(f"{where}: {key} must be an array of {n} numbers (got {got})", key=key)
    lo = -limit if limit is not None else None
    return tuple(toml_number(c, where, f"{key}[{k}]", lo=lo, hi=limit) for k, c in enumerate(v))


def toml_vector3(
    v: Any, where: str, key: str, limit: float | None = None
) -> tuple[float, float, float]:
    """An array of 3 finite numbers (a position, an orientation), optionally ``|x| <= limit``."""
    x, y, z = toml_vector(v, where, key, 3, limit)
    return (x, y, z)


def toml_text(raw: bytes, src: str) -> str:
    """The text of a TOML file: UTF-8, a leading byte-order mark dropped.

    Raises
    ------
    InputError
        ``"{src}: line N: not UTF-8 text (byte 0x.. at column C)"``.
    """
    from mudeca.scenarios.io.table_text import strip_bom, utf8_problems

    bad = utf8_problems(raw, src)
    if bad:
        ln = min(bad)
        raise InputError(f"{src}: line {ln}: {bad[ln]}", path=src, line=ln)
    return strip_bom(raw).decode("utf-8")


def toml_table(v: Any, where: str, key: str) -> Mapping[str, Any]:
    """A TOML table (a mapping)."""
    if not isinstance(v, Mapping):
        raise InputError(f"{where}: {key} must be a table (got {describe(v)})", key=key)
    return v


class Where:
    """Where a value sits in a TOML file, and typed access that fails in one line.

    The one validator of the project's TOML files (sensors files, scenario
    files, bias-model tables): every method checks a value with the functions
    above, so every file reports problems in the same words, e.g.
    ``scen.toml: sensor[1]: pd must be in (0, 1] (got 1.5)``.

    Parameters
    ----------
    source : str
        The file, as named in messages.
    path : str
        The table's path inside the file, e.g. ``sensor[1].bias`` ("" at the top).
    """

    def __init__(self, source: str, path: str = "") -> None:
        self.source = source
        self.path = path

    def __str__(self) -> str:
        return f"{self.source}: {self.path}" if self.path else self.source

    def sub(self, name: str) -> Where:
        """The location of a sub-table ``name``."""
        return Where(self.source, f"{self.path}.{name}" if self.path else name)

    def error(self, msg: str, key: str | None = None) -> InputError:
        """An :class:`InputError` for ``msg`` at this location (raise it)."""
        return InputError(f"{self}: {msg}", path=self.source, key=key)

    def table(self, value: Any, allowed: Iterable[str], required: Iterable[str] = ()
              ) -> dict[str, Any]:
        """A table with only ``allowed`` keys and every ``required`` one."""
        if not isinstance(value, Mapping):
            raise self.error(f"must be a table (got {describe(value)})")
        check_keys(value, allowed, str(self))
        for key in sorted(required):
            if key not in value:
                raise self.error(f"missing key {key!r}", key=key)
        return dict(value)

    def _get(self, tbl: Mapping[str, Any], key: str, default: Any) -> Any:
        if key in tbl:
            return tbl[key]
        if default is None:
            raise self.error(f"missing key {key!r}", key=key)
        return default

    def number(self, tbl: Mapping[str, Any], key: str, default: float | None = None, *,
               lo: float | None = None, hi: float | None = None, lo_open: bool = False,
               hi_open: bool = False, finite: bool = True) -> float:
        """``tbl[key]`` as a number within its bounds (``default`` when absent)."""
        if key not in tbl and default is not None:
            return float(default)
        return toml_number(self._get(tbl, key, None), str(self), key, lo=lo, hi=hi,
                           lo_open=lo_open, hi_open=hi_open, finite=finite)

    def integer(self, tbl: Mapping[str, Any], key: str, default: int | None = None, *,
                lo: int | None = None) -> int:
        """``tbl[key]`` as an integer (not a bool, not a float) ``>= lo``."""
        v = self._get(tbl, key, default)
        if isinstance(v, bool) or not isinstance(v, int) or (lo is not None and v < lo):
            what = "an integer" + (f" >= {lo}" if lo is not None else "")
            raise self.error(f"{key} must be {what} (got {describe(v)})", key=key)
        return int(v)

    def boolean(self, tbl: Mapping[str, Any], key: str, default: bool | None = None) -> bool:
        """``tbl[key]`` as a TOML boolean (``true`` / ``false``, not a number or string)."""
        v = self._get(tbl, key, default)
        if not isinstance(v, bool):
            raise self.error(f"{key} must be true or false (got {describe(v)})", key=key)
        return v

    def string(self, tbl: Mapping[str, Any], key: str, default: str | None = None) -> str:
        """``tbl[key]`` as a non-empty string."""
        v = self._get(tbl, key, default)
        if not isinstance(v, str) or not v.strip():
            raise self.error(f"{key} must be a non-empty string (got {describe(v)})", key=key)
        return v

    def vector(self, tbl: Mapping[str, Any], key: str, n: int) -> list[float]:
        """``tbl[key]`` as an array of ``n`` finite numbers."""
        return list(toml_vector(self._get(tbl, key, None), str(self), key, n))

    def interval(self, tbl: Mapping[str, Any], key: str, default: tuple[float, float], *,
                 lo: float) -> tuple[float, float]:
        """``tbl[key]`` as ``[a, b]`` with ``lo <= a <= b`` (``default`` when absent)."""
        if key not in tbl:
            return default
        a, b = self.vector(tbl, key, 2)
        if a > b or a < lo:
            raise self.error(
                f"{key} must be [lo, hi] with {lo:g} <= lo <= hi (got {[a, b]})", key=key)
        return a, b

    def numbers(self, tbl: Mapping[str, Any], key: str) -> list[float]:
        """``tbl[key]`` as an array of finite numbers of any length (default empty)."""
        v = tbl.get(key, [])
        if not isinstance(v, list | tuple):
            raise self.error(f"{key} must be an array of numbers (got {describe(v)})", key=key)
        return [toml_number(x, str(self), f"{key}[{k}]") for k, x in enumerate(v)]

    def array_of_tables(self, tbl: Mapping[str, Any], key: str) -> list[Any]:
        """``tbl[key]`` as a list of tables (one table counts as a list of one)."""
        v = tbl.get(key, [])
        if isinstance(v, Mapping):
            return [v]
        if not isinstance(v, list):
            raise self.error(f"{key} must be an array of tables (got {describe(v)})", key=key)
        return v
