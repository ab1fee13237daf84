"""A scenario's stages (DESIGN.md section 2): the law's tables in force between two times
of its schedule, and a change to them (a schedule entry's, a console's order's) checked
and merged."""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from scenarios.schema import LAW_TABLES, Scenario, check_entry
from swarm_protocol.validate import ParameterError

__all__ = ["Stage", "check_change", "merge_change", "stages"]




@dataclass(frozen=True)
class Stage:
    """One interval [t0, t1) of the schedule and the law's tables in force there.

    ``index`` 0 for the initial parameters; ``key_prefix`` where its values were written
    (``""`` for the top-level tables, ``schedule[i].`` for a change), for error messages.
    """

    index: int
    t0: float
    t1: float
    tables: Mapping[str, Any]
    key_prefix: str


def merge_change(tables: Mapping[str, Any], change: Mapping[str, Any]) -> dict[str, Any]:
    """The law's tables after a change (a schedule entry, or a console's order): each
    table merges into the one in force; a new ``steering.kind`` replaces the steering
    table (keeping its placement) and ``obstacles`` replaces the list. A new dict."""
    current = copy.deepcopy(dict(tables))
    for table, values in change.items():
        if table == "t":
            continue
        if table == "obstacles":
            current["obstacles"] = copy.deepcopy(values)
        elif table == "steering" and "kind" in values:
            keep = {k: current["steering"][k] for k in ("centre", "phi_deg", "theta_deg")
                    if k in current["steering"]}
            current["steering"] = {**keep, **values}
        elif current.get(table) is None:
            current[table] = dict(values)
        else:
            current[table] = {**current[table], **values}
    return current


def check_change(change: Any, name: str = "order") -> dict[str, Any]:
    """A change as a schedule entry holds it (without ``t``), checked and converted;
    ParameterError naming the key (``steering.mu``) otherwise."""

    def fail(key: str, reason: str):
        raise ParameterError(key.removeprefix("schedule[0]."), reason)

    if not isinstance(change, dict) or not change:
        fail(name, "must be a non-empty table of changes")
    out = check_entry(fail, "schedule", 0, {"t": 0.0, **change})
    del out["t"]
    return out


def stages(sc: Scenario) -> list[Stage]:
    """The schedule as consecutive stages, each change merged into the previous tables
    (:func:`merge_change`)."""
    current = {t: copy.deepcopy(sc[t]) for t in LAW_TABLES}
    current["dynamics"] = dict(sc["dynamics"])  # a schedule changes only SCHEDULE_DYNAMICS
    times = [e["t"] for e in sc["schedule"]] + [sc.t_end]
    out = [Stage(0, 0.0, times[0], copy.deepcopy(current), "")]
    for i, change in enumerate(sc["schedule"]):
        current = merge_change(current, change)
        out.append(Stage(i + 1, change["t"], times[i + 1], copy.deepcopy(current),
                         f"schedule[{i}]."))
    return out
