"""The ``swarm`` command: one verb per process or job, each ``main(args)`` building its
configuration and calling a ``run`` that tests can call directly (STYLE.md 9).

Verbs present now: ``sim`` (batch simulation), ``bench`` (benchmarks). The distributed
verbs (``up``, ``router``, ``world``, ``agent``, ``gs``) arrive with their issues.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence

from swarm_protocol.scenario import ScenarioError
from swarm_protocol.validate import ParameterError

DEFAULT_SCENARIO = "fig4_14_ring"


def _sim_parser(sub) -> None:
    p = sub.add_parser(
        "sim", help="run a scenario in the batch simulator (one process)",
        description="Run a scenario in one process: the reference simulator. SCENARIO is a "
        "name from scenarios/ (see --list) or a path to a TOML file; default "
        f"{DEFAULT_SCENARIO}.")
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, metavar="SCENARIO")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a scenario value, e.g. steering.mu=2 "
                   "(repeatable; TOML syntax for values)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--plot", metavar="FILE.png", help="save the figure the thesis shows")
    p.add_argument("--out", metavar="DIR", help="save the trajectory (npz) and metrics (json)")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_sim_main)


def _sim_main(args: argparse.Namespace) -> int:
    import scenarios
    from swarm.report import human_summary, save_run
    from swarm.run import run_scenario
    from swarm_protocol.scenario import find_scenario, list_scenarios, load_scenario

    if args.list:
        for path in list_scenarios(scenarios.folder()):
            sc = load_scenario(path)
            print(f"{sc.name:<34} {sc['']['reproduces']:<14} {sc['']['title']}")
        return 0
    sc = load_scenario(find_scenario(args.scenario, scenarios.folder()), args.overrides)
    progress = None if (args.quiet or args.json or not sys.stderr.isatty()) else _Progress(sc.t_end)
    wall0 = time.perf_counter()
    result = run_scenario(sc, progress=progress)
    wall = time.perf_counter() - wall0
    if progress is not None:
        progress.done()
    if args.plot:
        from swarm.plot import plot_run

        plot_run(result, args.plot)
    if args.out:
        save_run(result, args.out)
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(human_summary(result, wall))
    return 0


class _Progress:
    """A one-line progress bar on stderr, shown once a run has taken over a second."""

    def __init__(self, t_end: float):
        self.t_end, self.t0, self.shown = t_end, time.perf_counter(), False

    def __call__(self, t: float) -> None:
        if time.perf_counter() - self.t0 < 1.0:
            return
        self.shown = True
        frac = min(1.0, t / self.t_end)
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r[{bar:<30}] {100 * frac:5.1f}%  t = {t:8.2f} / {self.t_end:g} s")
        sys.stderr.flush()

    def done(self) -> None:
        if self.shown:
            sys.stderr.write("\r" + " " * 70 + "\r")
            sys.stderr.flush()


def _bench_parser(sub) -> None:
    p = sub.add_parser("bench", help="run a benchmark and report figures",
                       description="Benchmarks, each measured against a baseline in the same "
                       "run; figures are ratios.")
    p.add_argument("what", choices=("forces", "sim"), help="what to measure")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--quick", action="store_true", help="fewer repeats and sizes (smoke run)")
    p.set_defaults(func=_bench_main)


def _bench_main(args: argparse.Namespace) -> int:
    from swarm.bench import forces

    if args.what == "forces":
        ns = (100, 1_000, 10_000) if args.quick else (100, 1_000, 10_000, 100_000)
        result = forces.bench_forces(ns=ns, quick=args.quick)
        print(json.dumps(result) if args.json else forces.table(result))
    elif args.what == "sim":
        from swarm.bench import sim

        ns = (100, 300) if args.quick else (100, 300, 1_000)
        result = sim.bench_sim(ns=ns, quick=args.quick)
        print(json.dumps(result) if args.json else sim.table(result))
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
    except (ParameterError, ScenarioError) as exc:
        print(f"swarm {args.verb}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"swarm {args.verb}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
