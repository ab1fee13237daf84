"""Every process a launcher starts dies with it, SIGKILL of the launcher included
(swarm.supervise), with real processes: `swarm up` and its router, world and agents."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from swarm.supervise import LAUNCHER_ENV, alive, children, wait_gone
from swarm.up import free_endpoint

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc")


def _kill(pids: list[int]) -> None:
    for p in pids:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass


_PARENT = f"""
import os, subprocess, sys, time
env = dict(os.environ)
if sys.argv[2] == "follow":
    env[{LAUNCHER_ENV!r}] = str(os.getpid())
subprocess.Popen([sys.executable, "-m", "swarm", "router", "--listen", sys.argv[1]],
                 env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                 stderr=subprocess.DEVNULL)
print("started", flush=True)
time.sleep(600)
"""


@pytest.mark.parametrize("follow", [True, False], ids=["launched", "control"])
def test_a_launched_process_dies_with_its_sigkilled_parent(follow):
    """A `swarm router` started in its own session by a parent that is then SIGKILLed:
    with the launcher's variable it goes too; the control, without it, survives (so the
    probe does see an orphan) and is killed here."""
    env = {k: v for k, v in os.environ.items() if k != LAUNCHER_ENV}
    parent = subprocess.Popen([sys.executable, "-c", _PARENT, free_endpoint(),
                               "follow" if follow else "alone"], env=env,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout.readline().strip() == "started"
        (child,) = children(parent.pid)
        time.sleep(2.0)  # the child is past its start (its request to the kernel made)
        assert alive(child)
    finally:
        parent.kill()
        parent.wait(30)
    try:
        left = wait_gone([child], wait=30.0 if follow else 3.0)
        assert left == ([] if follow else [child])
    finally:
        _kill([child])


def test_sigkill_of_swarm_up_leaves_no_process_of_its_run(tmp_path):
    """`swarm up` (router, world, four agents, access control on) SIGKILLed while the
    swarm flies: every process it started ends (the router, the world, the agents)."""
    run_dir = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if k != LAUNCHER_ENV}
    up = subprocess.Popen([sys.executable, "-m", "swarm", "up", "fig4_14_ring", "--headless",
                           "--set", "agents.n=4", "--set", "t_end=600", "--clock", "realtime",
                           "--connect", free_endpoint(), "--run-dir", str(run_dir)],
                          env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kids: list[int] = []
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and up.poll() is None:
            log = (run_dir / "world.log").read_text() if (run_dir / "world.log").exists() else ""
            if log.count("joined") >= 4:
                break
            time.sleep(0.2)
        assert up.poll() is None, "swarm up ended early"
        kids = children(up.pid)
        assert len(kids) >= 6, kids  # router, world, four agents
    finally:
        up.kill()
        up.wait(30)
    try:
        assert wait_gone(kids, wait=30.0) == []
    finally:
        _kill(kids)
