"""``mudeca run`` with ADS-B as the reference: the absolute registration, scored against the truth.

The run's closed loop, association and fusion figures are those of the radar
plots (relative to the first radar, :mod:`mudeca.scenarios.simulation.radar_view`).
When the scenario's reference is an ADS-B source and the estimator registers
against it (``ls``, ``gls``, ``sliding``), :func:`adsb_absolute_metrics` adds what the
command line's ``estimate`` gives on the same plots without their truth: the
ADS-B closed loop (:func:`mudeca.bias.adsb_registration.adsb_closed_loop`) and
the labelled estimate on its joint labels, every radar's absolute bias against
the truth and the bound (the CRLB of the true association with ADS-B as the
reference), the aircraft excluded as faulty against the simulator's faulty
transponders, and how right the track-to-ADS-B association was.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from mudeca.bias.adsb_registration import TRACK_LABEL_BASE, adsb_closed_loop
from mudeca.bias.crlb import crlb
from mudeca.bias.labelled import estimate_labelled
from mudeca.bias.loop_config import LoopConfig
from mudeca.scenarios.evaluation.run_metrics import ComponentMetrics, component_metrics
from mudeca.scenarios.evaluation.truth import (
    absolute_bias_matrix,
    noise_free_plots,
    truth_labels,
)
from mudeca.scenarios.simulation.simulate import SimulationResult
from mudeca.tracker.sensors import BIAS_COMPONENTS, STRIDE

__all__ = ["AdsbRunMetrics", "adsb_absolute_metrics", "adsb_summary_lines"]



@dataclass(frozen=True)
class AdsbRunMetrics:
    """The absolute registration of a run with an ADS-B reference.

    Attributes
    ----------
    reference : str
        The ADS-B source.
    sensors : dict of str to dict of str to ComponentMetrics
        Every radar's absolute bias components (file units).
    excluded : list of str
        Addresses excluded as faulty.
    faulty_truth : list of str
        The simulator's faulty transponders (evaluation only).
    aircraft_associated : int
        ADS-B aircraft associated with at least one track.
    aircraft_tracked : int
        Equipped aircraft (the faulty ones included) with plots on the loop's tracks.
    association_accuracy : float or None
        Of the radar plots on pieces of tracks associated with an aircraft,
        the fraction that is that aircraft's (truth).
    plots_used : int
    result : dict
        The estimate in ``result.json``'s ``biases`` form (written as the
        run's ``absolute.json``).
    """

    reference: str
    sensors: dict[str, dict[str, ComponentMetrics]]
    excluded: list[str]
    faulty_truth: list[str]
    aircraft_associated: int
    aircraft_tracked: int
    association_accuracy: float | None
    plots_used: int
    result: dict

    def to_json(self) -> dict[str, Any]:
        """The ``adsb_absolute`` block of ``metrics.json``."""
        return {"reference": self.reference,
                "sensors": {sid: {c: m.to_json() for c, m in comps.items()}
                            for sid, comps in self.sensors.items()},
                "excluded": list(self.excluded), "faulty_truth": list(self.faulty_truth),
                "aircraft_associated": self.aircraft_associated,
                "aircraft_tracked": self.aircraft_tracked,
                "association_accuracy": self.association_accuracy,
                "plots_used": self.plots_used}


def adsb_absolute_metrics(sim: SimulationResult, estimator: str = "gls",
                          config: LoopConfig | None = None,
                          scheme: str = "segment") -> AdsbRunMetrics:
    """Register ``sim``'s radars absolutely against its ADS-B reference and score it.

    Parameters
    ----------
    sim : SimulationResult
        The whole run, ADS-B source(s) included, the reference an ADS-B source.
    estimator : {"ls", "gls", "sliding"}
    config : LoopConfig, optional
    scheme : str
        Time alignment of the estimator.

    Returns
    -------
    AdsbRunMetrics
    """
    S = sim.sensors
    P = sim.plot_arrays()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cl = adsb_closed_loop(P, S, estimator, config, scheme=scheme)
        est = estimate_labelled(P, cl.labels, S, estimator, scheme=scheme)
    tru = truth_labels(sim)
    X = absolute_bias_matrix(sim)
    sd = np.sqrt(np.clip(np.diag(crlb(noise_free_plots(sim), tru, S, X)), 0.0, None))
    sensors: dict[str, dict[str, ComponentMetrics]] = {}
    e = est.estimate
    for k, s in enumerate(S):
        if s.is_adsb:
            continue
        comps = {}
        for name in s.bias_components:
            c = BIAS_COMPONENTS.index(name)
            j = STRIDE * k + c
            comps[name] = component_metrics(name, e.vector[j], X[k, c],
                                            e.sigma(s.id, full=True)[c], sd[j])
        sensors[s.id] = comps
    radar = ~S.is_adsb[P.sensor]
    rep = S.is_adsb[P.sensor] & (tru >= 0) & (P.address >= 0)
    owner = (pd.Series(tru[rep]).groupby(P.address[rep]).agg(lambda x: x.mode()[0]).to_dict()
             if rep.any() else {})
    linked = radar & (cl.labels >= 0) & (cl.labels < TRACK_LABEL_BASE)
    right = np.array([owner.get(int(a), -9) for a in cl.labels[linked]]) == tru[linked]
    equipped = set(owner.values())
    tracked = set(np.unique(tru[radar & (cl.track_labels >= 0) & (tru >= 0)]).tolist())
    return AdsbRunMetrics(
        S.reference.id, sensors, list(e.excluded_adsb), list(sim.faulty_adsb),
        cl.association.n_aircraft, len(equipped & tracked),
        float(right.mean()) if right.size else None, int(est.plots_used), e.to_dict(S))


def adsb_summary_lines(m: AdsbRunMetrics) -> list[str]:
    """The run summary's section on the absolute registration."""
    lines = ["", f"absolute bias against ADS-B ({m.reference}, the ADS-B closed loop, as "
             "`mudeca estimate` gives it) against the truth"]
    hdr = (f"{'sensor':<7} {'component':<10} {'unit':<4} {'estimate':>10} {'truth':>10} "
           f"{'error':>9} {'sqrtCRLB':>8} {'err/sqrtCRLB':>12}")
    lines += [hdr, "-" * len(hdr)]
    for sid, comps in m.sensors.items():
        for c, d in comps.items():
            fmt = ".3f" if c == "range" else ".4f"
            est = "null" if d.estimate is None else format(d.estimate, fmt)
            err = "null" if d.error is None else format(d.error, fmt)
            ratio = "null" if d.error_over_sqrt_crlb is None else f"{d.error_over_sqrt_crlb:.2f}"
            lines.append(f"{sid:<7} {c:<10} {d.unit:<4} {est:>10} {format(d.truth, fmt):>10} "
                         f"{err:>9} {format(d.sqrt_crlb, fmt):>8} {ratio:>12}")
    acc = ("n/a" if m.association_accuracy is None
           else f"{100 * m.association_accuracy:.1f} %")
    lines.append(f"tracks associated with {m.aircraft_associated} ADS-B aircraft "
                 f"({m.aircraft_tracked} equipped aircraft tracked); radar plots on the right "
                 f"aircraft: {acc}")
    ex = ", ".join(m.excluded) if m.excluded else "none"
    fa = ", ".join(m.faulty_truth) if m.faulty_truth else "none"
    lines.append(f"ADS-B excluded as faulty: {ex} (faulty transponders simulated: {fa})")
    return lines
