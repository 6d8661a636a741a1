"""Which radars share enough tracks with another radar for their bias estimate to be trusted.

The closed loop (:class:`~mudeca.bias.loop.MuDecaLoop`) applies a radar's
estimated bias to its compensation only once the estimate rests on several
targets.  An estimate from one or two tracks is a few groups of plots; one
clutter plot or one wrong association in them moves it by kilometres while its
covariance, which assumes the association right, says tens of metres.  Applied,
such an estimate narrows that radar's gates around a wrong registration: its
plots then miss the other radars' tracks, so no new pair ever corrects it
(a network of four rotating radars, one seed of 100: one radar's first
estimate rested on a single track holding a clutter plot, 1.4 km off, and two
radars ended undetermined).  Until then the radar keeps its prior's wide gates
and its plots keep joining the others' tracks.

:class:`SharedTracks` counts, per radar, the confirmed tracks that hold its
plots and another radar's among the plots handed to the estimator.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["SharedTracks"]


class SharedTracks:
    """Per radar, the confirmed tracks it shares with at least one other radar.

    Parameters
    ----------
    n_sensors : int
    enough : int
        The count from which a radar is :meth:`ready`; counting stops for a
        radar once it is reached (and for all, with the memory, once all are).
    """

    def __init__(self, n_sensors: int, enough: int) -> None:
        self.enough = int(enough)
        self.count = np.zeros(n_sensors, dtype=np.int64)
        self._labels = np.zeros(0, dtype=np.int64)  # sorted track labels seen
        self._seen = np.zeros((0, n_sensors), dtype=bool)  # which radars each holds
        self._done = self.enough <= 0

    def ready(self, k: int) -> bool:
        """Whether radar ``k`` shares at least ``enough`` tracks."""
        return self._done or bool(self.count[k] >= self.enough)

    def add(self, sensor: NDArray[np.integer], labels: NDArray[np.integer]) -> None:
        """Count the plots of ``sensor`` (indices) with confirmed track ``labels`` (-1: none)."""
        if self._done:
            return
        g = np.asarray(labels) >= 0
        if not g.any():
            return
        lab, inv = np.unique(np.asarray(labels)[g], return_inverse=True)
        seen = np.zeros((lab.size, self.count.size), dtype=bool)
        seen[inv, np.asarray(sensor)[g]] = True
        pos = np.searchsorted(self._labels, lab)
        old = pos < self._labels.size
        old[old] = self._labels[pos[old]] == lab[old]
        self._seen[pos[old]] |= seen[old]
        if not old.all():
            allab = np.concatenate([self._labels, lab[~old]])
            alls = np.concatenate([self._seen, seen[~old]])
            order = np.argsort(allab, kind="stable")
            self._labels, self._seen = allab[order], alls[order]
        shared = self._seen[self._seen.sum(axis=1) >= 2]
        self.count = shared.sum(axis=0)
        if np.all(self.count >= self.enough):
            self._done = True
            self._labels = self._labels[:0]
            self._seen = self._seen[:0]
