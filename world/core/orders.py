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
from typing import Any

from swarm_protocol.scenario import check_change, merge_change
from swarm_protocol.validate import ParameterError

__all__ = ["plan_formation", "tick_time"]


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
