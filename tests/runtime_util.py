"""Helpers for the distributed-runtime tests: a world and agents in threads over the
in-memory bus (fast, in addition to the real thing), and ``swarm up`` with real processes
and a real zenoh router on 127.0.0.1, driven at given sim times."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

import scenarios
from agent.process import AgentConfig
from agent.process import run as run_agent
from engine.run import run_scenario
from swarm.bench.floor import FloorAgent
from swarm.loader import load_scenario
from swarm.up import Processes, _cmd, up_scenario
from swarm_protocol.bus import Inbox, MemoryBus
from swarm_protocol.keys import Keys
from swarm_protocol.messages import DecodeError, Event, Telemetry, decode
from world.process import WorldConfig, result_json
from world.process import run as run_world


def scenario(name, overrides=()):
    return load_scenario(scenarios.folder() / f"{name}.toml", list(overrides))


def batch_json(name, overrides=()):
    """The batch reference of a distributed run: the sampled mode (a distributed run is
    sampled control, engine.run.run_method)."""
    return run_scenario(scenario(name, [*overrides, 'integration.method="sampled"'])).to_json()


def in_memory(name, overrides=(), clock="lockstep", floor=False, hub=None, **world_options):
    """(result JSON, world) of a distributed run over MemoryBus, agents as threads
    (``floor``: the benchmark's floor agents, swarm.bench.floor; ``hub``: the bus, for a
    test that listens too); ``world_options`` are WorldConfig's."""
    sc = scenario(name, overrides)
    hub = MemoryBus() if hub is None else hub
    threads = [threading.Thread(target=run_agent, daemon=True,
                                args=(AgentConfig(requested_id=i, quiet=True), hub.peer()),
                                kwargs={"kind": FloorAgent if floor else None})
               for i in range(sc["agents"]["n"])]
    for th in threads:
        th.start()
    res, world = run_world(WorldConfig(sc, clock=clock, quiet=True, **world_options),
                           hub.peer())
    for th in threads:
        th.join(10.0)
    return result_json(res, world), world


def rel_diff(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.abs(a - b).max() / max(np.abs(a).max(), 1e-300))


class Driver:
    """Watches a running swarm's telemetry and events from the test (its own zenoh client)
    and runs actions when sim time passes given marks: ``at(t, fn(procs, driver))``."""

    def __init__(self, endpoint: str, swarm: str = "default", gs: Path | None = None):
        self.endpoint, self.keys, self.gs = endpoint, Keys(swarm), gs
        self.actions: list[tuple[float, object]] = []
        self.events: list[tuple[float, Event]] = []  # (wall time received, event)
        self.t = 0.0
        self.procs: Processes | None = None
        self.stop = threading.Event()
        self.thread: threading.Thread | None = None
        self.errors: list[BaseException] = []

    def at(self, t: float, fn) -> Driver:
        self.actions.append((t, fn))
        self.actions.sort(key=lambda a: a[0])
        return self

    def auth(self):
        """The ground station's credentials of the run being driven (access control on),
        else None."""
        from swarm_protocol.access import read_credential
        from swarm_protocol.zenoh_bus import Auth

        path = self.gs or (self.procs.run_dir / "credentials" / "gs" if self.procs is not None
                           else None)
        if path is not None and path.exists():
            return Auth(read_credential(path))
        return None

    def start_agent(self, name: str, *extra: str) -> None:
        self.procs.start(name, _cmd("agent", "--connect", self.endpoint, *extra))

    def _loop(self) -> None:
        import time

        from swarm_protocol.zenoh_bus import ZenohBus

        try:
            with ZenohBus(self.endpoint, retry=20.0, auth=self.auth()) as bus:
                inbox = Inbox()
                bus.subscribe(self.keys.telemetry, inbox)
                bus.subscribe(self.keys.event, inbox)
                while not self.stop.is_set():
                    item = inbox.get(0.05)
                    if item is None:
                        continue
                    try:
                        msg = decode(item[1], (Telemetry, Event))
                    except DecodeError:
                        continue
                    if isinstance(msg, Event):
                        self.events.append((time.monotonic(), msg))
                        continue
                    self.t = msg.t
                    while self.actions and self.actions[0][0] <= self.t:
                        _, fn = self.actions.pop(0)
                        fn(self.procs, self)
        except BaseException as exc:  # surfaced by the test
            self.errors.append(exc)

    def on_start(self, procs: Processes) -> None:
        self.procs = procs
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def done(self) -> None:
        self.stop.set()
        if self.thread is not None:
            self.thread.join(10.0)
        assert not self.errors, self.errors


def gs_auth(tmp_path: Path) -> list[str]:
    """--auth for a `swarm gs` on the run in tmp_path/run (access control on), else []."""
    path = tmp_path / "run" / "credentials" / "gs"
    return ["--auth", str(path)] if path.exists() else []


def gs_bus_auth(tmp_path: Path):
    """The same credentials for a bus opened in the test itself (None: no access control)."""
    from swarm_protocol.access import read_credential
    from swarm_protocol.zenoh_bus import Auth

    path = tmp_path / "run" / "credentials" / "gs"
    return Auth(read_credential(path)) if path.exists() else None


def swarm_up(name, overrides, tmp_path: Path, driver: Driver | None = None, clock=None,
             speed=None, **launch):
    """Run `swarm up` (real processes) and return its JSON (``launch``: more of Launch's
    fields)."""
    options = {"connect": driver.endpoint} if driver else {}
    options.update(launch)
    on_start = options.pop("on_start", driver.on_start if driver else None)
    try:
        return up_scenario(name, list(overrides), tmp_path / "run", on_start=on_start,
                           clock=clock, speed=speed, **options)
    finally:
        if driver is not None:
            driver.done()
