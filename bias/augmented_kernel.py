"""The augmented IMM-EKF's cycle compiled: mix, predict and update every track of a step.

:meth:`mudeca.bias.augmented.AugmentedEKF._imm_step` states the cycle in numpy,
vectorised over the tracks of one step (one sensor's plots).  A step holds few
tracks (a scan of a synchronous radar, one plot of a rotating one), so that
form spends its time in the overhead of some sixty small numpy calls per step.
:func:`imm_step` is the same cycle, track by track, compiled with numba: the
same equations in the same order (the test compares the two to 1e-9):

1. mode transition ``Pi = V diag(exp(w |dt|)) V^-1`` over the track's own
   interval, predicted mode probabilities ``c_j = sum_i Pi_ij mu_i`` and mixing
   weights ``mu_{i|j} = Pi_ij mu_i / c_j``;
2. mixed mean and covariance per mode, ``x0_j = sum_i mu_{i|j} x_i``,
   ``P0_j = sum_i mu_{i|j} (P_i + (x_i - x0_j)(x_i - x0_j)^T)``;
3. CV prediction of ``(p, v)`` with the mode's white-noise acceleration, random
   walk of the biases: ``P = F P F^T + Q``;
4. EKF update with the raw plot, ``z = h(p - v tau) + E b + r g 1e-6 e_r + n``,
   ``K = P H^T S^-1``, Joseph form (expanded to ``P - K (P H^T)^T - P H^T K^T + K S
   K^T``, the same matrix for any ``K`` at ``O(n^2 m)`` instead of ``O(n^3)``);
5. mode probabilities ``mu_j ~ c_j N(nu_j; 0, S_j)`` and the NIS of the
   mixture's prediction ``nu^T S^-1 nu`` (``nu = sum c_j nu_j``,
   ``S = sum c_j (S_j + (nu_j - nu)(nu_j - nu)^T)``).

:data:`AVAILABLE` is false when numba cannot be imported; the estimator then
runs the numpy form.
"""

from __future__ import annotations

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency; the numpy form remains
    njit = None

__all__ = ["AVAILABLE", "imm_step"]

AVAILABLE = njit is not None

_TWO_PI = 2.0 * np.pi


def _det_small(S, m):  # pragma: no cover - compiled
    """Determinant of a 2 x 2 or 3 x 3 matrix."""
    if m == 2:
        return S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
    return (S[0, 0] * (S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1])
            - S[0, 1] * (S[1, 0] * S[2, 2] - S[1, 2] * S[2, 0])
            + S[0, 2] * (S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]))


def _inv_small(S, out, m):  # pragma: no cover - compiled
    """Inverse of a 2 x 2 or 3 x 3 matrix by the adjugate, into ``out``."""
    d = _det_small(S, m)
    if m == 2:
        out[0, 0], out[1, 1] = S[1, 1] / d, S[0, 0] / d
        out[0, 1], out[1, 0] = -S[0, 1] / d, -S[1, 0] / d
        return
    out[0, 0] = (S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]) / d
    out[0, 1] = (S[0, 2] * S[2, 1] - S[0, 1] * S[2, 2]) / d
    out[0, 2] = (S[0, 1] * S[1, 2] - S[0, 2] * S[1, 1]) / d
    out[1, 0] = (S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]) / d
    out[1, 1] = (S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]) / d
    out[1, 2] = (S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]) / d
    out[2, 0] = (S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]) / d
    out[2, 1] = (S[0, 1] * S[2, 0] - S[0, 0] * S[2, 1]) / d
    out[2, 2] = (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]) / d


def _imm_step(x, P, trow, q, mu, tracks, t, z, m, Rs, ps, sig2, polar_pos, polar_comp,
              clock_pos, gain_pos, qb, gw, V, Vi, nis_out):  # pragma: no cover - compiled
    n = x.shape[1]
    M = mu.shape[1]
    Pi = np.empty((M, M))
    c = np.empty(M)
    wm = np.empty((M, M))
    x0 = np.empty((M, n))
    P0 = np.empty((M, n, n))
    nus = np.empty((M, m))
    Ss = np.empty((M, m, m))
    nisj = np.empty(M)
    logl = np.empty(M)
    H = np.zeros((m, n))
    FP = np.empty((n, n))
    PHt = np.empty((n, m))
    K = np.empty((n, m))
    T1 = np.empty((n, m))
    Si = np.empty((m, m))
    zh = np.empty(m)
    J = np.empty((m, 3))
    for a in range(tracks.size):
        k = tracks[a]
        r0 = k * M
        dt = t[a] - trow[r0]
        adt = abs(dt)
        # 1. transition and mixing weights
        for i in range(M):
            for j in range(M):
                s_ = 0.0
                for l_ in range(M):
                    s_ += V[i, l_] * np.exp(gw[l_] * adt) * Vi[l_, j]
                Pi[i, j] = s_
        for j in range(M):
            s_ = 0.0
            for i in range(M):
                s_ += Pi[i, j] * mu[k, i]
            c[j] = s_
        for i in range(M):
            for j in range(M):
                wm[i, j] = Pi[i, j] * mu[k, i] / max(c[j], 1e-300)
        # 2. mixed means and covariances
        for j in range(M):
            for e in range(n):
                s_ = 0.0
                for i in range(M):
                    s_ += wm[i, j] * x[r0 + i, e]
                x0[j, e] = s_
        for j in range(M):
            for e in range(n):
                for f in range(n):
                    s_ = 0.0
                    for i in range(M):
                        s_ += wm[i, j] * P[r0 + i, e, f]
                    P0[j, e, f] = s_
            for i in range(M):
                for e in range(n):
                    de = x[r0 + i, e] - x0[j, e]
                    for f in range(n):
                        P0[j, e, f] += wm[i, j] * de * (x[r0 + i, f] - x0[j, f])
        for j in range(M):
            xj = x0[j]
            Pj = P0[j]
            # 3. predict: x = F x, P = F P F^T + Q
            for e in range(3):
                xj[e] += dt * xj[e + 3]
            for e in range(n):  # F P (rows e < 3 gain dt * row e + 3)
                for f in range(n):
                    FP[e, f] = Pj[e, f] + (dt * Pj[e + 3, f] if e < 3 else 0.0)
            for e in range(n):  # (F P) F^T (columns f < 3 gain dt * column f + 3)
                for f in range(n):
                    Pj[e, f] = FP[e, f] + (dt * FP[e, f + 3] if f < 3 else 0.0)
            qj = q[r0 + j]
            qpp, qpv, qvv = 0.25 * dt ** 4 * qj, 0.5 * dt ** 3 * qj, dt * dt * qj
            for e in range(3):
                Pj[e, e] += qpp
                Pj[e, e + 3] += qpv
                Pj[e + 3, e] += qpv
                Pj[e + 3, e + 3] += qvv
            for b in range(n - 6):
                Pj[6 + b, 6 + b] += adt * qb[b]
            for e in range(n):
                for f in range(e + 1, n):
                    v_ = 0.5 * (Pj[e, f] + Pj[f, e])
                    Pj[e, f] = v_
                    Pj[f, e] = v_
            # 4. the measurement: h(p - v tau) and H
            tau = xj[6 + clock_pos] if clock_pos >= 0 else 0.0
            s0 = xj[0] - xj[3] * tau - ps[0]
            s1 = xj[1] - xj[4] * tau - ps[1]
            s2 = xj[2] - xj[5] * tau - ps[2]
            ux = s0 * Rs[0, 0] + s1 * Rs[1, 0] + s2 * Rs[2, 0]
            uy = s0 * Rs[0, 1] + s1 * Rs[1, 1] + s2 * Rs[2, 1]
            uz = s0 * Rs[0, 2] + s1 * Rs[1, 2] + s2 * Rs[2, 2]
            rho2 = ux * ux + uy * uy
            r2 = rho2 + uz * uz
            rho, r = np.sqrt(rho2), np.sqrt(r2)
            zh[0] = r
            az = np.arctan2(ux, uy)
            if az < 0.0:
                az += _TWO_PI
            if az >= _TWO_PI:
                az -= _TWO_PI
            zh[1] = az
            J[0, 0], J[0, 1], J[0, 2] = ux / r, uy / r, uz / r
            J[1, 0], J[1, 1], J[1, 2] = uy / rho2, -ux / rho2, 0.0
            if m == 3:
                zh[2] = np.arctan2(uz, rho)
                g_ = -uz / (r2 * rho)
                J[2, 0], J[2, 1], J[2, 2] = ux * g_, uy * g_, rho / r2
            for e in range(m):
                for f in range(n):
                    H[e, f] = 0.0
            for e in range(m):  # Hp = J R^T
                for f in range(3):
                    H[e, f] = J[e, 0] * Rs[f, 0] + J[e, 1] * Rs[f, 1] + J[e, 2] * Rs[f, 2]
            for b in range(polar_pos.size):
                H[polar_comp[b], 6 + polar_pos[b]] = 1.0
                zh[polar_comp[b]] += xj[6 + polar_pos[b]]
            if clock_pos >= 0:
                for e in range(m):
                    hv = H[e, 0] * xj[3] + H[e, 1] * xj[4] + H[e, 2] * xj[5]
                    for f in range(3):
                        H[e, 3 + f] = -H[e, f] * tau
                    H[e, 6 + clock_pos] = -hv
            if gain_pos >= 0:
                H[0, 6 + gain_pos] = zh[0] * 1e-6
                zh[0] += zh[0] * xj[6 + gain_pos] * 1e-6
            nu = nus[j]
            for e in range(m):
                d_ = z[a, e] - zh[e]
                if e > 0:  # wrap to (-pi, pi]
                    d_ = np.mod(d_ + np.pi, _TWO_PI) - np.pi
                    if d_ == -np.pi:
                        d_ = np.pi
                nu[e] = d_
            # S = H P H^T + R, K = P H^T S^-1
            for e in range(n):
                for f in range(m):
                    s_ = 0.0
                    for g in range(n):
                        s_ += Pj[e, g] * H[f, g]
                    PHt[e, f] = s_
            S = Ss[j]
            for e in range(m):
                for f in range(m):
                    s_ = 0.0
                    for g in range(n):
                        s_ += H[e, g] * PHt[g, f]
                    S[e, f] = s_
                S[e, e] += sig2[e]
            for e in range(m):
                for f in range(e + 1, m):
                    v_ = 0.5 * (S[e, f] + S[f, e])
                    S[e, f] = v_
                    S[f, e] = v_
            _inv_small(S, Si, m)
            for e in range(n):
                for f in range(m):
                    s_ = 0.0
                    for g in range(m):
                        s_ += PHt[e, g] * Si[g, f]
                    K[e, f] = s_
            for e in range(n):
                s_ = 0.0
                for f in range(m):
                    s_ += K[e, f] * nu[f]
                xj[e] += s_
            # Joseph form, (I - K H) P (I - K H)^T + K R K^T, expanded: with PHt = P H^T and
            # S = H P H^T + R it is P - K PHt^T - PHt K^T + K S K^T, for any K (O(n^2 m))
            for e in range(n):
                for g in range(m):
                    s_ = 0.0
                    for h in range(m):
                        s_ += K[e, h] * S[h, g]
                    T1[e, g] = s_  # K S
            for e in range(n):
                for f in range(e, n):
                    s_ = Pj[e, f]
                    for g in range(m):
                        s_ += -K[e, g] * PHt[f, g] - PHt[e, g] * K[f, g] + T1[e, g] * K[f, g]
                    FP[e, f] = s_
                    FP[f, e] = s_
            Pj[:, :] = FP
            s_ = 0.0
            for e in range(m):
                for f in range(m):
                    s_ += nu[e] * Si[e, f] * nu[f]
            nisj[j] = s_
            logl[j] = -0.5 * (s_ + np.log(_det_small(S, m)))
        # 5. mode probabilities and the mixture's NIS
        top = -np.inf
        for j in range(M):
            logl[j] += np.log(max(c[j], 1e-300))
            top = max(top, logl[j])
        tot = 0.0
        for j in range(M):
            logl[j] = np.exp(logl[j] - top)
            tot += logl[j]
        for j in range(M):
            mu[k, j] = logl[j] / tot
        nuc = np.zeros(m)
        Sc = np.zeros((m, m))
        for j in range(M):
            for e in range(m):
                nuc[e] += c[j] * nus[j, e]
        for j in range(M):
            for e in range(m):
                de = nus[j, e] - nuc[e]
                for f in range(m):
                    Sc[e, f] += c[j] * (Ss[j, e, f] + de * (nus[j, f] - nuc[f]))
        Sci = np.empty((m, m))
        _inv_small(Sc, Sci, m)
        s_ = 0.0
        for e in range(m):
            for f in range(m):
                s_ += nuc[e] * Sci[e, f] * nuc[f]
        nis_out[a] = s_
        for j in range(M):
            x[r0 + j] = x0[j]
            P[r0 + j] = P0[j]
            trow[r0 + j] = t[a]


if AVAILABLE:
    _det_small = njit(cache=True)(_det_small)
    _inv_small = njit(cache=True)(_inv_small)
    imm_step = njit(cache=True)(_imm_step)
else:  # pragma: no cover
    imm_step = None
