"""Monte Carlo figures: RMSE against sqrt(CRLB) over time, the spread of the final
estimates, and the track filters' NIS against time with its band.
"""


from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from mudeca.scenarios.figures.style import (
    TRUTH_COLOR,
    PathLike,
    colors_for,
    finish,
    fmt,
    new_figure,
    plain_log_axis,
    plain_time_axis,
    suptitle,
    time_label,
    time_origin,
)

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
        The run shown (e.g. scenario, seed, estimator), after the figure's own heading.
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
    cmap = colors_for(list(rmse), None)
    t0 = time_origin(t)
    t = t - t0
    fig = new_figure(9.0, 4.8)
    ax = fig.subplots()
    for name, r in rmse.items():
        r = np.asarray(r, dtype=float).ravel()
        if r.shape != t.shape:
            raise ValueError(f"{name}: {r.size} RMSE values for {t.size} times")
        ax.plot(t, np.where(r > 0, r, np.nan), color=cmap[name], lw=1.6, label=f"{name} RMSE")
    ax.plot(t, np.where(b > 0, b, np.nan), color="black", lw=1.6, ls="--", label="√CRLB")
    ax.set_yscale("log")
    plain_log_axis(ax)
    ax.set_xlabel(time_label(t0))
    ax.set_ylabel(f"{component} RMSE ({unit})")
    ax.grid(True, which="both", alpha=0.3)
    plain_time_axis(ax)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small")
    suptitle(fig, f"{component}: RMSE vs Cramér–Rao bound", title)
    return finish(fig, path)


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
        The run shown (e.g. scenario, seed, estimator), after the figure's own heading.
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
    cmap = colors_for(names, None)
    fig = new_figure(max(6.0, 1.6 * len(names) + 3.5), 4.8)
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
    ax.axhline(truth, color=TRUTH_COLOR, lw=1.5, label=f"truth {fmt(truth)} {unit}")
    if np.isfinite(bound):
        ax.axhline(
            truth + 2 * bound,
            color=TRUTH_COLOR,
            lw=1.0,
            ls="--",
            label=f"truth ± 2√CRLB (√CRLB {fmt(bound, False)} {unit})",
        )
        ax.axhline(truth - 2 * bound, color=TRUTH_COLOR, lw=1.0, ls="--")
    ticks = []
    for n, v in zip(names, vals, strict=True):
        r = float(np.sqrt(np.mean((v - truth) ** 2))) if v.size else np.nan
        ticks.append(f"{n}\nRMSE {fmt(r, False)} {unit}\n({v.size} runs)")
    ax.set_xticks(pos, ticks)
    ax.set_xlim(0.4, len(names) + 0.6)
    ax.set_xlabel("estimator")
    ax.set_ylabel(f"final {component} estimate ({unit})")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small")
    suptitle(fig, f"{component}: final estimates over Monte Carlo runs", title)
    return finish(fig, path)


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
        :func:`mudeca.scenarios.evaluation.compare.nis_against_time`: columns ``time``, ``nis``,
        ``expected``, ``lo``, ``hi``, ``inside``.
    estimator : str
        Whose track filters (e.g. ``"ekf"``).
    title : str, optional
        The run shown (e.g. scenario, seed, estimator), after the figure's own heading.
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
    fig = new_figure(9.0, 4.8)
    ax = fig.subplots()
    ax.fill_between(t, bins["lo"], bins["hi"], step="post", color="0.85",
                    label="95 % band (consistent filter)")
    ax.step(t, bins["expected"], where="post", color="black", lw=1.0, ls="--",
            label="consistent filter's mean")
    ax.step(t, bins["nis"], where="post", color=colors_for([estimator], None)[estimator],
            lw=1.4, label=f"{estimator} mean NIS")
    out = ~bins["inside"].to_numpy(bool)
    ax.plot(t[out], bins["nis"].to_numpy(float)[out], "x", color="crimson",
            label=f"outside the band ({out.sum()} of {out.size} bins)")
    ax.set_xlabel("time from the start (s)")
    ax.set_ylabel("NIS averaged over runs and tracks (dimensionless)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small")
    suptitle(fig, f"{estimator} track filters: NIS against time", title)
    return finish(fig, path)

