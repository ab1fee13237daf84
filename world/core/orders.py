"""When and with which tables a console's formation order applies (DESIGN.md section 6).

Pure: sim times [s], plain tables in, plain tables out. The world accepts an order for a
control tick strictly after its own time, and strictly after every formation still pending
(so formations apply in the order they were accepted and every agent ends up with the same
tables); the order's change merges into the tables that will be in force at that tick:
the current ones, then the pending formations' and the schedule's changes up to then.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from swarm_protocol.scenario import check_change, merge_change
from swarm_protocol.validate import ParameterError

__all__ = ["DELIVERY_P", "Delivery", "delivery_lead", "link_loss", "plan_formation",
           "tick_time"]

#: the probability with which a realtime formation must reach every agent before its tick
DELIVERY_P = 0.99


def tick_time(t: float, period: float) -> float:
    """The first control tick at or after t [s]."""
    return period * math.ceil(t / period - 1e-9)


def plan_formation(
    t_now: float,
    period: float,
    apply_at: float,
    change: Any,
    tables_now: Mapping[str, Any],
    pending: Sequence[tuple[float, Mapping[str, Any]]],
    schedule: Sequence[Mapping[str, Any]],
) -> tuple[float, dict[str, Any]]:
    """(the tick it applies at [s], the law's tables then) for an order ``change`` (a
    schedule entry's tables) asked for ``apply_at``; ``pending``: (apply time, tables) of
    formations accepted and not yet applied; ``schedule``: the scenario's entries (with
    ``t``). ParameterError names what is wrong (``apply_at``, ``steering.mu``, ...)."""
    change = check_change(change)
    t_apply = tick_time(apply_at, period)
    if not t_apply > t_now + 1e-9:
        raise ParameterError("apply_at", f"t = {t_apply:g} s is not after the world's time "
                             f"{t_now:g} s")
    for t_p, _ in pending:
        if not t_apply > t_p + 1e-9:
            raise ParameterError("apply_at", f"t = {t_apply:g} s is not after the formation "
                                 f"already pending at t = {t_p:g} s")
    for e in schedule:
        if abs(e["t"] - t_apply) < 1e-9:
            raise ParameterError("apply_at", f"t = {t_apply:g} s is when the scenario's "
                                 "schedule changes the law: choose another tick")
    steps: list[tuple[float, int, Mapping[str, Any]]] = []
    steps += [(t_p, 0, tab) for t_p, tab in pending]
    steps += [(e["t"], 1, e) for e in schedule if t_now + 1e-9 < e["t"] < t_apply]
    tables = dict(tables_now)
    for _, kind, data in sorted(steps, key=lambda s: s[0]):
        tables = dict(data) if kind == 0 else merge_change(tables, data)
    return t_apply, merge_change(tables, change)


def link_loss(loss: float, ge_p: float = 0.0, ge_r: float = 1.0, ge_loss: float = 1.0) -> float:
    """A link's long-run loss probability: Bernoulli ``loss``, and the Gilbert-Elliott
    chain's bad state (stationary probability ge_p / (ge_p + ge_r)) losing ``ge_loss``."""
    bad = ge_p / (ge_p + ge_r) if ge_p > 0 else 0.0
    return 1.0 - (1.0 - loss) * (1.0 - bad * ge_loss)


@dataclass(frozen=True)
class Delivery:
    """What a realtime formation needs: ``copies`` sent to each agent (one per control
    period until it acknowledges), and the ``lead`` [s sim] before its tick they take."""

    copies: float
    lead: float


def delivery_lead(n: int, loss: float, delay: float, period: float,
                  p: float = DELIVERY_P) -> Delivery:
    """The copies and the lead a formation needs to reach each of ``n`` agents before its
    tick with probability ``p``, re-sent every control ``period`` [s sim] over links that
    lose a copy with probability ``loss`` and deliver it within ``delay`` [s sim]: the
    smallest k with (1 - loss^k)^n >= p, and lead = k period + delay (the k-th copy goes
    out (k - 1) periods after the first and must land a period before the tick's sense
    message). Losses taken as independent; bursts (Gilbert-Elliott) need more. Loss 1:
    infinite."""
    if n <= 0 or loss <= 0.0:
        return Delivery(1, period + delay)
    if loss >= 1.0:
        return Delivery(math.inf, math.inf)
    k = max(1, math.ceil(math.log1p(-p ** (1.0 / n)) / math.log(loss) - 1e-9))
    return Delivery(k, k * period + delay)
