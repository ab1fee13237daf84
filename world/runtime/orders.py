"""A ground station's orders (DESIGN.md section 6): each is decoded, taken once (a re-send
gets the answer again), carried out by the world's handler for its action, and answered
on ``order`` (:class:`OrderStatus`: accepted, applied or refused, then a formation's
delivered, applied, late or failed).

Given the context, the formations (what an order's formation has reached) and the
handlers: action -> ``handler(order) -> Outcome``, raising ParameterError (nothing
changed) for an order that cannot be carried out."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_protocol.messages import DecodeError, Order, OrderStatus, decode, encode
from swarm_protocol.validate import ParameterError, quote
from world.core.impairment import CMD_DOWN, Network
from world.core.orders import delivery_lead, link_loss
from world.runtime.context import Context
from world.runtime.formations import Formations

__all__ = ["Orders", "Outcome", "check_reachable"]


@dataclass
class Outcome:
    """What carrying out an order did (``formation``: the formation it sent, -1: none)."""

    state: str
    text: str
    formation: int = -1
    apply_at: float = 0.0  # [s sim]


@dataclass
class _Record:
    msg: Order
    outcome: Outcome
    acked: list | None = None
    missing: list | None = None


class Orders:
    """The orders taken this run, by (origin, seq)."""

    def __init__(self, ctx: Context, formations: Formations,
                 handlers: dict[str, Callable[[Order], Outcome]]):
        self.ctx, self.formations, self.handlers = ctx, formations, handlers
        self.taken: dict[tuple[str, int], _Record] = {}

    def on_order(self, payload: bytes) -> None:
        try:
            o = decode(payload, Order)
        except DecodeError as exc:
            self.ctx.bad("gs", exc)
            return
        key = (o.origin, o.seq)
        if key in self.taken:  # a re-send: the answer again (it may have been lost)
            self.publish(key)
            return
        try:
            handler = self.handlers.get(o.action)
            if handler is None:  # pragma: no cover (the message's check names the actions)
                raise ParameterError("action", f"unknown action {quote(o.action)}")
            outcome = handler(o)
        except ParameterError as exc:
            outcome = Outcome("refused", f"{o.action}: {exc}")
        self.taken[key] = _Record(o, outcome)
        flag = " (forced past its pre-flight check)" if o.forced else ""
        kind = "refusal" if outcome.state == "refused" else "order"
        self.ctx.event(kind, -1, f"order {o.seq} {quote(o.text)} {outcome.state}{flag}: "
                       f"{outcome.text}", origin=o.origin, order=o.seq, forced=o.forced)
        self.publish(key)

    def state(self, key: tuple[str, int], state: str, text: str,
              acked: list | None = None, missing: list | None = None) -> None:
        """An order's formation moved on (delivered, applied, late, failed): answered."""
        rec = self.taken.get(key)
        if rec is None:
            return
        rec.outcome.state, rec.outcome.text = state, text
        rec.acked, rec.missing = acked, missing
        self.publish(key)

    def publish(self, key: tuple[str, int]) -> None:
        rec = self.taken[key]
        out = rec.outcome
        f = self.formations.get(out.formation)
        acked = sorted(f.acked) if f is not None else (rec.acked or [])
        missing = (self.formations.missing(f)  # not yet acknowledged, or, once applied:
                   if f is not None and not f.reported  # never applied
                   else (rec.missing or []))
        self.ctx.bus.put(self.ctx.keys.order, encode(OrderStatus(
            origin=key[0], seq=key[1], state=out.state, formation=out.formation,
            apply_at=out.apply_at, acked=np.array(acked, dtype=np.int64),
            missing=np.array(missing, dtype=np.int64), text=out.text)))

    def to_json(self) -> list[dict[str, Any]]:
        return [{"origin": k[0], "seq": k[1], "action": r.msg.action,
                 "state": r.outcome.state, "text": r.outcome.text}
                for k, r in self.taken.items()]


def check_reachable(net: Network, live: list[int], t: float, t_apply: float,
                    period: float) -> None:
    """realtime pre-flight: ParameterError (key ``at``) when the command path cannot bring
    a formation sent at t [s sim] to every agent in ``live`` by t_apply [s sim] with
    DELIVERY_P: its worst link's loss (as configured, or as measured if worse over 50
    copies or more) and delay (latency + 3 jitter), one copy a control period [s]
    (world.core.orders.delivery_lead)."""
    loss, delay = 0.0, 0.0
    for a in live:
        link = net.link(CMD_DOWN, a)
        sp = link.spec
        measured = link.lost / link.sent if link.sent >= 50 else 0.0
        loss = max(loss, link_loss(sp.loss, sp.ge_p, sp.ge_r, sp.ge_loss), measured)
        delay = max(delay, sp.latency + 3 * sp.jitter)
    need = delivery_lead(len(live), loss, delay, period)
    lead = t_apply - t
    if lead + 1e-9 < need.lead:
        copies = f"{need.copies:g} copies" if math.isfinite(need.copies) else "no copy"
        raise ParameterError("at", f"t = {t_apply:g} s is {lead:.3g} s ahead; the command "
                             f"path (loss {loss:.0%}, delay {delay * 1e3:.0f} ms, a copy "
                             f"every {period:g} s) reaches all {len(live)} agents "
                             f"with 99 % probability only after {copies}, "
                             f"{need.lead:.3g} s: give at=+{math.ceil(need.lead * 10) / 10:g}s"
                             " or more, or --force")
