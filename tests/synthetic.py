"""Synthetic plots with known biases, built without the simulator (independent truth)."""

from __future__ import annotations

import numpy as np

from mudeca.scenarios.simulation.opensky import sample_path
from mudeca.tracker.measurement import altitude_from_elevation, cart_to_polar, wrap_angle
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import SensorSet, make_sensor

SIG3 = dict(range=15.0, azimuth=0.1, elevation=0.1)


def _paths(n_targets, seed=3, t=None):
    t = np.arange(0.0, 120.0, 1.0) if t is None else t
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_targets):
        p0 = rng.uniform([-30e3, 15e3, 2e3], [60e3, 70e3, 11e3])
        v = rng.uniform([-220, -220, -3], [220, 220, 3])
        out.append((t, p0 + np.outer(t, v)))
    return out


def _plots(sensors, paths, bias, noise=False, seed=0, coverage=None, phase=None):
    """Plots of every target by every sensor (or by coverage[k] = sensors seeing target k)."""
    rng = np.random.default_rng(seed)
    rows = []
    for k, (t, q) in enumerate(paths):
        for s, sen in enumerate(sensors):
            if coverage is not None and s not in coverage[k]:
                continue
            tt = t + (0.0 if phase is None else phase[s])
            qq = q + (0.0 if phase is None else phase[s]) * np.gradient(q, t, axis=0)
            z = cart_to_polar(sen.to_sensor(qq))
            alt = np.full(t.size, np.nan)
            if not sen.is_3d:
                alt = altitude_from_elevation(z[:, 0], z[:, 2], sen.altitude)
            z = z + np.asarray(bias[s])
            if noise:
                z = z + rng.normal(size=z.shape) * sen.sigma
            if not sen.is_3d:
                z[:, 2] = np.nan
            rows.append((tt, np.full(t.size, s), z, alt, np.full(t.size, k)))
    t, s, z, alt, lab = (np.concatenate(x) for x in zip(*rows, strict=True))
    z[:, 1] = np.mod(z[:, 1], 2 * np.pi)
    return PlotArrays.from_arrays(t, s, z, alt), lab


def _two(ref_first=True, **kw):
    a = make_sensor("A", sigma=SIG3, position=[0, 0, 20], reference=True)
    b = make_sensor("B", sigma=dict(range=25.0, azimuth=0.15, elevation=0.15),
                    position=[45e3, 8e3, 40], orientation=[20.0, 1.5, -2.0], **kw)
    return SensorSet((a, b))


def _err(est, sid, truth):
    e = est.value(sid) - np.asarray(truth)
    e[1:] = wrap_angle(e[1:])
    return e


#: The OpenSky sample shipped with mudeca (package data), as the package finds it.
OPENSKY_DATA = sample_path()


def load_builtin(name: str):
    """A built-in scenario by name (``opensky`` reads the shipped OpenSky sample)."""
    from mudeca.scenarios.simulation.library import load_scenario

    return load_scenario(name)


def _rotating_plots(sensors, starts, velocities, bias, periods, phases, duration, seed=0,
                    pd=1.0, simultaneous=False, clutter=None):
    """Straight-flying targets seen by rotating radars: each plot stamped when the beam,
    turning clockwise from north at ``phases[s] + k periods[s]``, crosses the target.

    The crossing time solves ``t = t_k + az(p(t)) T / 2 pi`` by fixed-point iteration
    (the target moves a few hundred metres while the beam sweeps it: three iterations
    reach 1e-9 s).  ``simultaneous=True`` stamps every plot of a revolution at the
    revolution's middle instead (what a loop that assumes synchronous scans would
    see), with the positions still at the true crossing times.  ``clutter[s]`` false
    plots per revolution (Poisson) of sensor ``s``, uniform in azimuth, range 5-120 km
    and elevation 0.5-20 deg, stamped at the beam time of their azimuth, label -1.
    """
    rng = np.random.default_rng(seed)
    starts, velocities = np.asarray(starts, float), np.asarray(velocities, float)
    rows = []
    for s, sen in enumerate(sensors):
        T = periods[s]
        t_k = phases[s] + T * np.arange(int(duration / T))
        tk, k = np.meshgrid(t_k, np.arange(len(starts)), indexing="ij")
        tk, k = tk.ravel(), k.ravel()
        t = tk.copy()
        for _ in range(6):
            az = cart_to_polar(sen.to_sensor(starts[k] + velocities[k] * t[:, None]))[:, 1]
            t = tk + az / (2 * np.pi) * T
        keep = rng.random(t.size) < pd
        t, tk, k = t[keep], tk[keep], k[keep]
        z = cart_to_polar(sen.to_sensor(starts[k] + velocities[k] * t[:, None]))
        alt = np.full(t.size, np.nan)
        if not sen.is_3d:
            alt = altitude_from_elevation(z[:, 0], z[:, 2], sen.altitude)
        z = z + np.asarray(bias[s]) + rng.normal(size=z.shape) * sen.sigma
        if not sen.is_3d:
            z[:, 2] = np.nan
        stamp = tk + 0.5 * T if simultaneous else t
        rows.append((stamp, np.full(t.size, s), z, alt, k))
        n_false = 0 if clutter is None else rng.poisson(clutter[s], size=t_k.size)
        if np.sum(n_false):
            tc = np.repeat(t_k, n_false)
            zc = np.c_[rng.uniform(5e3, 120e3, tc.size), rng.uniform(0, 2 * np.pi, tc.size),
                       np.radians(rng.uniform(0.5, 20.0, tc.size))]
            altc = np.full(tc.size, np.nan)
            if not sen.is_3d:
                zc[:, 2] = np.nan
            rows.append((tc + zc[:, 1] / (2 * np.pi) * T, np.full(tc.size, s), zc, altc,
                         np.full(tc.size, -1)))
    t, s, z, alt, lab = (np.concatenate(x) for x in zip(*rows, strict=True))
    z[:, 1] = np.mod(z[:, 1], 2 * np.pi)
    return PlotArrays.from_arrays(t, s, z, alt), lab
