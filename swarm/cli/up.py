"""``swarm up [SCENARIO]``: the whole distributed swarm from one command (:mod:`swarm.up`)."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time

from swarm.cli import common
from swarm.sinks import add_sink_args, sinks_from_args


def add_parser(sub) -> None:
    from swarm_protocol.keys import DEFAULT_ENDPOINT

    p = sub.add_parser("up", help="launch the distributed swarm (router, world, agents)",
                       description="Start a router, the world, one process per agent and, "
                       "on a terminal, the ground station's console with live telemetry; "
                       "run SCENARIO to t_end (or until quit), stop everything, print the "
                       "result. Without SCENARIO: the demo (double ring -> cluster -> ring "
                       "-> rotating ring, 20 agents, realtime).")
    p.add_argument("scenario", nargs="?", default=common.DEMO_SCENARIO, metavar="SCENARIO")
    common.scenario_args(p)
    p.add_argument("--headless", action="store_true",
                   help="no console and no viewer (unless --rerun/--rrd): run to t_end")
    p.add_argument("--record", action="store_true",
                   help="also save the rerun recording to RUN_DIR/telemetry.rrd (the flight "
                   "record RUN_DIR/flight.rec is always written)")
    p.add_argument("--tls", action="store_true",
                   help="TLS on every link, with certificates made for the run (RUN_DIR/tls)")
    p.add_argument("--mtls", action="store_true",
                   help="mutual TLS: the clients present certificates too (implies --tls)")
    p.add_argument("--credentials", metavar="DIR", default=None,
                   help="use these credentials (a users file and one user:password file per "
                   "user, e.g. an earlier run's RUN_DIR/credentials) instead of new ones")
    p.add_argument("--no-auth", action="store_true",
                   help="no authentication and no access control on the bus (by default "
                   "every process has its own credentials in RUN_DIR/credentials and may "
                   "put only on its own keys)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default=None)
    p.add_argument("--speed", type=float, default=None, help="realtime: sim s per wall s")
    common.rt_priority_arg(p, None)  # None: the world's default
    p.add_argument("--agents", type=int, default=None, metavar="N", help="agents.n")
    p.add_argument("--connect", default=DEFAULT_ENDPOINT,
                   help="the router's endpoint (started here unless --no-router)")
    p.add_argument("--no-router", action="store_true", help="use a router already running")
    p.add_argument("--swarm", default="default", help="swarm name (key prefix)")
    p.add_argument("--run-dir", metavar="DIR", help="logs and result (default runs/NAME-TIME)")
    p.add_argument("--mission", metavar="FILE",
                   help="fly a mission: its scenario without the schedule, the mission's "
                   "commands sent by a ground station (the world starts paused for it)")
    p.add_argument("--paused", action="store_true",
                   help="the world starts paused: `swarm gs exec resume` starts sim time")
    p.add_argument("--mavlink", metavar="URL", default=None,
                   help="UAV swarms: the MAVLink bridge's UDP link (default "
                   "udpout:127.0.0.1:14550; none: no bridge)")
    common.key_arg(p)
    add_sink_args(p)
    p.set_defaults(func=main)


def _mavlink_url(url: str | None, sc) -> str | None:
    """`swarm up --mavlink`: a UAV swarm gets a bridge on the default link unless none."""
    from ground_station.bridge import DEFAULT_URL, parse_url

    if url == "none" or sc["dynamics"]["model"] != "uav":
        return None
    parse_url(url or DEFAULT_URL)
    return url or DEFAULT_URL


def main(args: argparse.Namespace) -> int:
    from pathlib import Path

    from engine.run import build_plan
    from swarm.sinks import launch_sinks
    from swarm.up import Launch, Stopped, up
    from swarm_protocol.mavlink import key_file

    overrides = args.overrides + ([f"agents.n={args.agents}"] if args.agents is not None
                                  else [])
    mission = None
    if args.mission:
        from ground_station.core.mission import load_mission

        mission = load_mission(args.mission)
        args.scenario = mission.scenario
        overrides = [*overrides, "schedule=[]"]  # the mission's commands instead
    sc = common.load(args.scenario, overrides)
    build_plan(sc)  # every stage's law and the model: a bad value stops here, not in a process
    run_dir = Path(args.run_dir or f"runs/{sc.name}-{time.strftime('%Y%m%d-%H%M%S')}")
    console = not args.headless and not args.json and sys.stdin.isatty()
    why = "headless" if args.headless or args.json else "no terminal"
    sinks, where = launch_sinks(sinks_from_args(args), not console,
                                str(run_dir / "telemetry.rrd") if args.record else None,
                                dict(os.environ), why)
    key_file(args.mavlink_key)  # a bad key file stops here
    web = None
    if sinks.web:  # the launcher serves the web viewer: it outlives the run's recording
        import dataclasses

        from swarm.viewer import WebServer

        web = WebServer(sinks.bind, sinks.web)
        sinks = dataclasses.replace(sinks, web=None, connect=web.proxy)
    try:
        cfg = Launch(sc, args.scenario, overrides, run_dir, connect=args.connect,
                     swarm=args.swarm, clock=args.clock, speed=args.speed,
                     router=not args.no_router, mission=args.mission, paused=args.paused,
                     mavlink=_mavlink_url(args.mavlink, sc), mavlink_key=args.mavlink_key,
                     sinks=sinks, console=console, auth=not args.no_auth, tls=args.tls,
                     mtls=args.mtls, credentials=Path(args.credentials) if args.credentials
                     else None, rt_priority=args.rt_priority)
        clock = args.clock or sc["runtime"]["clock"]
        print(f"swarm up: {sc.name} ({sc['']['title']}), {sc['agents']['n']} agents, "
              f"{clock}; logs in {run_dir}", file=sys.stderr)
        print(f"swarm up: {where}" + ("" if console else f"; no console ({why})"),
              file=sys.stderr)
        if web is not None:
            print(f"swarm up: rerun web viewer: {web.page}", file=sys.stderr, flush=True)
        creds = Path(args.credentials) if args.credentials else run_dir / "credentials"
        gs = f"swarm gs --connect {args.connect}" + (
            "" if args.no_auth else f" --auth {creds / 'gs'}")
        print(f"swarm up: {'no access control' if args.no_auth else 'access control on'}; "
              f"another ground station: {gs}", file=sys.stderr)
        wall0 = time.perf_counter()
        for sig in (signal.SIGHUP, signal.SIGTERM):  # the terminal closed, or a kill: as Ctrl-C,
            signal.signal(sig, common.interrupt)  # so that every process started is stopped
        try:
            out = up(cfg)
        except Stopped as stop:
            at = f" at t = {stop.t:g} s" if stop.t is not None else ""
            print(f"swarm up: stopped from the console{at}; logs in {run_dir}", file=sys.stderr)
            return stop.code
        if args.json:
            print(json.dumps(out))
        else:
            from swarm.report import up_summary

            print(up_summary(out, time.perf_counter() - wall0, sc["dynamics"]["model"]),
                  flush=True)
        if web is not None and console:  # the run is over: its recording stays on screen
            web.serve_until_interrupted("swarm up")
        return 0
    finally:
        if web is not None:
            web.stop()
