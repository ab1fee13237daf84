"""``swarm sim``: a scenario in the batch simulator, one process."""

from __future__ import annotations

import argparse
import json
import sys
import time

from swarm.cli import common
from swarm.sinks import add_sink_args


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sim", help="run a scenario in the batch simulator (one process)",
        description="Run a scenario in one process: the reference simulator. SCENARIO is a "
        "name from scenarios/ (see --list) or a path to a TOML file; default "
        f"{common.DEFAULT_SCENARIO}.")
    p.add_argument("scenario", nargs="?", default=common.DEFAULT_SCENARIO, metavar="SCENARIO")
    common.scenario_args(p)
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--plot", metavar="FILE.png", help="save the figure the thesis shows")
    p.add_argument("--out", metavar="DIR", help="save the trajectory (npz) and metrics (json)")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_sink_args(p)
    p.set_defaults(func=main)


class Progress:
    """A one-line progress bar on stderr for a run that takes more than ``after`` seconds:
    sim time, the real-time factor (sim seconds per wall second) and the time left at that
    rate, redrawn at most ten times a second."""

    WIDTH = 24

    def __init__(self, t_end: float, stream=None, after: float = 2.0, clock=time.perf_counter):
        self.t_end, self.stream, self.after, self.clock = t_end, stream or sys.stderr, after, clock
        self.wall0, self.t_first, self.drawn, self.width = clock(), None, -1.0, 0

    def line(self, t: float, wall: float) -> str:
        """The bar at sim time t [s], ``wall`` [s] after the start."""
        frac = min(1.0, max(0.0, t / self.t_end)) if self.t_end > 0 else 1.0
        rtf = t / wall if wall > 0 else 0.0
        eta = (self.t_end - t) / rtf if rtf > 0 else float("inf")
        bar = "#" * int(self.WIDTH * frac)
        return (f"[{bar:<{self.WIDTH}}] {100 * frac:5.1f}%  t = {t:.6g} / {self.t_end:g} s  "
                f"{rtf:,.0f}x real time  ETA {_duration(eta)}")

    def __call__(self, t: float) -> None:
        now = self.clock()
        wall = now - self.wall0
        if wall < self.after or now - self.drawn < 0.1:
            return
        self.drawn = now
        text = self.line(t, wall)
        self.width = max(self.width, len(text))
        self.stream.write("\r" + text.ljust(self.width))
        self.stream.flush()

    def done(self) -> None:
        if self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.stream.flush()


def _duration(s: float) -> str:
    if s != s or s == float("inf"):
        return "--"
    s = round(s)
    if s >= 3600:
        return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
    return f"{s // 60}:{s % 60:02d}"


def main(args: argparse.Namespace) -> int:
    import scenarios
    from engine.run import run_scenario
    from swarm.loader import list_scenarios, load_scenario
    from swarm.report import human_summary, save_run

    if args.list:
        for path in list_scenarios(scenarios.folder()):
            sc = load_scenario(path)
            print(f"{sc.name:<34} {sc['']['reproduces']:<14} {sc['']['title']}")
        return 0
    sc = common.load(args.scenario, args.overrides)
    if args.plot:
        from swarm.plot import check_plot_path

        check_plot_path(args.plot)
    progress = None if (args.quiet or args.json or not sys.stderr.isatty()) else Progress(sc.t_end)
    view = common.view(args, sc.name)
    if view is not None:
        view.setup_for(sc, link=False)
    wall0 = time.perf_counter()
    try:
        result = run_scenario(sc, progress=progress, telemetry=view)
    except BaseException:
        if view is not None:
            view.close()
        raise
    wall = time.perf_counter() - wall0
    if view is not None:
        view.close(serving=True)  # the recording complete; a web viewer keeps showing it
    if progress is not None:
        progress.done()
    if args.plot:
        from swarm.plot import plot_run

        plot_run(result, args.plot)
        print(f"swarm sim: wrote {args.plot}", file=sys.stderr)
    if args.out:
        save_run(result, args.out)
    if args.json:
        print(json.dumps(result.to_json()), flush=True)
    else:
        print(human_summary(result, wall), flush=True)
    if view is not None:
        view.serve_until_interrupted("swarm sim")
    return 0
