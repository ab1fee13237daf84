"""The bus source (DESIGN.md section 5): the :class:`~engine.sim.CommandSource` of one
segment of a distributed run. Each control tick it runs the world's parts in their order:
the console's pause, due SIGCONTs, realtime pacing, formation copies, the status, the sense
messages out (and, lockstep, the commands awaited), MAVLink, the commands in, the
formation reports, and the failsafe of every vehicle that has no command to fly.

Given the parts it runs (:class:`Ticking`: the world's, declared here), never more."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from engine.sim import SimConfig, actuator_limit
from world.autopilot import Autopilots
from world.core.dynamics import failsafe_input
from world.runtime.commands import Commands
from world.runtime.context import Context
from world.runtime.faults import Faults
from world.runtime.formations import Formations
from world.runtime.membership import Membership
from world.runtime.sense import SenseLink
from world.runtime.stats import Stats
from world.runtime.telemetry import Publisher
from world.runtime.uav import MavlinkPath

__all__ = ["BusSource", "Ticking"]

Array = NDArray[np.float64]


class Ticking(Protocol):
    """What a control tick runs: the world's parts and its few steps of its own."""

    ctx: Context
    realtime: bool
    period: float  # [s] the control period
    paused: bool
    model: Any
    model_params: Any
    members: Membership
    formations: Formations
    faults: Faults
    sense: SenseLink
    commands: Commands
    publisher: Publisher
    mavlink: MavlinkPath
    autopilots: Autopilots | None
    stats: Stats
    diverged: dict[int, float]
    pump: Callable[..., None]

    def hold(self) -> None: ...
    def publish_status(self) -> None: ...
    def sensed(self, x: Array, u: Array) -> tuple[Array, Array, Any]: ...
    def sense_tick(self, tick: int, t: float, ids: NDArray[np.int64], pos: Array,
                   vel: Array, nb: Any) -> Any: ...
    def confirm_tokens(self) -> bool: ...
    def router_there(self) -> bool: ...


class BusSource:
    """The CommandSource of one segment: the agents over the bus, one control tick at a
    time (world.process's steps 1-5)."""

    def __init__(self, world: Ticking, cfg: SimConfig, live: dict):
        self.w, self.cfg, self.live = world, cfg, live
        self.pos: Array | None = None  # positions at the last control tick (N, 3) [m]

    def command(self, t: float, x: Array, u: Array) -> Array:
        w, sense = self.w, self.w.sense
        w.ctx.t, w.ctx.tick = t, round(t / w.period)
        w.pump(0.0)
        if w.paused and w.publisher.last_telemetry is None:  # where the agents wait (the
            w.publisher.snapshot(t, x, u, self.live["ids"])  # first tick)
        w.hold()
        w.faults.conts_due(t)
        if w.realtime:
            sense.pace(t)
        w.pump(0.0)
        w.formations.resend(t)
        w.publish_status()
        expected = sense.deliver(t)  # what fell due by now goes first
        sense.clock_message(t, w.ctx.tick)
        ids = self.live["ids"]
        pos, vel, nb = w.sensed(x, u)
        sense.schedule(w.ctx.tick, t, ids, w.sense_tick(w.ctx.tick, t, ids, pos, vel, nb))
        expected.update(sense.deliver(t))
        sense.forget_unanswered(w.ctx.tick, len(ids))
        if not w.realtime:
            sense.await_commands(expected, w.confirm_tokens)
        else:
            w.pump(0.0)
        self.pos = pos
        if w.autopilots is not None:  # the frames due now may change a UAV's mode
            w.mavlink.tick(t, x, ids, pos, vel, w.commands.failsafe, w.stats.drop_rate)
        u = w.commands.apply(t, u, ids, self.pos, self.cfg.u_max)
        w.formations.check_applied()
        fs = w.commands.failsafe_rows(t, ids, w.diverged)
        if fs:
            w.stats.failsafe += len(fs)
            u = u.copy()
            u[fs] = failsafe_input(w.model, x[fs], w.model_params)
            u = actuator_limit(u, self.cfg.u_max)
        return u

    def next_change(self, t: float, t_next: float) -> float | None:
        a = self.w.commands.next_arrival()
        return a if a is not None and t < a < t_next else None

    def changed(self, t: float, u: Array) -> Array:
        self.w.t = t
        return self.w.commands.apply(t, u, self.live["ids"], self.pos, self.cfg.u_max)

    def interrupted(self, t: float) -> bool:
        w = self.w
        w.t = t
        w.pump(0.0)
        if w.router_there():
            w.members.check()
        m = w.members
        return bool(m.failed or m.joins or w.formations.order_due(t) or m.newcomers_due())

    def end(self, t: float) -> None:
        """realtime: the segment ends at its wall time, the last tick's commands taken as
        they come (not after the stage's metrics or the run's end, which would count
        that work into their loop latency)."""
        w = self.w
        if w.realtime and w.sense.wall0 is not None:
            w.sense.wait_until(t)
