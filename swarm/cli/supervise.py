"""``swarm supervise``: a host's agents, started and owned by one process
(:mod:`swarm.host`)."""

from __future__ import annotations

import argparse

from swarm.cli import common


def add_parser(sub) -> None:
    p = sub.add_parser("supervise", help="a host's agents, started and owned by one process",
                       description="Start one agent process per id on this host and own "
                       "them: the world asks this supervisor for their kills, hangs and "
                       "continues (it signals only its own children); they die with it. "
                       "Runs until they have all ended.")
    common.bus_args(p, "launcher")
    p.add_argument("--ids", required=True, metavar="IDS",
                   help="the agent ids to start: 0-9, 3,5,7 or a mix")
    p.add_argument("--run-dir", metavar="DIR", default=None,
                   help="the agents' logs (default runs/supervise-HOST-PID)")
    p.add_argument("--quiet", action="store_true", help="no log lines on stderr")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from swarm.host import main

    return main(args)
