"""A compiled (numba) kernel of :func:`~mudeca.bias.alignment.align_segments`' grouping.

The streaming estimators align the few hundred plots of each new stretch of data
(:meth:`~mudeca.bias.least_squares.BatchLeastSquares` absorbs one about every
5 % of the data) and numpy spends its time there on the calls of some forty
small array operations, not on arithmetic.  :func:`segment_groups` is the same
computation in one pass, operation for operation (each sum taken in the order
``np.bincount`` takes it, the sorts stable), so the groups are the numpy path's
to the bit; ``tests/test_segments_kernel.py`` compares the two.  The numpy path
(:func:`~mudeca.bias.alignment.align_segments`) documents the model.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.compiled import jit

__all__ = ["segment_groups"]


def _groups(time, sensor, labels, idx, S, segment, t0, seg_tol, time_tol2):  # pragma: no cover
    m = idx.size
    t = np.empty(m)
    s = np.empty(m, dtype=np.int64)
    lab = np.empty(m, dtype=np.int64)
    seg = np.empty(m, dtype=np.int64)
    for i in range(m):
        k = idx[i]
        t[i], s[i], lab[i] = time[k], sensor[k], labels[k]
        seg[i] = np.int64(math.floor((t[i] - t0) / segment + seg_tol))
    lo = seg.min()
    for i in range(m):
        seg[i] -= lo
        t[i] = t[i] - t0
    span = seg.max() + 1
    empty_f = np.zeros(0)
    empty_i = np.zeros(0, dtype=np.int64)
    if not lab.max() < (np.int64(1) << 62) // (span * S):
        return 1, empty_f, np.zeros((0, S), dtype=np.bool_), empty_i, empty_i, empty_i, empty_f
    key = np.empty(m, dtype=np.int64)
    for i in range(m):
        key[i] = (lab[i] * span + seg[i]) * S + s[i]
    by_key = np.argsort(key, kind="mergesort")
    cells = np.empty(m, dtype=np.int64)
    cell = np.empty(m, dtype=np.int64)
    nc = 0
    for q in range(m):
        i = by_key[q]
        if nc == 0 or key[i] != cells[nc - 1]:
            cells[nc] = key[i]
            nc += 1
        cell[i] = nc - 1
    n = np.zeros(nc)
    tsum = np.zeros(nc)
    for i in range(m):
        n[cell[i]] += 1.0
        tsum[cell[i]] += t[i]
    tbar = tsum / n
    dev = np.empty(m)
    stt = np.zeros(nc)
    for i in range(m):
        dev[i] = t[i] - tbar[cell[i]]
        stt[cell[i]] += dev[i] * dev[i]
    ok = np.empty(nc, dtype=np.bool_)
    grp = np.zeros(nc, dtype=np.int64)  # each cell's group (target, segment): a running count
    for c in range(nc):
        ok[c] = n[c] >= 2 and stt[c] > time_tol2
        if c > 0:
            grp[c] = grp[c - 1] + (1 if cells[c] // S != cells[c - 1] // S else 0)
    n_grp = grp[nc - 1] + 1
    members = np.zeros(n_grp)
    for c in range(nc):
        members[grp[c]] += 1.0 if ok[c] else 0.0
    any_ok = False
    for c in range(nc):
        ok[c] = ok[c] and members[grp[c]] >= 2
        any_ok = any_ok or ok[c]
    if not any_ok:
        return 2, empty_f, np.zeros((0, S), dtype=np.bool_), empty_i, empty_i, empty_i, empty_f
    t_star = np.zeros(n_grp)
    for c in range(nc):
        t_star[grp[c]] += tbar[c] if ok[c] else 0.0
    for g in range(n_grp):
        t_star[g] = t_star[g] / max(members[g], 1.0)
    new_g = np.full(n_grp, -1, dtype=np.int64)
    n_keep = 0
    for g in range(n_grp):
        if members[g] >= 2:
            new_g[g] = n_keep
            n_keep += 1
    gt = np.empty(n_keep)
    for g in range(n_grp):
        if new_g[g] >= 0:
            gt[new_g[g]] = t_star[g]
    ne = 0
    for i in range(m):
        if ok[cell[i]]:
            ne += 1
    eg = np.empty(ne, dtype=np.int64)
    es = np.empty(ne, dtype=np.int64)
    ep = np.empty(ne, dtype=np.int64)
    coef = np.empty(ne)
    present = np.zeros((n_keep, S), dtype=np.bool_)
    q = 0
    for i in range(m):
        c = cell[i]
        if not ok[c]:
            continue
        g = grp[c]
        eg[q], es[q], ep[q] = new_g[g], s[i], idx[i]
        coef[q] = 1.0 / n[c] + (t_star[g] - tbar[c]) * dev[i] / stt[c]
        present[new_g[g], s[i]] = True
        q += 1
    o = np.argsort(gt, kind="mergesort")  # groups in time order
    inv = np.empty(n_keep, dtype=np.int64)
    for j in range(n_keep):
        inv[o[j]] = j
    for j in range(ne):
        eg[j] = inv[eg[j]]
    key_e = np.empty(ne, dtype=np.int64)
    for j in range(ne):
        key_e[j] = eg[j] * S + es[j]
    order = np.argsort(key_e, kind="mergesort")  # by (group, sensor, plot)
    gt_o = np.empty(n_keep)
    present_o = np.empty((n_keep, S), dtype=np.bool_)
    for j in range(n_keep):
        gt_o[j] = gt[o[j]] + t0
        for k in range(S):
            present_o[j, k] = present[o[j], k]
    return 0, gt_o, present_o, eg[order], es[order], ep[order], coef[order]


_groups = jit(_groups)


def segment_groups(time: NDArray[np.float64], sensor: NDArray[np.int64],
                   labels: NDArray[np.int64], idx: NDArray[np.intp], n_sensors: int,
                   segment: float, t0: float, segment_tolerance: float,
                   time_tolerance: float) -> tuple | None:
    """:func:`~mudeca.bias.alignment.align_segments`' groups of the plots ``idx``.

    Parameters
    ----------
    time, sensor, labels : ndarray, shape (N,)
        As ``align_segments``'.
    idx : ndarray of int
        The plots used (labelled, of an allowed sensor), ascending; at least one.
    n_sensors : int
    segment, t0 : float
        The segment length and the grid's origin (s).
    segment_tolerance, time_tolerance : float
        :data:`~mudeca.bias.alignment.SEGMENT_TOLERANCE` and
        :data:`~mudeca.bias.alignment.TIME_TOLERANCE`.

    Returns
    -------
    tuple or None
        ``(time, present, group, sensor, plot, coef)``, the fields of
        :class:`~mudeca.bias.alignment.Segments`; ``()`` when no group forms; None
        when the labels are too large for the kernel's keys (the caller ranks
        them, numpy).
    """
    out, *fields = _groups(np.ascontiguousarray(time, dtype=float),
                           np.ascontiguousarray(sensor, dtype=np.int64),
                           np.ascontiguousarray(labels, dtype=np.int64),
                           np.ascontiguousarray(idx, dtype=np.int64), int(n_sensors),
                           float(segment), float(t0), float(segment_tolerance),
                           float(time_tolerance) ** 2)
    if out == 1:
        return None
    return () if out == 2 else tuple(fields)
