"""The command uplink (DESIGN.md section 5, steps 3-4): each agent's commands and
heartbeats are checked (its own key, a known member, a flyable input), delayed through its
uplink, applied at the first integration step at or after their arrival (saturated to the
actuator limit, then held), and, where no command can be flown, the vehicle flies its
failsafe: on request, with a garbled command, or with a command older than
runtime.command_timeout.

Given the context, the network, the membership, the formations (which one an agent's
command was computed under), the counters, the sense downlink (when each command's sense
message went), the UAVs' autopilots (None for other models) and the vehicle model (its
failsafe input)."""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from engine.sim import actuator_limit
from swarm_protocol.keys import id_from_key
from swarm_protocol.messages import Command, DecodeError, Heartbeat, decode
from swarm_protocol.validate import quote
from world.autopilot import Autopilots
from world.core.dynamics import failsafe_input
from world.core.impairment import UP, DelayLine, Network
from world.runtime.context import Context
from world.runtime.formations import Formations
from world.runtime.membership import Membership
from world.runtime.sense import SenseLink
from world.runtime.stats import Stats

__all__ = ["ABSURD_U", "REHEARSAL_TICK", "Commands"]

Array = NDArray[np.float64]
#: [N or m/s] a command component beyond this is no vehicle's: not flown (its failsafe)
ABSURD_U = 1e9
#: realtime: before its clock starts the world sends each agent one sense message of this
#: tick and waits for its command, which it drops (world.runtime.start.rehearse)
REHEARSAL_TICK = -1


class Commands:
    """The commands in flight and in force (see the module docstring)."""

    def __init__(self, ctx: Context, net: Network, members: Membership,
                 formations: Formations, stats: Stats, sense: SenseLink,
                 autopilots: Autopilots | None, *, vehicle, model_params, n_input: int,
                 period: float, command_timeout: float):
        self.ctx, self.net, self.members, self.formations = ctx, net, members, formations
        self.stats, self.sense, self.autopilots = stats, sense, autopilots
        self.vehicle, self.model_params = vehicle, model_params  # the model and its params
        self.n_input, self.period = n_input, period
        self.command_timeout = command_timeout  # [s sim]
        self.up = DelayLine()
        self.failsafe: set[int] = set()  # agents whose vehicle is in failsafe on request
        #: [s sim] the time each agent's command in force arrived (or it joined); older
        #: than command_timeout, its vehicle flies its failsafe (stale)
        self.cmd_at: dict[int, float] = {}
        self.started: dict[int, float] = {}  # [s sim] each agent's first tick in the swarm
        self.stale: set[int] = set()
        self.garbled: set[int] = set()  # sent what cannot be flown since the last tick
        self.rehearsed: set[int] = set()  # agents that answered the rehearsal (realtime)

    def joined(self, a: int, t: float) -> None:
        """Agent a joined the swarm mid-run at t [s sim]: its command time starts now."""
        self.cmd_at.pop(a, None)
        self.started[a] = t

    def on_message(self, key: str, payload: bytes) -> None:
        """A command or heartbeat from an agent."""
        agents = self.members.agents
        sender = id_from_key(key, "agent") or key
        try:
            msg = decode(payload, (Command, Heartbeat))
            if str(msg.id) != sender:
                raise DecodeError(f"{msg.TYPE}: id: {msg.id} on agent {sender}'s key")
            if msg.id in agents and not agents[msg.id].live:
                self.stats.from_removed += 1  # late, from an agent already removed:
                self.members.tell_again(msg.id)  # its leave or rejoin may have been lost
                return
            if msg.id not in agents:
                raise DecodeError(f"{msg.TYPE}: id: unknown agent id {msg.id}")
            if isinstance(msg, Command):
                msg = self._flyable(msg)
        except DecodeError as exc:
            self.ctx.bad(f"agent/{sender}", exc)
            if (exc.message == "command" and exc.field == "u" and sender.isdigit()
                    and int(sender) in agents and agents[int(sender)].live):
                self.garbled.add(int(sender))  # a command that cannot be flown (NaN, inf,
            return  # absurd): its vehicle's failsafe at the next tick
        agent = agents[msg.id]
        agent.last_seen = self.ctx.clock()
        agent.ready = True
        if isinstance(msg, Heartbeat):
            if msg.state != agent.state:
                agent.state = msg.state
                self.ctx.event("state", msg.id, f"agent {msg.id} is {msg.state}")
            return
        if msg.tick == REHEARSAL_TICK and msg.mode == "law":
            self.rehearsed.add(msg.id)
            return
        self.stats.cmd_received += 1
        if msg.mode == "law":
            agent.formation = msg.formation
            self.formations.switched(msg.formation, msg.id, msg.tick * self.period)
        sent = self.sense.answered(msg.id, msg.tick)
        if sent is not None:
            self.stats.sample(self.stats.loop, agent.last_seen - sent)
        arrival = self.net.link(UP, msg.id).send(self.ctx.t)
        if arrival is None:
            self.stats.cmd_lost += 1
            return
        self.up.push(max(arrival, self.ctx.t), msg)

    def _flyable(self, msg: Command) -> Command:
        """The command as the vehicle takes it (a UAV's guidance from its MAVLink frame);
        DecodeError for one no vehicle of this model can fly."""
        if msg.mavlink:
            if self.autopilots is None:
                raise DecodeError(f"command: mavlink: a {self.vehicle.name} vehicle takes u")
            msg = dataclasses.replace(msg, u=self.autopilots.guidance(msg.id, msg.mavlink),
                                      mavlink=b"")
        elif self.autopilots is not None and msg.mode == "law":
            raise DecodeError("command: u: a UAV's guidance comes as a MAVLink frame")
        if msg.u.shape[0] != self.n_input:
            raise DecodeError(f"command: u: {msg.u.shape[0]} components, the model takes "
                              f"{self.n_input}")
        if float(np.abs(msg.u).max(initial=0.0)) > ABSURD_U:
            raise DecodeError(f"command: u: {quote(msg.u.tolist())} is absurd (a component "
                              f"beyond {ABSURD_U:g})", "command", "u")
        return msg

    def next_arrival(self) -> float | None:
        return self.up.next_arrival()

    def apply(self, t: float, u: Array, ids: NDArray[np.int64], pos: Array | None,
              u_max: float) -> Array:
        """Commands whose uplink delivered them by t [s sim], into the rows of u (N, m) (a
        copy); then a UAV in GUIDED or CRUISE (hold) flies the ground station's setpoint instead
        (``pos``: positions (N, 3) [m] at the last control tick)."""
        due = self.up.due(t + 1e-9)
        if not due and self.autopilots is None:
            return u
        u = u.copy()
        row = {int(a): i for i, a in enumerate(ids)}
        for cmd in due:
            i = row.get(cmd.id)
            if i is None:
                continue
            self.cmd_at[cmd.id] = t
            if cmd.mode == "failsafe":
                self.failsafe.add(cmd.id)
            else:
                self.failsafe.discard(cmd.id)
                u[i] = cmd.u
        if self.autopilots is not None and pos is not None:  # the ground station's
            u = self.autopilots.inputs(ids, pos, u)  # setpoints win
        return actuator_limit(u, u_max)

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
            self.ctx.event("command_timeout", a, f"agent {a}: no command for {t - at:.3g} s "
                           f"(runtime.command_timeout = {self.command_timeout:g} s): its "
                           f"vehicle flies its failsafe until one comes")
        return True

    def fly_failsafe(self, t: float, x: Array, u: Array, ids: NDArray[np.int64],
                     diverged: dict, u_max: float) -> Array:
        """u (N, m) with the failsafe input (world.core.dynamics.failsafe_input, saturated
        to u_max) in the rows of :meth:`failsafe_rows`, counted; and, uncounted, in the rows
        of UAVs in AUTO that have had no command yet (a realtime start): the zero command
        is no speed at all for a fixed wing, so until its first it flies trim speed on its
        heading, as it does in failsafe."""
        fs = self.failsafe_rows(t, ids, diverged)
        self.stats.failsafe += len(fs)
        ap = self.autopilots
        if ap is not None:
            fs += [i for i, a in enumerate(ids.tolist()) if a not in self.cmd_at
                   and i not in fs and ap.mode(a, True) == "failsafe"]
        if not fs:
            return u
        u = u.copy()
        u[fs] = failsafe_input(self.vehicle, x[fs], self.model_params)
        return actuator_limit(u, u_max)

    def failsafe_rows(self, t: float, ids: NDArray[np.int64], diverged: dict) -> list[int]:
        """The rows whose vehicle flies its failsafe this tick: on request, diverged,
        garbled or stale (a UAV only when its autopilot's mode says so); the garbled are
        then forgiven (a next command may be good)."""
        ap = self.autopilots
        rows = [i for i, a in enumerate(ids.tolist()) if (
            a in self.failsafe or a in diverged or a in self.garbled
            or self.held_too_long(a, t))
            and (ap is None or ap.mode(a, True) == "failsafe")]
        self.garbled.clear()
        return rows

    def flown(self, ids: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Per row: whether its vehicle flies the law's command (for the watchdog)."""
        return np.array([a in self.cmd_at and a not in self.stale and a not in self.failsafe
                         and a not in self.garbled for a in ids.tolist()], dtype=bool)
