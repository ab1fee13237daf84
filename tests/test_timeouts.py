"""No test can hang the suite: pytest-timeout is configured for every test (pyproject.toml's
``timeout``), and a test that overruns ends the run with a report instead of stalling CI."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_SLOW = """
import time

def test_sleeps():
    time.sleep(8)
"""


def _run(tmp_path, *options: str) -> subprocess.CompletedProcess:
    (tmp_path / "test_slow.py").write_text(_SLOW)
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-c", str(ROOT / "pyproject.toml"),
                           "--rootdir", str(tmp_path), "-o", "timeout=1", *options,
                           str(tmp_path / "test_slow.py")], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)


def test_every_test_has_a_timeout():
    ini = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert 0 < ini["timeout"] <= 600 and ini["timeout_method"] == "thread"


def test_a_test_that_overruns_is_stopped_and_reported(tmp_path):
    """The project's configuration with a 1 s limit stops an 8 s test and says so; the
    control, the plugin off, lets it run to its end (so the probe can tell)."""
    r = _run(tmp_path)
    assert r.returncode != 0 and "Timeout" in r.stdout + r.stderr, r.stdout[-2000:]
    r = _run(tmp_path, "-p", "no:timeout")
    assert r.returncode == 0, r.stdout[-2000:]
