"""The world's configuration: :class:`WorldConfig` (frozen, built once from the scenario
and the flags), the scenario's network (:func:`network_from`) and the actuator limit a
realtime run flies (:func:`realtime_limit`)."""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from swarm_protocol.keys import DEFAULT_ENDPOINT
from swarm_protocol.mavlink import key_file
from swarm_protocol.scenario import IMPAIRMENT_KEYS, Scenario, ScenarioError
from swarm_protocol.validate import RunFailure
from world.core.impairment import DOWN, UP, LinkSpec, Network

__all__ = ["WorldConfig", "WorldError", "network_from", "realtime_limit"]


class WorldError(RunFailure):
    """The run cannot go on (agents did not join in time); one line for the user."""


@dataclass(frozen=True)
class WorldConfig:
    """Everything the world process needs, built once (scenario < flags)."""

    scenario: Scenario
    connect: str = DEFAULT_ENDPOINT
    swarm: str = "default"
    clock: str = "lockstep"
    speed: float = 1.0
    json_out: str | None = None
    quiet: bool = False
    paused: bool = False  # start paused: sim time waits for a console's resume
    mavlink_key: bytes | None = None  # MAVLink 2 signing: the UAVs sign, and want signed
    record: str | None = None  # the flight record's file (swarm_protocol.record)
    #: access control is on (swarm up's default): the world listens only to the agents it
    #: expects (its agents.n, those it asks the launcher for, removed ones rejoining), each
    #: on its own keys; ids below id_limit have credentials (None: no limit)
    expected_only: bool = False
    id_limit: int | None = None
    #: a launcher on this host started the agents (swarm up): kills, hangs and continues
    #: are asked of it (it alone knows their processes); without one, a kill tells the
    #: agent to leave and a hang is refused
    launcher: bool = False
    #: a process of its own (``swarm world``): what exists when the clock starts (the
    #: modules, the kernels, the agents' records) lives as long as the run, so it is frozen
    #: out of the garbage collector's sight (gc.freeze), and no full collection stops the
    #: clocked loop to walk it (at 100 agents one such collection takes tens of ms, longer
    #: than a control period)
    freeze_gc: bool = False
    #: the SCHED_FIFO priority the process runs at (realtime_priority; 0: ordinary)
    rt_priority: int = 0
    rt_threads: int = 0  # how many of its threads (the main one and zenoh's)

    @property
    def runtime(self) -> dict[str, Any]:
        return self.scenario["runtime"]

    @classmethod
    def from_args(cls, args: argparse.Namespace, scenario: Scenario, *, clock: str,
                  expected_only: bool, id_limit: int | None, rt_priority: int
                  ) -> WorldConfig:
        """``swarm world``'s flags over the scenario's [runtime] (``clock``: the one in
        force; the bus's access control and the SCHED_FIFO priority already settled)."""
        speed = args.speed if args.speed is not None else scenario["runtime"]["speed"]
        if not speed > 0:
            raise ScenarioError("--speed", "speed", f"must be > 0, got {speed}")
        return cls(scenario, args.connect, args.swarm, clock, speed,
                   getattr(args, "json_out", None), paused=getattr(args, "paused", False),
                   mavlink_key=key_file(getattr(args, "mavlink_key", None)),
                   record=getattr(args, "record", None), expected_only=expected_only,
                   id_limit=id_limit, launcher=getattr(args, "launched", False),
                   freeze_gc=True, rt_priority=rt_priority)


def network_from(sc: Scenario) -> Network:
    """The scenario's [network] and [[links]] as a Network."""
    net = sc["network"]
    keys = IMPAIRMENT_KEYS
    down = LinkSpec(**{k: net[k] for k in keys})
    up = LinkSpec(**{k: (net[f"uplink_{k}"] if net.get(f"uplink_{k}") is not None else net[k])
                     for k in keys})
    command = LinkSpec(**{k: (net[f"command_{k}"] if net.get(f"command_{k}") is not None
                              else net[k]) for k in keys})
    overrides: dict[tuple[int, int], LinkSpec] = {}
    for ln in sc["links"]:
        dirs = {"down": (DOWN,), "up": (UP,), "both": (DOWN, UP)}[ln["direction"]]
        for d in dirs:
            base = overrides.get((d, ln["agent"]), down if d == DOWN else up)
            changes = {k: ln[k] for k in keys if ln[k] is not None}
            overrides[(d, ln["agent"])] = LinkSpec(**{**base.__dict__, **changes})
    return Network(down, up, net["seed"], overrides, command)


def realtime_limit(sc: Scenario, clock: str) -> tuple[Scenario, str | None]:
    """The scenario a run flies, and a line saying what changed: realtime, a scenario
    without an actuator limit (actuator.u_max = inf) flies runtime.u_max. Its commands are
    applied when they arrive, a control period or more after the state they were
    computed from, and where an unbounded field is stiff that delayed loop is unstable;
    saturated, it cannot diverge (the chapter 4 potentials are unbounded, a vehicle is
    not)."""
    if clock != "realtime" or math.isfinite(sc["actuator"]["u_max"]):
        return sc, None
    u_max = sc["runtime"]["u_max"]
    data = {**sc.data, "actuator": {**sc["actuator"], "u_max": u_max}}
    return dataclasses.replace(sc, data=data), (
        f"realtime: the actuator limit is runtime.u_max = {u_max:g} (the scenario sets no "
        "actuator.u_max)")
