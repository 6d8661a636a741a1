"""Figure style shared by every figure: palette, radar colours, axes helpers, saving.

Figures are built on :class:`~matplotlib.figure.Figure` with an Agg canvas, never
through ``pyplot``, so nothing touches the global backend; saved PNGs are 120 dpi.
"""


from __future__ import annotations

import os
import re
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib import patheffects
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter
from numpy.typing import ArrayLike, NDArray

from mudeca.bias.relative import HISTORY_COLUMN
from mudeca.scenarios.io.checks import atomic_output
from mudeca.tracker.sensors import BIAS_UNITS

Array = NDArray[np.float64]
PathLike = str | os.PathLike[str]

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

COMPONENTS = ("range", "azimuth", "elevation")
#: Units of the history columns (the clock offset's column is ``time_bias``).
UNITS = {HISTORY_COLUMN.get(c, c): u for c, u in BIAS_UNITS.items()}
TRAILING_INT = re.compile(r"^\D*?(\d+)$")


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
        m = TRAILING_INT.match(str(name))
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


def new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def finish(fig: Figure, path: PathLike | None) -> Figure:
    """Save ``fig`` as a PNG at ``path`` (atomically: complete or not there), return it."""
    if path is not None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(p) as tmp:
            fig.savefig(tmp, dpi=DPI, format="png")
    return fig


def suptitle(fig: Figure, what: str, title: str | None) -> None:
    fig.suptitle(f"{what} — {title}" if title else what, fontsize="large")


def fmt(v: float, signed: bool = True) -> str:
    """Three significant figures, sign shown when ``signed``."""
    if not np.isfinite(v):
        return "n/a"
    return f"{v:+.3g}" if signed else f"{v:.3g}"


def time_origin(*times: ArrayLike) -> float:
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


def time_label(t0: float) -> str:
    return "time (s)" if t0 == 0.0 else f"time (s) since t = {t0:.0f} s"


def point_alpha(n: int) -> float:
    """Dot opacity that keeps dense clouds readable (0.4 for few, 0.06 for ~10^5 dots)."""
    return float(np.clip(20.0 / np.sqrt(max(n, 1)), 0.06, 0.4))


def halo() -> list:
    """White outline so a line stays visible on top of a dense dot cloud."""
    return [patheffects.withStroke(linewidth=3.6, foreground="white")]


def plain_time_axis(ax) -> None:
    """Epoch times as plain numbers (no '+1.7e9' offset text)."""
    ax.ticklabel_format(axis="x", useOffset=False, style="plain")


def label_time(column, label: str = "time (s)") -> None:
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


def colors_for(names: Sequence[str], colors: Mapping[str, str] | None) -> dict[str, str]:
    auto = sensor_colors(list(names))
    if colors:
        auto.update({k: v for k, v in colors.items() if k in auto})
    return auto


def unique_handles(axes) -> tuple[list, list[str]]:
    handles: list = []
    labels: list[str] = []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab and not lab.startswith("_") and lab not in labels:
                handles.append(h)
                labels.append(lab)
    return handles, labels


def plain_log_axis(ax) -> None:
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


