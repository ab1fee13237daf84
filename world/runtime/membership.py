"""Who is in the swarm (DESIGN.md section 4): join requests, welcomes and refusals, the
agents' records, failures (a liveliness token gone, a heartbeat silent, a kill that did not
end its process), leaving and rejoining, and whose processes a launcher or supervisor may
signal.

Given the bus, keys, clocks and event sink (:class:`~world.runtime.context.Context`), what
to tell a newcomer (``welcome_for``) and what to do when an agent is welcomed or leaves
(``on_welcome``, ``on_leave``: its links, its autopilot)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.keys import id_from_key
from swarm_protocol.messages import (
    Control,
    DecodeError,
    Join,
    Refusal,
    Spawn,
    Supervising,
    Welcome,
    decode,
    encode,
)
from swarm_protocol.validate import ParameterError, quote
from world.runtime.config import WorldError
from world.runtime.context import Context

__all__ = ["KILL_GRACE", "TOKEN_CONFIRM", "Member", "Membership"]

Array = NDArray[np.float64]
KILL_GRACE = 2.0  # [s wall] a kill asked of a launcher: the process gone by then, or told
#: [s wall] a liveliness token gone this long, with the router still there, is a dead
#: process (a router that went away takes every token with it: that is no agent's failure).
#: 0.3: on a loaded machine a session can count a SIGKILLed router as there for a moment
#: after the tokens it took have gone
TOKEN_CONFIRM = 0.3


@dataclass
class Member:
    """One agent's record: its process, when it was last heard, its state."""

    nonce: str
    pid: int
    host: str
    last_seen: float  # [s wall] of the last heartbeat, command or acknowledgement
    state: str = "ok"
    live: bool = True
    ready: bool = False  # its first heartbeat came: its subscriptions are in place
    formation: int = 0  # the formation its latest command was computed with


class Membership:
    """The swarm's members and those asking to be (see the module docstring)."""

    def __init__(self, ctx: Context, n: int, *, expected_only: bool, id_limit: int | None,
                 launcher: bool, welcome_for: Callable[[str, int], Welcome],
                 on_welcome: Callable[[int], None], on_leave: Callable[[int], None]):
        self.ctx = ctx
        self.expected_only, self.id_limit, self.launcher = expected_only, id_limit, launcher
        self.welcome_for, self.on_welcome, self.on_leave = welcome_for, on_welcome, on_leave
        self.agents: dict[int, Member] = {}
        self.joins: list[Join] = []  # waiting for the next tick
        self.by_nonce: dict[str, int] = {}  # join requests answered (a resend is no new agent)
        self.refused: set[str] = set()  # join requests refused (claims of a flown id)
        #: the ids whose processes the launcher starts (its agents.n, those asked for)
        self.launched: set[int] = set(range(n))
        #: ids whose processes a host's supervisor (swarm supervise) started: id -> its host
        self.supervised: dict[int, str] = {}
        #: kills asked of a launcher or supervisor: id -> [s wall] by when the process is gone
        self.kills: dict[int, float] = {}
        #: newcomers welcomed mid-run, not yet ready: id -> [s wall] when they are given up
        self.pending: dict[int, float] = {}
        self.failed: dict[int, str] = {}  # id -> reason, removed at the next tick
        self.hung: set[int] = set()  # failed by a silent heartbeat: told to rejoin
        self.token_lost: dict[int, float] = {}  # id -> wall time its token went
        self.departed: dict[int, Array] = {}  # removed agents' last states (a rejoin)
        #: removed agents: the Control that told them, and when it last went out
        self.farewells: dict[int, tuple[bytes, float]] = {}
        self.listening: set[int] = set()

    # ---------------------------------------------------------------- who

    def live(self) -> list[int]:
        """The members that are in the swarm now: live, ready and not failing."""
        return [a for a, ag in self.agents.items()
                if ag.live and ag.ready and a not in self.failed]

    def flying(self, a: int) -> bool:
        """Whether agent id ``a`` belongs to a live member (joined, or welcomed and not yet
        ready): a second process's claim of it is refused."""
        return a >= 0 and a in self.agents and self.agents[a].live

    def owned(self, a: int) -> bool:
        """Whether agent ``a``'s process has a launcher to ask: this world's (an id it was
        started for or asked for) or a supervisor on the host the agent joined from (an
        agent started by hand is nobody's to signal)."""
        if self.launcher and a in self.launched:
            return True
        return a in self.supervised and a in self.agents and (
            self.agents[a].host == self.supervised[a])

    def listen(self, a: int, inbox) -> None:
        """Access control on: hear agent a (its join, commands, heartbeats, acks), once.
        What an agent no one expects puts reaches no subscriber: the router drops it."""
        if self.expected_only and a not in self.listening:
            self.listening.add(a)
            k = self.ctx.keys
            for expr in (k.join_as(a), k.cmd(a), k.heartbeat(a), k.ack(a)):
                self.ctx.bus.subscribe(expr, inbox)

    def ask_for(self, ids: list[int], what: str, inbox) -> None:
        """Ask the launcher for agent processes with these ids (and listen for them)."""
        if self.id_limit is not None and ids and max(ids) >= self.id_limit:
            raise ParameterError(what, f"agent ids up to {max(ids)}: this run has credentials "
                                 f"for ids below {self.id_limit} only")
        for a in ids:
            self.listen(a, inbox)
        self.launched.update(ids)
        self.ctx.bus.put(self.ctx.keys.spawn, encode(Spawn(ids=np.array(ids, dtype=np.int64),
                                                           t=self.ctx.t)))

    # ---------------------------------------------------------------- messages

    def on_token(self, key: str, present: bool) -> None:
        """An agent's liveliness token appeared or vanished (confirmed in
        :meth:`confirm_tokens`)."""
        ident = id_from_key(key, "agent")
        if ident is None or not ident.isdigit():
            return
        a = int(ident)
        if present:
            self.token_lost.pop(a, None)
        elif a in self.agents and self.agents[a].live and a not in self.failed:
            self.token_lost.setdefault(a, self.ctx.clock())

    def on_join(self, key: str, payload: bytes) -> None:
        try:
            j = decode(payload, Join)
            own = id_from_key(key, "agent")
            if own is not None and str(j.requested_id) != own:
                raise DecodeError(f"join: requested_id: {j.requested_id} on agent "
                                  f"{own}'s key")
        except DecodeError as exc:
            self.ctx.bad(key, exc)
            return
        a = self.by_nonce.get(j.nonce)
        if a is None:
            if self.flying(j.requested_id):
                self.refuse(j)
            elif all(q.nonce != j.nonce for q in self.joins):
                self.joins.append(j)
        elif self.agents[a].live and not self.agents[a].ready:
            self.send_welcome(j.nonce, a)  # it asked again: the welcome was lost

    def on_supervising(self, key: str, payload: bytes) -> None:
        try:
            msg = decode(payload, Supervising)
        except DecodeError as exc:
            self.ctx.bad(key, exc)
            return
        new = sorted(a for a in msg.ids.tolist() if self.supervised.get(a) != msg.host)
        if new:
            self.supervised.update({a: msg.host for a in new})
            self.ctx.event("supervisor", -1, f"the supervisor on {quote(msg.host)} (pid "
                           f"{msg.pid}) started agents {new}: their kills, hangs and "
                           "continues are asked of it")

    # ---------------------------------------------------------------- failures

    def check(self) -> None:
        """Failures with the router there: a token gone for TOKEN_CONFIRM (a dead
        process), a heartbeat silent for runtime.heartbeat_timeout (a hung one), a kill
        its launcher did not carry out within KILL_GRACE."""
        now = self.ctx.clock()
        timeout = self.ctx.rt["heartbeat_timeout"]
        self.confirm_tokens()
        for a, ag in self.agents.items():
            if (ag.live and a not in self.failed and a not in self.pending
                    and now - ag.last_seen > timeout):
                self.failed[a] = (f"no heartbeat for {now - ag.last_seen:.2f} s "
                                  f"(hung, runtime.heartbeat_timeout = {timeout:g} s)")
                self.hung.add(a)
        for a, due in list(self.kills.items()):
            ag = self.agents.get(a)
            if ag is None or not ag.live or a in self.failed:
                del self.kills[a]
            elif now > due:  # whoever said it started this process did not end it
                del self.kills[a]
                self.failed[a] = (f"a kill asked of its launcher did not end it within "
                                  f"{KILL_GRACE:g} s: told to leave")

    def confirm_tokens(self) -> None:
        """Tokens gone for TOKEN_CONFIRM (the router there): those agents failed."""
        now = self.ctx.clock()
        for a, lost in list(self.token_lost.items()):
            ag = self.agents.get(a)
            if ag is None or not ag.live or a in self.failed:
                del self.token_lost[a]
            elif now - lost >= TOKEN_CONFIRM:
                del self.token_lost[a]
                self.failed[a] = "process gone (liveliness token lost)"

    def heard_all(self, live: list[int], now: float) -> None:
        """After a router outage: the live agents' silence was none of theirs."""
        for a in live:
            self.agents[a].last_seen = max(self.agents[a].last_seen, now)
        self.token_lost.clear()

    def kill_asked(self, ids: list[int]) -> None:
        """Kills asked of a launcher: each process gone within KILL_GRACE, or told."""
        self.kills.update({i: self.ctx.clock() + KILL_GRACE for i in ids})

    # ---------------------------------------------------------------- joining

    def refuse(self, j: Join) -> None:
        """A claim of a flown id: the claimant is told (its join ends with the reason), the
        flying agent and the swarm are not touched; one event per claimant."""
        a = self.agents[j.requested_id]
        reason = (f"agent {j.requested_id} flies in pid {a.pid} on {quote(a.host)}; "
                  f"pid {j.pid} on {quote(j.host)} asked for it")
        self.ctx.bus.put(self.ctx.keys.welcome(j.nonce),
                         encode(Refusal(nonce=j.nonce, reason=reason)))
        if j.nonce not in self.refused:
            self.refused.add(j.nonce)
            self.ctx.event("claim_refused", j.requested_id, f"a claim of agent "
                           f"{j.requested_id}'s id refused: {reason}")

    def welcome(self, j: Join, agent_id: int, formation: int) -> None:
        self.agents[agent_id] = Member(j.nonce, j.pid, j.host, self.ctx.clock(),
                                       formation=formation)
        self.by_nonce[j.nonce] = agent_id
        self.on_welcome(agent_id)
        self.send_welcome(j.nonce, agent_id)

    def send_welcome(self, nonce: str, agent_id: int) -> None:
        self.ctx.bus.put(self.ctx.keys.welcome(nonce), encode(self.welcome_for(nonce,
                                                                               agent_id)))

    def admit(self, wanted: list[int], timeout: float, what: str, formation: int,
              wait: Callable[[float], None]) -> None:
        """Welcome joiners into the ids ``wanted`` (the requested id if free; one that
        asked for no id, or for one not wanted, the lowest free one; a claim of a flying
        agent's id is refused) and wait (``wait(s)``: up to s [s wall], handling what
        comes) until each is ready (its first heartbeat: its subscriptions are declared,
        so the first sense message reaches it); WorldError after timeout [s wall]."""
        free = sorted(set(wanted))
        deadline = self.ctx.clock() + timeout
        while True:
            rest = []
            # those whose requested id is free first: another must not take it; one that
            # asks for an id no agent has had, not among these, gets it at a later tick
            # (membership), not another's
            for j in sorted(self.joins, key=lambda j: j.requested_id not in free):
                r = j.requested_id
                if r not in free and self.flying(r):
                    self.refuse(j)
                    continue
                if not free or (r >= 0 and r not in free and r not in self.agents):
                    rest.append(j)  # for a later tick
                    continue
                a = j.requested_id if j.requested_id in free else free[0]
                self.welcome(j, a, formation)
                free.remove(a)
            self.joins = rest
            ready = sum(1 for a in wanted if a in self.agents and self.agents[a].ready)
            if ready == len(wanted):
                break
            left = deadline - self.ctx.clock()
            if left <= 0:
                raise WorldError(f"{what}: {ready} of {len(wanted)} agents joined within "
                                 f"runtime.join_timeout = {timeout:g} s")
            wait(min(left, 0.05))
        for a in wanted:
            self.ctx.event("join", a, f"agent {a} joined (pid {self.agents[a].pid})")

    def welcome_joins(self, next_id: int, formation: int) -> int:
        """Welcome the joins that came mid-run, without waiting for them: each joins the
        swarm at the first tick after it is ready (:meth:`take_ready`). A removed agent
        asking for its id back gets it; a new agent the id it asked for if no agent has had
        it (with access control its credentials are for that id only: the launcher's
        processes may join at different ticks, in any order); the others the lowest
        unused ids from ``next_id``. Returns the next unused id."""
        for j in self.joins:
            r = j.requested_id
            if self.flying(r) or r in self.pending:
                self.refuse(j)
                continue
            if r >= 0 and (r in self.departed or r not in self.agents):
                a = r
            else:
                a = next_id
                while a in self.agents or a in self.pending:
                    a += 1
            self.welcome(j, a, formation)
            self.pending[a] = self.ctx.clock() + self.ctx.rt["join_timeout"]
            if a not in self.departed:
                next_id = max(next_id, a + 1)
        self.joins = []
        return next_id

    def newcomers_due(self) -> bool:
        """A welcomed newcomer is ready to join the swarm, or is to be given up."""
        if not self.pending:
            return False
        now = self.ctx.clock()
        return any(self.agents[a].ready or now > due for a, due in self.pending.items())

    def take_ready(self) -> list[int]:
        """The newcomers ready to join the swarm now (ascending); those never ready within
        runtime.join_timeout are given up (an event each; a new one's id is free again, a
        removed agent's stays its own)."""
        now = self.ctx.clock()
        for a, due in sorted(self.pending.items()):
            if not self.agents[a].ready and now > due:  # it never came: it costs nothing
                del self.pending[a]
                self.ctx.event("join_failed", a, f"agent {a} (pid {self.agents[a].pid}) was "
                               f"not ready within runtime.join_timeout = "
                               f"{self.ctx.rt['join_timeout']:g} s: not admitted")
                self.by_nonce.pop(self.agents[a].nonce, None)
                self.on_leave(a)
                if a in self.departed:
                    self.agents[a].live = False
                else:
                    del self.agents[a]
        ready = sorted(a for a in self.pending if self.agents[a].ready)
        for a in ready:
            del self.pending[a]
        return ready

    # ---------------------------------------------------------------- leaving

    def remove(self, x: Array, ids: NDArray[np.int64]) -> list[int]:
        """The failed agents among ``ids`` (rows of state x) leave: their states kept for a
        rejoin, an event each, told to leave (or to rejoin, a hung one); every failure is
        then cleared. Returns their ids."""
        gone = sorted(a for a in self.failed if a in ids)
        for a in gone:
            self.departed[a] = x[ids == a][0].copy()
            self.ctx.event("fail", a, f"agent {a} removed: {self.failed[a]}")
            self.leave(a, self.failed[a], rejoin=a in self.hung)
        self.failed.clear()
        self.hung.clear()
        return gone

    def leave(self, a: int, reason: str, rejoin: bool = False) -> None:
        if a in self.agents:
            self.agents[a].live = False
        self.on_leave(a)
        nonce = self.agents[a].nonce if a in self.agents else ""
        payload = encode(Control(id=a, action="rejoin" if rejoin else "leave", reason=reason,
                                 nonce=nonce))
        self.farewells[a] = (payload, self.ctx.clock())
        self.ctx.bus.put(self.ctx.keys.ctl(a), payload)

    def tell_again(self, a: int) -> None:
        """A removed agent still talks (its link was cut when it was told): once a second,
        tell it again."""
        farewell = self.farewells.get(a)
        if farewell is not None and self.ctx.clock() - farewell[1] >= 1.0:
            self.farewells[a] = (farewell[0], self.ctx.clock())
            self.ctx.bus.put(self.ctx.keys.ctl(a), farewell[0])
