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

from mudeca.bias.labelled import estimate_labelled
from mudeca.bias.registry import ESTIMATORS
from mudeca.bias.relative import RankDeficientWarning, RelativeBias, history_frame
from mudeca.scenarios.io import (
    column_labels,
    fused_table,
    read_plots,
    read_sensors,
    write_history_csv,
    write_plots,
    write_result_json,
)
from mudeca.scenarios.io.checks import check_writable
from mudeca.scenarios.io.errors import InputError, InputWarning
from mudeca.tracker.sensors import SensorSet

EXIT_BAD_INPUT = 2


class _HelpFormatter(argparse.HelpFormatter):
    """Help that shows each option's default, unless it has none or its text already says."""

    def __init__(self, prog: str, **kwargs) -> None:
        super().__init__(prog, **kwargs)
        self._action_max_length = 14  # room for the command names in the top-level list

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if ("default" in text or action.required or not action.option_strings
                or action.default in (None, False, argparse.SUPPRESS)):
            return text
        return f"{text} (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit 2) and defaults in the help."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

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


ESTIMATOR_HELP = ("relative-bias estimator: ls (batch least squares, the paper's eq. 17), "
                  "gls (least squares weighted by the pair covariance), sliding (gls over a "
                  "sliding window), rls (recursive gls with forgetting) or ekf (bias states "
                  "in each track's filter)")
SCENARIO_HELP = "built-in scenario name (see 'mudeca scenarios') or path to a scenario TOML"
SEED_HELP = "random seed (default: the scenario file's)"
CLOSED_LOOP_INTERVAL = ("seconds of data between estimate updates in the closed loop; each "
                        "update's estimate compensates the plots that follow (default: 1 s)")
EPILOG = ("Run 'mudeca COMMAND --help' for a command's options. A first session: "
          "'mudeca scenarios', then 'mudeca run shipborne --out run1'.")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``mudeca``."""
    from mudeca import __version__

    p = _Parser(prog="mudeca", epilog=EPILOG,
                description="Multi-radar relative-bias registration: the mu-DECA closed loop "
                            "(compensate, associate, re-estimate).")
    p.add_argument("--version", action="version", version=f"mudeca {__version__}",
                   help="print the version and exit")
    sub = p.add_subparsers(dest="command", title="commands", metavar="COMMAND",
                           parser_class=_Parser)

    sub.add_parser("scenarios", help="list the built-in scenarios",
                   description="List the built-in scenarios, one line each.")

    sp = sub.add_parser("simulate", help="simulate a scenario: plots.csv, sensors.toml, truth.json",
                        description="Simulate a scenario and write its plots (with truth "
                                    "columns), sensors file and true relative biases.")
    sp.add_argument("scenario", help=SCENARIO_HELP)
    sp.add_argument("--out", required=True, metavar="DIR", help="output directory")
    sp.add_argument("--seed", type=_seed, default=None, metavar="N", help=SEED_HELP)
    _trajectories_arg(sp)

    ep = sub.add_parser("estimate", help="estimate relative biases from plots",
                        description="Estimate relative biases from the plots of unlabelled, "
                                    "non-cooperative targets through the closed loop, or from "
                                    "plots already associated (--associate-by).")
    _plot_input_args(ep)
    ep.add_argument("--estimator", default="gls", choices=ESTIMATORS, help=ESTIMATOR_HELP)
    ep.add_argument("--associate-by", default=None, metavar="COLUMN",
                    help="take plots as associated by this column (e.g. a Mode S address); "
                         "no association is run")
    ep.add_argument("--out", default="result.json", metavar="FILE", help="estimate JSON")
    ep.add_argument("--history", default=None, metavar="FILE",
                    help="also write the estimate after every update to this CSV")
    ep.add_argument("--skip-invalid", action="store_true",
                    help="report unusable rows in 'rejected' instead of failing")
    _report_arg(ep)
    ep.add_argument("--mode", default="joint", choices=("joint", "reference"),
                    help="with --associate-by: joint solve over all overlapping pairs, or each "
                         "radar against the reference")
    ep.add_argument("--max-gap", type=_positive_float, default=None, metavar="S",
                    help="with --associate-by: segment length in s (default: 3 x the slowest "
                         "radar's plot interval); with --alignment interpolate the longest "
                         "interpolation interval")
    _loop_options(ep, "seconds of data between estimate updates: in the closed loop (default: "
                      "1 s); with --associate-by the length of each batch fed to the estimator "
                      "(default: the data's duration / 200, at least 1 s)",
                  loop_title="closed loop (not used with --associate-by)")

    fp = sub.add_parser("fuse", help="closed loop: compensated, labelled plots and fused plots",
                        description="Run the closed loop and write every input plot with its "
                                    "compensated values and track label, then the fused plots.")
    _plot_input_args(fp)
    fp.add_argument("--estimator", default="gls", choices=ESTIMATORS, help=ESTIMATOR_HELP)
    fp.add_argument("--out", required=True, metavar="FILE",
                    help="output table (.csv or .parquet)")
    fp.add_argument("--skip-invalid", action="store_true",
                    help="leave unusable rows uncompensated (track -1) instead of failing")
    _report_arg(fp)
    _loop_options(fp, CLOSED_LOOP_INTERVAL)

    rp = sub.add_parser("run", help="run a scenario end to end through the closed loop",
                        description="Simulate a scenario, run the closed loop (and, to compare, "
                                    "the open loop) and score it against the truth.")
    rp.add_argument("scenario", help=SCENARIO_HELP)
    rp.add_argument("--seed", type=_seed, default=None, metavar="N", help=SEED_HELP)
    rp.add_argument("--estimator", default="gls", choices=ESTIMATORS, help=ESTIMATOR_HELP)
    rp.add_argument("--out", default=None, metavar="DIR",
                    help="output directory for figures, metrics.json, history.csv, result.json "
                         "and truth.json (default: print the summary only)")
    rp.add_argument("--no-figures", action="store_true", help="skip the figures")
    _trajectories_arg(rp)
    _loop_options(rp, CLOSED_LOOP_INTERVAL)

    cp = sub.add_parser("compare", help="Monte Carlo of estimators in the closed loop vs the CRLB",
                        description="Seeded Monte Carlo runs of a scenario, each estimator in "
                                    "the closed loop on the same plots, scored against the "
                                    "truth and the Cramer-Rao bound.")
    cp.add_argument("scenario", help=SCENARIO_HELP)
    cp.add_argument("--runs", type=_positive_int, required=True, metavar="N",
                    help="number of seeded runs")
    cp.add_argument("--estimators", type=_estimator_list, metavar="NAMES",
                    default=["ls", "gls", "rls", "ekf"],
                    help=f"comma-separated estimator names from {', '.join(ESTIMATORS)} "
                         "(default: ls,gls,rls,ekf)")
    cp.add_argument("--out", default=None, metavar="DIR",
                    help="output directory for compare.csv and the figures "
                         "(default: print the tables only)")
    cp.add_argument("--workers", type=_positive_int, default=1, metavar="N",
                    help="local processes")
    cp.add_argument("--first-seed", type=_seed, default=0, metavar="SEED",
                    help="seed of the first run (run k uses first seed + k)")
    _trajectories_arg(cp)
    _loop_options(cp, CLOSED_LOOP_INTERVAL)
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
    p.add_argument("--sensors", required=True, metavar="FILE", help="sensors TOML")
    p.add_argument("--reference", default=None, metavar="ID",
                   help="reference sensor id (default: the sensor marked reference in the "
                        "sensors file)")


def _report_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--report", default=None, metavar="DIR",
                   help="also write DIR/index.html: a self-contained page (figures embedded) "
                        "to judge the registration without truth")


def _trajectories_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trajectories", default=None, metavar="FILE",
                   help="OpenSky state-vector CSV for scenarios of real aircraft (opensky)")


def _loop_options(p: argparse.ArgumentParser, update_interval_help: str,
                  loop_title: str = "closed loop") -> None:
    p.add_argument("--update-interval", type=_positive_float, default=None, metavar="S",
                   help=update_interval_help)
    p.add_argument("--alignment", default="segment", choices=("segment", "interpolate"),
                   help="time alignment of the radars' plots: line fits over short segments, "
                        "every plot used once (default), or interpolation of the faster radar")
    e = p.add_argument_group("estimator options")
    e.add_argument("--forgetting", type=_positive_float, default=None, metavar="S",
                   help="rls: exponential forgetting time constant, s (default: 120)")
    e.add_argument("--window", type=_positive_float, default=None, metavar="S",
                   help="sliding: window length, s (default: 60)")
    e.add_argument("--bias-noise", type=_triple_nonneg, default=None, metavar="R,AZ,EL",
                   help="ekf: random-walk intensity of the bias states, m/sqrt(s),deg/sqrt(s),"
                        "deg/sqrt(s) (default: 0, constant biases)")
    g = p.add_argument_group(loop_title)
    g.add_argument("--gate", type=_probability, default=0.99, metavar="P",
                   help="chi-square gate probability")
    g.add_argument("--association", default="gnn", choices=("gnn", "nn"),
                   help="global (gnn) or greedy (nn) nearest-neighbour assignment")
    g.add_argument("--bias-prior", type=_triple, default=(1000.0, 1.5, 1.5), metavar="R,AZ,EL",
                   help="1-sigma prior of the relative bias, m,deg,deg (default: 1000,1.5,1.5)")
    g.add_argument("--accel", type=_positive_float, default=20.0, metavar="M_S2",
                   help="tracks' white-noise acceleration, m/s^2")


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


def _print_true_bias(truth: RelativeBias, absolute: dict[str, dict], sensors: SensorSet) -> None:
    """The simulated (true) biases: relative to the reference and each radar's own."""
    d = truth.to_dict(sensors)
    print(f"true bias (measured minus true) at the end of the run; relative: against the "
          f"reference {truth.reference}")
    print(f"{'sensor':<10}{'component':<11}{'relative':>12}{'absolute':>12}  unit")
    for s in sensors:
        for c in s.components:
            unit = "m" if c == "range" else "deg"
            v, a = d[s.id][c], absolute[s.id][c]
            vs = "null" if v is None else f"{v:12.4f}"
            print(f"{s.id:<10}{c:<11}{vs:>12}{a:12.4f}  {unit}")


def _wrote(out: Path, files: Sequence[Path]) -> str:
    """``wrote DIR/: a, b, c`` naming every file written into ``out``."""
    import textwrap

    names = [str(f.relative_to(out)) if f.is_relative_to(out) else str(f) for f in files]
    return textwrap.fill(f"wrote {out}/: {', '.join(names)}", width=100,
                         subsequent_indent="  ", break_on_hyphens=False,
                         break_long_words=False)


def _report_warnings(caught: list[warnings.WarningMessage],
                     notes: list[str] | None = None) -> None:
    """Print each distinct warning once on stderr (and append it to ``notes``)."""
    seen = set()
    for w in caught:
        msg = str(w.message)
        if msg not in seen:
            seen.add(msg)
            print(f"mudeca: warning: {msg}", file=sys.stderr)
            if notes is not None:
                notes.append(msg)


def _and(names: Sequence[object]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    items = [str(n) for n in names if n]
    return ", ".join(items[:-1]) + " and " + items[-1] if len(items) > 1 else "".join(items)


def _write_report(args: argparse.Namespace, table, sensors: SensorSet, labels, z, estimate,
                  history, notes: list[str]) -> str | None:
    """``--report DIR``: the report page (:mod:`mudeca.scenarios.report`); its path or None."""
    if not args.report:
        return None
    from mudeca.scenarios.report import ReportInputs, build_report

    inputs = ReportInputs(table, sensors, labels, z, estimate, history, args.estimator,
                          command=getattr(args, "command_line", ""), warnings=notes,
                          associated_by=getattr(args, "associate_by", None))
    return str(build_report(args.report, inputs))


def cmd_scenarios(args: argparse.Namespace) -> int:
    from mudeca.scenarios.simulation.library import list_scenarios

    items = list_scenarios()
    width = max(len(n) for n, _ in items)
    for name, desc in items:
        print(f"{name:<{width}}  {desc}")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from mudeca.scenarios.evaluation.simulated import write_simulation
    from mudeca.scenarios.simulation.library import load_scenario
    from mudeca.scenarios.simulation.simulate import simulate

    scen = load_scenario(args.scenario, args.trajectories)
    sim = simulate(scen, seed=args.seed)
    out = Path(args.out)
    _mkdir(out)
    written = write_simulation(sim, out)
    print(f"{scen.name}: {len(sim.plots)} plots from {len(sim.sensors)} radars, seed {sim.seed}")
    _print_true_bias(written.truth, written.absolute, sim.sensors)
    names = [str(f) for f in written.files]  # plots, sensors, truth (and the truth history)
    print(f"wrote {', '.join(names[:3])}" + (f" and {names[3]}" if len(names) > 3 else ""))
    return 0


def _mkdir(path: Path) -> None:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"{path}: cannot create output directory ({err.strerror})") from None


def _check_outputs(args: argparse.Namespace, *files: str | None) -> None:
    """Before any work: a bad output path (file or ``--report`` folder) changes no file."""
    check_writable(*files)
    if args.report:
        from mudeca.scenarios.report import check_report_dir

        check_report_dir(args.report)


def cmd_estimate(args: argparse.Namespace) -> int:
    _check_outputs(args, args.out, args.history)
    sensors = read_sensors(args.sensors, reference=args.reference)
    if args.associate_by is None:
        return _estimate_closed_loop(args, sensors)
    notes: list[str] = []
    table = _read_plots(args, sensors, label_column=args.associate_by, notes=notes)
    labels = table.labels if table.labels is not None else column_labels(table,
                                                                          args.associate_by)
    plots = table.arrays
    t0 = float(plots.time.min())
    if args.update_interval is not None and not t0 + args.update_interval > t0:
        raise InputError(f"--update-interval {args.update_interval:g} s is below the resolution "
                         f"of the plot times of {args.plots} (about {np.spacing(abs(t0)):.3g} s "
                         f"at {t0:.6g} s)")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RankDeficientWarning)
        res = estimate_labelled(plots, labels, sensors, args.estimator, args.update_interval,
                                mode=args.mode, max_gap=args.max_gap, scheme=args.alignment,
                                **estimator_options(args))
        from mudeca.bias.solve import warn_undetermined

        warn_undetermined(sensors, res.estimate)
    _report_warnings(caught, notes)
    write_result_json(args.out, sensors.reference.id, args.estimator,
                      res.estimate.to_dict(sensors), res.plots_used, table.rejected)
    if args.history:
        write_history_csv(args.history, history_frame(res.history, sensors))
    from mudeca.bias.solve import compensate

    page = _write_report(args, table, sensors, labels, compensate(plots, res.estimate.matrix),
                         res.estimate, res.history, notes)
    _print_estimate(res.estimate, sensors)
    extra = f", {len(table.rejected)} rejected" if table.rejected else ""
    print(f"{res.plots_used} plots used{extra}; wrote {_and([args.out, args.history, page])}")
    return 0


def _closed_loop(args: argparse.Namespace, sensors: SensorSet, table, fuse: bool,
                 notes: list[str] | None = None):
    from mudeca.bias.loop import loop_estimator, run_loop

    config = _loop_config(args)
    est = loop_estimator(args.estimator, sensors, config, scheme=args.alignment,
                         **estimator_options(args))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RankDeficientWarning)
        res = run_loop(table.arrays, sensors, est, config, fuse=fuse)
        from mudeca.bias.solve import warn_undetermined

        warn_undetermined(sensors, res.estimate)
    _report_warnings(caught, notes)
    return res


def _read_plots(args: argparse.Namespace, sensors: SensorSet, label_column: str | None = None,
                notes: list[str] | None = None):
    """``read_plots`` of ``args.plots``; its warnings printed one line each on stderr."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InputWarning)
        table = read_plots(args.plots, sensors, skip_invalid=args.skip_invalid,
                           label_column=label_column)
    _report_warnings(caught, notes)
    return table


def _estimate_closed_loop(args: argparse.Namespace, sensors: SensorSet) -> int:
    notes: list[str] = []
    table = _read_plots(args, sensors, notes=notes)
    res = _closed_loop(args, sensors, table, fuse=False, notes=notes)
    used = int((res.labels >= 0).sum())
    write_result_json(args.out, sensors.reference.id, args.estimator,
                      res.estimate.to_dict(sensors), used, table.rejected)
    if args.history:
        write_history_csv(args.history, history_frame(res.history, sensors))
    page = _write_report(args, table, sensors, res.labels, res.z_compensated, res.estimate,
                         res.history, notes)
    _print_estimate(res.estimate, sensors)
    n_tracks = np.unique(res.labels[res.labels >= 0]).size
    extra = f", {len(table.rejected)} rejected" if table.rejected else ""
    print(f"closed loop: {used} of {len(table.arrays)} plots associated with {n_tracks} tracks"
          f"{extra}; wrote {_and([args.out, args.history, page])}")
    return 0


def cmd_fuse(args: argparse.Namespace) -> int:
    _check_outputs(args, args.out)
    sensors = read_sensors(args.sensors, reference=args.reference)
    notes: list[str] = []
    table = _read_plots(args, sensors, notes=notes)
    res = _closed_loop(args, sensors, table, fuse=True, notes=notes)
    out = fused_table(table, res, sensors)
    write_plots(out, args.out)
    page = _write_report(args, table, sensors, res.labels, res.z_compensated, res.estimate,
                         res.history, notes)
    _print_estimate(res.estimate, sensors)
    plot_rows = (out["kind"] == "plot").to_numpy()
    track = out["track"].to_numpy()[plot_rows]
    print(f"{int(plot_rows.sum())} plots ({int((track >= 0).sum())} associated, "
          f"{np.unique(track[track >= 0]).size} tracks) and {int((~plot_rows).sum())} fused "
          f"plots; wrote {_and([args.out, page])}")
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
        print(_wrote(out, rep.files))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from mudeca.scenarios.evaluation.compare import compare, summary_tables, write_compare
    from mudeca.scenarios.simulation.library import load_scenario

    scen = load_scenario(args.scenario, args.trajectories)
    out = Path(args.out) if args.out else None
    if out is not None:
        _mkdir(out)
    t0 = time.perf_counter()
    table, extra = compare(scen, args.runs, args.estimators, workers=args.workers,
                           first_seed=args.first_seed, config=_loop_config(args))
    elapsed = time.perf_counter() - t0
    print(summary_tables(table))
    print(f"{args.runs} runs x {len(args.estimators)} estimators in {elapsed:.1f} s "
          f"({args.workers} worker{'s' if args.workers > 1 else ''})")
    if out is not None:
        print(_wrote(out, write_compare(table, extra, out, scen.name)))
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
    import shlex

    args.command_line = shlex.join(["mudeca", *map(str, sys.argv[1:] if argv is None else argv)])
    if args.command is None:  # a bare ``mudeca``: the usage and the list of commands
        parser.print_help()
        return EXIT_BAD_INPUT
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
