"""Fused plots against truth (evaluation only).

The closed loop's fused plots (and the dynamic weighted fusion baseline, the
paper's ref. [30]) scored against the simulator's true positions: nothing
in ``mudeca.bias``, ``association`` or ``tracker`` imports this module
(CONTRACT.md section 4: no fuser may read truth).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.bias.fusion import dynamic_weighted_fusion
from mudeca.bias.loop import LoopResult
from mudeca.scenarios.evaluation.truth import truth_labels
from mudeca.scenarios.simulation.simulate import SimulationResult
from mudeca.tracker.plots import plot_geometry

Array = NDArray[np.float64]


def truth_at(
    times: NDArray[np.floating],
    labels: NDArray[np.integer],
    truth_time: NDArray[np.floating],
    truth_label: NDArray[np.integer],
    truth_xyz: Array,
) -> Array:
    """True target positions at given times, interpolated linearly per label.

    **Evaluation only** (CONTRACT.md section 4): no estimator, associator or
    fuser may call this.

    Parameters
    ----------
    times, labels : ndarray, shape (F,)
        Query times (s) and the target label of each query.
    truth_time, truth_label : ndarray, shape (T,)
        Times and labels of the truth samples (any order).
    truth_xyz : ndarray, shape (T, 3)
        True common-frame positions at those samples.

    Returns
    -------
    ndarray, shape (F, 3)
        Interpolated positions; NaN for a label without truth or a time
        outside that label's truth span.
    """
    times = np.asarray(times, dtype=float)
    labels = np.asarray(labels, dtype=np.int64)
    tt = np.asarray(truth_time, dtype=float)
    tl = np.asarray(truth_label, dtype=np.int64)
    tx = np.asarray(truth_xyz, dtype=float).reshape(-1, 3)
    out = np.full((times.size, 3), np.nan)
    if tt.size == 0 or times.size == 0:
        return out
    o = np.lexsort((tt, tl))
    tt, tl, tx = tt[o], tl[o], tx[o]
    # One sortable key per (label, time): label blocks separated by more than the span.
    t0 = min(float(tt.min()), float(np.nanmin(times)))
    stride = max(float(tt.max()), float(np.nanmax(times))) - t0 + 1.0
    ulab, lab_rank = np.unique(tl, return_inverse=True)
    tk = lab_rank * stride + (tt - t0)
    q_rank = np.searchsorted(ulab, labels)
    known = (q_rank < ulab.size) & (ulab[np.clip(q_rank, 0, ulab.size - 1)] == labels)
    qk = np.clip(q_rank, 0, ulab.size - 1) * stride + (times - t0)
    hi = np.clip(np.searchsorted(tk, qk, side="left"), 0, tk.size - 1)
    lo = np.clip(hi - 1, 0, tk.size - 1)
    exact = tk[hi] == qk
    lo = np.where(exact, hi, lo)
    same = (tl[lo] == labels) & (tl[hi] == labels)
    inside = known & same & (tt[lo] <= times) & (times <= tt[hi])
    span = tt[hi] - tt[lo]
    w = np.where(span > 0, (times - tt[lo]) / np.where(span > 0, span, 1.0), 0.0)
    val = (1.0 - w)[:, None] * tx[lo] + w[:, None] * tx[hi]
    out[inside] = val[inside]
    return out



def _owner(labels: np.ndarray, truth: np.ndarray) -> dict[int, int]:
    """Evaluation only: the true target most of each track's plots come from."""
    df = pd.DataFrame({"lab": labels, "tru": truth})
    df = df[df.lab >= 0]
    return df.groupby("lab").tru.agg(lambda x: x.value_counts().index[0]).to_dict()


def _fused_truth(sim: SimulationResult, fused_time, fused_label, owner) -> np.ndarray:
    tl = truth_labels(sim)
    xyz = sim.plots[["truth_x", "truth_y", "truth_z"]].to_numpy(float)
    lab = np.array([owner.get(int(k), -1) for k in fused_label], dtype=np.int64)
    return truth_at(np.asarray(fused_time), lab, sim.plots["time"].to_numpy(float), tl, xyz)


def reference_errors(sim: SimulationResult) -> tuple[np.ndarray, np.ndarray]:
    """The reference radar's own target-plot errors in the common frame, ``(mask, (n, 3))``.

    Clutter plots (no true position) are left out.
    """
    plots = sim.plot_arrays()
    m = (plots.sensor == sim.sensors.reference_index) & ~sim.clutter
    q = plot_geometry(plots.take(m), sim.sensors).q
    return m, q - sim.plots[["truth_x", "truth_y", "truth_z"]].to_numpy(float)[m]


def fused_errors(sim: SimulationResult, closed: LoopResult):
    """Evaluation: fused-plot errors of μ-DECA and of the dynamic weighted fusion baseline.

    Both fuse the plots of the loop's tracks: μ-DECA its compensated plots
    (weighted fusion), the baseline the raw plots (ref. [30]).  Returns
    ``(fused_mu, err_mu, fused_dw, err_dw, reference_err)``, errors ``(F, 3)`` in metres.
    """
    owner = _owner(closed.labels, truth_labels(sim))
    f_mu = closed.fused
    err_mu = f_mu.x - _fused_truth(sim, f_mu.time, f_mu.label, owner)
    f_dw = dynamic_weighted_fusion(sim.plot_arrays(), closed.labels, sim.sensors)
    err_dw = f_dw.x - _fused_truth(sim, f_dw.time, f_dw.label, owner)
    return f_mu, err_mu, f_dw, err_dw, reference_errors(sim)[1]
