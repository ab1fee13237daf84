"""``swarm world SCENARIO``: the world process (:mod:`world.process`)."""

from __future__ import annotations

import argparse

from swarm.cli import common
from swarm.sinks import add_sink_args


def add_parser(sub) -> None:
    p = sub.add_parser("world", help="the world process: physics, sensing, impairment",
                       description="Run SCENARIO as the world of a distributed swarm: it "
                       "waits for agents.n agents to join, then runs to t_end and prints the "
                       "JSON result (as swarm sim --json).")
    p.add_argument("scenario", metavar="SCENARIO")
    common.scenario_args(p)
    common.bus_args(p, "world")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default=None,
                   help="clock mode (default: the scenario's runtime.clock)")
    p.add_argument("--speed", type=float, default=None, help="realtime: sim s per wall s")
    common.rt_priority_arg(p, common.RT_PRIORITY)
    p.add_argument("--json-out", metavar="FILE", help="write the JSON result here, not stdout")
    p.add_argument("--paused", action="store_true",
                   help="start paused: sim time waits for a console's resume")
    add_sink_args(p)
    p.add_argument("--launched", action="store_true",
                   help="started by swarm up: its launcher signals the agents' processes "
                   "(kill, hang); without it a kill tells an agent to leave")
    p.add_argument("--id-limit", type=int, default=None, metavar="N",
                   help="with --auth: agent ids below N have credentials (an add beyond is "
                   "refused)")
    p.add_argument("--record", metavar="FILE", default=None,
                   help="write the flight record here (every tick, event and the result; "
                   "`swarm replay FILE`)")
    common.key_arg(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from world.process import main

    sc = common.load(args.scenario, args.overrides)
    return main(args, sc, common.view(args, sc.name))  # the world sets the view up
