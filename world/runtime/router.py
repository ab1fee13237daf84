"""The world's router (DESIGN.md section 8): whether it is there (its id, asked every
LINK_CHECK or when a token has gone), and an outage waited out: sim time holds until it
is back, then every live agent has a heartbeat timeout to be heard again (their sessions
reconnect on their own). A router that went away takes every token with it: that is no
agent's failure.

Given the context, the membership, the sense downlink (its realtime pace and its re-send
of the tick), the counters and ``pump`` (handle what arrives, waiting up to a timeout)."""

from __future__ import annotations

import time
from collections.abc import Callable

from world.runtime.config import WorldError
from world.runtime.context import Context
from world.runtime.membership import Membership
from world.runtime.sense import SenseLink
from world.runtime.stats import Stats

__all__ = ["LINK_CHECK", "RouterWatch"]

LINK_CHECK = 0.1  # [s wall] how often the world asks whether its router is there


class RouterWatch:
    """The router's presence, as the world's session sees it."""

    def __init__(self, ctx: Context, members: Membership, sense: SenseLink, stats: Stats,
                 pump: Callable[[float], None], endpoint: str):
        self.ctx, self.members, self.sense, self.stats = ctx, members, sense, stats
        self.pump, self.endpoint = pump, endpoint
        self.routers = ctx.bus.routers()  # the router's id: another after a restart
        self.next_check = 0.0

    def there(self) -> bool:
        """Whether the router is there as it was (failures can be judged); False when it
        had gone: the outage has been waited out (sim time held, the realtime clock paused
        with it, the tick's sense messages to be sent again, counted), and was no agent's
        failure."""
        now = self.ctx.clock()
        if now < self.next_check and not self.members.token_lost:
            return True
        self.next_check = now + LINK_CHECK
        if self.ctx.bus.routers() == self.routers:  # not gone, nor back as a new process
            return True
        lasted = self._outage()
        self.sense.shift_wall(lasted)
        self.stats.outages.append(lasted)
        self.sense.resend = True  # lockstep: this tick's sense messages may be lost
        return False

    def confirm_tokens(self) -> bool:
        """Tokens gone, with the router there: those agents failed (Membership); False
        when the router had gone."""
        if not self.there():
            return False
        self.members.confirm_tokens()
        return True

    def _outage(self) -> float:
        ctx, bus, rt = self.ctx, self.ctx.bus, self.ctx.rt
        start = ctx.clock()
        ctx.event("router_lost", -1, f"router at {self.endpoint} lost at t = {ctx.t:g} s: "
                  "sim time holds")
        while not bus.routers():
            if ctx.clock() - start > rt["router_timeout"]:
                raise WorldError(f"the router at {self.endpoint} has been gone for "
                                 f"{rt['router_timeout']:g} s (runtime.router_timeout)")
            time.sleep(0.05)
        back = ctx.clock()
        self.routers = bus.routers()
        agents = self.members.agents
        self.members.token_lost.clear()
        grace = back + rt["heartbeat_timeout"]
        live = [a for a, ag in agents.items() if ag.live]
        while ctx.clock() < grace and any(agents[a].last_seen < back for a in live):
            self.pump(0.05)
        now = ctx.clock()
        self.members.heard_all(live, now)
        ctx.event("router_back", -1, f"router back after {back - start:.2f} s; {len(live)} "
                  f"agents heard again; sim time runs at t = {ctx.t:g} s")
        return now - start
