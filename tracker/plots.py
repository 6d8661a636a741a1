"""Plots as arrays, and their geometry in the common frame.

A *plot* is one detection: a time, a sensor and a polar measurement.  The file
readers (``scenarios.io``) validate user tables and hand the numerical core a
:class:`PlotArrays`; everything downstream is vectorised over its rows.

:func:`plot_geometry` applies the measurement model of CONTRACT.md section 2
to every plot at once: sensor-frame point ``g(z)``, common-frame point
``R_i g(z) + p_i`` (the paper's eqs. 10, 12), Jacobian ``R_i J_i`` (the
paper's ``A`` of eq. 15 in the contract's sign) and the common-frame noise
covariance ``R_i J_i S_i J_i^T R_i^T``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tracker.measurement import elevation_from_altitude, polar_jacobian, polar_to_cart
from tracker.sensors import SensorSet

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PlotArrays:
    """Validated plots, one row each, in computation units.

    Attributes
    ----------
    time : ndarray, shape (N,)
        Seconds.
    sensor : ndarray of int, shape (N,)
        Index into the :class:`~tracker.sensors.SensorSet`.
    z : ndarray, shape (N, 3)
        ``(range m, azimuth rad in [0, 2 pi), elevation rad)``; the elevation
        is NaN for plots of 2-D radars.
    altitude : ndarray, shape (N,)
        Target altitude in metres (e.g. Mode C), NaN when absent.
    row : ndarray of int, shape (N,)
        The plot's line number in its file (header = line 1), or its position.
    """

    time: Array
    sensor: NDArray[np.int64]
    z: Array
    altitude: Array
    row: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def take(self, idx: NDArray) -> PlotArrays:
        """The plots at ``idx`` (integer indices or a boolean mask)."""
        return PlotArrays(
            self.time[idx], self.sensor[idx], self.z[idx], self.altitude[idx], self.row[idx]
        )

    @classmethod
    def from_arrays(
        cls,
        time: NDArray,
        sensor: NDArray,
        z: NDArray,
        altitude: NDArray | None = None,
        row: NDArray | None = None,
    ) -> PlotArrays:
        """Build from plain arrays (``z`` in metres and radians)."""
        n = len(time)
        return cls(
            np.asarray(time, dtype=float),
            np.asarray(sensor, dtype=np.int64),
            np.asarray(z, dtype=float).reshape(n, 3),
            np.full(n, np.nan) if altitude is None else np.asarray(altitude, dtype=float),
            np.arange(n, dtype=np.int64) + 2 if row is None else np.asarray(row, dtype=np.int64),
        )


@dataclass(frozen=True, eq=False)
class PlotGeometry:
    """The measurement model evaluated at every plot (see :func:`plot_geometry`).

    Attributes
    ----------
    z3 : ndarray, shape (N, 3)
        Polar measurement with the elevation of 2-D plots filled in.
    u : ndarray, shape (N, 3)
        Sensor-frame point ``g(z)``.
    q : ndarray, shape (N, 3)
        Common-frame point ``R_i g(z) + p_i``.
    A : ndarray, shape (N, 3, 3)
        ``R_i J_i``: how a polar bias moves the common-frame point.  For 2-D
        plots the range column includes ``de/dr`` and the elevation column
        is zero.
    C : ndarray, shape (N, 3, 3)
        Common-frame noise covariance ``R_i J_i S_i J_i^T R_i^T``.
    """

    z3: Array
    u: Array
    q: Array
    A: Array
    C: Array


def effective_polar(
    z: Array, is_3d: NDArray[np.bool_], altitude: Array, sensor_altitude: Array
) -> tuple[Array, Array]:
    """Fill in the elevation of 2-D plots (CONTRACT.md section 1).

    A 2-D plot is placed at the elevation implied by its ``altitude`` over a
    4/3-radius earth, or at zero elevation when no altitude is given.

    Returns
    -------
    z3 : ndarray, shape (N, 3)
        Polar measurement with elevation filled in.
    de_dr : ndarray, shape (N,)
        ``de/dr`` of the implied elevation (zero for 3-D plots).
    """
    z3 = np.array(z, dtype=float, copy=True)
    de_dr = np.zeros(len(z3))
    two_d = ~is_3d
    if np.any(two_d):
        alt = altitude[two_d]
        has_alt = np.isfinite(alt)
        e = np.zeros(alt.shape)
        d = np.zeros(alt.shape)
        if np.any(has_alt):
            e_a, d_a = elevation_from_altitude(
                z3[two_d, 0][has_alt], alt[has_alt], sensor_altitude[two_d][has_alt]
            )
            e[has_alt] = e_a
            d[has_alt] = d_a
        z3[two_d, 2] = e
        de_dr[two_d] = d
    return z3, de_dr


def plot_geometry(
    plots: PlotArrays, sensors: SensorSet, z: Array | None = None
) -> PlotGeometry:
    """Evaluate the measurement model at every plot, vectorised.

    Parameters
    ----------
    plots : PlotArrays
        The plots.
    sensors : SensorSet
        Their sensors.
    z : ndarray, shape (N, 3), optional
        Polar values to use instead of ``plots.z`` (for example after bias
        compensation).

    Returns
    -------
    PlotGeometry
        ``g(z)``, ``R_i g(z) + p_i``, ``A = R_i J_i`` and ``C = A S_i A^T``
        (CONTRACT.md section 2).
    """
    zz = plots.z if z is None else z
    s = plots.sensor
    is3 = sensors.is_3d[s]
    z3, de_dr = effective_polar(zz, is3, plots.altitude, sensors.altitudes[s])
    u = polar_to_cart(z3)
    R = sensors.rotations[s]
    q = np.einsum("nij,nj->ni", R, u) + sensors.positions[s]
    J = polar_jacobian(z3)
    # 2-D radars: chain rule through the implied elevation, no elevation column.
    J[:, :, 0] += J[:, :, 2] * de_dr[:, None]
    J[~is3, :, 2] = 0.0
    A = np.einsum("nij,njk->nik", R, J)
    sig2 = sensors.sigmas[s] ** 2
    C = np.einsum("nij,nj,nkj->nik", A, sig2, A)
    return PlotGeometry(z3=z3, u=u, q=q, A=A, C=C)
