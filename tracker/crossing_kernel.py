"""A compiled (numba) kernel of a rotating radar's missed opportunities: :func:`missed_crossings`.

The closed loop books, per sector of a rotating radar, which tracks its beam
crossed since their last opportunity and that no plot of the radar updated
near that crossing (:meth:`MuDecaLoop._missed <mudeca.bias.loop.MuDecaLoop._missed>`,
whose numpy form is the reference): a handful of whole-table array operations
per sector, here one pass over the tracks.  The arithmetic is the reference's
(:meth:`BeamSweep.last_crossing <mudeca.tracker.beams.BeamSweep.last_crossing>`)
operation for operation; ``tests/test_crossing_kernel.py`` checks the two
against each other.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.beams import TWO_PI, BeamSweep
from mudeca.tracker.compiled import jit
from mudeca.tracker.tracks import TrackTable

IntArray = NDArray[np.intp]

__all__ = ["missed_crossings"]


def _missed(seen_as, last_checked, last_seen, seen_by, unassigned, s, t0, psi, period,
            before, revolution, max_range):  # pragma: no cover - compiled
    n = seen_as.shape[0]
    free = np.zeros(n, dtype=np.bool_)
    for r in unassigned:
        free[r] = True
    out = np.empty(n, dtype=np.intp)
    k = 0
    for i in range(n):
        frac = (seen_as[i, 1] + psi) / TWO_PI
        crossed = t0 + period * (frac + np.floor((before - t0) / period - frac))
        if not (crossed > last_checked[i, s] + 0.5 * revolution
                and (seen_by[i] >> s) & 1 == 1 and seen_as[i, 0] <= max_range):
            continue
        last_checked[i, s] = crossed
        if last_seen[i, s] < crossed - 0.5 * revolution and free[i]:
            out[k] = i
            k += 1
    return out[:k]


_missed = jit(_missed)


def missed_crossings(tracks: TrackTable, sweep: BeamSweep, s: int, seen_as: NDArray,
                     before: float, revolution: float, max_range: float,
                     unassigned: IntArray) -> IntArray:
    """The tracks a rotating radar's beam crossed since their last opportunity and
    missed; the crossings booked.

    Per track: its latest crossing ``c`` by sensor ``s``'s beam at or before
    ``before`` (:meth:`BeamSweep.last_crossing
    <mudeca.tracker.beams.BeamSweep.last_crossing>` of its predicted azimuth) is
    due when it is more than half a ``revolution`` after the last booked one
    (``tracks.last_checked``), the sensor has updated the track before and its
    predicted range is at most ``max_range``; a due crossing is booked
    (``last_checked = c``) and is a miss when the sensor's last plot of the
    track is more than half a revolution before it and the track is unassigned.

    Parameters
    ----------
    tracks : TrackTable
        ``last_checked`` is updated in place.
    sweep : BeamSweep
        Knows that sensor ``s`` rotates.
    s : int
    seen_as : ndarray, shape (T, >= 2)
        Predicted range and azimuth of every track (m, rad).
    before : float
        Latest crossing time, s.
    revolution : float
        The loop's revolution period of the sensor, s.
    max_range : float
        The sensor's coverage, m.
    unassigned : ndarray of int
        The scan's unassigned track rows.

    Returns
    -------
    ndarray of int
        The missed rows, ascending.
    """
    t0, psi = sweep.beam_phase(s)
    return _missed(np.ascontiguousarray(seen_as, dtype=float), tracks.last_checked,
                   tracks.last_seen, tracks.seen_by, np.asarray(unassigned, dtype=np.intp),
                   int(s), t0, psi, float(sweep.periods[s]), float(before), float(revolution),
                   float(max_range))
