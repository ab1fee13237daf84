"""Divergence cannot take a run down, nor go unseen (issue 27's item 2).

The case: Fig. 4.14's pitchfork ring with 5 agents; agent 3 starts 9 m inside the ring,
where the cubic far field pushes with about 1,000 N and is stiff (hundreds of N/m) while
the damping is sigma = 2. A command applied a period or two after the state it was computed
from (realtime, or here an injected uplink latency of 40 ms) makes that sampled loop
unstable there: unbounded, the state overflows within two seconds.

* the watchdog (world.core.watchdog) on its own: a settling agent is never flagged; a
  sustained, a growing and an explosive oscillation are, each once;
* lockstep, 40 ms uplink latency, no actuator limit: the world flags each diverging
  agent once, flies its failsafe, and finishes with its result and the record's result
  frame (before, the state overflowed, the world removed and re-admitted agent 3 every
  second, and died at t_end on a non-finite metric);
* with an actuator limit the same delayed loop converges: the limit, not luck, keeps it;
* realtime, with another swarm running alongside and the same latency: the default
  actuator limit (runtime.u_max) flies, the ring forms and no agent diverges; with the
  limit off (runtime.u_max = inf) the same run diverges (the test can fail);
* a command older than runtime.command_timeout is not flown: a hung agent's vehicle flies
  its failsafe within that time, long before its heartbeat's timeout removes it;
* a non-finite command makes that agent's vehicle fly its failsafe, reported once.
"""

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swarm.up import free_endpoint
from swarm_protocol.bus import MemoryBus
from swarm_protocol.keys import Keys
from swarm_protocol.messages import Command, encode
from swarm_protocol.record import read_record
from tests.runtime_util import in_memory, scenario, swarm_up
from world.core.watchdog import Watchdog
from world.process import World, WorldConfig
from world.runtime.membership import Member

RING = "fig4_14_ring"
CASE = ["agents.n=5", "network.uplink_latency=0.04"]  # 2 control periods late
ROGUE = Path(__file__).with_name("rogue.py")


# ------------------------------------------------------------------ the watchdog, pure


def _fly(dog, t, e, p, dt=0.02):
    """Feed one agent's energy and dissipation series; the first time it is flagged."""
    ids = np.array([0])
    for k in range(len(t)):
        if dog.update(t[k], ids, np.array([e[k]]), np.array([p[k]]), np.array([True]),
                      np.array([True])):
            return t[k]
    return None


def test_the_watchdog_passes_a_settling_agent_and_flags_a_sustained_or_growing_one():
    """A damped oscillator (m = 1, k = 10, sigma = 2) settles: never flagged. One whose
    energy stays (a limit cycle pumped as fast as it is damped) or grows is flagged after
    three windows; an explosive rise within one window at once, a transient gain not; a
    non-finite state at once. Each only once."""
    t = np.arange(0, 20, 0.02)
    x = 10 * np.exp(-t) * np.cos(3 * t)  # sigma/2m = 1, omega = 3
    v = np.gradient(x, t)
    e = 0.5 * v**2 + 5 * x**2
    p = 2 * v**2
    dog = lambda: Watchdog(window=0.5, floor=12.5, full=True)  # noqa: E731
    assert _fly(dog(), t, e, p) is None
    # the same motion without the decay: the damping's energy comes back every cycle
    x = 10 * np.cos(3 * t)
    v = np.gradient(x, t)
    hit = _fly(dog(), t, 0.5 * v**2 + 5 * x**2, 2 * v**2)
    assert hit is not None and 1.5 - 1e-9 <= hit <= 2.0
    x = 10 * np.exp(0.3 * t) * np.cos(3 * t)  # growing
    v = np.gradient(x, t)
    assert _fly(dog(), t, 0.5 * v**2 + 5 * x**2, 2 * v**2) is not None
    # an explosive rise: flagged once 10 times the energy it had (1.1 s), not at overflow
    burst = np.where(t < 1.0, 100.0, 100.0 + 1e4 * (t - 1.0))
    assert _fly(dog(), t, burst, np.zeros_like(t)) == pytest.approx(1.1, abs=0.03)
    # a transient gain (a sampled command in a stiff field: +30 % in 0.1 s), then settling
    bump = 2000.0 * np.where(t < 0.1, 1 + 3 * t, 1.3 * np.exp(-(t - 0.1)))
    assert _fly(dog(), t, bump, 2000.0 * np.exp(-t)) is None
    d = dog()
    ids = np.array([0, 1])
    assert d.update(0.0, ids, np.array([1.0, 1.0]), np.zeros(2), np.array([True, False]),
                    np.ones(2, bool)) == [1]
    assert d.update(0.02, ids, np.array([1.0, np.nan]), np.zeros(2), np.array([True, False]),
                    np.ones(2, bool)) == []  # once
    assert d.update(0.04, ids, np.array([1.0, math.inf]), np.zeros(2), np.ones(2, bool),
                    np.ones(2, bool)) == []


def test_the_watchdog_does_not_judge_ticks_its_law_did_not_fly():
    """Ticks whose force the law did not set (no command yet, a failsafe, a saturated
    actuator) restart the agent's window: energy that rises then is not the loop's."""
    t = np.arange(0, 5, 0.02)
    e = 100.0 + 1e4 * t  # rises fast: flagged when flown
    dog = Watchdog(window=0.5, floor=12.5, full=True)
    ids = np.array([0])
    flagged = [dog.update(tk, ids, np.array([ek]), np.zeros(1), np.ones(1, bool),
                          np.array([False])) for tk, ek in zip(t, e, strict=True)]
    assert not any(flagged)


# ------------------------------------------------------------------ in memory (fast)


def test_lockstep_late_commands_unbounded_the_watchdog_flags_and_the_run_finishes():
    """In memory: the case, 3 s, no actuator limit. Every agent whose loop diverges is
    flagged once and flies its failsafe to the end; the states stay finite and the run
    returns its result (no agent removed, none re-admitted)."""
    got, world = in_memory(RING, [*CASE, "t_end=3.0"])
    flagged = [e for e in world.events if e["event"] == "diverged"]
    assert 3 in {e["agent"] for e in flagged}
    assert len(flagged) == len({e["agent"] for e in flagged})  # once each
    assert world.stats.failsafe > 0
    assert not [e for e in world.events if e["event"] in ("fail", "join") and e["t"] > 0]
    assert np.isfinite(got["final"]["positions"]).all()
    assert got["final"]["ids"] == [0, 1, 2, 3, 4]


def test_lockstep_late_commands_with_an_actuator_limit_converge_unflagged():
    """The same delayed loop, saturated at 50 N: no agent diverges, the ring forms (every
    agent within 1 cm of r = 10 m at 20 s)."""
    got, world = in_memory(RING, [*CASE, "t_end=20.0", "actuator.u_max=50.0"])
    assert not [e for e in world.events if e["event"] == "diverged"]
    pos = np.array(got["final"]["positions"])
    assert np.abs(np.hypot(pos[:, 0], pos[:, 1]) - 10.0).max() < 0.01


def test_a_non_finite_command_puts_its_vehicle_in_failsafe_and_is_reported_once():
    """A command whose u holds NaN (crafted: the encoder refuses one) from a flying agent:
    dropped, and that vehicle flies its failsafe at the next tick; one bad_message event
    however many come."""
    world = World(WorldConfig(scenario(RING, ["agents.n=2", "t_end=1.0"]), quiet=True),
                  MemoryBus())
    world.members.agents = {0: Member("n0", 1, "h", 0.0), 1: Member("n1", 2, "h", 0.0)}
    good = encode(Command(tick=1, id=1, u=np.array([12345.0, 0.0, 0.0]), mode="law",
                          formation=0))
    bad = good.replace(np.float64(12345.0).tobytes(), np.float64(np.nan).tobytes())
    assert bad != good
    for _ in range(5):
        world._handle((Keys().cmd(1), bad))
    assert world.commands.garbled == {1}
    assert sum(1 for e in world.events if e["event"] == "bad_message") == 1
    assert world.ctx.bad_counts["agent/1"] == 5


# ------------------------------------------------------------------ real processes


def test_real_processes_late_commands_unbounded_flagged_once_result_written(tmp_path):
    """`swarm up`, lockstep, the case for 4 s, access control on: the world flags each
    diverging agent once, exits 0 with its result, and the flight record ends with the
    result frame. No bad message (no agent computed from a non-finite state), no removal."""
    got = swarm_up(RING, [*CASE, "t_end=4.0"], tmp_path)
    kinds = [e["event"] for e in got["events"]]
    flagged = [e["agent"] for e in got["events"] if e["event"] == "diverged"]
    assert 3 in flagged and len(flagged) == len(set(flagged))
    assert "fail" not in kinds and got["runtime"]["bad_messages"] == 0
    assert got["runtime"]["failsafe_ticks"] > 0
    rec = read_record(tmp_path / "run" / "flight.rec")
    assert rec.complete and rec.result["runtime"]["failsafe_ticks"] > 0
    assert sorted(e["agent"] for e in rec.events if e["event"] == "diverged") == sorted(
        flagged)


def _load(tmp_path):
    """Another swarm alongside: 30 agent processes, lockstep, as fast as they go."""
    run = tmp_path / "load"
    return subprocess.Popen(
        [sys.executable, "-m", "swarm", "up", RING, "--headless", "--clock", "lockstep",
         "--set", "agents.n=30", "--set", "t_end=100000", "--connect", free_endpoint(),
         "--run-dir", str(run)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)


def _stop(p):
    import os
    import signal

    os.killpg(p.pid, signal.SIGINT)
    try:
        p.wait(30)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(10)


@pytest.mark.timeout(600)
def test_realtime_under_load_the_default_actuator_limit_keeps_the_ring_stable(tmp_path):
    """Realtime, 10 s, the case's 40 ms uplink latency, with a 30-agent lockstep swarm
    running alongside: the world flies runtime.u_max (the scenario sets no limit), no agent
    diverges, and the ring forms (every agent within 5 cm of r = 10 m). The control: the
    same run with runtime.u_max = inf flags agent 3."""
    load = _load(tmp_path)
    try:
        time.sleep(2.0)  # its agents flying
        got = swarm_up(RING, [*CASE, "t_end=10.0"], tmp_path / "a", clock="realtime")
        off = swarm_up(RING, [*CASE, "t_end=3.0", "runtime.u_max=inf"], tmp_path / "b",
                       clock="realtime")
        assert load.poll() is None  # the load ran throughout
    finally:
        _stop(load)
    log = (tmp_path / "a" / "run" / "world.log").read_text()
    assert "the actuator limit is runtime.u_max = 50" in log
    assert not [e for e in got["events"] if e["event"] == "diverged"]
    pos = np.array(got["final"]["positions"])
    assert np.abs(np.hypot(pos[:, 0], pos[:, 1]) - 10.0).max() < 0.05
    assert got["stages"][0]["max_control_force"] <= 50.0 + 1e-9
    assert 3 in [e["agent"] for e in off["events"] if e["event"] == "diverged"]


def test_realtime_a_hung_agents_vehicle_flies_its_failsafe_within_the_command_timeout(
        tmp_path):
    """Realtime, agent 2 SIGSTOPped at t = 2 s: its last command is not flown for longer
    than runtime.command_timeout (5 control periods, 0.1 s): a command_timeout event for
    agent 2 within that time plus a period of the hang, before the heartbeat's timeout
    (1 s) removes it; its failsafe ticks are counted."""
    over = ["agents.n=5", "t_end=5.0", 'faults=[{t = 2.0, ids = [2], how = "hang"}]']
    got = swarm_up(RING, over, tmp_path, clock="realtime")
    ev = got["events"]
    stale = [e for e in ev if e["event"] == "command_timeout" and e["agent"] == 2]
    fail = [e for e in ev if e["event"] == "fail" and 2 in e.get("ids", [])]
    assert stale and fail, ev
    assert 2.0 + 0.1 <= stale[0]["t"] <= 2.0 + 0.1 + 0.04, stale[0]
    assert stale[0]["t"] < fail[0]["t"]
    assert got["runtime"]["stale_ticks"] >= 5


def test_a_rogue_non_finite_command_is_reported_once_and_the_swarm_flies_on(tmp_path):
    """A process holding agent 2's own credentials puts commands whose u is NaN on its key
    for 4 s through a lockstep run: one bad_message event, every one counted, agent 2's
    vehicle flown in failsafe at the tick after each, and no agent removed or
    re-admitted."""
    endpoint, rogue = free_endpoint(), {}

    def on_start(procs):
        rogue["p"] = subprocess.Popen(
            [sys.executable, str(ROGUE), endpoint, str(procs.run_dir / "credentials" /
                                                     "agent-2"), "nan", "4"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROGUE.parents[1])

    got = swarm_up(RING, ["agents.n=5", "t_end=10.0"], tmp_path, connect=endpoint,
                   on_start=on_start)
    out, err = rogue["p"].communicate(timeout=60)
    assert rogue["p"].returncode == 0, err
    sent = json.loads(out)["puts"]
    bad = [e for e in got["events"] if e["event"] == "bad_message"]
    assert len(bad) == 1 and "agent/2" in bad[0]["text"] and "NaN" in bad[0]["text"]
    assert 0 < got["runtime"]["bad_messages"] <= sent
    assert got["runtime"]["failsafe_ticks"] > 0
    assert not [e for e in got["events"] if e["event"] in ("fail", "join") and e["t"] > 0]
    assert got["final"]["ids"] == [0, 1, 2, 3, 4]
