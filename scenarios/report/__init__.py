"""mudeca.scenarios.report: a registration report that needs no truth (``--report DIR``).

One self-contained HTML page, ``DIR/index.html``, with its figures embedded,
that a user without truth can judge a registration by:

====================  ==============================================================
module                job
====================  ==============================================================
:mod:`.residuals`     residuals between each radar and the reference, per plot
:mod:`.nis`           track-filter NIS of the compensated plots (re-filtered)
:mod:`.figures`       the report's figures (estimate, residual maps, plan view, NIS)
:mod:`.page`          the page: summary table, sections, embedding, atomic write
====================  ==============================================================
"""

from mudeca.scenarios.report.page import (
    PAGE_NAME,
    SECTIONS,
    ReportInputs,
    build_report,
    check_report_dir,
    render,
)

__all__ = ["PAGE_NAME", "SECTIONS", "ReportInputs", "build_report", "check_report_dir",
           "render"]
