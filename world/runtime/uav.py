"""The UAVs' MAVLink over the command path (DESIGN.md section 7): the ground station's
frames to an autopilot (``mavlink/<sysid>/down``) go through that vehicle's command
downlink; the autopilot's replies and telemetry come back through its command uplink
(``mavlink/<sysid>/up``).

Given the context, the network and the autopilots (:mod:`world.autopilot`; None: no
UAV, whose frames are refused)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.keys import id_from_key
from swarm_protocol.mavlink import agent_of, sysid
from swarm_protocol.messages import DecodeError
from swarm_protocol.validate import quote
from world.autopilot import Autopilots
from world.core.impairment import CMD_DOWN, CMD_UP, DelayLine, Network
from world.runtime.context import Context

__all__ = ["MavlinkPath"]

Array = NDArray[np.float64]


class MavlinkPath:
    """MAVLink frames in flight between the ground station and the autopilots."""

    def __init__(self, ctx: Context, net: Network, autopilots: Autopilots | None):
        self.ctx, self.net, self.autopilots = ctx, net, autopilots
        self.down, self.up = DelayLine(), DelayLine()

    def on_down(self, key: str, payload: bytes) -> None:
        """Frames from the ground station to a UAV: onto its command path."""
        system = id_from_key(key, "mavlink") or ""
        a = agent_of(int(system)) if system.isdigit() else None
        if self.autopilots is None or a is None or a not in self.autopilots.vehicles:
            self.ctx.bad(key, DecodeError(f"mavlink: no UAV system {quote(system)} in this "
                                          "swarm"))
            return
        arrival = self.net.link(CMD_DOWN, a).send(self.ctx.t)
        if arrival is not None:
            self.down.push(arrival, (a, payload))

    def tick(self, t: float, x: Array, ids: NDArray[np.int64], pos: Array, vel: Array,
             failsafe: set[int], drop: float) -> None:
        """Each tick: the ground station's frames due by t [s sim] to the autopilots,
        their replies and telemetry (``failsafe``: the vehicles in it; ``drop``: the
        sense link's loss so far) back over the command path."""
        ap = self.autopilots
        row = {int(a): i for i, a in enumerate(ids.tolist())}
        replies: list[tuple[int, bytes]] = ap.expire(t)
        for a, payload in self.down.due(t + 1e-9):
            if a in row:
                frames = ap.on_down(a, payload, pos[row[a]], vel[row[a]])
                replies.extend((a, f) for f in frames)
        for a, frames in replies + ap.telemetry(t, x, ids, failsafe, drop):
            arrival = self.net.link(CMD_UP, a).send(t)
            if arrival is not None:
                self.up.push(arrival, (a, frames))
        for a, frames in self.up.due(t + 1e-9):
            self.ctx.bus.put(self.ctx.keys.mavlink(sysid(a), "up"), frames)
