"""``swarm up SCENARIO``: the whole swarm on this machine, one OS process per role.

Starts a router (``swarm router``, listening on ``--connect``), the world (``swarm world``)
and one ``swarm agent --id k`` per agent, each a fresh interpreter (spawned with exec, never
forked from a process holding a zenoh session), each logging into the run folder
(``router.log``, ``world.log``, ``agent-<id>.log``), and, with a terminal, the ground
station's console attached to it (``swarm gs --up``: quit or Ctrl-C there stops the swarm).
It starts more agent processes when the world asks (a fault that adds agents), restarts the
router when the world asks (a fault: down for a while, then back on the same endpoint),
waits for the world to finish, and stops every process it started: SIGTERM, then SIGKILL
after a grace period, also on Ctrl-C, so nothing is left behind. The result is the world's
JSON, the same contract as ``swarm sim``.

A world that dies (a crash, injected or not) is reported in one line with what the agents
did: each goes failsafe when the world's liveliness token goes and, with
``runtime.world_lost = "exit"``, exits by itself after ``runtime.world_timeout``; the
launcher waits that long for them, stops the rest and exits non-zero. (The world is not
restarted from its flight record: a run that lost its world is over.)
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm.credentials import ROUTER_CONFIG, existing_credentials, make_credentials, write_private
from swarm.sinks import Sinks
from swarm.supervise import LAUNCHER_ENV
from swarm_protocol.access import ACL_FILE, USERS_FILE, acl, agent_user, read_credential
from swarm_protocol.bus import Inbox
from swarm_protocol.keys import DEFAULT_ENDPOINT, Keys
from swarm_protocol.messages import DecodeError, Restart, Signal, Spawn, Status, decode
from swarm_protocol.scenario import Scenario
from swarm_protocol.validate import RunFailure

__all__ = ["Launch", "Stopped", "UpError", "free_endpoint", "station_auth", "up",
           "up_scenario"]

GRACE = 3.0  # [s] between SIGTERM and SIGKILL
START_EVERY = 1.0  # [s wall] start-up progress lines come at most this often


class UpError(RunFailure):
    """The swarm could not run (a process failed); one line for the user."""


class Stopped(Exception):
    """The console quit (``code`` 0) or was interrupted (130) before the run's end."""

    def __init__(self, code: int, t: float | None):
        super().__init__(code, t)
        self.code, self.t = code, t


@dataclass
class Launch:
    """What `swarm up` starts (one typed config, built once by the CLI)."""

    scenario: Scenario  # loaded from source with overrides (the world loads the same)
    source: str  # the scenario name or path, as given
    overrides: list[str]
    run_dir: Path
    connect: str = DEFAULT_ENDPOINT
    swarm: str = "default"
    clock: str | None = None  # None: the scenario's runtime.clock
    speed: float | None = None
    router: bool = True  # start a router (else use the one at --connect)
    #: agents run at this niceness above the world and the router: on a loaded machine
    #: the radio's timing (the world delivering each packet when it falls due) goes first
    agent_nice: int = 5
    #: realtime: the world's SCHED_FIFO priority, when permitted (`swarm world
    #: --rt-priority`; 0: ordinary; None: the world's default)
    rt_priority: int | None = None
    env: dict[str, str] = field(default_factory=dict)
    #: a mission file: the world starts paused and a ground station (``swarm gs mission``)
    #: sends its commands, then resumes it
    mission: str | None = None
    paused: bool = False  # the world starts paused (a console resumes it)
    mavlink: str | None = None  # a UAV swarm's MAVLink bridge link (``swarm gs bridge``)
    mavlink_key: str | None = None  # the signing key's file (world and bridge)
    sinks: Sinks | None = None  # the world's live telemetry in rerun
    console: bool = False  # the ground station's console on this terminal
    #: user/password authentication and access control on the bus (swarm_protocol.access):
    #: credentials generated into RUN_DIR/credentials (0600) for every process
    auth: bool = True
    #: TLS on every link (certificates made for the run in RUN_DIR/tls; the endpoint's
    #: tcp/ becomes tls/); mtls: every client presents a certificate as well
    tls: bool = False
    mtls: bool = False
    credentials: Path | None = None  # the user's credentials folder (else made for the run)
    #: a benchmark's stand-in for `swarm agent`: every agent process is `python -m MODULE`
    #: with the agent's flags (None: swarm agent)
    agent_module: str | None = None


#: a Signal request's ``how`` as the signal the launcher sends
_SIGNALS = {"kill": signal.SIGKILL, "stop": signal.SIGSTOP, "cont": signal.SIGCONT}

RECORD = "flight.rec"  # the world's flight record in the run folder (`swarm replay`)


def free_endpoint() -> str:
    """A TCP endpoint on 127.0.0.1 whose port is free now (for runs side by side)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def up_scenario(source: str, overrides: list[str], run_dir: Path, on_start: Any = None,
                **options: Any) -> dict[str, Any]:
    """Load a scenario (a name from scenarios/ or a path) and run it with `swarm up`;
    ``options`` are Launch's (connect defaults to a free port)."""
    import scenarios
    from swarm.loader import find_scenario, load_scenario

    sc = load_scenario(find_scenario(source, scenarios.folder()), list(overrides))
    options.setdefault("connect", free_endpoint())
    return up(Launch(sc, source, list(overrides), run_dir, **options), on_start=on_start)


def _cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "swarm", *args]


class Processes:
    """The processes of one run, stopped together."""

    def __init__(self, run_dir: Path, env: dict[str, str]):
        self.run_dir = run_dir
        # every process started here dies with this one, SIGKILL included (swarm.supervise)
        self.env = {**os.environ, **env, LAUNCHER_ENV: str(os.getpid())}
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str], append: bool = False) -> subprocess.Popen:
        log = open(self.run_dir / f"{name}.log", "ab" if append else "wb")
        p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             env=self.env, start_new_session=True)
        log.close()  # the child holds its own descriptor
        self.procs[name] = p
        return p

    def attach(self, name: str, argv: list[str]) -> subprocess.Popen:
        """A process on this terminal (the console): its stdin, stdout and process group."""
        p = subprocess.Popen(argv, env=self.env)
        self.procs[name] = p
        return p

    def signal(self, names: list[str], sig: int) -> None:
        """A signal to those of ``names`` this launcher started that still run."""
        for name in names:
            p = self.procs.get(name)
            if p is not None and p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    p.send_signal(sig)

    def kill(self, name: str) -> None:
        """SIGKILL (a crash, not a stop) and reap."""
        p = self.procs.get(name)
        if p is not None and p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                p.kill()
            p.wait()

    def stop(self, names: list[str] | None = None) -> None:
        """SIGTERM, then SIGKILL whatever is left after GRACE seconds; reap everything."""
        chosen = [self.procs[n] for n in (names or list(self.procs)) if n in self.procs]
        for p in chosen:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + GRACE
        for p in chosen:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(max(0.0, deadline - time.monotonic()))
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    p.kill()
                p.wait()

    def tail(self, name: str, lines: int = 1) -> str:
        try:
            text = (self.run_dir / f"{name}.log").read_text(errors="replace").strip()
        except OSError:
            return ""
        return " | ".join(text.splitlines()[-lines:])


def up(cfg: Launch, on_start: Any = None) -> dict[str, Any]:
    """Run the swarm to t_end and return the world's JSON (raises UpError)."""
    from swarm_protocol.zenoh_bus import Auth, ZenohBus, open_router, router_config

    cfg.run_dir.mkdir(parents=True, exist_ok=True)
    procs = Processes(cfg.run_dir, cfg.env)
    tty = None
    result_path = cfg.run_dir / "result.json"
    with contextlib.suppress(FileNotFoundError):
        result_path.unlink()
    sets = [a for o in cfg.overrides for a in ("--set", o)]
    n = cfg.scenario["agents"]["n"]
    common = ["--connect", cfg.connect, "--swarm", cfg.swarm]
    creds = _credentials(cfg) if cfg.auth else None
    tls: list[str] = []  # every client's TLS flags
    router_tls: list[str] = []
    if cfg.tls or cfg.mtls:
        from swarm.certs import make_certs

        certs = make_certs(cfg.run_dir / "tls")
        cfg = dataclasses.replace(cfg, connect=cfg.connect.replace("tcp/", "tls/", 1))
        tls = ["--tls-ca", str(certs["ca"])]
        if cfg.mtls:
            tls += ["--tls-cert", str(certs["client"]), "--tls-key", str(certs["client_key"])]
        router_tls = ["--tls-ca", str(certs["ca"]), "--tls-cert", str(certs["router"]),
                      "--tls-key", str(certs["router_key"])] + (["--mtls"] if cfg.mtls else [])
    common = ["--connect", cfg.connect, "--swarm", cfg.swarm, *tls]

    def auth(user: str) -> list[str]:
        return ["--auth", str(creds[user])] if creds else []

    try:
        if cfg.router:
            # the router's port must be free: find out here, with one clear error
            probe = open_router(cfg.connect, auth=_tls(router_tls))
            probe.close()
            # the router runs from a configuration file, as zenohd would (compose.yaml)
            router_auth = _tls(router_tls)
            if creds:
                router_auth = dataclasses.replace(
                    router_auth or Auth(), users=str(creds[USERS_FILE]),
                    acl=json.loads(Path(creds["acl"]).read_text()))
            router_file = cfg.run_dir / ROUTER_CONFIG
            write_private(router_file, router_config(cfg.connect, auth=router_auth))
            router_argv = _cmd("router", "--config", str(router_file))
            procs.start("router", router_argv)
        own = Auth(read_credential(creds["launcher"]) if creds else None,
                   **_tls_fields(tls)) if creds or tls else None
        with ZenohBus(cfg.connect, retry=10.0, auth=own) as bus:
            inbox = Inbox()
            keys = Keys(cfg.swarm)
            bus.subscribe(keys.spawn, inbox)
            bus.subscribe(keys.restart, inbox)
            bus.subscribe(keys.signal, inbox)
            bus.subscribe(keys.status, inbox)  # the sim time, for a one-line report
            t_sim: float | None = None
            world_args = ["world", cfg.source, *sets, *common, "--json-out", str(result_path),
                          "--record", str(cfg.run_dir / RECORD), "--launched"]
            if cfg.clock:
                world_args += ["--clock", cfg.clock]
            if cfg.speed is not None:
                world_args += ["--speed", str(cfg.speed)]
            if cfg.rt_priority is not None:
                world_args += ["--rt-priority", str(cfg.rt_priority)]
            if cfg.mission or cfg.paused:
                world_args += ["--paused"]
            key = ["--mavlink-key", cfg.mavlink_key] if cfg.mavlink_key else []
            world_args += key + (cfg.sinks.argv() if cfg.sinks is not None else [])
            if creds:
                world_args += [*auth("world"), "--id-limit", str(creds["limit"])]
            world = procs.start("world", _cmd(*world_args))
            gs = None
            if cfg.mission:
                gs = procs.start("gs", _cmd("gs", "mission", cfg.mission, *common, *key,
                                            *auth("gs")))
            if cfg.mavlink:
                procs.start("bridge", _cmd("gs", "bridge", "--mavlink", cfg.mavlink, *common,
                                           *key, *auth("gs")))
            agent = ["nice", "-n", str(cfg.agent_nice)] if cfg.agent_nice else []

            def start_agent(a: int) -> None:
                program = ([sys.executable, "-m", cfg.agent_module] if cfg.agent_module
                           else _cmd("agent"))
                procs.start(f"agent-{a}", agent + program + [*common, "--id", str(a),
                                                             *auth(agent_user(a))])

            for i in range(n):
                start_agent(i)
            console = None
            start = _StartUp(n)
            _say(f"started the world and {n} agent processes; waiting for the world (it "
                 "loads its compiled kernels: seconds, more on a first launch)")
            if on_start is not None:
                on_start(procs)
            router_due: float | None = None  # [s monotonic] a restarted router starts
            while world.poll() is None:
                if gs is not None and gs.poll() not in (None, 0):
                    raise UpError(f"the mission failed (exit {gs.returncode}): "
                                  f"{procs.tail('gs', 2)} (logs in {cfg.run_dir})")
                if console is not None and console.poll() is not None:
                    raise Stopped(console.returncode, t_sim)
                if router_due is not None and time.monotonic() >= router_due:
                    router_due = None
                    procs.start("router", router_argv, append=True)
                item = inbox.get(0.1)
                if item is None:
                    continue
                try:
                    msg = decode(item[1], (Spawn, Restart, Status, Signal))
                except DecodeError:
                    continue
                if isinstance(msg, Status):
                    t_sim = msg.t
                    if start.heard(msg) and cfg.console and console is None:
                        tty = _terminal()  # the swarm is up: the console, on this terminal
                        console = procs.attach("console", _cmd("gs", *common, *key, "--up",
                                                               *auth("gs")))
                    continue
                if isinstance(msg, Signal):  # the processes it started, by their real PIDs
                    procs.signal([f"agent-{a}" for a in msg.ids.tolist()], _SIGNALS[msg.how])
                    continue
                if isinstance(msg, Restart):
                    if cfg.router and msg.role == "router":
                        procs.kill("router")  # a crash, then back after msg.down
                        router_due = time.monotonic() + msg.down
                    continue
                for a in msg.ids.tolist():
                    if creds is None or agent_user(a) in creds:
                        start_agent(a)
        if world.returncode != 0:
            raise UpError(_world_lost(cfg, procs, world.returncode))
        if gs is not None and gs.wait(30.0) != 0:
            raise UpError(f"the mission failed (exit {gs.returncode}): {procs.tail('gs')} "
                          f"(logs in {cfg.run_dir})")
        try:
            return json.loads(result_path.read_text())
        except (OSError, ValueError) as exc:
            raise UpError(f"the world left no result in {result_path}: {exc}") from None
    finally:
        procs.stop(["console"])
        if cfg.console:
            _restore(tty)
        others = [k for k in procs.procs if k != "router"]
        procs.stop(others)
        procs.stop(["router"])


def _say(line: str) -> None:
    print(f"swarm up: {line}", file=sys.stderr, flush=True)


class _StartUp:
    """The start-up, told from the world's status: a line when the world first answers,
    one as agents get ready (at most each START_EVERY wall seconds), one when all are
    and the world runs (or holds, paused). :meth:`heard` is True once, then."""

    def __init__(self, n: int):
        self.n, self.t0 = n, time.monotonic()
        self.world = self.done = False
        self.ready, self.said = -1, -math.inf

    def heard(self, st: Status) -> bool:
        if self.done:
            return False
        now = time.monotonic()
        if not self.world:
            self.world = True
            _say(f"the world answered after {now - self.t0:.1f} s; waiting for "
                 f"{self.n} agents to join")
        fleet = st.fleet.get("agents", [])
        ready = sum(1 for a in fleet if a[1] != "joining")
        if ready >= self.n and not st.context.get("starting"):
            self.done = True
            _say(f"{ready} agents joined after {now - self.t0:.1f} s; the world "
                 + (f"is paused at t = {st.t:g} s" if st.paused else
                    f"runs, t = {st.t:.2f} s"))
            return True
        if ready != self.ready and now - self.said >= START_EVERY:
            self.ready, self.said = ready, now
            _say(f"{ready} of {self.n} agents ready")
        return False


def station_auth(run_dir: Path) -> Any:
    """The ground station's credentials of the run in ``run_dir`` as a bus Auth (None
    when the run has none: --no-auth), for another client of that run (a bench, a test)."""
    path = run_dir / "credentials" / "gs"
    if not path.exists():
        return None
    from swarm_protocol.zenoh_bus import Auth

    return Auth(read_credential(path))


def _tls_fields(flags: list[str]) -> dict[str, Any]:
    """--tls-ca/--tls-cert/--tls-key flags as Auth's fields."""
    f = dict(zip(flags[::2], flags[1::2], strict=False))
    return {"ca": f.get("--tls-ca"), "cert": f.get("--tls-cert"), "key": f.get("--tls-key"),
            "mtls": "--tls-cert" in f}


def _tls(router_flags: list[str]) -> Any:
    from swarm_protocol.zenoh_bus import Auth

    if not router_flags:
        return None
    flags = [x for x in router_flags if x != "--mtls"]
    return Auth(**{**_tls_fields(flags), "mtls": "--mtls" in router_flags})


def _credentials(cfg: Launch) -> dict[str, Any]:
    """Fresh credentials for this run in RUN_DIR/credentials: the world, the ground
    station, the launcher, and agent-K for every id the run may use (its agents, those its
    fault schedule adds, and room for as many again, at least 32, for the console's
    add); the router's dictionary and access-control list."""
    sc = cfg.scenario
    n = sc["agents"]["n"]
    added = sum(f["add"] for f in sc["faults"] if f["add"] is not None)
    if cfg.credentials is not None:  # the user's own
        files, ids = existing_credentials(cfg.credentials)
        if len(ids) < n + added:
            raise UpError(f"--credentials {cfg.credentials}: credentials for {len(ids)} "
                          f"agents; the run needs {n + added}")
        out: dict[str, Any] = dict(files)
        limit = len(ids)
        out["acl"] = cfg.run_dir / ACL_FILE  # the list for this run's swarm name
        out["acl"].write_text(json.dumps(acl(Keys(cfg.swarm), range(limit))))
    else:
        if not cfg.router:
            raise UpError("--no-router: the router has its own credentials; give them "
                          "(--credentials DIR, as made by `swarm credentials make`) or "
                          "--no-auth if it has none")
        limit = n + added + max(32, n)
        out = dict(make_credentials(cfg.run_dir / "credentials", Keys(cfg.swarm),
                                    range(limit)))
    out["limit"] = limit
    return out


def _terminal() -> Any:
    """This terminal's settings (the console puts it in raw mode; a killed console could
    leave it so)."""
    try:
        import termios

        return termios.tcgetattr(sys.stdin.fileno())
    except (ImportError, OSError, ValueError):
        return None


def _restore(tty: Any) -> None:
    if tty is not None:
        import termios

        with contextlib.suppress(OSError, ValueError):
            termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, tty)


def _world_lost(cfg: Launch, procs: Processes, code: int) -> str:
    """The world died: wait for the agents to do what runtime.world_lost says (exit
    after world_timeout), then one line on what happened."""
    rt = cfg.scenario["runtime"]
    agents = {k: p for k, p in procs.procs.items() if k.startswith("agent-")}
    if rt["world_lost"] == "exit":
        deadline = time.monotonic() + rt["world_timeout"] + GRACE
        while time.monotonic() < deadline and any(p.poll() is None for p in agents.values()):
            time.sleep(0.1)
    failsafe = sum(1 for k in agents if "liveliness token went" in procs.tail(k, 5))
    exited = sum(1 for p in agents.values() if p.poll() is not None)
    how = (f"was killed by {signal.Signals(-code).name}" if code < 0
           else f"stopped (exit {code}: {procs.tail('world')})")
    return (f"the world {how}; {failsafe} of {len(agents)} agents "
            f"went failsafe, {exited} exited by themselves (runtime.world_lost = "
            f"{rt['world_lost']!r}); logs in {cfg.run_dir}")
