"""What every part of the world is given (:class:`Context`): the bus and the swarm's keys,
the wall clock, sim time, the scenario's ``[runtime]`` table and the event sink."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from swarm_protocol.bus import Bus
from swarm_protocol.keys import Keys
from swarm_protocol.messages import Event, encode
from swarm_protocol.record import RecordWriter

__all__ = ["Context", "EventSink"]


class EventSink:
    """The run's events: kept for the result, appended to the flight record, shown on the
    viewer, published on the bus (``event``) and logged."""

    def __init__(self, bus: Bus, keys: Keys, log: Callable[[str], None],
                 recorder: RecordWriter | None, view: Any):
        self.bus, self.keys, self.log = bus, keys, log
        self.recorder, self.view = recorder, view
        self.events: list[dict] = []

    def __call__(self, t: float, kind: str, agent: int, text: str, origin: str = "",
                 **data: Any) -> None:
        """An event at sim time t [s] (``agent``: -1 for the swarm's; ``origin``: the
        ground station whose order it answers, see :class:`Event`)."""
        ev = {"t": t, "event": kind, "agent": agent, "text": text, **data}
        self.events.append(ev)
        if self.recorder is not None:
            self.recorder.append("event", **ev)
        if self.view is not None:
            self.view.event(t, kind, text)
        self.bus.put(self.keys.event, encode(Event(t=t, kind=kind, agent=agent, text=text,
                                                   origin=origin)))
        self.log(f"t={t:g} {kind}: {text}")


@dataclass
class Context:
    """The bus, keys and clocks a part of the world works with.

    ``clock`` is the wall clock [s] (time.monotonic, or a test's); ``t`` and ``tick`` are
    sim time [s] and the control tick, set by the world as its loop advances."""

    bus: Bus
    keys: Keys
    clock: Callable[[], float]
    rt: dict  # the scenario's [runtime] table
    sink: EventSink
    bad_counts: dict = field(default_factory=dict)  # sender -> bad messages
    t: float = 0.0
    tick: int = 0

    def event(self, kind: str, agent: int, text: str, origin: str = "", **data: Any) -> None:
        """An event now (see :class:`EventSink`)."""
        self.sink(self.t, kind, agent, text, origin, **data)

    def bad(self, sender: str, exc: Exception) -> None:
        """A message that cannot be taken: counted per sender, one event per sender."""
        self.bad_counts[sender] = self.bad_counts.get(sender, 0) + 1
        if self.bad_counts[sender] == 1:
            self.event("bad_message", -1, f"from {sender}: {exc}")
