"""The zenoh key space, spelled in this one place (DESIGN.md section 3). Versioned: v1.

::

    swarm/v1/<swarm>/world/tick              world -> all      the clock (tick, sim time)
    swarm/v1/<swarm>/world/join              agent -> world    join request
    swarm/v1/<swarm>/world/join/<nonce>      world -> agent    welcome (id, law, clock)
    swarm/v1/<swarm>/world/status            world -> gs       fleet, law in force, clock
    swarm/v1/<swarm>/world/order             world -> gs       a command's delivery state
    swarm/v1/<swarm>/world/spawn             world -> launcher start agent processes (faults)
    swarm/v1/<swarm>/world/restart           world -> launcher restart a process (router fault)
    swarm/v1/<swarm>/world/signal            world -> launcher signal agent processes (faults)
    swarm/v1/<swarm>/supervisor/<name>       supervisor -> world  the agents a host's
                                                       supervisor started (swarm supervise)
    swarm/v1/<swarm>/world/done              world -> all      the run is over
    swarm/v1/<swarm>/agent/<id>/join         agent -> world    join request under its own id
    swarm/v1/<swarm>/agent/<id>/sense        world -> agent    own state + sensed neighbours
    swarm/v1/<swarm>/agent/<id>/cmd          agent -> world    control (force, velocity, ...)
    swarm/v1/<swarm>/agent/<id>/ctl          world -> agent    leave, or rejoin (was hung)
    swarm/v1/<swarm>/agent/<id>/formation    world -> agent    a formation change (its radio)
    swarm/v1/<swarm>/agent/<id>/heartbeat    agent -> world    application heartbeat
    swarm/v1/<swarm>/agent/<id>/ack          agent -> world    formation acknowledgements
    swarm/v1/<swarm>/gs/cmd                  gs -> world       orders (formation, net, faults)
    swarm/v1/<swarm>/telemetry               world -> gs       swarm snapshot and metrics
    swarm/v1/<swarm>/event                   any -> gs         join, leave, fault, collision
    swarm/v1/<swarm>/alive/<role>/<id>       liveliness tokens
    swarm/v1/<swarm>/mavlink/<sysid>/down    gs -> world       MAVLink 2 frames to a UAV
    swarm/v1/<swarm>/mavlink/<sysid>/up      world -> gs       MAVLink 2 frames from a UAV

The world is the radio (DESIGN.md section 5): formation changes reach an agent, and its
acknowledgements come back, through that agent's command-path impairment, relayed by the
world; the ground station talks to the world.

A swarm name is one key chunk: letters, digits, ``_`` and ``-``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["DEFAULT_ENDPOINT", "VERSION", "Keys", "id_from_key", "leaf"]

VERSION = "v1"
#: the router's default endpoint (contract: every process takes --connect)
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_NAME = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


@dataclass(frozen=True)
class Keys:
    """The keys of one swarm."""

    swarm: str = "default"

    def __post_init__(self) -> None:
        if not _NAME.match(self.swarm):
            raise ValueError(f"swarm name {self.swarm!r}: use 1-64 letters, digits, _ or -")

    @property
    def root(self) -> str:
        return f"swarm/{VERSION}/{self.swarm}"

    # world
    @property
    def tick(self) -> str:
        return f"{self.root}/world/tick"

    @property
    def join(self) -> str:
        return f"{self.root}/world/join"

    def welcome(self, nonce: str) -> str:
        return f"{self.root}/world/join/{nonce}"

    @property
    def status(self) -> str:
        return f"{self.root}/world/status"

    @property
    def order(self) -> str:
        return f"{self.root}/world/order"

    @property
    def spawn(self) -> str:
        return f"{self.root}/world/spawn"

    @property
    def restart(self) -> str:
        return f"{self.root}/world/restart"

    @property
    def signal(self) -> str:
        return f"{self.root}/world/signal"

    def supervisor(self, name: str) -> str:
        return f"{self.root}/supervisor/{name}"

    @property
    def done(self) -> str:
        return f"{self.root}/world/done"

    # agents
    def agent(self, agent_id: int | str, leaf: str) -> str:
        return f"{self.root}/agent/{agent_id}/{leaf}"

    def sense(self, agent_id: int) -> str:
        return self.agent(agent_id, "sense")

    def join_as(self, agent_id: int | str = "*") -> str:
        """An agent's join request under its own id (the generic ``join`` is for an agent
        that lets the world choose; with access control, only agent K may put here)."""
        return self.agent(agent_id, "join")

    def cmd(self, agent_id: int | str = "*") -> str:
        return self.agent(agent_id, "cmd")

    def ctl(self, agent_id: int) -> str:
        return self.agent(agent_id, "ctl")

    def formation(self, agent_id: int | str = "*") -> str:
        return self.agent(agent_id, "formation")

    def heartbeat(self, agent_id: int | str = "*") -> str:
        return self.agent(agent_id, "heartbeat")

    def ack(self, agent_id: int | str = "*") -> str:
        return self.agent(agent_id, "ack")

    # ground station, telemetry, events, liveliness
    @property
    def gs_cmd(self) -> str:
        return f"{self.root}/gs/cmd"

    @property
    def telemetry(self) -> str:
        return f"{self.root}/telemetry"

    @property
    def event(self) -> str:
        return f"{self.root}/event"

    def alive(self, role: str = "*", ident: int | str = "*") -> str:
        return f"{self.root}/alive/{role}/{ident}"

    def mavlink(self, system: int | str, direction: str) -> str:
        """MAVLink 2 frames to (``down``) or from (``up``) UAV system ``system``
        (:mod:`swarm_protocol.mavlink`)."""
        if direction not in ("up", "down"):
            raise ValueError(f"mavlink direction {direction!r}: up or down")
        return f"{self.root}/mavlink/{system}/{direction}"


def leaf(key: str) -> str:
    """What a key carries: its last chunk (``.../agent/7/ack`` -> "ack",
    ``.../mavlink/1/down`` -> "down", ``.../world/join`` -> "join"); the one place a
    process tells its subscriptions' keys apart by kind."""
    return key.rsplit("/", 1)[-1]


def id_from_key(key: str, after: str) -> str | None:
    """The chunk after ``after`` in a key (``.../agent/7/cmd``, "agent" -> "7"), or None."""
    parts = key.split("/")
    try:
        return parts[parts.index(after) + 1]
    except (ValueError, IndexError):
        return None
