"""Batch least-squares estimators for the loop: ``ls`` (the paper's eq. 17), ``gls``, ``sliding``.

:class:`BatchLeastSquares` keeps the associated plots and re-solves with
:func:`mudeca.bias.solve.solve_relative_bias` (iterated re-linearisation) as data
arrive, over everything so far or a sliding window.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.adsb_check import addresses_of, excluded_reports, faulty_adsb_labels
from mudeca.bias.alignment import SEGMENT_TOLERANCE, default_segment, segment_index
from mudeca.bias.model import active_slots
from mudeca.bias.part_segments import LastSegments
from mudeca.bias.protocol import AssociatedBatch, concat_plots
from mudeca.bias.recursive import DriftMonitor, monitor_block
from mudeca.bias.relative import RelativeBias
from mudeca.bias.solve import (
    NormalEquations,
    SolveReport,
    build_alignment,
    compensate,
    normal_equations,
    relative_bias_from,
    solve_normal,
    solve_relative_bias,
)
from mudeca.bias.streaming_state import FullSolveState, add_into
from mudeca.bias.velocity import needs_velocity, with_label_velocity
from mudeca.tracker.measurement import wrap_angle
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.sensors import RANGE_GAIN, STRIDE, TIME, SensorSet

#: Speed (m/s) at which a change of the clock offset is converted to metres when
#: deciding whether the stored equations are still linearised closely enough.
FAST_TARGET_SPEED = 300.0

IntArray = NDArray[np.int64]
Array = NDArray[np.float64]




class BatchLeastSquares:
    """Batch (re-solved) least squares over the data so far, or a sliding window.

    Each :meth:`estimate` runs the iterated solve of
    :func:`mudeca.bias.solve.solve_relative_bias` over the stored plots,
    warm-started from the previous estimate.

    Parameters
    ----------
    sensors : SensorSet
        The radars.
    weighting : {"gls", "ls"}
        ``ls`` is the paper's eq. (17); ``gls`` weights by the pair covariance.
    window : float, optional
        Sliding window (s): only groups in the last ``window`` seconds count,
        and older plots are dropped.
    max_iter : int
        Re-linearisations per estimate.
    mode : {"joint", "reference"}
        Joint solve over all overlapping pairs, or each radar against the reference.
    max_gap : float, optional
        Longest interpolation interval (s).
    outlier_probability : float, optional
        Leave out groups with a residual beyond this chi-square quantile
        (robustness to occasional wrong associations in the closed loop).
    scheme : {"segment", "interpolate"}
        Time alignment (:func:`mudeca.bias.solve.build_alignment`); the
        incremental updates below need ``"segment"``.
    growth : float
        Without a window, the full iterated re-solve (all data re-linearised)
        runs when the data have grown by this factor since the last one; in
        between, new groups are linearised at the current estimate and added
        to the stored normal equations (``X = H^-1 b``, ``b = sum H_k X_k + g_k``),
        so the full solves of a long run cost O(N) in all (a geometric
        series), not O(N^2).  ``growth=1`` re-solves every time.
    absorb_fraction : float
        Between full solves, completed segments are absorbed once they hold at
        least this fraction of the plots already in the estimate (less would
        change its information, and so the estimate, by less than that
        fraction); until then the estimate stands.  ``0`` absorbs every
        completed segment at once.  The cadence of a long run's estimates so
        slows as the estimate matures; :meth:`finalize` uses everything.  With
        ``max_stored``, segments are absorbed once they hold half that many
        plots at the latest (else the plots waiting would grow with the
        recording: 5 % of 10^8 plots is 5 x 10^6 plots held).
    adaptive : bool
        With ``window`` (``sliding``): make the reported covariance honest when the
        bias moves (default on).  Each completed block of ``drift_block`` s of groups,
        linearised at the estimate, goes to a :class:`~mudeca.bias.recursive.DriftMonitor`;
        for the components it finds moving, with random-walk intensity ``q``, the
        covariance is increased by ``q window / 3``, the variance by which a random walk
        of that intensity moves away from the window's mean by the window's end
        (``q / W^2 int int min(s, u) ds du`` over the window).  A constant bias leaves
        ``q = 0`` and the estimate as without.  Ignored without a window.
    drift_block, drift_false_alarm : float
        The monitor's block length (s) and false-alarm probability.
    origin : float, optional
        Start of the segment grid, s (default: the first time seen), so that
        estimators of consecutive spans of one recording share one grid.
    max_stored : int or None
        Without a window: once more than this many plots are stored (and the
        estimate sits at its linearisation point), the plots already in the
        estimate are dropped and only their normal equations kept, so that a
        long recording runs in bounded memory (:meth:`_retire`; about 64 bytes
        a plot, 16 MB at the default).  None keeps every plot for the full
        re-solves.

    Notes
    -----
    Between full solves each completed segment is linearised once, at the
    estimate in force when it is absorbed; a scheduled full re-solve runs only
    when re-linearising would matter (:meth:`_at_linearisation_point`).  The
    final estimate after the last batch uses every plot (:meth:`finalize`).
    """

    def __init__(
        self,
        sensors: SensorSet,
        weighting: str = "gls",
        *,
        window: float | None = None,
        max_iter: int = 10,
        mode: str = "joint",
        max_gap: float | None = None,
        outlier_probability: float | None = None,
        growth: float = 2.0,
        scheme: str = "segment",
        absorb_fraction: float = 0.05,
        adaptive: bool = True,
        drift_block: float = 10.0,
        drift_false_alarm: float = 1e-3,
        max_stored: int | None = 250_000,
        origin: float | None = None,
    ) -> None:
        self.sensors = sensors
        self.origin = None if origin is None else float(origin)
        self.max_stored = None if max_stored is None else int(max_stored)
        self.adaptive = bool(adaptive) and window is not None
        self.drift_block = float(drift_block)
        self.drift_false_alarm = float(drift_false_alarm)
        self.outlier_probability = outlier_probability
        self.growth = float(growth)
        self.absorb_fraction = float(absorb_fraction)
        self.scheme = scheme
        self.weighting = weighting
        self.window = window
        self.max_iter = max_iter
        self.mode = mode
        self.max_gap = max_gap
        self.name = weighting if window is None else "sliding"
        self.reset()

    def reset(self) -> None:
        self._parts: list[PlotArrays] = []
        self._last_segment = LastSegments()  # of each stored part
        self._labels: list[IntArray] = []
        self._current = RelativeBias.zero(self.sensors)
        self._excluded_adsb: set[str] = set()  # ADS-B aircraft excluded as faulty
        self._dirty = False
        self._t = float("nan")
        self._full: FullSolveState | None = None  # state of the last full re-solve
        self._segment: float | None = None  # the segment length in use (max_gap: that)
        self._n = 0
        self._t_plot = -float("inf")  # the latest time of a stored plot (an upper bound)
        self._until = float("inf")
        # start of the segment grid: given, or the first time seen
        self._origin = float("nan") if self.origin is None else self.origin
        self.monitor = (DriftMonitor(active_slots(self.sensors),
                                     monitor_block(self.sensors, self.drift_block),
                                     false_alarm=self.drift_false_alarm)
                        if self.adaptive else None)
        self._fed_block = -1  # blocks up to this one have gone to the monitor
        self._retired = False  # absorbed plots dropped: no full re-solve from here on
        self.retired_plots = 0
        self._info: NormalEquations | None = None  # the equations behind the estimate

    def information(self) -> NormalEquations:
        """The normal equations behind the current estimate, in absolute form.

        ``H`` (and ``K`` for ``ls``) summed over the groups in the estimate, and
        ``g = H X`` at the estimate ``X`` (undetermined slots: no rows, no
        columns), so that the equations of disjoint data add and
        ``X = (sum H)^-1 sum g`` combines their estimates
        (:mod:`mudeca.scenarios.evaluation.chunked`).  Empty before any estimate.

        Returns
        -------
        NormalEquations
            A copy over :func:`~mudeca.bias.model.active_slots`.
        """
        ls = self.weighting == "ls"
        ne = self._info
        if ne is None:
            return NormalEquations.empty(active_slots(self.sensors), with_K=ls)
        x = self._current.vector[ne.slots]
        known = np.isfinite(x)
        H = np.where(np.outer(known, known), ne.H, 0.0)
        K = None if ne.K is None else np.where(np.outer(known, known), ne.K, 0.0)
        return NormalEquations(ne.slots.copy(), H, H @ np.where(known, x, 0.0), K,
                               ne.n_groups, ne.chi2, ne.last_time)

    @property
    def segment(self) -> float | None:
        """The segment length (s) of the latest solve (``max_gap`` when given; None before)."""
        return self.max_gap if self.max_gap is not None else self._segment

    @property
    def data_until(self) -> float:
        """The current estimate uses the stored plots earlier than this time (s).

        The segment still open (and, between full solves, completed segments
        waiting for ``absorb_fraction``) is left for later; ``inf`` after
        :meth:`finalize` (every plot).
        """
        return self._until

    def update(self, batch: AssociatedBatch) -> None:
        if np.isnan(self._origin) and len(batch.plots):
            self._origin = float(batch.plots.time.min())
        use = batch.labels >= 0
        if self._excluded_adsb:  # (else no report is faulty)
            use &= ~self._faulty_rows(batch.plots)
        keep = np.flatnonzero(use)
        if not keep.size:
            return
        self._parts.append(batch.plots.take(keep))  # (by index: cheaper than by mask)
        self._labels.append(batch.labels[keep])
        self._n += int(keep.size)
        self._t_plot = max(self._t_plot, float(self._parts[-1].time.max()))
        self._t = batch.time if np.isnan(self._t) else max(self._t, batch.time)
        self._dirty = True
        if self.window is not None and len(self._parts) > 1:
            self._compact(self._t - 2.0 * self.window)

    def _faulty_rows(self, plots: PlotArrays) -> np.ndarray:
        """The ADS-B reports of aircraft a solve has excluded as faulty (they stay out)."""
        return excluded_reports(plots, self.sensors, self._excluded_adsb)

    def _marked(self, est: RelativeBias) -> RelativeBias:
        """``est`` listing every aircraft excluded so far (:mod:`mudeca.bias.adsb_check`)."""
        self._excluded_adsb |= set(est.excluded_adsb)
        if tuple(sorted(self._excluded_adsb)) == est.excluded_adsb:
            return est
        return replace(est, excluded_adsb=tuple(sorted(self._excluded_adsb)))

    def _compact(self, t_min: float) -> None:
        plots = concat_plots(self._parts)
        labels = np.concatenate(self._labels)
        m = plots.time >= t_min
        self._parts, self._labels = [plots.take(m)], [labels[m]]

    def estimate(self) -> RelativeBias:
        if not self._dirty:
            return self._current
        full = self._full
        if self.window is not None or full is None:
            self._current = self._full_solve()
        elif not self._retired and ((self._n >= self.growth * full.n
                                     and not self._at_linearisation_point())
                                    or (self._n > full.n and full.contradicted())):
            self._current = self._full_solve()  # (contradicted: see solve_relative_bias)
        else:
            if self._n >= self.growth * full.n:
                full.n = self._n  # re-linearising would change nothing: next check later
            self._current = self._incremental()
            self._retire()
        self._current = self._marked(self._current)
        self._dirty = False
        return self._current

    def _retire(self) -> None:
        """Bounded memory: drop the stored plots already in the estimate, keeping their
        normal equations, once more than ``max_stored`` are stored and the estimate sits
        at its linearisation point (:meth:`_at_linearisation_point`).

        From then on the full re-solve (which re-linearises every stored plot) no
        longer runs: each later segment is linearised once at the estimate in force
        when it is absorbed, and the dropped ones stay linearised where they were --
        which, by the test above, changes the compensated plots by less than a tenth
        of the estimate's sigma.  A long recording then costs memory for the plots
        of the recent segments only.  Later retirements need no such test (the
        estimate's sigma shrinks as data come, the first points stay where they
        were: the test would fail for good and the plots pile up again); they
        drop the plots as soon as more than ``max_stored`` are stored.
        """
        full = self._full
        if (self.max_stored is None or full is None or self.window is not None
                or self._n - self.retired_plots <= self.max_stored  # the plots stored
                or not (self._retired or self._at_linearisation_point())):
            return  # (once retired, nothing re-linearises stored plots: no test needed)
        D, k_until = full.segment, full.k_until
        k = 0
        while k < len(self._parts) and (len(self._parts[k]) == 0 or int(
                segment_index(self._parts[k].time.max(), D, self._origin)) < k_until):
            k += 1
        if k == 0:
            return
        if self.sensors.reference.is_adsb and self.outlier_probability is not None:
            self._test_aircraft(concat_plots(self._parts[:k]), np.concatenate(self._labels[:k]),
                                D)
        self.retired_plots += sum(len(p) for p in self._parts[:k])
        self._parts, self._labels = self._parts[k:], self._labels[k:]
        self._retired = True

    def _test_aircraft(self, plots: PlotArrays, labels: IntArray, segment: float) -> None:
        """The per-aircraft ADS-B test (:mod:`mudeca.bias.adsb_check`) on plots about to be
        retired, and on the stored tail at the end: a failing aircraft is listed and its
        later reports stay out (its absorbed groups passed the group-by-group test)."""
        plots = with_label_velocity(plots, labels, self.sensors, X := self._current.matrix)
        al = build_alignment(plots, labels, self.sensors, self.mode, segment, self.scheme,
                             self._origin)
        bad = faulty_adsb_labels(plots, compensate(plots, X, sensors=self.sensors), labels, al,
                                 self.sensors, self.outlier_probability)
        rows = self.sensors.is_adsb[plots.sensor] & np.isin(labels, bad)
        self._excluded_adsb |= set(addresses_of(plots, rows))

    def _at_linearisation_point(self, tol: float = 0.1) -> bool:
        """Whether re-linearising at the current estimate would change nothing that matters.

        The stored normal equations are linearised at the last full solve's
        estimate and at each absorbed segment's; the measurement model is linear in a range bias and
        curved in the angles, so moving the linearisation point by ``d``
        (angles ``d_a`` in rad, range ``d_r`` in m) changes the compensated
        plots by at most about ``r_max d_a^2 + d_a |d_r|`` metres (second
        order; ``r_max`` the longest range in the data).  The scheduled full
        re-solve is skipped while that is below ``tol`` times the estimate's
        smallest sigma expressed in metres, over every point the stored
        equations were linearised at; it runs when the estimate has moved
        (early data, a changing association).
        """
        full, cur = self._full, self._current
        if full is None:
            return False
        slots = full.slots
        if slots.size == 0:
            return True  # only the reference radar: nothing is estimated
        # every point the stored equations were linearised at: the full solve's and each
        # absorbed segment's
        pts = np.array([full.X.reshape(-1)[slots], *full.lin])
        d = cur.matrix.reshape(-1)[slots][None, :] - pts
        comp = slots % STRIDE
        ang = (comp == 1) | (comp == 2)
        d[:, ang] = wrap_angle(d[:, ang])
        sd = np.sqrt(np.diag(cur.covariance)[slots])
        if not np.all(np.isfinite(sd)) or not np.all(np.isfinite(d)):
            return False
        r_max = full.r_max
        # the range gain and clock offset as the metres they move a plot by (at the
        # longest range, and at a fast aircraft's speed)
        metres = np.where(comp == RANGE_GAIN, r_max * 1e-6,
                          np.where(comp == TIME, FAST_TARGET_SPEED, 1.0))
        d = d * metres
        sd = sd * metres
        da = np.max(np.abs(d[:, ang]), axis=1) if ang.any() else np.zeros(len(d))
        dr = np.max(np.abs(d[:, ~ang]), axis=1) if (~ang).any() else np.zeros(len(d))
        change = float(np.max(r_max * da * da + da * dr))
        scale = np.where(ang, sd * full.r_min, sd).min()  # smallest sigma, in metres
        return bool(change <= tol * scale)

    def finalize(self) -> RelativeBias:
        """The estimate from every plot (called by the loop after the last batch).

        The plots not yet in the estimate (the open segment, segments waiting
        for ``absorb_fraction``) are absorbed; when re-linearising would
        matter (see :meth:`_at_linearisation_point`), or without stored normal
        equations, everything is re-solved instead.
        """
        if self._parts:
            # (an ADS-B reference: the full solve tests every aircraft's reports at the end,
            # which absorbing segment by segment does not; the groups were tested one by one.
            # Once plots are retired, though, a full solve would see the stored ones only:
            # the retired equations are absorbed, and the aircraft excluded so far stay out)
            if (self._full is not None and self.window is None
                    and (self._retired or (not self.sensors.reference.is_adsb
                                           and self._at_linearisation_point()))):
                if self._retired and self.sensors.reference.is_adsb and self.outlier_probability:
                    self._test_aircraft(concat_plots(self._parts),  # the stored tail's too
                                        np.concatenate(self._labels), self._full.segment)
                self._current = self._incremental(final=True)
                self._full = None  # everything is in: more data start from a full solve
            else:
                self._current = self._full_solve(everything=True)
            self._current = self._marked(self._current)
            self._dirty = False
        return self._current

    def _data(self) -> tuple[PlotArrays, IntArray]:
        """All stored plots (compacted into one part)."""
        plots = concat_plots(self._parts)
        labels = np.concatenate(self._labels)
        self._parts, self._labels = [plots], [labels]
        return plots, labels

    def _full_solve(self, everything: bool = False) -> RelativeBias:
        """Iterated solve over all stored data (the segments completed so far when streaming).

        Without a window and with segment alignment the streaming estimate
        uses the completed segments only (the open one waits, as in
        :meth:`_incremental`), and its normal equations are kept for the
        increments; ``everything`` (:meth:`finalize`) uses every plot.
        """
        plots, labels = self._data()
        seg = self.max_gap
        if seg is None and self.scheme == "segment":
            seg = default_segment(plots.time, plots.sensor, labels, len(self.sensors))
        self._segment = seg
        keep_normal = self.window is None and seg is not None and self.scheme == "segment"
        t_cut, k_cut = float("inf"), None
        if keep_normal and not everything:
            idx = segment_index(plots.time, seg, self._origin)
            k_cut = int(idx.max())  # the open segment
            t_cut = k_cut * seg
            done = idx < k_cut
            if not np.any(done):
                return self._current  # no segment complete yet
            if not np.all(done):
                # stored as two parts, so that the increments look at the open one only
                self._parts = [plots.take(done), plots.take(~done)]
                self._labels = [labels[done], labels[~done]]
                plots, labels = self._parts[0], self._labels[0]
        rep: list[SolveReport] = []
        self._until = t_cut
        est = solve_relative_bias(
            plots, labels, self.sensors, self.weighting,
            max_iter=self.max_iter, mode=self.mode, max_gap=seg, scheme=self.scheme,
            initial=self._current.vector.reshape(-1, STRIDE), window=self.window,
            t_end=self._t if self.window is not None else None, warn=False,
            outlier_probability=self.outlier_probability, report=rep,
            origin=self._origin,
        )
        r = rep[0]
        self._info = r.normal
        if self.monitor is not None and r.alignment is not None:
            est = self._monitor_drift(r.plots, est, r.alignment, everything)
        if keep_normal and not everything and r.normal is not None:
            ne = r.normal
            x = est.matrix.reshape(-1)[ne.slots]
            # later increments take the plots from this segment boundary on
            self._full = FullSolveState(
                n=self._n, k_until=k_cut, segment=seg, H=ne.H.copy(), b=ne.H @ x + ne.g,
                K=None if ne.K is None else ne.K.copy(), n_in=len(plots),
                X=est.matrix.copy(), slots=ne.slots.copy(),
                r_max=float(np.nanmax(plots.z[:, 0])), r_min=float(np.nanmin(plots.z[:, 0])),
                groups=ne.n_groups, t=ne.last_time)
        return est

    def _monitor_drift(self, plots: PlotArrays, est: RelativeBias, al, everything: bool
                       ) -> RelativeBias:
        """Hand the newly completed blocks to the monitor; widen ``est`` for a moving bias."""
        mon = self.monitor
        if np.isnan(mon.origin):
            mon.origin = self._origin
        if len(al):
            blk = mon.block_of(al.time)
            k_open = int(mon.block_of(self._t)) + (1 if everything else 0)
            new = np.unique(blk[(blk > self._fed_block) & (blk < k_open)])
            if new.size:
                X = np.nan_to_num(est.matrix)
                z = compensate(plots, X, sensors=self.sensors)
                for k in new:
                    ab = al.restrict(blk == k)
                    ne = normal_equations(plots, z, ab, self.sensors, self.weighting,
                                          outlier_probability=self.outlier_probability)
                    if ne.n_groups:
                        x = X.reshape(-1)[ne.slots]
                        mon.add(float(ab.time.max()), ne.H, ne.H @ x + ne.g,
                                float(ab.time.min()))
                self._fed_block = int(new.max())
        if not mon.moving:
            return est
        cov = est.covariance.copy()
        d = mon.slots
        cov[d, d] += mon.q * self.window / 3.0
        return replace(est, covariance=cov)

    def _absorb_at(self, n_in: int) -> float:
        """Plots of completed segments from which they are absorbed (``absorb_fraction``)."""
        at = self.absorb_fraction * n_in
        return at if self.max_stored is None else min(at, 0.5 * self.max_stored)

    def _incremental(self, final: bool = False) -> RelativeBias:
        """Full-solve normal equations + the segments completed since, each linearised once.

        Segments completed since the last call are linearised at the current
        estimate and absorbed; the still open segment waits until it is
        complete (it would be recomputed at every call otherwise), so the
        estimate between full solves lags the data by at most one segment.
        A call costs the plots since the previous one, not all data; a call
        that completes no segment returns the current estimate.  ``final``:
        absorb every remaining plot, the open segment included.
        """
        full = self._full
        D = full.segment
        k_until = full.k_until  # segments before this one are in the estimate
        if not final and math.floor((self._t_plot - self._origin) / D
                                    + SEGMENT_TOLERANCE) <= k_until:
            return self._current  # no plot past the segments in: none completed (as below)
        if full.acc is None:  # segments completed since the full solve, absorbed
            full.acc = NormalEquations.empty(active_slots(self.sensors),
                                             with_K=self.weighting == "ls")
        # parts arrive in time order: the recent ones are a suffix
        k, k_last = self._last_segment.suffix(self._parts, D, self._origin, k_until)
        if len(self._parts) - k > 16:  # many small batches waiting: one part, scanned once
            self._parts[k:] = [concat_plots(self._parts[k:])]
            self._labels[k:] = [np.concatenate(self._labels[k:])]
        if not final and k_last <= k_until:
            return self._current  # no segment completed (as the tests below find)
        recent = [(p, lab) for p, lab in zip(self._parts[k:], self._labels[k:], strict=True)
                  if len(p)]
        if not recent:
            return self._current
        k_hi = None if final else k_last
        if k_hi is not None and (k_hi <= k_until or sum(len(p) for p, _ in recent)
                                 < self._absorb_at(full.n_in)):
            return self._current  # no segment completed, or too few plots waiting in all
        idx = [self._last_segment.indices(p, D, self._origin) for p, _ in recent]
        sel = [(i >= k_until) & (True if k_hi is None else i < k_hi) for i in idx]
        n_new = sum(int(np.count_nonzero(m_)) for m_ in sel)
        if not final and 0 < n_new < self._absorb_at(full.n_in):
            return self._current  # too little new information yet: wait for more segments
        X = self._current.matrix
        sub = concat_plots([p for p, _ in recent])
        lab = np.concatenate([lab for _, lab in recent])
        m = np.concatenate(sel)
        full.k_until = k_hi if k_hi is not None else k_until
        self._until = float("inf") if k_hi is None else k_hi * D
        if k_hi is not None:  # stored as what is now in the estimate and what is not
            later = np.concatenate(idx) >= k_hi
            self._parts[k:] = [sub.take(~later), sub.take(later)]
            self._labels[k:] = [lab[~later], lab[later]]
        if not np.any(m):
            return self._current
        m &= ~self._faulty_rows(sub)
        ps, ls_ = sub.take(m), lab[m]
        if needs_velocity(self.sensors):  # the clock model's velocities, with the part
            ctx = self._parts[k - 1] if k > 0 else None  # before as context for the fit
            if ctx is not None and len(ctx):
                both = with_label_velocity(concat_plots([ctx, ps]), np.concatenate(
                    [self._labels[k - 1], ls_]), self.sensors, X)
                ps = ps.with_velocity(both.velocity[len(ctx):])
            else:
                ps = with_label_velocity(ps, ls_, self.sensors, X)
        al = build_alignment(ps, ls_, self.sensors, self.mode, D, self.scheme, self._origin,
                             screen_probability=self.outlier_probability)
        unfitted = full.acc.slots[np.isnan(self._current.vector[full.acc.slots])]
        zc = compensate(ps, X, sensors=self.sensors)
        ne = normal_equations(ps, zc, al, self.sensors, self.weighting,
                              outlier_probability=self.outlier_probability,
                              exempt_slots=unfitted if unfitted.size else None)
        x = X.reshape(-1)[ne.slots]
        ne.g = ne.H @ x + ne.g  # absolute form: b = sum H_k X_k + g_k
        add_into(full.acc, ne)
        full.rejected += int(ne.meta.get("rejected", 0))
        full.n_in += len(ps)
        full.lin.append(x.copy())  # where these groups are linearised
        tot = NormalEquations.empty(full.acc.slots, with_K=self.weighting == "ls")
        tot.H, tot.g = full.H.copy(), full.b.copy()
        tot.K = None if full.K is None else full.K.copy()
        tot.n_groups, tot.last_time = full.groups, full.t
        add_into(tot, full.acc)
        self._info = tot
        sol, cov, det = solve_normal(tot)
        flat = np.zeros(STRIDE * len(self.sensors))
        flat[tot.slots[det]] = sol[det]
        Xn = flat.reshape(-1, STRIDE)
        Xn[:, 1:3] = wrap_angle(Xn[:, 1:3])
        return relative_bias_from(self.sensors, Xn, tot, cov, det)

