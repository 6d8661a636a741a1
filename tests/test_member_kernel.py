"""The compiled member sums (mudeca.bias.member_kernel) against the numpy path of
:func:`mudeca.bias.model._member` and the normal equations built on them."""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.bias import member_kernel
from mudeca.bias.model import _member
from mudeca.bias.solve import build_alignment, compensate, normal_equations
from mudeca.tracker import compiled
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import SensorSet, make_sensor

from .synthetic import SIG3, _paths, _plots

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba not available")


def _numpy(monkeypatch, f, *args, **kw):
    with monkeypatch.context() as m:
        m.setattr(compiled, "USE", False)
        return f(*args, **kw)


def _close(a, b, rtol=1e-12):
    if a is None or b is None:
        assert a is None and b is None
        return
    assert a.shape == b.shape
    scale = np.max(np.abs(b)) if b.size else 1.0
    assert np.allclose(a, b, rtol=rtol, atol=rtol * scale)


@pytest.mark.parametrize("estimate", [None, ["range", "azimuth"]])
@pytest.mark.parametrize("layout", ["identity", "sorted", "scattered"])
def test_member_sums_match_numpy(monkeypatch, estimate, layout):
    rng = np.random.default_rng(7)
    ref = make_sensor("A", sigma=SIG3, position=[0, 0, 20], reference=True)
    rad = make_sensor("B", sigma=dict(range=25.0, azimuth=0.15, elevation=0.15),
                      position=[45e3, 8e3, 40], orientation=[20.0, 1.5, -2.0],
                      estimate=estimate)
    sensors = SensorSet((ref, rad))
    n = 60
    z = np.c_[rng.uniform(1e3, 1e5, n), rng.uniform(0.0, 2 * np.pi, n),
              rng.uniform(-0.05, 0.4, n)]
    plots = PlotArrays.from_arrays(np.arange(n, dtype=float), np.ones(n, np.int64), z)
    if layout == "identity":  # one plot per group, coefficient 1
        plot, coef, pos, G = np.arange(n), np.ones(n), np.arange(n), n
    else:
        plot = rng.permutation(n)[:45]
        pos = np.sort(rng.integers(0, 15, plot.size))
        pos[:15] = np.arange(15)  # every group present
        pos.sort()
        if layout == "scattered":
            pos = rng.permutation(pos)
        coef, G = rng.normal(0.4, 0.3, plot.size), 15
    for s in sensors:
        assert member_kernel.supported(s)
        got = _member(plots, z, s, plot, coef, pos, G, sensors)
        want = _numpy(monkeypatch, _member, plots, z, s, plot, coef, pos, G, sensors)
        for a, b in zip(got, want, strict=True):
            _close(a, b)


def test_unsupported_sensors():
    two_d = make_sensor("C", sigma=dict(range=40.0, azimuth=0.08), position=[0, 0, 30],
                        measures=["range", "azimuth"])
    gain = make_sensor("D", sigma=SIG3, position=[0, 0, 30],
                       estimate=["range", "azimuth", "elevation", "range_gain"])
    assert not member_kernel.supported(two_d)
    assert not member_kernel.supported(gain)


def test_normal_equations_match_numpy(monkeypatch):
    a = make_sensor("A", sigma=SIG3, position=[0, 0, 20], reference=True)
    b = make_sensor("B", sigma=dict(range=25.0, azimuth=0.15, elevation=0.15),
                    position=[45e3, 8e3, 40], orientation=[20.0, 1.5, -2.0])
    c = make_sensor("C", sigma=SIG3, position=[-20e3, 30e3, 10], estimate=["range", "azimuth"])
    sensors = SensorSet((a, b, c))
    plots, labels = _plots(sensors, _paths(6), [[0, 0, 0], [120.0, 0.004, -0.002],
                                                [-60.0, 0.002, 0.0]], noise=True,
                           phase=[0.0, 0.3, 0.6])
    X = np.zeros((3, 5))
    X[1, :3] = [100.0, 0.003, -0.001]
    zc = compensate(plots, X, sensors=sensors)
    al = build_alignment(plots, labels, sensors, "joint", 4.0, "segment", 0.0)
    assert len(al)
    kw = dict(outlier_probability=0.999)
    got = normal_equations(plots, zc, al, sensors, "gls", **kw)
    want = _numpy(monkeypatch, normal_equations, plots, zc, al, sensors, "gls", **kw)
    for f in ("H", "g"):
        _close(getattr(got, f), getattr(want, f), 1e-10)
    assert got.n_groups == want.n_groups and got.meta == pytest.approx(want.meta)
    assert got.chi2 == pytest.approx(want.chi2, rel=1e-10)
