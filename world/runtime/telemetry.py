"""What the world publishes of the run (DESIGN.md sections 5-6): the status for ground
stations (every STATUS_DT wall seconds: the fleet, the law in force, what a console's
prediction needs), the swarm's telemetry (every runtime.telemetry_dt of sim time), each
tick into the flight record, and the link's figures onto the viewer.

Given the context, the scenario, the vehicle model, the counters, and the record and
viewer (None: off)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.messages import Status, Telemetry, encode
from swarm_protocol.record import RecordWriter
from world.core.neighbours import closest_pair
from world.runtime.context import Context
from world.runtime.stats import Stats

__all__ = ["STATUS_DT", "Publisher"]

Array = NDArray[np.float64]
STATUS_DT = 0.5  # [s wall] the status for ground stations goes out this often


class Publisher:
    """The status, telemetry and record of one run."""

    def __init__(self, ctx: Context, sc, model, stats: Stats, *, clock: str, speed: float,
                 period: float, recorder: RecordWriter | None, view: Any):
        self.ctx, self.sc, self.model, self.stats = ctx, sc, model, stats
        self.clock, self.speed, self.period = clock, speed, period
        self.recorder, self.view = recorder, view
        self.next_status = 0.0  # [s wall]
        self.next_telemetry = 0.0  # [s sim]
        self.last_telemetry: bytes | None = None  # the latest Telemetry, encoded

    def status(self, *, paused: bool, formation: int, tables: dict, fleet: list,
               force: bool = False, starting: bool = False) -> None:
        """The status, if STATUS_DT has passed since the last (or ``force``); ``fleet``:
        [id, state, [s wall] since heard, formation] per agent; ``starting``: the agents
        are still joining for the first tick (its context says so, and a console waits
        for a status without it)."""
        now = self.ctx.clock()
        if not force and now < self.next_status:
            return
        self.next_status = now + STATUS_DT
        sc = self.sc
        self.ctx.bus.put(self.ctx.keys.status, encode(Status(
            t=self.ctx.t, tick=self.ctx.tick, clock=self.clock, paused=paused,
            scenario=sc.name, model=self.model.name, formation=formation,
            tables=tables, context={
                "dynamics": dict(sc["dynamics"]), "actuator": dict(sc["actuator"]),
                "safety": dict(sc["safety"]), "period": self.period, "t_end": sc.t_end,
                "delay": self.loop_delay(), "heartbeat": self.ctx.rt["heartbeat"],
                **({"starting": True} if starting else {})},
            fleet={"agents": fleet})))

    def loop_delay(self) -> float:
        """[s sim] the control loop's measured delay (sense out, command back: the median
        of the last 200), for a ground station's prediction; 0 in lockstep, which holds
        the tick for every command."""
        loop = self.stats.loop
        if self.clock != "realtime" or not loop:
            return 0.0
        return float(np.median(loop[-200:])) * self.speed

    def republish(self) -> None:
        """While paused: the latest telemetry again with each status (a console that
        attaches then sees where the agents are)."""
        if self.ctx.clock() >= self.next_status and self.last_telemetry is not None:
            self.ctx.bus.put(self.ctx.keys.telemetry, self.last_telemetry)

    def record(self, t: float, x: Array, u: Array, ids: NDArray[np.int64],
               formation: int) -> None:
        """One tick into the flight record; the link's loss and loop latency onto the
        viewer when telemetry is due."""
        if self.recorder is not None:
            self.recorder.append("tick", t=t, tick=self.ctx.tick, ids=ids, x=x,
                                 pos=self.model.positions(x), vel=self.model.velocity(x, u),
                                 u=u, formation=formation)
        if self.view is not None and t + 1e-9 >= self.next_telemetry:
            s = self.stats
            self.view.scalar(t, "link/loss", s.drop_rate)
            if s.loop:
                self.view.scalar(t, "link/loop_ms", 1e3 * float(np.median(s.loop[-200:])))

    def telemetry(self, t: float, x: Array, u: Array, ids: NDArray[np.int64],
                  min_sep: float) -> None:
        """The swarm's telemetry if runtime.telemetry_dt has passed since the last."""
        if t + 1e-9 < self.next_telemetry:
            return
        self.next_telemetry = t + self.ctx.rt["telemetry_dt"]
        self.snapshot(t, x, u, ids, min_sep)

    def snapshot(self, t: float, x: Array, u: Array, ids: NDArray[np.int64],
                 min_sep: float | None = None) -> None:
        """The swarm's telemetry at t, published and kept (:meth:`republish`)."""
        pos = self.model.positions(x)
        if min_sep is None:
            min_sep = closest_pair(pos)
        self.last_telemetry = encode(Telemetry(
            tick=self.ctx.tick, t=t, ids=ids, pos=pos, vel=self.model.velocity(x, u), u=u,
            min_separation=min_sep if math.isfinite(min_sep) else 0.0))
        self.ctx.bus.put(self.ctx.keys.telemetry, self.last_telemetry)
