"""A synchronous scan through the closed loop in one compiled call: :func:`scan_step`.

:meth:`~mudeca.bias.loop.MuDecaLoop._scan`'s compiled path of a scan (every plot of
one radar at one time) is the gate (:func:`~mudeca.tracker.scan_kernel.scan_gate`:
every track predicted to the scan, its measurement prediction and the pairs'
NIS), the assignment of the gated pairs
(:func:`~mudeca.association.assign.assign_pairs`), the missed opportunities, the
update (:func:`~mudeca.tracker.scan_kernel.scan_update`) and the bookkeeping
(:func:`~mudeca.tracker.book_kernel.record_scan`), with Python between them.
A scan of 50 targets is some fifty plots, and the calls and the arrays handed
between them cost about as much as the kernels' work.  Here the same kernels
run one after the other inside one compiled function, in the same order on the
same arrays, and the assignment is taken as it stands when no two gated pairs
share a track or a plot (what GNN and NN then return): the results are the
separate calls', to the bit (``tests/test_scan_step.py``).  When tracks compete
for plots the step stops after the gate, the associator assigns and a second
compiled call does the rest.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mudeca.association.assign import Associator, assign_pairs
from mudeca.association.pairs_kernel import pairs_and_rest
from mudeca.tracker.book_kernel import _record
from mudeca.tracker.compiled import jit
from mudeca.tracker.scan_kernel import _scan_gate, _scan_update
from mudeca.tracker.sensors import Sensor
from mudeca.tracker.tracks import TrackTable

IntArray = NDArray[np.intp]

__all__ = ["booking_arrays", "labels_and_free", "scan_step"]


def _tail(tr, pc, ft, fp, rows, cols, nis, x, P, t_state, z, zhat, Hp, S, Si, s, undecided,
          last_seen, seen_by, hits, misses, history, opportunities, last_update, status,
          confirm_m, speed_gated, max_speed2, ever, track_id, mask, excl):  # pragma: no cover
    # a miss counts for the unassigned tracks the sensor has updated before (none while
    # the loop cannot tell yet whether the sensor rotates)
    n_miss = 0
    missed = np.empty(ft.size, dtype=np.intp)
    if not undecided:
        for r in ft:
            if (seen_by[r] >> s) & 1 == 1:
                missed[n_miss] = r
                n_miss += 1
    m = z.shape[1]
    if tr.size:
        zz = np.empty((tr.size, m))
        for k in range(tr.size):
            for c in range(m):
                zz[k, c] = z[pc[k], c]
        _scan_update(x, P, tr, zz, zhat, Hp, S, Si)
    _record(tr, missed[:n_miss], s, hits, misses, history, opportunities, last_update, t_state,
            seen_by, last_seen, status, confirm_m, speed_gated, x, max_speed2, ever, track_id,
            mask)
    return labels_and_free(tr, pc, track_id, cols, nis, excl, fp, z.shape[0])


def labels_and_free(tr, pc, track_id, cols, nis, excl, fp, n_plots):  # pragma: no cover
    """The track id per plot (``pc[k]`` took ``tr[k]``; -1 elsewhere) and the unassigned
    plots ``fp`` outside every track's exclusion gate (no pair's NIS at most ``excl``):
    the plots left to start tracks."""
    labels = np.full(n_plots, -1, dtype=np.int64)
    for k in range(tr.size):
        labels[pc[k]] = track_id[tr[k]]
    near = np.zeros(n_plots, dtype=np.bool_)  # some pair within the exclusion gate
    for k in range(cols.size):
        if not nis[k] > excl:
            near[cols[k]] = True
    n_free = 0
    free = np.empty(fp.size, dtype=np.intp)
    for p in fp:
        if not near[p]:
            free[n_free] = p
            n_free += 1
    return labels, free[:n_free].copy()


labels_and_free = jit(labels_and_free)
_tail = jit(_tail)


def _step(x, P, t_state, t_scan, pos, rot, noise, z, bound, accel, gamma, s, undecided,
          last_seen, seen_by, hits, misses, history, opportunities, last_update, status,
          confirm_m, speed_gated, max_speed2, ever, track_id, mask, excl):  # pragma: no cover
    zhat, Hp, S, Si, rows, cols, nis = _scan_gate(x, P, t_state, t_scan, pos, rot, noise, z,
                                                  bound, accel)
    # the gated pairs as they stand when no two share a track or a plot (assign_pairs)
    T, n_plots = x.shape[0], z.shape[0]
    col_of = np.full(T, -1, dtype=np.intp)
    used = np.zeros(n_plots, dtype=np.bool_)
    last = -1
    ok = True
    for k in range(rows.size):
        if not nis[k] <= gamma:
            continue
        r, c = rows[k], cols[k]
        if r <= last or used[c]:
            ok = False
            break
        last = r
        used[c] = True
        col_of[r] = c
    none = np.zeros(0, dtype=np.int64)
    if not ok:  # tracks compete for plots: the caller assigns, then _tail
        return False, zhat, Hp, S, Si, rows, cols, nis, none, none
    tr, pc, ft, fp = pairs_and_rest(col_of, used)
    labels, free = _tail(tr, pc, ft, fp, rows, cols, nis, x, P, t_state, z, zhat, Hp, S, Si, s,
                         undecided, last_seen, seen_by, hits, misses, history, opportunities,
                         last_update, status, confirm_m, speed_gated, max_speed2, ever,
                         track_id, mask, excl)
    return True, zhat, Hp, S, Si, rows, cols, nis, labels, free


_step = jit(_step)


def booking_arrays(tt: TrackTable) -> tuple:
    """What :func:`~mudeca.tracker.book_kernel.record_scan` books into, after ``seen_by`` and
    ``last_seen``: the table's arrays in the compiled ``_record``'s order, then the speed
    gate, the confirmed-ever flags, the ids and the M-of-N history mask."""
    return (tt.hits, tt.misses, tt.history, tt.opportunities, tt.last_update, tt.status,
            tt.confirm_m, tt.speed_gated, float(tt.initiator.max_speed) ** 2, tt._ever,
            tt.track_id, (1 << tt.initiator.confirm_n) - 1)


def _table(tt: TrackTable) -> tuple:
    return (tt.last_seen, tt.seen_by, *booking_arrays(tt))


def scan_step(tt: TrackTable, t: float, sensor: Sensor, s: int, noise: NDArray, z: NDArray,
              gamma: float, gamma_init: float, excl: float, accel: float, undecided: bool,
              associator: Associator) -> tuple[NDArray[np.int64], IntArray]:
    """Predict, gate, assign, update and book one synchronous scan.

    Parameters
    ----------
    tt : TrackTable
        Updated in place.
    t : float
        The scan time, s.
    sensor : Sensor
    s : int
        Its index.
    noise : ndarray, shape (m, m)
        The plots' noise covariance (the loop's ``R + P_X``).
    z : ndarray, shape (P, m)
        The scan's compensated plots, m and rad.
    gamma, gamma_init, excl : float
        The gate, the widest gate used (pairs beyond are left out) and the
        initiation's exclusion gate.
    accel : float
        The discrete white-noise acceleration std, m/s^2.
    undecided : bool
        The sensor has a period but too few plots yet to tell whether it rotates:
        no missed opportunity counts.
    associator : Associator
        One that takes every pair of a one-to-one set
        (:func:`~mudeca.association.assign.takes_every_pair`); it assigns the scans
        where tracks compete for plots (:func:`~mudeca.association.assign.assign_pairs`).

    Returns
    -------
    labels : ndarray of int, shape (P,)
        The track id per plot (-1: none).
    free : ndarray of int
        The unassigned plots outside every track's exclusion gate, ascending.
    """
    z = np.ascontiguousarray(z, dtype=float)
    pos = np.asarray(sensor.position, dtype=float)
    rot = np.ascontiguousarray(sensor.rotation, dtype=float)
    noise = np.ascontiguousarray(noise, dtype=float)
    ok, zhat, Hp, S, Si, rows, cols, nis, labels, free = _step(
        tt.x, tt.P, tt.t, float(t), pos, rot, noise, z, float(gamma_init), float(accel),
        float(gamma), int(s), bool(undecided), *_table(tt), float(excl))
    tt.time = max(tt.time, float(t))
    if not ok:  # tracks compete for plots
        r_a, p_a, free_t, free_p = assign_pairs(associator, rows, cols, nis,
                                                (len(tt), z.shape[0]), gamma)
        labels, free = _tail(np.asarray(r_a, dtype=np.intp), np.asarray(p_a, dtype=np.intp),
                             np.asarray(free_t, dtype=np.intp), np.asarray(free_p, dtype=np.intp),
                             rows, cols, nis, tt.x, tt.P, tt.t, z, zhat, Hp, S, Si, int(s),
                             bool(undecided), *_table(tt), float(excl))
    return labels, free
