"""``mudeca run``: a scenario end to end through the closed loop, scored against truth.

Simulates the scenario, runs the μ-DECA loop on the unlabelled plots (and,
for comparison, the same tracker with the loop open), then scores it with
the simulator's truth: estimate against the true relative bias and the
Cramer-Rao bound, convergence time, association accuracy, and the fused
plots of μ-DECA against the dynamic weighted fusion baseline (the paper's
ref. [30]).  Writes ``metrics.json``, the estimate history, ``result.json``,
``truth.json`` and the paper's figure types.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from mudeca.bias.loop import LoopConfig, LoopResult, loop_estimator, open_loop, run_loop
from mudeca.bias.relative import RelativeBias, history_frame
from mudeca.scenarios.evaluation.fused import fused_errors
from mudeca.scenarios.evaluation.metrics import (
    association_accuracy,
    convergence_time,
    crlb_history,
    estimate_errors,
    fused_bias,
)
from mudeca.scenarios.evaluation.truth import (
    absolute_bias_table,
    relative_truth,
    truth_crlb,
    truth_labels,
    truth_series,
)
from mudeca.scenarios.simulation.scenario import Scenario
from mudeca.scenarios.simulation.simulate import SimulationResult, simulate
from mudeca.tracker.measurement import cart_to_polar, wrap_angle
from mudeca.tracker.sensors import COMPONENTS

DEG = 180.0 / np.pi


@dataclass
class RunReport:
    """Everything a run produced (see :func:`run_scenario`)."""

    sim: SimulationResult
    closed: LoopResult
    open: LoopResult
    truth: RelativeBias
    metrics: dict
    tables: dict[str, pd.DataFrame]


def run_scenario(
    scenario: Scenario,
    *,
    seed: int | None = None,
    estimator: str = "gls",
    config: LoopConfig | None = None,
    out: Path | None = None,
    figures: bool = True,
    scheme: str = "segment",
    estimator_options: dict | None = None,
) -> RunReport:
    """Run one scenario end to end; write results to ``out`` when given."""
    sim = simulate(scenario, seed=seed)
    sensors = sim.sensors
    plots = sim.plot_arrays()
    tl = truth_labels(sim)
    t_start = float(plots.time.min())
    t0 = time.perf_counter()
    opts = dict(estimator_options or {})
    closed = run_loop(plots, sensors,
                      loop_estimator(estimator, sensors, config, scheme=scheme, **opts), config)
    t_loop = time.perf_counter() - t0
    opened = run_loop(plots, sensors,
                      loop_estimator(estimator, sensors, config, scheme=scheme, **opts),
                      open_loop(config), fuse=False)
    truth = relative_truth(sim)
    hist_times = np.array([h.time for h in closed.history])
    bound_t = crlb_history(sim, hist_times) if hist_times.size else pd.DataFrame()
    bound = truth_crlb(sim)
    truth_t = truth_series(sim, hist_times)
    errors = estimate_errors(closed.history, truth_t)
    conv = convergence_time(errors, bound_t, 2.0, t_start) if len(errors) else {}
    conv3 = convergence_time(errors, bound_t, 3.0, t_start) if len(errors) else {}
    # association is scored after the estimate has settled within 3 sqrt(CRLB(t))
    converged = [v for k, v in conv3.items() if ":" not in k]
    after = max([v for v in converged if v is not None], default=0.0) + t_start
    acc_closed = association_accuracy(closed.labels, tl, plots.time, after)
    acc_open = association_accuracy(opened.labels, tl, plots.time, after)
    acc_closed_all = association_accuracy(closed.labels, tl, plots.time)

    f_mu, err_mu, f_dw, err_dw, ref_err = fused_errors(sim, closed)

    per_sensor = {}
    sd_bound = np.sqrt(np.clip(np.diag(bound), 0, None))
    for k, s in enumerate(sensors):
        if s.reference:
            continue
        comp = {}
        for c, name in enumerate(s.components):
            scale = 1.0 if c == 0 else DEG
            est = closed.estimate.vector[3 * k + c]
            tru = truth.vector[3 * k + c]
            err = float(wrap_angle(est - tru)) if c else float(est - tru)
            sb = float(sd_bound[3 * k + c])
            comp[name] = {
                "estimate": None if np.isnan(est) else float(est * scale),
                "truth": float(tru * scale),
                "error": None if np.isnan(err) else err * scale,
                "sigma": float(closed.estimate.sigma(s.id)[c] * scale),
                "sqrt_crlb": sb * scale,
                "error_over_sqrt_crlb": None if np.isnan(err) else abs(err) / sb,
            }
        per_sensor[s.id] = {
            "components": comp,
            "convergence_time_2sigma": conv.get(s.id),
            "convergence_time_3sigma": conv3.get(s.id),
            "max_error_over_sqrt_crlb_after_convergence": conv.get(f"{s.id}:max_ratio_after"),
            "max_error_over_sqrt_crlb_after_3sigma_convergence":
                conv3.get(f"{s.id}:max_ratio_after"),
        }
    metrics = {
        "scenario": scenario.name,
        "seed": sim.seed,
        "estimator": estimator,
        "reference": sensors.reference.id,
        "plots": len(plots),
        "loop_seconds": t_loop,
        "plots_per_second": len(plots) / t_loop,
        "sensors": per_sensor,
        "association": {"closed_after_convergence": acc_closed, "open_after_convergence": acc_open,
                        "closed_all": acc_closed_all, "scored_after": after - t_start},
        "fused_bias": {"mu_deca": fused_bias(err_mu), "dynamic_weighted": fused_bias(err_dw),
                       "reference_radar": fused_bias(ref_err)},
        "absolute_bias": absolute_bias_table(sim),
    }
    tables = {
        "history": history_frame(closed.history, sensors),
        "errors": errors,
        "crlb_history": bound_t,
    }
    report = RunReport(sim, closed, opened, truth, metrics, tables)
    if out is not None:
        write_run(report, Path(out), figures=figures, err_mu=err_mu, err_dw=err_dw,
                  f_mu=f_mu, f_dw=f_dw)
    return report


def measurement_errors(sim: SimulationResult) -> pd.DataFrame:
    """Measured minus true per plot (m, deg): the paper's Fig. 2 data (evaluation only)."""
    p = sim.plot_arrays()
    e = p.z - sim.z_true
    e[:, 1:] = wrap_angle(e[:, 1:])
    return pd.DataFrame({"time": p.time, "sensor": sim.plots["sensor"].to_numpy(),
                         "range": e[:, 0], "azimuth": e[:, 1] * DEG,
                         "elevation": e[:, 2] * DEG})


def range_error_samples(sim: SimulationResult, closed: LoopResult, fused_err_xyz, f_mu):
    """Range errors of each radar, the compensated non-reference radars and the fused plots.

    Fused plots are expressed as range from the reference radar (paper Fig. 5).
    """
    sensors = sim.sensors
    p = sim.plot_arrays()
    out: dict[str, np.ndarray] = {}
    for k, s in enumerate(sensors):
        m = p.sensor == k
        out[f"{s.id}{' (reference)' if s.reference else ''}"] = (p.z[m, 0] - sim.z_true[m, 0])
    for k, s in enumerate(sensors):
        if s.reference:
            continue
        # plots processed once an estimate was in force (the first ones are uncompensated)
        m = (p.sensor == k) & (closed.labels >= 0) & np.any(closed.bias_used != 0, axis=1)
        out[f"{s.id} compensated"] = closed.z_compensated[m, 0] - sim.z_true[m, 0]
    ref = sensors.reference
    ok = np.all(np.isfinite(fused_err_xyz), axis=1)
    truth_xyz = f_mu.x[ok] - fused_err_xyz[ok]
    r_f = cart_to_polar(ref.to_sensor(f_mu.x[ok]))[:, 0]
    r_t = cart_to_polar(ref.to_sensor(truth_xyz))[:, 0]
    out["fused (mu-DECA)"] = r_f - r_t
    return out


def write_run(report: RunReport, out: Path, *, figures: bool, err_mu, err_dw, f_mu, f_dw) -> None:
    """Write metrics.json, history.csv, result.json, truth.json and the figures."""
    from mudeca.scenarios.io import write_history_csv, write_result_json

    out.mkdir(parents=True, exist_ok=True)
    sim, closed = report.sim, report.closed
    sensors = sim.sensors
    (out / "metrics.json").write_text(json.dumps(_jsonable(report.metrics), indent=2) + "\n")
    write_history_csv(out / "history.csv", report.tables["history"])
    write_result_json(out / "result.json", sensors.reference.id, report.metrics["estimator"],
                      closed.estimate.to_dict(sensors), int((closed.labels >= 0).sum()), [])
    write_result_json(out / "truth.json", sensors.reference.id, "truth",
                      report.truth.to_dict(sensors), len(sim.plots), [])
    if not figures:
        return
    from mudeca.scenarios import figures as F

    name = report.metrics["scenario"]
    F.fig_measurement_errors(measurement_errors(sim), title=f"{name}: measurement errors",
                             path=out / "fig2_measurement_errors.png")
    truth_d = {s.id: {c: report.truth.to_dict(sensors)[s.id][c] for c in COMPONENTS}
               for s in sensors if not s.reference}
    if np.any(sim.time_varying) and report.closed.history:
        t_h = np.array([h.time for h in report.closed.history])
        tv = truth_series(sim, t_h)
        truth_d = history_frame([RelativeBias(sensors.ids, sensors.reference.id, v,
                                              np.zeros((v.size, v.size)),
                                              np.isfinite(v.reshape(-1, 3)), time=t)
                                 for v, t in zip(tv, t_h, strict=True)], sensors)
    conv = {sid: v["convergence_time_2sigma"] for sid, v in report.metrics["sensors"].items()
            if v["convergence_time_2sigma"] is not None}
    bound = report.tables["crlb_history"]
    if len(report.tables["history"]):
        F.fig_bias_estimates(report.tables["history"], truth_d,
                             sigma_bound=bound if len(bound) else None,
                             title=f"{name}: relative bias estimate", path=out / "fig3_bias.png",
                             converged_at={k: v + float(sim.plots["time"].min())
                                           for k, v in conv.items()})
    drop = _dropout_time(sim)
    F.fig_fused_errors(f_mu.time, err_mu, f_dw.time, err_dw, dropout_time=drop,
                       title=f"{name}: fused-plot error", path=out / "fig4_fused_error.png")
    F.fig_range_error_pdfs(range_error_samples(sim, closed, err_mu, f_mu),
                           title=f"{name}: range-error densities",
                           path=out / "fig5_range_error_pdf.png")


def _dropout_time(sim: SimulationResult) -> float | None:
    stops = [s.stop_time for s in sim.scenario.simulation if np.isfinite(s.stop_time)]
    return float(min(stops)) if stops else None


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, float | np.floating):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def summary_table(metrics: dict) -> str:
    """The printed summary of a run."""
    lines = [f"scenario {metrics['scenario']} (seed {metrics['seed']}), estimator "
             f"{metrics['estimator']}, reference {metrics['reference']}, {metrics['plots']} plots, "
             f"loop {metrics['plots_per_second']:.0f} plots/s"]
    hdr = (f"{'sensor':<8}{'component':<14}{'estimate':>11}{'truth':>11}{'error':>10}"
           f"{'sqrtCRLB':>10}{'err/sqrtCRLB':>13}{'conv2 (s)':>10}{'conv3 (s)':>10}"
           f"{'max after':>10}")
    lines += [hdr, "-" * len(hdr)]
    for sid, v in metrics["sensors"].items():
        for c, d in v["components"].items():
            unit_fmt = "{:11.3f}" if c == "range" else "{:11.4f}"
            est = "null" if d["estimate"] is None else unit_fmt.format(d["estimate"])
            err = "null" if d["error"] is None else (
                f"{d['error']:10.3f}" if c == "range" else f"{d['error']:10.4f}")
            r = d["error_over_sqrt_crlb"]
            ratio = "null" if r is None else f"{r:13.2f}"
            conv = v["convergence_time_2sigma"]
            conv3 = v["convergence_time_3sigma"]
            mx = v["max_error_over_sqrt_crlb_after_3sigma_convergence"]
            lines.append(
                f"{sid:<8}{c + (' m' if c == 'range' else ' deg'):<14}{est:>11}"
                f"{unit_fmt.format(d['truth']):>11}{err:>10}"
                f"{(d['sqrt_crlb']):10.4f}{ratio:>13}"
                f"{'never' if conv is None else f'{conv:.1f}':>10}"
                f"{'never' if conv3 is None else f'{conv3:.1f}':>10}"
                f"{'-' if mx is None else f'{mx:.2f}':>10}")
    lines.append("conv2/conv3: seconds after which |error| stays within 2/3 sqrt(CRLB(t)); "
                 "max after: largest |error|/sqrt(CRLB(t)) after conv3")
    a = metrics["association"]
    lines.append(
        f"association accuracy after {a['scored_after']:.1f} s: closed loop "
        f"{100 * a['closed_after_convergence']['accuracy']:.2f} %, open loop "
        f"{100 * a['open_after_convergence']['accuracy']:.2f} % "
        f"(tracks closed/open: {a['closed_after_convergence']['tracks']}/"
        f"{a['open_after_convergence']['tracks']})")
    fb = metrics["fused_bias"]
    fmt = lambda d, k: "(" + ", ".join(f"{v:.1f}" for v in d[k]) + ") m"  # noqa: E731
    lines.append(f"fused-plot mean error E/N/U: mu-DECA {fmt(fb['mu_deca'], 'mean')}, dynamic "
                 f"weighted {fmt(fb['dynamic_weighted'], 'mean')}, reference radar's own plots "
                 f"{fmt(fb['reference_radar'], 'mean')}")
    lines.append(f"fused-plot RMS error E/N/U: mu-DECA {fmt(fb['mu_deca'], 'rms')}, dynamic "
                 f"weighted {fmt(fb['dynamic_weighted'], 'rms')}")
    return "\n".join(lines)
