"""Network impairment, scheduled in sim time (DESIGN.md section 5): the world plays radio.

Each directed link (world -> agent i: what i senses; agent i -> world: i's command; and
the command path: formation changes to i, i's acknowledgements back) has its own
:class:`Link`: a fixed delay plus jitter, Bernoulli loss, and bursty loss by a
Gilbert-Elliott chain, drawn from its own seeded generator (seeded by the scenario's
``network.seed``, the direction and the agent's id), so a run is reproducible and one
link's draws never depend on another's traffic.

* delay [s] = latency + jitter * N(0, 1), never below 0 (mean ``latency``);
* Gilbert-Elliott: before each packet the chain moves good -> bad with probability
  ``ge_p`` and bad -> good with ``ge_r``; in the bad state a packet is lost with
  probability ``ge_loss`` (independently of the Bernoulli ``loss``, which applies always).

:class:`DelayLine` holds packets in flight and releases them at their arrival time.
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from swarm_protocol.scenario import IMPAIRMENT_KEYS, IMPAIRMENT_TIMES
from swarm_protocol.validate import ParameterError, check_nonnegative

__all__ = ["CMD_DOWN", "CMD_UP", "DOWN", "UP", "DelayLine", "Link", "LinkSpec", "Network"]

#: the directions: sense (world -> agent), command (agent -> world), and the command path:
#: formation changes (world -> agent) and their acknowledgements (agent -> world)
DOWN, UP, CMD_DOWN, CMD_UP = 0, 1, 2, 3


@dataclass(frozen=True)
class LinkSpec:
    """latency, jitter [s]; loss, ge_p, ge_r, ge_loss probabilities in [0, 1]."""

    latency: float = 0.0
    jitter: float = 0.0
    loss: float = 0.0
    ge_p: float = 0.0
    ge_r: float = 1.0
    ge_loss: float = 1.0

    def __post_init__(self) -> None:
        for k in IMPAIRMENT_TIMES:
            check_nonnegative(k, getattr(self, k))
        for k in IMPAIRMENT_KEYS[len(IMPAIRMENT_TIMES):]:
            v = getattr(self, k)
            if not 0.0 <= v <= 1.0:
                raise ParameterError(k, f"must be a probability in [0, 1], got {v}")

    @property
    def ideal(self) -> bool:
        return self.latency == 0 and self.jitter == 0 and self.loss == 0 and self.ge_p == 0


class Link:
    """One directed link's impairment process."""

    def __init__(self, spec: LinkSpec, seed: int, direction: int, agent_id: int):
        self.spec = spec
        self.rng = np.random.default_rng([seed, direction, agent_id])
        self.bad = False
        self.sent = self.lost = 0

    def send(self, t_send: float) -> float | None:
        """The arrival time [s] of a packet sent at t_send, or None if it is lost."""
        s = self.spec
        self.sent += 1
        if s.ideal:
            return t_send
        u = self.rng.random(4)  # always four draws: the stream does not depend on branches
        if s.ge_p > 0 or self.bad:
            self.bad = (u[0] >= s.ge_r) if self.bad else (u[0] < s.ge_p)
        lost = u[1] < s.loss or (self.bad and u[2] < s.ge_loss)
        if lost:
            self.lost += 1
            return None
        z = self.rng.standard_normal() if s.jitter > 0 else 0.0
        return t_send + max(0.0, s.latency + s.jitter * z)


class Network:
    """Every link's impairment: a default spec per direction and per-agent overrides."""

    def __init__(self, down: LinkSpec, up: LinkSpec, seed: int = 0,
                 overrides: dict[tuple[int, int], LinkSpec] | None = None,
                 command: LinkSpec | None = None):
        cmd = down if command is None else command
        self.default = {DOWN: down, UP: up, CMD_DOWN: cmd, CMD_UP: cmd}
        self.seed = seed
        self.overrides = dict(overrides or {})
        self._links: dict[tuple[int, int], Link] = {}

    def link(self, direction: int, agent_id: int) -> Link:
        key = (direction, agent_id)
        ln = self._links.get(key)
        if ln is None:
            spec = self.overrides.get(key, self.default[direction])
            ln = self._links[key] = Link(spec, self.seed, direction, agent_id)
        return ln

    def set(self, direction: int, agent_id: int | None, **changes: Any) -> None:
        """Change the impairment at run time (agent None: every link of that direction)."""
        if agent_id is None:
            self.default[direction] = replace(self.default[direction], **changes)
            for (d, a), ln in self._links.items():
                if d == direction and (d, a) not in self.overrides:
                    ln.spec = self.default[direction]
        else:
            spec = replace(self.overrides.get((direction, agent_id), self.default[direction]),
                           **changes)
            self.overrides[(direction, agent_id)] = spec
            self.link(direction, agent_id).spec = spec

    @property
    def ideal(self) -> bool:
        return all(s.ideal for s in (*self.default.values(), *self.overrides.values()))


class DelayLine:
    """Packets in flight: ``push(arrival, item)``, ``due(t)`` pops those with arrival <= t
    in arrival order (ties in push order)."""

    def __init__(self):
        self._heap: list = []
        self._seq = itertools.count()

    def push(self, arrival: float, item: Any) -> None:
        heapq.heappush(self._heap, (arrival, next(self._seq), item))

    def due(self, t: float) -> list:
        out = []
        while self._heap and self._heap[0][0] <= t:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def next_arrival(self) -> float | None:
        return self._heap[0][0] if self._heap else None

    def __len__(self) -> int:
        return len(self._heap)
