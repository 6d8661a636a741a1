"""The compiled start of tentative tracks (mudeca.tracker.rows_kernel) against the numpy
path of :meth:`TrackTable.initiate`: the same arrays, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.tracker import compiled
from mudeca.tracker.rows_kernel import ROW_ARRAYS
from mudeca.tracker.tracks import TrackTable
from tests.test_sector_kernel import _scene, _sensors

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba not available")


def _arrays(tt: TrackTable) -> dict:
    return {name: getattr(tt, name) for name in ROW_ARRAYS}


def _assert_same_tables(fast, ref, fast_ids, ref_ids, n_ids):
    """The two tables and the ids their calls returned are the same, array for array."""
    for a, b in zip(fast_ids, ref_ids, strict=True):
        np.testing.assert_array_equal(a, b)
    fa, ra = _arrays(fast), _arrays(ref)
    for name in ROW_ARRAYS:
        assert fa[name].dtype == ra[name].dtype, name
        assert np.array_equal(fa[name], ra[name], equal_nan=True), name
    assert fast.time == ref.time
    np.testing.assert_array_equal(fast.ever_confirmed(np.arange(n_ids)),
                                  ref.ever_confirmed(np.arange(n_ids)))


@pytest.mark.parametrize("speed_gate,confirm_m", [(False, 3), (True, 1), (True, 9)])
def test_initiate_3d_matches_numpy_path(speed_gate, confirm_m, monkeypatch):
    sensors = _sensors()
    plots, _ = _scene(sensors, duration=30.0)
    tables = []
    for use in (True, False):
        monkeypatch.setattr(compiled, "USE", use)
        tt = TrackTable(20.0, revisit=[4.8, np.nan])
        ids = []
        for lo in (0.0, 5.0, 10.0, 20.0):  # appended to a table, some rows pruned between
            sub = plots.take(np.flatnonzero((plots.time >= lo) & (plots.time < lo + 5.0)))
            ids.append(tt.initiate(sub, sensors, speed_gate=speed_gate, confirm_m=confirm_m))
            tt.record_scan(np.arange(0, len(tt), 3), np.arange(1, len(tt), 3), 0)
            tt.prune(lo + 5.0)
        tables.append((tt, ids))
    (fast, fast_ids), (ref, ref_ids) = tables
    assert len(ref) > 10
    _assert_same_tables(fast, ref, fast_ids, ref_ids, 200)
    assert np.array_equal(fast.P, fast.P.swapaxes(1, 2))  # symmetrised


@pytest.mark.parametrize("speed_gate,confirm_m", [(False, 3), (True, 1)])
def test_initiate_and_prune_matches_numpy_path(speed_gate, confirm_m, monkeypatch):
    """One compiled pass (prune's compaction with the new rows) gives initiate, then prune."""
    sensors = _sensors()
    plots, _ = _scene(sensors, duration=30.0)
    tables = []
    for use in (True, False):
        monkeypatch.setattr(compiled, "USE", use)
        tt = TrackTable(20.0, revisit=[4.8, np.nan])
        ids, n = [], []
        for lo in np.arange(0.0, 30.0, 2.5):
            sub = plots.take(np.flatnonzero((plots.time >= lo) & (plots.time < lo + 2.5)))
            tt.record_scan(np.arange(0, len(tt), 3), np.arange(1, len(tt), 2), 0)
            before = len(tt)
            ids.append(tt.initiate_and_prune(sub, sensors, lo + 2.5, speed_gate=speed_gate,
                                             confirm_m=confirm_m))
            n.append(before + len(sub) - len(tt))
        tables.append((tt, ids, n))
    (fast, fast_ids, fast_n), (ref, ref_ids, ref_n) = tables
    assert fast_n == ref_n and sum(ref_n) > 10  # rows were deleted on the way
    _assert_same_tables(fast, ref, fast_ids, ref_ids, 400)
