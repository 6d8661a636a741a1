"""Plots read in file order, handed on in time order: a bounded reorder buffer.

The closed loop (:class:`mudeca.bias.loop.MuDecaLoop`) takes its plots in
batches in time order.  A plots table need not be sorted (CONTRACT.md
section 4), so :class:`TimeBatcher` holds the plots read so far and hands on
the batches of a fixed time grid -- ``[k B, (k + 1) B)`` for ``B`` =
``seconds`` -- once a plot at least ``lag`` seconds after a batch's end has
been read.  The batches are therefore the same however the file is cut into
chunks, and the same as for the whole table at once.

The rule for unsorted files: plots may come up to ``lag`` seconds out of time
order.  A plot that comes later than that (its time is before the end of a
batch already handed on) raises :class:`OutOfOrder`; the caller then reads the
whole table into the buffer (``lag = inf``) and starts again, with a note on
stderr.  Nothing is ever handed on out of order.

The epochs of the times (:func:`mudeca.scenarios.io.plot_checks.check_epochs`)
are checked here, on the times in order: :meth:`TimeBatcher.finish` raises
the whole table's message.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from mudeca.scenarios.io.plot_checks import (
    MAX_TIME_GAP,
    MAX_TIME_SPAN,
    epoch_gap_error,
    epoch_span_error,
)
from mudeca.tracker.plots import PlotArrays

__all__ = ["DEFAULT_BATCH_SECONDS", "Batch", "OutOfOrder", "TimeBatcher", "grid_cuts"]

#: Length of the loop's batches and the reorder tolerance (s).
DEFAULT_BATCH_SECONDS = 300.0

Batch = tuple[PlotArrays, NDArray[np.int64]]  # plots (in time order) and their sequence numbers


class OutOfOrder(Exception):  # noqa: N818 (a signal to the caller, not an error of its own)
    """A plot came more than the buffer's ``lag`` seconds out of time order."""

    def __init__(self, line: int, time: float, until: float) -> None:
        super().__init__(f"line {line}: time {time:.6g} s is before {until:.6g} s, "
                         "the end of plots already handed on")
        self.line, self.time, self.until = line, time, until


def _concat(parts: list[Batch]) -> Batch:
    if len(parts) == 1:
        return parts[0]
    p = [x for x, _ in parts]
    return (PlotArrays(np.concatenate([x.time for x in p]),
                       np.concatenate([x.sensor for x in p]),
                       np.concatenate([x.z for x in p]),
                       np.concatenate([x.altitude for x in p]),
                       np.concatenate([x.row for x in p])),
            np.concatenate([s for _, s in parts]))


def _take(b: Batch, idx: NDArray[np.int64]) -> Batch:
    return b[0].take(idx), b[1][idx]


def grid_cuts(t: NDArray[np.float64], seconds: float) -> NDArray[np.int64]:
    """Where the sorted times ``t`` cross the batch grid ``[k B, (k + 1) B)``, ``B`` =
    ``seconds``: the start positions of every batch but the first."""
    return np.flatnonzero(np.diff(np.floor(t / seconds)) != 0) + 1


class TimeBatcher:
    """Plots in file order in, batches of a fixed time grid in time order out.

    Parameters
    ----------
    seconds : float
        Batch length ``B`` (s): the batches are ``[k B, (k + 1) B)``.
    lag : float
        How far (s) plots may come out of time order (default: ``seconds``);
        ``inf`` keeps everything until :meth:`finish` (the whole table).
    """

    def __init__(self, seconds: float = DEFAULT_BATCH_SECONDS, lag: float | None = None,
                 src: str = "plots") -> None:
        if not (math.isfinite(seconds) and seconds > 0):
            raise ValueError(f"batch length must be a positive number of seconds (got {seconds})")
        self.seconds = float(seconds)
        self.src = src
        self.lag = self.seconds if lag is None else float(lag)
        self._parts: list[Batch] = []
        self._until = -math.inf  # every plot before this time has been handed on
        self._max = -math.inf
        # epochs: the largest gap between successive times, the first and last times
        self._prev: tuple[float, int] | None = None
        self._first: tuple[float, int] | None = None
        self._gap: tuple[float, float, int, float, int] | None = None  # gap, t_a, l_a, t_b, l_b
        self.buffered = 0

    def add(self, plots: PlotArrays, seq: NDArray[np.int64]) -> list[Batch]:
        """Take the valid plots of a chunk (file order); return the batches now complete.

        Raises
        ------
        OutOfOrder
            A plot's time is before the end of a batch already handed on.
        """
        if len(plots) == 0:
            return []
        t = plots.time
        tmin = float(t.min())
        if tmin < self._until:
            k = int(np.argmax(t < self._until))
            raise OutOfOrder(int(plots.row[k]), float(t[k]), self._until)
        self._parts.append((plots, np.asarray(seq, dtype=np.int64)))
        self.buffered += len(plots)
        self._max = max(self._max, float(t.max()))
        if not math.isfinite(self.lag):
            return []
        edge = math.floor((self._max - self.lag) / self.seconds) * self.seconds
        if edge <= self._until:
            return []
        return self._emit(edge)

    def finish(self) -> list[Batch]:
        """The batches left, then the check of the epochs.

        Raises
        ------
        InputError
            The times mix epochs (the message of
            :func:`~mudeca.scenarios.io.plot_checks.check_epochs` for the whole table).
        """
        out = self._emit(math.inf)
        self._check_epochs()
        return out

    def _emit(self, edge: float) -> list[Batch]:
        if not self._parts:
            return []
        allp = _concat(self._parts)
        t = allp[0].time
        take = np.flatnonzero(t < edge)
        keep = np.flatnonzero(t >= edge)
        self._parts = [_take(allp, keep)] if keep.size else []
        self.buffered = int(keep.size)
        self._until = edge
        if take.size == 0:
            return []
        ready = _take(allp, take)
        order = np.lexsort((ready[1], ready[0].time))  # time, then file order
        ready = _take(ready, order)
        self._epochs(ready[0])
        cuts = grid_cuts(ready[0].time, self.seconds)
        bounds = [0, *cuts.tolist(), len(ready[0].time)]
        return [_take(ready, np.arange(a, b)) for a, b in zip(bounds[:-1], bounds[1:],
                                                               strict=True)]

    def _epochs(self, p: PlotArrays) -> None:
        """Track the largest gap between successive times (in order) and the first time."""
        t, ln = p.time, p.row
        if self._first is None:
            self._first = (float(t[0]), int(ln[0]))
        if self._prev is not None:
            t = np.concatenate(([self._prev[0]], t))
            ln = np.concatenate(([self._prev[1]], ln))
        if len(t) >= 2:
            gaps = np.diff(t)
            k = int(np.argmax(gaps))
            if self._gap is None or gaps[k] > self._gap[0]:
                self._gap = (float(gaps[k]), float(t[k]), int(ln[k]), float(t[k + 1]),
                             int(ln[k + 1]))
        self._prev = (float(t[-1]), int(ln[-1]))

    def _check_epochs(self) -> None:
        """The messages of :func:`~mudeca.scenarios.io.plot_checks.check_epochs`."""
        if self._first is None or self._prev is None:
            return
        g = self._gap
        if g is not None and g[0] > MAX_TIME_GAP:
            raise epoch_gap_error(self.src, g[1], g[2], g[3], g[4])
        if self._prev[0] - self._first[0] > MAX_TIME_SPAN:
            raise epoch_span_error(self.src, self._prev[0] - self._first[0], self._first[1],
                                   self._prev[1])
