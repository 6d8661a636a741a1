"""Compiled (numba) kernels of a scan's bookkeeping: :func:`record_scan`, :func:`deletions`.

:meth:`TrackTable.record_scan <mudeca.tracker.tracks.TrackTable.record_scan>`
(hits, misses, the M-of-N history, opportunities, last update, the sensor's
bit and last plot time, then the M-of-N confirmation) in one pass over the
scan's rows, on the table's arrays in place: the numpy path (the reference,
which documents the rules) makes some twenty whole-table array operations per
scan, a rotating radar's sector a few dozen plots.
``tests/test_sector_kernel.py`` checks the two against each other.
"""

from __future__ import annotations

import numpy as np

from mudeca.tracker.compiled import jit

__all__ = ["confirmed_labels", "deletions", "record_scan"]


def _record(hit_rows, miss_rows, s, hits, misses, history, opportunities, last_update, t,
            seen_by, last_seen, status, confirm_m, speed_gated, x, max_speed2, ever,
            track_id, mask):  # pragma: no cover - compiled
    T = hits.size
    hit = np.zeros(T, dtype=np.bool_)
    missed = np.zeros(T, dtype=np.bool_)
    for r in hit_rows:
        hit[r] = True
    for r in miss_rows:
        missed[r] = True
    all_confirmed = True
    for r in range(T):
        if status[r] == 0:
            all_confirmed = False
    for r in range(T):
        if hit[r]:
            hits[r] += 1
            misses[r] = 0
            history[r] = ((history[r] << 1) | 1) & mask
            opportunities[r] += 1
            last_update[r] = t[r]
            if s >= 0:
                seen_by[r] |= np.int64(1) << s
                last_seen[r, s] = t[r]
        elif missed[r]:
            misses[r] += 1
            history[r] = (history[r] << 1) & mask
            opportunities[r] += 1
        else:
            continue
        if all_confirmed:
            continue
        v = history[r]  # M of N (Initiator's rule, TrackTable._confirm)
        n = 0
        while v:
            v &= v - 1
            n += 1
        fast = x[r, 3] * x[r, 3] + x[r, 4] * x[r, 4] > max_speed2
        if n >= confirm_m[r] and not (speed_gated[r] and fast):
            status[r] = 1
            ever[track_id[r]] = True


_record = jit(_record)


def _rows(rows) -> np.ndarray:
    """Row indices (a boolean mask: its true rows)."""
    r = np.asarray(rows)
    return np.flatnonzero(r) if r.dtype == bool else r.astype(np.intp, copy=False).reshape(-1)


def record_scan(table, hit_rows, miss_rows, sensor_index: int | None) -> None:
    """:meth:`TrackTable.record_scan <mudeca.tracker.tracks.TrackTable.record_scan>`
    of ``table`` in one compiled pass (its arrays updated in place).

    Parameters
    ----------
    table : TrackTable
    hit_rows, miss_rows : array_like of int
        Disjoint rows: hits and missed opportunities of the scan.
    sensor_index : int, optional
        The scan's sensor (its bit in ``seen_by``, its column of ``last_seen``).
    """
    mask = (1 << table.initiator.confirm_n) - 1
    _record(_rows(hit_rows), _rows(miss_rows),
            -1 if sensor_index is None else int(sensor_index), table.hits, table.misses,
            table.history, table.opportunities, table.last_update, table.t, table.seen_by,
            table.last_seen, table.status, table.confirm_m, table.speed_gated, table.x,
            float(table.initiator.max_speed) ** 2, table._ever, table.track_id, mask)


def _kill(status, misses, last_update, now, seen_by, revisit, opportunities, tentative_max,
          max_misses, max_coast, revolutions, confirm_n):  # pragma: no cover - compiled
    T = status.size
    kill = np.zeros(T, dtype=np.bool_)
    n = 0
    for r in range(T):
        tentative = status[r] == 0
        k = misses[r] >= (tentative_max if tentative else max_misses)
        age = now - last_update[r]
        if not k and age > max_coast:  # only then can the per-track coast limit matter
            longest = -np.inf  # the longest revisit among the sensors that have seen it
            for j in range(revisit.size):
                if (seen_by[r] >> j) & 1 == 1 and not np.isnan(revisit[j]):
                    longest = max(longest, revisit[j])
            limit = max_coast if longest == -np.inf else np.fmax(max_coast, revolutions * longest)
            k = age > limit
        if not k and tentative and opportunities[r] >= confirm_n:
            k = True
        kill[r] = k
        n += k
    return kill, n


_kill = jit(_kill)


def deletions(table, now: float) -> np.ndarray | None:
    """The rows :meth:`TrackTable.prune <mudeca.tracker.tracks.TrackTable.prune>`
    deletes at ``now`` (a mask; ``None`` when none), for the default
    :class:`~mudeca.tracker.track_rules.Deleter` rules, in one compiled pass.

    Parameters
    ----------
    table : TrackTable
    now : float
        s.
    """
    d = table.deleter
    kill, n = _kill(table.status, table.misses, table.last_update, float(now), table.seen_by,
                    table.revisit, table.opportunities, int(d.tentative_max_misses),
                    int(d.max_misses), float(d.max_coast), float(d.max_coast_revolutions),
                    int(table.initiator.confirm_n))
    return kill if n else None


def _confirmed(ids, ever, next_id):  # pragma: no cover - compiled
    out = np.empty(ids.size, dtype=np.int64)
    for k in range(ids.size):
        i = ids[k]
        out[k] = i if 0 <= i < next_id and ever[i] else -1
    return out


_confirmed = jit(_confirmed)


def confirmed_labels(table, ids: np.ndarray) -> np.ndarray:
    """``ids`` with the ids of tracks never confirmed (and -1) as -1, in one compiled pass:
    ``np.where(table.ever_confirmed(ids), ids, -1)`` (:meth:`TrackTable.ever_confirmed
    <mudeca.tracker.tracks.TrackTable.ever_confirmed>`).

    Parameters
    ----------
    table : TrackTable
    ids : ndarray of int, shape (n,)
        Track ids (live or deleted), -1 for none.
    """
    return _confirmed(np.ascontiguousarray(ids, dtype=np.int64), table._ever, int(table._next_id))
