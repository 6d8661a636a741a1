"""Real aircraft as targets: OpenSky state vectors, interpolated smoothly.

An OpenSky "state vectors" table (``time`` Unix s, ``icao24``, ``lat``,
``lon`` deg, ``geoaltitude`` or ``baroaltitude`` m, optionally ``onground``)
gives each aircraft's position every ~10 s.  Each airborne aircraft becomes a
:class:`SampledTrajectory`: its positions converted through WGS-84 to the
common ENU frame and joined by a cubic spline per axis (continuous velocity
and acceleration), existing between its first and last state.  These are
non-cooperative targets to the simulator like any other; their ``icao24``
is the target id.

mudeca ships one such file, :data:`SAMPLE` (UK, 2021-07-12 14:00-14:20 UTC,
84 aircraft; origin, licence and columns in ``data/README.md`` beside this
module); :func:`sample_path` returns its location, and the built-in
``opensky`` scenario uses it unless given another file.
"""

from __future__ import annotations

import atexit
from contextlib import ExitStack
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from mudeca.scenarios.io.errors import InputError
from mudeca.tracker.frames import geodetic_to_common

Array = NDArray[np.float64]

REQUIRED = ("time", "icao24", "lat", "lon")

#: File name of the OpenSky sample shipped in ``mudeca.scenarios.simulation.data``.
SAMPLE = "opensky_states_uk_20210712.csv"

_extracted = ExitStack()  # holds the sample's temporary copy when installed zipped
atexit.register(_extracted.close)


def sample_path() -> Path:
    """Location of the OpenSky state-vector sample installed with mudeca.

    The sample holds the 6,052 ADS-B state vectors of 84 aircraft over the
    United Kingdom on 2021-07-12, 14:00-14:20 UTC (one per aircraft every
    10 s), from the OpenSky Network as redistributed with the Stone Soup
    demos (MIT licence); ``data/README.md`` beside this module gives its
    columns and where to get more data.

    Returns
    -------
    pathlib.Path
        An existing file, readable by :func:`read_states`.  For a normal or
        editable install it is the file in the installed package; should the
        package be imported from a zip archive, a temporary copy that lasts
        until the interpreter exits.

    Examples
    --------
    >>> from mudeca.scenarios.simulation.opensky import read_states, sample_path
    >>> read_states(sample_path()).icao24.nunique()
    84
    """
    res = resources.files("mudeca.scenarios.simulation.data") / SAMPLE
    if isinstance(res, Path):
        return res
    return _extracted.enter_context(resources.as_file(res))


@dataclass(eq=False)
class SampledTrajectory:
    """A target flying through sampled positions, interpolated by cubic splines.

    Attributes
    ----------
    id : str
    t : ndarray, shape (K,)
        Sample times (s), increasing.
    q : ndarray, shape (K, 3)
        Common-frame positions (m).
    """

    id: str
    t: Array
    q: Array
    _spline: CubicSpline = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._spline = CubicSpline(self.t, self.q, axis=0)

    @property
    def t_start(self) -> float:
        return float(self.t[0])

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    def state(self, t: ArrayLike) -> tuple[Array, Array]:
        """Position and velocity ``(N, 3)`` at times ``t`` (clamped to the sampled span)."""
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), self.t[0], self.t[-1])
        return self._spline(tt), self._spline(tt, 1)

    def position(self, t: ArrayLike) -> Array:
        return self.state(t)[0]

    def active(self, t: ArrayLike) -> NDArray[np.bool_]:
        """Whether the aircraft is in the data at times ``t``."""
        tt = np.asarray(t, dtype=float)
        return (tt >= self.t[0]) & (tt <= self.t[-1])


def read_states(path: str | Path) -> pd.DataFrame:
    """Read and check an OpenSky state-vector CSV (one-line :class:`InputError` when bad).

    Rows on the ground or without a position are left out of the trajectories
    (they are not targets); their number is in ``frame.attrs["left_out"]``.
    """
    src = str(path)
    try:
        df = pd.read_csv(path, dtype={"icao24": str})
    except FileNotFoundError:
        raise InputError(f"{src}: no such trajectory file", path=src) from None
    except (OSError, ValueError, pd.errors.ParserError) as err:
        raise InputError(f"{src}: cannot read trajectories ({err})", path=src) from None
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise InputError(f"{src}: missing column {missing[0]!r} (OpenSky state vectors)",
                         path=src, key=missing[0])
    alt_col = "geoaltitude" if "geoaltitude" in df.columns else (
        "baroaltitude" if "baroaltitude" in df.columns else None)
    if alt_col is None:
        raise InputError(f"{src}: missing column 'geoaltitude' (or 'baroaltitude')", path=src,
                         key="geoaltitude")
    out = pd.DataFrame({
        "time": pd.to_numeric(df["time"], errors="coerce"),
        "icao24": df["icao24"].astype(str).str.strip(),
        "lat": pd.to_numeric(df["lat"], errors="coerce"),
        "lon": pd.to_numeric(df["lon"], errors="coerce"),
        "alt": pd.to_numeric(df[alt_col], errors="coerce"),
    })
    ok = out[["time", "lat", "lon", "alt"]].notna().all(axis=1)
    if "onground" in df.columns:
        ok &= ~df["onground"].astype(str).str.lower().isin(["true", "1"])
    res = out[ok].sort_values(["icao24", "time"]).drop_duplicates(["icao24", "time"])
    res.attrs["left_out"] = int((~ok).sum())
    return res.reset_index(drop=True)


def trajectories_from_states(
    states: pd.DataFrame,
    origin: tuple[float, float, float],
    t0: float,
    t1: float,
    *,
    min_states: int = 4,
    max_aircraft: int | None = None,
) -> list[SampledTrajectory]:
    """One :class:`SampledTrajectory` per aircraft with at least ``min_states`` in ``[t0, t1]``.

    Positions go through WGS-84 ECEF to the common ENU frame at ``origin``.
    With ``max_aircraft`` the aircraft with the most states are kept.
    """
    s = states[(states.time >= t0) & (states.time <= t1)]
    q = geodetic_to_common(s.lat.to_numpy(), s.lon.to_numpy(), s.alt.to_numpy(), origin)
    out = []
    counts = s.groupby("icao24").size()
    ids = counts[counts >= min_states].sort_values(ascending=False, kind="stable").index
    if max_aircraft is not None:
        ids = ids[:max_aircraft]
    keep = set(ids)
    codes = s.icao24.to_numpy()
    t = s.time.to_numpy(float)
    for icao in sorted(keep):
        m = codes == icao
        out.append(SampledTrajectory(str(icao), t[m], q[m]))
    return out
