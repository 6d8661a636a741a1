"""mudeca: multi-radar relative-bias registration, the μ-DECA closed loop.

The front door for Python use.  The pieces live in four packages, one job each:

- :mod:`mudeca.tracker` -- frames, the radar measurement model, sensors, plots,
  the track filter and track management;
- :mod:`mudeca.association` -- chi-square gating and plot-to-track assignment;
- :mod:`mudeca.bias` -- the paper's ``B = A X + V`` model, the estimators
  (ls, gls, rls, sliding, ekf), the Cramér-Rao bound, fusion and the closed loop;
- :mod:`mudeca.scenarios` -- file formats, simulation, evaluation against truth,
  figures and the ``mudeca`` command line.

Examples
--------
>>> import mudeca                                                 # doctest: +SKIP
>>> sensors = mudeca.read_sensors("sim/sensors.toml")             # doctest: +SKIP
>>> plots = mudeca.read_plots("sim/plots.csv", sensors)           # doctest: +SKIP
>>> result = mudeca.run_loop(plots.arrays, sensors, "gls")        # doctest: +SKIP
>>> print(result.estimate.to_dict(sensors))                       # doctest: +SKIP
"""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__: str = version("mudeca")
except PackageNotFoundError:  # pragma: no cover - running from an uninstalled tree
    __version__ = "0+unknown"

#: Public name -> the module that defines it (imported on first use, so that
#: ``import mudeca.tracker`` stays as light as its own imports).
_API: dict[str, str] = {
    "read_sensors": "mudeca.scenarios.io.sensors",
    "read_plots": "mudeca.scenarios.io.plots",
    "write_result_json": "mudeca.scenarios.io.results",
    "MuDecaLoop": "mudeca.bias.loop",
    "LoopConfig": "mudeca.bias.loop",
    "LoopResult": "mudeca.bias.loop",
    "run_loop": "mudeca.bias.loop",
    "make_estimator": "mudeca.bias.registry",
    "adsb_closed_loop": "mudeca.bias.adsb_registration",
    "FixedBias": "mudeca.bias.fixed",
    "ESTIMATORS": "mudeca.bias.registry",
    "RelativeBias": "mudeca.bias.relative",
    "InputError": "mudeca.scenarios.io.errors",
}

__all__ = ["__version__", *sorted(_API)]


def __getattr__(name: str) -> Any:
    if name in _API:
        value = getattr(import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'mudeca' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
