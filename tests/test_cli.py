"""The ``swarm`` command as a user runs it (a real subprocess through the console script)."""

import json
import shutil
import subprocess
import sys

import pytest


def swarm(*args, timeout=600):
    exe = shutil.which("swarm")
    cmd = [exe, *args] if exe else [sys.executable, "-m", "swarm.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def test_help_lists_the_verbs():
    proc = swarm("--help")
    assert proc.returncode == 0
    for verb in ("sim", "bench"):
        assert verb in proc.stdout


@pytest.mark.parametrize("method", ["rk4", "dopri5"])
def test_sim_default_ring_reaches_the_predicted_radius(method):
    """The embedded default, Fig. 4.14 (n = 50, mu = -5, r = 10): mean radius within 1 %
    of r, in the plane, energy non-increasing."""
    proc = swarm("sim", "--method", method, "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["predicted_radius"] == [10.0]
    assert abs(out["mean_radius"] - 10.0) < 0.1
    assert out["energy_nonincreasing"]
    assert out["min_separation"] > 0.5


def test_bench_forces_json_has_the_named_figures():
    proc = swarm("bench", "forces", "--quick", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    for case in ("dense", "sparse"):
        assert set(out[case]) == {"100", "1000", "10000"}
        for fig in out[case].values():
            for key in ("pairs_per_s", "speedup_vs_numpy", "ns_per_agent_step"):
                assert fig[key] > 0


def test_unknown_verb_is_one_line_and_exit_2():
    proc = swarm("fly")
    assert proc.returncode == 2
    assert "invalid choice: 'fly'" in proc.stderr
