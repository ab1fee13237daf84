"""``swarm bench telemetry``: what live telemetry and the flight record cost a tick.

* ``ticks``: the tick time of the run the world executes (:func:`engine.run.run_scenario`:
  the law, the integration, the metrics, Table 5.1's bounded ring) at N = 100 and 1,000,
  with rerun telemetry off and on (:class:`swarm.viewer.SwarmView`, batched, to an .rrd
  file), in interleaved repeats; ``overhead`` = on / off - 1 of the medians (target
  <= 5 %). The distributed world adds the bus to every tick, so there the same logging is
  a smaller share; this is the stricter figure. ``world``: the distributed world's own
  tick (a lockstep `swarm up`, real processes) at N = 100, off and on.
* ``recorder``: the flight record's writer (:class:`swarm_protocol.record.RecordWriter`)
  appending N = 1,000 tick frames (states, positions, velocities, commands): MB/s,
  frames/s, and its cost per tick against the same run's tick time.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

import scenarios
from engine.run import run_scenario
from swarm.loader import find_scenario, load_scenario
from swarm.sinks import Sinks
from swarm_protocol.record import RecordWriter

SCENARIO = "table5_1_bounded"


def _scenario(n: int, t_end: float):
    # the same density at every N: Table 5.1's 10 m spread for its 20 agents
    spread = 10.0 * (n / 20) ** (1 / 3)
    return load_scenario(find_scenario(SCENARIO, scenarios.folder()),
                         [f"agents.n={n}", f"t_end={t_end}", "schedule=[]",
                          f"agents.spread={spread:.3f}"])


def bench_ticks(n: int, t_end: float = 20.0, repeats: int = 3, budget: float = 3.0
                ) -> dict[str, Any]:
    """At least ``repeats`` interleaved pairs of runs, more where one run is short: each
    side gets about ``budget`` wall seconds, so that a short tick is timed as well as a
    long one."""
    from swarm.viewer import SwarmView

    sc = _scenario(n, t_end)
    run_scenario(sc)  # warm: the kernels compile once
    t0 = time.perf_counter()
    run_scenario(sc)
    repeats = max(repeats, math.ceil(budget / max(time.perf_counter() - t0, 1e-3)))
    off, on = [], []
    with tempfile.TemporaryDirectory() as d:
        for k in range(repeats):
            t0 = time.perf_counter()
            res = run_scenario(sc)
            off.append(time.perf_counter() - t0)
            view = SwarmView(Sinks(rrd=str(Path(d) / f"{k}.rrd")), sc.name)
            t0 = time.perf_counter()
            run_scenario(sc, telemetry=view)
            view.close()  # the recording flushed is part of the cost
            on.append(time.perf_counter() - t0)
    ticks = round(t_end / (sc["control"]["dt"] or sc["integration"]["dt"]))
    a, b = float(np.median(off)), float(np.median(on))
    return {"n": n, "ticks": ticks, "tick_ms_off": 1e3 * a / ticks,
            "tick_ms_on": 1e3 * b / ticks, "overhead": b / a - 1.0,
            "samples": len(res.t), "repeats": repeats}


def bench_world(n: int = 100, t_end: float = 10.0, repeats: int = 2) -> dict[str, Any]:
    """The distributed world's own tick time (``runtime.wall_s`` / ticks of a lockstep
    `swarm up`, real processes) at N agents, telemetry off and then on."""
    from swarm.up import up_scenario

    out: dict[str, Any] = {"n": n}
    spread = 10.0 * (n / 20) ** (1 / 3)
    over = [f"agents.n={n}", f"t_end={t_end}", "schedule=[]", f"agents.spread={spread:.3f}",
            "runtime.join_timeout=900.0"]
    ms: dict[str, list[float]] = {"off": [], "on": []}
    with tempfile.TemporaryDirectory() as d:
        for k in range(repeats):  # interleaved: a slow spell of the machine hits both
            for name in ("off", "on"):
                sinks = Sinks(rrd=str(Path(d) / f"w{k}.rrd")) if name == "on" else None
                res = up_scenario(SCENARIO, over, Path(d) / f"{name}{k}", sinks=sinks)
                rt = res["runtime"]
                ms[name].append(1e3 * rt["wall_s"] / rt["ticks"])
    for name, v in ms.items():
        out[f"tick_ms_{name}"] = float(np.median(v))
        out[f"tick_ms_{name}_runs"] = v
    out["overhead"] = out["tick_ms_on"] / out["tick_ms_off"] - 1.0
    return out


def bench_recorder(n: int = 1000, frames: int = 2000, tick_ms: float | None = None
                   ) -> dict[str, Any]:
    rng = np.random.default_rng(1)
    x, u = rng.normal(size=(n, 6)), rng.normal(size=(n, 3))
    ids = np.arange(n)
    with tempfile.TemporaryDirectory() as d:
        w = RecordWriter(Path(d) / "bench.rec")
        t0 = time.perf_counter()
        for k in range(frames):
            w.append("tick", t=0.05 * k, tick=k, ids=ids, x=x, pos=x[:, :3], vel=x[:, 3:],
                     u=u, formation=0)
        w.close()
        dt = time.perf_counter() - t0
        size = w.bytes
    per_tick_ms = 1e3 * dt / frames
    out = {"n": n, "frames": frames, "mb_per_s": size / dt / 1e6, "frames_per_s": frames / dt,
           "ms_per_tick": per_tick_ms}
    if tick_ms:
        out["share_of_tick"] = per_tick_ms / tick_ms
    return out


def bench_telemetry(quick: bool = False) -> dict[str, Any]:
    out: dict[str, Any] = {"what": "telemetry"}
    ns = (100,) if quick else (100, 1000)
    out["ticks"] = [bench_ticks(n, t_end=5.0 if quick else 20.0, repeats=1 if quick else 3,
                                budget=0.0 if quick else 3.0)
                    for n in ns]
    out["overhead_max"] = max(t["overhead"] for t in out["ticks"])
    if not quick:
        out["world"] = bench_world(100)
    big = out["ticks"][-1]
    out["recorder"] = bench_recorder(n=big["n"], frames=200 if quick else 2000,
                                     tick_ms=big["tick_ms_off"])
    return out


def table(result: dict) -> str:
    rows = ["| agents | tick off [ms] | tick on [ms] | overhead |", "|---:|---:|---:|---:|"]
    for t in result["ticks"]:
        rows.append(f"| {t['n']} | {t['tick_ms_off']:.3f} | {t['tick_ms_on']:.3f} | "
                    f"{100 * t['overhead']:+.1f} % |")
    w = result.get("world")
    if w:
        rows.append(f"| {w['n']} (distributed world) | {w['tick_ms_off']:.3f} | "
                    f"{w['tick_ms_on']:.3f} | {100 * w['overhead']:+.1f} % |")
    r = result["recorder"]
    rows.append("")
    rows.append(f"recorder: {r['mb_per_s']:.0f} MB/s, {r['frames_per_s']:.0f} tick frames/s at "
                f"N = {r['n']} ({r['ms_per_tick']:.3f} ms a tick"
                + (f", {100 * r['share_of_tick']:.1f} % of the tick)" if "share_of_tick" in r
                   else ")"))
    return "\n".join(rows)
