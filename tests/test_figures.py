"""Paper figure types (scenarios/figures.py): PNGs, axes, unit labels, legends."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from mudeca.scenarios import figures as F
from mudeca.scenarios.figures import paper as paper_figures

UNIT = re.compile(r"\([^)]+\)")
RNG_SEED = 7


def _check_file(path: Path) -> None:
    assert path.exists()
    assert path.stat().st_size > 10_000  # a real image, not an empty canvas
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _active_axes(fig: Figure) -> list:
    return [ax for ax in fig.axes if ax.axison]


def _check_labels(fig: Figure, categorical_x: bool = False) -> None:
    for ax in _active_axes(fig):
        x, y = ax.get_xlabel(), ax.get_ylabel()
        assert x, "missing x label"
        assert y, "missing y label"
        if not categorical_x:
            assert UNIT.search(x), x
        assert UNIT.search(y) or "density" in y, y


def _legend_texts(fig: Figure, ax=None) -> list[str]:
    legends = [ax.get_legend()] if ax is not None else [a.get_legend() for a in fig.axes]
    legends = [lg for lg in legends if lg is not None] + list(fig.legends)
    return [t.get_text() for lg in legends for t in lg.get_texts()]


# --------------------------------------------------------------------------- inputs


def _errors(three_d: bool = True, n: int = 300) -> pd.DataFrame:
    rng = np.random.default_rng(RNG_SEED)
    t = np.arange(n) * 0.1
    parts = []
    for s, (mr, ma, me) in {"R1": (20.0, 0.2, -0.1), "R2": (-5.0, -0.1, 0.1)}.items():
        parts.append(
            pd.DataFrame(
                {
                    "time": t,
                    "sensor": s,
                    "range": mr + 10 * rng.standard_normal(n),
                    "azimuth": ma + 0.1 * rng.standard_normal(n),
                    "elevation": (me + 0.1 * rng.standard_normal(n)) if three_d else np.nan,
                }
            )
        )
    return pd.concat(parts, ignore_index=True)


TRUTH = {"R2": {"range": -25.0, "azimuth": -0.3, "elevation": 0.2}}


def _history(sensor: str = "R2", three_d: bool = True, n: int = 200) -> pd.DataFrame:
    rng = np.random.default_rng(RNG_SEED)
    t = 0.1 * np.arange(1, n + 1)
    tr = TRUTH["R2"]
    out = {"time": t, "sensor": sensor}
    for c, s0 in (("range", 20.0), ("azimuth", 0.2), ("elevation", 0.2)):
        if c == "elevation" and not three_d:
            out[c] = np.nan
            out[f"sigma_{c}"] = np.nan
            continue
        noise = np.cumsum(s0 * rng.standard_normal(n)) / np.arange(1, n + 1)
        out[c] = tr[c] + noise + 30 * s0 * np.exp(-t)  # far off at the start
        out[f"sigma_{c}"] = s0 / np.sqrt(np.arange(1, n + 1))
    return pd.DataFrame(out)


def _bound(sensor: str = "R2", n: int = 200) -> pd.DataFrame:
    k = np.arange(1, n + 1)
    return pd.DataFrame(
        {
            "time": 0.1 * k,
            "sensor": sensor,
            "range": 18 / np.sqrt(k),
            "azimuth": 0.18 / np.sqrt(k),
            "elevation": 0.18 / np.sqrt(k),
        }
    )


# --------------------------------------------------------------------------- Fig. 2


def test_measurement_errors_3d(tmp_path: Path) -> None:
    path = tmp_path / "errors.png"
    fig = F.fig_measurement_errors(_errors(), title="unit", path=path)
    _check_file(path)
    assert len(fig.axes) == 3
    _check_labels(fig)
    assert "unit" in fig.get_suptitle()
    for ax in fig.axes:
        texts = _legend_texts(fig, ax)
        assert len(texts) == 2 and all("mean" in t for t in texts)
    # mean value in the legend: R1 range mean is about +20 m
    r1 = [t for t in _legend_texts(fig, fig.axes[0]) if t.startswith("R1")][0]
    assert abs(float(re.search(r"mean ([+-][\d.]+)", r1).group(1)) - 20.0) < 3.0


def test_measurement_errors_2d_drops_elevation(tmp_path: Path) -> None:
    path = tmp_path / "errors2d.png"
    fig = F.fig_measurement_errors(_errors(three_d=False), path=path)
    _check_file(path)
    assert len(fig.axes) == 2
    assert [ax.get_ylabel() for ax in fig.axes] == ["range error (m)", "azimuth error (deg)"]


def test_sensor_colours_consistent() -> None:
    errs = F.fig_measurement_errors(_errors())
    # the mean line of R2 has R2's colour, which is also "radar 2"'s colour in Fig. 5
    line = [ln for ln in errs.axes[0].get_lines() if ln.get_label().startswith("R2")][0]
    cmap = F.sensor_colors(["radar 1", "radar 2", "radar 1 compensated", "fused"])
    assert line.get_color() == cmap["radar 2"] == F.sensor_colors(["R2"])["R2"]
    assert len(set(cmap.values())) == 4
    assert F.sensor_colors(["PSR", "SSR"]) == F.sensor_colors(["PSR", "SSR"])
    assert len(set(F.sensor_colors([f"X{i}" for i in range(12)]).values())) == 10


# --------------------------------------------------------------------------- Figs. 3, 6, 7


def test_bias_estimates_constant_truth(tmp_path: Path) -> None:
    path = tmp_path / "bias.png"
    fig = F.fig_bias_estimates(
        _history(), TRUTH, sigma_bound=_bound(), title="unit", path=path, converged_at={"R2": 2.5}
    )
    _check_file(path)
    assert len(fig.axes) == 3
    _check_labels(fig)
    texts = _legend_texts(fig)
    for want in ("estimate", "truth", "estimate ± 2σ", "truth ± 2√CRLB", "convergence time"):
        assert want in texts
    assert "2.5 s" in fig.axes[0].get_title()
    # y-limits clip the far-off start but keep the truth and the late estimates
    hist = _history()
    for ax, comp in zip(fig.axes, ("range", "azimuth", "elevation"), strict=True):
        lo, hi = ax.get_ylim()
        assert lo < TRUTH["R2"][comp] < hi
        assert hist[comp].iloc[0] > hi  # the first estimate is off-scale
        late = hist[comp].to_numpy()[40:]
        assert np.all((late > lo) & (late < hi))


def test_bias_estimates_time_varying_truth_and_2d(tmp_path: Path) -> None:
    h = pd.concat([_history("R2"), _history("R3", three_d=False)], ignore_index=True)
    tt = np.arange(0.0, 21.0, 1.0)
    truth = pd.concat(
        [
            pd.DataFrame(
                {
                    "time": tt,
                    "sensor": "R2",
                    "range": -25 + 0.1 * tt,
                    "azimuth": -0.3,
                    "elevation": 0.2,
                }
            ),
            pd.DataFrame(
                {"time": tt, "sensor": "R3", "range": -25.0, "azimuth": -0.3, "elevation": np.nan}
            ),
        ]
    )
    path = tmp_path / "bias_tv.png"
    fig = F.fig_bias_estimates(h, truth, sigma_bound=_bound(), path=path)
    _check_file(path)
    assert len(fig.axes) == 6  # 3 components x 2 sensors
    assert len(_active_axes(fig)) == 5  # R3 is 2-D: no elevation panel
    _check_labels(fig)
    # the time-varying truth is drawn as a curve, not a constant line
    truth_lines = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == "truth"]
    assert len(truth_lines) == 1 and np.ptp(truth_lines[0].get_ydata()) > 1.0


def test_bias_estimates_all_2d_drops_elevation_row() -> None:
    fig = F.fig_bias_estimates(
        _history(three_d=False), {"R2": {"range": -25.0, "azimuth": -0.3, "elevation": None}}
    )
    assert len(fig.axes) == 2
    _check_labels(fig)


# --------------------------------------------------------------------------- Fig. 4


def test_fused_errors(tmp_path: Path) -> None:
    rng = np.random.default_rng(RNG_SEED)
    t = np.arange(0, 30, 0.1)
    ea = rng.standard_normal((t.size, 3)) * 5
    eb = rng.standard_normal((t.size, 3)) * 6 + [10, -5, 2]
    path = tmp_path / "fused.png"
    fig = F.fig_fused_errors(t, ea, t[::-1], eb[::-1], dropout_time=15.0, title="u", path=path)
    _check_file(path)
    assert len(fig.axes) == 3
    _check_labels(fig)
    for ax in fig.axes:
        texts = _legend_texts(fig, ax)
        assert len(texts) == 3 and texts[0].startswith("μ-DECA") and texts[2] == "radar dropout"
    # running mean: O(n), centred, NaN-aware
    tm = np.arange(10.0)
    v = np.arange(10.0)
    v[5] = np.nan
    rm = paper_figures._running_mean(tm, v, 2.0)
    assert rm[0] == pytest.approx(0.5) and rm[4] == pytest.approx(3.5)
    assert rm[5] == pytest.approx(5.0)


def test_fused_errors_shape_mismatch() -> None:
    with pytest.raises(ValueError, match="times"):
        F.fig_fused_errors(np.arange(3.0), np.zeros((4, 3)), np.arange(3.0), np.zeros((3, 3)))


# --------------------------------------------------------------------------- Fig. 5


def test_range_error_pdfs(tmp_path: Path) -> None:
    rng = np.random.default_rng(RNG_SEED)
    samples = {
        "radar 1": rng.normal(20, 10, 30_000),  # above the KDE cap: thinned
        "radar 2": rng.normal(-5, 8, 2000),
        "radar 1 compensated": rng.normal(-5, 10, 2000),
        "fused": rng.normal(-5, 6, 2000),
        "constant": np.full(10, 3.0),  # degenerate: histogram fallback
    }
    path = tmp_path / "pdfs.png"
    fig = F.fig_range_error_pdfs(samples, title="u", path=path)
    _check_file(path)
    assert len(fig.axes) == 1
    _check_labels(fig)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "range error (m)" and ax.get_ylabel() == "density (1/m)"
    texts = _legend_texts(fig, ax)
    assert len(texts) == 5 and all("mean" in t and "std" in t for t in texts)
    # each KDE integrates to about one over the drawn range
    for ln in ax.get_lines()[:1]:
        x, y = ln.get_xdata(), ln.get_ydata()
        assert np.trapezoid(y, x) == pytest.approx(1.0, abs=0.02)


# --------------------------------------------------------------------------- Monte Carlo


def test_rmse_vs_bound(tmp_path: Path) -> None:
    t = np.linspace(1, 60, 60)
    path = tmp_path / "rmse.png"
    fig = F.fig_rmse_vs_bound(
        t,
        {"ls": 11 / np.sqrt(t), "ekf": 13 / np.sqrt(t)},
        10 / np.sqrt(t),
        "range",
        "m",
        title="u",
        path=path,
    )
    _check_file(path)
    assert len(fig.axes) == 1
    _check_labels(fig)
    assert fig.axes[0].get_yscale() == "log"
    assert len(_legend_texts(fig)) == 3


def test_estimate_spread(tmp_path: Path) -> None:
    rng = np.random.default_rng(RNG_SEED)
    est = {"ls": rng.normal(-25, 1.2, 100), "ekf": rng.normal(-24.5, 1.5, 100)}
    path = tmp_path / "spread.png"
    fig = F.fig_estimate_spread(est, -25.0, 1.0, "azimuth", "deg", title="u", path=path)
    _check_file(path)
    assert len(fig.axes) == 1
    _check_labels(fig, categorical_x=True)
    assert "(deg)" in fig.axes[0].get_ylabel()
    assert len(_legend_texts(fig)) == 2
    assert "RMSE" in fig.axes[0].get_xticklabels()[0].get_text()


def test_nis_vs_time_marks_bins_outside(tmp_path: Path) -> None:
    t = np.arange(30.0)
    nis = np.full(30, 2.9)
    nis[[4, 17]] = [2.5, 3.4]
    bins = pd.DataFrame({"time": t, "n": 500, "nis": nis, "expected": 2.894,
                         "lo": 2.79, "hi": 3.0})
    bins["inside"] = (bins.nis >= bins.lo) & (bins.nis <= bins.hi)
    path = tmp_path / "nis.png"
    fig = F.fig_nis_vs_time(bins, "ekf", title="u", path=path)
    _check_file(path)
    _check_labels(fig)
    texts = _legend_texts(fig)
    assert len(texts) == 4 and any("2 of 30 bins" in x for x in texts)
    with pytest.raises(ValueError, match="inside"):
        F.fig_nis_vs_time(bins.drop(columns="inside"), "ekf")


# --------------------------------------------------------------------------- pyplot state


def test_no_open_figures_left(tmp_path: Path) -> None:
    before = plt.get_fignums()
    F.fig_measurement_errors(_errors(), path=tmp_path / "a.png")
    F.fig_bias_estimates(_history(), TRUTH, path=tmp_path / "b.png")
    F.fig_range_error_pdfs({"a": np.arange(50.0)}, path=tmp_path / "c.png")
    assert plt.get_fignums() == before


def test_epoch_times_are_shown_relative() -> None:
    t0 = 1.7e9
    h = _history()
    h["time"] += t0
    b = _bound()
    b["time"] += t0
    fig = F.fig_bias_estimates(h, TRUTH, sigma_bound=b, converged_at={"R2": t0 + 2.5})
    ax = fig.axes[-1]
    assert "since t = 1700000000 s" in ax.get_xlabel()
    assert ax.get_xlim()[1] < 100.0
    assert "2.5 s" in fig.axes[0].get_title()
    t = t0 + np.arange(0.0, 1000.0, 1.0)
    e = np.zeros((t.size, 3))
    fused = F.fig_fused_errors(t, e, t, e, dropout_time=t0 + 500)
    assert "since t =" in fused.axes[-1].get_xlabel()
    assert "5 s running mean" in fused.get_suptitle()  # long run: window = span / 200
