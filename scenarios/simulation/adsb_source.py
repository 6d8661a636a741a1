"""Simulated ADS-B sources: equipped aircraft, NACp, noisy WGS-84 reports, faulty transponders.

A scenario's ``[[sensor]]`` of ``kind = "adsb"`` (the sensors-file keys of
:mod:`mudeca.scenarios.io.adsb_sensors`, ``period`` required) takes these
simulation keys::

    [[sensor]]
    id = "ADSB"
    kind = "adsb"
    sigma = { horizontal = 30.0, vertical = 15.0 }
    period = 1.0                     # s, each aircraft's update interval
    equipped = 0.6                   # fraction of aircraft with ADS-B out, (0, 1]; default 1
    nacp = [8, 10]                   # NACp per aircraft, drawn uniformly from the whole
                                     # numbers of [lo, hi] (or one number); default [8, 10]
    faulty = { count = 1, offset = [1500.0, -800.0, 0.0] }   # optional
    phase = 0.0                      # optional, as for radars; also start_time, stop_time

Per run seed (stream ``[seed, 5, sensor index]``): ``round(equipped * M)``
of the ``M`` aircraft are equipped, each gets its NACp, and ``faulty.count``
of the equipped aircraft (at most all of them) report with a constant
position error ``offset`` (east, north, up metres in the common frame: a
transponder fed by a wrong position source, a known real failure mode).  Each
equipped aircraft reports every ``period`` seconds from its own random phase
in ``[0, period)`` while it exists; a report is its true position plus
``R_local (sh n_e, sh n_n, sv n_u)`` with ``n`` standard normal, ``sh =
EPU(NACp) / 2.45`` (:func:`mudeca.tracker.adsb.nacp_sigma`; NACp 0, unknown,
uses ``sigma.horizontal``) and ``sv = sigma.vertical``, in the aircraft's
local ENU frame (``R_local`` rotates it into the common frame), written as
WGS-84 ``lat, lon, alt``.  The faulty aircraft's addresses are evaluation-only
truth (``truth.json``'s ``truth_faulty_adsb``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mudeca.scenarios.io.checks import Where
from mudeca.scenarios.simulation.trajectories import Trajectory
from mudeca.tracker.adsb import enu_axes, nacp_sigma
from mudeca.tracker.frames import common_to_geodetic
from mudeca.tracker.sensors import Sensor

Array = NDArray[np.float64]

__all__ = ["ADSB_SIM_KEYS", "RADAR_SIM_ONLY_KEYS", "AdsbReports", "AdsbSimulation",
           "parse_adsb_simulation", "simulate_adsb"]

#: Simulation keys of an ADS-B source (beyond phase, start_time, stop_time).
ADSB_SIM_KEYS: tuple[str, ...] = ("equipped", "nacp", "faulty")
#: Scenario simulation keys that only a radar has.
RADAR_SIM_ONLY_KEYS: tuple[str, ...] = (
    "pd", "max_range", "min_range", "bias", "bias_model", "rotating", "clutter",
    "clutter_elevation", "mode_s",
)
DEFAULT_NACP: tuple[int, int] = (8, 10)


@dataclass(frozen=True)
class AdsbSimulation:
    """Simulation properties of an ADS-B source (see the module docstring).

    Attributes
    ----------
    equipped : float
        Fraction of aircraft equipped, (0, 1].
    nacp : tuple of int
        ``(lo, hi)``: each equipped aircraft's NACp is uniform on ``lo..hi``.
    faulty_count : int
        Equipped aircraft with a faulty position source.
    faulty_offset : tuple of float
        Their constant error (east, north, up), metres.
    """

    equipped: float = 1.0
    nacp: tuple[int, int] = DEFAULT_NACP
    faulty_count: int = 0
    faulty_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


def parse_adsb_simulation(where: Where, tbl: Mapping[str, Any]) -> AdsbSimulation:
    """The ADS-B simulation keys of a scenario's ``[[sensor]]`` table.

    Raises
    ------
    InputError
        A radar-only key (:data:`RADAR_SIM_ONLY_KEYS`), ``equipped`` not in
        (0, 1], ``nacp`` not a whole number or ``[lo, hi]`` in 0..11,
        ``faulty`` not ``{count >= 0, offset = [e, n, u]}``.
    """
    for key in RADAR_SIM_ONLY_KEYS:
        if key in tbl:
            raise where.error(f"key {key!r} is for radars: an ADS-B source (kind = \"adsb\") "
                              f"has no {key}", key=key)
    equipped = where.number(tbl, "equipped", 1.0, lo=0.0, lo_open=True, hi=1.0)
    raw = tbl.get("nacp", list(DEFAULT_NACP))
    vals = raw if isinstance(raw, list | tuple) else [raw]
    ok = (len(vals) in (1, 2) and all(isinstance(v, int) and not isinstance(v, bool)
                                      and 0 <= v <= 11 for v in vals))
    if not ok or vals[0] > vals[-1]:
        raise where.error(f"nacp must be a whole number in [0, 11] or [lo, hi] with 0 <= lo "
                          f"<= hi <= 11 (got {raw!r})", key="nacp")
    count, offset = 0, (0.0, 0.0, 0.0)
    if "faulty" in tbl:
        fw = where.sub("faulty")
        f = fw.table(tbl["faulty"], {"count", "offset"}, {"offset"})
        count = fw.integer(f, "count", 1, lo=0)
        e, n, u = fw.vector(f, "offset", 3)
        offset = (e, n, u)
    return AdsbSimulation(equipped, (int(vals[0]), int(vals[-1])), count, offset)


@dataclass(frozen=True, eq=False)
class AdsbReports:
    """One ADS-B source's simulated reports (rows in time order of each aircraft).

    Attributes
    ----------
    time : ndarray, shape (n,)
    target : ndarray of int, shape (n,)
        Index of the aircraft in the scenario's targets.
    q : ndarray, shape (n, 3)
        True common-frame position.
    lat, lon, alt : ndarray, shape (n,)
        The reported WGS-84 position (degrees, metres).
    nacp : ndarray, shape (n,)
        The reported NACp.
    faulty : tuple of int
        Indices of the aircraft whose transponder is faulty.
    equipped : tuple of int
        Indices of the equipped aircraft.
    """

    time: Array
    target: NDArray[np.int64]
    q: Array
    lat: Array
    lon: Array
    alt: Array
    nacp: Array
    faulty: tuple[int, ...]
    equipped: tuple[int, ...]


def simulate_adsb(
    sensor: Sensor,
    sim: AdsbSimulation,
    targets: Sequence[Trajectory],
    window: tuple[float, float],
    origin: tuple[float, float, float],
    rng: np.random.Generator,
) -> AdsbReports:
    """Simulate an ADS-B source's reports of ``targets`` inside ``window`` (see the module).

    Parameters
    ----------
    sensor : Sensor
        The ADS-B source (``period``: update interval; ``adsb_sigma``).
    sim : AdsbSimulation
    targets : sequence of Trajectory
    window : tuple of float
        ``(start, end)`` seconds: the run intersected with the source's
        ``[start_time, stop_time]`` (and its ``phase``: no report before
        ``start``).
    origin : tuple of float
        The common frame's geodetic origin.
    rng : numpy.random.Generator
        The source's own stream (equipage, NACp, faults, phases, noise).
    """
    m = len(targets)
    order = rng.permutation(m)
    n_eq = int(round(sim.equipped * m))
    equipped = np.sort(order[:n_eq])
    nacp_of = rng.integers(sim.nacp[0], sim.nacp[1] + 1, size=m)
    faulty = tuple(int(j) for j in np.sort(order[:min(sim.faulty_count, n_eq)]))
    period = float(sensor.period)  # type: ignore[arg-type]
    phases = rng.uniform(0.0, period, size=m)
    sh_default, sv = sensor.adsb_sigma  # type: ignore[misc]
    parts_t, parts_j, parts_q = [], [], []
    for j in equipped:
        t = window[0] + phases[j] + period * np.arange(
            max(int(np.floor((window[1] - window[0] - phases[j]) / period)) + 1, 0))
        t = t[targets[j].active(t)]
        if t.size:
            parts_t.append(t)
            parts_j.append(np.full(t.size, j, dtype=np.int64))
            parts_q.append(targets[j].state(t)[0])
    if not parts_t:
        e = np.zeros(0)
        return AdsbReports(e, np.zeros(0, np.int64), np.zeros((0, 3)), e, e, e, e, faulty,
                           tuple(int(j) for j in equipped))
    time = np.concatenate(parts_t)
    target = np.concatenate(parts_j)
    q = np.concatenate(parts_q).reshape(-1, 3)
    nacp = nacp_of[target].astype(float)
    sh = nacp_sigma(nacp, sh_default)
    sh = np.where(np.isfinite(sh), sh, sh_default)  # NACp 0 (unknown): the file's sigma
    noise_local = rng.standard_normal((time.size, 3)) * np.column_stack((sh, sh, np.full(
        time.size, sv)))
    lat_t, lon_t, _ = common_to_geodetic(q, origin)
    R = enu_axes(origin[0], origin[1]) @ np.swapaxes(enu_axes(lat_t, lon_t), -1, -2)
    meas = q + np.einsum("nij,nj->ni", R, noise_local)
    if faulty:
        bad = np.isin(target, faulty)
        meas[bad] += np.asarray(sim.faulty_offset)
    lat, lon, alt = common_to_geodetic(meas, origin)
    return AdsbReports(time, target, q, lat, lon, alt, nacp, faulty,
                       tuple(int(j) for j in equipped))
