"""Shared test settings.

Hypothesis runs derandomised under CI (CI=true), so a CI run is reproducible; locally it
explores new examples each run. No deadline: the first call of a kernel compiles it.
"""

import json
import os
import tempfile

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", derandomize=True, deadline=None, max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "dev", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("ci" if os.environ.get("CI") else "dev")
# rerun: no usage analytics from any viewer a test starts (its config lives under
# XDG_CONFIG_HOME, inherited by every process the tests launch); the SDK stays on, so
# .rrd recordings are written and read back
_cfg = tempfile.mkdtemp(prefix="swarm-tests-config-")
os.makedirs(os.path.join(_cfg, "rerun"))
with open(os.path.join(_cfg, "rerun", "analytics.json"), "w", encoding="utf-8") as _f:
    json.dump({"analytics_enabled": False}, _f)
os.environ["XDG_CONFIG_HOME"] = _cfg
os.environ.pop("RERUN", None)
