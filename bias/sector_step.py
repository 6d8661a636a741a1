"""A rotating radar's sector through the closed loop in one compiled call: :func:`sector_step`.

:meth:`~mudeca.bias.loop.MuDecaLoop._scan` runs a sector as five compiled kernels
with Python between them: the gate (:func:`~mudeca.tracker.sector_kernel.sector_gate`),
the confirmed-first assignment when it is one-to-one
(:func:`~mudeca.association.pairs_kernel.one_to_one_confirmed_first`), the missed
beam crossings (:func:`~mudeca.tracker.crossing_kernel.missed_crossings`), each
assigned track's prediction to its plot's time and update
(:func:`~mudeca.tracker.sector_kernel.predict_update`) and the hits' and misses'
bookkeeping (:func:`~mudeca.tracker.book_kernel.record_scan`).  A sector of a
radar at 50 targets is some twenty plots, and the calls, their argument checks
and the arrays handed between them cost as much as the kernels' work.  Here the
same kernels run one after the other inside one compiled function, in the same
order on the same arrays: the results are the five calls', to the bit
(``tests/test_sector_step.py``).  When tracks compete for plots (the assignment
is not one-to-one) the step stops after the gate, the associator assigns
(:func:`~mudeca.association.assign.assign_pairs_confirmed_first`: scipy's solver)
and a second compiled call does the rest.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from mudeca.association.assign import Associator, assign_pairs_confirmed_first
from mudeca.association.pairs_kernel import _stages
from mudeca.bias.scan_step import booking_arrays, labels_and_free
from mudeca.tracker.beams import TWO_PI, BeamSweep
from mudeca.tracker.book_kernel import _record
from mudeca.tracker.compiled import jit
from mudeca.tracker.crossing_kernel import _missed
from mudeca.tracker.sector_kernel import _gate, _predict_update
from mudeca.tracker.sensors import Sensor
from mudeca.tracker.tracks import TrackTable

IntArray = NDArray[np.intp]

__all__ = ["SectorArgs", "sector_step"]


def _tail(tr, pc, ft, rows, cols, nis, seen_as, x, P, t_state, pos, rot, ptime, z, noise,
          accel, last_checked, last_seen, seen_by, s, t0, psi, period, before, revolution,
          max_range, hits, misses, history, opportunities, last_update, status, confirm_m,
          speed_gated, max_speed2, ever, track_id, mask, excl, fp):  # pragma: no cover
    missed = _missed(seen_as, last_checked, last_seen, seen_by, ft, s, t0, psi, period, before,
                     revolution, max_range)
    t_max = -math.inf
    if tr.size:
        times = np.empty(tr.size)
        zz = np.empty((tr.size, z.shape[1]))
        for k in range(tr.size):
            times[k] = ptime[pc[k]]
            t_max = max(t_max, times[k])
            for c in range(z.shape[1]):
                zz[k, c] = z[pc[k], c]
        _predict_update(x, P, t_state, tr, times, zz, pos, rot, noise, accel)
    _record(tr, missed, s, hits, misses, history, opportunities, last_update, t_state, seen_by,
            last_seen, status, confirm_m, speed_gated, x, max_speed2, ever, track_id, mask)
    labels, free = labels_and_free(tr, pc, track_id, cols, nis, excl, fp, ptime.size)
    return labels, free, t_max


_tail = jit(_tail)


def _step(x, P, t_state, pos, rot, period, t0, psi, ptime, paz, z, noise, t_hi, gamma_init,
          accel, margin, gamma, last_checked, last_seen, seen_by, s, before, revolution,
          max_range, hits, misses, history, opportunities, last_update, status, confirm_m,
          speed_gated, max_speed2, ever, track_id, mask, excl):  # pragma: no cover
    rows, cols, nis, seen_as = _gate(x, P, t_state, pos, rot, period, t0, psi, ptime, paz, z,
                                     noise, t_hi, gamma_init, accel, margin)
    confirmed = np.empty(status.size, dtype=np.bool_)
    for r in range(status.size):
        confirmed[r] = status[r] == 1
    ok, tr, pc, ft, fp = _stages(rows, cols, nis, confirmed, gamma, x.shape[0], ptime.size)
    if not ok:  # tracks compete for plots: the caller assigns, then _tail
        return False, rows, cols, nis, seen_as, np.zeros(0, dtype=np.int64), fp, -math.inf
    labels, free, t_max = _tail(tr, pc, ft, rows, cols, nis, seen_as, x, P, t_state, pos, rot,
                                ptime, z, noise, accel, last_checked, last_seen, seen_by, s, t0,
                                psi, period, before, revolution, max_range, hits, misses,
                                history, opportunities, last_update, status, confirm_m,
                                speed_gated, max_speed2, ever, track_id, mask, excl, fp)
    return True, rows, cols, nis, seen_as, labels, free, t_max


_step = jit(_step)


class SectorArgs:
    """One sector's constants for :func:`sector_step`.

    Parameters
    ----------
    sweep : BeamSweep
        Knows sensor ``s`` rotates (its beam phase and period).
    s : int
    sensor : Sensor
    noise : ndarray, shape (m, m)
        The plots' noise covariance (the loop's ``R + P_X``).
    t_hi : float
        The sector's last plot time, s.
    gamma, gamma_init, excl : float
        The gate, the widest gate used (pairs beyond are left out) and the
        initiation's exclusion gate.
    accel : float
        Square root of the acceleration spectral density, m/s^1.5.
    margin : float
        ``LoopConfig.sweep_margin``, rad.
    revolution : float
        The loop's revolution period of the sensor, s.
    max_range : float
        The sensor's coverage, m.
    """

    def __init__(self, sweep: BeamSweep, s: int, sensor: Sensor, noise: NDArray, t_hi: float,
                 gamma: float, gamma_init: float, excl: float, accel: float, margin: float,
                 revolution: float, max_range: float) -> None:
        t0, psi = sweep.beam_phase(s)
        self.gate = (np.asarray(sensor.position, dtype=float),
                     np.ascontiguousarray(sensor.rotation, dtype=float),
                     float(sweep.periods[s]), t0, psi)
        self.noise = np.ascontiguousarray(noise, dtype=float)
        self.s, self.t_hi, self.gamma, self.gamma_init = int(s), float(t_hi), gamma, gamma_init
        self.excl, self.accel, self.margin = float(excl), float(accel), float(margin)
        self.revolution, self.max_range = float(revolution), float(max_range)
        self.before = self.t_hi - self.revolution * self.margin / TWO_PI


def sector_step(tt: TrackTable, a: SectorArgs, time: NDArray, azimuth: NDArray, z: NDArray,
                associator: Associator) -> tuple[NDArray[np.int64], IntArray]:
    """Gate, assign, book the missed crossings, update and book one sector.

    Parameters
    ----------
    tt : TrackTable
        Updated in place.
    a : SectorArgs
    time, azimuth : ndarray, shape (P,)
        The plots' times (s) and raw azimuths (rad; the beam's position).
    z : ndarray, shape (P, m)
        The compensated plots.
    associator : Associator
        One that takes every pair of a one-to-one set
        (:func:`~mudeca.association.assign.takes_every_pair`); it assigns the sectors
        where tracks compete for plots
        (:func:`~mudeca.association.assign.assign_pairs_confirmed_first`), between
        the two compiled calls.

    Returns
    -------
    labels : ndarray of int, shape (P,)
        The track id per plot (-1: none).
    free : ndarray of int
        The unassigned plots outside every track's exclusion gate, ascending (they
        may start tracks).
    """
    pos, rot, period, t0, psi = a.gate
    z = np.ascontiguousarray(z, dtype=float)
    ok, rows, cols, nis, seen_as, labels, free, t_max = _step(
        tt.x, tt.P, tt.t, pos, rot, period, t0, psi, time, azimuth, z, a.noise, a.t_hi,
        a.gamma_init, a.accel, a.margin, a.gamma, tt.last_checked, tt.last_seen, tt.seen_by,
        a.s, a.before, a.revolution, a.max_range, *booking_arrays(tt), a.excl)
    if not ok:  # tracks compete for plots
        r_a, p_a, free_t, free_p = assign_pairs_confirmed_first(
            associator, rows, cols, nis, (len(tt), time.size), a.gamma, tt.confirmed)
        labels, free, t_max = _tail(
            np.asarray(r_a, dtype=np.intp), np.asarray(p_a, dtype=np.intp),
            np.asarray(free_t, dtype=np.intp), rows, cols, nis, seen_as, tt.x, tt.P, tt.t,
            pos, rot, time, z, a.noise, a.accel, tt.last_checked, tt.last_seen, tt.seen_by,
            a.s, t0, psi, period, a.before, a.revolution, a.max_range, *booking_arrays(tt), a.excl,
            np.asarray(free_p, dtype=np.intp))
    if t_max > -math.inf:
        tt.time = max(tt.time, t_max)
    return labels, free
