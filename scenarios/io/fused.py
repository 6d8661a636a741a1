"""The ``fuse`` output table: every input plot compensated and labelled, then the fused plots.

One table, written by :func:`mudeca.scenarios.io.plots.write_plots` (CSV or
Parquet).  Rows of ``kind = "plot"`` are the input rows in file order with
every input column carried through, plus ``range_compensated`` (m),
``azimuth_compensated`` (deg, in ``[0, 360)``), ``elevation_compensated``
(deg; empty for 2-D radars and unusable rows) and ``track`` (the confirmed
track's label, -1 when not associated or unusable).  Rows of
``kind = "fused"`` are the fused plots (:meth:`mudeca.bias.fusion.FusedPlots.to_frame`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from mudeca.scenarios.io.plots import PlotTable
from mudeca.tracker.measurement import wrap_azimuth_deg
from mudeca.tracker.sensors import SensorSet

if TYPE_CHECKING:
    from mudeca.bias.loop import LoopResult


def fused_table(table: PlotTable, result: LoopResult, sensors: SensorSet) -> pd.DataFrame:
    """Build the ``fuse`` output table from the plots read and the closed loop's result.

    Parameters
    ----------
    table : PlotTable
        The plots as read (:func:`mudeca.scenarios.io.plots.read_plots`); the
        loop ran on ``table.arrays``, the usable rows.
    result : LoopResult
        The loop's result on those rows, with fused plots (``fuse=True``).
    sensors : SensorSet

    Returns
    -------
    pandas.DataFrame
        The plot rows (``kind = "plot"``) then the fused rows (``kind = "fused"``).
    """
    if result.fused is None:
        raise ValueError("the loop result has no fused plots (run the loop with fuse=True)")
    frame = table.frame.copy()
    n = len(frame)
    comp = np.full((n, 3), np.nan)
    track = np.full(n, -1, dtype=np.int64)
    valid = np.flatnonzero(table.valid)
    comp[valid] = result.z_compensated
    track[valid] = result.labels
    is3 = sensors.is_3d[table.arrays.sensor]
    comp[valid[~is3], 2] = np.nan
    frame.insert(0, "kind", "plot")
    frame["range_compensated"] = comp[:, 0]
    frame["azimuth_compensated"] = np.where(np.isnan(comp[:, 1]), np.nan,
                                            wrap_azimuth_deg(np.degrees(comp[:, 1])))
    frame["elevation_compensated"] = np.degrees(comp[:, 2])
    frame["track"] = track
    fused = result.fused.to_frame()
    fused.insert(0, "kind", "fused")
    return pd.concat([frame, fused], ignore_index=True, sort=False)
