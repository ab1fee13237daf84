"""The ``swarm`` command: one verb per process or job, each ``main(args)`` building its
configuration and calling a ``run`` that tests can call directly (STYLE.md 9).

Verbs present now: ``sim`` (batch simulation), ``bench`` (benchmarks). The distributed
verbs (``up``, ``router``, ``world``, ``agent``, ``gs``) arrive with their issues.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from swarm_protocol.validate import ParameterError


def _sim_parser(sub) -> None:
    p = sub.add_parser("sim", help="run a batch simulation in one process",
                       description="Run the swarm in one process (the reference simulator). "
                       "Without a scenario: Fig. 4.14's ring of 50 agents.")
    p.add_argument("--method", choices=("rk4", "dopri5"), default="rk4",
                   help="integrator: rk4 (sampled control, fixed step) or dopri5 (adaptive)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=_sim_main)


def _sim_main(args: argparse.Namespace) -> int:
    from swarm.demo import run_demo_ring

    summary = run_demo_ring(method=args.method)
    if args.json:
        print(json.dumps(summary))
    else:
        print(summary["text"])
    return 0


def _bench_parser(sub) -> None:
    p = sub.add_parser("bench", help="run a benchmark and report figures",
                       description="Benchmarks, each measured against a baseline in the same "
                       "run; figures are ratios.")
    p.add_argument("what", choices=("forces",), help="what to measure")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--quick", action="store_true", help="fewer repeats and sizes (smoke run)")
    p.set_defaults(func=_bench_main)


def _bench_main(args: argparse.Namespace) -> int:
    from swarm.bench import forces

    if args.what == "forces":
        ns = (100, 1_000, 10_000) if args.quick else (100, 1_000, 10_000, 100_000)
        result = forces.bench_forces(ns=ns, quick=args.quick)
        print(json.dumps(result) if args.json else forces.table(result))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm",
        description="Bifurcating-potential swarms: patterns that switch by one parameter.",
    )
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    _sim_parser(sub)
    _bench_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; a user mistake gives one line and exit 2."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ParameterError as exc:
        print(f"swarm {args.verb}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"swarm {args.verb}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
