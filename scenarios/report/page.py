"""The report page: one self-contained HTML file, ``DIR/index.html``, figures embedded.

:func:`build_report` computes what a user without truth judges a registration
by (residuals between radars, track-filter NIS), draws the figures
(:mod:`mudeca.scenarios.report.figures`), embeds them as base64 PNGs and fills
the page template (the standard library's :class:`string.Template`); no file
beside it, no script, no network: it opens from disk in any browser.
:func:`check_report_dir` validates the folder before any work.
"""

from __future__ import annotations

import datetime as _dt
import html
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from string import Template

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.relative import RelativeBias, history_frame
from mudeca.scenarios.io.checks import check_writable, source_name, write_text
from mudeca.scenarios.io.errors import InputError
from mudeca.scenarios.io.plots import PlotTable
from mudeca.scenarios.report import figures as F
from mudeca.scenarios.report.nis import BURN_IN, TrackNIS, chi2_band, track_nis
from mudeca.scenarios.report.residuals import Residuals, between_radars, residual_summary
from mudeca.tracker.radar_subset import radar_subset
from mudeca.tracker.sensors import (
    BIAS_COMPONENTS,
    BIAS_NAMES,
    BIAS_UNITS,
    COMPONENTS,
    SensorSet,
)

#: Summary-table headings of the components beyond the polar three.
EXTRA_HEAD = {c: BIAS_NAMES[c] for c in ("range_gain", "time")}

PAGE_NAME = "index.html"

#: Rejected rows listed one by one (the rest are counted by reason).
MAX_REJECTED_LISTED = 200

#: Section ids of the page, in order (the tests check every one is there).
SECTIONS = ("summary", "estimate", "residuals", "plan", "nis", "rejected", "warnings")


@dataclass(frozen=True, eq=False)
class ReportInputs:
    """Everything the report shows, from one run of ``estimate`` or ``fuse``.

    Attributes
    ----------
    table : PlotTable
        The plots as read (valid rows in ``table.arrays``, ``table.rejected``).
    sensors : SensorSet
    labels : ndarray of int, shape (N,)
        Track of each valid plot (-1: none).
    z_compensated : ndarray, shape (N, 3)
        Each valid plot compensated (m, rad, rad).
    estimate : RelativeBias
        The final estimate.
    history : list of RelativeBias
        The estimate after every update.
    estimator : str
        The estimator's name.
    command : str
        The command line that was run (shown on the page).
    warnings : list of str
        Warnings of the run (null components and why, input warnings).
    associated_by : str, optional
        The label column with ``--associate-by`` (no association was run).
    """

    table: PlotTable
    sensors: SensorSet
    labels: NDArray[np.int64]
    z_compensated: NDArray[np.float64]
    estimate: RelativeBias
    history: list[RelativeBias]
    estimator: str
    command: str = ""
    warnings: list[str] = field(default_factory=list)
    associated_by: str | None = None


def check_report_dir(directory: str | os.PathLike[str]) -> Path:
    """Fail before any work when ``directory/index.html`` cannot be written.

    The folder may not exist yet (it is created, with its parents, when the page
    is written); then its nearest existing ancestor must be a writable folder.

    Raises
    ------
    InputError
        One line naming the folder.
    """
    d = Path(directory)
    src = source_name(directory)
    if d.exists() and not d.is_dir():
        raise InputError(f"{src}: --report needs a folder, this is a file", path=src)
    if d.is_dir():
        check_writable(d / PAGE_NAME)
        return d
    anc = d.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise InputError(f"{src}: cannot create the folder ({str(anc)!r} is not a folder)",
                         path=src)
    if not os.access(anc, os.W_OK):
        raise InputError(f"{src}: cannot create the folder ({str(anc)!r} is not writable)",
                         path=src)
    return d


def build_report(directory: str | os.PathLike[str], inputs: ReportInputs) -> Path:
    """Compute, draw and write the report page; return the path of ``index.html``.

    Parameters
    ----------
    directory : path-like
        The report folder (created when missing).
    inputs : ReportInputs
    """
    page = render(inputs)
    d = Path(directory)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"{source_name(directory)}: cannot create output directory "
                         f"({err.strerror})") from None
    path = d / PAGE_NAME
    write_text(path, page)
    return path


# --------------------------------------------------------------------------- rendering

_PAGE = Template("""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>$title</title>
<style>
body{font-family:system-ui,sans-serif;max-width:1500px;margin:1em auto;padding:0 1em;
color:#222;line-height:1.4}
h1{font-size:1.5em}h2{border-bottom:1px solid #ccc;margin-top:2em}
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}
th,td{border:1px solid #bbb;padding:.2em .5em;text-align:right}
th{background:#eee}td.l,th.l{text-align:left}
img{max-width:100%;height:auto;display:block;margin:.5em 0}
p.note{color:#444;max-width:60em}code{background:#f3f3f3;padding:0 .2em}
</style></head><body>
<h1>$title</h1>
<p>$meta</p>
<nav>$nav</nav>
$body
<p class="note">Written by mudeca $version on $when. Relative biases follow the paper
DOI 10.12178/1001-0548.2020117 (eqs. 15-17); a bias is measured minus true.</p>
</body></html>
""")

_TITLES = {
    "summary": "Summary",
    "estimate": "Estimate against time",
    "residuals": "Residuals between radars",
    "plan": "Plan view",
    "nis": "Track-filter NIS",
    "rejected": "Rejected rows",
    "warnings": "Warnings",
}

_EXPLAIN = {
    "estimate": "Each radar's relative-bias estimate (against the reference) after every "
                "update, with its ±2σ band. A good registration settles: the band narrows "
                "and the estimate stays inside the band it had earlier. A drift that leaves "
                "its own band is a bias that changes in time (or a wrong model).",
    "residuals": "For each plot of a radar on a track that the reference radar also saw, the "
                 "reference's position at that time (interpolated between its two plots of "
                 "the track that bracket it, at most $gap s apart) is expressed in that "
                 "radar's range, azimuth and elevation and subtracted. Before compensation "
                 "the residuals centre on the relative bias; after a good registration they "
                 "centre on zero with no trend against azimuth or range. A trend that "
                 "remains (a sine in azimuth, a slope in range) is a bias the model does not "
                 "have (e.g. a north-alignment or range-gain error, a clock offset) or a "
                 "site position error; the spread is the two radars' noise.",
    "plan": "Every plot in the common frame seen from above, compensated. Tracks should be "
            "smooth lines with one track per aircraft; many plots without a track, broken "
            "or doubled tracks point at association trouble (gate, clutter, a bias too large "
            "for the prior).",
    "nis": "Each track's compensated plots re-filtered in time order (constant-velocity "
           "model, the radars' stated noise): the normalised innovation squared of every "
           "plot after the first $burn of a track. With consistent plots it follows a "
           "chi-square law with as many degrees of freedom as the radar measures (3, or 2 "
           "for a 2-D radar): the histogram matches the curve, about 95 % lie in the band, "
           "and the mean per time bin stays in its band. NIS well above the band means the "
           "radars disagree by more than their noise (a residual bias, an optimistic noise "
           "figure) or the targets manoeuvre beyond the model; early high values are the "
           "time before the estimate converged.",
}


def _e(x: object) -> str:
    return html.escape(str(x))


def _img(uri: str, alt: str) -> str:
    return f'<img src="{uri}" alt="{_e(alt)}">'


def _table(head: list[str], rows: list[list[str]], left: int = 1) -> str:
    def cell(tag: str, j: int, v: str) -> str:
        return f'<{tag}{" class=l" if j < left else ""}>{v}</{tag}>'
    h = "".join(cell("th", j, _e(v)) for j, v in enumerate(head))
    b = "".join("<tr>" + "".join(cell("td", j, v) for j, v in enumerate(r)) + "</tr>"
                for r in rows)
    return f"<table><tr>{h}</tr>{b}</table>"


def _value(v: float | None, s: float | None, unit: str) -> str:
    if v is None:
        return "null"
    digits = 2 if unit == "m" else 4
    return f"{v:+.{digits}f} ± {s:.{digits}f} {unit}"


def _rejected_by_sensor(table: PlotTable) -> Counter:
    if "sensor" not in table.frame.columns:
        return Counter()
    rows = np.fromiter((r["row"] for r in table.rejected), dtype=np.int64)
    bad = table.frame["sensor"][np.isin(table.line, rows)]  # not the ADS-B rows left out
    return Counter(str(v) for v in bad)


def _summary(inp: ReportInputs) -> str:
    sensors, est = inp.sensors, inp.estimate
    d = est.to_dict(sensors)
    p, lab = inp.table.arrays, inp.labels
    rej = _rejected_by_sensor(inp.table)
    extra = [c for c in BIAS_COMPONENTS[3:]  # range gain, clock offset: where estimated
             if any(c in s.bias_components for s in sensors if not s.reference)]
    rows = []
    for k, s in enumerate(sensors):
        mine = p.sensor == k
        assoc = mine & (lab >= 0)
        notes = []
        if s.reference:
            notes.append("reference: zero by definition")
        if not s.is_3d:
            notes.append("2-D radar: no elevation")
        und = [c for c, j in zip(s.bias_components, s.bias_index, strict=True)
               if not s.reference and not est.determined[k, j]]
        if und:
            notes.append("not determined by the data (rank-deficient geometry): "
                         + ", ".join(und))
        cells = [_e(s.id), str(int(mine.sum())), str(int(assoc.sum())),
                 str(np.unique(lab[assoc]).size), str(rej.pop(s.id, 0))]
        for c in (*COMPONENTS, *extra):
            unit = BIAS_UNITS[c]
            shown = s.components if s.reference else s.bias_components
            cells.append("—" if c not in shown else "0 (reference)" if s.reference
                         else _e(_value(d[s.id][c], d[s.id]["sigma"][c], unit)))
        cells.append(_e("; ".join(notes)))
        rows.append(cells)
    other = sum(rej.values())
    head = ["radar", "plots", "associated", "tracks", "rejected rows", "range",
            "azimuth", "elevation", *(EXTRA_HEAD[c] for c in extra), "notes"]
    out = _table(head, rows)
    n_tracks = np.unique(lab[lab >= 0]).size
    out += (f"<p>Reference {_e(sensors.reference.id)}; estimator {_e(inp.estimator)}; "
            f"{len(p)} valid plots, {int((lab >= 0).sum())} associated with {n_tracks} "
            f"tracks; {len(inp.table.rejected)} rejected rows"
            + (f" ({other} of an unknown or missing sensor)" if other else "")
            + f"; {est.n_pairs} aligned groups in the final estimate. Estimates are ± 1σ.</p>")
    if inp.associated_by:
        out += (f"<p>Plots taken as associated by the column <code>{_e(inp.associated_by)}"
                "</code> (no association was run); the compensated plots are the raw ones "
                "minus the final estimate.</p>")
    return out


def _mean(m: float, e: float, scale: float, unit: str) -> str:
    if not np.isfinite(m):
        return "—"
    return _value(m * scale, e * scale if np.isfinite(e) else 0.0, unit)


def _residual_table(before: Residuals, after: Residuals, sensors: SensorSet) -> str:
    rows = []
    for k, s in enumerate(sensors):
        if s.reference:
            continue
        b, a = before.of(k), after.of(k)
        if len(a) == 0:
            continue
        mb, sb, _ = residual_summary(b)
        ma, sa, _ = residual_summary(a)
        for j, c in enumerate(s.components):
            scale, unit = (1.0, "m") if j == 0 else (180.0 / np.pi, "deg")
            rows.append([_e(s.id), c, str(len(a)), _e(_mean(mb[j], sb[j], scale, unit)),
                         _e(_mean(ma[j], sa[j], scale, unit))])
    if not rows:
        return "<p>No non-reference radar shares a track with the reference.</p>"
    return _table(["radar", "component", "pairs", "mean before (± s.e.)",
                   "mean after (± s.e.)"], rows, left=2)


def _nis_table(nis: TrackNIS, sensors: SensorSet) -> str:
    rows = []
    for k, s in enumerate(sensors):
        m = nis.sensor == k
        if not m.any():
            continue
        v, dof = nis.nis[m], int(nis.dof[m][0])
        lo, hi = chi2_band(dof)
        rows.append([_e(s.id), str(dof), str(v.size), f"{v.mean():.2f}", f"{np.median(v):.2f}",
                     f"{100 * np.mean((v >= lo) & (v <= hi)):.1f} %"])
    if not rows:
        return ""
    return _table(["radar", "dof", "plots", "mean NIS", "median NIS", "inside 95 % band"],
                  rows)


def _rejected(inp: ReportInputs) -> str:
    rej = inp.table.rejected
    if not rej:
        return "<p>No row was rejected.</p>"
    counts = Counter(r["reason"] for r in rej)
    out = _table(["reason", "rows"], [[_e(r), str(n)] for r, n in counts.most_common()])
    listed = rej[:MAX_REJECTED_LISTED]
    out += _table(["line", "reason"], [[str(r["row"]), _e(r["reason"])] for r in listed])
    if len(rej) > len(listed):
        out += f"<p>... and {len(rej) - len(listed)} more (all in the output's list).</p>"
    return ("<p>Rows of the plots table that could not be used (<code>--skip-invalid</code>): "
            "line numbers are the file's (the header is line 1).</p>" + out)


def render(inp: ReportInputs) -> str:
    """The report page's HTML text (every figure drawn and embedded).

    Parameters
    ----------
    inp : ReportInputs
    """
    from mudeca import __version__

    sensors, p = inp.sensors, inp.table.arrays
    before = between_radars(p, p.z, inp.labels, sensors)
    after = between_radars(p, inp.z_compensated, inp.labels, sensors, max_gap=before.max_gap)
    # (the plan view and the track filters: radar plots only; ADS-B is in the residuals)
    sub = radar_subset(p, sensors)
    rp, rz, rl = sub.plots, inp.z_compensated[sub.keep], np.asarray(inp.labels)[sub.keep]
    nis = track_nis(rp, rz, rl, sub.sensors)
    body: dict[str, str] = {"summary": _summary(inp)}
    hist = history_frame(inp.history, sensors)
    body["estimate"] = _img(F.png_data_uri(F.fig_estimate_history(hist)), "estimate vs time")
    res = _residual_table(before, after, sensors)
    for k, s in enumerate(sensors):
        if not s.reference and len(after.of(k)):
            res += _img(F.png_data_uri(F.fig_residual_map(before, after, k, sensors)),
                        f"residuals of {s.id}")
    body["residuals"] = res
    body["plan"] = _img(F.png_data_uri(F.fig_plan_view(rp, rz, rl, sub.sensors)), "plan view")
    body["nis"] = _nis_table(nis, sub.sensors) + _img(F.png_data_uri(F.fig_nis(nis, sub.sensors)),
                                                      "track-filter NIS")
    body["rejected"] = _rejected(inp)
    body["warnings"] = ("<ul>" + "".join(f"<li>{_e(w)}</li>" for w in inp.warnings) + "</ul>"
                        if inp.warnings else "<p>None.</p>")
    gap = f"{before.max_gap:.3g}" if np.isfinite(before.max_gap) else "n/a"
    parts = []
    for sid in SECTIONS:
        note = _EXPLAIN.get(sid, "")
        note = Template(note).safe_substitute(gap=gap, burn=BURN_IN)
        parts.append(f'<section id="{sid}"><h2>{_TITLES[sid]}</h2>'
                     + (f'<p class="note">{_e(note)}</p>' if note else "")
                     + body[sid] + "</section>")
    nav = " · ".join(f'<a href="#{s}">{_TITLES[s]}</a>' for s in SECTIONS)
    meta = (f"Plots <code>{_e(inp.table.source)}</code>; "
            + (f"command <code>{_e(inp.command)}</code>" if inp.command else ""))
    return _PAGE.substitute(
        title=_e(f"mudeca registration report: {inp.table.source}"), meta=meta, nav=nav,
        body="\n".join(parts), version=_e(__version__),
        when=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"))

