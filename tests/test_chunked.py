"""Chunked registration (``mudeca estimate FILES... --chunk``; CONTRACT.md section 6, Scale-out).

Truth used here: the simulator's truth labels and noise-free plots give the
Cramer-Rao bound (:func:`~mudeca.scenarios.evaluation.truth.truth_crlb`) that
the chunked estimate is held to against a single run of the same data; a
single run, in-process chunks and local processes are the references the
Dask path is checked against bit for bit.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import warnings

import numpy as np
import pandas as pd
import pytest

from mudeca.bias.alignment import default_segment
from mudeca.bias.least_squares import BatchLeastSquares
from mudeca.bias.loop import LoopConfig, loop_estimator, run_loop
from mudeca.bias.model import active_slots
from mudeca.bias.protocol import AssociatedBatch
from mudeca.bias.relative import RankDeficientWarning
from mudeca.bias.solve import solve_normal
from mudeca.scenarios.cli import main
from mudeca.scenarios.cli_args import parse_duration
from mudeca.scenarios.evaluation.chunked import chunked_estimate
from mudeca.scenarios.evaluation.truth import truth_crlb, truth_labels
from mudeca.scenarios.io import read_history_csv, read_result_json
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.simulate import simulate

CLI = [sys.executable, "-m", "mudeca.scenarios.cli"]


def _four_chunks(plots, labels, sensors) -> float:
    """A chunk length of whole segments that cuts the span into exactly four chunks."""
    seg = default_segment(plots.time, plots.sensor, labels, len(sensors))
    span = float(plots.time.max() - plots.time.min())
    return (np.floor(span / 4 / seg) + 1) * seg


@pytest.mark.parametrize(("scenario", "seed", "estimator"),
                         [("dense", 1, "gls"), ("shipborne", 1, "ekf"), ("terminal", 2, "ekf")])
def test_four_chunks_equal_a_single_run_within_a_tenth_of_the_bound(scenario, seed, estimator):
    """Four chunks, each its own closed loop from chunk 0's estimate, combined by information:
    every component within 0.1 sqrt(CRLB) of the single run (the bound from the truth)."""
    sim = simulate(load_scenario(scenario), seed=seed)
    plots, sensors, cfg = sim.plot_arrays(), sim.sensors, LoopConfig()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficientWarning)
        single = run_loop(plots, sensors, loop_estimator(estimator, sensors, cfg), cfg,
                          fuse=False)
        res = chunked_estimate(plots, sensors, estimator, config=cfg,
                               chunk=_four_chunks(plots, single.labels, sensors))
    assert len(res.chunks) == 4
    slots = active_slots(sensors)
    sd = np.sqrt(np.diag(truth_crlb(sim)))[slots]
    diff = (res.estimate.vector[slots] - single.estimate.vector[slots]) / sd
    assert np.all(np.abs(diff) < 0.1), diff
    # the combination is information-weighted: its sigma is the single run's
    ratio = np.sqrt(np.diag(res.estimate.covariance)[slots]
                    / np.diag(single.estimate.covariance)[slots])
    np.testing.assert_allclose(ratio, 1.0, atol=0.05)
    assert res.plots_used == pytest.approx(int((single.labels >= 0).sum()), rel=0.01)
    assert len(res.history) == 4 and res.history[-1] is res.estimate


@pytest.fixture(scope="module")
def atc():
    sim = simulate(load_scenario("atc"), seed=3)
    return sim, sim.plot_arrays(), sim.sensors


def test_dask_and_local_processes_give_the_in_process_numbers_bit_for_bit(atc):
    """Where the chunks run changes nothing: the same chunks on a Dask cluster (two workers)
    and on two local processes give the in-process estimate, covariance and history exactly."""
    distributed = pytest.importorskip("distributed")
    _, plots, sensors = atc
    here = chunked_estimate(plots, sensors, "gls", chunk=60.0)
    procs = chunked_estimate(plots, sensors, "gls", chunk=60.0, workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        on_dask = chunked_estimate(plots, sensors, "gls", chunk=60.0, scheduler=client)
    assert len(here.chunks) == 4
    for other in (procs, on_dask):
        np.testing.assert_array_equal(other.estimate.vector, here.estimate.vector)
        np.testing.assert_array_equal(other.estimate.covariance, here.estimate.covariance)
        assert len(other.history) == len(here.history)
        for a, b in zip(other.history, here.history, strict=True):
            np.testing.assert_array_equal(a.vector, b.vector)


def test_information_gives_back_the_estimate(atc):
    """``BatchLeastSquares.information()``: its equations solve to the estimate and, for gls with
    segments, ``H^-1`` is the covariance; the equations of ls carry ``K`` (the sandwich)."""
    sim, plots, sensors = atc
    lab = truth_labels(sim)
    for weighting in ("gls", "ls"):
        est = BatchLeastSquares(sensors, weighting)
        order = np.argsort(plots.time, kind="stable")
        for idx in np.array_split(order, 6):
            est.update(AssociatedBatch.of(plots.take(idx), lab[idx]))
            est.estimate()
        final = est.finalize()
        ne = est.information()
        sol, cov, det = solve_normal(ne)
        assert det.all()
        np.testing.assert_allclose(sol, final.vector[ne.slots], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(cov, final.covariance[np.ix_(ne.slots, ne.slots)],
                                   rtol=1e-7)
        assert (ne.K is not None) == (weighting == "ls")


@pytest.mark.parametrize(("text", "seconds"), [("900", 900.0), ("900s", 900.0),
                                               ("30min", 1800.0), ("1h", 3600.0),
                                               ("1.5h", 5400.0), ("2d", 172800.0)])
def test_durations(text, seconds):
    assert parse_duration(text) == seconds


@pytest.mark.parametrize("text", ["", "h", "1x", "-5", "0", "0s", "1 hour", "1e400"])
def test_bad_durations_are_refused(text):
    with pytest.raises(argparse.ArgumentTypeError):
        parse_duration(text)


@pytest.fixture(scope="module")
def files(tmp_path_factory, atc):
    """atc's plots as one file, and split by radar into two files overlapping in time."""
    from mudeca.scenarios.evaluation.simulated import write_simulation

    sim = atc[0]
    d = tmp_path_factory.mktemp("atc")
    write_simulation(sim, d)
    df = pd.read_csv(d / "plots.csv")
    first = df["sensor"] == df["sensor"].iloc[0]
    df[first].to_csv(d / "a.csv", index=False)
    df[~first].to_csv(d / "b.csv", index=False)
    return d


def _run(capsys, *args):
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("chunk", [None, "1min"])
def test_several_files_give_what_one_concatenated_file_gives(files, tmp_path, capsys, chunk):
    d = files
    extra = [] if chunk is None else ["--chunk", chunk]
    rc, _, err = _run(capsys, "estimate", d / "plots.csv", "--sensors", d / "sensors.toml",
                      "--out", tmp_path / "one.json", "--history", tmp_path / "one.csv", *extra)
    assert rc == 0, err
    rc, out, err = _run(capsys, "estimate", d / "b.csv", d / "a.csv", "--sensors",
                        d / "sensors.toml", "--out", tmp_path / "two.json",
                        "--history", tmp_path / "two.csv", *extra)
    assert rc == 0, err
    assert read_result_json(tmp_path / "one.json") == read_result_json(tmp_path / "two.json")
    h1, h2 = read_history_csv(tmp_path / "one.csv"), read_history_csv(tmp_path / "two.csv")
    pd.testing.assert_frame_equal(h1, h2)
    if chunk is not None:
        # --history with chunks: the combined estimate at the end of each chunk (atc's last
        # instant, 240 s, joins the fourth chunk)
        assert "4 chunks of 60 s" in out
        assert len(h2) == 4 and h2["time"].is_monotonic_increasing
        last = read_result_json(tmp_path / "two.json")["biases"]["PSR"]
        assert h2["range"].iloc[-1] == pytest.approx(last["range"], rel=1e-12)


def test_a_bad_row_in_the_second_file_names_that_file_and_line(files, tmp_path, capsys):
    d = files
    df = pd.read_csv(d / "b.csv")
    df.loc[4, "range"] = -1.0
    df.to_csv(tmp_path / "bad.csv", index=False)
    rc, _, err = _run(capsys, "estimate", d / "a.csv", tmp_path / "bad.csv", "--sensors",
                      d / "sensors.toml", "--out", tmp_path / "r.json", "--chunk", "60")
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "bad.csv" in lines[0] and "line 6" in lines[0], err
    assert not (tmp_path / "r.json").exists()


@pytest.mark.parametrize(("args", "needle"), [
    (["--chunk", "1x"], "expected a duration"),
    (["--chunk", "0"], "expected a positive duration"),
    (["--chunk", "60", "--estimator", "sliding"], "sliding weighs data by age"),
    (["--workers", "2"], "give --chunk"),
    (["--chunk", "60", "--associate-by", "truth_id"], "--associate-by takes one plots file"),
])
def test_bad_chunk_arguments_exit_2_with_one_line(files, tmp_path, args, needle):
    d = files
    r = subprocess.run([*CLI, "estimate", str(d / "plots.csv"), "--sensors",
                        str(d / "sensors.toml"), "--out", str(tmp_path / "r.json"), *args],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_without_a_scheduler_nothing_imports_dask(files, tmp_path):
    """Dask is optional: chunks in this process or on local processes never import it."""
    d = files
    code = (
        "import sys\n"
        "from mudeca.scenarios.cli import main\n"
        f"args = ['estimate', {str(d / 'plots.csv')!r}, '--sensors', "
        f"{str(d / 'sensors.toml')!r}, '--out', {str(tmp_path / 'r.json')!r}, '--chunk', '60']\n"
        "assert main(args) == 0\n"
        "assert main(args + ['--workers', '2']) == 0\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed'))\n"
        "print('DASK', bad)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "DASK []" in r.stdout, r.stdout


@pytest.mark.slow
def test_cli_on_a_local_dask_cluster_of_processes_writes_the_in_process_result(files, tmp_path):
    """``--scheduler local --workers 2``: worker processes (the jobs pickled as to a real
    cluster) write the result.json and history of the chunks run in this process, byte for
    byte."""
    pytest.importorskip("distributed")
    d = files
    base = [*CLI, "estimate", str(d / "plots.csv"), "--sensors", str(d / "sensors.toml"),
            "--chunk", "1min"]
    for name, extra in (("here", []), ("dask", ["--scheduler", "local", "--workers", "2"])):
        r = subprocess.run([*base, "--out", str(tmp_path / f"{name}.json"), "--history",
                            str(tmp_path / f"{name}.csv"), *extra],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
    assert "on 2 Dask workers" in r.stdout
    for ext in ("json", "csv"):
        assert (tmp_path / f"here.{ext}").read_bytes() == (tmp_path / f"dask.{ext}").read_bytes()


@pytest.mark.parametrize("weighting", ["gls", "ls"])
def test_the_information_of_two_halves_adds_up_to_the_whole(atc, weighting):
    """The combination itself: two estimators on the two halves of the truth-labelled plots
    (one segment grid, cut at a segment boundary), their ``information()`` added, give the
    estimator on all of them (to linearisation, 1e-3 sigma), covariance included (ls: the
    sandwich with the summed ``K``)."""
    from mudeca.scenarios.evaluation.chunked import combine

    sim, plots, sensors = atc
    lab = truth_labels(sim)
    order = np.argsort(plots.time, kind="stable")
    ps, lab = plots.take(order), lab[order]
    seg = default_segment(ps.time, ps.sensor, lab, len(sensors))
    t0 = float(ps.time[0])
    cut = int(np.searchsorted(ps.time, t0 + 40 * seg - 1e-9))

    def fed(idx):
        est = BatchLeastSquares(sensors, weighting, max_gap=seg, origin=t0)
        est.update(AssociatedBatch.of(ps.take(idx), lab[idx]))
        return est

    whole = fed(np.arange(len(ps)))
    want = whole.finalize()
    halves = [fed(np.arange(cut)), fed(np.arange(cut, len(ps)))]
    for h in halves:
        h.finalize()
    got = combine([h.information() for h in halves], sensors)
    slots = active_slots(sensors)
    sd = np.sqrt(np.diag(want.covariance)[slots])
    np.testing.assert_allclose((got.vector[slots] - want.vector[slots]) / sd, 0.0, atol=1e-3)
    np.testing.assert_allclose(np.sqrt(np.diag(got.covariance)[slots]), sd, rtol=1e-3)


def test_a_chunk_is_fed_as_the_command_line_feeds_a_single_run(tmp_path, capsys):
    """Rotating radars: a batch's end ends a sector, so a chunk's loop must meet the same
    batch edges as ``mudeca estimate``'s streaming single run (the reader's time grid).
    Fed that way, the whole recording as one "chunk" gives the command line's answer."""
    from mudeca.scenarios.evaluation.chunked import stream_grid_loop
    from mudeca.scenarios.evaluation.simulated import write_simulation

    sim = simulate(load_scenario("terminal"), seed=2)
    write_simulation(sim, tmp_path)
    rc, _, err = _run(capsys, "estimate", tmp_path / "plots.csv", "--sensors",
                      tmp_path / "sensors.toml", "--out", tmp_path / "one.json")
    assert rc == 0, err
    cli = read_result_json(tmp_path / "one.json")["biases"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, est = stream_grid_loop(sim.plot_arrays(), sim.sensors,
                                  loop_estimator("gls", sim.sensors))
        whole = run_loop(sim.plot_arrays(), sim.sensors, "gls", fuse=False).estimate
    mine, other = est.to_dict(sim.sensors), whole.to_dict(sim.sensors)
    moved = 0.0
    for s in sim.sensors:
        for c in s.components if not s.reference else ():
            sd = mine[s.id]["sigma"][c]
            assert mine[s.id][c] == pytest.approx(cli[s.id][c], abs=1e-6 * sd), (s.id, c)
            moved = max(moved, abs(other[s.id][c] - cli[s.id][c]) / sd)
    assert moved > 1e-6  # fed whole, the sectors are cut elsewhere: the test can tell



def test_ekf_tracks_a_boundary_cuts_are_stitched_and_filtered_whole():
    """The ekf's estimate sums its tracks' filters, and a filter restarted at a boundary is
    another filter (2-D radars: the target's altitude is hardly observed).  On the truth's
    labels (rotating 2-D radars, 4 chunks with their lead-ins), the chunks' inner tracks and
    their edge tracks stitched and filtered once give the single ekf to rounding; summing
    each chunk's tracks after its lead-in (the information at its start subtracted) does not."""
    from dataclasses import replace

    from mudeca.scenarios.evaluation.chunk_tracks import edge_information, floored, stitch
    from mudeca.scenarios.evaluation.chunked import (
        _OwnSpan,
        _summed,
        chunk_cuts,
        combine,
        default_lead_in,
        estimate_information,
    )

    sim = simulate(load_scenario("terminal"), seed=0)
    sensors, slots = sim.sensors, active_slots(sim.sensors)
    order = np.argsort(sim.plot_arrays().time, kind="stable")
    ps, lab = sim.plot_arrays().take(order), truth_labels(sim)[order]
    ps = replace(ps, row=np.arange(len(ps)))  # (edge plots are named by their place)
    t = ps.time
    cuts = chunk_cuts(t, (t[-1] - t[0]) / 4 + 1e-6)
    los = [int(np.searchsorted(t, t[a] - default_lead_in(sensors))) for a in cuts[:-1]]

    def ekf():
        return loop_estimator("ekf", sensors)

    def fed(est, lo, hi):
        for idx in np.array_split(np.arange(lo, hi), 10):
            est.update(AssociatedBatch.of(ps.take(idx), lab[idx]))
            est.estimate()
        return est

    one = fed(ekf(), 0, len(ps))
    want = one.finalize()
    inner, pieces, before = [], [], []
    for k, (a, b) in enumerate(zip(cuts[:-1], cuts[1:], strict=True)):
        tail = t[los[k + 1]] if k + 1 < len(los) else np.inf
        own = fed(_OwnSpan(ekf(), t[a], None, tail), los[k], b)
        own.finalize()
        inner.append(own.information())
        pieces.append(own.edges())
        # before: the filters' information at the chunk's start subtracted
        e = fed(ekf(), los[k], a)
        at_start = estimate_information(e.estimate(), slots)
        ne = estimate_information(fed(e, a, b).finalize(), slots)
        if a > los[k]:
            ne.H, ne.g = ne.H - at_start.H, ne.g - at_start.g
        before.append(ne)
    assert all(p.index.size for p in pieces)  # every chunk has tracks a boundary cuts
    edges = edge_information(ps, stitch(pieces, cuts, len(ps)), cuts, ekf)
    got = combine([floored(_summed([*inner, edges[-1]], sensors), one.information_floor)],
                  sensors)
    sd = np.sqrt(np.diag(truth_crlb(sim)))[slots]
    np.testing.assert_allclose((got.vector[slots] - want.vector[slots]) / sd, 0.0, atol=1e-6)
    np.testing.assert_allclose(np.diag(got.covariance)[slots], np.diag(want.covariance)[slots],
                               rtol=1e-6)
    old = combine(before, sensors)
    assert np.abs((old.vector[slots] - want.vector[slots]) / sd).max() > 0.1  # it can tell


def test_a_chunks_loop_updates_on_the_single_runs_grid():
    """``LoopConfig.update_origin``: a loop over a later span given the whole run's first scan
    (``LoopResult.update_origin``) updates its estimator when the whole run does (rotating
    radars, sectors closer than the update interval); from its own first scan it does not."""
    from mudeca.scenarios.evaluation.chunked import _stream

    sim = simulate(load_scenario("terminal"), seed=0)
    ps, sensors = sim.plot_arrays(), sim.sensors

    class Times:
        def __init__(self):
            self.inner, self.name, self.sensors = loop_estimator("gls", sensors), "gls", sensors
            self.times = []

        def update(self, batch):
            self.times.append(batch.time)
            self.inner.update(batch)

        def estimate(self):
            return self.inner.estimate()

        def finalize(self):
            return self.inner.finalize()

        def reset(self):
            self.inner.reset()

    whole = Times()
    res = _stream(ps, sensors, whole, None)
    assert res.update_origin == pytest.approx(float(ps.time.min()), abs=1.0)
    later = np.flatnonzero(ps.time >= 400.0)
    common = {}
    for origin in (None, res.update_origin):
        part = Times()
        _stream(ps.take(later), sensors, part, LoopConfig(update_origin=origin))
        a, b = np.array(whole.times), np.array(part.times)
        a, b = a[a > 460.0], b[b > 460.0]  # (after the part's tracks have started)
        common[origin] = (np.intersect1d(a, b).size, a.size, b.size)
    n, na, nb = common[res.update_origin]
    assert n == na == nb > 400
    assert common[None][0] < 0.97 * na
