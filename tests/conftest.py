"""Shared test configuration: hypothesis profiles.

``mudeca`` (default) keeps the suite fast; ``--hypothesis-profile=thorough``
runs many more examples for a one-off deep check.
"""

from hypothesis import HealthCheck, settings

settings.register_profile(
    "mudeca", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "thorough", deadline=None, max_examples=2000, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("mudeca")
