"""The compiled segment grouping (mudeca.bias.segments_kernel) against the numpy path.

``align_segments`` with the kernel and with ``compiled.USE`` off must give the same
groups to the bit: times, membership, entries and coefficients, on random data with
several radars, gaps, repeated times, unlabelled plots, a sensor subset, epoch-sized
times and labels too large for the kernel's keys (handed back to numpy).
"""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.bias.alignment import align_segments
from mudeca.tracker import compiled

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba not available")

FIELDS = ("time", "present", "e_group", "e_sensor", "e_plot", "e_coef")


def _data(seed: int):
    rng = np.random.default_rng(seed)
    n, S = int(rng.integers(0, 900)), int(rng.integers(1, 5))
    t = np.sort(rng.uniform(0, 300, n)) + (1.7e9 if seed % 3 == 0 else 0.0)
    if seed % 4 == 1 and n:  # plots sharing a time (a synchronous scan)
        t = np.round(t, 0)
    s = rng.integers(0, S, n)
    lab = rng.integers(-1, 12, n)
    return t, s, lab, S, rng


def _same(got, want):
    for f in FIELDS:
        g, w = getattr(got, f), getattr(want, f)
        assert g.dtype == w.dtype, f
        np.testing.assert_array_equal(g, w, err_msg=f)


@pytest.mark.parametrize("seed", range(30))
def test_groups_match_numpy(seed, monkeypatch):
    t, s, lab, S, rng = _data(seed)
    segment = (0.7, 3.0, 12.0)[seed % 3]
    allowed = None if seed % 2 else rng.random(S) < 0.7
    origin = None if seed % 5 else (float(t.min()) - 1.3 if t.size else 0.0)
    got = align_segments(t, s, lab, S, segment, allowed, origin)
    with monkeypatch.context() as mp:
        mp.setattr(compiled, "USE", False)
        want = align_segments(t, s, lab, S, segment, allowed, origin)
    _same(got, want)


def test_groups_form(monkeypatch):
    """Not vacuous: the random scenes do form groups with several members."""
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, 300, 900))
    s, lab = rng.integers(0, 3, 900), rng.integers(-1, 6, 900)
    got = align_segments(t, s, lab, 3, 12.0)
    with monkeypatch.context() as mp:
        mp.setattr(compiled, "USE", False)
        want = align_segments(t, s, lab, 3, 12.0)
    _same(got, want)
    assert got.time.size > 50 and got.present.sum(axis=1).max() == 3


def test_large_labels_take_the_numpy_ranks(monkeypatch):
    t, s, lab, S, _ = _data(7)
    big = np.where(lab >= 0, lab + (1 << 61), lab)
    got = align_segments(t, s, big, S, 3.0)
    with monkeypatch.context() as mp:
        mp.setattr(compiled, "USE", False)
        want = align_segments(t, s, big, S, 3.0)
    _same(got, want)
    assert got.time.size > 0
