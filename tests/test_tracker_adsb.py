"""ADS-B plots in the common frame: NACp noise, WGS-84 points, covariance rotation."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest

from mudeca.tracker.adsb import (
    EPU_TO_SIGMA,
    adsb_at,
    adsb_points,
    enu_axes,
    nacp_sigma,
)
from mudeca.tracker.frames import enu_rotation, geodetic_to_common
from mudeca.tracker.plots import PlotArrays, plot_geometry
from mudeca.tracker.radar_subset import radar_subset
from mudeca.tracker.sensors import SensorSet, make_adsb_sensor, make_sensor

ORIGIN = (47.0, 8.0, 400.0)
SIG = {"range": 20.0, "azimuth": 0.1, "elevation": 0.1}


def _sensors(adsb_reference: bool = True) -> SensorSet:
    r1 = make_sensor("R1", sigma=SIG, position=[0, 0, 0], reference=not adsb_reference)
    a = make_adsb_sensor("ADSB", horizontal=40.0, vertical=15.0, reference=adsb_reference)
    r2 = make_sensor("R2", sigma=SIG, position=[5e4, 0, 0])
    return SensorSet((r1, a, r2), origin=ORIGIN)


def _plots() -> PlotArrays:
    nan = np.nan
    z = np.array([[1e4, 0.3, 0.02], [nan] * 3, [nan] * 3, [2e4, 1.0, 0.05], [nan] * 3])
    return PlotArrays.from_arrays(
        np.arange(5.0), [0, 1, 1, 2, 1], z,
        lat=[nan, 47.5, 46.2, nan, 47.1], lon=[nan, 8.9, 7.1, nan, 8.0],
        alt=[nan, 10000.0, 3000.0, nan, 500.0], nacp=[nan, 8.0, nan, nan, 0.0],
        address=[-1, 0x4B1234, 0x4B1235, -1, 7])


def test_nacp_sigma_table():
    s = nacp_sigma(np.array([11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0, np.nan]), default=33.0)
    epu = np.array([3, 10, 30, 0.05 * 1852, 0.1 * 1852, 0.3 * 1852, 0.5 * 1852, 1852,
                    2 * 1852, 4 * 1852, 10 * 1852])
    np.testing.assert_allclose(s[:11], epu / EPU_TO_SIGMA)
    assert np.isnan(s[11]) and s[12] == 33.0
    assert EPU_TO_SIGMA == pytest.approx(2.4477, abs=1e-4)
    with pytest.raises(ValueError, match="NACp"):
        nacp_sigma(np.array([12.0]))
    with pytest.raises(ValueError, match="NACp"):
        nacp_sigma(np.array([7.5]))


def test_enu_axes_match_pymap3d_rotation():
    lat, lon = np.array([47.5, -33.0, 0.0]), np.array([8.9, 151.2, -179.0])
    R = enu_axes(ORIGIN[0], ORIGIN[1]) @ np.swapaxes(enu_axes(lat, lon), -1, -2)
    for k in range(3):
        np.testing.assert_allclose(R[k], enu_rotation(lat[k], lon[k], ORIGIN[0], ORIGIN[1]),
                                   atol=1e-12)


def test_points_match_independent_pymap3d_conversion():
    pts = adsb_points(_plots(), _sensors())
    np.testing.assert_array_equal(pts.index, [1, 2, 4])
    for j, (la, lo, h) in enumerate([(47.5, 8.9, 1e4), (46.2, 7.1, 3e3), (47.1, 8.0, 500.0)]):
        e, n, u = pymap3d.geodetic2enu(la, lo, h, *ORIGIN)
        np.testing.assert_allclose(pts.q[j], [e, n, u], atol=1e-6)
    np.testing.assert_array_equal(pts.usable, [True, True, False])
    assert pts.sigma_h[0] == pytest.approx(0.05 * 1852 / EPU_TO_SIGMA)
    assert pts.sigma_h[1] == 40.0  # no NACp: the sensor's sigma.horizontal
    np.testing.assert_array_equal(pts.sigma_v, [15.0, 15.0, 15.0])
    np.testing.assert_array_equal(pts.address, [0x4B1234, 0x4B1235, 7])
    assert np.all(np.isnan(pts.C[2]))


def test_covariance_by_finite_differences():
    """C = J diag(sh^2, sh^2, sv^2) J^T with J = d q / d (local east, north, up)."""
    pts = adsb_points(_plots(), _sensors())
    la, lo, h = 47.5, 8.9, 1e4
    step = 1.0
    J = np.empty((3, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = step
        p_lat, p_lon, p_h = pymap3d.enu2geodetic(*d, la, lo, h)
        m_lat, m_lon, m_h = pymap3d.enu2geodetic(*(-d), la, lo, h)
        J[:, k] = (geodetic_to_common(p_lat, p_lon, p_h, ORIGIN)
                   - geodetic_to_common(m_lat, m_lon, m_h, ORIGIN)) / (2 * step)
    sh, sv = pts.sigma_h[0], pts.sigma_v[0]
    expect = J @ np.diag([sh**2, sh**2, sv**2]) @ J.T
    np.testing.assert_allclose(pts.C[0], expect, rtol=1e-6, atol=1e-6 * sh**2)
    np.testing.assert_allclose(pts.C[0], pts.C[0].T, atol=0)
    # ~100 km away the tilt mixes the small vertical variance into the horizontal
    assert abs(pts.C[0][2, 0]) > 1.0


def test_no_origin_or_missing_position_is_an_error():
    s = _sensors()
    with pytest.raises(ValueError, match="geodetic"):
        adsb_points(_plots(), SensorSet(tuple(s), origin=None))
    p = _plots()
    bad = PlotArrays.from_arrays(p.time, p.sensor, p.z, lat=np.full(5, np.nan),
                                 lon=p.lon, alt=p.alt)
    with pytest.raises(ValueError, match="no lat"):
        adsb_points(bad, s)


def test_radar_subset_and_polar_geometry_rejects_adsb():
    s, p = _sensors(), _plots()
    with pytest.raises(ValueError, match="ADS-B source"):
        plot_geometry(p, s)
    sub = radar_subset(p, s)
    assert sub.sensors.ids == ("R1", "R2") and sub.n_adsb == 3
    assert sub.reference_moved == "R1" and sub.sensors.reference.id == "R1"
    np.testing.assert_array_equal(sub.plots.sensor, [0, 1])
    np.testing.assert_array_equal(sub.plots.time, [0.0, 3.0])
    assert "3 ADS-B plots of 'ADSB' ignored" in sub.note()
    geo = plot_geometry(sub.plots, sub.sensors)
    assert np.all(np.isfinite(geo.q))
    s2 = _sensors(adsb_reference=False)
    sub2 = radar_subset(p, s2)
    assert sub2.reference_moved is None and sub2.sensors.reference.id == "R1"
    only = radar_subset(sub.plots, sub.sensors)
    assert only.note() is None and only.plots is sub.plots


def test_adsb_at_interpolates_one_aircraft():
    s = _sensors()
    n = 5
    lat = 47.0 + 0.001 * np.arange(n)
    p = PlotArrays.from_arrays(np.array([0.0, 1.0, 2.0, 6.0, 7.0]), np.ones(n, int),
                               np.full((n, 3), np.nan), lat=lat, lon=np.full(n, 8.0),
                               alt=np.full(n, 1e4), nacp=np.array([9, 9, 10, 9, 9.0]),
                               address=np.full(n, 0xABC))
    pts = adsb_points(p, s)
    q, C, ok = adsb_at(pts, 0xABC, [-1.0, 0.0, 1.5, 4.0, 6.5, 7.0, 8.0])
    np.testing.assert_array_equal(ok, [False, True, True, False, True, True, False])
    np.testing.assert_allclose(q[1], pts.q[0])
    np.testing.assert_allclose(q[2], 0.5 * (pts.q[1] + pts.q[2]))
    np.testing.assert_allclose(C[2], 0.25 * (pts.C[1] + pts.C[2]))
    np.testing.assert_allclose(C[5], pts.C[4])
    assert np.all(np.isnan(q[~ok]))
    assert not adsb_at(pts, 0x123, [1.0])[2].any()
    q2, _, ok2 = adsb_at(pts, 0xABC, [2.0, 4.0], max_gap=5.0)  # a wider gap is bridged
    assert ok2.all()
