"""Radar measurement model: polar <-> Cartesian, Jacobians and angle wrapping.

Conventions (CONTRACT.md section 1): a sensor-frame vector ``u = (ux, uy, uz)``
(east, north, up of the sensor) is measured as

    range     = |u|
    azimuth   = atan2(ux, uy)            clockwise from north
    elevation = atan2(uz, hypot(ux, uy))

and the inverse is ``g(z) = (r cos e sin a, r cos e cos a, r sin e)``.  The
paper (eqs. 4-11) writes the same map with azimuth measured from the x axis;
its matrix ``A_i`` (eq. 8) is the Jacobian ``dg/dz`` below, written in that
convention.

Every function is vectorised over leading axes: ``z`` and ``u`` have shape
``(..., 3)``; Jacobians have shape ``(..., 3, 3)``.  Angles are radians here;
degrees appear only at the file and command-line boundary.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Effective earth radius for standard refraction (4/3 of 6 371 km), metres.
EFFECTIVE_EARTH_RADIUS = 4.0 / 3.0 * 6_371_000.0

Array = NDArray[np.float64]


def wrap_angle(x: ArrayLike) -> Array:
    """Wrap angles in radians to ``(-pi, pi]``.

    Every angle difference (residual, innovation, bias) goes through this
    before use (CONTRACT.md section 1).
    """
    x = np.asarray(x, dtype=float)
    w = np.mod(x + np.pi, 2.0 * np.pi) - np.pi  # in [-pi, pi)
    return np.where(w == -np.pi, np.pi, w)


def wrap_deg(x: ArrayLike) -> Array:
    """Wrap angle differences in degrees to ``(-180, 180]``."""
    x = np.asarray(x, dtype=float)
    w = np.mod(x + 180.0, 360.0) - 180.0
    return np.where(w == -180.0, 180.0, w)


def wrap_azimuth_deg(x: ArrayLike) -> Array:
    """Wrap azimuths in degrees to ``[0, 360)``."""
    w = np.mod(np.asarray(x, dtype=float), 360.0)
    return np.where(w >= 360.0, 0.0, w)


def polar_to_cart(z: ArrayLike) -> Array:
    """Sensor-frame Cartesian point ``g(z)`` of polar measurements.

    Parameters
    ----------
    z : array_like, shape (..., 3)
        ``(range [m], azimuth [rad], elevation [rad])``.

    Returns
    -------
    ndarray, shape (..., 3)
        ``(r cos e sin a, r cos e cos a, r sin e)`` -- the paper's ``B_i``
        (eq. 10) in the contract's azimuth convention.
    """
    z = np.asarray(z, dtype=float)
    r, a, e = z[..., 0], z[..., 1], z[..., 2]
    ce = np.cos(e)
    return np.stack((r * ce * np.sin(a), r * ce * np.cos(a), r * np.sin(e)), axis=-1)


def cart_to_polar(u: ArrayLike) -> Array:
    """Polar measurement ``h(u) = (|u|, atan2(ux, uy), atan2(uz, hypot(ux, uy)))``.

    Parameters
    ----------
    u : array_like, shape (..., 3)
        Sensor-frame Cartesian vectors, metres.

    Returns
    -------
    ndarray, shape (..., 3)
        Range (m), azimuth in ``[0, 2 pi)`` and elevation in ``[-pi/2, pi/2]``
        (radians).
    """
    u = np.asarray(u, dtype=float)
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    rho = np.hypot(ux, uy)
    r = np.sqrt(rho * rho + uz * uz)
    a = np.mod(np.arctan2(ux, uy), 2.0 * np.pi)
    a = np.where(a >= 2.0 * np.pi, 0.0, a)  # mod of a tiny negative rounds up to 2 pi
    e = np.arctan2(uz, rho)
    return np.stack((r, a, e), axis=-1)


def polar_jacobian(z: ArrayLike) -> Array:
    """Jacobian ``J = dg/dz`` of :func:`polar_to_cart`.

    This is the matrix through which a polar bias ``mu = (mu_r, mu_a, mu_e)``
    moves a Cartesian point to first order, ``g(z) - g(z - mu) ~ J mu``
    (the paper's eq. 5, its ``A_i`` of eq. 8 up to sign and azimuth
    convention).

    Parameters
    ----------
    z : array_like, shape (..., 3)
        Polar measurements ``(r, a, e)`` (metres, radians).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``J[..., i, j] = d g_i / d z_j``.
    """
    z = np.asarray(z, dtype=float)
    r, a, e = z[..., 0], z[..., 1], z[..., 2]
    sa, ca, se, ce = np.sin(a), np.cos(a), np.sin(e), np.cos(e)
    J = np.empty(z.shape[:-1] + (3, 3))
    J[..., 0, 0] = ce * sa
    J[..., 0, 1] = r * ce * ca
    J[..., 0, 2] = -r * se * sa
    J[..., 1, 0] = ce * ca
    J[..., 1, 1] = -r * ce * sa
    J[..., 1, 2] = -r * se * ca
    J[..., 2, 0] = se
    J[..., 2, 1] = 0.0
    J[..., 2, 2] = r * ce
    return J


def cart_to_polar_jacobian(u: ArrayLike) -> Array:
    """Jacobian ``H = dh/du`` of :func:`cart_to_polar` (the EKF's measurement matrix).

    Parameters
    ----------
    u : array_like, shape (..., 3)
        Sensor-frame Cartesian vectors, metres (not on the z axis).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Rows: d range, d azimuth, d elevation with respect to ``(ux, uy, uz)``.
    """
    u = np.asarray(u, dtype=float)
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    rho2 = ux * ux + uy * uy
    rho = np.sqrt(rho2)
    r2 = rho2 + uz * uz
    r = np.sqrt(r2)
    H = np.empty(u.shape[:-1] + (3, 3))
    H[..., 0, 0] = ux / r
    H[..., 0, 1] = uy / r
    H[..., 0, 2] = uz / r
    H[..., 1, 0] = uy / rho2
    H[..., 1, 1] = -ux / rho2
    H[..., 1, 2] = 0.0
    H[..., 2, 0] = -ux * uz / (r2 * rho)
    H[..., 2, 1] = -uy * uz / (r2 * rho)
    H[..., 2, 2] = rho / r2
    return H


def elevation_from_altitude(
    slant_range: ArrayLike,
    target_altitude: ArrayLike,
    sensor_altitude: ArrayLike,
    earth_radius: float = EFFECTIVE_EARTH_RADIUS,
) -> tuple[Array, Array]:
    """Elevation implied by a target altitude over a spherical (4/3) earth.

    Used to place 2-D radar plots in three dimensions (CONTRACT.md section 1).
    With ``c = R + h_s`` and ``K = (R + h_t)^2 - c^2`` the law of cosines gives

        sin e = (K - r^2) / (2 r c).

    Parameters
    ----------
    slant_range, target_altitude, sensor_altitude : array_like
        Metres; broadcast together.
    earth_radius : float
        Effective earth radius, default 4/3 of the mean radius.

    Returns
    -------
    elevation : ndarray
        Radians (clipped to ``[-pi/2, pi/2]`` when the altitude is
        inconsistent with the range).
    d_elevation_d_range : ndarray
        ``de/dr`` (rad/m), needed by the 2-D radar Jacobian (chain rule).
    """
    r = np.asarray(slant_range, dtype=float)
    c = earth_radius + np.asarray(sensor_altitude, dtype=float)
    K = (earth_radius + np.asarray(target_altitude, dtype=float)) ** 2 - c * c
    s = (K - r * r) / (2.0 * r * c)
    sc = np.clip(s, -1.0, 1.0)
    e = np.arcsin(sc)
    ds_dr = -K / (2.0 * r * r * c) - 1.0 / (2.0 * c)
    with np.errstate(divide="ignore", invalid="ignore"):
        de_dr = np.where(np.abs(s) < 1.0, ds_dr / np.cos(e), 0.0)
    return e, de_dr


def altitude_from_elevation(
    slant_range: ArrayLike,
    elevation: ArrayLike,
    sensor_altitude: ArrayLike,
    earth_radius: float = EFFECTIVE_EARTH_RADIUS,
) -> Array:
    """Inverse of :func:`elevation_from_altitude`: the 4/3-earth target altitude.

    ``h_t = sqrt(c^2 + r^2 + 2 r c sin e) - R`` with ``c = R + h_s``.
    """
    r = np.asarray(slant_range, dtype=float)
    c = earth_radius + np.asarray(sensor_altitude, dtype=float)
    e = np.asarray(elevation, dtype=float)
    return np.sqrt(c * c + r * r + 2.0 * r * c * np.sin(e)) - earth_radius
