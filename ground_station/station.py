"""The ground station on the bus: commands in, verified orders out, delivery tracked.

:class:`Station` holds a client session's view of a running swarm (the world's ``status``,
the latest telemetry, the events) and runs one console command at a time
(:meth:`Station.run`): it parses it (:mod:`ground_station.core.commands`), verifies a
formation change before sending (:meth:`Station.verify`: the batch simulator's prediction
from the live state, :mod:`engine.predict`, with the thesis's certificates beside it,
:mod:`ground_station.core.preflight`; one predicted to collide or not to converge is
refused with its numbers, and the refusal is an event, unless ``--force``, which is sent
and flagged), sends it as an
:class:`~swarm_protocol.messages.Order` with a sequence number and an apply-at sim time,
and re-sends it every ``resend`` wall seconds until the world answers and every live agent
has acknowledged it, or ``deadline`` passes. The world relays a formation to each agent
over that agent's command path and re-sends it until acknowledged; the agents apply it at
its sim time, once.

UAVs (``dynamics.model = "uav"``) also speak MAVLink 2: ``setpoint`` and ``guidance`` go
to a UAV's autopilot through :class:`ground_station.uav.UavLink`, which keeps each UAV's
latest HEARTBEAT mode for ``status``.

A background thread drains the bus into the station's state (never zenoh calls in a
callback); :meth:`run` is called from one thread (the console's).
"""

from __future__ import annotations

import math
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ground_station.core.commands import CommandError, Outcome, Parsed, help_text, parse
from ground_station.core.mission import Mission, load_mission
from ground_station.core.preflight import Report, preflight
from ground_station.uav import UavLink
from swarm_protocol.bus import Bus, Inbox
from swarm_protocol.keys import Keys, leaf
from swarm_protocol.mavlink import (
    Retry,
)
from swarm_protocol.messages import (
    DecodeError,
    Event,
    Order,
    OrderStatus,
    Status,
    Telemetry,
    decode,
    encode,
    plain,
)
from swarm_protocol.scenario import ScenarioError, merge_change
from swarm_protocol.validate import ParameterError, RunFailure

__all__ = ["Outcome", "Station", "StationError"]

#: where a command's own answer ends (a formation's application report may come later)
FINAL = {"formation": ("delivered", "applied", "late", "refused", "failed"),
         "other": ("applied", "refused", "failed")}
#: a formation's application report: all at apply_at, some late, some never
APPLIED = ("applied", "late", "failed")


def _unpredicted(model: str) -> str:
    from engine.predict import PREDICTABLE

    if model not in PREDICTABLE:
        return (f"not predicted: a {model} vehicle's state (its autopilot's) is not in the "
                "telemetry; the certificates decide")
    return "no live state yet: not predicted; the certificates decide"


def _safe(rep: Report, pred: Any) -> bool:
    """The verdict: the prediction's where there is one (the certificates are sufficient
    conditions, reported beside it), else the certificates'."""
    return pred.safe if pred is not None else rep.safe


class StationError(RunFailure):
    """No world answered: one line for the user."""


@dataclass
class _Track:
    seq: int
    parsed: Parsed
    payload: bytes
    action: str
    sent: float  # wall
    copies: int = 1
    status: OrderStatus | None = None
    history: list = field(default_factory=list)  # states seen


class Station:
    """See the module docstring. ``lead`` [s sim]: when no ``at=`` is given, a formation
    applies this long after the world's time; ``resend``, ``deadline`` [s wall]."""

    def __init__(self, bus: Bus, swarm: str = "default", clock: Callable[[], float] =
                 time.monotonic, lead: float = 1.0, resend: float = 0.2,
                 deadline: float = 15.0, on_event: Callable[[Event], None] | None = None,
                 mavlink_key: bytes | None = None, retry: Retry | None = None,
                 view: Any = None):
        self.bus, self.keys, self.clock = bus, Keys(swarm), clock
        self.lead, self.resend, self.deadline = lead, resend, deadline
        self.origin = secrets.token_hex(4)
        self.on_event = on_event
        self.inbox = Inbox(capacity=100_000)
        self.cond = threading.Condition()
        self.status: Status | None = None
        self.telemetry: Telemetry | None = None
        self.events: deque[Event] = deque(maxlen=500)
        self.tracks: dict[int, _Track] = {}
        self.history: list[str] = []
        self.owner = False  # the console of a swarm up: quitting stops the swarm
        self.bad = 0
        self.seq = 0
        self._stop = threading.Event()
        #: a rerun view (swarm.viewer.SwarmView) fed from the bus by the drain thread
        self.view = view
        self._law_shown: int | None = None
        #: the UAVs' MAVLink: setpoints, guidance, each one's HEARTBEAT mode
        self.uavs = UavLink(bus, self.keys, clock, self.cond, mavlink_key, retry or Retry(),
                            resend, deadline)
        k = self.keys
        for key in (k.status, k.order, k.event, k.telemetry, k.mavlink("*", "up")):
            bus.subscribe(key, self.inbox)
        for key in (k.gs_cmd, k.event):
            bus.declare(key)
        self._thread = threading.Thread(target=self._drain, daemon=True, name="gs-bus")
        self._thread.start()

    # ---------------------------------------------------------------- the bus

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        if self.view is not None:
            self.view.close()

    def _drain(self) -> None:
        while not self._stop.is_set():
            item = self.inbox.get(0.1)
            if item is None:
                continue
            if leaf(item[0]) == "up":
                with self.cond:
                    self.bad += self.uavs.on_up(item[1])
                continue
            try:
                msg = decode(item[1], (Status, OrderStatus, Event, Telemetry))
            except DecodeError:
                with self.cond:
                    self.bad += 1
                continue
            with self.cond:
                if isinstance(msg, Status):
                    self.status = msg
                elif isinstance(msg, Telemetry):
                    self.telemetry = msg
                elif isinstance(msg, OrderStatus):
                    tr = self.tracks.get(msg.seq) if msg.origin == self.origin else None
                    if tr is not None:
                        tr.status = msg
                        if not tr.history or tr.history[-1] != msg.state:
                            tr.history.append(msg.state)
                elif isinstance(msg, Event):
                    self.events.append(msg)
                self.cond.notify_all()
            if self.view is not None:
                self._show(msg)
            if (isinstance(msg, Event) and self.on_event is not None
                    and msg.origin != self.origin):
                self.on_event(msg)

    def _show(self, msg: Any) -> None:
        """The swarm as the bus tells it, into the rerun view (the drain thread only)."""
        v = self.view
        if isinstance(msg, Status) and msg.formation != self._law_shown:
            if self._law_shown is None:  # the first status: the vehicle and its limits
                ctx = msg.context
                v.setup(msg.model, float(ctx.get("actuator", {}).get("u_max", math.inf)),
                        float(ctx.get("safety", {}).get("d_collision", 0.0)), link=True)
            self._law_shown = msg.formation
            v.law(msg.t, msg.tables)
        elif isinstance(msg, Telemetry):
            st = self.status
            states = ({int(a[0]): a[1] for a in st.fleet.get("agents", [])} if st else None)
            v.tick(msg.t, msg.ids, msg.pos, msg.vel, msg.u, msg.min_separation, states)
        elif isinstance(msg, Event):
            v.event(msg.t, msg.kind, msg.text)

    def wait_world(self, timeout: float = 30.0) -> Status:
        """The world's status once it runs (or holds, paused) with its agents joined; a
        world still starting says so in its status' context (StationError if no such
        status comes within timeout [s wall])."""
        end = self.clock() + timeout
        with self.cond:
            while self.status is None or self.status.context.get("starting"):
                left = end - self.clock()
                if left <= 0:
                    if self.status is not None:
                        raise StationError(f"the world on swarm {self.keys.swarm!r} is still "
                                           f"starting after {timeout:g} s ({self.headline()})")
                    raise StationError(f"no world answered on swarm {self.keys.swarm!r} within"
                                       f" {timeout:g} s (is `swarm up` running?)")
                self.cond.wait(min(left, 0.1))
            return self.status

    def event(self, kind: str, text: str) -> None:
        """An event from the ground station on the bus (a refusal, a refused MAVLink peer).
        It comes back on the station's own subscription with its origin: ``on_event`` is
        not given it (the console has printed the outcome that said it)."""
        t = self.status.t if self.status is not None else 0.0
        self.bus.put(self.keys.event, encode(Event(t=t, kind=kind, agent=-1, text=text,
                                                   origin=self.origin)))

    # ---------------------------------------------------------------- commands

    def run(self, line: str) -> Outcome:
        """One console command (see :mod:`ground_station.core.commands`)."""
        line = line.strip()
        if not line:
            return Outcome(True, "")
        try:
            tables = self.status.tables if self.status is not None else None
            p = parse(line, tables)
        except CommandError as exc:
            out = Outcome(False, f"error: {exc}")
            self.history.append(_entry(line, out))
            return out
        out = self._run(p)
        if p.verb not in ("help", "history"):
            self.history.append(_entry(p.text, out))
        return out

    def _run(self, p: Parsed, at: float | None = None) -> Outcome:
        if p.verb == "quit":
            return Outcome(True, "bye: stopping the swarm" if self.owner else
                           "bye (the swarm runs on)", quit=True)
        if p.verb == "help":
            return Outcome(True, help_text(p.args.get("topic"),
                                       self.status.tables if self.status is not None else None))
        if p.verb == "history":
            return Outcome(True, "\n".join(f"{i + 1:3d}  {h}" for i, h in
                                           enumerate(self.history)) or "(no commands yet)")
        st = self.wait_world(5.0) if self.status is None else self.status
        if p.verb == "status":
            return Outcome(True, self.fleet_table())
        if p.verb == "analyze":
            tables = merge_change(st.tables, p.change) if p.change else st.tables
            try:
                rep, pred = self.verify(st, tables)
            except ParameterError as exc:
                return Outcome(False, f"error: {exc}")
            head = "with " + " ".join(p.text.split()[1:]) if p.change else "the law in force"
            lines = [*rep.lines(), *(pred.lines() if pred is not None else
                                     [_unpredicted(st.model)])]
            return Outcome(_safe(rep, pred),
                           f"{head}:\n" + "\n".join("  " + x for x in lines))
        if p.verb == "mission":
            try:
                mission = load_mission(p.args["file"])
            except ScenarioError as exc:
                return Outcome(False, f"error: {exc}")
            return self.run_mission(mission)
        if p.is_formation:
            return self._formation(p, st, at)
        if p.verb in ("setpoint", "guidance"):
            return self.uavs.order(p, st)
        # net, kill, hang, cont, add, crash, router, pause, resume
        return self._send(p, p.verb, 0.0, p.args, False)

    # ---------------------------------------------------------------- MAVLink

    def now(self, st: Status) -> float:
        """[s sim] the freshest world time heard: the status's or the telemetry's."""
        tel, cur = self.telemetry, self.status or st
        return max(cur.t, tel.t if tel is not None else -math.inf)

    def verify(self, st: Status, tables: Mapping[str, Any]) -> tuple[Report, Any]:
        """The pre-flight verification of putting ``tables`` in force: the thesis's
        certificates (:func:`preflight`) and, from the freshest telemetry, the batch
        simulator's prediction (:func:`engine.predict.predict`; None: no live state yet, or
        vehicles whose state the telemetry does not hold).
        ParameterError if the tables make no law."""
        from engine.predict import PREDICTABLE
        from engine.predict import predict as forecast

        rep = preflight(st.model, tables, st.context, self._v_measured())
        tel = self.telemetry
        if st.model not in PREDICTABLE or tel is None or tel.pos.shape[0] == 0:
            return rep, None
        return rep, forecast(st.model, tables, st.context, tel.pos, tel.vel,
                             delay=float(st.context.get("delay", 0.0)))

    def _v_measured(self) -> float | None:
        tel = self.telemetry
        if tel is None or tel.vel.shape[0] == 0:
            return None
        return float(np.sqrt((tel.vel * tel.vel).sum(1)).max())

    def _formation(self, p: Parsed, st: Status, at: float | None,
                   tables: dict | None = None) -> Outcome:
        base = st.tables if tables is None else tables
        new = merge_change(base, p.change)
        try:
            rep, pred = self.verify(st, new)
        except ParameterError as exc:
            return Outcome(False, f"error: {p.verb}: {exc}")
        safe = _safe(rep, pred)
        why = pred.reasons if pred is not None else rep.reasons
        now = self.now(st)  # a relative apply time counts from now, once verified
        if not safe and not p.force:
            text = f"refused {p.text!r}: {why} (--force to send anyway)"
            self.event("refusal", text)
            return Outcome(False, text)
        forced = p.force and not safe  # sent past this station's check (said below)
        if at is None and p.at:
            at = p.at[1] if p.at[0] == "abs" else now + p.at[1]
        elif at is None:  # lead s from now, and after this console's formations in flight
            with self.cond:
                pending = [tr.status.apply_at for tr in self.tracks.values()
                           if tr.action == "formation" and tr.status is not None
                           and tr.status.state in ("accepted", "delivered")]
            at = max([now + self.lead] + [t + 1e-6 for t in pending])  # the next tick
        out = self._send(p, "formation", at, p.change, p.force)  # --force: the world's
        # check of the command path is skipped too
        if forced and out.ok:
            out.text += f"\n  FORCED past its pre-flight check: {why}"
        return out

    def _send(self, p: Parsed, action: str, apply_at: float, args: dict,
              forced: bool) -> Outcome:
        self.seq += 1
        order = Order(origin=self.origin, seq=self.seq, action=action, apply_at=apply_at,
                      args=plain(args), forced=forced, text=p.text)
        tr = _Track(self.seq, p, encode(order), action, self.clock())
        with self.cond:
            self.tracks[tr.seq] = tr
        self.bus.put(self.keys.gs_cmd, tr.payload)
        final = FINAL["formation" if action == "formation" else "other"]
        end = self.clock() + self.deadline
        next_send = self.clock() + self.resend
        with self.cond:
            while tr.status is None or tr.status.state not in final:
                now = self.clock()
                if now >= end:
                    return Outcome(False, f"order {tr.seq} {p.text!r}: "
                                   + (f"{tr.status.state}, {tr.status.text}" if tr.status
                                      else "no answer from the world")
                                   + f" after {self.deadline:g} s ({tr.copies} copies sent)")
                if now >= next_send:  # the world has not answered, or not all acknowledged
                    self.bus.put(self.keys.gs_cmd, tr.payload)
                    tr.copies += 1
                    next_send = now + self.resend
                self.cond.wait(min(next_send, end) - now)
            s = tr.status
        ok = s.state in ("delivered", "applied")
        text = f"order {tr.seq} {s.state}: {s.text}"
        if action == "formation" and s.state == "delivered":
            text += f", due at t = {s.apply_at:g} s"
        if action == "formation" and s.missing.size:
            text += f" (missing: {s.missing.tolist()})"
        return Outcome(ok, text, order=tr.seq)

    def applies_later(self, out: Outcome) -> float | None:
        """For a formation the world has delivered but not yet applied, in a running world:
        how long [s wall] to wait for its application report (its lead, twice over, plus
        the deadline); None when there is nothing to wait for."""
        with self.cond:
            tr = self.tracks.get(out.order) if out.order is not None else None
            st = self.status
            if (not out.ok or tr is None or tr.action != "formation" or tr.status is None
                    or tr.status.state != "delivered" or st is None or st.paused):
                return None
            return self.deadline + 2 * max(0.0, tr.status.apply_at - st.t)

    def application(self, seq: int, timeout: float) -> Outcome:
        """Until formation order ``seq``'s application report (every agent at its apply
        time: ok; some late, or never: not ok) or timeout [s wall]."""
        end = self.clock() + timeout
        with self.cond:
            tr = self.tracks[seq]
            while tr.status is None or tr.status.state not in APPLIED:
                left = end - self.clock()
                if left <= 0:
                    return Outcome(False, f"order {seq}: no application report within "
                                   f"{timeout:g} s")
                self.cond.wait(min(left, 0.1))
            s = tr.status
        return Outcome(s.state == "applied", f"order {seq} {s.state}: {s.text}", order=seq)

    def wait_applied(self, seqs: list[int], timeout: float) -> bool:
        """Until the orders ``seqs`` report applied (True) or timeout [s wall]."""
        end = self.clock() + timeout
        with self.cond:
            while not all(self.tracks[s].status is not None and
                          set(APPLIED) & set(self.tracks[s].history) for s in seqs):
                left = end - self.clock()
                if left <= 0:
                    return False
                self.cond.wait(min(left, 0.1))
        return True

    def run_mission(self, mission: Mission, resume: bool = True,
                    wait: float | None = None) -> Outcome:
        """Send every step, each checked against the tables the steps before it leave, at
        its own sim time; then resume a world that waits paused; with ``wait`` [s wall],
        until every formation step has applied."""
        st = self.wait_world(10.0)
        if mission.scenario not in (st.scenario, f"{st.scenario}.toml"):
            return Outcome(False, f"error: {mission.source}: scenario: written for "
                           f"{mission.scenario!r}, the swarm flies {st.scenario!r}")
        tables = st.tables
        lines, seqs = [], []
        for step in mission.steps:
            try:
                p = parse(step.do, tables)
            except CommandError as exc:
                return Outcome(False, f"error: {mission.source}: {step.key}: {exc}")
            if p.is_formation:
                out = self._formation(p, st, step.t, tables)
                if out.ok:
                    tables = merge_change(tables, p.change)
                    seqs.append(self.seq)
            else:
                out = self._run(p)
            lines.append(f"t = {step.t:g} s: {step.do}: {out.text}")
            self.history.append(f"{mission.name}: {step.do}  ->  {out.text.splitlines()[0]}")
            if not out.ok:
                return Outcome(False, "\n".join(lines) + f"\nmission {mission.name} stopped "
                               f"at {step.key}")
        if resume and self.status is not None and self.status.paused:
            out = self._run(parse("resume"))
            lines.append(out.text)
        if wait is not None and seqs and not self.wait_applied(seqs, wait):
            return Outcome(False, "\n".join(lines) + "\nnot every step applied in time")
        return Outcome(True, "\n".join(lines) + f"\nmission {mission.name}: "
                       f"{len(mission.steps)} steps sent")

    # ---------------------------------------------------------------- views

    def headline(self) -> str:
        """One line on the swarm: the freshest sim time, the scenario and clock, the
        formation in force and its steering kind, and the fleet by state (``late``: an
        agent flying, not heard for over 1.5 heartbeat periods: the agents' own bound)."""
        st = self.status
        if st is None:
            return f"waiting for the world on swarm {self.keys.swarm!r}"
        if st.context.get("starting"):
            ready = sum(1 for a in st.fleet.get("agents", []) if a[1] != "joining")
            return f"the world is starting: {ready} agents ready"
        beat = 1.5 * float(st.context.get("heartbeat", math.inf))
        counts: dict[str, int] = {}
        for _, state, age, _f in st.fleet.get("agents", []):
            state = "late" if state == "ok" and age > beat else state
            counts[state] = counts.get(state, 0) + 1
        kind = st.tables.get("steering", {}).get("kind", "?")
        return (f"t = {self.now(st):.2f} s  {st.scenario}  ({st.clock}"
                f"{', PAUSED' if st.paused else ''})  formation {st.formation} ({kind})  "
                + "  ".join(f"{k}: {v}" for k, v in sorted(counts.items())))

    def fleet_table(self) -> str:
        st = self.status
        if st is None:
            return "no status from the world yet"
        tel = self.telemetry
        where = {}
        if tel is not None:
            where = {int(a): tel.pos[i] for i, a in enumerate(tel.ids.tolist())}
        agents = st.fleet.get("agents", [])
        uav = st.model == "uav"
        rows = [self.headline(), f"{'id':>4}  {'state':<9} {'x':>9} {'y':>9} {'z':>9}  "
                      f"{'heard':>7}  formation" + ("  mavlink" if uav else "")]
        for a, state, age, formation in agents:
            p = where.get(int(a))
            pos = " ".join(f"{v:9.3f}" for v in p) if p is not None else f"{'-':>29}"
            mode = self.uavs.mode.get(int(a), (0.0, "-"))[1] if uav else ""
            rows.append(f"{a:>4}  {state:<9} {pos}  {age:6.2f}s  {formation:>9}  "
                        f"{mode}".rstrip())
        mine = [t for t in self.tracks.values()]
        if mine:
            rows.append("orders:")
            for tr in mine[-10:]:
                s = tr.status
                acked = f"{s.acked.size} acked, {s.missing.size} missing" if s else ""
                rows.append(f"  {tr.seq:>3} {tr.parsed.text!r}: "
                            f"{s.state if s else 'sent'} {acked}  ({tr.copies} copies)")
        return "\n".join(rows)


def _entry(text: str, out: Outcome) -> str:
    """A history line: what was typed, and how it ended (a failure marked)."""
    first = out.text.splitlines()[0] if out.text else ""
    return f"{text}  ->  {first}" if out.ok else f"{text}  FAILED: {first}"
