"""A simulated run without its ADS-B sources: what the radar-only estimators take.

Until the bias estimators use ADS-B plots, the closed loop, ``mudeca run`` and
``mudeca compare`` run on the radars only: :func:`radar_only` drops the ADS-B
sources and their rows (never silently: its note counts them, and the command
line prints it on stderr).  When the scenario's reference is an ADS-B source,
the first radar becomes the reference of the view (its truth is then relative
to that radar; the absolute biases are in ``truth.json``'s ``absolute``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from mudeca.scenarios.simulation.simulate import SimulationResult
from mudeca.tracker.radar_subset import radar_subset

__all__ = ["radar_only"]

_ADSB_COLUMNS = ("lat", "lon", "alt", "nacp")


def radar_only(sim: SimulationResult) -> tuple[SimulationResult, str | None]:
    """The run restricted to its radars, and a one-line note of what was left out.

    Parameters
    ----------
    sim : SimulationResult

    Returns
    -------
    view : SimulationResult
        ``sim`` itself when it has no ADS-B source; otherwise its radar rows
        (``plot_id`` renumbered from 0, the ADS-B columns dropped), the radar
        sensors (:func:`mudeca.tracker.radar_subset.radar_subset`: the first radar is
        the reference when an ADS-B source was) and the scenario with the same
        sensors.
    note : str or None
        E.g. ``"1234 ADS-B plots of 'ADSB' ignored: ..."``; ``None`` when
        nothing was left out.
    """
    if not sim.sensors.is_adsb.any():
        return sim, None
    sub = radar_subset(sim.plot_arrays(), sim.sensors)
    keep = sub.keep
    radars = np.flatnonzero(~sim.sensors.is_adsb)
    plots = sim.plots[keep].drop(columns=[c for c in _ADSB_COLUMNS if c in sim.plots])
    plots = plots.reset_index(drop=True)
    plots["plot_id"] = np.arange(len(plots), dtype=np.int64)
    scen = replace(sim.scenario, sensors=sub.sensors,
                   simulation=tuple(sim.scenario.simulation[int(k)] for k in radars))
    view = replace(
        sim, plots=plots, sensors=sub.sensors, bias_true=sim.bias_true[keep],
        z_true=sim.z_true[keep], z_rate=sim.z_rate[keep], sensor_index=sub.plots.sensor,
        bias_models=[sim.bias_models[int(k)] for k in radars],
        time_varying=sim.time_varying[radars], scenario=scen, clutter=sim.clutter[keep])
    return view, sub.note()
