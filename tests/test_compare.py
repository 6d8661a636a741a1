"""``mudeca compare``: the Monte Carlo table, figures, and seeds that fix the numbers.

Truth: the same seeds must give identical numbers with one or two worker
processes, and on a (local) Dask cluster; the table's sqrt(CRLB) must equal the
bound computed directly from truth-associated plots.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from mudeca.scenarios.evaluation.compare import compare, summary_tables
from mudeca.scenarios.evaluation.truth import truth_crlb
from mudeca.scenarios.simulation.library import load_scenario
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.sensors import STRIDE


@pytest.fixture(scope="module")
def tables():
    scen = load_scenario("short_baseline")
    one, _ = compare(scen, 2, ["gls", "ekf"], workers=1, progress=False)
    two, extra = compare(scen, 2, ["gls", "ekf"], workers=2, progress=False)
    return scen, one, two, extra


@pytest.mark.slow
def test_same_seeds_same_numbers_whatever_the_workers(tables):
    _, one, two, _ = tables
    num = [c for c in one.columns if c not in ("seconds_per_run",) and one[c].dtype.kind == "f"]
    np.testing.assert_array_equal(one[num].to_numpy(), two[num].to_numpy())


@pytest.mark.slow
def test_a_dask_cluster_gives_the_same_table(tables):
    """``--scheduler``: the runs on a Dask distributed cluster (here a LocalCluster of two
    worker processes, so that the jobs are pickled as on a real cluster) give the table of
    local processes, bit for bit."""
    pytest.importorskip("distributed")
    scen, one, _, _ = tables
    dask_table, _ = compare(scen, 2, ["gls", "ekf"], workers=2, scheduler="local",
                            progress=False)
    num = [c for c in one.columns if c not in ("seconds_per_run",) and one[c].dtype.kind == "f"]
    np.testing.assert_array_equal(one[num].to_numpy(), dask_table[num].to_numpy())
    pd.testing.assert_frame_equal(one.drop(columns="seconds_per_run"),
                                  dask_table.drop(columns="seconds_per_run"))


def test_unreachable_scheduler_is_one_line(tmp_path):
    pytest.importorskip("distributed")
    r = subprocess.run([sys.executable, "-m", "mudeca.scenarios.cli", "compare", "short_baseline",
                        "--runs", "1", "--estimators", "gls", "--scheduler",
                        "tcp://127.0.0.1:9"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "--scheduler tcp://127.0.0.1:9" in r.stderr


@pytest.mark.slow
def test_table_columns_and_bound(tables):
    scen, one, _, extra = tables
    assert set(one.estimator) == {"gls", "ekf"}
    assert len(one) == 2 * 3  # estimators x components of the one non-reference radar
    sd = np.sqrt(np.diag(truth_crlb(simulate(scen, seed=0))))
    s = [k for k, x in enumerate(extra["sensors"]) if not x.reference][0]
    row = one[(one.estimator == "gls") & (one.component == "range")].iloc[0]
    assert row.sqrt_crlb == pytest.approx(sd[STRIDE * s])
    assert (one.anees_lo < one.anees_hi).all()
    assert one.association.between(0.9, 1.0).all()
    # the ekf's track filters: NIS pooled and against time; nothing for the batch estimator
    ekf, gls = one[one.estimator == "ekf"].iloc[0], one[one.estimator == "gls"].iloc[0]
    assert ekf.nis_lo < ekf.nis_expected < ekf.nis_hi and 0.0 <= ekf.nis_bins_inside <= 1.0
    assert np.isnan(gls.nis) and np.isnan(gls.nis_bins_inside)
    bins = extra["nis_t"]["ekf"]
    assert set(extra["nis_t"]) == {"ekf"} and (bins.n >= 30).all() and len(bins) > 80
    assert ekf.nis_bins_inside == pytest.approx(bins.inside.mean())


@pytest.mark.slow
def test_cli_compare_writes_table_and_figures(tmp_path):
    r = subprocess.run([sys.executable, "-m", "mudeca.scenarios.cli", "compare", "short_baseline",
                        "--runs", "2", "--estimators", "gls,ekf", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    t = pd.read_csv(tmp_path / "compare.csv")
    assert set(t.estimator) == {"gls", "ekf"}
    assert (tmp_path / "nis_time_ekf.png").stat().st_size > 0
    assert len(pd.read_csv(tmp_path / "nis_time_ekf.csv")) > 0
    assert (tmp_path / "rmse_S_range.png").stat().st_size > 0
    assert (tmp_path / "spread_S_azimuth.png").stat().st_size > 0
    # the printed tables fit 100 columns; "wrote" names every file written
    assert max(len(line) for line in r.stdout.splitlines()) <= 100
    written = sorted(p.name for p in tmp_path.iterdir())
    assert all(name in r.stdout for name in written), written
    bad = subprocess.run([sys.executable, "-m", "mudeca.scenarios.cli", "compare", "short_baseline",
                          "--runs", "2", "--estimators", "gls,nope"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "nope" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.slow
def test_ekf_consistent_in_the_closed_loop():
    """short_baseline, 30 runs of the closed loop: the ekf's bias ANEES and its track filters'
    pooled NIS (behind the loop's gate) inside their 95 % bands, RMSE near the bound."""
    table, extra = compare(load_scenario("short_baseline"), 30, ["ekf"], workers=2,
                           progress=False)
    r = table.iloc[0]
    print(f"\nekf short_baseline x30: RMSE/sqrt(CRLB) {table.rmse_over_sqrt_crlb.round(2).tolist()}"
          f", ANEES {r.anees:.2f} [{r.anees_lo:.2f}, {r.anees_hi:.2f}], NIS {r.nis:.4f} "
          f"[{r.nis_lo:.4f}, {r.nis_hi:.4f}], bins inside {r.nis_bins_inside:.2f}")
    assert r.anees_lo <= r.anees <= r.anees_hi
    assert r.nis_lo <= r.nis <= r.nis_hi
    assert (table.rmse_over_sqrt_crlb < 1.4).all()
    assert r.nis_bins_inside > 0.7


def test_summary_flags_values_outside_their_band(tables):
    _, one, _, _ = tables
    text = summary_tables(one)
    assert "accuracy of the final estimate over 2 runs" in text
    assert max(len(line) for line in text.splitlines()) <= 100
    bad = one.copy()
    ekf = bad.estimator == "ekf"
    bad.loc[ekf, "nis"] = bad.loc[ekf, "nis_hi"] * 1.5
    bad.loc[:, "anees"] = bad["anees_lo"] / 2.0
    flagged = summary_tables(bad)
    row = next(ln for ln in flagged.splitlines() if ln.startswith("ekf") and "%" in ln)
    assert row.count(" !") == 2
    assert "! outside its 95 % band: gls ANEES, ekf ANEES, ekf NIS" in flagged
    outside = ((one.anees < one.anees_lo) | (one.anees > one.anees_hi)
               | (one.nis < one.nis_lo) | (one.nis > one.nis_hi))
    assert ("! outside" in text) == bool(outside.any())
