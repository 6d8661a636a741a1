"""The ``mudeca`` command line's arguments: the parser, argument types and option groups.

:func:`build_parser` builds the whole parser (:mod:`mudeca.scenarios.cli` runs
the commands); the argument types turn text into checked values and reject the
rest with argparse's one-line usage error (exit 2).
"""

from __future__ import annotations

import argparse
import datetime as dt
import re

import numpy as np

from mudeca.bias.registry import ESTIMATORS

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


def _date(text: str) -> dt.date:
    try:
        if re.fullmatch(r"\d{4}-\d{2}-\d{2}", text):
            return dt.date.fromisoformat(text)
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"expected a date YYYY-MM-DD, got {text!r}")


_UNITS = {"": 1.0, "s": 1.0, "min": 60.0, "m": 60.0, "h": 3600.0, "d": 86400.0}


def parse_duration(text: str) -> float:
    """Seconds of a duration: ``900``, ``900s``, ``30min`` (or ``30m``), ``1h``, ``1.5h``, ``2d``.

    Raises
    ------
    argparse.ArgumentTypeError
        Not a positive number with one of those units (argparse's one-line error).
    """
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([a-zA-Z]*)\s*", text)
    unit = m.group(2).lower() if m else ""
    if m is None or unit not in _UNITS:
        raise argparse.ArgumentTypeError(
            f"expected a duration such as 900, 900s, 30min or 1h, got {text!r}")
    v = float(m.group(1)) * _UNITS[unit]
    if not np.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive duration, got {text!r}")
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
    sp.add_argument("--format", default="csv", choices=("csv", "asterix"),
                    help="asterix: also write the plots as plots.ast (CAT048, CAT034 north "
                         "markers) and each sensor's sac/sic in sensors.toml")
    _trajectories_arg(sp)

    vp = sub.add_parser("convert", help="ASTERIX recording (CAT048/034/021) to a plots table",
                        description="Read raw ASTERIX data blocks (CAT048 target reports, "
                                    "CAT034 north markers, CAT021 ADS-B) and write the plots "
                                    "of the sensors file's data sources (sac, sic).")
    vp.add_argument("recording", help="the recording: raw concatenated ASTERIX data blocks")
    vp.add_argument("--sensors", required=True, metavar="FILE",
                    help="sensors TOML; each sensor names its data source with sac, sic")
    vp.add_argument("--date", required=True, type=_date, metavar="YYYY-MM-DD",
                    help="UTC date of the recording's first record")
    vp.add_argument("--out", required=True, metavar="FILE",
                    help="plots table (.csv or .parquet)")
    vp.add_argument("--skip-invalid", action="store_true",
                    help="count and list malformed data blocks instead of failing")
    _quiet_arg(vp)

    ep = sub.add_parser("estimate", help="estimate relative biases from plots",
                        description="Estimate relative biases from the plots of unlabelled, "
                                    "non-cooperative targets through the closed loop, or from "
                                    "plots already associated (--associate-by).")
    _plot_input_args(ep, several=True)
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
    _quiet_arg(ep)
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
    _scale_out_args(ep)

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
    _quiet_arg(fp)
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
                    help="local processes, or the local Dask cluster's with --scheduler local "
                         "(default 1)")
    cp.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on the Dask distributed scheduler at ADDRESS (e.g. "
                         "tcp://10.0.0.5:8786), or 'local' for a local Dask cluster; the table "
                         "is the same as with local processes (needs mudeca[dask]; "
                         "default: no Dask)")
    cp.add_argument("--first-seed", type=_seed, default=0, metavar="SEED",
                    help="seed of the first run (run k uses first seed + k)")
    _trajectories_arg(cp)
    _quiet_arg(cp)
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


def _plot_input_args(p: argparse.ArgumentParser, several: bool = False) -> None:
    if several:
        p.add_argument("plots", nargs="+", metavar="PLOTS",
                       help="plots tables (.csv or .parquet); several are concatenated in "
                            "time (they may overlap)")
    else:
        p.add_argument("plots", help="plots table (.csv or .parquet)")
    p.add_argument("--sensors", required=True, metavar="FILE", help="sensors TOML")
    p.add_argument("--reference", default=None, metavar="ID",
                   help="reference sensor id (default: the sensor marked reference in the "
                        "sensors file)")


def _scale_out_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("scale-out (closed loop, gls/ls/ekf)")
    g.add_argument("--chunk", type=parse_duration, default=None, metavar="DURATION",
                   help="register in time chunks of DURATION (900, 900s, 30min, 1h): a closed-"
                        "loop pass over the first min(5 min, DURATION) gives a common start, "
                        "each chunk runs its own loop from it, and the chunks' information is "
                        "combined")
    g.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                   help="with --chunk: run the chunks on N local processes, or on the local "
                        "Dask cluster's with --scheduler local (default: this process)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="with --chunk: run the chunks on the Dask distributed scheduler at "
                        "ADDRESS (e.g. tcp://10.0.0.5:8786), or 'local' (needs mudeca[dask])")


def _report_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--report", default=None, metavar="DIR",
                   help="also write DIR/index.html: a self-contained page (figures embedded) "
                        "to judge the registration without truth")


def _quiet_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar (there is none either when stderr is not a terminal)")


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
