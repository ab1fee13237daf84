"""The bus source (DESIGN.md section 5): the :class:`~engine.sim.CommandSource` of one
segment of a distributed run. Each control tick it runs the world's parts in their order:
the console's pause, due SIGCONTs, realtime pacing, formation copies, the status, the sense
messages out (and, lockstep, the commands awaited), MAVLink, the commands in, the
formation reports, and the failsafe of every vehicle that has no command to fly.

Given the parts it runs and three steps of the world's own (:class:`TickParts`), never
the world."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from engine.sim import SimConfig
from swarm_protocol.messages import SenseTick
from world.runtime.commands import Commands
from world.runtime.context import Context
from world.runtime.faults import Faults
from world.runtime.formations import Formations
from world.runtime.membership import Membership
from world.runtime.router import RouterWatch
from world.runtime.sense import SenseLink
from world.runtime.telemetry import Publisher
from world.runtime.uav import MavlinkPath

__all__ = ["BusSource", "TickParts"]

Array = NDArray[np.float64]
Ids = NDArray[np.int64]


@dataclass(frozen=True)
class TickParts:
    """What a control tick runs: the world's parts, and three steps of its own.

    ``hold(t, x, u, ids)``: while a console has paused the world, wait (sim time stands);
    ``publish_status()``: the status, when due; ``sense_of(t, x, u, ids)``: what the
    agents sense of state x, (pos (N, 3) [m], vel (N, 3) [m/s], the tick's SenseTick)."""

    ctx: Context
    pump: Callable[..., None]
    members: Membership
    formations: Formations
    faults: Faults
    sense: SenseLink
    commands: Commands
    publisher: Publisher
    mavlink: MavlinkPath
    router: RouterWatch
    diverged: dict  # agent -> [s sim] when its oscillation was found growing
    hold: Callable[[float, Array, Array, Ids], None]
    publish_status: Callable[[], None]
    sense_of: Callable[[float, Array, Array, Ids], tuple[Array, Array, SenseTick]]


class BusSource:
    """The CommandSource of one segment: the agents over the bus, one control tick at a
    time (world.process's steps 1-5)."""

    def __init__(self, parts: TickParts, cfg: SimConfig, live: dict):
        self.p, self.cfg, self.live = parts, cfg, live
        self.pos: Array | None = None  # positions at the last control tick (N, 3) [m]

    def command(self, t: float, x: Array, u: Array) -> Array:
        p, sense, ctx = self.p, self.p.sense, self.p.ctx
        ids = self.live["ids"]
        ctx.t, ctx.tick = t, round(t / sense.period)
        p.pump(0.0)
        p.hold(t, x, u, ids)
        p.faults.conts_due(t)
        if sense.realtime:
            sense.pace(t)
        p.pump(0.0)
        p.formations.resend(t)
        p.publish_status()
        expected = sense.deliver(t)  # what fell due by now goes first
        sense.clock_message(t, ctx.tick)
        pos, vel, tick = p.sense_of(t, x, u, ids)
        sense.schedule(ctx.tick, t, ids, tick)
        expected.update(sense.deliver(t))
        sense.forget_unanswered(ctx.tick, len(ids))
        if not sense.realtime:
            sense.await_commands(expected, p.router.confirm_tokens)
        else:
            p.pump(0.0)
        self.pos = pos
        if p.mavlink.autopilots is not None:  # the frames due now may change a UAV's mode
            p.mavlink.tick(t, x, ids, pos, vel, p.commands.failsafe, sense.stats.drop_rate)
        u = p.commands.apply(t, u, ids, self.pos, self.cfg.u_max)
        p.formations.check_applied()
        return p.commands.fly_failsafe(t, x, u, ids, p.diverged, self.cfg.u_max)

    def next_change(self, t: float, t_next: float) -> float | None:
        a = self.p.commands.next_arrival()
        return a if a is not None and t < a < t_next else None

    def changed(self, t: float, u: Array) -> Array:
        self.p.ctx.t = t
        return self.p.commands.apply(t, u, self.live["ids"], self.pos, self.cfg.u_max)

    def held(self, u: Array) -> Array:
        """u with the UAV autopilots' pitch references as a third column while one flies
        an altitude of its own (GUIDED, CRUISE: world.autopilot.Autopilots.inputs)."""
        ap = self.p.mavlink.autopilots
        pitch = None if ap is None else ap.pitch
        return u if pitch is None else np.column_stack([u, pitch])

    def interrupted(self, t: float) -> bool:
        p, m = self.p, self.p.members
        p.ctx.t = t
        p.pump(0.0)
        if p.router.there():
            m.check()
        return bool(m.failed or m.joins or p.formations.order_due(t) or m.newcomers_due())

    def end(self, t: float) -> None:
        """realtime: the segment ends at its wall time, the last tick's commands taken as
        they come (not after the stage's metrics or the run's end, which would count
        that work into their loop latency)."""
        sense = self.p.sense
        if sense.realtime and sense.wall0 is not None:
            sense.wait_until(t)
