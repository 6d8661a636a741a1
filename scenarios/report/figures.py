"""The report's figures, each returned as a Figure in the house style (figures/style.py).

:func:`fig_estimate_history` (estimate against time, ±2σ),
:func:`fig_residual_map` (residuals between radars before/after compensation),
:func:`fig_plan_view` (plots and tracks seen from above) and :func:`fig_nis`
(track-filter NIS against its chi-square band).  :func:`png_data_uri` turns a
figure into the ``data:image/png;base64,...`` text the page embeds.  Nothing
here reads truth.
"""

from __future__ import annotations

import base64
import io

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from scipy import stats

from mudeca.scenarios.figures.paper import fig_bias_estimates
from mudeca.scenarios.figures.style import (
    COMPONENTS,
    DPI,
    UNITS,
    Array,
    fmt,
    halo,
    label_time,
    new_figure,
    plain_log_axis,
    plain_time_axis,
    point_alpha,
    sensor_colors,
    suptitle,
    time_label,
    time_origin,
)
from mudeca.scenarios.report.nis import TrackNIS, chi2_band, mean_band
from mudeca.scenarios.report.residuals import Residuals
from mudeca.tracker.plots import PlotArrays, plot_geometry
from mudeca.tracker.sensors import SensorSet

#: At most this many dots per scatter series (a fixed-seed random subset beyond).
MAX_DOTS = 20_000

BEFORE_COLOR = "0.55"


def png_data_uri(fig: Figure) -> str:
    """The figure as a PNG (120 dpi) in a ``data:image/png;base64,`` URI."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _subset(n: int, seed: int = 0) -> np.ndarray:
    if n <= MAX_DOTS:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, MAX_DOTS, replace=False))


def _message(text: str, width: float = 7.0, height: float = 1.6) -> Figure:
    fig = new_figure(width, height)
    ax = fig.subplots()
    ax.set_axis_off()
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.3")
    return fig


# --------------------------------------------------------------------------- estimate


def fig_estimate_history(history: pd.DataFrame, title: str | None = None) -> Figure:
    """The relative-bias estimate of each radar against time with its ±2σ band.

    One row per component and one column per non-reference radar
    (:func:`~mudeca.scenarios.figures.paper.fig_bias_estimates` without truth:
    the y-range is centred on the final estimate).

    Parameters
    ----------
    history : DataFrame
        The contract's history schema (``time, sensor, range, azimuth,
        elevation, sigma_*``; m, deg).
    title : str, optional
        What was run, after the figure's heading.
    """
    h = history.dropna(subset=[c for c in COMPONENTS if c in history.columns], how="all")
    if h.empty:
        return _message("no update determined any bias component: nothing to draw")
    fig = fig_bias_estimates(h, {}, title=title)
    suptitle(fig, "Relative-bias estimate ± 2σ against time", title)
    return fig


# --------------------------------------------------------------------------- residuals


def _binned(x: Array, y: Array, edges: Array) -> tuple[Array, Array, Array, Array]:
    """Centre, median, 25 % and 75 % quantiles of ``y`` in bins of ``x`` (>= 5 values)."""
    k = np.digitize(x, edges) - 1
    centre, med, lo, hi = [], [], [], []
    for b in range(edges.size - 1):
        v = y[k == b]
        if v.size >= 5:
            centre.append(0.5 * (edges[b] + edges[b + 1]))
            q = np.quantile(v, [0.5, 0.25, 0.75])
            med.append(q[0])
            lo.append(q[1])
            hi.append(q[2])
    return np.array(centre), np.array(med), np.array(lo), np.array(hi)


def fig_residual_map(before: Residuals, after: Residuals, sensor: int, sensors: SensorSet,
                     title: str | None = None) -> Figure:
    """Residuals of one radar against the reference, before and after compensation.

    Rows: the radar's components (range in m, azimuth in deg, elevation in deg
    for a 3-D radar).  Columns: before compensation against azimuth and
    against range, then after compensation against azimuth and against range.
    Each panel shows every residual as a dot (a random subset of
    :data:`MAX_DOTS` when there are more), the median in 24 bins (line) with
    its interquartile range (band), and zero (dotted).  The panel title gives
    the mean ± its standard error.

    Parameters
    ----------
    before, after : Residuals
        Of the raw and of the compensated plots (:func:`~mudeca.scenarios.report.
        residuals.between_radars`).
    sensor : int
        The radar shown (index into ``sensors``).
    sensors : SensorSet
    title : str, optional
    """
    sen = sensors[sensor]
    comps = list(sen.components)
    color = sensor_colors(list(sensors.ids))[sen.id]
    fig = new_figure(14.0, 2.5 * len(comps) + 1.2)
    grid = fig.subplots(len(comps), 4, squeeze=False)
    blocks = (("before compensation", before.of(sensor), BEFORE_COLOR),
              ("after compensation", after.of(sensor), color))
    for b, (what, res, col) in enumerate(blocks):
        pick = _subset(len(res))
        az = np.degrees(res.z[:, 1])
        rng_km = res.z[:, 0] / 1e3
        for i, comp in enumerate(comps):
            scale = 1.0 if i == 0 else 180.0 / np.pi
            y = res.residual[:, i] * scale
            ok = np.isfinite(y)
            mean = float(y[ok].mean()) if ok.any() else np.nan
            sem = float(y[ok].std(ddof=1) / np.sqrt(ok.sum())) if ok.sum() > 1 else np.nan
            lim = np.quantile(y[ok], [0.005, 0.995]) if ok.sum() >= 20 else None
            for j, (x, xlabel, edges) in enumerate((
                    (az, "azimuth (deg)", np.linspace(0.0, 360.0, 25)),
                    (rng_km, "range (km)", _range_edges(rng_km)))):
                ax = grid[i, 2 * b + j]
                ax.plot(x[pick], y[pick], ".", ms=1.5, color=col, alpha=point_alpha(pick.size),
                        rasterized=True)
                c, med, lo, hi = _binned(x[ok], y[ok], edges)
                if c.size:
                    ax.fill_between(c, lo, hi, color=col, alpha=0.25, lw=0)
                    ax.plot(c, med, color="k" if b else "0.25", lw=1.4, path_effects=halo())
                ax.axhline(0.0, color="0.2", lw=0.8, ls=":")
                if lim is not None and lim[1] > lim[0]:
                    pad = 0.08 * (lim[1] - lim[0])
                    ax.set_ylim(min(lim[0], 0.0) - pad, max(lim[1], 0.0) + pad)
                if j == 0:
                    ax.set_xlim(0.0, 360.0)
                    ax.set_xticks(np.arange(0, 361, 90))
                ax.set_xlabel(xlabel)
                ax.set_ylabel(f"{comp} residual ({UNITS[comp]})")
                ax.grid(True, alpha=0.3)
                ax.set_title(f"{what.split()[0]}: mean {fmt(mean)} ± {fmt(sem, False)} "
                             f"{UNITS[comp]}", fontsize="small")
    suptitle(fig, f"{sen.id} minus reference {sensors.reference.id} in {sen.id}'s coordinates, "
             f"{len(after.of(sensor))} plots: before compensation (grey, left), after "
             "(right)", title)
    return fig


def _range_edges(r: Array) -> Array:
    ok = r[np.isfinite(r)]
    if ok.size == 0:
        return np.array([0.0, 1.0])
    lo, hi = float(ok.min()), float(ok.max())
    return np.linspace(lo, hi if hi > lo else lo + 1.0, 25)


# --------------------------------------------------------------------------- plan view


def fig_plan_view(plots: PlotArrays, z: Array, labels: np.ndarray, sensors: SensorSet,
                  title: str | None = None) -> Figure:
    """Plots and tracks seen from above, in the common frame (east, north; km).

    Associated plots are coloured by radar, plots of no track are grey; each
    track is a thin black line through its compensated plots in time order,
    labelled with its number (up to 40 tracks); triangles mark the radars'
    sites.

    Parameters
    ----------
    plots : PlotArrays
    z : ndarray, shape (N, 3)
        The compensated polar values.
    labels : ndarray of int, shape (N,)
        Track of each plot (-1: none).
    sensors : SensorSet
    title : str, optional
    """
    q = plot_geometry(plots, sensors, z).q / 1e3
    fig = new_figure(9.0, 8.0)
    ax = fig.subplots()
    colors = sensor_colors(list(sensors.ids))
    free = np.flatnonzero(labels < 0)
    pick = free[_subset(free.size)]
    if pick.size:
        ax.plot(q[pick, 0], q[pick, 1], ".", ms=1.5, color="0.6", alpha=point_alpha(pick.size),
                rasterized=True, label=f"no track ({free.size})")
    for k, sen in enumerate(sensors):
        sel = np.flatnonzero((labels >= 0) & (plots.sensor == k))
        pick = sel[_subset(sel.size, seed=k + 1)]
        if pick.size:
            ax.plot(q[pick, 0], q[pick, 1], ".", ms=2, color=colors[sen.id],
                    alpha=point_alpha(pick.size), rasterized=True,
                    label=f"{sen.id} ({sel.size} associated)")
    trk = np.flatnonzero(labels >= 0)
    trk = trk[np.lexsort((plots.time[trk], labels[trk]))]
    ids, start = np.unique(labels[trk], return_index=True)
    for n, seg in enumerate(np.split(trk, start[1:])):
        if seg.size == 0:
            continue
        ax.plot(q[seg, 0], q[seg, 1], "-", color="k", lw=0.6, alpha=0.7,
                label="tracks" if n == 0 else None)
        if ids.size <= 40:
            ax.annotate(str(ids[n]), q[seg[-1], :2], fontsize="x-small",
                        xytext=(3, 3), textcoords="offset points")
    for k, sen in enumerate(sensors):  # labels stacked: co-located radars stay readable
        p = sen.position / 1e3
        ax.plot(p[0], p[1], "^", ms=9, color=colors[sen.id], mec="k")
        ax.annotate(sen.id, p[:2], xytext=(6, -12 - 11 * k), textcoords="offset points",
                    color=colors[sen.id], fontweight="bold")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small", markerscale=4)
    suptitle(fig, f"Plan view: {len(plots)} plots, {ids.size} tracks", title)
    return fig


# --------------------------------------------------------------------------- NIS


def fig_nis(nis: TrackNIS, sensors: SensorSet, title: str | None = None,
            probability: float = 0.95) -> Figure:
    """Track-filter NIS of each radar's plots against the chi-square band.

    One row per radar with NIS values.  Left: the NIS histogram (density, up
    to its 99.5 % quantile) with the chi-square density of the radar's degrees
    of freedom and the ``probability`` band (dashed); the title says what
    fraction lies inside.  Right: the mean NIS in time bins (dots) against
    the ``probability`` band of a mean of that many values (shaded) and the
    degrees of freedom (line).

    Parameters
    ----------
    nis : TrackNIS
    sensors : SensorSet
    title : str, optional
    probability : float
        Two-sided probability of the bands.
    """
    rows = [k for k in range(len(sensors)) if (nis.sensor == k).any()]
    if not rows:
        return _message("no track had enough plots to re-filter: no NIS")
    colors = sensor_colors(list(sensors.ids))
    fig = new_figure(12.0, 2.8 * len(rows) + 1.0)
    grid = fig.subplots(len(rows), 2, squeeze=False, gridspec_kw={"width_ratios": [1, 1.6]})
    t0 = time_origin(nis.time)
    for i, k in enumerate(rows):
        sen = sensors[k]
        m = nis.sensor == k
        v, t = nis.nis[m], nis.time[m] - t0
        dof = int(nis.dof[m][0])
        lo, hi = chi2_band(dof, probability)
        inside = float(np.mean((v >= lo) & (v <= hi)))
        ax = grid[i, 0]
        top = max(float(np.quantile(v, 0.995)), hi * 1.3)
        ax.hist(v[v <= top], bins=60, range=(0.0, top), density=True, color=colors[sen.id],
                alpha=0.6, label=f"{sen.id}: NIS of {v.size} plots")
        xs = np.linspace(0.0, top, 300)
        ax.plot(xs, stats.chi2.pdf(xs, dof), color="k", lw=1.3, label=f"χ²({dof}) density")
        for b in (lo, hi):
            ax.axvline(b, color="k", ls="--", lw=0.9)
        ax.set_xlabel("NIS")
        ax.set_ylabel("density")
        ax.set_title(f"{sen.id}: mean {v.mean():.2f} (dof {dof}); {100 * inside:.1f} % inside "
                     f"the {100 * probability:.0f} % band (expected {100 * probability:.0f} %)",
                     fontsize="small")
        ax.legend(fontsize="x-small")
        ax.grid(True, alpha=0.3)
        ax = grid[i, 1]
        n_bins = int(np.clip(v.size // 40, 5, 80))
        edges = np.linspace(t.min(), t.max() if t.max() > t.min() else t.min() + 1.0,
                            n_bins + 1)
        b = np.clip(np.digitize(t, edges) - 1, 0, n_bins - 1)
        cnt = np.bincount(b, minlength=n_bins)
        mean = np.bincount(b, weights=v, minlength=n_bins) / np.maximum(cnt, 1)
        c = 0.5 * (edges[1:] + edges[:-1])
        have = cnt > 0
        blo, bhi = mean_band(dof, cnt[have], probability)
        ax.fill_between(c[have], blo, bhi, color="0.5", alpha=0.25, lw=0, step="mid",
                        label=f"{100 * probability:.0f} % band of the mean")
        ax.axhline(dof, color="k", lw=1.0, label=f"dof = {dof}")
        ax.plot(c[have], mean[have], "o-", ms=3, lw=0.8, color=colors[sen.id],
                label="mean NIS per time bin")
        ax.set_ylabel("mean NIS")
        ax.set_yscale("log")
        plain_log_axis(ax)
        ax.grid(True, alpha=0.3, which="both")
        ax.legend(fontsize="x-small", loc="upper right")
        plain_time_axis(ax)
    label_time(grid[:, 1], time_label(t0))
    suptitle(fig, "Track-filter NIS of the compensated plots", title)
    return fig
