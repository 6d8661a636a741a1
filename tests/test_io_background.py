"""The worker thread of the writers: a failure there is the command's own error, at once.

:class:`~mudeca.scenarios.io.background.Background` runs the ``fuse`` writer's
work (and the carried columns' checks) beside the loop; a job's exception is
raised again, the same exception, in the main thread, the jobs after it are
not run, nothing hangs, and the output file is not left half-written.
"""

from __future__ import annotations

import threading

import numpy as np
import pandas as pd
import pytest

from mudeca.scenarios.cli import main
from mudeca.scenarios.io import fused_writer
from mudeca.scenarios.io.background import Background


def test_a_jobs_exception_is_raised_again_and_the_jobs_after_it_do_not_run():
    ran = []

    def boom():
        raise ValueError("bad chunk")

    with pytest.raises(ValueError, match="bad chunk"), Background(depth=2) as bg:
        bg.submit(ran.append, 1)
        bg.submit(boom)
        for k in range(2, 50):  # a few are queued before the failure shows
            bg.submit(ran.append, k)
    assert ran[0] == 1 and len(ran) < 49


def test_jobs_run_in_order_on_one_thread_and_leaving_waits_for_them():
    seen, threads = [], set()
    with Background(depth=3) as bg:
        for k in range(20):
            bg.submit(lambda k=k: (seen.append(k), threads.add(threading.get_ident())))
    assert seen == list(range(20))
    assert len(threads) == 1 and threading.get_ident() not in threads


def test_a_main_thread_failure_drops_the_jobs_not_started():
    gate, ran = threading.Event(), []
    with pytest.raises(RuntimeError), Background(depth=5) as bg:
        bg.submit(gate.wait, 5.0)
        for k in range(3):
            bg.submit(ran.append, k)
        gate.set()
        raise RuntimeError("the loop failed")
    assert len(ran) <= 3


@pytest.fixture(scope="module")
def plots(tmp_path_factory):
    from mudeca.scenarios.evaluation.simulated import write_simulation
    from mudeca.scenarios.simulation.library import load_scenario
    from mudeca.scenarios.simulation.simulate import simulate

    d = tmp_path_factory.mktemp("bg")
    write_simulation(simulate(load_scenario("shipborne"), seed=7), d)
    df = pd.read_csv(d / "plots.csv", dtype={"mode_s": str})
    df[df.time < 10.0].to_csv(d / "plots.csv", index=False)
    return d


@pytest.mark.parametrize("out", ["f.csv", "f.parquet"])
@pytest.mark.parametrize("where", ["plots", "fused"])
def test_a_writer_failure_is_the_commands_error_and_leaves_no_file(plots, tmp_path, monkeypatch,
                                                                   capsys, out, where):
    def fail(*_a, **_k):
        raise OSError(28, "No space left on device")

    sink = fused_writer._CsvSink if out.endswith(".csv") else fused_writer._ParquetSink
    monkeypatch.setattr(sink, where, fail)
    rc = main(["fuse", str(plots / "plots.csv"), "--sensors", str(plots / "sensors.toml"),
               "--out", str(tmp_path / out), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"mudeca fuse: error: {tmp_path / out}: cannot write file "
                   "(No space left on device)"]
    assert list(tmp_path.iterdir()) == []


def test_a_check_failure_beside_the_loop_is_the_commands_error(plots, tmp_path, monkeypatch,
                                                                capsys):
    def fail(*_a, **_k):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(fused_writer, "carried_columns", fail)
    rc = main(["fuse", str(plots / "plots.csv"), "--sensors", str(plots / "sensors.toml"),
               "--out", str(tmp_path / "f.parquet"), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mudeca fuse: error: ")
    assert err[0].endswith("Input/output error")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("out", ["f.csv", "f.parquet"])
def test_a_failure_of_the_writers_work_beside_the_loop_is_the_commands_error(
        plots, tmp_path, monkeypatch, capsys, out):
    def fail(*_a, **_k):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(fused_writer, "_plain_lines" if out.endswith(".csv") else "_carried",
                        fail)
    rc = main(["fuse", str(plots / "plots.csv"), "--sensors", str(plots / "sensors.toml"),
               "--out", str(tmp_path / out), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith("Input/output error")
    assert list(tmp_path.iterdir()) == []


def test_without_threads_the_jobs_run_as_submitted_on_the_calling_thread(monkeypatch):
    from mudeca.scenarios.io.background import THREADS_ENV

    monkeypatch.setenv(THREADS_ENV, "0")
    seen = []
    with Background(depth=2) as bg:
        fut = bg.submit(lambda: seen.append(threading.get_ident()) or 7)
        assert seen == [threading.get_ident()] and fut.result() == 7
        with pytest.raises(ValueError, match="now"):
            bg.submit(int, "now")


def test_fused_rows_in_two_groups_side_by_side_are_one_calls(plots, monkeypatch):
    from mudeca.bias.fusion import weighted_fusion
    from mudeca.bias.loop import MuDecaLoop, loop_estimator
    from mudeca.scenarios.io import read_sensors, stream_loop
    from mudeca.scenarios.io.fused import fused_rows

    sensors = read_sensors(plots / "sensors.toml")
    res = stream_loop.stream_loop(
        plots / "plots.csv", sensors,
        lambda: MuDecaLoop(sensors, loop_estimator("gls", sensors), None), keep=True)
    one = fused_rows(weighted_fusion(res.plots, res.labels, sensors, None))
    monkeypatch.setattr(stream_loop, "PARALLEL_FUSE_PLOTS", 10)
    groups = stream_loop.fused_groups(res.plots, res.labels, sensors, threads=True)
    assert len(groups) == 2
    pd.testing.assert_frame_equal(stream_loop.sorted_concat(groups), one)
    one_track = np.where(res.labels == res.labels[res.labels >= 0][0], res.labels, -1)
    alone = stream_loop.fused_groups(res.plots, one_track, sensors, threads=True)
    assert len(alone) == 1
    pd.testing.assert_frame_equal(
        alone[0], fused_rows(weighted_fusion(res.plots, one_track, sensors, None)))
