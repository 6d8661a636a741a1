"""A compiled (numba) kernel of a rotating radar's sector gate: :func:`sector_gate`.

The same computation as :func:`~mudeca.tracker.sectors.sector_pairs` followed by
:func:`~mudeca.tracker.sectors.pair_nis` (the numpy reference, which documents the
model), fused into one pass over the tracks and their candidate plots: the closed
loop gates a sector of a few dozen plots against a hundred tracks about a
thousand times per hour of data, where numpy spends its time on the per-call
overhead of small arrays, not on arithmetic.  Pairs whose NIS is certainly above
the gate are left out before their NIS (:func:`sector_gate`): most candidate
pairs of a sector are a clutter plot's tentative track against a plot far away.

The arithmetic follows the numpy path operation for operation; only the
sums inside the small matrix products (sensor frame, ``H P H^T``, the NIS)
may round differently (BLAS may fuse multiply-adds), i.e. in the last bits.
``tests/test_sector_kernel.py`` checks the kernel against the reference.

Without numba (or with ``MUDECA_NUMBA=0`` in the environment) the loop runs the
numpy path (:mod:`mudeca.tracker.compiled`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.beams import TWO_PI, BeamSweep
from mudeca.tracker.compiled import AVAILABLE, jit
from mudeca.tracker.sensors import Sensor
from mudeca.tracker.tracks import TrackTable

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = ["AVAILABLE", "SKIP_FACTOR", "predict_update", "sector_gate"]

#: The sector gate leaves out a pair whose squared innovation of one component exceeds
#: this many times ``gamma`` bounds of its ``S_cc`` (the NIS is then above ``gamma``; the
#: 1 % is room for rounding, which moves a NIS by some 1e-12 of itself; see
#: :func:`sector_gate`).
SKIP_FACTOR = 1.01

#: Rounding allowance (rad) of the sector gate's test of a track's gate against the arc
#: of the sector's plots, far above the rounding of the angles involved.
ARC_SLACK = 1e-9



def _wrap_diff(d: float) -> float:
    """:func:`~mudeca.tracker.measurement.wrap_angle_inplace` of one difference."""
    if d > math.pi:
        d -= TWO_PI
    if d <= -math.pi:
        d += TWO_PI
    if d > math.pi or d <= -math.pi:
        w = ((d + math.pi) % TWO_PI) - math.pi
        d = math.pi if w == -math.pi else w
    return d


def _wrap_angle(d: float) -> float:
    """:func:`~mudeca.tracker.measurement.wrap_angle` of one angle (``mod`` by branches)."""
    y = d + math.pi
    if 0.0 <= y < TWO_PI:
        pass  # numpy's mod leaves it
    elif TWO_PI <= y < 2.0 * TWO_PI:
        y -= TWO_PI  # exact (Sterbenz), as fmod
    elif -TWO_PI <= y < 0.0:
        y += TWO_PI  # fmod's y, then numpy's + 2 pi
    else:
        y = y % TWO_PI
    w = y - math.pi
    return math.pi if w == -math.pi else w


def _wrap_azimuth(a: float) -> float:
    """:func:`~mudeca.tracker.measurement.wrap_azimuth_inplace` of one azimuth."""
    if a < 0.0:
        a += TWO_PI
    if a >= TWO_PI:
        a -= TWO_PI
    return a


def _cv_transition(x, P, i, dt, Pn):  # pragma: no cover - compiled
    """Row ``i`` moved on by ``dt`` with constant velocity: ``x = F x``, ``P = F P F^T`` (the
    caller adds its process noise); ``Pn`` a 3 x 3 buffer."""
    for c in range(3):
        x[i, c] += dt * x[i, c + 3]
    for c in range(3):
        for e in range(3):
            Pn[c, e] = P[i, c, e] + (dt * (P[i, c, e + 3] + P[i, e, c + 3])
                                     + (dt * dt) * P[i, c + 3, e + 3])
    for c in range(3):
        for e in range(3):
            P[i, c, e + 3] += dt * P[i, c + 3, e + 3]
    for c in range(3):
        for e in range(3):
            P[i, c, e] = Pn[c, e]
            P[i, c + 3, e] = P[i, e, c + 3]


def _polar_model(q, pos, rot, m, u, J, Hp):  # pragma: no cover - compiled
    """The radar's view of the common-frame position ``q``: ``u = R^T (q - p)`` into ``u``,
    ``J = dh/du`` into ``J`` and ``Hp = J R^T`` (its first ``m`` rows) into ``Hp``; returns
    the range and the horizontal range ``(r, rho)``."""
    for jj in range(3):
        u[jj] = 0.0
    for c in range(3):
        d = q[c] - pos[c]
        for jj in range(3):
            u[jj] += d * rot[c, jj]
    rho2 = u[0] * u[0] + u[1] * u[1]
    r2 = rho2 + u[2] * u[2]
    rho, r = math.sqrt(rho2), math.sqrt(r2)
    _jacobian(u, rho2, r2, rho, r, rot, m, J, Hp)
    return r, rho


def _jacobian(u, rho2, r2, rho, r, rot, m, J, Hp):  # pragma: no cover - compiled
    """:func:`_polar_model`'s ``J`` and ``Hp`` of its ``u`` (``rho2``, ``r2`` its squared
    horizontal range and range, ``rho``, ``r`` their square roots)."""
    for c in range(3):
        J[0, c] = u[c] / r
    J[1, 0] = u[1] / rho2
    J[1, 1] = -u[0] / rho2
    J[1, 2] = 0.0
    g = -u[2] / (r2 * rho)
    J[2, 0] = u[0] * g
    J[2, 1] = u[1] * g
    J[2, 2] = rho / r2
    for c in range(m):
        for e in range(3):
            Hp[c, e] = (J[c, 0] * rot[e, 0] + J[c, 1] * rot[e, 1]) + J[c, 2] * rot[e, 2]


def _innovation_cov(Hp, P, noise, m, HP, S):  # pragma: no cover - compiled
    """``S = Hp P Hp^T + noise`` (``P``'s position block), symmetrised, into ``S``; ``HP``
    a buffer."""
    for c in range(m):
        for e in range(3):
            HP[c, e] = (Hp[c, 0] * P[0, e] + Hp[c, 1] * P[1, e]) + Hp[c, 2] * P[2, e]
    for c in range(m):
        for e in range(m):
            S[c, e] = ((HP[c, 0] * Hp[e, 0] + HP[c, 1] * Hp[e, 1]) + HP[c, 2] * Hp[e, 2]) \
                + noise[c, e]
    for c in range(m):
        for e in range(c + 1, m):
            S[c, e] = S[e, c] = 0.5 * (S[c, e] + S[e, c])


def _gate(x, P, t_state, pos, rot, period, t0, psi, ptime, paz, z, noise,
          t_hi, gamma, accel, margin):  # pragma: no cover - compiled
    nt, npl, m = x.shape[0], ptime.shape[0], z.shape[1]
    seen_as = np.empty((nt, 2))
    q = accel * accel
    sg = math.sqrt(gamma)
    cap = min(nt * npl, 16 * npl + 64)  # (grown when the pairs need more)
    rows = np.empty(cap, dtype=np.intp)
    cols = np.empty(cap, dtype=np.intp)
    nis = np.empty(cap)
    u = np.empty(3)
    Ppp = np.empty((3, 3))
    qp = np.empty(3)
    J = np.zeros((3, 3))
    Hp = np.empty((3, 3))
    HP = np.empty((3, 3))
    S = np.empty((3, 3))
    Si = np.empty((3, 3))
    nu = np.empty(3)
    d3 = np.empty(3)
    far = SKIP_FACTOR * gamma  # the pre-tests' threshold (see sector_gate)
    # the plots' arc [lo, hi] about paz[0] (a track whose gate misses it has no pair)
    lo = hi = 0.0
    for j in range(npl):
        o = _wrap_angle(paz[j] - paz[0])
        lo, hi = min(lo, o), max(hi, o)
    arc = npl > 0 and hi - lo < math.pi
    na = ne = 0.0  # (the angle innovations of the pre-tests)
    k = 0
    for i in range(nt):
        dt = t_hi - t_state[i]
        tr = ((P[i, 0, 0] + P[i, 1, 1]) + P[i, 2, 2]) \
            + dt * dt * ((P[i, 3, 3] + P[i, 4, 4]) + P[i, 5, 5]) \
            + 2.0 * dt * ((P[i, 0, 3] + P[i, 1, 4]) + P[i, 2, 5])
        sigma = math.sqrt(max(tr, 0.0) + q * math.pow(abs(dt), 3.0))
        tc = t_state[i]
        r = a = half = 0.0
        still = x[i, 3] == 0.0 and x[i, 4] == 0.0 and x[i, 5] == 0.0
        for it in range(3):
            for j in range(3):
                u[j] = 0.0
            for c in range(3):
                d = (x[i, c] + (tc - t_state[i]) * x[i, c + 3]) - pos[c]
                for j in range(3):
                    u[j] += d * rot[c, j]
            r = math.sqrt((u[0] * u[0] + u[1] * u[1]) + u[2] * u[2])
            a = _wrap_azimuth(math.atan2(u[0], u[1]))
            if it == 0:
                half = min(sg * sigma / max(r, 1.0) + margin, math.pi)
            before = t_hi + period * half / TWO_PI
            frac = (a + psi) / TWO_PI
            tc = t0 + period * (frac + math.floor((before - t0) / period - frac))
            if still and math.isfinite(tc - t_state[i]):
                break  # (a track at rest: the same position at any time)
        seen_as[i, 0] = r
        seen_as[i, 1] = a
        if arc and half < 3.0:
            o = _wrap_angle(a - paz[0])
            if not lo <= o <= hi:
                gap = min((lo - o) % TWO_PI, (o - hi) % TWO_PI)
                if gap > half + ARC_SLACK:
                    continue  # (each plot's azimuth test fails)
        for j in range(npl):
            w = _wrap_angle(paz[j] - a)
            if not abs(w) <= half:
                continue
            # the track predicted to the plot's time (continuous white noise)
            dt = ptime[j] - t_state[i]
            adt = abs(dt)
            qpp = ((4.0 / 3.0) * adt * (dt * dt)) * (q * 0.25)
            for c in range(3):
                qp[c] = x[i, c] + dt * x[i, c + 3]
            # the pre-tests (see sector_gate): NIS >= nu_c^2 / S_cc for each component c;
            # S_rr = d^T Ppp d / r^2 + noise_rr (d = q - p), at most tr(Ppp) + noise_rr,
            # and the angles' S_cc at most tr(Ppp) |h_c|^2 + noise_cc, |h_c|^2 = 1 / rho^2,
            # 1 / r^2
            for jj in range(3):
                u[jj] = 0.0
                d3[jj] = qp[jj] - pos[jj]
            for c in range(3):
                for jj in range(3):
                    u[jj] += d3[c] * rot[c, jj]
            rho2 = u[0] * u[0] + u[1] * u[1]
            r2 = rho2 + u[2] * u[2]
            trp = 3.0 * qpp
            for c in range(3):
                trp += P[i, c, c] + dt * (2.0 * P[i, c, c + 3] + dt * P[i, c + 3, c + 3])
            nr = z[j, 0] - math.sqrt(r2)
            if rho2 > 0.0 and nr * nr > far * (trp + noise[0, 0]):
                continue  # NIS > gamma for certain: not a pair (else degenerate or near)
            for c in range(3):
                for e in range(3):
                    Ppp[c, e] = P[i, c, e] + (dt * (P[i, c, e + 3] + P[i, e, c + 3])
                                              + (dt * dt) * P[i, c + 3, e + 3])
                Ppp[c, c] += qpp
            if rho2 > 0.0:  # (else degenerate: the full NIS decides)
                srr = 0.0
                for c in range(3):
                    srr += d3[c] * ((Ppp[c, 0] * d3[0] + Ppp[c, 1] * d3[1]) + Ppp[c, 2] * d3[2])
                if nr * nr > far * (srr / r2 + noise[0, 0]):
                    continue
                trp = (Ppp[0, 0] + Ppp[1, 1]) + Ppp[2, 2]
                na = _wrap_diff(z[j, 1] - _wrap_azimuth(math.atan2(u[0], u[1])))
                if na * na > far * (trp / rho2 + noise[1, 1]):
                    continue
                if m == 3:
                    ne = z[j, 2] - math.atan2(u[2], math.sqrt(rho2))
                    if ne * ne > far * (trp / r2 + noise[2, 2]):
                        continue
            if k == rows.shape[0]:  # room for twice as many pairs
                grown = min(2 * k, nt * npl)
                rows2, cols2, nis2 = (np.empty(grown, dtype=np.intp),
                                      np.empty(grown, dtype=np.intp), np.empty(grown))
                rows2[:k], cols2[:k], nis2[:k] = rows, cols, nis
                rows, cols, nis = rows2, cols2, nis2
            rows[k] = i
            cols[k] = j
            if rho2 > 0.0:  # u and the innovation as the pre-tests have them
                _jacobian(u, rho2, r2, math.sqrt(rho2), math.sqrt(r2), rot, m, J, Hp)
                nu[0] = nr
                nu[1] = na
                if m == 3:
                    nu[2] = ne
            else:
                r, rho = _polar_model(qp, pos, rot, m, u, J, Hp)
                nu[0] = z[j, 0] - r
                nu[1] = _wrap_diff(z[j, 1] - _wrap_azimuth(math.atan2(u[0], u[1])))
                if m == 3:
                    nu[2] = z[j, 2] - math.atan2(u[2], rho)
            _innovation_cov(Hp, Ppp, noise, m, HP, S)  # S = Hp Ppp Hp^T + noise
            _inverse(S, Si, m)
            acc = 0.0
            for c in range(m):
                for e in range(m):
                    acc += nu[c] * Si[c, e] * nu[e]
            nis[k] = acc
            k += 1
    return rows[:k], cols[:k], nis[:k], seen_as


def _predict_update(x, P, t, rows, times, z, pos, rot, noise, accel):  # pragma: no cover
    m = z.shape[1]
    var = accel * accel
    u = np.empty(3)
    J = np.zeros((3, 3))
    Hp = np.empty((3, 3))
    HP = np.empty((3, 3))
    S = np.empty((3, 3))
    Si = np.empty((3, 3))
    nu = np.empty(3)
    Pn = np.empty((3, 3))
    for k in range(rows.size):
        i = rows[k]
        dt = times[k] - t[i]
        # predict (BatchEKF.predict, continuous white noise)
        _cv_transition(x, P, i, dt, Pn)
        adt = abs(dt)
        q0 = (4.0 / 3.0) * adt * (dt * dt)
        q1 = dt * adt
        for c in range(3):
            P[i, c, c] += q0 * (var * 0.25)
            P[i, c, c + 3] += q1 * (var * 0.5)
            P[i, c + 3, c] += q1 * (var * 0.5)
            P[i, c + 3, c + 3] += adt * (var * 1.0)
        t[i] = times[k]
        # measurement prediction (predicted_measurements)
        r, rho = _polar_model(x[i, :3], pos, rot, m, u, J, Hp)
        _innovation_cov(Hp, P[i], noise, m, HP, S)
        _inverse(S, Si, m)
        nu[0] = z[k, 0] - r
        nu[1] = _wrap_diff(z[k, 1] - _wrap_azimuth(math.atan2(u[0], u[1])))
        if m == 3:
            nu[2] = z[k, 2] - math.atan2(u[2], rho)
        _kalman_update(x, P, i, nu, Hp, S, Si, m)


def _kalman_update(x, P, i, nu, Hp, S, Si, m):  # pragma: no cover - compiled
    """:meth:`BatchEKF.update <mudeca.tracker.ekf.BatchEKF.update>` of row ``i``:
    ``K = P H^T S^-1``, ``x += K nu``, ``P -= K S K^T``, symmetrised."""
    PHt = np.empty((6, 3))
    K = np.empty((6, 3))
    KS = np.empty((6, 3))
    Pn = np.empty((6, 6))
    for a in range(6):
        for c in range(m):
            PHt[a, c] = (P[i, a, 0] * Hp[c, 0] + P[i, a, 1] * Hp[c, 1]) + P[i, a, 2] * Hp[c, 2]
    for a in range(6):
        for c in range(m):
            acc = 0.0
            for e in range(m):
                acc += PHt[a, e] * Si[e, c]
            K[a, c] = acc
    for a in range(6):
        acc = 0.0
        for c in range(m):
            acc += K[a, c] * nu[c]
        x[i, a] += acc
    for a in range(6):
        for c in range(m):
            acc = 0.0
            for e in range(m):
                acc += K[a, e] * S[e, c]
            KS[a, c] = acc
    for a in range(6):
        for b in range(6):
            acc = 0.0
            for c in range(m):
                acc += KS[a, c] * K[b, c]
            Pn[a, b] = P[i, a, b] - acc
    for a in range(6):
        for b in range(6):
            P[i, a, b] = 0.5 * (Pn[a, b] + Pn[b, a])


def _inverse(S, Si, m):  # pragma: no cover - compiled
    """``_inv_sym`` of one ``m x m`` matrix into ``Si``."""
    if m == 2:
        det = S[0, 0] * S[1, 1] - S[0, 1] * S[0, 1]
        Si[0, 0] = S[1, 1] / det
        Si[1, 1] = S[0, 0] / det
        Si[0, 1] = Si[1, 0] = -S[0, 1] / det
    else:
        sa, sb, sc = S[0, 0], S[0, 1], S[0, 2]
        sd, se, sf = S[1, 1], S[1, 2], S[2, 2]
        A = sd * sf - se * se
        B = sc * se - sb * sf
        C = sb * se - sc * sd
        det = (sa * A + sb * B) + sc * C
        Si[0, 0] = A / det
        Si[0, 1] = Si[1, 0] = B / det
        Si[0, 2] = Si[2, 0] = C / det
        Si[1, 1] = (sa * sf - sc * sc) / det
        Si[1, 2] = Si[2, 1] = (sb * sc - sa * se) / det
        Si[2, 2] = (sa * sd - sb * sb) / det


_wrap_diff = jit(_wrap_diff)
_cv_transition = jit(_cv_transition)
_jacobian = jit(_jacobian)
_polar_model = jit(_polar_model)
_innovation_cov = jit(_innovation_cov)
_wrap_azimuth = jit(_wrap_azimuth)
_wrap_angle = jit(_wrap_angle)
_inverse = jit(_inverse)
_kalman_update = jit(_kalman_update)
_gate = jit(_gate)
_predict_update = jit(_predict_update)


def sector_gate(
    tracks: TrackTable, sweep: BeamSweep, s: int, sensor: Sensor, time: Array,
    azimuth: Array, z: Array, t_hi: float, gamma: float, accel: float, margin: float, noise: Array,
) -> tuple[IntArray, IntArray, Array, Array]:
    """:func:`~mudeca.tracker.sectors.sector_pairs` and
    :func:`~mudeca.tracker.sectors.pair_nis` of a sector in one compiled pass, less
    the pairs whose NIS is certainly above ``gamma``.

    A pair is left out, before its NIS, when one component ``c`` of its innovation
    alone puts it out of the gate: ``nu_c^2 > SKIP_FACTOR * gamma * b_c``, since
    ``nu^T S^-1 nu >= nu_c^2 / S_cc`` for a positive definite ``S``, with ``b_c``
    ``S_cc`` itself for the range (``d^T P_pos d / r^2 + noise_rr``, ``d`` the
    radar-to-track vector) and a bound of it for the angles
    (``tr(P_pos) |h_c|^2 + noise_cc``, ``h_c`` the row of the position Jacobian,
    ``|h_c|^2 = 1 / rho^2, 1 / r^2``); the factor leaves room for rounding.  So is
    every pair of a track whose gate misses the arc of the sector's plots.  The NIS
    of the pairs kept, and which of them gate, are the reference's: callers use the
    pairs within ``gamma``.
    A track at rest (zero velocity) is seen where it is: its crossing needs no
    refinement.

    Parameters
    ----------
    tracks, sweep, s, sensor, time, azimuth, t_hi, gamma, accel, margin
        As :func:`~mudeca.tracker.sectors.sector_pairs`.
    z : ndarray, shape (P, m)
        The compensated plots, m and rad.
    noise : ndarray, shape (m, m)
        As :func:`~mudeca.tracker.sectors.pair_nis`.

    Returns
    -------
    rows, cols : ndarray of int
        The pairs, by track row then plot: those of ``sector_pairs`` but the ones
        certainly outside ``gamma``.
    nis : ndarray
        Their NIS.
    seen_as : ndarray, shape (T, 2)
        Range and azimuth of every track at its crossing (m, rad).
    """
    if not AVAILABLE:  # pragma: no cover
        raise RuntimeError("numba is not available")
    t0, psi = sweep.beam_phase(s)
    zz = np.ascontiguousarray(z, dtype=float)
    return _gate(np.ascontiguousarray(tracks.x), np.ascontiguousarray(tracks.P),
                 np.ascontiguousarray(tracks.t), np.asarray(sensor.position, dtype=float),
                 np.ascontiguousarray(sensor.rotation, dtype=float), float(sweep.periods[s]),
                 t0, psi, np.ascontiguousarray(time, dtype=float),
                 np.ascontiguousarray(azimuth, dtype=float), zz,
                 np.ascontiguousarray(noise, dtype=float), float(t_hi), float(gamma),
                 float(accel), float(margin))


def predict_update(tracks: TrackTable, rows: IntArray, time: Array, z: Array, sensor: Sensor,
                   noise: Array, accel: float) -> None:
    """Predict tracks ``rows`` to their plots' ``time`` (continuous white noise) and update
    them with the plots ``z``, in one compiled pass.

    What the loop otherwise does with :meth:`TrackTable.predict
    <mudeca.tracker.tracks.TrackTable.predict>` (``rows``, ``continuous=True``),
    ``measurement_prediction(rows=...)`` and ``update(..., aligned=True)``, without
    the bookkeeping of hits and misses (:meth:`TrackTable.record_scan
    <mudeca.tracker.tracks.TrackTable.record_scan>`, left to the caller).

    Parameters
    ----------
    tracks : TrackTable
        Its filter's arrays are updated in place.
    rows : ndarray of int, shape (k,)
        Distinct track rows.
    time : ndarray, shape (k,)
        Each row's plot time, s.
    z : ndarray, shape (k, m)
        The plots (compensated), m and rad.
    sensor : Sensor
    noise : ndarray, shape (m, m)
        The plots' noise covariance (the loop's ``R + P_X``).
    accel : float
        Square root of the acceleration spectral density, m/s^1.5.
    """
    if not AVAILABLE:  # pragma: no cover
        raise RuntimeError("numba is not available")
    rows = np.asarray(rows, dtype=np.intp)
    if rows.size == 0:
        return
    time = np.ascontiguousarray(time, dtype=float)
    _predict_update(tracks.x, tracks.P, tracks.t, rows, time,
                    np.ascontiguousarray(z, dtype=float), np.asarray(sensor.position, dtype=float),
                    np.ascontiguousarray(sensor.rotation, dtype=float),
                    np.ascontiguousarray(noise, dtype=float), float(accel))
    tracks.time = max(tracks.time, float(time.max()))
