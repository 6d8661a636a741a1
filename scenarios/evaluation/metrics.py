"""Scoring a closed-loop run against the simulator's truth (evaluation only).

Nothing in the estimation loop imports this module: it reads ``truth_id`` and
the true positions, which the loop must never see.

- :func:`association_accuracy`: target plots on their target's main track.
- :func:`track_quality`: clutter plots on confirmed tracks, false tracks per
  hour, track breaks per target-hour (:class:`TrackQuality`).
- :func:`crlb_history`: the Cramer-Rao bound ``(sum A^T W A)^-1`` of the
  truth-associated data up to each time.
- :func:`convergence`: per sensor and component, when the estimate stays within
  ``k sqrt(CRLB(t))`` (a :class:`Convergence` per sensor).
- :func:`fused_error_stats`: mean, spread and RMS of fused-plot errors
  (:class:`FusedErrorStats`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.bias.alignment import Alignment
from mudeca.bias.model import active_slots, iter_factors
from mudeca.bias.relative import HISTORY_COLUMN, RelativeBias
from mudeca.bias.solve import (
    NormalEquations,
    build_alignment,
    compensate,
    solve_normal,
)
from mudeca.scenarios.evaluation.truth import noise_free_plots, relative_truth, truth_labels
from mudeca.scenarios.simulation.simulate import SimulationResult
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import BIAS_COMPONENTS, STRIDE, SensorSet, bias_scale

Array = NDArray[np.float64]

#: Column of each bias component in the tables here (the history's names).
COLUMN: dict[str, str] = {c: HISTORY_COLUMN.get(c, c) for c in BIAS_COMPONENTS}



def binned_normal_equations(
    plots: PlotArrays,
    z: Array,
    al: Alignment,
    sensors: SensorSet,
    edges: Array,
    weighting: str = "gls",
) -> list[NormalEquations]:
    """Normal equations of the groups in each time bin ``(edges[k-1], edges[k]]``.

    The first bin is everything up to ``edges[0]``.  Cumulative sums of the
    bins give the estimate as it stood at each edge.
    """
    slots = active_slots(sensors)
    out = [NormalEquations.empty(slots, with_K=weighting == "ls") for _ in edges]
    for f in iter_factors(plots, z, al, sensors, weighting):
        k = np.searchsorted(edges, f.time, side="left")
        for b in np.unique(k):
            if b >= len(edges):
                continue
            out[int(b)].add(f, (k == b).astype(float))
    return out


def truth_classes(truth: NDArray) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Target codes of a truth column and its clutter mask (evaluation only).

    Parameters
    ----------
    truth : ndarray, shape (N,)
        True target per plot: integer codes (negative: clutter, as
        :func:`~mudeca.scenarios.evaluation.truth.truth_labels` gives) or ids
        (``None``, NaN or ``""``: clutter, as in a simulated ``truth_id``).

    Returns
    -------
    codes : ndarray of int, shape (N,)
        ``0, 1, ...`` per target in order of first appearance; -1 for clutter.
    clutter : ndarray of bool, shape (N,)
    """
    truth = np.asarray(truth)
    if truth.dtype.kind in "iu":
        clutter = truth < 0
    else:
        clutter = np.asarray(pd.isna(truth) | (truth == ""), dtype=bool)
    codes = np.full(truth.shape, -1, dtype=np.int64)
    codes[~clutter] = pd.factorize(truth[~clutter])[0]
    return codes, clutter


@dataclass(frozen=True)
class _Attribution:
    """Which target each track belongs to, and each target's main track over time.

    ``tracks``: per track label, its first and last plot time, plot count,
    owner target (-1: none) and whether it is a false track.  ``primary``:
    per plot, its target's main track at the plot's time (-1: none, and for
    every clutter plot).  ``ever_primary``: labels that were a main track.
    """

    tracks: pd.DataFrame
    primary: NDArray[np.int64]
    ever_primary: frozenset[int]


def _attribute(labels: NDArray, codes: NDArray[np.int64], time: NDArray) -> _Attribution:
    """The track attribution that :func:`association_accuracy` documents."""
    df = pd.DataFrame({"lab": labels, "tru": codes, "t": time})
    lab = df[df.lab >= 0]
    stats = lab.groupby("lab").t.agg(["min", "max", "count"])
    on_target = lab[lab.tru >= 0]
    owner = on_target.groupby("lab").tru.agg(lambda x: x.value_counts().index[0])
    stats["tru"] = owner.reindex(stats.index).fillna(-1).astype(np.int64)
    n_owner = (on_target.assign(own=stats["tru"].reindex(on_target.lab).to_numpy())
               .query("tru == own").groupby("lab").size())
    n_clutter = lab[lab.tru < 0].groupby("lab").size()
    stats["false"] = (n_clutter.reindex(stats.index, fill_value=0)
                      > n_owner.reindex(stats.index, fill_value=0))
    stats.loc[stats["false"], "tru"] = -1
    primary = np.full(len(df), -1, dtype=np.int64)
    ever_primary: set[int] = set()
    for tru, tr in stats[~stats["false"]].groupby("tru"):
        m = codes == tru
        t = time[m]
        best = np.full(t.size, -1, dtype=np.int64)
        for lab_id, row in tr.sort_values("count", ascending=False).iterrows():
            alive = (t >= row["min"]) & (t <= row["max"]) & (best < 0)
            best[alive] = lab_id
            if alive.any():
                ever_primary.add(int(lab_id))
        primary[m] = best
    return _Attribution(stats, primary, frozenset(ever_primary))


def association_accuracy(
    labels: NDArray, truth: NDArray, time: NDArray, after: float = -np.inf
) -> dict[str, float]:
    """Fraction of associable target plots assigned to their target's main track.

    Each track is attributed to the target that most of its target plots
    come from, unless more of its plots are clutter than come from that
    target: it is then a *false track*, attributed to no target (see
    :func:`track_quality`).  At any time a target's *main* (fused) track is,
    among the tracks attributed to it and alive then (between their first
    and last plot), the one with the most plots; duplicates (e.g. a second
    track built from another radar's biased plots) do not count as correct.
    A target plot is *associable* when its target has a main track at the
    plot's time.  Clutter plots are never associable (they are scored by
    :func:`track_quality`); without clutter every plot is a target plot.

    Parameters
    ----------
    labels : ndarray of int, shape (N,)
        Track label per plot (-1: not associated).
    truth : ndarray, shape (N,)
        True target per plot; clutter as :func:`truth_classes` reads it.
    time : ndarray, shape (N,)
    after : float
        Score only plots later than this (e.g. after convergence).

    Returns
    -------
    dict
        ``accuracy`` (correct / associable), ``purity`` (labelled target
        plots whose track is attributed to their target), ``associable``,
        ``correct``, ``tracks`` (distinct labels), ``duplicates`` (tracks
        attributed to a target that never were its main track),
        ``false_tracks``, ``targets`` (true targets with plots) and
        ``targets_tracked`` (targets that some track is attributed to).  The
        track counts cover the whole run.  A target's main track may change
        over the run (a track lost and a new one started):
        ``tracks - duplicates - false_tracks - targets_tracked`` such successions.
    """
    labels = np.asarray(labels)
    codes, clutter = truth_classes(truth)
    time = np.asarray(time, dtype=float)
    targets = int(np.unique(codes[codes >= 0]).size)
    if not np.any(labels >= 0):
        return {"accuracy": 0.0, "purity": float("nan"), "associable": 0, "correct": 0,
                "tracks": 0, "duplicates": 0, "false_tracks": 0, "targets": targets,
                "targets_tracked": 0}
    att = _attribute(labels, codes, time)
    stats = att.tracks
    score = (time > after) & (att.primary >= 0)
    correct = score & (labels == att.primary)
    on_track = (labels >= 0) & ~clutter
    purity = (float((stats["tru"].reindex(labels[on_track]).to_numpy() == codes[on_track]).mean())
              if on_track.any() else float("nan"))
    n = int(score.sum())
    n_false = int(stats["false"].sum())
    return {
        "accuracy": float(correct.sum() / n) if n else float("nan"),
        "purity": purity,
        "associable": n,
        "correct": int(correct.sum()),
        "tracks": int(stats.shape[0]),
        "duplicates": int(stats.shape[0] - n_false - len(att.ever_primary)),
        "false_tracks": n_false,
        "targets": targets,
        "targets_tracked": int(np.unique(stats["tru"][stats["tru"] >= 0]).size),
    }


@dataclass(frozen=True)
class TrackQuality:
    """Clutter on tracks, false tracks and track breaks, scored after a time.

    Scored are the plots later than ``after`` (:func:`track_quality`); track
    attribution and main tracks are those of :func:`association_accuracy`.

    Attributes
    ----------
    clutter_plots : int
        Scored clutter plots.
    clutter_on_tracks : int
        Of them, those put on a confirmed track (labelled).
    clutter_on_tracks_fraction : float
        ``clutter_on_tracks / clutter_plots`` (NaN without clutter): the
        clutter plots' association error rate.
    false_tracks : int
        Confirmed tracks with a scored plot whose plots are more often
        clutter than their best target's (in particular, tracks of clutter
        only).
    scored_time_s : float
        From ``max(after, first plot)`` to the last plot, seconds.
    false_tracks_per_hour : float
        ``false_tracks / scored_time_s * 3600`` (NaN for a zero time).
    track_breaks : int
        Summed over targets: how often the target's main track changes
        between consecutive scored plots of the target that have one (a gap
        without a main track followed by the same track is no break).
    target_time_s : float
        Summed over targets: the time from the target's first to its last
        scored plot, seconds.
    track_breaks_per_target_hour : float
        ``track_breaks / target_time_s * 3600`` (NaN for a zero time).
    """

    clutter_plots: int
    clutter_on_tracks: int
    clutter_on_tracks_fraction: float
    false_tracks: int
    scored_time_s: float
    false_tracks_per_hour: float
    track_breaks: int
    target_time_s: float
    track_breaks_per_target_hour: float


def _per_hour(count: int, seconds: float) -> float:
    return count * 3600.0 / seconds if seconds > 0 else float("nan")


def track_quality(
    labels: NDArray, truth: NDArray, time: NDArray, after: float = -np.inf
) -> TrackQuality:
    """Clutter on confirmed tracks, false tracks per hour and track breaks per target-hour.

    Parameters
    ----------
    labels : ndarray of int, shape (N,)
        Track label per plot (-1: on no confirmed track).
    truth : ndarray, shape (N,)
        True target per plot; clutter as :func:`truth_classes` reads it.
    time : ndarray, shape (N,)
    after : float
        Score only plots later than this.

    Returns
    -------
    TrackQuality
        Definitions in its attributes.
    """
    labels = np.asarray(labels)
    codes, clutter = truth_classes(truth)
    time = np.asarray(time, dtype=float)
    scored = time > after
    n_clutter = int((clutter & scored).sum())
    on_tracks = int((clutter & scored & (labels >= 0)).sum())
    span = float(time[scored].max() - max(after, time.min())) if scored.any() else 0.0
    n_false, breaks = 0, 0
    if np.any(labels >= 0):
        att = _attribute(labels, codes, time)
        false_ids = att.tracks.index[att.tracks["false"]].to_numpy()
        n_false = int(np.unique(labels[scored & np.isin(labels, false_ids)]).size)
        m = scored & (att.primary >= 0)
        o = np.lexsort((time[m], codes[m]))
        tru, prim = codes[m][o], att.primary[m][o]
        breaks = int(np.sum((tru[1:] == tru[:-1]) & (prim[1:] != prim[:-1])))
    tgt = pd.DataFrame({"tru": codes[scored & ~clutter], "t": time[scored & ~clutter]})
    target_time = float((tgt.groupby("tru").t.max() - tgt.groupby("tru").t.min()).sum())
    return TrackQuality(
        clutter_plots=n_clutter,
        clutter_on_tracks=on_tracks,
        clutter_on_tracks_fraction=on_tracks / n_clutter if n_clutter else float("nan"),
        false_tracks=n_false,
        scored_time_s=span,
        false_tracks_per_hour=_per_hour(n_false, span),
        track_breaks=breaks,
        target_time_s=target_time,
        track_breaks_per_target_hour=_per_hour(breaks, target_time),
    )


def crlb_history(sim: SimulationResult, times: Array, mode: str = "joint") -> pd.DataFrame:
    """``sqrt(CRLB(t))`` of every non-reference component from truth-associated data up to ``t``.

    Returns a DataFrame ``time, sensor`` and every bias component (m, deg, ppm, s;
    NaN where undetermined or not estimated; the clock offset's column is
    ``time_bias``, as in the history).
    """
    truth = relative_truth(sim)
    plots = noise_free_plots(sim)
    labels = truth_labels(sim)
    al = build_alignment(plots, labels, sim.sensors, mode)
    times = np.asarray(times, dtype=float)
    bins = binned_normal_equations(plots, compensate(plots, truth.matrix, sensors=sim.sensors),
                                   al, sim.sensors, times, "gls")
    slots = active_slots(sim.sensors)
    acc = NormalEquations.empty(slots)
    rows = []
    for t, b in zip(times, bins, strict=True):
        acc.H += b.H
        _, cov, det = solve_normal(acc)
        sd = np.full(STRIDE * len(sim.sensors), np.nan)
        sd[slots[det]] = np.sqrt(np.diag(cov)[det])
        for k, s in enumerate(sim.sensors):
            if s.reference:
                continue
            row = {"time": t, "sensor": s.id}
            for c, name in enumerate(BIAS_COMPONENTS):
                row[COLUMN[name]] = (sd[STRIDE * k + c] * bias_scale(c)
                                     if name in s.bias_components else np.nan)
            rows.append(row)
    return pd.DataFrame(rows, columns=["time", "sensor", *COLUMN.values()])


def estimate_errors(
    history: list[RelativeBias], truth: RelativeBias | np.ndarray
) -> pd.DataFrame:
    """Estimate minus truth after every update: ``time, sensor``, every bias component.

    Metres, degrees, ppm and seconds; NaN for the components not estimated (the
    clock offset's column is ``time_bias``, as in the history).

    ``truth`` is one :class:`RelativeBias` (constant biases) or an array of
    truth vectors, one row per history entry (time-varying biases).
    """
    rows = []
    for u, est in enumerate(history):
        tv = truth.vector if isinstance(truth, RelativeBias) else truth[u]
        for k, sid in enumerate(est.sensor_ids):
            if sid == est.reference:
                continue
            e = est.vector[STRIDE * k : STRIDE * (k + 1)] - tv[STRIDE * k : STRIDE * (k + 1)]
            e[1:3] = wrap_angle(e[1:3])
            row = {"time": est.time, "sensor": sid}
            row.update({COLUMN[c]: e[j] * bias_scale(j) for j, c in enumerate(BIAS_COMPONENTS)})
            rows.append(row)
    return pd.DataFrame(rows, columns=["time", "sensor", *COLUMN.values()])


@dataclass(frozen=True)
class Convergence:
    """When one sensor's estimate settles within ``k sqrt(CRLB(t))``.

    Times are seconds after the start of the data; ``None`` where the
    estimate never settles (it is outside the band at the last update).

    Attributes
    ----------
    k : float
        The band, in multiples of ``sqrt(CRLB(t))``.
    time_s : float or None
        The first update time after which every component stays in its band.
    component_time_s : dict of str to float or None
        The same, per component (components the sensor does not measure are absent).
    max_ratio_after : float or None
        The largest ``|error| / sqrt(CRLB(t))`` over the components from
        ``time_s`` on (None when it never settles).
    """

    k: float
    time_s: float | None
    component_time_s: dict[str, float | None]
    max_ratio_after: float | None


def convergence(
    errors: pd.DataFrame, bound: pd.DataFrame, k: float = 2.0, t0: float = 0.0
) -> dict[str, Convergence]:
    """Per sensor: when ``|error| <= k sqrt(CRLB(t))`` holds from then on, per component and all.

    Parameters
    ----------
    errors : pandas.DataFrame
        From :func:`estimate_errors` (estimate minus truth after every update).
    bound : pandas.DataFrame
        From :func:`crlb_history`, matched on the nearest bound time at or
        before each update.
    k : float
        The band in multiples of ``sqrt(CRLB(t))``.
    t0 : float
        The start of the data; times are reported after it.

    Returns
    -------
    dict of str to Convergence
        One entry per sensor in ``errors``.
    """
    out: dict[str, Convergence] = {}
    for sid, e in errors.groupby("sensor"):
        b = bound[bound.sensor == sid].sort_values("time")
        e = e.sort_values("time")
        if b.empty or e.empty:
            out[str(sid)] = Convergence(k, None, {}, None)
            continue
        j = np.clip(np.searchsorted(b.time.to_numpy(), e.time.to_numpy(), side="right") - 1,
                    0, len(b) - 1)
        t = e.time.to_numpy()
        ratios: dict[str, np.ndarray] = {}
        start: dict[str, int | None] = {}
        for c, col in COLUMN.items():  # (keyed by component name; columns as the history's)
            if col not in e.columns or col not in b.columns:
                continue
            ev = e[col].to_numpy()
            bv = b[col].to_numpy()[j]
            if np.all(np.isnan(bv)) and np.all(np.isnan(ev)):
                continue  # a component the sensor does not measure
            r = np.abs(ev) / bv
            ratios[c] = np.where(np.isnan(r), np.inf, r)
            bad = np.flatnonzero(ratios[c] > k)
            start[c] = 0 if bad.size == 0 else (None if bad[-1] == t.size - 1 else bad[-1] + 1)
        comp_t = {c: None if i is None else float(t[i] - t0) for c, i in start.items()}
        if not start or any(i is None for i in start.values()):
            out[str(sid)] = Convergence(k, None, comp_t, None)
            continue
        idx = max(i for i in start.values() if i is not None)
        worst = max(float(r[idx:].max()) for r in ratios.values())
        out[str(sid)] = Convergence(k, float(t[idx] - t0), comp_t, worst)
    return out


@dataclass(frozen=True)
class FusedErrorStats:
    """Fused-plot errors in the common frame: east, north, up components, metres.

    Attributes
    ----------
    mean_m, std_m, rms_m, stderr_m : tuple of float
        Mean, standard deviation, RMS and standard error of the mean (E, N, U).
    n : int
        Number of fused plots with a finite error.
    """

    mean_m: tuple[float, float, float]
    std_m: tuple[float, float, float]
    rms_m: tuple[float, float, float]
    stderr_m: tuple[float, float, float]
    n: int


def fused_error_stats(err: Array) -> FusedErrorStats:
    """Mean, std, RMS and standard error of fused-plot errors ``(F, 3)`` (east, north, up; m).

    Rows with a non-finite error are left out.  The standard error assumes
    independent rows (consecutive fused plots of a track are mildly
    correlated, so it is a little optimistic).
    """
    err = np.asarray(err, dtype=float)
    err = err[np.all(np.isfinite(err), axis=1)]
    n = max(len(err), 1)

    def trio(v: np.ndarray) -> tuple[float, float, float]:
        return (float(v[0]), float(v[1]), float(v[2]))

    with warnings.catch_warnings():  # no finite rows: NaN statistics, not a warning
        warnings.simplefilter("ignore", RuntimeWarning)
        return FusedErrorStats(trio(err.mean(axis=0)), trio(err.std(axis=0)),
                               trio(np.sqrt((err**2).mean(axis=0))),
                               trio(err.std(axis=0) / np.sqrt(n)), int(len(err)))
