"""Plot fusion: compensated inverse-covariance fusion and the paper's baseline.

The μ-DECA loop compensates every radar's plots by its relative bias before
they are fused (paper section 3.1), so that all the inputs of the fuser carry
the *same* systematic error -- the reference radar's own, which relative
registration cannot remove: the reference is the zero of every relative bias
(``X_ref = 0``), so its own bias is in every compensated plot and hence in
the fused plots.  The fused plot's
systematic error is then the same whichever radars report at a given time.
Without compensation it is not: the paper's eq. (2),

    e(k+1) = sum_{i<=m} w_i(k+1) e_i(k+1)  !=  e(k) = sum_{i<=n} w_i(k) e_i(k),

says that the weight-averaged bias of a fused plot jumps when a radar drops
out or misses a detection (``m < n`` radars at ``k+1``).

Two fusers share one time grid and one output type, :class:`FusedPlots`:

* :func:`weighted_fusion` -- compensated plots, inverse-covariance weighted
  (the fusion of the paper's section 3.2, red curves of its figs. 4-5);
* :func:`dynamic_weighted_fusion` -- uncompensated plots, scalar weights from
  each radar's current localisation accuracy (the paper's baseline, its
  ref. [30], blue curves).

Time grid and coverage
----------------------
The grid is that of :func:`mudeca.bias.alignment.align` (the one the estimator
uses): a *group* is an anchor plot (from the slowest radar) with, for every
other radar that saw the same target around that time, its plot at that
time or its two plots bracketing it, interpolated linearly to the anchor's
time.  The fused output is

1. one fused plot per group, at the anchor's time, from every radar in the
   group; and
2. one single-radar fused plot per labelled plot that enters no group (the
   other radars dropped out, missed the detection, or -- for a fast radar
   next to a slow one -- the plot lies between the slow radar's plots), at
   that plot's own time: the radar's (compensated) point and covariance.

Every labelled plot is *accounted for* exactly once
(:attr:`FusedPlots.accounted_by`): by the group it anchors; else by the group
in which its interpolation weight is largest (a bracketing plot can
contribute to two consecutive groups, with weights summing to at most one);
else by its own single-radar fused plot.  Unlabelled plots (label < 0) are
not fused.

Nothing here reads truth (CONTRACT.md section 4: no fuser may read it); the
fused plots are scored against truth in :mod:`mudeca.scenarios.evaluation.fused`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.bias.alignment import Alignment, align
from mudeca.bias.solve import compensate
from mudeca.tracker.plots import PlotArrays, PlotGeometry, plot_geometry
from mudeca.tracker.sensors import SensorSet

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Relative singular-value cut-off of the pseudo-inverses.  The common-frame
#: covariance of a 2-D radar's plot is singular (nothing is measured along
#: the elevation direction); 3-D covariances are inverted exactly.
PINV_RCOND = 1e-10
#: ``det / trace^3`` from which a covariance is inverted directly (:func:`_pinv_sym`).
DIRECT_INVERSE = 1e-4


@dataclass(frozen=True, eq=False)
class FusedPlots:
    """Fused plots, one row per (target, time) of the fused output.

    Attributes
    ----------
    time : ndarray, shape (F,)
        Seconds: the group's anchor time, or the single plot's time.
    label : ndarray of int, shape (F,)
        Target (track) label.
    x : ndarray, shape (F, 3)
        Fused point in the common frame, metres.
    cov : ndarray, shape (F, 3, 3)
        Covariance of the fused point's *random* error (biases not included).
    n_sensors : ndarray of int, shape (F,)
        Number of radars fused into the row.
    sensors_mask : ndarray of bool, shape (F, S)
        Which radars were fused into the row.
    sensor_ids : tuple of str
        Sensor names, in :class:`~mudeca.tracker.sensors.SensorSet` order.
    i0, i1 : ndarray of int, shape (F, S)
        Per radar, the plot indices that entered the row (equal when the
        radar has a plot at the row's time; -1 when absent), as in
        :class:`~mudeca.bias.alignment.Alignment`.
    interp_w : ndarray, shape (F, S)
        Interpolation weight of ``i1``: the radar's point is
        ``(1 - w) q[i0] + w q[i1]``.
    accounted_by : ndarray of int, shape (N,)
        For every input plot, the row that accounts for it (module docstring);
        -1 for unlabelled plots.
    weights : ndarray, shape (F, S), or None
        Scalar fusion weights (:func:`dynamic_weighted_fusion`); None for the
        matrix-weighted :func:`weighted_fusion`.
    """

    time: Array
    label: IntArray
    x: Array
    cov: Array
    n_sensors: IntArray
    sensors_mask: NDArray[np.bool_]
    sensor_ids: tuple[str, ...]
    i0: IntArray
    i1: IntArray
    interp_w: Array
    accounted_by: IntArray
    weights: Array | None = None

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def to_frame(self) -> pd.DataFrame:
        """The fused plots as a table.

        Columns ``time, track, x, y, z, sigma_x, sigma_y, sigma_z, n_sensors,
        sensors`` (metres, seconds; ``sensors`` such as ``"R1+R2"``).
        """
        sig = np.sqrt(np.clip(np.diagonal(self.cov, axis1=1, axis2=2), 0.0, None))
        ids = np.asarray(self.sensor_ids, dtype=object)
        names: list[str] = []
        if len(self.sensors_mask):  # one name per set of radars, then each row's
            sets, which = np.unique(self.sensors_mask, axis=0, return_inverse=True)
            set_names = np.array(["+".join(ids[m]) for m in sets], dtype=object)
            names = set_names[which.reshape(-1)].tolist()
        return pd.DataFrame(
            {
                "time": self.time,
                "track": self.label,
                "x": self.x[:, 0],
                "y": self.x[:, 1],
                "z": self.x[:, 2],
                "sigma_x": sig[:, 0],
                "sigma_y": sig[:, 1],
                "sigma_z": sig[:, 2],
                "n_sensors": self.n_sensors,
                "sensors": names,
            }
        )


@dataclass(frozen=True, eq=False)
class _Grid:
    """The fused time grid: groups and single plots, with each radar's inputs."""

    time: Array
    label: IntArray
    i0: IntArray  # (F, S)
    i1: IntArray
    w: Array
    accounted_by: IntArray  # (N,)
    n_groups: int

    @property
    def present(self) -> NDArray[np.bool_]:
        return self.i0 >= 0


def _grid(
    plots: PlotArrays, labels: IntArray, n_sensors: int, max_gap: float | None,
    intervals: Array | None = None,
) -> _Grid:
    """Groups from :func:`~mudeca.bias.alignment.align` plus single plots (module docstring)."""
    labels = np.asarray(labels, dtype=np.int64)
    N, S = len(plots), n_sensors
    if labels.shape != (N,):
        raise ValueError(f"labels must have shape ({N},), got {labels.shape}")
    al: Alignment = align(plots.time, plots.sensor, labels, S, max_gap, intervals=intervals)
    G = len(al)
    # Candidate (plot, group, priority) triples; the highest priority wins per plot.
    g_idx = np.arange(G)
    p_parts = [al.anchor]
    g_parts = [g_idx]
    pr_parts = [np.full(G, 2.0)]  # anchors first
    for s in range(S):
        a0, a1, w = al.i0[:, s], al.i1[:, s], al.w[:, s]
        member = (a0 >= 0) & (a0 != al.anchor)  # not the anchor's own column
        m0 = member
        m1 = member & (a1 != a0)  # an exact match (i0 == i1) is counted once
        for col, wt, m in ((a0, 1.0 - w, m0), (a1, w, m1)):
            p_parts.append(col[m])
            g_parts.append(g_idx[m])
            pr_parts.append(wt[m])
    p_all = np.concatenate(p_parts)
    g_all = np.concatenate(g_parts)
    pr_all = np.concatenate(pr_parts)
    # Sort by plot, then priority descending, then earliest group; keep the first per plot.
    order = np.lexsort((g_all, -pr_all, p_all))
    p_all, g_all = p_all[order], g_all[order]
    first = np.ones(p_all.size, dtype=bool)
    first[1:] = p_all[1:] != p_all[:-1]
    accounted = np.full(N, -1, dtype=np.int64)
    accounted[p_all[first]] = g_all[first]

    single = np.flatnonzero((labels >= 0) & (accounted < 0))
    n1 = single.size
    i0s = np.full((n1, S), -1, dtype=np.int64)
    i0s[np.arange(n1), plots.sensor[single]] = single
    accounted[single] = G + np.arange(n1)

    time = np.concatenate([al.time, plots.time[single]])
    label = np.concatenate([labels[al.anchor], labels[single]])
    i0 = np.concatenate([al.i0, i0s])
    i1 = np.concatenate([al.i1, i0s])
    w = np.concatenate([al.w, np.zeros((n1, S))])
    # Output in (time, label) order.
    o = np.lexsort((label, time))
    inv = np.empty_like(o)
    inv[o] = np.arange(o.size)
    hit = accounted >= 0
    accounted[hit] = inv[accounted[hit]]
    return _Grid(time[o], label[o], i0[o], i1[o], w[o], accounted, G)


def _member(geom: PlotGeometry, grid: _Grid, s: int) -> tuple[Array, Array]:
    """Radar ``s``'s point and covariance at every row (garbage where absent).

    The interpolated point ``(1 - w) q0 + w q1`` has covariance
    ``(1 - w)^2 C0 + w^2 C1``, taken as ``((1 - w)^2 + w^2)`` times the blended
    plot covariance, as in :mod:`mudeca.bias.model`.
    """
    i0 = np.clip(grid.i0[:, s], 0, None)
    i1 = np.clip(grid.i1[:, s], 0, None)
    w = grid.w[:, s]
    wa = 1.0 - w
    y = wa[:, None] * geom.q[i0] + w[:, None] * geom.q[i1]
    f = wa * wa + w * w
    C = f[:, None, None] * (wa[:, None, None] * geom.C[i0] + w[:, None, None] * geom.C[i1])
    return y, C


def _pinv_sym(M: Array) -> Array:
    """Pseudo-inverse of a stack of symmetric PSD 3 x 3 matrices.

    Well-conditioned ones (``det / trace^3`` at least :data:`DIRECT_INVERSE`, so that
    the smallest eigenvalue is at least that fraction of the largest: a 3-D radar's
    plot, a fused row with one) by the adjugate, the inverse pinv would give to
    rounding at a fifth of its cost; the others (a 2-D radar's plot, singular along
    its elevation) by ``numpy.linalg.pinv``.
    """
    if M.shape[0] == 0:
        return np.zeros_like(M)
    M = 0.5 * (M + M.transpose(0, 2, 1))
    a, b, c = M[:, 0, 0], M[:, 0, 1], M[:, 0, 2]
    d, e, f = M[:, 1, 1], M[:, 1, 2], M[:, 2, 2]
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
    det = a * A + b * B + c * C
    tr = a + d + f
    ok = (tr > 0) & (det >= DIRECT_INVERSE * tr * tr * tr)
    out = np.empty_like(M)
    if ok.any():
        inv = np.stack([A, B, C, B, a * f - c * c, b * c - a * e, C, b * c - a * e,
                        a * d - b * b], axis=-1)[ok] / det[ok, None]
        out[ok] = inv.reshape(-1, 3, 3)
    if not ok.all():
        out[~ok] = np.linalg.pinv(M[~ok], rcond=PINV_RCOND, hermitian=True)
    return out


def _finish(
    grid: _Grid, sensors: SensorSet, x: Array, cov: Array, weights: Array | None
) -> FusedPlots:
    mask = grid.present
    return FusedPlots(
        time=grid.time,
        label=grid.label,
        x=x,
        cov=cov,
        n_sensors=mask.sum(axis=1).astype(np.int64),
        sensors_mask=mask,
        sensor_ids=sensors.ids,
        i0=grid.i0,
        i1=grid.i1,
        interp_w=grid.w,
        accounted_by=grid.accounted_by,
        weights=weights,
    )


def weighted_fusion(
    plots: PlotArrays,
    labels: NDArray[np.integer],
    sensors: SensorSet,
    bias_matrix: Array | None,
    max_gap: float | None = None,
    intervals: Array | None = None,
) -> FusedPlots:
    """Fuse bias-compensated plots of each target by inverse-covariance weighting.

    Each plot is compensated, ``z - X[sensor]`` (CONTRACT.md section 1;
    :func:`mudeca.bias.solve.compensate`), and placed in the common frame
    with its covariance ``C = R J S J^T R^T`` (:func:`mudeca.tracker.plots.plot_geometry`).
    At every row of the time grid (module docstring) the radars' points
    ``y_s`` (interpolated to the row's time for the faster radar, covariance
    scaled by ``(1 - w)^2 + w^2``) are fused as

        x = (sum_s C_s^-1)^-1 sum_s C_s^-1 y_s,   cov = (sum_s C_s^-1)^-1,

    the minimum-variance combination of independent unbiased estimates.  A
    row with one radar is that radar's compensated point and covariance.

    Because compensation makes every radar carry the reference radar's
    systematic error (relative registration, ``X_ref = 0``), the fused plots
    carry it too, whichever radars report: there is no jump of
    the paper's eq. (2) when a radar drops out.

    Parameters
    ----------
    plots : PlotArrays
        Raw (uncompensated) plots.
    labels : ndarray of int, shape (N,)
        Target label per plot; negative labels are not fused.
    sensors : SensorSet
        The radars.
    bias_matrix : ndarray, shape (S, 3), or None
        Relative bias per radar ``(m, rad, rad)``, NaN counting as zero; None
        fuses the plots uncompensated.
    max_gap : float, optional
        Longest interval (s) across which a radar is interpolated (see
        :func:`mudeca.bias.alignment.align`).
    intervals : ndarray, shape (S,), optional
        Each radar's median plot interval, when computed over more plots than
        these (:func:`~mudeca.bias.alignment.align`): fusing a subset of the
        tracks then gives their rows of the fusion of all.

    Returns
    -------
    FusedPlots

    Notes
    -----
    The covariance of a 2-D radar's plot is singular along its unmeasured
    elevation direction; pseudo-inverses are used, and along a direction no
    fused radar measures the fused point is the plain mean of the radars'
    points (the fused covariance is then zero along it).
    """
    S = len(sensors)
    z = plots.z if bias_matrix is None else compensate(
        plots, np.asarray(bias_matrix, float), sensors=sensors)
    geom = plot_geometry(plots, sensors, z)
    grid = _grid(plots, np.asarray(labels), S, max_gap, intervals)
    F = grid.time.size
    pres = grid.present
    ys, Ps = [], []
    P = np.zeros((F, 3, 3))
    x0 = np.zeros((F, 3))
    for s in range(S):
        y, C = _member(geom, grid, s)
        m = pres[:, s]
        Pi = np.zeros((F, 3, 3))
        Pi[m] = _pinv_sym(C[m])
        ys.append(y)
        Ps.append(Pi)
        P += Pi
        x0 += np.where(m[:, None], y, 0.0)
    n = np.maximum(pres.sum(axis=1), 1)
    x0 /= n[:, None]
    cov = _pinv_sym(P)
    h = np.zeros((F, 3))
    for s in range(S):
        h += np.where(pres[:, s, None], np.einsum("fij,fj->fi", Ps[s], ys[s] - x0), 0.0)
    x = x0 + np.einsum("fij,fj->fi", cov, h)
    return _finish(grid, sensors, x, cov, None)


def dynamic_weights(traces: Array, present: NDArray[np.bool_]) -> Array:
    """Scalar weights of ref. [30]: ``w_s = (1 / tr C_s) / sum_t (1 / tr C_t)``.

    Parameters
    ----------
    traces : ndarray, shape (F, S)
        ``tr C_s`` of each radar's common-frame position error covariance.
    present : ndarray of bool, shape (F, S)
        Which radars report at each row.

    Returns
    -------
    ndarray, shape (F, S)
        Weights summing to one over the present radars, zero for absent ones.
    """
    a = np.where(present, 1.0 / np.where(present, traces, 1.0), 0.0)
    tot = a.sum(axis=1, keepdims=True)
    return a / np.where(tot > 0, tot, 1.0)


def dynamic_weighted_fusion(
    plots: PlotArrays,
    labels: NDArray[np.integer],
    sensors: SensorSet,
    max_gap: float | None = None,
) -> FusedPlots:
    """The paper's baseline: dynamic weighted fusion of *uncompensated* plots (ref. [30]).

    Ref. [30] (Zhao, Liu, Xiao 2010, "Dynamic weighted fusion algorithm and
    its accuracy analysis for multi-radar localization") weights each radar
    by its current localisation accuracy at the target's position.  We take
    that as scalar weights inversely proportional to the trace of the radar's
    common-frame position-error covariance ``C_s = R J S J^T R^T`` evaluated
    at its plot (interpolated to the row's time, with the interpolation
    scaling, on the grid of the module docstring):

        w_s = (1 / tr C_s) / sum_t (1 / tr C_t),   x = sum_s w_s y_s,
        cov = sum_s w_s^2 C_s.

    The weights are "dynamic": they change with the geometry along the path.
    No bias is compensated, so the fused plot's systematic error is the
    weight-average of the radars' biases and jumps whenever the set of
    reporting radars changes -- the paper's eq. (2),
    ``e(k+1) = sum_{i<=m} w_i e_i != e(k) = sum_{i<=n} w_i e_i``.  ``cov``
    is the random-error covariance only.

    Parameters
    ----------
    plots : PlotArrays
        Raw plots (used as they are).
    labels : ndarray of int, shape (N,)
        Target label per plot; negative labels are not fused.
    sensors : SensorSet
        The radars.
    max_gap : float, optional
        As in :func:`weighted_fusion`.

    Returns
    -------
    FusedPlots
        With :attr:`FusedPlots.weights` set.
    """
    S = len(sensors)
    geom = plot_geometry(plots, sensors)
    grid = _grid(plots, np.asarray(labels), S, max_gap)
    F = grid.time.size
    pres = grid.present
    members = [_member(geom, grid, s) for s in range(S)]
    traces = np.stack([np.trace(C, axis1=1, axis2=2) for _, C in members], axis=1)
    w = dynamic_weights(traces, pres)
    x = np.zeros((F, 3))
    cov = np.zeros((F, 3, 3))
    for s, (y, C) in enumerate(members):
        ws = w[:, s]
        x += np.where(pres[:, s, None], ws[:, None] * y, 0.0)
        cov += np.where(pres[:, s, None, None], (ws * ws)[:, None, None] * C, 0.0)
    return _finish(grid, sensors, x, cov, w)
