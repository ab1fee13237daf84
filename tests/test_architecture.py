"""The layout's rules hold: import-linter contracts (pure cores never import the bus,
telemetry or MAVLink; law and physics independent; the protocol package a leaf;
nothing below the swarm command imports it; the engine imports no bus,
rerun, MAVLink or process module; the ground station neither the world nor the agent
process), ruff, and no module
named like a third-party one we depend on."""

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tool(name):
    exe = shutil.which(name) or str(Path(sys.executable).with_name(name))
    if not Path(exe).exists():
        pytest.skip(f"{name} is not installed (pip install '.[test]')")
    return exe


def test_import_contracts_hold():
    proc = subprocess.run([_tool("lint-imports")], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Contracts: 9 kept, 0 broken" in proc.stdout


def test_ruff_is_clean():
    proc = subprocess.run([_tool("ruff"), "check", "."], cwd=ROOT, capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_top_level_names_are_ours():
    """``agent`` and ``world`` are generic names: they must resolve to this repository."""
    for name in ("agent", "world", "ground_station", "swarm", "swarm_protocol"):
        spec = importlib.util.find_spec(name)
        assert spec is not None and spec.origin is not None
        assert Path(spec.origin).resolve().is_relative_to(ROOT), (name, spec.origin)


def test_no_module_below_the_command_is_over_600_lines():
    """Each module of the processes, their cores and the protocol does one job: none is over
    600 lines (a longer one is a part that wants its own module)."""
    long = {}
    for pkg in ("agent", "world", "ground_station", "swarm_protocol", "scenarios"):
        for path in (ROOT / pkg).rglob("*.py"):
            n = len(path.read_text(encoding="utf-8").splitlines())
            if n > 600:
                long[str(path.relative_to(ROOT))] = n
    assert not long, long
