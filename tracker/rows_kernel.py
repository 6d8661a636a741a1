"""A compiled (numba) kernel of the track table's new rows: :func:`append_3d`.

The closed loop starts a tentative track or two at nearly every sector of a
rotating radar (clutter): the numpy path (:meth:`TrackTable.initiate
<mudeca.tracker.tracks.TrackTable.initiate>` with :meth:`BatchEKF.add
<mudeca.tracker.ekf.BatchEKF.add>`) makes some forty small array operations
per call, here one compiled pass that returns the table's new arrays (new
arrays, as ``np.concatenate`` gives: an array handed out before stays as it
was).  The values are the numpy path's, bit for bit
(``tests/test_rows_kernel.py``).  (The compaction of :meth:`TrackTable.prune
<mudeca.tracker.tracks.TrackTable.prune>` on its own stays numpy: handing
sixteen arrays in and out of a kernel costs more than taking their rows; but
when a sector both starts and deletes tracks, the same pass compacts them:
:meth:`TrackTable.initiate_and_prune
<mudeca.tracker.tracks.TrackTable.initiate_and_prune>`.)

The arrays, in this order (:data:`ROW_ARRAYS`): the filter's ``x``, ``P``, ``t``,
then the table's :attr:`TrackTable._META <mudeca.tracker.tracks.TrackTable>`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.compiled import jit
from mudeca.tracker.init_kernel import _initial, stacked
from mudeca.tracker.sensors import SensorSet

__all__ = ["ROW_ARRAYS", "append_3d"]

#: The per-row arrays of a track table the kernel takes and returns, in order (the
#: filter's, then the table's own: ``TrackTable._META`` is this list's tail).
ROW_ARRAYS = ("x", "P", "t", "track_id", "status", "hits", "misses", "opportunities",
              "history", "last_update", "init_sensor", "seen_by", "last_seen",
              "last_checked", "speed_gated", "confirm_m")


def _grow1(a, keep, k):  # pragma: no cover - compiled
    out = np.empty(keep.size + k, dtype=a.dtype)
    for i in range(keep.size):
        out[i] = a[keep[i]]
    return out


# (element by element: a row's slice per row, ``out[i] = a[keep[i]]``, takes twice as long)
def _grow2(a, keep, k):  # pragma: no cover - compiled
    out = np.empty((keep.size + k, a.shape[1]), dtype=a.dtype)
    for i in range(keep.size):
        r = keep[i]
        for b in range(a.shape[1]):
            out[i, b] = a[r, b]
    return out


def _grow3(a, keep, k):  # pragma: no cover - compiled
    out = np.empty((keep.size + k, a.shape[1], a.shape[2]), dtype=a.dtype)
    for i in range(keep.size):
        r = keep[i]
        for b in range(a.shape[1]):
            for c in range(a.shape[2]):
                out[i, b, c] = a[r, b, c]
    return out


def _append(x, P, t, track_id, status, hits, misses, opportunities, history, last_update,
            init_sensor, seen_by, last_seen, last_checked, speed_gated, confirm_m,
            z, s, time, positions, rotations, var, v_var, first_id, speed,
            m, keep):  # pragma: no cover - compiled
    n, k = keep.size, z.shape[0]
    x0, P0 = _initial(z, s, positions, rotations, var, v_var)
    xn, Pn, tn = _grow2(x, keep, k), _grow3(P, keep, k), _grow1(t, keep, k)
    ids, st = _grow1(track_id, keep, k), _grow1(status, keep, k)
    hi, mi = _grow1(hits, keep, k), _grow1(misses, keep, k)
    op, hs = _grow1(opportunities, keep, k), _grow1(history, keep, k)
    lu, ini = _grow1(last_update, keep, k), _grow1(init_sensor, keep, k)
    sb, ls = _grow1(seen_by, keep, k), _grow2(last_seen, keep, k)
    lc, sg = _grow2(last_checked, keep, k), _grow1(speed_gated, keep, k)
    cm = _grow1(confirm_m, keep, k)
    for r in range(k):
        i = n + r
        for a in range(6):
            xn[i, a] = x0[r, a]
            for b in range(6):  # BatchEKF.add's symmetrisation
                Pn[i, a, b] = 0.5 * (P0[r, a, b] + P0[r, b, a])
        tn[i] = time[r]
        ids[i] = first_id + r
        st[i] = 0
        hi[i] = 1
        mi[i] = 0
        op[i] = 1
        hs[i] = 1
        lu[i] = time[r]
        ini[i] = s[r]
        sb[i] = np.int64(1) << s[r]
        for c in range(ls.shape[1]):
            ls[i, c] = -np.inf
            lc[i, c] = time[r]
        ls[i, s[r]] = time[r]
        sg[i] = speed
        cm[i] = m
    return xn, Pn, tn, ids, st, hi, mi, op, hs, lu, ini, sb, ls, lc, sg, cm


_grow1 = jit(_grow1)
_grow2 = jit(_grow2)
_grow3 = jit(_grow3)
_append = jit(_append)


def append_3d(arrays: tuple[NDArray, ...], z: NDArray, sensor: NDArray, time: NDArray,
              sensors: SensorSet, v_var: float, first_id: int, speed_gate: bool,
              confirm_m: int, keep: NDArray[np.intp] | None = None) -> tuple[NDArray, ...]:
    """The arrays (:data:`ROW_ARRAYS`) with one tentative track appended per plot of a
    3-D radar: what :meth:`TrackTable.initiate
    <mudeca.tracker.tracks.TrackTable.initiate>` appends
    (:func:`~mudeca.tracker.init_kernel.initial_state_3d`, symmetrised).

    Parameters
    ----------
    arrays : tuple of ndarray
        The table's, in the order of :data:`ROW_ARRAYS`.
    z : ndarray, shape (k, 3)
        The plots (m, rad, rad).
    sensor : ndarray of int, shape (k,)
        Their sensors' indices (3-D radars).
    time : ndarray, shape (k,)
        Their times, s.
    sensors : SensorSet
    v_var : float
        The velocity prior's variance per axis, (m/s)^2.
    first_id : int
        The first new track id (the others follow).
    speed_gate : bool
    confirm_m : int
        The M of every new track (already clamped).
    keep : ndarray of int, optional
        The rows kept ahead of the new ones (ascending; default all): the table
        compacted as :meth:`TrackTable.prune <mudeca.tracker.tracks.TrackTable.prune>`
        does, in the same pass.

    Returns
    -------
    tuple of ndarray
        The new arrays, in the same order.
    """
    if keep is None:
        keep = np.arange(arrays[2].shape[0])
    _, _, positions, rotations, var = stacked(sensors)
    return _append(*arrays, np.ascontiguousarray(z, dtype=float),
                   np.ascontiguousarray(sensor, dtype=np.int64),
                   np.ascontiguousarray(time, dtype=float), positions, rotations, var,
                   float(v_var), int(first_id), bool(speed_gate), int(confirm_m),
                   np.ascontiguousarray(keep, dtype=np.intp))
