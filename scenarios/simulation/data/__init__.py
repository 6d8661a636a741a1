"""Data shipped with mudeca: the OpenSky sample (see ``README.md`` here and
:func:`mudeca.scenarios.simulation.opensky.sample_path`)."""
