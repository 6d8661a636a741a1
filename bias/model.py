"""The linearised relative-bias model ``B = A X + V`` and its normal equations.

For two radars ``i`` and ``j`` looking at one target at one time (CONTRACT.md
section 2, the paper's eqs. 13-15):

    B = R_i g(z_i) + p_i - R_j g(z_j) - p_j = R_i J_i mu_i - R_j J_j mu_j + v,
    cov(v) = R_i J_i S_i J_i^T R_i^T + R_j J_j S_j J_j^T R_j^T = W^-1.

With the reference's bias fixed at zero this is the paper's ``B = A X + V``
with ``A = R_i J_i`` (eq. 15); stacking pairs (eq. 16) and solving gives
``X = (A^T A)^-1 A^T B`` (eq. 17, ``weighting="ls"``) or the generalised
``X = (sum A^T W A)^-1 sum A^T W B`` (``weighting="gls"``), whose inverse
information ``(sum A^T W A)^-1`` is the Cramer-Rao bound of the linearised
model.

A group of ``k > 2`` radars seeing one target at one time is handled exactly:
each radar's point is ``y_s = x + A_s mu_s + n_s`` with the unknown target
position ``x`` eliminated, which for ``k = 2`` is the pair model above.  The
points are those of bias-*compensated* plots, so the unknown is the
residual ``Delta X`` (the paper's re-estimation of what remains after
compensation) and the caller corrects ``X <- X + Delta X``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bias.alignment import Alignment
from tracker.plots import PlotGeometry
from tracker.sensors import SensorSet

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

WEIGHTINGS = ("ls", "gls")


def inv3(M: Array) -> Array:
    """Inverse of a stack of 3 x 3 matrices ``(..., 3, 3)`` by the adjugate (vectorised)."""
    a, b, c = M[..., 0, 0], M[..., 0, 1], M[..., 0, 2]
    d, e, f = M[..., 1, 0], M[..., 1, 1], M[..., 1, 2]
    g, h, i = M[..., 2, 0], M[..., 2, 1], M[..., 2, 2]
    A = e * i - f * h
    B = f * g - d * i
    C = d * h - e * g
    det = a * A + b * B + c * C
    out = np.empty_like(M)
    inv_det = 1.0 / det
    out[..., 0, 0] = A * inv_det
    out[..., 1, 0] = B * inv_det
    out[..., 2, 0] = C * inv_det
    out[..., 0, 1] = (c * h - b * i) * inv_det
    out[..., 1, 1] = (a * i - c * g) * inv_det
    out[..., 2, 1] = (b * g - a * h) * inv_det
    out[..., 0, 2] = (b * f - c * e) * inv_det
    out[..., 1, 2] = (c * d - a * f) * inv_det
    out[..., 2, 2] = (a * e - b * d) * inv_det
    return out


def active_slots(sensors: SensorSet) -> IntArray:
    """Global slots ``3 s + c`` that are unknowns: non-reference sensors, measured components."""
    slots = [3 * k + c for k, s in enumerate(sensors) if not s.reference
             for c in range(s.n_components)]
    return np.asarray(slots, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class GroupInformation:
    """Per-group contributions to the normal equations, for one membership pattern.

    Attributes
    ----------
    slots : ndarray of int, shape (p,)
        Global slots (``3 s + c``) of the local parameters.
    time : ndarray, shape (G,)
        Group (anchor) times.
    H : ndarray, shape (G, p, p)
        Information ``A^T W A`` of each group (``W = I`` for ``ls``).
    g : ndarray, shape (G, p)
        ``A^T W B`` of each group.
    K : ndarray, shape (G, p, p) or None
        ``A^T W cov(V) W A`` (for the sandwich covariance of ``ls``); None for ``gls``,
        where it equals ``H``.
    chi2 : ndarray, shape (G,)
        Weighted residual ``B^T W B`` before the solve (for diagnostics).
    """

    slots: IntArray
    time: Array
    H: Array
    g: Array
    K: Array | None
    chi2: Array


def _member_arrays(geom: PlotGeometry, al: Alignment, gidx: IntArray, s: int):
    """Interpolated point, Jacobian and noise covariance of sensor ``s`` in groups ``gidx``."""
    i0, i1, w = al.i0[gidx, s], al.i1[gidx, s], al.w[gidx, s]
    if np.all(i0 == i1):
        return geom.q[i0], geom.A[i0], geom.C[i0]
    wa = 1.0 - w
    y = wa[:, None] * geom.q[i0] + w[:, None] * geom.q[i1]
    A = wa[:, None, None] * geom.A[i0] + w[:, None, None] * geom.A[i1]
    # Var of an interpolated point: ((1-w)^2 + w^2) times the (blended) plot covariance.
    f = wa * wa + w * w
    C = f[:, None, None] * (wa[:, None, None] * geom.C[i0] + w[:, None, None] * geom.C[i1])
    return y, A, C


def group_information(
    geom: PlotGeometry,
    al: Alignment,
    sensors: SensorSet,
    weighting: str = "gls",
) -> list[GroupInformation]:
    """Normal-equation contributions of every group, vectorised per membership pattern.

    Parameters
    ----------
    geom : PlotGeometry
        The measurement model at the (compensated) plots.
    al : Alignment
        Time-aligned groups.
    sensors : SensorSet
        Sensors (the reference's bias is fixed at zero).
    weighting : {"gls", "ls"}
        ``gls``: weight by the inverse noise covariance (contract section 2);
        ``ls``: unweighted, the paper's eq. (17).

    Returns
    -------
    list of GroupInformation
        One entry per membership pattern that has at least one unknown.
    """
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    gls = weighting == "gls"
    out: list[GroupInformation] = []
    for members, gidx in al.patterns():
        unknown = [s for s in members if not sensors[s].reference]
        if not unknown:
            continue
        slots = np.asarray([3 * s + c for s in unknown for c in range(sensors[s].n_components)],
                           dtype=np.int64)
        p = slots.size
        col = 0
        ys, As, Cs = [], [], []
        for s in members:
            y, A, C = _member_arrays(geom, al, gidx, s)
            Aloc = np.zeros((gidx.size, 3, p))
            if not sensors[s].reference:
                n = sensors[s].n_components
                Aloc[:, :, col : col + n] = A[:, :, :n]
                col += n
            ys.append(y)
            As.append(Aloc)
            Cs.append(C)
        if len(members) == 2:
            H, g, K, chi2 = _pair_terms(ys, As, Cs, gls)
        else:
            H, g, K, chi2 = _group_terms(ys, As, Cs, gls)
        out.append(GroupInformation(slots, al.time[gidx], H, g, K, chi2))
    return out


def _pair_terms(ys, As, Cs, gls: bool):
    """``k = 2``: ``Atilde = A_a - A_b``, ``B = y_a - y_b``, ``W = (C_a + C_b)^-1``."""
    At = As[0] - As[1]  # (G, 3, p): A_i mu_i - A_j mu_j in local parameters
    B = ys[0] - ys[1]
    Cv = Cs[0] + Cs[1]
    if gls:
        W = inv3(Cv)
        WA = np.matmul(W, At)
        H = np.matmul(At.transpose(0, 2, 1), WA)  # A^T W A
        g = np.einsum("gip,gi->gp", WA, B)  # A^T W B
        chi2 = np.einsum("gi,gij,gj->g", B, W, B)
        return H, g, None, chi2
    H = np.matmul(At.transpose(0, 2, 1), At)  # A^T A   (eq. 17)
    g = np.einsum("gip,gi->gp", At, B)  # A^T B
    K = np.matmul(At.transpose(0, 2, 1), np.matmul(Cv, At))  # A^T cov(V) A
    chi2 = np.einsum("gi,gi->g", B, B)
    return H, g, K, chi2


def _group_terms(ys, As, Cs, gls: bool):
    """``k > 2``: eliminate the target position from ``y_s = x + A_s mu_s + n_s``.

    With ``P_s`` the weights, ``M = (sum P_s)^-1``, ``Z = M sum P_t A_t`` and
    ``zbar = M sum P_t y_t``: ``H = sum A_s^T P_s (A_s - Z)``,
    ``g = sum A_s^T P_s (y_s - zbar)``.
    """
    G = ys[0].shape[0]
    if gls:
        Ps = [inv3(C) for C in Cs]
    else:
        Ps = [np.broadcast_to(np.eye(3), (G, 3, 3)) for _ in Cs]
    M = inv3(sum(Ps))
    PA = [np.matmul(P, A) for P, A in zip(Ps, As, strict=True)]
    Py = [np.einsum("gij,gj->gi", P, y) for P, y in zip(Ps, ys, strict=True)]
    Z = np.matmul(M, sum(PA))
    zbar = np.einsum("gij,gj->gi", M, sum(Py))
    H = sum(np.matmul(A.transpose(0, 2, 1), P @ (A - Z)) for A, P in zip(As, Ps, strict=True))
    g = sum(np.einsum("gip,gi->gp", PAs, y - zbar) for PAs, y in zip(PA, ys, strict=True))
    chi2 = sum(
        np.einsum("gi,gij,gj->g", y - zbar, P, y - zbar) for y, P in zip(ys, Ps, strict=True)
    )
    if gls:
        return H, g, None, chi2
    K = sum(
        np.matmul((A - Z).transpose(0, 2, 1), P @ C @ P @ (A - Z))
        for A, P, C in zip(As, Ps, Cs, strict=True)
    )
    return H, g, K, chi2
