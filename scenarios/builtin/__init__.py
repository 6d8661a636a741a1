"""The built-in scenario files (TOML), loaded by :mod:`scenarios.library`."""
