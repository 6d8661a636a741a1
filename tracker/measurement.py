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


#: One turn, radians.
TWO_PI = 2.0 * np.pi


def wrap_angle(x: ArrayLike) -> Array:
    """Wrap angles in radians to ``(-pi, pi]``.

    Every angle difference (residual, innovation, bias) goes through this
    before use (CONTRACT.md section 1).
    """
    x = np.asarray(x, dtype=float)
    w = np.mod(x + np.pi, TWO_PI) - np.pi  # in [-pi, pi)
    return np.where(w == -np.pi, np.pi, w)


def wrap_angle_inplace(x: Array) -> None:
    """Wrap angle differences in place to ``(-pi, pi]``, as :func:`wrap_angle` does.

    Differences of angles given in ``[0, 2 pi)`` (or any range of width
    ``2 pi``) lie in ``(-2 pi, 2 pi)``; for them one exact shift by ``2 pi``
    suffices (``x - 2 pi`` and ``x + 2 pi`` are exact there, Sterbenz), which is
    several times cheaper than the general modulo and leaves values already in
    ``(-pi, pi]`` bit for bit.  Anything still outside goes through
    :func:`wrap_angle`.

    Parameters
    ----------
    x : ndarray
        Angle differences (radians), modified in place (a view is fine).
    """
    x -= TWO_PI * (x > np.pi)  # (pi, 2 pi) -> (-pi, 0)
    x += TWO_PI * (x <= -np.pi)  # (-2 pi, -pi] -> (0, pi]
    bad = (x > np.pi) | (x <= -np.pi)
    if bad.any():
        x[bad] = wrap_angle(x[bad])


def wrap_azimuth(x: ArrayLike) -> Array:
    """Wrap azimuths in radians to ``[0, 2 pi)``.

    ``x mod 2 pi`` of a tiny negative ``x`` rounds to exactly ``2 pi``; that
    value is mapped to 0, so the result is always below ``2 pi``.
    """
    w = np.mod(np.asarray(x, dtype=float), TWO_PI)
    return np.where(w >= TWO_PI, 0.0, w)


def wrap_azimuth_inplace(a: Array) -> None:
    """Wrap azimuths in radians to ``[0, 2 pi)`` in place (the hot-path :func:`wrap_azimuth`).

    One exact shift by ``2 pi``, for ``a`` in ``[-2 pi, 4 pi)``: ``atan2``
    output, or an azimuth in ``[0, 2 pi)`` minus a bias of less than a turn
    (use :func:`wrap_azimuth` for anything else).  A tiny negative that
    rounds up to exactly ``2 pi`` ends at 0.

    Parameters
    ----------
    a : ndarray
        Azimuths (radians) in ``[-2 pi, 4 pi)``, modified in place (a view is fine).
    """
    a[a < 0.0] += TWO_PI
    a[a >= TWO_PI] -= TWO_PI  # (also a tiny negative that rounded up to 2 pi)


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


def polar_measurement(u: ArrayLike, m: int = 3, jacobian: bool = True
                      ) -> tuple[Array, Array | None]:
    """The polar measurement ``h(u)`` and its Jacobian ``dh/du``: the one definition.

    ``h(u) = (|u|, atan2(ux, uy), atan2(uz, hypot(ux, uy)))`` (CONTRACT.md
    section 1), both from one pass over ``u`` (the closed loop's gating runs
    on it).  :func:`cart_to_polar` and :func:`cart_to_polar_jacobian` are its
    two halves.

    Parameters
    ----------
    u : array_like, shape (..., 3)
        Sensor-frame Cartesian vectors, metres (not on the z axis).
    m : {3, 2}
        Components wanted: ``(r, a, e)``, or ``(r, a)`` for a 2-D radar.
    jacobian : bool
        Also return ``dh/du`` (undefined on the z axis, where ``hypot(ux, uy) = 0``);
        ``False`` returns ``None`` in its place.

    Returns
    -------
    z : ndarray, shape (..., m)
        Range (m), azimuth in ``[0, 2 pi)`` and elevation in ``[-pi/2, pi/2]``
        (radians).
    H : ndarray, shape (..., m, 3), or None
        Rows: d range, d azimuth (, d elevation) with respect to ``(ux, uy, uz)``.
    """
    u = np.asarray(u, dtype=float)
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    rho2 = ux * ux + uy * uy
    r2 = rho2 + uz * uz
    rho, r = np.sqrt(rho2), np.sqrt(r2)
    lead = u.shape[:-1]
    z = np.empty(lead + (m,))
    z[..., 0] = r
    a = np.arctan2(ux, uy, out=np.empty(lead))
    wrap_azimuth_inplace(a)
    z[..., 1] = a
    if m == 3:
        z[..., 2] = np.arctan2(uz, rho)
    if not jacobian:
        return z, None
    H = np.empty(lead + (m, 3))
    H[..., 0, :] = u / r[..., None]
    H[..., 1, 0] = uy / rho2
    H[..., 1, 1] = -ux / rho2
    H[..., 1, 2] = 0.0
    if m == 3:
        H[..., 2, :2] = u[..., :2] * (-uz / (r2 * rho))[..., None]
        H[..., 2, 2] = rho / r2
    return z, H


def cart_to_polar(u: ArrayLike) -> Array:
    """Polar measurement ``h(u)`` of sensor-frame vectors (:func:`polar_measurement`).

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
    return polar_measurement(u, jacobian=False)[0]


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
    """Jacobian ``H = dh/du`` of :func:`cart_to_polar` (:func:`polar_measurement`).

    Parameters
    ----------
    u : array_like, shape (..., 3)
        Sensor-frame Cartesian vectors, metres (not on the z axis).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Rows: d range, d azimuth, d elevation with respect to ``(ux, uy, uz)``.
    """
    return polar_measurement(u)[1]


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
