"""The closed loop's settings (:class:`LoopConfig`) and its estimators by name.

Split from :mod:`mudeca.bias.loop`, which re-exports everything here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from mudeca.association.assign import (
    Associator,
    GlobalNearestNeighbour,
)
from mudeca.bias.protocol import BiasEstimator
from mudeca.bias.registry import make_estimator
from mudeca.tracker.ekf import BatchEKF
from mudeca.tracker.sensors import SensorSet
from mudeca.tracker.tracks import Deleter, Initiator


@dataclass(frozen=True)
class LoopConfig:
    """Settings of the closed loop, in computation units (metres, radians, seconds).

    Attributes
    ----------
    gate_probability : float
        Chi-square gate probability on the normalised innovation squared.
    association : Associator
        Assigns each sensor scan's plots to the tracks
        (:class:`~mudeca.association.assign.GlobalNearestNeighbour`, the
        default, or :class:`~mudeca.association.assign.NearestNeighbour`, or
        any :class:`~mudeca.association.assign.Associator`).
    update_interval : float
        Seconds of data between bias re-estimations.
    bias_prior_sigma : tuple of float
        1-sigma of the relative bias before any estimate: range (m), azimuth
        (rad), elevation (rad) (default 1000 m, 1.5 deg, 1.5 deg).  It widens
        the gate of non-reference radars until their bias is estimated; choose
        it to cover the biases you expect.
    closed : bool
        False runs the loop open: no compensation and no bias term (a
        bias-blind tracker), for comparison.
    accel_std : float
        White-noise acceleration of the tracks' CV model, m/s^2.
    converged_ratio : float
        A radar may start tracks once the 1-sigma of each of its bias
        components is below this fraction of its noise sigma.
    min_shared_tracks, min_shared_plots : int
        A radar's estimated bias is applied to its compensation only once at
        least ``min_shared_tracks`` confirmed tracks hold its plots and another
        radar's, or ``min_shared_plots`` of its plots are on such tracks (one
        aircraft; :mod:`mudeca.bias.shared_tracks`); before, it keeps the
        prior's gates.
    scan_window : float
        Consecutive plots of one sensor less than this apart (s) form one scan,
        assigned together (GNN) with the tracks predicted to their mean time;
        the prediction error, at most speed x window / 2, stays well inside
        the gates at the default 0.05 s.
    init_exclusion_probability : float
        An unassigned plot starts a track only if it lies outside every track's
        gate at this (larger) probability, so that a plot that just missed a
        gate does not start a duplicate track.
    initiator, deleter : Initiator, Deleter
        Track initiation/confirmation and deletion rules
        (:mod:`mudeca.tracker.tracks`).
    sweep_margin : float
        Rotating radars (detected from their plots, :mod:`mudeca.tracker.beams`):
        a track's opportunity comes when the beam has swept this far (rad) past
        its predicted azimuth; missed when the radar gave it no plot within
        half a revolution of that crossing.  Other radars: every scan is an
        opportunity for the tracks it has seen before.
    sector : float
        Rotating radars: one radar's plots within this angle (rad) of beam travel
        (default a quarter revolution) are gated and assigned together, each pair
        with the track predicted to the plot's own time (:mod:`mudeca.tracker.sectors`).
        The other radars' plots of that time span come after, so a track seen by
        two radars within one sector may be updated out of time order: its state
        is retrodicted (exact for the CV model) and its covariance takes that
        interval's process noise once more than needed (conservative; at most the
        sector's duration: 1.2 s at 4.8 s, 3 s at 12 s per revolution).
    accel_psd_rotating : float
        Square root of the acceleration spectral density (m/s^1.5, continuous
        white noise) with which tracks are predicted to a rotating radar's
        plots.  Over a revisit ``T`` it spreads a track by ``sqrt(q T^3 / 3)``
        per axis: 600 m at 12 s, against the 860 m by which a 3 deg/s turn at
        230 m/s leaves a straight prediction (on the rotating test scenario
        15 lets the turn break its track once, 25 keeps it, 40 confirms a false
        track).
    rotating_extra_hits : int
        A track started by a rotating radar's plot needs this many hits more
        than ``initiator.confirm_m`` (at most ``confirm_n``) to be confirmed,
        and a horizontal speed of at most ``initiator.max_speed``
        (:meth:`~mudeca.tracker.tracks.TrackTable.initiate`): such radars
        report clutter plots every revolution, which chain into tentative
        tracks through the wide gates of one-point initiation.
    track_filter : callable
        Makes the (empty) track filter each time the loop starts (``reset``):
        :class:`~mudeca.tracker.ekf.BatchEKF` or a factory of an object with
        its interface (see :class:`~mudeca.tracker.tracks.TrackTable`).
    update_origin : float, optional
        Where the grid of estimator updates (every ``update_interval`` s) begins;
        None (default): at the loop's first scan.  A loop over a later part of a
        recording given the first scan time of a loop over the whole
        (:attr:`~mudeca.bias.loop.LoopResult.update_origin`) updates when that
        one does (:mod:`mudeca.scenarios.evaluation.chunked`).

    The estimator is given to :class:`MuDecaLoop` beside the config; together
    these are every component of the loop (Stone Soup's composition: filter,
    associator, initiator, deleter, and here the bias estimator).
    """

    gate_probability: float = 0.99
    association: Associator = field(default_factory=GlobalNearestNeighbour)
    update_interval: float = 1.0
    bias_prior_sigma: tuple[float, float, float] = (1000.0, float(np.radians(1.5)),
                                                    float(np.radians(1.5)))
    closed: bool = True
    accel_std: float = 20.0
    converged_ratio: float = 1.0
    min_shared_tracks: int = 3
    min_shared_plots: int = 30
    scan_window: float = 0.05
    init_exclusion_probability: float = 0.9999
    initiator: Initiator = field(default_factory=Initiator)
    deleter: Deleter = field(default_factory=Deleter)
    track_filter: Callable[[], BatchEKF] = BatchEKF
    sweep_margin: float = float(np.radians(10.0))
    sector: float = float(np.radians(90.0))
    accel_psd_rotating: float = 25.0
    rotating_extra_hits: int = 1
    update_origin: float | None = None


def update_grid(config: LoopConfig, t: float) -> float:
    """The last point of the loop's update grid at or before its first scan's time ``t``.

    ``t`` itself without ``config.update_origin`` (the grid begins at the first
    scan); otherwise ``origin + k update_interval``, ``k = floor((t - origin) /
    update_interval)``.  The loop re-estimates at its first scan at or after each
    later point of the grid.
    """
    if config.update_origin is None:
        return t
    o, d = float(config.update_origin), float(config.update_interval)
    return o + d * np.floor((t - o) / d)


def loop_estimator(name: str, sensors: SensorSet, config: LoopConfig | None = None,
                   **options) -> BiasEstimator:
    """The estimator the closed loop uses by name, with the loop's settings.

    :func:`~mudeca.bias.registry.make_estimator` with the defaults that make an
    estimator robust inside the loop: batch ``ls``/``gls``/``sliding`` reject
    chi-square outliers at 0.999 (occasional mis-associations), and the
    ``ekf``'s track filters are told the loop's gate probability (they only see
    gated plots, so their NIS reference is the truncated chi-square).  The
    command line, :func:`run_loop` and :class:`MuDecaLoop` given a name all use it.

    Parameters
    ----------
    name : str
        One of :data:`~mudeca.bias.registry.ESTIMATORS`.
    sensors : SensorSet
    config : LoopConfig, optional
        The loop's settings (default :class:`LoopConfig`).
    **options
        Passed on; they override the defaults above.
    """
    if name in ("ls", "gls", "sliding"):
        options.setdefault("outlier_probability", 0.999)
    if name == "ekf":
        options.pop("scheme", None)  # the EKF runs on the plots themselves, no alignment
        options.setdefault("gate_probability",
                           (LoopConfig() if config is None else config).gate_probability)
    return make_estimator(name, sensors, **options)


def open_loop(config: LoopConfig | None = None) -> LoopConfig:
    """The same settings with the loop open (no compensation, bias-blind gating)."""
    return replace(LoopConfig() if config is None else config, closed=False)
