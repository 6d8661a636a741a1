"""The command line's closed loop with ADS-B as the reference (CONTRACT.md section 6).

``mudeca estimate`` without ``--associate-by`` and ``mudeca fuse`` on a plots
table with ADS-B reports and an ADS-B reference (estimators ``ls``, ``gls``, ``sliding``)
register every radar absolutely: the closed loop on the radar plots, its
tracks associated with the ADS-B aircraft (by Mode S address where the radar
gives one, by position where it does not), the loop again with that absolute
registration, and a last association
(:func:`mudeca.bias.adsb_registration.adsb_closed_loop`).  ``estimate`` then
goes on as with ``--associate-by``, on the joint labels; ``fuse`` writes the
last loop's plots, compensated absolutely.  With another reference or
estimator the closed loop runs on the radar plots only and says so
(:func:`estimate_radars`, :func:`fuse_with_adsb_rows`).
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from mudeca.bias.adsb_registration import ADSB_ESTIMATORS, AdsbClosedLoop, adsb_closed_loop
from mudeca.bias.relative import RankDeficientWarning
from mudeca.scenarios.cli_args import _loop_config, estimator_options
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
from mudeca.tracker.sensors import SensorSet

__all__ = ["ADSB_ESTIMATORS", "adsb_loop", "adsb_loop_applies", "association_line",
           "estimate_radars", "fuse_with_adsb_rows"]


def adsb_loop_applies(args: argparse.Namespace, sensors: SensorSet) -> bool:
    """Whether this command's closed loop registers against ADS-B (see the module docstring)."""
    return (sensors.reference.is_adsb and args.estimator in ADSB_ESTIMATORS
            and getattr(args, "associate_by", None) is None)


def adsb_loop(args: argparse.Namespace, sensors: SensorSet, table, fuse: bool
              ) -> tuple[AdsbClosedLoop, list[warnings.WarningMessage]]:
    """Run :func:`~mudeca.bias.adsb_registration.adsb_closed_loop` on ``table``'s plots.

    Returns the result and the warnings it raised (for the caller to report).

    Raises
    ------
    InputError
        The table has no radar plot (only ADS-B rows).
    """
    from mudeca.scenarios.io.errors import InputError

    if not np.any(~sensors.is_adsb[table.arrays.sensor]):
        raise InputError(f"{args.plots}: no radar plots (only ADS-B rows): nothing to register",
                         path=str(args.plots))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RankDeficientWarning)
        cl = adsb_closed_loop(table.arrays, sensors, args.estimator, _loop_config(args),
                              fuse=fuse, scheme=args.alignment, **estimator_options(args))
    return cl, list(caught)


def association_line(cl: AdsbClosedLoop) -> str:
    """One line: tracks, how many are associated with how many ADS-B aircraft, and how."""
    from mudeca.bias.adsb_registration import TRACK_LABEL_BASE

    tr = cl.association.tracks
    lab = cl.track_labels
    n_tracks = np.unique(lab[lab >= 0]).size
    linked = (lab >= 0) & (cl.labels >= 0) & (cl.labels < TRACK_LABEL_BASE)
    by_addr = int(tr.by_address.sum())
    how = [f"{len(tr) - by_addr} of their pieces by position"] + (
        [f"{by_addr} by Mode S address"] if by_addr else [])
    amb = f"; {tr.n_ambiguous} ambiguous pieces left out" if tr.n_ambiguous else ""
    return (f"closed loop: {n_tracks} tracks, {np.unique(lab[linked]).size} of them associated "
            f"with {cl.association.n_aircraft} ADS-B aircraft ({', '.join(how)}{amb})")


def estimate_radars(args: argparse.Namespace, sensors: SensorSet, notes: list[str]) -> int:
    """``estimate``'s closed loop on the radar plots of a table with ADS-B rows (read whole).

    For a reference or an estimator that does not register against ADS-B: the
    ADS-B rows are left out, said on stderr and counted in ``result.json``.
    """
    from mudeca.bias.relative import history_frame
    from mudeca.scenarios.io import write_history_csv, write_result_json

    table, sensors, n_adsb = radar_plots(args, sensors, notes=notes)
    res = closed_loop(args, sensors, table, fuse=False, notes=notes)
    used = int((res.labels >= 0).sum())
    write_result_json(args.out, sensors.reference.id, args.estimator,
                      res.estimate.to_dict(sensors), used, table.rejected,
                      extra=adsb_extra(n_adsb))
    if args.history:
        write_history_csv(args.history, history_frame(res.history, sensors))
    page = write_report(args, table, sensors, res.labels, res.z_compensated, res.estimate,
                           res.history, notes)
    print_estimate(res.estimate, sensors)
    n_tracks = np.unique(res.labels[res.labels >= 0]).size
    extra = f", {len(table.rejected)} rejected" if table.rejected else ""
    extra += f", {n_adsb} ADS-B plots ignored" if n_adsb else ""
    print(f"closed loop: {used} of {len(table.arrays)} plots associated with {n_tracks} tracks"
          f"{extra}; wrote {and_list([args.out, args.history, page])}")
    return 0


def _recompensated(cl: AdsbClosedLoop, est, sensors: SensorSet):
    """The last loop's result with its plots compensated by ``est`` (over ``sensors``) and
    fused again: the radar plots' compensation and the fused plots of that estimate.

    As the loop does: polar offsets and range gain in the values, a clock offset by
    stamping each plot ``tau`` earlier (:func:`mudeca.bias.loop.run_loop`).
    """
    from dataclasses import replace

    from mudeca.bias.fusion import weighted_fusion
    from mudeca.bias.solve import compensate
    from mudeca.tracker.plots import PlotArrays
    from mudeca.tracker.sensors import TIME

    sub = cl.radars
    X = est.matrix[[sensors.ids.index(i) for i in sub.sensors.ids]]
    z = compensate(sub.plots, X)
    p = sub.plots
    comp = PlotArrays(p.time - X[p.sensor, TIME], p.sensor, z, p.altitude, p.row)
    used = np.broadcast_to(X[p.sensor, :3], z.shape).copy()
    return replace(cl.loop, z_compensated=z, bias_used=used,
                   fused=weighted_fusion(comp, cl.loop.labels, sub.sensors, None))


def fuse_with_adsb_rows(args: argparse.Namespace, sensors: SensorSet, notes: list[str]) -> int:
    """``fuse`` of a table with ADS-B rows (read whole); the ADS-B rows written with ``track = -1``.

    With an ADS-B reference (``ls``, ``gls``, ``sliding``): the ADS-B closed loop, then the
    absolute estimate of ``estimate`` on the same plots, printed and used for the
    file: its radar plots compensated with it and fused on the last loop's tracks.
    Otherwise the radar plots alone through the closed loop.
    """
    from dataclasses import replace

    from mudeca.bias.adsb_check import excluded_reports, warn_no_adsb_left
    from mudeca.bias.labelled import estimate_labelled
    from mudeca.bias.solve import compensate, warn_undetermined
    from mudeca.scenarios.io import write_plots
    from mudeca.scenarios.io.fused import fused_table
    from mudeca.scenarios.io.radar_table import radar_table

    n_adsb, line = 0, None
    if adsb_loop_applies(args, sensors):
        full = read_plots_reported(args, sensors, notes=notes)
        cl, caught = adsb_loop(args, sensors, full, fuse=True)
        report_warnings(caught, notes)
        line = association_line(cl)
        notes.append(line)
        table, radars, _, _ = radar_table(full, sensors)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RankDeficientWarning)
            lab = estimate_labelled(full.arrays, cl.labels, sensors, args.estimator,
                                    args.update_interval, scheme=args.alignment)
            warn_undetermined(sensors, lab.estimate)
            warn_no_adsb_left(full.arrays, cl.labels, sensors, lab.estimate.excluded_adsb)
        report_warnings(caught, notes)
        est, history = lab.estimate, lab.history
        res = _recompensated(cl, est, sensors)  # the file carries the estimate printed
        labels = np.where(excluded_reports(full.arrays, sensors, est.excluded_adsb), -1,
                          cl.labels)
        page = write_report(args, replace(full, labels=labels), sensors, labels,
                               compensate(full.arrays, est.matrix, sensors=sensors), est,
                               history, notes)
        shown = sensors
    else:
        table, radars, n_adsb = radar_plots(args, sensors, notes=notes)
        res = closed_loop(args, radars, table, fuse=True, notes=notes)
        est, shown = res.estimate, radars
        page = write_report(args, table, radars, res.labels, res.z_compensated, est,
                               res.history, notes)
    out = fused_table(table, res, radars)
    write_plots(out, args.out)
    print_estimate(est, shown)
    plot_rows = (out["kind"] == "plot").to_numpy()
    track = out["track"].to_numpy()[plot_rows]
    lead = "" if line is None else line + "; "
    excluded = ""
    if line is not None:
        excluded = (f", ADS-B of {len(est.excluded_adsb)} aircraft excluded as faulty "
                    f"({', '.join(est.excluded_adsb)})" if est.excluded_adsb
                    else ", no ADS-B aircraft excluded")
    print(f"{lead}{int(plot_rows.sum())} plots ({int((track >= 0).sum())} associated, "
          f"{np.unique(track[track >= 0]).size} tracks) and {int((~plot_rows).sum())} fused "
          f"plots{f', {n_adsb} ADS-B plots ignored' if n_adsb else ''}{excluded}; wrote "
          f"{and_list([args.out, page])}")
    return 0
