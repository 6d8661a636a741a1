"""A compiled (numba) kernel of a rotating radar's sector gate: :func:`sector_gate`.

The same computation as :func:`~mudeca.tracker.sectors.sector_pairs` followed by
:func:`~mudeca.tracker.sectors.pair_nis` (the numpy reference, which documents the
model), fused into one pass over the tracks and their candidate plots: the closed
loop gates a sector of a few dozen plots against a hundred tracks about a
thousand times per hour of data, where numpy spends its time on the per-call
overhead of small arrays, not on arithmetic.

The arithmetic follows the numpy path operation for operation; only the
sums inside the small matrix products (sensor frame, ``H P H^T``, the NIS)
may round differently (BLAS may fuse multiply-adds), i.e. in the last bits.
``tests/test_sector_kernel.py`` checks the kernel against the reference.

Without numba (or with ``MUDECA_NUMBA=0`` in the environment) :data:`AVAILABLE`
is False and the loop runs the numpy path.
"""

from __future__ import annotations

import math
import os

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.beams import TWO_PI, BeamSweep
from mudeca.tracker.sensors import Sensor
from mudeca.tracker.tracks import TrackTable

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = ["AVAILABLE", "sector_gate"]

try:
    if os.environ.get("MUDECA_NUMBA", "1") == "0":
        raise ImportError("disabled by MUDECA_NUMBA=0")
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency; the numpy path remains
    AVAILABLE = False
else:
    AVAILABLE = True


def _wrap_diff(d: float) -> float:
    """:func:`~mudeca.tracker.measurement.wrap_angle_inplace` of one difference."""
    if d > math.pi:
        d -= TWO_PI
    if d <= -math.pi:
        d += TWO_PI
    if d > math.pi or d <= -math.pi:
        w = ((d + math.pi) % TWO_PI) - math.pi
        d = math.pi if w == -math.pi else w
    return d


def _wrap_azimuth(a: float) -> float:
    """:func:`~mudeca.tracker.measurement.wrap_azimuth_inplace` of one azimuth."""
    if a < 0.0:
        a += TWO_PI
    if a >= TWO_PI:
        a -= TWO_PI
    return a


def _gate(x, P, t_state, pos, rot, period, t0, psi, ptime, paz, z, noise,
          t_hi, gamma, accel, margin):  # pragma: no cover - compiled
    nt, npl, m = x.shape[0], ptime.shape[0], z.shape[1]
    seen_as = np.empty((nt, 2))
    half = np.empty(nt)
    q = accel * accel
    sg = math.sqrt(gamma)
    u = np.empty(3)
    count = 0
    for i in range(nt):
        dt = t_hi - t_state[i]
        tr = ((P[i, 0, 0] + P[i, 1, 1]) + P[i, 2, 2]) \
            + dt * dt * ((P[i, 3, 3] + P[i, 4, 4]) + P[i, 5, 5]) \
            + 2.0 * dt * ((P[i, 0, 3] + P[i, 1, 4]) + P[i, 2, 5])
        sigma = math.sqrt(max(tr, 0.0) + q * math.pow(abs(dt), 3.0))
        tc = t_state[i]
        r = a = 0.0
        for k in range(3):
            for j in range(3):
                u[j] = 0.0
            for c in range(3):
                d = (x[i, c] + (tc - t_state[i]) * x[i, c + 3]) - pos[c]
                for j in range(3):
                    u[j] += d * rot[c, j]
            r = math.sqrt((u[0] * u[0] + u[1] * u[1]) + u[2] * u[2])
            a = _wrap_azimuth(math.atan2(u[0], u[1]))
            if k == 0:
                half[i] = min(sg * sigma / max(r, 1.0) + margin, math.pi)
            before = t_hi + period * half[i] / TWO_PI
            frac = (a + psi) / TWO_PI
            tc = t0 + period * (frac + math.floor((before - t0) / period - frac))
        seen_as[i, 0] = r
        seen_as[i, 1] = a
        for j in range(npl):
            w = ((paz[j] - a + math.pi) % TWO_PI) - math.pi
            if w == -math.pi:
                w = math.pi
            if abs(w) <= half[i]:
                count += 1
    rows = np.empty(count, dtype=np.intp)
    cols = np.empty(count, dtype=np.intp)
    nis = np.empty(count)
    Ppp = np.empty((3, 3))
    J = np.zeros((3, 3))
    Hp = np.empty((3, 3))
    HP = np.empty((3, 3))
    S = np.empty((3, 3))
    Si = np.empty((3, 3))
    nu = np.empty(3)
    k = 0
    for i in range(nt):
        a = seen_as[i, 1]
        for j in range(npl):
            w = ((paz[j] - a + math.pi) % TWO_PI) - math.pi
            if w == -math.pi:
                w = math.pi
            if not abs(w) <= half[i]:
                continue
            rows[k] = i
            cols[k] = j
            # the track predicted to the plot's time (continuous white noise)
            dt = ptime[j] - t_state[i]
            adt = abs(dt)
            qpp = ((4.0 / 3.0) * adt * (dt * dt)) * (q * 0.25)
            for c in range(3):
                for e in range(3):
                    Ppp[c, e] = P[i, c, e] + (dt * (P[i, c, e + 3] + P[i, e, c + 3])
                                              + (dt * dt) * P[i, c + 3, e + 3])
                Ppp[c, c] += qpp
            for jj in range(3):
                u[jj] = 0.0
            for c in range(3):
                d = (x[i, c] + dt * x[i, c + 3]) - pos[c]
                for jj in range(3):
                    u[jj] += d * rot[c, jj]
            rho2 = u[0] * u[0] + u[1] * u[1]
            r2 = rho2 + u[2] * u[2]
            rho, r = math.sqrt(rho2), math.sqrt(r2)
            for c in range(3):
                J[0, c] = u[c] / r
            J[1, 0] = u[1] / rho2
            J[1, 1] = -u[0] / rho2
            J[1, 2] = 0.0
            g = -u[2] / (r2 * rho)
            J[2, 0] = u[0] * g
            J[2, 1] = u[1] * g
            J[2, 2] = rho / r2
            for c in range(m):  # Hp = J R^T
                for e in range(3):
                    Hp[c, e] = (J[c, 0] * rot[e, 0] + J[c, 1] * rot[e, 1]) + J[c, 2] * rot[e, 2]
            for c in range(m):  # S = Hp Ppp Hp^T + noise, symmetrised
                for e in range(3):
                    HP[c, e] = (Hp[c, 0] * Ppp[0, e] + Hp[c, 1] * Ppp[1, e]) + Hp[c, 2] * Ppp[2, e]
            for c in range(m):
                for e in range(m):
                    S[c, e] = ((HP[c, 0] * Hp[e, 0] + HP[c, 1] * Hp[e, 1]) + HP[c, 2] * Hp[e, 2]) \
                        + noise[c, e]
            for c in range(m):
                for e in range(c + 1, m):
                    S[c, e] = S[e, c] = 0.5 * (S[c, e] + S[e, c])
            if m == 2:
                det = S[0, 0] * S[1, 1] - S[0, 1] * S[0, 1]
                Si[0, 0] = S[1, 1] / det
                Si[1, 1] = S[0, 0] / det
                Si[0, 1] = Si[1, 0] = -S[0, 1] / det
            else:
                sa, sb, sc = S[0, 0], S[0, 1], S[0, 2]
                sd, se, sf = S[1, 1], S[1, 2], S[2, 2]
                A = sd * sf - se * se
                B = sc * se - sb * sf
                C = sb * se - sc * sd
                det = (sa * A + sb * B) + sc * C
                Si[0, 0] = A / det
                Si[0, 1] = Si[1, 0] = B / det
                Si[0, 2] = Si[2, 0] = C / det
                Si[1, 1] = (sa * sf - sc * sc) / det
                Si[1, 2] = Si[2, 1] = (sb * sc - sa * se) / det
                Si[2, 2] = (sa * sd - sb * sb) / det
            nu[0] = z[j, 0] - r
            nu[1] = _wrap_diff(z[j, 1] - _wrap_azimuth(math.atan2(u[0], u[1])))
            if m == 3:
                nu[2] = z[j, 2] - math.atan2(u[2], rho)
            acc = 0.0
            for c in range(m):
                for e in range(m):
                    acc += nu[c] * Si[c, e] * nu[e]
            nis[k] = acc
            k += 1
    return rows, cols, nis, seen_as


if AVAILABLE:
    _wrap_diff = njit(cache=True)(_wrap_diff)
    _wrap_azimuth = njit(cache=True)(_wrap_azimuth)
    _gate = njit(cache=True)(_gate)


def sector_gate(
    tracks: TrackTable, sweep: BeamSweep, s: int, sensor: Sensor, time: Array,
    azimuth: Array, z: Array, t_hi: float, gamma: float, accel: float, margin: float, noise: Array,
) -> tuple[IntArray, IntArray, Array, Array]:
    """:func:`~mudeca.tracker.sectors.sector_pairs` and
    :func:`~mudeca.tracker.sectors.pair_nis` of a sector in one compiled pass.

    Parameters
    ----------
    tracks, sweep, s, sensor, time, azimuth, t_hi, gamma, accel, margin
        As :func:`~mudeca.tracker.sectors.sector_pairs`.
    z : ndarray, shape (P, m)
        The compensated plots, m and rad.
    noise : ndarray, shape (m, m)
        As :func:`~mudeca.tracker.sectors.pair_nis`.

    Returns
    -------
    rows, cols : ndarray of int
        The pairs, by track row then plot.
    nis : ndarray
        Their NIS.
    seen_as : ndarray, shape (T, 2)
        Range and azimuth of every track at its crossing (m, rad).
    """
    if not AVAILABLE:  # pragma: no cover
        raise RuntimeError("numba is not available")
    t0, psi = sweep.beam_phase(s)
    zz = np.ascontiguousarray(z, dtype=float)
    return _gate(np.ascontiguousarray(tracks.x), np.ascontiguousarray(tracks.P),
                 np.ascontiguousarray(tracks.t), np.asarray(sensor.position, dtype=float),
                 np.ascontiguousarray(sensor.rotation, dtype=float), float(sweep.periods[s]),
                 t0, psi, np.ascontiguousarray(time, dtype=float),
                 np.ascontiguousarray(azimuth, dtype=float), zz,
                 np.ascontiguousarray(noise, dtype=float), float(t_hi), float(gamma),
                 float(accel), float(margin))
