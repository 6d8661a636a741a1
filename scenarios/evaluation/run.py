"""``mudeca run``: a scenario end to end through the closed loop, scored against truth.

Simulates the scenario, runs the μ-DECA loop on the unlabelled plots (and,
for comparison, the same tracker with the loop open), then scores it with
the simulator's truth: estimate against the true relative bias and the
Cramer-Rao bound, convergence time, association accuracy, and the fused
plots of μ-DECA against the dynamic weighted fusion baseline (the paper's
ref. [30]).  Writes ``metrics.json`` (schema in
:mod:`mudeca.scenarios.evaluation.run_metrics`), the estimate history,
``result.json``, ``truth.json`` and the paper's figure types.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from mudeca.bias.adsb_registration import ADSB_ESTIMATORS
from mudeca.bias.loop import LoopConfig, LoopResult, loop_estimator, open_loop, run_loop
from mudeca.bias.relative import RelativeBias, history_frame
from mudeca.scenarios.evaluation.fused import fused_errors
from mudeca.scenarios.evaluation.metrics import (
    Convergence,
    association_accuracy,
    convergence,
    crlb_history,
    estimate_errors,
    fused_error_stats,
    track_quality,
)
from mudeca.scenarios.evaluation.run_metrics import (
    AssociationMetrics,
    AssociationScore,
    RunMetrics,
    SensorMetrics,
    component_metrics,
)
from mudeca.scenarios.evaluation.truth import (
    absolute_bias_table,
    relative_truth,
    truth_crlb,
    truth_labels,
    truth_series,
)
from mudeca.scenarios.io.checks import write_text
from mudeca.scenarios.simulation.radar_view import radar_only
from mudeca.scenarios.simulation.scenario import Scenario
from mudeca.scenarios.simulation.simulate import SimulationResult, simulate
from mudeca.tracker.measurement import cart_to_polar, wrap_angle
from mudeca.tracker.sensors import BIAS_COMPONENTS, COMPONENTS, STRIDE

DEG = 180.0 / np.pi


@dataclass
class RunReport:
    """Everything a run produced (see :func:`run_scenario`); ``files``: what was written."""

    sim: SimulationResult
    closed: LoopResult
    open: LoopResult
    truth: RelativeBias
    metrics: RunMetrics
    tables: dict[str, pd.DataFrame]
    files: list[Path] = field(default_factory=list)  # what write_run wrote, in order
    #: What the run left out, one line each (the ADS-B plots: the estimators use radars only)
    notes: list[str] = field(default_factory=list)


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
    """Run one scenario end to end; write results to ``out`` when given.

    Parameters
    ----------
    scenario : Scenario
    seed : int, optional
        Simulation seed (default: the scenario file's).
    estimator : str
        Estimator name (:data:`mudeca.bias.registry.ESTIMATORS`).
    config : LoopConfig, optional
        The closed loop's settings; the open loop uses the same with ``closed`` off.
    out : Path, optional
        Directory for ``metrics.json``, ``history.csv``, ``result.json``,
        ``truth.json`` and (with ``figures``) the figures; see :func:`write_run`.
    figures : bool
        Draw the figures when writing.
    scheme : str
        Time alignment, ``"segment"`` or ``"interpolate"``.
    estimator_options : dict, optional
        Passed to the estimator.

    Returns
    -------
    RunReport
        The simulation, both loops' results, the truth, the typed
        :class:`~mudeca.scenarios.evaluation.run_metrics.RunMetrics`, the tables
        and the files written.
    """
    full = simulate(scenario, seed=seed)
    sim, note = radar_only(full)  # radars only, said in ``notes``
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
    settled = settling(sim, closed)
    errors, bound_t, conv2, conv3 = settled.errors, settled.bound, settled.conv2, settled.conv3
    bound = truth_crlb(sim)
    after = settled.after

    def score(labels: np.ndarray, after: float = -np.inf) -> AssociationScore:
        return association_score(labels, tl, plots.time, after)

    association = AssociationMetrics(
        scored_after_s=after - t_start,
        closed_after_convergence=score(closed.labels, after),
        open_after_convergence=score(opened.labels, after),
        closed_all=score(closed.labels))

    f_mu, err_mu, f_dw, err_dw, ref_err = fused_errors(sim, closed)

    per_sensor: dict[str, SensorMetrics] = {}
    sd_bound = np.sqrt(np.clip(np.diag(bound), 0, None))
    never = Convergence(2.0, None, {}, None)
    for k, s in enumerate(sensors):
        if s.reference:
            continue
        comp = {}
        for name in s.bias_components:
            j = STRIDE * k + BIAS_COMPONENTS.index(name)
            comp[name] = component_metrics(
                name, closed.estimate.vector[j], truth.vector[j],
                closed.estimate.sigma(s.id, full=True)[BIAS_COMPONENTS.index(name)],
                sd_bound[j])
        per_sensor[s.id] = SensorMetrics(
            comp, conv2.get(s.id, never),
            conv3.get(s.id, Convergence(3.0, None, {}, None)))
    metrics = RunMetrics(
        scenario=scenario.name, seed=sim.seed, estimator=estimator,
        reference=sensors.reference.id, plots=len(plots), loop_time_s=t_loop,
        sensors=per_sensor, association=association,
        fused_error={"mu_deca": fused_error_stats(err_mu),
                     "dynamic_weighted": fused_error_stats(err_dw),
                     "reference_radar": fused_error_stats(ref_err)},
        absolute_bias=absolute_bias_table(sim),
    )
    if full.sensors.reference.is_adsb and estimator in ADSB_ESTIMATORS:
        from mudeca.scenarios.evaluation.adsb_run import adsb_absolute_metrics

        metrics = replace(metrics, adsb_absolute=adsb_absolute_metrics(full, estimator, config,
                                                                       scheme))
        n = int(full.sensors.is_adsb[full.plot_arrays().sensor].sum())
        note = (f"the {n} ADS-B plots serve the absolute registration against "
                f"{full.sensors.reference.id} (its own section); the closed loop, association "
                f"and fusion scored above are the radars' own, relative to "
                f"{sensors.reference.id}")
    tables = {
        "history": history_frame(closed.history, sensors),
        "errors": errors,
        "crlb_history": bound_t,
    }
    report = RunReport(sim, closed, opened, truth, metrics, tables,
                       notes=[note] if note is not None else [])
    if out is not None:
        write_run(report, Path(out), figures=figures, err_mu=err_mu, err_dw=err_dw,
                  f_mu=f_mu, f_dw=f_dw)
    return report


@dataclass(frozen=True)
class Settling:
    """How a closed loop's estimate settled against the bound (see :func:`settling`).

    Attributes
    ----------
    errors : pandas.DataFrame
        Estimate minus truth after every update
        (:func:`~mudeca.scenarios.evaluation.metrics.estimate_errors`).
    bound : pandas.DataFrame
        ``sqrt(CRLB(t))`` at the update times
        (:func:`~mudeca.scenarios.evaluation.metrics.crlb_history`).
    conv2, conv3 : dict of str to Convergence
        Per non-reference sensor, the 2- and 3-``sqrt(CRLB(t))`` convergence.
    after : float
        The time (absolute, s) from which association is scored: when every
        sensor's estimate has settled within ``3 sqrt(CRLB(t))`` (the data's
        start when none settles).
    """

    errors: pd.DataFrame
    bound: pd.DataFrame
    conv2: dict[str, Convergence]
    conv3: dict[str, Convergence]
    after: float


def settling(sim: SimulationResult, closed: LoopResult) -> Settling:
    """The estimate history of ``closed`` against the truth and ``sqrt(CRLB(t))`` of ``sim``."""
    t_start = float(np.min(sim.plot_arrays().time))
    hist_times = np.array([h.time for h in closed.history])
    bound_t = crlb_history(sim, hist_times) if hist_times.size else pd.DataFrame()
    errors = estimate_errors(closed.history, truth_series(sim, hist_times))
    conv2 = convergence(errors, bound_t, 2.0, t_start) if len(errors) else {}
    conv3 = convergence(errors, bound_t, 3.0, t_start) if len(errors) else {}
    # association is scored after the estimate has settled within 3 sqrt(CRLB(t))
    after = max([c.time_s for c in conv3.values() if c.time_s is not None],
                default=0.0) + t_start
    return Settling(errors, bound_t, conv2, conv3, after)


def association_score(labels: np.ndarray, truth: np.ndarray, time: np.ndarray,
                      after: float = -np.inf) -> AssociationScore:
    """Target plots on their main track, clutter on tracks, false tracks and breaks,
    for the plots later than ``after`` (``truth``: :func:`truth_labels`)."""
    return AssociationScore(**association_accuracy(labels, truth, time, after),
                            tracking=track_quality(labels, truth, time, after))


def measurement_errors(sim: SimulationResult) -> pd.DataFrame:
    """Measured minus true per target plot (m, deg): the paper's Fig. 2 data (evaluation only).

    Clutter plots have no true measurement and are left out.
    """
    p = sim.plot_arrays()
    e = p.z - sim.z_true
    e[:, 1:] = wrap_angle(e[:, 1:])
    m = ~sim.clutter
    return pd.DataFrame({"time": p.time[m], "sensor": sim.plots["sensor"].to_numpy()[m],
                         "range": e[m, 0], "azimuth": e[m, 1] * DEG,
                         "elevation": e[m, 2] * DEG})


def range_error_samples(sim: SimulationResult, closed: LoopResult, fused_err_xyz, f_mu):
    """Range errors of each radar, the compensated non-reference radars and the fused plots.

    Fused plots are expressed as range from the reference radar (paper Fig. 5).
    Clutter plots (no true range) are left out.
    """
    sensors = sim.sensors
    p = sim.plot_arrays()
    out: dict[str, np.ndarray] = {}
    for k, s in enumerate(sensors):
        m = (p.sensor == k) & ~sim.clutter
        out[f"{s.id}{' (reference)' if s.reference else ''}"] = (p.z[m, 0] - sim.z_true[m, 0])
    for k, s in enumerate(sensors):
        if s.reference:
            continue
        # plots processed once an estimate was in force (the first ones are uncompensated)
        m = ((p.sensor == k) & (closed.labels >= 0) & np.any(closed.bias_used != 0, axis=1)
             & ~sim.clutter)
        out[f"{s.id} compensated"] = closed.z_compensated[m, 0] - sim.z_true[m, 0]
    ref = sensors.reference
    ok = np.all(np.isfinite(fused_err_xyz), axis=1)
    truth_xyz = f_mu.x[ok] - fused_err_xyz[ok]
    r_f = cart_to_polar(ref.to_sensor(f_mu.x[ok]))[:, 0]
    r_t = cart_to_polar(ref.to_sensor(truth_xyz))[:, 0]
    out["fused (μ-DECA)"] = r_f - r_t
    return out


def write_run(report: RunReport, out: Path, *, figures: bool, err_mu, err_dw, f_mu,
              f_dw) -> list[Path]:
    """Write metrics.json, history.csv, result.json, truth.json and the figures.

    Returns the files written, in order (also kept in ``report.files``).
    """
    from mudeca.scenarios.io import write_history_csv, write_result_json

    out.mkdir(parents=True, exist_ok=True)
    sim, closed = report.sim, report.closed
    sensors = sim.sensors
    write_text(out / "metrics.json", json.dumps(report.metrics.to_json(), indent=2) + "\n")
    write_history_csv(out / "history.csv", report.tables["history"])
    write_result_json(out / "result.json", sensors.reference.id, report.metrics.estimator,
                      closed.estimate.to_dict(sensors), int((closed.labels >= 0).sum()), [])
    write_result_json(out / "truth.json", sensors.reference.id, "truth",
                      report.truth.to_dict(sensors), len(sim.plots), [])
    files = report.files
    files[:] = [out / f for f in ("metrics.json", "history.csv", "result.json", "truth.json")]
    ab = report.metrics.adsb_absolute
    if ab is not None:  # the absolute registration against ADS-B, as `mudeca estimate` writes it
        write_result_json(out / "absolute.json", ab.reference, report.metrics.estimator,
                          ab.result, ab.plots_used, [], extra={"adsb_excluded": ab.excluded})
        files.append(out / "absolute.json")
    if not figures:
        return files
    from mudeca.scenarios import figures as F

    m = report.metrics
    # each figure's title is "<what it shows> — <this run>"; the run is named once
    name = f"{m.scenario} (seed {m.seed}, {m.estimator}, reference {m.reference})"
    F.fig_measurement_errors(measurement_errors(sim), title=name,
                             path=out / "fig2_measurement_errors.png")
    files.append(out / "fig2_measurement_errors.png")
    truth_d = {s.id: {c: report.truth.to_dict(sensors)[s.id].get(c) for c in BIAS_COMPONENTS}
               for s in sensors if not s.reference}
    if np.any(sim.time_varying) and report.closed.history:
        t_h = np.array([h.time for h in report.closed.history])
        tv = truth_series(sim, t_h)
        truth_d = history_frame([RelativeBias(sensors.ids, sensors.reference.id, v,
                                              np.zeros((v.size, v.size)),
                                              np.isfinite(v.reshape(-1, STRIDE)), time=t)
                                 for v, t in zip(tv, t_h, strict=True)], sensors)
    conv = {sid: v.convergence_2sigma.time_s for sid, v in report.metrics.sensors.items()
            if v.convergence_2sigma.time_s is not None}
    bound = report.tables["crlb_history"]
    hist = report.tables["history"]
    if len(hist) and np.isfinite(hist[list(COMPONENTS)].to_numpy(float)).any():
        # (a loop that never determined a component has nothing to draw)
        F.fig_bias_estimates(report.tables["history"], truth_d,
                             sigma_bound=bound if len(bound) else None,
                             title=name, path=out / "fig3_bias.png",
                             converged_at={k: v + float(sim.plots["time"].min())
                                           for k, v in conv.items()})
        files.append(out / "fig3_bias.png")
    drop = _dropout_time(sim)
    F.fig_fused_errors(f_mu.time, err_mu, f_dw.time, err_dw, dropout_time=drop,
                       title=name, path=out / "fig4_fused_error.png")
    F.fig_range_error_pdfs(range_error_samples(sim, closed, err_mu, f_mu), title=name,
                           path=out / "fig5_range_error_pdf.png")
    files += [out / "fig4_fused_error.png", out / "fig5_range_error_pdf.png"]
    return files


def _dropout_time(sim: SimulationResult) -> float | None:
    stops = [s.stop_time for s in sim.scenario.simulation if np.isfinite(s.stop_time)]
    return float(min(stops)) if stops else None


def _num(v: float | None, fmt: str) -> str:
    return "null" if v is None else format(v, fmt)


def _secs(v: float | None) -> str:
    return "never" if v is None else f"{v:.1f}"


def _at(v: float | None) -> str:
    return "never" if v is None else f"{v:.1f} s"


def _pct(v: float) -> str:
    return "n/a" if np.isnan(v) else f"{100 * v:.2f} %"


def _rate(v: float) -> str:
    return "n/a" if np.isnan(v) else f"{v:.1f}"


def _tracks_note(a: AssociationScore) -> str:
    extra = []
    if a.duplicates:
        extra.append(f"{a.duplicates} duplicate{'s' if a.duplicates > 1 else ''}")
    if a.false_tracks:
        extra.append(f"{a.false_tracks} false")
    if a.successions > 0:
        extra.append(f"{a.successions} re-started")
    return f"{a.tracks}" + (f" ({', '.join(extra)})" if extra else "")


def summary_table(metrics: RunMetrics) -> str:
    """The printed summary of a run: the estimate per component, convergence per sensor,
    association and fused-plot errors."""
    m = metrics
    head = (f"scenario {m.scenario} (seed {m.seed}), estimator {m.estimator}, reference "
            f"{m.reference}: {m.plots} plots")
    speed = f"closed loop at {m.plots_per_second:.0f} plots/s"
    lines = [f"{head}, {speed}"] if len(head) + len(speed) < 99 else [f"{head},", f"  {speed}"]
    lines += ["", "relative bias at the end of the run against the truth"]
    widths = ((7, "<"), (10, "<"), (4, "<"), (10, ">"), (10, ">"), (9, ">"), (8, ">"),
              (12, ">"), (9, ">"), (9, ">"))

    def row(*cells: str) -> str:
        return " ".join(f"{c:{a}{w}}" for c, (w, a) in zip(cells, widths, strict=True))

    hdr = row("sensor", "component", "unit", "estimate", "truth", "error", "sqrtCRLB",
              "err/sqrtCRLB", "conv2 (s)", "conv3 (s)")
    lines += [hdr, "-" * len(hdr)]
    for sid, v in m.sensors.items():
        for c, d in v.components.items():
            fmt = ".3f" if c == "range" else ".4f"
            lines.append(row(
                sid, c, d.unit, _num(d.estimate, fmt), format(d.truth, fmt), _num(d.error, fmt),
                format(d.sqrt_crlb, fmt), _num(d.error_over_sqrt_crlb, ".2f"),
                _secs(v.convergence_2sigma.component_time_s.get(c)),
                _secs(v.convergence_3sigma.component_time_s.get(c))))
    for sid, v in m.sensors.items():
        c2, c3 = v.convergence_2sigma, v.convergence_3sigma
        worst = ("" if c3.max_ratio_after is None else
                 f", largest err/sqrtCRLB after conv3 {c3.max_ratio_after:.2f}")
        lines.append(f"{sid} (all components): conv2 {_at(c2.time_s)}, conv3 {_at(c3.time_s)}"
                     f"{worst}")
    lines.append("conv2/conv3: seconds after which |error| stays within 2/3 sqrt(CRLB(t))")
    a = m.association
    c, o = a.closed_after_convergence, a.open_after_convergence
    all_converge = all(v.convergence_3sigma.time_s is not None for v in m.sensors.values())
    when = ("all estimates within 3 sqrt(CRLB(t))" if all_converge else
            "the latest conv3 of the sensors that converge")
    cq, oq = c.tracking, o.tracking
    clutter = (f"  clutter plots on confirmed tracks ({cq.clutter_plots} plots): closed loop "
               f"{_pct(cq.clutter_on_tracks_fraction)}, open loop "
               f"{_pct(oq.clutter_on_tracks_fraction)}" if cq.clutter_plots else
               "  clutter plots: none")
    lines += [
        "",
        f"association accuracy after {a.scored_after_s:.1f} s ({when})",
        f"  target plots on their target's main track: closed loop {_pct(c.accuracy)}, "
        f"open loop {_pct(o.accuracy)}",
        clutter,
        f"confirmed tracks for {c.targets} targets (one each when association is perfect)",
        f"  closed loop {_tracks_note(c)}, open loop {_tracks_note(o)}",
        "  duplicate: a second track on a target, never its main one; re-started: a track "
        "begun",
        "  after the target's earlier track was lost; false: a track mostly of clutter",
        f"  false tracks per hour: closed loop {_rate(cq.false_tracks_per_hour)}, "
        f"open loop {_rate(oq.false_tracks_per_hour)}",
        f"  track breaks per target-hour: closed loop {_rate(cq.track_breaks_per_target_hour)}, "
        f"open loop {_rate(oq.track_breaks_per_target_hour)}",
    ]
    fb = m.fused_error

    def enu(v: tuple[float, float, float]) -> str:
        return ", ".join(f"{x:.1f}" for x in v)

    lines += ["", "fused-plot error against the truth (the reference radar's own bias remains)",
              f"{'':<28}  {'mean E, N, U (m)':<24}  RMS E, N, U (m)"]
    for key, label in (("mu_deca", "mu-DECA"), ("dynamic_weighted", "dynamic weighted fusion"),
                       ("reference_radar", "reference radar's own plots")):
        lines.append(f"{label:<28}  {enu(fb[key].mean_m):<24}  {enu(fb[key].rms_m)}")
    if m.adsb_absolute is not None:
        from mudeca.scenarios.evaluation.adsb_run import adsb_summary_lines

        lines += adsb_summary_lines(m.adsb_absolute)
    return "\n".join(lines)
