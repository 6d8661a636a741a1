"""The fused rows of plots kept on disk (:class:`~mudeca.scenarios.io.plot_spill.SpilledPlots`),
in bounded memory, the same rows in the same order as
:func:`~mudeca.scenarios.io.stream_loop.fused_frame` gives from plots in memory.

:func:`~mudeca.bias.fusion.weighted_fusion` fuses each track on its own plots,
given every radar's median plot interval over the whole run; so:

1. the plots are read in file order, a slice at a time, and a track's plots
   are held until its last one is read (tracks live minutes to hours, the
   recording may last days);
2. a first pass writes each finished track's intervals between consecutive
   plots of a radar to disk, and the median is selected from them exactly
   (:func:`exact_median`: radix selection on the numbers' bits, 16 bits a
   pass, the value ``numpy.median`` gives);
3. a second pass fuses groups of finished tracks (at most
   :data:`~mudeca.scenarios.io.stream_loop.FUSE_GROUP_PLOTS` plots each) and
   writes each group's rows, in (time, track) order, to a file of its own (a
   run);
4. :class:`SpilledFusion` merges the runs in (time, track) order, opening a
   run only when the merge reaches its first row: the memory is that of the
   runs alive at one time, not of the recording.
"""

from __future__ import annotations

import os
import pickle
import shutil
import tempfile
import weakref
from collections.abc import Iterator
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.bias.alignment import plot_intervals
from mudeca.scenarios.io.plot_spill import SLICE_PLOTS, SpilledPlots
from mudeca.scenarios.io.stream_loop import (
    FUSE_GROUP_PLOTS,
    fused_frame,
    fused_groups,
    sorted_concat,
)
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import SensorSet

__all__ = ["SpilledFusion", "exact_median"]

#: Rows per block of a run's file (what the merge holds of each open run).
RUN_BLOCK_ROWS = 8192


def _values(path: str, step: int = SLICE_PLOTS) -> Iterator[NDArray[np.float64]]:
    size = os.path.getsize(path) // 8
    for a in range(0, size, step):
        yield np.fromfile(path, dtype=np.float64, count=min(step, size - a), offset=8 * a)


def exact_median(path: str) -> float:
    """``numpy.median`` of the positive float64 values in a file, in bounded memory.

    Positive floats order as their bit patterns do (as unsigned integers); each
    pass over the file fixes 16 more bits of the two middle values (one for an
    odd count) by counting the values that share the bits fixed so far.  NaN
    for no values.
    """
    n = os.path.getsize(path) // 8
    if n == 0:
        return float("nan")
    # per middle rank: (its rank among the values that share the prefix, the prefix)
    ks = sorted({(n - 1) // 2, n // 2})
    state = {k: (k, 0) for k in ks}
    for shift in (48, 32, 16, 0):
        counts = {k: np.zeros(1 << 16, dtype=np.int64) for k in state}
        for v in _values(path):
            u = v.view(np.uint64)
            for k, (_, prefix) in state.items():
                w = u if shift == 48 else u[(u >> np.uint64(shift + 16)) == np.uint64(prefix)]
                counts[k] += np.bincount(((w >> np.uint64(shift)) & np.uint64(0xFFFF))
                                         .astype(np.int64), minlength=1 << 16)
        for k, (r, prefix) in state.items():
            c = np.cumsum(counts[k])
            d = int(np.searchsorted(c, r, "right"))
            state[k] = (r - (int(c[d - 1]) if d else 0), (prefix << 16) | d)
    found = np.array([state[k][1] for k in ks], dtype=np.uint64)
    return float(np.mean(found.view(np.float64)))


def _take(p: dict[str, NDArray[Any]], m: NDArray[Any]) -> dict[str, NDArray[Any]]:
    return {k: v[m] for k, v in p.items()}


def _finished_tracks(spill: SpilledPlots) -> Iterator[dict[str, NDArray[Any]]]:
    """The plots of confirmed tracks (file order), whole tracks at a time, each as soon as
    its last plot is read."""
    pend: dict[str, NDArray[Any]] | None = None
    for a in range(0, spill.n, SLICE_PLOTS):
        b = min(spill.n, a + SLICE_PLOTS)
        plots, lab = spill.plots(a, b)
        good = np.flatnonzero(lab >= 0)
        if good.size:
            new = {"time": plots.time[good], "sensor": plots.sensor[good],
                   "z": plots.z[good], "altitude": plots.altitude[good],
                   "label": lab[good].astype(np.int64)}
            pend = new if pend is None else {k: np.concatenate((v, new[k]))
                                             for k, v in pend.items()}
        if pend is None:
            continue
        last = spill.track_last[np.searchsorted(spill.track_ids, pend["label"])]
        done = last < b
        if done.all():
            yield pend
            pend = None
        elif done.any():
            yield _take(pend, done)
            pend = _take(pend, ~done)


def _plot_arrays(p: dict[str, NDArray[Any]]) -> PlotArrays:
    """The plots of :func:`_finished_tracks` (16-bit sensors, widened by the fusion's groups;
    ``row`` zeros, unmapped)."""
    return PlotArrays(p["time"], p["sensor"], p["z"], p["altitude"],
                      np.broadcast_to(np.int64(0), (len(p["time"]),)))


class SpilledFusion:
    """The fused rows of spilled plots: :attr:`template`, :attr:`n_rows`, :meth:`parts`.

    Parameters
    ----------
    spill : SpilledPlots
        With :meth:`~SpilledPlots.confirm` done.
    sensors : SensorSet
    group_plots : int, optional
        Most plots fused per call (default
        :data:`~mudeca.scenarios.io.stream_loop.FUSE_GROUP_PLOTS`).
    """

    def __init__(self, spill: SpilledPlots, sensors: SensorSet,
                 group_plots: int | None = None) -> None:
        self.folder = tempfile.mkdtemp(prefix="mudeca-fused-")
        self._cleanup = weakref.finalize(self, shutil.rmtree, self.folder, True)
        self.sensors = sensors
        self.group_plots = FUSE_GROUP_PLOTS if group_plots is None else group_plots
        self.intervals = self._intervals(spill)
        self.template: pd.DataFrame | None = None
        self._runs: list[tuple[tuple[float, int], str]] = []  # (first key, file)
        self.n_rows = 0
        for p in _finished_tracks(spill):
            self._fuse(p, spill.first_track)
        if self.template is None:  # no confirmed track: the columns of no rows
            empty = PlotArrays(np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 3)),
                               np.zeros(0), np.zeros(0, np.int64))
            self.template = fused_frame(empty, np.zeros(0, np.int64), sensors)
        self._runs.sort(key=lambda r: r[0])

    def _intervals(self, spill: SpilledPlots) -> NDArray[np.float64]:
        """Every radar's median interval between consecutive plots of a track
        (:func:`~mudeca.bias.alignment.median_intervals` over all the plots)."""
        S = len(self.sensors)
        paths = [os.path.join(self.folder, f"dt{s}") for s in range(S)]
        files = [open(p, "wb") for p in paths]  # noqa: SIM115
        try:
            for p in _finished_tracks(spill):  # whole tracks: their intervals are all there
                for s in range(S):
                    files[s].write(plot_intervals(p["time"], p["sensor"], p["label"], s)
                                   .tobytes())
        finally:
            for f in files:
                f.close()
        out = np.array([exact_median(p) for p in paths])
        for p in paths:
            os.remove(p)
        return out

    def _fuse(self, p: dict[str, NDArray[Any]], first: int | None) -> None:
        lab = p["label"]
        if first is not None and self.template is None and np.any(lab == first):
            m = lab == first  # the writer's template: that track alone, as in memory
            self.template = fused_frame(_plot_arrays(_take(p, m)), lab[m], self.sensors)
        for f in fused_groups(_plot_arrays(p), lab, self.sensors, self.group_plots,
                              intervals=self.intervals):
            self._write_run(f.take(np.lexsort((f["track"].to_numpy(), f["time"].to_numpy())))
                            .reset_index(drop=True))

    def _write_run(self, f: pd.DataFrame) -> None:
        if not len(f):
            return
        path = os.path.join(self.folder, f"run{len(self._runs)}")
        with open(path, "wb") as out:
            for a in range(0, len(f), RUN_BLOCK_ROWS):
                pickle.dump(f.iloc[a:a + RUN_BLOCK_ROWS].reset_index(drop=True), out,
                            protocol=pickle.HIGHEST_PROTOCOL)
        self._runs.append(((float(f["time"].iloc[0]), int(f["track"].iloc[0])), path))
        self.n_rows += len(f)

    def parts(self, rows: int) -> Iterator[pd.DataFrame]:
        """The fused rows (with ``kind``) in (time, track) order, ``rows`` at a time."""
        buf: list[pd.DataFrame] = []
        held = 0
        for taken in _merge(self._runs):
            buf.append(taken)
            held += len(taken)
            while held >= rows:
                part, buf = _split(buf, rows)
                held -= rows
                yield sorted_concat(part, in_order=True)  # (merged: joined only)
        if held:
            yield sorted_concat(buf, in_order=True)

    def close(self) -> None:
        """Remove the runs' files."""
        self._cleanup()


def _split(buf: list[pd.DataFrame], rows: int) -> tuple[list[pd.DataFrame], list[pd.DataFrame]]:
    """The first ``rows`` rows of the frames, and the rest."""
    head, n = [], 0
    for k, f in enumerate(buf):
        if n + len(f) >= rows:
            cut = rows - n
            head.append(f.iloc[:cut])
            rest = [f.iloc[cut:]] if cut < len(f) else []
            return head, rest + buf[k + 1:]
        head.append(f)
        n += len(f)
    return head, []


class _Run:
    def __init__(self, path: str) -> None:
        self._f = open(path, "rb")  # noqa: SIM115 (closed when read to the end)
        self.block: pd.DataFrame | None = None
        self.next()

    def next(self) -> None:
        try:
            self.block = pickle.load(self._f)
            self.t = self.block["time"].to_numpy()
            self.k = self.block["track"].to_numpy()
        except EOFError:
            self.block = None
            self._f.close()

    def last(self) -> tuple[float, int]:
        return float(self.t[-1]), int(self.k[-1])

    def upto(self, key: tuple[float, int]) -> int:
        """Rows of the block with (time, track) at most ``key``."""
        i0 = int(np.searchsorted(self.t, key[0], "left"))
        i1 = int(np.searchsorted(self.t, key[0], "right"))
        return i0 + int(np.searchsorted(self.k[i0:i1], key[1], "right"))


def _merge(runs: list[tuple[tuple[float, int], str]]) -> Iterator[pd.DataFrame]:
    """The runs' rows in (time, track) order, a step at a time (each step's rows sorted)."""
    waiting = list(runs)  # sorted by first key
    active: list[_Run] = []
    while active or waiting:
        if not active:
            active.append(_Run(waiting.pop(0)[1]))
        bound = min(r.last() for r in active)
        while waiting and waiting[0][0] <= bound:  # a run whose first row is due
            r = _Run(waiting.pop(0)[1])
            active.append(r)
            bound = min(bound, r.last())
        taken = []
        for r in active:
            assert r.block is not None
            k = r.upto(bound)
            if k:
                taken.append(r.block.iloc[:k])
                if k == len(r.block):
                    r.next()
                else:
                    r.block, r.t, r.k = r.block.iloc[k:], r.t[k:], r.k[k:]
        active = [r for r in active if r.block is not None]
        step = taken[0] if len(taken) == 1 else pd.concat(taken, ignore_index=True)
        order = np.lexsort((step["track"].to_numpy(), step["time"].to_numpy()))
        yield step.take(order).reset_index(drop=True)
