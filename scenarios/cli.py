"""The ``mudeca`` command line (CONTRACT.md section 5).

Every subcommand prints a short summary to stdout, writes machine-readable
results where ``--out`` says, exits 0 on success and 2 on bad input with one
line naming the file, row or key at fault (never a traceback for bad input).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from mudeca.bias.protocol import AssociatedBatch
from mudeca.bias.registry import ESTIMATORS, make_estimator
from mudeca.bias.relative import RankDeficientWarning, RelativeBias, history_frame
from mudeca.bias.solve import build_alignment
from mudeca.scenarios.io import (
    column_labels,
    read_plots,
    read_sensors,
    write_history_csv,
    write_plots,
    write_result_json,
    write_sensors,
)
from mudeca.scenarios.io.errors import InputError
from mudeca.tracker.sensors import SensorSet

EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive whole number, got {text!r}")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative seed, got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``mudeca``."""
    p = _Parser(prog="mudeca", description="Multi-radar relative-bias registration (mu-DECA).")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sub.add_parser("scenarios", help="list the built-in scenarios")

    sp = sub.add_parser("simulate", help="simulate a scenario: plots.csv, sensors.toml, truth.json")
    sp.add_argument("scenario", help="built-in scenario name or path to a scenario TOML")
    sp.add_argument("--out", required=True, help="output directory")
    sp.add_argument("--seed", type=_seed, default=None, help="random seed (default: the file's)")
    _trajectories_arg(sp)

    ep = sub.add_parser("estimate", help="estimate relative biases from plots")
    _plot_input_args(ep)
    ep.add_argument("--estimator", default="gls", choices=ESTIMATORS)
    ep.add_argument("--associate-by", default=None, metavar="COLUMN",
                    help="take plots as associated by this column (no association is run)")
    ep.add_argument("--out", default="result.json", help="estimate JSON (default result.json)")
    ep.add_argument("--history", default=None, help="estimate history CSV")
    ep.add_argument("--skip-invalid", action="store_true",
                    help="report unusable rows in 'rejected' instead of failing")
    ep.add_argument("--mode", default="joint", choices=("joint", "reference"),
                    help="joint solve over all overlapping pairs, or each radar vs the reference")
    ep.add_argument("--max-gap", type=_positive_float, default=None,
                    help="segment length in s (default 3 x the slowest radar's plot interval); "
                         "with --alignment interpolate the longest interpolation interval")
    _loop_options(ep)

    fp = sub.add_parser("fuse", help="closed loop: compensated, labelled plots and fused plots")
    _plot_input_args(fp)
    fp.add_argument("--estimator", default="gls", choices=ESTIMATORS)
    fp.add_argument("--out", required=True, help="output table (.csv or .parquet)")
    fp.add_argument("--skip-invalid", action="store_true",
                    help="report unusable rows instead of failing")
    _loop_options(fp)

    rp = sub.add_parser("run", help="run a scenario end to end through the closed loop")
    rp.add_argument("scenario", help="built-in scenario name or path to a scenario TOML")
    rp.add_argument("--seed", type=_seed, default=None, help="random seed (default: the file's)")
    rp.add_argument("--estimator", default="gls", choices=ESTIMATORS)
    rp.add_argument("--out", default=None, help="output directory (figures, metrics, history)")
    rp.add_argument("--no-figures", action="store_true", help="skip the figures")
    _trajectories_arg(rp)
    _loop_options(rp)

    cp = sub.add_parser("compare", help="Monte Carlo of estimators in the closed loop vs the CRLB")
    cp.add_argument("scenario", help="built-in scenario name or path to a scenario TOML")
    cp.add_argument("--runs", type=_positive_int, required=True, help="number of seeded runs")
    cp.add_argument("--estimators", type=_estimator_list, default=["ls", "gls", "rls", "ekf"],
                    help="comma-separated estimator names (default ls,gls,rls,ekf)")
    cp.add_argument("--out", default=None, help="output directory (compare.csv, figures)")
    cp.add_argument("--workers", type=_positive_int, default=1, help="local processes")
    cp.add_argument("--first-seed", type=_seed, default=0, help="seed of the first run")
    _trajectories_arg(cp)
    _loop_options(cp)
    return p


def _estimator_list(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in ESTIMATORS]
    if not names or bad:
        raise argparse.ArgumentTypeError(
            f"unknown estimator {', '.join(bad) or text!r}; choose from {', '.join(ESTIMATORS)}")
    return names


def _triple_of(text: str, allow_zero: bool) -> tuple[float, float, float]:
    """Parse ``R,AZ,EL``: three finite numbers, positive (or >= 0 with ``allow_zero``)."""
    parts = text.split(",")
    try:
        vals = tuple(float(x) for x in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected R,AZ,EL numbers, got {text!r}") from None
    ok = all(np.isfinite(v) and (v >= 0 if allow_zero else v > 0) for v in vals)
    if len(vals) != 3 or not ok:
        what = "numbers >= 0" if allow_zero else "positive numbers"
        raise argparse.ArgumentTypeError(f"expected three {what} R,AZ,EL, got {text!r}")
    return vals  # type: ignore[return-value]


def _triple(text: str) -> tuple[float, float, float]:
    return _triple_of(text, allow_zero=False)


def _triple_nonneg(text: str) -> tuple[float, float, float]:
    return _triple_of(text, allow_zero=True)


def estimator_options(args: argparse.Namespace) -> dict:
    """Estimator keyword options from the command line (only those given)."""
    name = getattr(args, "estimator", None)
    opts: dict = {}
    if getattr(args, "forgetting", None) is not None and name == "rls":
        opts["forgetting"] = args.forgetting
    if getattr(args, "window", None) is not None and name == "sliding":
        opts["window"] = args.window
    if getattr(args, "bias_noise", None) is not None and name == "ekf":
        opts["bias_noise"] = tuple(args.bias_noise)
    return opts


def _probability(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a probability, got {text!r}") from None
    if not 0.0 < v < 1.0:
        raise argparse.ArgumentTypeError(f"expected a probability in (0, 1), got {text!r}")
    return v


def _plot_input_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("plots", help="plots table (.csv or .parquet)")
    p.add_argument("--sensors", required=True, help="sensors TOML")
    p.add_argument("--reference", default=None, help="reference sensor id (overrides the file)")


def _trajectories_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trajectories", default=None, metavar="FILE",
                   help="OpenSky state-vector CSV for scenarios of real aircraft (opensky)")


def _loop_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--update-interval", type=_positive_float, default=None,
                   help="seconds of data between estimate updates (default 1 s in the closed "
                        "loop; estimate --associate-by: duration / 200, at least 1 s)")
    p.add_argument("--alignment", default="segment", choices=("segment", "interpolate"),
                   help="time alignment of the radars' plots: line fits over short segments, "
                        "every plot used once (default), or interpolation of the faster radar")
    e = p.add_argument_group("estimator options")
    e.add_argument("--forgetting", type=_positive_float, default=None, metavar="S",
                   help="rls: exponential forgetting time constant, s (default 120)")
    e.add_argument("--window", type=_positive_float, default=None, metavar="S",
                   help="sliding: window length, s (default 60)")
    e.add_argument("--bias-noise", type=_triple_nonneg, default=None, metavar="R,AZ,EL",
                   help="ekf: random-walk intensity of the bias states, m/sqrt(s),deg/sqrt(s),"
                        "deg/sqrt(s) (default 0: constant biases)")
    g = p.add_argument_group("closed loop")
    g.add_argument("--gate", type=_probability, default=0.99, metavar="P",
                   help="chi-square gate probability (default 0.99)")
    g.add_argument("--association", default="gnn", choices=("gnn", "nn"),
                   help="global or greedy nearest neighbour (default gnn)")
    g.add_argument("--bias-prior", type=_triple, default=(1000.0, 1.5, 1.5), metavar="R,AZ,EL",
                   help="1-sigma prior of the relative bias, m,deg,deg (default 1000,1.5,1.5)")
    g.add_argument("--accel", type=_positive_float, default=20.0, metavar="M_S2",
                   help="tracks' white-noise acceleration, m/s^2 (default 20)")


def _loop_config(args: argparse.Namespace):
    from mudeca.association.assign import GlobalNearestNeighbour, NearestNeighbour
    from mudeca.bias.loop import LoopConfig

    associator = {"gnn": GlobalNearestNeighbour, "nn": NearestNeighbour}[args.association]()
    r, az, el = args.bias_prior  # m, deg, deg at the boundary; the loop holds m, rad, rad
    return LoopConfig(gate_probability=args.gate, association=associator,
                      update_interval=args.update_interval or 1.0,
                      bias_prior_sigma=(r, float(np.radians(az)), float(np.radians(el))),
                      accel_std=args.accel)


def _print_estimate(est: RelativeBias, sensors: SensorSet) -> None:
    d = est.to_dict(sensors)
    print(f"reference {est.reference}; {est.n_pairs} aligned groups")
    print(f"{'sensor':<10}{'component':<11}{'estimate':>12}{'sigma':>11}  unit")
    for s in sensors:
        if s.reference:
            continue
        for c in s.components:
            unit = "m" if c == "range" else "deg"
            v, sg = d[s.id][c], d[s.id]["sigma"][c]
            vs = "null" if v is None else f"{v:12.4f}"
            ss = "null" if sg is None else f"{sg:11.4f}"
            print(f"{s.id:<10}{c:<11}{vs:>12}{ss:>11}  {unit}")


def _report_warnings(caught: list[warnings.WarningMessage]) -> None:
    seen = set()
    for w in caught:
        msg = str(w.message)
        if msg not in seen:
            seen.add(msg)
            print(f"mudeca: warning: {msg}", file=sys.stderr)


def cmd_scenarios(args: argparse.Namespace) -> int:
    from mudeca.scenarios.simulation.library import list_scenarios

    items = list_scenarios()
    width = max(len(n) for n, _ in items)
    for name, desc in items:
        print(f"{name:<{width}}  {desc}")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from mudeca.scenarios.evaluation.truth import absolute_bias_table, relative_truth
    from mudeca.scenarios.simulation.library import load_scenario
    from mudeca.scenarios.simulation.simulate import simulate

    scen = load_scenario(args.scenario, args.trajectories)
    sim = simulate(scen, seed=args.seed)
    out = Path(args.out)
    _mkdir(out)
    write_plots(sim.plots, out / "plots.csv")
    write_sensors(sim.sensors, out / "sensors.toml")
    truth = relative_truth(sim)
    write_result_json(
        out / "truth.json", sim.sensors.reference.id, "truth", truth.to_dict(sim.sensors),
        len(sim.plots), [],
        extra={"scenario": scen.name, "seed": sim.seed, "absolute": absolute_bias_table(sim)},
    )
    if np.any(sim.time_varying):
        t0, t1 = float(sim.plots["time"].min()), float(sim.plots["time"].max())
        times = np.linspace(t0, t1, 101)[1:]
        hist = [relative_truth(sim, t) for t in times]
        write_history_csv(out / "truth_history.csv", history_frame(hist, sim.sensors))
    print(f"{scen.name}: {len(sim.plots)} plots from {len(sim.sensors)} radars, seed {sim.seed}")
    _print_estimate(truth, sim.sensors)
    extra = f" and {out / 'truth_history.csv'}" if np.any(sim.time_varying) else ""
    print(f"wrote {out / 'plots.csv'}, {out / 'sensors.toml'}, {out / 'truth.json'}{extra}")
    return 0


def _mkdir(path: Path) -> None:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"{path}: cannot create output directory ({err.strerror})") from None


def cmd_estimate(args: argparse.Namespace) -> int:
    sensors = read_sensors(args.sensors, reference=args.reference)
    if args.associate_by is None:
        return _estimate_closed_loop(args, sensors)
    table = read_plots(args.plots, sensors, skip_invalid=args.skip_invalid,
                       label_column=args.associate_by)
    labels = table.labels if table.labels is not None else column_labels(table,
                                                                          args.associate_by)
    plots = table.arrays
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RankDeficientWarning)
        est, history = run_batches(plots, labels, sensors, args.estimator,
                                   args.update_interval, mode=args.mode, max_gap=args.max_gap,
                                   scheme=args.alignment, **estimator_options(args))
        from mudeca.bias.solve import warn_undetermined

        warn_undetermined(sensors, est)
    _report_warnings(caught)
    al = build_alignment(plots, labels, sensors, args.mode, args.max_gap)
    used = al.used_plots()
    write_result_json(args.out, sensors.reference.id, args.estimator, est.to_dict(sensors),
                      int(used.size), table.rejected)
    if args.history:
        write_history_csv(args.history, history_frame(history, sensors))
    _print_estimate(est, sensors)
    extra = f", {len(table.rejected)} rejected" if table.rejected else ""
    print(f"{used.size} plots used{extra}; wrote {args.out}"
          + (f" and {args.history}" if args.history else ""))
    return 0


def _closed_loop(args: argparse.Namespace, sensors: SensorSet, table, fuse: bool):
    from mudeca.bias.loop import loop_estimator, run_loop

    config = _loop_config(args)
    est = loop_estimator(args.estimator, sensors, config, scheme=args.alignment,
                         **estimator_options(args))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RankDeficientWarning)
        res = run_loop(table.arrays, sensors, est, config, fuse=fuse)
        from mudeca.bias.solve import warn_undetermined

        warn_undetermined(sensors, res.estimate)
    _report_warnings(caught)
    return res


def _estimate_closed_loop(args: argparse.Namespace, sensors: SensorSet) -> int:
    table = read_plots(args.plots, sensors, skip_invalid=args.skip_invalid)
    res = _closed_loop(args, sensors, table, fuse=False)
    used = int((res.labels >= 0).sum())
    write_result_json(args.out, sensors.reference.id, args.estimator,
                      res.estimate.to_dict(sensors), used, table.rejected)
    if args.history:
        write_history_csv(args.history, history_frame(res.history, sensors))
    _print_estimate(res.estimate, sensors)
    n_tracks = np.unique(res.labels[res.labels >= 0]).size
    extra = f", {len(table.rejected)} rejected" if table.rejected else ""
    print(f"closed loop: {used} of {len(table.arrays)} plots associated with {n_tracks} tracks"
          f"{extra}; wrote {args.out}" + (f" and {args.history}" if args.history else ""))
    return 0


def cmd_fuse(args: argparse.Namespace) -> int:
    import pandas as pd
    from mudeca.tracker.measurement import wrap_azimuth_deg

    sensors = read_sensors(args.sensors, reference=args.reference)
    table = read_plots(args.plots, sensors, skip_invalid=args.skip_invalid)
    res = _closed_loop(args, sensors, table, fuse=True)
    frame = table.frame.copy()
    n = len(frame)
    comp = np.full((n, 3), np.nan)
    track = np.full(n, -1, dtype=np.int64)
    valid = np.flatnonzero(table.valid)
    comp[valid] = res.z_compensated
    track[valid] = res.labels
    is3 = sensors.is_3d[table.arrays.sensor]
    comp[valid[~is3], 2] = np.nan
    frame.insert(0, "kind", "plot")
    frame["range_compensated"] = comp[:, 0]
    frame["azimuth_compensated"] = np.where(np.isnan(comp[:, 1]), np.nan,
                                            wrap_azimuth_deg(np.degrees(comp[:, 1])))
    frame["elevation_compensated"] = np.degrees(comp[:, 2])
    frame["track"] = track
    fused = res.fused.to_frame()
    fused.insert(0, "kind", "fused")
    out = pd.concat([frame, fused], ignore_index=True, sort=False)
    write_plots(out, args.out)
    _print_estimate(res.estimate, sensors)
    print(f"{len(frame)} plots ({int((track >= 0).sum())} associated, "
          f"{np.unique(track[track >= 0]).size} tracks) and {len(fused)} fused plots; "
          f"wrote {args.out}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from mudeca.scenarios.evaluation.run import run_scenario, summary_table
    from mudeca.scenarios.simulation.library import load_scenario

    scen = load_scenario(args.scenario, args.trajectories)
    out = Path(args.out) if args.out else None
    if out is not None:
        _mkdir(out)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficientWarning)
        rep = run_scenario(scen, seed=args.seed, estimator=args.estimator,
                           config=_loop_config(args), out=out, figures=not args.no_figures,
                           scheme=args.alignment, estimator_options=estimator_options(args))
    print(summary_table(rep.metrics))
    if out is not None:
        print(f"wrote {out}/metrics.json, history.csv, result.json, truth.json"
              + ("" if args.no_figures else " and fig2-fig5 PNGs"))
    return 0


def run_batches(plots, labels, sensors: SensorSet, estimator: str,
                update_interval: float | None = None, **options):
    """Feed associated plots to an estimator in time order, one batch per update interval.

    Returns the final estimate and the estimate after every batch (the history).
    """
    est = make_estimator(estimator, sensors, **_estimator_options(estimator, options))
    order = np.argsort(plots.time, kind="stable")
    t = plots.time[order]
    t0, t1 = float(t[0]), float(t[-1])
    dt = update_interval or max(1.0, (t1 - t0) / 200.0)
    edges = np.arange(t0 + dt, t1 + dt, dt)
    cuts = np.searchsorted(t, edges, side="right")
    history: list[RelativeBias] = []
    start = 0
    for cut in cuts:
        if cut <= start:
            continue
        idx = order[start:cut]
        est.update(AssociatedBatch.of(plots.take(idx), labels[idx]))
        cur = est.estimate()
        if cur.determined.any():
            history.append(cur)
        start = cut
    if start < len(order):
        idx = order[start:]
        est.update(AssociatedBatch.of(plots.take(idx), labels[idx]))
    final = est.finalize()
    return final, history


def _estimator_options(name: str, options: dict) -> dict:
    allowed = {"ls": ("mode", "max_gap", "scheme"), "gls": ("mode", "max_gap", "scheme"),
               "sliding": ("mode", "max_gap", "scheme", "window"),
               "rls": ("max_gap", "scheme", "forgetting"), "ekf": ("bias_noise",)}[name]
    return {k: v for k, v in options.items() if k in allowed and v is not None}


def cmd_compare(args: argparse.Namespace) -> int:
    from mudeca.scenarios.evaluation.compare import compare, write_compare
    from mudeca.scenarios.simulation.library import load_scenario

    scen = load_scenario(args.scenario, args.trajectories)
    out = Path(args.out) if args.out else None
    if out is not None:
        _mkdir(out)
    t0 = time.perf_counter()
    table, extra = compare(scen, args.runs, args.estimators, workers=args.workers,
                           first_seed=args.first_seed, config=_loop_config(args))
    elapsed = time.perf_counter() - t0
    cols = ["estimator", "sensor", "component", "unit", "rmse", "sqrt_crlb",
            "rmse_over_sqrt_crlb", "anees", "anees_lo", "anees_hi", "convergence_s",
            "association", "nis", "nis_lo", "nis_hi", "nis_bins_inside", "seconds_per_run"]
    import pandas as pd

    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(table[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(f"{args.runs} runs x {len(args.estimators)} estimators in {elapsed:.1f} s "
          f"({args.workers} worker{'s' if args.workers > 1 else ''})")
    if out is not None:
        write_compare(table, extra, out, scen.name)
        print(f"wrote {out}/compare.csv and figures")
    return 0


COMMANDS = {
    "compare": cmd_compare,
    "scenarios": cmd_scenarios,
    "simulate": cmd_simulate,
    "estimate": cmd_estimate,
    "fuse": cmd_fuse,
    "run": cmd_run,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mudeca`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except InputError as err:
        print(f"mudeca {args.command}: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as err:
        name = getattr(err, "filename", None) or ""
        print(f"mudeca {args.command}: error: {name}: {err.strerror or err}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
