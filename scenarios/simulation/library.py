"""Built-in scenarios: list them and load one by name (or a user's file by path).

The built-ins are the TOML files shipped in ``scenarios/simulation/builtin/`` (package
data); a scenario's name is its file's stem.  A built-in's relative paths (the
``file`` of a ``[trajectories]`` table) are relative to the built-in's own file,
as for any scenario file: ``opensky`` names ``../data/opensky_states_uk_20210712.csv``,
the OpenSky sample installed with mudeca.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from mudeca.scenarios.simulation.scenario import (
    Scenario,
    ScenarioError,
    load_scenario_file,
    scenario_from_string,
)


def _library() -> dict[str, Traversable]:
    root = resources.files("mudeca.scenarios.simulation") / "builtin"
    return {
        f.name.removesuffix(".toml"): f
        for f in root.iterdir()
        if f.is_file() and f.name.endswith(".toml")
    }


def list_scenarios() -> list[tuple[str, str]]:
    """Built-in scenarios as ``(name, one-line description)``, sorted by name."""
    out = []
    for name, f in sorted(_library().items()):
        head = tomllib.loads(f.read_text(encoding="utf-8")).get("scenario", {})
        out.append((name, str(head.get("description", ""))))
    return out


def load_scenario(name_or_path: str | Path, trajectories: str | Path | None = None) -> Scenario:
    """Load a built-in scenario by name, or a scenario TOML file by path.

    A string that names an existing file, or ends in ``.toml``, is a path;
    anything else must be a built-in's name.  ``trajectories`` is the OpenSky
    state-vector file of scenarios with a ``[trajectories]`` table (``opensky``);
    it overrides the table's ``file``, which for the built-in ``opensky`` is the
    shipped sample (:func:`mudeca.scenarios.simulation.opensky.sample_path`).

    Raises
    ------
    ScenarioError
        Unknown name (the message lists the built-ins), or an invalid file.
    """
    text = str(name_or_path)
    if isinstance(name_or_path, Path) or text.endswith(".toml") or Path(text).is_file():
        return load_scenario_file(name_or_path, trajectories)
    lib = _library()
    if text not in lib:
        raise ScenarioError(
            f"{text}: no such built-in scenario or file (built-ins: {', '.join(sorted(lib))})"
        )
    f = lib[text]
    body = f.read_text(encoding="utf-8")
    if trajectories is None:
        trajectories = _builtin_file(f, body)
    return scenario_from_string(body, f.name, trajectories)


def _builtin_file(f: Traversable, text: str) -> Path | None:
    """A built-in's relative ``[trajectories] file``, resolved against the built-in's folder.

    Built-ins are parsed from their text under their bare file name (so that
    messages read ``opensky.toml: ...``), which leaves the parser no folder to
    resolve a relative ``file`` against; this gives it one.  None when there is
    nothing to resolve (no such key, an absolute path, or built-ins that are not
    files on disk).
    """
    table = tomllib.loads(text).get("trajectories")
    name = table.get("file") if isinstance(table, dict) else None
    if not isinstance(name, str) or Path(name).is_absolute() or not isinstance(f, Path):
        return None
    return (f.parent / name).resolve()
