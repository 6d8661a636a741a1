"""mudeca.scenarios.figures: the paper's figure types and the Monte Carlo figures (matplotlib).

Each function draws from plain numpy / pandas inputs:

=============================  ============================================
function                       figure
=============================  ============================================
:func:`fig_measurement_errors`  the paper's Fig. 2 -- measurement errors of each radar
:func:`fig_bias_estimates`      Figs. 3, 6, 7 -- relative-bias estimate vs truth
:func:`fig_fused_errors`        Fig. 4 -- fused-plot error, μ-DECA vs dynamic weighting
:func:`fig_range_error_pdfs`    Fig. 5 -- range-error probability densities
:func:`fig_rmse_vs_bound`       (Monte Carlo) RMSE vs sqrt(CRLB) over time
:func:`fig_estimate_spread`     (Monte Carlo) spread of the final estimates
:func:`fig_nis_vs_time`         (Monte Carlo) track-filter NIS against time
=============================  ============================================

Every function returns the :class:`matplotlib.figure.Figure`; when ``path`` is
given it also writes a PNG (120 dpi).  Nothing goes through ``pyplot``, so the
global backend and pyplot's figure manager are untouched.  Units at every boundary
are metres, seconds and degrees; every axis label names its unit.  Epoch-like times
(|t| >= 1e5 s) are drawn relative to their first whole second.  Radars keep one
colour across figures (:func:`sensor_colors`).
"""

from mudeca.scenarios.figures.montecarlo import (
    fig_estimate_spread,
    fig_nis_vs_time,
    fig_rmse_vs_bound,
)
from mudeca.scenarios.figures.paper import (
    fig_bias_estimates,
    fig_fused_errors,
    fig_measurement_errors,
    fig_range_error_pdfs,
)
from mudeca.scenarios.figures.style import DPI, PALETTE, sensor_colors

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
