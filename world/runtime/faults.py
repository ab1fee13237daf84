"""Faults injected into a running swarm (DESIGN.md section 8), from the scenario's schedule
or a console's order: SIGKILL, SIGSTOP and SIGCONT to agent processes (asked of the
launcher or supervisor that started them), a router restart, the world's own crash, and
changes to the links' impairment.

Given the context, the membership (whose processes may be signalled) and the network."""

from __future__ import annotations

import os
import signal
import time
from typing import Any

import numpy as np

from swarm_protocol.messages import Restart, Signal, encode
from swarm_protocol.record import RecordWriter
from swarm_protocol.scenario import FAULT_NET, IMPAIRMENT_KEYS
from swarm_protocol.validate import ParameterError, check_positive, quote
from world.core.impairment import CMD_DOWN, CMD_UP, DOWN, UP, LinkSpec, Network
from world.runtime.context import Context
from world.runtime.membership import Membership

__all__ = ["NET_PATHS", "Faults"]

NET_PATHS = {"sense": (DOWN, UP), "command": (CMD_DOWN, CMD_UP),
             "all": (DOWN, UP, CMD_DOWN, CMD_UP)}


class Faults:
    """What a fault does (see the module docstring)."""

    def __init__(self, ctx: Context, members: Membership, net: Network):
        self.ctx, self.members, self.net = ctx, members, net
        self.cont_at: list[tuple[float, list[int]]] = []  # [s sim] SIGCONT due

    def signal(self, how: str, ids: list[int], by: str, hang_for: float | None = None
               ) -> str:
        """SIGKILL (kill), SIGSTOP (hang; SIGCONT after ``hang_for`` [s sim]) or SIGCONT
        (cont) to agent processes, asked of the launcher that started them (it knows their
        PIDs; the world signals no PID an agent reported). An agent with no launcher of
        this world's (another host, or started by hand) is told to leave instead of killed.
        The world finds out as it would about a real failure."""
        sig = {"kill": signal.SIGKILL, "hang": signal.SIGSTOP, "cont": signal.SIGCONT}[how]
        owned = [i for i in ids if self.members.owned(i)]
        to_leave = [i for i in ids if i not in owned]
        if owned:
            self._ask_signal("stop" if how == "hang" else how, owned)
            if how == "kill":  # a process still there then was not its asker's to kill
                self.members.kill_asked(owned)
        for i in to_leave:  # removed at the next tick, and told to leave then (membership)
            self.members.failed[i] = f"killed by {by}: told to leave"
        t = self.ctx.t
        text = f"{sig.name} to agents {owned}" if owned else ""
        if how == "hang" and hang_for is not None:
            self.cont_at.append((t + hang_for, owned))
            text += f", SIGCONT at t = {t + hang_for:g} s"
        if to_leave:
            text += ("; " if text else "") + (f"agents {to_leave}, whose processes no launcher "
                                              f"of this world's started, told to leave")
        self.ctx.event("fault", -1, f"{text} ({by})")
        return text

    def scheduled(self, kind: str, ids: list[int], f: dict[str, Any], by: str,
                  recorder: RecordWriter | None) -> None:
        """A fault of the scenario's schedule (``f``: its table, ``by``: its name; an
        ``add`` is the membership's)."""
        if kind == "remove":
            for a in ids:
                self.members.leave(a, "removed by the scenario's fault schedule")
        elif kind in ("kill", "hang"):
            agents = self.members.agents
            live = [a for a in ids if a in agents and agents[a].live]
            self.signal(kind, live, by, f["hang_for"])
        elif kind == "crash":
            self.crash(recorder)
        elif kind == "router":
            self.restart_router(f["down"])
        elif kind == "net":
            changes = {k: f[k] for k in FAULT_NET if f[k] is not None}
            if f["agent"] is not None:
                changes["agent"] = f["agent"]
            text = self.set_net({"path": f["net"], **changes})
            self.ctx.event("fault", -1, f"{text} ({by})")

    def signal_order(self, action: str, a: dict[str, Any]) -> str:
        """A console's kill, hang or cont: its ``ids`` (and a hang's ``for`` [s sim])
        checked, then :meth:`signal`; ParameterError names what is wrong."""
        ids = a.get("ids")
        if not isinstance(ids, list) or not ids or not all(type(i) is int for i in ids):
            raise ParameterError("ids", f"must be a list of agent ids, got {quote(ids)}")
        agents = self.members.agents
        for i in ids:
            if i not in agents or not agents[i].live:
                raise ParameterError("ids", f"no live agent with id {i}")
            if action != "kill" and not self.members.owned(i):
                raise ParameterError("ids", f"agent {i}'s process (on "
                                     f"{quote(agents[i].host)}) was not started by "
                                     f"this world's launcher: only it can {action} it")
        hang_for = a.get("for")  # [s sim]
        if action == "hang" and hang_for is not None:
            hang_for = check_positive("for", hang_for)
        return self.signal(action, ids, "the console", hang_for)

    def _ask_signal(self, how: str, ids: list[int]) -> None:
        self.ctx.bus.put(self.ctx.keys.signal, encode(Signal(
            ids=np.array(ids, dtype=np.int64), how=how, t=self.ctx.t)))

    def conts_due(self, t: float) -> None:
        """The SIGCONTs of hangs whose time is over by t [s sim]."""
        due = [ids for t_c, ids in self.cont_at if t_c <= t + 1e-9]
        if due:
            self.cont_at = [c for c in self.cont_at if c[0] > t + 1e-9]
            for ids in due:
                if ids:
                    self._ask_signal("cont", ids)
                    self.ctx.event("fault", -1, f"SIGCONT to agents {ids} (hang_for over)")

    def restart_router(self, down: float) -> str:
        """Ask the launcher to restart the router, ``down`` [s wall] between."""
        self.ctx.bus.put(self.ctx.keys.restart, encode(Restart(role="router", down=down,
                                                               t=self.ctx.t)))
        text = f"the launcher asked to restart the router ({down:g} s down)"
        self.ctx.event("fault", -1, text)
        return text

    def crash(self, recorder: RecordWriter | None) -> None:
        """A crash on purpose: the flight record is flushed (so it shows the run up to
        here), then SIGKILL to itself: no Done, no result, the liveliness token goes."""
        self.ctx.event("fault", -1, f"the world crashes at t = {self.ctx.t:g} s (SIGKILL)")
        if recorder is not None:
            recorder.flush()
        time.sleep(0.2)  # the order's answer and the event leave the session first
        os.kill(os.getpid(), signal.SIGKILL)

    def set_net(self, a: dict[str, Any]) -> str:
        """Change the impairment of the links on ``path`` (sense, command, all) of one
        ``agent`` or every one: all changes checked first, all or nothing; ParameterError
        names a key or value at fault. Returns what changed, one line."""
        path = a.get("path", "all")
        if path not in NET_PATHS:
            raise ParameterError("path", f"unknown value {quote(path)}; known: "
                                 + ", ".join(sorted(NET_PATHS)))
        agent = a.get("agent")
        if agent is not None and (type(agent) is not int or agent not in self.members.agents):
            raise ParameterError("agent", f"no agent with id {quote(agent)}")
        changes = {k: v for k, v in a.items() if k not in ("path", "agent")}
        for k, v in changes.items():
            if k not in IMPAIRMENT_KEYS:
                raise ParameterError(k, "unknown key; known: " + ", ".join(IMPAIRMENT_KEYS))
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ParameterError(k, f"must be a number, got {quote(v)}")
        for d in NET_PATHS[path]:  # check every spec first: all or nothing
            LinkSpec(**{**self.net.default[d].__dict__, **changes})
        for d in NET_PATHS[path]:
            self.net.set(d, agent, **{k: float(v) for k, v in changes.items()})
        who = "every agent" if agent is None else f"agent {agent}"
        return f"{path} links of {who}: " + ", ".join(f"{k}={v:g}" for k, v in changes.items())
