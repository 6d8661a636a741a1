"""Shared check of the loop's one-call scan and sector steps against the separate kernels.

:func:`step_matches_kernels` runs :class:`~mudeca.bias.loop.MuDecaLoop` twice on the
same plots: with the step (counting its calls, and the associator's calls where
tracks compete for plots), then with the step switched off (the loop then takes the
kernels one by one).  Labels, compensated plots, estimate and the track table must
be the same to the bit.
"""

from __future__ import annotations

import warnings

import numpy as np

import mudeca.bias.loop as loop_module
from mudeca.bias.loop import MuDecaLoop

TRACK_ARRAYS = ("x", "P", "t", "track_id", "status", "hits", "misses", "history",
                "opportunities", "last_update", "seen_by", "last_seen", "last_checked")


def _run(plots, sensors, config):
    loop = MuDecaLoop(sensors, "gls", config)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        labels, zc, _ = loop.process(plots)
        est = loop.finish()
    return loop, labels, zc, est


def step_matches_kernels(monkeypatch, plots, sensors, config, module, step: str, assign: str,
                         min_solved: int) -> np.ndarray:
    """Run both ways and compare; the reference run's labels (for the caller's checks).

    ``module`` holds the step function ``step`` (the loop's name for it too) and the
    associator call ``assign`` it makes where tracks compete; at least ``min_solved``
    such calls must happen (both branches run) and 50 steps.
    """
    calls = {"step": 0, "solved": 0}
    step_fn, assign_fn = getattr(module, step), getattr(module, assign)

    def counted_step(*a, **k):
        calls["step"] += 1
        return step_fn(*a, **k)

    def counted_assign(*a, **k):
        calls["solved"] += 1
        return assign_fn(*a, **k)

    with monkeypatch.context() as mp:
        mp.setattr(loop_module, step, counted_step)
        mp.setattr(module, assign, counted_assign)
        fast, lab_f, zc_f, est_f = _run(plots, sensors, config)
    assert calls["step"] > 50 and calls["solved"] >= min_solved, calls
    with monkeypatch.context() as mp:
        mp.setattr(loop_module, "takes_every_pair", lambda associator: False)
        ref, lab_r, zc_r, est_r = _run(plots, sensors, config)
    np.testing.assert_array_equal(lab_f, lab_r)
    np.testing.assert_array_equal(zc_f, zc_r)
    np.testing.assert_array_equal(est_f.vector, est_r.vector)
    a, b = fast.tracks, ref.tracks
    assert len(a) == len(b)
    for name in TRACK_ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    return lab_r
