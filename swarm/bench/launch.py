"""``swarm bench launch``: the demo as a user launches it, and its faults, in one run.

* ``demo``: ``swarm up`` (router, world, one process per agent; headless) of the demo
  scenario with 30 agents, realtime at 20 Hz, for 30 s of sim time. Figures: commands
  lost, late and unanswered (all three 0 is the target), the sense -> command loop p50 /
  p99 against the control period (``loop_p99_vs_period``, < 1 keeps up), the injected
  delivery's error, and the wall time against sim time (``wall_vs_sim``, 1.0 is realtime:
  the baseline is the clock itself).
* ``faults``: the same launcher, lockstep, 12 agents of Fig. 4.14's ring with a fault from
  the scenario's fault schedule: a SIGSTOPped agent and how long its heartbeat had been
  silent when the world removed it (``runtime.heartbeat_timeout`` = 1 s is the floor:
  ``hang_detect_vs_floor``), and a router restart with ``down`` = 0.5 s and how long the
  world's outage lasted (the launcher's restart, the router's start and every client's
  reconnection: ``router_outage_vs_down``), and how many agents it lost (0 is right).
* ``launcher_kill``: ``swarm up`` with 30 agents, realtime, SIGKILLed once all have joined:
  how long until every process it started has ended (``launcher_kill_vs_limit`` against
  ``ORPHAN_LIMIT`` = 2 s; the kernel's parent-death signal, ``swarm.supervise``), and how
  many were left at the limit (0 is right).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import scenarios
from swarm.loader import find_scenario, load_scenario
from swarm.up import up_scenario

__all__ = ["bench_launch", "table"]


def bench_demo(n: int = 30, t_end: float = 30.0) -> dict[str, Any]:
    sc = load_scenario(find_scenario("demo", scenarios.folder()))
    keep = [c for c in sc["schedule"] if c["t"] < t_end]  # the changes within t_end
    sched = "schedule=[" + ", ".join(_toml(c) for c in keep) + "]"
    with tempfile.TemporaryDirectory() as tmp:
        out = up_scenario("demo", [f"agents.n={n}", f"t_end={t_end}", sched],
                          Path(tmp) / "run")
    rt = out["runtime"]
    period = 0.05
    loop = rt["loop_ms"] or {"p50": float("nan"), "p99": float("nan")}
    err = rt["delivery_error_ms"] or {"p50": float("nan"), "p99": float("nan")}
    return {"agents": n, "t_end": t_end, "clock": rt["clock"],
            "commands_lost": rt["commands_lost"], "late_commands": rt["late_commands"],
            "commands_unanswered": rt["commands_unanswered"],
            "commands_received": rt["commands_received"],
            "failsafe_ticks": rt["failsafe_ticks"], "collisions": out["metrics"]["collisions"],
            "loop_p50_ms": loop["p50"], "loop_p99_ms": loop["p99"],
            "loop_p99_vs_period": loop["p99"] / (1e3 * period),
            "delivery_error_p50_ms": err["p50"], "delivery_error_p99_ms": err["p99"],
            "wall_s": rt["wall_s"], "wall_vs_sim": rt["wall_s"] / t_end}


def _toml(change: dict) -> str:
    """A schedule entry as an inline TOML table ({t = 20.0, steering = {kind = ...}})."""
    def value(v):
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + "}"
        return json.dumps(v)
    return value(change)


_RING = ["agents.n=12", "t_end=12.0", "control.dt=0.04"]


def _event_t(out: dict, kind: str) -> list[dict]:
    return [e for e in out["events"] if e["event"] == kind and "agent" in e]


def bench_faults(ring: list[str] = _RING) -> dict[str, Any]:
    """Each fault once (at t = 4 s of a ring run, ``ring`` its overrides), from the
    scenario's fault schedule; the delays are the world's own measurements (the
    heartbeat silence it reports, the outage it held sim time for)."""
    res: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        out = up_scenario("fig4_14_ring", [*ring, 'faults=[{t = 4.0, ids = [3], how = "hang"}]'],
                          Path(tmp) / "hang")
        (fail,) = _event_t(out, "fail")
        silent = float(fail["text"].split("no heartbeat for ")[1].split(" s")[0])
        res["hang_detect_ms"] = 1e3 * silent
        res["hang_detect_vs_floor"] = silent / 1.0
        out = up_scenario("fig4_14_ring", [*ring, 'faults=[{t = 4.0, router = "restart", '
                                           'down = 0.5}]'], Path(tmp) / "router")
        (outage,) = out["runtime"]["outages"]
        res["router_outage_ms"] = 1e3 * outage
        res["router_outage_vs_down"] = outage / 0.5
        res["router_run_agents_lost"] = len(_event_t(out, "fail"))
    return res


#: [s wall] how soon every process of a run must end after its launcher's SIGKILL
ORPHAN_LIMIT = 2.0


def bench_launcher_kill(n: int = 12) -> dict[str, Any]:
    """`swarm up` (its own process, realtime, n agents) SIGKILLed once every agent has
    joined: how long until every process it started (router, world, agents) has ended
    (``launcher_kill_ms``, against ORPHAN_LIMIT), and how many were left at the limit."""
    from swarm.supervise import LAUNCHER_ENV, children, wait_gone
    from swarm.up import free_endpoint

    env = {k: v for k, v in os.environ.items() if k != LAUNCHER_ENV}
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "run" / "world.log"
        up = subprocess.Popen([sys.executable, "-m", "swarm", "up", "fig4_14_ring", "--headless",
                               "--set", f"agents.n={n}", "--set", "t_end=600", "--clock",
                               "realtime", "--connect", free_endpoint(), "--run-dir",
                               str(Path(tmp) / "run")], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 300.0
        while up.poll() is None and time.monotonic() < deadline and (
                not log.exists() or log.read_text(errors="replace").count("joined") < n):
            time.sleep(0.1)
        kids = children(up.pid)
        up.kill()
        t0 = time.monotonic()
        up.wait()
        left = wait_gone(kids, ORPHAN_LIMIT)
        gone_ms = 1e3 * (time.monotonic() - t0)
        for p in wait_gone(left, 30.0):  # the benchmark leaves nothing behind either
            os.kill(p, signal.SIGKILL)
    return {"processes": len(kids), "launcher_kill_ms": None if left else gone_ms,
            "launcher_kill_vs_limit": None if left else gone_ms / (1e3 * ORPHAN_LIMIT),
            "orphans_at_limit": len(left)}


def bench_launch(quick: bool = False) -> dict[str, Any]:
    out: dict[str, Any] = {"what": "launch"}
    out["demo"] = bench_demo(n=6 if quick else 30, t_end=3.0 if quick else 30.0)
    out["faults"] = bench_faults(["agents.n=6", "t_end=7.0", "control.dt=0.04"] if quick
                                 else _RING)
    out["launcher_kill"] = bench_launcher_kill(n=4 if quick else 30)
    return out


def table(result: dict) -> str:
    d, f, k = result["demo"], result["faults"], result["launcher_kill"]
    return "\n".join([
        f"demo, {d['agents']} agents, {d['clock']} 20 Hz, {d['t_end']:g} s: commands lost "
        f"{d['commands_lost']}, late {d['late_commands']}, unanswered "
        f"{d['commands_unanswered']} ({d['commands_received']} received); loop p50 / p99 "
        f"{d['loop_p50_ms']:.1f} / {d['loop_p99_ms']:.1f} ms ({d['loop_p99_vs_period']:.2f} "
        f"of the period); delivery error p50 / p99 {d['delivery_error_p50_ms']:.1f} / "
        f"{d['delivery_error_p99_ms']:.1f} ms; wall / sim {d['wall_vs_sim']:.3f}; "
        f"collisions {d['collisions']}",
        f"hung agent seen after {f['hang_detect_ms']:.0f} ms (heartbeat_timeout 1 s: "
        f"{f['hang_detect_vs_floor']:.2f}x); router down 0.5 s: outage {f['router_outage_ms']:.0f}"
        f" ms ({f['router_outage_vs_down']:.2f}x), agents lost {f['router_run_agents_lost']}",
        f"swarm up SIGKILLed: {k['processes']} processes, "
        + (f"all ended after {k['launcher_kill_ms']:.0f} ms" if k["launcher_kill_ms"]
           is not None else f"{k['orphans_at_limit']} left after {ORPHAN_LIMIT:g} s")])
