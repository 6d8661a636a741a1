"""The estimator protocol: what the closed loop feeds a bias estimator and asks of it.

The μ-DECA loop (the paper's Fig. 1) feeds every estimator the same thing, an
:class:`AssociatedBatch` of raw plots with their track labels, and asks for
the current :class:`~mudeca.bias.relative.RelativeBias`; it never needs to know
which estimator it holds.  Every estimator follows :class:`BiasEstimator`::

    est.update(batch)      # take the new associated plots
    est.estimate()         # current relative bias: value, covariance, determined
    est.finalize()         # the estimate at the end of the data (may use more work)
    est.reset()            # forget everything

:func:`mudeca.bias.registry.make_estimator` builds one by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.relative import RelativeBias
from mudeca.tracker.plots import PlotArrays

IntArray = NDArray[np.int64]

@dataclass(frozen=True, eq=False)
class AssociatedBatch:
    """Plots that arrived together, with the loop's association.

    Attributes
    ----------
    plots : PlotArrays
        Raw (uncompensated) plots; estimators compensate them themselves with
        their current estimate, so that every pair is linearised consistently.
    labels : ndarray of int, shape (N,)
        Track label per plot; negative for plots not associated with a track.
    time : float
        Time up to which the data are complete (s).
    """

    plots: PlotArrays
    labels: IntArray
    time: float

    @classmethod
    def of(cls, plots: PlotArrays, labels: NDArray) -> AssociatedBatch:
        t = float(plots.time.max()) if len(plots) else float("nan")
        return cls(plots, np.asarray(labels, dtype=np.int64), t)


@runtime_checkable
class BiasEstimator(Protocol):
    """What the closed loop needs from a relative-bias estimator."""

    name: str

    def update(self, batch: AssociatedBatch) -> None:
        """Take a batch of associated plots."""

    def estimate(self) -> RelativeBias:
        """The current relative-bias estimate (all sensors, reference zero)."""

    def finalize(self) -> RelativeBias:
        """The estimate at the end of the data.

        Called once after the last batch; an estimator whose :meth:`estimate`
        takes shortcuts between batches (the batch solvers' incremental
        absorption) does its full work here.  Others return :meth:`estimate`.
        """

    def reset(self) -> None:
        """Forget all data."""


def concat_plots(parts: list[PlotArrays]) -> PlotArrays:
    """Concatenate plot arrays."""
    return PlotArrays(
        np.concatenate([p.time for p in parts]),
        np.concatenate([p.sensor for p in parts]),
        np.concatenate([p.z for p in parts]),
        np.concatenate([p.altitude for p in parts]),
        np.concatenate([p.row for p in parts]),
    )
