"""``swarm bench WHAT``: a benchmark's figures (ratios against a baseline measured in
the same run)."""

from __future__ import annotations

import argparse
import json


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="run a benchmark and report figures",
                       description="Benchmarks, each measured against a baseline in the same "
                       "run; figures are ratios.")
    p.add_argument("what", choices=("forces", "sim", "runtime", "gs", "telemetry", "launch",
                                    "fuzz"),
                   help="what to measure")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--quick", action="store_true", help="fewer repeats and sizes (smoke run)")
    p.set_defaults(func=main)


#: the swarm sizes of the benchmarks that take them: (--quick, full)
_BENCH_SIZES = {"forces": ((100, 1_000, 10_000), (100, 1_000, 10_000, 100_000)),
                "sim": ((300,), (300, 1_000))}


def main(args: argparse.Namespace) -> int:
    """swarm.bench.<what>: its bench_<what>() and its table(); the fuzzer fails on a crash."""
    import importlib

    bench = importlib.import_module(f"swarm.bench.{args.what}")
    options: dict[str, object] = {"quick": args.quick}
    if args.what in _BENCH_SIZES:
        options["ns"] = _BENCH_SIZES[args.what][0 if args.quick else 1]
    result = getattr(bench, f"bench_{args.what}")(**options)
    print(json.dumps(result) if args.json else bench.table(result))
    return 1 if result.get("crashes") else 0
