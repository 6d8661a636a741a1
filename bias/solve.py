"""Batch least-squares relative-bias estimation: the paper's eq. (17), GLS, iterated.

The solve (:func:`solve_relative_bias`) repeats, until the step is negligible:

1. compensate every plot with the current bias matrix, ``z - X`` (CONTRACT.md
   section 1: compensation subtracts the bias);
2. evaluate the measurement model at the compensated plots and form the
   normal equations of the residual ``Delta X`` over all time-aligned groups
   (:mod:`mudeca.bias.model`, the paper's eqs. 13-16);
3. solve, ``Delta X = (sum A^T W A)^-1 sum A^T W B`` (eq. 17 with ``W = I``
   for ``ls``), and correct ``X <- X + Delta X``.

A single pass is the paper's linearised estimator; iterating is Gauss-Newton
on the nonlinear model, which removes the linearisation error that large
biases (kilometres, degrees) otherwise leave.  Optional weights per group
give the sliding-window (``window``) and exponentially forgetting
(``forgetting``) forms for time-varying biases.

Components the geometry cannot determine are reported as NaN (``null`` in
JSON) with a :class:`~mudeca.bias.relative.RankDeficientWarning`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.adsb_check import addresses_of, faulty_adsb_labels, usable_labels
from mudeca.bias.alignment import Alignment, Segments, align, align_segments, screen_labels
from mudeca.bias.compensation import compensate, full_matrix
from mudeca.bias.model import Factors, active_slots, chi2_quantile, iter_factors
from mudeca.bias.relative import RankDeficientWarning, RelativeBias
from mudeca.bias.velocity import with_label_velocity
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import BIAS_COMPONENTS, STRIDE, SensorSet

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Normalised-eigenvalue threshold below which a direction counts as undetermined.
RANK_TOLERANCE = 1e-10

MODES = ("joint", "reference")

#: Linearisations after which the fitted target velocities (the clock model's) are
#: re-fitted to the plots compensated by the estimate so far.
VELOCITY_REFITS = 2


SCHEMES = ("segment", "interpolate")


def build_alignment(
    plots: PlotArrays,
    labels: IntArray,
    sensors: SensorSet,
    mode: str = "joint",
    max_gap: float | None = None,
    scheme: str = "segment",
    origin: float | None = None,
    screen_probability: float | None = None,
) -> Alignment | Segments:
    """Time-aligned groups for the solve.

    ``mode="joint"``: groups over every overlapping sensor, so a radar that
    never sees a target in common with the reference is registered through a
    chain.  ``mode="reference"``: each radar only against the reference.

    ``scheme="segment"`` (default): each radar's plots of a target in a short
    segment reduced to one line-fit point, every plot used once
    (:func:`mudeca.bias.alignment.align_segments`; ``max_gap`` is then the segment
    length).  ``scheme="interpolate"``: the faster radar interpolated to the
    slower one's plot times (:func:`mudeca.bias.alignment.align`), whose groups share
    plots between asynchronous radars of equal rate.  ``origin``: start of the
    segment grid (default: the earliest plot).  ``screen_probability``: first
    leave out the plots that do not fit their own track in their radar
    (:func:`mudeca.bias.alignment.screen_labels` at that quantile), wrong
    associations that would spoil their segment's group.
    """
    if screen_probability is not None:  # (radar plots: ADS-B reports keep their labels)
        radar = ~sensors.is_adsb[plots.sensor]
        screened = screen_labels(plots.time, plots.sensor, plots.z, np.where(radar, labels, -1),
                                 np.array([s.sigma for s in sensors]), screen_probability)
        labels = np.where(radar, screened, labels)
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    S = len(sensors)

    def one(allowed=None):
        if scheme == "segment":
            return align_segments(plots.time, plots.sensor, labels, S, max_gap, allowed,
                                  origin)
        return align(plots.time, plots.sensor, labels, S, max_gap, allowed)

    if mode == "joint":
        return one()
    ref = sensors.reference_index
    parts = []
    for s in range(S):
        if s == ref:
            continue
        allowed = np.zeros(S, dtype=bool)
        allowed[[s, ref]] = True
        parts.append(one(allowed))
    if not parts:
        return one(np.zeros(S, dtype=bool))
    if scheme == "segment":
        return Segments.concat(parts)
    return Alignment(*(np.concatenate([getattr(p, f) for p in parts])
                       for f in ("anchor", "time", "i0", "i1", "w")))


@dataclass
class NormalEquations:
    """Summed normal equations over the active slots (see :func:`normal_equations`)."""

    slots: IntArray
    H: Array
    g: Array
    K: Array | None
    n_groups: int
    chi2: float
    last_time: float = float("nan")
    meta: dict = field(default_factory=dict)

    @classmethod
    def empty(cls, slots: IntArray, with_K: bool = False) -> NormalEquations:
        p = slots.size
        return cls(slots, np.zeros((p, p)), np.zeros(p), np.zeros((p, p)) if with_K else None,
                   0, 0.0, -np.inf)

    def add(self, f: Factors, w: Array | None = None) -> None:
        """Add a chunk of groups (optionally weighted)."""
        if f.time.size == 0 or (w is not None and not np.any(w > 0)):
            return
        H, g, K, chi2 = f.sums(w)
        loc = np.searchsorted(self.slots, f.slots)
        self.H[np.ix_(loc, loc)] += H
        self.g[loc] += g
        if K is not None:
            if self.K is None:
                self.K = np.zeros_like(self.H)
            self.K[np.ix_(loc, loc)] += K
        used = f.time if w is None else f.time[w > 0]
        self.n_groups += int(used.size)
        self.chi2 += chi2
        self.last_time = max(self.last_time, float(used.max()))


def group_weights(
    time: Array, t_end: float, window: float | None, forgetting: float | None
) -> Array | None:
    """Per-group weights: None (all 1), a sliding window ``(t_end - window, t_end]``, or forgetting.

    Forgetting weights are ``exp(-(t_end - t) / tau)`` with ``tau = forgetting``;
    groups after ``t_end`` get weight 0.
    """
    if window is None and forgetting is None:
        return None
    w = (time <= t_end).astype(float)
    if window is not None:
        w = w * (time > t_end - window)
    if forgetting is not None:
        w = w * np.exp(-np.clip(t_end - time, 0.0, None) / forgetting)
    return w


def normal_equations(
    plots: PlotArrays,
    z: Array,
    al: Alignment,
    sensors: SensorSet,
    weighting: str = "gls",
    *,
    t_end: float | None = None,
    window: float | None = None,
    forgetting: float | None = None,
    outlier_probability: float | None = None,
    outlier_scale: float = 1.0,
    exempt_slots: IntArray | None = None,
) -> NormalEquations:
    """Sum the normal equations of all groups (the paper's eq. 16 stacked, eq. 17's terms).

    Parameters
    ----------
    plots : PlotArrays
    z : ndarray, shape (N, 3)
        (Compensated) polar values of the plots.
    al : Alignment
    sensors : SensorSet
    weighting : {"gls", "ls"}
    t_end, window, forgetting : float, optional
        Use groups up to ``t_end`` only, in a sliding window or with exponential forgetting.
    outlier_probability : float, optional
        Leave out groups whose weighted residual ``B^T W B`` at the current
        linearisation exceeds the chi-square quantile of this probability
        (3 dof per pair, ``3 (k - 1)`` for a group of ``k``): protection against
        occasional wrong associations.  Their number is ``meta["rejected"]``, and
        ``meta["scale"]`` is the robust scale of the residuals at this
        linearisation (:func:`_robust_scale`, over all groups, before rejection).
    outlier_scale : float
        The rejection threshold is the quantile times this (>= 1): the robust
        start of :func:`solve_relative_bias` widens it while the estimate is far
        from the solution.
    exempt_slots : ndarray of int, optional
        Groups that involve one of these bias slots are never left out: a radar
        whose bias has not been fitted yet has every group far from the
        linearisation, outlier or not.
    """
    slots = active_slots(sensors)
    ne = NormalEquations.empty(slots, with_K=weighting == "ls")
    if t_end is None and (window is not None or forgetting is not None) and len(al):
        t_end = float(al.time.max())
    if t_end is not None:
        al = al.restrict(al.time <= t_end)
        if window is not None:
            al = al.restrict(al.time > t_end - window)
    rejected = 0
    u: list[Array] = []
    for f in iter_factors(plots, z, al, sensors, weighting):
        w = None if forgetting is None else group_weights(f.time, t_end, None, forgetting)
        if outlier_probability is not None and not (
                exempt_slots is not None and np.isin(f.slots, exempt_slots).any()):
            dof = _chi2_dof(f)
            u.append(f.chi2 / chi2_quantile(0.5, dof))
            bad = f.chi2 > outlier_scale * chi2_quantile(outlier_probability, dof)
            if np.any(bad):
                rejected += int(bad.sum())
                w = (np.ones(f.time.size) if w is None else w) * ~bad
        ne.add(f, w)
    ne.meta["rejected"] = rejected
    if outlier_probability is not None:
        ne.meta["scale"] = _robust_scale(u)
    return ne


#: A solve contradicted by its data: more than this fraction of its groups rejected ...
CONTRADICTED_FRACTION = 0.25
#: ... and at least this many.
CONTRADICTED_GROUPS = 5


def contradicted(rejected: int, kept: int) -> bool:
    """Whether an outlier rejection that left out ``rejected`` groups and kept ``kept`` left
    out more than :data:`CONTRADICTED_FRACTION` (and :data:`CONTRADICTED_GROUPS`) of them:
    the linearisation point, not the data, is then the outlier."""
    return rejected >= CONTRADICTED_GROUPS and rejected > CONTRADICTED_FRACTION * (
        rejected + kept)


def _chi2_dof(f: Factors) -> int:
    """Degrees of freedom of a chunk's group residuals: 3 per pair, ``3 (k - 1)`` for ``k``."""
    return 3 if f.L.shape[0] == 3 else f.L.shape[0] - 3


def _robust_scale(u: list[Array]) -> float:
    """``median(chi2_g / median(chi2_dof_g))`` over the groups: about 1 at the solution.

    The median of each group's residual chi-square over its own null median:
    a variance ratio that half of the groups (the good ones, while they are
    the majority) do not exceed, whatever the other half does; 1 for a clean
    solution, large while the estimate is far off.  NaN without groups.
    """
    if not u:
        return float("nan")
    a = np.concatenate(u)
    return float(np.median(a)) if a.size else float("nan")


def robust_scale(
    plots: PlotArrays, z: Array, al: Alignment, sensors: SensorSet, weighting: str = "gls"
) -> float:
    """The groups' robust residual scale at the linearisation ``z``: ``median(chi2_g / m_g)``.

    ``chi2_g = B^T W B`` is group ``g``'s residual of the paper's eq. (16) at
    the compensated plots ``z`` and ``m_g`` the median of the chi-square
    distribution of its degrees of freedom, so the scale is about 1 at the
    solution and grows with the squared distance from it; as a median it
    ignores the largest half of the residuals (see :func:`_robust_scale`).

    Parameters
    ----------
    plots : PlotArrays
    z : ndarray, shape (N, 3)
        Compensated polar plots (:func:`compensate`).
    al : Alignment or Segments
        The groups (:func:`build_alignment`).
    sensors : SensorSet
    weighting : {"gls", "ls"}

    Returns
    -------
    float
        The scale; NaN without groups.
    """
    return _robust_scale([f.chi2 / chi2_quantile(0.5, _chi2_dof(f))
                          for f in iter_factors(plots, z, al, sensors, weighting)])


def solve_normal(ne: NormalEquations) -> tuple[Array, Array, NDArray[np.bool_]]:
    """Solve ``H d = g`` on the determined subspace.

    Slots without information, and then the slot loading most on the
    smallest normalised eigenvalue while that eigenvalue is below
    :data:`RANK_TOLERANCE`, are declared undetermined and dropped.

    Returns
    -------
    step : ndarray, shape (p,)
        Solution (NaN in undetermined slots).
    cov : ndarray, shape (p, p)
        ``H^-1`` (GLS) or the sandwich ``H^-1 K H^-1`` (LS) on the determined slots.
    determined : ndarray of bool, shape (p,)
    """
    H, g = ne.H, ne.g
    p = g.size
    d = H.diagonal().copy()
    keep = d > 0
    while keep.any():
        idx = np.flatnonzero(keep)
        sc = 1.0 / np.sqrt(d[idx])
        Hn = H[idx[:, None], idx] * (sc[:, None] * sc)  # (H[ix_] * outer(sc, sc))
        evals, evecs = np.linalg.eigh(Hn)
        if evals[0] > RANK_TOLERANCE * max(evals[-1], 1e-300):
            break
        keep[idx[np.argmax(np.abs(evecs[:, 0]))]] = False
    step = np.full(p, np.nan)
    cov = np.full((p, p), np.nan)
    idx = np.flatnonzero(keep)
    if idx.size:
        Hr = H[idx[:, None], idx]
        Hinv = np.linalg.inv(Hr)
        Hinv = 0.5 * (Hinv + Hinv.T)
        step[idx] = Hinv @ g[idx]
        if ne.K is not None:
            C = Hinv @ ne.K[np.ix_(idx, idx)] @ Hinv
            cov[np.ix_(idx, idx)] = 0.5 * (C + C.T)
        else:
            cov[idx[:, None], idx] = Hinv
    return step, cov, keep


def relative_bias_from(
    sensors: SensorSet, X: Array, ne: NormalEquations, cov_loc: Array, det_loc: NDArray
) -> RelativeBias:
    S = len(sensors)
    vec = np.full(STRIDE * S, np.nan)
    cov = np.full((STRIDE * S, STRIDE * S), np.nan)
    determined = np.zeros((S, STRIDE), dtype=bool)
    ref = sensors.reference_index
    vec[STRIDE * ref : STRIDE * ref + STRIDE] = 0.0
    cov[STRIDE * ref : STRIDE * ref + STRIDE, :] = 0.0
    cov[:, STRIDE * ref : STRIDE * ref + STRIDE] = 0.0
    slots = ne.slots
    d = slots[det_loc]
    flat = X.reshape(-1)
    vec[d] = flat[d]
    cov[d[:, None], d] = cov_loc[det_loc][:, det_loc]
    determined.reshape(-1)[d] = True
    return RelativeBias(sensors.ids, sensors[ref].id, vec, cov, determined,
                        time=ne.last_time, n_pairs=ne.n_groups)


def _sandwich(plots, X, al, sensors, weighting, ne, det, p_out) -> tuple[Array, Array]:
    """``(H^-1 K H^-1, K)`` on the determined slots, ``K`` with shared plots counted."""
    from mudeca.bias.model import shared_noise_covariance

    K = shared_noise_covariance(plots, compensate(plots, X, sensors=sensors), al, sensors,
                                weighting, outlier_probability=p_out)
    return sandwich_covariance(ne.H, K, det), K


def sandwich_covariance(H: Array, K: Array, det: NDArray[np.bool_]) -> Array:
    """``H^-1 K H^-1`` on the determined slots (NaN elsewhere)."""
    idx = np.flatnonzero(det)
    Hinv = np.linalg.inv(H[np.ix_(idx, idx)])
    C = Hinv @ K[np.ix_(idx, idx)] @ Hinv
    cov = np.full(H.shape, np.nan)
    cov[np.ix_(idx, idx)] = 0.5 * (C + C.T)
    return cov


def warn_undetermined(sensors: SensorSet, est: RelativeBias) -> None:
    """Warn (once per call) about estimated components that the data do not determine."""
    missing = [f"{s.id}.{c}" for k, s in enumerate(sensors) if not s.reference
               for c in s.bias_components
               if not est.determined[k, BIAS_COMPONENTS.index(c)]]
    if missing:
        warnings.warn(
            "rank-deficient geometry: the data do not determine " + ", ".join(missing)
            + " (reported as null)",
            RankDeficientWarning,
            stacklevel=3,
        )


@dataclass
class SolveReport:
    """Diagnostics of an iterated solve (and its final normal equations)."""

    iterations: int
    steps: list[float]
    converged: bool
    chi2: float
    n_groups: int
    normal: NormalEquations | None = None
    K: Array | None = None
    alignment: Alignment | None = None
    plots: PlotArrays | None = None  # as solved: with the clock model's velocities


def solve_relative_bias(
    plots: PlotArrays,
    labels: IntArray,
    sensors: SensorSet,
    weighting: str = "gls",
    *,
    max_iter: int = 10,
    tol: float = 1e-3,
    max_gap: float | None = None,
    mode: str = "joint",
    initial: Array | None = None,
    window: float | None = None,
    forgetting: float | None = None,
    t_end: float | None = None,
    alignment: Alignment | None = None,
    warn: bool = True,
    report: list | None = None,
    outlier_probability: float | None = None,
    honest_covariance: bool = True,
    scheme: str = "segment",
    origin: float | None = None,
) -> RelativeBias:
    """Iterated (Gauss-Newton) least-squares relative-bias estimate.

    Parameters
    ----------
    plots : PlotArrays
        Raw (uncompensated) plots.
    labels : ndarray of int, shape (N,)
        Target label per plot (plots of one target share a label; negative:
        not associated, unused).
    sensors : SensorSet
        Sensors; the reference's relative bias is zero.
    weighting : {"gls", "ls"}
        Generalised (contract section 2) or the paper's unweighted eq. (17).
    max_iter : int
        Re-linearisations at most; ``1`` is the paper's single linearised pass.
    tol : float
        Stop when every component of the step is below ``tol`` times its
        standard deviation.
    max_gap : float, optional
        Segment length, or with ``scheme="interpolate"`` the longest bracketing
        interval (s); see :func:`build_alignment`.
    mode : {"joint", "reference"}
        One joint solve over every overlapping pair, or each radar against the reference only.
    initial : ndarray, shape (S, STRIDE) or (S, 3), optional
        Starting bias matrix (m, rad, rad, ppm, s; a 3-column start leaves the
        range gain and clock offset not yet determined).  NaN components are not determined
        yet (a radar that joins a running estimate): the groups that involve
        them are kept out of the outlier rejection until they are fitted.
    window, forgetting : float, optional
        Sliding window length or forgetting time constant (s) ending at ``t_end``.
    t_end : float, optional
        End of the window (default: the last group time).
    alignment : Alignment, optional
        Precomputed groups (they depend on labels and times only).
    warn : bool
        Emit :class:`RankDeficientWarning` for undetermined components.
    report : list, optional
        If given, a :class:`SolveReport` is appended.
    scheme : {"segment", "interpolate"}
        Time alignment, see :func:`build_alignment`.
    outlier_probability : float, optional
        Leave out groups whose residual exceeds this chi-square quantile and
        re-solve, until the set left out is stable (robustness to wrong
        associations; see :func:`normal_equations`).  From a cold start (no
        ``initial``) the rejection starts robustly: the threshold is the quantile
        times the residuals' robust scale ``s`` (the median over the groups of
        ``chi2_g / median(chi2_dof)``, :func:`robust_scale`, recomputed at every
        linearisation), so that far from the solution only the groups far beyond
        the typical one are left out, and it tightens to the plain quantile as
        the estimate converges (``s -> 1``); then the plain rounds.  The scale is
        a median, so it holds (breakdown point 50 %) while fewer than half the
        groups are wrong: the wrong ones far beyond the typical residual are
        left out from the first pass on, where a plain first solve over every
        group is pulled anywhere by a few percent of kilometre-sized residuals
        (and then every group fails the test).  A warm start uses the plain
        quantile at once; if most groups reject it (:func:`contradicted`), the
        solve runs again cold and keeps that if fewer groups reject it.
    honest_covariance : bool
        Report the sandwich covariance ``H^-1 K H^-1`` with ``K`` counting the
        plots that serve two groups (asynchronous radars,
        :func:`mudeca.bias.model.shared_noise_covariance`); it equals ``H^-1`` for
        GLS when no plot is shared.  Off: the independent-group covariance.

    Returns
    -------
    RelativeBias
        Estimate, covariance (``(sum A^T W A)^-1`` for GLS, the sandwich for LS)
        and the determined mask.
    """
    S = len(sensors)
    labels = np.asarray(labels, dtype=np.int64)
    labels = usable_labels(plots, labels, sensors)  # (ADS-B reports of unknown accuracy out)
    given = plots  # the clock model's velocities: the caller's, else fitted (and re-fitted
    plots = with_label_velocity(given, labels, sensors)  # on compensated plots below)
    al = alignment if alignment is not None else build_alignment(
        plots, labels, sensors, mode, max_gap, scheme, origin,
        screen_probability=outlier_probability)
    slots = active_slots(sensors)
    # components of the start that are NaN (not yet determined): not fitted yet
    initial = None if initial is None else full_matrix(initial, S)
    fresh = None if initial is None else slots[np.isnan(initial.reshape(-1)[slots])]
    fresh = None if fresh is None or fresh.size == 0 else fresh
    X = np.zeros((S, STRIDE)) if initial is None else np.nan_to_num(initial, nan=0.0)
    X[sensors.reference_index] = 0.0
    X[~sensors.is_3d, 2] = 0.0
    steps: list[float] = []
    converged = False
    ne = NormalEquations.empty(slots)
    cov = np.full((slots.size, slots.size), np.nan)
    det = np.zeros(slots.size, dtype=bool)
    # outlier rejection at once: from a warm start at the chi-square quantile, from a
    # cold one with the quantile widened by the robust scale of the residuals (the
    # robust start: the median group sets the scale, so that up to half the groups
    # can be wrong), until the estimate has converged with the scale near 1
    warm = initial is not None and bool(np.any(X != 0))
    p_out = outlier_probability
    robust = outlier_probability is not None and not warm
    scale = 1.0
    if robust:
        scale = robust_scale(plots, compensate(plots, X, sensors=sensors), al, sensors, weighting)
    last_rejected = -1
    rounds = 0
    for it in range(max(1, max_iter) + (3 * max_iter if outlier_probability else 0)):
        if 0 < it <= VELOCITY_REFITS and plots is not given:
            plots = with_label_velocity(given, labels, sensors, X)
        ne = normal_equations(plots, compensate(plots, X, sensors=sensors), al, sensors, weighting,
                              t_end=t_end, window=window, forgetting=forgetting,
                              outlier_probability=p_out,
                              outlier_scale=max(1.0, scale) if robust else 1.0,
                              exempt_slots=fresh)
        step, cov, det = solve_normal(ne)
        flat = X.reshape(-1)
        d = slots[det]
        flat[d] += step[det]
        X = flat.reshape(S, STRIDE)
        X[:, 1:3] = wrap_angle(X[:, 1:3])
        sd = np.sqrt(np.clip(np.diag(cov)[det], 1e-300, None))
        rel = float(np.max(np.abs(step[det]) / sd)) if det.any() else 0.0
        steps.append(rel)
        if fresh is not None:
            # a radar joining a warm start: its groups are all far from X = 0, so they
            # are kept until its bias is fitted; rejection applies to them from then on
            if rel < tol or len(steps) >= max_iter:
                fresh = None
            continue
        if robust:
            # the scale at the linearisation just used (the next one is closer)
            scale = ne.meta.get("scale", 1.0)
            if rel < tol:
                robust = False  # converged: the plain quantile from here on
            continue
        if rel < tol:
            if outlier_probability is None or rounds >= 4 or (warm and len(steps) == 1):
                # (a warm start that needs no step: its outlier set was decided
                # at the solution already)
                converged = True
                break
            if ne.meta["rejected"] == last_rejected:
                converged = True
                break
            last_rejected = ne.meta["rejected"]
            rounds += 1
    if warm and outlier_probability is not None and contradicted(ne.meta["rejected"],
                                                                 ne.n_groups):
        # the warm start rests on a few wrong groups (an early solution of one wrong track)
        rep_cold: list = []
        cold = solve_relative_bias(
            given, labels, sensors, weighting, max_iter=max_iter, tol=tol, max_gap=max_gap,
            mode=mode, initial=None, window=window, forgetting=forgetting, t_end=t_end,
            alignment=alignment, warn=warn, report=rep_cold,
            outlier_probability=outlier_probability, honest_covariance=honest_covariance,
            scheme=scheme, origin=origin)
        if rep_cold and rep_cold[0].normal.meta["rejected"] < ne.meta["rejected"]:
            if report is not None:
                report.extend(rep_cold)
            return cold
    if outlier_probability is not None and sensors.reference.is_adsb and alignment is None:
        bad = faulty_adsb_labels(plots, compensate(plots, X, sensors=sensors), labels, al,
                                 sensors, outlier_probability)
        if bad.size:  # an aircraft's ADS-B against every radar: out, and solve again
            out = sensors.is_adsb[plots.sensor] & np.isin(labels, bad)
            est = solve_relative_bias(
                given, np.where(out, -1, labels), sensors, weighting, max_iter=max_iter,
                tol=tol, max_gap=max_gap, mode=mode, initial=X, window=window,
                forgetting=forgetting, t_end=t_end, warn=warn, report=report,
                outlier_probability=outlier_probability,
                honest_covariance=honest_covariance, scheme=scheme, origin=origin)
            return replace(est, excluded_adsb=tuple(sorted(
                set(est.excluded_adsb) | set(addresses_of(plots, out)))))
    K = None
    shared = not isinstance(al, Segments)  # segments use every plot once: K = H exactly
    if honest_covariance and shared and det.any() and (window is None and forgetting is None):
        cov, K = _sandwich(plots, X, al, sensors, weighting, ne, det, p_out)
    est = relative_bias_from(sensors, X, ne, cov, det)
    if report is not None:
        report.append(SolveReport(len(steps), steps, converged, ne.chi2, ne.n_groups, ne, K, al,
                                  plots))
    if warn:
        warn_undetermined(sensors, est)
    return est
