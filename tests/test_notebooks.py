"""The teaching notebooks in ``notebooks/`` run top to bottom and are committed clean.

Each notebook is executed with nbclient in a fresh ``python3`` kernel, with
``notebooks/`` as the working directory (so relative paths behave as for a
user); any cell that raises fails the test.  The kernel is pinned to the
interpreter running the tests: a kernelspec written for ``sys.executable``
shadows whatever ``python3`` kernel a user may have installed elsewhere.
The committed files must carry no outputs and no execution counts, must not
silence warnings wholesale (a filter names the category or message it expects),
and must print no warning when they run.
"""

from __future__ import annotations

import ast
import json
import os
import sys
import time
from pathlib import Path

import ipykernel  # noqa: F401  (the kernel the notebooks run in; part of the test extra)
import nbclient
import nbformat
import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = [
    "01_error_model.ipynb",
    "02_least_squares_and_crlb.ipynb",
    "03_augmented_ekf.ipynb",
    "04_closed_loop_association.ipynb",
    "05_ls_vs_ekf.ipynb",
    "06_registering_a_recording.ipynb",
]
CELL_TIMEOUT = 90  # seconds per cell


@pytest.fixture(scope="module")
def kernel_path(tmp_path_factory):
    """A ``python3`` kernelspec for this interpreter, first on the Jupyter path."""
    root = tmp_path_factory.mktemp("jupyter")
    spec = root / "kernels" / "python3"
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "Python 3 (mudeca tests)",
        "language": "python",
    }))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("JUPYTER_PATH", str(root), prepend=os.pathsep)
        yield root


def _execute(nb, cwd: Path) -> None:
    client = nbclient.NotebookClient(
        nb, kernel_name="python3", timeout=CELL_TIMEOUT, allow_errors=False,
        resources={"metadata": {"path": str(cwd)}},
    )
    client.execute()


def test_kernel_is_this_interpreter(kernel_path, tmp_path):
    """The ``python3`` kernel the notebooks get is the environment running the tests."""
    nb = nbformat.v4.new_notebook()
    nb.cells.append(nbformat.v4.new_code_cell(
        "import os, sys\nprint(sys.prefix)\nprint(os.getcwd())"))
    _execute(nb, tmp_path)
    prefix, cwd = nb.cells[0].outputs[0]["text"].splitlines()
    assert Path(prefix).resolve() == Path(sys.prefix).resolve()
    assert Path(cwd).resolve() == tmp_path.resolve()


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_is_committed_without_outputs(name):
    nb = nbformat.read(NOTEBOOK_DIR / name, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, f"{name}: no code cells"
    assert any(c.cell_type == "markdown" for c in nb.cells), f"{name}: no prose"
    dirty = [k for k, c in enumerate(nb.cells) if c.cell_type == "code"
             and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, f"{name}: cells {dirty} carry outputs or execution counts"


def _blanket_filters(source: str) -> list[str]:
    """Calls of ``simplefilter``/``filterwarnings`` that name neither a category nor a message."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute | ast.Name)):
            continue
        fname = node.func.attr if isinstance(node.func, ast.Attribute) else node.func.id
        if fname not in ("simplefilter", "filterwarnings"):
            continue
        named = {k.arg for k in node.keywords} & {"category", "message"}
        positional = len(node.args) > 1  # (action, message) or (action, category)
        if not (named or positional):
            out.append(ast.unparse(node))
    return out


def test_blanket_filter_detection():
    assert _blanket_filters('import warnings\nwarnings.simplefilter("ignore")') == [
        "warnings.simplefilter('ignore')"]
    assert _blanket_filters('warnings.filterwarnings("ignore")')
    assert not _blanket_filters('warnings.simplefilter("ignore", category=RuntimeWarning)')
    assert not _blanket_filters('warnings.filterwarnings("ignore", message="Mean of empty")')
    assert not _blanket_filters('warnings.simplefilter("ignore", RuntimeWarning)')


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_silences_no_warning_wholesale(name):
    nb = nbformat.read(NOTEBOOK_DIR / name, as_version=4)
    found = [call for c in nb.cells if c.cell_type == "code"
             for call in _blanket_filters(c.source)]
    assert not found, f"{name}: {found}"


@pytest.mark.slow
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_runs_top_to_bottom(name, kernel_path):
    nb = nbformat.read(NOTEBOOK_DIR / name, as_version=4)
    t0 = time.perf_counter()
    try:
        _execute(nb, NOTEBOOK_DIR)
    except nbclient.exceptions.CellExecutionError as exc:
        pytest.fail(f"{name}: a cell raised\n{exc}")
    print(f"\n{name}: executed in {time.perf_counter() - t0:.1f} s")
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors, f"{name}: {errors[0].get('ename')}: {errors[0].get('evalue')}"
    warned = [o["text"] for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "stream" and o.get("name") == "stderr"
              and "Warning" in o.get("text", "")]
    assert not warned, f"{name}: a cell warned (handle it specifically):\n{warned[0]}"
