"""Scoring a closed-loop run against the simulator's truth (evaluation only).

Nothing in the estimation loop imports this module: it reads ``truth_id`` and
the true positions, which the loop must never see.

- :func:`association_accuracy`: plot-to-fused-track association against truth.
- :func:`crlb_history`: the Cramer-Rao bound ``(sum A^T W A)^-1`` of the
  truth-associated data up to each time.
- :func:`convergence_time`: when the estimate stays within ``k sqrt(CRLB(t))``.
- :func:`fused_bias`: mean error of fused plots.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from mudeca.bias.model import active_slots
from mudeca.bias.relative import RelativeBias
from mudeca.bias.solve import (
    NormalEquations,
    binned_normal_equations,
    build_alignment,
    compensate,
    solve_normal,
)
from mudeca.scenarios.evaluation.truth import noise_free_plots, relative_truth, truth_labels
from mudeca.scenarios.simulation.simulate import SimulationResult
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.sensors import COMPONENTS
from numpy.typing import NDArray

Array = NDArray[np.float64]


def association_accuracy(
    labels: NDArray, truth: NDArray, time: NDArray, after: float = -np.inf
) -> dict[str, float]:
    """Fraction of associable plots assigned to their target's fused track.

    Each track is attributed to the target that most of its plots come from.
    At any time a target's *fused track* is, among the tracks attributed to it
    and alive then (between their first and last plot), the one with the most
    plots; duplicates (e.g. a second track built from another radar's biased
    plots) do not count as correct.  A plot is *associable* when its target
    has a fused track at the plot's time.

    Parameters
    ----------
    labels : ndarray of int, shape (N,)
        Track label per plot (-1: not associated).
    truth : ndarray, shape (N,)
        True target per plot.
    time : ndarray, shape (N,)
    after : float
        Score only plots later than this (e.g. after convergence).

    Returns
    -------
    dict
        ``accuracy`` (correct / associable), ``purity`` (labelled plots whose
        track is attributed to their target), ``associable``, ``correct``,
        ``tracks``, ``duplicates`` (tracks that never were a fused track).
    """
    labels = np.asarray(labels)
    truth = pd.factorize(np.asarray(truth))[0]
    time = np.asarray(time, dtype=float)
    df = pd.DataFrame({"lab": labels, "tru": truth, "t": time})
    lab = df[df.lab >= 0]
    if lab.empty:
        return {"accuracy": 0.0, "purity": float("nan"), "associable": 0, "correct": 0,
                "tracks": 0, "duplicates": 0}
    owner = lab.groupby("lab").tru.agg(lambda x: x.value_counts().index[0])
    stats = lab.groupby("lab").t.agg(["min", "max", "count"])
    stats["tru"] = owner
    primary = np.full(len(df), -1, dtype=np.int64)
    ever_primary: set[int] = set()
    for tru, tr in stats.groupby("tru"):
        m = df.tru.to_numpy() == tru
        t = time[m]
        best = np.full(t.size, -1, dtype=np.int64)
        best_n = np.zeros(t.size)
        for lab_id, row in tr.sort_values("count", ascending=False).iterrows():
            alive = (t >= row["min"]) & (t <= row["max"]) & (best < 0)
            best[alive] = lab_id
            best_n[alive] = row["count"]
            if alive.any():
                ever_primary.add(int(lab_id))
        primary[m] = best
    score = (time > after) & (primary >= 0)
    correct = score & (labels == primary)
    purity = float((owner[lab.lab].to_numpy() == lab.tru.to_numpy()).mean())
    n = int(score.sum())
    return {
        "accuracy": float(correct.sum() / n) if n else float("nan"),
        "purity": purity,
        "associable": n,
        "correct": int(correct.sum()),
        "tracks": int(stats.shape[0]),
        "duplicates": int(stats.shape[0] - len(ever_primary)),
    }


def crlb_history(sim: SimulationResult, times: Array, mode: str = "joint") -> pd.DataFrame:
    """``sqrt(CRLB(t))`` of every non-reference component from truth-associated data up to ``t``.

    Returns a DataFrame ``time, sensor, range, azimuth, elevation`` (m, deg; NaN
    where undetermined).
    """
    truth = relative_truth(sim)
    plots = noise_free_plots(sim)
    labels = truth_labels(sim)
    al = build_alignment(plots, labels, sim.sensors, mode)
    times = np.asarray(times, dtype=float)
    bins = binned_normal_equations(plots, compensate(plots, truth.matrix), al, sim.sensors,
                                   times, "gls")
    slots = active_slots(sim.sensors)
    acc = NormalEquations.empty(slots)
    rows = []
    for t, b in zip(times, bins, strict=True):
        acc.H += b.H
        _, cov, det = solve_normal(acc)
        sd = np.full(3 * len(sim.sensors), np.nan)
        sd[slots[det]] = np.sqrt(np.diag(cov)[det])
        for k, s in enumerate(sim.sensors):
            if s.reference:
                continue
            v = sd[3 * k : 3 * k + 3] * np.array([1.0, 180 / np.pi, 180 / np.pi])
            rows.append({"time": t, "sensor": s.id, "range": v[0], "azimuth": v[1],
                         "elevation": v[2] if s.is_3d else np.nan})
    return pd.DataFrame(rows, columns=["time", "sensor", *COMPONENTS])


def estimate_errors(
    history: list[RelativeBias], truth: RelativeBias | np.ndarray
) -> pd.DataFrame:
    """Estimate minus truth after every update: ``time, sensor, range, azimuth, elevation``.

    ``truth`` is one :class:`RelativeBias` (constant biases) or an array of
    truth vectors, one row per history entry (time-varying biases).
    """
    rows = []
    for u, est in enumerate(history):
        tv = truth.vector if isinstance(truth, RelativeBias) else truth[u]
        for k, sid in enumerate(est.sensor_ids):
            if sid == est.reference:
                continue
            e = est.vector[3 * k : 3 * k + 3] - tv[3 * k : 3 * k + 3]
            e[1:] = wrap_angle(e[1:])
            e = e * np.array([1.0, 180 / np.pi, 180 / np.pi])
            rows.append({"time": est.time, "sensor": sid, "range": e[0], "azimuth": e[1],
                         "elevation": e[2]})
    return pd.DataFrame(rows, columns=["time", "sensor", *COMPONENTS])


def convergence_time(
    errors: pd.DataFrame, bound: pd.DataFrame, k: float = 2.0, t0: float = 0.0
) -> dict:
    """Per sensor: the first update time after which ``|error| <= k sqrt(CRLB(t))`` always holds.

    ``errors`` from :func:`estimate_errors`, ``bound`` from :func:`crlb_history`
    (matched on the nearest bound time at or before each update).  Returns
    ``{sensor: seconds after t0 (the start of the data), or None if never}``,
    plus the largest ``|error| / sqrt(CRLB)`` after convergence per sensor
    under key ``"<sensor>:max_ratio_after"``.
    """
    out: dict[str, float | None] = {}
    for sid, e in errors.groupby("sensor"):
        b = bound[bound.sensor == sid].sort_values("time")
        e = e.sort_values("time")
        if b.empty or e.empty:
            out[sid] = None
            continue
        j = np.clip(np.searchsorted(b.time.to_numpy(), e.time.to_numpy(), side="right") - 1,
                    0, len(b) - 1)
        ok = np.ones(len(e), dtype=bool)
        ratio = np.zeros(len(e))
        for c in COMPONENTS:
            ev = e[c].to_numpy()
            bv = b[c].to_numpy()[j]
            if np.all(np.isnan(bv)) and np.all(np.isnan(ev)):
                continue
            r = np.abs(ev) / bv
            r = np.where(np.isnan(r), np.inf, r)
            ratio = np.maximum(ratio, r)
            ok &= r <= k
        bad = np.flatnonzero(~ok)
        t = e.time.to_numpy()
        if bad.size == 0:
            idx = 0
        elif bad[-1] == len(e) - 1:
            out[sid] = None
            out[f"{sid}:max_ratio_after"] = None
            continue
        else:
            idx = bad[-1] + 1
        out[sid] = float(t[idx] - t0)
        out[f"{sid}:max_ratio_after"] = float(ratio[idx:].max())
    return out


def fused_bias(err: Array) -> dict[str, list[float]]:
    """Mean, std, RMS and standard error of fused-plot errors ``(F, 3)`` (east, north, up; m).

    The standard error assumes independent rows (consecutive fused plots of a
    track are mildly correlated, so it is a little optimistic).
    """
    err = np.asarray(err, dtype=float)
    err = err[np.all(np.isfinite(err), axis=1)]
    n = max(len(err), 1)
    return {"mean": err.mean(axis=0).tolist(), "std": err.std(axis=0).tolist(),
            "rms": np.sqrt((err**2).mean(axis=0)).tolist(),
            "stderr": (err.std(axis=0) / np.sqrt(n)).tolist(), "n": int(len(err))}
