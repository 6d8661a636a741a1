"""What the streaming batch estimator keeps between solves: :class:`FullSolveState`.

:class:`~mudeca.bias.least_squares.BatchLeastSquares` re-solves all its plots
now and then (a full solve) and absorbs the segments completed in between,
each linearised once (eq. 17's normal equations add over disjoint groups).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.solve import NormalEquations, contradicted

IntArray = NDArray[np.int64]
Array = NDArray[np.float64]

__all__ = ["FullSolveState", "add_into"]


@dataclass(slots=True)
class FullSolveState:
    """What :class:`BatchLeastSquares` keeps of its last full re-solve for the increments.

    The normal equations of eq. 17 (``H = sum A^T W A``, ``b = sum A^T W B``
    in absolute form, ``b = H x + g``) over the segments completed at the full
    solve; later segments are linearised once and absorbed into :attr:`acc`.

    Attributes
    ----------
    n : int
        Plots stored at the full solve (the next full solve is due at
        ``growth * n``; moved on when re-linearising would change nothing).
    k_until : int
        Segments with a lower index are in the estimate.
    segment : float
        Segment length, seconds.
    H : ndarray, shape (q, q)
        Normal matrix of the full solve, over :attr:`slots`.
    b : ndarray, shape (q,)
        Its right-hand side in absolute form.
    K : ndarray or None
        The ``ls`` weighting's sandwich term (None for ``gls``).
    n_in : int
        Plots in the estimate (the full solve's and those absorbed since).
    X : ndarray, shape (S, STRIDE)
        The full solve's estimate, its linearisation point (m, rad, rad, ppm, s).
    slots : ndarray of int
        Active bias components (flat indices into ``X``).
    r_max, r_min : float
        Longest and shortest range of the full solve's plots, metres.
    groups : int
        Pair groups in the full solve.
    t : float
        Time of its last group, seconds.
    acc : NormalEquations or None
        The segments absorbed since, summed (absolute form).
    lin : list of ndarray
        The linearisation point of each absorbed batch of segments.
    rejected : int
        Groups of those segments the outlier rejection left out.
    """

    n: int
    k_until: int
    segment: float
    H: Array
    b: Array
    K: Array | None
    n_in: int
    X: Array
    slots: IntArray
    r_max: float
    r_min: float
    groups: int
    t: float
    acc: NormalEquations | None = None
    lin: list[Array] = field(default_factory=list)
    rejected: int = 0

    def contradicted(self) -> bool:
        """Whether the segments absorbed since reject the estimate
        (:func:`~mudeca.bias.solve.contradicted`): it needs a full solve, whatever its data."""
        return contradicted(self.rejected, 0 if self.acc is None else self.acc.n_groups)


def add_into(acc: NormalEquations, ne: NormalEquations) -> None:
    """Add normal equations ``ne`` (absolute form) into ``acc``."""
    acc.H += ne.H
    acc.g += ne.g
    if ne.K is not None:
        acc.K = ne.K.copy() if acc.K is None else acc.K + ne.K
    acc.n_groups += ne.n_groups
    acc.last_time = max(acc.last_time, ne.last_time)
