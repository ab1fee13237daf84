"""``swarm agent``: one agent process (:mod:`agent.process`)."""

from __future__ import annotations

import argparse

from swarm.cli import common


def add_parser(sub) -> None:
    p = sub.add_parser("agent", help="one agent process",
                       description="One agent: joins the world, computes its own command "
                       "from what it senses, until the run ends or it is removed.")
    add_arguments(p)
    p.set_defaults(func=main)


def add_arguments(p) -> None:
    """The flags of an agent process (a benchmark's stand-in takes the same)."""
    common.bus_args(p, "agent")
    p.add_argument("--id", type=int, default=-1, help="requested agent id (default: any)")
    p.add_argument("--join-timeout", type=float, default=60.0,
                   help="give up when no world answers within this [s]")
    p.add_argument("--quiet", action="store_true", help="no log lines on stderr")


def main(args: argparse.Namespace) -> int:
    from agent.process import main

    return main(args)
