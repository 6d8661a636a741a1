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
from mudeca.bias.relative import RankDeficientWarning, RelativeBias, history_frame
from mudeca.scenarios.cli_args import (  # noqa: F401  (build_parser, _loop_config: public here)
    EXIT_BAD_INPUT,
    _loop_config,
    build_parser,
    estimator_options,
)
from mudeca.scenarios.cli_common import (
    adsb_extra,
    and_list,
    closed_loop,
    print_estimate,
    radar_plots,
    read_plots_reported,
    report_warnings,
    write_report,
)
from mudeca.scenarios.io import (
    column_labels,
    read_plots,
    read_sensors,
    write_history_csv,
    write_plots,
    write_result_json,
)
from mudeca.scenarios.io.checks import check_writable
from mudeca.scenarios.io.errors import InputError, InputWarning
from mudeca.scenarios.io.progress import show_progress
from mudeca.tracker.sensors import BIAS_UNITS, SensorSet


def _print_true_bias(truth: RelativeBias, absolute: dict[str, dict], sensors: SensorSet) -> None:
    """The simulated (true) biases: relative to the reference and each radar's own."""
    d = truth.to_dict(sensors)
    print(f"true bias (measured minus true) at the end of the run; relative: against the "
          f"reference {truth.reference}")
    print(f"{'sensor':<10}{'component':<11}{'relative':>12}{'absolute':>12}  unit")
    for s in sensors:
        for c in (s.components if s.reference else s.bias_components):
            unit = BIAS_UNITS[c]
            v, a = d[s.id].get(c), absolute[s.id].get(c)
            vs = "null" if v is None else f"{v:12.4f}"
            ab = "" if a is None else f"{a:12.4f}"
            print(f"{s.id:<10}{c:<11}{vs:>12}{ab:>12}  {unit}")


def _wrote(out: Path, files: Sequence[Path]) -> str:
    """``wrote DIR/: a, b, c`` naming every file written into ``out``."""
    import textwrap

    names = [str(f.relative_to(out)) if f.is_relative_to(out) else str(f) for f in files]
    return textwrap.fill(f"wrote {out}/: {', '.join(names)}", width=100,
                         subsequent_indent="  ", break_on_hyphens=False,
                         break_long_words=False)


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
    written = write_simulation(sim, out, asterix=args.format == "asterix")
    n_adsb = int(sim.sensors.is_adsb.sum())
    adsb = (f" and {n_adsb} ADS-B source{'s' if n_adsb > 1 else ''}" if n_adsb else "")
    print(f"{scen.name}: {len(sim.plots)} plots from {len(sim.sensors) - n_adsb} radars{adsb}, "
          f"seed {sim.seed}")
    from mudeca.scenarios.simulation.radar_view import radar_only

    _print_true_bias(written.truth, written.absolute, radar_only(sim)[0].sensors)
    names = [str(f) for f in written.files]  # plots, sensors, truth (history, plots.ast)
    print(f"wrote {', '.join(names[:3])}" + (f" and {', '.join(names[3:])}"
                                             if len(names) > 3 else ""))
    if written.date is not None:
        print(f"convert it with: mudeca convert {out / 'plots.ast'} --sensors "
              f"{out / 'sensors.toml'} --date {written.date.isoformat()} --out plots.csv")
    return 0


def cmd_convert(args: argparse.Namespace) -> int:
    from mudeca.scenarios.io.asterix import read_recording, recording_to_plots, summary_lines
    from mudeca.scenarios.io.checks import read_bytes
    from mudeca.scenarios.io.plots import _table_format

    _table_format(args.out)
    check_writable(args.out)
    sensors = read_sensors(args.sensors)
    raw = read_bytes(args.recording)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InputWarning)
        rec = read_recording(raw, args.recording, skip_invalid=args.skip_invalid,
                             progress=False if args.quiet else None)
        plots, summary = recording_to_plots(rec, sensors, args.date, args.sensors)
    report_warnings(caught)
    write_plots(plots, args.out)
    print("\n".join(summary_lines(rec, summary, args.out)))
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
    files, args.plots = list(args.plots), args.plots[0]
    if len(files) > 1 or any(v is not None for v in (args.chunk, args.workers, args.scheduler)):
        return _estimate_scaled(args, sensors, files)
    notes: list[str] = []
    from mudeca.scenarios.cli_adsb import adsb_loop, adsb_loop_applies, association_line

    if args.associate_by is None and sensors.is_adsb.any() and adsb_loop_applies(args, sensors):
        # absolute registration against ADS-B by the closed loop: its labels, then as below
        from dataclasses import replace

        table = read_plots_reported(args, sensors, notes=notes)
        cl, caught = adsb_loop(args, sensors, table, fuse=False)
        report_warnings(caught, notes)
        line = association_line(cl)
        notes.append(line)
        return _estimate_from_labels(args, sensors, replace(table, labels=cl.labels), True, 0,
                                     notes, lead=line + "; ")
    if args.associate_by is None:
        return _estimate_closed_loop(args, sensors)
    # absolute registration against ADS-B: the plots associated by Mode S address (another
    # column, another estimator: the radar plots only, as the closed loop)
    from mudeca.bias.adsb_registration import ADSB_ESTIMATORS

    use_adsb = (sensors.reference.is_adsb and args.estimator in ADSB_ESTIMATORS
                and args.associate_by == "address")
    if use_adsb:
        table, n_adsb = read_plots_reported(args, sensors, notes=notes), 0
        if table.arrays.address is None:
            raise InputError(f"{args.plots}: no 'address' column", path=str(args.plots))
        from dataclasses import replace

        table = replace(table, labels=table.arrays.address)  # -1: no address (not used)
    else:
        table, sensors, n_adsb = radar_plots(args, sensors, label_column=args.associate_by,
                                              notes=notes)
    return _estimate_from_labels(args, sensors, table, use_adsb, n_adsb, notes)


def _estimate_from_labels(args: argparse.Namespace, sensors: SensorSet, table, use_adsb: bool,
                          n_adsb: int, notes: list[str], lead: str = "") -> int:
    """``estimate`` of associated plots (``table.labels`` or ``--associate-by``'s column)."""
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
        if use_adsb:
            from mudeca.bias.adsb_check import warn_no_adsb_left

            warn_no_adsb_left(plots, labels, sensors, res.estimate.excluded_adsb)
    report_warnings(caught, notes)
    extra_json = adsb_extra(n_adsb) or {}
    if use_adsb:
        extra_json["adsb_excluded"] = list(res.estimate.excluded_adsb)
    write_result_json(args.out, sensors.reference.id, args.estimator,
                      res.estimate.to_dict(sensors), res.plots_used, table.rejected,
                      extra=extra_json or None)
    if args.history:
        write_history_csv(args.history, history_frame(res.history, sensors))
    from mudeca.bias.solve import compensate

    if use_adsb and res.estimate.excluded_adsb:  # (the report: without faulty ADS-B)
        from mudeca.bias.adsb_check import excluded_reports

        labels = np.where(excluded_reports(plots, sensors, res.estimate.excluded_adsb), -1,
                          labels)
    page = write_report(args, table, sensors, labels, compensate(plots, res.estimate.matrix),
                         res.estimate, res.history, notes)
    print_estimate(res.estimate, sensors)
    extra = f", {len(table.rejected)} rejected" if table.rejected else ""
    extra += f", {n_adsb} ADS-B plots ignored" if n_adsb else ""
    if use_adsb:
        ex = res.estimate.excluded_adsb
        extra += (f", ADS-B of {len(ex)} aircraft excluded as faulty ({', '.join(ex)})"
                  if ex else ", no ADS-B aircraft excluded")
    print(f"{lead}{res.plots_used} plots used{extra}; wrote "
          f"{and_list([args.out, args.history, page])}")
    return 0


def _streamed_loop(args: argparse.Namespace, sensors: SensorSet, keep: bool,
                   notes: list[str], kinds=None):
    """The closed loop over ``args.plots`` read in chunks (read whole with ``--report``).

    Returns the table read whole (``--report``) or None, and the
    :class:`~mudeca.scenarios.io.stream_loop.StreamedLoop`; ``kinds`` (a
    :class:`~mudeca.scenarios.io.fused_writer.CarriedKinds` or
    :class:`~mudeca.scenarios.io.fused_writer.ChunkWatch`) is shown every chunk.
    """
    from mudeca.bias.loop import MuDecaLoop, loop_estimator
    from mudeca.bias.solve import warn_undetermined
    from mudeca.scenarios.io.plot_stream import table_size
    from mudeca.scenarios.io.progress import progress_bar
    from mudeca.scenarios.io.stream_loop import stream_loop, stream_table

    config = _loop_config(args)

    def make_loop() -> MuDecaLoop:
        est = loop_estimator(args.estimator, sensors, config, scheme=args.alignment,
                             **estimator_options(args))
        return MuDecaLoop(sensors, est, config)

    table = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RankDeficientWarning)
        warnings.simplefilter("always", InputWarning)
        if args.report:  # the report shows the whole table
            table = read_plots(args.plots, sensors, skip_invalid=args.skip_invalid)
            if kinds is not None:
                kinds.add(table)
            res = stream_table(table, make_loop, keep=True, fuse=keep)
        else:
            total, unit = table_size(args.plots)
            with progress_bar(total, f"read {args.plots}", unit, args.quiet) as bar:
                def restart() -> None:
                    bar.reset()
                    if kinds is not None:
                        kinds.reset()

                res = stream_loop(args.plots, sensors, make_loop, skip_invalid=args.skip_invalid,
                                  keep=keep, advance=bar.update, restart=restart,
                                  inspect=kinds.add if kinds is not None else None,
                                  fuse=False)  # fused by the writer, after the plot rows
        warn_undetermined(sensors, res.estimate)
    report_warnings(caught, notes)
    return table, res


def _estimate_closed_loop(args: argparse.Namespace, sensors: SensorSet) -> int:
    notes: list[str] = []
    if sensors.is_adsb.any():  # ADS-B rows: read whole, the radar plots only
        from mudeca.scenarios.cli_adsb import estimate_radars

        return estimate_radars(args, sensors, notes)
    table, res = _streamed_loop(args, sensors, keep=bool(args.report), notes=notes)
    write_result_json(args.out, sensors.reference.id, args.estimator,
                      res.estimate.to_dict(sensors), res.used, res.rejected)
    if args.history:
        write_history_csv(args.history, history_frame(res.history, sensors))
    page = (write_report(args, table, sensors, res.labels, res.plots.z, res.estimate,
                          res.history, notes) if table is not None else None)
    print_estimate(res.estimate, sensors)
    extra = f", {len(res.rejected)} rejected" if res.rejected else ""
    print(f"closed loop: {res.used} of {res.n_plots} plots associated with {res.n_tracks} "
          f"tracks{extra}; wrote {and_list([args.out, args.history, page])}")
    return 0


def _estimate_scaled(args: argparse.Namespace, sensors: SensorSet, files: list[str]) -> int:
    """``estimate`` over several FILES and/or in time chunks (``--chunk``, on Dask with
    ``--scheduler``; :mod:`mudeca.scenarios.evaluation.chunked`)."""
    from types import SimpleNamespace

    from mudeca.scenarios.evaluation.chunked import (
        check_estimator,
        chunked_estimate,
        read_recordings,
    )

    where = "--chunk" if len(files) == 1 else "several plots files or --chunk"
    for flag, given in (("--associate-by", args.associate_by), ("--report", args.report)):
        if given is not None:
            raise InputError(f"{flag} takes one plots file without --chunk (not {where})")
    if args.chunk is None and (args.scheduler is not None or args.workers is not None):
        raise InputError("--scheduler and --workers run the chunks of --chunk DURATION; "
                         "give --chunk")
    if args.chunk is not None:
        check_estimator(args.estimator)
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InputWarning)
        plots, rejected = read_recordings(files, sensors, skip_invalid=args.skip_invalid)
    report_warnings(caught, notes)
    if args.chunk is None:
        res = closed_loop(args, sensors, SimpleNamespace(arrays=plots), fuse=False, notes=notes)
        est, history, used = res.estimate, res.history, int((res.labels >= 0).sum())
        how = f"closed loop over {len(files)} files"
    else:
        from mudeca.bias.solve import warn_undetermined

        client = None
        if args.scheduler is not None:  # connect first: an unreachable scheduler fails at once
            from mudeca.scenarios.evaluation.executors import close_client, dask_client

            client = dask_client(args.scheduler, args.workers or 1)
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", RankDeficientWarning)
                ch = chunked_estimate(plots, sensors, args.estimator, chunk=args.chunk,
                                      config=_loop_config(args), workers=args.workers or 1,
                                      options=dict(scheme=args.alignment,
                                                   **estimator_options(args)),
                                      scheduler=client)
                warn_undetermined(sensors, ch.estimate)
        finally:
            if client is not None:
                close_client(client)
        report_warnings(caught, notes)
        est, history, used = ch.estimate, ch.history, ch.plots_used
        on = (f"on {args.scheduler}" if args.scheduler not in (None, "local") else
              f"on {args.workers} {'Dask ' if args.scheduler else ''}workers" if args.workers
              else "in this process")
        how = (f"{len(ch.chunks)} chunks of {args.chunk:g} s (lead-in {ch.lead_in:g} s) "
               f"{on} in {time.perf_counter() - t0:.1f} s")
    write_result_json(args.out, sensors.reference.id, args.estimator, est.to_dict(sensors),
                      used, rejected)
    if args.history:
        write_history_csv(args.history, history_frame(history, sensors))
    print_estimate(est, sensors)
    extra = f", {len(rejected)} rejected" if rejected else ""
    print(f"{how}: {used} of {len(plots)} plots associated{extra}; "
          f"wrote {and_list([args.out, args.history])}")
    return 0


def cmd_fuse(args: argparse.Namespace) -> int:
    from mudeca.scenarios.io.fused_writer import CarriedKinds, ChunkWatch, write_fused
    from mudeca.scenarios.io.plots import _table_format
    from mudeca.scenarios.io.progress import progress_bar

    _check_outputs(args, args.out)
    sensors = read_sensors(args.sensors, reference=args.reference)
    notes: list[str] = []
    if sensors.is_adsb.any():  # ADS-B rows: read whole (the ADS-B closed loop, or radars only)
        from mudeca.scenarios.cli_adsb import fuse_with_adsb_rows

        return fuse_with_adsb_rows(args, sensors, notes)
    kinds = None  # CSV to Parquet: the carried columns' types, seen while reading
    if _table_format(args.out) == "parquet" and _table_format(args.plots) == "csv":
        kinds = CarriedKinds()
    # and a table of one chunk, written without reading it again (its writer work begun)
    watch = ChunkWatch(kinds, args.out)
    try:
        table, res = _streamed_loop(args, sensors, keep=True, notes=notes, kinds=watch)
    except BaseException:
        watch.close(cancel=True)  # the read failed: the work beside it is not waited for
        if kinds is not None:
            kinds.close(cancel=True)
        raise
    with progress_bar(res.rows, f"write {args.out}", "rows", args.quiet) as bar:
        write_fused(args.out, args.plots, res, sensors, kinds=kinds,
                    chunks=[table] if table is not None else watch.chunks(),
                    prepared=watch.prepared() if table is None else None,
                    advance=bar.update, release=table is None)
    n_fused = res.n_fused or 0
    page = (write_report(args, table, sensors, res.labels, res.plots.z, res.estimate,
                          res.history, notes) if table is not None else None)
    print_estimate(res.estimate, sensors)
    print(f"{res.rows} plots ({res.used} associated, {res.n_tracks} tracks) and {n_fused} fused "
          f"plots; wrote {and_list([args.out, page])}")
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
    for note in rep.notes:
        print(f"mudeca: note: {note}", file=sys.stderr)
    print(summary_table(rep.metrics))
    if rep.notes:
        print("; ".join(rep.notes))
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
    adsb = [s.id for s in scen.sensors if s.is_adsb]
    if adsb:
        print(f"mudeca: note: the ADS-B plots of {and_list(adsb)} are ignored in every run: "
              "compare scores the radars' relative registration (the absolute one against ADS-B: "
              "mudeca run)", file=sys.stderr)
    client = None
    if args.scheduler is not None:  # connect first: an unreachable scheduler fails at once
        from mudeca.scenarios.evaluation.executors import close_client, dask_client

        client = dask_client(args.scheduler, args.workers)
    t0 = time.perf_counter()
    try:
        table, extra = compare(scen, args.runs, args.estimators, workers=args.workers,
                               scheduler=client, first_seed=args.first_seed,
                               config=_loop_config(args), progress=show_progress(args.quiet))
    finally:
        if client is not None:
            close_client(client)
    elapsed = time.perf_counter() - t0
    print(summary_tables(table))
    where = (f"on {args.scheduler}" if args.scheduler and args.scheduler != "local" else
             f"{args.workers} {'Dask ' if args.scheduler else ''}"
             f"worker{'s' if args.workers > 1 else ''}")
    print(f"{args.runs} runs x {len(args.estimators)} estimators in {elapsed:.1f} s ({where})")
    if out is not None:
        print(_wrote(out, write_compare(table, extra, out, scen.name)))
    return 0


COMMANDS = {
    "compare": cmd_compare,
    "convert": cmd_convert,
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
