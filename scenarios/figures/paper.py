"""The paper's figure types of a single run (section 3.2 of the paper).

:func:`fig_measurement_errors` (Fig. 2), :func:`fig_bias_estimates` (Figs. 3, 6, 7),
:func:`fig_fused_errors` (Fig. 4), :func:`fig_range_error_pdfs` (Fig. 5).
"""


from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.legend_handler import HandlerTuple
from numpy.typing import ArrayLike

from mudeca.bias.relative import HISTORY_COLUMN
from mudeca.scenarios.figures.style import (
    BASELINE_COLOR,
    COMPONENTS,
    ESTIMATE_COLOR,
    MUDECA_COLOR,
    TRUTH_COLOR,
    UNITS,
    Array,
    PathLike,
    colors_for,
    finish,
    fmt,
    halo,
    label_time,
    new_figure,
    plain_time_axis,
    point_alpha,
    suptitle,
    time_label,
    time_origin,
    unique_handles,
)
from mudeca.tracker.measurement import wrap_deg
from mudeca.tracker.sensors import BIAS_NAMES

# --------------------------------------------------------------------------- Fig. 2


def fig_measurement_errors(
    errors: pd.DataFrame,
    title: str | None = None,
    path: PathLike | None = None,
    colors: Mapping[str, str] | None = None,
) -> Figure:
    """Measurement errors of each radar over time (paper Fig. 2).

    One row of subplots per component (range, azimuth, elevation; the
    elevation row is left out when every elevation is NaN, i.e. only 2-D
    radars), one colour per sensor, every error drawn as a small dot, and a
    horizontal line at each radar's mean error -- its systematic error -- whose
    value (with the standard deviation) is in the legend.  Two radars whose
    mean lines do not coincide have a non-zero relative bias.

    Parameters
    ----------
    errors : DataFrame
        Columns ``time`` (s), ``sensor``, ``range`` (m), ``azimuth`` (deg),
        ``elevation`` (deg, NaN for 2-D radars): measured minus true.  Azimuth
        errors are wrapped to [-180, 180).
    title : str, optional
        The run shown (e.g. scenario, seed, estimator), after the figure's own heading.
    path : path-like, optional
        Write the figure there as PNG.
    colors : mapping, optional
        ``{sensor: colour}`` overriding :func:`sensor_colors`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    df = errors
    comps = [
        c
        for c in COMPONENTS
        if c in df.columns and np.isfinite(pd.to_numeric(df[c], errors="coerce")).any()
    ]
    if not comps:
        raise ValueError("errors has no finite range, azimuth or elevation column")
    sensors = sorted(pd.unique(df["sensor"].astype(str)))
    cmap = colors_for(sensors, colors)
    fig = new_figure(11.0, 2.5 * len(comps) + 0.8)
    axes = fig.subplots(len(comps), 1, sharex=True, squeeze=False)[:, 0]
    time = df["time"].to_numpy(dtype=float)
    t0 = time_origin(time)
    time = time - t0
    sens = df["sensor"].astype(str).to_numpy()
    for ax, comp in zip(axes, comps, strict=True):
        vals = pd.to_numeric(df[comp], errors="coerce").to_numpy(dtype=float)
        if comp == "azimuth":
            vals = wrap_deg(vals)
        unit = UNITS[comp]
        for s in sensors:
            sel = (sens == s) & np.isfinite(vals)
            if not sel.any():
                continue
            v = vals[sel]
            mean, std = float(np.mean(v)), float(np.std(v))
            ax.plot(
                time[sel],
                v,
                ".",
                ms=1.5,
                alpha=point_alpha(v.size),
                color=cmap[s],
                rasterized=True,
            )
            ax.axhline(
                mean,
                color=cmap[s],
                lw=1.8,
                zorder=4,
                path_effects=halo(),
                label=f"{s}: mean {fmt(mean)} {unit}, std {fmt(std, False)} {unit}",
            )
        ax.axhline(0.0, color="0.3", lw=0.6, ls=":")
        ax.set_ylabel(f"{comp} error ({unit})")
        ax.grid(True, alpha=0.3)
        ax.legend(
            loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small", title="mean line"
        )
        _clip_to_quantiles(ax, vals)
    label_time(axes, time_label(t0))
    plain_time_axis(axes[-1])
    suptitle(fig, "Measurement errors (measured − true)", title)
    return finish(fig, path)


def _clip_to_quantiles(ax, vals: Array, q: float = 0.001) -> None:
    """Y-limits covering all but the ``q`` tails (keep rare outliers from flattening)."""
    v = vals[np.isfinite(vals)]
    if v.size < 50:
        return
    lo, hi = np.quantile(v, [q, 1.0 - q])
    pad = 0.08 * (hi - lo) if hi > lo else 1.0
    ax.set_ylim(lo - pad, hi + pad)


# --------------------------------------------------------------------------- Figs. 3, 6, 7


def _truth_series(
    truth: Mapping | pd.DataFrame, sensor: str, comp: str
) -> tuple[Array | None, Array | None]:
    """(times, values) of the truth; times None for a constant truth."""
    if isinstance(truth, pd.DataFrame):
        t = truth[truth["sensor"].astype(str) == sensor].sort_values("time")
        if t.empty or comp not in t.columns:
            return None, None
        vals = pd.to_numeric(t[comp], errors="coerce").to_numpy(dtype=float)
        if not np.isfinite(vals).any():
            return None, None
        return t["time"].to_numpy(dtype=float), vals
    entry = truth.get(sensor)
    comp = "time" if comp == "time_bias" else comp  # (a JSON entry names it "time")
    if entry is None:
        return None, None
    v = entry.get(comp) if isinstance(entry, Mapping) else None
    if v is None or not np.isfinite(float(v)):
        return None, None
    return None, np.array([float(v)])


def _truth_at(tt: Array | None, tv: Array, t: Array) -> Array:
    if tt is None:
        return np.full(t.shape, tv[0])
    ok = np.isfinite(tv)
    return np.interp(t, tt[ok], tv[ok])


def _bias_ylim(
    t: Array, est: Array, sig: Array, truth_t: Array, truth_all: Array
) -> tuple[float, float] | None:
    """Y-range: the truth ± max(5·final σ, spread of the last 80 % of the run)."""
    ok = np.isfinite(est)
    if not ok.any():
        return None
    t0, t1 = float(np.nanmin(t)), float(np.nanmax(t))
    late = ok & (t >= t0 + 0.2 * (t1 - t0))
    if not late.any():
        late = ok
    spread = float(np.max(np.abs(est[late] - truth_t[late])))
    fin_sig = sig[np.isfinite(sig)]
    final_sig = float(fin_sig[-1]) if fin_sig.size else 0.0
    half = max(5.0 * final_sig, spread)
    lo, hi = float(np.nanmin(truth_all)), float(np.nanmax(truth_all))
    if not np.isfinite(half) or half <= 0.0:
        half = max(0.1 * max(abs(lo), abs(hi)), 1e-9)
    half *= 1.15
    return lo - half, hi + half


#: Axis names of the history columns that are not plain component names.
#: Axis words per history column (the clock's column is ``time_bias``).
LABELS = {HISTORY_COLUMN.get(c, c): name for c, name in BIAS_NAMES.items()}


def fig_bias_estimates(
    history: pd.DataFrame,
    truth: Mapping[str, Mapping[str, float | None]] | pd.DataFrame,
    sigma_bound: pd.DataFrame | None = None,
    title: str | None = None,
    path: PathLike | None = None,
    converged_at: Mapping[str, float] | None = None,
) -> Figure:
    """Relative-bias estimate against truth over time (paper Figs. 3, 6, 7).

    A grid with one row per component (range in m, azimuth in deg,
    elevation in deg when any sensor has it, range gain in ppm and clock offset
    in s when a sensor estimates them) and one column per non-reference
    sensor.  As in the paper the estimate is blue and the truth red; the
    estimate's ±2σ band (from the history's ``sigma_*``) is shaded; with
    ``sigma_bound`` the dashed red lines are truth ± 2·sqrt(CRLB(t)); with
    ``converged_at`` a grey vertical line marks each sensor's convergence
    time.  A 2-D sensor's elevation panel is left out.

    **Y-range.**  The first estimates can be far off and would flatten the
    convergence detail, so each panel's y-limits are set to the truth's range
    ± 1.15·max(5·final σ, max |estimate − truth| over the last 80 % of the
    run); estimates outside are drawn as small triangles on the panel's edge
    ("off-scale").

    Parameters
    ----------
    history : DataFrame
        Contract history schema: ``time`` (s), ``sensor``, ``range`` (m),
        ``azimuth`` (deg), ``elevation`` (deg or NaN), ``sigma_range``,
        ``sigma_azimuth``, ``sigma_elevation`` (1σ, same units).
    truth : dict or DataFrame
        Constant truth ``{sensor: {"range": v, "azimuth": v, "elevation": v or
        None}}``, or a time-varying truth in the history schema (``sigma_*``
        columns not needed).
    sigma_bound : DataFrame, optional
        Columns ``time, sensor, range, azimuth, elevation`` holding sqrt(CRLB(t))
        (m, deg, deg).
    title : str, optional
        The run shown (e.g. scenario, seed, estimator), after the figure's own heading.
    path : path-like, optional
        Write the figure there as PNG.
    converged_at : dict, optional
        ``{sensor: time (s)}``, same time base as ``history``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    hist = history.copy()
    hist["sensor"] = hist["sensor"].astype(str)
    hist = hist.sort_values(["sensor", "time"], kind="stable")
    sensors = list(pd.unique(hist["sensor"]))
    if not sensors:
        raise ValueError("history is empty")

    def has(comp: str, frame: pd.DataFrame) -> bool:
        return comp in frame.columns and bool(
            np.isfinite(pd.to_numeric(frame[comp], errors="coerce")).any()
        )

    # the polar offsets, then range gain and clock offset where estimated (history names)
    comps = [c for c in (*COMPONENTS, "range_gain", "time_bias") if has(c, hist)]
    ncol = len(sensors)
    fig = new_figure(max(7.5, 4.6 * ncol), 2.4 * len(comps) + 1.3)
    grid = fig.subplots(len(comps), ncol, squeeze=False, sharex="col")
    bound = None
    if sigma_bound is not None:
        bound = sigma_bound.copy()
        bound["sensor"] = bound["sensor"].astype(str)
        bound = bound.sort_values(["sensor", "time"], kind="stable")
    conv = {
        str(k): float(v)
        for k, v in (converged_at or {}).items()
        if v is not None and np.isfinite(float(v))
    }
    t0 = time_origin(hist["time"])
    conv = {k: v - t0 for k, v in conv.items()}

    for j, s in enumerate(sensors):
        h = hist[hist["sensor"] == s]
        t = h["time"].to_numpy(dtype=float) - t0
        col_title = f"sensor {s}"
        if s in conv:
            col_title += f": within 2√CRLB from {conv[s]:.3g} s"
        grid[0, j].set_title(col_title, fontsize="medium")
        for i, comp in enumerate(comps):
            ax = grid[i, j]
            unit = UNITS[comp]
            est = pd.to_numeric(h[comp], errors="coerce").to_numpy(dtype=float)
            if not np.isfinite(est).any():  # 2-D sensor: no elevation
                ax.set_axis_off()
                ax.text(
                    0.5,
                    0.5,
                    f"{s}: 2-D radar\n(no {comp})",
                    ha="center",
                    va="center",
                    transform=ax.transAxes,
                    color="0.4",
                )
                ax.set_xlabel("time (s)")
                ax.set_ylabel(f"{LABELS.get(comp, comp)} bias ({unit})")
                continue
            sig_col = f"sigma_{comp}"
            sig = (
                pd.to_numeric(h[sig_col], errors="coerce").to_numpy(dtype=float)
                if sig_col in h.columns
                else np.full(t.shape, np.nan)
            )
            if comp == "azimuth":
                est = wrap_deg(est)
            if np.isfinite(sig).any():
                ax.fill_between(
                    t,
                    est - 2 * sig,
                    est + 2 * sig,
                    color=ESTIMATE_COLOR,
                    alpha=0.18,
                    lw=0,
                    label="estimate ± 2σ",
                )
            ax.plot(t, est, color=ESTIMATE_COLOR, lw=1.4, label="estimate")

            tt, tv = _truth_series(truth, s, comp)
            if tt is not None:
                tt = tt - t0
            truth_t = np.full(t.shape, np.nan)
            truth_all = np.array([np.nan])
            if tv is not None:
                if comp == "azimuth":
                    tv = wrap_deg(tv)
                truth_t = _truth_at(tt, tv, t)
                if tt is None:
                    ax.axhline(tv[0], color=TRUTH_COLOR, lw=1.4, label="truth")
                    truth_all = tv
                else:
                    ax.plot(tt, tv, color=TRUTH_COLOR, lw=1.4, label="truth")
                    # truth range over the plotted time span only
                    span = (tt >= np.nanmin(t)) & (tt <= np.nanmax(t))
                    truth_all = np.concatenate([tv[span], truth_t])

                if bound is not None and comp in bound.columns:
                    b = bound[bound["sensor"] == s]
                    bt = b["time"].to_numpy(dtype=float) - t0
                    bv = pd.to_numeric(b[comp], errors="coerce").to_numpy(dtype=float)
                    if np.isfinite(bv).any():
                        centre = _truth_at(tt, tv, bt)
                        ax.plot(
                            bt,
                            centre + 2 * bv,
                            color=TRUTH_COLOR,
                            lw=1.0,
                            ls="--",
                            label="truth ± 2√CRLB",
                        )
                        ax.plot(bt, centre - 2 * bv, color=TRUTH_COLOR, lw=1.0, ls="--")
            if s in conv:
                ax.axvline(conv[s], color="0.35", lw=1.0, ls="-.", label="convergence time")

            if np.isfinite(truth_t).all():
                lim = _bias_ylim(t, est, sig, truth_t, truth_all)
            else:  # no truth: centre on the final estimate
                fin = est[np.isfinite(est)]
                lim = _bias_ylim(t, est, sig, np.full(t.shape, fin[-1]), fin[-1:])
            if lim is not None:
                ax.set_ylim(*lim)
                _mark_off_scale(ax, t, est, lim)
            ax.set_ylabel(f"{LABELS.get(comp, comp)} bias ({unit})")
            ax.grid(True, alpha=0.3)
            plain_time_axis(ax)
        label_time(grid[:, j], time_label(t0))

    handles, labels = unique_handles(fig.axes)
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 3 * ncol))
    suptitle(fig, "Relative-bias estimate vs truth", title)
    return finish(fig, path)


def _mark_off_scale(ax, t: Array, est: Array, lim: tuple[float, float]) -> None:
    lo, hi = lim
    above = est > hi
    below = est < lo
    if not (above.any() or below.any()):
        return
    pad = 0.015 * (hi - lo)
    kw = dict(ls="none", ms=4, color=ESTIMATE_COLOR, alpha=0.6, clip_on=False)
    label = "estimate off-scale"
    if above.any():
        ax.plot(t[above], np.full(above.sum(), hi - pad), "^", label=label, **kw)
        label = "_"
    if below.any():
        ax.plot(t[below], np.full(below.sum(), lo + pad), "v", label=label, **kw)


# --------------------------------------------------------------------------- Fig. 4


def _running_mean(t: Array, v: Array, window: float) -> Array:
    """Centred running mean over ``window`` seconds (t sorted), NaN-aware, O(n)."""
    ok = np.isfinite(v)
    cs = np.concatenate([[0.0], np.cumsum(np.where(ok, v, 0.0))])
    cn = np.concatenate([[0], np.cumsum(ok)])
    lo = np.searchsorted(t, t - window / 2, side="left")
    hi = np.searchsorted(t, t + window / 2, side="right")
    n = cn[hi] - cn[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (cs[hi] - cs[lo]) / np.maximum(n, 1), np.nan)


def fig_fused_errors(
    time_a: ArrayLike,
    err_a: ArrayLike,
    time_b: ArrayLike,
    err_b: ArrayLike,
    labels: tuple[str, str] = ("μ-DECA (compensated, weighted)",
                               "dynamic weighted fusion (paper ref. 30)"),
    dropout_time: float | Sequence[float] | None = None,
    title: str | None = None,
    path: PathLike | None = None,
    window: float | None = None,
) -> Figure:
    """Fused-plot error over time, μ-DECA against the baseline (paper Fig. 4).

    Three panels (east, north, up error in m); in each, the fused-plot errors
    of both methods as small dots and their centred running mean over
    ``window`` seconds as a line (computed with cumulative sums, O(n)).  As in
    the paper the baseline [30] is blue and μ-DECA red.  The legend gives each
    method's overall mean and standard deviation per axis.  An optional
    vertical line marks a radar dropout (paper eq. 2: the uncompensated fused
    systematic error jumps when the set of radars changes).

    Parameters
    ----------
    time_a, time_b : array_like, shape (F,)
        Fused-plot times (s) of method a (μ-DECA) and method b (baseline).
    err_a, err_b : array_like, shape (F, 3)
        Fused minus true position in the common frame, east/north/up (m).
    labels : (str, str)
        Legend names of methods a and b.
    dropout_time : float or sequence of float, optional
        Time(s) (s) at which a radar drops out.
    title : str, optional
        The run shown (e.g. scenario, seed, estimator), after the figure's own heading.
    path : path-like, optional
        Write the figure there as PNG.
    window : float, optional
        Running-mean window (s).  Default 2 s, widened to 1/200 of the time
        span for long runs (over 400 s) so the mean line stays readable; the
        window used is named in the title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    series = []
    for tm, er, lab, col in (
        (time_a, err_a, labels[0], MUDECA_COLOR),
        (time_b, err_b, labels[1], BASELINE_COLOR),
    ):
        tm = np.asarray(tm, dtype=float).ravel()
        er = np.asarray(er, dtype=float).reshape(-1, 3)
        if tm.shape[0] != er.shape[0]:
            raise ValueError(f"{lab}: {tm.shape[0]} times but {er.shape[0]} errors")
        order = np.argsort(tm, kind="stable")
        series.append((tm[order], er[order], lab, col))
    # baseline first so μ-DECA is drawn on top
    series = series[::-1]

    drops = (
        []
        if dropout_time is None
        else [float(dropout_time)]
        if np.isscalar(dropout_time)
        else [float(x) for x in dropout_time]  # type: ignore[union-attr]
    )
    t0 = time_origin(*(ser[0] for ser in series), drops)
    series = [(tm - t0, er, lab, col) for tm, er, lab, col in series]
    drops = [d - t0 for d in drops]
    if window is None:
        span = max((float(np.ptp(ser[0])) for ser in series if ser[0].size), default=0.0)
        window = max(2.0, float(f"{span / 200.0:.2g}"))
    fig = new_figure(11.0, 8.2)
    axes = fig.subplots(3, 1, sharex=True)
    for k, (ax, name) in enumerate(zip(axes, ("east", "north", "up"), strict=True)):
        allv = []
        handles, names = [], []
        for tm, er, lab, col in series:
            v = er[:, k]
            allv.append(v)
            pts = ax.plot(
                tm, v, ".", ms=1.8, alpha=point_alpha(v.size), color=col, rasterized=True
            )[0]
            line = ax.plot(
                tm, _running_mean(tm, v, window), color=col, lw=1.6, zorder=3, path_effects=halo()
            )[0]
            fin = v[np.isfinite(v)]
            m = float(np.mean(fin)) if fin.size else np.nan
            s = float(np.std(fin)) if fin.size else np.nan
            # legend lists μ-DECA first although it is drawn last (on top)
            handles.insert(0, (pts, line))
            names.insert(0, f"{lab}\nmean {fmt(m)} m, std {fmt(s, False)} m")
        for d in drops:
            ln = ax.axvline(d, color="0.2", lw=1.2, ls="--")
        if drops:
            handles.append(ln)
            names.append("radar dropout")
        ax.axhline(0.0, color="0.3", lw=0.6, ls=":")
        ax.set_ylabel(f"{name} error (m)")
        ax.grid(True, alpha=0.3)
        ax.legend(
            handles,
            names,
            handler_map={tuple: HandlerTuple(ndivide=None)},
            loc="center left",
            bbox_to_anchor=(1.01, 0.5),
            fontsize="small",
        )
        _clip_to_quantiles(ax, np.concatenate(allv))
    label_time(axes, time_label(t0))
    plain_time_axis(axes[-1])
    suptitle(
        fig,
        f"Fused-plot error (dots: plots; lines: {window:g} s running mean)",
        title,
    )
    return finish(fig, path)


# --------------------------------------------------------------------------- Fig. 5


def fig_range_error_pdfs(
    samples: Mapping[str, ArrayLike],
    title: str | None = None,
    path: PathLike | None = None,
    colors: Mapping[str, str] | None = None,
    max_points: int = 20_000,
) -> Figure:
    """Probability densities of range errors (paper Fig. 5).

    One Gaussian kernel density estimate per series (e.g. ``"radar 1"``,
    ``"radar 2"``, ``"radar 1 compensated"``, ``"fused"``), each with a dashed
    vertical line at its mean and ``mean ± std`` in the legend.  A series with
    more than ``max_points`` finite values is thinned to ``max_points`` by a
    fixed stride (deterministic) before the KDE; its mean and std use all the
    values.  A series with fewer than 2 distinct values is drawn as a
    histogram density instead.

    Parameters
    ----------
    samples : mapping of str to array_like
        Range errors (m) per series, in legend order.
    title : str, optional
        The run shown (e.g. scenario, seed, estimator), after the figure's own heading.
    path : path-like, optional
        Write the figure there as PNG.
    colors : mapping, optional
        ``{series: colour}`` overriding :func:`sensor_colors`.
    max_points : int
        KDE sample cap per series.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from scipy.stats import gaussian_kde

    data = {str(k): np.asarray(v, dtype=float).ravel() for k, v in samples.items()}
    data = {k: v[np.isfinite(v)] for k, v in data.items()}
    if not data:
        raise ValueError("no series given")
    cmap = colors_for(list(data), colors)
    nonempty = [v for v in data.values() if v.size]
    if not nonempty:
        raise ValueError("no finite samples")
    lo = min(float(np.quantile(v, 0.002)) for v in nonempty)
    hi = max(float(np.quantile(v, 0.998)) for v in nonempty)
    if hi <= lo:
        lo, hi = lo - 1.0, hi + 1.0
    pad = 0.1 * (hi - lo)
    grid = np.linspace(lo - pad, hi + pad, 600)

    fig = new_figure(10.0, 4.8)
    ax = fig.subplots()
    for name, v in data.items():
        col = cmap[name]
        if v.size == 0:
            continue
        mean, std = float(np.mean(v)), float(np.std(v))
        label = f"{name}: mean {fmt(mean)} m, std {fmt(std, False)} m"
        sub = v[:: int(np.ceil(v.size / max_points))] if v.size > max_points else v
        if sub.size >= 2 and np.ptp(sub) > 0:
            dens = gaussian_kde(sub)(grid)
            ax.plot(grid, dens, color=col, lw=1.8, label=label)
            ax.fill_between(grid, dens, color=col, alpha=0.08, lw=0)
        else:
            ax.hist(v, bins=20, density=True, color=col, alpha=0.4, label=label)
        ax.axvline(mean, color=col, lw=1.1, ls="--")
    ax.set_xlim(grid[0], grid[-1])
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("range error (m)")
    ax.set_ylabel("density (1/m)")
    ax.grid(True, alpha=0.3)
    ax.legend(
        loc="center left",
        bbox_to_anchor=(1.01, 0.5),
        fontsize="small",
        title="dashed: mean",
    )
    suptitle(fig, "Range-error probability density", title)
    return finish(fig, path)


