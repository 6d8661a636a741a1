"""The closed loop fed from a plots table read in chunks: ``estimate`` and ``fuse`` at any length.

:func:`stream_loop` reads the table chunk by chunk
(:func:`~mudeca.scenarios.io.plot_stream.iter_plot_chunks`), hands the valid
plots in time order to a :class:`~mudeca.bias.loop.MuDecaLoop` in batches of a
fixed time grid (:class:`~mudeca.scenarios.io.time_batches.TimeBatcher`) and
keeps only what its caller needs: the estimate, its history and the count of
plots per track for ``estimate``; for ``fuse`` (``keep=True``) also the
compensated value and label of every valid plot (the input's other columns are
read again when the output is written, :mod:`mudeca.scenarios.io.fused_writer`):
in memory (38 bytes per plot), or, for a table of
:data:`~mudeca.scenarios.io.plot_spill.SPILL_PLOTS` plots or more, on disk
(:mod:`mudeca.scenarios.io.plot_spill`, fused by
:mod:`mudeca.scenarios.io.spilled_fusion`).  Every million plots read, the
memory freed is given back (:func:`release_memory`).

The batches do not depend on the chunks: a table read in many chunks gives
the same result as read in one (:func:`stream_table` runs the same batches on
a table already in memory, for ``--report``).  Plots more than the batch
length out of time order make the whole table be read into memory first
(an :class:`~mudeca.scenarios.io.errors.InputWarning` says so).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.bias.alignment import median_intervals
from mudeca.bias.fusion import weighted_fusion
from mudeca.bias.loop import MuDecaLoop
from mudeca.bias.relative import RelativeBias
from mudeca.scenarios.io.background import Background
from mudeca.scenarios.io.checks import PathArg, source_name
from mudeca.scenarios.io.errors import InputWarning
from mudeca.scenarios.io.fused import fused_rows
from mudeca.scenarios.io.plot_spill import SPILL_PLOTS, PlotSpill, SpilledPlots
from mudeca.scenarios.io.plot_stream import iter_plot_chunks, table_size
from mudeca.scenarios.io.plots import PlotTable
from mudeca.scenarios.io.time_batches import DEFAULT_BATCH_SECONDS, OutOfOrder, TimeBatcher
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import SensorSet

__all__ = ["FUSE_GROUP_PLOTS", "StreamedLoop", "fused_frame", "fused_groups", "release_memory",
           "sorted_concat", "stream_loop", "stream_table"]

#: Plots fused per call of :func:`~mudeca.bias.fusion.weighted_fusion` (whole tracks).
FUSE_GROUP_PLOTS = 250_000
#: Fewest plots whose memory :func:`release_memory` gives back; also how often (in plots
#: read) a long run gives back what its chunks and batches left behind.
RELEASE_MIN_PLOTS = 1_000_000
#: Fewest plots on tracks fused in two groups side by side (``fused_groups(threads=True)``).
PARALLEL_FUSE_PLOTS = 20_000


@dataclass
class StreamedLoop:
    """What :func:`stream_loop` kept of a run of the closed loop.

    Attributes
    ----------
    estimate : RelativeBias
        The final estimate.
    history : list of RelativeBias
        The estimate after every update.
    rows : int
        Data rows of the table.
    n_plots : int
        Valid plots (fed to the loop).
    used : int
        Plots associated with confirmed tracks.
    n_tracks : int
        Confirmed tracks.
    rejected : list of dict
        Rows rejected (``skip_invalid``), in file order.
    valid : ndarray of bool or None
        ``keep``: which rows were valid (fed to the loop), shape ``(rows,)``.
    plots : PlotArrays or None
        ``keep``: the valid plots in file order, ``z`` compensated (``sensor``
        as 16-bit integers; ``row`` not kept: zeros).
    labels : ndarray of int32 or None
        ``keep``: their confirmed track labels (-1: none).
    fused : pandas.DataFrame or None
        ``keep``: the fused rows of the output (:func:`fused_frame`).
    read_whole : bool
        The table was out of time order and was read into memory whole.
    n_fused : int or None
        Fused rows (once fused).
    """

    estimate: RelativeBias
    history: list[RelativeBias]
    rows: int
    n_plots: int
    used: int
    n_tracks: int
    rejected: list[dict[str, Any]]
    valid: NDArray[np.bool_] | None = None
    plots: PlotArrays | None = field(default=None, repr=False)
    labels: NDArray[np.int64] | None = None
    fused: pd.DataFrame | None = field(default=None, repr=False)
    read_whole: bool = False
    n_fused: int | None = None
    spill: SpilledPlots | None = field(default=None, repr=False)


class _Grow:
    """A growing array (capacity doubles), for per-plot results of unknown count."""

    def __init__(self, dtype: Any, width: int | None = None) -> None:
        self._shape = () if width is None else (width,)
        self._a = np.empty((1024, *self._shape), dtype=dtype)
        self.n = 0

    def extend(self, v: NDArray[Any]) -> None:
        need = self.n + len(v)
        if need > len(self._a):
            b = np.empty((max(need, 2 * len(self._a)), *self._shape), dtype=self._a.dtype)
            b[: self.n] = self._a[: self.n]
            self._a = b
        self._a[self.n: need] = v
        self.n = need

    def reserve(self, n: int) -> None:
        self.extend(np.zeros((n, *self._shape), dtype=self._a.dtype))

    def put(self, idx: NDArray[np.int64], v: NDArray[Any]) -> None:
        self._a[idx] = v

    def array(self) -> NDArray[Any]:
        return self._a[: self.n]


class _TrackCounts:
    """Plots per track for ``estimate``, folded into totals as the tracks' fates are known.

    A track no longer in the loop's table is deleted for good: its plots count
    (``used``) if it was ever confirmed, and it leaves the table here, so that the
    tracks clutter starts and the loop drops do not pile up over a long recording.
    """

    def __init__(self) -> None:
        self.ids = np.zeros(0, np.int64)
        self.n = np.zeros(0, np.int64)
        self.used = self.tracks = 0

    def add(self, a: PlotArrays, valid: NDArray[np.bool_], seq: NDArray[np.int64]) -> None:
        """A chunk's valid plots as read: nothing to keep."""

    def put(self, seq: NDArray[np.int64], zc: NDArray[np.float64],
            lab: NDArray[np.integer]) -> None:
        """A batch's labels from the loop, counted per track."""
        ids, n = np.unique(lab[lab >= 0], return_counts=True)
        if not ids.size:
            return
        both = np.concatenate((self.ids, ids))
        self.ids, inv = np.unique(both, return_inverse=True)
        self.n = np.bincount(inv, weights=np.concatenate((self.n, n)),
                             minlength=self.ids.size).astype(np.int64)

    def fold(self, loop: MuDecaLoop, everything: bool = False) -> None:
        """Count the tracks deleted since (``everything``: all of them, at the end)."""
        done = (np.ones(self.ids.size, bool) if everything
                else ~np.isin(self.ids, loop.tracks.track_id))
        if done.any():
            ok = loop.confirmed(self.ids[done]) >= 0
            self.used += int(self.n[done][ok].sum())
            self.tracks += int(ok.sum())
            self.ids, self.n = self.ids[~done], self.n[~done]

    def done(self, loop: MuDecaLoop, fuse_now: bool) -> tuple[int, int, dict[str, Any]]:
        """Plots on confirmed tracks, confirmed tracks, and nothing more for the result."""
        self.fold(loop, everything=True)
        return self.used, self.tracks, {}

    def discard(self) -> None:
        """Nothing to remove."""


class _KeptInMemory:
    """``keep``: every valid plot's time, sensor, compensated plot, altitude and label, in
    memory (38 bytes a plot; an altitude only for the chunks that have one)."""

    def __init__(self) -> None:
        self.cols = {"time": _Grow(float), "sensor": _Grow(np.int16),
                     "z": _Grow(float, 3), "label": _Grow(np.int32)}
        self.alt_parts: list[tuple[int, NDArray[np.float64]]] = []  # chunks with an altitude
        self.valid_parts: list[NDArray[np.bool_]] = []

    def add(self, a: PlotArrays, valid: NDArray[np.bool_], seq: NDArray[np.int64]) -> None:
        """A chunk's valid plots as read, and its rows' validity."""
        self.valid_parts.append(valid)
        for k, v in (("time", a.time), ("sensor", a.sensor)):
            self.cols[k].extend(v)
        if np.isfinite(a.altitude).any():
            self.alt_parts.append((int(seq[0]), a.altitude.copy()))
        self.cols["z"].reserve(len(a))
        self.cols["label"].reserve(len(a))

    def put(self, seq: NDArray[np.int64], zc: NDArray[np.float64],
            lab: NDArray[np.integer]) -> None:
        """The loop's compensated plots and labels for the plots at positions ``seq``."""
        self.cols["z"].put(seq, zc)
        self.cols["label"].put(seq, lab)

    def fold(self, loop: MuDecaLoop) -> None:
        """Nothing to fold (the labels are confirmed at the end)."""

    def done(self, loop: MuDecaLoop, fuse_now: bool) -> tuple[int, int, dict[str, Any]]:
        """Plots on confirmed tracks, confirmed tracks, and the kept arrays (and the fused
        rows with ``fuse_now``)."""
        cols = self.cols
        labels = cols["label"].array()  # 32-bit; confirmed in place, a slice at a time
        for a in range(0, len(labels), 1 << 20):
            labels[a:a + (1 << 20)] = loop.confirmed(labels[a:a + (1 << 20)])
        n = cols["time"].n  # rows are not kept (nothing downstream reads them): zeros, unmapped
        if self.alt_parts:
            alt = np.full(n, np.nan)
            for a0, v in self.alt_parts:
                alt[a0:a0 + len(v)] = v
        else:  # no altitude anywhere (3-D radars): no memory for it
            alt = np.broadcast_to(np.float64(np.nan), (n,))
        plots = PlotArrays(cols["time"].array(), cols["sensor"].array(), cols["z"].array(),
                           alt, np.zeros(n, dtype=np.int64))
        fused = fused_frame(plots, labels, loop.sensors) if fuse_now else None
        good = labels >= 0
        valid = (np.concatenate(self.valid_parts) if self.valid_parts
                 else np.zeros(0, bool))
        return int(good.sum()), int(np.unique(labels[good]).size), dict(
            valid=valid, plots=plots, labels=labels, fused=fused,
            n_fused=None if fused is None else len(fused))

    def discard(self) -> None:
        """Nothing to remove."""


class _KeptOnDisk:
    """``keep`` for a long table: the same, on disk (:mod:`.plot_spill`)."""

    def __init__(self) -> None:
        self.spill = PlotSpill()

    def add(self, a: PlotArrays, valid: NDArray[np.bool_], seq: NDArray[np.int64]) -> None:
        """A chunk's valid plots as read, and its rows' validity."""
        self.spill.add(a, valid)

    def put(self, seq: NDArray[np.int64], zc: NDArray[np.float64],
            lab: NDArray[np.integer]) -> None:
        """The loop's compensated plots and labels for the plots at positions ``seq``."""
        self.spill.put(seq, zc, lab)

    def fold(self, loop: MuDecaLoop) -> None:
        """Nothing to fold (the labels are confirmed at the end)."""

    def done(self, loop: MuDecaLoop, fuse_now: bool) -> tuple[int, int, dict[str, Any]]:
        """Plots on confirmed tracks, confirmed tracks, and the plots on disk (fused by the
        writer, :mod:`.spilled_fusion`)."""
        spilled = self.spill.finish()
        spilled.confirm(loop.confirmed)
        return spilled.used, len(spilled.track_ids), dict(spill=spilled)

    def discard(self) -> None:
        """Close and remove the files."""
        self.spill.discard()


def _run(chunks: Iterable[PlotTable], make_loop: Callable[[], MuDecaLoop], src: str,
         keep: bool, seconds: float, lag: float,
         inspect: Callable[[PlotTable], object] | None = None,
         fuse_now: bool = True, spill: bool = False) -> StreamedLoop:
    kept = (_KeptOnDisk() if spill else _KeptInMemory()) if keep else _TrackCounts()
    try:
        return _run_kept(chunks, make_loop, src, kept, seconds, lag, inspect, fuse_now)
    except BaseException:
        kept.discard()
        raise


def _run_kept(chunks: Iterable[PlotTable], make_loop: Callable[[], MuDecaLoop], src: str,
              kept: _TrackCounts | _KeptInMemory | _KeptOnDisk, seconds: float, lag: float,
              inspect: Callable[[PlotTable], object] | None, fuse_now: bool) -> StreamedLoop:
    loop = make_loop()
    batcher = TimeBatcher(seconds, lag, src=src)
    rejected: list[dict[str, Any]] = []
    rows = n_plots = 0

    def feed(batches: list) -> None:
        for plots, seq in batches:
            lab, zc, _ = loop.process(plots)
            kept.put(seq, zc, lab)
        kept.fold(loop)

    for table in chunks:
        if inspect is not None:
            inspect(table)
        a = table.arrays
        rows += len(table.valid)
        rejected.extend(table.rejected)
        seq = np.arange(n_plots, n_plots + len(a), dtype=np.int64)
        n_plots += len(a)
        kept.add(a, table.valid, seq)
        feed(batcher.add(a, seq))
        if n_plots // RELEASE_MIN_PLOTS > (n_plots - len(a)) // RELEASE_MIN_PLOTS:
            release_memory()  # the heap the chunks and batches left behind
    feed(batcher.finish())
    est = loop.finish()
    release_memory(n_plots)  # what reading took, before the per-plot arrays are used
    used, n_tracks, extra = kept.done(loop, fuse_now)
    return StreamedLoop(est, loop.history, rows, n_plots, used, n_tracks, rejected, **extra)


def release_memory(plots: int | None = None) -> None:
    """Give freed memory back to the system (Arrow's pool, and glibc's heap where it is).

    With ``plots`` below :data:`RELEASE_MIN_PLOTS`, nothing: the little memory of a
    short table is not worth the time (the heap walked, its pages faulted in again).
    """
    if plots is not None and plots < RELEASE_MIN_PLOTS:
        return
    import ctypes

    import pyarrow as pa

    pa.default_memory_pool().release_unused()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc
        pass


def _wide(p: PlotArrays) -> PlotArrays:
    """The plots with 64-bit sensor indices (kept as 16-bit)."""
    return PlotArrays(p.time, p.sensor.astype(np.int64), p.z, p.altitude, p.row)


def fused_frame(plots: PlotArrays, labels: NDArray[np.int64], sensors: SensorSet,
                group_plots: int | None = None) -> pd.DataFrame:
    """The fused rows (``kind = "fused"``) of :func:`~mudeca.bias.fusion.weighted_fusion`,
    computed a group of tracks at a time.

    Each track is fused on its own plots, so fusing groups of whole tracks of
    at most ``group_plots`` plots (default :data:`FUSE_GROUP_PLOTS`) and
    putting the rows in (time, track) order gives the table of one call, with
    the memory of a group.

    Parameters
    ----------
    plots : PlotArrays
        Compensated plots.
    labels : ndarray of int
        Their confirmed track labels (-1: not fused).
    sensors : SensorSet
    group_plots : int, optional
        Most plots per group.
    """
    groups = fused_groups(plots, labels, sensors, group_plots)
    return groups[0] if len(groups) == 1 else sorted_concat(groups)


def fused_groups(plots: PlotArrays, labels: NDArray[np.integer], sensors: SensorSet,
                 group_plots: int | None = None, threads: bool = False,
                 intervals: NDArray[np.float64] | None = None) -> list[pd.DataFrame]:
    """The fused rows of each group of tracks (:func:`fused_frame` before it puts them in
    order): one frame with ``kind`` when one group holds every track, else one frame per
    group without it, for :func:`sorted_concat`.

    With ``threads``, tracks of :data:`PARALLEL_FUSE_PLOTS` plots or more that
    would be one group make two, fused side by side, one on a worker thread (the
    memory of one group; more groups are fused one at a time).  With
    ``intervals`` (each radar's median plot interval over more plots than these,
    :func:`~mudeca.bias.alignment.median_intervals`): always one frame per group,
    without ``kind``, fused with them.
    """
    group_plots = FUSE_GROUP_PLOTS if group_plots is None else group_plots
    good = np.flatnonzero(labels >= 0)
    threads = threads and PARALLEL_FUSE_PLOTS <= good.size <= group_plots
    if threads:
        group_plots = (good.size + 1) // 2
    if intervals is None and (good.size <= group_plots
                              or (threads and np.unique(labels[good]).size < 2)):
        return [fused_rows(weighted_fusion(_wide(plots), labels, sensors, None))]
    med = (median_intervals(plots.time, plots.sensor, labels, len(sensors))
           if intervals is None else intervals)
    order = good[np.argsort(labels[good], kind="stable")]
    del good
    lab = labels[order]
    starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])  # first plot of each track
    ends = np.r_[starts[1:], lab.size]

    def fuse(a: int, b: int) -> pd.DataFrame:
        idx = np.sort(order[starts[a]:ends[b - 1]])
        return weighted_fusion(_wide(plots.take(idx)), labels[idx], sensors, None,
                               intervals=med).to_frame()

    spans, a = [], 0
    while a < starts.size:  # whole tracks, about group_plots plots per group
        b = int(np.searchsorted(ends, starts[a] + group_plots, "right"))
        b = max(b, a + 1)
        if threads:  # two groups: the tracks to about half the plots, and the others
            b = min(b, starts.size - 1)
            spans += [(0, b), (b, starts.size)]
            break
        spans.append((a, b))
        a = b
    if not threads:
        return [fuse(a, b) for a, b in spans]
    with Background(depth=1, name="mudeca-fuse") as bg:
        first = bg.submit(fuse, *spans[0])
        second = fuse(*spans[1])
        return [first.result(), second]


def sorted_concat(frames: list[pd.DataFrame], in_order: bool = False) -> pd.DataFrame:
    """The groups' rows (:func:`fused_groups`) in (time, track) order, with ``kind``.

    A column at a time, each taken out of the groups as it is joined, so that
    the peak is the groups plus one column.  ``frames`` is emptied.  ``in_order``:
    the frames' rows, one after the other, are in that order already (joined only).
    """
    names = list(frames[0].columns)
    cols: dict[str, Any] = {}
    for c in names:
        if isinstance(frames[0][c].dtype, np.dtype):
            cols[c] = np.concatenate([f[c].to_numpy() for f in frames])
        else:  # text (Arrow strings): concatenated as such, no Python objects
            cols[c] = pd.concat([f[c] for f in frames], ignore_index=True)
        for f in frames:
            del f[c]
    frames.clear()
    if not in_order:
        order = np.lexsort((cols["track"], cols["time"]))
        for c in names:
            v = cols[c]
            cols[c] = (v[order] if isinstance(v, np.ndarray)
                       else v.take(order).reset_index(drop=True))
    out = pd.DataFrame(cols, copy=False)
    out.insert(0, "kind", "fused")
    return out


def _expected_plots(path: PathArg) -> float:
    """About how many plots a table holds (Parquet: its rows; CSV: 100 bytes a row)."""
    total, unit = table_size(path)
    return float(total) if unit == "plots" else total / 100.0


def stream_loop(
    path: PathArg,
    sensors: SensorSet,
    make_loop: Callable[[], MuDecaLoop],
    *,
    skip_invalid: bool = False,
    keep: bool = False,
    rows: int | None = None,
    seconds: float = DEFAULT_BATCH_SECONDS,
    advance: Callable[[int], object] | None = None,
    restart: Callable[[], object] | None = None,
    inspect: Callable[[PlotTable], object] | None = None,
    fuse: bool = True,
) -> StreamedLoop:
    """Run the closed loop over a plots table read in chunks.

    Parameters
    ----------
    path : str or path-like
        The plots table (CSV or Parquet).
    sensors : SensorSet
    make_loop : callable
        Makes a fresh :class:`~mudeca.bias.loop.MuDecaLoop` (called again if
        the table has to be read again).
    skip_invalid : bool
        As :func:`~mudeca.scenarios.io.plots.read_plots`.
    keep : bool
        Keep every valid plot's compensated value and label, and fuse them.
    rows : int, optional
        Rows per chunk (default :func:`~mudeca.scenarios.io.plot_stream.chunk_rows`).
    seconds : float
        The loop's batch length and the reorder tolerance (s).
    advance : callable, optional
        Progress: called with the bytes or rows of each chunk read.
    restart : callable, optional
        Called before the table is read a second time (out of time order).
    inspect : callable, optional
        Called with each chunk as read (e.g.
        :meth:`~mudeca.scenarios.io.fused_writer.CarriedKinds.add`).
    fuse : bool
        With ``keep``: also fuse the plots (``fused``); ``False`` leaves it to
        the writer (:func:`~mudeca.scenarios.io.fused_writer.write_fused`
        fuses after writing the plot rows, the smaller peak of memory).

    Returns
    -------
    StreamedLoop

    Warns
    -----
    InputWarning
        Plots more than ``seconds`` out of time order: the table was read
        into memory whole (the result is the same as for a sorted table).
    """
    src = source_name(path)

    def chunks() -> Iterable[PlotTable]:
        return iter_plot_chunks(path, sensors, skip_invalid=skip_invalid, rows=rows,
                                advance=advance)

    spill = keep and not fuse and _expected_plots(path) >= SPILL_PLOTS
    try:
        return _run(chunks(), make_loop, src, keep, seconds, seconds, inspect, fuse, spill)
    except OutOfOrder as late:
        warnings.warn(f"{src}: {late}: the plots are more than {seconds:g} s out of time "
                      "order, so the whole table was read into memory (sort it by time to "
                      "stream it)", InputWarning, stacklevel=2)
    if restart is not None:
        restart()
    res = _run(chunks(), make_loop, src, keep, seconds, np.inf, inspect, fuse, spill)
    res.read_whole = True
    return res


def stream_table(table: PlotTable, make_loop: Callable[[], MuDecaLoop], *, keep: bool = True,
                 seconds: float = DEFAULT_BATCH_SECONDS, fuse: bool = True) -> StreamedLoop:
    """The same batches as :func:`stream_loop` on a table already read whole (``--report``)."""
    return _run([table], make_loop, table.source, keep, seconds, np.inf, fuse_now=fuse)
