"""The metrics of one ``mudeca run``, typed, and their ``metrics.json`` form.

:func:`mudeca.scenarios.evaluation.run.run_scenario` builds a
:class:`RunMetrics`; :meth:`RunMetrics.to_json` serialises it at the boundary.

``metrics.json`` schema
-----------------------
Every key holding a physical quantity ends in its unit: ``_m`` metres,
``_deg`` degrees, ``_s`` seconds (``_enu_m``: a list of east, north, up
components in metres; ``_per_hour`` and ``_per_target_hour``: rates per
hour of run and per hour of target time).  Keys without a suffix are
unitless (ratios, fractions, counts) or text.  Numbers are rounded to 6 significant digits;
a quantity that does not exist (never converged, undetermined) is ``null``.

.. code-block:: text

    scenario, estimator, reference     text
    seed, plots                        counts
    loop_time_s, plots_per_second      the closed loop's run time
    sensors.<id>.components.<c>        c = range (unit m) | azimuth | elevation (deg):
        estimate_<u>, truth_<u>, error_<u>, sigma_<u>, sqrt_crlb_<u>   (u = m or deg)
        error_over_sqrt_crlb                                           |error| / sqrt(CRLB)
    sensors.<id>.convergence_2sigma, .convergence_3sigma
        time_s                           all components within k sqrt(CRLB(t)) from then on
        component_time_s.<c>             the same per component
        max_error_over_sqrt_crlb_after   largest ratio from time_s on
    association.scored_after_s         plots later than this are scored
    association.closed_after_convergence, .open_after_convergence, .closed_all
        accuracy, purity                 fractions, target plots only
        associable, correct              counts of scored target plots
        tracks, duplicates, false_tracks, targets, targets_tracked
                                         counts over the whole run
        tracking.clutter_plots, .clutter_on_tracks        scored clutter plots, those on tracks
        tracking.clutter_on_tracks_fraction               their ratio (null without clutter)
        tracking.false_tracks, .scored_time_s, .false_tracks_per_hour
                                         confirmed false tracks with a scored plot, per hour
        tracking.track_breaks, .target_time_s, .track_breaks_per_target_hour
                                         main-track changes, per hour of target time
    fused_error.mu_deca, .dynamic_weighted, .reference_radar
        mean_enu_m, std_enu_m, rms_enu_m, stderr_enu_m, n
    absolute_bias.<id>                 range_m, azimuth_deg, elevation_deg
                                       (each radar's own bias, measured minus true)
    adsb_absolute                      only with an ADS-B reference (ls, gls, sliding):
                                       absolute registration of the ADS-B closed loop
        reference                        the ADS-B source
        sensors.<id>.<c>                 as sensors.<id>.components.<c>, absolute
        excluded, faulty_truth           addresses excluded as faulty; those simulated
        aircraft_associated, aircraft_tracked, association_accuracy, plots_used
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from mudeca.scenarios.evaluation.metrics import Convergence, FusedErrorStats, TrackQuality
from mudeca.tracker.sensors import BIAS_UNITS

SIGNIFICANT_DIGITS = 6


def unit_of(component: str) -> str:
    """The file unit of a bias component: m, deg, ppm (range gain) or s (clock)."""
    return BIAS_UNITS[component]


def rounded(value: Any, digits: int = SIGNIFICANT_DIGITS) -> Any:
    """``value`` made JSON-ready: floats to ``digits`` significant digits (non-finite: None),
    containers recursively, numpy scalars to Python numbers."""
    if isinstance(value, dict):
        return {str(k): rounded(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [rounded(v, digits) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if hasattr(value, "item"):  # numpy scalar
        value = value.item()
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return float(f"{value:.{digits - 1}e}") if math.isfinite(value) else None
    return value


@dataclass(frozen=True)
class ComponentMetrics:
    """One bias component of one sensor at the end of the run, in file units (m or deg).

    ``estimate``, ``error`` and ``error_over_sqrt_crlb`` are None where the
    component is undetermined.
    """

    component: str
    estimate: float | None
    truth: float
    error: float | None
    sigma: float
    sqrt_crlb: float
    error_over_sqrt_crlb: float | None

    @property
    def unit(self) -> str:
        """``m`` or ``deg``."""
        return unit_of(self.component)

    def to_json(self) -> dict[str, Any]:
        """Keys with the component's unit."""
        u = self.unit
        return {f"estimate_{u}": self.estimate, f"truth_{u}": self.truth,
                f"error_{u}": self.error, f"sigma_{u}": self.sigma,
                f"sqrt_crlb_{u}": self.sqrt_crlb,
                "error_over_sqrt_crlb": self.error_over_sqrt_crlb}


def component_metrics(name: str, estimate: float, truth: float, sigma: float,
                      sqrt_crlb: float) -> ComponentMetrics:
    """One component's metrics from computation units (m, rad, ppm, s; angles wrapped).

    ``estimate`` NaN (undetermined) gives None for the estimate and the errors.
    """
    import numpy as np

    from mudeca.tracker.measurement import wrap_angle
    from mudeca.tracker.sensors import BIAS_COMPONENTS

    ang = BIAS_COMPONENTS.index(name) in (1, 2)
    scale = 180.0 / math.pi if ang else 1.0
    err = float(wrap_angle(estimate - truth)) if ang else float(estimate - truth)
    undetermined = bool(np.isnan(err))
    return ComponentMetrics(
        component=name,
        estimate=None if undetermined else float(estimate * scale),
        truth=float(truth * scale),
        error=None if undetermined else err * scale,
        sigma=float(sigma * scale),
        sqrt_crlb=float(sqrt_crlb * scale),
        error_over_sqrt_crlb=None if undetermined else abs(err) / float(sqrt_crlb),
    )


def _convergence_json(c: Convergence) -> dict[str, Any]:
    return {"time_s": c.time_s, "component_time_s": dict(c.component_time_s),
            "max_error_over_sqrt_crlb_after": c.max_ratio_after}


@dataclass(frozen=True)
class SensorMetrics:
    """A non-reference sensor: its components and when its estimate converged."""

    components: dict[str, ComponentMetrics]
    convergence_2sigma: Convergence
    convergence_3sigma: Convergence

    def to_json(self) -> dict[str, Any]:
        return {"components": {c: m.to_json() for c, m in self.components.items()},
                "convergence_2sigma": _convergence_json(self.convergence_2sigma),
                "convergence_3sigma": _convergence_json(self.convergence_3sigma)}


@dataclass(frozen=True)
class AssociationScore:
    """Plot-to-track association against truth: target plots
    (:func:`mudeca.scenarios.evaluation.metrics.association_accuracy`), and
    clutter, false tracks and track breaks
    (:func:`mudeca.scenarios.evaluation.metrics.track_quality`, ``tracking``)."""

    accuracy: float
    purity: float
    associable: int
    correct: int
    tracks: int
    duplicates: int
    false_tracks: int
    targets: int
    targets_tracked: int
    tracking: TrackQuality

    @property
    def successions(self) -> int:
        """Tracks that took over a target from an earlier track (its track broke)."""
        return self.tracks - self.duplicates - self.false_tracks - self.targets_tracked

    def to_json(self) -> dict[str, Any]:
        return {"accuracy": self.accuracy, "purity": self.purity,
                "associable": self.associable, "correct": self.correct,
                "tracks": self.tracks, "duplicates": self.duplicates,
                "false_tracks": self.false_tracks,
                "targets": self.targets, "targets_tracked": self.targets_tracked,
                "tracking": _tracking_json(self.tracking)}


def _tracking_json(q: TrackQuality) -> dict[str, Any]:
    return {"clutter_plots": q.clutter_plots, "clutter_on_tracks": q.clutter_on_tracks,
            "clutter_on_tracks_fraction": q.clutter_on_tracks_fraction,
            "false_tracks": q.false_tracks, "scored_time_s": q.scored_time_s,
            "false_tracks_per_hour": q.false_tracks_per_hour,
            "track_breaks": q.track_breaks, "target_time_s": q.target_time_s,
            "track_breaks_per_target_hour": q.track_breaks_per_target_hour}


@dataclass(frozen=True)
class AssociationMetrics:
    """The closed and the open loop's association, scored after ``scored_after_s``."""

    scored_after_s: float
    closed_after_convergence: AssociationScore
    open_after_convergence: AssociationScore
    closed_all: AssociationScore

    def to_json(self) -> dict[str, Any]:
        return {"scored_after_s": self.scored_after_s,
                "closed_after_convergence": self.closed_after_convergence.to_json(),
                "open_after_convergence": self.open_after_convergence.to_json(),
                "closed_all": self.closed_all.to_json()}


def _fused_json(f: FusedErrorStats) -> dict[str, Any]:
    return {"mean_enu_m": list(f.mean_m), "std_enu_m": list(f.std_m),
            "rms_enu_m": list(f.rms_m), "stderr_enu_m": list(f.stderr_m), "n": f.n}


@dataclass(frozen=True)
class RunMetrics:
    """Everything ``mudeca run`` scores (see the module docstring for the JSON form).

    Attributes
    ----------
    scenario, estimator, reference : str
    seed, plots : int
    loop_time_s : float
        Wall-clock time of the closed loop.
    sensors : dict of str to SensorMetrics
        The non-reference sensors.
    association : AssociationMetrics
    fused_error : dict of str to FusedErrorStats
        ``mu_deca``, ``dynamic_weighted`` (the baseline) and ``reference_radar``
        (the reference radar's own plots).
    absolute_bias : dict of str to dict
        Each radar's own bias (``range`` m, ``azimuth``, ``elevation`` deg;
        elevation None for 2-D radars).
    adsb_absolute : AdsbRunMetrics or None
        With an ADS-B reference: the absolute registration
        (:class:`mudeca.scenarios.evaluation.adsb_run.AdsbRunMetrics`).
    """

    scenario: str
    seed: int
    estimator: str
    reference: str
    plots: int
    loop_time_s: float
    sensors: dict[str, SensorMetrics]
    association: AssociationMetrics
    fused_error: dict[str, FusedErrorStats]
    absolute_bias: dict[str, dict[str, float | None]]
    adsb_absolute: Any = None

    @property
    def plots_per_second(self) -> float:
        """Closed-loop throughput."""
        return self.plots / self.loop_time_s if self.loop_time_s > 0 else math.inf

    def to_json(self) -> dict[str, Any]:
        """The ``metrics.json`` document: unit-suffixed keys, 6 significant digits."""
        doc = {
            "scenario": self.scenario, "seed": self.seed, "estimator": self.estimator,
            "reference": self.reference, "plots": self.plots,
            "loop_time_s": self.loop_time_s, "plots_per_second": self.plots_per_second,
            "sensors": {sid: m.to_json() for sid, m in self.sensors.items()},
            "association": self.association.to_json(),
            "fused_error": {k: _fused_json(v) for k, v in self.fused_error.items()},
            "absolute_bias": {sid: {f"{c}_{unit_of(c)}": v for c, v in b.items()}
                              for sid, b in self.absolute_bias.items()},
        }
        if self.adsb_absolute is not None:
            doc["adsb_absolute"] = self.adsb_absolute.to_json()
        return rounded(doc)
