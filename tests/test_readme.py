"""The README's "Python" section runs as written.

The section's ``sh`` block (the command that makes its input files) runs in a
fresh directory through this interpreter's ``mudeca`` command line, then its
``python`` block runs there unchanged; what it prints must be the estimate of
the simulated relative bias (``truth.json``, written by the same command),
in the contract's units, within a few standard deviations.
"""

from __future__ import annotations

import ast
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
HEADING = "## Python"


def section(text: str, heading: str) -> str:
    """The text under ``heading`` (a level-2 Markdown heading) up to the next level-2 heading.

    Parameters
    ----------
    text : str
        Markdown.
    heading : str
        The heading line, e.g. ``"## Python"``.

    Returns
    -------
    str
        The section's body.

    Raises
    ------
    LookupError
        When the heading is absent or appears more than once.
    """
    starts = [m.end() for m in re.finditer(rf"^{re.escape(heading)}[ \t]*$", text, re.M)]
    if len(starts) != 1:
        raise LookupError(f"{heading!r} appears {len(starts)} times")
    nxt = re.search(r"^## ", text[starts[0]:], re.M)
    return text[starts[0]: starts[0] + nxt.start()] if nxt else text[starts[0]:]


def fenced(body: str, lang: str) -> list[str]:
    """The contents of the fenced code blocks tagged ``lang`` in ``body``, in order.

    Parameters
    ----------
    body : str
        Markdown.
    lang : str
        The info string of the blocks wanted (``"python"``, ``"sh"``).

    Returns
    -------
    list of str
        Each block's text without its fences.
    """
    return re.findall(rf"^```{re.escape(lang)}[ \t]*\n(.*?)^```[ \t]*$", body, re.M | re.S)


def test_section_helpers_find_exactly_the_block():
    text = ("# T\n\n## Python\n\nx\n\n```python\na = 1\n```\n\n```sh\nls\n```\n\n"
            "## Next\n```python\nb\n```\n")
    body = section(text, "## Python")
    assert fenced(body, "python") == ["a = 1\n"] and fenced(body, "sh") == ["ls\n"]
    with pytest.raises(LookupError):
        section(text, "## Absent")


def _mudeca(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """Run a ``mudeca ...`` command line with this interpreter's mudeca."""
    assert args[0] == "mudeca", args
    return subprocess.run([sys.executable, "-m", "mudeca.scenarios.cli", *args[1:]], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_readme_python_block_runs(tmp_path):
    body = section(README.read_text(encoding="utf-8"), HEADING)
    (code,) = fenced(body, "python")
    (commands,) = fenced(body, "sh")
    lines = [ln for ln in code.splitlines() if ln.strip()]
    assert len(lines) <= 8, f"the README's Python example has {len(lines)} lines"
    assert lines[0] == "import mudeca"

    for cmd in filter(None, (ln.strip() for ln in commands.splitlines())):
        r = _mudeca(shlex.split(cmd), tmp_path)
        assert r.returncode == 0, f"{cmd}: {r.stderr}"

    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    printed = ast.literal_eval(r.stdout.strip())

    truth = json.loads((tmp_path / "sim" / "truth.json").read_text())
    assert set(printed) == set(truth["biases"])
    ref = truth["reference"]
    assert printed[ref] == truth["biases"][ref]  # the reference: zero by definition
    for sid, true in truth["biases"].items():
        if sid == ref:
            continue
        for comp in ("range", "azimuth", "elevation"):
            est, sd = printed[sid][comp], printed[sid]["sigma"][comp]
            assert 0.0 < sd and abs(est - true[comp]) < 5.0 * sd, (sid, comp, est, true[comp], sd)
