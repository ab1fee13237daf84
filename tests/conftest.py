"""Shared test settings.

Hypothesis runs derandomised under CI (CI=true), so a CI run is reproducible; locally it
explores new examples each run. No deadline: the first call of a kernel compiles it.
"""

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", derandomize=True, deadline=None, max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "dev", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("ci" if os.environ.get("CI") else "dev")
os.environ.setdefault("RERUN", "off")
