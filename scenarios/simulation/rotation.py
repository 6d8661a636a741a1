"""Rotating antennas: when the beam crosses a moving target.

A rotating radar's revolution ``k`` starts at ``s_k = t0 + phase + k P``
(``P`` the sensor's ``period``) with the beam at sensor-frame azimuth 0
(north); the beam turns clockwise at ``omega = 2 pi / P``, so at time ``t``
in revolution ``k`` it points at ``beam(t) = omega (t - s_k)``.  The plot of a
target is stamped at the time ``t*`` when the beam crosses the target's true
azimuth *as seen at that time*, ``a(t) = atan2(u_x, u_y)`` of its sensor-frame
position ``u(t) = R^T (q(t) - p)`` (CONTRACT.md section 1): the target moves
during the revolution, so ``t*`` solves

    h(t) = wrap(a(t) - omega (t - s_k)) = 0,     s_k <= t < s_k + P,

with ``wrap`` to ``(-pi, pi]``.  The plot then carries the target's true
position at ``t*``, and its measured azimuth is ``a(t*)`` plus bias and
noise, so the stamped time, the true position and the measured azimuth agree.

Method: Newton's method on ``h``, with the exact derivative
``h'(t) = da/dt - omega`` from the trajectory's analytic velocity
(``da/dt = (u_y du_x/dt - u_x du_y/dt) / (u_x^2 + u_y^2)``), steps limited to
a quarter revolution, :data:`NEWTON_ITERATIONS` iterations from two starting
guesses per revolution and target: ``s_k + a(s_k) / omega`` and
``s_k + a(s_k + P) / omega`` (``a`` in ``[0, 2 pi)``).  The first finds the
crossing when the target does not pass north between the revolution's start
and the crossing, the second when it does not pass north between the
crossing and the revolution's end, so between them every crossing is found;
a target that passes north during a revolution can be crossed twice in it
(or not at all), and both guesses then find different roots.  Each root
counts for the revolution it falls in (``[s_k, s_k + P)``, so a root found
from revolution ``k`` that falls in ``k + 1`` is left to that revolution);
two roots within :data:`DUPLICATE_TOLERANCE` seconds are one.  Newton's
method converges quadratically here: far from the radar ``|da/dt| << omega``
(250 m/s at 10 km is 1.4 deg/s against 30 deg/s for a 12 s revolution) and
the guesses are within ``|da/dt| P / omega`` of the root.  A root is kept
when ``|h| <=`` :data:`CROSSING_TOLERANCE` (1e-9 rad, a timing error of
``1e-9 / omega``: 2 ns at a 12 s revolution), which the iterations reach to
rounding; the residual of times near the Unix epoch is limited by their float
resolution (2.4e-7 s at 1.6e9 s, 1.3e-7 rad at 12 s) and the tolerance then
grows to ``4 omega ulp(t)``.  A target whose azimuth turns nearly as fast as
the beam (within a few hundred metres of the radar) may fail to converge and
is then not reported in that revolution; ``min_range`` excludes such targets
in practice.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.measurement import wrap_angle, wrap_azimuth
from mudeca.tracker.sensors import Sensor

Array = NDArray[np.float64]

#: Newton iterations per starting guess.
NEWTON_ITERATIONS = 8

#: Largest ``|beam - azimuth|`` (radians) of a root that is kept.
CROSSING_TOLERANCE = 1e-9

#: Two roots closer than this (seconds) are one crossing.
DUPLICATE_TOLERANCE = 1e-6

StateFn = Callable[[Array], tuple[Array, Array]]


def azimuth_and_rate(sensor: Sensor, q: Array, v: Array) -> tuple[Array, Array]:
    """True sensor-frame azimuth in ``[0, 2 pi)`` and its rate, rad and rad/s.

    Parameters
    ----------
    sensor : Sensor
    q, v : ndarray, shape (..., 3)
        Common-frame positions (m) and velocities (m/s).
    """
    u = sensor.to_sensor(q)
    du = v @ sensor.rotation  # R^T v for row vectors
    az = wrap_azimuth(np.arctan2(u[..., 0], u[..., 1]))
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = (u[..., 1] * du[..., 0] - u[..., 0] * du[..., 1]) / (u[..., 0] ** 2
                                                                    + u[..., 1] ** 2)
    return az, rate


def beam_crossings(
    state: StateFn, sensor: Sensor, starts: Array, period: float
) -> tuple[Array, Array, Array, Array]:
    """Times at which a rotating sensor's beam crosses one target (see the module docstring).

    Parameters
    ----------
    state : callable
        ``state(t) -> (q, v)``: the target's exact common-frame position and
        velocity ``(N, 3)`` at times ``t`` ``(N,)``
        (:meth:`~mudeca.scenarios.simulation.trajectories.Trajectory.state`).
    sensor : Sensor
        Gives the sensor frame in which the beam turns.
    starts : ndarray, shape (K,)
        Revolution start times ``s_k`` (beam at azimuth 0), seconds.
    period : float
        Revolution period ``P``, seconds.

    Returns
    -------
    t : ndarray, shape (C,)
        Crossing times, sorted, each in its revolution ``[s_k, s_k + P)``.
    revolution : ndarray of int, shape (C,)
        Index ``k`` into ``starts`` of each crossing.
    q, v : ndarray, shape (C, 3)
        The target's true position and velocity at ``t``.
    """
    starts = np.asarray(starts, dtype=float)
    omega = 2.0 * np.pi / period
    if starts.size == 0:
        return np.empty(0), np.empty(0, dtype=np.int64), np.empty((0, 3)), np.empty((0, 3))
    az_start, _ = azimuth_and_rate(sensor, *state(starts))
    az_end, _ = azimuth_and_rate(sensor, *state(starts + period))
    s = np.concatenate((starts, starts))
    tau = np.concatenate((az_start, az_end)) / omega  # time into the revolution
    max_step = 0.25 * period
    for _ in range(NEWTON_ITERATIONS):
        az, rate = azimuth_and_rate(sensor, *state(s + tau))
        h = wrap_angle(az - omega * tau)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.clip(-h / (rate - omega), -max_step, max_step)
        tau = tau + np.where(np.isfinite(step), step, 0.0)
    t = s + tau
    q, v = state(t)
    az, _ = azimuth_and_rate(sensor, q, v)
    h = wrap_angle(az - omega * (t - s))
    tol = np.maximum(CROSSING_TOLERANCE, 4.0 * omega * np.spacing(np.abs(t)))
    keep = (np.abs(h) <= tol) & (t >= s) & (t < s + period)
    k = np.tile(np.arange(starts.size), 2)
    t, k, q, v = t[keep], k[keep], q[keep], v[keep]
    order = np.lexsort((t, k))
    t, k, q, v = t[order], k[order], q[order], v[order]
    distinct = np.ones(t.size, dtype=bool)
    distinct[1:] = (k[1:] != k[:-1]) | (np.diff(t) > DUPLICATE_TOLERANCE)
    return t[distinct], k[distinct].astype(np.int64), q[distinct], v[distinct]


def beam_time(starts: Array, period: float, azimuth: Array) -> Array:
    """When the beam of revolutions starting at ``starts`` points at ``azimuth`` (rad).

    ``starts + wrap(azimuth) / (2 pi) * period`` element-wise, ``wrap`` to ``[0, 2 pi)``.
    """
    return np.asarray(starts, float) + wrap_azimuth(azimuth) / (2.0 * np.pi) * period
