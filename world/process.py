"""``swarm world SCENARIO``: the world process (DESIGN.md sections 4-5).

The world owns sim time and the true state. It runs the scenario through the same
orchestration as the batch simulator (:func:`engine.run.run_scenario`: stages, faults, every
metric, the JSON contract), plugged in as its :class:`~engine.run.Runtime`, so the two
cannot drift apart: only where the commands come from differs. Each control tick it

1. publishes the clock (``world/tick``; lockstep: at most every 0.1 s of sim time, the
   agents' watchdogs need no more; realtime: once, at the start, to arm them);
2. computes every agent's neighbours within Z_r (the O(N) cell list) and sends each agent
   one ``sense`` message through its downlink (delay, jitter, Bernoulli and
   Gilbert-Elliott loss, :mod:`world.core.impairment`, scheduled in sim time);
3. ``lockstep``: waits for a command from every agent it delivered to (up to
   ``runtime.deadline`` wall seconds; a missing one is held and counted); ``realtime``:
   paces sim time against the wall clock and takes what has arrived;
4. passes each command through that agent's uplink, applies it when it arrives (at the
   first integration step at or after its arrival), saturated to the actuator limit, and
   holds it (zero-order hold); a failsafe request makes the vehicle brake on its own;
5. integrates (the model's compiled RK4 hold), detects collisions, publishes telemetry.

A UAV swarm's vehicles have autopilots that speak MAVLink 2 (:mod:`world.autopilot`): the
agents' guidance arrives as SET_POSITION_TARGET_LOCAL_NED frames inside their commands,
the ground station's frames (``mavlink/<sysid>/down``) and the telemetry and answers
(``mavlink/<sysid>/up``) go over each vehicle's command path.

Membership: a join request gets an id (the requested one if free) and the law in force;
a lost liveliness token (a killed process, seen in milliseconds) or a heartbeat silent for
``runtime.heartbeat_timeout`` (a hung process) removes the agent at the next tick; a new
agent joins at the next tick. A scheduled fault that adds agents asks the launcher for new
processes (``world/spawn``) and waits for them. Bad messages are counted, logged once per
sender and dropped.

This module wires the parts (:mod:`world.runtime`: membership, formations, orders, faults,
the sense and command links, statistics, the realtime start) into the
:class:`~engine.run.Runtime` of a distributed run, and is the ``swarm world`` entry.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agent.core.build import build_law
from engine.run import RunResult, build_plan, json_finite, run_scenario
from engine.sim import SimConfig
from swarm_protocol.bus import Bus, Inbox
from swarm_protocol.keys import Keys, id_from_key, leaf
from swarm_protocol.mavlink import sysid
from swarm_protocol.messages import (
    Done,
    Order,
    SenseTick,
    Welcome,
    encode,
    plain,
)
from swarm_protocol.record import RecordWriter
from swarm_protocol.scenario import Scenario
from swarm_protocol.validate import ParameterError, RunFailure, check_nonnegative, quote
from world.autopilot import Autopilots
from world.core.build import rejoin_states
from world.core.impairment import CMD_DOWN, CMD_UP, DOWN, UP
from world.core.neighbours import neighbours_within
from world.core.orders import plan_formation
from world.runtime.commands import REHEARSAL_TICK, Commands
from world.runtime.config import WorldConfig, WorldError, network_from, realtime_limit
from world.runtime.context import Context, EventSink
from world.runtime.divergence import Divergence
from world.runtime.faults import Faults
from world.runtime.formations import Formations
from world.runtime.membership import Membership
from world.runtime.orders import Orders, Outcome, check_reachable
from world.runtime.router import RouterWatch
from world.runtime.sense import SenseLink
from world.runtime.source import BusSource, TickParts
from world.runtime.start import (
    announce_start,
    later_threads_ordinary,
    realtime_priority,
    rehearse,
    warm_up,
)
from world.runtime.stats import Stats
from world.runtime.telemetry import Publisher
from world.runtime.uav import MavlinkPath

Array = NDArray[np.float64]

__all__ = ["World", "WorldConfig", "WorldError", "main", "network_from", "realtime_priority",
           "run"]


class World:
    """The Runtime of a distributed run (see the module docstring)."""

    distributed = True  # engine.run.Runtime: the agents are processes

    def __init__(self, cfg: WorldConfig, bus: Bus, clock: Callable[[], float] = time.monotonic,
                 log: Callable[[str], None] | None = None, view: Any = None):
        self.cfg, self.bus, self.clock = cfg, bus, clock
        self.sc = sc = cfg.scenario
        self.keys = k = Keys(cfg.swarm)
        self.rt = rt = cfg.runtime
        self.log = log or (lambda s: None if cfg.quiet else print(f"world: {s}",
                                                                   file=sys.stderr))
        self.model, self.model_params, self.plan = build_plan(sc)
        self.law = self.plan[0][1]
        self.tables = self.plan[0][0].tables
        self.formation = 0
        self.period = sc["control"]["dt"] or sc["integration"]["dt"]
        #: the flight record: every tick's states and commands, the events, the result
        self.recorder = RecordWriter(cfg.record) if cfg.record else None
        #: the telemetry sink given (the launching command's rerun view; None: off), set
        #: up with this run's vehicle and limits
        self.view = view
        if view is not None:
            view.setup_for(sc, link=True)
        self.sink = EventSink(bus, k, self.log, self.recorder, view)
        self.ctx = ctx = Context(bus, k, clock, rt, self.sink)
        self.net = network_from(sc)
        self.stats = Stats()
        self.inbox = Inbox()
        #: the UAVs' autopilots (MAVLink 2, DESIGN.md section 7); None for other models
        self.autopilots: Autopilots | None = None
        if self.model.name == "uav":
            self.autopilots = Autopilots(k, self.model_params, ctx.bad, self.log,
                                         cfg.mavlink_key, sc["dynamics"]["origin"])
            bus.subscribe(k.mavlink("*", "down"), self.inbox)
        self.mavlink = MavlinkPath(ctx, self.net, self.autopilots)  # on the command path
        self.members = Membership(
            ctx, sc["agents"]["n"], expected_only=cfg.expected_only, id_limit=cfg.id_limit,
            launcher=cfg.launcher, welcome_for=self._welcome_for, on_welcome=self._on_welcome,
            on_leave=self._on_leave)
        self.formations = Formations(ctx, self.net, self.members,
                                     report=lambda *a, **kw: self.orders.state(*a, **kw))
        self.orders = Orders(ctx, self.formations, {
            "formation": self._order_formation,
            "net": lambda o: Outcome("applied", self.faults.set_net(o.args)),
            "kill": self._order_signal, "hang": self._order_signal,
            "cont": self._order_signal,
            "add": self._order_add, "crash": self._order_crash,
            "router": lambda o: Outcome("applied", self.faults.restart_router(
                check_nonnegative("down", o.args.get("down", 1.0)))),  # [s wall]
            "pause": self._order_pause, "resume": self._order_pause})
        self.faults = Faults(ctx, self.members, self.net)
        self.realtime = cfg.clock == "realtime"
        self.sense = SenseLink(ctx, self.net, self.members, self.stats, self.pump,
                               realtime=self.realtime, speed=cfg.speed,
                               period=self.period, rt_priority=cfg.rt_priority)
        self.commands = Commands(
            ctx, self.net, self.members, self.formations, self.stats, self.sense,
            self.autopilots, vehicle=self.model, model_params=self.model_params,
            n_input=self.law.n_input,
            period=self.period, command_timeout=(
                rt["command_timeout"] if rt["command_timeout"] is not None
                else 5 * self.period))
        self.divergence = Divergence(ctx, self.members, self.model, sc, self.law)
        #: agents whose oscillation grew (world.core.watchdog): failsafe for the run
        self.diverged = self.divergence.diverged
        self.collided: set[tuple[int, int]] = set()
        self.rng_join = np.random.default_rng([sc["agents"]["seed"], 1])
        self.router = RouterWatch(ctx, self.members, self.sense, self.stats, self.pump,
                                  cfg.connect)
        self.publisher = Publisher(ctx, sc, self.model, self.stats, clock=cfg.clock,
                                   speed=cfg.speed, period=self.period,
                                   recorder=self.recorder, view=view)
        self.paused = False
        self.crash_due = False  # a console's crash order: after its answer has gone out
        for expr in (k.join, k.gs_cmd, k.supervisor("*")):
            bus.subscribe(expr, self.inbox)
        if cfg.expected_only:
            for a in range(sc["agents"]["n"]):
                self.members.listen(a, self.inbox)
        else:  # any agent, under any id
            for expr in (k.join_as("*"), k.cmd("*"), k.heartbeat("*"), k.ack("*")):
                bus.subscribe(expr, self.inbox)
        bus.watch(k.alive("agent", "*"), self.inbox)
        bus.token(k.alive("world", "0"))
        for key in (k.tick, k.spawn, k.restart, k.done, k.telemetry, k.event, k.status,
                    k.order):
            bus.declare(key)  # ahead of the first put (zenoh: routes settle first)

    @property
    def t(self) -> float:
        """[s] sim time."""
        return self.ctx.t

    @t.setter
    def t(self, value: float) -> None:
        self.ctx.t = value

    @property
    def events(self) -> list[dict]:
        return self.sink.events

    # ---------------------------------------------------------------- the inbox

    def _handle(self, item: tuple[str, Any]) -> None:
        key, payload = item
        if isinstance(payload, bool):  # a liveliness token appeared or vanished
            self.members.on_token(key, payload)
        elif key == self.keys.gs_cmd:
            self.orders.on_order(payload)
            if self.crash_due:
                self.faults.crash(self.recorder)
        elif id_from_key(key, "supervisor") is not None:
            self.members.on_supervising(key, payload)
        elif (kind := leaf(key)) == "ack":
            self.formations.on_ack(key, payload)
        elif kind == "down":
            self.mavlink.on_down(key, payload)
        elif kind == "join":
            self.members.on_join(key, payload)
        else:
            self.commands.on_message(key, payload)

    def pump(self, timeout: float = 0.0, limit: int | None = None) -> None:
        """Handle what has arrived (waiting up to timeout [s wall] for the first item; at
        most ``limit`` items)."""
        item = self.inbox.get(timeout)
        n = 0
        while item is not None:
            self._handle(item)
            n += 1
            item = self.inbox.get(0) if limit is None or n < limit else None

    # ---------------------------------------------------------------- membership

    def _welcome_for(self, nonce: str, agent_id: int) -> Welcome:
        rt = self.rt
        return Welcome(
            nonce=nonce, id=agent_id, tick=self.ctx.tick, t=self.t, model=self.model.name,
            n_input=self.law.n_input, tables=self.tables, formation=self.formation,
            clock=self.cfg.clock, speed=self.cfg.speed, watchdog=rt["watchdog"],
            heartbeat=rt["heartbeat"], world_lost=rt["world_lost"],
            world_timeout=rt["world_timeout"], router_timeout=rt["router_timeout"])

    def _on_welcome(self, a: int) -> None:
        # its links made now, off the clock: each seeds a generator, which at first use
        # would cost the first tick a few milliseconds per hundred agents
        for direction in (DOWN, UP, CMD_DOWN, CMD_UP):
            self.net.link(direction, a)
        if self.autopilots is not None:
            self.autopilots.add(a)
            self.bus.declare(self.keys.mavlink(sysid(a), "up"))
        self.formations.joined(a)

    def _on_leave(self, a: int) -> None:
        if self.autopilots is not None:
            self.autopilots.remove(a)

    def _admit(self, wanted: list[int], what: str) -> None:
        """Wait for the agents ``wanted`` (Membership.admit), publishing the status as
        they join."""
        def wait(s: float) -> None:
            self.publish_status(starting=what == "start")
            self.pump(s)
        self.members.admit(wanted, self.rt["join_timeout"], what, self.formation, wait)

    def membership(self, t, x, ids, u, next_id):
        events = []
        gone = self.members.remove(x, ids)
        if gone:
            keep = ~np.isin(ids, gone)
            events.append({"t": t, "event": "fail", "ids": gone})
            x, ids, u = x[keep], ids[keep], u[keep]
        next_id = self.members.welcome_joins(next_id, self.formation)
        ready = self.members.take_ready()
        if ready:
            x, ids, u, ev = self._place(t, x, ids, u, ready)
            events.append(ev)
        return x, ids, u, next_id, events

    def _place(self, t: float, x: Array, ids: NDArray[np.int64], u: Array,
               ready: list[int]) -> tuple[Array, NDArray[np.int64], Array, dict]:
        """Newcomers into the swarm's rows (world.core.build.rejoin_states: a removed agent
        that asks for its id back, hung and running again, returns where it left)."""
        departed = self.members.departed
        back = [a for a in ready if a in departed]
        fresh = [a for a in ready if a not in departed]
        rows = rejoin_states(dict(self.sc["agents"]), self.model,
                             [departed.pop(a) for a in back], len(fresh), x, self.rng_join,
                             self.model_params, self.sc["safety"]["d_collision"])
        new_ids = back + fresh
        self.divergence.joined(new_ids)
        for a in new_ids:
            self.commands.joined(a, t)
            self.ctx.event("join", a, f"agent {a} {'rejoined' if a in back else 'joined'} "
                           f"mid-run (pid {self.members.agents[a].pid})")
        x = np.concatenate([x, rows])
        ids = np.concatenate([ids, np.array(new_ids, dtype=np.int64)])
        u = np.concatenate([u, np.zeros((len(new_ids), u.shape[1]))])
        order = np.argsort(ids, kind="stable")  # rows by id (a rejoiner's is lower):
        return x[order], ids[order], u[order], {"t": t, "event": "join", "ids": new_ids}

    # ---------------------------------------------------------------- the start

    def start(self, x: Array, ids: NDArray[np.int64], plan: list) -> None:
        if self.recorder is not None:
            sc = self.sc
            self.recorder.append("header", scenario=sc.name, source=sc.source,
                                 data=plain(sc.data), model=self.model.name,
                                 clock=self.cfg.clock, speed=self.cfg.speed)
        warm_up(x, self.model, self.law, self.model_params, self.sc, self.sensed)
        self.log(f"waiting for {ids.size} agents on {self.cfg.connect} "
                 f"(swarm {quote(self.cfg.swarm)}, {self.cfg.clock})")
        self._admit(ids.tolist(), "start")
        if self.cfg.clock == "realtime" and self.autopilots is None:  # (a UAV's command
            pos, vel, nb = self.sensed(x, np.zeros((x.shape[0], self.law.n_input)))  # is
            # a frame of its autopilot's link: none wasted)
            rehearse(self.ctx, self.sense_tick(REHEARSAL_TICK, self.t, ids, pos, vel, nb), ids,
                     self.commands.rehearsed, self.pump)
        if self.cfg.freeze_gc:
            gc.collect()  # 40-80 ms at 100 agents: before the clock starts
            gc.freeze()
        if self.cfg.clock == "realtime" and not self.paused:  # (paused: the first tick's)
            self.sense.next_clock = announce_start(self.ctx, self.period, self.cfg.speed,
                                             self.pump)
        self.sense.wall0 = self.clock()
        self.paused = self.cfg.paused

    def sensed(self, x: Array, u: Array) -> tuple[Array, Array, Any]:
        """What the agents sense of state x under inputs u: positions and velocities (N, 3)
        and the neighbour lists within Z_r (O(N) search)."""
        pos = self.model.positions(x)
        return pos, self.model.velocity(x, u), neighbours_within(pos, self.law.pair.Zr)

    def sense_tick(self, tick: int, t: float, ids: NDArray[np.int64], pos: Array, vel: Array,
                   nb: Any) -> SenseTick:
        """The tick's sense messages (SenseTick): each agent's state and its neighbours'."""
        return SenseTick(tick, t, ids, pos, vel, nb.indptr, nb.indices, self.formation)

    # ---------------------------------------------------------------- formations

    def begin_stage(self, stage, law) -> None:
        """A new stage at stage.t0: the schedule's (a new formation, sent now) or a
        console's order's (sent ahead). lockstep: the tick waits until every live agent
        has acknowledged it, so all apply it at this tick."""
        self.law, self.tables = law, stage.tables
        self.divergence.new_law(law)
        f = next((f for f in self.formations.pending() if f.order
                  and f.tables is stage.tables), None)
        if f is None:
            f = self.formations.new(stage.t0, stage.tables, None, self.formation)
        f.applied = True
        self.formation = f.seq
        self.ctx.event("formation", -1, f"formation {f.seq} at t = {stage.t0:g} s",
                       origin=f.order[0] if f.order else "")
        if self.cfg.clock == "lockstep":
            self.formations.gate(f, self.pump)
        # which agents applied it when: each agent's commands say (check_applied)
        self.formations.fall_due(f)

    def reconfigure(self, t: float) -> tuple[dict, str] | None:
        f = self.formations.order_due(t)
        return None if f is None else (f.tables, f"order {f.order[1]}: ")

    # ---------------------------------------------------------------- orders

    def _order_formation(self, o: Order) -> Outcome:
        pending = [(f.apply_at, f.tables) for f in self.formations.pending()]
        t_apply, tables = plan_formation(self.t, self.period, o.apply_at, o.args,
                                         self.tables, pending, self.sc["schedule"])
        build_law(self.model.name, tables)  # a value the law refuses: ParameterError
        live = self.members.live()  # realtime pre-flight: lockstep holds the tick until
        if not o.forced and self.realtime and not self.paused and live:  # every agent has
            check_reachable(self.net, live, self.t, t_apply, self.period)  # it; paused,
            # time stands: any tick is reachable there
        f = self.formations.new(t_apply, tables, (o.origin, o.seq), self.formation)
        return Outcome("accepted", f"formation {f.seq} at t = {t_apply:g} s", f.seq, t_apply)

    def _order_signal(self, o: Order) -> Outcome:
        return Outcome("applied", self.faults.signal_order(o.action, o.args))

    def _order_add(self, o: Order) -> Outcome:
        n = o.args.get("n")
        if type(n) is not int or not 1 <= n <= 1000:
            raise ParameterError("n", f"must be a whole number in [1, 1000], got {quote(n)}")
        first = max(self.members.agents, default=-1) + 1
        self.members.ask_for(list(range(first, first + n)), "n", self.inbox)
        return Outcome("applied", f"{n} agent processes asked for")

    def _order_crash(self, o: Order) -> Outcome:
        self.crash_due = True  # after the answer has gone out
        return Outcome("applied", f"the world crashes at t = {self.t:g} s")

    def _order_pause(self, o: Order) -> Outcome:
        self.paused = o.action == "pause"
        return Outcome("applied", f"{'paused' if self.paused else 'running'} at "
                       f"t = {self.t:g} s")

    # ---------------------------------------------------------------- status, pause

    def publish_status(self, force: bool = False, starting: bool = False) -> None:
        """The status for consoles (Publisher.status), with the fleet by state."""
        now = self.clock()
        failed, stale = self.members.failed, self.commands.stale
        fleet = []
        for a, ag in sorted(self.members.agents.items()):
            state = ("failed" if not ag.live or a in failed else
                     "joining" if not ag.ready else
                     "diverged" if a in self.diverged else
                     "failsafe" if a in stale else ag.state)
            fleet.append([a, state, round(now - ag.last_seen, 3), ag.formation])
        self.publisher.status(paused=self.paused, formation=self.formation,
                              tables=self.tables, fleet=fleet, force=force, starting=starting)

    def hold(self, t: float, x: Array, u: Array, ids: NDArray[np.int64]) -> None:
        """While paused: sim time stands; the command path and the consoles are served
        (a console attaching then sees where the agents wait: state x at t)."""
        if not self.paused:
            return
        if self.publisher.last_telemetry is None:
            self.publisher.snapshot(t, x, u, ids)
        self.log(f"paused at t = {self.t:g} s")
        start = self.clock()
        while self.paused:
            self.publisher.republish()
            self.publish_status()
            self.formations.resend_paced()  # formations sent while paused reach every agent
            self.formations.wait_paced(self.pump)
        self.sense.shift_wall(self.clock() - start)
        self.log(f"resumed at t = {self.t:g} s")

    # ---------------------------------------------------------------- faults

    def fault(self, t: float, event: dict, x: Array, ids: NDArray[np.int64]) -> None:
        self.t = t
        f = self.sc["faults"][event["fault"]]
        by = f"faults[{event['fault']}]"
        if event["event"] != "add":
            self.faults.scheduled(event["event"], event["ids"], f, by, self.recorder)
            return
        new = [int(a) for a in event["ids"]]
        self.members.ask_for(new, f"{by}.add", self.inbox)
        self._admit(new, f"faults at t = {t:g} s")

    # ---------------------------------------------------------------- ticks

    def observe(self, t: float, x: Array, u: Array, ids: NDArray[np.int64], min_sep: float,
                close: list[tuple[int, int]]) -> None:
        """The tick into the record, the divergence watchdog, a collision event for each
        pair the first time it comes too close, telemetry every runtime.telemetry_dt (the
        run's monitor measured both)."""
        self.publisher.record(t, x, u, ids, self.formation)
        self.divergence.watch(t, x, u, ids, self.commands.flown(ids))
        for pair in close:
            if pair not in self.collided:
                self.collided.add(pair)
                self.ctx.event("collision", pair[0], f"agents {pair[0]} and {pair[1]} closer "
                               f"than {self.sc['safety']['d_collision']:g} m")
        self.publisher.telemetry(t, x, u, ids, min_sep)

    def agent_states(self) -> dict[int, str]:
        """ok, failsafe, failed or joining (welcomed, not yet heard), per agent."""
        failed, c = self.members.failed, self.commands
        return {a: ("failed" if a in failed else "diverged" if a in self.diverged
                    else "failsafe" if a in c.failsafe or a in c.stale
                    else ag.state if ag.ready else "joining")
                for a, ag in self.members.agents.items() if ag.live}

    def source(self, cfg: SimConfig, live: dict) -> BusSource:  # engine.run.Runtime
        return BusSource(TickParts(
            self.ctx, self.pump, self.members, self.formations, self.faults, self.sense,
            self.commands, self.publisher, self.mavlink, self.router, self.diverged,
            self.hold, self.publish_status, self._sense_of), cfg, live)

    def _sense_of(self, t: float, x: Array, u: Array, ids: NDArray[np.int64]
                  ) -> tuple[Array, Array, SenseTick]:
        pos, vel, nb = self.sensed(x, u)
        return pos, vel, self.sense_tick(self.ctx.tick, t, ids, pos, vel, nb)

    def finish(self, t: float, reason: str) -> None:
        self.t = t
        wall0 = self.sense.wall0
        self.wall_run = self.clock() - wall0 if wall0 is not None else 0.0
        self.pump(0.0)  # the last commands in
        self.formations.end()
        self.stats.unanswered += self.sense.unanswered_before(self.ctx.tick)
        self.bus.put(self.keys.done, encode(Done(t=t, reason=reason)))

    def stats_json(self) -> dict[str, Any]:
        return {"clock": self.cfg.clock, "rt_priority": self.cfg.rt_priority,
                "rt_threads": self.cfg.rt_threads, "ticks": self.ctx.tick,
                **self.stats.to_json(self.ctx.bad_counts),
                "command_timeout_s": self.commands.command_timeout,
                "diverged": sorted(self.diverged), "wall_s": getattr(self, "wall_run", 0.0),
                "formations": self.formations.to_json(), "orders": self.orders.to_json()}


def run(cfg: WorldConfig, bus: Bus, clock: Callable[[], float] = time.monotonic,
        view: Any = None) -> tuple[RunResult, World]:
    """Run the scenario as the world of a distributed swarm (``view``: a telemetry sink,
    swarm.viewer.SwarmView's interface, or None). A realtime run flies a finite actuator
    limit (:func:`~world.runtime.config.realtime_limit`). A run that fails (a RunFailure)
    still leaves its result, what is known of it, in the flight record: ``exc.result``."""
    scenario, note = realtime_limit(cfg.scenario, cfg.clock)
    if note:
        print(f"world: {note}", file=sys.stderr)
        cfg = dataclasses.replace(cfg, scenario=scenario)
    world = World(cfg, bus, clock, view=view)
    try:
        result = run_scenario(cfg.scenario, runtime=world, telemetry=world.view)
    except RunFailure as exc:
        exc.result = failure_json(exc, world)
        if world.recorder is not None:
            world.recorder.append("result", json=exc.result)
            world.recorder.close()
        raise
    except BaseException:
        if world.recorder is not None:  # what was recorded stays readable
            world.recorder.close()
        raise
    finally:
        world.finish(world.t, "t_end")
        if world.view is not None:
            world.view.close()
    world.t = cfg.scenario.t_end
    return result, world


def failure_json(exc: Exception, world: World) -> dict[str, Any]:
    """What a failed run leaves: the error, the events and the runtime's figures."""
    return json_finite({"scenario": world.sc.name, "error": str(exc), "t": world.t,
                    "events": world.events, "runtime": world.stats_json()})


def result_json(result: RunResult, world: World) -> dict[str, Any]:
    """The JSON contract of `swarm sim` plus the runtime's counters."""
    out = result.to_json()
    out["events"] = [e for e in out["events"]] + [
        e for e in world.events if e["event"] not in ("formation",)]
    out["runtime"] = world.stats_json()
    return json_finite(out)


def main(args: argparse.Namespace, scenario: Scenario, view: Any = None) -> int:
    """`swarm world` (the CLI has parsed and loaded the scenario, and made the telemetry
    sink ``view`` its flags ask for)."""
    from swarm_protocol.access import agents_in
    from swarm_protocol.zenoh_bus import ZenohBus, auth_from_args

    clock = args.clock or scenario["runtime"]["clock"]
    auth = auth_from_args(args)
    rt_priority = 0
    if clock == "realtime":
        # the pacing loop competes for the GIL with the callbacks on zenoh's receive thread:
        # hand it over within 0.5 ms instead of 5 ms, so a packet leaves when it falls due
        sys.setswitchinterval(5e-4)
        rt_priority, note = realtime_priority(args.rt_priority)
        print(f"world: {note}", file=sys.stderr)
    cfg = WorldConfig.from_args(
        args, scenario, clock=clock, rt_priority=rt_priority,
        expected_only=auth is not None and auth.credential is not None,
        id_limit=getattr(args, "id_limit", None) or agents_in(getattr(args, "credentials",
                                                                      None)))
    with ZenohBus(cfg.connect, auth=auth, direct=True) as bus:  # four subscriptions an agent
        cfg = dataclasses.replace(cfg, rt_threads=later_threads_ordinary(rt_priority))
        try:
            result, world = run(cfg, bus, view=view)
        except RunFailure as exc:  # what is known of the run is written, then the line
            if cfg.json_out and getattr(exc, "result", None) is not None:
                _write_json(cfg.json_out, exc.result)
            raise
        out = result_json(result, world)
    if world.recorder is not None:
        world.recorder.append("result", json=out)
        world.recorder.close()
    if cfg.json_out:
        _write_json(cfg.json_out, out)
    else:
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
    return 0


def _write_json(path: str, data: dict[str, Any]) -> None:
    with open(path, "w", encoding="utf-8") as f:
        json.dump(data, f)
