"""``swarm replay RECORD``: a flight record played back (:mod:`swarm.replay`)."""

from __future__ import annotations

import argparse

from swarm.sinks import add_sink_args, sinks_from_args


def add_parser(sub) -> None:
    p = sub.add_parser("replay", help="play back a flight record",
                       description="Read a flight record (`swarm up` writes RUN_DIR/"
                       "flight.rec; `swarm world --record FILE`) up to its last whole frame: "
                       "its summary, the run's JSON contract, or its plot.")
    p.add_argument("record", metavar="RECORD")
    p.add_argument("--json", action="store_true", help="print the run's JSON contract")
    p.add_argument("--plot", metavar="FILE.png", help="draw the run (as swarm sim --plot)")
    add_sink_args(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from swarm.replay import replay_main

    return replay_main(args.record, args.json, args.plot, sinks_from_args(args))
