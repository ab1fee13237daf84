"""The ``swarm`` command: one verb per process or job, each ``main(args)`` building its
configuration and calling a ``run`` that tests can call directly (STYLE.md 9).

Verbs: ``sim`` (batch simulation), ``up`` (the distributed swarm: router, world, agents),
``router``, ``world``, ``agent`` (one process each), ``gs`` (the ground station: console,
commands, missions, the MAVLink bridge, a viewer), ``replay`` (a flight record), ``bench``
(benchmarks).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from swarm.sinks import add_sink_args, sinks_from_args
from swarm.supervise import die_with_launcher
from swarm_protocol.scenario import ScenarioError
from swarm_protocol.validate import ParameterError, RunFailure

if TYPE_CHECKING:
    from swarm.viewer import SwarmView

DEFAULT_SCENARIO = "fig4_14_ring"
DEMO_SCENARIO = "demo"  # swarm up without a scenario: four patterns in 80 s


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
    add_sink_args(p)
    p.set_defaults(func=_sim_main)


def _sim_main(args: argparse.Namespace) -> int:
    import scenarios
    from engine.run import run_scenario
    from swarm.report import human_summary, save_run
    from swarm_protocol.scenario import find_scenario, list_scenarios, load_scenario

    if args.list:
        for path in list_scenarios(scenarios.folder()):
            sc = load_scenario(path)
            print(f"{sc.name:<34} {sc['']['reproduces']:<14} {sc['']['title']}")
        return 0
    sc = load_scenario(find_scenario(args.scenario, scenarios.folder()), args.overrides)
    if args.plot:
        from swarm.plot import check_plot_path

        check_plot_path(args.plot)
    progress = None if (args.quiet or args.json or not sys.stderr.isatty()) else _Progress(sc.t_end)
    view = _view(args, sc.name)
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
    p.add_argument("what", choices=("forces", "sim", "runtime", "gs", "telemetry", "launch",
                                    "fuzz"),
                   help="what to measure")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--quick", action="store_true", help="fewer repeats and sizes (smoke run)")
    p.set_defaults(func=_bench_main)


#: the swarm sizes of the benchmarks that take them: (--quick, full)
_BENCH_SIZES = {"forces": ((100, 1_000, 10_000), (100, 1_000, 10_000, 100_000)),
                "sim": ((100, 300), (100, 300, 1_000))}


def _bench_main(args: argparse.Namespace) -> int:
    """swarm.bench.<what>: its bench_<what>() and its table(); the fuzzer fails on a crash."""
    import importlib

    bench = importlib.import_module(f"swarm.bench.{args.what}")
    options: dict[str, object] = {"quick": args.quick}
    if args.what in _BENCH_SIZES:
        options["ns"] = _BENCH_SIZES[args.what][0 if args.quick else 1]
    result = getattr(bench, f"bench_{args.what}")(**options)
    print(json.dumps(result) if args.json else bench.table(result))
    return 1 if result.get("crashes") else 0


def _scenario_args(p) -> None:
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a scenario value, e.g. steering.mu=2 "
                   "(repeatable; TOML syntax for values)")


def _load(name: str, overrides: list[str]):
    import scenarios
    from swarm_protocol.scenario import find_scenario, load_scenario

    return load_scenario(find_scenario(name, scenarios.folder()), overrides)


def _router_parser(sub) -> None:
    from swarm_protocol.keys import DEFAULT_ENDPOINT

    p = sub.add_parser("router", help="the zenoh router every process connects to",
                       description="A zenoh session in router mode (no separate binary).")
    p.add_argument("--listen", default=DEFAULT_ENDPOINT, help="endpoint to listen on")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="another router to mesh with (repeatable)")
    p.add_argument("--users", metavar="FILE", default=None,
                   help="require user/password authentication: one user:password per line")
    p.add_argument("--acl", metavar="FILE.json", default=None,
                   help="zenoh access control (swarm up writes RUN_DIR/credentials/acl.json)")
    p.add_argument("--credentials", metavar="DIR", default=None,
                   help="a credentials folder (swarm credentials make): --users DIR/users "
                   "and --acl DIR/acl.json")
    p.add_argument("--tls-ca", metavar="FILE", default=None, help="TLS: the CA certificate")
    p.add_argument("--tls-cert", metavar="FILE", default=None, help="TLS: the router's")
    p.add_argument("--tls-key", metavar="FILE", default=None, help="TLS: the router's key")
    p.add_argument("--mtls", action="store_true", help="clients must present certificates")
    p.add_argument("--max-message", type=_byte_count, default=None, metavar="BYTES",
                   help="drop any message larger than this (e.g. 1MiB, 4MB, 65536; "
                   "default 1MiB)")
    p.set_defaults(func=_router_main)


_UNITS = {"": 1, "B": 1, "KB": 10**3, "MB": 10**6, "KIB": 1 << 10, "MIB": 1 << 20}


def _byte_count(text: str) -> int:
    """A size such as 65536, 512KiB or 1MiB [bytes] (argparse type: one-line error)."""
    import re

    m = re.fullmatch(r"\s*([0-9]+)\s*([A-Za-z]*)\s*", text)
    if m is None or m.group(2).upper() not in _UNITS or int(m.group(1)) < 1:
        raise argparse.ArgumentTypeError(
            f"{text[:200]!r}: not a size (a whole number of bytes, KB, MB, KiB or MiB)")
    return int(m.group(1)) * _UNITS[m.group(2).upper()]


def _router_main(args: argparse.Namespace) -> int:
    import signal
    import threading

    from swarm_protocol.zenoh_bus import MAX_MESSAGE, Auth, open_router

    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    auth = None
    if args.credentials:
        from swarm_protocol.access import ACL_FILE, USERS_FILE, own_credential

        folder = Path(args.credentials)
        args.users = args.users or str(own_credential(folder, USERS_FILE))
        args.acl = args.acl or str(own_credential(folder, ACL_FILE))
    if args.users or args.acl or args.tls_ca:
        acl = None
        if args.acl:
            try:
                acl = json.loads(Path(args.acl).read_text())
            except (OSError, ValueError) as exc:
                raise ParameterError("--acl", f"{args.acl}: {exc}") from None
        auth = Auth(users=args.users, acl=acl, ca=args.tls_ca, cert=args.tls_cert,
                    key=args.tls_key, mtls=args.mtls)
    session = open_router(args.listen, args.connect, auth, args.max_message or MAX_MESSAGE)
    print(f"swarm router: listening on {args.listen}", file=sys.stderr, flush=True)
    try:
        stop.wait()
    finally:
        session.close()
    return 0


def _bus_args(p, user: str) -> None:
    """--connect, --swarm and the credentials of a process that authenticates as ``user``
    (``agent``: agent-ID)."""
    from swarm_protocol.keys import DEFAULT_ENDPOINT

    p.add_argument("--connect", default=DEFAULT_ENDPOINT, help="the router's endpoint")
    p.add_argument("--swarm", default="default", help="swarm name (key prefix)")
    _auth_args(p, user)


def _auth_args(p, user: str) -> None:
    p.add_argument("--auth", metavar="FILE", default=None,
                   help="this process's credential file (user:password; default $SWARM_AUTH; "
                   "swarm up writes them to RUN_DIR/credentials)")
    own = "agent-ID" if user == "agent" else user
    p.add_argument("--credentials", metavar="DIR", default=None,
                   help=f"a credentials folder (swarm credentials make, or a run's "
                   f"RUN_DIR/credentials): this process uses DIR/{own}, its own file, and "
                   f"needs no other" + ("; the agents started get DIR/agent-I each"
                                        if user == "launcher" else ""))
    p.set_defaults(auth_user=user)
    p.add_argument("--tls-ca", metavar="FILE", default=None,
                   help="TLS: the certificate authority to trust (endpoints tls/HOST:PORT)")
    p.add_argument("--tls-cert", metavar="FILE", default=None,
                   help="mutual TLS: this process's certificate (with --tls-key)")
    p.add_argument("--tls-key", metavar="FILE", default=None, help="mutual TLS: its key")


def _world_parser(sub) -> None:
    p = sub.add_parser("world", help="the world process: physics, sensing, impairment",
                       description="Run SCENARIO as the world of a distributed swarm: it "
                       "waits for agents.n agents to join, then runs to t_end and prints the "
                       "JSON result (as swarm sim --json).")
    p.add_argument("scenario", metavar="SCENARIO")
    _scenario_args(p)
    _bus_args(p, "world")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default=None,
                   help="clock mode (default: the scenario's runtime.clock)")
    p.add_argument("--speed", type=float, default=None, help="realtime: sim s per wall s")
    _rt_priority_arg(p, RT_PRIORITY)
    p.add_argument("--json-out", metavar="FILE", help="write the JSON result here, not stdout")
    p.add_argument("--paused", action="store_true",
                   help="start paused: sim time waits for a console's resume")
    add_sink_args(p)
    p.add_argument("--launched", action="store_true",
                   help="started by swarm up: its launcher signals the agents' processes "
                   "(kill, hang); without it a kill tells an agent to leave")
    p.add_argument("--id-limit", type=int, default=None, metavar="N",
                   help="with --auth: agent ids below N have credentials (an add beyond is "
                   "refused)")
    p.add_argument("--record", metavar="FILE", default=None,
                   help="write the flight record here (every tick, event and the result; "
                   "`swarm replay FILE`)")
    _key_arg(p)
    p.set_defaults(func=_world_main)


def _rt_priority(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 99:
        raise argparse.ArgumentTypeError(f"must be 0 (none) to 99, got {text!r}")
    return value


#: the SCHED_FIFO priority a realtime world asks for (world.process.realtime_priority):
#: above every ordinary process, below the kernel's threaded interrupts (50)
RT_PRIORITY = 10


def _rt_priority_arg(p, default: int | None) -> None:
    p.add_argument("--rt-priority", type=_rt_priority, default=default, metavar="P",
                   help="realtime: the world's clock and radio at SCHED_FIFO priority P, "
                   f"when permitted (default {RT_PRIORITY}; 0: ordinary priority)")


def _key_arg(p) -> None:
    p.add_argument("--mavlink-key", metavar="FILE", default=None,
                   help="MAVLink 2 signing: FILE holds a passphrase (its SHA-256 is the key) "
                   "or 64 hex digits; the UAVs sign and accept signed frames only")



def _view(args: argparse.Namespace, name: str) -> SwarmView | None:
    """The rerun view the --rerun/--rrd flags ask for (swarm.viewer.SwarmView), or None;
    rerun is loaded only when one is."""
    sinks = sinks_from_args(args)
    if not sinks.active:
        return None
    from swarm.viewer import SwarmView

    return SwarmView(sinks, name)


def _world_main(args: argparse.Namespace) -> int:
    from world.process import main

    sc = _load(args.scenario, args.overrides)
    return main(args, sc, _view(args, sc.name))  # the world sets the view up


def _agent_parser(sub) -> None:
    p = sub.add_parser("agent", help="one agent process",
                       description="One agent: joins the world, computes its own command "
                       "from what it senses, until the run ends or it is removed.")
    _bus_args(p, "agent")
    p.add_argument("--id", type=int, default=-1, help="requested agent id (default: any)")
    p.add_argument("--join-timeout", type=float, default=60.0,
                   help="give up when no world answers within this [s]")
    p.add_argument("--quiet", action="store_true", help="no log lines on stderr")
    p.add_argument("--floor", action="store_true",
                   help="a benchmark's baseline, not an agent: answer each sense message with "
                   "a zero command, reading only its tick (no decoding, no law)")
    p.set_defaults(func=_agent_main)


def _agent_main(args: argparse.Namespace) -> int:
    from agent.process import main

    return main(args)


def _supervise_parser(sub) -> None:
    p = sub.add_parser("supervise", help="a host's agents, started and owned by one process",
                       description="Start one agent process per id on this host and own "
                       "them: the world asks this supervisor for their kills, hangs and "
                       "continues (it signals only its own children); they die with it. "
                       "Runs until they have all ended.")
    _bus_args(p, "launcher")
    p.add_argument("--ids", required=True, metavar="IDS",
                   help="the agent ids to start: 0-9, 3,5,7 or a mix")
    p.add_argument("--run-dir", metavar="DIR", default=None,
                   help="the agents' logs (default runs/supervise-HOST-PID)")
    p.add_argument("--quiet", action="store_true", help="no log lines on stderr")
    p.set_defaults(func=_supervise_main)


def _supervise_main(args: argparse.Namespace) -> int:
    from swarm.host import main

    return main(args)


def _credentials_parser(sub) -> None:
    p = sub.add_parser("credentials", help="credentials for a swarm across hosts or in compose",
                       description="make DIR --agents N: a fresh password for the world, the "
                       "ground station, the launcher and agents 0..N-1, one file each (0600, "
                       "in a 0700 folder), the router's users dictionary and access-control "
                       "list. Give each host only the files its processes use: the router "
                       "DIR/users and DIR/acl.json, the world DIR/world, agent K DIR/agent-K.")
    p.add_argument("action", choices=("make",))
    p.add_argument("folder", metavar="DIR")
    p.add_argument("--agents", type=int, required=True, metavar="N",
                   help="agent ids 0..N-1 get credentials")
    p.add_argument("--swarm", default="default", help="swarm name (key prefix)")
    p.add_argument("--force", action="store_true", help="replace credentials already in DIR")
    p.set_defaults(func=_credentials_main)


def _credentials_main(args: argparse.Namespace) -> int:
    from swarm_protocol.access import USERS_FILE, make_credentials
    from swarm_protocol.keys import Keys

    folder = Path(args.folder)
    if args.agents < 1:
        raise ParameterError("--agents", f"{args.agents}: at least 1")
    if (folder / USERS_FILE).exists() and not args.force:
        raise ParameterError(args.folder, "already holds credentials (--force replaces "
                             "them, and every process must then be given the new ones)")
    made = make_credentials(folder, Keys(args.swarm), range(args.agents))
    print(f"swarm credentials: {len(made) - 2} users for swarm {args.swarm!r} in {folder}: "
          f"router --credentials (users, acl.json), world, gs, launcher, "
          f"agent-0..agent-{args.agents - 1}", file=sys.stderr)
    return 0


def _up_parser(sub) -> None:
    from swarm_protocol.keys import DEFAULT_ENDPOINT

    p = sub.add_parser("up", help="launch the distributed swarm (router, world, agents)",
                       description="Start a router, the world, one process per agent and, "
                       "on a terminal, the ground station's console with live telemetry; "
                       "run SCENARIO to t_end (or until quit), stop everything, print the "
                       "result. Without SCENARIO: the demo (double ring -> cluster -> ring "
                       "-> rotating ring, 20 agents, realtime).")
    p.add_argument("scenario", nargs="?", default=DEMO_SCENARIO, metavar="SCENARIO")
    _scenario_args(p)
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
    _rt_priority_arg(p, None)  # None: the world's default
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
    _key_arg(p)
    add_sink_args(p)
    p.set_defaults(func=_up_main)


def _replay_parser(sub) -> None:
    p = sub.add_parser("replay", help="play back a flight record",
                       description="Read a flight record (`swarm up` writes RUN_DIR/"
                       "flight.rec; `swarm world --record FILE`) up to its last whole frame: "
                       "its summary, the run's JSON contract, or its plot.")
    p.add_argument("record", metavar="RECORD")
    p.add_argument("--json", action="store_true", help="print the run's JSON contract")
    p.add_argument("--plot", metavar="FILE.png", help="draw the run (as swarm sim --plot)")
    add_sink_args(p)
    p.set_defaults(func=_replay_main)


def _replay_main(args: argparse.Namespace) -> int:
    from swarm.replay import replay_main

    return replay_main(args.record, args.json, args.plot, sinks_from_args(args))


def _gs_parser(sub) -> None:
    p = sub.add_parser("gs", help="the ground station: console, commands, missions",
                       description="The ground station on a running swarm. Without ACTION: "
                       "the interactive console (history, tab completion, inline help). "
                       "exec CMD...: run commands, exit 1 if one fails. mission FILE: send a "
                       "mission's commands (and wait until they have applied). bridge: only "
                       "the MAVLink bridge of a UAV swarm, until interrupted. view: only the "
                       "telemetry (--rerun, --rrd), until interrupted.")
    p.add_argument("action", nargs="?", choices=("exec", "mission", "bridge", "view"),
                   default=None)
    p.add_argument("rest", nargs="*", metavar="CMD|FILE")
    _bus_args(p, "gs")
    p.add_argument("--wait", type=float, default=None, metavar="S",
                   help="mission: wait up to S wall seconds until every step has applied")
    p.add_argument("--lead", type=float, default=1.0, metavar="S",
                   help="a formation without at= applies S sim seconds ahead (default 1)")
    p.add_argument("--history", metavar="FILE", default=None,
                   help="console history file (default ~/.swarm_gs_history)")
    p.add_argument("--up", action="store_true",
                   help="the console of a swarm up: quit (or Ctrl-C) stops the swarm")
    p.add_argument("--mavlink", metavar="URL", default=None,
                   help="also bridge the UAVs' MAVLink to this UDP link (udpout:HOST:PORT or "
                   "udpin:HOST:PORT; bridge: default udpout:127.0.0.1:14550)")
    _key_arg(p)
    add_sink_args(p)
    p.set_defaults(func=_gs_main)


def _gs_main(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ground_station.bridge import DEFAULT_URL, Bridge, BridgeConfig, parse_url
    from ground_station.core.mission import load_mission
    from ground_station.station import Station, StationError
    from swarm_protocol.mavlink import key_file
    from swarm_protocol.zenoh_bus import ZenohBus, auth_from_args

    if args.action in ("exec", "mission") and not args.rest:
        raise ParameterError(args.action, "give the command(s)" if args.action == "exec"
                             else "give the mission file")
    if args.action in ("bridge", "view") and args.rest:
        raise ParameterError(args.action, f"takes no arguments, got {args.rest[0]!r}")
    mission = load_mission(args.rest[0]) if args.action == "mission" else None
    key = key_file(args.mavlink_key)
    url = args.mavlink or (DEFAULT_URL if args.action == "bridge" else None)
    if url is not None:
        parse_url(url)
    view = _view(args, f"swarm {args.swarm} (ground station)")  # set up at the first status
    with ZenohBus(args.connect, auth=auth_from_args(args)) as bus:
        station = Station(bus, args.swarm, lead=args.lead, mavlink_key=key, view=view)
        bridge = None
        try:
            try:
                station.wait_world(1.0)
            except StationError:  # a swarm up may still be starting its agents
                print(f"swarm gs: waiting for the world on swarm {args.swarm!r} "
                      f"({args.connect})", file=sys.stderr, flush=True)
                station.wait_world(119.0)
            if url is not None:
                bridge = Bridge(bus, station, BridgeConfig(url, key))
            if args.action in ("bridge", "view"):  # until interrupted
                print(f"swarm gs {args.action}: on swarm {args.swarm!r} ({args.connect})",
                      file=sys.stderr, flush=True)
                with contextlib.suppress(KeyboardInterrupt):
                    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
                    while True:
                        time.sleep(1.0)
                return 0
            if args.action == "exec":
                ok = True
                for line in args.rest:
                    out = station.run(line)
                    print(out.text, flush=True)
                    ok = ok and out.ok
                    report = station.applies_later(out)
                    if report is not None:  # a formation in a running world: when it
                        rep = station.application(out.order, report)  # applied, and who
                        print(rep.text, flush=True)  # was late
                        ok = ok and rep.ok
                return 0 if ok else 1
            if mission is not None:
                out = station.run_mission(mission, wait=args.wait)
                print(out.text)
                return 0 if out.ok else 1
            from ground_station.console import run_console

            history = Path(args.history) if args.history else Path.home() / ".swarm_gs_history"
            return run_console(station, history, owner=args.up)
        finally:
            if bridge is not None:
                bridge.close()
            station.close()


def _up_main(args: argparse.Namespace) -> int:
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
    sc = _load(args.scenario, overrides)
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
                     mavlink=_up_mavlink(args.mavlink, sc), mavlink_key=args.mavlink_key,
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
            signal.signal(sig, _interrupt)  # so that every process started is stopped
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


def _interrupt(*_: object) -> None:
    raise KeyboardInterrupt


def _up_mavlink(url: str | None, sc) -> str | None:
    """`swarm up --mavlink`: a UAV swarm gets a bridge on the default link unless none."""
    from ground_station.bridge import DEFAULT_URL, parse_url

    if url == "none" or sc["dynamics"]["model"] != "uav":
        return None
    parse_url(url or DEFAULT_URL)
    return url or DEFAULT_URL


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm",
        description="Bifurcating-potential swarms: patterns that switch by one parameter.",
    )
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    _sim_parser(sub)
    _up_parser(sub)
    _router_parser(sub)
    _world_parser(sub)
    _agent_parser(sub)
    _supervise_parser(sub)
    _credentials_parser(sub)
    _gs_parser(sub)
    _replay_parser(sub)
    _bench_parser(sub)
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
