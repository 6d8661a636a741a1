"""Chunked registration: many recordings or one long recording, in time chunks, anywhere.

``mudeca estimate FILES... --chunk DURATION [--scheduler ADDRESS | --workers N]``
(CONTRACT.md section 6, "Scale-out") registers the plots in four steps:

1. **Common start.**  The closed loop runs once over the first ``pilot``
   seconds (default: 300 s, or one chunk if shorter), a short pass whose
   estimate ``X0`` is the chunks' common starting registration and whose
   associations fix one segment grid for all chunks (origin: the first plot;
   length: :func:`~mudeca.bias.alignment.default_segment`), as a single run
   lays it out, and the time of its first scan, where every chunk's loop
   takes its grid of estimator updates from (``LoopConfig.update_origin``), as
   a single run does.  Only this pass runs before the chunks.
2. **Chunks.**  The plots are cut by time into chunks of ``DURATION``, rounded
   to whole segments (:func:`chunk_cuts`), so that no segment is cut.  Each
   chunk runs its own closed loop (:func:`~mudeca.bias.loop.run_loop`: its own
   tracks, its own estimator on the common grid).  Chunk 0 starts cold, as a
   single run does; every other chunk starts from ``X0``, its loop compensating
   with ``X0`` fused with its own estimate (:class:`_OwnSpan`).  The chunks run
   in this process one after the other, on ``workers`` local processes, or on
   a Dask distributed scheduler
   (:func:`~mudeca.scenarios.evaluation.executors.ordered_map`); a chunk depends
   on ``X0`` and its own plots only, so where it runs changes nothing (the same
   numbers to the bit).
3. **Information.**  Each chunk hands back the information of its own plots
   about the bias, as normal equations in absolute form (``H``, ``g = H X``):
   for ``gls``/``ls`` the estimator's summed GLS (LS: and ``K``) normal equations
   at its final estimate
   (:meth:`~mudeca.bias.least_squares.BatchLeastSquares.information`); for the
   ``ekf`` the information-form sum over the chunk's tracks of each track's bias
   posterior minus its prior, which is what the ekf's estimate is made of
   (:class:`~mudeca.bias.augmented.AugmentedEKF`: estimate ``I^-1 sum i_k``,
   covariance ``I^-1``, ``I = sum_k I_k``;
   :meth:`~mudeca.bias.augmented.AugmentedEKF.track_information`), over the
   tracks that lie inside the chunk; the tracks a boundary cuts are handed
   back as their plots, stitched to their other pieces and filtered once, whole
   (:mod:`~mudeca.scenarios.evaluation.chunk_tracks`).  (When the ekf's drift
   monitor finds a moving bias a single run's estimate is its random-walk
   filter: a constant-bias combination of chunks is then an approximation.)
4. **Combination.**  The chunks' equations add: ``X = (sum H)^-1 sum g``, with
   covariance ``(sum H)^-1`` (``ls``: the sandwich with ``sum K``).  Each
   plot's information enters once.  A component that a chunk does not
   determine takes nothing from that chunk.  ``sliding`` and ``rls`` weigh
   data by age and do not combine this way (:func:`check_estimator`).

What chunk boundaries cost.  Each chunk starts its tracks afresh: without
more, the plots of a chunk's first track-initiation time (a few revisits per
target until its tracks confirm) would reach no estimator.  So each chunk's
loop also runs over the ``lead_in`` seconds before the chunk (default
:func:`default_lead_in`: ``max(60 s, 10`` revolutions of the slowest radar),
120 s at enroute's 12 s) to start its tracks; ``gls``/``ls`` are given the
chunk's own plots only.  A boundary so costs that lead-in's work done twice
(``lead_in / DURATION`` more loop time: 7 % at 15-min chunks), not lost data.
The ``ekf``'s estimate is a sum over tracks, each its own filter's, and a
filter restarted at a boundary is another filter: on 2-D radars, whose
targets' altitudes its filters hardly observe, its information differs by up
to a whole track's (:mod:`~mudeca.scenarios.evaluation.chunk_tracks`).  Summing
each chunk's tracks after its lead-in (the information at the chunk's start
subtracted), as this did before, put the soak's terminal hour 0.39
sqrt(CRLB) from the single run at 15-min chunks (0.41 with the truth's
labels).  So the ``ekf``'s track filters run over the lead-in too, for the
association only, and each chunk hands back its edge tracks' plots: those
tracks are stitched and filtered once more, whole, after the chunks (on the
truth's labels the combination is then the single run's to 1e-6 sigma, where
the lead-in subtraction was 0.41 off); on the soak's hour that refilters 80 %
of the plots, the ekf's own work only, not the loop's.  What remains is that
associations may differ from a single run's.

Agreement with a single run (measured, ``tests/test_chunked.py`` and
``benchmarks/bench_chunked.py``, against ``mudeca estimate`` on the whole
file): on the synchronous built-ins (``dense``, ``shipborne``, ``atc``,
``two_site``; 4 chunks; seeds 0-2; ``LoopConfig()``) ``gls`` within 0.105 and
``ekf`` within 0.088 sqrt(CRLB) per component (``ls``, less efficient, on
``dense`` and ``atc``, seeds 0-1: 0.08-0.15).  With rotating radars ``gls`` is within 0.018 (the
soak's terminal hour at 30-min chunks), 0.039 (15-min) and 0.085
(``enroute``, 7.5-min), with three things the same as the single run's by
construction:

- one segment grid: the chunks take the segment length of the pilot's
  streaming solve (:attr:`~mudeca.bias.least_squares.BatchLeastSquares.segment`),
  which is the single run's at that time.  Before, the length was taken afresh
  from the pilot's plots, and the revisit intervals of rotating radars differ
  by milliseconds between spans of data (36.0072 s against 36.0107 s at 12 s
  revolutions): the grids differed, 0.20 sqrt(CRLB) on ``enroute``.
- the same batches: a batch's end ends a rotating radar's sector, and the
  command line feeds the loop in the batches of its reader's time grid, so
  every chunk's loop is fed in those same batches (:func:`stream_grid_loop`),
  and beyond its first batch edge cuts its sectors where the single run does.
- the same estimator updates: a track's plots from before it was confirmed
  reach the estimator only if the track is confirmed at the next update
  (``LoopConfig.update_interval``), so every chunk's loop updates on the single
  run's grid (``LoopConfig.update_origin``, the pilot's first scan); with
  updates from each chunk's own first scan instead, 0.060 and 0.061 (soak,
  15- and 30-min).

What remains on the soak is association: a chunk's tracks and compensation
have a shorter past than a single run's, and a marginal plot, at a turn or a
close pass, may go another way.  Not on ``enroute``: there the plots that
reach the chunks' estimators are the single run's but 11 of 7 100, the same
tracks, and the update grid changes nothing (a sector every 1.5 s, each scan
an update); what its 0.085 is made of is not traced here.

The ``ekf`` on rotating radars is within 0.006 on ``enroute`` (7.5-min chunks)
and 0.071 on the soak's terminal hour at 30-min chunks, but 0.107 at 15-min
(before the stitching: 0.055, 0.19 and 0.39), all of it association: each
track break that the single run makes and a chunk does not (or the other way
round) restarts an ekf filter on the 2-D radars, and each such track moves the
estimate by up to 0.05 sqrt(CRLB) there (the soak's 15-min chunks: one track
the single run breaks at a close pass 0.044, one of 8 plots with a plot more
0.027), and by 0.19 on ``terminal`` (seed 0, 4 chunks, before 0.39: one track
of its eight, lost by the single run on a turn and kept by the chunk whose
track began in its lead-in, 55 s after the single run's; seeds 1 and 2: 0.10
and 0.06, before 0.32 and 0.47).

``--history`` with chunks writes the combined estimate as it stood at the end
of each chunk (the chunks' information summed up to that chunk), one row per
radar per chunk that added information; the last is the final estimate.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.alignment import default_segment, segment_index
from mudeca.bias.loop import LoopConfig, LoopResult, loop_estimator, run_loop
from mudeca.bias.model import active_slots
from mudeca.bias.protocol import AssociatedBatch, BiasEstimator
from mudeca.bias.relative import RelativeBias
from mudeca.bias.solve import NormalEquations, relative_bias_from, solve_normal
from mudeca.scenarios.evaluation.chunk_tracks import (
    TrackPieces,
    edge_information,
    floored,
    stitch,
    track_equations,
)
from mudeca.scenarios.evaluation.executors import ordered_map
from mudeca.scenarios.io.errors import InputError
from mudeca.scenarios.io.time_batches import DEFAULT_BATCH_SECONDS, grid_cuts
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import SensorSet

__all__ = ["COMBINABLE", "ChunkJob", "ChunkResult", "ChunkedResult", "check_estimator",
           "chunk_cuts", "chunked_estimate", "combine", "default_lead_in", "estimate_information",
           "read_recordings", "run_chunk", "stream_grid_loop"]

#: Default length of the common start's pass, seconds.
PILOT_SECONDS = 300.0

#: Estimators whose information adds over disjoint data (the others weigh data by age).
COMBINABLE = ("ls", "gls", "ekf")


def chunk_cuts(t: NDArray[np.float64], chunk: float, segment: float | None = None
               ) -> NDArray[np.int64]:
    """Where the sorted times ``t`` are cut into chunks: ``[0, ..., len(t)]``.

    Chunk ``k`` holds ``t0 + k chunk <= t < t0 + (k + 1) chunk`` (``t0 = t[0]``).
    With a ``segment`` length the chunk is a whole number of segments
    (``round(chunk / segment)``, at least one) and the cuts follow the segment
    grid's own rounding (:func:`~mudeca.bias.alignment.segment_index`), so that
    no time-aligned segment is cut.  A last chunk shorter than a tenth of
    ``chunk`` joins the one before.
    """
    if segment is None:
        k = np.floor((t - t[0]) / chunk).astype(np.int64)
    else:
        k = segment_index(t, segment, float(t[0])) // max(1, round(chunk / segment))
    brk = np.flatnonzero(np.diff(k) != 0) + 1
    if brk.size and t[-1] - t[brk[-1]] < 0.1 * chunk:
        brk = brk[:-1]  # a last chunk of a few plots would cost a lead-in for nothing
    return np.concatenate(([0], brk, [len(t)])).astype(np.int64)


def check_estimator(name: str) -> None:
    """Raise :class:`InputError` unless ``name``'s information combines over chunks."""
    if name not in COMBINABLE:
        raise InputError(f"--chunk combines the information of {', '.join(COMBINABLE)}; "
                         f"{name} weighs data by age and cannot be chunked")


def default_lead_in(sensors: SensorSet) -> float:
    """Seconds before each chunk its loop runs to start tracks: ``max(60, 10 x slowest period)``.

    Long enough for the tracks to confirm and, for the ``ekf``, for its track
    filters' velocities to settle (on ``atc``'s 60-s chunks a 30-s lead-in left
    the ekf up to 0.3 sqrt(CRLB) from a single run, 60 s within 0.09).
    """
    periods = [float(s.period) for s in sensors if s.period is not None]
    return max(60.0, 10.0 * max(periods, default=0.0))


def read_recordings(paths: Sequence[str], sensors: SensorSet, skip_invalid: bool = False
                    ) -> tuple[PlotArrays, list[dict[str, Any]]]:
    """Read several plots tables and concatenate them in time (stable: file order at ties).

    Each file is read and validated on its own
    (:func:`~mudeca.scenarios.io.read_plots`: a bad row is an error naming that
    file and line), so files may overlap in time.  ``row`` of the result is
    the line number in its own file.  With one file the plots keep file order.

    Returns
    -------
    plots : PlotArrays
    rejected : list of dict
        ``{"row": line, "reason": "FILE: ..."}`` per rejected row (with
        ``skip_invalid``); with one file the reason is as ``read_plots`` gives it.
    """
    from mudeca.scenarios.io import read_plots

    parts, rejected = [], []
    for path in paths:
        table = read_plots(path, sensors, skip_invalid=skip_invalid)
        parts.append(table.arrays)
        prefix = f"{table.source}: " if len(paths) > 1 else ""
        rejected += [{**r, "reason": prefix + str(r["reason"])} for r in table.rejected]
    if len(parts) == 1:
        return parts[0], rejected
    from mudeca.bias.protocol import concat_plots

    plots = concat_plots(parts)
    return plots.take(np.argsort(plots.time, kind="stable")), rejected


class _OwnSpan:
    """A chunk's estimator as its loop sees it: the chunk's own information, from a common start.

    The loop associates the plots before ``start`` (the lead-in) too.  An
    estimator whose information adds over data (it has ``information()``, the
    batch ``gls``/``ls``) is given the chunk's own plots only.  The ``ekf`` (it
    has ``track_information()``) is given the lead-in too, so that its track
    filters are under way when the chunk begins, and the plots it is given on
    its tracks are kept: :meth:`information` sums its tracks but the edge ones
    (given plots before ``start`` or from ``tail`` on), :meth:`edges` hands
    those back (:mod:`~mudeca.scenarios.evaluation.chunk_tracks`).  The plots'
    ``row`` must be their positions in the recording.  The loop compensates
    with ``start_estimate`` (None: no common start, chunk 0) and ``inner``'s
    estimate fused by information (data counted twice there, for the
    compensation only, which steers the association, never in :meth:`information`).
    """

    def __init__(self, inner: BiasEstimator, start: float,
                 start_estimate: RelativeBias | None, tail: float = np.inf) -> None:
        self.inner, self.start, self.start_estimate = inner, float(start), start_estimate
        self.tail = float(tail)
        self.name = inner.name
        self._slots = active_slots(inner.sensors)
        self._additive = callable(getattr(inner, "information", None))
        if not self._additive and not callable(getattr(inner, "track_information", None)):
            raise TypeError(f"{inner.name}: its information does not combine over chunks")
        self._start_info = (None if start_estimate is None
                            else estimate_information(start_estimate, self._slots))
        self._fed: list[tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]] = []
        self._seen: RelativeBias | None = None
        self._fused = start_estimate

    def update(self, batch: AssociatedBatch) -> None:
        if self._additive:
            m = batch.plots.time >= self.start
            if np.any(m):
                self.inner.update(AssociatedBatch(batch.plots.take(m), batch.labels[m],
                                                  batch.time))
            return
        on = batch.labels >= 0
        self._fed.append((batch.plots.row[on], batch.plots.time[on], batch.labels[on]))
        self.inner.update(batch)

    def estimate(self) -> RelativeBias:
        est = self.inner.estimate()
        if self._start_info is None:
            return est
        if est is not self._seen:  # the compensation: the start and the chunk's own, fused
            self._seen = est
            self._fused = (combine([self._start_info, estimate_information(est, self._slots)],
                                   self.inner.sensors) if est.n_pairs else self.start_estimate)
        return self._fused

    def finalize(self) -> RelativeBias:
        return self.inner.finalize()

    def reset(self) -> None:
        self.inner.reset()
        self._fed, self._seen, self._fused = [], None, self.start_estimate

    def _edge_labels(self) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
        """The fed plots (rows, labels, sorted by row) and the edge tracks' labels."""
        if not self._fed:
            e = np.zeros(0, dtype=np.int64)
            return e, e, e
        row, t, lab = (np.concatenate(x) for x in zip(*self._fed, strict=True))
        o = np.argsort(row, kind="stable")
        edge = np.unique(lab[(t < self.start) | (t >= self.tail)])
        return row[o].astype(np.int64), lab[o], edge

    def information(self) -> NormalEquations:
        """The chunk's own information, absolute form (call after :meth:`finalize`).

        ``ekf``: its tracks' but the edge ones', not floored (:func:`~mudeca.scenarios.
        evaluation.chunk_tracks.floored`).
        """
        if self._additive:
            return self.inner.information()  # type: ignore[attr-defined]
        labels, I, i = self.inner.track_information()  # type: ignore[attr-defined]  # noqa: E741
        keep = ~np.isin(labels, self._edge_labels()[2])
        return track_equations(labels, I, i, self._slots, keep, self.inner.finalize().time)

    def edges(self) -> TrackPieces | None:
        """The plots (and labels) it was given on its edge tracks; None for ``gls``/``ls``."""
        if self._additive:
            return None
        row, lab, edge = self._edge_labels()
        m = np.isin(lab, edge)
        return TrackPieces(row[m], lab[m])


def estimate_information(est: RelativeBias, slots: NDArray[np.int64]) -> NormalEquations:
    """An estimate as normal equations in absolute form: ``H = cov^-1``, ``g = H X``.

    Over the determined ones of ``slots`` (the others get no rows, no columns).
    For an estimate made as ``X = I^-1 sum i_k`` with covariance ``I^-1`` (the
    ekf's fusion of its tracks) this gives back ``I`` and ``sum i_k``.
    """
    ne = NormalEquations.empty(slots)
    det = est.determined.reshape(-1)[slots] & np.isfinite(est.vector[slots])
    idx = np.flatnonzero(det)
    if idx.size:
        C = est.covariance[np.ix_(slots[idx], slots[idx])]
        H = np.linalg.inv(C)
        H = 0.5 * (H + H.T)
        ne.H[np.ix_(idx, idx)] = H
        ne.g[idx] = H @ est.vector[slots[idx]]
    ne.n_groups, ne.last_time = int(est.n_pairs), float(est.time)
    return ne


@dataclass(frozen=True)
class ChunkJob:
    """Everything one chunk needs (pickled to the worker that runs it)."""

    index: int
    plots: PlotArrays  # the lead-in and the chunk, time-sorted
    start: float  # the chunk's first time: earlier plots are lead-in
    sensors: SensorSet
    estimator: str
    options: dict
    config: LoopConfig
    start_estimate: RelativeBias
    tail: float = np.inf  # the next chunk's lead-in begins: later plots' tracks are edge tracks


@dataclass(frozen=True)
class ChunkResult:
    """What one chunk hands back: its information and a few counts.

    Attributes
    ----------
    index : int
    start, end : float
        Times of the chunk's first and last own plot, s.
    information : NormalEquations
        Its own plots' information, absolute form (see the module docstring).
    estimate : RelativeBias
        The chunk's own final estimate.
    plots : int
        Own plots (the lead-in not counted).
    plots_used : int
        Own plots associated with a confirmed track.
    tracks : int
        Tracks those plots belong to.
    segment : float or None
        The default segment length of its associated plots, s
        (:func:`~mudeca.bias.alignment.default_segment`).
    seconds : float
        Wall time of its loop where it ran (the only field that depends on where).
    edges : TrackPieces or None
        ``ekf``: the plots of its edge tracks, whose information is not in
        ``information`` (:mod:`~mudeca.scenarios.evaluation.chunk_tracks`).
    """

    index: int
    start: float
    end: float
    information: NormalEquations
    estimate: RelativeBias
    plots: int
    plots_used: int
    tracks: int
    segment: float | None
    seconds: float = float("nan")
    edges: TrackPieces | None = None


def run_chunk(job: ChunkJob) -> ChunkResult:
    """Run one chunk's closed loop (from the common start, if any); return its information."""
    t0 = time.perf_counter()
    est = loop_estimator(job.estimator, job.sensors, job.config, **job.options)
    own = _OwnSpan(est, job.start, job.start_estimate, job.tail)
    labels, estimate = stream_grid_loop(job.plots, job.sensors, own, job.config)
    mine = job.plots.time >= job.start
    lab = labels[mine]
    t = job.plots.time[mine]
    segment = default_segment(t, job.plots.sensor[mine], lab, len(job.sensors))
    return ChunkResult(job.index, float(t.min()), float(t.max()), own.information(),
                       estimate, int(mine.sum()), int((lab >= 0).sum()),
                       int(np.unique(lab[lab >= 0]).size), segment,
                       time.perf_counter() - t0, own.edges())


def stream_grid_loop(plots: PlotArrays, sensors: SensorSet, estimator: BiasEstimator,
                     config: LoopConfig | None = None,
                     seconds: float = DEFAULT_BATCH_SECONDS) -> tuple[NDArray[np.int64],
                                                                      RelativeBias]:
    """The closed loop over ``plots`` fed as ``mudeca estimate`` feeds it from a file.

    That is, in the batches of the time grid ``[k B, (k + 1) B)``, ``B`` = ``seconds``
    (:class:`~mudeca.scenarios.io.time_batches.TimeBatcher`'s), each in time
    order: where a batch ends, a rotating radar's sector ends too
    (:meth:`~mudeca.bias.loop.MuDecaLoop.process`), so a chunk fed this way cuts
    its sectors where a single streaming run does, and the two associate alike
    beyond the chunk's first batch edge (on ``enroute`` at 7.5-min chunks, 0.115
    against 0.085 sqrt(CRLB) from the single run with the chunk fed whole).

    Returns
    -------
    labels : ndarray of int, shape (N,)
        Confirmed track labels (-1: none), in the order of ``plots``.
    estimate : RelativeBias
        The loop's final estimate.
    """
    res = _stream(plots, sensors, estimator, config, seconds)
    return res.labels, res.estimate


def _stream(plots: PlotArrays, sensors: SensorSet, estimator: BiasEstimator,
            config: LoopConfig | None, seconds: float = DEFAULT_BATCH_SECONDS) -> LoopResult:
    return run_loop(plots, sensors, estimator, config, fuse=False, batch_seconds=seconds,
                    cuts=grid_cuts)


def _information_upto(results: Sequence[ChunkResult], ps: PlotArrays, cuts: NDArray[np.int64],
                      sensors: SensorSet, estimator: str, config: LoopConfig, options: dict
                      ) -> list[NormalEquations]:
    """The information of the chunks up to each chunk, summed (``ekf``: edge tracks stitched)."""
    infos = [r.information for r in results]
    if estimator != "ekf":
        return [_summed(infos[: k + 1], sensors) for k in range(len(infos))]
    labels = stitch([r.edges for r in results], cuts, len(ps))
    edges = edge_information(ps, labels, cuts,
                             lambda: loop_estimator(estimator, sensors, config, **options))
    floor = loop_estimator(estimator, sensors, config, **options).information_floor
    return [floored(_summed([*infos[: k + 1], edges[k]], sensors), floor)
            for k in range(len(infos))]


def _summed(infos: Sequence[NormalEquations], sensors: SensorSet) -> NormalEquations:
    slots = active_slots(sensors)
    tot = NormalEquations.empty(slots, with_K=any(ne.K is not None for ne in infos))
    for ne in infos:
        if not np.array_equal(ne.slots, slots):
            raise ValueError("combine: normal equations over different slots")
        tot.H += ne.H
        tot.g += ne.g
        if ne.K is not None:
            tot.K += ne.K
        tot.n_groups += ne.n_groups
        tot.chi2 += ne.chi2
        tot.last_time = max(tot.last_time, ne.last_time)
    return tot


def combine(infos: Sequence[NormalEquations], sensors: SensorSet) -> RelativeBias:
    """The estimate of summed normal equations (absolute form): ``X = (sum H)^-1 sum g``."""
    slots = active_slots(sensors)
    tot = _summed(infos, sensors)
    sol, cov, det = solve_normal(tot)
    flat = np.zeros(RelativeBias.zero(sensors).vector.size)
    flat[slots[det]] = sol[det]
    return relative_bias_from(sensors, flat.reshape(len(sensors), -1), tot, cov, det)


@dataclass(frozen=True)
class ChunkedResult:
    """The combined registration (see :func:`chunked_estimate`).

    Attributes
    ----------
    estimate : RelativeBias
        The combined estimate.
    history : list of RelativeBias
        The combined estimate at the end of each chunk (chunks 0..k summed).
    chunks : list of ChunkResult
    start : RelativeBias
        The common starting registration (the pilot pass's estimate).
    pilot, lead_in, chunk : float
        Seconds of the pilot pass, of each chunk's lead-in, of a chunk.
    pilot_seconds : float
        Wall time of the pilot pass (with the chunks' :attr:`ChunkResult.seconds` and
        ``combine_seconds``, the critical path: ``pilot_seconds + max(seconds) +
        combine_seconds`` on as many free workers as chunks).
    combine_seconds : float
        Wall time of the combination after the chunks (``ekf``: its edge tracks filtered).
    """

    estimate: RelativeBias
    history: list[RelativeBias]
    chunks: list[ChunkResult]
    start: RelativeBias
    pilot: float
    lead_in: float
    chunk: float
    pilot_seconds: float = float("nan")
    combine_seconds: float = float("nan")

    @property
    def plots_used(self) -> int:
        """Plots associated with a confirmed track, over the chunks."""
        return sum(c.plots_used for c in self.chunks)


def chunked_estimate(
    plots: PlotArrays,
    sensors: SensorSet,
    estimator: str = "gls",
    *,
    chunk: float,
    config: LoopConfig | None = None,
    options: dict | None = None,
    pilot: float | None = None,
    lead_in: float | None = None,
    workers: int = 1,
    scheduler: Any = None,
) -> ChunkedResult:
    """Register ``plots`` in time chunks from a common start and combine the chunks.

    See the module docstring for the method and what a boundary costs.

    Parameters
    ----------
    plots : PlotArrays
        Raw plots, any order.
    sensors : SensorSet
    estimator : {"gls", "ls", "ekf"}
    chunk : float
        Chunk length, s.
    config : LoopConfig, optional
    options : dict, optional
        Estimator options (:func:`~mudeca.bias.loop.loop_estimator`; e.g. ``scheme``).
    pilot : float, optional
        Seconds of the common start's pass (default ``min(300, chunk)``).
    lead_in : float, optional
        Seconds each chunk's loop runs before the chunk (default :func:`default_lead_in`).
    workers : int
        Local processes (without ``scheduler``; 1: this process, one chunk
        after the other), or the ``"local"`` Dask cluster's.
    scheduler : str or distributed.Client, optional
        Run the chunks on Dask (:func:`~mudeca.scenarios.evaluation.executors.ordered_map`).

    Returns
    -------
    ChunkedResult
    """
    check_estimator(estimator)
    config = LoopConfig() if config is None else config
    options = dict(options or {})
    order = np.argsort(plots.time, kind="stable")
    ps = plots.take(order)
    t = ps.time
    lead_in = default_lead_in(sensors) if lead_in is None else float(lead_in)
    pilot = min(PILOT_SECONDS, chunk) if pilot is None else float(pilot)
    first = ps.take(np.flatnonzero(t <= t[0] + pilot))
    t_pilot = time.perf_counter()
    est0 = loop_estimator(estimator, sensors, config, **options)
    res0 = _stream(first, sensors, est0, config)
    pilot_labels, pilot_estimate = res0.labels, res0.estimate
    t_pilot = time.perf_counter() - t_pilot
    if config.update_origin is None:  # every chunk's loop updates when a single run does
        config = replace(config, update_origin=res0.update_origin)
    segment = None
    if estimator != "ekf" and options.get("scheme", "segment") == "segment":
        # one segment grid for every chunk, a single run's: its origin, and the length its
        # streaming solve has kept (the pilot's is the single run's at that time)
        segment = (options.get("max_gap") or getattr(est0, "segment", None)
                   or default_segment(first.time, first.sensor, pilot_labels, len(sensors)))
        if segment is not None:
            options.update(max_gap=segment, origin=float(t[0]))
    cuts = chunk_cuts(t, chunk, segment)
    los = [int(np.searchsorted(t, t[a] - lead_in, side="left")) for a in cuts[:-1]]
    if estimator == "ekf":  # (its edge tracks' plots are named by their place in ps)
        ps = replace(ps, row=np.arange(len(ps), dtype=np.int64))
    jobs = []
    for k, (a, b) in enumerate(zip(cuts[:-1], cuts[1:], strict=True)):
        # chunk 0 starts cold, as a single run does; the others from the pilot's estimate
        tail = float(t[los[k + 1]]) if k + 1 < len(los) else np.inf
        jobs.append(ChunkJob(k, ps.take(np.arange(los[k], b)), float(t[a]), sensors, estimator,
                             options, config, None if k == 0 else pilot_estimate, tail))
    results = list(ordered_map(run_chunk, jobs, workers=workers, scheduler=scheduler))
    t_comb = time.perf_counter()
    upto = _information_upto(results, ps, cuts, sensors, estimator, config, options)
    history = []
    for k, r in enumerate(results):  # a chunk that adds no information adds no row
        if k == 0 or np.any(r.information.H) or (r.edges is not None and r.edges.index.size):
            history.append(combine([upto[k]], sensors))
    if len(history) < len(results):
        history[-1] = combine([upto[-1]], sensors)
    return ChunkedResult(history[-1], history, results, pilot_estimate, pilot, lead_in,
                         chunk, t_pilot, time.perf_counter() - t_comb)
