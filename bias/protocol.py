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
:func:`batch_cuts` cuts a time-sorted table into the batches fed to the loop or an
estimator (``--update-interval``, ``run_loop(batch_seconds=...)``).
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
    """Concatenate plot arrays.

    An optional column (velocity, the ADS-B columns) is kept when any part has it,
    NaN (address -1) in the parts without it.
    """
    if all(p.velocity is None and p.lat is None and p.lon is None and p.alt is None
           and p.nacp is None and p.address is None for p in parts):
        return PlotArrays(  # (no optional column: the common case, checked once)
            np.concatenate([p.time for p in parts]),
            np.concatenate([p.sensor for p in parts]),
            np.concatenate([p.z for p in parts]),
            np.concatenate([p.altitude for p in parts]),
            np.concatenate([p.row for p in parts]))

    def opt(name: str, width: int | None, fill: float | int):
        if all(getattr(p, name) is None for p in parts):
            return None
        cols = []
        for p in parts:
            a = getattr(p, name)
            if a is None:
                a = np.full((len(p), width) if width else len(p), fill)
            cols.append(a)
        return np.concatenate(cols)

    return PlotArrays(
        np.concatenate([p.time for p in parts]),
        np.concatenate([p.sensor for p in parts]),
        np.concatenate([p.z for p in parts]),
        np.concatenate([p.altitude for p in parts]),
        np.concatenate([p.row for p in parts]),
        velocity=opt("velocity", 3, np.nan),
        lat=opt("lat", None, np.nan), lon=opt("lon", None, np.nan),
        alt=opt("alt", None, np.nan), nacp=opt("nacp", None, np.nan),
        address=opt("address", None, -1),
    )


#: Up to this many batch edges are laid out in full; beyond, only those at the data.
_MAX_EDGES = 1_000_000


def batch_cuts(t: NDArray[np.float64], dt: float) -> NDArray[np.int64]:
    """Where the sorted times ``t`` are cut into batches of ``dt`` seconds.

    The batch edges are ``t[0] + dt, t[0] + 2 dt, ...`` up to ``t[-1] + dt``
    (as ``np.arange`` lays them out); a batch holds the times ``<=`` its
    edge and ``>`` the previous one.  Only non-empty batches are returned,
    and beyond ``_MAX_EDGES`` edges only those next to the data are computed,
    so that the work does not grow with the span of the times: a recording
    of a day cut into 1 ms batches costs no more than its plots.

    Parameters
    ----------
    t : ndarray of float, shape (N,)
        Sorted times (s), N >= 1.
    dt : float
        Batch length (s), > 0.

    Returns
    -------
    ndarray of int
        Increasing end positions (exclusive) of the non-empty batches; the
        plots after the last one (beyond the last edge) are the remainder.

    Raises
    ------
    ValueError
        ``dt`` is not a positive number or is below the resolution of the
        times (``t[0] + dt == t[0]``).
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"the update interval must be a positive number (got {dt!r})")
    t0, t1 = float(t[0]), float(t[-1])
    start = t0 + dt
    if not start > t0:
        raise ValueError(f"the update interval {dt:g} s is below the resolution of the "
                         f"times (about {np.spacing(abs(t0)):.3g} s at {t0:.6g} s)")
    n_edges = int(np.ceil(((t1 + dt) - start) / dt))
    if n_edges <= _MAX_EDGES:
        cuts = np.searchsorted(t, np.arange(start, t1 + dt, dt), side="right")
    else:  # the same edges as arange lays them out, only those next to the data
        step = (start + dt) - start  # arange: e0 = start, e1 = start + dt, ek = start + k step
        k = np.ceil((t - start) / step).astype(np.int64)
        k = np.unique(np.clip(np.concatenate((k - 1, k, k + 1)), 0, n_edges - 1))
        edges = np.where(k == 0, start, np.where(k == 1, start + dt, start + k * step))
        cuts = np.searchsorted(t, edges, side="right")
    cuts = cuts[cuts > 0]
    keep = np.concatenate(([True], np.diff(cuts) > 0)) if cuts.size else cuts.astype(bool)
    return cuts[keep].astype(np.int64)
