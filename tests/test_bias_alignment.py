"""Time alignment: exact matches, interpolation weights, anchors, gaps and chains.

Truth: hand-built plot timetables whose correct groups are known.
"""

from __future__ import annotations

import numpy as np

from mudeca.bias.alignment import align, median_intervals


def _table(entries):
    """entries: list of (time, sensor, label)."""
    a = np.array(entries, dtype=float)
    return a[:, 0], a[:, 1].astype(np.int64), a[:, 2].astype(np.int64)


def test_synchronous_plots_match_exactly():
    t = np.arange(5.0)
    time = np.concatenate([t, t])
    sensor = np.repeat([0, 1], 5)
    lab = np.zeros(10, dtype=np.int64)
    al = align(time, sensor, lab, 2)
    assert len(al) == 5
    assert np.all(al.i0 == al.i1)
    assert np.all(al.w == 0)
    np.testing.assert_array_equal(time[al.i0[:, 0]], time[al.i0[:, 1]])


def test_faster_sensor_is_interpolated_to_the_slower_ones_times():
    slow = [(float(k), 0, 0) for k in range(0, 6)]  # 1 s
    fast = [(0.05 + 0.1 * k, 1, 0) for k in range(0, 55)]  # 0.1 s, offset
    time, sensor, lab = _table(slow + fast)
    al = align(time, sensor, lab, 2)
    # anchors are the slow plots that are bracketed by fast ones (t = 1..5)
    assert np.all(sensor[al.anchor] == 0)
    np.testing.assert_allclose(al.time, [1, 2, 3, 4, 5])
    t0, t1 = time[al.i0[:, 1]], time[al.i1[:, 1]]
    assert np.all((t0 < al.time) & (al.time < t1))
    np.testing.assert_allclose(al.w[:, 1], (al.time - t0) / (t1 - t0))
    np.testing.assert_allclose(al.w[:, 1], 0.5, atol=1e-9)


def test_plots_of_different_targets_never_pair():
    time, sensor, lab = _table([(0, 0, 0), (1, 0, 0), (0, 1, 1), (1, 1, 1)])
    assert len(align(time, sensor, lab, 2)) == 0


def test_unlabelled_plots_are_ignored():
    time, sensor, lab = _table([(0, 0, 0), (1, 0, 0), (0, 1, -1), (1, 1, -1)])
    assert len(align(time, sensor, lab, 2)) == 0


def test_gap_longer_than_max_gap_is_not_bridged():
    slow = [(t, 0, 0) for t in (0.0, 2.0, 4.0, 6.0)]
    fast = [(t, 1, 0) for t in (0.25, 0.75, 1.25, 1.75, 4.75, 5.25, 5.75, 6.25)]
    time, sensor, lab = _table(slow + fast)
    # t = 2 and t = 4 fall in the fast radar's 3 s hole: not bridged by default (2.5 x 0.5 s)
    np.testing.assert_allclose(align(time, sensor, lab, 2).time, [6.0])
    np.testing.assert_allclose(align(time, sensor, lab, 2, max_gap=1.0).time, [6.0])
    np.testing.assert_allclose(align(time, sensor, lab, 2, max_gap=3.5).time, [2.0, 4.0, 6.0])


def test_chain_sensor_gets_groups_where_the_slowest_does_not_see_the_target():
    # sensor 0 (slow, 2 s) sees target 0 only for t < 10; sensors 1 and 2 (1 s) see it all along
    s0 = [(float(t), 0, 0) for t in range(0, 10, 2)]
    s1 = [(float(t), 1, 0) for t in range(0, 30)]
    s2 = [(float(t) + 0.5, 2, 0) for t in range(0, 30)]
    time, sensor, lab = _table(s0 + s1 + s2)
    al = align(time, sensor, lab, 3)
    pres = al.present
    late = al.time > 12
    assert np.any(late)
    assert not pres[late, 0].any()
    assert pres[late, 1].all() and pres[late, 2].all()
    early = al.time < 8
    assert pres[early, 0].all()
    # each sensor-1 plot is an anchor at most once
    a = al.anchor[sensor[al.anchor] == 1]
    assert a.size == np.unique(a).size


def test_median_intervals():
    time, sensor, lab = _table([(0, 0, 0), (1, 0, 0), (2, 0, 0), (0, 1, 0), (0.5, 1, 0),
                                (10, 1, 1), (10.5, 1, 1)])
    np.testing.assert_allclose(median_intervals(time, sensor, lab, 3)[:2], [1.0, 0.5])
    assert np.isnan(median_intervals(time, sensor, lab, 3)[2])


def test_segments_do_not_depend_on_the_label_values():
    """Huge labels (a key that would overflow: ranked first) and shuffled label values
    give the same groups as their ranks, in the same order."""
    from mudeca.bias.alignment import align_segments

    rng = np.random.default_rng(5)
    n = 400
    t = np.sort(rng.uniform(0.0, 60.0, n))
    s = rng.integers(0, 3, n)
    lab = rng.integers(-1, 6, n)
    ref = align_segments(t, s, lab, 3, 4.0, origin=0.0)
    assert len(ref)
    for values in ([3, 9, 10, 40, 41, 1000], [2**62 - 6 + k for k in range(6)]):
        big = np.where(lab >= 0, np.asarray(values)[np.maximum(lab, 0)], -1)
        got = align_segments(t, s, big, 3, 4.0, origin=0.0)
        for f in ("time", "present", "e_group", "e_sensor", "e_plot", "e_coef"):
            assert np.array_equal(getattr(got, f), getattr(ref, f)), f
