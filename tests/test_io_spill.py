"""``fuse`` on a long recording keeps its per-plot results on disk (scenarios/io/plot_spill.py,
scenarios/io/spilled_fusion.py): the written table must be the one the in-memory path writes,
to the byte, and the temporary files must go."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import mudeca.scenarios.io.fused_writer as fused_writer
import mudeca.scenarios.io.plot_spill as plot_spill
import mudeca.scenarios.io.spilled_fusion as spilled_fusion
import mudeca.scenarios.io.stream_loop as stream_loop
from mudeca.scenarios.cli import main
from mudeca.scenarios.io.plot_stream import CHUNK_ROWS_ENV
from mudeca.scenarios.io.spilled_fusion import exact_median


@pytest.mark.parametrize("n", [1, 2, 3, 10, 11, 1000, 1001])
def test_exact_median_is_numpys(tmp_path, n):
    rng = np.random.default_rng(n)
    for v in (rng.uniform(1e-6, 1e3, n),  # spread over many exponents
              4.8 + rng.normal(0.0, 1e-9, n) ** 2,  # all in one narrow bin
              rng.choice([4.0, 4.8, 5.0], n)):  # ties across the middle
        p = tmp_path / "v"
        v.astype(np.float64).tofile(p)
        assert exact_median(str(p)) == float(np.median(v))
    (tmp_path / "none").write_bytes(b"")
    assert np.isnan(exact_median(str(tmp_path / "none")))


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """A 3-D pair at 0.1 s (shipborne, 20 s) and a rotating 2-D pair with clutter and SSR
    altitudes (terminal)."""
    from mudeca.scenarios.evaluation.simulated import write_simulation
    from mudeca.scenarios.simulation.library import load_scenario
    from mudeca.scenarios.simulation.simulate import simulate

    out = {}
    for name, seed, until in (("shipborne", 7, 20.0), ("terminal", 3, None)):
        d = tmp_path_factory.mktemp(name)
        write_simulation(simulate(load_scenario(name), seed=seed), d)
        if until is not None:
            df = pd.read_csv(d / "plots.csv", dtype={"mode_s": str})
            df[df.time < until].to_csv(d / "plots.csv", index=False)
        out[name] = d
    return out


def _fuse(src: Path, sensors: Path, out: Path, spill: bool, monkeypatch) -> None:
    monkeypatch.setattr(stream_loop, "SPILL_PLOTS", 0 if spill else 10**12)
    assert main(["fuse", str(src), "--sensors", str(sensors), "--out", str(out),
                 "--quiet"]) == 0


def _small_pieces(monkeypatch, tmp_path):
    """Chunks, slices, run blocks, fusion groups and fused parts far smaller than the data,
    so that every boundary is crossed; temporary files in a folder of the test's."""
    monkeypatch.setenv(CHUNK_ROWS_ENV, "1500")
    monkeypatch.setattr(plot_spill, "SLICE_PLOTS", 700)
    monkeypatch.setattr(spilled_fusion, "SLICE_PLOTS", 700)
    monkeypatch.setattr(spilled_fusion, "RUN_BLOCK_ROWS", 37)
    monkeypatch.setattr(spilled_fusion, "FUSE_GROUP_PLOTS", 400)
    monkeypatch.setattr(fused_writer, "FUSED_ROWS_PER_CHUNK", 999)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    return tmp


@pytest.mark.parametrize("name", ["shipborne", "terminal"])
def test_spilled_fuse_writes_the_in_memory_table_to_the_byte(recordings, tmp_path, monkeypatch,
                                                             name):
    d = recordings[name]
    tmp = _small_pieces(monkeypatch, tmp_path)
    used = []
    real = fused_writer.SpilledFusion

    def spy(*a, **k):
        used.append(real(*a, **k))
        return used[-1]

    monkeypatch.setattr(fused_writer, "SpilledFusion", spy)
    pd.read_csv(d / "plots.csv", dtype={"mode_s": str}).to_parquet(tmp_path / "p.parquet",
                                                                   index=False)
    # each reader and each writer, across the two cases
    pairs = ((("plots.csv", "csv"), ("p.parquet", "parquet")) if name == "terminal" else
             (("plots.csv", "parquet"), ("p.parquet", "csv")))
    for src_name, ext in pairs:
        src = d / src_name if src_name == "plots.csv" else tmp_path / src_name
        _fuse(src, d / "sensors.toml", tmp_path / f"mem.{ext}", False, monkeypatch)
        assert not used
        _fuse(src, d / "sensors.toml", tmp_path / f"disk.{ext}", True, monkeypatch)
        assert len(used) == 1 and len(used.pop()._runs) >= 3  # runs to merge
        assert (tmp_path / f"disk.{ext}").read_bytes() == \
            (tmp_path / f"mem.{ext}").read_bytes(), (src.name, ext)
        assert not list(tmp.iterdir())  # the temporary files are gone


def test_spilled_fuse_of_a_table_out_of_time_order(recordings, tmp_path, monkeypatch,
                                                   capsys):
    """Read whole (the plots far out of time order): on disk as well, the same table."""
    d = recordings["terminal"]
    tmp = _small_pieces(monkeypatch, tmp_path)
    df = pd.read_csv(d / "plots.csv", dtype={"mode_s": str})
    df.iloc[::-1].to_csv(tmp_path / "rev.csv", index=False)
    for spill in (False, True):
        _fuse(tmp_path / "rev.csv", d / "sensors.toml", tmp_path / f"{spill}.csv", spill,
              monkeypatch)
        assert "out of time order, so the whole table was read" in capsys.readouterr().err
    assert (tmp_path / "True.csv").read_bytes() == (tmp_path / "False.csv").read_bytes()
    assert not list(tmp.iterdir())


def test_spilled_fuse_that_fails_leaves_no_files(recordings, tmp_path, monkeypatch, capsys):
    d = recordings["terminal"]
    tmp = _small_pieces(monkeypatch, tmp_path)
    df = pd.read_csv(d / "plots.csv", dtype={"mode_s": str})
    df.loc[len(df) - 10, "sensor"] = "NOPE"  # a bad row in a late chunk
    df.to_csv(tmp_path / "bad.csv", index=False)
    monkeypatch.setattr(stream_loop, "SPILL_PLOTS", 0)
    assert main(["fuse", str(tmp_path / "bad.csv"), "--sensors", str(d / "sensors.toml"),
                 "--out", str(tmp_path / "o.csv"), "--quiet"]) == 2
    assert "NOPE" in capsys.readouterr().err
    assert not (tmp_path / "o.csv").exists() and not list(tmp.iterdir())


def test_estimate_counts_the_plots_and_tracks_fuse_keeps_under_clutter(recordings):
    """``estimate`` folds its per-track counts as tracks are deleted (clutter starts many that
    never confirm): the plots used and confirmed tracks are those of the kept labels."""
    from mudeca.bias.loop import MuDecaLoop, loop_estimator
    from mudeca.scenarios.io.sensors import read_sensors

    d = recordings["terminal"]
    sensors = read_sensors(d / "sensors.toml")

    def make():
        return MuDecaLoop(sensors, loop_estimator("gls", sensors), None)

    kept = stream_loop.stream_loop(d / "plots.csv", sensors, make, keep=True, rows=1500,
                                   seconds=60.0)
    counted = stream_loop.stream_loop(d / "plots.csv", sensors, make, rows=1500, seconds=60.0)
    good = kept.labels >= 0
    assert counted.used == kept.used == int(good.sum()) > 0
    assert counted.n_tracks == kept.n_tracks == np.unique(kept.labels[good]).size
