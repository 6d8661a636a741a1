"""``mudeca compare``: seeded Monte Carlo of estimators in the closed loop, against the CRLB.

Every run simulates the scenario with its own seed and runs the μ-DECA loop
once per estimator on the same unlabelled plots.  The table gives, per
estimator and component, the RMSE of the final estimate, sqrt(CRLB) (from
truth-associated plots), their ratio, the ANEES of the reported covariance
with its 95 % chi-square band, the median convergence time (to within
3 sqrt(CRLB(t))), the association accuracy and the run time.  Runs spread
over local processes or a Dask cluster (:mod:`mudeca.scenarios.evaluation.executors`);
the seeds fix the numbers whatever runs them.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mudeca.bias.crlb import anees_band, nees
from mudeca.bias.loop import LoopConfig, run_loop
from mudeca.scenarios.evaluation.executors import ordered_map
from mudeca.scenarios.evaluation.metrics import association_accuracy, crlb_history
from mudeca.scenarios.evaluation.truth import relative_truth, truth_crlb, truth_labels
from mudeca.scenarios.io.checks import write_text
from mudeca.scenarios.simulation.radar_view import radar_only
from mudeca.scenarios.simulation.scenario import Scenario
from mudeca.scenarios.simulation.simulate import simulate
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.sensors import BIAS_COMPONENTS, BIAS_UNITS, STRIDE, bias_scale

DEG = 180.0 / np.pi


@dataclass
class RunResult:
    """One seed, one estimator."""

    seed: int
    estimator: str
    error: np.ndarray  # (p,) over the active slots, m / rad
    nees: float
    history_t: np.ndarray  # update times
    history_e: np.ndarray  # (U, p) errors after each update
    accuracy: float
    seconds: float
    # the estimator's own track filters (ekf): NIS sum, count, a consistent filter's expected
    # sum and its variance per 1 s bin (bias.augmented.nis_bin_sums); their row sums pool them
    nis_bins: np.ndarray | None = None


def _one_seed(args) -> list[RunResult]:
    scenario, seed, estimators, config = args
    from mudeca.bias.loop import loop_estimator

    sim = radar_only(simulate(scenario, seed=seed))[0]  # radars only
    plots, sensors = sim.plot_arrays(), sim.sensors
    truth = relative_truth(sim)
    tl = truth_labels(sim)
    slots = np.flatnonzero(np.isfinite(truth.vector) & ~np.isin(
        np.arange(truth.vector.size) // STRIDE, [sensors.reference_index]))
    ang = np.isin(slots % STRIDE, (1, 2))

    def err_of(e):
        d = e.vector[slots] - truth.vector[slots]
        d[ang] = wrap_angle(d[ang])
        return d

    out = []
    for name in estimators:
        t0 = time.perf_counter()
        estimator = loop_estimator(name, sensors, config)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = run_loop(plots, sensors, estimator, config, fuse=False)
        dt = time.perf_counter() - t0
        nis = getattr(estimator, "nis", None)
        bins = None
        if nis is not None and nis.size:
            bins = estimator.nis_bin_sums(NIS_BIN, origin=scenario.t0)
        est = res.estimate
        e = err_of(est)
        cov = est.covariance[np.ix_(slots, slots)]
        n = nees(e, cov) if np.all(np.isfinite(e)) and np.all(np.isfinite(cov)) else np.nan
        hist_t = np.array([h.time for h in res.history])
        hist_e = np.array([err_of(h) for h in res.history]) if res.history else np.zeros(
            (0, slots.size))
        acc = association_accuracy(res.labels, tl, plots.time)["accuracy"]
        out.append(RunResult(seed, name, e, n, hist_t, hist_e, acc, dt, bins))
    return out


def nis_against_time(sums: list[np.ndarray], width: float = 1.0,
                     min_count: int = 30) -> pd.DataFrame:
    """The Monte Carlo NIS test against time: runs' bin sums added, one row per bin.

    Parameters
    ----------
    sums : list of ndarray, shape (4, K_i)
        Per run, :func:`mudeca.bias.augmented.nis_bin_sums` (NIS sum, count, expected
        sum, variance sum per bin of ``width`` seconds).
    min_count : int
        Bins with fewer updates (over all runs) are left out: the normal
        approximation of the band needs many.

    Returns
    -------
    pandas.DataFrame
        ``time`` (bin start, s after the bins' origin), ``n``, ``nis`` (mean),
        ``expected`` and its 95 % band ``lo``, ``hi`` (``(E +- 1.96 sqrt(Var)) / n``),
        and ``inside``.  A consistent filter has about 95 % of the bins inside.
    """
    K = max((a.shape[1] for a in sums), default=0)
    tot = np.zeros((4, K))
    for a in sums:
        tot[:, : a.shape[1]] += a
    n = tot[1]
    keep = n >= min_count
    n = n[keep]
    half = 1.96 * np.sqrt(tot[3, keep]) / n
    mean, exp = tot[0, keep] / n, tot[2, keep] / n
    return pd.DataFrame({"time": np.flatnonzero(keep) * float(width), "n": n.astype(int),
                         "nis": mean, "expected": exp, "lo": exp - half, "hi": exp + half,
                         "inside": np.abs(mean - exp) <= half})


NIS_BIN = 1.0  # s, the bins of the time-resolved NIS test


def compare(
    scenario: Scenario,
    runs: int,
    estimators: list[str],
    *,
    workers: int = 1,
    scheduler: Any = None,
    first_seed: int = 0,
    config: LoopConfig | None = None,
    progress: bool = True,
) -> tuple[pd.DataFrame, dict]:
    """Run the Monte Carlo; return the summary table and the raw material for figures.

    Run ``k`` simulates with seed ``first_seed + k``; the runs go to ``workers``
    local processes, or with ``scheduler`` (an address, ``"local"``, or a client
    of :func:`~mudeca.scenarios.evaluation.executors.dask_client`) to a Dask
    cluster (:func:`~mudeca.scenarios.evaluation.executors.ordered_map`): the
    table is the same wherever they run.

    Returns
    -------
    table : pandas.DataFrame
        One row per estimator and component, in user units (m, degrees):
        RMSE, sqrt(CRLB), their ratio, ANEES and its 95 % band, convergence,
        association accuracy, the ekf's track-filter NIS against a consistent
        filter's behind the loop's gate, pooled over all updates (``nis``,
        ``nis_expected``, ``nis_lo``, ``nis_hi``) and against time (the fraction
        of 1 s bins whose mean lies in its 95 % band, ``nis_bins_inside``: about
        0.95 for a consistent filter, see :func:`nis_against_time`), seconds per run.
    extra : dict
        For the figures, in computation units (m and radians, as the slots):
        ``grid`` (s), ``rmse_t`` (estimator -> RMSE over the grid), ``bound_t``,
        ``finals`` (estimator -> final errors per run), ``slots``, ``sd``,
        ``truth``, ``sensors``, ``nis_t`` (estimator -> :func:`nis_against_time`).
    """
    from mudeca.scenarios.io.progress import progress_bar

    seeds = list(range(first_seed, first_seed + runs))
    jobs = [(scenario, s, list(estimators), config) for s in seeds]
    results: list[RunResult] = []
    bar = progress_bar(runs, f"compare {scenario.name}", "run", quiet=not progress)
    for r in ordered_map(_one_seed, jobs, workers=workers, scheduler=scheduler):
        results.extend(r)
        bar.update()
    bar.close()
    # the bound: geometry is fixed by the scenario file; detections vary a little per seed
    sim0 = radar_only(simulate(scenario, seed=first_seed))[0]  # radars only
    sensors = sim0.sensors
    bound = truth_crlb(sim0)
    truth = relative_truth(sim0)
    slots = np.flatnonzero(np.isfinite(truth.vector) & ~np.isin(
        np.arange(truth.vector.size) // STRIDE, [sensors.reference_index]))
    sd = np.sqrt(np.diag(bound)[slots])
    rows = []
    grid_end = min(float(r.history_t.max()) for r in results if r.history_t.size)
    t_start = float(sim0.plots["time"].min())
    grid = np.linspace(t_start + (grid_end - t_start) / 200.0, grid_end, 200)
    # sqrt(CRLB(t)) of truth-associated data up to t, internal units, (len(grid), p)
    bt = crlb_history(sim0, grid)
    bound_t = np.full((grid.size, slots.size), np.nan)
    for j, slot in enumerate(slots):
        s_, c_ = divmod(int(slot), STRIDE)
        col = bt[bt.sensor == sensors[s_].id][BIAS_COMPONENTS[c_]].to_numpy()
        bound_t[:, j] = col / bias_scale(c_)
    rmse_t: dict[str, np.ndarray] = {}
    nis_t: dict[str, pd.DataFrame] = {}
    finals: dict[str, np.ndarray] = {}
    for name in estimators:
        rs = [r for r in results if r.estimator == name]
        E = np.array([r.error for r in rs])
        finals[name] = E
        nees_v = np.array([r.nees for r in rs])
        ok = np.isfinite(nees_v)
        anees = float(nees_v[ok].mean()) if ok.any() else np.nan
        lo, hi = anees_band(int(ok.sum()), slots.size) if ok.any() else (np.nan, np.nan)
        # RMSE against time on a common grid (the estimate in force at each grid time)
        at = []
        conv = []
        for r in rs:
            j = np.searchsorted(r.history_t, grid, side="right") - 1
            e = np.where(j[:, None] >= 0, r.history_e[np.clip(j, 0, None)], np.nan)
            at.append(e)
            # convergence: the first grid time after which |error| <= 3 sqrt(CRLB(t)) holds
            bad = ~np.all(np.abs(e) <= 3.0 * bound_t, axis=1)
            k = np.flatnonzero(bad)
            conv.append(np.nan if k.size and k[-1] == grid.size - 1 else
                        (grid[k[-1] + 1] if k.size else grid[0]) - t_start)
        with warnings.catch_warnings():  # grid times before any estimate: NaN, not a warning
            warnings.simplefilter("ignore", RuntimeWarning)
            rmse_t[name] = np.sqrt(np.nanmean(np.array(at) ** 2, axis=0))
        # the estimator's own track filters' NIS (ekf): pooled mean against what a
        # consistent filter shows behind the loop's gate (truncated chi-square), 95 % band
        bins = [r.nis_bins for r in rs if r.nis_bins is not None]
        nis_mean, nis_ref, nis_lo, nis_hi, nis_inside = np.nan, np.nan, np.nan, np.nan, np.nan
        if bins:
            nis_t[name] = nis_against_time(bins, NIS_BIN)
            nis_inside = float(nis_t[name].inside.mean()) if len(nis_t[name]) else np.nan
            total, n_nis, expected, var = np.sum([b.sum(axis=1) for b in bins], axis=0)
            nis_mean, nis_ref = total / n_nis, expected / n_nis
            half = 1.96 * np.sqrt(var) / n_nis
            nis_lo, nis_hi = nis_ref - half, nis_ref + half
        for j, slot in enumerate(slots):
            s, c = divmod(int(slot), STRIDE)
            scale = bias_scale(c)
            rmse = float(np.sqrt(np.nanmean(E[:, j] ** 2)))
            rows.append({
                "estimator": name, "sensor": sensors[s].id, "component": BIAS_COMPONENTS[c],
                "unit": BIAS_UNITS[BIAS_COMPONENTS[c]], "rmse": rmse * scale,
                "sqrt_crlb": sd[j] * scale, "rmse_over_sqrt_crlb": rmse / sd[j],
                "anees": anees, "anees_lo": lo, "anees_hi": hi,
                "convergence_s": (float(np.nanmedian(conv)) if np.isfinite(conv).any()
                                  else np.nan),
                "association": float(np.mean([r.accuracy for r in rs])),
                "nis": nis_mean, "nis_expected": nis_ref, "nis_lo": nis_lo, "nis_hi": nis_hi,
                "nis_bins_inside": nis_inside,
                "seconds_per_run": float(np.mean([r.seconds for r in rs])),
                "runs": len(rs),
            })
    table = pd.DataFrame(rows)
    extra = {"grid": grid, "rmse_t": rmse_t, "finals": finals, "slots": slots, "sd": sd,
             "truth": truth.vector[slots], "sensors": sensors, "bound_t": bound_t,
             "nis_t": nis_t}
    return table, extra


def _g(v: float) -> str:
    return "-" if not np.isfinite(v) else f"{v:.4g}"


def _band(lo: float, hi: float) -> str:
    return "-" if not (np.isfinite(lo) and np.isfinite(hi)) else f"{lo:.4g}-{hi:.4g}"


def _flagged(v: float, lo: float, hi: float) -> tuple[str, bool]:
    """``v`` formatted, with ``!`` when it lies outside ``[lo, hi]``."""
    out = bool(np.isfinite(v) and np.isfinite(lo) and np.isfinite(hi) and not lo <= v <= hi)
    return _g(v) + (" !" if out else "  "), out  # "-  " when there is no value


def summary_tables(table: pd.DataFrame) -> str:
    """The printed summary of :func:`compare`: accuracy per component, consistency per estimator.

    The first table gives, per estimator and component, the RMSE of the final
    estimate against sqrt(CRLB); the second, per estimator, the ANEES and the
    track filters' NIS against their 95 % bands (``!`` marks a value outside
    its band), the fraction of NIS time bins inside theirs, the median
    convergence time, the association accuracy and the run time.  Both fit
    100 columns; every column is in ``compare.csv``.
    """
    runs = int(table["runs"].max()) if len(table) else 0
    lines = [f"accuracy of the final estimate over {runs} runs",
             f"{'estimator':<10}{'sensor':<8}{'component':<11}{'unit':<6}{'rmse':>11}"
             f"{'sqrtCRLB':>11}{'rmse/sqrtCRLB':>15}"]
    for r in table.itertuples(index=False):
        lines.append(f"{r.estimator:<10}{r.sensor:<8}{r.component:<11}{r.unit:<6}"
                     f"{_g(r.rmse):>11}{_g(r.sqrt_crlb):>11}{_g(r.rmse_over_sqrt_crlb):>15}")
    lines += ["", "consistency and cost per estimator",
              f"{'estimator':<10}{'ANEES':>9}{'95 % band':>14}{'NIS':>9}{'95 % band':>14}"
              f"{'NIS bins in':>12}{'conv.':>7}{'assoc.':>8}{'s/run':>8}",
              f"{'':<10}{'':>9}{'':>14}{'':>9}{'':>14}{'band':>12}{'(s)':>7}{'(%)':>8}"]
    flagged = []
    for name, g in table.groupby("estimator", sort=False):
        r = g.iloc[0]
        anees, a_out = _flagged(r.anees, r.anees_lo, r.anees_hi)
        nis, n_out = _flagged(r.nis, r.nis_lo, r.nis_hi)
        flagged += [f"{name} ANEES"] * a_out + [f"{name} NIS"] * n_out
        inside = "-" if not np.isfinite(r.nis_bins_inside) else f"{100 * r.nis_bins_inside:.1f} %"
        lines.append(f"{name:<10}{anees:>9}{_band(r.anees_lo, r.anees_hi):>14}{nis:>9}"
                     f"{_band(r.nis_lo, r.nis_hi):>14}{inside:>12}{_g(r.convergence_s):>7}"
                     f"{100 * r.association:>8.2f}{_g(r.seconds_per_run):>8}")
    lines += ["ANEES: mean normalised estimation error squared of the final estimates (their "
              "own covariance)",
              "NIS: the track filters' normalised innovations squared (ekf), pooled over runs; "
              "NIS bins in",
              "band: share of 1 s bins inside theirs (about 95 % when consistent); conv.: "
              "median time to",
              "within 3 sqrt(CRLB(t)); assoc.: plots on their target's main track"]
    if flagged:
        lines.append(f"! outside its 95 % band: {', '.join(flagged)} (the estimator's reported "
                     "uncertainty does not match its errors)")
    return "\n".join(lines)


def write_compare(table: pd.DataFrame, extra: dict, out: Path, name: str) -> list[Path]:
    """compare.csv and the figures: RMSE against time beside sqrt(CRLB(t)), estimate spread,
    and for estimators with track filters (ekf) their NIS against time (figure and CSV).

    Returns the files written, in order.
    """
    from mudeca.scenarios import figures as F

    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "compare.csv", table.to_csv(index=False))
    files = [out / "compare.csv"]
    sensors = extra["sensors"]
    grid = extra["grid"]
    for j, slot in enumerate(extra["slots"]):
        s, c = divmod(int(slot), STRIDE)
        scale = bias_scale(c)
        unit = BIAS_UNITS[BIAS_COMPONENTS[c]]
        comp = f"{sensors[s].id} {BIAS_COMPONENTS[c]}"
        bound_t = extra["bound_t"][:, j] * scale
        F.fig_rmse_vs_bound(grid, {k: v[:, j] * scale for k, v in extra["rmse_t"].items()},
                            bound_t, comp, unit, title=name,
                            path=out / f"rmse_{sensors[s].id}_{BIAS_COMPONENTS[c]}.png")
        files.append(out / f"rmse_{sensors[s].id}_{BIAS_COMPONENTS[c]}.png")
        F.fig_estimate_spread({k: (v[:, j] + extra["truth"][j]) * scale
                               for k, v in extra["finals"].items()},
                              extra["truth"][j] * scale, extra["sd"][j] * scale, comp, unit,
                              title=name,
                              path=out / f"spread_{sensors[s].id}_{BIAS_COMPONENTS[c]}.png")
        files.append(out / f"spread_{sensors[s].id}_{BIAS_COMPONENTS[c]}.png")
    for est, bins in extra.get("nis_t", {}).items():
        if len(bins):
            write_text(out / f"nis_time_{est}.csv", bins.to_csv(index=False))
            F.fig_nis_vs_time(bins, est, title=name, path=out / f"nis_time_{est}.png")
            files += [out / f"nis_time_{est}.csv", out / f"nis_time_{est}.png"]
    return files
