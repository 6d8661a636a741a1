"""The compiled missed-crossing kernel (mudeca.tracker.crossing_kernel) against the loop's
numpy path (``MuDecaLoop._missed`` of a rotating radar): the same missed rows, the same
crossings booked."""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest

from mudeca.bias.loop import MuDecaLoop
from mudeca.tracker import compiled
from tests.test_sector_kernel import _scene, _sensors

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba not available")


@pytest.mark.parametrize("s", [0, 1])
def test_missed_crossings_match_numpy_path(s, monkeypatch):
    sensors = _sensors()
    plots, _ = _scene(sensors, duration=80.0)
    loop = MuDecaLoop(sensors, "gls")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loop.process(plots.take(np.flatnonzero(plots.time < 60.0)))
    assert loop.sweep.rotating(s) and len(loop.tracks) > 10
    rng = np.random.default_rng(2)
    tt = loop.tracks
    seen = np.c_[rng.uniform(0.0, 1.2 * loop._max_range[s], len(tt)),
                 rng.uniform(0.0, 2 * np.pi, len(tt))]
    unassigned = np.sort(rng.choice(len(tt), len(tt) // 2, replace=False))
    n_missed = 0
    for t in (60.0, 61.3, 63.0, 70.0):
        ref = copy.deepcopy(loop)
        got = loop._missed(s, t, unassigned, seen)
        with monkeypatch.context() as mp:
            mp.setattr(compiled, "USE", False)
            want = ref._missed(s, t, unassigned, seen)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(loop.tracks.last_checked, ref.tracks.last_checked)
        n_missed += got.size
    assert n_missed > 0
