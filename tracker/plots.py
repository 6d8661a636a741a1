"""Plots as arrays, and their geometry in the common frame.

A *plot* is one detection: a time, a sensor and a polar measurement.  The file
readers (``mudeca.scenarios.io``) validate user tables and hand the numerical core a
:class:`PlotArrays`; everything downstream is vectorised over its rows.

:func:`plot_geometry` applies the measurement model of CONTRACT.md section 2
to every plot at once: sensor-frame point ``g(z)``, common-frame point
``R_i g(z) + p_i`` (the paper's eqs. 10, 12), Jacobian ``R_i J_i`` (the
paper's ``A`` of eq. 15 in the contract's sign) and the common-frame noise
covariance ``R_i J_i S_i J_i^T R_i^T``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.measurement import EFFECTIVE_EARTH_RADIUS, elevation_from_altitude
from mudeca.tracker.sensors import Sensor, SensorSet, require_radar

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PlotArrays:
    """Validated plots, one row each, in computation units.

    Attributes
    ----------
    time : ndarray, shape (N,)
        Seconds.
    sensor : ndarray of int, shape (N,)
        Index into the :class:`~mudeca.tracker.sensors.SensorSet`.
    z : ndarray, shape (N, 3)
        ``(range m, azimuth rad in [0, 2 pi), elevation rad)``; the elevation
        is NaN for plots of 2-D radars.
    altitude : ndarray, shape (N,)
        Target altitude in metres (e.g. Mode C), NaN when absent.
    row : ndarray of int, shape (N,)
        The plot's line number in its file (header = line 1), or its position.
    velocity : ndarray, shape (N, 3), or None
        An estimate of the plot's target velocity in the common frame (m/s),
        NaN where unknown; only the clock-offset (``time``) bias model reads it.
        The estimators fit it to the labelled plots when it is not given
        (:func:`mudeca.bias.velocity.label_velocity`); the evaluation gives the
        true velocities to the noise-free fit and the bound.
    lat, lon, alt : ndarray, shape (N,), or None
        ADS-B plots (CONTRACT.md section 6, "Plots table, more columns"):
        WGS-84 latitude and longitude (degrees) and geometric height (m);
        NaN for radar plots, ``None`` when the plots hold no ADS-B row.  A
        radar plot's ``z`` holds its measurement; an ADS-B plot's ``z`` is NaN.
    nacp : ndarray, shape (N,), or None
        ADS-B NACp (0-11) as floats, NaN where not reported (and for radar plots).
    address : ndarray of int, shape (N,), or None
        Mode S / ICAO 24-bit address as an integer, -1 where absent; ``None``
        when the table has no ``address`` column.
    """

    time: Array
    sensor: NDArray[np.int64]
    z: Array
    altitude: Array
    row: NDArray[np.int64]
    velocity: Array | None = None
    lat: Array | None = None
    lon: Array | None = None
    alt: Array | None = None
    nacp: Array | None = None
    address: NDArray[np.int64] | None = None

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def take(self, idx: NDArray) -> PlotArrays:
        """The plots at ``idx`` (integer indices or a boolean mask)."""
        def opt(a):
            return None if a is None else a[idx]

        return PlotArrays(
            self.time[idx], self.sensor[idx], self.z[idx], self.altitude[idx], self.row[idx],
            opt(self.velocity), opt(self.lat), opt(self.lon), opt(self.alt), opt(self.nacp),
            opt(self.address),
        )

    def with_velocity(self, velocity: Array | None) -> PlotArrays:
        """The same plots with ``velocity`` set (``(N, 3)`` m/s, or None)."""
        v = None if velocity is None else np.asarray(velocity, dtype=float).reshape(-1, 3)
        return replace(self, velocity=v)

    @property
    def has_adsb(self) -> bool:
        """Whether ADS-B columns are present (``lat``/``lon``/``alt`` not ``None``)."""
        return self.lat is not None

    @classmethod
    def from_arrays(
        cls,
        time: NDArray,
        sensor: NDArray,
        z: NDArray,
        altitude: NDArray | None = None,
        row: NDArray | None = None,
        *,
        lat: NDArray | None = None,
        lon: NDArray | None = None,
        alt: NDArray | None = None,
        nacp: NDArray | None = None,
        address: NDArray | None = None,
    ) -> PlotArrays:
        """Build from plain arrays (``z`` in metres and radians; ADS-B columns optional)."""
        n = len(time)

        def opt(a, dtype=float):
            return None if a is None else np.asarray(a, dtype=dtype).reshape(n)

        return cls(
            np.asarray(time, dtype=float),
            np.asarray(sensor, dtype=np.int64),
            np.asarray(z, dtype=float).reshape(n, 3),
            np.full(n, np.nan) if altitude is None else np.asarray(altitude, dtype=float),
            np.arange(n, dtype=np.int64) + 2 if row is None else np.asarray(row, dtype=np.int64),
            lat=opt(lat), lon=opt(lon), alt=opt(alt), nacp=opt(nacp),
            address=opt(address, np.int64),
        )


#: 1-sigma of a reported target altitude (Mode C is quantised to 100 ft), metres.
ALTITUDE_SIGMA = 30.0

#: 1-sigma of the vertical placement of a 2-D plot without altitude (placed at zero
#: elevation, so its height is essentially unknown), metres.
NO_ALTITUDE_SIGMA = 3000.0


@dataclass(frozen=True, eq=False)
class PlotGeometry:
    """The measurement model evaluated at every plot (see :func:`plot_geometry`).

    Stored component-major (``(3, N)`` and ``(3, 3, N)``) so that every
    arithmetic step is a contiguous vector operation; the properties give the
    usual row-major views ``(N, 3)`` and ``(N, 3, 3)``.

    Attributes
    ----------
    z3 : ndarray, shape (N, 3)
        Polar measurement with the elevation of 2-D plots filled in.
    uc, qc : ndarray, shape (3, N)
        Sensor-frame point ``g(z)`` and common-frame point ``R_i g(z) + p_i``.
    Ac : ndarray, shape (3, 3, N)
        ``R_i J_i``: how a polar bias moves the common-frame point.  For 2-D
        plots the range column includes ``de/dr`` and the elevation column
        is zero.
    Cc : ndarray, shape (3, 3, N)
        Common-frame noise covariance ``R_i J_i S_i J_i^T R_i^T`` (for 2-D
        plots plus the altitude uncertainty, :data:`ALTITUDE_SIGMA`, moved
        through ``de/dh``).
    """

    z3: Array
    uc: Array
    qc: Array
    Ac: Array
    Cc: Array

    @property
    def u(self) -> Array:
        """Sensor-frame points, ``(N, 3)`` (a view)."""
        return self.uc.T

    @property
    def q(self) -> Array:
        """Common-frame points, ``(N, 3)`` (a view)."""
        return self.qc.T

    @property
    def A(self) -> Array:
        """``R_i J_i`` per plot, ``(N, 3, 3)`` (a view)."""
        return self.Ac.transpose(2, 0, 1)

    @property
    def C(self) -> Array:
        """Common-frame noise covariance per plot, ``(N, 3, 3)`` (a view)."""
        return self.Cc.transpose(2, 0, 1)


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
    z3, de_dr, _ = _effective_polar(z, is_3d, altitude, sensor_altitude)
    return z3, de_dr


def _effective_polar(z, is_3d, altitude, sensor_altitude):
    """As :func:`effective_polar`, also returning the vertical placement sigma (rad)."""
    z3 = np.array(z, dtype=float, copy=True)
    n = len(z3)
    de_dr = np.zeros(n)
    sig_e = np.zeros(n)
    two_d = ~is_3d
    if np.any(two_d):
        idx = np.flatnonzero(two_d)
        alt = altitude[idx]
        has = np.isfinite(alt)
        e = np.zeros(idx.size)
        d = np.zeros(idx.size)
        # vertical uncertainty: no altitude -> height essentially unknown
        se = NO_ALTITUDE_SIGMA / np.maximum(z3[idx, 0], 1.0)
        if np.any(has):
            r = z3[idx[has], 0]
            h_s = sensor_altitude[idx[has]]
            e_a, d_a = elevation_from_altitude(r, alt[has], h_s)
            e[has] = e_a
            d[has] = d_a
            # de/dh = (R + h_t) / (r (R + h_s) cos e)
            de_dh = (EFFECTIVE_EARTH_RADIUS + alt[has]) / (
                r * (EFFECTIVE_EARTH_RADIUS + h_s) * np.maximum(np.cos(e_a), 1e-6))
            se[has] = ALTITUDE_SIGMA * de_dh
        z3[idx, 2] = e
        de_dr[idx] = d
        sig_e[idx] = se
    return z3, de_dr, sig_e


def sensor_geometry(
    z: Array, altitude: Array, sensor: Sensor, jacobian: bool = True
) -> tuple[Array, Array, Array, Array | None, Array]:
    """The measurement model of one sensor's plots, component-major (the hot path).

    Parameters
    ----------
    z : ndarray, shape (n, 3)
        Polar values (m, rad, rad); elevation ignored for a 2-D sensor.
    altitude : ndarray, shape (n,)
        Target altitudes (NaN when absent), used by 2-D sensors.
    sensor : Sensor
    jacobian : bool
        Whether ``A`` is wanted (it is not for the reference radar's plots).

    Returns
    -------
    z3 : ndarray, shape (n, 3)
        With the elevation of 2-D plots filled in.
    u, q : ndarray, shape (3, n)
        ``g(z)`` and ``R g(z) + p``.
    A : ndarray, shape (3, 3, n) or None
        ``R J``.
    C : ndarray, shape (3, 3, n)
        ``R J S J^T R^T`` (plus the vertical placement term for 2-D plots).

    Raises
    ------
    ValueError
        ``sensor`` is an ADS-B source (no polar geometry).
    """
    require_radar(sensor)
    n = len(z)
    if sensor.is_3d:
        z3 = z
        zc = np.ascontiguousarray(z.T)
    else:
        z3, de_dr, sig_e = _effective_polar(z, np.zeros(n, dtype=bool), altitude,
                                            np.full(n, sensor.altitude))
        zc = np.ascontiguousarray(z3.T)
    r, a, e = zc
    sa, ca, se, ce = np.sin(a), np.cos(a), np.sin(e), np.cos(e)
    rce = r * ce
    # g(z) = (r cos e sin a, r cos e cos a, r sin e)
    u = np.empty((3, n))
    u[0] = rce * sa
    u[1] = rce * ca
    u[2] = r * se
    # J = dg/dz, columns d/dr, d/da, d/de
    J = np.empty((3, 3, n))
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
    Rm = sensor.rotation
    V = None
    if not sensor.is_3d:
        V = Rm @ (J[:, 2] * sig_e)  # vertical placement: dq/de * sigma_e
        J[:, 0] += J[:, 2] * de_dr  # e = e(r, h): chain rule
        J[:, 2] = 0.0
    q = Rm @ u
    q += sensor.position[:, None]
    A = (Rm @ J.reshape(3, 3 * n)).reshape(3, 3, n)
    # C = A diag(sigma^2) A^T (+ V V^T)
    sd = sensor.sigma
    As = A * sd[None, :, None] if sensor.is_3d else A[:, :2] * sd[None, :2, None]
    C = np.einsum("ikn,jkn->ijn", As, As)  # exactly symmetric: the same products
    if not sensor.is_3d:
        C += np.einsum("in,jn->ijn", V, V)
    return z3, u, q, (A if jacobian else None), C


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
        (CONTRACT.md section 2; the paper's eqs. 8, 10, 12).
    """
    zz = plots.z if z is None else z
    n = len(plots)
    z3 = np.empty((n, 3))
    u = np.empty((3, n))
    q = np.empty((3, n))
    A = np.empty((3, 3, n))
    C = np.empty((3, 3, n))
    for k, sen in enumerate(sensors):
        idx = np.flatnonzero(plots.sensor == k)
        if idx.size == 0:
            continue
        if idx.size == n:
            z3, u, q, A, C = sensor_geometry(zz, plots.altitude, sen)
            break
        z3[idx], u[:, idx], q[:, idx], A[:, :, idx], C[:, :, idx] = sensor_geometry(
            zz[idx], plots.altitude[idx], sen)
    return PlotGeometry(z3=z3, uc=u, qc=q, Ac=A, Cc=C)
