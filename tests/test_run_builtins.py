"""``mudeca run`` on every built-in scenario exits 0 and writes its figures and metrics.

Every built-in runs as a user would run it, with no extra option: ``opensky``
reads the OpenSky sample shipped with the package.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mudeca.scenarios.simulation.library import list_scenarios

FIGURES = ("fig2_measurement_errors.png", "fig3_bias.png", "fig4_fused_error.png",
           "fig5_range_error_pdf.png")


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n, _ in list_scenarios()])
def test_run_every_builtin(name, tmp_path):
    args = [sys.executable, "-m", "mudeca.scenarios.cli", "run", name, "--out", str(tmp_path)]
    r = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["scenario"] == name and m["sensors"]
    for f in FIGURES:
        assert (tmp_path / f).stat().st_size > 10_000, f
