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
plots and another radar's among the plots handed to the estimator, and its plots
on them.  A radar is ready with enough of either: several tracks, or one track
long enough for its groups to screen a wrong plot (a single aircraft, a
calibration flight, must still be registered).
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
        The count of shared tracks from which a radar is :meth:`ready`.
    enough_plots : int
        ... or of its plots on shared tracks.  Counting stops once every radar
        is ready (and the memory goes).
    """

    def __init__(self, n_sensors: int, enough: int, enough_plots: int = 30) -> None:
        self.enough = int(enough)
        self.enough_plots = int(enough_plots)
        self.count = np.zeros(n_sensors, dtype=np.int64)
        self.plots = np.zeros(n_sensors, dtype=np.int64)
        self._labels = np.zeros(0, dtype=np.int64)  # sorted track labels seen
        self._seen = np.zeros((0, n_sensors), dtype=np.int64)  # plots of each radar on each
        self._done = self.enough <= 0

    def ready(self, k: int) -> bool:
        """Whether radar ``k`` shares ``enough`` tracks or ``enough_plots`` plots on them."""
        return self._done or bool(self.count[k] >= self.enough
                                  or self.plots[k] >= self.enough_plots)

    def add(self, sensor: NDArray[np.integer], labels: NDArray[np.integer]) -> None:
        """Count the plots of ``sensor`` (indices) with confirmed track ``labels`` (-1: none)."""
        if self._done:
            return
        g = np.asarray(labels) >= 0
        if not g.any():
            return
        lab, inv = np.unique(np.asarray(labels)[g], return_inverse=True)
        seen = np.zeros((lab.size, self.count.size), dtype=np.int64)
        np.add.at(seen, (inv, np.asarray(sensor)[g]), 1)
        pos = np.searchsorted(self._labels, lab)
        old = pos < self._labels.size
        old[old] = self._labels[pos[old]] == lab[old]
        self._seen[pos[old]] += seen[old]
        if not old.all():
            allab = np.concatenate([self._labels, lab[~old]])
            alls = np.concatenate([self._seen, seen[~old]])
            order = np.argsort(allab, kind="stable")
            self._labels, self._seen = allab[order], alls[order]
        shared = self._seen[(self._seen > 0).sum(axis=1) >= 2]
        self.count = (shared > 0).sum(axis=0)
        self.plots = shared.sum(axis=0)
        if all(self.ready(k) for k in range(self.count.size)):
            self._done = True
            self._labels = self._labels[:0]
            self._seen = self._seen[:0]
