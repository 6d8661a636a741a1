"""The loop's compiled scan/sector selection (mudeca.bias.group_kernel) against numpy.

The rule, written out in numpy: from the first plot not done, a sector takes its
radar's plots not done with ``t < t[a] + span``; a scan takes its slice's plots
not done.  Walking whole random batches, both must take the same plots in the
same order.
"""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.bias.group_kernel import next_group


def _numpy_next(t, s, todo, a, b, span, sector):
    if sector:
        end = int(np.searchsorted(t, t[a] + span, "left"))
        idx = a + np.flatnonzero((s[a:end] == s[a]) & todo[a:end])
    else:
        idx = a + np.flatnonzero(todo[a:b])
    todo[idx] = False
    rest = np.flatnonzero(todo[a:])
    return idx, (a + int(rest[0]) if rest.size else t.size)


@pytest.mark.parametrize("seed", range(12))
def test_walk_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 400))
    t = np.sort(np.round(rng.uniform(0, 60, n), 1 if seed % 3 == 0 else 6))  # (ties too)
    s = rng.integers(0, 3, n)
    r = rng.uniform(1e3, 2e5, n)
    if seed % 4 == 2:
        r[rng.random(n) < 0.1] = np.nan  # (ADS-B rows: no range)
    rotating = np.array([True, seed % 2 == 0, False])
    span = (0.5, 1.2, 3.0)[seed % 3]
    # scans: slices where the sensor changes or the time jumps
    bounds = np.concatenate([[0], np.flatnonzero((np.diff(s) != 0) | (np.diff(t) > 0.05)) + 1,
                             [n]])
    todo_k, todo_n = np.ones(n, bool), np.ones(n, bool)
    a_k = a_n = 0
    taken = 0
    while a_n < n:
        assert a_k == a_n
        b = int(bounds[np.searchsorted(bounds, a_n, "right")])
        sector = bool(rotating[s[a_n]])
        got, a_k, r_max = next_group(t, s, todo_k, a_k, b, span, sector, r)
        want, a_n = _numpy_next(t, s, todo_n, a_n, b, span, sector)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(r_max, r[want].max())  # (NaN as np.max's)
        np.testing.assert_array_equal(todo_k, todo_n)
        assert got.size >= 1
        taken += got.size
    assert a_k == n and taken == n
