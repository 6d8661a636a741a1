"""The radar part of a plot set: plots and sensors without the ADS-B sources.

For code that takes radar plots only (polar geometry, ``g(z)`` and
``R_i J_i``): :func:`radar_subset` drops every ADS-B source (``kind =
"adsb"``) and its plots, renumbers the sensor indices and, when the reference
was an ADS-B source, makes the first radar the reference.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import SensorSet

__all__ = ["RadarSubset", "radar_subset"]


@dataclass(frozen=True, eq=False)
class RadarSubset:
    """The radar part of a plot set (see :func:`radar_subset`).

    Attributes
    ----------
    plots : PlotArrays
        The radar plots, sensor indices renumbered into ``sensors``.
    sensors : SensorSet
        The radars only, in their order.
    keep : ndarray of bool, shape (N,)
        Which of the input plots are in ``plots``.
    n_adsb : int
        ADS-B plots left out.
    adsb_ids : tuple of str
        The ADS-B sources left out.
    reference_moved : str or None
        When the reference was an ADS-B source: the radar that is the
        reference of ``sensors`` instead (the first radar).
    """

    plots: PlotArrays
    sensors: SensorSet
    keep: NDArray[np.bool_]
    n_adsb: int
    adsb_ids: tuple[str, ...]
    reference_moved: str | None = None

    def note(self) -> str | None:
        """One line saying what was left out (``None`` when nothing was)."""
        if not self.adsb_ids:
            return None
        ids = ", ".join(repr(i) for i in self.adsb_ids)
        msg = (f"{self.n_adsb} ADS-B plots of {ids} ignored: this estimate uses the radar "
               "plots only (ADS-B enters with an ADS-B reference and the ls or gls estimator)")
        if self.reference_moved is not None:
            msg += f"; reference {self.reference_moved!r} instead of the ADS-B source"
        return msg


def radar_subset(plots: PlotArrays, sensors: SensorSet) -> RadarSubset:
    """Split off the radars: their plots and sensor set, without any ADS-B source.

    Parameters
    ----------
    plots : PlotArrays
    sensors : SensorSet

    Returns
    -------
    RadarSubset
        The input unchanged (``keep`` all true) when there is no ADS-B source.

    Raises
    ------
    ValueError
        The set has no radar.
    """
    adsb = sensors.is_adsb
    if not adsb.any():
        return RadarSubset(plots, sensors, np.ones(len(plots), dtype=bool), 0, ())
    radars = np.flatnonzero(~adsb)
    if radars.size == 0:
        raise ValueError("the sensors have no radar (only ADS-B sources)")
    new_index = np.full(len(sensors), -1, dtype=np.int64)
    new_index[radars] = np.arange(radars.size)
    keep = ~adsb[plots.sensor]
    sub = plots.take(keep)
    sub = replace(sub, sensor=new_index[sub.sensor])
    kept = [sensors[int(k)] for k in radars]
    moved = None
    if sensors.reference.is_adsb:
        moved = kept[0].id
        kept = [replace(s, reference=(j == 0)) for j, s in enumerate(kept)]
    return RadarSubset(sub, SensorSet(tuple(kept), sensors.origin), keep,
                       int((~keep).sum()), tuple(s.id for s in sensors if s.is_adsb), moved)
