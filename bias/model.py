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

Implementation: groups are processed in chunks, component-major, and every
group contributes through *factors* whose products give its terms
(``H_g = sum_m L[m] R[m]^T``, ``g_g = sum_m L[m] r[m]``); for GLS pairs the
factors are the whitened ``L^-1 A`` and ``L^-1 B`` with ``L L^T = cov(v)``.
Sums over groups are then small matrix products (BLAS), and no array the
size of all pairs is ever materialised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mudeca.bias import member_kernel
from mudeca.bias.alignment import Alignment
from mudeca.tracker import compiled as _compiled
from mudeca.tracker.adsb import adsb_points
from mudeca.tracker.plots import PlotArrays, plot_geometry, sensor_geometry
from mudeca.tracker.quantiles import chi2_ppf
from mudeca.tracker.sensors import RANGE_GAIN, STRIDE, Sensor, SensorSet

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

WEIGHTINGS = ("ls", "gls")

#: Groups per chunk (keeps temporaries in cache and avoids large allocations).
CHUNK = 16384


#: ``chi2.ppf(probability, dof)``, cached (it is called per chunk of groups): the tracker's.
chi2_quantile = chi2_ppf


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


def _inv3c(M: Array) -> Array:
    """Inverse of component-major ``(3, 3, G)`` matrices."""
    return inv3(np.moveaxis(M, -1, 0)).transpose(1, 2, 0)


def cholesky3(C: Array) -> tuple[Array, ...]:
    """Lower Cholesky factor ``(l00, l10, l20, l11, l21, l22)`` of symmetric ``(3, 3, G)`` matrices.

    Pivots are floored at ``1e-12`` of the trace so that a (nearly) rank-deficient
    covariance gives a huge weight, not a NaN.
    """
    floor = 1e-12 * (C[0, 0] + C[1, 1] + C[2, 2]) + 1e-300
    l00 = np.sqrt(np.maximum(C[0, 0], floor))
    l10 = C[1, 0] / l00
    l20 = C[2, 0] / l00
    l11 = np.sqrt(np.maximum(C[1, 1] - l10 * l10, floor))
    l21 = (C[2, 1] - l20 * l10) / l11
    l22 = np.sqrt(np.maximum(C[2, 2] - l20 * l20 - l21 * l21, floor))
    return l00, l10, l20, l11, l21, l22


def _whiten(L: tuple[Array, ...], X: Array) -> Array:
    """Forward substitution ``L^-1 X`` for component-major ``X`` of shape ``(3, ..., G)``."""
    l00, l10, l20, l11, l21, l22 = L
    out = np.empty_like(X)
    out[0] = X[0] / l00
    out[1] = (X[1] - l10 * out[0]) / l11
    out[2] = (X[2] - l20 * out[0] - l21 * out[1]) / l22
    return out


def _lower_t(L: tuple[Array, ...], X: Array) -> Array:
    """``L^T X`` for component-major ``X`` of shape ``(3, ..., G)``."""
    l00, l10, l20, l11, l21, l22 = L
    out = np.empty_like(X)
    out[0] = l00 * X[0] + l10 * X[1] + l20 * X[2]
    out[1] = l11 * X[1] + l21 * X[2]
    out[2] = l22 * X[2]
    return out


def _mm(M: Array, X: Array) -> Array:
    """``M X`` for component-major ``M (3, 3, G)`` and ``X (3, ..., G)``."""
    return np.stack([M[i, 0] * X[0] + M[i, 1] * X[1] + M[i, 2] * X[2] for i in range(3)])


def sensor_slots(k: int, sensor: Sensor) -> list[int]:
    """Global slots ``STRIDE k + c`` of sensor ``k``'s estimated components."""
    return [STRIDE * k + c for c in sensor.bias_index]


def active_slots(sensors: SensorSet) -> IntArray:
    """Global slots ``STRIDE s + c`` that are unknowns: non-reference sensors, estimated
    components."""
    slots = [j for k, s in enumerate(sensors) if not s.reference for j in sensor_slots(k, s)]
    return np.asarray(slots, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class Factors:
    """One chunk of groups of one membership pattern, as factors of their normal equations.

    ``H_g = sum_m L[m, :, g] R[m, :, g]^T``, ``g_g = sum_m L[m, :, g] r[m, g]``,
    ``K_g = sum_m Kf[m, :, g] Kf[m, :, g]^T`` (LS only: the covariance of ``g_g``).

    Attributes
    ----------
    slots : ndarray of int, shape (p,)
        Global slots of the local parameters.
    time : ndarray, shape (G,)
    L, R : ndarray, shape (m, p, G)
    r : ndarray, shape (m, G)
    Kf : ndarray, shape (m, p, G) or None
    chi2 : ndarray, shape (G,)
        Noise-normalised residual ``B^T cov(B)^-1 B`` of each group before the
        solve (with the GLS weights whatever the weighting: it is a chi-square
        statistic for outlier tests).
    """

    slots: IntArray
    time: Array
    L: Array
    R: Array
    r: Array
    Kf: Array | None
    chi2: Array

    def group_H(self) -> Array:
        """Per-group information ``(G, p, p)`` (for tests and diagnostics)."""
        return np.einsum("mpg,mqg->gpq", self.L, self.R)

    def group_g(self) -> Array:
        """Per-group ``A^T W B``, ``(G, p)``."""
        return np.einsum("mpg,mg->gp", self.L, self.r)

    def sums(self, w: Array | None = None) -> tuple[Array, Array, Array | None, float]:
        """``(sum w H_g, sum w g_g, sum w^2 K_g, sum w chi2_g)``."""
        Lw = self.L if w is None else self.L * w
        H = sum(Lw[m] @ self.R[m].T for m in range(Lw.shape[0]))
        g = sum(Lw[m] @ self.r[m] for m in range(Lw.shape[0]))
        K = None
        if self.Kf is not None:
            Kw = self.Kf if w is None else self.Kf * w
            K = sum(Kw[m] @ Kw[m].T for m in range(Kw.shape[0]))
        chi2 = float(self.chi2.sum() if w is None else w @ self.chi2)
        return 0.5 * (H + H.T), g, K, chi2


def pair_factors(y, A, C, gls: bool):
    """Factors of ``k = 2`` groups: ``Atilde = A_a - A_b``, ``B = y_a - y_b``, ``W = cov(v)^-1``.

    ``cov(v) = C_a + C_b`` (contract section 2).

    Inputs are component-major: ``y[s] (3, G)``, ``A[s] (3, p, G)`` in local
    parameters (None for the reference), ``C[s] (3, 3, G)``.
    """
    if A[1] is None:
        At = A[0]
    elif A[0] is None:
        At = -A[1]
    else:
        At = A[0] - A[1]
    B = y[0] - y[1]
    Cv = C[0] + C[1]  # C[1] may be 0 for pairs given explicitly
    Lc = cholesky3(Cv)
    if gls:
        Aw = _whiten(Lc, At)  # L^-1 A
        Bw = _whiten(Lc, B)  # L^-1 B
        return Aw, Aw, Bw, None, np.einsum("mg,mg->g", Bw, Bw)
    Kf = _lower_t(Lc, At)  # A^T cov(v) A = (L^T A)^T (L^T A)
    Bw = _whiten(Lc, B)  # chi2 is always noise-normalised, B^T cov(v)^-1 B
    return At, At, B, Kf, np.einsum("mg,mg->g", Bw, Bw)


def group_factors(y, A, C, gls: bool):
    """Factors of ``k > 2`` groups: the target position ``x`` eliminated exactly.

    With weights ``P_s``, ``M = (sum P_s)^-1``, ``Z = M sum P_t A_t`` and
    ``zbar = M sum P_t y_t``: ``H = sum_s A_s^T P_s (A_s - Z)``,
    ``g = sum_s A_s^T P_s (y_s - zbar)`` (for ``k = 2`` this is the pair model).
    """
    G = y[0].shape[-1]
    p = next(a.shape[1] for a in A if a is not None)
    A = [np.zeros((3, p, G)) if a is None else a for a in A]
    if gls:
        P = [_inv3c(Cs) for Cs in C]
    else:
        eye = np.zeros((3, 3, G))
        for i in range(3):
            eye[i, i] = 1.0
        P = [eye] * len(C)
    M = _inv3c(sum(P))
    PA = [_mm(Ps, As) for Ps, As in zip(P, A, strict=True)]
    Py = [_mm(Ps, ys) for Ps, ys in zip(P, y, strict=True)]
    Z = _mm(M, sum(PA))
    zbar = _mm(M, sum(Py))
    L = np.concatenate(A, axis=0)
    R = np.concatenate([Ps_A - _mm(Ps, Z) for Ps_A, Ps in zip(PA, P, strict=True)], axis=0)
    e = [ys - zbar for ys in y]
    r = np.concatenate([_mm(Ps, es) for Ps, es in zip(P, e, strict=True)], axis=0)
    chi2 = np.einsum("mg,mg->g", np.concatenate(e, axis=0), r)
    Kf = None
    if not gls:
        chi2 = group_factors(y, A, C, True)[4]  # noise-normalised residual
        Kf = np.concatenate(
            [_lower_t(cholesky3(Cs), Rs) for Cs, Rs in zip(C, np.split(R, len(C)), strict=True)],
            axis=0,
        )
    return L, R, r, Kf, chi2


def member_jacobian(A: Array, z: Array, velocity: Array | None, sensor: Sensor) -> Array:
    """Columns of the sensor's estimated bias components, component-major ``(3, p, n)``.

    ``A`` is ``R J`` (the polar columns, :func:`mudeca.tracker.plots.sensor_geometry`);
    the range gain moves the point along the range column by ``r 1e-6`` per ppm
    (``r_meas = r (1 + g 1e-6) + ...``), and a clock offset ``time`` (a plot
    stamped ``t`` shows the target at ``t - time``) moves it by ``-v`` per second,
    ``v`` the target's common-frame velocity (CONTRACT.md section 6; zero where
    unknown, so such a plot carries no clock information).
    """
    idx = sensor.bias_index
    if idx == (0, 1, 2) or idx == (0, 1):
        return A[:, : len(idx)]
    n = A.shape[-1]
    out = np.empty((3, len(idx), n))
    for j, c in enumerate(idx):
        if c < 3:
            out[:, j] = A[:, c]
        elif c == RANGE_GAIN:
            out[:, j] = A[:, 0] * (z[:, 0] * 1e-6)
        else:
            out[:, j] = 0.0 if velocity is None else -np.nan_to_num(velocity.T)
    return out


def _member(
    plots: PlotArrays, z: Array, sensor: Sensor, plot: IntArray, coef: Array, pos: IntArray,
    G: int, sensors: SensorSet | None = None,
):
    """Point, Jacobian and covariance of one member at the group times (component-major).

    The member's point in group ``g`` is the linear combination
    ``y_g = sum_j c_j q_j`` of its plots (an anchor: one plot, ``c = 1``; an
    interpolated partner: two, ``1 - w`` and ``w``; a segment: the straight-line
    fit, :class:`mudeca.bias.alignment.Segments`), ``A_g = sum_j c_j A_j`` and
    ``C_g = sum_j c_j^2 C_j`` (independent plot noise).  The reference's
    Jacobian is not computed (its bias is zero by definition).  An ADS-B source
    (the reference, CONTRACT.md section 6) gives each plot's reported position and
    its NACp covariance in the common frame (:func:`mudeca.tracker.adsb.adsb_points`).
    """
    jac = not sensor.reference
    if _compiled.USE and member_kernel.supported(sensor):  # (the same in one compiled pass)
        return member_kernel.member_sums(z, plot, coef, pos, G, sensor)
    if sensor.is_adsb:
        if jac:
            raise ValueError(f"ADS-B source {sensor.id!r} can only be the reference")
        pts = adsb_points(plots.take(plot), sensors)
        q, A, C = np.ascontiguousarray(pts.q.T), None, np.ascontiguousarray(
            pts.C.transpose(1, 2, 0))
    else:
        _, _, q, A, C = sensor_geometry(z[plot], plots.altitude[plot], sensor, jac)
    if A is not None:
        vel = None if plots.velocity is None else plots.velocity[plot]
        A = member_jacobian(A, z[plot], vel, sensor)
    p = 0 if A is None else A.shape[1]
    n = plot.size
    if n == G and np.array_equal(pos, np.arange(G)) and np.all(coef == 1.0):
        return q, A, C
    starts = np.flatnonzero(np.diff(pos, prepend=-1)) if n else pos
    if n and starts.size == G and pos[0] == 0 and np.all(pos[starts] == np.arange(G)):
        # plots sorted by group, every group present: one reduceat for all the sums
        F = np.empty((12 + 3 * p, n))
        np.multiply(q, coef, out=F[0:3])
        np.multiply(C.reshape(9, n), coef * coef, out=F[3:12])
        if A is not None:
            np.multiply(A.reshape(3 * p, n), coef, out=F[12:])
        out = np.add.reduceat(F, starts, axis=1)
        return (out[0:3], None if A is None else out[12:].reshape(3, p, G),
                out[3:12].reshape(3, 3, G))
    y = np.stack([np.bincount(pos, weights=coef * q[i], minlength=G) for i in range(3)])
    c2 = coef * coef
    Cg = np.stack([np.stack([np.bincount(pos, weights=c2 * C[i, j], minlength=G)
                             for j in range(3)]) for i in range(3)])
    Ag = None
    if A is not None:
        Ag = np.stack([np.stack([np.bincount(pos, weights=coef * A[i, j], minlength=G)
                                 for j in range(p)]) for i in range(3)])
    return y, Ag, Cg


def _members(plots, z, sensors, al, members, g, p, entries=None):
    """Every member's point, Jacobian in the ``p`` local parameters (None for the
    reference) and covariance, for the groups ``g`` of one pattern."""
    ys, As, Cs = [], [], []
    col = 0
    for s in members:
        ent = al.entries(g, s) if entries is None else entries[s]
        y, A, C = _member(plots, z, sensors[s], *ent, g.size, sensors)
        if A is not None and A.shape[1] != p:
            n = A.shape[1]
            Aloc = np.zeros((3, p, g.size))
            Aloc[:, col : col + n] = A
            col += n
            A = Aloc
        ys.append(y)
        As.append(A)
        Cs.append(C)
    return ys, As, Cs


def _pattern_chunks(al: Alignment, sensors: SensorSet, chunk: int):
    """``(members, slots, groups)`` for every chunk of every pattern with an unknown.

    ``slots`` are the global slots (``STRIDE s + c``) of the pattern's local parameters.
    """
    for members, gidx in al.patterns():
        unknown = [s for s in members if not sensors[s].reference]
        if not unknown:
            continue
        slots = np.asarray([j for s in unknown for j in sensor_slots(s, sensors[s])],
                           dtype=np.int64)
        for start in range(0, gidx.size, chunk):
            yield members, slots, gidx[start : start + chunk]


def iter_factors(
    plots: PlotArrays,
    z: Array,
    al: Alignment,
    sensors: SensorSet,
    weighting: str = "gls",
    chunk: int = CHUNK,
):
    """Yield :class:`Factors` for every chunk of every membership pattern.

    Parameters
    ----------
    plots : PlotArrays
        The plots the alignment indexes (their ``velocity`` feeds the clock
        columns of sensors that estimate ``time``).
    z : ndarray, shape (N, 3)
        Their (compensated) polar values.
    al : Alignment
    sensors : SensorSet
    weighting : {"gls", "ls"}
        ``gls``: weight by the inverse pair covariance (contract section 2);
        ``ls``: unweighted, the paper's eq. (17).
    """
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    gls = weighting == "gls"
    for members, slots, g in _pattern_chunks(al, sensors, chunk):
        ys, As, Cs = _members(plots, z, sensors, al, members, g, slots.size)
        if len(members) == 2:
            L, R, r, Kf, chi2 = pair_factors(ys, As, Cs, gls)
        else:
            L, R, r, Kf, chi2 = group_factors(ys, As, Cs, gls)
        yield Factors(slots, al.time[g], L, R, r, Kf, chi2)


def pair_normal_equations(
    A: Array, B: Array, cov: Array, weighting: str = "gls", chunk: int = CHUNK
) -> tuple[Array, Array, Array | None, float]:
    """Normal equations of explicitly formed pairs ``B = A X + V`` (the paper's eq. 16).

    Parameters
    ----------
    A : ndarray, shape (G, 3, p)
        ``R_i J_i`` per pair (eq. 15).
    B : ndarray, shape (G, 3)
        Common-frame point differences.
    cov : ndarray, shape (G, 3, 3)
        ``cov(V)`` per pair (contract section 2).
    weighting : {"gls", "ls"}

    Returns
    -------
    H, g : ndarray
        ``sum A^T W A`` and ``sum A^T W B`` (``W = I`` for ``ls``).
    K : ndarray or None
        ``sum A^T cov(V) A`` for ``ls`` (the sandwich), None for ``gls``.
    chi2 : float
        ``sum B^T cov(V)^-1 B``.
    """
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    gls = weighting == "gls"
    p = A.shape[2]
    H = np.zeros((p, p))
    g = np.zeros(p)
    K = None if gls else np.zeros((p, p))
    chi2 = 0.0
    for s in range(0, A.shape[0], chunk):
        Ac = np.ascontiguousarray(A[s : s + chunk].transpose(1, 2, 0))
        Bc = np.ascontiguousarray(B[s : s + chunk].T)
        Cc = np.ascontiguousarray(cov[s : s + chunk].transpose(1, 2, 0))
        L, R, r, Kf, c2 = pair_factors([Bc, np.zeros_like(Bc)], [Ac, None], [Cc, 0.0], gls)
        f = Factors(np.arange(p), np.zeros(Bc.shape[1]), L, R, r, Kf, c2)
        dH, dg, dK, dc = f.sums()
        H += dH
        g += dg
        if K is not None:
            K += dK
        chi2 += dc
    return H, g, K, chi2


def solve_pairs(
    A: Array, B: Array, cov: Array, weighting: str = "gls"
) -> tuple[Array, Array]:
    """Solve explicitly formed pairs: ``X = (sum A^T W A)^-1 sum A^T W B`` (eq. 17 for ``ls``).

    Returns the estimate ``(p,)`` and its covariance ``(p, p)``: ``(sum A^T W A)^-1``
    (the CRLB of the linearised model) for ``gls``, the sandwich
    ``H^-1 (sum A^T cov(V) A) H^-1`` for ``ls``.  Rank checks and iteration
    are the business of :func:`mudeca.bias.solve.solve_relative_bias`.
    """
    H, g, K, _ = pair_normal_equations(A, B, cov, weighting)
    Hinv = np.linalg.inv(H)
    x = Hinv @ g
    P = Hinv if K is None else Hinv @ K @ Hinv
    return x, 0.5 * (P + P.T)


def shared_noise_covariance(
    plots: PlotArrays,
    z: Array,
    al: Alignment,
    sensors: SensorSet,
    weighting: str = "gls",
    chunk: int = CHUNK,
    outlier_probability: float | None = None,
) -> Array:
    """Covariance of ``sum_g g_g`` counting plots that serve several groups (exact, linear).

    Each group's ``g_g = A^T W B`` is linear in the noise of the plots it uses
    (an interpolated radar's two bracketing plots with weights ``1 - w`` and
    ``w``): ``g_g = sum_j M_gj n_j``.  Between asynchronous radars a plot can
    serve two consecutive groups, so the terms are correlated and
    ``cov(sum g) = sum_j (sum_g M_gj) C_j (sum_g M_gj)^T`` -- not ``sum H_g``.
    With it the estimate's covariance is the sandwich ``H^-1 K H^-1``, honest
    whatever the sharing (it equals ``H^-1`` when no plot is shared).

    Groups rejected as outliers (``outlier_probability``, as in
    :func:`mudeca.bias.solve.normal_equations`) are left out.

    Returns
    -------
    K : ndarray, shape (p, p)
        Over :func:`active_slots`.
    """
    slots_all = active_slots(sensors)
    P = slots_all.size
    S = np.zeros((len(plots), P, 3))
    gls = weighting == "gls"
    for members, slots, g in _pattern_chunks(al, sensors, chunk):
        loc = np.searchsorted(slots_all, slots)
        p = slots.size
        ent = {s: al.entries(g, s) for s in members}
        ys, As, Cs = _members(plots, z, sensors, al, members, g, p, ent)
        As = [np.zeros((3, p, g.size)) if a is None else a for a in As]
        if len(members) == 2:
            At = As[0] - As[1]
            Wt = _inv3c(Cs[0] + Cs[1])
            B = ys[0] - ys[1]
            chi2 = np.einsum("ig,ijg,jg->g", B, Wt, B)
            # d g / d y_a = A^T W, d g / d y_b = -A^T W   (p, 3, G)
            AtW = np.einsum("jpg,jig->pig", At, Wt) if gls else At.transpose(1, 0, 2)
            Ms = [AtW, -AtW]
        else:
            _, R, _, _, chi2 = group_factors(ys, As, Cs, gls)  # chi2 is GLS-normalised
            Ms = [R[3 * t : 3 * t + 3].transpose(1, 0, 2) for t in range(len(members))]
        ok = np.ones(g.size, dtype=bool)
        if outlier_probability is not None:
            dof = 3 * (len(members) - 1)
            ok = chi2 <= chi2_quantile(outlier_probability, dof)
        for t, s in enumerate(members):
            M = Ms[t]  # (p, 3, G)
            plot, coef, pos = ent[s]
            keep = (coef != 0) & ok[pos]
            contrib = (M[:, :, pos[keep]] * coef[keep]).transpose(2, 0, 1)  # (E, p, 3)
            np.add.at(S, (plot[keep][:, None], loc[None, :]), contrib)
    used = np.flatnonzero(np.any(S != 0, axis=(1, 2)))
    if used.size == 0:
        return np.zeros((P, P))
    geom = plot_geometry(plots.take(used), sensors, z[used])
    Su = S[used]
    return np.einsum("npi,nij,nqj->pq", Su, geom.C, Su)
