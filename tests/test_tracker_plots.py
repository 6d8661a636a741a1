"""Plot geometry, ``PlotArrays`` and ``SensorSet`` (``tracker.plots``, ``tracker.sensors``).

Truth used here: central finite differences of the common-frame point ``q``
with respect to the polar measurement (for 3-D radars, and 2-D radars with
and without an altitude column, CONTRACT.md sections 1-2), the inverse map
``cart_to_polar(to_sensor(q)) == z``, earth-centred plane geometry for the
4/3-earth altitude of 2-D plots, an explicit per-row ``A diag(sigma^2) A^T``,
and the contract's exactly-one-reference rule.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mudeca.tracker.measurement import EFFECTIVE_EARTH_RADIUS, cart_to_polar, polar_to_cart
from mudeca.tracker.plots import ALTITUDE_SIGMA, NO_ALTITUDE_SIGMA, PlotArrays, plot_geometry
from mudeca.tracker.sensors import SensorSet, make_sensor

SIG3 = {"range": 15.0, "azimuth": 0.15, "elevation": 0.2}
SIG2 = {"range": 40.0, "azimuth": 0.3}
MAX_EL = math.radians(85.0)


def _sensor_set(yaw, pitch, roll, pos, yaw2=0.0):
    """R3 (3-D, reference), R2a / R2b (2-D), at distinct sites and orientations."""
    sensors = (
        make_sensor("R3", sigma=SIG3, position=pos, orientation=(yaw, pitch, roll), reference=True),
        make_sensor(
            "R2a",
            sigma=SIG2,
            position=[-pos[1], pos[0], 50.0],
            orientation=(yaw2, 0.0, 0.0),
            measures=["range", "azimuth"],
        ),
        make_sensor(
            "R2b",
            sigma=SIG2,
            position=[pos[0] + 30_000.0, -pos[1], 400.0],
            orientation=(yaw2 + 40.0, pitch / 4, -roll / 4),
            measures=("range", "azimuth"),
        ),
    )
    return SensorSet(sensors, origin=(32.05, 118.78, 12.0))


def _altitude_of(u, sensor_alt, R=EFFECTIVE_EARTH_RADIUS):
    """Target altitude over the 4/3 earth from an unrotated sensor-frame point."""
    rho = math.hypot(u[0], u[1])
    return math.hypot(rho, R + sensor_alt + u[2]) - R


def _fd_A(plots, sensors, z):
    """Central differences of q w.r.t. each polar component, all rows at once."""
    steps = np.stack((1e-6 * z[:, 0], np.full(len(z), 1e-6), np.full(len(z), 1e-6)), axis=1)
    A = np.empty((len(z), 3, 3))
    for j in range(3):
        dz = np.zeros_like(z)
        dz[:, j] = steps[:, j]
        qp = plot_geometry(plots, sensors, z=z + dz).q
        qm = plot_geometry(plots, sensors, z=z - dz).q
        A[:, :, j] = (qp - qm) / (2 * steps[:, j])[:, None]
    return A


geometry = st.tuples(
    st.floats(-180.0, 180.0),  # yaw
    st.floats(-20.0, 20.0),  # pitch
    st.floats(-20.0, 20.0),  # roll
    st.floats(-50_000.0, 50_000.0),  # x
    st.floats(-50_000.0, 50_000.0),  # y
    st.floats(0.0, 2_000.0),  # z
    st.floats(-180.0, 180.0),  # yaw of the 2-D radars
)
polar = st.tuples(
    st.floats(100.0, 400_000.0), st.floats(0.0, 2 * math.pi), st.floats(-MAX_EL, MAX_EL)
)
polar_2d = st.tuples(
    st.floats(1_000.0, 400_000.0),
    st.floats(0.0, 2 * math.pi),
    st.floats(math.radians(-5.0), MAX_EL),
)


@given(geometry, polar, polar_2d, polar)
def test_A_matches_finite_differences_of_q(geo, z3d, z2d_alt, z2d_noalt):
    yaw, pitch, roll, x, y, h, yaw2 = geo
    sensors = _sensor_set(yaw, pitch, roll, [x, y, h], yaw2)
    # Row 1: a 2-D plot with an altitude consistent with elevation z2d_alt[2] at R2a.
    r1, a1, e1 = z2d_alt
    alt1 = _altitude_of([0.0, r1 * math.cos(e1), r1 * math.sin(e1)], sensors[1].altitude)
    z = np.array(
        [
            list(z3d),
            [r1, a1, np.nan],
            [z2d_noalt[0], z2d_noalt[1], np.nan],
        ]
    )
    plots = PlotArrays.from_arrays(
        np.zeros(3), np.array([0, 1, 2]), z, altitude=np.array([np.nan, alt1, np.nan])
    )
    g = plot_geometry(plots, sensors)
    A_fd = _fd_A(plots, sensors, z)
    r = z[:, 0]
    scale = np.stack((np.ones(3), r, r), axis=1)[:, None, :]  # m/m, m/rad, m/rad
    np.testing.assert_allclose(g.A / scale, A_fd / scale, rtol=0, atol=1e-6)
    # 2-D rows: elevation column exactly zero; with altitude the range column is not
    # simply the line-of-sight unit vector (it carries de/dr), without it it is.
    np.testing.assert_array_equal(g.A[1:, :, 2], 0.0)
    los1 = (g.q[1] - sensors[1].position) / r1
    assert not np.allclose(g.A[1, :, 0], los1, atol=1e-6) or abs(e1) < 1e-3
    los2 = (g.q[2] - sensors[2].position) / z2d_noalt[0]
    np.testing.assert_allclose(g.A[2, :, 0], los2, atol=1e-12)
    # The implied elevation was filled in and reproduces the given altitude.
    assert g.z3[1, 2] == pytest.approx(e1, abs=1e-8)
    assert g.z3[2, 2] == 0.0
    assert np.isnan(plots.z[1, 2]) and np.isnan(plots.z[2, 2])  # input untouched


@given(geometry, polar)
def test_q_inverts_to_the_measurement(geo, zp):
    yaw, pitch, roll, x, y, h, yaw2 = geo
    sensors = _sensor_set(yaw, pitch, roll, [x, y, h], yaw2)
    plots = PlotArrays.from_arrays(np.zeros(1), np.array([0]), np.array([zp]))
    g = plot_geometry(plots, sensors)
    back = cart_to_polar(sensors[0].to_sensor(g.q[0]))
    assert back[0] == pytest.approx(zp[0], rel=1e-12)
    assert abs((back[1] - zp[1] + math.pi) % (2 * math.pi) - math.pi) < 1e-9
    assert back[2] == pytest.approx(zp[2], abs=1e-9)
    np.testing.assert_allclose(g.u[0], sensors[0].to_sensor(g.q[0]), atol=1e-6)


def test_2d_plots_placement_without_and_with_altitude():
    s2 = make_sensor(
        "R2",
        sigma=SIG2,
        position=[1000.0, 2000.0, 100.0],
        measures=["range", "azimuth"],
        reference=True,
    )
    sensors = SensorSet((s2,))
    r, a = 150_000.0, math.radians(60.0)
    z = np.array([[r, a, np.nan], [r, a, np.nan]])
    alt = 9_000.0
    plots = PlotArrays.from_arrays(np.zeros(2), np.zeros(2, int), z, np.array([np.nan, alt]))
    g = plot_geometry(plots, sensors)
    # No altitude: slant range taken as ground range, at the sensor's height.
    np.testing.assert_allclose(
        g.q[0], [1000 + r * math.sin(a), 2000 + r * math.cos(a), 100.0], atol=1e-6
    )
    # With altitude: the 4/3-earth altitude of the placed point is the given one.
    u = g.q[1] - s2.position
    assert _altitude_of(u, 100.0) == pytest.approx(alt, abs=1e-6)
    assert np.linalg.norm(u) == pytest.approx(r)
    assert math.degrees(math.atan2(u[0], u[1])) == pytest.approx(60.0)


@given(geometry, polar, polar_2d)
def test_C_equals_A_S_At(geo, z3d, z2d):
    yaw, pitch, roll, x, y, h, yaw2 = geo
    sensors = _sensor_set(yaw, pitch, roll, [x, y, h], yaw2)
    r1, a1, e1 = z2d
    alt1 = _altitude_of([0.0, r1 * math.cos(e1), r1 * math.sin(e1)], sensors[2].altitude)
    z = np.array([list(z3d), [r1, a1, np.nan], [r1, a1, np.nan]])
    plots = PlotArrays.from_arrays(
        np.zeros(3), np.array([0, 2, 1]), z, altitude=np.array([np.nan, alt1, np.nan])
    )
    g = plot_geometry(plots, sensors)
    sig = [
        np.array([15.0, math.radians(0.15), math.radians(0.2)]),
        np.array([40.0, math.radians(0.3), 0.0]),
        np.array([40.0, math.radians(0.3), 0.0]),
    ]
    A_fd = _fd_A(plots, sensors, z)
    # 2-D plots also carry their vertical placement uncertainty, v v^T with v = dq/dh * sigma_h
    # (altitude given) or dq/de * NO_ALTITUDE_SIGMA / r (placed at zero elevation).
    dh = 1e-3
    up = PlotArrays.from_arrays(np.zeros(3), plots.sensor, z,
                                altitude=np.array([np.nan, alt1 + dh, np.nan]))
    dn = PlotArrays.from_arrays(np.zeros(3), plots.sensor, z,
                                altitude=np.array([np.nan, alt1 - dh, np.nan]))
    v1 = (plot_geometry(up, sensors).q[1] - plot_geometry(dn, sensors).q[1]) / (2 * dh)
    de = 1e-7
    s2 = sensors[1]
    v2 = (s2.to_common(polar_to_cart([r1, a1, de])) - s2.to_common(polar_to_cart([r1, a1, -de])))
    v2 = v2 / (2 * de) * NO_ALTITUDE_SIGMA / r1
    vert = [np.zeros(3), v1 * ALTITUDE_SIGMA, v2]
    for k in range(3):
        S = np.diag(sig[k] ** 2)
        V = np.outer(vert[k], vert[k])
        expected = g.A[k] @ S @ g.A[k].T
        tol = 1e-12 * np.abs(expected + V).max()
        np.testing.assert_allclose(g.C[k], g.C[k].T, rtol=1e-12, atol=tol)
        C_fd = A_fd[k] @ S @ A_fd[k].T + V
        np.testing.assert_allclose(g.C[k], C_fd, rtol=0, atol=1e-5 * np.abs(C_fd).max())
        assert np.all(np.linalg.eigvalsh(g.C[k]) > -1e-9 * np.abs(C_fd).max())
    # without the vertical term, 2-D covariances are rank 2 (no elevation noise)
    S1 = np.diag(sig[1] ** 2)
    C1 = g.A[1] @ S1 @ g.A[1].T
    assert np.linalg.matrix_rank(C1, tol=1e-9 * np.abs(C1).max()) == 2
    np.testing.assert_allclose(g.C[0], g.A[0] @ np.diag(sig[0] ** 2) @ g.A[0].T, rtol=1e-12,
                               atol=1e-12 * np.abs(g.C[0]).max())


def test_plot_geometry_uses_override_z():
    sensors = _sensor_set(10.0, 0.0, 0.0, [0.0, 0.0, 0.0])
    z = np.array([[10_000.0, 0.3, 0.1]])
    plots = PlotArrays.from_arrays(np.zeros(1), np.zeros(1, int), z)
    z2 = z + [[500.0, 0.0, 0.0]]
    g1, g2 = plot_geometry(plots, sensors), plot_geometry(plots, sensors, z=z2)
    assert np.linalg.norm(g2.q[0] - g1.q[0]) == pytest.approx(500.0)
    np.testing.assert_array_equal(plots.z, z)


# --------------------------------------------------------------------------- PlotArrays


def _plots(n=6):
    rng = np.random.default_rng(3)
    z = np.column_stack((rng.uniform(1e3, 1e5, n), rng.uniform(0, 6, n), rng.uniform(0, 1, n)))
    return PlotArrays.from_arrays(np.arange(n) * 0.5, np.arange(n) % 2, z)


def test_plot_arrays_from_arrays_defaults():
    p = _plots()
    assert len(p) == 6
    np.testing.assert_array_equal(p.row, np.arange(6) + 2)  # header is line 1
    assert np.all(np.isnan(p.altitude))
    assert p.sensor.dtype == np.int64 and p.row.dtype == np.int64
    assert p.z.shape == (6, 3)


def test_plot_arrays_take_indices_and_mask():
    p = _plots()
    t = p.take(np.array([4, 1]))
    assert len(t) == 2
    np.testing.assert_array_equal(t.time, [2.0, 0.5])
    np.testing.assert_array_equal(t.row, [6, 3])
    np.testing.assert_array_equal(t.sensor, [0, 1])
    np.testing.assert_array_equal(t.z, p.z[[4, 1]])
    mask = p.sensor == 1
    m = p.take(mask)
    assert len(m) == 3
    np.testing.assert_array_equal(m.row, [3, 5, 7])
    np.testing.assert_array_equal(m.z, p.z[mask])
    assert np.all(np.isnan(m.altitude))
    assert len(p.take(np.zeros(6, bool))) == 0


# --------------------------------------------------------------------------- SensorSet


def _s(id_, ref=False, **kw):
    return make_sensor(id_, sigma=SIG3, position=kw.pop("position", [0, 0, 0]), reference=ref, **kw)


def test_sensor_set_exactly_one_reference():
    with pytest.raises(ValueError, match="reference"):
        SensorSet((_s("A"), _s("B")))
    with pytest.raises(ValueError, match="reference"):
        SensorSet((_s("A", True), _s("B", True)))
    with pytest.raises(ValueError):
        SensorSet(())
    assert SensorSet((_s("A"), _s("B", True))).reference.id == "B"


def test_sensor_set_unique_ids():
    with pytest.raises(ValueError, match="unique"):
        SensorSet((_s("A", True), _s("A")))


def test_sensor_set_lookup_and_with_reference():
    ss = SensorSet(
        (_s("A", True), _s("B", position=[1, 2, 3]), _s("C", orientation=(30, 0, 0))),
        origin=(1.0, 2.0, 3.0),
    )
    assert ss.ids == ("A", "B", "C")
    assert len(ss) == 3 and [s.id for s in ss] == ["A", "B", "C"]
    assert ss.index("C") == 2 and ss["B"] is ss[1]
    assert ss.reference_index == 0
    with pytest.raises(KeyError):
        ss.index("Z")
    with pytest.raises(KeyError):
        ss.with_reference("Z")
    s2 = ss.with_reference("C")
    assert s2.reference.id == "C" and s2.reference_index == 2
    assert [s.reference for s in s2] == [False, False, True]
    assert ss.reference.id == "A"  # original untouched
    assert s2.origin == ss.origin
    np.testing.assert_array_equal(s2.positions, ss.positions)
    np.testing.assert_array_equal(s2.rotations, ss.rotations)


def test_sensor_set_stacked_views():
    a = _s("A", True, position=[1.0, 2.0, 3.0])
    b = make_sensor(
        "B",
        sigma=SIG2,
        position=[4.0, 5.0, 6.0],
        orientation=(45.0, 0, 0),
        measures=["range", "azimuth"],
        period=4.0,
    )
    ss = SensorSet((a, b))
    np.testing.assert_array_equal(ss.positions, [[1, 2, 3], [4, 5, 6]])
    assert ss.rotations.shape == (2, 3, 3)
    np.testing.assert_array_equal(ss.rotations[1], b.rotation)
    np.testing.assert_allclose(
        ss.sigmas, [[15.0, math.radians(0.15), math.radians(0.2)], [40.0, math.radians(0.3), 0.0]]
    )
    np.testing.assert_array_equal(ss.is_3d, [True, False])
    assert ss.is_3d.dtype == bool
    np.testing.assert_array_equal(ss.altitudes, [3.0, 6.0])
    assert b.n_components == 2 and b.components == ("range", "azimuth")
    assert a.components == ("range", "azimuth", "elevation")
    np.testing.assert_allclose(b.noise_cov, np.diag([1600.0, math.radians(0.3) ** 2, 0.0]))
    assert b.period == 4.0
