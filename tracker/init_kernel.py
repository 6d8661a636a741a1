"""A compiled (numba) kernel of one-point track initiation from 3-D radar plots.

:func:`initial_state_3d` is :meth:`Initiator.initial_state
<mudeca.tracker.track_rules.Initiator.initial_state>` (through
:func:`~mudeca.tracker.plots.sensor_geometry`) for plots of 3-D radars, in one
pass: the closed loop starts a track or two per scan (clutter, mostly), where
the numpy path spends its time on the overhead of some fifty calls on arrays
of one or two rows.  The numpy path is the reference; the kernel follows it
operation for operation (the small matrix products may round differently in
the last bits); ``tests/test_sector_kernel.py`` checks it against it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.compiled import jit
from mudeca.tracker.sensors import SensorSet

Array = NDArray[np.float64]

__all__ = ["all_radars_3d", "initial_state_3d", "stacked"]

#: The last sensor set :func:`stacked` was asked about, and its arrays.
_last: list = [None, None, False]


def stacked(sensors: SensorSet) -> tuple[NDArray[np.bool_], NDArray[np.bool_], Array, Array,
                                         Array]:
    """``sensors``' ``is_3d``, ``is_adsb``, ``positions``, ``rotations`` and
    ``sigmas**2``, stacked once per sensor set (read-only: a :class:`SensorSet` is
    frozen, and the loop starts tracks against the same one at every scan)."""
    if _last[0] is not sensors:
        arrays = (sensors.is_3d, sensors.is_adsb,
                  np.ascontiguousarray(sensors.positions, dtype=float),
                  np.ascontiguousarray(sensors.rotations, dtype=float),
                  np.ascontiguousarray(sensors.sigmas, dtype=float) ** 2)
        for a in arrays:
            a.setflags(write=False)
        _last[0], _last[1] = sensors, arrays
        _last[2] = bool(arrays[0].all() and not arrays[1].any())
    return _last[1]


def all_radars_3d(sensors: SensorSet) -> bool:
    """Whether every sensor of ``sensors`` is a 3-D radar (none an ADS-B source)."""
    stacked(sensors)
    return _last[2]


def polar_point(r, a, e, u, J):  # pragma: no cover - compiled
    """A plot's sensor-frame point ``u = g(z)`` and ``J = dg/dz`` (columns d/dr, d/da, d/de),
    into ``u`` (3,) and ``J`` (3, 3): :func:`~mudeca.tracker.plots.sensor_geometry`'s
    operations for one plot of a 3-D radar."""
    sa, ca, se, ce = math.sin(a), math.cos(a), math.sin(e), math.cos(e)
    rce = r * ce
    u[0] = rce * sa
    u[1] = rce * ca
    u[2] = r * se
    J[0, 0] = ce * sa
    J[1, 0] = ce * ca
    J[2, 0] = se
    J[0, 1] = u[1]
    J[1, 1] = -u[0]
    J[2, 1] = 0.0
    rse = r * se
    J[0, 2] = -rse * sa
    J[1, 2] = -rse * ca
    J[2, 2] = rce


polar_point = jit(polar_point)


def _initial(z, s, positions, rotations, var, v_var):  # pragma: no cover - compiled
    k = z.shape[0]
    x0 = np.zeros((k, 6))
    P0 = np.zeros((k, 6, 6))
    u = np.empty(3)
    J = np.empty((3, 3))
    A = np.empty((3, 3))
    for n in range(k):
        R = rotations[s[n]]
        polar_point(z[n, 0], z[n, 1], z[n, 2], u, J)
        for i in range(3):  # q = R g(z) + p, A = R J
            x0[n, i] = ((R[i, 0] * u[0] + R[i, 1] * u[1]) + R[i, 2] * u[2]) + positions[s[n], i]
            for j in range(3):
                A[i, j] = (R[i, 0] * J[0, j] + R[i, 1] * J[1, j]) + R[i, 2] * J[2, j]
        for i in range(3):  # A diag(sigma^2) A^T
            for c in range(3):
                acc = 0.0
                for j in range(3):
                    acc += A[i, j] * var[s[n], j] * A[c, j]
                P0[n, i, c] = acc
            P0[n, i + 3, i + 3] = v_var
    return x0, P0


_initial = jit(_initial)


def initial_state_3d(z: Array, sensor: NDArray[np.int64], sensors: SensorSet,
                     v_var: float) -> tuple[Array, Array]:
    """One-point initial states of plots of 3-D radars.

    Parameters
    ----------
    z : ndarray, shape (k, 3)
        The plots (m, rad, rad).
    sensor : ndarray of int, shape (k,)
        Their sensors' indices in ``sensors`` (3-D radars only).
    sensors : SensorSet
    v_var : float
        The velocity prior's variance per axis, (m/s)^2.

    Returns
    -------
    x0 : ndarray, shape (k, 6)
        Position ``R g(z) + p``, zero velocity.
    P0 : ndarray, shape (k, 6, 6)
        ``A diag(sigma^2) A^T`` (``A = R J``) and ``v_var I``.
    """
    _, _, positions, rotations, var = stacked(sensors)
    return _initial(np.ascontiguousarray(z, dtype=float),
                    np.ascontiguousarray(sensor, dtype=np.int64), positions, rotations, var,
                    float(v_var))
