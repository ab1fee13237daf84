"""The sense downlink (DESIGN.md section 5, steps 2-3): each control tick every agent's one
``sense`` message is scheduled through its downlink (delay, jitter, loss:
:mod:`world.core.impairment`), put on the bus when it falls due (only each agent's newest),
and, lockstep, its command awaited; realtime, sim time is paced against the wall clock
and each packet leaves at its own time.

Given the context, the network, the membership (who is live), the counters and ``pump``
(handle what arrives, waiting up to a timeout)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.messages import SenseTick, Tick, encode
from world.core.impairment import DOWN, DelayLine, Network
from world.runtime.context import Context
from world.runtime.membership import Membership
from world.runtime.stats import Stats

__all__ = ["CLOCK_DT", "SPIN", "SPIN_RT", "SenseLink"]

Array = NDArray[np.float64]
#: [s] realtime: how long before a packet falls due the world stops sleeping and polls
#: the clock: at an ordinary priority a timed wait can wake a millisecond or more late,
#: at a real-time priority it wakes on time (SPIN_RT; see world.runtime.start)
SPIN, SPIN_RT = 2e-3, 5e-4
CLOCK_DT = 0.1  # [s sim] lockstep: the clock (world/tick) goes out at most this often


class SenseLink:
    """The sense messages in flight and those awaiting their command."""

    def __init__(self, ctx: Context, net: Network, members: Membership, stats: Stats,
                 pump: Callable[..., None], *, realtime: bool, speed: float, period: float,
                 rt_priority: int):
        self.ctx, self.net, self.members, self.stats, self.pump = (ctx, net, members, stats,
                                                                    pump)
        self.realtime, self.speed, self.period = realtime, speed, period
        self.spin = SPIN_RT if rt_priority else SPIN
        self.down = DelayLine()
        self.wall0: float | None = None  # [s wall] when sim time 0 was (realtime's pace)
        self.resend = False  # after an outage: re-send this tick's sense messages
        self.last: dict[int, tuple[int, bytes]] = {}  # agent -> (tick, payload)
        #: (agent, tick) -> wall time its sense message went out, until the command comes
        self.sent_at: dict[tuple[int, int], float] = {}
        #: [s sim] the agents' next clock message (their watchdog's: lockstep, every
        #: CLOCK_DT; realtime, once, ahead of the start: world.runtime.start)
        self.next_clock = 0.0

    def clock_message(self, t: float, tick: int) -> None:
        """The agents' clock at tick (t [s sim]), if due; realtime: once (after a paused
        start, here)."""
        if t + 1e-9 >= self.next_clock:
            self.ctx.bus.put(self.ctx.keys.tick, encode(Tick(tick=tick, t=t)))
            self.next_clock = math.inf if self.realtime else t + CLOCK_DT

    def shift_wall(self, by: float) -> None:
        """realtime: the wall clock paused with sim time for ``by`` [s wall]."""
        if self.wall0 is not None and self.realtime:
            self.wall0 += by

    def wall(self, t: float) -> float:
        """realtime: the wall-clock time [s, of the world's clock] of sim time t."""
        return self.wall0 + t / self.speed

    def answered(self, a: int, tick: int) -> float | None:
        """Agent a's command of that tick came: when its sense message went [s wall]."""
        return self.sent_at.pop((a, tick), None)

    def schedule(self, tick: int, t: float, ids: NDArray[np.int64], sense: SenseTick) -> None:
        """Each agent's message of this tick through its downlink, encoded now (delivery
        is one put at the arrival time) with the sim time it will be delivered at: its
        arrival (realtime) or the first tick after (lockstep)."""
        for i, a in enumerate(ids.tolist()):
            self.stats.sense_sent += 1
            arrival = self.net.link(DOWN, a).send(t)
            if arrival is None:
                self.stats.sense_lost += 1
                continue
            t_now = (arrival if self.realtime
                     else self.period * math.ceil(arrival / self.period - 1e-9))
            self.down.push(arrival, (arrival, tick, a, sense.encode(i, max(t_now, t))))

    def forget_unanswered(self, tick: int, n: int) -> None:
        """Commands that never came (lost, failed): counted, their sends forgotten once
        there are more than a few ticks' worth (``n`` agents)."""
        if len(self.sent_at) > 4 * n + 1000:
            keep = {k: v for k, v in self.sent_at.items() if k[1] >= tick - 50}
            self.stats.unanswered += len(self.sent_at) - len(keep)
            self.sent_at = keep

    def unanswered_before(self, tick: int) -> int:
        """Delivered before ``tick`` and never answered."""
        return sum(1 for (_, k) in self.sent_at if k < tick)

    def pace(self, t: float) -> None:
        """realtime: wait until the wall clock reaches t, delivering packets as they fall
        due (so each arrives at its own time, not at the next tick)."""
        target = self.wall(t)
        while True:
            now = self.ctx.clock()
            self.deliver(t_now=(now - self.wall0) * self.speed)
            if now >= target:
                return
            nxt = self.down.next_arrival()
            wake = target if nxt is None else min(target, self.wall(nxt))
            # sleep until the spin before the due time, then poll: a timed wait here can
            # wake a millisecond late at an ordinary priority, the poll within microseconds
            if wake - now > self.spin:
                self.pump(wake - now - self.spin)
            else:
                self.pump(0.0, limit=1)  # one message at a time: back to the clock soon

    def deliver(self, t_now: float) -> dict[int, int]:
        """Put every packet due by t_now (only each agent's newest: an older one that
        arrives late is superseded); returns {agent: tick} of what went out."""
        agents = self.members.agents
        latest: dict[int, tuple] = {}
        for pkt in self.down.due(t_now + 1e-9):
            arrival, tick, a, payload = pkt
            if a in agents and agents[a].live:
                if a not in latest or tick > latest[a][1]:
                    latest[a] = pkt
        for a, (arrival, tick, _, payload) in latest.items():
            self.ctx.bus.put(self.ctx.keys.sense(a), payload)
            self.last[a] = (tick, payload)
            now = self.ctx.clock()
            self.sent_at[(a, tick)] = now
            if self.realtime:
                self.stats.sample(self.stats.delivery_error, now - self.wall(arrival))
        return {a: p[1] for a, p in latest.items()}

    def await_commands(self, expected: dict[int, int], check: Callable[[], Any]) -> None:
        """lockstep: until every agent delivered to has answered that tick, or
        runtime.deadline [s wall]; ``check``: failures seen meanwhile (a dead agent's
        command is not waited for)."""
        deadline = self.ctx.clock() + self.ctx.rt["deadline"]
        failed = self.members.failed
        while True:
            missing = [a for a, k in expected.items()
                       if (a, k) in self.sent_at and a not in failed]
            if not missing:
                return
            if self.resend:  # a router outage may have lost them: again, same tick
                self.resend = False
                for a in missing:
                    if a in self.last and self.last[a][0] == expected[a]:
                        self.ctx.bus.put(self.ctx.keys.sense(a), self.last[a][1])
                deadline = self.ctx.clock() + self.ctx.rt["deadline"]
            left = deadline - self.ctx.clock()
            if left <= 0:
                self.stats.late += len(missing)
                return
            self.pump(min(left, 0.02 if self.members.token_lost else 0.05))
            check()

    def wait_until(self, t: float) -> None:
        """realtime: until sim time t's wall time, handling what comes."""
        target = self.wall(t)
        while (left := target - self.ctx.clock()) > 0:
            self.pump(left)
        self.pump(0.0)
