"""ADS-B plots: WGS-84 reports as common-frame points with their covariance.

An ADS-B source (a sensor of ``kind = "adsb"``, CONTRACT.md section 6 "ADS-B
as a reference") reports positions, not polar measurements: latitude,
longitude and geometric (WGS-84) height, with the aircraft's NACp (navigation
accuracy category for position, DO-260B / EUROCONTROL CAT021 I090).  This
module turns them into what the bias estimators use -- common-frame ENU points
and their 3 x 3 noise covariance (:func:`adsb_points`), one aircraft's position
at given times (:func:`adsb_at`) and the pairs a Mode S radar's addresses give
(:func:`address_pairs`).  :mod:`mudeca.tracker.radar_subset` splits a plot set
into its radar part.

Noise model
-----------
NACp bounds the 95 % horizontal position error (EPU, DO-260B table 2-14):

=====  ===========  =====  ============
NACp   EPU <        NACp   EPU <
=====  ===========  =====  ============
11     3 m          5      0.5 NM
10     10 m         4      1 NM
9      30 m         3      2 NM
8      0.05 NM      2      4 NM
7      0.1 NM       1      10 NM
6      0.3 NM       0      unknown
=====  ===========  =====  ============

For a circular 2-D Gaussian error the 95 % radius is ``sqrt(-2 ln 0.05) sigma
= 2.45 sigma``, so the horizontal 1-sigma per axis is ``sigma_h = EPU / 2.45``
(:data:`EPU_TO_SIGMA`).  NACp 0 (accuracy unknown) makes the report unusable
for estimation (:attr:`AdsbPoints.usable` is false; it is excluded, never
weighted by a guess).  A report without NACp takes the sensor's
``sigma.horizontal``; the vertical 1-sigma is always the sensor's
``sigma.vertical`` (NACp says nothing about height).

The covariance is diagonal in the report's own local ENU frame,
``C_local = diag(sigma_h^2, sigma_h^2, sigma_v^2)``, and rotated into the
common frame, ``C = R C_local R^T`` with ``R = E_0 E_p^T``: the rows of
``E_p`` (``E_0``) are the east, north and up unit vectors of the report's
position (the common frame's origin) in ECEF (WGS-84 geodetic latitude), so
``R``'s columns are the report's east, north and up axes in the common frame
(as :func:`mudeca.tracker.frames.enu_rotation`, vectorised).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.frames import geodetic_to_common
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import SensorSet

Array = NDArray[np.float64]

__all__ = ["EPU_TO_SIGMA", "NACP_EPU", "AddressPairs", "AdsbPoints", "adsb_at", "adsb_points",
           "address_pairs", "enu_axes", "nacp_sigma"]

_NM = 1852.0
#: DO-260B NACp -> 95 % horizontal position bound (EPU), metres; NACp 0 is unknown (NaN).
NACP_EPU: tuple[float, ...] = (
    np.nan, 10 * _NM, 4 * _NM, 2 * _NM, 1 * _NM, 0.5 * _NM, 0.3 * _NM, 0.1 * _NM,
    0.05 * _NM, 30.0, 10.0, 3.0,
)
#: The 95 % radius of a circular 2-D Gaussian in sigmas, ``sqrt(-2 ln 0.05)`` (about 2.45).
EPU_TO_SIGMA = float(np.sqrt(-2.0 * np.log(0.05)))


def nacp_sigma(nacp: NDArray, default: float = np.nan) -> Array:
    """Horizontal 1-sigma (per axis, metres) of each NACp: ``EPU(NACp) / 2.45``.

    Parameters
    ----------
    nacp : array of float
        NACp values 0-11; NaN where a report has none.
    default : float
        The sigma of reports without NACp (the sensor's ``sigma.horizontal``).

    Returns
    -------
    ndarray
        ``EPU / 2.45`` (:data:`NACP_EPU`, :data:`EPU_TO_SIGMA`); NaN for NACp
        0 (unknown: unusable); ``default`` where NACp is NaN.

    Raises
    ------
    ValueError
        A NACp that is not a whole number in [0, 11].
    """
    n = np.asarray(nacp, dtype=float)
    has = np.isfinite(n)
    if np.any(has & ((n < 0) | (n > 11) | (n != np.round(n)))):
        raise ValueError("NACp must be a whole number in [0, 11]")
    out = np.full(n.shape, float(default))
    epu = np.asarray(NACP_EPU)
    out[has] = epu[n[has].astype(np.int64)] / EPU_TO_SIGMA
    return out


def enu_axes(lat_deg: NDArray, lon_deg: NDArray) -> Array:
    """East, north and up unit vectors in ECEF at geodetic ``(lat, lon)``, shape ``(..., 3, 3)``.

    Row 0 ``e = (-sin l, cos l, 0)``, row 1 ``n = (-sin p cos l, -sin p sin l,
    cos p)``, row 2 ``u = (cos p cos l, cos p sin l, sin p)`` (``p`` latitude,
    ``l`` longitude).
    """
    p, lam = np.radians(np.asarray(lat_deg, float)), np.radians(np.asarray(lon_deg, float))
    sp, cp, sl, cl = np.sin(p), np.cos(p), np.sin(lam), np.cos(lam)
    z = np.zeros_like(sp)
    e = np.stack((-sl, cl, z), axis=-1)
    n = np.stack((-sp * cl, -sp * sl, cp), axis=-1)
    u = np.stack((cp * cl, cp * sl, sp), axis=-1)
    return np.stack((e, n, u), axis=-2)


@dataclass(frozen=True, eq=False)
class AdsbPoints:
    """The ADS-B plots of a :class:`~mudeca.tracker.plots.PlotArrays` in the common frame.

    Attributes
    ----------
    index : ndarray of int, shape (n,)
        Positions of these plots in the plot arrays.
    sensor : ndarray of int, shape (n,)
        Their sensor (an ADS-B source) in the sensor set.
    time : ndarray, shape (n,)
    q : ndarray, shape (n, 3)
        Common-frame ENU position, metres.
    C : ndarray, shape (n, 3, 3)
        Common-frame noise covariance ``R diag(sh^2, sh^2, sv^2) R^T``.
    sigma_h, sigma_v : ndarray, shape (n,)
        Horizontal (per axis) and vertical 1-sigma, metres.
    usable : ndarray of bool, shape (n,)
        False for NACp 0 (accuracy unknown): excluded from estimation; their
        ``C`` is NaN.
    address : ndarray of int, shape (n,)
        24-bit address, -1 where absent.
    """

    index: NDArray[np.int64]
    sensor: NDArray[np.int64]
    time: Array
    q: Array
    C: Array
    sigma_h: Array
    sigma_v: Array
    usable: NDArray[np.bool_]
    address: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.index.size)


def adsb_points(plots: PlotArrays, sensors: SensorSet) -> AdsbPoints:
    """Common-frame points and covariances of every ADS-B plot (see the module docstring).

    Parameters
    ----------
    plots : PlotArrays
        Plots with ``lat``, ``lon``, ``alt`` (and optionally ``nacp``,
        ``address``) on the rows of ADS-B sensors.
    sensors : SensorSet
        The plots' sensors; needs a geodetic ``origin`` when there are ADS-B plots.

    Returns
    -------
    AdsbPoints
        ``q = geodetic_to_common(lat, lon, alt)`` (WGS-84, :mod:`pymap3d`) and
        ``C = R diag(sigma_h^2, sigma_h^2, sigma_v^2) R^T`` with ``R = E_0
        E_p^T`` (:func:`enu_axes`), ``sigma_h = EPU(NACp) / 2.45``
        (:func:`nacp_sigma`; the sensor's ``sigma.horizontal`` without NACp)
        and ``sigma_v`` the sensor's ``sigma.vertical``.

    Raises
    ------
    ValueError
        ADS-B plots without the ``lat/lon/alt`` arrays or with NaN in them,
        or a sensor set without a geodetic origin.
    """
    is_adsb = sensors.is_adsb
    idx = np.flatnonzero(is_adsb[plots.sensor]) if len(plots) else np.zeros(0, np.int64)
    n = idx.size
    if n == 0:
        e = np.zeros(0)
        return AdsbPoints(idx.astype(np.int64), idx.astype(np.int64), e, np.zeros((0, 3)),
                          np.zeros((0, 3, 3)), e, e, np.zeros(0, bool), idx.astype(np.int64))
    if plots.lat is None or plots.lon is None or plots.alt is None:
        raise ValueError("ADS-B plots need lat, lon and alt")
    if sensors.origin is None:
        raise ValueError("ADS-B plots need a geodetic common frame (the sensors' origin)")
    lat, lon, alt = plots.lat[idx], plots.lon[idx], plots.alt[idx]
    if not (np.all(np.isfinite(lat)) and np.all(np.isfinite(lon)) and np.all(np.isfinite(alt))):
        raise ValueError("an ADS-B plot has no lat, lon or alt")
    sen = plots.sensor[idx]
    hv = np.array([s.adsb_sigma if s.adsb_sigma is not None else (np.nan, np.nan)
                   for s in sensors])
    nacp = plots.nacp[idx] if plots.nacp is not None else np.full(n, np.nan)
    sig_h = nacp_sigma(nacp)
    no_nacp = ~np.isfinite(nacp)
    sig_h[no_nacp] = hv[sen[no_nacp], 0]
    sig_v = hv[sen, 1]
    usable = np.isfinite(sig_h)
    q = geodetic_to_common(lat, lon, alt, sensors.origin)
    lat0, lon0 = sensors.origin[0], sensors.origin[1]
    R = enu_axes(lat0, lon0) @ np.swapaxes(enu_axes(lat, lon), -1, -2)  # (n, 3, 3)
    d = np.stack((sig_h**2, sig_h**2, sig_v**2), axis=-1)
    C = np.einsum("nik,nk,njk->nij", R, d, R)
    address = (plots.address[idx] if plots.address is not None
               else np.full(n, -1, dtype=np.int64))
    return AdsbPoints(idx.astype(np.int64), sen.astype(np.int64), plots.time[idx], q, C,
                      sig_h, sig_v, usable, np.asarray(address, dtype=np.int64))


def adsb_at(points: AdsbPoints, address: int, times: NDArray, max_gap: float = 3.0
            ) -> tuple[Array, Array, NDArray[np.bool_]]:
    """One aircraft's ADS-B position at ``times``, linearly interpolated between its reports.

    For ``t`` between the usable reports ``(t0, q0, C0)`` and ``(t1, q1, C1)``
    of the aircraft with ``address``, with ``w = (t - t0) / (t1 - t0)``:

        q(t) = (1 - w) q0 + w q1,    C(t) = (1 - w)^2 C0 + w^2 C1

    (independent report errors).  A time that is a report's own gives that
    report.  The truncation error of a turn at rate ``omega`` and speed ``v``
    is at most ``v omega dt^2 / 8`` (1.6 m for 250 m/s, 3 deg/s, 1 s).

    Parameters
    ----------
    points : AdsbPoints
        From :func:`adsb_points`.
    address : int
        The aircraft's 24-bit address.
    times : array of float, shape (m,)
    max_gap : float
        Largest gap between the two reports (s); beyond it, or outside the
        aircraft's reports, no position.

    Returns
    -------
    q : ndarray, shape (m, 3)
    C : ndarray, shape (m, 3, 3)
    ok : ndarray of bool, shape (m,)
        Where a position was found (``q`` and ``C`` are NaN elsewhere).
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    mine = np.flatnonzero((points.address == address) & points.usable)
    mine = mine[np.argsort(points.time[mine], kind="stable")]
    m = t.size
    q = np.full((m, 3), np.nan)
    C = np.full((m, 3, 3), np.nan)
    ok = np.zeros(m, dtype=bool)
    if mine.size == 0:
        return q, C, ok
    tr = points.time[mine]
    j = np.clip(np.searchsorted(tr, t, side="right") - 1, 0, tr.size - 1)
    k = np.minimum(j + 1, tr.size - 1)
    exact = tr[j] == t
    inside = (t >= tr[0]) & (t <= tr[-1]) & ((tr[k] - tr[j]) <= max_gap)
    ok = exact | (inside & (k > j))
    span = np.where(k > j, tr[k] - tr[j], 1.0)
    w = np.where(exact, 0.0, (t - tr[j]) / span)[:, None]
    a, b = mine[j], mine[k]
    q[ok] = ((1.0 - w) * points.q[a] + w * points.q[b])[ok]
    C[ok] = ((1.0 - w)[:, :, None] ** 2 * points.C[a] + w[:, :, None] ** 2 * points.C[b])[ok]
    return q, C, ok


@dataclass(frozen=True, eq=False)
class AddressPairs:
    """Radar plots paired with the ADS-B position of the same address at their time.

    Attributes
    ----------
    index : ndarray of int, shape (n,)
        Positions of the radar plots in the plot arrays.
    address : ndarray of int, shape (n,)
    q : ndarray, shape (n, 3)
        The ADS-B position at the plot's time (:func:`adsb_at`), common frame.
    C : ndarray, shape (n, 3, 3)
        Its covariance.
    """

    index: NDArray[np.int64]
    address: NDArray[np.int64]
    q: Array
    C: Array

    def __len__(self) -> int:
        return int(self.index.size)


def address_pairs(plots: PlotArrays, sensors: SensorSet, points: AdsbPoints | None = None,
                  max_gap: float = 3.0) -> AddressPairs:
    """Pair every radar plot that has an address with that aircraft's ADS-B position.

    The association a Mode S radar gives for free: radar plot ``i`` with
    address ``a`` is paired with :func:`adsb_at` of ``a`` at ``time[i]``.
    Plots whose address has no usable ADS-B report within ``max_gap`` are
    left out.

    Parameters
    ----------
    plots : PlotArrays
        With ``address`` (``None``: no pairs).
    sensors : SensorSet
    points : AdsbPoints, optional
        :func:`adsb_points` of ``plots`` (computed when not given).
    max_gap : float
        See :func:`adsb_at`, seconds.

    Returns
    -------
    AddressPairs
    """
    empty = AddressPairs(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)),
                         np.zeros((0, 3, 3)))
    if plots.address is None or len(plots) == 0:
        return empty
    pts = adsb_points(plots, sensors) if points is None else points
    radar = ~sensors.is_adsb[plots.sensor] & (plots.address >= 0)
    idx, q, C = [], [], []
    for a in np.intersect1d(plots.address[radar], pts.address[pts.usable]):
        mine = np.flatnonzero(radar & (plots.address == a))
        qa, Ca, ok = adsb_at(pts, int(a), plots.time[mine], max_gap)
        idx.append(mine[ok])
        q.append(qa[ok])
        C.append(Ca[ok])
    if not idx:
        return empty
    index = np.concatenate(idx)
    o = np.argsort(index, kind="stable")
    return AddressPairs(index[o], plots.address[index[o]], np.concatenate(q)[o],
                        np.concatenate(C)[o])
