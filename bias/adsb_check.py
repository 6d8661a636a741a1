"""Faulty ADS-B: aircraft whose reports disagree with every radar (CONTRACT.md section 6).

A transponder with a bad position source (a known failure mode) broadcasts
positions off by hundreds of metres or kilometres while its NACp still claims
metres.  With ADS-B as the reference such an aircraft would pull every radar's
absolute bias (the group-by-group rejection leaves out its groups one at a time,
but from a cold start it first drags the whole solution), so it is tested *per
aircraft*: of the groups in which the aircraft's ADS-B reports take part, the
share whose noise-normalised residual at the current estimate exceeds the
chi-square quantile.  A faulty aircraft fails in nearly every group; a good one
only where a turn bends its segments (a 3 deg/s turn curves the straight-line fits
of a 30 s segment by hundreds of metres, differently for 1 s ADS-B and 10 s radar
sampling), which the per-aircraft sum of chi-squares would count against it.  An
aircraft with at least :data:`MIN_GROUPS` such groups, more than
:data:`FAILED_SHARE` of them failing, is excluded: its ADS-B reports leave the
solve (its radar plots stay, paired among the radars).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.model import _members, _pattern_chunks, group_factors, pair_factors
from mudeca.tracker.adsb import adsb_points
from mudeca.tracker.plots import PlotArrays
from mudeca.tracker.quantiles import chi2_ppf_array
from mudeca.tracker.sensors import SensorSet

IntArray = NDArray[np.int64]

#: An aircraft is faulty when more than this share of its ADS-B groups fail.
FAILED_SHARE = 0.5

#: ... of at least this many groups (fewer: not judged, kept).
MIN_GROUPS = 3


def addresses_of(plots: PlotArrays, rows: NDArray[np.bool_]) -> list[str]:
    """The six-hex-digit addresses of the plots ``rows`` (their label where none)."""
    if plots.address is None:
        return []
    a = np.unique(plots.address[rows])
    return [f"{int(x):06x}" for x in a if x >= 0]


def excluded_reports(plots: PlotArrays, sensors: SensorSet, addresses) -> NDArray[np.bool_]:
    """The ADS-B reports of the aircraft ``addresses`` (six-hex-digit strings) name."""
    if not addresses or plots.address is None:
        return np.zeros(len(plots), dtype=bool)
    bad = np.array([int(a, 16) for a in addresses], dtype=np.int64)
    return sensors.is_adsb[plots.sensor] & np.isin(plots.address, bad)


class AdsbWarning(UserWarning):
    """The ADS-B reference does not anchor the estimate (no aircraft left, or none found)."""


def warn_no_adsb_left(plots: PlotArrays, labels: IntArray, sensors: SensorSet,
                      excluded) -> None:
    """Warn when every ADS-B aircraft in ``labels`` was excluded as faulty (``excluded``).

    Then no ADS-B report is in the estimate: what remains rests on the radars'
    geometry alone, and an aircraft-wide disagreement of every aircraft is more
    likely a wrong sensors file (sites, a 3-D radar declared 2-D, sigmas) than
    faulty transponders.
    """
    if not sensors.reference.is_adsb or plots.address is None:
        return
    rows = sensors.is_adsb[plots.sensor] & (np.asarray(labels) >= 0) & (plots.address >= 0)
    aircraft = {f"{int(a):06x}" for a in np.unique(plots.address[rows])}
    if aircraft and aircraft <= set(excluded):
        import warnings

        warnings.warn(f"all {len(aircraft)} ADS-B aircraft associated with the radars were "
                      "excluded as faulty: no ADS-B report is in the estimate, which rests on "
                      "the radars' geometry alone; check the sensors file (sites, 2-D/3-D, "
                      "sigma)", AdsbWarning, stacklevel=2)


def usable_labels(plots: PlotArrays, labels: IntArray, sensors: SensorSet) -> IntArray:
    """``labels`` with ADS-B reports of unknown accuracy (NACp 0) set to -1."""
    if not sensors.is_adsb.any():
        return labels
    pts = adsb_points(plots, sensors)
    out = np.array(labels, dtype=np.int64, copy=True)
    out[pts.index[~pts.usable]] = -1
    return out


def faulty_adsb_labels(
    plots: PlotArrays,
    z: NDArray[np.float64],
    labels: IntArray,
    al,
    sensors: SensorSet,
    probability: float = 0.999,
) -> IntArray:
    """Labels (targets) whose ADS-B reports fail the per-aircraft test.

    Parameters
    ----------
    plots : PlotArrays
    z : ndarray, shape (N, 3)
        The plots compensated by the current estimate.
    labels : ndarray of int
        Target labels (the alignment's).
    al : Segments or Alignment
        The groups of the solve.
    sensors : SensorSet
        With an ADS-B source as the reference.
    probability : float
        The chi-square quantile a group's residual is tested at.

    Returns
    -------
    ndarray of int
        The failing labels, sorted.
    """
    adsb = np.flatnonzero(sensors.is_adsb)
    if adsb.size == 0 or len(al) == 0:
        return np.zeros(0, dtype=np.int64)
    chi2 = np.zeros(len(al))
    dof = np.zeros(len(al))
    for members, slots, g in _pattern_chunks(al, sensors, 16384):
        if not any(int(s) in adsb for s in members):
            continue
        ys, As, Cs = _members(plots, z, sensors, al, members, g, slots.size)
        f = pair_factors if len(members) == 2 else group_factors
        chi2[g] = f(ys, As, Cs, True)[4]
        dof[g] = 3 * (len(members) - 1)
    has = dof > 0
    if not has.any():
        return np.zeros(0, dtype=np.int64)
    grp_label = _group_labels(al, labels)
    lab = grp_label[has]
    u, inv = np.unique(lab, return_inverse=True)
    fail = chi2[has] > chi2_ppf_array(probability, dof[has])
    n = np.bincount(inv, minlength=u.size)
    bad = (n >= MIN_GROUPS) & (np.bincount(inv, weights=fail, minlength=u.size)
                               > FAILED_SHARE * n)
    return u[bad & (u >= 0)].astype(np.int64)


def _group_labels(al, labels: IntArray) -> IntArray:
    """The target label of every group (its plots share one)."""
    if hasattr(al, "e_group"):
        out = np.full(len(al), -1, dtype=np.int64)
        out[al.e_group] = labels[al.e_plot]
        return out
    return labels[al.anchor]
