"""Target motion: 3-D constant velocity driven by white-noise acceleration.

State order, in the common ENU frame (CONTRACT.md section 1)::

    x = [x, y, z, vx, vy, vz]        (m, m/s)

Over a step ``dt`` the state moves as ``x' = F x + G a`` with a piecewise-
constant acceleration ``a ~ N(0, accel_std^2 I_3)`` held over the step (the
discrete white-noise acceleration model, Bar-Shalom 2001, p. 274)::

    F = [[I, dt I],          G = [[dt^2/2 I],          Q = G G^T accel_std^2
         [0,    I]]               [dt     I]]

    Q = accel_std^2 [[dt^4/4 I, dt^3/2 I],
                     [dt^3/2 I, dt^2   I]]

The ``*_batch`` functions evaluate ``F`` and ``Q`` for an array of steps at
once; the scalar ones are their one-step views.  ``Q`` equals filterpy's
``Q_discrete_white_noise(dim=2, block_size=3, order_by_dim=False)`` (the tests
check it against filterpy).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: Dimension of the target state ``[x, y, z, vx, vy, vz]``.
DIM_X = 6


def cv_transition(dt: float) -> Array:
    """Constant-velocity transition matrix ``F`` for a step of ``dt`` seconds.

    ``F = [[I, dt I], [0, I]]`` -- ``p' = p + dt v``, ``v' = v``.

    Returns
    -------
    ndarray, shape (6, 6)
    """
    return cv_transition_batch(np.array([float(dt)]))[0]


def cv_process_noise(dt: float, accel_std: float) -> Array:
    """Discrete white-noise-acceleration process noise ``Q`` for one step.

    ``Q = accel_std^2 [[dt^4/4 I, dt^3/2 I], [dt^3/2 I, dt^2 I]]`` in the state
    order ``[x, y, z, vx, vy, vz]``.

    Parameters
    ----------
    dt : float
        Step, seconds.  A negative step (retrodiction) still gives a
        positive semi-definite ``Q = G G^T accel_std^2``.
    accel_std : float
        1-sigma acceleration per axis, m/s^2.

    Returns
    -------
    ndarray, shape (6, 6)
    """
    return cv_process_noise_batch(np.array([float(dt)]), accel_std)[0]


def cv_transition_batch(dt: ArrayLike) -> Array:
    """``F`` of :func:`cv_transition` for every step in ``dt`` (shape ``(T,)``) -> ``(T, 6, 6)``."""
    dt = np.asarray(dt, dtype=float).reshape(-1)
    F = np.broadcast_to(np.eye(DIM_X), (dt.size, DIM_X, DIM_X)).copy()
    for k in range(3):
        F[:, k, k + 3] = dt
    return F


def cv_process_noise_batch(dt: ArrayLike, accel_std: float) -> Array:
    """``Q`` of :func:`cv_process_noise` for every step in ``dt`` (``(T,)`` -> ``(T, 6, 6)``).

    Closed form, ``Q = accel_std^2 [[dt^4/4 I, dt^3/2 I], [dt^3/2 I, dt^2 I]]``.
    """
    dt = np.asarray(dt, dtype=float).reshape(-1)
    var = float(accel_std) ** 2
    qpp = 0.25 * dt**4 * var
    qpv = 0.5 * dt**3 * var
    qvv = dt**2 * var
    Q = np.zeros((dt.size, DIM_X, DIM_X))
    for k in range(3):
        Q[:, k, k] = qpp
        Q[:, k, k + 3] = qpv
        Q[:, k + 3, k] = qpv
        Q[:, k + 3, k + 3] = qvv
    return Q
