"""The μ-DECA closed loop (the paper's Fig. 1 and section 3.1).

Per sensor scan, in time order::

    raw plots --> compensate with the current bias matrix X  (z - X_s)
              --> predict the fused tracks, gate (chi-square on the NIS) and
                  assign the compensated plots (``LoopConfig.association``, an
                  :class:`~mudeca.association.assign.Associator`: GNN by default)
              --> update the tracks; start tentative tracks from what is left
    every update interval:
              --> hand the associated plots (labels of confirmed tracks) to the
                  estimator, which re-estimates the residual bias of the
                  compensated plots and corrects X <- X + Delta X
    at the end (or on request):
              --> fuse the compensated plots of each track

Each scan goes through the public scan protocol of
:class:`~mudeca.tracker.tracks.TrackTable` (``predict``,
``measurement_prediction``, ``update``, ``initiate``, ``prune``) and
:func:`~mudeca.bias.solve.compensate`; with numba, the same steps of a scan or a
rotating radar's sector run as one compiled call (:mod:`~mudeca.bias.scan_step`,
:mod:`~mudeca.bias.sector_step`).  The loop works on unlabelled plots of
non-cooperative targets; it never reads truth.  It does not know which
estimator it holds: anything with the
:class:`~mudeca.bias.protocol.BiasEstimator` interface plugs in (``ls``,
``gls``, ``sliding``, ``rls``, and the augmented-state EKF); the associator,
the track initiator and deleter are injected the same way
(:class:`LoopConfig`).

Bias uncertainty in the gate.  Until a radar's relative bias is known, its
compensated plots may sit several noise widths from the fused track.  The
uncertainty of the current compensation, ``P_X`` (the prior at first, then the
estimator's covariance), is added to the measurement noise when gating and
updating (a "consider" treatment: the track is not pulled by what is not
known), so that the gate is as wide as the bias is uncertain and tightens as
the estimate converges.  Only the reference radar, and radars whose bias is
determined, start tracks; with the loop *open* (no compensation, no bias
term) every radar starts its own tracks, as a bias-blind tracker would.
"""

from __future__ import annotations

import warnings
from bisect import bisect_right
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mudeca.association.assign import (
    GlobalNearestNeighbour,
    NearestNeighbour,
    assign_confirmed_first,
    assign_pairs,
    assign_pairs_confirmed_first,
    takes_every_pair,
)
from mudeca.association.gating import gate_threshold, polar_nis_within
from mudeca.bias.compensation import compensate_rows
from mudeca.bias.fusion import FusedPlots, weighted_fusion
from mudeca.bias.group_kernel import next_group
from mudeca.bias.loop_config import LoopConfig, loop_estimator, open_loop, update_grid
from mudeca.bias.protocol import AssociatedBatch, BiasEstimator, batch_cuts, concat_plots
from mudeca.bias.relative import RelativeBias
from mudeca.bias.scan_step import scan_step
from mudeca.bias.sector_step import SectorArgs, sector_step
from mudeca.bias.shared_tracks import SharedTracks
from mudeca.bias.solve import compensate
from mudeca.tracker import book_kernel, crossing_kernel, scan_kernel, sector_kernel
from mudeca.tracker import compiled as _compiled
from mudeca.tracker.beams import TWO_PI, BeamSweep
from mudeca.tracker.ekf import BatchEKF, measurement_noise
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sectors import pair_nis, sector_pairs
from mudeca.tracker.sensors import STRIDE, TIME, SensorSet
from mudeca.tracker.tracks import TrackTable

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["LoopConfig", "LoopResult", "MuDecaLoop", "loop_estimator", "open_loop", "run_loop"]

#: Associators whose answer depends on the gated pairs only (a sector's sparse pairs suffice).
_PAIRWISE = (GlobalNearestNeighbour, NearestNeighbour)

#: An estimated component beyond this many sigmas (prior and estimate) of zero is not applied.
PRIOR_SIGMAS = 5.0


@dataclass
class LoopResult:
    """What the loop produced for a whole table of plots.

    Attributes
    ----------
    labels : ndarray of int, shape (N,)
        Track id of each input plot (-1: not associated with a confirmed track).
    z_compensated : ndarray, shape (N, 3)
        Each plot compensated with the bias matrix in force when it was processed.
    bias_used : ndarray, shape (N, 3)
        That bias (m, rad, rad).
    estimate : RelativeBias
        The final estimate.
    history : list of RelativeBias
        The estimate after every update.
    fused : FusedPlots
        Weighted fusion of the compensated plots, per track.
    update_origin : float
        Time of the loop's first scan, where its update grid begins (:class:`LoopConfig`).
    """

    labels: IntArray
    z_compensated: Array
    bias_used: Array
    estimate: RelativeBias
    history: list[RelativeBias]
    fused: FusedPlots | None = None
    update_origin: float = float("nan")


class MuDecaLoop:
    """The closed loop, streaming: feed plots in time order, read the estimate and labels.

    Parameters
    ----------
    sensors : SensorSet
        The radars (one reference).
    estimator : BiasEstimator or str
        Any :class:`~mudeca.bias.protocol.BiasEstimator`, or an estimator name
        (built by :func:`loop_estimator` with the loop's defaults).
    config : LoopConfig, optional
    initial : RelativeBias, optional
        A registration to compensate with from the first plot on, over
        ``sensors`` (its reference radar's row too: an absolute registration
        compensates every radar), with its covariance as the bias uncertainty;
        no prior bound is applied to it.  Meant for
        :class:`~mudeca.bias.fixed.FixedBias`, which keeps it; a learning
        estimator's first answer replaces it.  Needs ``config.closed``.  By
        default the loop starts from no bias.

    Examples
    --------
    >>> loop = MuDecaLoop(sensors, make_estimator("gls", sensors))  # doctest: +SKIP
    >>> for batch in batches:                                        # doctest: +SKIP
    ...     loop.process(batch)
    ...     current = loop.estimate
    """

    def __init__(
        self, sensors: SensorSet, estimator: BiasEstimator | str = "gls",
        config: LoopConfig | None = None, initial: RelativeBias | None = None,
    ) -> None:
        self.sensors = sensors
        self.config = LoopConfig() if config is None else config
        self.initial = initial
        self.estimator = (loop_estimator(estimator, sensors, self.config)
                          if isinstance(estimator, str) else estimator)
        self.reset()

    # ---- state -------------------------------------------------------------

    def reset(self) -> None:
        """Forget tracks, data and the estimate."""
        c = self.config
        S = len(self.sensors)
        self.estimator.reset()
        self._period = np.array([np.nan if s.period is None else float(s.period)
                                 for s in self.sensors])
        self.tracks = TrackTable(c.accel_std, c.initiator, c.deleter, c.track_filter(),
                                 revisit=self._period)
        self.sweep = BeamSweep(self._period)
        self._max_range = np.zeros(len(self.sensors))  # longest range each sensor reported
        self.estimate = RelativeBias.zero(self.sensors)
        self.history: list[RelativeBias] = []
        prior = np.asarray(c.bias_prior_sigma, dtype=float) ** 2
        self._prior = prior
        self._X = np.zeros((S, STRIDE))  # m, rad, rad, ppm, s
        self._PX = np.zeros((S, 3, 3))
        for k, s in enumerate(self.sensors):
            if not s.reference and c.closed:
                self._PX[k] = np.diag(prior)
        self._can_start = np.array([s.reference or not c.closed for s in self.sensors])
        self._warned_far: set[tuple[int, int]] = set()
        # (a given registration is trusted as it is)
        self._shared = SharedTracks(S, c.min_shared_tracks if self.initial is None else 0,
                                    c.min_shared_plots)
        self._R = [measurement_noise(s) for s in self.sensors]  # R_s (constant)
        self._update_noise()
        # data processed since the last estimator update
        self._pending: list[tuple[PlotArrays, IntArray]] = []
        self._next_update, self.update_origin = -np.inf, float("nan")
        self._t = -np.inf
        if self.initial is not None:  # a known registration, in force from the first plot
            self._apply_initial(self.initial)

    @property
    def bias_matrix(self) -> Array:
        """The current polar compensation ``X`` (S, 3): m, rad, rad (see :attr:`bias_full`)."""
        return self._X[:, :3].copy()

    @property
    def bias_full(self) -> Array:
        """The current compensation of every component (S, STRIDE): m, rad, rad, ppm, s."""
        return self._X.copy()

    # ---- bias bookkeeping ----------------------------------------------------

    def _apply_estimate(self, est: RelativeBias) -> None:
        """Take the estimator's answer as the new compensation and its uncertainty."""
        if est is self.estimate:
            return  # the estimator had nothing new
        c = self.config
        self.estimate = est
        if self.history and self.history[-1].time == est.time:
            self.history[-1] = est  # no new groups since: the same point in time
        else:
            self.history.append(est)
        if not c.closed:
            return
        S = len(self.sensors)
        X = est.matrix  # (a new array: undetermined slots 0)
        PX = np.zeros((S, 3, 3))
        for k, s in enumerate(self.sensors):
            if s.reference:
                continue
            # keep the prior where the estimate is less certain (it says nothing more) or
            # beyond PRIOR_SIGMAS of it (a wrong early solution of a few mis-associations)
            C = est.cov(s.id)
            var = C.diagonal()  # (an undetermined slot's NaN as inf: never below the prior)
            var, x = np.where(np.isnan(var), np.inf, var), X[k, :3].copy()
            # (and not before it rests on enough tracks: a wrong one would not be corrected)
            det = est.determined[k, :3] & (var < self._prior) & self._shared.ready(k)
            far = det & (x * x > PRIOR_SIGMAS**2 * (self._prior + var))
            det &= ~far
            for comp in np.flatnonzero(far[: s.n_components]) if far.any() else ():
                if (k, comp) not in self._warned_far:
                    self._warned_far.add((k, comp))
                    u, f = ("m", 1.0) if comp == 0 else ("deg", float(np.degrees(1.0)))
                    warnings.warn(
                        f"{s.id} {('range', 'azimuth', 'elevation')[comp]}: an estimate of "
                        f"{x[comp] * f:.4g} {u} lies beyond {PRIOR_SIGMAS:g} sigma of the bias "
                        f"prior ({np.sqrt(self._prior[comp]) * f:.4g} {u}); not applied to the "
                        "compensation (widen the bias prior if it is real)", stacklevel=2)
            P = np.nan_to_num(C, nan=0.0)
            if not det.all():
                P[~det, :] = 0.0
                P[:, ~det] = 0.0
                P[~det, ~det] = self._prior[~det]
                X[k, :3][~det] = 0.0
            P[2, 2] = P[2, 2] if s.is_3d else 0.0
            PX[k] = P
            n = s.n_components
            if not self._can_start[k] and det[:n].all() and np.all(
                np.sqrt(np.diag(P)[:n]) <= c.converged_ratio * s.sigma[:n]
            ):
                self._can_start[k] = True
        self._X, self._PX = X, PX
        self._update_noise()

    def _apply_initial(self, est: RelativeBias) -> None:
        """A given registration as the compensation (every slot it determines, the
        reference's too) and its covariance as the bias uncertainty; every sensor it
        determines starts tracks at once.  No prior bound applies: it is given."""
        if est.sensor_ids != self.sensors.ids:
            raise ValueError(f"initial estimate over {est.sensor_ids}, the loop's sensors are "
                             f"{self.sensors.ids}")
        if not self.config.closed:
            raise ValueError("an initial registration needs the closed loop (config.closed)")
        self.estimate = est
        self._X = est.matrix.copy()
        for k, s in enumerate(self.sensors):
            n = s.n_components
            det = est.determined[k, :n]
            C = np.nan_to_num(est.cov(s.id)[:n, :n], nan=0.0)
            C[~det, :] = 0.0
            C[:, ~det] = 0.0
            C[~det, ~det] = self._prior[:n][~det]
            self._PX[k] = 0.0
            self._PX[k][:n, :n] = C
            self._can_start[k] = bool(s.reference or det.all())
        self._update_noise()

    def _update_noise(self) -> None:
        """``R_s + P_X,s`` per sensor: the noise a plot is gated and updated with."""
        self._RX = [self._R[k] + self._PX[k][: s.n_components, : s.n_components]
                    for k, s in enumerate(self.sensors)]

    def _flush(self, now: float, final: bool = False) -> None:
        """Hand the pending associated plots to the estimator and correct ``X``."""
        if not self._pending:
            return
        if len(self._pending) == 1:  # (one scan: its arrays as they are, never written)
            plots, track = self._pending[0]
        else:
            plots = concat_plots([p for p, _ in self._pending])
            track = np.concatenate([lab for _, lab in self._pending])
        self._pending = []
        labels = self._confirmed_labels(track)
        self._shared.add(plots.sensor, labels)
        self.estimator.update(AssociatedBatch(plots, labels, float(now)))
        est = self.estimator.estimate()
        if est.n_pairs > 0 or final:
            self._apply_estimate(est)

    def _confirmed_labels(self, track: IntArray) -> IntArray:
        """Track ids of confirmed tracks (and of confirmed tracks since deleted); else -1."""
        if _compiled.USE:  # (the same in one compiled pass)
            return book_kernel.confirmed_labels(self.tracks, track)
        return np.where(self.tracks.ever_confirmed(track), track, -1)

    # ---- one scan ------------------------------------------------------------

    def _missed(self, s: int, t: float, unassigned: IntArray, zhat: Array) -> IntArray:
        """Rows that sensor ``s``'s scan at ``t`` counts as missed (a miss counts only
        for tracks the sensor has updated before).

        A rotating radar: the tracks whose predicted azimuth (``zhat[:, 1]``) the
        beam crossed (``sweep_margin`` ago at the latest) since their last
        opportunity, inside the radar's coverage (predicted range ``zhat[:, 0]`` at
        most the longest range it has reported), with no plot of ``s`` within
        half a revolution of that crossing.  A radar with a period but fewer
        plots than :class:`~mudeca.tracker.beams.BeamSweep` needs to decide:
        none.  Otherwise: the scan's unassigned tracks.
        """
        tt = self.tracks
        if self.sweep.undecided(s):
            # a radar with a period whose plots cannot tell yet whether it rotates:
            # its scans may be single plots of a sweep, no opportunity for the others
            return unassigned[:0]
        if not self.sweep.rotating(s):
            return unassigned[(tt.seen_by[unassigned] >> s) & 1 == 1]
        T = self._period[s]
        before = t - T * self.config.sweep_margin / TWO_PI
        if _compiled.USE:  # (the same in one compiled pass)
            return crossing_kernel.missed_crossings(tt, self.sweep, s, zhat, before, T,
                                                    self._max_range[s], unassigned)
        crossed = self.sweep.last_crossing(s, zhat[:, 1], before)
        # a crossing half a revolution after the last booked one is a new revolution's
        # (the same crossing re-estimated later moves only as the target moves)
        due = np.flatnonzero((crossed > tt.last_checked[:, s] + 0.5 * T)
                             & ((tt.seen_by >> s) & 1 == 1)
                             & (zhat[:, 0] <= self._max_range[s]))
        tt.checked(due, s, crossed[due])
        late = due[tt.last_seen[due, s] < crossed[due] - 0.5 * T]
        free = np.zeros(len(tt), dtype=bool)
        free[unassigned] = True
        return late[free[late]]  # (ascending, as np.intersect1d)

    def _scan(self, plots: PlotArrays, s: int, t: float, z: Array,
              sector: bool = False) -> IntArray:
        """Process one scan of sensor ``s`` (compensated values ``z``); the track id per plot.

        Predict every track to the scan time ``t``; one measurement prediction
        (``h``, ``H``, ``S = H P H^T + R + P_X``, ``S^-1``) serves the gate, the
        assignment and the update.  A rotating radar's ``sector`` (its plots over up to
        ``LoopConfig.sector`` of beam travel, the last at ``t``): each pair that may gate
        (:func:`~mudeca.tracker.sectors.sector_pairs`) is gated with the track predicted
        to the plot's own time (:func:`~mudeca.tracker.sectors.pair_nis`), and each
        assigned track is predicted to its plot's time and updated there.  Compiled, with
        GNN or NN: one call (:func:`~mudeca.bias.scan_step.scan_step`,
        :func:`~mudeca.bias.sector_step.sector_step`).
        """
        c = self.config
        sensor = self.sensors[s]
        m = sensor.n_components
        out = np.full(len(plots), -1, dtype=np.int64)
        tt = self.tracks
        gamma = gate_threshold(c.gate_probability, m)
        excl = gate_threshold(c.init_exclusion_probability, m)
        gamma_init = max(gamma, excl)
        compiled = _compiled.USE and c.track_filter is BatchEKF
        step = len(tt) and compiled and takes_every_pair(c.association)  # (one call each)
        if step and sector:
            a = SectorArgs(self.sweep, s, sensor, self._RX[s], t, gamma, gamma_init, excl,
                           c.accel_psd_rotating, c.sweep_margin, self._period[s],
                           self._max_range[s])
            out, unassigned = sector_step(tt, a, plots.time, plots.z[:, 1], z[:, :m],
                                          c.association)
        elif step and not self.sweep.rotating(s):
            out, unassigned = scan_step(tt, t, sensor, s, self._RX[s], z[:, :m], gamma,
                                        gamma_init, excl, c.accel_std, self.sweep.undecided(s),
                                        c.association)
        elif len(tt):
            accel = c.accel_psd_rotating if sector else c.accel_std
            zm = z[:, :m]
            # NIS of the pairs that can be inside the widest gate used below (elsewhere inf)
            if sector and compiled:
                rows, cols, nis, seen_as = sector_kernel.sector_gate(
                    tt, self.sweep, s, sensor, plots.time, plots.z[:, 1], zm, t, gamma_init,
                    accel, c.sweep_margin, self._RX[s])
            elif sector:
                rows, cols, seen_as = sector_pairs(
                    tt, self.sweep, s, sensor, plots.time, plots.z[:, 1], t, gamma_init,
                    accel, c.sweep_margin)
                nis = pair_nis(c.track_filter(), tt, sensor, self._RX[s],
                               plots.time, zm, rows, cols, accel)
            elif compiled:
                pred, rows, cols, nis = scan_kernel.scan_gate(tt, t, sensor, self._RX[s], zm,
                                                              gamma_init, accel)
                seen_as = pred.zhat
            else:
                tt.predict(t, accel_std=accel)
                pred = tt.measurement_prediction(sensor, self._RX[s])
                d2 = polar_nis_within(pred.zhat, zm, pred.S, pred.S_inv, gamma_init)
                rows, cols = np.nonzero(d2 != np.inf)
                nis = d2[rows, cols]
                seen_as = pred.zhat
            # the associators that look at gated pairs only take the pairs as they are
            sparse = isinstance(c.association, _PAIRWISE)
            shape = (len(tt), len(plots))
            if not sparse:
                d2 = np.full(shape, np.inf)
                d2[rows, cols] = nis
            rotating = self.sweep.rotating(s)
            if sparse and rotating:
                r_a, p_a, unassigned_tracks, unassigned = assign_pairs_confirmed_first(
                    c.association, rows, cols, nis, shape, gamma, tt.confirmed)
            elif sparse:
                r_a, p_a, unassigned_tracks, unassigned = assign_pairs(
                    c.association, rows, cols, nis, shape, gamma)
            elif rotating:
                r_a, p_a, unassigned_tracks, unassigned = assign_confirmed_first(
                    c.association, d2, gamma, tt.confirmed)
            else:
                a = c.association.assign(d2, d2 <= gamma)
                r_a, p_a = a.track_rows, a.plot_cols
                unassigned_tracks, unassigned = a.unassigned_tracks, a.unassigned_plots
            missed = self._missed(s, t, unassigned_tracks, seen_as)
            if sector and r_a.size and compiled:
                sector_kernel.predict_update(tt, r_a, plots.time[p_a], zm[p_a], sensor,
                                             self._RX[s], accel)
                tt.record_scan(r_a, missed, s)
            elif sector and r_a.size:
                tt.predict(plots.time[p_a], rows=r_a, accel_std=accel, continuous=True)
                pred = tt.measurement_prediction(sensor, self._RX[s], rows=r_a)
                tt.update(r_a, zm[p_a], pred, missed=missed, sensor_index=s, aligned=True)
            elif not sector and compiled:
                scan_kernel.scan_update(tt, r_a, zm[p_a], pred)
                tt.record_scan(r_a, missed, s)
            elif not sector:
                tt.update(r_a, zm[p_a], pred, missed=missed, sensor_index=s)
            else:
                tt.record_scan(r_a, missed, s)
            out[p_a] = tt.track_id[r_a]
            if unassigned.size:
                if sparse:  # not far: some pair's NIS not above the exclusion gate
                    near = np.zeros(len(plots), dtype=bool)
                    near[cols[~(nis > excl)]] = True
                    unassigned = unassigned[~near[unassigned]]
                else:
                    unassigned = unassigned[(d2[:, unassigned] > excl).all(axis=0)]
        else:
            unassigned = np.arange(len(plots))
        if unassigned.size and self._can_start[s]:
            sub = PlotArrays(plots.time[unassigned], plots.sensor[unassigned], z[unassigned],
                             plots.altitude[unassigned], plots.row[unassigned])
            rot = self.sweep.rotating(s)
            out[unassigned] = tt.initiate_and_prune(
                sub, self.sensors, t, speed_gate=rot,
                confirm_m=c.initiator.confirm_m + (c.rotating_extra_hits if rot else 0))
        else:
            tt.prune(t)
        return out

    # ---- streaming API -------------------------------------------------------

    def process(self, plots: PlotArrays) -> tuple[IntArray, Array, Array]:
        """Run a batch of plots (any order within the batch; batches in time order).

        A rotating radar's sector (``LoopConfig.sector``) ends with the batch, so
        the batching can move a few associations where a batch ends: on
        ``enroute``, 60 s batches move the final estimate by up to 0.17 sigma
        against one batch, 600 s batches by 0.02 sigma.

        Returns
        -------
        labels : ndarray of int, shape (n,)
            Track id per plot (-1: not associated; tentative-track ids are
            returned as they are, see :meth:`confirmed`).
        z_compensated : ndarray, shape (n, 3)
        bias_used : ndarray, shape (n, 3)
        """
        n = len(plots)
        labels = np.full(n, -1, dtype=np.int64)
        zc = np.empty((n, 3))
        used = np.empty((n, 3))
        if n == 0:
            return labels, zc, used
        order = np.lexsort((plots.sensor, plots.time))
        ps = plots.take(order)  # sorted once: every scan below is a slice (or a sector)
        t, s = ps.time, ps.sensor
        brk = np.flatnonzero((np.diff(s) != 0) | (np.diff(t) > self.config.scan_window)) + 1
        bounds = np.concatenate([[0], brk, [n]]).tolist()
        lab_s = np.empty(n, dtype=np.int64)
        z_s = ps.z.copy()
        used_s = np.zeros((n, 3))
        todo = np.ones(n, dtype=bool)  # not taken yet (by a rotating radar's sector)
        ranges = np.ascontiguousarray(ps.z[:, 0])
        a = 0  # the first plot not done (every one before it is)
        while a < n:
            k = bisect_right(bounds, a) - 1  # its slice, [bounds[k], b)
            b = bounds[k + 1]
            si = int(s[a])
            # a rotating radar's sector: its plots over LoopConfig.sector of beam travel
            sector = self.sweep.rotating(si)
            span = self._period[si] * self.config.sector / TWO_PI if sector else 0.0
            if _compiled.USE:  # (the same in one compiled pass)
                idx, a, r_max = next_group(t, s, todo, a, b, span, sector, ranges)
            else:
                if sector:
                    end = int(np.searchsorted(t, t[a] + span, "left"))
                    idx = a + np.flatnonzero((s[a:end] == si) & todo[a:end])
                else:
                    idx = a + np.flatnonzero(todo[a:b])
                todo[idx] = False
                a += int(np.argmax(todo[a:]))  # (stops at the first True)
                if not todo[a]:
                    a = n  # (all done)
                r_max = float(ranges[idx].max())
            t_scan = float(t[idx[-1]]) if sector else float(t[idx].sum() / idx.size)  # (mean)
            if t_scan >= self._next_update:
                if np.isfinite(self._next_update):
                    self._flush(t_scan)
                else:  # the first scan: the update grid's origin (LoopConfig.update_origin)
                    self.update_origin, self._next_update = t_scan, update_grid(self.config, t_scan)
                self._next_update += self.config.update_interval
            sub = PlotArrays(t[idx], s[idx], ps.z[idx], ps.altitude[idx], ps.row[idx])
            self.sweep.observe(si, sub.time, sub.z[:, 1])
            self._max_range[si] = max(self._max_range[si], r_max)
            tracked = sub
            if not self.config.closed:
                z = z_s[idx]
            elif _compiled.USE:  # (the same in one compiled pass)
                z = compensate_rows(ps.z, idx, self._X, si, z_s, used_s)
            else:
                z = z_s[idx]
                used_s[idx] = self._X[si, :3]
                compensate(sub, self._X, out=z)  # z - X_s (and the range gain)
                z_s[idx] = z
            tau = self._X[si, TIME] if self.config.closed else 0.0
            if tau:  # the clock offset: the target was there tau s before the stamp
                tracked = PlotArrays(sub.time - tau, sub.sensor, sub.z, sub.altitude, sub.row)
                t_scan -= tau
            lab_s[idx] = self._scan(tracked, si, t_scan, z, sector=sector)
            self._pending.append((sub, lab_s[idx]))
            self._t = max(self._t, t_scan)
        labels[order], zc[order], used[order] = lab_s, z_s, used_s
        return labels, zc, used

    def finish(self) -> RelativeBias:
        """Flush the last data to the estimator; return the final estimate."""
        self._flush(self._t, final=True)
        est = self.estimator.finalize()
        if est.n_pairs > 0:
            self.estimate = est
            if self.history:
                self.history[-1] = est
        return self.estimate

    def confirmed(self, labels: IntArray) -> IntArray:
        """Labels with tracks that were never confirmed replaced by -1."""
        return self._confirmed_labels(np.asarray(labels, dtype=np.int64))


def run_loop(
    plots: PlotArrays,
    sensors: SensorSet,
    estimator: BiasEstimator | str = "gls",
    config: LoopConfig | None = None,
    *,
    fuse: bool = True,
    batch_seconds: float | None = None,
    cuts: Callable[[Array, float], IntArray] = batch_cuts,
    initial: RelativeBias | None = None,
) -> LoopResult:
    """Whole-table call: run the closed loop over all plots, in time order.

    Parameters
    ----------
    plots : PlotArrays
        Raw plots (unlabelled).
    sensors : SensorSet
    estimator : BiasEstimator or str
        An estimator, or its name (:func:`loop_estimator`).
    config : LoopConfig, optional
    fuse : bool
        Also fuse the compensated plots (weighted fusion per track).
    batch_seconds : float, optional
        Feed the loop in batches of this many seconds (default: all at once).
        Synchronous radars give the same result; for rotating ones a batch's
        end also ends each radar's sector in force (:meth:`MuDecaLoop.process`).
    cuts : callable
        ``cuts(sorted times, batch_seconds)``: where the batches begin (all but the
        first); default :func:`~mudeca.bias.protocol.batch_cuts` (edges from the first
        plot on), or a reader's fixed grid.
    initial : RelativeBias, optional
        A registration in force from the first plot (:class:`MuDecaLoop`'s).
    """
    loop = MuDecaLoop(sensors, estimator, config, initial)
    n = len(plots)
    labels = np.full(n, -1, dtype=np.int64)
    zc, used = np.zeros((n, 3)), np.zeros((n, 3))
    order = np.argsort(plots.time, kind="stable")
    chunks = ([order] if batch_seconds is None
              else np.split(order, cuts(plots.time[order], batch_seconds)))
    for idx in chunks:
        if idx.size == 0:
            continue
        lab, z, u = loop.process(plots.take(idx))
        labels[idx], zc[idx], used[idx] = lab, z, u
    est = loop.finish()
    labels = loop.confirmed(labels)
    fused = None
    if fuse:
        # (a clock offset: each plot at the time its target was there)
        t_c = plots.time - loop.bias_full[plots.sensor, TIME]
        comp = PlotArrays(t_c, plots.sensor, zc, plots.altitude, plots.row)
        fused = weighted_fusion(comp, labels, sensors, None)
    return LoopResult(labels, zc, used, est, loop.history, fused, loop.update_origin)
