"""The closed loop's tracks and the ADS-B reports as one labelled set, for absolute registration.

With an ADS-B source as the reference (CONTRACT.md section 6) the closed loop
runs on the radar plots with the first radar as its reference, so its biases
are relative and its tracks have no address when the radars give none.
:func:`adsb_track_labels` then closes the loop over ADS-B:

1. compensate the radar plots with the current estimate and place them in the
   common frame (:func:`mudeca.tracker.plots.plot_geometry`);
2. associate each piece of a track (``segment`` seconds, so that a track that
   swapped aircraft where two crossed is right on both sides) with an ADS-B
   aircraft (:func:`mudeca.association.adsb_tracks.track_addresses`; by the
   plots' own addresses where a Mode S radar gives them);
3. label the plots of every associated track and that aircraft's ADS-B
   reports alike (:func:`joint_labels`) and solve with ADS-B as the reference
   (:func:`mudeca.bias.solve.solve_relative_bias`: the biases are absolute,
   an aircraft whose ADS-B disagrees with the radars is excluded,
   :mod:`mudeca.bias.adsb_check`);
4. repeat from 1 with that absolute estimate (``passes`` times in all): the
   picture is then registered to ADS-B, not to a biased radar.

:func:`adsb_closed_loop` runs the whole of it: the loop, the association, and
the loop again compensating with the absolute registration (which removes a
selection bias of the first loop's gates, see there).  The labels returned
are those of the last association, for any labelled estimator (``mudeca
estimate`` then proceeds as with ``--associate-by``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mudeca.association.adsb_tracks import (
    SEGMENT,
    TrackAddresses,
    segment_labels,
    track_addresses,
)
from mudeca.bias.adsb_check import AdsbWarning
from mudeca.bias.compensation import compensate
from mudeca.bias.loop import LoopResult
from mudeca.bias.loop_config import LoopConfig
from mudeca.bias.protocol import BiasEstimator
from mudeca.bias.relative import RelativeBias
from mudeca.bias.solve import solve_relative_bias
from mudeca.bias.velocity import with_label_velocity
from mudeca.tracker.adsb import AdsbPoints, adsb_points
from mudeca.tracker.plots import PlotArrays, plot_geometry
from mudeca.tracker.radar_subset import RadarSubset, radar_subset
from mudeca.tracker.sensors import STRIDE, SensorSet

IntArray = NDArray[np.int64]

__all__ = ["ADSB_ESTIMATORS", "TRACK_LABEL_BASE", "AdsbClosedLoop", "AdsbTrackLabels",
           "adsb_closed_loop", "adsb_track_labels", "joint_labels"]

#: The estimators that register against an ADS-B reference (labelled batch solves; sliding:
#: GLS over a window).
ADSB_ESTIMATORS: tuple[str, ...] = ("ls", "gls", "sliding")

#: Joint label of track ``L`` that has no aircraft: ``TRACK_LABEL_BASE + L`` (above any
#: 24-bit address, which is the joint label of an aircraft's plots and reports).
TRACK_LABEL_BASE = 1 << 24


@dataclass(frozen=True, eq=False)
class AdsbTrackLabels:
    """What :func:`adsb_track_labels` found.

    Attributes
    ----------
    labels : ndarray of int, shape (N,)
        Joint labels of all the plots (radar and ADS-B): an aircraft's address
        on its reports and on the plots of its tracks, ``TRACK_LABEL_BASE + L``
        on the plots of track ``L`` without an aircraft, -1 elsewhere.
    tracks : TrackAddresses
        The last association of tracks with aircraft.
    estimate : RelativeBias
        The last pass's solve (absolute biases).
    n_aircraft : int
        ADS-B aircraft associated with at least one track.
    """

    labels: IntArray
    tracks: TrackAddresses
    estimate: RelativeBias
    n_aircraft: int


def joint_labels(plots: PlotArrays, sensors: SensorSet, track_labels: IntArray,
                 tracks: TrackAddresses, points: AdsbPoints,
                 units: IntArray | None = None) -> IntArray:
    """One label per plot for radar plots and ADS-B reports of the same aircraft.

    Parameters
    ----------
    plots : PlotArrays
        Radar plots and ADS-B reports.
    sensors : SensorSet
    track_labels : ndarray of int, shape (N,)
        The closed loop's track of each radar plot (-1: none; ignored on
        ADS-B rows).
    tracks : TrackAddresses
        Which aircraft each unit is.
    points : AdsbPoints
        :func:`mudeca.tracker.adsb.adsb_points` of ``plots``.
    units : ndarray of int, shape (N,), optional
        The unit of each radar plot that ``tracks`` labels (pieces of tracks,
        :func:`mudeca.association.adsb_tracks.segment_labels`); default the
        tracks themselves.

    Returns
    -------
    ndarray of int, shape (N,)
        See :attr:`AdsbTrackLabels.labels`; the reports of aircraft with no
        track, and those of unknown accuracy (NACp 0), are -1.
    """
    radar = ~sensors.is_adsb[plots.sensor]
    lab = np.where(radar, np.asarray(track_labels, dtype=np.int64), -1)
    addr = tracks.of(lab if units is None else np.where(radar, units, -1))
    out = np.where(lab >= 0, np.where(addr >= 0, addr, TRACK_LABEL_BASE + lab), -1)
    linked = np.unique(tracks.address)
    rep = points.index[points.usable & np.isin(points.address, linked)]
    out[rep] = points.address[points.usable & np.isin(points.address, linked)]
    return out.astype(np.int64)


def adsb_track_labels(
    plots: PlotArrays,
    sensors: SensorSet,
    track_labels: IntArray,
    matrix: NDArray[np.float64] | None = None,
    *,
    weighting: str = "gls",
    passes: int = 2,
    outlier_probability: float = 0.999,
    segment: float = SEGMENT,
    scheme: str = "segment",
    mode: str = "joint",
    max_gap: float | None = None,
    **association: float,
) -> AdsbTrackLabels:
    """Associate the closed loop's tracks with ADS-B aircraft and register absolutely.

    Parameters
    ----------
    plots : PlotArrays
        Radar plots and ADS-B reports (computation units).
    sensors : SensorSet
        With an ADS-B source as the reference.
    track_labels : ndarray of int, shape (N,)
        The closed loop's track of each radar plot (-1: none).
    matrix : ndarray, shape (S, STRIDE), optional
        The loop's estimate in ``sensors``' order (relative to a radar; the
        ADS-B rows zero), the compensation of the first association.
    weighting : {"ls", "gls"}
        Of each pass's solve.
    passes : int
        Associations in all (each after a solve, but the first).
    outlier_probability : float
        The solve's outlier test, which also finds faulty ADS-B.
    segment : float
        Length of the pieces of tracks associated on their own, s
        (:func:`mudeca.association.adsb_tracks.segment_labels`: a track that
        swapped aircraft is right on each side of the swap).
    scheme, mode, max_gap
        The solves' time alignment (:func:`mudeca.bias.solve.solve_relative_bias`).
    **association
        Options of :func:`mudeca.association.adsb_tracks.track_addresses`
        (``gate``, ``min_points``, ...).

    Returns
    -------
    AdsbTrackLabels

    Raises
    ------
    ValueError
        The reference is not an ADS-B source.
    """
    if not sensors.reference.is_adsb:
        raise ValueError("the reference must be an ADS-B source")
    if passes < 1:
        raise ValueError(f"passes must be at least 1, got {passes!r}")
    S = len(sensors)
    X = np.zeros((S, STRIDE)) if matrix is None else np.array(matrix, dtype=float)
    points = adsb_points(plots, sensors)
    sub = radar_subset(plots, sensors)
    radar_rows = np.flatnonzero(~sensors.is_adsb)
    tl = np.asarray(track_labels, dtype=np.int64)
    units = np.full(tl.shape, -1, dtype=np.int64)
    units[sub.keep] = segment_labels(sub.plots.time, tl[sub.keep], segment)
    sub_units = units[sub.keep]
    est = tracks = labels = None
    for _ in range(passes):
        Xs = X[radar_rows]
        rp = with_label_velocity(sub.plots, tl[sub.keep], sub.sensors, Xs)
        z = compensate(rp, Xs, sensors=sub.sensors)
        q = plot_geometry(rp, sub.sensors, z).q
        tracks = track_addresses(rp.time, q, sub_units, points,
                                 plot_address=rp.address, **association)
        labels = joint_labels(plots, sensors, tl, tracks, points, units)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # (the caller's final solve warns)
            est = solve_relative_bias(plots, labels, sensors, weighting,
                                      outlier_probability=outlier_probability, warn=False,
                                      scheme=scheme, mode=mode, max_gap=max_gap)
        X = est.matrix
    return AdsbTrackLabels(labels, tracks, est, int(np.unique(tracks.address).size))


@dataclass(frozen=True, eq=False)
class AdsbClosedLoop:
    """What :func:`adsb_closed_loop` found.

    Attributes
    ----------
    labels : ndarray of int, shape (N,)
        Joint labels of the last association (:attr:`AdsbTrackLabels.labels`).
    track_labels : ndarray of int, shape (N,)
        The last loop's track of each radar plot (-1 elsewhere).
    association : AdsbTrackLabels
        The last association and its solve (absolute biases).
    loop : LoopResult
        The last loop run, on the radar plots (compensated with the absolute
        registration after the first round; its ``fused`` when asked).
    radars : RadarSubset
        The radar part of the plots that the loop ran on.
    compensation : RelativeBias or None
        The absolute registration the last loop compensated with (over
        ``radars.sensors``; the previous round's solve), None with one round.
    """

    labels: IntArray
    track_labels: IntArray
    association: AdsbTrackLabels
    loop: LoopResult
    radars: RadarSubset
    compensation: RelativeBias | None = None


def adsb_closed_loop(
    plots: PlotArrays,
    sensors: SensorSet,
    estimator: str = "gls",
    config: LoopConfig | None = None,
    *,
    rounds: int = 2,
    fuse: bool = False,
    outlier_probability: float = 0.999,
    **options,
) -> AdsbClosedLoop:
    """The closed loop with ADS-B as the reference: tracks, their aircraft, absolute biases.

    Round 1 runs the closed loop on the radar plots (``estimator``, relative to
    the first radar) and associates its tracks with the ADS-B aircraft
    (:func:`adsb_track_labels`, whose solve gives absolute biases).  Each
    further round runs the loop again compensating with that absolute
    registration (:class:`~mudeca.bias.fixed.FixedBias`, from the first plot)
    and associates anew.  The re-run matters: relative to a biased radar, the
    other radars cannot be aligned everywhere (the reference's absolute bias
    maps into their frames differently with geometry), so the first loop's
    tracks sit between the radars' plots and its gates cut one radar's errors
    on one side more than the other -- a selection that biased that radar's
    absolute azimuth by about 3 sqrt(CRLB) on the ``adsb`` scenario, and that
    the registered picture does not make.

    Parameters
    ----------
    plots : PlotArrays
        Radar plots and ADS-B reports.
    sensors : SensorSet
        With an ADS-B source as the reference.
    estimator : str
        The first loop's estimator (:func:`~mudeca.bias.loop_config.loop_estimator`).
    config : LoopConfig, optional
    rounds : int
        Loop runs in all (>= 1).
    fuse : bool
        Fuse the last loop's compensated plots.
    outlier_probability : float
        Of the solves (:func:`adsb_track_labels`).
    **options
        The first loop estimator's options (``scheme``, ``mode`` and ``max_gap``
        serve the association's solves too).

    Returns
    -------
    AdsbClosedLoop
    """
    from mudeca.bias.fixed import FixedBias, radar_estimate
    from mudeca.bias.loop import run_loop
    from mudeca.bias.loop_config import loop_estimator

    if rounds < 1:
        raise ValueError(f"rounds must be at least 1, got {rounds!r}")
    sub = radar_subset(plots, sensors)
    radar_rows = np.flatnonzero(~sensors.is_adsb)
    est: BiasEstimator = loop_estimator(estimator, sub.sensors, config, **options)
    initial = used = None
    for r in range(rounds):
        used = initial
        res = run_loop(sub.plots, sub.sensors, est, config, fuse=fuse and r == rounds - 1,
                       initial=initial)
        tl = np.full(len(plots), -1, dtype=np.int64)
        tl[sub.keep] = res.labels
        X = np.zeros((len(sensors), STRIDE))
        X[radar_rows] = res.estimate.matrix
        found = adsb_track_labels(plots, sensors, tl, X, passes=1,
                                  outlier_probability=outlier_probability,
                                  weighting="ls" if estimator == "ls" else "gls",
                                  scheme=options.get("scheme", "segment"),
                                  mode=options.get("mode", "joint"),
                                  max_gap=options.get("max_gap"))
        initial = radar_estimate(found.estimate, sensors, sub.sensors)
        est = FixedBias(initial)
    if found.n_aircraft == 0:
        pts = adsb_points(plots, sensors)
        why = ("no ADS-B report has both an address and a known accuracy (NACp > 0)"
               if not np.any(pts.usable & (pts.address >= 0)) else
               f"no track came within {association_gate(options)} of an ADS-B aircraft long "
               "enough")
        warnings.warn(f"no track was associated with an ADS-B aircraft ({why}): the biases "
                      "rest on the radars' geometry alone, not on ADS-B", AdsbWarning,
                      stacklevel=2)
    return AdsbClosedLoop(found.labels, tl, found, res, sub, used)


def association_gate(options: dict) -> str:
    """The track-to-ADS-B gate in force, as text (for messages)."""
    from mudeca.association.adsb_tracks import track_addresses

    gate = options.get("gate", track_addresses.__kwdefaults__["gate"])
    return f"{gate / 1000:g} km"
