"""The bias-aware plot simulator.

Each sensor reports asynchronously, at ``t0 + phase + n * period`` inside
the run, one plot per existing target within ``[min_range, max_range]``,
each detected independently with probability ``pd``.  A ``rotating`` sensor
instead starts a revolution at each of those times and stamps each target's
plot when its beam crosses the target (:mod:`mudeca.scenarios.simulation.rotation`),
the target's state taken at that time.  A plot is the paper's
eq. (3) measurement,

    z_i = z + mu_i(t, z, dz/dt) + noise,   noise ~ N(0, diag(sigma_i^2)),

with ``z = h(R_i^T (q - p_i))`` the true polar measurement in the sensor
frame (CONTRACT.md section 1), ``dz/dt = H(u) R_i^T v`` its exact rate from
the target's analytic velocity, and ``mu_i`` the sum of the sensor's bias
factors (eq. 1, :mod:`mudeca.scenarios.simulation.error_models`).  Azimuths are wrapped to
``[0, 2 pi)``.

2-D radars (no elevation) report a NaN elevation and an ``altitude`` column
equal to the 4/3-earth altitude *consistent with the true geometric
elevation*, ``altitude_from_elevation(r_true, e_true, sensor.altitude)``:
the contract's 2-D placement (elevation implied by altitude over a 4/3
earth) then reproduces the true sensor-frame geometry up to the range
error, so a 2-D radar's only systematic error is its range and azimuth
bias.  (It is therefore not the target's geometric height ``truth_z``.)
3-D radars' plots have a NaN altitude.

A sensor with ``clutter > 0`` adds false plots
(:mod:`mudeca.scenarios.simulation.clutter`), drawn from their own random
stream (seeded by the run seed and the sensor's index), so adding clutter
to one sensor changes no other plot.  A clutter plot's ``truth_id`` and
``mode_s`` are empty and its ``truth_x/y/z`` NaN (an empty ``truth_id`` is
the evaluation's clutter label, :attr:`SimulationResult.clutter`); a 2-D
radar's clutter has no ``altitude``.

An ADS-B source (``kind = "adsb"``) adds WGS-84 reports of its equipped
aircraft (:mod:`mudeca.scenarios.simulation.adsb_source`, from its own random
stream ``[seed, 5, k]``, so adding one changes no radar plot): rows with
``lat, lon, alt, nacp`` and ``address``, empty ``range/azimuth/elevation``,
and ``truth_id``, ``truth_x/y/z`` like radar rows.  With an ADS-B source or a
``mode_s`` radar the table has an ``address`` column: the aircraft's address
on ADS-B rows and on the target plots of ``mode_s`` radars, empty elsewhere.
``lat, lon, alt, nacp`` and ``address`` follow ``altitude``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.scenarios.simulation.adsb_source import AdsbReports, simulate_adsb
from mudeca.scenarios.simulation.clutter import draw_clutter
from mudeca.scenarios.simulation.error_models import SensorBias
from mudeca.scenarios.simulation.rotation import beam_crossings
from mudeca.scenarios.simulation.scenario import Scenario, SensorSimulation
from mudeca.scenarios.simulation.trajectories import Trajectory
from mudeca.tracker.measurement import (
    altitude_from_elevation,
    cart_to_polar,
    cart_to_polar_jacobian,
    wrap_azimuth_deg,
)
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import Sensor, SensorSet

Array = NDArray[np.float64]

#: Columns of :attr:`SimulationResult.plots` (CONTRACT.md section 4), in order.
PLOT_COLUMNS: tuple[str, ...] = (
    "time", "sensor", "range", "azimuth", "elevation", "altitude",
    "plot_id", "mode_s", "truth_id", "truth_x", "truth_y", "truth_z",
)


def mode_s_addresses(n: int) -> NDArray[np.object_]:
    """Distinct 24-bit addresses (6 hex digits) for ``n`` simulated targets.

    The simulator writes them in a ``mode_s`` column, as SSR Mode S or ADS-B
    would report them for *cooperative* targets: an external association
    that ``mudeca estimate --associate-by mode_s`` can use.  The closed loop
    never reads it.
    """
    return np.array([f"{0x780000 + 0x1F3 * k:06x}" for k in range(n)], dtype=object)


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """A simulated run: the plots and everything true about them.

    Row ``n`` of every array belongs to row ``n`` of :attr:`plots`.

    Attributes
    ----------
    plots : pandas.DataFrame
        CONTRACT.md section 4 columns in user units (see :data:`PLOT_COLUMNS`),
        sorted by time (then sensor, then target); ``plot_id`` is the row
        number from 0.
    sensors : SensorSet
    bias_true : ndarray, shape (N, 3)
        Absolute bias applied to each plot ``(m, rad, rad)``; elevation 0 for
        2-D radars; 0 for clutter.
    z_true : ndarray, shape (N, 3)
        Noise-free, unbiased polar measurement ``(m, rad, rad)`` (with the
        true elevation also for 2-D radars).  A clutter plot has no truth:
        its row holds the plot as reported (elevation 0 for a 2-D radar,
        where the contract places a 2-D plot without altitude).
    z_rate : ndarray, shape (N, 3)
        Its time derivative (0 for clutter).
    sensor_index : ndarray of int, shape (N,)
        Index of each plot's sensor in :attr:`sensors`.
    bias_models : list of SensorBias
        Per sensor index; evaluate with a scalar time to freeze it.
    time_varying : ndarray of bool, shape (n_sensors,)
        Whether each sensor's bias changes with time or geometry.
    scenario : Scenario
    seed : int
        The seed the run used.
    clutter : ndarray of bool, shape (N,)
        Which plots are clutter (the plots with an empty ``truth_id``);
        evaluation only, like every ``truth_*`` column.
    faulty_adsb : tuple of str
        Addresses of the aircraft whose ADS-B position is faulty (evaluation
        only, :mod:`~mudeca.scenarios.simulation.adsb_source`).
    """

    plots: pd.DataFrame
    sensors: SensorSet
    bias_true: Array
    z_true: Array
    z_rate: Array
    sensor_index: NDArray[np.int64]
    bias_models: list[SensorBias]
    time_varying: NDArray[np.bool_]
    scenario: Scenario
    seed: int
    clutter: NDArray[np.bool_]
    faulty_adsb: tuple[str, ...] = ()

    def plot_arrays(self) -> PlotArrays:
        """The plots in computation units, as the numerical core takes them.

        With ADS-B sources also ``lat, lon, alt, nacp``; with an ``address``
        column the addresses as integers (-1 where empty).
        """
        p = self.plots
        z = np.column_stack(
            (p["range"], np.radians(p["azimuth"]), np.radians(p["elevation"]))
        ).astype(float)
        geo = {c: p[c].to_numpy(dtype=float) for c in ("lat", "lon", "alt") if c in p}
        if "nacp" in p:
            geo["nacp"] = p["nacp"].to_numpy(dtype=float, na_value=np.nan)
        if "address" in p:
            geo["address"] = np.array([int(a, 16) if isinstance(a, str) else -1
                                       for a in p["address"]], dtype=np.int64)
        return PlotArrays.from_arrays(
            p["time"].to_numpy(dtype=float), self.sensor_index, z, p["altitude"].to_numpy(float),
            **geo)


def report_times(t0: float, duration: float, phase: float, period: float) -> Array:
    """A sensor's report times ``t0 + phase + n period`` within ``[t0, t0 + duration]``."""
    n = int(np.floor((duration - phase) / period + 1e-9)) + 1
    return t0 + phase + period * np.arange(max(n, 0))


def simulate(scenario: Scenario, seed: int | None = None) -> SimulationResult:
    """Simulate the plots of a scenario (eqs. 1 and 3; see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        From :func:`mudeca.scenarios.simulation.library.load_scenario` or
        :func:`mudeca.scenarios.simulation.scenario.load_scenario_file`.
    seed : int, optional
        Run seed (default: the scenario's).  It drives detections, noise and
        random-walk biases; the targets, including ``[targets]`` random
        ones, are part of the scenario and do not change with it.  The same
        seed gives identical output.

    Returns
    -------
    SimulationResult
    """
    run_seed = scenario.seed if seed is None else int(seed)
    rng = np.random.default_rng([run_seed, 0])
    biases = scenario.sensor_biases(run_seed)
    targets = scenario.targets
    n_targets = len(targets)
    t_window = (scenario.t0, scenario.t_end)

    parts = []
    adsb: dict[int, AdsbReports] = {}
    for k, (sensor, sim) in enumerate(zip(scenario.sensors, scenario.simulation, strict=True)):
        if sim.adsb is not None:  # an ADS-B source: scenarios/simulation/adsb_source.py
            adsb[k] = _adsb_reports(scenario, k, run_seed)
            parts.append(_adsb_part(k, adsb[k]))
            continue
        starts = report_times(scenario.t0, scenario.duration, sim.phase, float(sensor.period))
        if sim.rotating:
            tt, im, q, v = _rotating_detections(sensor, sim, targets, starts, t_window, rng)
            u = sensor.to_sensor(q)
        else:
            t = starts[(starts >= sim.start_time) & (starts <= sim.stop_time)]
            # States of every target at every report time: (T, M, 3).
            states = [trj.state(t) for trj in targets]
            q = np.stack([s[0] for s in states], axis=1)
            v = np.stack([s[1] for s in states], axis=1)
            active = np.stack([trj.active(t) for trj in targets], axis=1)
            u = sensor.to_sensor(q)
            r = np.linalg.norm(u, axis=-1)
            detected = rng.random(r.shape) < sim.pd
            it, im = np.nonzero(active & (r >= sim.min_range) & (r <= sim.max_range) & detected)
            u, q, v, tt = u[it, im], q[it, im], v[it, im], t[it]

        z = cart_to_polar(u)
        z_rate = np.einsum("nij,nj->ni", cart_to_polar_jacobian(u), v @ sensor.rotation)
        bias = biases[k].evaluate(tt, z, z_rate)  # mu_i (eq. 1)
        noise = rng.standard_normal(z.shape) * sensor.sigma
        meas = z + bias + noise  # z_i = z + mu_i + sigma_i (eq. 3)
        if sensor.is_3d:
            altitude = np.full(len(tt), np.nan)
        else:
            bias[:, 2] = 0.0
            meas[:, 2] = np.nan
            altitude = altitude_from_elevation(z[:, 0], z[:, 2], sensor.altitude)
        parts.append((tt, np.full(len(tt), k), im, meas, altitude, q, bias, z, z_rate))
        if sim.clutter > 0.0:
            parts.append(_clutter_part(k, sensor, sim, starts, t_window, n_targets,
                                       np.random.default_rng([run_seed, 3, k])))

    cols = [np.concatenate(c) for c in zip(*parts, strict=True)]
    order = np.lexsort((cols[2], cols[1], cols[0]))  # by time, then sensor, then target
    tt, ks, im, meas, altitude, q, bias, z, z_rate = (c[order] for c in cols)
    clutter = im == n_targets  # clutter plots carry the index one past the last target
    target_ids = np.array([t.id for t in targets] + [None], dtype=object)
    mode_s = np.concatenate((mode_s_addresses(n_targets), np.array([None], dtype=object)))

    plots = pd.DataFrame(
        {
            "time": tt,
            "sensor": np.array(scenario.sensors.ids, dtype=object)[ks],
            "range": meas[:, 0],
            "azimuth": wrap_azimuth_deg(np.degrees(meas[:, 1])),
            "elevation": np.degrees(meas[:, 2]),
            "altitude": altitude,
            "plot_id": np.arange(len(tt), dtype=np.int64),
            "mode_s": mode_s[im],
            "truth_id": target_ids[im],
            "truth_x": q[:, 0],
            "truth_y": q[:, 1],
            "truth_z": q[:, 2],
        },
        columns=list(PLOT_COLUMNS),
    )
    faulty = _adsb_columns(plots, scenario, adsb, ks, im, clutter, mode_s)
    return SimulationResult(
        plots=plots,
        sensors=scenario.sensors,
        bias_true=bias,
        z_true=z,
        z_rate=z_rate,
        sensor_index=ks.astype(np.int64),
        bias_models=biases,
        time_varying=np.array([b.time_varying for b in biases], dtype=bool),
        scenario=scenario,
        seed=run_seed,
        clutter=clutter,
        faulty_adsb=faulty,
    )


def _adsb_reports(scenario: Scenario, k: int, run_seed: int) -> AdsbReports:
    """ADS-B source ``k``'s reports, from its own stream ``[seed, 5, k]``, sorted (time, target)."""
    sim = scenario.simulation[k]
    if scenario.sensors.origin is None:  # pragma: no cover - the sensors reader requires it
        raise ValueError("an ADS-B source needs a geodetic frame")
    window = (max(scenario.t0 + sim.phase, sim.start_time), min(scenario.t_end, sim.stop_time))
    rep = simulate_adsb(scenario.sensors[k], sim.adsb, scenario.targets, window,  # type: ignore
                        scenario.sensors.origin, np.random.default_rng([run_seed, 5, k]))
    o = np.lexsort((rep.target, rep.time))
    return AdsbReports(rep.time[o], rep.target[o], rep.q[o], rep.lat[o], rep.lon[o],
                       rep.alt[o], rep.nacp[o], rep.faulty, rep.equipped)


def _adsb_part(k: int, rep: AdsbReports) -> tuple:
    """An ADS-B source's rows as one part of :func:`simulate`'s table (no polar values)."""
    n = rep.time.size
    nan3 = np.full((n, 3), np.nan)
    return (rep.time, np.full(n, k), rep.target, nan3, np.full(n, np.nan), rep.q,
            np.zeros((n, 3)), nan3.copy(), np.zeros((n, 3)))


def _adsb_columns(plots: pd.DataFrame, scenario: Scenario, adsb: dict[int, AdsbReports],
                  ks: NDArray, im: NDArray, clutter: NDArray, mode_s: NDArray
                  ) -> tuple[str, ...]:
    """Add ``lat, lon, alt, nacp`` (with ADS-B sources) and ``address`` (with those or a
    ``mode_s`` radar) after ``altitude``; return the faulty aircraft's addresses."""
    sims = scenario.simulation
    has_mode_s = any(s.mode_s for s in sims)
    if not adsb and not has_mode_s:
        return ()
    n = len(plots)
    at = list(plots.columns).index("altitude") + 1
    if adsb:
        geo = np.full((n, 4), np.nan)
        for k, rep in adsb.items():  # sorted like the table's rows of sensor k
            geo[ks == k] = np.column_stack((rep.lat, rep.lon, rep.alt, rep.nacp))
        for j, c in enumerate(("lat", "lon", "alt")):
            plots.insert(at + j, c, geo[:, j])
        plots.insert(at + 3, "nacp", pd.array(
            np.where(np.isnan(geo[:, 3]), None, geo[:, 3]), dtype="Int64"))
    carries = np.array([s.mode_s or s.adsb is not None for s in sims], dtype=bool)[ks]
    address = np.where(carries & ~clutter, mode_s[im], None)
    plots.insert(at + (4 if adsb else 0), "address", address)
    ids = mode_s_addresses(len(scenario.targets))
    return tuple(str(ids[j]) for rep in adsb.values() for j in rep.faulty)


def _in_window(t: Array, sim: SensorSimulation, t_window: tuple[float, float]) -> NDArray:
    """Plots inside the run and the sensor's ``[start_time, stop_time]``."""
    return ((t >= t_window[0]) & (t <= t_window[1])
            & (t >= sim.start_time) & (t <= sim.stop_time))


def _rotating_detections(
    sensor: Sensor,
    sim: SensorSimulation,
    targets: Sequence[Trajectory],
    starts: Array,
    t_window: tuple[float, float],
    rng: np.random.Generator,
) -> tuple[Array, NDArray[np.int64], Array, Array]:
    """A rotating sensor's detections: beam-crossing times, target index, position, velocity.

    One crossing per target and revolution (two when the target passes
    north in the revolution), kept when the target exists then, lies in the
    range window and is detected (probability ``pd``), inside the run and
    ``[start_time, stop_time]``.
    """
    found = [beam_crossings(trj.state, sensor, starts, float(sensor.period)) for trj in targets]
    t = np.concatenate([f[0] for f in found])
    im = np.concatenate([np.full(f[0].size, j, dtype=np.int64) for j, f in enumerate(found)])
    q = np.concatenate([f[2] for f in found]).reshape(-1, 3)
    v = np.concatenate([f[3] for f in found]).reshape(-1, 3)
    active = np.concatenate([trj.active(f[0]) for trj, f in zip(targets, found, strict=True)])
    r = np.linalg.norm(sensor.to_sensor(q), axis=-1)
    detected = rng.random(t.size) < sim.pd
    keep = (_in_window(t, sim, t_window) & active & (r >= sim.min_range) & (r <= sim.max_range)
            & detected)
    return t[keep], im[keep], q[keep], v[keep]


def _clutter_part(
    k: int,
    sensor: Sensor,
    sim: SensorSimulation,
    starts: Array,
    t_window: tuple[float, float],
    n_targets: int,
    rng: np.random.Generator,
) -> tuple:
    """Sensor ``k``'s clutter plots as one part of :func:`simulate`'s table (no truth)."""
    band = np.radians(sim.clutter_elevation) if sensor.is_3d else None
    c = draw_clutter(rng, starts, float(sensor.period), mean=sim.clutter,
                     range_window=(sim.min_range, sim.max_range), elevation_band=band,
                     rotating=sim.rotating)
    keep = _in_window(c.time, sim, t_window)
    n = int(keep.sum())
    meas = c.z[keep]
    z = meas.copy()
    if not sensor.is_3d:
        z[:, 2] = 0.0
    return (c.time[keep], np.full(n, k), np.full(n, n_targets, dtype=np.int64), meas,
            np.full(n, np.nan), np.full((n, 3), np.nan), np.zeros((n, 3)), z,
            np.zeros((n, 3)))
