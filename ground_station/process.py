"""``swarm gs [ACTION]``: the ground station process (DESIGN.md section 6).

Without an action, the interactive console; ``exec CMD...`` runs commands (exit 1 if one
fails); ``mission FILE`` sends a mission's commands and waits until they have applied;
``bridge`` is only the MAVLink bridge of a UAV swarm and ``view`` only the telemetry, each
until interrupted. Every action first waits for the world's status (a ``swarm up`` may
still be starting its agents), saying so after a second.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ground_station.bridge import DEFAULT_URL, Bridge, BridgeConfig, parse_url
from ground_station.core.mission import Mission, load_mission
from ground_station.station import Station, StationError
from swarm_protocol.bus import Bus
from swarm_protocol.keys import DEFAULT_ENDPOINT
from swarm_protocol.mavlink import key_file
from swarm_protocol.validate import ParameterError

__all__ = ["GsConfig", "main", "run"]

ACTIONS = ("exec", "mission", "bridge", "view")
WORLD_WAIT = 120.0  # [s wall] how long an action waits for the world's first status


@dataclass(frozen=True)
class GsConfig:
    """One ground station's run: its ``action`` (None: the console) and what it needs."""

    connect: str = DEFAULT_ENDPOINT
    swarm: str = "default"
    action: str | None = None
    commands: tuple[str, ...] = ()  # exec
    mission: Mission | None = None
    wait: float | None = None  # [s wall] mission: until every step has applied
    lead: float = 1.0  # [s sim] a formation without at= applies this far ahead
    history: Path | None = None  # the console's history file
    owner: bool = False  # the console of a swarm up: quit stops the swarm
    mavlink_url: str | None = None  # also bridge the UAVs' MAVLink to this UDP link
    mavlink_key: bytes | None = None  # MAVLink 2 signing

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> GsConfig:
        """``swarm gs``'s flags; ParameterError for an action without what it needs."""
        if args.action in ("exec", "mission") and not args.rest:
            raise ParameterError(args.action, "give the command(s)" if args.action == "exec"
                                 else "give the mission file")
        if args.action in ("bridge", "view") and args.rest:
            raise ParameterError(args.action, f"takes no arguments, got {args.rest[0]!r}")
        url = args.mavlink or (DEFAULT_URL if args.action == "bridge" else None)
        if url is not None:
            parse_url(url)
        return cls(args.connect, args.swarm, args.action,
                   tuple(args.rest) if args.action == "exec" else (),
                   load_mission(args.rest[0]) if args.action == "mission" else None,
                   args.wait, args.lead,
                   Path(args.history) if args.history else Path.home() / ".swarm_gs_history",
                   args.up, url, key_file(args.mavlink_key))


def run(cfg: GsConfig, bus: Bus, clock: Callable[[], float] = time.monotonic,
        view: Any = None) -> int:
    """The ground station's action on the swarm over ``bus`` (``view``: a telemetry sink,
    swarm.viewer.SwarmView's interface, set up at the first status; None: off); returns
    its exit code."""
    station = Station(bus, cfg.swarm, clock=clock, lead=cfg.lead, mavlink_key=cfg.mavlink_key,
                      view=view)
    bridge = None
    try:
        try:
            station.wait_world(1.0)
        except StationError:  # a swarm up may still be starting its agents
            print(f"swarm gs: waiting for the world on swarm {cfg.swarm!r} ({cfg.connect})",
                  file=sys.stderr, flush=True)
            station.wait_world(WORLD_WAIT - 1.0)
        if cfg.mavlink_url is not None:
            bridge = Bridge(bus, station, BridgeConfig(cfg.mavlink_url, cfg.mavlink_key))
        if cfg.action in ("bridge", "view"):  # until interrupted
            print(f"swarm gs {cfg.action}: on swarm {cfg.swarm!r} ({cfg.connect})",
                  file=sys.stderr, flush=True)
            with contextlib.suppress(KeyboardInterrupt):
                signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
                while True:
                    time.sleep(1.0)
            return 0
        if cfg.action == "exec":
            return _exec(station, cfg.commands)
        if cfg.mission is not None:
            out = station.run_mission(cfg.mission, wait=cfg.wait)
            print(out.text)
            return 0 if out.ok else 1
        from ground_station.console import run_console

        return run_console(station, cfg.history, owner=cfg.owner)
    finally:
        if bridge is not None:
            bridge.close()
        station.close()


def _exec(station: Station, commands: tuple[str, ...]) -> int:
    """Each command's answer; a formation in a running world waits until it has applied
    (and says who was late). 1 if any failed."""
    ok = True
    for line in commands:
        out = station.run(line)
        print(out.text, flush=True)
        ok = ok and out.ok
        report = station.applies_later(out)
        if report is not None:
            rep = station.application(out.order, report)
            print(rep.text, flush=True)
            ok = ok and rep.ok
    return 0 if ok else 1


def main(args: argparse.Namespace, view_for: Callable[[], Any] | None = None) -> int:
    """`swarm gs` (``view_for``: makes the telemetry sink its flags ask for, once they
    have been checked)."""
    from swarm_protocol.zenoh_bus import ZenohBus, auth_from_args

    cfg = GsConfig.from_args(args)
    view = view_for() if view_for is not None else None
    with ZenohBus(cfg.connect, auth=auth_from_args(args)) as bus:
        return run(cfg, bus, view=view)
