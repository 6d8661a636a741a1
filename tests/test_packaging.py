"""Packaging and architecture: one namespace, layers that only point down, small modules.

Truth used here: the source files themselves (parsed with :mod:`ast`, not
imported) and a real ``pip install`` of stand-in distributions that own the
top-level names ``tracker``, ``bias`` and ``scenarios``.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Import package -> its folder, from the lowest layer to the highest.  A module
#: may import from its own layer or lower ones, never from a higher one.
LAYERS: tuple[tuple[str, str], ...] = (
    ("mudeca.tracker", "tracker"),
    ("mudeca.association", "association"),
    ("mudeca.bias", "bias"),
    ("mudeca.scenarios", "scenarios"),
    ("mudeca", "mudeca"),
)

#: Longest module, in lines.  A longer one is doing more than one job.
MAX_MODULE_LINES = 620


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    for package, folder in LAYERS:
        if parts[0] == folder:
            parts = package.split(".") + parts[1:]
            break
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _sources() -> dict[str, Path]:
    out = {}
    for _, folder in LAYERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            out[_module_name(path)] = path
    return out


SOURCES = _sources()


def _layer(module: str) -> int:
    best = -1
    for rank, (package, _) in enumerate(LAYERS):
        if module == package or module.startswith(package + "."):
            best = rank if package != "mudeca" or best < 0 else best
    return best


def _imports(module: str, path: Path) -> set[str]:
    """Every project module that ``module`` imports (at top level or inside functions)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        for name in names:
            while name and name not in SOURCES:
                name = name.rpartition(".")[0]
            if name and name != module:
                found.add(name)
    return found


GRAPH = {m: _imports(m, p) for m, p in SOURCES.items()}


def test_the_four_folders_are_packages_under_one_namespace() -> None:
    for _, folder in LAYERS:
        assert (ROOT / folder / "__init__.py").is_file(), folder
    assert {"mudeca.tracker", "mudeca.association", "mudeca.bias", "mudeca.scenarios"} <= set(
        SOURCES
    )


def test_no_import_points_to_a_higher_layer() -> None:
    # The root package ``mudeca`` imports its API lazily (on attribute access),
    # so importing it (for ``__version__``) loads nothing of a higher layer.
    upward = [
        f"{m} imports {t}"
        for m, targets in GRAPH.items()
        for t in targets
        if _layer(t) > _layer(m) and t != "mudeca"
    ]
    assert upward == []
    tree = ast.parse(SOURCES["mudeca"].read_text(encoding="utf-8"))
    eager = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)
             and any(a.name.startswith("mudeca") for a in n.names)
             or isinstance(n, ast.ImportFrom) and (n.module or "").startswith("mudeca")]
    assert eager == []


def test_no_import_cycles() -> None:
    # Tarjan's strongly connected components; a component of more than one
    # module is a cycle.  A package's __init__ re-exporting its own modules is
    # not counted as the package depending on them in return.
    graph = {m: {t for t in ts if not m.startswith(t + ".")} for m, ts in GRAPH.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert cycles == []


def test_every_source_folder_is_a_regular_package() -> None:
    missing = [str(d.relative_to(ROOT)) for _, folder in LAYERS
               for d in [ROOT / folder, *(ROOT / folder).rglob("*")]
               if d.is_dir() and any(d.glob("*.py")) and not (d / "__init__.py").is_file()]
    assert missing == []


def test_setup_cfg_lists_every_package() -> None:
    import configparser

    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    listed = set(cfg["options"]["packages"].split())
    packages = {m for m, p in SOURCES.items() if p.name == "__init__.py"}
    assert packages <= listed


def test_modules_are_small_and_packages_say_their_job() -> None:
    long = {m: n for m, p in SOURCES.items() if (n := len(p.read_text().splitlines())) >
            MAX_MODULE_LINES}
    assert long == {}
    for m, p in SOURCES.items():
        doc = ast.get_docstring(ast.parse(p.read_text(encoding="utf-8")))
        assert doc, f"{m} has no docstring"


def test_core_never_reads_truth_columns() -> None:
    # Only evaluation (and the simulator that writes them) may touch truth_*.
    allowed = ("mudeca.scenarios.evaluation", "mudeca.scenarios.simulation",
               "mudeca.scenarios.io", "mudeca.scenarios.cli", "mudeca.scenarios.figures")
    readers = [m for m, p in SOURCES.items() if "truth_" in p.read_text()
               and not m.startswith(allowed)]
    assert readers == []


@pytest.mark.slow
def test_installs_beside_distributions_named_tracker_bias_scenarios(tmp_path: Path) -> None:
    """``pip install`` stand-ins owning ``tracker``, ``bias``, ``scenarios``: all importable."""
    site = tmp_path / "site"
    for name in ("tracker", "bias", "scenarios"):
        src = tmp_path / f"standin_{name}"
        (src / name).mkdir(parents=True)
        (src / name / "__init__.py").write_text(f"STANDIN = {name!r}\n")
        (src / "pyproject.toml").write_text(textwrap.dedent(f"""\
            [build-system]
            requires = ["setuptools>=64"]
            build-backend = "setuptools.build_meta"
            [project]
            name = "standin-{name}"
            version = "1.0"
            [tool.setuptools]
            packages = ["{name}"]
            """))
        r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps",
                            "--target", str(site), str(src)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    probe = textwrap.dedent("""\
        import bias, scenarios, tracker
        assert (tracker.STANDIN, bias.STANDIN, scenarios.STANDIN) == (
            "tracker", "bias", "scenarios")
        import mudeca
        from mudeca.bias.loop import run_loop
        from mudeca.scenarios.cli import main
        from mudeca.tracker.frames import orientation_matrix
        assert mudeca.run_loop is run_loop and mudeca.__version__
        print("ok")
        """)
    # The stand-ins come first on the path (PYTHONPATH precedes site-packages),
    # and the working directory is not the repository.
    env = {**os.environ, "PYTHONPATH": str(site)}
    r = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env,
                       capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
