"""The world and agent processes' logic over the in-memory bus (threads, fast): the same
code as the real processes, with MemoryBus for zenoh (STYLE.md 6). The real thing, with
OS processes and a zenoh router, is tests/test_distributed.py."""

import numpy as np
import pytest

from swarm_protocol.bus import MemoryBus
from swarm_protocol.keys import Keys
from swarm_protocol.messages import EXAMPLES, encode
from tests.runtime_util import batch_json, in_memory, scenario
from world.process import World, WorldConfig, result_json
from world.runtime.membership import Member

RING = "fig4_14_ring"


def test_the_example_tables_build_the_law_an_agent_runs():
    """The welcome and formation examples carry tables an agent can build its law from."""
    from agent.core.build import build_law

    for name in ("welcome", "formation"):
        law = build_law("point_mass", EXAMPLES[name].tables)
        assert law.n_input == 3 and law.steering.r == 10.0


def test_lockstep_over_the_memory_bus_equals_the_batch_run_bit_for_bit():
    """Fig. 4.14's ring, 12 agents, 2 s (100 control ticks), no impairment, sampled: each
    agent's command from its own sense message equals its row of the batch command."""
    over = ["agents.n=12", "t_end=2.0"]
    got, world = in_memory(RING, over)
    ref = batch_json(RING, over)
    assert got["final"]["positions"] == ref["final"]["positions"]
    assert got["final"]["velocities"] == ref["final"]["velocities"]
    assert world.stats.late == 0 and world.stats.cmd_received == 12 * 100


def test_floor_agents_answer_every_tick_with_a_zero_command_and_no_law():
    """`swarm agent --floor` (the runtime benchmark's baseline): every sense message
    answered for its tick, nothing late or refused, and the commands are zero (no law):
    with sigma's damping in the law, the agents coast at their initial velocities."""
    over = ["agents.n=4", "t_end=1.0"]
    got, world = in_memory(RING, over, floor=True)
    assert world.stats.late == 0 and world.stats.cmd_received == 4 * 50
    assert not world.ctx.bad_counts
    half, _ = in_memory(RING, ["agents.n=4", "t_end=0.5"], floor=True)
    v = np.array(got["final"]["velocities"])
    assert np.allclose(v, half["final"]["velocities"], rtol=0, atol=1e-12)
    law = batch_json(RING, over)["final"]["velocities"]
    assert not np.allclose(law, v, atol=1e-3)  # where the law acts, they do not coast


def test_a_realtime_world_rehearses_every_agent_before_its_clock_starts():
    """realtime: each agent answers one sense message of the rehearsal tick before tick 0
    (its routes set up before the clock runs); those answers are dropped, not counted:
    the run's commands are its ticks' (each answered once, none late). The clock's key is
    rehearsed too (a tick of REHEARSAL_TICK before the start tick: its first message costs
    the router a route to every agent, and tick 0's sense messages would wait behind it).
    Lockstep does no rehearsal (its exactness needs none)."""
    from swarm_protocol.bus import Inbox
    from swarm_protocol.messages import Tick, decode
    from world.runtime.commands import REHEARSAL_TICK

    hub, clock = MemoryBus(), Inbox()
    hub.subscribe(Keys("default").tick, clock)
    got, world = in_memory(RING, ["agents.n=4", "t_end=0.5"], clock="realtime", hub=hub)
    assert world.commands.rehearsed == {0, 1, 2, 3} and REHEARSAL_TICK < 0
    assert [decode(p, Tick).tick for _, p in clock.drain()] == [REHEARSAL_TICK, 0]
    rt = got["runtime"]
    assert rt["commands_received"] + rt["commands_unanswered"] <= rt["sense_sent"]
    assert rt["commands_received"] >= 4 * 20 and rt["bad_messages"] == 0
    _, lockstep = in_memory(RING, ["agents.n=2", "t_end=0.1"])
    assert lockstep.commands.rehearsed == set()


def test_a_world_of_its_own_freezes_what_lives_as_long_as_the_run():
    """``freeze_gc`` (`swarm world` sets it): the objects there when the clock starts are
    frozen out of the garbage collector's sight, so no full collection walks them mid-run
    (at 100 agents such a pause is longer than a control period); a world sharing its
    process (as here, over the memory bus) leaves the collector alone unless told."""
    import gc

    gc.unfreeze()
    try:
        in_memory(RING, ["agents.n=2", "t_end=0.1"], clock="realtime")
        assert gc.get_freeze_count() == 0
        in_memory(RING, ["agents.n=2", "t_end=0.1"], clock="realtime", freeze_gc=True)
        assert gc.get_freeze_count() > 10_000  # this process's modules, at least
    finally:
        gc.unfreeze()


def test_a_floor_agent_refuses_a_uav_swarm_in_one_line():
    from agent.process import AgentConfig, AgentError
    from swarm.bench.floor import FloorAgent

    agent = FloorAgent(AgentConfig(quiet=True), MemoryBus())
    w = EXAMPLES["welcome"]
    uav = type(w)(**{**{f: getattr(w, f) for f in w.FIELDS}, "model": "uav"})
    with pytest.raises(AgentError, match="floor agent: .*UAV"):
        agent._session(uav)


def test_a_realtime_agent_goes_failsafe_when_its_watchdog_expires_then_every_heartbeat():
    """realtime, runtime.watchdog 0.5 s, heartbeat 0.25 s (the defaults), speed 1: while
    sense messages come, the main thread's next look (the waker's deadline) is the next
    heartbeat; once the data is older than the watchdog's expiry would be at that look, the
    look is the expiry itself (1 ms after it), where the failsafe command goes out at once;
    then again every heartbeat period (the clock here is a fake, in wall seconds)."""
    from agent.process import Agent, AgentConfig
    from swarm_protocol.bus import Inbox
    from swarm_protocol.messages import Command, decode

    now = [100.0]
    bus, got, cmds = MemoryBus(), Inbox(), []
    agent = Agent(AgentConfig(quiet=True), bus, clock=lambda: now[0])
    bus.peer().subscribe(agent.keys.cmd(4), got)

    def failsafes() -> int:  # failsafe commands the agent has put so far
        cmds.extend(decode(p, Command) for _, p in got.drain())
        return sum(c.mode == "failsafe" for c in cmds)

    agent.id, agent.cmd_key, agent.zero_u = 4, agent.keys.cmd(4), np.zeros(3)
    agent.realtime, agent.speed, agent.watchdog, agent.heartbeat = True, 1.0, 0.5, 0.25
    agent.world_gone = None
    for tick in range(1, 11):  # 20 Hz of data: the heartbeat is always the sooner
        now[0] = 100.0 + 0.05 * tick
        agent._sensed(tick, 0.05 * tick)
        assert agent._deadline() == pytest.approx(now[0] + 0.25)
    last, looks = now[0], []
    while agent.state == "ok" and len(looks) < 10:  # no more data: the main thread's looks
        now[0] = agent._deadline()
        looks.append(now[0] - last)
        agent._watch_wall_clock()
        agent._heartbeat()
    assert looks == pytest.approx([0.25, 0.5, 0.501])  # two heartbeats, then the expiry
    assert agent.state == "failsafe" and failsafes() == 1
    assert agent._deadline() == pytest.approx(now[0] + 0.25)  # from now on, each heartbeat
    now[0] += 0.1
    agent._watch_wall_clock()
    assert failsafes() == 1
    now[0] += 0.15
    agent._watch_wall_clock()
    assert failsafes() == 2


def test_total_downlink_loss_puts_that_agent_in_failsafe_and_the_vehicle_brakes():
    """Agent 2 hears nothing (100 % loss on its downlink): after the 0.5 s watchdog it asks
    for failsafe and the world brakes it (u = -m v / 1 s): its speed decays."""
    over = ["agents.n=6", "t_end=6.0",
            "links=[{agent = 2, direction = \"down\", loss = 1.0}]"]
    got, world = in_memory(RING, over)
    assert world.stats.failsafe > 0 and 2 in world.commands.failsafe
    row = got["final"]["ids"].index(2)
    assert np.linalg.norm(got["final"]["velocities"][row]) < 0.05
    assert got["metrics"]["collisions"] == 0


def test_bad_messages_on_the_bus_are_counted_and_dropped():
    """Garbage, impersonation (id 7 on agent 1's key) and an unknown id on the world's keys:
    each counted, logged once per sender as an event, dropped."""
    world = World(WorldConfig(scenario(RING, ["agents.n=2", "t_end=1.0"]), quiet=True),
                  MemoryBus())
    world.members.agents = {0: Member("n0", 1, "h", 0.0), 1: Member("n1", 2, "h", 0.0)}
    k = Keys()
    junk = [(k.cmd(0), b"\x00garbage"), (k.cmd(1), encode(EXAMPLES["command"])),
            (k.heartbeat(99), encode(EXAMPLES["heartbeat"])), (k.join, b"\xff" * 10)]
    for item in junk:
        world._handle(item)
    assert sum(world.ctx.bad_counts.values()) == 4 and len(world.ctx.bad_counts) == 4
    assert sum(1 for e in world.events if e["event"] == "bad_message") == 4
    for item in junk:  # logged once per sender: counted, but no new events
        world._handle(item)
    assert sum(world.ctx.bad_counts.values()) == 8
    assert sum(1 for e in world.events if e["event"] == "bad_message") == 4
    assert world.stats.cmd_received == 0 and not world.commands.up


def test_an_agent_that_joins_mid_run_gets_the_id_it_asked_for_in_any_order():
    """The launcher's processes for `add` (ids 3 and 4) may join at different ticks, in any
    order; with access control each has credentials for its own id only, so each must get
    the id it asked for (a bug: the first to arrive took the lowest unused id, 3, and the
    other was welcomed as 4 and could never be heard)."""
    import threading
    import time

    from agent.process import Agent, AgentConfig
    from world.process import run as run_world

    sc = scenario("fig4_14_ring", ["agents.n=3", "t_end=30.0"])
    hub = MemoryBus()
    agents = {i: Agent(AgentConfig(requested_id=i, quiet=True), hub.peer())
              for i in (0, 1, 2, 4, 3)}
    threads = {i: threading.Thread(target=a.run, daemon=True) for i, a in agents.items()}
    for i in (0, 1, 2, 4):  # 4 waits for a free id after the first three are admitted
        threads[i].start()

    def late():  # 3 asks once 4 has joined
        while agents[4].id != 4 and threads[4].is_alive():
            time.sleep(0.01)
        threads[3].start()

    threading.Thread(target=late, daemon=True).start()
    res, world = run_world(WorldConfig(sc, quiet=True), hub.peer())
    for th in threads.values():
        if th.is_alive():
            th.join(10.0)
    assert {i: a.id for i, a in agents.items()} == {i: i for i in agents}
    assert result_json(res, world)["final"]["ids"] == [0, 1, 2, 3, 4]


def test_a_realtime_segment_ends_at_its_wall_time_and_takes_its_last_commands_then():
    """simulate tells its command source that the segment is integrated to its end (once,
    at t_end; not when the source interrupts it), and the world's source, realtime, then
    pumps the bus until that time on the wall clock: the last tick's commands are taken as
    they come, not after the stage's metrics (which would count that work into their loop
    latency).
    Lockstep: nothing to wait for (the tick already waited for its commands)."""
    from types import SimpleNamespace

    from engine.sim import LawSource, SimConfig, simulate
    from tests.test_sim import _setup
    from world.runtime.sense import SenseLink
    from world.runtime.source import BusSource

    _, model, params, law, x0 = _setup(RING)
    cfg = SimConfig(law, model, params, t_end=1.0, method="sampled", dt=0.01, control_dt=0.05,
                    sample_dt=0.5)

    class Recording(LawSource):
        def __init__(self, cfg, stop_at=None):
            super().__init__(cfg)
            self.ends, self.stop_at = [], stop_at

        def interrupted(self, t):
            return self.stop_at is not None and t >= self.stop_at - 1e-9

        def end(self, t):
            self.ends.append(t)

    src = Recording(cfg)
    simulate(cfg, x0, source=src)
    assert src.ends == [1.0]
    src = Recording(cfg, stop_at=0.5)
    assert simulate(cfg, x0, source=src).stats["interrupted"] and src.ends == []

    now = [100.0]
    pumped = []

    def pump(timeout=0.0, limit=None):  # the bus is quiet: each wait lasts its timeout
        pumped.append(timeout)
        now[0] += timeout

    for clock, want in (("realtime", [2.5, 0.0]), ("lockstep", [])):
        pumped.clear()
        now[0] = 100.0
        link = SenseLink(SimpleNamespace(clock=lambda: now[0]), None, None, None, pump,
                         realtime=clock == "realtime", speed=2.0, period=0.05, rt_priority=0)
        link.wall0 = 92.5
        w = SimpleNamespace(sense=link)
        BusSource(w, cfg, {}).end(20.0)  # wall time of t = 20 s at speed 2: 92.5 + 10
        assert pumped == want


_WARM = """
import sys
import numpy as np
from swarm_protocol.bus import MemoryBus
from tests.runtime_util import scenario
from world.core.build import initial_state
from world.process import World, WorldConfig
bounded = 'steering={kind="bounded_ring", r=10.0, Ch=2.0, Cz=2.0}'
sc = scenario("fig4_14_ring", ["agents.n=3", bounded])
w = World(WorldConfig(sc, quiet=True), MemoryBus().peer())
from swarm_protocol import codec, messages
from world.core.neighbours import _cell_list
def built():
    return messages.Command.FAST is not codec._UNBUILT
assert w.law.pair.Zr == float("inf") and sc["safety"]["d_collision"] > 0
before = "scipy.optimize" in sys.modules, built(), bool(_cell_list.signatures)
from world.runtime.start import warm_up
warm_up(initial_state(sc["agents"], w.model, 3, np.random.default_rng(0)), w.model, w.law,
        w.model_params, sc, w.sensed)
print(*before, "scipy.optimize" in sys.modules, built(), bool(_cell_list.signatures))
"""


def test_the_world_imports_what_a_stage_end_needs_before_its_clock_starts():
    """A bounded steering's force bound (a stage's metric, computed at the stage's end,
    mid-run) needs scipy.optimize, which the modules import only where it is used (0.2-0.7 s:
    a CLI call need not pay it). The world's warm-up, before the clock starts, imports it,
    so a realtime run does not stall at its first stage's end; and it compiles the
    command's one-pass decoder (messages.fast_decoder), not the first tick; and it loads
    the cell list the run's collision search takes (agents within safety.d_collision),
    which a swarm sensing everyone (Z_r = inf) uses nowhere else (numba would load it at
    the first close pair, in the middle of a tick). In a fresh
    interpreter: none done by loading the world, all three by its warm-up."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    out = subprocess.run([sys.executable, "-c", _WARM], capture_output=True, text=True,
                         cwd=root, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["False", "False", "False", "True", "True", "True"]


@pytest.mark.parametrize("routers, lost_at", [
    ([{"A"}, {"A"}], 100.5),  # the same router all along: the world died
    ([{"A"}, set(), {"B"}, {"B"}], 103.0),  # a restarted router, and no world came back
    ([{"A"}, set(), {"B"}, "world"], None),  # a restarted router, then the world's token
    ([set(), {"B"}, "world"], None),  # the router was gone when the token went
])
def test_an_agent_takes_its_worlds_lost_token_for_a_lost_world_only_with_the_same_router(
        routers, lost_at):
    """The world's liveliness token goes at 100 s (wall, a fake clock): with the same router
    there TOKEN_CONFIRM (0.5 s) later, the world is lost; a router that went away took the
    token with it (looked at again each 0.5 s); a router back with a new id (a restarted
    process) gives the world's session RECONNECT_WAIT (2 s) to reconnect and bring its token
    back. The looks come at the times _check_world asks for (check_world_at)."""
    from agent.process import RECONNECT_WAIT, TOKEN_CONFIRM, Agent, AgentConfig

    assert (TOKEN_CONFIRM, RECONNECT_WAIT) == (0.5, 2.0)
    now, seen = [100.0], [frozenset(routers[0])]
    bus = MemoryBus()
    agent = Agent(AgentConfig(quiet=True), bus, clock=lambda: now[0])
    bus.routers = lambda: seen[0]
    agent.id, agent.cmd_key, agent.zero_u = 4, agent.keys.cmd(4), np.zeros(3)
    agent.world_gone, agent.router_gone, agent.router_timeout = None, None, 10.0
    agent.watchdog, agent.heartbeat, agent.t_sensed, agent.last_tick = 0.5, 0.25, 3.0, 60
    agent.world_lost, agent.world_timeout, agent.formation = "exit", 3.0, 0
    agent._on_world(False)
    for r in routers[1:]:
        now[0] = agent.check_world_at
        if r == "world":
            agent._on_world(True)
            break
        seen[0] = frozenset(r)
        agent._check_world()
        if agent.world_gone is not None:
            break
    assert agent.world_gone == lost_at
    assert agent.state == ("ok" if lost_at is None else "failsafe")


@pytest.mark.parametrize("restarted", [True, False])
def test_a_world_takes_a_router_back_as_a_new_process_for_an_outage_not_lost_agents(
        restarted):
    """Agent 0's token goes, and TOKEN_CONFIRM (0.3 s, wall: a fake clock) later the world's
    router answers with another id than at the start: the router was restarted between two
    looks (it took every token with it), so that is an outage (sim time held), not agent 0's
    death; with the same router there, agent 0 is failed."""
    from world.runtime.membership import TOKEN_CONFIRM

    now, router = [50.0], frozenset({"B" if restarted else "memory"})
    bus = MemoryBus()
    w = World(WorldConfig(scenario(RING, ["agents.n=1"]), quiet=True), bus.peer(),
              clock=lambda: now[0])
    w.members.agents[0] = Member("n0", 1, "host", last_seen=now[0])
    w.bus.routers = lambda: router
    w.members.token_lost[0] = now[0]
    now[0] += TOKEN_CONFIRM + 0.01
    w.members.agents[0].last_seen = now[0] + 0.01  # heard again once the router is back
    assert w.router.confirm_tokens() is not restarted
    assert w.members.failed == ({} if restarted else {0: "process gone (liveliness token lost)"})
    assert len(w.stats.outages) == restarted and w.router.routers == router


def test_a_realtime_world_announces_its_start_ahead_of_tick_0_with_that_sim_time():
    """realtime: the start's clock message goes out START_LEAD (wall) before tick 0's sense
    messages (each agent handles it off tick 0's burst), its time START_LEAD * speed before
    the start's; an agent's watchdog then runs from when the start falls due, as if the
    start's data had come then (the rehearsal's tick, whose time is the data's, arms it at
    once)."""
    from agent.process import Agent, AgentConfig
    from swarm.bench.runtime import StampedInbox
    from swarm_protocol.messages import Sense, Tick, decode
    from world.runtime.start import START_LEAD

    hub, clock, sense = MemoryBus(), StampedInbox(), StampedInbox()
    hub.subscribe(Keys("default").tick, clock)
    hub.subscribe(Keys("default").sense(0), sense)
    in_memory(RING, ["agents.n=2", "t_end=0.3"], clock="realtime", hub=hub, speed=2.0)
    ticks = [(at, decode(p, Tick)) for at, (_, p) in clock.drain()]
    (at, start), = [(at, k) for at, k in ticks if k.tick == 0]
    assert start.t == pytest.approx(-START_LEAD * 2.0) and START_LEAD == 0.03
    first = min(at for at, (_, p) in sense.drain() if decode(p, Sense).tick == 0)
    assert first - at >= START_LEAD

    now = [10.0]
    agent = Agent(AgentConfig(quiet=True), MemoryBus(), clock=lambda: now[0])
    agent.realtime, agent.speed, agent.t_sensed = True, 2.0, 4.0
    agent._on_tick(Tick(tick=80, t=4.0 - START_LEAD * 2.0))
    assert agent.sensed_wall == pytest.approx(10.0 + START_LEAD)
    agent._on_tick(Tick(tick=-1, t=4.0))  # the rehearsal's
    assert agent.sensed_wall == 10.0
