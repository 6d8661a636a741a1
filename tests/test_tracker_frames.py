"""Frames, orientation and geodesy (``tracker.frames``, ``tracker.sensors``) against truth.

Truth used here: rotation matrices built by hand from the CONTRACT.md section 1
text, the contract's geometric statements (yaw 90 deg sees east at azimuth 0,
pitch raises north, roll lowers east), published WGS-84 reference points
(equator / pole ECEF, the MATLAB ``geodetic2enu`` Zermatt-Matterhorn example),
textbook ECEF east/north/up axes, and ``pymap3d.geodetic2enu`` at a sensor's
own site.
"""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mudeca.tracker.frames import (
    common_to_geodetic,
    enu_rotation,
    geodetic_to_common,
    orientation_matrix,
    rot_x,
    rot_y,
    rot_z,
)
from mudeca.tracker.measurement import cart_to_polar
from mudeca.tracker.sensors import make_sensor

WGS84_A = 6378137.0
WGS84_B = 6356752.314245
SIG = {"range": 10.0, "azimuth": 0.1, "elevation": 0.1}

angles_deg = st.floats(-360.0, 360.0)


def _hand_rz(y):
    c, s = math.cos(y), math.sin(y)
    return np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]], dtype=float)


def _hand_rx(p):
    c, s = math.cos(p), math.sin(p)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)


def _hand_ry(w):
    c, s = math.cos(w), math.sin(w)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=float)


def _polar_deg(sensor, q):
    r, a, e = cart_to_polar(sensor.to_sensor(q))
    return r, math.degrees(a), math.degrees(e)


def _az_diff(a, b):
    return (a - b + 180.0) % 360.0 - 180.0


# --------------------------------------------------------------------------- rotations


@given(angles_deg, angles_deg, angles_deg)
def test_orientation_matrix_is_rz_rx_ry_built_by_hand(y, p, w):
    yr, pr, wr = map(math.radians, (y, p, w))
    expected = _hand_rz(yr) @ _hand_rx(pr) @ _hand_ry(wr)
    R = orientation_matrix(y, p, w)
    np.testing.assert_allclose(R, expected, atol=1e-14)
    np.testing.assert_allclose(rot_z(yr), _hand_rz(yr), atol=1e-15)
    np.testing.assert_allclose(rot_x(pr), _hand_rx(pr), atol=1e-15)
    np.testing.assert_allclose(rot_y(wr), _hand_ry(wr), atol=1e-15)
    # Orthonormal, proper.
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)


def test_orientation_order_is_not_commutative():
    """Guard against a silently swapped product order."""
    R = orientation_matrix(30.0, 20.0, 10.0)
    for wrong in (
        _hand_ry(math.radians(10)) @ _hand_rx(math.radians(20)) @ _hand_rz(math.radians(30)),
        _hand_rx(math.radians(20)) @ _hand_rz(math.radians(30)) @ _hand_ry(math.radians(10)),
    ):
        assert not np.allclose(R, wrong, atol=1e-3)


def test_axis_semantics_from_contract_text():
    north, east = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    # Yaw turns the sensor's north axis clockwise, towards east.
    np.testing.assert_allclose(orientation_matrix(90.0) @ north, east, atol=1e-15)
    n30 = orientation_matrix(30.0) @ north
    assert n30[0] > 0 and n30[1] > 0 and n30[2] == 0.0
    # Pitch raises the sensor's north axis.
    assert (orientation_matrix(0.0, 10.0) @ north)[2] == pytest.approx(math.sin(math.radians(10)))
    # Roll lowers the sensor's east axis.
    e_rolled = orientation_matrix(0.0, 0.0, 10.0) @ east
    np.testing.assert_allclose(
        e_rolled, [math.cos(math.radians(10)), 0.0, -math.sin(math.radians(10))], atol=1e-15
    )


def _sensor(orientation, position=(100.0, -200.0, 30.0)):
    return make_sensor("S", sigma=SIG, position=position, orientation=orientation)


def test_contract_check_yaw_90_sees_east_at_azimuth_0():
    s = _sensor((90.0, 0.0, 0.0))
    q = s.position + np.array([5000.0, 0.0, 0.0])
    r, a, e = _polar_deg(s, q)
    assert r == pytest.approx(5000.0)
    assert _az_diff(a, 0.0) == pytest.approx(0.0, abs=1e-9)
    assert e == pytest.approx(0.0, abs=1e-9)
    # And a target due north is then at azimuth 270 (to the sensor's left).
    _, a_n, _ = _polar_deg(s, s.position + np.array([0.0, 5000.0, 0.0]))
    assert a_n == pytest.approx(270.0)


def test_yaw_minus_90_sees_west_at_azimuth_0_in_half_open_range():
    """Same check mirrored (once hit np.mod(-tiny, 2 pi) == 2 pi in cart_to_polar)."""
    s = _sensor((-90.0, 0.0, 0.0))
    _, a, _ = _polar_deg(s, s.position + np.array([-5000.0, 0.0, 0.0]))
    assert 0.0 <= a < 360.0


def test_pitch_up_sees_horizon_north_below():
    s = _sensor((0.0, 10.0, 0.0))
    r, a, e = _polar_deg(s, s.position + np.array([0.0, 8000.0, 0.0]))
    assert e == pytest.approx(-10.0, abs=1e-9)
    assert _az_diff(a, 0.0) == pytest.approx(0.0, abs=1e-9)
    # A target 10 deg above the horizon due north is on the sensor's boresight.
    d = np.array([0.0, math.cos(math.radians(10)), math.sin(math.radians(10))])
    _, _, e2 = _polar_deg(s, s.position + 8000.0 * d)
    assert e2 == pytest.approx(0.0, abs=1e-9)


def test_roll_lowers_east_axis_so_horizon_east_is_above():
    # R = Ry(w): sensor east axis in common = (cos w, 0, -sin w), i.e. lowered; a target
    # due east on the horizon is therefore above that axis: u = Ry^T (1,0,0) = (cos w, 0, sin w).
    s = _sensor((0.0, 0.0, 10.0))
    _, a, e = _polar_deg(s, s.position + np.array([8000.0, 0.0, 0.0]))
    assert e == pytest.approx(+10.0, abs=1e-9)
    assert a == pytest.approx(90.0, abs=1e-9)
    # Due west on the horizon is then below the (raised) west side.
    _, a_w, e_w = _polar_deg(s, s.position + np.array([-8000.0, 0.0, 0.0]))
    assert e_w == pytest.approx(-10.0, abs=1e-9)
    assert a_w == pytest.approx(270.0, abs=1e-9)


def test_composed_yaw_pitch_and_yaw_roll():
    """Pitch/roll act about the yawed axes (the Rz Rx Ry order)."""
    # Yaw 90 + pitch 10: boresight points east, 10 deg up.
    s = _sensor((90.0, 10.0, 0.0))
    d = np.array([math.cos(math.radians(10)), 0.0, math.sin(math.radians(10))])
    _, a, e = _polar_deg(s, s.position + 7000.0 * d)
    assert _az_diff(a, 0.0) == pytest.approx(0.0, abs=1e-9)
    assert e == pytest.approx(0.0, abs=1e-9)
    # Yaw 90 + roll 10: the sensor's east axis points south and is lowered, so a horizon
    # target due south is at sensor azimuth 90, elevation +10.
    s = _sensor((90.0, 0.0, 10.0))
    _, a, e = _polar_deg(s, s.position + np.array([0.0, -7000.0, 0.0]))
    assert a == pytest.approx(90.0, abs=1e-9)
    assert e == pytest.approx(10.0, abs=1e-9)


def test_roll_is_about_the_pitched_boresight():
    """Ry is innermost: roll spins about the sensor's own (yawed, pitched) north axis."""
    y, p = 35.0, 10.0
    boresight = np.array(
        [
            math.sin(math.radians(y)) * math.cos(math.radians(p)),
            math.cos(math.radians(y)) * math.cos(math.radians(p)),
            math.sin(math.radians(p)),
        ]
    )
    for roll in (0.0, 20.0, -45.0):
        s = _sensor((y, p, roll))
        _, a, e = _polar_deg(s, s.position + 9000.0 * boresight)
        assert _az_diff(a, 0.0) == pytest.approx(0.0, abs=1e-9)
        assert e == pytest.approx(0.0, abs=1e-9)
    # With pitch and roll both set, the east axis turns by the roll angle away from the
    # pitched-only east axis (1, 0, 0), about the pitched boresight, downwards.
    s = _sensor((0.0, p, 20.0))
    east_axis = s.rotation[:, 0]
    assert math.degrees(math.acos(east_axis[0])) == pytest.approx(20.0)
    assert east_axis[2] < 0.0
    assert east_axis @ s.rotation[:, 1] == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_allclose(
        s.rotation[:, 1], [0, math.cos(math.radians(p)), math.sin(math.radians(p))], atol=1e-15
    )


@given(angles_deg, st.floats(-80, 80), st.floats(-80, 80))
def test_sensor_to_common_and_back(y, p, w):
    s = _sensor((y, p, w))
    rng = np.random.default_rng(0)
    u = rng.normal(size=(7, 3)) * 1e4
    q = s.to_common(u)
    np.testing.assert_allclose(q, u @ s.rotation.T + s.position, atol=1e-9)
    np.testing.assert_allclose(s.to_sensor(q), u, atol=1e-8)
    # Distances are preserved.
    np.testing.assert_allclose(
        np.linalg.norm(q - s.position, axis=1), np.linalg.norm(u, axis=1), rtol=1e-12
    )


# --------------------------------------------------------------------------- geodesy


def test_wgs84_reference_points_via_pymap3d():
    np.testing.assert_allclose(pymap3d.geodetic2ecef(0.0, 0.0, 0.0), [WGS84_A, 0, 0], atol=1e-6)
    np.testing.assert_allclose(pymap3d.geodetic2ecef(90.0, 0.0, 0.0), [0, 0, WGS84_B], atol=1e-6)


def test_wgs84_reference_points_via_common_frame():
    """At origin (0, 0, 0) the ENU axes are ECEF (y, z, x) minus (0, 0, a)."""
    o = (0.0, 0.0, 0.0)
    np.testing.assert_allclose(geodetic_to_common(0.0, 0.0, 0.0, o), [0, 0, 0], atol=1e-6)
    # (0, 90, 0) is ECEF (0, a, 0): east a, north 0, up -a.
    np.testing.assert_allclose(
        geodetic_to_common(0.0, 90.0, 0.0, o), [WGS84_A, 0, -WGS84_A], atol=1e-5
    )
    # North pole is ECEF (0, 0, b): east 0, north b, up -a.
    np.testing.assert_allclose(
        geodetic_to_common(90.0, 0.0, 0.0, o), [0, WGS84_B, -WGS84_A], atol=1e-5
    )
    # 1000 m up at the origin is straight up.
    np.testing.assert_allclose(geodetic_to_common(0.0, 0.0, 1000.0, o), [0, 0, 1000], atol=1e-6)


def test_matlab_geodetic2enu_matterhorn_example():
    """MATLAB ``geodetic2enu`` docs: Zermatt origin, Matterhorn target (WGS-84)."""
    q = geodetic_to_common(45.976, 7.658, 4531.0, (46.017, 7.750, 1673.0))
    np.testing.assert_allclose(q, [-7134.8, -4556.3, 2852.4], atol=0.1)
    assert q.shape == (3,)


def test_geodetic_to_common_vectorised():
    lat = np.array([32.0, 32.1, 32.2])
    lon = np.array([118.7, 118.8, 118.9])
    alt = np.array([0.0, 100.0, 9000.0])
    o = (32.05, 118.78, 12.0)
    q = geodetic_to_common(lat, lon, alt, o)
    assert q.shape == (3, 3)
    for k in range(3):
        np.testing.assert_allclose(q[k], geodetic_to_common(lat[k], lon[k], alt[k], o))
    lat2, lon2, alt2 = common_to_geodetic(q, o)
    assert lat2.shape == lon2.shape == alt2.shape == (3,)


@given(
    st.floats(-70.0, 70.0),
    st.floats(-180.0, 180.0),
    st.floats(-100.0, 3000.0),
    st.floats(-2.0, 2.0),
    st.floats(-2.0, 2.0),
    st.floats(-500.0, 20_000.0),
)
def test_geodetic_common_round_trip(lat0, lon0, h0, dlat, dlon, h):
    o = (lat0, lon0, h0)
    lat, lon = lat0 + dlat, lon0 + dlon
    q = geodetic_to_common(lat, lon, h, o)
    lat2, lon2, h2 = common_to_geodetic(q, o)
    assert float(lat2) == pytest.approx(lat, abs=1e-9)
    assert _az_diff(float(lon2), lon) == pytest.approx(0.0, abs=1e-9)
    assert float(h2) == pytest.approx(h, abs=1e-4)


def _ecef_enu_axes(lat_deg, lon_deg):
    """Textbook ECEF components of the local east, north, up unit vectors (columns)."""
    la, lo = math.radians(lat_deg), math.radians(lon_deg)
    e = [-math.sin(lo), math.cos(lo), 0.0]
    n = [-math.sin(la) * math.cos(lo), -math.sin(la) * math.sin(lo), math.cos(la)]
    u = [math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la)]
    return np.array([e, n, u]).T


def test_enu_rotation_identity_at_origin():
    np.testing.assert_allclose(enu_rotation(32.05, 118.78, 32.05, 118.78), np.eye(3), atol=1e-14)


@given(st.floats(-80, 80), st.floats(-180, 180), st.floats(-3, 3), st.floats(-3, 3))
def test_enu_rotation_matches_textbook_axes(lat0, lon0, dlat, dlon):
    lat, lon = lat0 + dlat, lon0 + dlon
    R = enu_rotation(lat, lon, lat0, lon0)
    expected = _ecef_enu_axes(lat0, lon0).T @ _ecef_enu_axes(lat, lon)
    np.testing.assert_allclose(R, expected, atol=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


def test_enu_rotation_tilt_one_degree_per_111_km_along_meridian():
    lat0, lon0 = 45.0, 10.0
    lat1 = 46.0
    q = geodetic_to_common(lat1, lon0, 0.0, (lat0, lon0, 0.0))
    assert 110_000 < math.hypot(q[0], q[1]) < 112_000  # ~111 km apart
    R = enu_rotation(lat1, lon0, lat0, lon0)
    up_site_in_common = R[:, 2]
    tilt = math.degrees(math.acos(np.clip(up_site_in_common @ [0, 0, 1], -1, 1)))
    assert 0.9 <= tilt <= 1.0 + 1e-9
    # Geodetic normals along a meridian differ by exactly the latitude difference.
    assert tilt == pytest.approx(1.0, abs=1e-7)
    # The site's up leans north (towards the site) in the common frame; east axes agree.
    assert up_site_in_common[1] > 0
    np.testing.assert_allclose(R[:, 0], [1, 0, 0], atol=1e-12)


@given(
    st.floats(-60, 60),
    st.floats(-179, 179),
    st.floats(-1.5, 1.5),
    st.floats(-1.5, 1.5),
    st.floats(0.0, 2000.0),
    st.floats(-0.8, 0.8),
    st.floats(-0.8, 0.8),
    st.floats(0.0, 12_000.0),
)
def test_geodetic_sensor_sees_local_enu_at_its_site(lat0, lon0, dla, dlo, hs, tla, tlo, ht):
    """Geodetic target -> common -> to_sensor equals pymap3d ENU at the sensor's site."""
    origin = (lat0, lon0, 10.0)
    site = (lat0 + dla, lon0 + dlo, hs)
    s = make_sensor("S", sigma=SIG, site={"lat": site[0], "lon": site[1], "alt": hs}, origin=origin)
    target = (site[0] + tla, site[1] + tlo, ht)
    u = s.to_sensor(geodetic_to_common(*target, origin))
    truth = np.array(pymap3d.geodetic2enu(*target, *site))
    np.testing.assert_allclose(u, truth, rtol=0, atol=1e-3)
    np.testing.assert_allclose(s.position, geodetic_to_common(*site, origin), atol=1e-9)
    assert s.altitude == hs
    assert s.site == site


def test_geodetic_sensor_with_orientation():
    origin = (32.05, 118.78, 12.0)
    site = {"lat": 32.9, "lon": 119.5, "alt": 40.0}
    s = make_sensor("S", sigma=SIG, site=site, origin=origin, orientation=(25.0, 3.0, -2.0))
    target = (33.2, 119.1, 8000.0)
    u = s.to_sensor(geodetic_to_common(*target, origin))
    local = np.array(pymap3d.geodetic2enu(*target, site["lat"], site["lon"], site["alt"]))
    np.testing.assert_allclose(u, orientation_matrix(25.0, 3.0, -2.0).T @ local, atol=1e-3)


def test_geodetic_sensor_defaults_origin_to_its_site():
    s = make_sensor("S", sigma=SIG, site=(10.0, 20.0, 30.0))
    np.testing.assert_allclose(s.position, 0.0, atol=1e-9)
    np.testing.assert_allclose(s.rotation, np.eye(3), atol=1e-14)
    assert s.altitude == 30.0


def test_position_sensor_altitude_includes_origin_height():
    s = make_sensor("S", sigma=SIG, position=[1.0, 2.0, 25.0], origin=(32.0, 118.0, 12.0))
    assert s.altitude == pytest.approx(37.0)
    np.testing.assert_allclose(s.rotation, np.eye(3))
    assert make_sensor("S", sigma=SIG, position=[1.0, 2.0, 25.0]).altitude == 25.0
    with pytest.raises(ValueError):
        make_sensor("S", sigma=SIG)
