"""Measurement model (``mudeca.tracker.measurement``) against independent truth.

Truth used here: central finite differences of the forward maps (not the
analytic formulae re-typed), inverse-function identities (``J H = I``,
round trips), the planar earth-centre geometry of the 4/3-earth model, and
hand-picked wrap values from CONTRACT.md section 1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from mudeca.tracker.measurement import (
    EFFECTIVE_EARTH_RADIUS,
    altitude_from_elevation,
    cart_to_polar,
    cart_to_polar_jacobian,
    elevation_from_altitude,
    polar_jacobian,
    polar_to_cart,
    wrap_angle,
    wrap_azimuth_deg,
    wrap_deg,
)

TWO_PI = 2.0 * math.pi
MAX_EL = math.radians(85.0)

ranges = st.floats(100.0, 400_000.0)
azimuths = st.floats(0.0, TWO_PI, exclude_max=True)
any_azimuths = st.floats(-10.0 * TWO_PI, 10.0 * TWO_PI)
elevations = st.floats(-MAX_EL, MAX_EL)


def _wrap(d):
    """Independent wrap of an angle difference to [-pi, pi) for FD quotients."""
    return (np.asarray(d) + math.pi) % TWO_PI - math.pi


def _fd_polar_to_cart(z):
    """Central differences of polar_to_cart; steps scaled per component."""
    steps = np.array([1e-3 * max(z[0], 1.0), 1e-6, 1e-6])
    J = np.empty((3, 3))
    for j in range(3):
        dz = np.zeros(3)
        dz[j] = steps[j]
        J[:, j] = (polar_to_cart(z + dz) - polar_to_cart(z - dz)) / (2 * steps[j])
    return J


def _fd_cart_to_polar(u):
    h = 1e-6 * np.linalg.norm(u)
    H = np.empty((3, 3))
    for j in range(3):
        du = np.zeros(3)
        du[j] = h
        zp, zm = cart_to_polar(u + du), cart_to_polar(u - du)
        d = zp - zm
        d[1] = _wrap(d[1])  # azimuth may wrap through 0 / 2 pi
        H[:, j] = d / (2 * h)
    return H


# --------------------------------------------------------------------------- Jacobians


@given(ranges, any_azimuths, elevations)
def test_polar_jacobian_matches_finite_differences(r, a, e):
    z = np.array([r, a, e])
    J = polar_jacobian(z)
    J_fd = _fd_polar_to_cart(z)
    # Columns have very different scales (m/m vs m/rad): compare column-wise.
    scale = np.array([1.0, r, r])
    np.testing.assert_allclose(J / scale, J_fd / scale, rtol=0, atol=1e-7)


@given(ranges, any_azimuths, elevations)
def test_cart_to_polar_jacobian_matches_finite_differences(r, a, e):
    u = polar_to_cart([r, a, e])
    H = cart_to_polar_jacobian(u)
    H_fd = _fd_cart_to_polar(u)
    # Rows: d range (dimensionless), d az / d el (1/m) -> normalise by 1/r.
    scale = np.array([1.0, 1.0 / r, 1.0 / r])[:, None]
    np.testing.assert_allclose(H / scale, H_fd / scale, rtol=0, atol=1e-6)


@given(ranges, any_azimuths, elevations)
def test_jacobians_are_mutual_inverses(r, a, e):
    z = np.array([r, a, e])
    u = polar_to_cart(z)
    J = polar_jacobian(z)
    H = cart_to_polar_jacobian(u)
    np.testing.assert_allclose(J @ H, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(H @ J, np.eye(3), atol=1e-9)


def test_jacobians_vectorise_over_leading_axes():
    rng = np.random.default_rng(1)
    z = np.stack(
        (
            rng.uniform(100, 4e5, (4, 5)),
            rng.uniform(0, TWO_PI, (4, 5)),
            rng.uniform(-MAX_EL, MAX_EL, (4, 5)),
        ),
        axis=-1,
    )
    u = polar_to_cart(z)
    J = polar_jacobian(z)
    H = cart_to_polar_jacobian(u)
    assert u.shape == (4, 5, 3)
    assert J.shape == H.shape == (4, 5, 3, 3)
    for i in range(4):
        for k in range(5):
            np.testing.assert_allclose(J[i, k], polar_jacobian(z[i, k]), rtol=1e-14)
            np.testing.assert_allclose(H[i, k], cart_to_polar_jacobian(u[i, k]), rtol=1e-14)
            np.testing.assert_allclose(u[i, k], polar_to_cart(z[i, k]), rtol=1e-14)


# --------------------------------------------------------------------------- forward map


def test_polar_to_cart_cardinal_directions():
    """Contract: azimuth clockwise from north, elevation up from horizontal."""
    cases = {
        (0.0, 0.0): (0.0, 1.0, 0.0),  # north
        (90.0, 0.0): (1.0, 0.0, 0.0),  # east
        (180.0, 0.0): (0.0, -1.0, 0.0),  # south
        (270.0, 0.0): (-1.0, 0.0, 0.0),  # west
        (123.0, 90.0): (0.0, 0.0, 1.0),  # zenith
        (45.0, 30.0): (
            math.cos(math.radians(30)) * math.sqrt(0.5),
            math.cos(math.radians(30)) * math.sqrt(0.5),
            0.5,
        ),
    }
    for (a_deg, e_deg), expected in cases.items():
        u = polar_to_cart([1000.0, math.radians(a_deg), math.radians(e_deg)])
        np.testing.assert_allclose(u, 1000.0 * np.array(expected), atol=1e-9)
        if e_deg < 90:
            z = cart_to_polar(u)
            assert z[1] == pytest.approx(math.radians(a_deg), abs=1e-12)
            assert z[2] == pytest.approx(math.radians(e_deg), abs=1e-12)


# --------------------------------------------------------------------------- round trips


@given(ranges, any_azimuths, elevations)
def test_polar_cart_polar_round_trip(r, a, e):
    z = cart_to_polar(polar_to_cart([r, a, e]))
    assert z[0] == pytest.approx(r, rel=1e-12)
    assert _az_ok(z[1])
    assert abs(_wrap(z[1] - a)) < 1e-9
    assert z[2] == pytest.approx(e, abs=1e-12)


coords = st.floats(-400_000.0, 400_000.0)


@given(coords, coords, coords)
def test_cart_polar_cart_round_trip(x, y, z):
    u = np.array([x, y, z])
    assume(np.linalg.norm(u) >= 100.0)
    p = cart_to_polar(u)
    assert _az_ok(p[1])
    assert -math.pi / 2 <= p[2] <= math.pi / 2
    assert p[0] == pytest.approx(np.linalg.norm(u), rel=1e-12)
    np.testing.assert_allclose(polar_to_cart(p), u, rtol=0, atol=1e-9 * np.linalg.norm(u))


def _az_ok(a):
    return 0.0 <= a < TWO_PI


@pytest.mark.parametrize("ux", [-1e-17, -4.4e-16, -1e-300])
def test_cart_to_polar_azimuth_half_open_a_hair_west_of_north(ux):
    """Contract: azimuth in [0, 2 pi); u = (ux, 1, 0) with tiny negative ux must give ~0."""
    a = cart_to_polar([ux, 1.0, 0.0])[1]
    assert 0.0 <= a < TWO_PI


# --------------------------------------------------------------------------- wrapping


@given(st.floats(-1e6, 1e6))
def test_wrap_angle_range_and_congruence(x):
    w = float(wrap_angle(x))
    assert -math.pi < w <= math.pi
    # Same angle modulo 2 pi (compare on the unit circle).
    assert math.cos(w) == pytest.approx(math.cos(x), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(x), abs=1e-9)


def test_wrap_angle_boundaries():
    assert float(wrap_angle(math.pi)) == math.pi
    assert float(wrap_angle(-math.pi)) == math.pi
    assert float(wrap_angle(3 * math.pi)) == pytest.approx(math.pi)
    assert float(wrap_angle(0.0)) == 0.0
    assert float(wrap_angle(TWO_PI)) == pytest.approx(0.0, abs=1e-15)
    assert float(wrap_angle(-0.5)) == -0.5
    np.testing.assert_allclose(
        wrap_angle([math.pi + 0.1, -math.pi - 0.1]), [-math.pi + 0.1, math.pi - 0.1]
    )
    # Values a hair below -pi must land near +pi, not outside the interval.
    w = float(wrap_angle(-math.pi - 1e-15))
    assert -math.pi < w <= math.pi


def test_wrap_deg_values():
    cases = {
        -180.0: 180.0,
        540.0: 180.0,
        190.0: -170.0,
        180.0: 180.0,
        0.0: 0.0,
        -190.0: 170.0,
        359.0: -1.0,
        -1e-20: -1e-20,
        720.0: 0.0,
    }
    for x, expected in cases.items():
        assert float(wrap_deg(x)) == pytest.approx(expected, abs=1e-12), x
    np.testing.assert_allclose(wrap_deg(np.array([-180.0, 540.0, 190.0])), [180, 180, -170])


@given(st.floats(-1e5, 1e5))
def test_wrap_deg_range(x):
    w = float(wrap_deg(x))
    assert -180.0 < w <= 180.0
    assert math.cos(math.radians(w)) == pytest.approx(math.cos(math.radians(x)), abs=1e-9)


def test_wrap_azimuth_deg_values():
    cases = {-10.0: 350.0, 360.0: 0.0, 725.0: 5.0, 0.0: 0.0, 359.5: 359.5, -360.0: 0.0}
    for x, expected in cases.items():
        assert float(wrap_azimuth_deg(x)) == pytest.approx(expected, abs=1e-12), x
    # A hair below zero must not come back as 360.
    assert 0.0 <= float(wrap_azimuth_deg(-1e-20)) < 360.0


@given(st.floats(-1e5, 1e5))
def test_wrap_azimuth_deg_range(x):
    w = float(wrap_azimuth_deg(x))
    assert 0.0 <= w < 360.0
    assert math.sin(math.radians(w)) == pytest.approx(math.sin(math.radians(x)), abs=1e-9)


# --------------------------------------------------------------------------- 4/3 earth


def _geometric_altitude(r, e, h_s, R=EFFECTIVE_EARTH_RADIUS):
    """Target altitude by placing sensor and target in the earth-centred plane."""
    sensor = np.array([0.0, R + h_s])
    target = sensor + r * np.array([math.cos(e), math.sin(e)])
    return float(np.hypot(*target)) - R


sensor_alts = st.floats(0.0, 3000.0)
el_2d = st.floats(math.radians(-10.0), MAX_EL)


@given(st.floats(1000.0, 400_000.0), el_2d, sensor_alts)
def test_elevation_from_altitude_inverts_geometry(r, e, h_s):
    h_t = _geometric_altitude(r, e, h_s)
    e_hat, _ = elevation_from_altitude(r, h_t, h_s)
    assert float(e_hat) == pytest.approx(e, abs=1e-9)
    assert float(altitude_from_elevation(r, e, h_s)) == pytest.approx(h_t, abs=1e-6)


@given(st.floats(1000.0, 400_000.0), el_2d, sensor_alts)
def test_elevation_from_altitude_derivative_matches_fd(r, e, h_s):
    h_t = _geometric_altitude(r, e, h_s)
    _, de_dr = elevation_from_altitude(r, h_t, h_s)
    dr = 1e-6 * r
    ep, _ = elevation_from_altitude(r + dr, h_t, h_s)
    em, _ = elevation_from_altitude(r - dr, h_t, h_s)
    fd = (float(ep) - float(em)) / (2 * dr)
    assert float(de_dr) == pytest.approx(fd, rel=1e-5, abs=1e-12 / r)


def test_elevation_from_altitude_flat_earth_limit_and_clipping():
    # Huge earth radius: sin e -> (h_t - h_s) / r.
    e, _ = elevation_from_altitude(10_000.0, 3000.0, 1000.0, earth_radius=1e13)
    assert float(e) == pytest.approx(math.asin(0.2), abs=1e-6)
    # Altitude inconsistent with range (target higher than the range reaches): clipped, de/dr 0.
    e, d = elevation_from_altitude(1000.0, 50_000.0, 0.0)
    assert float(e) == pytest.approx(math.pi / 2)
    assert float(d) == 0.0
    # Vectorised / broadcasting.
    e, d = elevation_from_altitude(np.array([1e4, 2e4, 3e4]), 5000.0, 10.0)
    assert e.shape == d.shape == (3,)
    assert np.all(np.diff(e) < 0)  # same altitude further away -> lower elevation
    assert np.all(d < 0)


def test_azimuth_wraps_never_reach_a_full_turn():
    from mudeca.tracker.measurement import (
        wrap_angle_inplace,
        wrap_azimuth,
        wrap_azimuth_inplace,
    )

    tiny = -1e-17  # x mod 2 pi rounds to exactly 2 pi for this
    assert np.mod(tiny, 2 * np.pi) == 2 * np.pi
    a = np.array([tiny, -np.pi, 0.0, 2 * np.pi, 3 * np.pi, -2 * np.pi, 1.0])
    w = wrap_azimuth(a)
    assert np.all((w >= 0.0) & (w < 2 * np.pi))
    np.testing.assert_allclose(w, [0.0, np.pi, 0.0, 0.0, np.pi, 0.0, 1.0], atol=1e-15)
    b = a.copy()
    wrap_azimuth_inplace(b)  # one shift: exact, the same values
    np.testing.assert_array_equal(b, w)
    assert wrap_azimuth(7 * np.pi) == pytest.approx(np.pi)  # any range out of place
    d = np.array([np.pi, -np.pi, 1.5 * np.pi, -1.5 * np.pi, 0.3, 7.0, -9.5])
    e = d.copy()
    wrap_angle_inplace(e)
    np.testing.assert_allclose(e, wrap_angle(d), atol=1e-15)
    assert np.all((e > -np.pi) & (e <= np.pi))


def test_the_light_quantiles_are_scipy_stats_own_to_the_bit():
    """tracker/quantiles.py gives the numbers scipy.stats gives (it evaluates the same
    scipy.special expressions, without importing scipy.stats on every command)."""
    from scipy import stats

    from mudeca.tracker.quantiles import chi2_cdf, chi2_isf, chi2_ppf, chi2_ppf_array, norm_isf

    for p in (0.001, 0.025, 0.5, 0.95, 0.99, 0.999, 0.9999):
        for k in (1, 2, 3, 6, 9, 30, 300):
            assert chi2_ppf(p, k) == stats.chi2.ppf(p, k)
            assert chi2_isf(p, k) == stats.chi2.isf(p, k)
            assert chi2_cdf(3.0 * k * p, k) == stats.chi2.cdf(3.0 * k * p, k)
        assert norm_isf(p) == stats.norm.isf(p)
        dof = np.array([2, 3, 6, 9])
        np.testing.assert_array_equal(chi2_ppf_array(p, dof), stats.chi2.ppf(p, dof))
