"""The augmented IMM-EKF compiled: its cycle (mix, predict, update) and its fusion of tracks.

:meth:`mudeca.bias.augmented.AugmentedEKF._imm_step` states the cycle in numpy,
vectorised over the tracks of one step (one sensor's plots).  A step holds few
tracks (a scan of a synchronous radar, one plot of a rotating one), so that
form spends its time in the overhead of some sixty small numpy calls per step.
:func:`imm_batch` is the same cycle, plot by plot in time order, compiled with
numba (:func:`compiled_update` drives it): the same equations in the same order
(the test compares the two to 1e-7):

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

The cycle works in buffers and writes a track back only when its NIS passes
the outlier gate; its sums over ``H``'s columns skip the ones that are zero
for the plot's sensor (exact zeros: the same sums).

:func:`fused_information` is :meth:`~mudeca.bias.augmented.AugmentedEKF._fused_information`
track by track (each track's bias marginal inverted by Cholesky).  Numba compiles
these on first use (about 10 s) and caches the machine code next to the module,
so later processes load it in a fraction of a second.  :data:`AVAILABLE` is false
when numba cannot be imported or ``MUDECA_NUMBA=0``; the estimator then runs the numpy
forms (one switch with the loop's kernels, :mod:`mudeca.tracker.compiled`).
"""

from __future__ import annotations

import numpy as np

from mudeca.bias.model import chi2_quantile
from mudeca.tracker import compiled
from mudeca.tracker.sensors import RANGE_GAIN, TIME

__all__ = ["AVAILABLE", "compiled_update", "fused_information", "imm_batch", "sensor_arrays"]

#: numba is there (and not switched off by ``MUDECA_NUMBA=0``; :mod:`mudeca.tracker.compiled`).
AVAILABLE = compiled.AVAILABLE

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


def _cycle(x, P, trow, q, mu, k, ta, za, m, Rs, ps, sig2, hcols, polar_pos, polar_comp,
           clock_pos, gain_pos, qb, gw, V, Vi, buf):  # pragma: no cover - compiled
    """One IMM cycle of track ``k`` with its plot ``za`` (time ``ta``); its NIS.

    The track's rows are left as they were: the new modes' states and
    covariances are in ``buf``'s ``x0``, ``P0`` and their probabilities in its
    ``logl`` (:func:`_imm_batch` writes them back when the NIS passes).
    ``hcols`` holds, ascending, the columns where the sensor's ``H`` may be
    nonzero (position, velocity with a clock state, its bias slots): the sums
    over ``H``'s columns skip the others, exact zeros, so the numbers are those
    of the full sums.
    """
    Pi, c, wm, x0, P0, nus, Ss, nisj, logl, H, dv, PHt, K, T1, Si, zh, J, nuc, Sc, Sci = buf
    n = x.shape[1]
    M = mu.shape[1]
    nh = hcols.size
    r0 = k * M
    dt = ta - trow[r0]
    adt = abs(dt)
    # 1. transition and mixing weights
    for l_ in range(M):
        nisj[l_] = np.exp(gw[l_] * adt)  # (nisj as scratch until step 4)
    for i in range(M):
        for j in range(M):
            s_ = 0.0
            for l_ in range(M):
                s_ += V[i, l_] * nisj[l_] * Vi[l_, j]
            Pi[i, j] = s_
    for j in range(M):
        s_ = 0.0
        for i in range(M):
            s_ += Pi[i, j] * mu[k, i]
        c[j] = s_
    for i in range(M):
        for j in range(M):
            wm[i, j] = Pi[i, j] * mu[k, i] / max(c[j], 1e-300)
    # 2. mixed means and covariances (the sums over the modes i in order, row by row)
    for j in range(M):
        for e in range(n):
            s_ = 0.0
            for i in range(M):
                s_ += wm[i, j] * x[r0 + i, e]
            x0[j, e] = s_
    for j in range(M):
        Pj = P0[j]
        for i in range(M):
            w_ = wm[i, j]
            Pr = P[r0 + i]
            if i == 0:
                for e in range(n):
                    for f in range(n):
                        Pj[e, f] = 0.0 + w_ * Pr[e, f]
            else:
                for e in range(n):
                    for f in range(n):
                        Pj[e, f] += w_ * Pr[e, f]
        for i in range(M):
            w_ = wm[i, j]
            for f in range(n):
                dv[f] = x[r0 + i, f] - x0[j, f]
            for e in range(n):
                wd = w_ * dv[e]
                for f in range(n):
                    Pj[e, f] += wd * dv[f]
    for j in range(M):
        xj = x0[j]
        Pj = P0[j]
        # 3. predict: x = F x, P = F P F^T + Q (in place: rows e < 3 gain dt * row e + 3,
        # then columns f < 3 dt * column f + 3)
        for e in range(3):
            xj[e] += dt * xj[e + 3]
        for e in range(3):
            for f in range(n):
                Pj[e, f] += dt * Pj[e + 3, f]
        for e in range(n):
            for f in range(3):
                Pj[e, f] += dt * Pj[e, f + 3]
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
            for gi in range(nh):
                H[e, hcols[gi]] = 0.0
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
            d_ = za[e] - zh[e]
            if e > 0:  # wrap to (-pi, pi]
                d_ = np.mod(d_ + np.pi, _TWO_PI) - np.pi
                if d_ == -np.pi:
                    d_ = np.pi
            nu[e] = d_
        # S = H P H^T + R, K = P H^T S^-1, over H's columns hcols; P H^T, K and K S are
        # kept transposed, (m, n), so that the loops over the state run along rows
        # (P is symmetric: (P H^T)^T[f, e] = sum_g H[f, g] P[g, e], the same products)
        for f in range(m):
            for e in range(n):
                PHt[f, e] = 0.0
            for gi in range(nh):
                g = hcols[gi]
                h_ = H[f, g]
                for e in range(n):
                    PHt[f, e] += Pj[g, e] * h_
        S = Ss[j]
        for e in range(m):
            for f in range(m):
                s_ = 0.0
                for gi in range(nh):
                    g = hcols[gi]
                    s_ += H[e, g] * PHt[f, g]
                S[e, f] = s_
            S[e, e] += sig2[e]
        for e in range(m):
            for f in range(e + 1, m):
                v_ = 0.5 * (S[e, f] + S[f, e])
                S[e, f] = v_
                S[f, e] = v_
        _inv_small(S, Si, m)
        for f in range(m):  # (the sums over g written out: m is 2 or 3)
            s0, s1 = Si[0, f], Si[1, f]
            if m == 3:
                s2 = Si[2, f]
                for e in range(n):
                    K[f, e] = ((0.0 + PHt[0, e] * s0) + PHt[1, e] * s1) + PHt[2, e] * s2
            else:
                for e in range(n):
                    K[f, e] = (0.0 + PHt[0, e] * s0) + PHt[1, e] * s1
        for e in range(n):
            s_ = 0.0
            for f in range(m):
                s_ += K[f, e] * nu[f]
            xj[e] += s_
        # Joseph form, (I - K H) P (I - K H)^T + K R K^T, expanded: with PHt = P H^T and
        # S = H P H^T + R it is P - K PHt^T - PHt K^T + K S K^T, for any K (O(n^2 m));
        # in place, row by row (entry e, f >= e reads only itself of P), then mirrored
        for g in range(m):  # (K S)^T
            s0, s1 = S[0, g], S[1, g]
            if m == 3:
                s2 = S[2, g]
                for e in range(n):
                    T1[g, e] = ((0.0 + K[0, e] * s0) + K[1, e] * s1) + K[2, e] * s2
            else:
                for e in range(n):
                    T1[g, e] = (0.0 + K[0, e] * s0) + K[1, e] * s1
        # (entry by entry the terms of g = 0, 1 (, 2) in turn, as row-by-row sweeps add them)
        for e in range(n):
            a0, b0, c0 = -K[0, e], PHt[0, e], T1[0, e]
            a1, b1, c1 = -K[1, e], PHt[1, e], T1[1, e]
            if m == 3:
                a2, b2, c2 = -K[2, e], PHt[2, e], T1[2, e]
                for f in range(e, n):
                    v_ = Pj[e, f] + (a0 * PHt[0, f] - b0 * K[0, f] + c0 * K[0, f])
                    v_ = v_ + (a1 * PHt[1, f] - b1 * K[1, f] + c1 * K[1, f])
                    v_ = v_ + (a2 * PHt[2, f] - b2 * K[2, f] + c2 * K[2, f])
                    Pj[e, f] = v_
                    Pj[f, e] = v_
            else:
                for f in range(e, n):
                    v_ = Pj[e, f] + (a0 * PHt[0, f] - b0 * K[0, f] + c0 * K[0, f])
                    v_ = v_ + (a1 * PHt[1, f] - b1 * K[1, f] + c1 * K[1, f])
                    Pj[e, f] = v_
                    Pj[f, e] = v_
        s_ = 0.0
        for e in range(m):
            for f in range(m):
                s_ += nu[e] * Si[e, f] * nu[f]
        nisj[j] = s_
        logl[j] = -0.5 * (s_ + np.log(_det_small(S, m)))
    # 5. mode probabilities (into logl) and the mixture's NIS
    top = -np.inf
    for j in range(M):
        logl[j] += np.log(max(c[j], 1e-300))
        top = max(top, logl[j])
    tot = 0.0
    for j in range(M):
        logl[j] = np.exp(logl[j] - top)
        tot += logl[j]
    for j in range(M):
        logl[j] = logl[j] / tot
    for e in range(m):
        nuc[e] = 0.0
        for f in range(m):
            Sc[e, f] = 0.0
    for j in range(M):
        for e in range(m):
            nuc[e] += c[j] * nus[j, e]
    for j in range(M):
        for e in range(m):
            de = nus[j, e] - nuc[e]
            for f in range(m):
                Sc[e, f] += c[j] * (Ss[j, e, f] + de * (nus[j, f] - nuc[f]))
    _inv_small(Sc, Sci, m)
    s_ = 0.0
    for e in range(m):
        for f in range(m):
            s_ += nuc[e] * Sci[e, f] * nuc[f]
    return s_


def _buffers(M, n):  # pragma: no cover - compiled
    m = 3  # (room for a 3-D radar; a 2-D one uses the first two rows)
    return (np.empty((M, M)), np.empty(M), np.empty((M, M)), np.empty((M, n)),
            np.empty((M, n, n)), np.empty((M, m)), np.empty((M, m, m)), np.empty(M),
            np.empty(M), np.zeros((m, n)), np.empty(n), np.empty((m, n)),
            np.empty((m, n)), np.empty((m, n)), np.empty((m, m)), np.empty(m),
            np.empty((m, 3)), np.empty(m), np.empty((m, m)), np.empty((m, m)))


def _imm_batch(x, P, trow, q, mu, tracks, sens, t, z, ms, Rs, ps, sig2, hcols, n_hcols,
               polar_pos, polar_comp, n_polar, clock_pos, gain_pos, thr, qb, gw, V, Vi, nis_out,
               ok_out):  # pragma: no cover - compiled
    M, n = mu.shape[1], x.shape[1]
    buf = _buffers(M, n)
    x0, P0, mu_new = buf[3], buf[4], buf[8]
    for a in range(tracks.size):
        k, s = tracks[a], sens[a]
        nis = _cycle(x, P, trow, q, mu, k, t[a], z[a], ms[s], Rs[s], ps[s], sig2[s],
                     hcols[s, :n_hcols[s]], polar_pos[s, :n_polar[s]],
                     polar_comp[s, :n_polar[s]], clock_pos[s], gain_pos[s], qb, gw, V, Vi, buf)
        nis_out[a] = nis
        ok_out[a] = nis <= thr[s]
        if ok_out[a]:  # (gated out: the track stays as it was)
            r0 = k * M
            for j in range(M):
                for e in range(n):
                    x[r0 + j, e] = x0[j, e]
                    for f in range(n):
                        P[r0 + j, e, f] = P0[j, e, f]
                trow[r0 + j] = t[a]
                mu[k, j] = mu_new[j]


def _fused_information(x, P, mu, t, t0, b0, p0, qb, now, H, g):  # pragma: no cover
    K, M = mu.shape
    p = p0.size
    m = np.empty(p)
    C = np.empty((p, p))
    L = np.empty((p, p))
    Ci = np.empty((p, p))
    for a in range(p):
        g[a] = 0.0
        for b in range(p):
            H[a, b] = 0.0
    for k in range(K):
        r0 = k * M
        for a in range(p):  # the modes' moment-matched mixture of the bias block
            s_ = 0.0
            for j in range(M):
                s_ += mu[k, j] * x[r0 + j, 6 + a]
            m[a] = s_
        for a in range(p):
            for b in range(p):
                s_ = 0.0
                for j in range(M):
                    s_ += mu[k, j] * (P[r0 + j, 6 + a, 6 + b] + (x[r0 + j, 6 + a] - m[a])
                                      * (x[r0 + j, 6 + b] - m[b]))
                C[a, b] = s_
        dt = abs(now - t[r0])
        for a in range(p):
            C[a, a] += dt * qb[a]
        # C^-1 by Cholesky (C = L L^T), then I_k = C^-1 - P0^-1, i_k = C^-1 m - P0^-1 b0
        for a in range(p):
            for b in range(a + 1):
                s_ = C[a, b]
                for c in range(b):
                    s_ -= L[a, c] * L[b, c]
                L[a, b] = np.sqrt(s_) if a == b else s_ / L[b, b]
            for b in range(a + 1, p):
                L[a, b] = 0.0
        for col in range(p):  # solve L L^T ci = e_col
            for a in range(p):
                s_ = 1.0 if a == col else 0.0
                for c in range(a):
                    s_ -= L[a, c] * Ci[c, col]
                Ci[a, col] = s_ / L[a, a]
            for a in range(p - 1, -1, -1):
                s_ = Ci[a, col]
                for c in range(a + 1, p):
                    s_ -= L[c, a] * Ci[c, col]
                Ci[a, col] = s_ / L[a, a]
        d0 = abs(now - t0[k])
        for a in range(p):
            i0 = 1.0 / (p0[a] + d0 * qb[a])
            s_ = 0.0
            for b in range(p):
                H[a, b] += Ci[a, b]
                s_ += Ci[a, b] * m[b]
            H[a, a] -= i0
            g[a] += s_ - i0 * b0[k, a]


if AVAILABLE:
    fused_information = compiled.jit(_fused_information)
    _det_small = compiled.jit(_det_small)
    _inv_small = compiled.jit(_inv_small)
    _cycle = compiled.jit(_cycle)
    _buffers = compiled.jit(_buffers)
    imm_batch = compiled.jit(_imm_batch)
else:  # pragma: no cover
    imm_batch = fused_information = None


def sensor_arrays(ekf) -> tuple:
    """Every sensor's parameters for :func:`imm_batch` (an ``AugmentedEKF``'s)."""
    S = len(ekf.sensors)
    pos = np.full((S, 3), -1, np.int64)
    cmp_ = np.zeros((S, 3), np.int64)
    n_pol = np.zeros(S, np.int64)
    clock = np.full(S, -1, np.int64)
    gain = np.full(S, -1, np.int64)
    sig2 = np.ones((S, 3))
    thr = np.full(S, np.inf)
    hcols = np.zeros((S, ekf.dim), np.int64)
    n_h = np.zeros(S, np.int64)
    for k, sen in enumerate(ekf.sensors):
        cols = ekf._cols[k]
        comp = ekf._comp[cols]
        pol = comp < 3
        n_pol[k] = int(pol.sum())
        pos[k, : n_pol[k]], cmp_[k, : n_pol[k]] = cols[pol], comp[pol]
        if np.any(comp == TIME):
            clock[k] = cols[comp == TIME][0]
        if np.any(comp == RANGE_GAIN):
            gain[k] = cols[comp == RANGE_GAIN][0]
        m = sen.n_components
        sig2[k, :m] = np.asarray(sen.sigma[:m], float) ** 2
        if ekf.outlier_probability is not None:
            thr[k] = chi2_quantile(ekf.outlier_probability, m)
        # H's columns that may be nonzero, ascending: p (and v with a clock), the bias slots
        h = np.concatenate([np.arange(6 if clock[k] >= 0 else 3),
                            6 + np.union1d(pos[k, : n_pol[k]], [c for c in (clock[k], gain[k])
                                                                if c >= 0])]).astype(np.int64)
        n_h[k] = h.size
        hcols[k, : h.size] = h
    ms = np.array([sen.n_components for sen in ekf.sensors], np.int64)
    Rs = np.ascontiguousarray([sen.rotation for sen in ekf.sensors], dtype=float)
    ps = np.ascontiguousarray([sen.position for sen in ekf.sensors], dtype=float)
    return ms, Rs, ps, sig2, hcols, n_h, pos, cmp_, n_pol, clock, gain, thr


def compiled_update(ekf, plots, labels, order) -> None:
    """``AugmentedEKF.update``'s filtering of ``ekf``, one compiled pass per block of its drift
    monitor (:func:`imm_batch`: each plot in time order, gated out as ``update`` does);
    the same numbers as the numpy cycle to rounding.

    Parameters
    ----------
    ekf : AugmentedEKF
    plots : PlotArrays
        The batch's plots.
    labels : ndarray of int
        Their labels.
    order : ndarray of int
        The plots to run, those with a label, in their processing order (by time, sensor,
        label).
    """
    if ekf._sens is None:
        ekf._sens = sensor_arrays(ekf)
    ms, Rs, ps, sig2, hcols, n_h, pos, cmp_, n_pol, clock, gain, thr = ekf._sens
    t_all = plots.time[order]
    pieces = [order]
    if ekf.monitor is not None:
        ekf._block_edge(float(t_all[0]))
        mon = ekf.monitor
        if mon.block_index(float(t_all[-1])) != mon.block_index(float(t_all[0])):  # (sorted)
            cuts = np.flatnonzero(np.diff(mon.block_of(t_all)))
            pieces = np.split(order, cuts + 1)
    w, V, Vi = ekf._gen
    for j, piece in enumerate(pieces):
        if j and ekf.monitor is not None:
            ekf._block_edge(float(plots.time[piece[0]]))
        lab = labels[piece]
        tracks = np.searchsorted(ekf._labels, lab)  # (the labels are sorted)
        new = (ekf._labels[np.minimum(tracks, ekf._labels.size - 1)] != lab
               if ekf._labels.size else np.ones(lab.size, dtype=bool))
        ii = piece
        if new.any():  # a filter starts at its first plot
            _, first = np.unique(lab[new], return_index=True)
            first = np.flatnonzero(new)[first]
            ekf._add(lab[first], plots.take(piece[first]))
            rest = np.ones(piece.size, dtype=bool)
            rest[first] = False
            ii = piece[rest]
            tracks = np.searchsorted(ekf._labels, lab[rest])
        if ii.size:
            s_i = plots.sensor[ii].astype(np.int64)
            t_i = plots.time[ii]
            nis = np.empty(ii.size)
            ok = np.empty(ii.size, dtype=np.bool_)
            imm_batch(ekf.x, ekf.P, ekf.t, ekf.q, ekf.mu, tracks.astype(np.int64, copy=False),
                      s_i, t_i, np.ascontiguousarray(plots.z[ii]),
                      ms, Rs, ps, sig2, hcols, n_h, pos, cmp_, n_pol, clock, gain, thr, ekf._qb,
                      w, V, Vi, nis, ok)
            ekf.rejected += int(np.count_nonzero(~ok))
            ekf._nis.append(nis[ok])
            ekf._nis_m.append(ms[s_i[ok]])
            ekf._nis_t.append(t_i[ok])
        ekf._snap_t = float(plots.time[piece[-1]])
    t_max = float(t_all[-1])
    ekf._t_last = t_max if np.isnan(ekf._t_last) else max(ekf._t_last, t_max)
