"""Frames: sensor orientation, geodetic (WGS-84) sites and the common ENU frame.

The common frame is a local East-North-Up frame in metres (CONTRACT.md
section 1).  A sensor maps its own frame to the common one by
``q = R_i u + p_i`` (the paper's eq. 12, ``Y_g = T_i Y_i + Y_0i``) with

    R_i = R_enu(site -> common) Rz(yaw) Rx(pitch) Ry(roll).

Geodesy is delegated to :mod:`pymap3d` (WGS-84).
"""

from __future__ import annotations

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def rot_z(yaw_rad: float) -> Array:
    """``Rz(y) = [[cos y, sin y, 0], [-sin y, cos y, 0], [0, 0, 1]]``.

    Yaw turns the sensor's north axis clockwise, towards east.
    """
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(pitch_rad: float) -> Array:
    """``Rx(p) = [[1, 0, 0], [0, cos p, -sin p], [0, sin p, cos p]]``; pitch raises north."""
    c, s = np.cos(pitch_rad), np.sin(pitch_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(roll_rad: float) -> Array:
    """``Ry(w) = [[cos w, 0, sin w], [0, 1, 0], [-sin w, 0, cos w]]``; roll lowers east."""
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def orientation_matrix(yaw_deg: float, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> Array:
    """Rotation ``Rz(yaw) Rx(pitch) Ry(roll)`` from sensor frame to its site frame.

    Parameters
    ----------
    yaw_deg, pitch_deg, roll_deg : float
        The sensor's ``orientation`` in degrees (CONTRACT.md section 1).

    Returns
    -------
    ndarray, shape (3, 3)
        Maps sensor-frame vectors to the (site's) ENU frame.

    Examples
    --------
    A sensor with yaw 90 deg sees a target due east of it at azimuth 0:

    >>> import numpy as np
    >>> R = orientation_matrix(90.0)
    >>> np.round(R.T @ [1.0, 0.0, 0.0], 12) + 0.0
    array([0., 1., 0.])
    """
    y, p, w = np.radians([yaw_deg, pitch_deg, roll_deg])
    return rot_z(y) @ rot_x(p) @ rot_y(w)


def enu_rotation(lat_deg: float, lon_deg: float, lat0_deg: float, lon0_deg: float) -> Array:
    """``R_enu(site -> common)``: rotation from a site's ENU tangent frame to the common one.

    Built from :mod:`pymap3d` by carrying the site's east, north and up unit
    vectors through ECEF into the tangent frame at the origin.  Sites 111 km
    apart are tilted by about 1 deg relative to each other.

    Returns
    -------
    ndarray, shape (3, 3)
        Columns: the site's east, north, up axes expressed in the common frame.
    """
    basis = np.eye(3)
    cols = []
    for k in range(3):
        uvw = pymap3d.enu2uvw(*basis[k], lat_deg, lon_deg)
        cols.append(pymap3d.uvw2enu(*uvw, lat0_deg, lon0_deg))
    return np.array(cols, dtype=float).T


def geodetic_to_common(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike, origin: tuple[float, float, float]
) -> Array:
    """WGS-84 geodetic points to the common ENU frame at ``origin = (lat, lon, alt)``.

    Returns
    -------
    ndarray, shape (..., 3)
        East, north, up in metres.
    """
    e, n, u = pymap3d.geodetic2enu(
        np.asarray(lat_deg, float), np.asarray(lon_deg, float), np.asarray(alt_m, float), *origin
    )
    return np.stack(np.broadcast_arrays(e, n, u), axis=-1).astype(float)


def common_to_geodetic(
    q: ArrayLike, origin: tuple[float, float, float]
) -> tuple[Array, Array, Array]:
    """Common-frame ENU points ``(..., 3)`` to WGS-84 ``(lat_deg, lon_deg, alt_m)``."""
    q = np.asarray(q, dtype=float)
    lat, lon, alt = pymap3d.enu2geodetic(q[..., 0], q[..., 1], q[..., 2], *origin)
    return np.asarray(lat, float), np.asarray(lon, float), np.asarray(alt, float)
