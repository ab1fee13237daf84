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
import importlib
import sys
from collections.abc import Sequence

from swarm.supervise import die_with_launcher
from swarm_protocol.scenario import ScenarioError
from swarm_protocol.validate import ParameterError, RunFailure

__all__ = ["build_parser", "main"]

VERBS = ("sim", "up", "router", "world", "agent", "supervise", "credentials", "gs", "replay",
         "bench", "image")


def build_parser(verb: str | None = None) -> argparse.ArgumentParser:
    """The whole command line, or only ``verb``'s where that is all a command needs (its
    module alone imported and its parser alone built: a start-up saving)."""
    parser = argparse.ArgumentParser(
        prog="swarm",
        description="Bifurcating-potential swarms: patterns that switch by one parameter.",
    )
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    for name in (verb,) if verb in VERBS else VERBS:
        importlib.import_module(f"swarm.cli.{name}").add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; a user mistake gives one line and exit 2."""
    die_with_launcher()  # started by `swarm up`: end with it, however it ends
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[0] if argv else None)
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
