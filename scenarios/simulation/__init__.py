"""mudeca.scenarios.simulation: scenario files and the bias-aware radar simulator.

``scenario`` (parse and validate a scenario TOML), ``library`` (the built-ins in
``builtin/``), ``trajectories`` and ``opensky`` (target motion, synthetic or real aircraft),
``error_models`` (the systematic-error factors of the paper's eq. 1) and ``simulate``
(biased, noisy plots with their truth labels).
"""
