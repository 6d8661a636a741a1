"""A compiled (numba) kernel of a 3-D radar member's sums in the normal equations.

:func:`member_sums` is what :func:`mudeca.bias.model._member` does for the plots
of a 3-D radar whose estimated components are range and azimuth (and
elevation): the measurement model of each plot
(:func:`~mudeca.tracker.plots.sensor_geometry`) and the coefficient-weighted
sums of its point, Jacobian and covariance over each group, in one pass.  The
streaming estimator of the closed loop absorbs a few hundred plots at a time,
where the numpy path spends its time on the overhead of some forty calls on
small arrays.  The numpy path is the reference; the kernel follows it
operation for operation (the trigonometry and the small matrix products may
round differently in the last bits); ``tests/test_member_kernel.py`` checks it
against it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.compiled import jit
from mudeca.tracker.init_kernel import polar_point
from mudeca.tracker.sensors import Sensor

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["member_sums", "supported"]


def supported(sensor: Sensor) -> bool:
    """Whether :func:`member_sums` covers ``sensor``: a 3-D radar estimating range and
    azimuth (and elevation) only, or the reference (no Jacobian)."""
    return (sensor.is_3d and not sensor.is_adsb
            and (sensor.reference or sensor.bias_index in ((0, 1, 2), (0, 1))))


def _sums(z, plot, coef, pos, G, R, p, sd, jac):  # pragma: no cover - compiled
    y = np.zeros((3, G))
    A = np.zeros((3, 3, G))
    C = np.zeros((3, 3, G))
    J = np.empty((3, 3))
    Ap = np.empty((3, 3))
    As = np.empty((3, 3))
    u = np.empty(3)
    for k in range(plot.size):
        j = plot[k]
        g = pos[k]
        c = coef[k]
        c2 = c * c
        polar_point(z[j, 0], z[j, 1], z[j, 2], u, J)  # g(z) and dg/dz
        for i in range(3):  # q = R g(z) + p, A = R J
            q = ((R[i, 0] * u[0] + R[i, 1] * u[1]) + R[i, 2] * u[2]) + p[i]
            y[i, g] += q * c
            for m in range(3):
                Ap[i, m] = (R[i, 0] * J[0, m] + R[i, 1] * J[1, m]) + R[i, 2] * J[2, m]
                As[i, m] = Ap[i, m] * sd[m]
        for i in range(3):  # C = A diag(sigma^2) A^T
            for m in range(3):
                C[i, m, g] += ((As[i, 0] * As[m, 0] + As[i, 1] * As[m, 1])
                               + As[i, 2] * As[m, 2]) * c2
        if jac:
            for i in range(3):
                for m in range(3):
                    A[i, m, g] += Ap[i, m] * c
    return y, A, C


_sums = jit(_sums)


def member_sums(z: Array, plot: IntArray, coef: Array, pos: IntArray, G: int,
                sensor: Sensor) -> tuple[Array, Array | None, Array]:
    """Point, Jacobian and covariance of one member at the group times (component-major).

    Parameters
    ----------
    z : ndarray, shape (N, 3)
        Compensated polar plots (m, rad, rad).
    plot, coef, pos : ndarray, shape (n,)
        The member's plots (indices into ``z``), their coefficients and their
        groups (``0..G-1``): ``y_g = sum c_j q_j``, ``A_g = sum c_j A_j``,
        ``C_g = sum c_j^2 C_j``.
    G : int
        Groups.
    sensor : Sensor
        A 3-D radar (:func:`supported`).

    Returns
    -------
    y : ndarray, shape (3, G)
    A : ndarray, shape (3, p, G) or None
        In the estimated components' order (``p`` 3 or 2); None for the reference.
    C : ndarray, shape (3, 3, G)
    """
    jac = not sensor.reference
    y, A, C = _sums(np.ascontiguousarray(z, dtype=float),
                    np.ascontiguousarray(plot, dtype=np.int64),
                    np.ascontiguousarray(coef, dtype=float),
                    np.ascontiguousarray(pos, dtype=np.int64), int(G),
                    np.ascontiguousarray(sensor.rotation, dtype=float),
                    np.ascontiguousarray(sensor.position, dtype=float),
                    np.ascontiguousarray(sensor.sigma, dtype=float), jac)
    if not jac:
        return y, None, C
    p = len(sensor.bias_index)
    return y, (A if p == 3 else np.ascontiguousarray(A[:, :p])), C
