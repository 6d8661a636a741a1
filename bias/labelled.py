"""Relative-bias estimation from plots that are already associated (labelled).

When each plot carries the identity of its target (a Mode S address, an
external tracker's track number, ``mudeca estimate --associate-by``), no
association is needed: the plots are fed to an estimator in time order, one
batch per update interval, and the estimate after every batch is the
history.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.protocol import AssociatedBatch, batch_cuts
from mudeca.bias.registry import make_estimator
from mudeca.bias.relative import RelativeBias
from mudeca.bias.solve import build_alignment
from mudeca.bias.velocity import with_label_velocity
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import SensorSet

#: The keyword options each estimator takes here (others given are ignored).
ESTIMATOR_OPTIONS: dict[str, tuple[str, ...]] = {
    "ls": ("mode", "max_gap", "scheme"),
    "gls": ("mode", "max_gap", "scheme"),
    "sliding": ("mode", "max_gap", "scheme", "window"),
    "rls": ("max_gap", "scheme", "forgetting"),
    "ekf": ("bias_noise",),
}


def default_update_interval(duration: float) -> float:
    """The batch length used when none is given: ``duration / 200``, at least 1 s."""
    return max(1.0, duration / 200.0)


@dataclass
class LabelledEstimate:
    """What :func:`estimate_labelled` produced.

    Attributes
    ----------
    estimate : RelativeBias
        The estimate from all the data (the estimator's ``finalize``).
    history : list of RelativeBias
        The estimate after every batch that determined at least one component.
    plots_used : int
        Plots in a time-aligned group of the solve (``mode``, ``max_gap``),
        the count ``result.json`` reports.
    """

    estimate: RelativeBias
    history: list[RelativeBias]
    plots_used: int


def estimate_labelled(
    plots: PlotArrays,
    labels: NDArray[np.int64],
    sensors: SensorSet,
    estimator: str,
    update_interval: float | None = None,
    **options: Any,
) -> LabelledEstimate:
    """Estimate relative biases from associated plots, batch by batch in time order.

    Parameters
    ----------
    plots : PlotArrays
        The plots (computation units: metres, radians).
    labels : ndarray of int, shape (N,)
        Target of each plot: plots of one target share a label; -1 for a plot
        of no target.
    sensors : SensorSet
    estimator : str
        An estimator name of :data:`mudeca.bias.registry.ESTIMATORS`.
    update_interval : float, optional
        Seconds of data per batch; default :func:`default_update_interval`
        of the data's duration.
    **options
        Estimator options (``mode``, ``max_gap``, ``scheme``, ``window``,
        ``forgetting``, ``bias_noise``); those the estimator does not take
        (see :data:`ESTIMATOR_OPTIONS`) and those that are ``None`` are ignored.

    Returns
    -------
    LabelledEstimate
        The final estimate, its history and the number of plots used.
    """
    allowed = ESTIMATOR_OPTIONS[estimator]
    est = make_estimator(estimator, sensors,
                         **{k: v for k, v in options.items() if k in allowed and v is not None})
    # the clock model's velocities, from all the labelled plots at once (the fit is
    # centred on each plot, which a batch-by-batch fit could not be at a batch's end)
    plots = with_label_velocity(plots, labels, sensors)
    order = np.argsort(plots.time, kind="stable")
    t = plots.time[order]
    t0, t1 = float(t[0]), float(t[-1])
    dt = update_interval or default_update_interval(t1 - t0)
    history: list[RelativeBias] = []
    start = 0
    for cut in batch_cuts(t, dt):
        idx = order[start:cut]
        est.update(AssociatedBatch.of(plots.take(idx), labels[idx]))
        cur = est.estimate()
        if cur.determined.any():
            history.append(cur)
        start = cut
    if start < len(order):
        idx = order[start:]
        est.update(AssociatedBatch.of(plots.take(idx), labels[idx]))
    final = est.finalize()
    used = build_alignment(plots, labels, sensors, options.get("mode") or "joint",
                           options.get("max_gap")).used_plots()
    return LabelledEstimate(final, history, int(used.size))
