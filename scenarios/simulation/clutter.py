"""Clutter: false plots that belong to no target.

A sensor with ``clutter = N`` reports, per revolution (a rotating sensor) or
per report time (a non-rotating one), a Poisson(``N``) number of false plots,
independently of everything else:

- azimuth uniform in ``[0, 360)`` degrees (sensor frame);
- slant range uniform in ``[min_range, max_range]`` (uniform in range, not
  in area: denser per square kilometre near the radar, as ground clutter is);
- elevation, for a 3-D radar, uniform in the sensor's ``clutter_elevation``
  band (default 0.5-20 degrees); a 2-D radar's clutter has no elevation and
  no ``altitude`` (a primary return carries no Mode C);
- time: a rotating sensor's clutter plot is stamped when the beam points at
  its azimuth, ``s_k + azimuth / 360 * period``; a non-rotating sensor's at
  the report time.

The values drawn are the plot as reported (no bias or noise is added: a
false plot has no true position to be biased from).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mudeca.scenarios.simulation.rotation import beam_time

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ClutterPlots:
    """One sensor's clutter plots.

    Attributes
    ----------
    time : ndarray, shape (C,)
        Seconds.
    z : ndarray, shape (C, 3)
        ``(range m, azimuth rad in [0, 2 pi), elevation rad)``; elevation NaN
        for a 2-D radar.
    scan : ndarray of int, shape (C,)
        Index of the revolution (report time) each plot belongs to.
    """

    time: Array
    z: Array
    scan: NDArray[np.int64]


def draw_clutter(
    rng: np.random.Generator,
    scan_starts: Array,
    period: float,
    *,
    mean: float,
    range_window: tuple[float, float],
    elevation_band: tuple[float, float] | None,
    rotating: bool,
) -> ClutterPlots:
    """Draw one sensor's clutter plots (see the module docstring).

    Parameters
    ----------
    rng : numpy.random.Generator
        The only source of randomness.
    scan_starts : ndarray, shape (K,)
        Revolution start times (rotating) or report times, seconds.
    period : float
        Revolution period, seconds (used when ``rotating``).
    mean : float
        Mean number of clutter plots per revolution (report time), >= 0.
    range_window : (float, float)
        ``(min_range, max_range)``, metres, finite.
    elevation_band : (float, float) or None
        Elevation band in radians for a 3-D radar; ``None`` for a 2-D radar.
    rotating : bool
        Stamp each plot at its beam time instead of the report time.

    Returns
    -------
    ClutterPlots
        Sorted by revolution, in draw order within one.
    """
    starts = np.asarray(scan_starts, dtype=float)
    counts = rng.poisson(mean, starts.size)
    n = int(counts.sum())
    scan = np.repeat(np.arange(starts.size, dtype=np.int64), counts)
    az = rng.uniform(0.0, 2.0 * np.pi, n)
    r = rng.uniform(range_window[0], range_window[1], n)
    el = (np.full(n, np.nan) if elevation_band is None
          else rng.uniform(elevation_band[0], elevation_band[1], n))
    t = beam_time(starts[scan], period, az) if rotating else starts[scan]
    return ClutterPlots(t, np.column_stack((r, az, el)), scan)
