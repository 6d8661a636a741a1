"""Helpers the ``mudeca`` subcommands share (:mod:`~mudeca.scenarios.cli`, ``cli_adsb``).

Reading plots with their warnings on stderr, the closed loop on a table, the
printed estimate, the report page.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence

from mudeca.bias.relative import RankDeficientWarning, RelativeBias
from mudeca.scenarios.cli_args import _loop_config, estimator_options
from mudeca.scenarios.io import read_plots
from mudeca.scenarios.io.errors import InputError, InputWarning
from mudeca.tracker.sensors import BIAS_UNITS, SensorSet

__all__ = ["adsb_extra", "and_list", "closed_loop", "print_estimate", "radar_plots",
           "read_plots_reported", "report_warnings", "write_report"]


def print_estimate(est: RelativeBias, sensors: SensorSet) -> None:
    d = est.to_dict(sensors)
    print(f"reference {est.reference}; {est.n_pairs} aligned groups")
    print(f"{'sensor':<10}{'component':<11}{'estimate':>12}{'sigma':>11}  unit")
    for s in sensors:
        if s.reference:
            continue
        for c in s.bias_components:
            unit = BIAS_UNITS[c]
            v, sg = d[s.id][c], d[s.id]["sigma"][c]
            vs = "null" if v is None else f"{v:12.4f}"
            ss = "null" if sg is None else f"{sg:11.4f}"
            print(f"{s.id:<10}{c:<11}{vs:>12}{ss:>11}  {unit}")


def report_warnings(caught: list[warnings.WarningMessage],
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


def and_list(names: Sequence[object]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    items = [str(n) for n in names if n]
    return ", ".join(items[:-1]) + " and " + items[-1] if len(items) > 1 else "".join(items)


def write_report(args: argparse.Namespace, table, sensors: SensorSet, labels, z, estimate,
                  history, notes: list[str]) -> str | None:
    """``--report DIR``: the report page (:mod:`mudeca.scenarios.report`); its path or None."""
    if not args.report:
        return None
    from mudeca.scenarios.report import ReportInputs, build_report

    inputs = ReportInputs(table, sensors, labels, z, estimate, history, args.estimator,
                          command=getattr(args, "command_line", ""), warnings=notes,
                          associated_by=getattr(args, "associate_by", None))
    return str(build_report(args.report, inputs))


def closed_loop(args: argparse.Namespace, sensors: SensorSet, table, fuse: bool,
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
    report_warnings(caught, notes)
    return res


def read_plots_reported(args: argparse.Namespace, sensors: SensorSet,
                        label_column: str | None = None, notes: list[str] | None = None):
    """``read_plots`` of ``args.plots``; its warnings printed one line each on stderr."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InputWarning)
        table = read_plots(args.plots, sensors, skip_invalid=args.skip_invalid,
                           label_column=label_column)
    report_warnings(caught, notes)
    return table


def radar_plots(args: argparse.Namespace, sensors: SensorSet, label_column: str | None = None,
                 notes: list[str] | None = None):
    """``read_plots_reported``, then the radar rows only (for a radar-only estimate).

    Returns the table, the radar sensors and the number of ADS-B plots left
    out (said on stderr, and in the summary).
    """
    from mudeca.scenarios.io.radar_table import radar_table

    table = read_plots_reported(args, sensors, label_column=label_column, notes=notes)
    try:
        table, radars, n_adsb, note = radar_table(table, sensors)
    except ValueError as err:
        raise InputError(f"{args.sensors}: {err}") from None
    if note is not None:
        print(f"mudeca: note: {note}", file=sys.stderr)
        if notes is not None:
            notes.append(note)
    if len(table.arrays) == 0:
        raise InputError(f"{args.plots}: no radar plots (only ADS-B rows): nothing to "
                         "register", path=str(args.plots))
    return table, radars, n_adsb


def adsb_extra(n_adsb: int) -> dict[str, int] | None:
    """``result.json``'s count of the ADS-B plots left out (when there were any)."""
    return {"adsb_plots_ignored": n_adsb} if n_adsb else None
