"""The ``swarm`` command: one verb per process or job, one module each here, each with
``add_parser(sub)`` and ``main(args)``; a verb's ``main`` builds its process's frozen
configuration and calls a ``run`` that tests can call directly (STYLE.md 9).

Verbs: ``sim`` (batch simulation), ``up`` (the distributed swarm: router, world, agents),
``router``, ``world``, ``agent`` (one process each), ``supervise`` (a host's agents),
``credentials``, ``gs`` (the ground station: console, commands, missions, the MAVLink
bridge, a viewer), ``replay`` (a flight record), ``bench`` (benchmarks), ``image`` (the
container images).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from swarm.cli import (
    agent,
    bench,
    credentials,
    gs,
    image,
    replay,
    router,
    sim,
    supervise,
    up,
    world,
)
from swarm.supervise import die_with_launcher
from swarm_protocol.scenario import ScenarioError
from swarm_protocol.validate import ParameterError, RunFailure

__all__ = ["build_parser", "main"]

VERBS = (sim, up, router, world, agent, supervise, credentials, gs, replay, bench, image)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm",
        description="Bifurcating-potential swarms: patterns that switch by one parameter.",
    )
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    for verb in VERBS:
        verb.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; a user mistake gives one line and exit 2."""
    die_with_launcher()  # started by `swarm up`: end with it, however it ends
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ParameterError, ScenarioError) as exc:
        print(f"swarm {args.verb}: {exc}", file=sys.stderr)
        return 2
    except RunFailure as exc:  # the runtime's one-line errors (bus, join, launch)
        print(f"swarm {args.verb}: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"swarm {args.verb}: interrupted", file=sys.stderr)
        return 130
