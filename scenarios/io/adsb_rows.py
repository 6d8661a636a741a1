"""The ADS-B columns of a plots table: ``lat, lon, alt, nacp, address`` (CONTRACT.md section 6).

Rows of an ADS-B sensor (``kind = "adsb"``) carry a WGS-84 position --
``lat`` (deg, [-90, 90]), ``lon`` (deg, [-180, 180]), ``alt`` (m, geometric
height, ``|alt| <= 1e6``) -- an optional ``nacp`` (a whole number 0-11) and an
optional ``address`` (six hex digits, read as text); their ``range``,
``azimuth`` and ``elevation`` are empty (and ignored).  Radar rows keep the
plots table's rules (section 4): their ``lat/lon/alt/nacp`` are not read and
their ``address`` is a label like any other.  Used by
:func:`mudeca.scenarios.io.plots.read_plots`, which rejects (or, with
``skip_invalid``, lists) every ADS-B row that breaks a rule.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.scenarios.io.checks import show
from mudeca.scenarios.io.errors import InputError
from mudeca.scenarios.io.plot_checks import PLOT_LIMITS
from mudeca.scenarios.io.table_columns import label_text, num_col
from mudeca.scenarios.io.table_text import SourceCells

__all__ = ["ADSB_POSITION_COLUMNS", "AdsbColumns", "adsb_columns", "address_codes"]

#: The position columns every ADS-B row needs.
ADSB_POSITION_COLUMNS: tuple[str, str, str] = ("lat", "lon", "alt")
_ADDRESS = re.compile(r"^[0-9A-Fa-f]{6}$")
_BOUNDS = {"lat": 90.0, "lon": 180.0, "alt": PLOT_LIMITS["altitude"][0]}


def address_codes(text: NDArray[np.object_]) -> NDArray[np.int64]:
    """24-bit addresses of six-hex-digit texts; -1 for anything else (or missing)."""
    return np.array([int(v, 16) if isinstance(v, str) and _ADDRESS.match(v) else -1
                     for v in text], dtype=np.int64)


@dataclass(frozen=True, eq=False)
class AdsbColumns:
    """The ADS-B columns of a table, checked on the ADS-B rows.

    Attributes
    ----------
    bad : ndarray of bool, shape (n,)
        ADS-B rows that break a rule (see :meth:`reasons`).
    lat, lon, alt, nacp : ndarray, shape (n,)
        Values of the ADS-B rows (NaN elsewhere and where missing).
    address : ndarray of int, shape (n,) or None
        The ``address`` column as 24-bit integers (-1 where absent or not six
        hex digits); ``None`` without the column.
    """

    bad: NDArray[np.bool_]
    lat: NDArray[np.float64]
    lon: NDArray[np.float64]
    alt: NDArray[np.float64]
    nacp: NDArray[np.float64]
    address: NDArray[np.int64] | None
    _problems: tuple

    def reasons(self, i: int) -> list[str]:
        """Why ADS-B row ``i`` is unusable (empty when it is usable)."""
        out: list[str] = []
        for check in self._problems:
            p = check(i)
            if p:
                out.append(p)
        return out


def adsb_columns(df: pd.DataFrame, src: str, cells: SourceCells | None,
                 row_adsb: NDArray[np.bool_], adsb_ids: Sequence[str] = ()) -> AdsbColumns:
    """Check and convert the ADS-B columns of ``df`` on the rows ``row_adsb``.

    Parameters
    ----------
    df : pandas.DataFrame
        The table as read.
    src : str
        The file, for messages.
    cells : SourceCells or None
        The file's text (an address is read as its exact text).
    row_adsb : ndarray of bool
        Rows whose sensor is an ADS-B source.
    adsb_ids : sequence of str
        Those sensors' ids, for the missing-column message.

    Returns
    -------
    AdsbColumns

    Raises
    ------
    InputError
        ADS-B rows exist but a column ``lat``, ``lon`` or ``alt`` is missing.
    """
    n = len(df)
    any_adsb = bool(np.any(row_adsb))
    if any_adsb:
        for c in ADSB_POSITION_COLUMNS:
            if c not in df.columns:
                raise InputError(f"{src}: missing column {c!r} (needed by the ADS-B sensors "
                                 f"{', '.join(map(repr, adsb_ids))})", path=src, key=c)
    nan = np.full(n, np.nan)
    bad = np.zeros(n, dtype=bool)
    problems: list = []
    values: dict[str, NDArray[np.float64]] = {}
    for c in ADSB_POSITION_COLUMNS:
        if not any_adsb:
            values[c] = nan
            continue
        col = num_col(df, c, src, cells)
        lim = _BOUNDS[c]
        with np.errstate(invalid="ignore"):
            far = col.finite & (np.abs(col.values) > lim)
        hit = row_adsb & (~col.finite | far)
        bad |= hit

        def problem(i: int, col=col, hit=hit, lim=lim) -> str | None:
            if not hit[i]:
                return None
            return col.problem(i) or (f"{col.name} must be in [{-lim:g}, {lim:g}] "
                                      f"(got {float(col.values[i])!r})")
        problems.append(problem)
        values[c] = np.where(row_adsb, col.values, np.nan)
    nacp = nan
    if any_adsb and "nacp" in df.columns:
        ncol = num_col(df, "nacp", src, cells)
        v = ncol.values
        with np.errstate(invalid="ignore"):
            ok = ncol.missing | (ncol.finite & (v >= 0) & (v <= 11) & (v == np.round(v)))
        hit = row_adsb & ~ok
        bad |= hit

        def nacp_problem(i: int, hit=hit) -> str | None:
            if not hit[i]:
                return None
            raw = ncol.raw.iloc[i]
            return f"nacp must be a whole number in [0, 11] (got {show(raw)})"
        problems.append(nacp_problem)
        nacp = np.where(row_adsb & ~ncol.missing, v, np.nan)
    address = None
    if "address" in df.columns:
        text, missing = label_text(df, "address", src, cells)
        address = address_codes(text)
        hit = row_adsb & ~missing & (address < 0)
        bad |= hit

        def address_problem(i: int, hit=hit) -> str | None:
            if not hit[i]:
                return None
            return f"address must be six hex digits (got {text[i]!r})"
        problems.append(address_problem)
    return AdsbColumns(bad, values["lat"], values["lon"], values["alt"], nacp, address,
                       tuple(problems))
