"""``swarm agent [--id N]``: one agent, one OS process (DESIGN.md sections 1, 4).

The agent knows only what it senses. It joins (a join request, answered with its id, the
law's tables and the clock mode), declares its liveliness token, and then, for every
``sense`` message, computes its command with the pure law
(:func:`agent.core.control.agent_command_flat`, bit for bit the batch simulator's row) and
publishes it (a UAV's as the MAVLink 2 SET_POSITION_TARGET_LOCAL_NED its autopilot takes,
velocity and yaw, :mod:`swarm_protocol.mavlink`). Formation changes come over the agent's
command path (relayed by the world, which re-sends each until it is acknowledged); every
copy is acknowledged, each applies once, at its sim time (the swarm bifurcates at once), in
the order of those times. A stale-data
watchdog: when no sense message has come for ``watchdog`` seconds of sim time (lockstep: by
the world's clock messages; realtime: by the agent's own wall clock at the run's speed),
the agent asks its vehicle for failsafe
(brake, or slow down and hold heading) until data comes back. An application
heartbeat goes out when ``heartbeat`` wall seconds (at most 1.5 of them) pass without a
command (a command says as much), so a hung process is seen even though its liveliness
token lives on.

Faults: an agent removed for a silent heartbeat (it was hung: SIGSTOP) is told to
``rejoin`` and, once it runs again, joins again asking for its id. When the world's
liveliness token goes (the world crashed) the agent asks for failsafe at once and then,
as the run's ``runtime.world_lost`` says, exits (code 3) after ``world_timeout`` wall
seconds without a world, or waits in failsafe and joins the next world that appears.
A router that restarts is reconnected to by the session itself.

Each sense message takes the compiled path where it can (:mod:`agent.native`: its decode and
the pair force in C, the steering and the law in Python, the same bits; a message it
declines, and every message while a formation is pending, the Python path).

The loop: sense messages come on a channel the main thread reads itself (one thread
wake-up per message, :class:`swarm_protocol.bus.Channel`); everything else (the world's
clock and end, formations, control, the world's liveliness) into the inbox, and a
:class:`~swarm_protocol.bus.Waker` wakes the main thread for those and at the next
deadline (the next heartbeat, or the realtime watchdog's expiry if that is sooner).
"""

from __future__ import annotations

import argparse
import math
import os
import secrets
import signal
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from agent import native
from agent.core.build import build_law
from agent.core.control import Law, agent_command_flat
from swarm_protocol.bus import Bus, Channel, Inbox, Waker
from swarm_protocol.keys import DEFAULT_ENDPOINT, Keys
from swarm_protocol.mavlink import COMPANION, Endpoint, sysid
from swarm_protocol.messages import (
    Ack,
    Command,
    Control,
    DecodeError,
    Done,
    Formation,
    Heartbeat,
    Join,
    Refusal,
    Sense,
    Tick,
    Welcome,
    decode,
    encode,
)
from swarm_protocol.setpoint import to_setpoint
from swarm_protocol.validate import RunFailure

__all__ = ["Agent", "AgentConfig", "AgentError", "main", "run"]


_NO_U = ()  # a UAV's command carries its guidance as a MAVLink frame instead


class AgentError(RunFailure):
    """The agent cannot run (no world answered); one line for the user."""


class WorldLost(RunFailure):
    """The world went away and did not come back (runtime.world_lost = "exit")."""

    exit_code = 3


_REJOIN = "rejoin"  # _dispatch: the world took this agent for hung; join again
#: [s wall] the world's token gone this long with the same router there all along (a
#: restarted router has a new id: Bus.routers): the world is lost. 0.5: on a loaded machine
#: a session can count a SIGKILLed router as there for a moment after the world's token
#: (which the router took with it) has gone. The watchdog's failsafe comes meanwhile anyway.
TOKEN_CONFIRM = 0.5
#: [s wall] the router came back (a new id) while the world's token was gone: the world's
#: session reconnects on its own, retrying every 0.1-1 s (zenoh_bus: connect/retry), and
#: its token is waited for this long after. Without it, an agent whose session finds the
#: restarted router before the world's does would take the restart for its world's loss
RECONNECT_WAIT = 2.0


@dataclass(frozen=True)
class AgentConfig:
    """``requested_id`` -1: the world chooses. ``join_timeout`` [s wall]."""

    connect: str = DEFAULT_ENDPOINT
    swarm: str = "default"
    requested_id: int = -1
    join_timeout: float = 60.0
    quiet: bool = False

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> AgentConfig:
        """``swarm agent``'s flags."""
        return cls(args.connect, args.swarm, args.id, args.join_timeout, args.quiet)


class Agent:
    """One agent's loop (see the module docstring); ``run()`` returns the exit code."""

    def __init__(self, cfg: AgentConfig, bus: Bus, clock: Callable[[], float] = time.monotonic):
        self.cfg, self.bus, self.clock = cfg, bus, clock
        self.keys = Keys(cfg.swarm)
        self.nonce = secrets.token_hex(8)
        self.inbox = Inbox()
        self.id = -1
        self.state = "ok"
        self.t_seen = 0.0  # the latest sim time the world's clock said
        self.t_sensed = 0.0  # sim time of the latest sense message
        self.pending: dict[int, Formation] = {}
        self.formation = 0
        self.applied_at = -math.inf  # [s sim] apply time of the formation in force
        self.applications: dict[int, int] = {}  # formation -> times applied (once each)
        self.bad = 0
        self.hb_seq = 0
        self.next_hb = 0.0
        self.commands = 0
        self.last_tick = 0
        self.mav: Endpoint | None = None
        self.world_gone: float | None = None  # [s wall] when the world was found lost
        #: [s wall] the world's token gone: when its absence is looked at (_check_world)
        self.check_world_at: float | None = None
        self.routers_then: frozenset[str] = frozenset()  # the router's id since then
        self.rejoin_due = False  # a new world is there (after the old one was lost)
        self.channels: dict[int, Channel] = {}  # id -> its sense channel (keys declared)

    def _log(self, text: str) -> None:
        if not self.cfg.quiet:
            print(f"agent {self.id}: {text}", file=sys.stderr)

    def join(self, requested_id: int) -> Welcome:
        self.nonce = secrets.token_hex(8)  # a new request each time: a rejoin is no resend
        self.bus.subscribe(self.keys.welcome(self.nonce), self.inbox)
        deadline = self.clock() + self.cfg.join_timeout
        request = encode(Join(nonce=self.nonce, requested_id=requested_id,
                              pid=os.getpid(), host=socket.gethostname()))
        # under its own id when it has one (with access control, only it may put there)
        key = self.keys.join_as(requested_id) if requested_id >= 0 else self.keys.join
        while True:
            self.bus.put(key, request)
            resend = self.clock() + 1.0  # the world may not be up yet
            while self.clock() < resend:
                item = self.inbox.get(0.05)
                if item is None or item[0] != self.keys.welcome(self.nonce):
                    continue  # the old session's backlog is over
                try:
                    answer = decode(item[1], (Welcome, Refusal))
                except DecodeError as exc:
                    self._bad(exc)
                    continue
                if isinstance(answer, Refusal):  # its id flies in another process
                    raise AgentError(f"the world refused the join: {answer.reason}")
                return answer
            if self.clock() > deadline:
                raise AgentError(f"no world answered on {self.cfg.connect} (swarm "
                                 f"{self.cfg.swarm!r}) within {self.cfg.join_timeout:g} s")

    def _bad(self, exc: Exception) -> None:
        self.bad += 1
        if self.bad == 1:  # logged once
            self._log(f"dropped a bad message: {exc}")

    def _on_formation(self, f: Formation) -> None:
        """Keep it for its time (a copy of one already held or applied, or one older than
        the formation in force, changes nothing); acknowledge every copy."""
        if (f.seq not in self.pending and f.seq not in self.applications
                and f.apply_at > self.applied_at + 1e-9):
            self.pending[f.seq] = f
        self.bus.put(self.keys.ack(self.id), encode(Ack(
            id=self.id, seq=f.seq, state="received", t=f.apply_at)))

    def _apply_formations(self, t: float) -> None:
        for f in sorted(self.pending.values(), key=lambda f: f.apply_at):
            if f.apply_at <= t + 1e-9:
                self._set_law(build_law(self.model, f.tables))
                self.formation, self.applied_at = f.seq, f.apply_at
                self.applications[f.seq] = self.applications.get(f.seq, 0) + 1
                del self.pending[f.seq]
                self._log(f"formation {f.seq} applied at t = {t:g} s")
                self.bus.put(self.keys.ack(self.id), encode(Ack(
                    id=self.id, seq=f.seq, state="applied", t=t)))

    def _on_sense(self, s: Sense) -> None:
        if s.id != self.id:
            raise DecodeError(f"sense: id: {s.id} on agent {self.id}'s key")
        if self.pending:
            self._apply_formations(s.t_now)
        self.bus.put(self.cmd_key, self._command(s))
        self._sensed(s.tick, s.t_now)

    def _on_sense_native(self, payload: bytes) -> bool:
        """:meth:`_on_sense` through :mod:`agent.native` (the codec and the pair force
        compiled, the steering and the law the Python ones); False when ``_native`` declines
        the message (not plainly well-formed: the decoder then says what it is)."""
        got = native.sense(payload, self.id, self.native)
        if got is None:
            return False
        tick, t, t_now, _, pos, vel, f = got
        u = self.law.command_at(t, pos, vel, f)
        self.bus.put(self.cmd_key, native.command(tick, self.id, u, self.formation))
        self._sensed(tick, t_now)
        return True

    def _sensed(self, tick: int, t_now: float) -> None:
        """What a sense message answered says: alive, the data's time, failsafe off."""
        self._answered(tick)
        if t_now > self.t_sensed:
            self.t_sensed = t_now
        if self.state != "ok":
            self.state = "ok"
            self._log(f"data again at t = {t_now:g} s: failsafe off")
            self._heartbeat(force=True)

    def _answered(self, tick: int) -> None:
        self.commands += 1
        now = self.clock()
        self.next_hb = now + self.heartbeat  # a command says "alive" as well
        self.sensed_wall, self.last_tick = now, tick

    def _take_sense(self, payload: bytes) -> None:
        """A sense message: the compiled path where it can, else decoded and checked."""
        if self.native is None or self.pending or not self._on_sense_native(payload):
            try:
                self._on_sense(decode(payload, Sense, flat=True))
            except DecodeError as exc:
                self._bad(exc)

    def _on_tick(self, tick: Tick) -> None:
        if self.realtime:  # the start: the wall-clock watchdog runs from when it falls due
            # (the world sends it ahead, its time before the data's; also after the
            # world's rehearsal message, whose time is the data's)
            lead = max(0.0, self.t_sensed - tick.t) / self.speed
            self.sensed_wall = self.clock() + lead
            return
        self.t_seen = max(self.t_seen, tick.t)
        if self.t_seen - self.t_sensed > self.watchdog + 1e-9:
            self._failsafe(tick.tick)

    def _failsafe(self, tick: int) -> None:
        if self.state != "failsafe":
            self.state = "failsafe"
            self._log(f"no data for {self.t_seen - self.t_sensed:g} s at t = "
                      f"{self.t_seen:g} s: failsafe")
            self._heartbeat(force=True)
        self.bus.put(self.cmd_key, encode(Command(
            tick=tick, id=self.id, u=self.zero_u, mode="failsafe",
            formation=self.formation)))
        self.next_hb = self.clock() + self.heartbeat

    def _heartbeat(self, force: bool = False) -> None:
        now = self.clock()
        if force or now >= self.next_hb:
            self.hb_seq += 1
            self.bus.put(self.keys.heartbeat(self.id), encode(Heartbeat(
                id=self.id, seq=self.hb_seq, state=self.state, t=self.t_seen)))
            self.next_hb = now + self.heartbeat

    def run(self) -> int:
        requested = self.cfg.requested_id
        while True:
            code = self._session(self.join(requested))
            if code != _REJOIN:
                return code
            requested = self.id

    def _session(self, w: Welcome) -> int | str:
        """One membership, from a welcome to the end of the run, a leave or a rejoin."""
        self.id, self.model, self.n_input = w.id, w.model, w.n_input
        self.zero_u = np.zeros(self.n_input)
        self.zero_t = (0.0,) * self.n_input
        # a UAV's companion computer talks MAVLink 2 to its autopilot (DESIGN.md section 7)
        self.mav = Endpoint(sysid(self.id), COMPANION) if self.model == "uav" else None
        self.cmd_key = self.keys.cmd(self.id)
        self._set_law(build_law(self.model, w.tables))
        self.formation, self.applied_at = w.formation, w.t
        self.pending.clear()
        self.state = "ok"
        self.watchdog, self.heartbeat = w.watchdog, w.heartbeat
        self.world_lost, self.world_timeout = w.world_lost, w.world_timeout
        self.router_timeout = w.router_timeout
        self.router_gone: float | None = None  # [s wall] since when the router is away
        self.world_gone = self.check_world_at = None
        self.t_seen = self.t_sensed = w.t
        self.realtime, self.speed = w.clock == "realtime", w.speed
        self.sensed_wall: float | None = None  # realtime: armed by the world's start
        k = self.keys
        # lockstep: the watchdog counts sim time by the world's clock messages; realtime:
        # by the agent's own wall clock (sim time runs at `speed`) from the world's start
        if not self.channels:
            for expr in (k.tick, k.done):
                self.bus.subscribe(expr, self.inbox)
            self.bus.watch(k.alive("world", "*"), self.inbox)
        if self.id not in self.channels:  # a rejoin under the same id keeps its keys
            # its sense messages come on a channel its main thread reads (the hot path:
            # one thread wake-up per message); the rest into the inbox (swarm_protocol.bus)
            self.channels[self.id] = self.bus.channel(k.sense(self.id))
            for expr in (k.ctl(self.id), k.formation(self.id)):
                self.bus.subscribe(expr, self.inbox)
            for key in (k.cmd(self.id), k.ack(self.id), k.heartbeat(self.id)):
                self.bus.declare(key)  # ahead of the first put (zenoh: routes settle first)
            self.bus.token(k.alive("agent", self.id))
        # the hot path once now, not on the first tick (a fresh process takes about a
        # second to load the law's kernels, and its first pass through the codec and the
        # law pages their code in: a swarm doing that at once would hold up the first
        # ticks): the first heartbeat says "ready"
        self._warm_up(w)
        if self.native is None and self.mav is None:  # said once: this agent runs slower
            self._log(f"the Python path for every message: {native.why_not()}")
        self._log(f"joined (pid {os.getpid()}, {w.clock})")
        self._heartbeat(force=True)
        channel = self.channels[self.id]
        # heartbeat / 2: a heartbeat goes out within 1.5 heartbeat periods of the last
        # command (the scenario keeps heartbeat_timeout >= 2 of them), and the waker's
        # thread wakes twice per period, not on every command
        waker = Waker(channel, self.inbox, self.clock, slack=self.heartbeat / 2)
        try:
            return self._loop(channel, waker)
        finally:
            waker.stop()

    def _set_law(self, law: Law) -> None:
        """The law in force, and the compiled path's constants for it (None: the Python
        path; a UAV's command is a MAVLink frame, which only the Python path makes)."""
        self.law = law
        self.native = (native.pair_constants(law.pair) if self.mav is None and native.enabled()
                    else None)

    def _command(self, s: Sense, frame: bool = True) -> bytes:
        """The encoded command for sense message ``s`` (decoded flat: floats in, floats
        out); a UAV's as the setpoint its autopilot takes (MAVLink 2), packed if
        ``frame`` (each frame uses up a sequence number of the link to its autopilot)."""
        u = agent_command_flat(self.law, s.t, self.id, s.pos, s.vel, s.nbr_ids, s.nbr_pos,
                               s.nbr_vel)
        mavlink = b""
        if self.mav is not None:
            sp = to_setpoint(u)[0]
            mavlink = self.mav.setpoint(s.t, self.mav.system, sp) if frame else b""
            u = _NO_U
        return encode(Command(tick=s.tick, id=self.id, u=u, mode="law",
                              formation=self.formation, mavlink=mavlink))

    def _warm_up(self, w: Welcome) -> None:
        """Decode a sense message as one comes and encode its command (no frame, no put),
        on both paths."""
        payload = encode(Sense(
            tick=0, t=w.t, t_now=w.t, id=self.id, pos=np.zeros(3), vel=np.zeros(3),
            nbr_ids=np.array([self.id + 1]), nbr_pos=np.ones((1, 3)), nbr_vel=np.zeros((1, 3)),
            formation=w.formation))
        self._command(decode(payload, Sense, flat=True), frame=False)
        if self.native is not None:
            tick, t, _, _, pos, vel, f = native.sense(payload, self.id, self.native)
            native.command(tick, self.id, self.law.command_at(t, pos, vel, f), self.formation)

    def _loop(self, channel: Channel, waker: Waker) -> int | str:
        while True:
            # the next heartbeat: the realtime watchdog, a vanished world token (confirmed
            # gone after TOKEN_CONFIRM) and a lost world's exit are looked at then too
            waker.set_deadline(self._deadline())
            waker.rearm()
            payload = channel.recv()  # a sense message, or the waker's empty one
            if len(self.inbox):  # first what came before it on the other keys, in order
                for item in self.inbox.drain():
                    code = self._dispatch(item)
                    if code is not None:
                        return code
            if payload:
                self._take_sense(payload)
            if self.check_world_at is not None:
                self._check_world()
            if self.realtime or self.world_gone is not None:
                self._watch_wall_clock()
            self._heartbeat()

    def _deadline(self) -> float:
        """When the main thread looks even if no message comes [s, of ``clock``]: the next
        heartbeat, and in realtime, while the data is fresh, the watchdog's expiry (so the
        failsafe starts then, not at a heartbeat after; while sense messages flow the
        heartbeat comes first, and the waker wakes no more often)."""
        if self.realtime and self.state == "ok" and self.sensed_wall is not None:
            return min(self.next_hb, self.sensed_wall + self.watchdog / self.speed + 1e-3)
        return self.next_hb

    def _watch_wall_clock(self) -> None:
        """realtime: no sense message for ``watchdog`` sim seconds of wall time -> failsafe,
        asked for again every heartbeat period while it lasts. Without a world: failsafe
        all along, and an exit once ``world_timeout`` has passed (world_lost = exit)."""
        now = self.clock()
        if self.world_gone is not None:
            if now >= self.next_hb:
                self._failsafe(self.last_tick)
            if self.world_lost == "exit" and now - self.world_gone > self.world_timeout:
                raise WorldLost(f"agent {self.id}: no world for {self.world_timeout:g} s "
                                f"(runtime.world_timeout): exiting")
            return
        if self.sensed_wall is None:
            return
        stale = (now - self.sensed_wall) * self.speed
        if stale > self.watchdog and (self.state == "ok" or now >= self.next_hb):
            self.t_seen = self.t_sensed + stale  # at once, then every heartbeat period
            self._failsafe(self.last_tick)

    def _on_world(self, present: bool) -> None:
        if not present:
            if self.check_world_at is None:
                self.check_world_at = self.clock() + TOKEN_CONFIRM
                self.routers_then = self.bus.routers()
            return
        self.check_world_at = self.router_gone = None
        if self.world_gone is not None:
            self._log("a world is there again: joining it")
            self.world_gone = None
            self.rejoin_due = True

    def _check_world(self) -> None:
        """The world's token gone for TOKEN_CONFIRM with the same router there all along:
        the world is lost. A router that went away takes every token with it; that is no
        world's loss, and sim time holds until the router is back; a router back as a
        new process (another id) gives the world's session RECONNECT_WAIT to find it."""
        now = self.clock()
        if now < self.check_world_at or self.world_gone is not None:
            return
        routers = self.bus.routers()
        if not routers:
            self.router_gone = self.router_gone or now
            if now - self.router_gone <= self.router_timeout:
                self.routers_then = routers
                self.check_world_at = now + TOKEN_CONFIRM  # the router is away: ask again later
                return
            self._log(f"the router has been gone for {self.router_timeout:g} s "
                      "(runtime.router_timeout): the world is lost")
        elif routers != self.routers_then:
            self.router_gone = None
            self.routers_then = routers
            self.check_world_at = now + RECONNECT_WAIT
            return
        self.router_gone = None
        self.world_gone = now
        self.t_seen = self.t_sensed + self.watchdog  # stale now, not in a while
        self._log(f"the world's liveliness token went at t = {self.t_sensed:g} s: "
                  f"failsafe; then {self.world_lost} "
                  f"(runtime.world_timeout = {self.world_timeout:g} s)")
        self._failsafe(self.last_tick)

    def _dispatch(self, item: tuple[str, bytes | bool]) -> int | str | None:
        """Handle one message; an exit code (removed, or the run ended) or _REJOIN when
        this membership is over, else None."""
        key, payload = item
        k = self.keys
        if isinstance(payload, bool):  # the world's liveliness token came or went
            self._on_world(payload)
            if self.rejoin_due:
                self.rejoin_due = False
                return _REJOIN
            return None
        try:
            if key == k.tick:
                self._on_tick(decode(payload, Tick))
            elif key == k.formation(self.id):
                self._on_formation(decode(payload, Formation))
            elif key == k.ctl(self.id):
                c = decode(payload, Control)
                if c.id != self.id or c.nonce != self.nonce:  # an earlier membership's
                    return None
                if c.action == "leave":
                    self._log(f"leaving: {c.reason}")
                    return 0
                if c.action == "rejoin":
                    self._log(f"removed ({c.reason}): joining again as agent {self.id}")
                    return _REJOIN
            elif key == k.done:
                decode(payload, Done)
                return 0
        except DecodeError as exc:
            self._bad(exc)
        return None


def run(cfg: AgentConfig, bus: Bus, clock: Callable[[], float] = time.monotonic,
        kind: type[Agent] | None = None) -> int:
    """One agent's run to its exit code (``kind``: an Agent subclass, a benchmark's)."""
    return (kind or Agent)(cfg, bus, clock).run()


def main(args: argparse.Namespace, kind: type[Agent] | None = None) -> int:
    from swarm_protocol.zenoh_bus import ZenohBus, auth_from_args

    signal.signal(signal.SIGTERM, _exit)
    cfg = AgentConfig.from_args(args)
    say = (lambda line: None) if args.quiet else (
        lambda line: print(f"agent: {line}", file=sys.stderr, flush=True))
    with ZenohBus(cfg.connect, auth=auth_from_args(args, confine=say)) as bus:
        return run(cfg, bus, kind=kind)


def _exit(*_: Any) -> None:
    sys.exit(0)
