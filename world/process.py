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
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import gc
import importlib
import json
import math
import os
import signal
import socket
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agent.core.build import FORCE_MODELS, build_law
from agent.core.guarantees import energy
from engine.run import RunResult, build_plan, json_finite, run_scenario
from engine.sim import SimConfig, actuator_limit
from swarm_protocol.bus import Bus, Inbox
from swarm_protocol.keys import DEFAULT_ENDPOINT, Keys, id_from_key, leaf
from swarm_protocol.mavlink import agent_of, key_file, sysid
from swarm_protocol.messages import (
    Ack,
    Command,
    Control,
    DecodeError,
    Done,
    Event,
    Formation,
    Heartbeat,
    Join,
    Order,
    OrderStatus,
    Refusal,
    Restart,
    SenseTick,
    Signal,
    Spawn,
    Status,
    Supervising,
    Telemetry,
    Tick,
    Welcome,
    decode,
    encode,
    fast_decoder,
    plain,
)
from swarm_protocol.record import RecordWriter
from swarm_protocol.scenario import FAULT_NET, IMPAIRMENT_KEYS, Scenario, ScenarioError
from swarm_protocol.validate import (
    ParameterError,
    RunFailure,
    check_nonnegative,
    check_positive,
    quote,
)
from world.autopilot import Autopilots
from world.core.build import initial_state
from world.core.dynamics import failsafe_input
from world.core.impairment import CMD_DOWN, CMD_UP, DOWN, UP, DelayLine, LinkSpec, Network
from world.core.neighbours import closest_pair, neighbours_within
from world.core.orders import delivery_lead, link_loss, plan_formation
from world.core.watchdog import Watchdog, agent_energy

Array = NDArray[np.float64]
_SAMPLES = 200_000  # latency samples kept per run
#: [s] realtime: how long before a packet falls due the world stops sleeping and polls
#: the clock: at an ordinary priority a timed wait can wake a millisecond or more late,
#: at a real-time priority it wakes on time (SPIN_RT; see realtime_priority)
SPIN, SPIN_RT = 2e-3, 5e-4
CLOCK_DT = 0.1  # [s sim] the clock (world/tick) goes out at most this often
#: realtime: before its clock starts the world sends each agent one sense message of this
#: tick and waits up to REHEARSAL_WAIT [s wall] for its command, which it drops
#: (World._rehearse)
REHEARSAL_TICK = -1
KILL_GRACE = 2.0  # [s wall] a kill asked of a launcher: the process gone by then, or told
#: [N or m/s] a command component beyond this is no vehicle's: not flown (its failsafe)
ABSURD_U = 1e9
REHEARSAL_WAIT = 2.0
#: [s wall] realtime: the start's clock message goes out this long before tick 0's sense
#: messages, its time that much before the start (an agent's watchdog runs from when the
#: start falls due). Each agent takes it through its inbox and waker thread: sent with
#: tick 0's sense messages it would double every agent's work at the tick with the
#: largest burst; 30 ms ahead, it is handled before that burst comes
START_LEAD = 0.03
STATUS_DT = 0.5  # [s wall] the status for ground stations goes out this often
RTO_MIN, RTO_MAX = 0.005, 1.0  # [s wall] bounds of the adaptive re-send timeout
RTO_GAIN = 2.0  # the re-send timeout in smoothed round trips
ACK_QUIET = 0.01  # [s wall] no acknowledgement for this long: the missing ones are lost
#: [s wall] a liveliness token gone this long, with the router still there, is a dead
#: process (a router that went away takes every token with it: that is no agent's failure).
#: 0.3: on a loaded machine a session can count a SIGKILLed router as there for a moment
#: after the tokens it took have gone
TOKEN_CONFIRM = 0.3
LINK_CHECK = 0.1  # [s wall] how often the world asks whether its router is there
NET_PATHS = {"sense": (DOWN, UP), "command": (CMD_DOWN, CMD_UP),
             "all": (DOWN, UP, CMD_DOWN, CMD_UP)}

__all__ = ["World", "WorldConfig", "WorldError", "main", "network_from", "realtime_priority",
           "run"]


class WorldError(RunFailure):
    """The run cannot go on (agents did not join in time); one line for the user."""


@dataclass(frozen=True)
class WorldConfig:
    """Everything the world process needs, built once (scenario < flags)."""

    scenario: Scenario
    connect: str = DEFAULT_ENDPOINT
    swarm: str = "default"
    clock: str = "lockstep"
    speed: float = 1.0
    json_out: str | None = None
    quiet: bool = False
    paused: bool = False  # start paused: sim time waits for a console's resume
    mavlink_key: bytes | None = None  # MAVLink 2 signing: the UAVs sign, and want signed
    record: str | None = None  # the flight record's file (swarm_protocol.record)
    #: access control is on (swarm up's default): the world listens only to the agents it
    #: expects (its agents.n, those it asks the launcher for, removed ones rejoining), each
    #: on its own keys; ids below id_limit have credentials (None: no limit)
    expected_only: bool = False
    id_limit: int | None = None
    #: a launcher on this host started the agents (swarm up): kills, hangs and continues
    #: are asked of it (it alone knows their processes); without one, a kill tells the
    #: agent to leave and a hang is refused
    launcher: bool = False
    #: a process of its own (``swarm world``): what exists when the clock starts (the
    #: modules, the kernels, the agents' records) lives as long as the run, so it is frozen
    #: out of the garbage collector's sight (gc.freeze), and no full collection stops the
    #: clocked loop to walk it (at 100 agents one such collection takes tens of ms, longer
    #: than a control period)
    freeze_gc: bool = False
    #: the SCHED_FIFO priority the process runs at (realtime_priority; 0: ordinary)
    rt_priority: int = 0
    rt_threads: int = 0  # how many of its threads (the main one and zenoh's)

    @property
    def runtime(self) -> dict[str, Any]:
        return self.scenario["runtime"]


def network_from(sc: Scenario) -> Network:
    """The scenario's [network] and [[links]] as a Network."""
    net = sc["network"]
    keys = IMPAIRMENT_KEYS
    down = LinkSpec(**{k: net[k] for k in keys})
    up = LinkSpec(**{k: (net[f"uplink_{k}"] if net.get(f"uplink_{k}") is not None else net[k])
                     for k in keys})
    command = LinkSpec(**{k: (net[f"command_{k}"] if net.get(f"command_{k}") is not None
                              else net[k]) for k in keys})
    overrides: dict[tuple[int, int], LinkSpec] = {}
    for ln in sc["links"]:
        dirs = {"down": (DOWN,), "up": (UP,), "both": (DOWN, UP)}[ln["direction"]]
        for d in dirs:
            base = overrides.get((d, ln["agent"]), down if d == DOWN else up)
            changes = {k: ln[k] for k in keys if ln[k] is not None}
            overrides[(d, ln["agent"])] = LinkSpec(**{**base.__dict__, **changes})
    return Network(down, up, net["seed"], overrides, command)


@dataclass
class _Agent:
    nonce: str
    pid: int
    host: str
    last_seen: float  # wall time of the last heartbeat or command
    state: str = "ok"
    live: bool = True
    ready: bool = False  # its first heartbeat came: its subscriptions are in place
    formation: int = 0  # the formation its latest command was computed with


@dataclass
class _Formation:
    """A formation in flight: re-sent to every live agent that has not acknowledged it."""

    seq: int
    apply_at: float  # [s sim]
    tables: dict
    payload: bytes  # the encoded Formation
    order: tuple[str, int] | None  # the console's order (origin, seq), None: the schedule
    deadline: float  # [s wall] every live agent acknowledged by then, or the order failed
    acked: set = field(default_factory=set)
    delivered: bool = False  # every live agent has it (cleared when an agent joins)
    applied: bool = False
    done: bool = False  # delivered or failed: reported
    switched: dict = field(default_factory=dict)  # agent -> sim time of its first command
    sent: dict = field(default_factory=dict)  # agent -> (wall time of its latest copy, copies)
    copies: int = 0
    lost: int = 0
    acks_lost: int = 0
    #: the live agents when it fell due (those that must apply it), and the wall time by
    #: which each has, or the report says which never did
    due: set | None = None
    due_by: float = math.inf
    late: dict = field(default_factory=dict)  # agent -> [s sim] applied after apply_at
    reported: bool = False  # the application report (every agent applied, or the deadline)


@dataclass
class _Order:
    msg: Order
    state: str
    formation: int = -1
    apply_at: float = 0.0
    text: str = ""
    acked: list | None = None
    missing: list | None = None


@dataclass
class _Stats:
    bad: Counter = field(default_factory=Counter)  # per sender
    late: int = 0  # lockstep: commands missing at the deadline
    sense_sent: int = 0
    sense_lost: int = 0
    cmd_received: int = 0
    cmd_lost: int = 0
    failsafe: int = 0
    stale: int = 0  # vehicle-ticks flown in failsafe: its command older than command_timeout
    stale_episodes: int = 0  # times a vehicle went over it
    unanswered: int = 0  # sense messages delivered whose command never came
    from_removed: int = 0  # messages from agents already removed (a hung one's backlog)
    outages: list = field(default_factory=list)  # [s wall] each router outage
    #: [s wall] sense sent -> its command back (per command), and, in realtime, how late a
    #: packet left against its scheduled arrival (the injected latency's fidelity)
    loop: list = field(default_factory=list)
    delivery_error: list = field(default_factory=list)


class World:
    """The Runtime of a distributed run (see the module docstring)."""

    distributed = True  # engine.run.Runtime: the agents are processes

    def __init__(self, cfg: WorldConfig, bus: Bus, clock: Callable[[], float] = time.monotonic,
                 log: Callable[[str], None] | None = None, view: Any = None):
        self.cfg, self.bus, self.clock = cfg, bus, clock
        self.sc = cfg.scenario
        self.keys = Keys(cfg.swarm)
        self.rt = cfg.runtime
        self.log = log or (lambda s: None if cfg.quiet else print(f"world: {s}",
                                                                   file=sys.stderr))
        self.model, self.mparams, self.plan = build_plan(self.sc)
        self.law = self.plan[0][1]
        self.tables = self.plan[0][0].tables
        self.formation = 0
        self.period = self.sc["control"]["dt"] or self.sc["integration"]["dt"]
        self.net = network_from(self.sc)
        self.down, self.up = DelayLine(), DelayLine()
        self.agents: dict[int, _Agent] = {}
        self.joins: list[Join] = []  # waiting for the next tick
        self.by_nonce: dict[str, int] = {}  # join requests answered (a resend is no new agent)
        self.refused: set[str] = set()  # join requests refused (claims of a flown id)
        #: the ids whose processes the launcher starts (its agents.n, those asked for)
        self.launched: set[int] = set(range(cfg.scenario["agents"]["n"]))
        #: ids whose processes a host's supervisor (swarm supervise) started: id -> its host
        self.supervised: dict[int, str] = {}
        #: kills asked of a launcher or supervisor: id -> [s wall] by when the process is gone
        self.kills: dict[int, float] = {}
        #: newcomers welcomed mid-run, not yet ready: id -> [s wall] when they are given up
        self.pending: dict[int, float] = {}
        self.failed: dict[int, str] = {}  # id -> reason, removed at the next tick
        self.hung: set[int] = set()  # failed by a silent heartbeat: told to rejoin
        self.token_lost: dict[int, float] = {}  # id -> wall time its token went
        self.departed: dict[int, Array] = {}  # removed agents' last states (a rejoin)
        self.told: dict[int, tuple[bytes, float]] = {}  # removed: (Control, wall time)
        self.cont_at: list[tuple[float, list[int]]] = []  # [s sim] SIGCONT due
        self.next_link_check = 0.0
        self.routers = bus.routers()  # the router's id: another after a restart
        self.resend_sense = False  # after an outage: re-send this tick's sense messages
        self.last_sense: dict[int, tuple[int, bytes]] = {}  # agent -> (tick, payload)
        self.failsafe: set[int] = set()  # agents whose vehicle is in failsafe
        #: [s sim] the time each agent's command in force arrived (or it joined); older
        #: than command_timeout, its vehicle flies its failsafe (stale)
        self.command_timeout = (self.rt["command_timeout"] if self.rt["command_timeout"]
                                is not None else 5 * self.period)
        self.cmd_at: dict[int, float] = {}
        self.started: dict[int, float] = {}  # [s sim] each agent's first tick in the swarm
        self.stale: set[int] = set()
        self.garbled: set[int] = set()  # sent what cannot be flown since the last tick
        #: agents whose oscillation grew (world.core.watchdog): failsafe for the run
        self.diverged: dict[int, float] = {}
        self.watchdog = self._new_watchdog(self.law)
        self.collided: set[tuple[int, int]] = set()
        #: (agent, tick) -> wall time its sense message went out, until the command comes
        self.sent_at: dict[tuple[int, int], float] = {}
        self.stats = _Stats()
        self.events: list[dict] = []
        self.rng_join = np.random.default_rng([self.sc["agents"]["seed"], 1])
        self.inbox = Inbox()
        self.t = 0.0
        self.tick = 0
        self.wall0: float | None = None
        self.next_telemetry = 0.0
        self.last_telemetry: bytes | None = None  # the latest Telemetry, encoded
        self.next_clock = 0.0
        self.rehearsed: set[int] = set()  # agents that answered the rehearsal (realtime)
        self.next_status = 0.0
        self.last_round = 0.0  # [s wall] sim time standing: the last round of copies
        self.last_ack = 0.0  # [s wall] the last acknowledgement delivered
        self.srtt = RTO_MIN  # [s wall] smoothed formation -> acknowledgement round trip
        self.host = socket.gethostname()
        self.formations: dict[int, _Formation] = {}
        self.orders: dict[tuple[str, int], _Order] = {}
        self.cmd_down, self.cmd_up = DelayLine(), DelayLine()  # the command path in flight
        self.paused = False
        self.crash_due = False  # a console's crash order: after its answer has gone out
        #: the flight record: every tick's states and commands, the events, the result
        self.recorder = RecordWriter(cfg.record) if cfg.record else None
        #: the telemetry sink given (the launching command's rerun view; None: off), set
        #: up with this run's vehicle and limits
        self.view = view
        if view is not None:
            view.setup_for(self.sc, link=True)
        k = self.keys
        #: the UAVs' autopilots (MAVLink 2, DESIGN.md section 7); None for other models
        self.autopilots: Autopilots | None = None
        self.mav_down, self.mav_up = DelayLine(), DelayLine()  # MAVLink on the command path
        if self.model.name == "uav":
            self.autopilots = Autopilots(k, self.mparams, self._bad, self.log, cfg.mavlink_key)
            bus.subscribe(k.mavlink("*", "down"), self.inbox)
        self.listening: set[int] = set()
        for expr in (k.join, k.gs_cmd, k.supervisor("*")):
            bus.subscribe(expr, self.inbox)
        if cfg.expected_only:
            for a in range(self.sc["agents"]["n"]):
                self._listen(a)
        else:  # any agent, under any id
            for expr in (k.join_as("*"), k.cmd("*"), k.heartbeat("*"), k.ack("*")):
                bus.subscribe(expr, self.inbox)
        bus.watch(k.alive("agent", "*"), self.inbox)
        bus.token(k.alive("world", "0"))
        for key in (k.tick, k.spawn, k.restart, k.done, k.telemetry, k.event, k.status,
                    k.order):
            bus.declare(key)  # ahead of the first put (zenoh: routes settle first)

    def _new_watchdog(self, law) -> Watchdog:
        m = self.sc["dynamics"]["m"]
        return Watchdog(self.rt["diverge_window"], 0.5 * m * self.rt["diverge_speed"] ** 2,
                        full=(self.model.name in FORCE_MODELS and law.steering.is_gradient
                              and getattr(law, "sigma", 0.0) > 0))

    def _listen(self, a: int) -> None:
        """Access control on: hear agent a (its join, commands, heartbeats, acks), once.
        What an agent no one expects puts reaches no subscriber: the router drops it."""
        if self.cfg.expected_only and a not in self.listening:
            self.listening.add(a)
            k = self.keys
            for expr in (k.join_as(a), k.cmd(a), k.heartbeat(a), k.ack(a)):
                self.bus.subscribe(expr, self.inbox)

    def _ask_for(self, ids: list[int], what: str) -> None:
        """Ask the launcher for agent processes with these ids (and listen for them)."""
        if self.cfg.id_limit is not None and ids and max(ids) >= self.cfg.id_limit:
            raise ParameterError(what, f"agent ids up to {max(ids)}: this run has credentials "
                                 f"for ids below {self.cfg.id_limit} only")
        for a in ids:
            self._listen(a)
        self.launched.update(ids)
        self.bus.put(self.keys.spawn, encode(Spawn(ids=np.array(ids, dtype=np.int64),
                                                   t=self.t)))

    # ---------------------------------------------------------------- messages

    def _event(self, kind: str, agent: int, text: str, origin: str = "", **data: Any
               ) -> None:
        """An event: in the result and the record, on the viewer and the bus (``origin``:
        the ground station whose order it answers, see :class:`Event`)."""
        ev = {"t": self.t, "event": kind, "agent": agent, "text": text, **data}
        self.events.append(ev)
        if self.recorder is not None:
            self.recorder.append("event", **ev)
        if self.view is not None:
            self.view.event(self.t, kind, text)
        self.bus.put(self.keys.event, encode(Event(t=self.t, kind=kind, agent=agent, text=text,
                                                       origin=origin)))
        self.log(f"t={self.t:g} {kind}: {text}")

    def _bad(self, sender: str, exc: Exception) -> None:
        self.stats.bad[sender] += 1
        if self.stats.bad[sender] == 1:  # logged once per sender
            self._event("bad_message", -1, f"from {sender}: {exc}")

    def _handle(self, item: tuple[str, Any]) -> None:
        key, payload = item
        if isinstance(payload, bool):  # a liveliness token appeared or vanished
            ident = id_from_key(key, "agent")
            if ident is not None and ident.isdigit():
                a = int(ident)
                if payload:
                    self.token_lost.pop(a, None)
                elif a in self.agents and self.agents[a].live and a not in self.failed:
                    self.token_lost.setdefault(a, self.clock())  # confirmed in _confirm_tokens
            return
        if key == self.keys.gs_cmd:
            self._on_order(payload)
            return
        if "/supervisor/" in key:
            self._on_supervising(key, payload)
            return
        kind = leaf(key)
        if kind == "ack":
            self._on_ack(key, payload)
            return
        if kind == "down":
            self._on_mavlink(key, payload)
            return
        if kind == "join":
            try:
                j = decode(payload, Join)
                own = id_from_key(key, "agent")
                if own is not None and str(j.requested_id) != own:
                    raise DecodeError(f"join: requested_id: {j.requested_id} on agent "
                                      f"{own}'s key")
            except DecodeError as exc:
                self._bad(key, exc)
                return
            a = self.by_nonce.get(j.nonce)
            if a is None:
                if self._flying(j.requested_id):
                    self._refuse(j)
                elif all(q.nonce != j.nonce for q in self.joins):
                    self.joins.append(j)
            elif self.agents[a].live and not self.agents[a].ready:
                self._send_welcome(j.nonce, a)  # it asked again: the welcome was lost
            return
        sender = id_from_key(key, "agent") or key
        try:
            msg = decode(payload, (Command, Heartbeat))
            if str(msg.id) != sender:
                raise DecodeError(f"{msg.TYPE}: id: {msg.id} on agent {sender}'s key")
            if msg.id in self.agents and not self.agents[msg.id].live:
                self.stats.from_removed += 1  # late, from an agent already removed:
                self._tell_again(msg.id)  # its leave or rejoin may have been lost
                return
            if msg.id not in self.agents:
                raise DecodeError(f"{msg.TYPE}: id: unknown agent id {msg.id}")
            if isinstance(msg, Command) and msg.mavlink:
                if self.autopilots is None:
                    raise DecodeError(f"command: mavlink: a {self.model.name} vehicle takes u")
                msg = dataclasses.replace(msg, u=self.autopilots.guidance(msg.id, msg.mavlink),
                                          mavlink=b"")
            elif (isinstance(msg, Command) and self.autopilots is not None
                  and msg.mode == "law"):
                raise DecodeError("command: u: a UAV's guidance comes as a MAVLink frame")
            if isinstance(msg, Command) and msg.u.shape[0] != self.law.n_input:
                raise DecodeError(f"command: u: {msg.u.shape[0]} components, the model takes "
                                  f"{self.law.n_input}")
            if isinstance(msg, Command) and float(np.abs(msg.u).max(initial=0.0)) > ABSURD_U:
                raise DecodeError(f"command: u: {quote(msg.u.tolist())} is absurd (a component "
                                  f"beyond {ABSURD_U:g})", "command", "u")
        except DecodeError as exc:
            self._bad(f"agent/{sender}", exc)
            if (exc.message == "command" and exc.field == "u" and sender.isdigit()
                    and int(sender) in self.agents and self.agents[int(sender)].live):
                self.garbled.add(int(sender))  # a command that cannot be flown (NaN, inf,
            return  # absurd): its vehicle's failsafe at the next tick
        agent = self.agents[msg.id]
        agent.last_seen = self.clock()
        agent.ready = True
        if isinstance(msg, Heartbeat):
            if msg.state != agent.state:
                agent.state = msg.state
                self._event("state", msg.id, f"agent {msg.id} is {msg.state}")
            return
        if msg.tick == REHEARSAL_TICK and msg.mode == "law":
            self.rehearsed.add(msg.id)
            return
        self.stats.cmd_received += 1
        if msg.mode == "law":
            agent.formation = msg.formation
            f = self.formations.get(msg.formation)
            if f is not None and msg.id not in f.switched:
                f.switched[msg.id] = msg.tick * self.period
        sent = self.sent_at.pop((msg.id, msg.tick), None)
        if sent is not None and len(self.stats.loop) < _SAMPLES:
            self.stats.loop.append(agent.last_seen - sent)
        arrival = self.net.link(UP, msg.id).send(self.t)
        if arrival is None:
            self.stats.cmd_lost += 1
            return
        self.up.push(max(arrival, self.t), msg)

    def pump(self, timeout: float = 0.0, limit: int | None = None) -> None:
        """Handle what has arrived (waiting up to timeout [s wall] for the first item; at
        most ``limit`` items)."""
        item = self.inbox.get(timeout)
        n = 0
        while item is not None:
            self._handle(item)
            n += 1
            item = self.inbox.get(0) if limit is None or n < limit else None

    def _check_heartbeats(self) -> None:
        """Failures: a token gone for TOKEN_CONFIRM with the router there (a dead process),
        a heartbeat silent for runtime.heartbeat_timeout (a hung one). A router that went
        away is no agent's failure: sim time holds until it is back (:meth:`_outage`)."""
        now = self.clock()
        if not self._confirm_tokens():
            return
        for a, ag in self.agents.items():
            if (ag.live and a not in self.failed and a not in self.pending
                    and now - ag.last_seen > self.rt["heartbeat_timeout"]):
                self.failed[a] = (f"no heartbeat for {now - ag.last_seen:.2f} s "
                                  f"(hung, runtime.heartbeat_timeout = "
                                  f"{self.rt['heartbeat_timeout']:g} s)")
                self.hung.add(a)
        for a, due in list(self.kills.items()):
            ag = self.agents.get(a)
            if ag is None or not ag.live or a in self.failed:
                del self.kills[a]
            elif now > due:  # whoever said it started this process did not end it
                del self.kills[a]
                self.failed[a] = (f"a kill asked of its launcher did not end it within "
                                  f"{KILL_GRACE:g} s: told to leave")

    def _confirm_tokens(self) -> bool:
        """Tokens gone for TOKEN_CONFIRM with the router there: those agents failed. False
        when the router had gone (the outage has been waited out)."""
        now = self.clock()
        if now >= self.next_link_check or self.token_lost:
            self.next_link_check = now + LINK_CHECK
            if self.bus.routers() != self.routers:  # gone, or back as a new process
                self._outage()
                return False
        for a, lost in list(self.token_lost.items()):
            ag = self.agents.get(a)
            if ag is None or not ag.live or a in self.failed:
                del self.token_lost[a]
            elif now - lost >= TOKEN_CONFIRM:
                del self.token_lost[a]
                self.failed[a] = "process gone (liveliness token lost)"
        return True

    def _outage(self) -> None:
        """The router is gone (or was, between two looks: a restarted router has a new
        id): hold sim time, then, once it is back, give every live agent a heartbeat
        timeout to be heard again (their sessions reconnect on their own)."""
        start = self.clock()
        self._event("router_lost", -1, f"router at {self.cfg.connect} lost at t = "
                    f"{self.t:g} s: sim time holds")
        while not self.bus.routers():
            if self.clock() - start > self.rt["router_timeout"]:
                raise WorldError(f"the router at {self.cfg.connect} has been gone for "
                                 f"{self.rt['router_timeout']:g} s (runtime.router_timeout)")
            time.sleep(0.05)
        back = self.clock()
        self.routers = self.bus.routers()
        self.token_lost.clear()
        grace = back + self.rt["heartbeat_timeout"]
        live = [a for a, ag in self.agents.items() if ag.live]
        while self.clock() < grace and any(self.agents[a].last_seen < back for a in live):
            self.pump(0.05)
        now = self.clock()
        for a in live:  # the outage is no silence of theirs
            self.agents[a].last_seen = max(self.agents[a].last_seen, now)
        self.token_lost.clear()
        if self.wall0 is not None and self.cfg.clock == "realtime":
            self.wall0 += now - start  # the wall clock paused with sim time
        self.stats.outages.append(now - start)
        self.resend_sense = True  # lockstep: this tick's sense messages may be lost
        self._event("router_back", -1, f"router back after {back - start:.2f} s; "
                    f"{len(live)} agents heard again; sim time runs at t = {self.t:g} s")

    # ---------------------------------------------------------------- joining

    def _flying(self, a: int) -> bool:
        """Whether agent id ``a`` belongs to a live member (joined, or welcomed and not yet
        ready): a second process's claim of it is refused."""
        return a >= 0 and a in self.agents and self.agents[a].live

    def _refuse(self, j: Join) -> None:
        """A claim of a flown id: the claimant is told (its join ends with the reason), the
        flying agent and the swarm are not touched; one event per claimant."""
        a = self.agents[j.requested_id]
        reason = (f"agent {j.requested_id} flies in pid {a.pid} on {quote(a.host)}; "
                  f"pid {j.pid} on {quote(j.host)} asked for it")
        self.bus.put(self.keys.welcome(j.nonce), encode(Refusal(nonce=j.nonce, reason=reason)))
        if j.nonce not in self.refused:
            self.refused.add(j.nonce)
            self._event("claim_refused", j.requested_id, f"a claim of agent "
                        f"{j.requested_id}'s id refused: {reason}")

    def _welcome(self, j: Join, agent_id: int) -> None:
        self.agents[agent_id] = _Agent(j.nonce, j.pid, j.host, self.clock(),
                                       formation=self.formation)
        self.by_nonce[j.nonce] = agent_id
        # its links made now, off the clock: each seeds a generator, which at first use
        # would cost the first tick a few milliseconds per hundred agents
        for direction in (DOWN, UP, CMD_DOWN, CMD_UP):
            self.net.link(direction, agent_id)
        if self.autopilots is not None:
            self.autopilots.add(agent_id)
            self.bus.declare(self.keys.mavlink(sysid(agent_id), "up"))
        for f in self.formations.values():
            if f.applied:  # the welcome carries the tables in force
                f.acked.add(agent_id)
            else:  # the newcomer needs it too
                f.delivered = False
        self._send_welcome(j.nonce, agent_id)

    def _send_welcome(self, nonce: str, agent_id: int) -> None:
        self.bus.put(self.keys.welcome(nonce), encode(Welcome(
            nonce=nonce, id=agent_id, tick=self.tick, t=self.t, model=self.model.name,
            n_input=self.law.n_input, tables=self.tables, formation=self.formation,
            clock=self.cfg.clock, speed=self.cfg.speed, watchdog=self.rt["watchdog"],
            heartbeat=self.rt["heartbeat"], world_lost=self.rt["world_lost"],
            world_timeout=self.rt["world_timeout"],
            router_timeout=self.rt["router_timeout"])))

    def _admit(self, wanted: list[int], timeout: float, what: str) -> None:
        """Welcome joiners into the ids ``wanted`` (the requested id if free; one that
        asked for no id, or for one not wanted, the lowest free one; a claim of a flying
        agent's id is refused) and wait until each is
        ready (its first heartbeat: its subscriptions are declared, so the first sense
        message reaches it); WorldError after timeout [s wall]."""
        free = sorted(set(wanted))
        deadline = self.clock() + timeout
        while True:
            rest = []
            # those whose requested id is free first: another must not take it; one that
            # asks for an id no agent has had, not among these, gets it at a later tick
            # (membership), not another's
            for j in sorted(self.joins, key=lambda j: j.requested_id not in free):
                r = j.requested_id
                if r not in free and self._flying(r):
                    self._refuse(j)
                    continue
                if not free or (r >= 0 and r not in free and r not in self.agents):
                    rest.append(j)  # for a later tick
                    continue
                a = j.requested_id if j.requested_id in free else free[0]
                self._welcome(j, a)
                free.remove(a)
            self.joins = rest
            ready = sum(1 for a in wanted if a in self.agents and self.agents[a].ready)
            if ready == len(wanted):
                return
            left = deadline - self.clock()
            if left <= 0:
                raise WorldError(f"{what}: {ready} of {len(wanted)} agents joined within "
                                 f"runtime.join_timeout = {timeout:g} s")
            self.publish_status(starting=what == "start")  # the agents as they join
            self.pump(min(left, 0.05))

    def _warm_up(self, x: Array) -> None:
        """Load the compiled kernels a tick uses now, while the agents start, not on the
        first tick (that would be a late first tick in realtime)."""
        u = np.zeros((x.shape[0], self.law.n_input))
        pos, vel, _ = self.sensed(x, u)
        closest_pair(pos)
        # the run's collision search (engine.run: agents within safety.d_collision) takes
        # the cell list, which a swarm that senses everyone (Z_r = inf) loads nowhere else:
        # numba loading it at the first close pair would make that tick late
        if self.sc["safety"]["d_collision"] > 0:
            neighbours_within(pos, self.sc["safety"]["d_collision"])
        self.model.hold(0.0, x, u, self.mparams.vector(), self.sc["integration"]["dt"], 1)
        energy(0.0, pos, vel, self.sc["dynamics"]["m"], self.law.steering, self.law.pair)
        # a stage's metrics (at its end, mid-run) may need scipy.optimize (a bounded
        # steering's force bound), which the batch path imports only then: imported here,
        # or a realtime world would stall 0.2-0.7 s at its first stage's end
        importlib.import_module("scipy.optimize")
        fast_decoder(Command)  # compiled now, not at the first tick's commands

    def start(self, x: Array, ids: NDArray[np.int64], plan: list) -> None:
        if self.recorder is not None:
            sc = self.sc
            self.recorder.append("header", scenario=sc.name, source=sc.source,
                                 data=plain(sc.data), model=self.model.name,
                                 clock=self.cfg.clock, speed=self.cfg.speed)
        self._warm_up(x)
        self.log(f"waiting for {ids.size} agents on {self.cfg.connect} "
                 f"(swarm {quote(self.cfg.swarm)}, {self.cfg.clock})")
        self._admit(ids.tolist(), self.rt["join_timeout"], "start")
        for a in ids.tolist():
            self._event("join", a, f"agent {a} joined (pid {self.agents[a].pid})")
        if self.cfg.clock == "realtime" and self.autopilots is None:  # (a UAV's command
            self._rehearse(x, ids)  # is a frame of its autopilot's link: none wasted)
        if self.cfg.freeze_gc:
            gc.collect()  # 40-80 ms at 100 agents: before the clock starts
            gc.freeze()
        if self.cfg.clock == "realtime" and not self.paused:  # (paused: the first tick's)
            self._announce_start()
        self.wall0 = self.clock()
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

    def _announce_start(self) -> None:
        """realtime: the clock's one message (the start of every agent's wall-clock
        watchdog), START_LEAD before the start, with the sim time of its sending; then
        the wait for the start, handling what comes."""
        tick = Tick(tick=round(self.t / self.period), t=self.t - START_LEAD * self.cfg.speed)
        self.bus.put(self.keys.tick, encode(tick))
        self.next_clock = math.inf  # no other in realtime
        start = self.clock() + START_LEAD
        while (left := start - self.clock()) > 0:
            self.pump(left)

    def _rehearse(self, x: Array, ids: NDArray[np.int64]) -> None:
        """realtime, before the clock starts: one sense message of REHEARSAL_TICK to each
        agent (the state at the start, out of band: no impairment), and a wait until each
        has answered (its command is dropped) or REHEARSAL_WAIT has passed. The first
        message on each agent's keys costs the router a route and, with access control,
        a policy check, which for a whole swarm at once would make the first tick late by
        hundreds of milliseconds: it is done before tick 0 falls due. The clock's key
        first, with a tick of REHEARSAL_TICK: its first message costs the router a route to
        every agent, and what the world puts next waits behind it on the one link. An agent
        takes any tick for the start of its wall-clock watchdog: it is re-armed at the real
        one."""
        self.bus.put(self.keys.tick, encode(Tick(tick=REHEARSAL_TICK, t=self.t)))
        pos, vel, nb = self.sensed(x, np.zeros((x.shape[0], self.law.n_input)))
        sense = self.sense_tick(REHEARSAL_TICK, self.t, ids, pos, vel, nb)
        for i, a in enumerate(ids.tolist()):
            self.bus.put(self.keys.sense(a), sense.encode(i, self.t))
        end = self.clock() + REHEARSAL_WAIT
        while len(self.rehearsed) < ids.size and self.clock() < end:
            self.pump(0.05)

    def begin_stage(self, stage, law) -> None:
        """A new stage at stage.t0: the schedule's (a new formation, sent now) or a
        console's order's (sent ahead). lockstep: the tick waits until every live agent
        has acknowledged it, so all apply it at this tick."""
        self.law, self.tables = law, stage.tables
        self.watchdog = self._new_watchdog(law)  # a new law: a new energy
        f = next((f for f in self.formations.values() if f.order and not f.applied
                  and f.tables is stage.tables), None)
        if f is None:
            f = self._new_formation(stage.t0, stage.tables, None)
        f.applied = True
        self.formation = f.seq
        self._event("formation", -1, f"formation {f.seq} at t = {stage.t0:g} s",
                    origin=f.order[0] if f.order else "")
        if self.cfg.clock == "lockstep":
            self._gate(f)
        # which agents applied it when: each agent's commands say (_check_applied)
        f.due = set(self._live())
        f.due_by = self.clock() + self.rt["order_deadline"]

    def reconfigure(self, t: float) -> tuple[dict, str] | None:
        f = self._order_due(t)
        return None if f is None else (f.tables, f"order {f.order[1]}: ")

    def _order_due(self, t: float) -> _Formation | None:
        due = [f for f in self.formations.values()
               if f.order and not f.applied and f.apply_at <= t + 1e-9]
        return min(due, key=lambda f: f.apply_at) if due else None

    # ---------------------------------------------------------------- the command path

    def _live(self) -> list[int]:
        return [a for a, ag in self.agents.items()
                if ag.live and ag.ready and a not in self.failed]

    def _new_formation(self, apply_at: float, tables: dict, order) -> _Formation:
        seq = max(self.formations, default=self.formation) + 1
        f = _Formation(seq, apply_at, tables, encode(Formation(
            seq=seq, apply_at=apply_at, tables=tables)), order,
            self.clock() + self.rt["order_deadline"])
        self.formations[seq] = f
        self._resend(self.t, f)
        self.last_round = self.clock()
        return f

    def _resend(self, t: float, only: _Formation | None = None) -> None:
        """A copy of each formation in flight to each live agent that has not acknowledged
        it, through that agent's command path (lost or delayed as configured)."""
        live = self._live()
        for f in [only] if only is not None else self.formations.values():
            if f.delivered:
                continue
            now = self.clock()
            for a in live:
                if a in f.acked:
                    continue
                f.copies += 1
                f.sent[a] = (now, f.sent[a][1] + 1 if a in f.sent else 1)
                arrival = self.net.link(CMD_DOWN, a).send(t)
                if arrival is None:
                    f.lost += 1
                else:
                    self.cmd_down.push(arrival, (a, f.seq))
        self._command_path(t)

    @property
    def rto(self) -> float:
        """[s wall] the re-send timeout: RTO_GAIN smoothed round trips (TCP's EWMA, gain
        1/8, sampled from copies sent once: Karn), within RTO_MIN ... RTO_MAX."""
        return min(RTO_MAX, max(RTO_MIN, RTO_GAIN * self.srtt))

    def _resend_paced(self, only: _Formation | None = None) -> None:
        """While sim time stands (paused, or a lockstep tick held for a formation), no
        tick paces the copies: a round of copies to every agent that has not acknowledged
        when the acknowledgements have gone quiet (none for ACK_QUIET: the rest are
        lost, not slow) or ``rto`` after the last round, and never within RTO_MIN of it
        (the pump wakes on every acknowledgement: a round on each would send N^2)."""
        now = self.clock()
        since = now - self.last_round
        if since >= RTO_MIN and (now - self.last_ack >= ACK_QUIET or since >= self.rto):
            self.last_round = now
            self._resend(self.t, only)
        else:
            self._command_path(self.t)

    def _pump_paced(self) -> None:
        """Wait for what comes, until the next round of copies could be due."""
        now = self.clock()
        due = max(self.last_round + RTO_MIN, self.last_ack + ACK_QUIET)
        self.pump(max(0.0, min(0.05, due - now)))

    def _command_path(self, t: float) -> None:
        """Deliver the formations and acknowledgements due by t [s sim]."""
        for a, seq in self.cmd_down.due(t + 1e-9):
            if a in self.agents and self.agents[a].live:
                self.bus.put(self.keys.formation(a), self.formations[seq].payload)
        for ack in self.cmd_up.due(t + 1e-9):
            f = self.formations[ack.seq]
            self.last_ack = self.clock()
            sent = f.sent.get(ack.id)
            if ack.id not in f.acked and sent is not None and sent[1] == 1:  # Karn: a copy
                self.srtt += 0.125 * (self.clock() - sent[0] - self.srtt)  # sent once only
            f.acked.add(ack.id)
        self._check_delivery()

    def _check_delivery(self) -> None:
        now = self.clock()
        live = self._live()
        for f in self.formations.values():
            missing = [] if f.delivered else [a for a in live if a not in f.acked]
            f.delivered = not missing
            if f.done:
                continue
            if not missing:
                f.done = True
                if f.order is not None and not f.reported:
                    self._order_state(f.order, "delivered", f"every live agent ({len(live)})"
                                      f" has formation {f.seq}", acked=sorted(f.acked))
            elif now > f.deadline:
                f.done = True
                if f.order is not None and not f.reported:
                    self._order_state(f.order, "failed", f"{len(missing)} live agents had not "
                                      f"acknowledged formation {f.seq} within "
                                      f"runtime.order_deadline = {self.rt['order_deadline']:g}"
                                      " s", acked=sorted(f.acked), missing=missing)
                self._event("formation_late", -1, f"formation {f.seq}: agents {missing} had "
                            "not acknowledged it by the deadline")

    def _check_applied(self) -> None:
        """Each formation that fell due: an event for each agent that applied it late (its
        first command under it computed from a tick after apply_at), and once every agent
        due has applied it (or runtime.order_deadline after it fell due) the report: the
        order is ``applied`` only if every one did at apply_at, else ``late`` (how many on
        time, who was late and by how much) or ``failed`` (who never did)."""
        for f in self.formations.values():
            if f.due is None or f.reported:
                continue
            due = sorted(a for a in f.due if a in self.agents and self.agents[a].live
                         and a not in self.failed)
            for a in due:
                ts = f.switched.get(a)
                if ts is not None and ts > f.apply_at + 1e-9 and a not in f.late:
                    f.late[a] = ts
                    self._event("late", a, f"agent {a} applied formation {f.seq} at t = "
                                f"{ts:g} s, {ts - f.apply_at:.3g} s after t = "
                                f"{f.apply_at:g} s", formation=f.seq, applied_at=ts)
            never = [a for a in due if a not in f.switched]
            if never and self.clock() <= f.due_by:
                continue
            f.reported = True
            on_time = len(due) - len(never) - len(f.late)
            late = ", ".join(f"{a} at {ts:g} s (+{ts - f.apply_at:.3g} s)"
                             for a, ts in sorted(f.late.items()))
            if never:
                state = "failed"
                text = (f"formation {f.seq}: {on_time} of {len(due)} agents applied it at t = "
                        f"{f.apply_at:g} s; never within runtime.order_deadline: {never}"
                        + (f"; late: {late}" if late else ""))
            elif f.late:
                state = "late"
                text = (f"formation {f.seq}: {on_time} of {len(due)} agents applied it at t = "
                        f"{f.apply_at:g} s; late: {late}")
            else:
                state = "applied"
                text = f"formation {f.seq} applied at t = {f.apply_at:g} s by all {len(due)}"
            if f.order is not None:
                self._order_state(f.order, state, text, missing=never)
            self._event("formation_applied" if state == "applied" else "formation_late", -1,
                        (f"order {f.order[1]}: " if f.order else "") + text,
                        formation=f.seq, state=state)

    def _gate(self, f: _Formation) -> None:
        """lockstep: hold this tick until every live agent has formation f (re-sent every
        ``rto``; sim time stands, so what is in flight arrives now)."""
        deadline = self.clock() + self.rt["order_deadline"]
        while True:
            self._command_path(math.inf)
            missing = [a for a in self._live() if a not in f.acked]
            if not missing:
                return
            if self.clock() > deadline:
                self._event("formation_late", -1, f"formation {f.seq}: agents {missing} had "
                            f"not acknowledged it at t = {self.t:g} s: the tick goes on")
                return
            self._resend_paced(f)
            self._pump_paced()

    def _on_ack(self, key: str, payload: bytes) -> None:
        sender = id_from_key(key, "agent") or key
        try:
            ack = decode(payload, Ack)
            if str(ack.id) != sender:
                raise DecodeError(f"ack: id: {ack.id} on agent {sender}'s key")
            if ack.id not in self.agents:
                raise DecodeError(f"ack: id: unknown agent id {ack.id}")
            if ack.seq not in self.formations:
                raise DecodeError(f"ack: seq: no formation {ack.seq}")
        except DecodeError as exc:
            self._bad(f"agent/{sender}", exc)
            return
        self.agents[ack.id].last_seen = self.clock()
        f = self.formations[ack.seq]
        arrival = self.net.link(CMD_UP, ack.id).send(self.t)
        if arrival is None:
            f.acks_lost += 1
            return
        self.cmd_up.push(arrival, ack)

    # ---------------------------------------------------------------- MAVLink

    def _on_mavlink(self, key: str, payload: bytes) -> None:
        """Frames from the ground station to a UAV: onto its command path."""
        system = id_from_key(key, "mavlink") or ""
        a = agent_of(int(system)) if system.isdigit() else None
        if self.autopilots is None or a is None or a not in self.autopilots.vehicles:
            self._bad(key, DecodeError(f"mavlink: no UAV system {quote(system)} in this swarm"))
            return
        arrival = self.net.link(CMD_DOWN, a).send(self.t)
        if arrival is not None:
            self.mav_down.push(arrival, (a, payload))

    def _mavlink(self, t: float, x: Array, ids: NDArray[np.int64], pos: Array,
                 vel: Array) -> None:
        """Each tick: the ground station's frames due by t to the autopilots, their
        replies and telemetry back over the command path."""
        ap = self.autopilots
        row = {int(a): i for i, a in enumerate(ids.tolist())}
        replies: list[tuple[int, bytes]] = []
        for a, payload in self.mav_down.due(t + 1e-9):
            if a in row:
                frames = ap.on_down(a, payload, pos[row[a]], vel[row[a]])
                replies.extend((a, f) for f in frames)
        s = self.stats
        drop = s.sense_lost / s.sense_sent if s.sense_sent else 0.0
        for a, frames in replies + ap.telemetry(t, x, ids, self.failsafe, drop):
            arrival = self.net.link(CMD_UP, a).send(t)
            if arrival is not None:
                self.mav_up.push(arrival, (a, frames))
        for a, frames in self.mav_up.due(t + 1e-9):
            self.bus.put(self.keys.mavlink(sysid(a), "up"), frames)

    # ---------------------------------------------------------------- orders

    def _on_order(self, payload: bytes) -> None:
        try:
            o = decode(payload, Order)
        except DecodeError as exc:
            self._bad("gs", exc)
            return
        key = (o.origin, o.seq)
        known = self.orders.get(key)
        if known is not None:  # a re-send: the answer again (it may have been lost)
            self._publish_order(key)
            return
        try:
            rec = self._execute(o)
        except ParameterError as exc:
            rec = _Order(o, "refused", text=f"{o.action}: {exc}")
        self.orders[key] = rec
        flag = " (forced past its pre-flight check)" if o.forced else ""
        kind = "refusal" if rec.state == "refused" else "order"
        self._event(kind, -1, f"order {o.seq} {quote(o.text)} {rec.state}{flag}: {rec.text}",
                    origin=o.origin, order=o.seq, forced=o.forced)
        self._publish_order(key)
        if self.crash_due:
            self.crash()

    def _execute(self, o: Order) -> _Order:
        """Carry out an order (formations: accept it for its tick); ParameterError
        names what is wrong, and nothing has changed then."""
        a = o.args
        if o.action == "formation":
            pending = [(f.apply_at, f.tables) for f in self.formations.values() if not f.applied]
            t_apply, tables = plan_formation(self.t, self.period, o.apply_at, a, self.tables,
                                             pending, self.sc["schedule"])
            build_law(self.model.name, tables)  # a value the law refuses: ParameterError
            if not o.forced:
                self._reachable(t_apply)
            f = self._new_formation(t_apply, tables, (o.origin, o.seq))
            return _Order(o, "accepted", f.seq, t_apply, f"formation {f.seq} at t = "
                          f"{t_apply:g} s")
        if o.action == "net":
            return _Order(o, "applied", text=self._set_net(a))
        if o.action in ("kill", "hang", "cont"):
            ids = a.get("ids")
            if not isinstance(ids, list) or not ids or not all(type(i) is int for i in ids):
                raise ParameterError("ids", f"must be a list of agent ids, got {quote(ids)}")
            for i in ids:
                if i not in self.agents or not self.agents[i].live:
                    raise ParameterError("ids", f"no live agent with id {i}")
                if o.action != "kill" and not self._owned(i):
                    raise ParameterError("ids", f"agent {i}'s process (on "
                                         f"{quote(self.agents[i].host)}) was not started by "
                                         f"this world's launcher: only it can {o.action} it")
            hang_for = a.get("for")  # [s sim]
            if o.action == "hang" and hang_for is not None:
                hang_for = check_positive("for", hang_for)
            return _Order(o, "applied", text=self._signal(o.action, ids, "the console",
                                                          hang_for))
        if o.action == "add":
            n = a.get("n")
            if type(n) is not int or not 1 <= n <= 1000:
                raise ParameterError("n", f"must be a whole number in [1, 1000], got {quote(n)}")
            first = max(self.agents, default=-1) + 1
            self._ask_for(list(range(first, first + n)), "n")
            return _Order(o, "applied", text=f"{n} agent processes asked for")
        if o.action == "crash":
            self.crash_due = True  # after the answer has gone out
            return _Order(o, "applied", text=f"the world crashes at t = {self.t:g} s")
        if o.action == "router":
            down = check_nonnegative("down", a.get("down", 1.0))  # [s wall]
            return _Order(o, "applied", text=self._restart_router(down))
        if o.action in ("pause", "resume"):
            self.paused = o.action == "pause"
            return _Order(o, "applied", text=f"{'paused' if self.paused else 'running'} at "
                          f"t = {self.t:g} s")
        raise ParameterError("action", f"unknown action {quote(o.action)}")  # pragma: no cover

    def _reachable(self, t_apply: float) -> None:
        """realtime pre-flight: ParameterError (key ``at``) when the command path cannot
        bring a formation to every live agent by t_apply [s sim] with DELIVERY_P: its
        worst link's loss (as configured, or as measured if worse over 50 copies or more)
        and delay (latency + 3 jitter), one copy a control period
        (world.core.orders.delivery_lead). Lockstep holds the tick until every agent has
        it, and a paused world's time stands: any tick is reachable there."""
        live = self._live()
        if self.cfg.clock != "realtime" or self.paused or not live:
            return
        loss, delay = 0.0, 0.0
        for a in live:
            link = self.net.link(CMD_DOWN, a)
            sp = link.spec
            measured = link.lost / link.sent if link.sent >= 50 else 0.0
            loss = max(loss, link_loss(sp.loss, sp.ge_p, sp.ge_r, sp.ge_loss), measured)
            delay = max(delay, sp.latency + 3 * sp.jitter)
        need = delivery_lead(len(live), loss, delay, self.period)
        lead = t_apply - self.t
        if lead + 1e-9 < need.lead:
            copies = f"{need.copies:g} copies" if math.isfinite(need.copies) else "no copy"
            raise ParameterError("at", f"t = {t_apply:g} s is {lead:.3g} s ahead; the command "
                                 f"path (loss {loss:.0%}, delay {delay * 1e3:.0f} ms, a copy "
                                 f"every {self.period:g} s) reaches all {len(live)} agents "
                                 f"with 99 % probability only after {copies}, "
                                 f"{need.lead:.3g} s: give at=+{math.ceil(need.lead * 10) / 10:g}s"
                                 " or more, or --force")

    def _set_net(self, a: dict) -> str:
        path = a.get("path", "all")
        if path not in NET_PATHS:
            raise ParameterError("path", f"unknown value {quote(path)}; known: "
                                 + ", ".join(sorted(NET_PATHS)))
        agent = a.get("agent")
        if agent is not None and (type(agent) is not int or agent not in self.agents):
            raise ParameterError("agent", f"no agent with id {quote(agent)}")
        changes = {k: v for k, v in a.items() if k not in ("path", "agent")}
        for k, v in changes.items():
            if k not in IMPAIRMENT_KEYS:
                raise ParameterError(k, "unknown key; known: " + ", ".join(IMPAIRMENT_KEYS))
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ParameterError(k, f"must be a number, got {quote(v)}")
        for d in NET_PATHS[path]:  # check every spec first: all or nothing
            LinkSpec(**{**self.net.default[d].__dict__, **changes})
        for d in NET_PATHS[path]:
            self.net.set(d, agent, **{k: float(v) for k, v in changes.items()})
        who = "every agent" if agent is None else f"agent {agent}"
        return f"{path} links of {who}: " + ", ".join(f"{k}={v:g}" for k, v in changes.items())

    def _order_state(self, key: tuple[str, int], state: str, text: str,
                     acked: list | None = None, missing: list | None = None) -> None:
        rec = self.orders.get(key)
        if rec is None:
            return
        rec.state, rec.text = state, text
        rec.acked, rec.missing = acked, missing
        self._publish_order(key)

    def _publish_order(self, key: tuple[str, int]) -> None:
        rec = self.orders[key]
        f = self.formations.get(rec.formation)
        acked = sorted(f.acked) if f is not None else (rec.acked or [])
        missing = ([a for a in self._live() if a not in f.acked]  # not yet acknowledged,
                   if f is not None and not f.reported  # or, once applied: never applied
                   else (rec.missing or []))
        self.bus.put(self.keys.order, encode(OrderStatus(
            origin=key[0], seq=key[1], state=rec.state, formation=rec.formation,
            apply_at=rec.apply_at, acked=np.array(acked, dtype=np.int64),
            missing=np.array(missing, dtype=np.int64), text=rec.text)))

    def publish_status(self, force: bool = False, starting: bool = False) -> None:
        """Every STATUS_DT wall seconds: the fleet and the law in force, for consoles
        (``starting``: the agents are still joining for the first tick; its context says
        so, and a console waits for a status without it)."""
        now = self.clock()
        if not force and now < self.next_status:
            return
        self.next_status = now + STATUS_DT
        fleet = []
        for a, ag in sorted(self.agents.items()):
            state = ("failed" if not ag.live or a in self.failed else
                     "joining" if not ag.ready else
                     "diverged" if a in self.diverged else
                     "failsafe" if a in self.stale else ag.state)
            fleet.append([a, state, round(now - ag.last_seen, 3), ag.formation])
        sc = self.sc
        self.bus.put(self.keys.status, encode(Status(
            t=self.t, tick=self.tick, clock=self.cfg.clock, paused=self.paused,
            scenario=sc.name, model=self.model.name, formation=self.formation,
            tables=self.tables, context={
                "dynamics": dict(sc["dynamics"]), "actuator": dict(sc["actuator"]),
                "safety": dict(sc["safety"]), "period": self.period, "t_end": sc.t_end,
                "delay": self._loop_delay(), "heartbeat": self.rt["heartbeat"],
                **({"starting": True} if starting else {})},
            fleet={"agents": fleet})))

    def _loop_delay(self) -> float:
        """[s sim] the control loop's measured delay (sense out, command back: the median
        of the last 200), for a ground station's prediction; 0 in lockstep, which holds
        the tick for every command."""
        loop = self.stats.loop
        if self.cfg.clock != "realtime" or not loop:
            return 0.0
        return float(np.median(loop[-200:])) * self.cfg.speed

    def hold(self) -> None:
        """While paused: sim time stands; the command path and the consoles are served."""
        if not self.paused:
            return
        self.log(f"paused at t = {self.t:g} s")
        start = self.clock()
        while self.paused:
            if self.clock() >= self.next_status and self.last_telemetry is not None:
                self.bus.put(self.keys.telemetry, self.last_telemetry)
            self.publish_status()
            self._resend_paced()  # formations sent while paused still reach every agent
            self._pump_paced()
        if self.wall0 is not None and self.cfg.clock == "realtime":
            self.wall0 += self.clock() - start  # the wall clock paused with it
        self.log(f"resumed at t = {self.t:g} s")

    # ---------------------------------------------------------------- faults

    def _signal(self, how: str, ids: list[int], by: str, hang_for: float | None = None
                ) -> str:
        """SIGKILL (kill), SIGSTOP (hang; SIGCONT after ``hang_for`` [s sim]) or SIGCONT
        (cont) to agent processes, asked of the launcher that started them (it knows their
        PIDs; the world signals no PID an agent reported). An agent with no launcher of
        this world's (another host, or started by hand) is told to leave instead of killed.
        The world finds out as it would about a real failure."""
        sig = {"kill": signal.SIGKILL, "hang": signal.SIGSTOP, "cont": signal.SIGCONT}[how]
        owned = [i for i in ids if self._owned(i)]
        told = [i for i in ids if i not in owned]
        if owned:
            self._ask_signal("stop" if how == "hang" else how, owned)
            if how == "kill":  # a process still there then was not its asker's to kill
                self.kills.update({i: self.clock() + KILL_GRACE for i in owned})
        for i in told:  # removed at the next tick, and told to leave then (membership)
            self.failed[i] = f"killed by {by}: told to leave"
        text = f"{sig.name} to agents {owned}" if owned else ""
        if how == "hang" and hang_for is not None:
            self.cont_at.append((self.t + hang_for, owned))
            text += f", SIGCONT at t = {self.t + hang_for:g} s"
        if told:
            text += ("; " if text else "") + (f"agents {told}, whose processes no launcher "
                                              f"of this world's started, told to leave")
        self._event("fault", -1, f"{text} ({by})")
        return text

    def _owned(self, a: int) -> bool:
        """Whether agent ``a``'s process has a launcher to ask: this world's (an id it was
        started for or asked for) or a supervisor on the host the agent joined from (an
        agent started by hand is nobody's to signal)."""
        if self.cfg.launcher and a in self.launched:
            return True
        return a in self.supervised and a in self.agents and (
            self.agents[a].host == self.supervised[a])

    def _on_supervising(self, key: str, payload: bytes) -> None:
        try:
            msg = decode(payload, Supervising)
        except DecodeError as exc:
            self._bad(key, exc)
            return
        new = sorted(a for a in msg.ids.tolist() if self.supervised.get(a) != msg.host)
        if new:
            self.supervised.update({a: msg.host for a in new})
            self._event("supervisor", -1, f"the supervisor on {quote(msg.host)} (pid "
                        f"{msg.pid}) started agents {new}: their kills, hangs and continues "
                        "are asked of it")

    def _ask_signal(self, how: str, ids: list[int]) -> None:
        self.bus.put(self.keys.signal, encode(Signal(ids=np.array(ids, dtype=np.int64),
                                                     how=how, t=self.t)))

    def _conts_due(self, t: float) -> None:
        due = [ids for t_c, ids in self.cont_at if t_c <= t + 1e-9]
        if due:
            self.cont_at = [c for c in self.cont_at if c[0] > t + 1e-9]
            for ids in due:
                if ids:
                    self._ask_signal("cont", ids)
                    self._event("fault", -1, f"SIGCONT to agents {ids} (hang_for over)")

    def _restart_router(self, down: float) -> str:
        self.bus.put(self.keys.restart, encode(Restart(role="router", down=down, t=self.t)))
        text = f"the launcher asked to restart the router ({down:g} s down)"
        self._event("fault", -1, text)
        return text

    def crash(self) -> None:
        """A crash on purpose: the flight record is flushed (so it shows the run up to
        here), then SIGKILL to itself: no Done, no result, the liveliness token goes."""
        self._event("fault", -1, f"the world crashes at t = {self.t:g} s (SIGKILL)")
        if self.recorder is not None:
            self.recorder.flush()
        time.sleep(0.2)  # the order's answer and the event leave the session first
        os.kill(os.getpid(), signal.SIGKILL)

    def fault(self, t: float, event: dict, x: Array, ids: NDArray[np.int64]) -> None:
        self.t = t
        kind = event["event"]
        f = self.sc["faults"][event["fault"]]
        by = f"faults[{event['fault']}]"
        if kind == "remove":
            for a in event["ids"]:
                self._leave(a, "removed by the scenario's fault schedule")
            return
        if kind in ("kill", "hang"):
            live = [a for a in event["ids"] if a in self.agents and self.agents[a].live]
            self._signal(kind, live, by, f["hang_for"])
            return
        if kind == "crash":
            self.crash()
            return
        if kind == "router":
            self._restart_router(f["down"])
            return
        if kind == "net":
            changes = {k: f[k] for k in FAULT_NET if f[k] is not None}
            if f["agent"] is not None:
                changes["agent"] = f["agent"]
            text = self._set_net({"path": f["net"], **changes})
            self._event("fault", -1, f"{text} ({by})")
            return
        new = [int(a) for a in event["ids"]]
        self._ask_for(new, f"{by}.add")
        self._admit(new, self.rt["join_timeout"], f"faults at t = {t:g} s")
        for a in new:
            self._event("join", a, f"agent {a} joined (pid {self.agents[a].pid})")

    def _leave(self, a: int, reason: str, rejoin: bool = False) -> None:
        if a in self.agents:
            self.agents[a].live = False
        if self.autopilots is not None:
            self.autopilots.remove(a)
        nonce = self.agents[a].nonce if a in self.agents else ""
        payload = encode(Control(id=a, action="rejoin" if rejoin else "leave", reason=reason,
                                 nonce=nonce))
        self.told[a] = (payload, self.clock())
        self.bus.put(self.keys.ctl(a), payload)

    def _tell_again(self, a: int) -> None:
        """A removed agent still talks (its link was cut when it was told): once a second,
        tell it again."""
        told = self.told.get(a)
        if told is not None and self.clock() - told[1] >= 1.0:
            self.told[a] = (told[0], self.clock())
            self.bus.put(self.keys.ctl(a), told[0])

    def _welcome_joins(self, next_id: int) -> int:
        """Welcome the joins that came mid-run, without waiting for them: each joins the
        swarm at the first tick after it is ready (:meth:`membership`). A removed agent
        asking for its id back gets it; a new agent the id it asked for if no agent has had
        it (with access control its credentials are for that id only: the launcher's
        processes may join at different ticks, in any order); the others the lowest
        unused ids from ``next_id``. Returns the next unused id."""
        for j in self.joins:
            r = j.requested_id
            if self._flying(r) or r in self.pending:
                self._refuse(j)
                continue
            if r >= 0 and (r in self.departed or r not in self.agents):
                a = r
            else:
                a = next_id
                while a in self.agents or a in self.pending:
                    a += 1
            self._welcome(j, a)
            self.pending[a] = self.clock() + self.rt["join_timeout"]
            if a not in self.departed:
                next_id = max(next_id, a + 1)
        self.joins = []
        return next_id

    def _newcomers_due(self) -> bool:
        """A welcomed newcomer is ready to join the swarm, or is to be given up."""
        if not self.pending:
            return False
        now = self.clock()
        return any(self.agents[a].ready or now > due for a, due in self.pending.items())

    def _drop_newcomer(self, a: int) -> None:
        """A newcomer that never became ready: gone, and its id free again (a removed
        agent's id stays its own)."""
        self.by_nonce.pop(self.agents[a].nonce, None)
        if self.autopilots is not None:
            self.autopilots.remove(a)
        if a in self.departed:
            self.agents[a].live = False
        else:
            del self.agents[a]

    def membership(self, t, x, ids, u, next_id):
        events = []
        gone = sorted(a for a in self.failed if a in ids)
        if gone:
            keep = ~np.isin(ids, gone)
            for a in gone:
                self.departed[a] = x[ids == a][0].copy()
                self._event("fail", a, f"agent {a} removed: {self.failed[a]}")
                self._leave(a, self.failed[a], rejoin=a in self.hung)
            events.append({"t": t, "event": "fail", "ids": gone})
            x, ids, u = x[keep], ids[keep], u[keep]
        self.failed.clear()
        self.hung.clear()
        next_id = self._welcome_joins(next_id)
        now = self.clock()
        for a, due in sorted(self.pending.items()):
            if not self.agents[a].ready and now > due:  # it never came: it costs nothing
                del self.pending[a]
                self._event("join_failed", a, f"agent {a} (pid {self.agents[a].pid}) was not "
                            f"ready within runtime.join_timeout = "
                            f"{self.rt['join_timeout']:g} s: not admitted")
                self._drop_newcomer(a)
        ready = sorted(a for a in self.pending if self.agents[a].ready)
        if ready:
            for a in ready:
                del self.pending[a]
            # a removed agent that asks for its id back (it was hung, and runs again)
            # returns where it left the swarm, unless another has come that close since
            back = [a for a in ready if a in self.departed]
            fresh = [a for a in ready if a not in self.departed]
            rows = []
            pos = self.model.positions(x)
            spacing = max(self.sc["agents"]["min_spacing"],
                          2 * self.sc["safety"]["d_collision"])
            for a in back:
                row = self.departed.pop(a)
                p = self.model.positions(row[None])[0]
                if pos.shape[0] and np.sqrt(((pos - p) ** 2).sum(1)).min() < spacing:
                    row = initial_state(dict(self.sc["agents"]), self.model, 1,
                                        self.rng_join, self.mparams, avoid=pos)[0]
                rows.append(row)
            if fresh:
                rows.extend(initial_state(dict(self.sc["agents"]), self.model, len(fresh),
                                          self.rng_join, self.mparams, avoid=pos))
            new_ids = back + fresh
            self.watchdog.restart(new_ids)
            for a in new_ids:
                self.diverged.pop(a, None)
                self.cmd_at.pop(a, None)
                self.started[a] = t
                self._event("join", a, f"agent {a} {'rejoined' if a in back else 'joined'} "
                            f"mid-run (pid {self.agents[a].pid})")
            events.append({"t": t, "event": "join", "ids": new_ids})
            x = np.concatenate([x, np.array(rows)])
            ids = np.concatenate([ids, np.array(new_ids, dtype=np.int64)])
            u = np.concatenate([u, np.zeros((len(new_ids), u.shape[1]))])
            order = np.argsort(ids, kind="stable")  # rows by id (a rejoiner's is lower):
            x, ids, u = x[order], ids[order], u[order]  # neighbour ids go out ascending
        return x, ids, u, next_id, events

    # ---------------------------------------------------------------- ticks

    def observe(self, t: float, x: Array, u: Array, ids: NDArray[np.int64], min_sep: float,
                close: list[tuple[int, int]]) -> None:
        """A collision event for each pair the first time it comes too close; telemetry
        every runtime.telemetry_dt (the run's monitor measured both)."""
        if self.recorder is not None:
            self.recorder.append("tick", t=t, tick=self.tick, ids=ids, x=x,
                                 pos=self.model.positions(x), vel=self.model.velocity(x, u),
                                 u=u, formation=self.formation)
        if self.view is not None and t + 1e-9 >= self.next_telemetry:
            s = self.stats
            self.view.scalar(t, "link/loss", s.sense_lost / s.sense_sent if s.sense_sent
                             else 0.0)
            if s.loop:
                self.view.scalar(t, "link/loop_ms", 1e3 * float(np.median(s.loop[-200:])))
        self._watch(t, x, u, ids)
        for pair in close:
            if pair not in self.collided:
                self.collided.add(pair)
                self._event("collision", pair[0], f"agents {pair[0]} and {pair[1]} closer "
                            f"than {self.sc['safety']['d_collision']:g} m")
        if t + 1e-9 < self.next_telemetry:
            return
        self.next_telemetry = t + self.rt["telemetry_dt"]
        self.snapshot(t, x, u, ids, min_sep)

    def snapshot(self, t: float, x: Array, u: Array, ids: NDArray[np.int64],
                 min_sep: float | None = None) -> None:
        """The swarm's telemetry at t, published (kept, too: a paused world re-publishes
        it with its status, so a console that attaches then sees where the agents are)."""
        pos = self.model.positions(x)
        if min_sep is None:
            min_sep = closest_pair(pos)
        self.last_telemetry = encode(Telemetry(
            tick=self.tick, t=t, ids=ids, pos=pos, vel=self.model.velocity(x, u), u=u,
            min_separation=min_sep if math.isfinite(min_sep) else 0.0))
        self.bus.put(self.keys.telemetry, self.last_telemetry)

    def held_too_long(self, a: int, t: float) -> bool:
        """Whether agent a's command in force is older than command_timeout at t [s sim]:
        its vehicle then flies its failsafe (counted; an event when it starts)."""
        at = self.cmd_at.get(a, self.started.get(a, t))
        self.started.setdefault(a, t)
        if t - at <= self.command_timeout + 1e-9:
            self.stale.discard(a)
            return False
        self.stats.stale += 1
        if a not in self.stale:
            self.stale.add(a)
            self.stats.stale_episodes += 1
            self._event("command_timeout", a, f"agent {a}: no command for {t - at:.3g} s "
                        f"(runtime.command_timeout = {self.command_timeout:g} s): its vehicle "
                        f"flies its failsafe until one comes")
        return True

    def _watch(self, t: float, x: Array, u: Array, ids: NDArray[np.int64]) -> None:
        """The divergence watchdog on the true states: an agent whose oscillation grows
        flies its failsafe for the rest of the run (one event); one whose state is no
        longer finite is removed (it cannot be flown, nor sensed by its neighbours)."""
        finite = np.isfinite(x).all(axis=1)
        pos, vel = self.model.positions(x), self.model.velocity(x, u)
        if not finite.all():
            pos, vel = np.where(finite[:, None], pos, 0.0), np.where(finite[:, None], vel, 0.0)
        e = agent_energy(t, pos, vel, self.sc["dynamics"]["m"], self.law.steering,
                         self.watchdog.full)
        power = (self.law.sigma * np.einsum("ij,ij->i", vel, vel) if self.watchdog.full
                 else np.zeros(ids.size))
        flown = np.array([a in self.cmd_at and a not in self.stale and a not in self.failsafe
                          and a not in self.garbled for a in ids.tolist()], dtype=bool)
        u_max = self.sc["actuator"]["u_max"]
        if u.shape[1] == 3 and math.isfinite(u_max):
            flown &= np.einsum("ij,ij->i", u, u) < (u_max * (1 - 1e-9)) ** 2
        for a in self.watchdog.update(t, ids, e, power, finite, flown):
            i = int(np.flatnonzero(ids == a)[0])
            if not finite[i]:
                self.failed[a] = "its state is no longer finite (it diverged)"
                self.departed.pop(a, None)
                continue
            self.diverged[a] = t
            speed = float(np.sqrt(vel[i] @ vel[i]))
            self._event("diverged", a, f"agent {a}: its oscillation grows (speed "
                        f"{speed:.3g} m/s, energy {e[i]:.3g} J): its vehicle flies its "
                        f"failsafe for the rest of the run", speed=speed)

    def agent_states(self) -> dict[int, str]:
        """ok, failsafe, failed or joining (welcomed, not yet heard), per agent."""
        return {a: ("failed" if a in self.failed else "diverged" if a in self.diverged
                    else "failsafe" if a in self.failsafe or a in self.stale
                    else ag.state if ag.ready else "joining")
                for a, ag in self.agents.items() if ag.live}

    def source(self, cfg: SimConfig, live: dict) -> _Source:
        return _Source(self, cfg, live)

    def finish(self, t: float, reason: str) -> None:
        self.t = t
        self.wall_run = self.clock() - self.wall0 if self.wall0 is not None else 0.0
        self.pump(0.0)  # the last commands in
        for f in self.formations.values():  # the run ends: what has not applied, never did
            f.due_by = -math.inf
        self._check_applied()
        # unanswered: delivered before the last tick and never answered
        self.stats.unanswered += sum(1 for (_, k) in self.sent_at if k < self.tick)
        done = encode(Done(t=t, reason=reason))
        self.bus.put(self.keys.done, done)

    def stats_json(self) -> dict[str, Any]:
        s = self.stats
        return {"clock": self.cfg.clock, "rt_priority": self.cfg.rt_priority,
                "rt_threads": self.cfg.rt_threads,
                "bad_messages": sum(s.bad.values()),
                "bad_senders": len(s.bad), "late_commands": s.late,
                "sense_sent": s.sense_sent, "sense_lost": s.sense_lost,
                "commands_received": s.cmd_received, "commands_lost": s.cmd_lost,
                "commands_unanswered": s.unanswered,
                "failsafe_ticks": s.failsafe, "ticks": self.tick,
                "stale_ticks": s.stale, "command_timeouts": s.stale_episodes,
                "command_timeout_s": self.command_timeout,
                "diverged": sorted(self.diverged),
                "from_removed": s.from_removed, "outages": list(s.outages),
                "wall_s": getattr(self, "wall_run", 0.0),
                "loop_ms": _percentiles(s.loop), "delivery_error_ms":
                _percentiles(s.delivery_error),
                "formations": [{
                    "seq": f.seq, "apply_at": f.apply_at,
                    "order": f"{f.order[0]}:{f.order[1]}" if f.order else None,
                    "copies_sent": f.copies, "copies_lost": f.lost,
                    "acks_lost": f.acks_lost, "acked": len(f.acked),
                    "switched_at": sorted(set(f.switched.values())),
                    "agents_switched": len(f.switched)} for f in self.formations.values()],
                "orders": [{"origin": k[0], "seq": k[1], "action": r.msg.action,
                            "state": r.state, "text": r.text}
                           for k, r in self.orders.items()]}


def _percentiles(samples: list[float]) -> dict[str, float] | None:
    """p50, p99 and max of wall-time samples [s], in ms."""
    if not samples:
        return None
    a = 1e3 * np.asarray(samples)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "n": int(a.size)}


class _Source:
    """The CommandSource of one segment: the agents over the bus."""

    def __init__(self, world: World, cfg: SimConfig, live: dict):
        self.w, self.cfg, self.live = world, cfg, live
        self.pos: Array | None = None  # positions at the last control tick (N, 3) [m]

    def _wall(self, t: float) -> float:
        """realtime: the wall-clock time [s, of the world's clock] of sim time t."""
        return self.w.wall0 + t / self.w.cfg.speed

    def _pace(self, t: float) -> None:
        """realtime: wait until the wall clock reaches t, delivering packets as they fall
        due (so each arrives at its own time, not at the next tick)."""
        w = self.w
        target = self._wall(t)
        while True:
            now = w.clock()
            self._deliver(t_now=(now - w.wall0) * w.cfg.speed)
            if now >= target:
                return
            nxt = w.down.next_arrival()
            wake = target if nxt is None else min(target, self._wall(nxt))
            # sleep until SPIN before the due time, then poll: a timed wait here can wake a
            # millisecond late at an ordinary priority, the poll within microseconds
            spin = SPIN_RT if w.cfg.rt_priority else SPIN
            if wake - now > spin:
                w.pump(wake - now - spin)
            else:
                w.pump(0.0, limit=1)  # one message at a time: back to the clock soon

    def _deliver(self, t_now: float) -> dict[int, int]:
        """Put every packet due by t_now (only each agent's newest: an older one that
        arrives late is superseded); returns {agent: tick} of what went out."""
        w = self.w
        latest: dict[int, tuple] = {}
        for pkt in w.down.due(t_now + 1e-9):
            arrival, tick, a, payload = pkt
            if a in w.agents and w.agents[a].live:
                if a not in latest or tick > latest[a][1]:
                    latest[a] = pkt
        realtime = w.cfg.clock == "realtime"
        for a, (arrival, tick, _, payload) in latest.items():
            w.bus.put(w.keys.sense(a), payload)
            w.last_sense[a] = (tick, payload)
            now = w.clock()
            w.sent_at[(a, tick)] = now
            if realtime and len(w.stats.delivery_error) < _SAMPLES:
                w.stats.delivery_error.append(now - self._wall(arrival))
        return {a: p[1] for a, p in latest.items()}

    def _await(self, expected: dict[int, int]) -> None:
        """lockstep: until every agent delivered to has answered that tick, or deadline."""
        w = self.w
        deadline = w.clock() + w.rt["deadline"]
        while True:
            missing = [a for a, k in expected.items()
                       if (a, k) in w.sent_at and a not in w.failed]
            if not missing:
                return
            if w.resend_sense:  # a router outage may have lost them: again, same tick
                w.resend_sense = False
                for a in missing:
                    if a in w.last_sense and w.last_sense[a][0] == expected[a]:
                        w.bus.put(w.keys.sense(a), w.last_sense[a][1])
                deadline = w.clock() + w.rt["deadline"]
            left = deadline - w.clock()
            if left <= 0:
                w.stats.late += len(missing)
                return
            w.pump(min(left, 0.02 if w.token_lost else 0.05))
            w._confirm_tokens()  # a dead agent's command is not waited for

    def _apply(self, t: float, u: Array) -> Array:
        """Commands whose uplink delivered them by t, into the rows of u (a copy); then a
        UAV in GUIDED or HOLD flies the ground station's setpoint instead."""
        w = self.w
        due = w.up.due(t + 1e-9)
        if not due and w.autopilots is None:
            return u
        u = u.copy()
        row = {int(a): i for i, a in enumerate(self.live["ids"])}
        for cmd in due:
            i = row.get(cmd.id)
            if i is None:
                continue
            w.cmd_at[cmd.id] = t
            if cmd.mode == "failsafe":
                w.failsafe.add(cmd.id)
            else:
                w.failsafe.discard(cmd.id)
                u[i] = cmd.u
        if w.autopilots is not None and self.pos is not None:  # the ground station's
            u = w.autopilots.inputs(self.live["ids"], self.pos, u)  # setpoints win
        return actuator_limit(u, self.cfg.u_max)

    def command(self, t: float, x: Array, u: Array) -> Array:
        w = self.w
        w.t, w.tick = t, round(t / w.period)
        w.pump(0.0)
        if w.paused and w.last_telemetry is None:  # where the agents wait (the first tick)
            w.snapshot(t, x, u, self.live["ids"])
        w.hold()
        w._conts_due(t)
        if w.cfg.clock == "realtime":
            self._pace(t)
        w.pump(0.0)
        w._resend(t)
        w.publish_status()
        expected = self._deliver(t)  # what fell due by now goes first
        if t + 1e-9 >= w.next_clock:  # the agents' clock (for their watchdog): <= 10 Hz;
            w.bus.put(w.keys.tick, encode(Tick(tick=w.tick, t=t)))  # realtime: once, ahead
            w.next_clock = t + CLOCK_DT if w.cfg.clock == "lockstep" else math.inf  # of
            # the start (World._announce_start), or here after a paused start
        ids = self.live["ids"]
        pos, vel, nb = w.sensed(x, u)
        sense = w.sense_tick(w.tick, t, ids, pos, vel, nb)
        for i, a in enumerate(ids.tolist()):
            w.stats.sense_sent += 1
            arrival = w.net.link(DOWN, a).send(t)
            if arrival is None:
                w.stats.sense_lost += 1
                continue
            # encoded now, so that delivery is one put at the arrival time; t_now is when
            # it will be delivered: its arrival (realtime) or the first tick after (lockstep)
            t_now = (arrival if w.cfg.clock == "realtime"
                     else w.period * math.ceil(arrival / w.period - 1e-9))
            w.down.push(arrival, (arrival, w.tick, a, sense.encode(i, max(t_now, t))))
        expected.update(self._deliver(t))
        if len(w.sent_at) > 4 * len(ids) + 1000:  # commands that never came (lost, failed)
            keep = {k: v for k, v in w.sent_at.items() if k[1] >= w.tick - 50}
            w.stats.unanswered += len(w.sent_at) - len(keep)
            w.sent_at = keep
        if w.cfg.clock == "lockstep":
            self._await(expected)
        else:
            w.pump(0.0)
        self.pos = pos
        if w.autopilots is not None:  # the frames due now may change a UAV's mode
            w._mavlink(t, x, ids, pos, vel)
        u = self._apply(t, u)
        w._check_applied()
        fs = [i for i, a in enumerate(ids.tolist()) if (
            a in w.failsafe or a in w.diverged or a in w.garbled or w.held_too_long(a, t))
            and (w.autopilots is None or w.autopilots.mode(a, True) == "failsafe")]
        w.garbled.clear()
        if fs:
            w.stats.failsafe += len(fs)
            u = u.copy()
            u[fs] = failsafe_input(w.model, x[fs], w.mparams)
            u = actuator_limit(u, self.cfg.u_max)
        return u

    def next_change(self, t: float, t_next: float) -> float | None:
        a = self.w.up.next_arrival()
        return a if a is not None and t < a < t_next else None

    def changed(self, t: float, u: Array) -> Array:
        self.w.t = t
        return self._apply(t, u)

    def interrupted(self, t: float) -> bool:
        w = self.w
        w.t = t
        w.pump(0.0)
        w._check_heartbeats()
        return bool(w.failed or w.joins or w._order_due(t) or w._newcomers_due())

    def end(self, t: float) -> None:
        """realtime: the segment ends at its wall time, the last tick's commands taken as
        they come (not after the stage's metrics or the run's end, which would count
        that work into their loop latency)."""
        w = self.w
        if w.cfg.clock != "realtime" or w.wall0 is None:
            return
        target = self._wall(t)
        while (left := target - w.clock()) > 0:
            w.pump(left)
        w.pump(0.0)


def run(cfg: WorldConfig, bus: Bus, clock: Callable[[], float] = time.monotonic,
        view: Any = None) -> tuple[RunResult, World]:
    """Run the scenario as the world of a distributed swarm (``view``: a telemetry sink,
    swarm.viewer.SwarmView's interface, or None). A realtime run flies a finite actuator
    limit (:func:`realtime_limit`). A run that fails (a RunFailure) still leaves its
    result, what is known of it, in the flight record: ``exc.result``."""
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


def realtime_limit(sc: Scenario, clock: str) -> tuple[Scenario, str | None]:
    """The scenario a run flies, and a line saying what changed: realtime, a scenario
    without an actuator limit (actuator.u_max = inf) flies runtime.u_max. Its commands are
    applied when they arrive, a control period or more after the state they were
    computed from, and where an unbounded field is stiff that delayed loop is unstable;
    saturated, it cannot diverge (the chapter 4 potentials are unbounded, a vehicle is
    not)."""
    if clock != "realtime" or math.isfinite(sc["actuator"]["u_max"]):
        return sc, None
    u_max = sc["runtime"]["u_max"]
    data = {**sc.data, "actuator": {**sc["actuator"], "u_max": u_max}}
    return dataclasses.replace(sc, data=data), (
        f"realtime: the actuator limit is runtime.u_max = {u_max:g} (the scenario sets no "
        "actuator.u_max)")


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


def realtime_priority(priority: int) -> tuple[int, str]:
    """Ask for SCHED_FIFO at ``priority`` (1-99; 0: do not) for the calling thread and the
    threads it starts from now on (zenoh's, when it opens the session next); returns the
    priority in effect (0: none) and one line for the log. A realtime world's packets leave
    when they fall due only if the threads each packet wakes (the router's, the agents')
    do not take its core between the puts of a tick's burst; at an ordinary priority they
    do, and the last packets of a burst leave milliseconds late (``swarm bench runtime``
    measures both: ``latency_error_p99_ms`` and ``latency_error_p99_ms_ordinary``). It
    needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of ``priority``; without
    it the world runs on at its ordinary priority and says so."""
    if priority == 0:
        return 0, "ordinary priority (--rt-priority 0)"
    what = f"SCHED_FIFO priority {priority}"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except AttributeError:
        return 0, f"ordinary priority: no {what} on this system"
    except PermissionError:
        return 0, (f"ordinary priority: {what} not permitted (it needs root, CAP_SYS_NICE "
                   f"or an RLIMIT_RTPRIO of {priority}); on a loaded machine packets may "
                   "leave milliseconds late")
    return priority, f"the clock and zenoh's threads at {what} (--rt-priority 0: not)"


def _later_threads_ordinary(priority: int) -> int:
    """Threads the calling thread starts from now on (telemetry's, the recorder's) run at
    an ordinary priority (SCHED_RESET_ON_FORK), its own stays at ``priority``; returns how
    many of the process's threads run at SCHED_FIFO (the caller and zenoh's)."""
    if not priority:
        return 0
    os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                          os.sched_param(priority))
    n = 0
    for tid in os.listdir("/proc/self/task"):
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            n += (os.sched_getscheduler(int(tid)) & ~os.SCHED_RESET_ON_FORK) == os.SCHED_FIFO
    return n


def main(args: argparse.Namespace, scenario: Scenario, view: Any = None) -> int:
    """`swarm world` (the CLI has parsed and loaded the scenario, and made the telemetry
    sink ``view`` its flags ask for)."""
    from swarm_protocol.access import agents_in
    from swarm_protocol.zenoh_bus import ZenohBus, auth_from_args

    clock = args.clock or scenario["runtime"]["clock"]
    speed = args.speed if args.speed is not None else scenario["runtime"]["speed"]
    if not speed > 0:
        raise ScenarioError("--speed", "speed", f"must be > 0, got {speed}")
    id_limit = getattr(args, "id_limit", None) or agents_in(getattr(args, "credentials", None))
    auth = auth_from_args(args)
    rt_priority = 0
    if clock == "realtime":
        # the pacing loop competes for the GIL with the callbacks on zenoh's receive thread:
        # hand it over within 0.5 ms instead of 5 ms, so a packet leaves when it falls due
        sys.setswitchinterval(5e-4)
        rt_priority, note = realtime_priority(args.rt_priority)
        print(f"world: {note}", file=sys.stderr)
    cfg = WorldConfig(scenario, args.connect, args.swarm, clock, speed,
                      getattr(args, "json_out", None), paused=getattr(args, "paused", False),
                      mavlink_key=key_file(getattr(args, "mavlink_key", None)),
                      record=getattr(args, "record", None),
                      expected_only=auth is not None and auth.credential is not None,
                      id_limit=id_limit,
                      launcher=getattr(args, "launched", False), freeze_gc=True,
                      rt_priority=rt_priority)
    with ZenohBus(cfg.connect, auth=auth, direct=True) as bus:  # four subscriptions an agent
        cfg = dataclasses.replace(cfg, rt_threads=_later_threads_ordinary(rt_priority))
        try:
            result, world = run(cfg, bus, view=view)
        except RunFailure as exc:  # what is known of the run is written, then the line
            if cfg.json_out and getattr(exc, "result", None) is not None:
                with open(cfg.json_out, "w", encoding="utf-8") as f:
                    json.dump(exc.result, f)
            raise
        out = result_json(result, world)
    if world.recorder is not None:
        world.recorder.append("result", json=out)
        world.recorder.close()
    if cfg.json_out:
        with open(cfg.json_out, "w", encoding="utf-8") as f:
            json.dump(out, f)
    else:
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
    return 0
