"""A plots table restricted to its radar rows, for estimators that take radar plots only.

Where ADS-B does not enter (a radar reference, the ``rls``/``sliding``/``ekf``
estimators, ``compare``; CONTRACT.md section 6, "ADS-B as a reference"),
``mudeca estimate`` and ``mudeca fuse`` run the closed loop on the radar rows:
:func:`radar_table` takes the ADS-B rows out of the usable plots -- counted and
named in a note, never silently -- and the ADS-B sources out of the sensors
(:func:`mudeca.tracker.radar_subset.radar_subset`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from mudeca.scenarios.io.plots import PlotTable
from mudeca.tracker.radar_subset import radar_subset
from mudeca.tracker.sensors import SensorSet

__all__ = ["radar_table"]


def radar_table(table: PlotTable, sensors: SensorSet
                ) -> tuple[PlotTable, SensorSet, int, str | None]:
    """The table with its ADS-B rows out of the usable plots, and the radar sensors.

    Parameters
    ----------
    table : PlotTable
        From :func:`~mudeca.scenarios.io.plots.read_plots` with ``sensors``.
    sensors : SensorSet

    Returns
    -------
    table : PlotTable
        The same frame; ``valid`` false on the ADS-B rows (they are not
        ``rejected``), ``arrays``, ``plot_id`` and ``labels`` of the radar
        rows, sensor indices into the radar set.
    sensors : SensorSet
        The radars (the first one the reference when an ADS-B source was).
    n_adsb : int
        Usable ADS-B rows left out.
    note : str or None
        One line saying so (``None`` when there was no ADS-B row or source).

    Raises
    ------
    ValueError
        The sensors have no radar.
    """
    sub = radar_subset(table.arrays, sensors)
    if sub.n_adsb == 0 and not sub.adsb_ids:
        return table, sensors, 0, None
    valid = table.valid.copy()
    valid[np.flatnonzero(table.valid)[~sub.keep]] = False
    out = replace(table, arrays=sub.plots, valid=valid, plot_id=table.plot_id[sub.keep],
                  labels=None if table.labels is None else table.labels[sub.keep])
    return out, sub.sensors, sub.n_adsb, sub.note()
