"""I/O that streams: a plots table read in chunks validates, runs and writes as read whole.

Chunk-wise reading (:func:`iter_plot_chunks`, forced to a few rows per chunk)
gives the same plots, the same rejected rows and the same one-line errors,
with the file's line numbers, as :func:`read_plots` on the whole file; the
streamed loop gives the same results whatever the chunk size, and unsorted
plots are handled by the documented rule; the chunked ``fuse`` writer gives
the whole-table writer's bytes (CSV) and table (Parquet); ``--quiet`` and a
non-terminal stderr draw no progress bar.
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mudeca.bias.loop import MuDecaLoop, loop_estimator, run_loop
from mudeca.scenarios.cli import main
from mudeca.scenarios.io import fused_table, read_plots, read_sensors, write_plots
from mudeca.scenarios.io.csv_text import frame_csv
from mudeca.scenarios.io.errors import InputError, InputWarning
from mudeca.scenarios.io.plot_stream import CHUNK_ROWS_ENV, iter_plot_chunks
from mudeca.scenarios.io.progress import progress_bar
from mudeca.scenarios.io.stream_loop import stream_loop
from mudeca.scenarios.io.time_batches import OutOfOrder, TimeBatcher
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import SensorSet, make_sensor

SIG3 = {"range": 10.0, "azimuth": 0.1, "elevation": 0.1}
SIG2 = {"range": 10.0, "azimuth": 0.1}
HEADER = "time,sensor,range,azimuth,elevation,altitude,note"
CLI = [sys.executable, "-m", "mudeca.scenarios.cli"]


@pytest.fixture
def sensors() -> SensorSet:
    return SensorSet((
        make_sensor("R1", position=(0, 0, 0), sigma=SIG3, reference=True),
        make_sensor("R2", position=(1e5, 0, 0), sigma=SIG3),
        make_sensor("1", position=(0, 1e5, 0), sigma=SIG2, measures=("range", "azimuth")),
    ))


def _write(tmp_path: Path, text: str | bytes, name: str = "plots.csv") -> Path:
    p = tmp_path / name
    p.write_bytes(text.encode() if isinstance(text, str) else text)
    return p


def _whole(path, sensors, **kw):
    """read_plots' answer: (time, sensor, z, row, rejected, labels) or the error message."""
    try:
        t = read_plots(path, sensors, **kw)
    except InputError as err:
        return str(err)
    a = t.arrays
    return (a.time, a.sensor, a.z, a.row, t.rejected,
            None if t.labels is None else t.labels)


def _chunked(path, sensors, rows, **kw):
    try:
        parts = list(iter_plot_chunks(path, sensors, rows=rows, **kw))
    except InputError as err:
        return str(err)
    cat = np.concatenate
    labels = None if parts[0].labels is None else cat([p.labels for p in parts])
    return (cat([p.arrays.time for p in parts]), cat([p.arrays.sensor for p in parts]),
            cat([p.arrays.z for p in parts]), cat([p.arrays.row for p in parts]),
            [r for p in parts for r in p.rejected], labels)


def _same(a, b) -> None:
    if isinstance(a, str) or isinstance(b, str):
        assert a == b
        return
    for x, y in zip(a[:4], b[:4], strict=True):
        np.testing.assert_array_equal(x, y)
    assert a[4] == b[4]
    if a[5] is None or b[5] is None:
        assert a[5] is None and b[5] is None
    else:
        np.testing.assert_array_equal(a[5], b[5])


GOOD = ["5.0,R1,1000,10,1,,a", "2.0,R2,1000,10,1,,b", "3.0,R1,2000,20,2,,c",
        "1.0,R1,3000,30,3,,d", "4.0,1,1500,40,,,e", "6.0,R2,1200,50,2,,f",
        "7.0,R1,1300,60,2,120,g", "8.0,R2,1400,70,2,,h"]

CASES = {
    "clean": GOOD,
    "bad range late": [*GOOD, "9.0,R1,-5,20,2,,x"],
    "unknown sensor": [*GOOD[:5], "9.0,R9,1000,20,2,,x", *GOOD[5:]],
    "NA strings": [*GOOD[:3], "9.0,R1,NA,20,2,,x", "9.5,R2,1000,nan,2,,y", *GOOD[3:]],
    "duplicate across chunks": [*GOOD, GOOD[1]],
    "duplicate twice": [GOOD[0], *GOOD, GOOD[0]],
    "numbers typed apart": [*GOOD, "5,R1,1000,10,1,,a"],
    "blank lines": [GOOD[0], "", "", *GOOD[1:4], "", "9.0,R1,-1,1,1,,z", *GOOD[4:]],
    "quoted newline": [GOOD[0], '2.5,R1,1000,10,1,,"two\nlines"', *GOOD[1:],
                       "9.0,R1,0,1,1,,q"],
    "text in numbers": [*GOOD[:6], "9.0,R1,abc,1,1,,z", *GOOD[6:]],
    "elevation out of range": [*GOOD, "9.0,R2,1000,1,91,,z"],
    "every row bad": ["1.0,R1,-1,1,1,,a", "2.0,R1,-2,1,1,,b", "3.0,R1,-3,1,1,,c"],
    "ragged row late": [*GOOD, "9.0,R1,1000,1,1,,z,extra"],
}


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("skip", [False, True])
def test_chunks_validate_as_the_whole_file(tmp_path, sensors, name, skip):
    p = _write(tmp_path, "\n".join([HEADER, *CASES[name]]) + "\n")
    whole = _whole(p, sensors, skip_invalid=skip)
    for rows in (1, 2, 3, 5, 1000):
        _same(_chunked(p, sensors, rows, skip_invalid=skip), whole)


@pytest.mark.parametrize("name", [*CASES, "duplicate far behind"])
@pytest.mark.parametrize("skip", [False, True])
def test_chunks_validate_as_the_whole_file_with_old_row_keys_on_disk(tmp_path, sensors,
                                                                     monkeypatch, name, skip):
    """The duplicate-row check's keys of rows far behind the table's time on disk
    (scenarios/io/timed_hashes.py, here after 1 s): the same answer."""
    import mudeca.scenarios.io.timed_hashes as timed_hashes

    monkeypatch.setattr(timed_hashes, "BLOCK_SECONDS", 1.0)
    monkeypatch.setattr(timed_hashes, "KEEP_SECONDS", 0.0)
    # (far behind: lines 5 and 2 again 400 s on, several 4 kB pieces of CSV later)
    lines = CASES.get(name) or [*GOOD, *[f"{t}.5,R2,1000,10,1,,z" for t in range(10, 410)],
                                GOOD[3], GOOD[0]]
    p = _write(tmp_path, "\n".join([HEADER, *lines]) + "\n")
    whole = _whole(p, sensors, skip_invalid=skip)
    for rows in (1, 2, 3, 5, 1000):
        _same(_chunked(p, sensors, rows, skip_invalid=skip), whole)
    if name == "duplicate far behind":
        assert len(list(iter_plot_chunks(p, sensors, rows=1, skip_invalid=True))) > 2
        assert ("line 410: duplicate of line 5" in whole if isinstance(whole, str)
                else [r["row"] for r in whole[4]] == [410, 411])


def test_timed_hashes_answer_as_one_set_of_every_key(monkeypatch):
    import mudeca.scenarios.io.timed_hashes as timed_hashes
    from mudeca.scenarios.io.plot_chunks import SeenHashes

    monkeypatch.setattr(timed_hashes, "BLOCK_SECONDS", 10.0)
    monkeypatch.setattr(timed_hashes, "KEEP_SECONDS", 30.0)
    rng = np.random.default_rng(4)
    keys = rng.integers(0, 50, size=(4000, 2)).astype(np.uint64)  # many repeats
    times = np.where(rng.random(4000) < 0.05, np.nan, np.floor(np.arange(4000) / 10.0))
    times[rng.random(4000) < 0.02] = 1e300  # far-off times
    timed, one = timed_hashes.TimedHashes(SeenHashes), SeenHashes()
    # a key's time is its first copy's (a repeated row repeats its time)
    first_time: dict[tuple[int, int], float] = {}
    for a in range(0, 4000, 100):
        h1, h2 = keys[a:a + 100, 0], keys[a:a + 100, 1].astype(np.uint32)
        t = np.array([first_time.setdefault((int(x), int(y)), tt) for x, y, tt in
                      zip(h1, h2, times[a:a + 100], strict=True)])
        line = np.arange(a, a + 100, dtype=np.int64)
        got, want = timed.lookup(h1, h2, t), one.lookup(h1, h2)
        np.testing.assert_array_equal(got, want)
        _, first = np.unique(np.stack([h1, h2.astype(np.uint64)], 1), axis=0, return_index=True)
        new = np.zeros(100, bool)
        new[first] = True
        new &= want < 0
        timed.add(h1[new], h2[new], line[new], t[new])
        one.add(h1[new], h2[new], line[new])
    assert timed._disk  # blocks went to disk
    timed.close()


def test_chunks_validate_as_the_whole_file_in_parquet(tmp_path, sensors):
    df = pd.read_csv(io.StringIO("\n".join([HEADER, *CASES["bad range late"], GOOD[2]])))
    df["plot_id"] = np.arange(len(df)) * 10
    df.loc[7, "plot_id"] = 20  # the plot_id of line 4 again, in a later chunk
    p = tmp_path / "plots.parquet"
    df.to_parquet(p, index=False)
    for skip in (False, True):
        whole = _whole(p, sensors, skip_invalid=skip)
        assert isinstance(whole, str) and "line 9: duplicate plot_id 20 (first at line 4)" in whole
        for rows in (1, 3, 4):
            _same(_chunked(p, sensors, rows, skip_invalid=skip), whole)
    df.drop(columns="plot_id").to_parquet(p, index=False)  # line 11 repeats line 4
    whole = _whole(p, sensors, skip_invalid=True)
    assert [r["row"] for r in whole[4]] == [10, 11]
    assert "duplicate of line 4" in whole[4][1]["reason"]
    for rows in (1, 3, 4):
        _same(_chunked(p, sensors, rows, skip_invalid=True), whole)


@pytest.mark.parametrize("repeat", [0, 3, 6])
def test_consecutive_plot_ids_repeated_in_a_later_chunk(tmp_path, sensors, repeat):
    rows = [f"{r},{k}" for k, r in enumerate(GOOD)] + [f"9.0,R1,1000,20,2,,z,{repeat}"]
    p = _write(tmp_path, "\n".join([HEADER + ",plot_id", *rows]) + "\n")
    whole = _whole(p, sensors)
    assert whole == f"{p}: line 10: duplicate plot_id {repeat} (first at line {repeat + 2})"
    for n in (1, 2, 3, 4):
        _same(_chunked(p, sensors, n), whole)
    ok = _write(tmp_path, "\n".join([HEADER + ",plot_id", *rows[:-1], "9.0,R1,1,2,2,,z,8"])
                + "\n", "ok.csv")
    for n in (1, 3):
        _same(_chunked(ok, sensors, n), _whole(ok, sensors))


def test_error_lines_are_the_files_across_chunk_boundaries(tmp_path, sensors):
    rows = [*GOOD, "", *GOOD[:0], "9.0,R1,2000,20,2,,late", "10.0,R1,0,20,2,,bad"]
    p = _write(tmp_path, "\n".join([HEADER, *rows]) + "\n")
    for n in (1, 2, 4, 7):
        with pytest.raises(InputError) as err:
            list(iter_plot_chunks(p, sensors, rows=n))
        assert str(err.value) == f"{p}: line 12: range must be > 0 (got 0.0)"
        assert err.value.line == 12
        rejected = [r for c in iter_plot_chunks(p, sensors, rows=n, skip_invalid=True)
                    for r in c.rejected]
        assert rejected == [{"row": 12, "reason": "range must be > 0 (got 0.0)"}]


def test_labels_are_text_and_coded_over_the_whole_file(tmp_path, sensors):
    rows = [f"{k}.0,R{1 + k % 2},{1000 + k},{k},1,,{lab}" for k, lab in
            enumerate(["4e5000", "5e5000", "4e5000", "007", "7", "5e5000", "007"])]
    p = _write(tmp_path, "\n".join([HEADER.replace("note", "address"), *rows]) + "\n")
    whole = _whole(p, sensors, label_column="address")
    np.testing.assert_array_equal(whole[5], [0, 1, 0, 2, 3, 1, 2])
    for n in (1, 2, 3):
        _same(_chunked(p, sensors, n, label_column="address"), whole)


def test_time_batcher_hands_on_in_time_order_and_refuses_late_plots():
    def plots(t):
        t = np.asarray(t, dtype=float)
        return PlotArrays(t, np.zeros(len(t), np.int64), np.ones((len(t), 3)),
                          np.full(len(t), np.nan), np.arange(len(t), dtype=np.int64) + 2)

    b = TimeBatcher(10.0, lag=10.0)
    out = b.add(plots([3.0, 1.0, 12.0]), np.arange(3))  # 3 before 1: within the lag
    assert out == []
    out = b.add(plots([25.0, 11.0]), np.arange(3, 5))
    assert [x[0].time.tolist() for x in out] == [[1.0, 3.0]]
    with pytest.raises(OutOfOrder):
        b.add(plots([9.0]), np.arange(5, 6))  # before the end of a batch handed on
    rest = b.finish()
    assert [x[0].time.tolist() for x in rest] == [[11.0, 12.0], [25.0]]


# ----------------------------------------------------------------------------- the loop


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    from mudeca.scenarios.evaluation.simulated import write_simulation
    from mudeca.scenarios.simulation.library import load_scenario
    from mudeca.scenarios.simulation.simulate import simulate

    d = tmp_path_factory.mktemp("stream")
    sim = simulate(load_scenario("shipborne"), seed=7)
    write_simulation(sim, d)
    df = pd.read_csv(d / "plots.csv", dtype={"mode_s": str})
    df = df[df.time < 30.0]  # half the run keeps the tests fast
    df.to_csv(d / "plots.csv", index=False)
    return d


def _loop_factory(sensors):
    def make():
        return MuDecaLoop(sensors, loop_estimator("gls", sensors), None)
    return make


def _arrays(res):
    return res.labels, res.plots.z, res.estimate.matrix


def test_streamed_loop_is_the_same_whatever_the_chunks(sim):
    sensors = read_sensors(sim / "sensors.toml")
    make = _loop_factory(sensors)
    ref = stream_loop(sim / "plots.csv", sensors, make, keep=True, seconds=5.0)
    for rows in (97, 1000):
        res = stream_loop(sim / "plots.csv", sensors, make, keep=True, rows=rows, seconds=5.0)
        for x, y in zip(_arrays(res), _arrays(ref), strict=True):
            np.testing.assert_array_equal(x, y)
        assert res.used == ref.used and res.n_tracks == ref.n_tracks
    counted = stream_loop(sim / "plots.csv", sensors, make, rows=97, seconds=5.0)
    assert (counted.used, counted.n_tracks) == (ref.used, ref.n_tracks)
    np.testing.assert_array_equal(counted.estimate.matrix, ref.estimate.matrix)


def test_one_batch_is_the_whole_table_loop(sim):
    sensors = read_sensors(sim / "sensors.toml")
    table = read_plots(sim / "plots.csv", sensors)
    whole = run_loop(table.arrays, sensors, loop_estimator("gls", sensors))
    res = stream_loop(sim / "plots.csv", sensors, _loop_factory(sensors), keep=True, rows=211)
    np.testing.assert_array_equal(res.labels, whole.labels)
    np.testing.assert_array_equal(res.plots.z, whole.z_compensated)
    np.testing.assert_array_equal(res.estimate.matrix, whole.estimate.matrix)


def test_unsorted_plots_within_the_lag_stream_and_beyond_it_are_read_whole(sim, tmp_path):
    sensors = read_sensors(sim / "sensors.toml")
    make = _loop_factory(sensors)
    df = pd.read_csv(sim / "plots.csv", dtype={"mode_s": str})
    ref = stream_loop(sim / "plots.csv", sensors, make, keep=True, rows=300, seconds=5.0)
    # swapped within 2 s: streamed as it is, no note
    rng = np.random.default_rng(0)
    near = df.iloc[np.argsort(df.time.to_numpy() + rng.uniform(0, 2.0, len(df)), kind="stable")]
    near.to_csv(tmp_path / "near.csv", index=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputWarning)
        res = stream_loop(tmp_path / "near.csv", sensors, make, keep=True, rows=300,
                          seconds=5.0)
    assert not res.read_whole
    assert res.used == ref.used and res.n_tracks == ref.n_tracks
    np.testing.assert_allclose(res.estimate.matrix, ref.estimate.matrix, rtol=0, atol=1e-9)
    # reversed: read whole, with a note naming the first late line; the same estimate
    df.iloc[::-1].to_csv(tmp_path / "reversed.csv", index=False)
    with pytest.warns(InputWarning, match=r"reversed.csv: line \d+: .* out of time order, so "
                                          r"the whole table was read into memory"):
        res = stream_loop(tmp_path / "reversed.csv", sensors, make, keep=True, rows=300,
                          seconds=5.0)
    assert res.read_whole and res.used == ref.used and res.n_tracks == ref.n_tracks
    np.testing.assert_allclose(res.estimate.matrix, ref.estimate.matrix, rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- fuse output


def _fuse(sim, out: Path, monkeypatch, rows: int | None, *extra: str) -> None:
    if rows is None:
        monkeypatch.delenv(CHUNK_ROWS_ENV, raising=False)
    else:
        monkeypatch.setenv(CHUNK_ROWS_ENV, str(rows))
    assert main(["fuse", str(sim / "plots.csv"), "--sensors", str(sim / "sensors.toml"),
                 "--out", str(out), "--quiet", *extra]) == 0


def test_fuse_output_is_the_whole_table_writers_in_csv_and_parquet(sim, tmp_path, monkeypatch):
    sensors = read_sensors(sim / "sensors.toml")
    table = read_plots(sim / "plots.csv", sensors)
    whole = fused_table(table, run_loop(table.arrays, sensors, loop_estimator("gls", sensors)),
                        sensors)
    write_plots(whole, tmp_path / "whole.csv")
    write_plots(whole, tmp_path / "whole.parquet")
    for rows in (None, 173):
        _fuse(sim, tmp_path / "f.csv", monkeypatch, rows)
        _fuse(sim, tmp_path / "f.parquet", monkeypatch, rows)
        assert (tmp_path / "f.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
        got = pd.read_parquet(tmp_path / "f.parquet")
        pd.testing.assert_frame_equal(got, pd.read_parquet(tmp_path / "whole.parquet"))
        # the two formats hold the same table
        pd.testing.assert_frame_equal(
            pd.read_csv(tmp_path / "f.csv", dtype={"mode_s": str}, keep_default_na=False,
                        na_values=[""]),
            got.astype({"mode_s": object}), check_dtype=False)


def test_fuse_carries_columns_typed_as_over_the_whole_file(sim, tmp_path, monkeypatch):
    df = pd.read_csv(sim / "plots.csv", dtype=str, keep_default_na=False)
    n = len(df)
    late = np.arange(n) >= n - 50  # the last chunk differs from the others
    df["snr"] = np.where(late, "12.5", "12")  # int, then float: text over the file
    df["code"] = np.where(late, "007", "7")  # leading zeros: text
    df["q"] = np.where(late & (np.arange(n) % 2 == 0), "", "3")  # ints, then with gaps
    df["f"] = np.where(late, "2.5", "1.5")  # floats throughout: stays float
    df.to_csv(tmp_path / "p.csv", index=False)
    sensors = read_sensors(sim / "sensors.toml")
    table = read_plots(tmp_path / "p.csv", sensors)
    whole = fused_table(table, run_loop(table.arrays, sensors, loop_estimator("gls", sensors)),
                        sensors)
    write_plots(whole, tmp_path / "whole.parquet")
    write_plots(whole, tmp_path / "whole.csv")
    for rows in ("200", "1000000"):
        monkeypatch.setenv(CHUNK_ROWS_ENV, rows)
        for ext in ("parquet", "csv"):
            assert main(["fuse", str(tmp_path / "p.csv"), "--sensors", str(sim / "sensors.toml"),
                         "--out", str(tmp_path / f"f.{ext}"), "--quiet"]) == 0
        got = pd.read_parquet(tmp_path / "f.parquet")
        pd.testing.assert_frame_equal(got, pd.read_parquet(tmp_path / "whole.parquet"))
        assert (tmp_path / "f.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    assert pd.api.types.is_string_dtype(got["snr"]) and got["f"].dtype == np.float64
    assert str(got["q"].dtype) == "Int64"


def test_fuse_from_parquet_input_in_chunks(sim, tmp_path, monkeypatch):
    pd.read_csv(sim / "plots.csv", dtype={"mode_s": str}).to_parquet(tmp_path / "p.parquet",
                                                                     index=False)
    outs = {}
    for rows in (None, 250):
        monkeypatch.setenv(CHUNK_ROWS_ENV, str(rows or 10**9))
        for ext in ("csv", "parquet"):
            out = tmp_path / f"f{rows}.{ext}"
            assert main(["fuse", str(tmp_path / "p.parquet"), "--sensors",
                         str(sim / "sensors.toml"), "--out", str(out), "--quiet"]) == 0
            outs[rows, ext] = out
    assert outs[None, "csv"].read_bytes() == outs[250, "csv"].read_bytes()
    pd.testing.assert_frame_equal(pd.read_parquet(outs[None, "parquet"]),
                                  pd.read_parquet(outs[250, "parquet"]))


def test_fused_rows_by_groups_of_tracks_are_one_calls(sim):
    from mudeca.bias.fusion import weighted_fusion
    from mudeca.scenarios.io.fused import fused_rows
    from mudeca.scenarios.io.stream_loop import fused_frame

    sensors = read_sensors(sim / "sensors.toml")
    res = stream_loop(sim / "plots.csv", sensors, _loop_factory(sensors), keep=True)
    one = fused_rows(weighted_fusion(res.plots, res.labels, sensors, None))
    assert np.unique(res.labels[res.labels >= 0]).size >= 3
    for group in (1, 500, 10**9):
        pd.testing.assert_frame_equal(fused_frame(res.plots, res.labels, sensors, group), one)


def test_fast_csv_writer_writes_what_pandas_writes():
    rng = np.random.default_rng(1)
    n = 400
    f = rng.standard_normal(n) * 10.0 ** rng.integers(-30, 30, n)
    f[:6] = [np.nan, np.inf, -0.0, 1e16, 0.1, 123456789012345.0]
    df = pd.DataFrame({
        "kind": ["plot"] * n, "f": f, "g": rng.integers(-10**6, 10**6, n) * 1.0,
        "i": rng.integers(-5, 5, n), "I": pd.array([1, None] * (n // 2), dtype="Int64"),
        "o": pd.Series(["a,b", 'q"x', None, "plain"] * (n // 4), dtype=object),
        "s": pd.Series(["R1", None, "x\ny", "z"] * (n // 4), dtype="str"),
        "b": [True, False] * (n // 2),
    })
    assert frame_csv(df, header=True) == df.to_csv(index=False).encode()


# ----------------------------------------------------------------------------- progress


def test_quiet_and_non_terminal_stderr_draw_no_bar(sim, tmp_path):
    for quiet in ([], ["--quiet"]):
        r = subprocess.run([*CLI, "estimate", str(sim / "plots.csv"), "--sensors",
                            str(sim / "sensors.toml"), "--out", str(tmp_path / "r.json"),
                            *quiet], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        assert r.stderr == ""
        assert json.loads((tmp_path / "r.json").read_text())["plots_used"] > 0


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_terminal_gets_a_bar_unless_quiet():
    for quiet, drawn in ((False, True), (True, False)):
        stream = _Tty()
        with progress_bar(100, "read plots.csv", "B", quiet=quiet, stream=stream) as bar:
            bar.update(100)
        assert bool(stream.getvalue()) is drawn
    stream = io.StringIO()  # not a terminal
    with progress_bar(100, "read", "B", stream=stream) as bar:
        bar.update(100)
    assert stream.getvalue() == ""
