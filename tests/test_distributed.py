"""The distributed runtime with real parts: `swarm up` starts a zenoh router on 127.0.0.1,
the world and one OS process per agent; lockstep unless said (exact, never flaky).

* faithful: Fig. 4.14's ring (N = 12) and Fig. 4.32's reconfiguration give the batch
  simulator's final positions to 1e-9 relative (they are in fact equal bit for bit);
* robust: a 20-agent ring under 100 ms latency, 20 ms jitter and 20 % loss on every link
  forms (mean radius within 5 %) without collisions; with 100 % loss to one agent, that
  agent goes failsafe and nobody collides;
* SIGKILL of an agent is seen within 1 s and the agent removed; a new process joins;
* a hung agent (SIGSTOP) is seen by its missing heartbeat, in both clock modes;
* bad configuration (no router, port in use) is one line and exit 2.
"""

import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from swarm.up import free_endpoint
from tests.runtime_util import Driver, batch_json, rel_diff, swarm_up

#: a ring whose force is bounded (Eq. 5.6, Ch = Cz = 2 N, r = 10 m) with Fig. 4.14's
#: agents: under a ~0.25 s loop delay (100 ms each way plus the hold) the cubic pitchfork
#: ring of Fig. 4.14 has almost no phase margin near the ring (8 deg at mu = -5) and its
#: unbounded far-field force wrecks it; the bounded one keeps a wide margin.
BOUNDED = ['steering={kind="bounded_ring", r=10.0, Ch=2.0, Cz=2.0}', "control.dt=0.1"]
IMPAIRED = ["network.latency=0.1", "network.jitter=0.02", "network.loss=0.2"]


def _radius(out):
    p = np.asarray(out["final"]["positions"])
    return np.hypot(p[:, 0], p[:, 1])


def test_fig4_14_distributed_equals_the_batch_run(tmp_path):
    """Fig. 4.14, N = 12, to t = 20 s (1,000 control ticks; the full 800 s adds nothing to
    the comparison): tolerance 1e-9 relative (DESIGN.md section 4)."""
    over = ["agents.n=12", "t_end=20.0"]
    got = swarm_up("fig4_14_ring", over, tmp_path)
    ref = batch_json("fig4_14_ring", over)
    assert got["final"]["ids"] == ref["final"]["ids"]
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) <= 1e-9
    assert got["runtime"]["late_commands"] == 0 and got["runtime"]["bad_messages"] == 0
    assert got["metrics"]["min_separation"] == ref["metrics"]["min_separation"]


def test_fig4_32_reconfiguration_distributed_equals_the_batch_run(tmp_path):
    """Fig. 4.32: double ring -> cluster -> ring, the formation commands applied at their
    sim time by every agent; 12 agents, control at 20 Hz (1,200 ticks): 1e-9 relative."""
    over = ["agents.n=12", "control.dt=0.05"]
    got = swarm_up("fig4_32_pitchfork", over, tmp_path)
    ref = batch_json("fig4_32_pitchfork", over)
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) <= 1e-9
    for g, r in zip(got["stages"], ref["stages"], strict=True):
        assert g["pattern"]["pattern_error"] == pytest.approx(r["pattern"]["pattern_error"],
                                                              rel=1e-9, abs=1e-12)


def test_ring_forms_under_latency_jitter_and_loss(tmp_path):
    """20 agents, 100 ms latency, 20 ms jitter, 20 % loss on every link (both ways): the
    ring forms, mean radius within 5 % of 10 m, no collisions."""
    got = swarm_up("fig4_14_ring", ["agents.n=20", "t_end=40.0", *BOUNDED, *IMPAIRED],
                   tmp_path)
    rt = got["runtime"]
    assert 0.15 < rt["sense_lost"] / rt["sense_sent"] < 0.25  # the loss was there
    assert abs(_radius(got).mean() - 10.0) < 0.5
    assert got["metrics"]["collisions"] == 0


@pytest.mark.parametrize(("clock", "speed"), [("lockstep", None), ("realtime", 3.0)])
def test_total_loss_to_one_agent_puts_it_in_failsafe_and_the_rest_stay_safe(tmp_path, clock,
                                                                            speed):
    """The watchdog counts sim time by the world's clock (lockstep) or by the agent's own
    wall clock at the run's speed (realtime)."""
    driver = Driver(free_endpoint())
    got = swarm_up("fig4_14_ring", ["agents.n=8", "t_end=15.0", *BOUNDED,
                                    'links=[{agent = 3, direction = "down", loss = 1.0}]'],
                   tmp_path, driver, clock=clock, speed=speed)
    states = [(e.agent, e.text) for _, e in driver.events if e.kind == "state"]
    assert (3, "agent 3 is failsafe") in states
    assert got["runtime"]["failsafe_ticks"] > 0
    assert got["metrics"]["collisions"] == 0
    others = np.array([r for i, r in zip(got["final"]["ids"], _radius(got), strict=True)
                       if i != 3])
    assert abs(others.mean() - 10.0) < 0.5


def test_sigkill_is_detected_within_a_second_and_a_new_process_joins(tmp_path):
    """Agent 3 is SIGKILLed at t = 5 s: the world removes it (its liveliness token goes)
    within 1 s; a new agent process started right after joins (when it is up: a fresh
    interpreter takes seconds, lockstep does not wait for it) as agent 10; the ring of 10
    re-forms without collisions."""
    killed = {}

    def kill(procs, d):
        killed["wall"] = time.monotonic()
        procs.procs["agent-3"].send_signal(signal.SIGKILL)

    driver = Driver(free_endpoint()).at(5.0, kill).at(5.5, lambda p, d: d.start_agent("new"))
    # a process nobody asked for joins only without access control (with it, the world
    # admits the agents it expects: tests/test_security.py)
    got = swarm_up("fig4_14_ring", ["agents.n=10", "t_end=120.0", *BOUNDED], tmp_path, driver,
                   auth=False)
    fails = [(w, e) for w, e in driver.events if e.kind == "fail" and e.agent == 3]
    assert fails and "liveliness" in fails[0][1].text
    assert fails[0][0] - killed["wall"] < 1.0
    joins = [e.agent for _, e in driver.events if e.kind == "join"]
    assert 10 in joins
    assert 3 not in got["final"]["ids"] and 10 in got["final"]["ids"] and got["n"] == 10
    assert got["metrics"]["collisions"] == 0
    assert abs(_radius(got).mean() - 10.0) < 0.5


@pytest.mark.parametrize(("clock", "speed"), [("lockstep", None), ("realtime", 2.0)])
def test_a_hung_agent_is_detected_by_its_missing_heartbeat(tmp_path, clock, speed):
    """SIGSTOP keeps the process (and its liveliness token) alive: only the application
    heartbeat (runtime.heartbeat_timeout = 1 s) can tell. SIGCONT afterwards lets it see
    it was removed and join again, as agent 2."""
    def stop(procs, d):
        procs.procs["agent-2"].send_signal(signal.SIGSTOP)

    def cont(procs, d):
        procs.procs["agent-2"].send_signal(signal.SIGCONT)

    driver = Driver(free_endpoint()).at(3.0, stop).at(9.0, cont)
    got = swarm_up("fig4_14_ring", ["agents.n=6", "t_end=12.0", *BOUNDED], tmp_path,
                   driver, clock=clock, speed=speed)
    fails = [e for _, e in driver.events if e.kind == "fail" and e.agent == 2]
    assert fails and "heartbeat" in fails[0].text
    back = [e for _, e in driver.events if e.kind == "join" and "rejoined" in e.text]
    assert [e.agent for e in back] == [2] and back[0].t > fails[0].t
    assert got["final"]["ids"] == list(range(6))
    assert got["runtime"]["clock"] == clock


def _swarm(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "swarm", *args], capture_output=True,
                          text=True, timeout=timeout)


def _fifo_permitted(priority: int) -> bool:
    """Whether a process here may run at SCHED_FIFO ``priority`` (root, CAP_SYS_NICE or an
    RLIMIT_RTPRIO), asked of a child so this one's scheduling stays as it is."""
    probe = ("import os; os.sched_setscheduler(0, os.SCHED_FIFO, "
             f"os.sched_param({priority}))")
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


@pytest.mark.parametrize("asked", [None, 0])
def test_a_realtime_world_runs_its_clock_and_zenohs_threads_at_sched_fifo(tmp_path, asked):
    """realtime: the world asks for SCHED_FIFO 10 (the default; `--rt-priority 0`: not) before
    it opens its session, so zenoh's threads inherit it, and says in its log and its JSON
    what it got: where permitted, its main thread and zenoh's (at least one) run at it;
    where not, it runs on at an ordinary priority and says why."""
    got = swarm_up("fig4_14_ring", ["agents.n=2", "t_end=1.0", *BOUNDED], tmp_path,
                   clock="realtime", rt_priority=asked)
    rt = got["runtime"]
    log = (tmp_path / "run" / "world.log").read_text().splitlines()
    if asked == 0:
        assert rt["rt_priority"] == rt["rt_threads"] == 0
        assert "world: ordinary priority (--rt-priority 0)" in log
    elif _fifo_permitted(10):
        assert rt["rt_priority"] == 10 and rt["rt_threads"] >= 2, rt
        assert ("world: the clock and zenoh's threads at SCHED_FIFO priority 10 "
                "(--rt-priority 0: not)") in log
    else:
        assert rt["rt_priority"] == rt["rt_threads"] == 0
        assert any("SCHED_FIFO priority 10 not permitted" in line for line in log), log
    assert rt["commands_received"] > 0 and rt["commands_unanswered"] == 0


def test_the_world_says_why_it_runs_at_an_ordinary_priority(monkeypatch):
    """Where SCHED_FIFO is not permitted (an ordinary user) or not there (not Linux), the
    world runs on and its log line says so; 0 asks for nothing."""
    import os

    from world.process import realtime_priority

    def refused(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refused)
    got, note = realtime_priority(10)
    assert got == 0 and note.startswith("ordinary priority: SCHED_FIFO priority 10 not "
                                        "permitted (it needs root, CAP_SYS_NICE or an "
                                        "RLIMIT_RTPRIO of 10)")
    monkeypatch.delattr(os, "sched_setscheduler")
    assert realtime_priority(10) == (0, "ordinary priority: no SCHED_FIFO priority 10 on "
                                        "this system")
    assert realtime_priority(0) == (0, "ordinary priority (--rt-priority 0)")


def test_unreachable_router_is_one_line_and_exit_2():
    r = _swarm("agent", "--connect", free_endpoint(), "--join-timeout", "1")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--connect tcp/127.0.0.1:" in lines[0]
    assert "Traceback" not in r.stderr


def test_a_bad_law_parameter_stops_swarm_up_before_any_process_starts(tmp_path):
    r = _swarm("up", "fig4_14_ring", "--headless", "--set", "steering.mu=oops",
               "--connect", free_endpoint(), "--run-dir", str(tmp_path / "run"))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "swarm up: --set: steering.mu: must be a number, got 'oops'"]
    assert not (tmp_path / "run").exists()


def test_port_in_use_is_one_line_and_exit_2(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
        for args in (("router", "--listen", endpoint),
                     ("up", "fig4_14_ring", "--headless", "--connect", endpoint,
                      "--run-dir", str(tmp_path / "run"))):
            r = _swarm(*args)
            assert r.returncode == 2, r.stderr
            last = r.stderr.strip().splitlines()[-1]
            assert "Address already in use" in last and "Traceback" not in r.stderr


def test_scheduled_faults_spawn_and_remove_processes_and_still_equal_the_batch_run(tmp_path):
    """A fault schedule in lockstep: at t = 1 s two agents are added (the world asks the
    launcher for two new processes and waits for them), at t = 2 s agent 1 is removed (its
    process is told to leave). The same random draws as the batch run: equal to 1e-9."""
    over = ["agents.n=4", "t_end=3.0", "control.dt=0.02",
            "faults=[{t = 1.0, add = 2}, {t = 2.0, ids = [1]}]"]
    got = swarm_up("fig4_14_ring", over, tmp_path)
    ref = batch_json("fig4_14_ring", over)
    assert got["final"]["ids"] == ref["final"]["ids"] == [0, 2, 3, 4, 5]
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) <= 1e-9
    assert "leaving: removed by the scenario's fault schedule" in (
        tmp_path / "run" / "agent-1.log").read_text()


def test_garbage_on_the_real_bus_is_counted_and_changes_nothing(tmp_path):
    """During a lockstep run a rogue client puts malformed msgpack, a wrong schema version,
    NaN, an oversized payload, an impersonated id and an unknown id on the world's and the
    agents' keys: the world counts them, logs once per sender, and the result still equals
    the batch run. Without access control, so that every piece of garbage reaches the
    world's decoders (with it, the router drops most of it: tests/test_security.py)."""
    import msgpack

    from swarm_protocol.keys import Keys
    from swarm_protocol.messages import EXAMPLES, MAX_BYTES, encode
    from swarm_protocol.zenoh_bus import ZenohBus

    k = Keys()
    wrong_version = EXAMPLES["command"].to_wire() | {"v": 9}
    nan_cmd = EXAMPLES["command"].to_wire() | {"id": 9, "u": {
        "shape": [3], "data": np.array([np.nan, 0.0, 0.0]).tobytes()}}
    # the oversized payload goes last: zenoh drops what queues behind 8 MB (its default
    # congestion control for a put), so only the six before it are sure to be counted
    junk = [(k.cmd(0), b"\xc1\xc1"), (k.cmd(1), msgpack.packb(wrong_version)),
            (k.cmd(9), msgpack.packb(nan_cmd)),  # (on a flying agent's key its vehicle
            # flies its failsafe: tests/test_divergence.py)
            (k.cmd(3), encode(EXAMPLES["command"])),  # id 7 on agent 3's key
            (k.heartbeat(42), encode(EXAMPLES["heartbeat"])), (k.join, b"junk"),
            (k.sense(0), b"\xff"), (k.formation(0), b"\x01"), (k.tick, b""),
            (k.gs_cmd, b"\x92"), (k.ack(1), encode(EXAMPLES["ack"])),  # id 7 on 1's key
            (k.cmd(2), b"\x00" * (MAX_BYTES + 10))]

    rogue: list = []

    def connect(procs, d):  # at the first telemetry: the router is up
        rogue.append(ZenohBus(d.endpoint))
        for key, _ in junk:
            rogue[0].declare(key)  # routes settle before the flood

    def flood(procs, d):  # sent at t = 1 s of 20 (a thousand ticks): seconds to spare
        for key, payload in junk:
            rogue[0].put(key, payload)

    over = ["agents.n=4", "t_end=20.0"]
    driver = Driver(free_endpoint()).at(0.0, connect).at(1.0, flood)
    try:
        got = swarm_up("fig4_14_ring", over, tmp_path, driver, auth=False)
    finally:
        for bus in rogue:
            bus.close()
    ref = batch_json("fig4_14_ring", over)
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) <= 1e-9
    assert got["runtime"]["bad_messages"] >= 8 and got["runtime"]["bad_senders"] >= 6
    assert got["runtime"]["commands_received"] == 4 * 1000  # every agent, every tick
    bad_events = [e for _, e in driver.events if e.kind == "bad_message"]
    assert len(bad_events) == got["runtime"]["bad_senders"]  # once per sender
    assert "dropped a bad message" in (tmp_path / "run" / "agent-0.log").read_text()


def test_ctrl_c_stops_every_process_and_leaves_no_orphan(tmp_path):
    endpoint = free_endpoint()
    run = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "swarm", "up", "fig4_14_ring", "--headless",
                          "--set", "agents.n=4", "--set", "runtime.clock=\"realtime\"",
                          "--connect", endpoint, "--run-dir", str(run)],
                         stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (run / "agent-3.log").exists():
        time.sleep(0.2)
    time.sleep(3.0)  # running (realtime: 800 s of sim time ahead)
    p.send_signal(signal.SIGINT)
    t0 = time.monotonic()
    _, err = p.communicate(timeout=30)
    assert time.monotonic() - t0 < 10.0
    assert p.returncode == 130 and "interrupted" in err
    left = subprocess.run(["pgrep", "-f", endpoint], capture_output=True, text=True)
    assert left.stdout.strip() == "", left.stdout


def test_a_zenoh_channel_wakes_its_own_thread_and_nothing_else():
    """ZenohBus.channel (the agent's sense path): puts from another session arrive in
    order; wake() gives its own reader an empty payload, and only it: the wake stays in
    the session (Locality.SESSION_LOCAL), so another subscriber of the key sees none."""
    from swarm_protocol.bus import Inbox
    from swarm_protocol.zenoh_bus import ZenohBus, open_router

    endpoint = free_endpoint()
    router = open_router(endpoint)
    try:
        with ZenohBus(endpoint) as world, ZenohBus(endpoint) as agent, \
                ZenohBus(endpoint) as other:
            ch = agent.channel("swarm/v1/t/agent/0/sense")
            spy = Inbox()
            other.subscribe("swarm/v1/t/agent/0/sense", spy)
            time.sleep(0.5)  # the subscriptions reach the router
            for i in range(3):
                world.put("swarm/v1/t/agent/0/sense", b"sense %d" % i)
            assert [ch.recv() for _ in range(3)] == [b"sense 0", b"sense 1", b"sense 2"]
            ch.wake()
            assert ch.recv() == b""
            time.sleep(0.3)
            assert [p for _, p in spy.drain()] == [b"sense 0", b"sense 1", b"sense 2"]
    finally:
        router.close()


_DIRECT = """
import sys, threading, time
from swarm_protocol.bus import Inbox
from swarm_protocol.zenoh_bus import ZenohBus
for _ in range(5):
    with ZenohBus(sys.argv[1], direct=True) as bus:
        inbox, before = Inbox(), threading.active_count()
        for i in range(50):
            bus.subscribe(f"t/flood/{i}", inbox)
        bus.subscribe("t/wild/*", inbox)
        threads = threading.active_count() - before
        keys, deadline = set(), time.monotonic() + 10.0
        while time.monotonic() < deadline and not {"t/flood/7", "t/wild/x"} <= keys:
            item = inbox.get(1.0)
            if item is not None:
                keys.add(item[0])
        busy = sum(k * k for k in range(300_000))  # the GIL held while the flood goes on
    print(threads, "t/flood/7" in keys, "t/wild/x" in keys, flush=True)
"""
_FLOOD = """
import sys
from swarm_protocol.zenoh_bus import ZenohBus
with ZenohBus(sys.argv[1]) as bus:
    i = 0
    while True:
        bus.put(f"t/flood/{i % 50}", b"x" * 200)
        bus.put("t/wild/x", b"y")
        i += 1
"""


def test_a_direct_session_delivers_on_zenohs_thread_and_closes_under_a_flood():
    """ZenohBus(direct=True), the world's: callbacks on zenoh's receive thread, no Python
    thread per subscription (51 here), an exact subscription's items under its own key, a
    wildcard's under the sample's; and close() returns while a flood still pours in and
    the main thread holds the GIL in Python (undeclared with the GIL released), 5 rounds
    in one process (a hang would be the 120 s timeout)."""
    from swarm_protocol.zenoh_bus import open_router

    endpoint = free_endpoint()
    router = open_router(endpoint)
    flood = subprocess.Popen([sys.executable, "-c", _FLOOD, endpoint])
    try:
        out = subprocess.run([sys.executable, "-c", _DIRECT, endpoint], capture_output=True,
                             text=True, timeout=120)
    finally:
        flood.kill()
        flood.wait()
        router.close()
    assert out.returncode == 0, out.stderr[-2000:]
    rounds = out.stdout.splitlines()
    assert rounds == ["0 True True"] * 5, rounds


def test_a_large_message_travels_without_shared_memory():
    """zenoh's default would put a message over 3 KB (a formation's tables, a telemetry
    frame) in a 16 MB shared-memory pool that every receiver maps and faults in (60 agents
    doing so at once stalled a realtime start for a second); the bus turns that off, so
    neither side maps a zenoh segment and the bytes arrive whole."""
    from swarm_protocol.bus import Inbox
    from swarm_protocol.zenoh_bus import ZenohBus, open_router

    def zenoh_segments():
        with open("/proc/self/maps") as f:
            return [line for line in f if ".zenoh" in line]

    endpoint = free_endpoint()
    router = open_router(endpoint)
    try:
        with ZenohBus(endpoint) as world, ZenohBus(endpoint) as agent:
            inbox = Inbox()
            agent.subscribe("swarm/v1/t/agent/0/formation", inbox)
            time.sleep(0.5)  # the subscription reaches the router
            big = bytes(range(256)) * 64  # 16 KB
            world.put("swarm/v1/t/agent/0/formation", big)
            assert inbox.get(10.0) == ("swarm/v1/t/agent/0/formation", big)
            assert zenoh_segments() == []
    finally:
        router.close()
