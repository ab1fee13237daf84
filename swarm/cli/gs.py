"""``swarm gs [ACTION]``: the ground station (:mod:`ground_station.process`)."""

from __future__ import annotations

import argparse

from swarm.cli import common
from swarm.sinks import add_sink_args


def add_parser(sub) -> None:
    p = sub.add_parser("gs", help="the ground station: console, commands, missions",
                       description="The ground station on a running swarm. Without ACTION: "
                       "the interactive console (history, tab completion, inline help). "
                       "exec CMD...: run commands, exit 1 if one fails. mission FILE: send a "
                       "mission's commands (and wait until they have applied). bridge: only "
                       "the MAVLink bridge of a UAV swarm, until interrupted. view: only the "
                       "telemetry (--rerun, --rrd), until interrupted.")
    p.add_argument("action", nargs="?", choices=("exec", "mission", "bridge", "view"),
                   default=None)
    p.add_argument("rest", nargs="*", metavar="CMD|FILE")
    common.bus_args(p, "gs")
    p.add_argument("--wait", type=float, default=None, metavar="S",
                   help="mission: wait up to S wall seconds until every step has applied")
    p.add_argument("--lead", type=float, default=1.0, metavar="S",
                   help="a formation without at= applies S sim seconds ahead (default 1)")
    p.add_argument("--history", metavar="FILE", default=None,
                   help="console history file (default ~/.swarm_gs_history)")
    p.add_argument("--up", action="store_true",
                   help="the console of a swarm up: quit (or Ctrl-C) stops the swarm")
    p.add_argument("--mavlink", metavar="URL", default=None,
                   help="also bridge the UAVs' MAVLink to this UDP link (udpout:HOST:PORT or "
                   "udpin:HOST:PORT; bridge: default udpout:127.0.0.1:14550)")
    common.key_arg(p)
    add_sink_args(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from ground_station.process import main

    return main(args, lambda: common.view(args, f"swarm {args.swarm} (ground station)"))
