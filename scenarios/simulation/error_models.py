"""Systematic-error (bias) models: the factors ``mu_mi`` of the paper's eq. (1).

The paper decomposes sensor ``i``'s systematic error as a sum of factors,
``mu_i = sum_j mu_mi`` (eq. 1), which then enter the measurement as
``r_i = r + mu_ri + noise`` and likewise for azimuth and elevation (eq. 3).
It names the factors: a residual calibration (pointing) offset, slow drift,
phased-array scan inconsistency, periodic cosine-like errors from the
environment or multipath, and dynamic-response lag.  Each is a
:class:`BiasModel` here, applicable to any one component -- range (m),
azimuth or elevation (radians inside; degrees only in scenario files):

========================  ====================================================
:class:`ConstantBias`     ``value``
:class:`DriftBias`        ``start + rate (t - t_ref)``
:class:`RandomWalkBias`   seeded random walk sampled on a time grid, linearly
                          interpolated (held constant outside the grid)
:class:`PeriodicBias`     ``amplitude cos(2 pi t / period + phase)``
:class:`ScanBias`         ``sum_k a_k cos(k a) + b_k sin(k a)``, ``a`` the
                          true azimuth
:class:`LagBias`          ``k dz/dt`` of the same component (``k`` seconds)
:class:`RangeGainBias`    ``g 1e-6 r`` on range (``g`` ppm; CONTRACT.md section 6)
:class:`ClockBias`        ``-tau dz/dt``: a clock offset ``tau`` (s), the plot
                          stamped ``tau`` after the target was there
========================  ====================================================

:class:`SensorBias` sums a sensor's factors into ``(N, 3)``.  Every model is
a pure function of ``(t, z_true, z_rate)`` and its parameters (including
its seed), so the bias "with time frozen" at ``t`` over any geometry is just
``evaluate(np.full(n, t), z, zdot)``.

:func:`bias_model_from_spec` builds a model from its scenario-file table
(user units) and :data:`MODEL_KEYS` lists the keys each type accepts.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mudeca.scenarios.io.checks import Where, describe
from mudeca.tracker.sensors import COMPONENTS

Array = NDArray[np.float64]

#: Component name -> column of ``z`` (range, azimuth, elevation).
COMPONENT_INDEX: dict[str, int] = {name: k for k, name in enumerate(COMPONENTS)}


def _t_column(t: ArrayLike, n: int) -> Array:
    """``t`` as a float array of shape ``(n,)`` (a scalar is broadcast)."""
    return np.broadcast_to(np.asarray(t, dtype=float), (n,))


class BiasModel(ABC):
    """One factor ``mu_mi`` of the paper's eq. (1), acting on one component.

    Attributes
    ----------
    component : int
        0 range (metres), 1 azimuth, 2 elevation (radians).
    """

    component: int

    @abstractmethod
    def evaluate(self, t: ArrayLike, z_true: ArrayLike, z_rate: ArrayLike) -> Array:
        """Bias of this factor at each plot.

        Parameters
        ----------
        t : array_like, shape (N,) or scalar
            Times, seconds.
        z_true : array_like, shape (N, 3)
            True polar measurement ``(r m, a rad, e rad)`` in the sensor frame.
        z_rate : array_like, shape (N, 3)
            Its time derivative ``(m/s, rad/s, rad/s)``.

        Returns
        -------
        ndarray, shape (N,)
            Bias in metres (range) or radians (angles), *measured minus true*.
        """

    @property
    @abstractmethod
    def time_varying(self) -> bool:
        """Whether the factor changes with time or target geometry."""


@dataclass(frozen=True)
class ConstantBias(BiasModel):
    """Constant offset (residual calibration / pointing error): ``mu = value``."""

    component: int
    value: float

    def evaluate(self, t: ArrayLike, z_true: ArrayLike, z_rate: ArrayLike) -> Array:
        n = np.shape(z_true)[0]
        return np.full(n, float(self.value))

    @property
    def time_varying(self) -> bool:
        return False


@dataclass(frozen=True)
class DriftBias(BiasModel):
    """Linear slow drift: ``mu(t) = start + rate (t - t_ref)``.

    Use :meth:`from_endpoints` to give the values at the start and end of a run.
    """

    component: int
    start: float
    rate: float
    t_ref: float = 0.0

    @classmethod
    def from_endpoints(
        cls, component: int, start: float, end: float, t_start: float, t_end: float
    ) -> DriftBias:
        """Drift from ``start`` at ``t_start`` to ``end`` at ``t_end``."""
        if t_end <= t_start:
            raise ValueError("drift needs t_end > t_start")
        return cls(component, start, (end - start) / (t_end - t_start), t_start)

    def evaluate(self, t: ArrayLike, z_true: ArrayLike, z_rate: ArrayLike) -> Array:
        tt = _t_column(t, np.shape(z_true)[0])
        return self.start + self.rate * (tt - self.t_ref)  # mu = mu0 + rate (t - t_ref)

    @property
    def time_varying(self) -> bool:
        return self.rate != 0.0


@dataclass(frozen=True)
class RandomWalkBias(BiasModel):
    """Seeded random-walk drift, deterministic for a given seed.

    The walk is sampled once on the grid ``t_start, t_start + step, ...,
    >= t_end`` with increments ``N(0, sigma^2 step)`` starting from
    ``initial``, and evaluated by linear interpolation; outside the grid it
    holds its end values.  Hence ``evaluate`` is a pure function of
    ``(t, seed)``.

    Attributes
    ----------
    sigma : float
        Diffusion, units per sqrt(second) (m/sqrt(s) or rad/sqrt(s)).
    step : float
        Grid spacing, seconds.
    """

    component: int
    sigma: float
    t_start: float
    t_end: float
    seed: int | Sequence[int]
    step: float = 1.0
    initial: float = 0.0
    grid: Array = field(init=False, repr=False, compare=False)
    values: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.step <= 0.0:
            raise ValueError("random-walk step must be positive")
        n = int(np.ceil((self.t_end - self.t_start) / self.step)) + 1
        grid = self.t_start + self.step * np.arange(max(n, 2))
        rng = np.random.default_rng(self.seed)
        inc = rng.standard_normal(len(grid) - 1) * (self.sigma * np.sqrt(self.step))
        values = self.initial + np.concatenate(([0.0], np.cumsum(inc)))
        object.__setattr__(self, "grid", grid)
        object.__setattr__(self, "values", values)

    def evaluate(self, t: ArrayLike, z_true: ArrayLike, z_rate: ArrayLike) -> Array:
        tt = _t_column(t, np.shape(z_true)[0])
        return np.interp(tt, self.grid, self.values)

    @property
    def time_varying(self) -> bool:
        return self.sigma != 0.0


@dataclass(frozen=True)
class PeriodicBias(BiasModel):
    """Periodic error (environment, multipath): ``amplitude cos(2 pi t / period + phase)``.

    ``phase`` is in radians; ``t`` is absolute time.
    """

    component: int
    amplitude: float
    period: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        if self.period <= 0.0:
            raise ValueError("period must be positive")

    def evaluate(self, t: ArrayLike, z_true: ArrayLike, z_rate: ArrayLike) -> Array:
        tt = _t_column(t, np.shape(z_true)[0])
        return self.amplitude * np.cos(2.0 * np.pi * tt / self.period + self.phase)

    @property
    def time_varying(self) -> bool:
        return self.amplitude != 0.0


@dataclass(frozen=True)
class ScanBias(BiasModel):
    """Azimuth-dependent scan error: ``sum_k a_k cos(k a) + b_k sin(k a)``, ``k = 1..K``.

    ``a`` is the target's true azimuth in the sensor frame (phased-array scan
    inconsistency, antenna pointing errors that vary around the circle).
    """

    component: int
    cos: tuple[float, ...] = ()
    sin: tuple[float, ...] = ()

    def evaluate(self, t: ArrayLike, z_true: ArrayLike, z_rate: ArrayLike) -> Array:
        az = np.asarray(z_true, dtype=float)[:, 1]
        out = np.zeros(az.shape)
        for k, a_k in enumerate(self.cos, start=1):
            out += a_k * np.cos(k * az)
        for k, b_k in enumerate(self.sin, start=1):
            out += b_k * np.sin(k * az)
        return out

    @property
    def time_varying(self) -> bool:
        return any(c != 0.0 for c in self.cos + self.sin)


@dataclass(frozen=True)
class LagBias(BiasModel):
    """Dynamic-response lag: ``mu = k dz/dt`` of the same component (``k`` seconds).

    On azimuth this is ``k da/dt``, on elevation ``k de/dt``, on range
    ``k dr/dt``.  A measurement that lags the truth by ``tau`` seconds,
    ``z(t - tau) ~ z(t) - tau dz/dt``, has ``k = -tau``.
    """

    component: int
    k: float

    def evaluate(self, t: ArrayLike, z_true: ArrayLike, z_rate: ArrayLike) -> Array:
        return self.k * np.asarray(z_rate, dtype=float)[:, self.component]

    @property
    def time_varying(self) -> bool:
        return self.k != 0.0


@dataclass(frozen=True)
class RangeGainBias(BiasModel):
    """Range gain: ``mu_r = g 1e-6 r`` (``g`` in ppm), so ``r_meas = r (1 + g 1e-6) + ...``.

    A constant parameter (``time_varying`` False); the estimators take it as the
    ``range_gain`` component (CONTRACT.md section 6, "More bias components").
    """

    component: int
    ppm: float

    def evaluate(self, t: ArrayLike, z_true: ArrayLike, z_rate: ArrayLike) -> Array:
        return self.ppm * 1e-6 * np.asarray(z_true, dtype=float)[:, 0]

    @property
    def time_varying(self) -> bool:
        return False


@dataclass(frozen=True)
class ClockBias(BiasModel):
    """Clock offset ``tau`` (s): the plot stamped ``t`` shows the target at ``t - tau``.

    ``z(t - tau) ~ z(t) - tau dz/dt`` (to first order: the second-order term is
    ``tau^2 / 2`` times the acceleration, about 2 m for a 3 deg/s turn at
    250 m/s and ``tau = 0.5 s``).  One model per component; the estimators take
    ``tau`` as the ``time`` component (CONTRACT.md section 6).
    """

    component: int
    offset: float

    def evaluate(self, t: ArrayLike, z_true: ArrayLike, z_rate: ArrayLike) -> Array:
        return -self.offset * np.asarray(z_rate, dtype=float)[:, self.component]

    @property
    def time_varying(self) -> bool:
        return False


@dataclass(frozen=True)
class SensorBias:
    """A sensor's total bias ``mu_i = sum_j mu_mi`` (eq. 1), per component.

    Attributes
    ----------
    models : tuple of BiasModel
        The factors; any number per component (none means zero bias).
    """

    models: tuple[BiasModel, ...] = ()

    def evaluate(self, t: ArrayLike, z_true: ArrayLike, z_rate: ArrayLike) -> Array:
        """Total bias ``(mu_r m, mu_a rad, mu_e rad)`` at each plot, shape ``(N, 3)``.

        See :meth:`BiasModel.evaluate` for the arguments; ``t`` may be a
        scalar to evaluate with time frozen over arbitrary geometry.
        """
        z_true = np.asarray(z_true, dtype=float)
        z_rate = np.asarray(z_rate, dtype=float)
        out = np.zeros((z_true.shape[0], 3))
        for m in self.models:
            out[:, m.component] += m.evaluate(t, z_true, z_rate)
        return out

    @property
    def time_varying(self) -> bool:
        """Whether any factor changes with time or geometry."""
        return any(m.time_varying for m in self.models)

    @property
    def components_used(self) -> frozenset[int]:
        """Components with at least one factor."""
        return frozenset(m.component for m in self.models)


# --- construction from scenario-file tables (user units) ---------------------

#: Keys accepted by each ``type`` of ``[[sensor.bias_model]]`` (besides
#: ``type`` and ``component``); values are (required, optional) key sets.
MODEL_KEYS: dict[str, tuple[frozenset[str], frozenset[str]]] = {
    "constant": (frozenset({"value"}), frozenset()),
    "drift": (frozenset({"start"}), frozenset({"end", "rate"})),
    "random_walk": (frozenset({"sigma"}), frozenset({"step", "initial", "seed"})),
    "periodic": (frozenset({"amplitude", "period"}), frozenset({"phase"})),
    "scan": (frozenset(), frozenset({"cos", "sin"})),
    "lag": (frozenset({"k"}), frozenset()),
    "range_gain": (frozenset({"value"}), frozenset()),
    "clock": (frozenset({"offset"}), frozenset()),
}


#: Largest random-walk grid a scenario may ask for (memory guard).
MAX_WALK_POINTS = 10_000_000


def bias_model_from_spec(
    spec: Mapping[str, object],
    *,
    t_start: float,
    t_end: float,
    seed: int | Sequence[int] = 0,
    where: Where | None = None,
) -> BiasModel:
    """Build a :class:`BiasModel` from a ``[[sensor.bias_model]]`` table.

    Parameters
    ----------
    spec : mapping
        ``type`` (one of :data:`MODEL_KEYS`), ``component`` (``"range"``,
        ``"azimuth"`` or ``"elevation"``) and the type's keys, in user units:
        metres for range, **degrees** for angles (rates per second, random
        walk ``sigma`` per sqrt(second)); ``period``, ``step`` and ``k`` in
        seconds; ``phase`` always in degrees.  ``drift`` takes ``start`` and
        exactly one of ``end`` (value at ``t_end``) or ``rate``.
    t_start, t_end : float
        The run's time span (drift reference time, random-walk grid).
    seed : int or sequence of int
        Random-walk seed when the spec gives none.
    where : Where, optional
        The table's place in its file, for messages (default: ``<bias model>``).

    Raises
    ------
    InputError
        One-line message naming the offending key (an ``InputError`` is a
        ``ValueError``).
    """
    w = Where("<bias model>") if where is None else where
    if not isinstance(spec, Mapping):
        raise w.error(f"must be a table (got {describe(spec)})")
    if "type" not in spec:
        raise w.error("missing key 'type'", key="type")
    kind = spec["type"]
    if kind not in MODEL_KEYS:
        raise w.error(f"type must be one of {sorted(MODEL_KEYS)} (got {describe(kind)})",
                      key="type")
    required, optional = MODEL_KEYS[str(kind)]
    spec = w.table(spec, required | optional | {"type", "component"}, required | {"component"})
    comp_name = spec["component"]
    if comp_name not in COMPONENT_INDEX:
        raise w.error(f"component must be one of {list(COMPONENTS)} (got {describe(comp_name)})",
                      key="component")
    comp = COMPONENT_INDEX[str(comp_name)]
    # User units -> metres / radians for the value-like keys of angle components.
    scale = 1.0 if comp == 0 else np.pi / 180.0

    if kind == "constant":
        return ConstantBias(comp, scale * w.number(spec, "value"))
    if kind == "drift":
        start = scale * w.number(spec, "start")
        if ("end" in spec) == ("rate" in spec):
            raise w.error("drift needs exactly one of keys 'end' or 'rate'")
        if "rate" in spec:
            return DriftBias(comp, start, scale * w.number(spec, "rate"), t_start)
        return DriftBias.from_endpoints(comp, start, scale * w.number(spec, "end"), t_start, t_end)
    if kind == "random_walk":
        sigma = w.number(spec, "sigma", lo=0.0)
        step = w.number(spec, "step", 1.0, lo=0.0, lo_open=True)
        if (t_end - t_start) / step > MAX_WALK_POINTS:
            raise w.error(f"step: {step:g} s gives more than {MAX_WALK_POINTS:g} grid points",
                          key="step")
        own_seed = w.integer(spec, "seed") if "seed" in spec else None
        return RandomWalkBias(
            comp,
            scale * sigma,
            t_start,
            t_end,
            seed if own_seed is None else int(own_seed),
            step,
            scale * w.number(spec, "initial", 0.0),
        )
    if kind == "periodic":
        period = w.number(spec, "period", lo=0.0, lo_open=True)
        return PeriodicBias(
            comp,
            scale * w.number(spec, "amplitude"),
            period,
            np.radians(w.number(spec, "phase", 0.0)),
        )
    if kind == "scan":
        return ScanBias(
            comp,
            tuple(scale * c for c in w.numbers(spec, "cos")),
            tuple(scale * s for s in w.numbers(spec, "sin")),
        )
    if kind == "range_gain":
        if comp != 0:
            raise w.error("a range_gain model acts on component 'range'", key="component")
        return RangeGainBias(comp, w.number(spec, "value"))
    if kind == "clock":
        return ClockBias(comp, w.number(spec, "offset"))
    # lag: k is in seconds, the rate already in m/s or rad/s: no scaling.
    return LagBias(comp, w.number(spec, "k"))
