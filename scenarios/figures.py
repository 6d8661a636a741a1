"""The paper's figure types, drawn with matplotlib into PNG files.

Each function reproduces one figure type of the μ-DECA paper
(``paper/mu-deca-paper.md``, section 3.2) from plain numpy / pandas inputs, so
it depends on nothing else in the project:

=============================  ============================================
function                       paper figure
=============================  ============================================
:func:`fig_measurement_errors`  Fig. 2 -- measurement errors of each radar
:func:`fig_bias_estimates`      Figs. 3, 6, 7 -- relative-bias estimate vs truth
:func:`fig_fused_errors`        Fig. 4 -- fused-plot error, μ-DECA vs [30]
:func:`fig_range_error_pdfs`    Fig. 5 -- range-error probability densities
:func:`fig_rmse_vs_bound`       (Monte Carlo) RMSE vs sqrt(CRLB) over time
:func:`fig_estimate_spread`     (Monte Carlo) spread of the final estimates
=============================  ============================================

Every function returns the :class:`matplotlib.figure.Figure`; when ``path`` is
given it also writes a PNG (120 dpi).  Figures are built with
:class:`~matplotlib.figure.Figure` and an Agg canvas directly, never through
``pyplot``: nothing touches the global backend or pyplot's figure manager, so
interactive users are unaffected and no figure is left open (there is nothing
to close -- a saved figure is freed as soon as the caller drops it).

Units at every boundary are metres, seconds and degrees (CONTRACT.md); every
axis label names its unit.  Times are drawn as given, except epoch-like times
(|t| >= 1e5 s), which are drawn relative to their first whole second and
labelled ``time (s) since t = ... s``.  Radars keep one colour across figures (see
:func:`sensor_colors`).
"""

from __future__ import annotations

import os
import re
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib import patheffects
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.legend_handler import HandlerTuple
from matplotlib.ticker import FuncFormatter
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DPI",
    "PALETTE",
    "fig_bias_estimates",
    "fig_estimate_spread",
    "fig_fused_errors",
    "fig_measurement_errors",
    "fig_nis_vs_time",
    "fig_range_error_pdfs",
    "fig_rmse_vs_bound",
    "sensor_colors",
]

Array = NDArray[np.float64]
PathLike = str | os.PathLike[str]

#: Resolution of the saved PNGs.
DPI = 120

#: Colour cycle for radars and series (matplotlib's "tab10").
PALETTE: tuple[str, ...] = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)

#: Paper colours: estimate blue, truth red (Figs. 3, 6, 7); in Fig. 4 the
#: baseline [30] is blue and μ-DECA red.
ESTIMATE_COLOR = "#1f4fbf"
TRUTH_COLOR = "#d62728"
BASELINE_COLOR = "#1f77b4"
MUDECA_COLOR = "#d62728"

_COMPONENTS = ("range", "azimuth", "elevation")
_UNITS = {"range": "m", "azimuth": "deg", "elevation": "deg"}
_TRAILING_INT = re.compile(r"^\D*?(\d+)$")


# --------------------------------------------------------------------------- helpers


def sensor_colors(names: Sequence[str]) -> dict[str, str]:
    """Deterministic colour for each radar or series name.

    A name ending in an integer ``n`` after non-digits (``"R1"``, ``"radar 2"``)
    gets ``PALETTE[(n - 1) % 10]``, so ``"R1"`` and ``"radar 1"`` share a colour in
    every figure; the other names take the first unused palette colours in the
    order given (for ``["radar 1", "radar 2", "radar 1 compensated", "fused"]``:
    blue, orange, green, red -- the paper's Fig. 5 uses green for the
    compensated radar and red for the fused plots).

    Pass the *full* sensor list (e.g. ``sorted(sensors)``) and hand the result to
    every figure's ``colors`` argument to keep colours consistent for ids
    without numbers (``"PSR"``, ``"SSR"``).

    Parameters
    ----------
    names : sequence of str

    Returns
    -------
    dict
        ``{name: colour}``.
    """
    out: dict[str, str] = {}
    used: set[str] = set()
    for name in names:
        m = _TRAILING_INT.match(str(name))
        if m and int(m.group(1)) > 0:
            c = PALETTE[(int(m.group(1)) - 1) % len(PALETTE)]
            if c not in used:
                out[name] = c
                used.add(c)
    for name in names:
        if name in out:
            continue
        free = [c for c in PALETTE if c not in used]
        if free:
            c = free[0]
        else:  # more series than colours: stable hash
            c = PALETTE[zlib.crc32(str(name).encode()) % len(PALETTE)]
        out[name] = c
        used.add(c)
    return out


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _finish(fig: Figure, path: PathLike | None) -> Figure:
    if path is not None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, dpi=DPI, format="png")
    return fig


def _suptitle(fig: Figure, what: str, title: str | None) -> None:
    fig.suptitle(f"{what} — {title}" if title else what, fontsize="large")


def _wrap_deg(x: ArrayLike) -> Array:
    """Angle differences to [-180, 180) degrees."""
    return (np.asarray(x, dtype=float) + 180.0) % 360.0 - 180.0


def _fmt(v: float, signed: bool = True) -> str:
    """Three significant figures, sign shown when ``signed``."""
    if not np.isfinite(v):
        return "n/a"
    return f"{v:+.3g}" if signed else f"{v:.3g}"


def _time_origin(*times: ArrayLike) -> float:
    """Origin subtracted from plotted times: 0, or the first whole second of epoch times.

    Times below 1e5 s are drawn as given; larger ones (e.g. Unix epochs) are
    drawn relative to ``floor(min(time))`` so the tick labels stay short.
    """
    finite = [np.asarray(t, dtype=float).ravel() for t in times]
    finite = [t[np.isfinite(t)] for t in finite]
    finite = [t for t in finite if t.size]
    if not finite:
        return 0.0
    lo = min(float(t.min()) for t in finite)
    return 0.0 if abs(lo) < 1e5 else float(np.floor(lo))


def _time_label(t0: float) -> str:
    return "time (s)" if t0 == 0.0 else f"time (s) since t = {t0:.0f} s"


def _point_alpha(n: int) -> float:
    """Dot opacity that keeps dense clouds readable (0.4 for few, 0.06 for ~10^5 dots)."""
    return float(np.clip(20.0 / np.sqrt(max(n, 1)), 0.06, 0.4))


def _halo() -> list:
    """White outline so a line stays visible on top of a dense dot cloud."""
    return [patheffects.withStroke(linewidth=3.6, foreground="white")]


def _plain_time_axis(ax) -> None:
    """Epoch times as plain numbers (no '+1.7e9' offset text)."""
    ax.ticklabel_format(axis="x", useOffset=False, style="plain")


def _label_time(column, label: str = "time (s)") -> None:
    """Label a shared-x column of axes with the time label; only the bottom one is shown.

    The inner panels share the bottom panel's time axis (their tick labels are
    hidden), so their identical label is kept but not drawn.  Panels switched
    off (a 2-D radar's elevation) are skipped.
    """
    shown = [ax for ax in column if ax.axison]
    for ax in shown:
        ax.set_xlabel(label)
        ax.xaxis.label.set_visible(ax is shown[-1])
    if shown:  # the bottom panel may be an empty (2-D) one: show ticks above it
        shown[-1].tick_params(axis="x", labelbottom=True)


def _colors_for(names: Sequence[str], colors: Mapping[str, str] | None) -> dict[str, str]:
    auto = sensor_colors(list(names))
    if colors:
        auto.update({k: v for k, v in colors.items() if k in auto})
    return auto


def _unique_handles(axes) -> tuple[list, list[str]]:
    handles: list = []
    labels: list[str] = []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab and not lab.startswith("_") and lab not in labels:
                handles.append(h)
                labels.append(lab)
    return handles, labels


def _plain_log_axis(ax) -> None:
    """Log y tick labels as plain numbers (0.2, 3, 40 rather than 2x10^-1).

    Minor ticks (2, 3, 5 x 10^k) are labelled only when the axis spans at most
    about one and a half decades, so a long axis stays uncluttered.
    """
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))

    def minor(v: float, _pos: int) -> str:
        lo, hi = ax.get_ylim()
        if lo <= 0 or hi / lo > 10**1.5:
            return ""
        lead = round(v / 10 ** np.floor(np.log10(v)), 6)
        return f"{v:g}" if lead in (2.0, 3.0, 5.0) else ""

    ax.yaxis.set_minor_formatter(FuncFormatter(minor))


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
        Scenario name, shown in the figure title.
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
        for c in _COMPONENTS
        if c in df.columns and np.isfinite(pd.to_numeric(df[c], errors="coerce")).any()
    ]
    if not comps:
        raise ValueError("errors has no finite range, azimuth or elevation column")
    sensors = sorted(pd.unique(df["sensor"].astype(str)))
    cmap = _colors_for(sensors, colors)
    fig = _new_figure(11.0, 2.5 * len(comps) + 0.8)
    axes = fig.subplots(len(comps), 1, sharex=True, squeeze=False)[:, 0]
    time = df["time"].to_numpy(dtype=float)
    t0 = _time_origin(time)
    time = time - t0
    sens = df["sensor"].astype(str).to_numpy()
    for ax, comp in zip(axes, comps, strict=True):
        vals = pd.to_numeric(df[comp], errors="coerce").to_numpy(dtype=float)
        if comp == "azimuth":
            vals = _wrap_deg(vals)
        unit = _UNITS[comp]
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
                alpha=_point_alpha(v.size),
                color=cmap[s],
                rasterized=True,
            )
            ax.axhline(
                mean,
                color=cmap[s],
                lw=1.8,
                zorder=4,
                path_effects=_halo(),
                label=f"{s}: mean {_fmt(mean)} {unit}, std {_fmt(std, False)} {unit}",
            )
        ax.axhline(0.0, color="0.3", lw=0.6, ls=":")
        ax.set_ylabel(f"{comp} error ({unit})")
        ax.grid(True, alpha=0.3)
        ax.legend(
            loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small", title="mean line"
        )
        _clip_to_quantiles(ax, vals)
    _label_time(axes, _time_label(t0))
    _plain_time_axis(axes[-1])
    _suptitle(fig, "Measurement errors (measured − true)", title)
    return _finish(fig, path)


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


def fig_bias_estimates(
    history: pd.DataFrame,
    truth: Mapping[str, Mapping[str, float | None]] | pd.DataFrame,
    sigma_bound: pd.DataFrame | None = None,
    title: str | None = None,
    path: PathLike | None = None,
    converged_at: Mapping[str, float] | None = None,
) -> Figure:
    """Relative-bias estimate against truth over time (paper Figs. 3, 6, 7).

    A grid with one row per component (range in m, azimuth in deg, and
    elevation in deg when any sensor has it) and one column per non-reference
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
        Scenario name, shown in the figure title.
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

    comps = [c for c in _COMPONENTS if has(c, hist)]
    ncol = len(sensors)
    fig = _new_figure(max(7.5, 4.6 * ncol), 2.4 * len(comps) + 1.3)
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
    t0 = _time_origin(hist["time"])
    conv = {k: v - t0 for k, v in conv.items()}

    for j, s in enumerate(sensors):
        h = hist[hist["sensor"] == s]
        t = h["time"].to_numpy(dtype=float) - t0
        col_title = f"sensor {s}"
        if s in conv:
            col_title += f" (converged at {conv[s]:.3g} s)"
        grid[0, j].set_title(col_title, fontsize="medium")
        for i, comp in enumerate(comps):
            ax = grid[i, j]
            unit = _UNITS[comp]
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
                ax.set_ylabel(f"{comp} bias ({unit})")
                continue
            sig_col = f"sigma_{comp}"
            sig = (
                pd.to_numeric(h[sig_col], errors="coerce").to_numpy(dtype=float)
                if sig_col in h.columns
                else np.full(t.shape, np.nan)
            )
            if comp == "azimuth":
                est = _wrap_deg(est)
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
                    tv = _wrap_deg(tv)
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
            ax.set_ylabel(f"{comp} bias ({unit})")
            ax.grid(True, alpha=0.3)
            _plain_time_axis(ax)
        _label_time(grid[:, j], _time_label(t0))

    handles, labels = _unique_handles(fig.axes)
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 3 * ncol))
    _suptitle(fig, "Relative-bias estimate vs truth", title)
    return _finish(fig, path)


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
    labels: tuple[str, str] = ("μ-DECA (compensated, weighted)", "dynamic weighted fusion [30]"),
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
        Scenario name, shown in the figure title.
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
    t0 = _time_origin(*(ser[0] for ser in series), drops)
    series = [(tm - t0, er, lab, col) for tm, er, lab, col in series]
    drops = [d - t0 for d in drops]
    if window is None:
        span = max((float(np.ptp(ser[0])) for ser in series if ser[0].size), default=0.0)
        window = max(2.0, float(f"{span / 200.0:.2g}"))
    fig = _new_figure(11.0, 8.2)
    axes = fig.subplots(3, 1, sharex=True)
    for k, (ax, name) in enumerate(zip(axes, ("east", "north", "up"), strict=True)):
        allv = []
        handles, names = [], []
        for tm, er, lab, col in series:
            v = er[:, k]
            allv.append(v)
            pts = ax.plot(
                tm, v, ".", ms=1.8, alpha=_point_alpha(v.size), color=col, rasterized=True
            )[0]
            line = ax.plot(
                tm, _running_mean(tm, v, window), color=col, lw=1.6, zorder=3, path_effects=_halo()
            )[0]
            fin = v[np.isfinite(v)]
            m = float(np.mean(fin)) if fin.size else np.nan
            s = float(np.std(fin)) if fin.size else np.nan
            # legend lists μ-DECA first although it is drawn last (on top)
            handles.insert(0, (pts, line))
            names.insert(0, f"{lab}\nmean {_fmt(m)} m, std {_fmt(s, False)} m")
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
    _label_time(axes, _time_label(t0))
    _plain_time_axis(axes[-1])
    _suptitle(
        fig,
        f"Fused-plot error (dots: plots; lines: {window:g} s running mean)",
        title,
    )
    return _finish(fig, path)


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
        Scenario name, shown in the figure title.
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
    cmap = _colors_for(list(data), colors)
    nonempty = [v for v in data.values() if v.size]
    if not nonempty:
        raise ValueError("no finite samples")
    lo = min(float(np.quantile(v, 0.002)) for v in nonempty)
    hi = max(float(np.quantile(v, 0.998)) for v in nonempty)
    if hi <= lo:
        lo, hi = lo - 1.0, hi + 1.0
    pad = 0.1 * (hi - lo)
    grid = np.linspace(lo - pad, hi + pad, 600)

    fig = _new_figure(10.0, 4.8)
    ax = fig.subplots()
    for name, v in data.items():
        col = cmap[name]
        if v.size == 0:
            continue
        mean, std = float(np.mean(v)), float(np.std(v))
        label = f"{name}: mean {_fmt(mean)} m, std {_fmt(std, False)} m"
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
    _suptitle(fig, "Range-error probability density", title)
    return _finish(fig, path)


# --------------------------------------------------------------------------- Monte Carlo


def fig_rmse_vs_bound(
    time: ArrayLike,
    rmse: Mapping[str, ArrayLike],
    bound: ArrayLike,
    component: str,
    unit: str,
    title: str | None = None,
    path: PathLike | None = None,
) -> Figure:
    """Monte Carlo RMSE of several estimators against time beside sqrt(CRLB(t)).

    The Monte Carlo counterpart of the paper's convergence figures (Figs. 3,
    6, 7): an efficient estimator's RMSE meets the bound.  Log y-axis;
    non-positive values are not drawn.

    Parameters
    ----------
    time : array_like, shape (T,)
        Times (s).
    rmse : mapping of str to array_like, shape (T,)
        RMSE per estimator name, in ``unit``.
    bound : array_like, shape (T,)
        sqrt(CRLB(t)) in ``unit``.
    component : str
        E.g. ``"range"`` or ``"R2 azimuth"``.
    unit : str
        ``"m"`` or ``"deg"``.
    title : str, optional
        Scenario name, shown in the figure title.
    path : path-like, optional
        Write the figure there as PNG.

    Returns
    -------
    matplotlib.figure.Figure
    """
    t = np.asarray(time, dtype=float).ravel()
    b = np.asarray(bound, dtype=float).ravel()
    if b.shape != t.shape:
        raise ValueError(f"bound has {b.size} values for {t.size} times")
    cmap = _colors_for(list(rmse), None)
    t0 = _time_origin(t)
    t = t - t0
    fig = _new_figure(9.0, 4.8)
    ax = fig.subplots()
    for name, r in rmse.items():
        r = np.asarray(r, dtype=float).ravel()
        if r.shape != t.shape:
            raise ValueError(f"{name}: {r.size} RMSE values for {t.size} times")
        ax.plot(t, np.where(r > 0, r, np.nan), color=cmap[name], lw=1.6, label=f"{name} RMSE")
    ax.plot(t, np.where(b > 0, b, np.nan), color="black", lw=1.6, ls="--", label="√CRLB")
    ax.set_yscale("log")
    _plain_log_axis(ax)
    ax.set_xlabel(_time_label(t0))
    ax.set_ylabel(f"{component} RMSE ({unit})")
    ax.grid(True, which="both", alpha=0.3)
    _plain_time_axis(ax)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small")
    _suptitle(fig, f"{component}: RMSE vs Cramér–Rao bound", title)
    return _finish(fig, path)


def fig_estimate_spread(
    estimates: Mapping[str, ArrayLike],
    truth: float,
    bound: float,
    component: str,
    unit: str,
    title: str | None = None,
    path: PathLike | None = None,
) -> Figure:
    """Spread of the final estimates per estimator over Monte Carlo runs.

    Box plot (median, quartiles, 1.5 IQR whiskers) with every run's estimate
    overlaid as a jittered dot (fixed seed), the truth as a solid red line and
    truth ± 2·sqrt(CRLB) as dashed red lines: an efficient, unbiased estimator
    puts about 95 % of its dots between the dashed lines.  Each tick label
    gives the estimator's RMSE about the truth.

    Parameters
    ----------
    estimates : mapping of str to array_like, shape (runs,)
        Final estimate per run, per estimator name, in ``unit``.
    truth : float
        True value, in ``unit``.
    bound : float
        sqrt(CRLB) of the final estimate, in ``unit``.
    component : str
        E.g. ``"range"`` or ``"R2 azimuth"``.
    unit : str
        ``"m"`` or ``"deg"``.
    title : str, optional
        Scenario name, shown in the figure title.
    path : path-like, optional
        Write the figure there as PNG.

    Returns
    -------
    matplotlib.figure.Figure
    """
    names = list(estimates)
    if not names:
        raise ValueError("no estimators given")
    vals = [np.asarray(estimates[n], dtype=float).ravel() for n in names]
    vals = [v[np.isfinite(v)] for v in vals]
    cmap = _colors_for(names, None)
    fig = _new_figure(max(6.0, 1.6 * len(names) + 3.5), 4.8)
    ax = fig.subplots()
    pos = np.arange(1, len(names) + 1)
    ax.boxplot(
        vals,
        positions=pos,
        widths=0.5,
        showfliers=False,
        medianprops={"color": "black"},
        boxprops={"color": "0.3"},
        whiskerprops={"color": "0.3"},
        capprops={"color": "0.3"},
    )
    rng = np.random.default_rng(0)
    for p, n, v in zip(pos, names, vals, strict=True):
        ax.plot(p + rng.uniform(-0.18, 0.18, v.size), v, "o", ms=3, alpha=0.45, color=cmap[n])
    ax.axhline(truth, color=TRUTH_COLOR, lw=1.5, label=f"truth {_fmt(truth)} {unit}")
    if np.isfinite(bound):
        ax.axhline(
            truth + 2 * bound,
            color=TRUTH_COLOR,
            lw=1.0,
            ls="--",
            label=f"truth ± 2√CRLB (√CRLB {_fmt(bound, False)} {unit})",
        )
        ax.axhline(truth - 2 * bound, color=TRUTH_COLOR, lw=1.0, ls="--")
    ticks = []
    for n, v in zip(names, vals, strict=True):
        r = float(np.sqrt(np.mean((v - truth) ** 2))) if v.size else np.nan
        ticks.append(f"{n}\nRMSE {_fmt(r, False)} {unit}\n({v.size} runs)")
    ax.set_xticks(pos, ticks)
    ax.set_xlim(0.4, len(names) + 0.6)
    ax.set_xlabel("estimator")
    ax.set_ylabel(f"final {component} estimate ({unit})")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small")
    _suptitle(fig, f"{component}: final estimates over Monte Carlo runs", title)
    return _finish(fig, path)


def fig_nis_vs_time(
    bins: pd.DataFrame,
    estimator: str,
    title: str | None = None,
    path: PathLike | None = None,
) -> Figure:
    """Monte Carlo NIS of a filter's updates against time, inside its 95 % band or not.

    Bar-Shalom's time-resolved consistency test: in each time bin the NIS
    averaged over every run's updates, beside what a consistent filter shows
    (gated chi-square mean) and its 95 % band; bins outside are marked.  About
    95 % of the bins lie inside for a consistent filter.

    Parameters
    ----------
    bins : pandas.DataFrame
        :func:`scenarios.compare.nis_against_time`: columns ``time``, ``nis``,
        ``expected``, ``lo``, ``hi``, ``inside``.
    estimator : str
        Whose track filters (e.g. ``"ekf"``).
    title : str, optional
        Scenario name, shown in the figure title.
    path : path-like, optional
        Write the figure there as PNG.

    Returns
    -------
    matplotlib.figure.Figure
    """
    for c in ("time", "nis", "expected", "lo", "hi", "inside"):
        if c not in bins:
            raise ValueError(f"fig_nis_vs_time: bins lack column {c!r}")
    t = bins["time"].to_numpy(float)
    fig = _new_figure(9.0, 4.8)
    ax = fig.subplots()
    ax.fill_between(t, bins["lo"], bins["hi"], step="post", color="0.85",
                    label="95 % band (consistent filter)")
    ax.step(t, bins["expected"], where="post", color="black", lw=1.0, ls="--",
            label="consistent filter's mean")
    ax.step(t, bins["nis"], where="post", color=_colors_for([estimator], None)[estimator],
            lw=1.4, label=f"{estimator} mean NIS")
    out = ~bins["inside"].to_numpy(bool)
    ax.plot(t[out], bins["nis"].to_numpy(float)[out], "x", color="crimson",
            label=f"outside the band ({out.sum()} of {out.size} bins)")
    ax.set_xlabel("time from the start (s)")
    ax.set_ylabel("NIS averaged over runs and tracks (dimensionless)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small")
    _suptitle(fig, f"{estimator} track filters: NIS against time", title)
    return _finish(fig, path)
