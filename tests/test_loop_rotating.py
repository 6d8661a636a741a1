"""The closed loop on rotating radars: every plot at its own time, misses by beam sweep.

Truth: plots built here (tests.synthetic._rotating_plots) of straight-flying
targets seen by radars whose beams turn at 4-12 s per revolution, each plot
stamped when the beam crosses its target; known biases; the true labels.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mudeca.association.assign import GlobalNearestNeighbour, assign_confirmed_first
from mudeca.bias.loop import MuDecaLoop, loop_estimator, run_loop
from mudeca.tracker.beams import BeamSweep
from mudeca.tracker.sensors import SensorSet, make_sensor
from mudeca.tracker.tracks import TrackStatus
from tests.synthetic import SIG3, _err, _paths, _plots, _rotating_plots


def _pair(periods):
    a = make_sensor("A", sigma=SIG3, position=[0, 0, 20], reference=True, period=periods[0])
    b = make_sensor("B", sigma=dict(range=25.0, azimuth=0.12, elevation=0.12),
                    position=[40e3, 10e3, 30], period=periods[1])
    return SensorSet((a, b))


def _targets(n, seed=2, speed=(150.0, 300.0)):
    rng = np.random.default_rng(seed)
    start = rng.uniform([-40e3, 20e3, 3e3], [60e3, 90e3, 11e3], size=(n, 3))
    sp = rng.uniform(*speed, size=n)
    hd = rng.uniform(0, 2 * np.pi, size=n)
    vel = np.c_[sp * np.sin(hd), sp * np.cos(hd), np.zeros(n)]
    return start, vel


MU = np.array([120.0, np.radians(0.3), np.radians(-0.2)])


def _accuracy(labels, truth):
    """Share of target plots on their target's most used confirmed track."""
    good = 0
    for k in np.unique(truth):
        lab = labels[truth == k]
        lab = lab[lab >= 0]
        if lab.size:
            good += np.bincount(lab).max()
    return good / truth.size


def test_beam_sweep_tells_rotating_from_synchronous_radars():
    S = _pair((4.0, 5.0))
    start, vel = _targets(8)
    plots, _ = _rotating_plots(S, start, vel, [np.zeros(3), MU], (4.0, 5.0), (0.3, 1.7), 60.0)
    sweep = BeamSweep([4.0, 5.0])
    for s in range(2):
        m = plots.sensor == s
        sweep.observe(s, plots.time[m], plots.z[m, 1])
        assert sweep.rotating(s) and sweep.phase_coherence(s) > 0.999
        # every plot is stamped at the beam's crossing of its own azimuth
        t = sweep.last_crossing(s, plots.z[m, 1], plots.time[m].max() + 1.0)
        off = np.mod(t - plots.time[m] + 2.0, sweep.periods[s]) - 2.0
        assert np.abs(off).max() < 0.01
    sync, _ = _plots(S, _paths(8, t=np.arange(0.0, 60.0, 4.0)), [np.zeros(3), MU])
    sweep = BeamSweep([4.0, 4.0])
    for t in np.unique(sync.time[sync.sensor == 0]):
        m = (sync.sensor == 0) & (sync.time == t)
        sweep.observe(0, sync.time[m], sync.z[m, 1])
    assert not sweep.rotating(0)
    assert not BeamSweep([np.nan]).rotating(0)


def test_a_busy_rotating_radar_is_still_rotating_and_a_busy_scan_is_not():
    """1000 targets every 4.8 s: a third of the plots fall within 1 ms of another by chance
    alone; the share test allows for the plot rate (a whole-scan stamp shares nearly all)."""
    rng = np.random.default_rng(3)
    T, n = 4.8, 1000
    az = rng.uniform(0.0, 2.0 * np.pi, n)
    revs = np.arange(3)
    t = (az[None, :] / (2.0 * np.pi) * T + revs[:, None] * T).ravel()  # beam crossings
    a = np.tile(az, revs.size) + rng.normal(0.0, 1e-3, t.size)
    order = np.argsort(t)
    close = np.diff(np.sort(t)) <= 1e-3
    assert np.mean(np.r_[close, False] | np.r_[False, close]) > 0.25  # (above max_shared)
    sweep = BeamSweep([T])
    sweep.observe(0, t[order], a[order])
    assert sweep.rotating(0)
    # the same azimuths stamped scan by scan, all at the scan's time
    sync = BeamSweep([T], coherence=0.0)  # (coherence aside: the share test alone)
    ts = np.repeat(revs * T, n)
    sync.observe(0, ts, a)
    assert not sync.rotating(0)


@pytest.mark.parametrize("periods", [(4.0, 5.0), (10.0, 12.0)])
def test_closed_loop_registers_rotating_radars(periods):
    S = _pair(periods)
    start, vel = _targets(12)
    plots, truth = _rotating_plots(S, start, vel, [np.zeros(3), MU], periods, (0.3, 1.7),
                                   1200.0, seed=4, pd=0.9)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_loop(plots, S, loop_estimator("gls", S), fuse=False)
    acc = _accuracy(res.labels, truth)
    e = res.estimate
    z = _err(e, "B", MU) / e.sigma("B")
    print(f"\nperiods {periods}: accuracy {acc:.4f}, error/sigma {np.round(z, 2)}, "
          f"tracks {np.unique(res.labels[res.labels >= 0]).size} for 12 targets")
    assert acc >= 0.97
    assert np.all(np.abs(z) < 4.0)
    # one track per target for the most part: a break is a new track on the same target
    assert np.unique(res.labels[res.labels >= 0]).size <= 12 + 4


def test_plots_taken_as_simultaneous_per_revolution_give_a_biased_estimate():
    """The same radars and targets with every plot of a revolution stamped at its middle
    (a synchronous-scan assumption): the loop itself is right, the data are wrong, and the
    estimate is many sigma off -- the timing this loop respects is what registration needs."""
    periods = (10.0, 12.0)
    S = _pair(periods)
    start, vel = _targets(12)
    kw = dict(seed=4, pd=0.9)
    own, _ = _rotating_plots(S, start, vel, [np.zeros(3), MU], periods, (0.3, 1.7), 1200.0, **kw)
    mid, _ = _rotating_plots(S, start, vel, [np.zeros(3), MU], periods, (0.3, 1.7), 1200.0,
                             simultaneous=True, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        good = run_loop(own, S, loop_estimator("gls", S), fuse=False).estimate
        bad = run_loop(mid, S, loop_estimator("gls", S), fuse=False).estimate
    zg = np.abs(_err(good, "B", MU) / good.sigma("B"))
    zb = np.abs(_err(bad, "B", MU) / bad.sigma("B"))
    assert np.all(zg < 4.0)
    assert np.nanmax(zb) > 10.0


@pytest.mark.slow
@pytest.mark.parametrize(("periods", "clutter"), [((4.0, 5.0), (20, 5)), ((10.0, 12.0), (20, 20))])
def test_clutter_stays_off_confirmed_tracks(periods, clutter):
    """20 false plots per revolution: false tracks may start, but their plots do not reach
    confirmed tracks, and the target plots still go to their tracks."""
    S = _pair(periods)
    start, vel = _targets(12)
    plots, truth = _rotating_plots(S, start, vel, [np.zeros(3), MU], periods, (0.3, 1.7),
                                   900.0, seed=4, pd=0.9, clutter=clutter)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_loop(plots, S, loop_estimator("gls", S), fuse=False)
    target = truth >= 0
    late = target & (plots.time > 120.0)  # after the tracks' start-up (3 of 5 revolutions)
    acc = _accuracy(res.labels[late], truth[late])
    on_tracks = float(np.mean(res.labels[~target] >= 0))
    z = _err(res.estimate, "B", MU) / res.estimate.sigma("B")
    print(f"\n{periods} clutter {clutter}: target plots on their track after 2 min {acc:.4f}, "
          f"clutter on confirmed tracks {on_tracks:.4f}, error/sigma {np.round(z, 2)}")
    assert (~target).sum() > 0.5 * clutter[0] * 900.0 / periods[0]
    assert acc >= 0.98 and on_tracks <= 0.01
    assert np.all(np.abs(z) < 4.0)


def test_tentative_tracks_take_only_the_plots_confirmed_tracks_left():
    """A rotating radar's scan is assigned to the confirmed tracks first: a tentative
    track (wide gate, lower NIS) does not take a confirmed track's plot."""
    S = _pair((4.0, 5.0))
    loop = MuDecaLoop(S, "gls")
    start, vel = _targets(2)
    plots, _ = _rotating_plots(S, start, vel, [np.zeros(3), MU], (4.0, 5.0), (0.3, 1.7), 8.0)
    loop.tracks.initiate(plots.take(np.flatnonzero(plots.sensor == 0)[:2]), S)
    loop.tracks.status[0] = TrackStatus.CONFIRMED
    d2 = np.array([[0.8, np.inf, np.inf], [0.5, np.inf, 2.0]])
    plain = GlobalNearestNeighbour().assign(d2[:, :2], d2[:, :2] <= 9.21)
    np.testing.assert_array_equal(plain.track_rows, [1])  # the NIS alone: the tentative one
    rows, cols, free_t, free_p = assign_confirmed_first(GlobalNearestNeighbour(), d2, 9.21,
                                                        loop.tracks.confirmed)
    np.testing.assert_array_equal(rows, [0, 1])
    np.testing.assert_array_equal(cols, [0, 2])
    assert free_t.size == 0
    np.testing.assert_array_equal(free_p, [1])


def test_sweep_undecided_until_enough_plots():
    sweep = BeamSweep([4.0, np.nan], min_plots=10)
    assert sweep.undecided(0) and not sweep.undecided(1)
    t = np.linspace(0.0, 3.0, 12)
    sweep.observe(0, t, np.mod(2 * np.pi * t / 4.0, 2 * np.pi))
    assert not sweep.undecided(0) and sweep.rotating(0)


def _one_fast_radar():
    a = make_sensor("A", sigma=dict(range=40.0, azimuth=0.08, elevation=0.1),
                    position=[0, 0, 20], reference=True, period=12.0)
    S = SensorSet((a,))
    rng = np.random.default_rng(7)
    n = 10
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False)  # spread over the whole revolution
    start = np.c_[60e3 * np.sin(ang), 60e3 * np.cos(ang), rng.uniform(5e3, 11e3, n)]
    hd = ang + np.pi / 2  # crossing the radar's line of sight: the azimuth moves fastest
    vel = 300.0 * np.c_[np.sin(hd), np.cos(hd), np.zeros(n)]
    plots, truth = _rotating_plots(S, start, vel, [np.zeros(3)], (12.0,), (0.7,), 600.0,
                                   seed=3)
    order = np.argsort(plots.time, kind="stable")
    return S, plots.take(order), truth[order]


def _feed_by_revolution(S, plots, config):
    loop = MuDecaLoop(S, "gls", config)
    labels = np.full(len(plots), -1, dtype=np.int64)
    rev = np.floor((plots.time - 0.7) / 12.0)
    last_plot_time = []
    for k in np.unique(rev):
        idx = np.flatnonzero(rev == k)
        labels[idx] = loop.process(plots.take(idx))[0]
        on = labels[idx] >= 0
        if on.any():  # each track's state is at the time of the plot it took last
            rows = loop.tracks.rows_of(labels[idx][on])
            last_plot_time.append(np.abs(loop.tracks.last_update[rows] - plots.time[idx][on]))
    return loop.confirmed(labels), np.concatenate(last_plot_time)


def test_each_plot_of_a_revolution_is_used_at_its_own_time():
    """A 12 s radar, 300 m/s targets crossing its line of sight all around: a revolution's
    plots span 12 s, 3.6 km of flight.  The loop predicts each track to its own plot's
    time (the track's state is stamped with it: a loop that took a revolution, or a
    sector of it, as simultaneous would stamp them up to 6 s away), and keeps every target
    on one track.  (One radar alone would keep its tracks even then, each late by the
    same time every revolution; two radars would disagree by 300 m/s x 6 s, see the test
    above on the estimate.)"""
    from mudeca.bias.loop import LoopConfig

    S, plots, truth = _one_fast_radar()
    labels, dt = _feed_by_revolution(S, plots, LoopConfig())
    late = plots.time > 120.0
    assert dt.max() < 1e-9
    assert _accuracy(labels[late], truth[late]) >= 0.98
    assert np.unique(labels[labels >= 0]).size == 10
