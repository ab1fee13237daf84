"""`swarm up` as the main job, and fault injection: the demo, the console on the
terminal, the fault schedule and the console's faults, on real processes and a real zenoh
router on 127.0.0.1, lockstep unless said.

* Fig. 5.14 distributed: 10 of 30 agent processes SIGKILLed; the 20 survivors re-form one
  evenly spaced ring (the batch test's tolerances: radius 2 %, gaps 10 %), no collision;
* Fig. 5.15 distributed: 20 new processes join a cluster of 30; one cluster of 50;
* a hung agent (SIGSTOP) is removed for its silent heartbeat and rejoins after SIGCONT;
* the world crashes: every agent goes failsafe and exits by itself, no orphan remains,
  `swarm up` says so and exits non-zero;
* the router restarts: every client reconnects, sim time holds meanwhile, and the lockstep
  run ends exactly as the batch simulator's (1e-9 relative);
* the console of `swarm up` in a pseudo-terminal: status, hang, quit stops everything.
"""

import json
import math
import os
import subprocess
import sys
import time

import numpy as np
import pexpect
import pytest

from engine.run import run_scenario
from ground_station.core.commands import CommandError, parse
from swarm.sinks import Sinks, launch_sinks
from swarm.up import UpError, free_endpoint
from swarm_protocol.scenario import ScenarioError
from tests.runtime_util import Driver, batch_json, rel_diff, scenario, swarm_up
from tests.screen import Screen
from tests.shapes import angular_gaps, cluster


def _orphans(endpoint):
    left = subprocess.run(["pgrep", "-f", endpoint], capture_output=True, text=True)
    return left.stdout.strip()


# ------------------------------------------------------------------ the demo (batch)


def test_the_demo_shows_four_patterns_without_a_collision():
    """`swarm up`'s default ("demo"): a double ring at r -/+ sqrt(mu) = 3.27 / 6.73 m with
    10 agents on each (within 0.1 m), one cluster about the origin (the 0D attractor), one
    ring of 4 m (within 0.1 m: repulsion holds it slightly out), the Hopf limit cycle of
    sqrt(16) = 4 m (within 0.05 m); no pair closer than d_collision, the actuator limit
    (5 N) never exceeded."""
    out = run_scenario(scenario("demo")).to_json()
    st = out["stages"]
    assert [s["steering"]["kind"] for s in st] == ["pitchfork_ring", "point",
                                                   "pitchfork_ring", "hopf"]
    rings = st[0]["pattern"]["groups"]
    assert [g["count"] for g in rings] == [10, 10]
    np.testing.assert_allclose([g["mean_radius"] for g in rings], [3.268, 6.732], atol=0.1)
    (cluster,) = st[1]["pattern"]["groups"]
    assert cluster["kind"] == "point" and cluster["count"] == 20
    assert np.linalg.norm(cluster["mean_position"]) < 0.5
    assert abs(st[2]["pattern"]["groups"][0]["mean_radius"] - 4.0) < 0.1
    (cycle,) = st[3]["pattern"]["groups"]
    assert cycle["kind"] == "limit_cycle" and abs(cycle["mean_radius"] - 4.0) < 0.05
    assert out["metrics"]["collisions"] == 0
    assert out["metrics"]["max_control_force"] <= 5.0 + 1e-9


# ------------------------------------------------------------------ faults: the schema


@pytest.mark.parametrize(("fault", "where"), [
    ('{t = 5.0, remove = 2, how = "hung"}', "faults[0].how: unknown value 'hung'"),
    ('{t = 5.0, remove = 2, hang_for = 3.0}', 'faults[0].hang_for: needs how = "hang"'),
    ('{t = 5.0, crash = "router"}', "faults[0].crash: unknown value 'router'"),
    ('{t = 5.0, router = "reboot"}', "faults[0].router: unknown value 'reboot'"),
    ('{t = 5.0, router = "restart", down = -1.0}', "faults[0].down: must be >= 0"),
    ('{t = 5.0, net = "sense"}', "faults[0]: net needs at least one of latency"),
    ('{t = 5.0, net = "uplink", loss = 0.5}', "faults[0].net: unknown value 'uplink'"),
    ('{t = 5.0, net = "all", loss = 1.5}', "faults[0].loss: must be a probability"),
    ('{t = 5.0, add = 2, loss = 0.5}', "faults[0].loss: does not go with add"),
    ('{t = 5.0, crash = "world", remove = 2}', "faults[0]: needs exactly one of"),
])
def test_a_bad_fault_entry_names_its_key(fault, where):
    with pytest.raises(ScenarioError, match=where.replace("(", r"\(").replace("[", r"\[")):
        scenario("fig4_14_ring", [f"faults=[{fault}]"])


def test_the_batch_simulator_notes_process_faults_and_removes_killed_agents():
    """A world crash, a router restart and a radio change are process faults: the batch
    run records each with a note and goes on; agents killed or hung are removed at once,
    as `remove` would (the same random pick)."""
    faults = ('faults=[{t = 1.0, crash = "world"}, {t = 1.5, router = "restart"}, '
              '{t = 2.0, net = "all", loss = 0.5}, {t = 2.5, remove = 2, how = "kill"}, '
              '{t = 3.0, ids = [0], how = "hang", hang_for = 1.0}]')
    out = run_scenario(scenario("fig4_14_ring", ["agents.n=8", "t_end=4.0", faults]))
    kinds = [(e["event"], "note" in e) for e in out.events]
    assert kinds == [("crash", True), ("router", True), ("net", True), ("remove", False),
                     ("remove", True)]
    plain = run_scenario(scenario("fig4_14_ring", [
        "agents.n=8", "t_end=4.0", "faults=[{t = 2.5, remove = 2}, {t = 3.0, ids = [0]}]"]))
    assert out.final_ids.tolist() == plain.final_ids.tolist()
    assert len(out.final_ids) == 5


# ------------------------------------------------------------------ launch choices


@pytest.mark.parametrize(("given", "headless", "env", "want", "says"), [
    (Sinks(), False, {"DISPLAY": ":0"}, Sinks(spawn=True), "a display is there"),
    (Sinks(), False, {}, Sinks(web=9090), "no display: the web viewer"),
    (Sinks(bind="0.0.0.0"), False, {}, Sinks(web=9090, bind="0.0.0.0"),
     "viewer is OPEN TO THE NETWORK on 0.0.0.0"),
    (Sinks(), True, {"DISPLAY": ":0"}, Sinks(), "telemetry: none (headless)"),
    (Sinks(rrd="x.rrd"), False, {}, Sinks(rrd="x.rrd"), "the recording x.rrd (as asked)"),
])
def test_swarm_up_says_where_its_telemetry_goes(given, headless, env, want, says):
    got, line = launch_sinks(given, headless, None, env)
    assert got == want and says in line


def test_record_adds_the_rerun_file_to_whatever_else_is_chosen():
    got, line = launch_sinks(Sinks(), False, "run/telemetry.rrd", {})
    assert got == Sinks(web=9090, rrd="run/telemetry.rrd")
    assert "web viewer on port 9090 and the recording run/telemetry.rrd" in line


@pytest.mark.parametrize(("line", "args"), [
    ("hang 2 3 for=5s", {"ids": [2, 3], "for": 5.0}),
    ("hang 4", {"ids": [4]}),
    ("cont 2", {"ids": [2]}),
    ("crash world", {}),
    ("router restart", {"down": 1.0}),
    ("router restart down=500ms", {"down": 0.5}),
])
def test_the_console_fault_commands(line, args):
    assert parse(line).args == args


@pytest.mark.parametrize(("line", "word"), [
    ("hang", "give the agent ids"), ("hang x", "'x' is not a whole number"),
    ("hang 2 for=0", "must be > 0"), ("cont 2 for=1s", "only hang takes a time"),
    ("crash agent", "use crash world"), ("router stop", "use router restart"),
    ("router restart up=2", "up=: unknown"),
])
def test_a_bad_fault_command_names_the_word_at_fault(line, word):
    with pytest.raises(CommandError, match=word):
        parse(line)


# ------------------------------------------------------------------ distributed


def test_fig5_14_distributed_ten_processes_sigkilled_the_survivors_reform_one_ring(tmp_path):
    """Fig. 5.14 with its fault as SIGKILL (faults[0].how = "kill"): at t = 60 s the world
    kills 10 of the 30 agent processes (the batch run's random pick); it finds out from
    their liveliness tokens and removes them; the 20 survivors re-form one ring of radius
    10 m (each within 2 %) evenly spaced (gaps within 10 % of 18 deg), no collisions,
    by t = 120 s (the figure runs to 160 s; the batch run's gaps are then within 6.5 %, at
    160 s within 4.7 %). Control at 20 Hz (2,400 lockstep ticks)."""
    over = ['faults[0].how="kill"', "control.dt=0.05", "t_end=120.0"]
    got = swarm_up("fig5_14_failure", over, tmp_path)
    kill = [e for e in got["events"] if e["event"] == "fault"]
    assert kill and "SIGKILL to agents" in kill[0]["text"]
    fails = [e for e in got["events"] if e["event"] == "fail" and "agent" in e]  # world's
    gone = sorted(e["agent"] for e in fails)
    assert len(gone) == 10 and all("liveliness token lost" in e["text"] for e in fails)
    ref = batch_json("fig5_14_failure", over[1:])
    assert gone == ref["events"][0]["ids"]  # the same ten
    p = np.asarray(got["final"]["positions"])
    assert p.shape[0] == 20 and not set(gone) & set(got["final"]["ids"])
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 1]), 10.0, rtol=0.02)
    np.testing.assert_allclose(angular_gaps(p), 2 * math.pi / 20, rtol=0.1)
    assert got["metrics"]["collisions"] == 0


def test_fig5_15_distributed_twenty_new_processes_join_one_cluster_of_fifty(tmp_path):
    """Fig. 5.15: at t = 30 s the world asks the launcher for 20 agent processes and waits
    for them to join; by t = 40 s (the figure runs to 80 s; control at 50 Hz here, 2,000
    lockstep ticks; at 20 Hz the sampled control diverges within 2 s) the 50 form one
    cluster: centre within 0.01 m of the origin, every agent within 1.5 m of another, one
    connected group, as in the batch test; and the run is the batch run's to 1e-9 relative
    (the newcomers' random placement included, and with it the scenario's close pairs:
    collisions counted alike in both)."""
    over = ["t_end=40.0", "control.dt=0.02"]
    got = swarm_up("fig5_15_addition", over, tmp_path)
    assert got["n"] == 50 and got["final"]["ids"] == list(range(50))
    assert all((tmp_path / "run" / f"agent-{a}.log").exists() for a in range(30, 50))
    p = np.asarray(got["final"]["positions"])
    assert np.linalg.norm(p.mean(0)) < 0.01
    nearest, reached = cluster(p, 1.5)
    assert nearest < 1.5 and reached == 50
    ref = batch_json("fig5_15_addition", over)
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) <= 1e-9
    assert got["metrics"]["collisions"] == ref["metrics"]["collisions"]


BOUNDED = ['steering={kind="bounded_ring", r=10.0, Ch=2.0, Cz=2.0}', "control.dt=0.1"]


def test_a_hung_agent_is_removed_and_rejoins_after_sigcont(tmp_path):
    """faults: agent 2 SIGSTOPped at t = 2 s, SIGCONT 3 sim seconds later. Its heartbeat
    stops (runtime.heartbeat_timeout = 1 s): it is removed, within one control period of
    the timeout, and told to rejoin; once it runs
    again it joins as agent 2, where it left the swarm, and flies to the end; a radio
    fault at t = 8 s (all of agent 1's sense messages lost) puts agent 1 in failsafe."""
    over = ["agents.n=6", "t_end=14.0", *BOUNDED,
            'faults=[{t = 2.0, ids = [2], how = "hang", hang_for = 3.0}, '
            '{t = 8.0, net = "sense", loss = 1.0, agent = 1}]']
    driver = Driver(free_endpoint())
    got = swarm_up("fig4_14_ring", over, tmp_path, driver)
    ev = [(e.kind, e.agent, e.text) for _, e in driver.events]
    fail = [x for x in ev if x[0] == "fail"]
    assert len(fail) == 1 and fail[0][1] == 2 and "no heartbeat" in fail[0][2]
    # seen within runtime.heartbeat_timeout (1 s) plus one control period (0.1 s)
    silent = float(fail[0][2].split("no heartbeat for ")[1].split(" s")[0])
    assert 1.0 <= silent <= 1.0 + 0.1, fail[0][2]
    assert ("join", 2) in [(k, a) for k, a, _ in ev if "rejoined" in _]
    assert any("SIGSTOP to agents [2]" in t for k, _, t in ev if k == "fault")
    assert any("SIGCONT to agents [2]" in t for k, _, t in ev if k == "fault")
    assert ("state", 1, "agent 1 is failsafe") in ev
    assert got["final"]["ids"] == [0, 1, 2, 3, 4, 5]
    log = (tmp_path / "run" / "agent-2.log").read_text()
    assert "joining again as agent 2" in log
    assert got["metrics"]["collisions"] == 0


def test_a_stale_rejoin_ends_no_later_membership():
    """After SIGCONT a hung agent's backlog reaches the world, which re-tells a removed
    agent that still talks to rejoin. A copy that comes after the agent has joined again
    names the earlier membership's join request and changes nothing (it made the agent
    join a third time while its id flew: refused, the agent exited, and the hung-agent
    test above failed about one run in five); the current membership's ends it."""
    from agent.process import _REJOIN, Agent, AgentConfig
    from swarm_protocol.bus import MemoryBus
    from swarm_protocol.keys import Keys
    from swarm_protocol.messages import Control, encode

    agent = Agent(AgentConfig(requested_id=2, quiet=True), MemoryBus().peer())
    agent.id, agent.nonce = 2, "second"
    ctl = Keys().ctl(2)
    for action in ("rejoin", "leave"):
        old = encode(Control(id=2, action=action, reason="hung", nonce="first"))
        assert agent._dispatch((ctl, old)) is None
    now = encode(Control(id=2, action="rejoin", reason="hung", nonce="second"))
    assert agent._dispatch((ctl, now)) == _REJOIN
    assert agent._dispatch((ctl, encode(Control(id=2, action="leave", reason="removed",
                                                nonce="second")))) == 0


def test_the_world_crashes_agents_go_failsafe_and_exit_no_orphan_remains(tmp_path):
    """faults: crash = "world" at t = 2 s (the world flushes its record and SIGKILLs
    itself). Each agent sees the world's liveliness token go, asks for failsafe at once
    and, runtime.world_lost = "exit", exits after runtime.world_timeout = 1 s; swarm up
    reports it in one line and fails; no process is left."""
    endpoint = free_endpoint()
    over = ["agents.n=4", "t_end=10.0", "control.dt=0.04", "runtime.world_timeout=1.0",
            'faults=[{t = 2.0, crash = "world"}]']
    with pytest.raises(UpError, match=r"the world was killed by SIGKILL; 4 of 4 agents went "
                       r"failsafe, 4 exited by themselves \(runtime.world_lost = 'exit'\)"):
        swarm_up("fig4_14_ring", over, tmp_path, connect=endpoint)
    assert _orphans(endpoint) == ""
    for a in range(4):
        log = (tmp_path / "run" / f"agent-{a}.log").read_text()
        assert "liveliness token went" in log and "failsafe" in log
        assert "no world for 1 s (runtime.world_timeout): exiting" in log
    assert "the world crashes at t = 2 s" in (tmp_path / "run" / "world.log").read_text()


def test_the_router_restarts_clients_reconnect_and_the_run_ends_as_the_batch_run(tmp_path):
    """faults: router = "restart", down = 1 s, at t = 2 s: the launcher SIGKILLs the router
    and starts it again on the same endpoint a second later. The world holds sim time while
    its router is gone (the lost liveliness tokens are no agent's failure), every session
    reconnects by itself, and the lockstep run goes on: no agent removed, and the final
    positions equal the batch run's to 1e-9 relative."""
    over = ["agents.n=6", "t_end=5.0", "control.dt=0.04",
            'faults=[{t = 2.0, router = "restart", down = 1.0}]']
    got = swarm_up("fig4_14_ring", over, tmp_path)
    kinds = [e["event"] for e in got["events"]]
    assert "router_lost" in kinds and "router_back" in kinds and "fail" not in kinds
    (outage,) = got["runtime"]["outages"]
    assert outage >= 1.0
    ref = batch_json("fig4_14_ring", over)
    assert got["final"]["ids"] == ref["final"]["ids"] == list(range(6))
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) <= 1e-9
    assert (tmp_path / "run" / "router.log").read_text().count("listening on") == 2


def test_swarm_up_with_its_console_on_a_terminal(tmp_path):
    """`swarm up` in a pseudo-terminal, as a user runs it: it says where telemetry goes
    (here --rrd, as asked), a line for each thing it waits for (the world, the agents),
    then starts the console; its bottom bar, read off a terminal emulator's screen, goes
    on with sim time with no key pressed (checked against a bar with no refresh) and
    shows the law and the fleet; `status` shows the fleet, `hang 1 for=2s` hangs an agent
    that rejoins, each of those events printed once (checked against a console printing
    each twice); `quit` stops every process; exit 0."""
    endpoint = free_endpoint()
    rrd = tmp_path / "t.rrd"
    child = pexpect.spawn(sys.executable, [
        "-m", "swarm", "up", "fig4_14_ring", "--agents", "4", "--clock", "realtime",
        "--set", "control.dt=0.04", "--connect", endpoint, "--run-dir", str(tmp_path / "run"),
        "--rrd", str(rrd)], encoding="utf-8", timeout=90, dimensions=(40, 160),
        env=dict(os.environ))
    screen = Screen(child)
    try:
        child.expect(r"telemetry: the recording .*t\.rrd \(as asked\)")
        child.expect("started the world and 4 agent processes; waiting for the world")
        child.expect(r"the world answered after \d+\.\d s; waiting for 4 agents to join")
        child.expect(r"4 agents joined after \d+\.\d s; the world runs")
        child.expect("quit \\(or Ctrl-C\\) stops the swarm")
        child.expect("gs>")
        # the bar, redrawn with no key pressed: sim time going on, the law, the fleet
        bar = (r"t = (\d+\.\d\d) s  fig4_14_ring  \(realtime\)  "
               r"formation 0 \(pitchfork_ring\)  ok: 4")
        t0 = float(screen.wait_for(bar, 30).group(1))
        screen.wait_for(bar, 30, lambda m: float(m.group(1)) >= t0 + 1.0)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            child.sendline("status")
            if child.expect(["ok: 4", "gs>"]) == 0:
                break
        child.expect("gs>")
        child.sendline("hang 1 for=2s")
        child.expect("SIGSTOP to agents \\[1\\]")
        child.expect("agent 1 removed: no heartbeat")
        child.expect("agent 1 rejoined")
        child.sendline("quit")
        child.expect("bye: stopping the swarm")
        child.expect("stopped from the console at t = ")
        child.expect(pexpect.EOF)
    finally:
        child.close()
    assert child.exitstatus == 0
    seen = screen.text
    for event in ("fault: SIGSTOP to agents [1]", "fail: agent 1 removed: no heartbeat",
                  "join: agent 1 rejoined"):  # each event printed once
        assert seen.count(event) == 1, (event, seen[-3000:])
    assert _orphans(endpoint) == ""
    assert rrd.exists() and rrd.stat().st_size > 0


def test_a_router_gone_for_good_stops_the_run_with_one_line_and_no_orphan(tmp_path):
    """The router is SIGKILLed at t = 1 s and not restarted (runtime.router_timeout = 2 s):
    the world stops with one line naming the key, the agents take their world for lost
    and exit by themselves, swarm up fails and leaves no process behind."""
    endpoint = free_endpoint()
    over = ["agents.n=3", "t_end=20.0", "control.dt=0.04", "runtime.router_timeout=2.0",
            "runtime.world_timeout=1.0"]
    driver = Driver(endpoint).at(1.0, lambda procs, d: procs.kill("router"))
    with pytest.raises(UpError, match=r"has been gone for 2 s \(runtime.router_timeout\)"):
        swarm_up("fig4_14_ring", over, tmp_path, driver)
    assert _orphans(endpoint) == ""
    log = (tmp_path / "run" / "agent-0.log").read_text()
    assert "router has been gone for 2 s" in log and "exiting" in log


def test_a_second_process_claiming_a_flying_agents_id_is_refused(tmp_path):
    """While the swarm flies (realtime, access control on), a second `swarm agent --id 2`
    with agent 2's own credentials asks to join: the world refuses it (its join ends with
    one line naming the flying agent's and its own pid; one event names the id and the
    claimant), and the flying agent and the swarm are undisturbed: no agent removed or in
    failsafe, every command answered, none late."""
    over = ["agents.n=4", "t_end=6.0"]
    driver = Driver(free_endpoint())
    creds = tmp_path / "run" / "credentials" / "agent-2"
    driver.at(2.0, lambda procs, d: d.start_agent("claimant", "--id", "2", "--auth",
                                                   str(creds)))
    got = swarm_up("fig4_14_ring", over, tmp_path, driver, clock="realtime")
    claimant = driver.procs.procs["claimant"]
    assert claimant.wait(60) == 1
    log = [line for line in (tmp_path / "run" / "claimant.log").read_text().splitlines()
           if line and not line.startswith("agent: credentials: ")]
    assert len(log) == 1 and "the world refused the join: agent 2 flies in pid" in log[0]
    assert f"pid {claimant.pid} on" in log[0]
    refused = [e for e in got["events"] if e["event"] == "claim_refused"]
    assert len(refused) == 1 and refused[0]["agent"] == 2
    assert f"pid {claimant.pid} on" in refused[0]["text"]
    kinds = {e["event"] for e in got["events"]}
    assert not kinds & {"fail", "state"}, kinds
    rt = got["runtime"]
    assert rt["commands_unanswered"] == 0 and rt["late_commands"] == 0
    assert rt["failsafe_ticks"] == 0 and got["final"]["ids"] == [0, 1, 2, 3]


def test_a_join_that_never_completes_costs_the_swarm_nothing(tmp_path):
    """Realtime, access control on: the console adds an agent (id 4), and before the
    launcher's process for it is up, a session with agent 4's credentials asks to join as
    4 and then never says another word (no heartbeat: it never becomes ready). The swarm
    flies on meanwhile, never waiting for it: every command answered, none late, no agent
    in failsafe; the launcher's own agent 4 is refused (4 is taken); after
    runtime.join_timeout the silent one is given up with one event, and it never joins."""
    from swarm_protocol.access import read_credential
    from swarm_protocol.keys import Keys
    from swarm_protocol.messages import Join, Order, encode
    from swarm_protocol.zenoh_bus import Auth, ZenohBus

    over = ["agents.n=4", "t_end=8.0", "runtime.join_timeout=3.0"]
    endpoint = free_endpoint()
    driver = Driver(endpoint)
    run = tmp_path / "run" / "credentials"
    keys = Keys("default")

    def stalled(procs, d):
        with ZenohBus(endpoint, retry=20.0, auth=Auth(read_credential(run / "gs"))) as gs:
            gs.put(keys.gs_cmd, encode(Order(origin="test", seq=1, action="add", apply_at=0.0,
                                             args={"n": 1}, forced=False, text="add 1")))
        with ZenohBus(endpoint, retry=20.0, auth=Auth(read_credential(run / "agent-4"))) as bus:
            bus.put(keys.join_as(4), encode(Join(nonce="stalled", requested_id=4,
                                                 pid=os.getpid(), host="test")))
            time.sleep(0.5)

    driver.at(2.0, stalled)
    got = swarm_up("fig4_14_ring", over, tmp_path, driver, clock="realtime")
    failed = [e for e in got["events"] if e["event"] == "join_failed"]
    assert len(failed) == 1 and failed[0]["agent"] == 4, got["events"]
    assert f"pid {os.getpid()}" in failed[0]["text"]
    assert not [e for e in got["events"] if e["event"] == "join" and e.get("agent") == 4]
    refused = [e for e in got["events"] if e["event"] == "claim_refused"]
    assert len(refused) == 1 and refused[0]["agent"] == 4  # the launcher's agent 4
    rt = got["runtime"]
    assert rt["commands_unanswered"] == 0 and rt["late_commands"] == 0
    assert rt["failsafe_ticks"] == 0 and got["final"]["ids"] == [0, 1, 2, 3]


_LIAR = """
import os, sys
fake = int(sys.argv[2])
os.getpid = lambda: fake  # what it reports at join: another process's PID
from swarm.cli import main
sys.exit(main(["agent", "--connect", sys.argv[1], "--id", "3"]))
"""


def test_a_kill_signals_the_launchers_process_never_a_pid_an_agent_reported(tmp_path):
    """An agent that reports another process's PID at join (a decoy's) is admitted; the
    console's `kill 3 1` then signals only what the launcher started: agent 1's process
    dies (the positive control: the kill does work), the decoy lives, and the liar, which
    the launcher did not start, is told to leave instead. Realtime, without access
    control (so that a process the launcher did not start can join at all)."""
    endpoint = free_endpoint()
    decoy = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    driver = Driver(endpoint)
    seen = {}

    def liar(procs, d):
        procs.start("liar", [sys.executable, "-c", _LIAR, endpoint, str(decoy.pid)])

    def kill(procs, d):
        r = subprocess.run([sys.executable, "-m", "swarm", "gs", "exec", "kill 3 1",
                            "--connect", endpoint], capture_output=True, text=True,
                           timeout=60)
        seen["gs"] = r.returncode, r.stdout + r.stderr

    try:
        driver.at(1.0, liar).at(4.5, kill)
        got = swarm_up("fig4_14_ring", ["agents.n=3", "t_end=7.0"], tmp_path, driver,
                       clock="realtime", auth=False)
        assert seen["gs"][0] == 0, seen["gs"]
        joined = [e for e in got["events"] if e["event"] == "join" and e.get("agent") == 3]
        assert joined and f"pid {decoy.pid}" in joined[0]["text"]  # it did lie
        assert decoy.poll() is None  # not signalled
        fault = [e["text"] for e in got["events"] if e["event"] == "fault"]
        assert len(fault) == 1 and "SIGKILL to agents [1]" in fault[0], fault
        assert "agents [3], whose processes no launcher of this world's started" in fault[0]
        fails = {e["agent"] for e in got["events"] if e["event"] == "fail" and "agent" in e}
        assert fails == {1, 3}
        assert got["final"]["ids"] == [0, 2]
    finally:
        decoy.kill()
        decoy.wait(30)


def _recipe(tmp_path, supervised: bool, orders: list[str]):
    """The several-hosts recipe (docs/operations.md) on one machine, with access control:
    `swarm credentials make`, then every process given the folder (each uses its own
    file, the router the users and the access list): a router, a world (no launcher), and
    four agents started by `swarm supervise --ids 0-3` (as the launcher user) or one by
    one by hand; at sim time 2 s of 7 (realtime) the
    console's ``orders``. Returns (the world's JSON, [(exit code, output) per order], the
    processes)."""
    from swarm.up import Processes, _cmd

    endpoint, seen = free_endpoint(), []
    tmp_path.mkdir()
    creds = tmp_path / "credentials"
    subprocess.run(_cmd("credentials", "make", str(creds), "--agents", "4"), check=True,
                   capture_output=True, timeout=60)
    procs = Processes(tmp_path, {})
    driver = Driver(endpoint, gs=creds / "gs")
    own = ["--connect", endpoint, "--credentials", str(creds)]

    def console(procs, d):
        for line in orders:
            r = subprocess.run(_cmd("gs", "exec", line, *own), capture_output=True, text=True,
                               timeout=60)
            seen.append((r.returncode, r.stdout + r.stderr))

    try:
        procs.start("router", _cmd("router", "--listen", endpoint, "--credentials", str(creds)))
        procs.start("world", _cmd("world", "fig4_14_ring", "--clock", "realtime", "--set",
                                  "agents.n=4", "--set", "t_end=7.0", "--json-out",
                                  str(tmp_path / "result.json"), *own))
        if supervised:
            procs.start("supervisor", _cmd("supervise", "--ids", "0-3", "--run-dir",
                                           str(tmp_path), *own))
        else:
            for a in range(4):
                procs.start(f"agent-{a}", _cmd("agent", "--id", str(a), *own))
        driver.at(2.0, console).on_start(procs)
        assert procs.procs["world"].wait(120) == 0, procs.tail("world", 5)
        for name in [n for n in procs.procs if n not in ("router", "world")]:
            procs.procs[name].wait(30)
    finally:
        driver.done()
        procs.stop()
    return json.loads((tmp_path / "result.json").read_text()), seen, procs


def test_a_hosts_supervisor_owns_its_agents_kills_and_hangs_go_through_it(tmp_path):
    """A host's agents started by `swarm supervise`: the console's `hang 2 for=3s` and
    `kill 1` are asked of it, and it signals its own children: agent 1's process ends by
    SIGKILL (its exit status, as the supervisor saw it), agent 2 is removed as hung and
    rejoins after SIGCONT; every agent process ends with the run. The control, agents
    started by hand: no launcher owns them, so the hang is refused and the kill tells
    agent 1 to leave (it exits 0)."""
    got, seen, procs = _recipe(tmp_path / "sup", True, ["hang 2 for=3s", "kill 1"])
    assert [code for code, _ in seen] == [0, 0], seen
    ev = got["events"]
    assert any(e["event"] == "supervisor" and "agents [0, 1, 2, 3]" in e["text"] for e in ev)
    faults = [e["text"] for e in ev if e["event"] == "fault"]
    assert any("SIGSTOP to agents [2]" in t for t in faults), faults
    assert any("SIGKILL to agents [1]" in t for t in faults), faults
    assert any("SIGCONT to agents [2]" in t for t in faults), faults
    assert any(e["event"] == "join" and e.get("agent") == 2 and "rejoined" in e["text"]
               for e in ev), ev
    assert got["final"]["ids"] == [0, 2, 3]
    log = (tmp_path / "sup" / "supervisor.log").read_text()
    assert "SIGSTOP to agents [2]" in log and "SIGKILL to agents [1]" in log
    assert "agent 1 (pid" in log and "ended by SIGKILL" in log, log
    assert all(p.poll() is not None for p in procs.procs.values())

    got, seen, procs = _recipe(tmp_path / "hand", False, ["hang 2 for=3s", "kill 1"])
    assert seen[0][0] == 1 and "was not started by this world's launcher" in seen[0][1], seen
    assert seen[1][0] == 0 and "told to leave" in seen[1][1], seen
    assert procs.procs["agent-1"].returncode == 0
    assert "leaving: killed by the console: told to leave" in (
        tmp_path / "hand" / "agent-1.log").read_text()
    assert got["final"]["ids"] == [0, 2, 3]
