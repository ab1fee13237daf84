"""``swarm up SCENARIO``: the whole swarm on this machine, one OS process per role.

Starts a router (``swarm router``, listening on ``--connect``), the world (``swarm world``)
and one ``swarm agent --id k`` per agent, each a fresh interpreter (spawned with exec, never
forked from a process holding a zenoh session), each logging into the run folder
(``router.log``, ``world.log``, ``agent-<id>.log``). It starts more agent processes when
the world asks (a fault that adds agents), waits for the world to finish, and stops every
process it started: SIGTERM, then SIGKILL after a grace period, also on Ctrl-C, so nothing
is left behind. The result is the world's JSON, the same contract as ``swarm sim``.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm.sinks import Sinks
from swarm_protocol.bus import Inbox
from swarm_protocol.keys import DEFAULT_ENDPOINT, Keys
from swarm_protocol.messages import DecodeError, Spawn, decode
from swarm_protocol.scenario import Scenario
from swarm_protocol.validate import RunFailure

__all__ = ["Launch", "UpError", "free_endpoint", "up", "up_scenario"]

GRACE = 3.0  # [s] between SIGTERM and SIGKILL


class UpError(RunFailure):
    """The swarm could not run (a process failed); one line for the user."""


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
    env: dict[str, str] = field(default_factory=dict)
    #: a mission file: the world starts paused and a ground station (``swarm gs mission``)
    #: sends its commands, then resumes it
    mission: str | None = None
    paused: bool = False  # the world starts paused (a console resumes it)
    mavlink: str | None = None  # a UAV swarm's MAVLink bridge link (``swarm gs bridge``)
    mavlink_key: str | None = None  # the signing key's file (world and bridge)
    sinks: Sinks | None = None  # the world's live telemetry in rerun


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
    from swarm_protocol.scenario import find_scenario, load_scenario

    sc = load_scenario(find_scenario(source, scenarios.folder()), list(overrides))
    options.setdefault("connect", free_endpoint())
    return up(Launch(sc, source, list(overrides), run_dir, **options), on_start=on_start)


def _cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "swarm", *args]


class Processes:
    """The processes of one run, stopped together."""

    def __init__(self, run_dir: Path, env: dict[str, str]):
        self.run_dir = run_dir
        self.env = {**os.environ, **env}
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        log = open(self.run_dir / f"{name}.log", "wb")
        p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             env=self.env, start_new_session=True)
        log.close()  # the child holds its own descriptor
        self.procs[name] = p
        return p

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
    from swarm_protocol.zenoh_bus import ZenohBus, open_router

    cfg.run_dir.mkdir(parents=True, exist_ok=True)
    procs = Processes(cfg.run_dir, cfg.env)
    result_path = cfg.run_dir / "result.json"
    with contextlib.suppress(FileNotFoundError):
        result_path.unlink()
    sets = [a for o in cfg.overrides for a in ("--set", o)]
    n = cfg.scenario["agents"]["n"]
    common = ["--connect", cfg.connect, "--swarm", cfg.swarm]
    try:
        if cfg.router:
            # the router's port must be free: find out here, with one clear error
            probe = open_router(cfg.connect)
            probe.close()
            procs.start("router", _cmd("router", "--listen", cfg.connect))
        with ZenohBus(cfg.connect, retry=10.0) as bus:
            inbox = Inbox()
            keys = Keys(cfg.swarm)
            bus.subscribe(keys.spawn, inbox)
            world_args = ["world", cfg.source, *sets, *common, "--json-out", str(result_path),
                          "--record", str(cfg.run_dir / RECORD)]
            if cfg.clock:
                world_args += ["--clock", cfg.clock]
            if cfg.speed is not None:
                world_args += ["--speed", str(cfg.speed)]
            if cfg.mission or cfg.paused:
                world_args += ["--paused"]
            key = ["--mavlink-key", cfg.mavlink_key] if cfg.mavlink_key else []
            world_args += key + (cfg.sinks.argv() if cfg.sinks is not None else [])
            world = procs.start("world", _cmd(*world_args))
            gs = None
            if cfg.mission:
                gs = procs.start("gs", _cmd("gs", "mission", cfg.mission, *common, *key))
            if cfg.mavlink:
                procs.start("bridge", _cmd("gs", "bridge", "--mavlink", cfg.mavlink, *common,
                                           *key))
            agent = ["nice", "-n", str(cfg.agent_nice)] if cfg.agent_nice else []
            for i in range(n):
                procs.start(f"agent-{i}", agent + _cmd("agent", *common, "--id", str(i)))
            if on_start is not None:
                on_start(procs)
            while world.poll() is None:
                if gs is not None and gs.poll() not in (None, 0):
                    raise UpError(f"the mission failed (exit {gs.returncode}): "
                                  f"{procs.tail('gs', 2)} (logs in {cfg.run_dir})")
                item = inbox.get(0.1)
                if item is None:
                    continue
                try:
                    spawn = decode(item[1], Spawn)
                except DecodeError:
                    continue
                for a in spawn.ids.tolist():
                    procs.start(f"agent-{a}", agent + _cmd("agent", *common, "--id", str(a)))
        if world.returncode != 0:
            raise UpError(f"the world stopped (exit {world.returncode}): "
                          f"{procs.tail('world')} (logs in {cfg.run_dir})")
        if gs is not None and gs.wait(30.0) != 0:
            raise UpError(f"the mission failed (exit {gs.returncode}): {procs.tail('gs')} "
                          f"(logs in {cfg.run_dir})")
        try:
            return json.loads(result_path.read_text())
        except (OSError, ValueError) as exc:
            raise UpError(f"the world left no result in {result_path}: {exc}") from None
    finally:
        others = [k for k in procs.procs if k != "router"]
        procs.stop(others)
        procs.stop(["router"])
