"""The estimator interface that the closed loop talks to, and the batch LS/GLS estimators.

The μ-DECA loop (the paper's Fig. 1) feeds every estimator the same thing, an
:class:`AssociatedBatch` of raw plots with their track labels, and asks for
the current :class:`~bias.relative.RelativeBias`; it never needs to know
which estimator it holds.  Estimators follow one small protocol::

    est.update(batch)      # take the new associated plots
    est.estimate()         # current relative bias: value, covariance, determined
    est.reset()            # forget everything

Use :func:`make_estimator` to build one by name (``ls``, ``gls``, ``rls``,
``sliding``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from bias.least_squares import solve_relative_bias
from bias.relative import RelativeBias
from tracker.plots import PlotArrays
from tracker.sensors import SensorSet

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


class BatchLeastSquares:
    """Batch (re-solved) least squares over the data so far, or a sliding window.

    Each :meth:`estimate` runs the iterated solve of
    :func:`bias.least_squares.solve_relative_bias` over the stored plots,
    warm-started from the previous estimate.

    Parameters
    ----------
    sensors : SensorSet
        The radars.
    weighting : {"gls", "ls"}
        ``ls`` is the paper's eq. (17); ``gls`` weights by the pair covariance.
    window : float, optional
        Sliding window (s): only groups in the last ``window`` seconds count,
        and older plots are dropped.
    max_iter : int
        Re-linearisations per estimate.
    mode : {"joint", "reference"}
        Joint solve over all overlapping pairs, or each radar against the reference.
    max_gap : float, optional
        Longest interpolation interval (s).
    outlier_probability : float, optional
        Leave out groups with a residual beyond this chi-square quantile
        (robustness to occasional wrong associations in the closed loop).
    """

    def __init__(
        self,
        sensors: SensorSet,
        weighting: str = "gls",
        *,
        window: float | None = None,
        max_iter: int = 10,
        mode: str = "joint",
        max_gap: float | None = None,
        outlier_probability: float | None = None,
    ) -> None:
        self.sensors = sensors
        self.outlier_probability = outlier_probability
        self.weighting = weighting
        self.window = window
        self.max_iter = max_iter
        self.mode = mode
        self.max_gap = max_gap
        self.name = weighting if window is None else "sliding"
        self.reset()

    def reset(self) -> None:
        self._parts: list[PlotArrays] = []
        self._labels: list[IntArray] = []
        self._current = RelativeBias.zero(self.sensors)
        self._dirty = False
        self._t = float("nan")

    def update(self, batch: AssociatedBatch) -> None:
        keep = batch.labels >= 0
        if not np.any(keep):
            return
        self._parts.append(batch.plots.take(keep))
        self._labels.append(batch.labels[keep])
        self._t = batch.time if np.isnan(self._t) else max(self._t, batch.time)
        self._dirty = True
        if self.window is not None and len(self._parts) > 1:
            self._compact(self._t - 2.0 * self.window)

    def _compact(self, t_min: float) -> None:
        plots = concat_plots(self._parts)
        labels = np.concatenate(self._labels)
        m = plots.time >= t_min
        self._parts, self._labels = [plots.take(m)], [labels[m]]

    def estimate(self) -> RelativeBias:
        if not self._dirty:
            return self._current
        plots = concat_plots(self._parts)
        labels = np.concatenate(self._labels)
        self._current = solve_relative_bias(
            plots, labels, self.sensors, self.weighting,
            max_iter=self.max_iter, mode=self.mode, max_gap=self.max_gap,
            initial=self._current.matrix, window=self.window,
            t_end=self._t if self.window is not None else None, warn=False,
            outlier_probability=self.outlier_probability,
        )
        self._dirty = False
        return self._current


def make_estimator(name: str, sensors: SensorSet, **options) -> BiasEstimator:
    """Build an estimator by name.

    Parameters
    ----------
    name : {"ls", "gls", "sliding", "rls"}
        ``ls``: batch least squares (eq. 17); ``gls``: batch generalised least
        squares; ``sliding``: GLS over a sliding window (``window`` s, default
        60); ``rls``: recursive GLS with exponential forgetting
        (``forgetting`` s, default 120).
    sensors : SensorSet
    **options
        Passed to the estimator's constructor.
    """
    from bias.recursive import RecursiveGLS

    if name in ("ls", "gls"):
        return BatchLeastSquares(sensors, name, **options)
    if name == "sliding":
        options.setdefault("window", 60.0)
        return BatchLeastSquares(sensors, "gls", **options)
    if name == "rls":
        options.setdefault("forgetting", 120.0)
        return RecursiveGLS(sensors, **options)
    raise ValueError(f"unknown estimator {name!r}; choose from {ESTIMATORS}")


#: Estimator names accepted by :func:`make_estimator` and the command line.
ESTIMATORS = ("ls", "gls", "sliding", "rls")
