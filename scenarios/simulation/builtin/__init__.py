"""The built-in scenario files (TOML), loaded by :mod:`mudeca.scenarios.simulation.library`."""
