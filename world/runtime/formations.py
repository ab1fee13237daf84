"""Formations over each agent's command path (DESIGN.md section 5): a new formation goes to
every live agent through its command downlink (lost or delayed as configured), is re-sent
until acknowledged (an adaptive timeout, TCP's smoothed round trip with Karn's rule), and
is reported delivered (or failed, at runtime.order_deadline) and then applied, late or
failed, from when each agent's commands say it switched.

Given the context, the network, the membership (who is live) and ``report``: where the
state of a console's order goes (:meth:`world.runtime.orders.Orders.state`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from swarm_protocol.keys import id_from_key
from swarm_protocol.messages import Ack, DecodeError, Formation, decode, encode
from world.core.impairment import CMD_DOWN, CMD_UP, DelayLine, Network
from world.runtime.context import Context
from world.runtime.membership import Membership

__all__ = ["ACK_QUIET", "RTO_MIN", "Formations", "InFlight"]

RTO_MIN, RTO_MAX = 0.005, 1.0  # [s wall] bounds of the adaptive re-send timeout
RTO_GAIN = 2.0  # the re-send timeout in smoothed round trips
ACK_QUIET = 0.01  # [s wall] no acknowledgement for this long: the missing ones are lost


@dataclass
class InFlight:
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


Report = Callable[..., None]  # (order key, state, text, acked=, missing=)


class Formations:
    """The formations sent this run, by sequence number (see the module docstring)."""

    def __init__(self, ctx: Context, net: Network, members: Membership, report: Report):
        self.ctx, self.net, self.members, self.report = ctx, net, members, report
        self.sent: dict[int, InFlight] = {}
        self.down, self.up = DelayLine(), DelayLine()  # copies and acks in flight
        self.last_round = 0.0  # [s wall] sim time standing: the last round of copies
        self.last_ack = 0.0  # [s wall] the last acknowledgement delivered
        self.srtt = RTO_MIN  # [s wall] smoothed formation -> acknowledgement round trip

    def get(self, seq: int) -> InFlight | None:
        return self.sent.get(seq)

    def new(self, apply_at: float, tables: dict, order: tuple[str, int] | None,
            current: int) -> InFlight:
        """A formation to apply at apply_at [s sim], numbered after ``current`` and every
        one sent; its first copies go out now."""
        seq = max(self.sent, default=current) + 1
        f = InFlight(seq, apply_at, tables, encode(Formation(
            seq=seq, apply_at=apply_at, tables=tables)), order,
            self.ctx.clock() + self.ctx.rt["order_deadline"])
        self.sent[seq] = f
        self.resend(self.ctx.t, f)
        self.last_round = self.ctx.clock()
        return f

    def pending(self) -> list[InFlight]:
        """Sent, not yet applied (a console's, ahead of its time)."""
        return [f for f in self.sent.values() if not f.applied]

    def order_due(self, t: float) -> InFlight | None:
        """The console's formation that falls due first by t [s sim], if any."""
        due = [f for f in self.sent.values()
               if f.order and not f.applied and f.apply_at <= t + 1e-9]
        return min(due, key=lambda f: f.apply_at) if due else None

    def joined(self, a: int) -> None:
        """A newcomer: the welcome carries the tables in force; what is not applied yet it
        needs too."""
        for f in self.sent.values():
            if f.applied:
                f.acked.add(a)
            else:
                f.delivered = False

    def switched(self, seq: int, a: int, t: float) -> None:
        """Agent a's command computed at t [s sim] was under formation seq."""
        f = self.sent.get(seq)
        if f is not None and a not in f.switched:
            f.switched[a] = t

    # ---------------------------------------------------------------- copies

    def resend(self, t: float, only: InFlight | None = None) -> None:
        """A copy of each formation in flight to each live agent that has not acknowledged
        it, through that agent's command path (lost or delayed as configured)."""
        live = self.members.live()
        for f in [only] if only is not None else self.sent.values():
            if f.delivered:
                continue
            now = self.ctx.clock()
            for a in live:
                if a in f.acked:
                    continue
                f.copies += 1
                f.sent[a] = (now, f.sent[a][1] + 1 if a in f.sent else 1)
                arrival = self.net.link(CMD_DOWN, a).send(t)
                if arrival is None:
                    f.lost += 1
                else:
                    self.down.push(arrival, (a, f.seq))
        self.deliver(t)

    @property
    def rto(self) -> float:
        """[s wall] the re-send timeout: RTO_GAIN smoothed round trips (TCP's EWMA, gain
        1/8, sampled from copies sent once: Karn), within RTO_MIN ... RTO_MAX."""
        return min(RTO_MAX, max(RTO_MIN, RTO_GAIN * self.srtt))

    def resend_paced(self, only: InFlight | None = None) -> None:
        """While sim time stands (paused, or a lockstep tick held for a formation), no
        tick paces the copies: a round of copies to every agent that has not acknowledged
        when the acknowledgements have gone quiet (none for ACK_QUIET: the rest are
        lost, not slow) or ``rto`` after the last round, and never within RTO_MIN of it
        (the pump wakes on every acknowledgement: a round on each would send N^2)."""
        now = self.ctx.clock()
        since = now - self.last_round
        if since >= RTO_MIN and (now - self.last_ack >= ACK_QUIET or since >= self.rto):
            self.last_round = now
            self.resend(self.ctx.t, only)
        else:
            self.deliver(self.ctx.t)

    def wait_paced(self, pump: Callable[[float], None]) -> None:
        """Wait for what comes (``pump(s)``, up to s [s wall]), until the next round of
        copies could be due."""
        due = max(self.last_round + RTO_MIN, self.last_ack + ACK_QUIET)
        pump(max(0.0, min(0.05, due - self.ctx.clock())))

    def gate(self, f: InFlight, pump: Callable[[float], None]) -> None:
        """lockstep: hold this tick until every live agent has formation f (re-sent every
        ``rto``; sim time stands, so what is in flight arrives now), or until
        runtime.order_deadline (an event: the tick goes on)."""
        deadline = self.ctx.clock() + self.ctx.rt["order_deadline"]
        while True:
            self.deliver(math.inf)
            missing = self.missing(f)
            if not missing:
                return
            if self.ctx.clock() > deadline:
                self.ctx.event("formation_late", -1, f"formation {f.seq}: agents {missing} "
                               f"had not acknowledged it at t = {self.ctx.t:g} s: the tick "
                               "goes on")
                return
            self.resend_paced(f)
            self.wait_paced(pump)

    def deliver(self, t: float) -> None:
        """Deliver the copies and acknowledgements due by t [s sim]."""
        agents = self.members.agents
        for a, seq in self.down.due(t + 1e-9):
            if a in agents and agents[a].live:
                self.ctx.bus.put(self.ctx.keys.formation(a), self.sent[seq].payload)
        for ack in self.up.due(t + 1e-9):
            f = self.sent[ack.seq]
            self.last_ack = self.ctx.clock()
            sent = f.sent.get(ack.id)
            if ack.id not in f.acked and sent is not None and sent[1] == 1:  # Karn: a copy
                self.srtt += 0.125 * (self.ctx.clock() - sent[0] - self.srtt)  # sent once
            f.acked.add(ack.id)
        self.check_delivery()

    def on_ack(self, key: str, payload: bytes) -> None:
        sender = id_from_key(key, "agent") or key
        agents = self.members.agents
        try:
            ack = decode(payload, Ack)
            if str(ack.id) != sender:
                raise DecodeError(f"ack: id: {ack.id} on agent {sender}'s key")
            if ack.id not in agents:
                raise DecodeError(f"ack: id: unknown agent id {ack.id}")
            if ack.seq not in self.sent:
                raise DecodeError(f"ack: seq: no formation {ack.seq}")
        except DecodeError as exc:
            self.ctx.bad(f"agent/{sender}", exc)
            return
        agents[ack.id].last_seen = self.ctx.clock()
        arrival = self.net.link(CMD_UP, ack.id).send(self.ctx.t)
        if arrival is None:
            self.sent[ack.seq].acks_lost += 1
            return
        self.up.push(arrival, ack)

    def missing(self, f: InFlight) -> list[int]:
        """The live agents that have not acknowledged f."""
        return [a for a in self.members.live() if a not in f.acked]

    # ---------------------------------------------------------------- reports

    def check_delivery(self) -> None:
        now = self.ctx.clock()
        live = self.members.live()
        deadline = self.ctx.rt["order_deadline"]
        for f in self.sent.values():
            missing = [] if f.delivered else [a for a in live if a not in f.acked]
            f.delivered = not missing
            if f.done:
                continue
            if not missing:
                f.done = True
                if f.order is not None and not f.reported:
                    self.report(f.order, "delivered", f"every live agent ({len(live)})"
                                f" has formation {f.seq}", acked=sorted(f.acked))
            elif now > f.deadline:
                f.done = True
                if f.order is not None and not f.reported:
                    self.report(f.order, "failed", f"{len(missing)} live agents had not "
                                f"acknowledged formation {f.seq} within "
                                f"runtime.order_deadline = {deadline:g} s",
                                acked=sorted(f.acked), missing=missing)
                self.ctx.event("formation_late", -1, f"formation {f.seq}: agents {missing} "
                               "had not acknowledged it by the deadline")

    def fall_due(self, f: InFlight) -> None:
        """f is in force from now: the live agents must apply it within
        runtime.order_deadline (each one's commands say when it did)."""
        f.due = set(self.members.live())
        f.due_by = self.ctx.clock() + self.ctx.rt["order_deadline"]

    def check_applied(self) -> None:
        """Each formation that fell due: an event for each agent that applied it late (its
        first command under it computed from a tick after apply_at), and once every agent
        due has applied it (or runtime.order_deadline after it fell due) the report: the
        order is ``applied`` only if every one did at apply_at, else ``late`` (how many on
        time, who was late and by how much) or ``failed`` (who never did)."""
        agents, failed = self.members.agents, self.members.failed
        for f in self.sent.values():
            if f.due is None or f.reported:
                continue
            due = sorted(a for a in f.due if a in agents and agents[a].live
                         and a not in failed)
            for a in due:
                ts = f.switched.get(a)
                if ts is not None and ts > f.apply_at + 1e-9 and a not in f.late:
                    f.late[a] = ts
                    self.ctx.event("late", a, f"agent {a} applied formation {f.seq} at t = "
                                   f"{ts:g} s, {ts - f.apply_at:.3g} s after t = "
                                   f"{f.apply_at:g} s", formation=f.seq, applied_at=ts)
            never = [a for a in due if a not in f.switched]
            if never and self.ctx.clock() <= f.due_by:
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
                self.report(f.order, state, text, missing=never)
            self.ctx.event("formation_applied" if state == "applied" else "formation_late",
                           -1, (f"order {f.order[1]}: " if f.order else "") + text,
                           formation=f.seq, state=state)

    def end(self) -> None:
        """The run ends: what has not been applied, never was."""
        for f in self.sent.values():
            f.due_by = -math.inf
        self.check_applied()

    def to_json(self) -> list[dict[str, Any]]:
        return [{"seq": f.seq, "apply_at": f.apply_at,
                 "order": f"{f.order[0]}:{f.order[1]}" if f.order else None,
                 "copies_sent": f.copies, "copies_lost": f.lost,
                 "acks_lost": f.acks_lost, "acked": len(f.acked),
                 "switched_at": sorted(set(f.switched.values())),
                 "agents_switched": len(f.switched)} for f in self.sent.values()]
