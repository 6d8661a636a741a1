"""Plausibility checks of a plots table beyond each cell's own type.

Physical limits of the numeric columns (:data:`PLOT_LIMITS`), exact duplicate
rows (:func:`duplicate_rows`), a time column that mixes epochs
(:func:`check_epochs`) and plots of a 2-D sensor that carry elevations
(:func:`elevation_on_2d`).  Used by :func:`mudeca.scenarios.io.plots.read_plots`.

Limits
------
No radar measures anything near these; a value beyond them is a unit or
format mistake (or a corrupted cell) and its row is rejected:

====================  =========================================
``time``              ``|time| <= 1e10`` s (Unix seconds reach 1.7e9)
``range``             ``<= 1e8`` m (Earth-Moon distance is 3.8e8 m; radars < 1e7)
``azimuth``           ``|azimuth| <= 1e6`` degrees (before wrapping)
``altitude``          ``|altitude| <= 1e6`` m
====================  =========================================

A table's times must share one epoch: sorted, no two successive times more
than :data:`MAX_TIME_GAP` (1e7 s, 116 days) apart, and all within
:data:`MAX_TIME_SPAN` (3.2e7 s, about a year).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.scenarios.io.errors import InputError, InputWarning

__all__ = [
    "MAX_TIME_GAP",
    "MAX_TIME_SPAN",
    "PLOT_LIMITS",
    "check_epochs",
    "duplicate_rows",
    "epoch_gap_error",
    "epoch_span_error",
    "elevation_on_2d",
    "limit_reason",
]

#: Largest magnitude accepted in each numeric column: ``{column: (limit, unit)}``.
PLOT_LIMITS: dict[str, tuple[float, str]] = {
    "time": (1e10, "s"),
    "range": (1e8, "m"),
    "azimuth": (1e6, "degrees"),
    "altitude": (1e6, "m"),
}
#: Largest gap between successive sorted times of one table (s).
MAX_TIME_GAP = 1e7
#: Largest span of the times of one table (s), about a year.
MAX_TIME_SPAN = 3.2e7


def limit_reason(name: str, value: float) -> str:
    """The reason for a value beyond its column's limit, e.g. ``range must be <= 1e+08 m``."""
    lim, unit = PLOT_LIMITS[name]
    if name == "range":
        return f"range must be <= {lim:g} m (got {value!r})"
    return f"{name} must be within +-{lim:g} {unit} (got {value!r})"


def beyond_limit(name: str, values: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Finite values beyond the column's limit (NaN and inf are not flagged here)."""
    lim = PLOT_LIMITS[name][0]
    with np.errstate(invalid="ignore"):
        return np.isfinite(values) & (np.abs(values) > lim)


def duplicate_rows(frame: pd.DataFrame) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
    """Rows equal in every column to an earlier row, and the position of that first copy.

    Parameters
    ----------
    frame : pandas.DataFrame
        The table as read (NaN equals NaN here).

    Returns
    -------
    dup : ndarray of bool, shape (n,)
        ``True`` for every later copy.
    first : ndarray of int, shape (n,)
        For each row, the position of the first row equal to it (itself when
        it is the first).
    """
    n = len(frame)
    first = np.arange(n, dtype=np.int64)
    try:
        hashes = pd.util.hash_pandas_object(frame, index=False).to_numpy()
    except TypeError:  # unhashable cells (lists in a Parquet column): compare their text
        frame = frame.astype(str)
        hashes = pd.util.hash_pandas_object(frame, index=False).to_numpy()
    if not pd.Series(hashes).duplicated().any():  # the common case: no two rows alike
        return np.zeros(n, dtype=bool), first
    dup = frame.duplicated(keep="first").to_numpy()  # exact, not by hash
    if dup.any():
        codes = frame.groupby([frame.iloc[:, k] for k in range(frame.shape[1])], dropna=False,
                              sort=False).ngroup().to_numpy()
        _, first_of = np.unique(codes, return_index=True)
        first = first_of[codes].astype(np.int64)
    return dup, first


def check_epochs(time: NDArray[np.float64], line: NDArray[np.int64], src: str) -> None:
    """Raise when the times of one table cannot share one epoch.

    Parameters
    ----------
    time : ndarray of float
        The times of the usable rows (s).
    line : ndarray of int
        Their line numbers.
    src : str
        The file, for the message.

    Raises
    ------
    InputError
        A gap of more than :data:`MAX_TIME_GAP` between successive sorted
        times, or a span of more than :data:`MAX_TIME_SPAN`.
    """
    if len(time) < 2:
        return
    order = np.argsort(time, kind="stable")
    t = time[order]
    gaps = np.diff(t)
    k = int(np.argmax(gaps))
    if gaps[k] > MAX_TIME_GAP:
        a, b = order[k], order[k + 1]
        raise epoch_gap_error(src, float(t[k]), int(line[a]), float(t[k + 1]), int(line[b]))
    if t[-1] - t[0] > MAX_TIME_SPAN:
        raise epoch_span_error(src, float(t[-1] - t[0]), int(line[order[0]]),
                               int(line[order[-1]]))


def epoch_gap_error(src: str, t_a: float, line_a: int, t_b: float, line_b: int) -> InputError:
    """The message of a gap of more than :data:`MAX_TIME_GAP` between successive times."""
    return InputError(
        f"{src}: the time column mixes epochs: line {line_b} has time {t_b:.6g} s but "
        f"line {line_a} has {t_a:.6g} s, {t_b - t_a:.3g} s apart with no plot in between "
        f"(more than {MAX_TIME_GAP:g} s): give every time in one epoch (e.g. all Unix "
        "seconds, or all seconds from the start)",
        path=src, line=line_b, key="time")


def epoch_span_error(src: str, span: float, line_first: int, line_last: int) -> InputError:
    """The message of times that span more than :data:`MAX_TIME_SPAN`."""
    return InputError(
        f"{src}: the times span {span:.3g} s (line {line_first} to line "
        f"{line_last}), more than a year ({MAX_TIME_SPAN:g} s): the column mixes "
        "epochs or recordings; give one recording per file",
        path=src, key="time")


def elevation_on_2d(
    src: str,
    sensor_ids: Sequence[str],
    sensor: NDArray[np.int64],
    is_2d_row: NDArray[np.bool_],
    has_elevation: NDArray[np.bool_],
) -> None:
    """Warn, one line per sensor, when plots of a 2-D sensor carry an elevation.

    The elevation of a 2-D sensor's plot is ignored; when a radar declared 2-D
    in the sensors file is really 3-D, its estimate is silently poorer, so
    say so (:class:`~mudeca.scenarios.io.errors.InputWarning`).
    """
    hit = is_2d_row & has_elevation
    if not hit.any():
        return
    counts = np.bincount(sensor[hit], minlength=len(sensor_ids))
    for k in np.flatnonzero(counts):
        n_all = int(np.count_nonzero(is_2d_row & (sensor == k)))
        warnings.warn(
            f"{src}: sensor {sensor_ids[k]!r} is 2-D in the sensors file (measures has no "
            f"'elevation') but {int(counts[k])} of its {n_all} plots carry an elevation, which "
            "is ignored; if it is a 3-D radar, add \"elevation\" to its measures and sigma",
            InputWarning, stacklevel=3)
