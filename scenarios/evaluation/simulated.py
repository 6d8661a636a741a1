"""Writing a simulated run for ``mudeca simulate``: plots, sensors and the true biases.

The files are those of the contract: ``plots.csv`` (with ``truth_id`` and
``truth_x/y/z``), ``sensors.toml``, ``truth.json`` (the true relative biases
at the end of the run, in the estimate schema, plus each radar's absolute
bias) and, for time-varying biases, ``truth_history.csv`` (the true relative
biases at 100 times, in the history schema).
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from mudeca.bias.relative import RelativeBias, history_frame
from mudeca.scenarios.evaluation.truth import absolute_bias_table, relative_truth
from mudeca.scenarios.io import write_history_csv, write_plots, write_result_json, write_sensors
from mudeca.scenarios.simulation.radar_view import radar_only
from mudeca.scenarios.simulation.simulate import SimulationResult

#: Times of the truth history: this many, evenly spread after the first plot.
TRUTH_HISTORY_POINTS = 100


@dataclass
class WrittenSimulation:
    """What :func:`write_simulation` wrote.

    Attributes
    ----------
    truth : RelativeBias
        The true relative biases at the end of the run, between the radars
        (against the first radar when the reference is an ADS-B source).
    absolute : dict
        Each radar's absolute bias (:func:`~mudeca.scenarios.evaluation.truth.absolute_bias_table`).
    files : list of Path
        The files written, in order.
    date : datetime.date or None
        With ``plots.ast``: the UTC date of its first record (the simulated
        times read as Unix seconds), for ``mudeca convert --date``.
    """

    truth: RelativeBias
    absolute: dict[str, dict]
    files: list[Path]
    date: dt.date | None = None


def north_marker_times(sim: SimulationResult) -> dict[str, tuple[list[float], float]]:
    """Each rotating radar's revolution starts (its beam at north) and its period.

    Revolution ``k`` starts at ``t0 + phase + k period``
    (:mod:`mudeca.scenarios.simulation.rotation`), inside the run and the radar's
    ``[start_time, stop_time]``.
    """
    scen = sim.scenario
    out = {}
    for s, ss in zip(scen.sensors, scen.simulation, strict=True):
        if not ss.rotating or s.period is None:
            continue
        lo, hi = max(scen.t0, ss.start_time), min(scen.t_end, ss.stop_time)
        first = scen.t0 + ss.phase
        k0 = max(0, math.ceil((lo - first) / s.period - 1e-9))
        times = []
        k = k0
        while (t := first + k * s.period) <= hi:
            times.append(t)
            k += 1
        out[s.id] = (times, float(s.period))
    return out


def write_simulation_asterix(sim: SimulationResult, path: Path) -> dt.date:
    """Write a simulated run's plots as an ASTERIX recording; return its ``--date``.

    The sensors need data sources (:func:`~mudeca.scenarios.io.asterix.assign_sources`).
    """
    from mudeca.scenarios.io.asterix import encode_plots, write_recording

    write_recording(path, encode_plots(sim.plots, sim.sensors, north_marker_times(sim),
                                       source=f"{sim.scenario.name} plots"))
    first = float(sim.plots["time"].min()) if len(sim.plots) else sim.scenario.t0
    return dt.date(1970, 1, 1) + dt.timedelta(days=math.floor(first / 86400.0))


def adsb_reference_truth(absolute: dict[str, dict], reference: str) -> dict[str, dict]:
    """``truth.json``'s biases when the reference is an ADS-B source: each radar's absolute bias.

    Relative to an unbiased reference, a radar's relative bias is its absolute
    bias (CONTRACT.md section 1); the ADS-B reference itself is all zeros.
    """
    zero = {"range": 0.0, "azimuth": 0.0, "elevation": 0.0}
    out: dict[str, dict] = {reference: {**zero, "sigma": dict(zero)}}
    for sid, b in absolute.items():
        sig = {c: (None if v is None else 0.0) for c, v in b.items()}
        out[sid] = {**b, "sigma": sig}
    return out


def write_simulation(sim: SimulationResult, out: Path, asterix: bool = False
                     ) -> WrittenSimulation:
    """Write a simulated run's plots, sensors and truth into the directory ``out``.

    Parameters
    ----------
    sim : SimulationResult
    out : Path
        An existing directory.
    asterix : bool
        Also write ``plots.ast`` (the same plots as ASTERIX, without the truth
        columns), and the sensors' data sources in ``sensors.toml``.

    Returns
    -------
    WrittenSimulation
    """
    date = None
    if asterix:
        from mudeca.scenarios.io.asterix import assign_sources

        sim = replace(sim, sensors=assign_sources(sim.sensors))
        date = write_simulation_asterix(sim, out / "plots.ast")
    files = [out / "plots.csv", out / "sensors.toml", out / "truth.json"]
    write_plots(sim.plots, files[0])
    write_sensors(sim.sensors, files[1])
    radars, _ = radar_only(sim)  # ADS-B sources have no polar bias
    truth = relative_truth(radars)
    absolute = absolute_bias_table(sim)
    extra = {"scenario": sim.scenario.name, "seed": sim.seed, "absolute": absolute}
    biases = truth.to_dict(radars.sensors)
    if sim.sensors.is_adsb.any():
        extra["truth_faulty_adsb"] = list(sim.faulty_adsb)
    if sim.sensors.reference.is_adsb:  # against an unbiased reference: the absolute biases
        biases = adsb_reference_truth(absolute, sim.sensors.reference.id)
    write_result_json(files[2], sim.sensors.reference.id, "truth", biases, len(sim.plots), [],
                      extra=extra)
    if np.any(radars.time_varying):
        t0, t1 = float(sim.plots["time"].min()), float(sim.plots["time"].max())
        times = np.linspace(t0, t1, TRUTH_HISTORY_POINTS + 1)[1:]
        hist = [relative_truth(radars, t) for t in times]
        files.append(out / "truth_history.csv")
        write_history_csv(files[-1], history_frame(hist, radars.sensors))
    if asterix:
        files.append(out / "plots.ast")
    return WrittenSimulation(truth, absolute, files, date)
