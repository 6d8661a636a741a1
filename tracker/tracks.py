"""Track management: the track table, composing initiation, confirmation and deletion.

Three small components, composed by :class:`TrackTable` (Stone Soup's
``associate -> update -> delete -> initiate`` decomposition, written for
arrays); the first two live in :mod:`mudeca.tracker.track_rules`:

- :class:`Initiator` turns unassociated plots into *tentative* tracks
  (one-point initiation with a wide velocity prior: the second plot then fixes
  the velocity, as two-point differencing would) and holds the M-of-N
  confirmation rule;
- :class:`Deleter` says which tracks to drop after consecutive misses or a
  long coast;
- :class:`TrackTable` holds the :class:`~mudeca.tracker.ekf.BatchEKF` and per-track
  metadata arrays (stable ``track_id`` never reused, ``status``, ``hits``,
  ``misses``, ``last_update``, ``init_sensor``).

The scan protocol: one scan of sensor ``s`` (the closed loop's
:meth:`mudeca.bias.loop.MuDecaLoop` calls exactly these; no per-plot Python loops)::

    table.predict(t_scan)                                    # all tracks to the scan time
    pred = table.measurement_prediction(sensor, R + P_X)     # zhat, H, S, S^-1 of every track
    ...gate and assign with (pred.zhat, pred.S, pred.S_inv): track rows <-> plots...
    table.update(rows_a, z[plots_a], pred, missed=rows_m, sensor_index=s)
                                                             # batched EKF update, hits and
                                                             # misses booked, M-of-N confirmed
    ids = table.initiate(plots.take(unassigned), sensors)    # tentative tracks
    deleted_ids = table.prune(t_scan)

plus the read-only views the loop uses between them: ``len(table)``,
``track_id`` (the id of each row), ``seen_by`` (which sensors have updated
each track) and :meth:`TrackTable.ever_confirmed` (confirmed tracks' labels).
The filter (:class:`~mudeca.tracker.ekf.BatchEKF`, predictor and updater in
one) is the table's own; its parameter ``accel_std``, the
:class:`Initiator` and the :class:`Deleter` are injected.

Rows (positions in the arrays) stay valid until the next :meth:`TrackTable.prune`,
which compacts the table; :meth:`TrackTable.initiate` only appends.  Track ids
grow with the row index, so :meth:`TrackTable.rows_of` is a binary search.
The tracker never sees truth.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mudeca.tracker import book_kernel, compiled, rows_kernel
from mudeca.tracker.ekf import BatchEKF, MeasurementPrediction
from mudeca.tracker.init_kernel import all_radars_3d
from mudeca.tracker.measurement import (
    wrap_angle_inplace,
)
from mudeca.tracker.plots import PlotArrays, PlotGeometry
from mudeca.tracker.sensors import Sensor, SensorSet
from mudeca.tracker.track_rules import Deleter, Initiator, TrackStatus

Array = NDArray[np.float64]
Index = NDArray[np.intp]


_NO_ROWS = np.zeros(0, dtype=np.intp)

#: ``TrackStatus.CONFIRMED`` as a number (numpy compares an enum member slowly).
_CONFIRMED = int(TrackStatus.CONFIRMED)


def _per_track(value: ArrayLike | bool | int, k: int, dtype: type) -> NDArray:
    """``value`` (a scalar or one per new track) as ``k`` values of ``dtype``."""
    if isinstance(value, bool | int | np.bool_ | np.integer) or np.ndim(value) == 0:
        return np.full(k, value, dtype=dtype)
    return np.broadcast_to(np.asarray(value, dtype=dtype), (k,))

#: Most sensors a table books (``seen_by`` is a 63-bit mask).
MAX_SENSORS = 63


class TrackTable:
    """All live tracks: a track filter (a :class:`~mudeca.tracker.ekf.BatchEKF`) plus metadata.

    Parameters
    ----------
    accel_std : float
        White-noise acceleration std of the CV model, m/s^2.
    initiator : Initiator, optional
    deleter : Deleter, optional
    track_filter : BatchEKF, optional
        The (empty) filter that holds the tracks' states: a
        :class:`~mudeca.tracker.ekf.BatchEKF` or any object with its interface
        (``x``, ``P``, ``t``, ``len``, ``add``, ``remove``, ``predict``,
        ``measurement_prediction``, ``update``).  Default: a new ``BatchEKF``.
    revisit : array_like of float, shape (S,), optional
        Each sensor's revisit (revolution) period, s (NaN: unknown); sets the
        number of sensors ``S`` of the per-sensor bookkeeping (default
        :data:`MAX_SENSORS`, periods unknown) and the coast limits
        (:meth:`Deleter.coast_limit`).

    Attributes
    ----------
    x, P, t : ndarray
        The filter's states ``(T, 6)``, covariances ``(T, 6, 6)`` and state
        times ``(T,)`` (read-only views).
    track_id : ndarray of int64, shape (T,)
        Stable identity, increasing with the row, never reused.
    status : ndarray of int8, shape (T,)
        :class:`TrackStatus` values.
    hits : ndarray of int64, shape (T,)
        Plots used by the track (the initiating plot included).
    misses : ndarray of int64, shape (T,)
        Consecutive missed opportunities.
    opportunities : ndarray of int64, shape (T,)
        Hits plus misses so far.
    history : ndarray of int64, shape (T,)
        Hit (1) / miss (0) bits of the last opportunities, newest in bit 0.
    last_update : ndarray, shape (T,)
        Time of the last plot used, seconds.
    init_sensor : ndarray of int64, shape (T,)
        Sensor index of the initiating plot.
    seen_by : ndarray of int64, shape (T,)
        Bit mask of the sensors whose plots the track has used (bit ``s``
        for sensor index ``s``; recorded by updates that give their index).
    last_seen : ndarray, shape (T, S)
        Time of the last plot of each sensor the track used (``-inf``: none).
    last_checked : ndarray, shape (T, S)
        Time of the last opportunity each sensor gave the track (:meth:`checked`;
        the loop books the beam crossings of rotating radars here), initially
        the track's start.
    speed_gated, confirm_m : ndarray of bool, of int64, shape (T,)
        Per track, :meth:`initiate`'s ``speed_gate`` and ``confirm_m``.
    time : float
        Latest time the table was predicted to (``-inf`` before any).
    """

    def __init__(
        self,
        accel_std: float = 5.0,
        initiator: Initiator | None = None,
        deleter: Deleter | None = None,
        track_filter: BatchEKF | None = None,
        revisit: ArrayLike | None = None,
    ) -> None:
        self.accel_std = float(accel_std)
        self.initiator = Initiator() if initiator is None else initiator
        self.deleter = Deleter() if deleter is None else deleter
        self._ekf = BatchEKF() if track_filter is None else track_filter
        if len(self._ekf):
            raise ValueError("track_filter must be empty (the table adds the tracks)")
        self.track_id = np.zeros(0, dtype=np.int64)
        self.status = np.zeros(0, dtype=np.int8)
        self.hits = np.zeros(0, dtype=np.int64)
        self.misses = np.zeros(0, dtype=np.int64)
        self.opportunities = np.zeros(0, dtype=np.int64)
        self.history = np.zeros(0, dtype=np.int64)
        self.last_update = np.zeros(0)
        self.init_sensor = np.zeros(0, dtype=np.int64)
        self.seen_by = np.zeros(0, dtype=np.int64)
        self.revisit = (np.full(MAX_SENSORS, np.nan) if revisit is None
                        else np.asarray(revisit, dtype=float).reshape(-1))
        S = self.revisit.size
        self.last_seen = np.zeros((0, S))
        self.last_checked = np.zeros((0, S))
        self.speed_gated = np.zeros(0, dtype=bool)
        self.confirm_m = np.zeros(0, dtype=np.int64)
        self.time = -np.inf
        self._next_id = 0
        self._ever = np.zeros(64, dtype=bool)  # by track id: confirmed at some time

    #: The per-track arrays besides the filter's, in the rows kernel's order
    #: (:data:`~mudeca.tracker.rows_kernel.ROW_ARRAYS` after ``x``, ``P``, ``t``).
    _META = rows_kernel.ROW_ARRAYS[3:]

    # ---- views -------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._ekf)

    @property
    def ids(self) -> NDArray[np.int64]:
        """Track ids, one per row."""
        return self.track_id

    @property
    def x(self) -> Array:
        """States ``(T, 6)``."""
        return self._ekf.x

    @property
    def P(self) -> Array:
        """Covariances ``(T, 6, 6)``."""
        return self._ekf.P

    @property
    def t(self) -> Array:
        """State times ``(T,)``."""
        return self._ekf.t

    @property
    def confirmed(self) -> NDArray[np.bool_]:
        """Mask of confirmed tracks."""
        return self.status == _CONFIRMED

    @property
    def rows(self) -> Index:
        """All rows, ``arange(T)``."""
        return np.arange(len(self), dtype=np.intp)

    def rows_of(self, ids: ArrayLike) -> Index:
        """Rows of track ids (``KeyError`` for an id that is not live)."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        if len(self) == 0:
            if ids.size:
                raise KeyError(f"not live track ids: {ids.tolist()}")
            return np.zeros(0, dtype=np.intp)
        r = np.minimum(np.searchsorted(self.track_id, ids), len(self) - 1)
        ok = self.track_id[r] == ids
        if not np.all(ok):
            raise KeyError(f"not live track ids: {ids[~ok].tolist()}")
        return r.astype(np.intp)

    # ---- per-scan steps ----------------------------------------------------

    def predict(self, t: ArrayLike, rows: ArrayLike | None = None,
                accel_std: float | None = None, continuous: bool = False) -> None:
        """Predict tracks (default all) to time ``t`` (scalar or one per row), with the
        table's ``accel_std`` or the one given (the loop's level for rotating radars),
        discrete or ``continuous`` white noise (:meth:`BatchEKF.predict
        <mudeca.tracker.ekf.BatchEKF.predict>`).

        A track whose state is later than ``t`` (e.g. started from a plot late
        in the previous scan) is retrodicted with the same ``F`` and ``Q``
        (approximate: ``Q`` is added, not removed).
        """
        self._ekf.predict(t, rows, accel_std=self.accel_std if accel_std is None else accel_std,
                          continuous=continuous)
        if np.size(t):
            self.time = max(self.time, float(np.max(t)))

    def measurement_prediction(
        self, sensor: Sensor, noise_cov: ArrayLike | None = None,
        rows: ArrayLike | None = None,
    ) -> MeasurementPrediction:
        """Predicted plots of every track by ``sensor``: what a scan is gated, assigned
        and updated with (:meth:`BatchEKF.measurement_prediction
        <mudeca.tracker.ekf.BatchEKF.measurement_prediction>`).

        Parameters
        ----------
        sensor : Sensor
        noise_cov : array_like, shape (m, m), optional
            The plots' noise covariance (default the sensor's ``R``; the loop
            adds the bias uncertainty).
        rows : array_like of int, optional
            Only these rows, in this order (for :meth:`update` with ``aligned=True``).

        Returns
        -------
        MeasurementPrediction
            ``zhat (T, m)``, ``Hp (T, m, 3)``, ``S`` and ``S_inv (T, m, m)``,
            ``m = sensor.n_components``, row ``j`` for table row ``j``.
        """
        if rows is None:
            return self._ekf.measurement_prediction(sensor, noise_cov)
        return self._ekf.measurement_prediction(sensor, noise_cov, rows=rows)

    def update(
        self,
        rows: ArrayLike,
        z: ArrayLike,
        prediction: MeasurementPrediction,
        *,
        missed: ArrayLike | None = None,
        sensor_index: int | None = None,
        aligned: bool = False,
    ) -> None:
        """One scan's update: tracks ``rows`` take their assigned plots ``z``.

        The batched EKF update against ``prediction`` (made after the tracks
        were last predicted), with innovations ``nu = z - zhat`` (azimuth
        wrapped; elevation differences need none), then :meth:`record_scan`
        books the hits, the misses ``missed`` and confirms tracks that pass
        M of N.

        Parameters
        ----------
        rows : array_like of int, shape (k,)
            Assigned track rows, each at most once.
        z : array_like, shape (k, m) or (k, 3)
            Their plots ``(r, a[, e])`` in metres and radians (a 2-D radar's NaN
            elevation column is ignored).
        prediction : MeasurementPrediction
            :meth:`measurement_prediction` of this sensor.
        missed : array_like of int, optional
            Rows that could have been seen by this scan and were not.
        sensor_index : int, optional
            The sensor's index, recorded in ``seen_by`` for the hits.
        aligned : bool
            ``prediction`` holds just ``rows``, in their order
            (:meth:`measurement_prediction` with ``rows=rows``).
        """
        r = np.asarray(rows, dtype=np.intp).reshape(-1)
        m = prediction.zhat.shape[1]
        z = np.asarray(z, dtype=float).reshape(r.size, -1 if r.size else m)
        nu = z[:, :m] - (prediction.zhat if aligned else prediction.zhat[r])
        wrap_angle_inplace(nu[:, 1])  # azimuth
        if aligned:
            self._ekf.update(r, nu, prediction, aligned=True)
        else:
            self._ekf.update(r, nu, prediction)
        self.record_scan(r, _NO_ROWS if missed is None else missed, sensor_index)

    def record_scan(
        self, hit_rows: ArrayLike, miss_rows: ArrayLike, sensor_index: int | None = None
    ) -> None:
        """Book hits and misses (the one bookkeeping of :meth:`update` and :meth:`miss`).

        A hit: ``hits += 1``, ``misses = 0``, ``last_update`` = the track's
        state time, the sensor's bit in ``seen_by`` when ``sensor_index`` is
        given; a miss: ``misses += 1``.  Both shift the M-of-N history and count
        an opportunity, and tracks that pass M of N are confirmed.  ``hit_rows``
        and ``miss_rows`` are disjoint; no filter update (:meth:`update` books
        a whole scan through this, as whole-table array operations; with
        :data:`mudeca.tracker.compiled.USE`, in one compiled pass:
        :func:`mudeca.tracker.book_kernel.record_scan`).
        """
        if compiled.USE:
            book_kernel.record_scan(self, hit_rows, miss_rows, sensor_index)
            return
        T = len(self)
        hit = np.zeros(T, dtype=bool)
        hit[hit_rows] = True
        missed = np.zeros(T, dtype=bool)
        missed[miss_rows] = True
        touched = hit | missed
        mask = (1 << self.initiator.confirm_n) - 1
        self.hits += hit
        self.misses = np.where(hit, 0, self.misses + missed)
        self.history = np.where(touched, ((self.history << 1) | hit) & mask, self.history)
        self.opportunities += touched
        self.last_update = np.where(hit, self._ekf.t, self.last_update)
        if sensor_index is not None:
            self.seen_by |= hit.astype(np.int64) << int(sensor_index)
            self.last_seen[hit, int(sensor_index)] = self._ekf.t[hit]
        if self.status.all():
            return  # every track already confirmed: nothing to confirm
        self._confirm(np.flatnonzero(touched))

    def checked(self, rows: ArrayLike, sensor_index: int, t: ArrayLike) -> None:
        """Record that sensor ``sensor_index`` gave tracks ``rows`` an opportunity at ``t``."""
        self.last_checked[np.asarray(rows, dtype=np.intp), int(sensor_index)] = t

    def coast_limits(self) -> Array:
        """Each track's coast limit (s): :meth:`Deleter.coast_limit` of its longest
        revisit period among the sensors that have seen it."""
        seen = ((self.seen_by[:, None] >> np.arange(self.revisit.size)) & 1 == 1) \
            & ~np.isnan(self.revisit)
        longest = np.where(seen, self.revisit, -np.inf).max(axis=1, initial=-np.inf)
        longest[np.isneginf(longest)] = np.nan  # no sensor with a period has seen it
        return self.deleter.coast_limit(longest)

    def miss(self, rows: ArrayLike) -> None:
        """Record a missed opportunity for tracks ``rows`` (could have been seen, were not)."""
        self.record_scan(_NO_ROWS, np.asarray(rows, dtype=np.intp).reshape(-1))

    def _confirm(self, r: Index) -> None:
        v = self._ekf.x[r, 3:5]
        passed = (np.bitwise_count(self.history[r]) >= self.confirm_m[r]) & (
            ~self.speed_gated[r] | (np.einsum("ij,ij->i", v, v) <= self.initiator.max_speed**2))
        rp = r[passed]
        self.status[rp] = TrackStatus.CONFIRMED
        self._ever[self.track_id[rp]] = True

    def ever_confirmed(self, ids: ArrayLike) -> NDArray[np.bool_]:
        """Whether each track id (live or deleted) has been confirmed; ``-1`` gives False."""
        ids = np.asarray(ids, dtype=np.int64)
        ok = (ids >= 0) & (ids < self._next_id)
        out = np.zeros(ids.shape, dtype=bool)
        out[ok] = self._ever[ids[ok]]
        return out

    def initiate(
        self,
        plots: PlotArrays,
        sensors: SensorSet,
        geometry: PlotGeometry | None = None,
        speed_gate: ArrayLike | bool = False, confirm_m: ArrayLike | int | None = None,
    ) -> NDArray[np.int64]:
        """Start one tentative track per plot (see :class:`Initiator`); return the new ids.

        ``speed_gate`` (bool, per plot or for all): the track passes M of N only at a
        horizontal speed of at most ``max_speed`` (clutter chained through one-point
        gates moves faster); ``confirm_m`` (int, per plot or for all; default
        ``Initiator.confirm_m``, clamped to ``[1, confirm_n]``): the M it needs.
        """
        if geometry is None and self._compiled_initiation(plots, sensors, speed_gate,
                                                          confirm_m):
            return self._initiate_3d(plots, sensors, speed_gate, confirm_m)
        x0, P0, t0 = self.initiator.initial_state(plots, sensors, geometry)
        k = len(x0)
        r = self._ekf.add(x0, P0, t0)
        new_ids = self._new_ids(k)
        self.track_id = np.concatenate((self.track_id, new_ids))
        self.status = np.concatenate((self.status, np.zeros(k, np.int8)))
        one = np.full(k, 1, np.int64)
        self.hits = np.concatenate((self.hits, one))
        self.misses = np.concatenate((self.misses, np.zeros(k, np.int64)))
        self.opportunities = np.concatenate((self.opportunities, one))
        self.history = np.concatenate((self.history, one))
        self.last_update = np.concatenate((self.last_update, t0))
        init = np.asarray(plots.sensor, dtype=np.int64)
        self.init_sensor = np.concatenate((self.init_sensor, init))
        self.seen_by = np.concatenate((self.seen_by, np.left_shift(1, init)))
        seen = np.full((k, self.revisit.size), -np.inf)
        seen[np.arange(k), init] = t0
        self.last_seen = np.concatenate((self.last_seen, seen))
        self.last_checked = np.concatenate(
            (self.last_checked, np.repeat(np.asarray(t0, float)[:, None], self.revisit.size, 1)))
        self.speed_gated = np.concatenate((self.speed_gated, _per_track(speed_gate, k, bool)))
        m = self.initiator.confirm_m if confirm_m is None else confirm_m
        n_max = self.initiator.confirm_n
        if isinstance(m, int | np.integer) or np.ndim(m) == 0:  # (one M: clamped as a number)
            m = np.full(k, self._clamped_m(m), dtype=np.int64)
        else:
            m = np.clip(_per_track(m, k, np.int64), 1, n_max)
        self.confirm_m = np.concatenate((self.confirm_m, m))
        if (m == 1).any():
            self._confirm(r)  # M = 1 confirms at once (a new track has one hit: no other M)
        if k:
            self.time = max(self.time, float(np.asarray(t0).max()))
        return new_ids

    def _compiled_rows(self) -> bool:
        """Whether :mod:`~mudeca.tracker.rows_kernel` appends and compacts the rows."""
        return compiled.USE and type(self._ekf) is BatchEKF

    def _compiled_initiation(self, plots: PlotArrays, sensors: SensorSet, speed_gate,
                             confirm_m) -> bool:
        """Whether :meth:`_initiate_3d` starts these tracks (no geometry given): the
        rows kernel, the stock initial state, one speed gate and one M for all, and
        3-D radars only."""
        return (self._compiled_rows() and len(plots) > 0
                and type(self.initiator).initial_state is Initiator.initial_state
                and isinstance(speed_gate, bool) and isinstance(confirm_m, int)
                and all_radars_3d(sensors))

    def _compiled_deletions(self) -> bool:
        """Whether :func:`~mudeca.tracker.book_kernel.deletions` decides the deletions
        (the stock deleter's rules)."""
        d = self.deleter
        return (compiled.USE and type(d).to_delete is Deleter.to_delete
                and type(d).coast_limit is Deleter.coast_limit)

    def _new_ids(self, k: int) -> NDArray[np.int64]:
        """The next ``k`` track ids (taken; the confirmed-ever flags grown to cover them)."""
        new_ids = np.arange(self._next_id, self._next_id + k, dtype=np.int64)
        self._next_id += k
        if self._next_id > self._ever.size:  # grow geometrically
            self._ever = np.concatenate(
                (self._ever, np.zeros(max(self._next_id, 2 * self._ever.size), dtype=bool)))
        return new_ids

    def _clamped_m(self, m) -> int:
        """One M of M-of-N clamped to ``[1, confirm_n]``."""
        return min(max(int(m), 1), self.initiator.confirm_n)

    def _rows_arrays(self) -> tuple[NDArray, ...]:
        e = self._ekf
        return (e.x, e.P, e.t) + tuple(getattr(self, name) for name in self._META)

    def _set_rows(self, arrays: tuple[NDArray, ...]) -> None:
        e = self._ekf
        e.x, e.P, e.t = arrays[:3]
        for name, a in zip(self._META, arrays[3:], strict=True):
            setattr(self, name, a)

    def _initiate_3d(self, plots: PlotArrays, sensors: SensorSet, speed_gate: bool,
                     confirm_m: int | None, keep: NDArray[np.intp] | None = None,
                     ) -> NDArray[np.int64]:
        """:meth:`initiate` of plots of 3-D radars, in one compiled pass (after
        compacting the table to the rows ``keep``, if given)."""
        k = len(plots)
        m = self._clamped_m(self.initiator.confirm_m if confirm_m is None else confirm_m)
        start = len(self) if keep is None else keep.size
        self._set_rows(rows_kernel.append_3d(
            self._rows_arrays(), plots.z, plots.sensor, plots.time, sensors,
            self.initiator.max_speed**2 / 3.0, self._next_id, speed_gate, m, keep))
        new_ids = self._new_ids(k)
        if m == 1:
            self._confirm(np.arange(start, start + k, dtype=np.intp))
        self.time = max(self.time, float(plots.time.max()))
        return new_ids

    def initiate_and_prune(self, plots: PlotArrays, sensors: SensorSet, now: float,
                           speed_gate: bool = False, confirm_m: int | None = None,
                           ) -> NDArray[np.int64]:
        """:meth:`initiate` (no geometry) then :meth:`prune` at ``now``; the new ids.

        In one compiled pass when both would run compiled and no new track can be
        deleted at ``now`` (it has no miss, one opportunity and is at most
        ``max_coast`` old): the old rows the deleter rejects are dropped while
        the new ones are appended.
        """
        d = self.deleter
        if len(self) and self._compiled_deletions() \
                and self._compiled_initiation(plots, sensors, speed_gate, confirm_m) \
                and d.tentative_max_misses > 0 and d.max_misses > 0 \
                and self.initiator.confirm_n > 1 and now - plots.time.min() <= d.max_coast:
            kill = book_kernel.deletions(self, float(now))  # (the old rows only)
            keep = None if kill is None else np.flatnonzero(~kill)
            return self._initiate_3d(plots, sensors, speed_gate, confirm_m, keep)
        new_ids = self.initiate(plots, sensors, speed_gate=speed_gate, confirm_m=confirm_m)
        self.prune(now)
        return new_ids

    def prune(self, now: float | None = None) -> NDArray[np.int64]:
        """Delete tracks the :class:`Deleter` (or a failed M-of-N test) rejects.

        Parameters
        ----------
        now : float, optional
            Current time for the coast test; default :attr:`time`.

        Returns
        -------
        ndarray of int64
            The deleted track ids.  Remaining rows are compacted (order kept).
        """
        now = self.time if now is None else float(now)
        if len(self) and self._compiled_deletions():
            kill = book_kernel.deletions(self, now)
            if kill is None:
                return np.zeros(0, dtype=np.int64)
            return self._delete(kill)
        if len(self) == 0 or self.deleter.none_to_delete(self.status, self.misses,
                                                          self.last_update, now):
            # (every track is confirmed then: the tentative M-of-N rule below selects
            # nothing either)
            return np.zeros(0, dtype=np.int64)
        if type(self.deleter).to_delete is Deleter.to_delete and not (
                now - self.last_update > self.deleter.max_coast).any():
            # no track coasts beyond the shortest coast limit (every limit is at least
            # max_coast): the per-track limits cannot select any
            kill = self.deleter.to_delete(self.status, self.misses, self.last_update, now)
        else:
            kill = self.deleter.to_delete(self.status, self.misses, self.last_update, now,
                                          self.coast_limits())
        kill |= (self.status == TrackStatus.TENTATIVE) & (
            self.opportunities >= self.initiator.confirm_n
        )
        return self._delete(kill)

    def _delete(self, kill: NDArray[np.bool_]) -> NDArray[np.int64]:
        """Delete the rows of mask ``kill`` (compacting, order kept); their ids."""
        deleted = self.track_id[kill]
        if deleted.size:
            keep = np.flatnonzero(~kill)  # (rows taken by index: cheaper than by mask)
            if type(self._ekf) is BatchEKF:
                self._ekf.keep(keep)  # (remove without the row map)
            else:
                self._ekf.remove(np.flatnonzero(kill))
            for name in self._META:
                setattr(self, name, getattr(self, name).take(keep, axis=0))
        return deleted


__all__ = ["MAX_SENSORS", "Deleter", "Initiator", "TrackStatus", "TrackTable"]
