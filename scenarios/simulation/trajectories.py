"""Target trajectories: constant-velocity legs and horizontal coordinated turns.

A :class:`Trajectory` starts at a position and velocity in the common ENU
frame and flies a sequence of :class:`Leg` s; after the last leg it flies
straight on.  Within a leg the horizontal speed ``s`` is constant, the
heading turns at a constant rate ``w`` (a coordinated turn; ``w = 0`` is
straight flight) and the vertical speed is constant, so the motion is
propagated exactly (no integration).  With heading ``h`` clockwise from
north, ``tau = t - T_j`` the time into leg ``j`` and ``P_j, H_j`` its start
position and heading:

    h(tau) = H_j + w tau
    x = P_x + s tau sin(H_j + w tau / 2) sinc(w tau / 2)
    y = P_y + s tau cos(H_j + w tau / 2) sinc(w tau / 2)
    z = P_z + v_z tau

which is ``P + (s / w) (cos H_j - cos h, sin h - sin H_j)`` written without
the ``1 / w`` cancellation, and reduces to a straight line at ``w = 0``.

:func:`random_crossing_targets` draws seeded straight-flying targets that
cross a circular region, for scenarios with many targets.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Leg:
    """One leg of a trajectory.

    Attributes
    ----------
    duration : float
        Seconds (> 0).
    turn_rate : float
        Rad/s; positive turns clockwise seen from above (heading increases,
        a right turn), 0 is straight flight.
    climb_rate : float or None
        Vertical speed during the leg (m/s); ``None`` keeps the previous one.
    """

    duration: float
    turn_rate: float = 0.0
    climb_rate: float | None = None


def _sinc(x: Array) -> Array:
    """``sin(x) / x`` with the value 1 at 0."""
    return np.sinc(x / np.pi)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A target's exact piecewise (straight / coordinated-turn) motion.

    Attributes
    ----------
    id : str
        Ground-truth id (the plots' ``truth_id``).
    start : ndarray, shape (3,)
        Position at ``t_start`` in the common ENU frame, metres.
    velocity : ndarray, shape (3,)
        Velocity at ``t_start``, m/s.
    legs : tuple of Leg
        Flown in order from ``t_start``; straight flight afterwards.
    t_start, t_end : float
        Window in which the target exists (is reported).  Before ``t_start``
        positions extrapolate the first leg backwards.
    """

    id: str
    start: Array
    velocity: Array
    legs: tuple[Leg, ...] = ()
    t_start: float = 0.0
    t_end: float = np.inf
    _seg: tuple[Array, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = np.asarray(self.start, dtype=float).reshape(3)
        v = np.asarray(self.velocity, dtype=float).reshape(3)
        object.__setattr__(self, "start", p)
        object.__setattr__(self, "velocity", v)
        speed = float(np.hypot(v[0], v[1]))
        heading = float(np.arctan2(v[0], v[1]))
        vz = float(v[2])
        t = float(self.t_start)
        # Segment table: begin time, begin position, heading, vertical speed, turn rate.
        T, P, H, VZ, W = [], [], [], [], []
        pos = p.copy()
        for leg in (*self.legs, Leg(np.inf, 0.0, None)):
            if leg.climb_rate is not None:
                vz = float(leg.climb_rate)
            T.append(t)
            P.append(pos.copy())
            H.append(heading)
            VZ.append(vz)
            W.append(float(leg.turn_rate))
            if np.isfinite(leg.duration):
                pos, _ = _propagate(pos, speed, heading, vz, leg.turn_rate, leg.duration)
                heading += leg.turn_rate * leg.duration
                t += leg.duration
        seg = (np.array(T), np.array(P), np.array(H), np.array(VZ), np.array(W))
        object.__setattr__(self, "_seg", seg)

    @property
    def speed(self) -> float:
        """Horizontal speed (constant over the trajectory), m/s."""
        return float(np.hypot(self.velocity[0], self.velocity[1]))

    def state(self, t: ArrayLike) -> tuple[Array, Array]:
        """Exact position and velocity at times ``t``.

        Parameters
        ----------
        t : array_like, shape (N,)
            Seconds.

        Returns
        -------
        position, velocity : ndarray, shape (N, 3)
            Common ENU frame, metres and m/s.
        """
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        T, P, H, VZ, W = self._seg
        j = np.clip(np.searchsorted(T, tt, side="right") - 1, 0, len(T) - 1)
        return _propagate(P[j], self.speed, H[j], VZ[j], W[j], tt - T[j])

    def position(self, t: ArrayLike) -> Array:
        """Position ``(N, 3)`` at times ``t``."""
        return self.state(t)[0]

    def active(self, t: ArrayLike) -> NDArray[np.bool_]:
        """Whether the target exists at times ``t`` (``t_start <= t <= t_end``)."""
        tt = np.asarray(t, dtype=float)
        return (tt >= self.t_start) & (tt <= self.t_end)


def _propagate(
    p0: ArrayLike, speed: float, heading: ArrayLike, vz: ArrayLike, w: ArrayLike, tau: ArrayLike
) -> tuple[Array, Array]:
    """Coordinated-turn propagation from ``p0`` over ``tau`` (see the module docstring)."""
    p0 = np.asarray(p0, dtype=float)
    heading, vz, w, tau = (np.asarray(a, dtype=float) for a in (heading, vz, w, tau))
    half = 0.5 * w * tau
    mid = heading + half  # mean heading over the arc
    chord = speed * tau * _sinc(half)  # chord length of the arc
    h = heading + w * tau
    pos = np.stack(
        (
            p0[..., 0] + chord * np.sin(mid),
            p0[..., 1] + chord * np.cos(mid),
            p0[..., 2] + vz * tau,
        ),
        axis=-1,
    )
    vel = np.stack(np.broadcast_arrays(speed * np.sin(h), speed * np.cos(h), vz), axis=-1)
    return pos, vel


def random_crossing_targets(
    count: int,
    rng: np.random.Generator,
    *,
    radius: float,
    center: Sequence[float] = (0.0, 0.0),
    altitude: tuple[float, float] = (1000.0, 10000.0),
    speed: tuple[float, float] = (150.0, 300.0),
    heading_deg: tuple[float, float] = (0.0, 360.0),
    climb_rate: tuple[float, float] = (0.0, 0.0),
    cross_time: tuple[float, float] = (0.0, 0.0),
    t0: float = 0.0,
    id_prefix: str = "C",
) -> list[Trajectory]:
    """Seeded straight-flying targets that cross a circular region.

    Each target passes, at a time drawn uniformly from ``cross_time``,
    through a point drawn uniformly in the disk of ``radius`` about
    ``center``, at an altitude drawn uniformly from ``altitude``, with a
    horizontal speed, heading (degrees, clockwise from north) and climb rate
    drawn uniformly from their ranges.  Targets exist for the whole run and
    their state is given at ``t0``.

    Parameters
    ----------
    count : int
        Number of targets.
    rng : numpy.random.Generator
        Source of randomness (the only one; same state -> same targets).
    radius : float
        Region radius, metres.
    center : sequence of 2 floats
        Region centre ``(x, y)`` in the common frame, metres.
    altitude, speed, heading_deg, climb_rate, cross_time : (lo, hi)
        Uniform ranges (m, m/s, deg, m/s, absolute s).
    t0 : float
        Time of the returned start states.
    id_prefix : str
        Ids are ``f"{id_prefix}{k}"``, ``k = 1..count``.
    """
    rho = radius * np.sqrt(rng.random(count))
    theta = rng.uniform(0.0, 2.0 * np.pi, count)
    cx = center[0] + rho * np.sin(theta)
    cy = center[1] + rho * np.cos(theta)
    alt = rng.uniform(*altitude, count)
    s = rng.uniform(*speed, count)
    h = np.radians(rng.uniform(*heading_deg, count))
    vz = rng.uniform(*climb_rate, count)
    tc = rng.uniform(*cross_time, count)
    v = np.stack((s * np.sin(h), s * np.cos(h), vz), axis=-1)
    p_cross = np.stack((cx, cy, alt), axis=-1)
    p0 = p_cross - v * (tc - t0)[:, None]
    return [
        Trajectory(f"{id_prefix}{k + 1}", p0[k], v[k], (), t_start=t0) for k in range(count)
    ]
