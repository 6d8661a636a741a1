"""The registration report without truth (``--report DIR`` on ``estimate`` and ``fuse``).

Truth used here: the page's own structure (parsed with :mod:`html.parser`, each
embedded image decoded and checked to be a PNG); synthetic plots with known
biases built without the simulator (``tests/synthetic.py``) for the residuals
between radars; chi-square statistics for the track-filter NIS.
"""

from __future__ import annotations

import base64
import subprocess
import sys
from html.parser import HTMLParser

import numpy as np
import pandas as pd
import pytest

from mudeca.bias.solve import compensate
from mudeca.scenarios.report import SECTIONS
from mudeca.scenarios.report.nis import chi2_band, mean_band, track_nis
from mudeca.scenarios.report.residuals import between_radars, residual_summary
from tests.synthetic import _paths, _plots, _two

CLI = [sys.executable, "-m", "mudeca.scenarios.cli"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def mudeca(*args):
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, timeout=300)


def run(capsys, *args) -> tuple[int, str, str]:
    """The command line in this process (its imports already loaded: faster)."""
    from mudeca.scenarios.cli import main

    capsys.readouterr()
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


class _Page(HTMLParser):
    """Section ids, image sources, links and tags of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.sections: list[str] = []
        self.images: list[str] = []
        self.links: list[str] = []
        self.tags: set[str] = set()
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.add(tag)
        if tag == "section":
            self.sections.append(a.get("id"))
        if tag == "img":
            self.images.append(a.get("src", ""))
        if tag in ("a", "link") and "href" in a:
            self.links.append(a["href"])

    def handle_data(self, data):
        self.text.append(data)


def _parse(path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


def _check_self_contained(page: _Page) -> None:
    assert page.sections == list(SECTIONS)
    assert len(page.images) >= 4  # estimate, residuals, plan view, NIS
    for src in page.images:
        head, _, data = src.partition(",")
        assert head == "data:image/png;base64"
        assert base64.b64decode(data, validate=True).startswith(PNG_MAGIC)
    assert all(h.startswith("#") for h in page.links)  # no file, no network
    assert "script" not in page.tags


@pytest.fixture(scope="module")
def short_sim(tmp_path_factory):
    """The shipborne scenario's first 15 s, with two unusable rows."""
    d = tmp_path_factory.mktemp("report")
    r = mudeca("simulate", "shipborne", "--out", d, "--seed", 3)
    assert r.returncode == 0, r.stderr
    df = pd.read_csv(d / "plots.csv")
    df = df[df["time"] <= 15.0].reset_index(drop=True)
    df.loc[5, "range"] = -1.0
    df.loc[9, "sensor"] = "R9"
    df.to_csv(d / "short.csv", index=False)
    df["track"] = df["truth_id"]
    df.to_csv(d / "labelled.csv", index=False)
    return d


def test_estimate_report_is_one_self_contained_page(short_sim, tmp_path):
    rep = tmp_path / "rep"
    r = mudeca("estimate", short_sim / "short.csv", "--sensors", short_sim / "sensors.toml",
               "--skip-invalid", "--out", tmp_path / "r.json", "--report", rep)
    assert r.returncode == 0, r.stderr
    assert str(rep / "index.html") in r.stdout.replace("\n  ", " ")
    assert (tmp_path / "r.json").is_file()
    assert sorted(p.name for p in rep.iterdir()) == ["index.html"]
    page = _parse(rep / "index.html")
    _check_self_contained(page)
    text = " ".join(page.text)
    assert "R1" in text and "R2" in text and "reference" in text
    for line in ("7", "11"):  # the rejected rows' line numbers, with their reasons
        assert f"{line} " in text or f"{line}\n" in text
    assert "R9" in text and "range" in text


def test_fuse_report(short_sim, tmp_path, capsys):
    code, out, err = run(capsys, "fuse", short_sim / "short.csv", "--sensors",
                         short_sim / "sensors.toml", "--skip-invalid", "--out",
                         tmp_path / "fused.csv", "--report", tmp_path / "f")
    assert code == 0, err
    assert "index.html" in out and (tmp_path / "fused.csv").is_file()
    _check_self_contained(_parse(tmp_path / "f" / "index.html"))


def test_associate_by_report_in_a_new_folder(short_sim, tmp_path, capsys):
    code, _, err = run(capsys, "estimate", short_sim / "labelled.csv", "--sensors",
                       short_sim / "sensors.toml", "--skip-invalid", "--associate-by", "track",
                       "--out", tmp_path / "r.json", "--report", tmp_path / "a" / "deeper")
    assert code == 0, err
    page = _parse(tmp_path / "a" / "deeper" / "index.html")
    _check_self_contained(page)
    assert "track" in " ".join(page.text)


@pytest.mark.parametrize("command", ["estimate", "fuse"])
@pytest.mark.parametrize("where", ["a file", "under a file"])
def test_report_dir_that_cannot_be_written_exits_2_before_the_run(short_sim, tmp_path, where,
                                                                  command, capsys):
    (tmp_path / "taken").write_text("not a folder")
    target = tmp_path / "taken" if where == "a file" else tmp_path / "taken" / "rep"
    code, _, err = run(capsys, command, short_sim / "short.csv", "--sensors",
                       short_sim / "sensors.toml", "--skip-invalid", "--out", tmp_path / "r.csv",
                       "--report", target)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and str(target) in err
    assert not (tmp_path / "r.csv").exists()  # validated before any work


# --------------------------------------------------------------------------- residuals

BIAS_B = (120.0, np.radians(0.4), np.radians(-0.3))


def test_residuals_before_compensation_are_the_injected_relative_bias_exactly():
    sensors = _two()
    plots, lab = _plots(sensors, _paths(4), [(0.0, 0.0, 0.0), BIAS_B], noise=False)
    res = between_radars(plots, plots.z, lab, sensors)
    assert len(res) > 300 and (res.sensor == 1).all()
    np.testing.assert_allclose(res.residual, np.tile(BIAS_B, (len(res), 1)), atol=1e-6)
    after = between_radars(plots, compensate(plots, np.array([[0, 0, 0], BIAS_B])), lab,
                           sensors)
    np.testing.assert_allclose(after.residual, 0.0, atol=1e-6)


def test_residuals_with_noise_centre_on_the_bias_within_the_standard_error():
    sensors = _two()
    plots, lab = _plots(sensors, _paths(6, seed=5), [(0.0, 0.0, 0.0), BIAS_B], noise=True,
                        seed=2)
    before = between_radars(plots, plots.z, lab, sensors)
    mean, sem, _ = residual_summary(before)
    assert np.all(np.abs(mean - BIAS_B) < 4 * sem)
    after = between_radars(plots, compensate(plots, np.array([[0, 0, 0], BIAS_B])), lab,
                           sensors)
    mean, sem, _ = residual_summary(after)
    assert np.all(np.abs(mean) < 4 * sem)
    # a plot without a reference plot of its track on both sides has no residual
    assert len(after) < int((plots.sensor == 1).sum())


def test_residuals_need_a_track_shared_with_the_reference():
    sensors = _two()
    plots, lab = _plots(sensors, _paths(2), [(0.0, 0.0, 0.0), BIAS_B])
    lab = np.where(plots.sensor == 1, lab + 10, lab)  # the radars never share a track
    assert len(between_radars(plots, plots.z, lab, sensors)) == 0


# --------------------------------------------------------------------------- NIS


def test_chi2_bands():
    lo, hi = chi2_band(3)
    assert lo == pytest.approx(0.2158, abs=1e-3) and hi == pytest.approx(9.348, abs=1e-3)
    lo, hi = mean_band(3, np.array([100]))
    assert 2.3 < lo[0] < 3.0 < hi[0] < 3.8


def test_track_nis_is_chi_square_on_consistent_plots():
    sensors = _two()
    plots, lab = _plots(sensors, _paths(6, seed=4), [(0.0, 0.0, 0.0)] * 2, noise=True, seed=1)
    nis = track_nis(plots, plots.z, lab, sensors, accel_psd=0.5)
    assert len(nis) == len(plots) - 6 * 5  # all but each track's first five plots
    assert (nis.dof == 3).all() and np.all(np.diff(nis.time) >= 0)
    n = len(nis)
    lo, hi = mean_band(3, n, probability=0.999)
    assert lo < nis.nis.mean() < hi
    a, b = chi2_band(3)
    assert abs(np.mean((nis.nis >= a) & (nis.nis <= b)) - 0.95) < 0.02
    # a relative bias left in the plots shows as NIS far above the band
    biased, _ = _plots(sensors, _paths(6, seed=4), [(0.0, 0.0, 0.0), BIAS_B], noise=True,
                       seed=1)
    assert track_nis(biased, biased.z, lab, sensors, accel_psd=0.5).nis.mean() > 3 * hi


def test_track_nis_without_tracks_is_empty():
    sensors = _two()
    plots, lab = _plots(sensors, _paths(1), [(0.0, 0.0, 0.0)] * 2)
    assert len(track_nis(plots, plots.z, np.full(len(plots), -1), sensors)) == 0


def test_page_without_tracks_or_estimate_still_has_every_section(short_sim, tmp_path):
    from mudeca.bias.relative import RelativeBias
    from mudeca.scenarios.io import read_plots, read_sensors
    from mudeca.scenarios.report import ReportInputs, build_report

    sensors = read_sensors(short_sim / "sensors.toml")
    table = read_plots(short_sim / "short.csv", sensors, skip_invalid=True)
    p = table.arrays
    inputs = ReportInputs(table, sensors, np.full(len(p), -1), p.z, RelativeBias.zero(sensors),
                          [], "gls", warnings=["rank-deficient geometry: ..."])
    page = _parse(build_report(tmp_path / "r", inputs))
    assert page.sections == list(SECTIONS)
    text = " ".join(page.text)
    assert "shares a track" in text and "rank-deficient" in text
