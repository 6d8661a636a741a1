"""Writing a simulated run for ``mudeca simulate``: plots, sensors and the true biases.

The files are those of the contract: ``plots.csv`` (with ``truth_id`` and
``truth_x/y/z``), ``sensors.toml``, ``truth.json`` (the true relative biases
at the end of the run, in the estimate schema, plus each radar's absolute
bias) and, for time-varying biases, ``truth_history.csv`` (the true relative
biases at 100 times, in the history schema).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mudeca.bias.relative import RelativeBias, history_frame
from mudeca.scenarios.evaluation.truth import absolute_bias_table, relative_truth
from mudeca.scenarios.io import write_history_csv, write_plots, write_result_json, write_sensors
from mudeca.scenarios.simulation.simulate import SimulationResult

#: Times of the truth history: this many, evenly spread after the first plot.
TRUTH_HISTORY_POINTS = 100


@dataclass
class WrittenSimulation:
    """What :func:`write_simulation` wrote.

    Attributes
    ----------
    truth : RelativeBias
        The true relative biases at the end of the run.
    absolute : dict
        Each radar's absolute bias (:func:`~mudeca.scenarios.evaluation.truth.absolute_bias_table`).
    files : list of Path
        The files written, in order.
    """

    truth: RelativeBias
    absolute: dict[str, dict]
    files: list[Path]


def write_simulation(sim: SimulationResult, out: Path) -> WrittenSimulation:
    """Write a simulated run's plots, sensors and truth into the directory ``out``.

    Parameters
    ----------
    sim : SimulationResult
    out : Path
        An existing directory.

    Returns
    -------
    WrittenSimulation
    """
    files = [out / "plots.csv", out / "sensors.toml", out / "truth.json"]
    write_plots(sim.plots, files[0])
    write_sensors(sim.sensors, files[1])
    truth = relative_truth(sim)
    absolute = absolute_bias_table(sim)
    write_result_json(
        files[2], sim.sensors.reference.id, "truth", truth.to_dict(sim.sensors),
        len(sim.plots), [],
        extra={"scenario": sim.scenario.name, "seed": sim.seed, "absolute": absolute},
    )
    if np.any(sim.time_varying):
        t0, t1 = float(sim.plots["time"].min()), float(sim.plots["time"].max())
        times = np.linspace(t0, t1, TRUTH_HISTORY_POINTS + 1)[1:]
        hist = [relative_truth(sim, t) for t in times]
        files.append(out / "truth_history.csv")
        write_history_csv(files[-1], history_frame(hist, sim.sensors))
    return WrittenSimulation(truth, absolute, files)
