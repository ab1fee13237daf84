"""``swarm bench sim``: the batch simulator against the thesis's own method, in one run.

Whole commands, start-up included, as a user runs them:

* **ours**: ``swarm sim fig4_14_ring --set agents.n=N --set t_end=T --json`` (Fig. 4.14's
  ring, its random start, every pair sensing every other: Z_r = inf), the continuous law
  at the default tolerances;
* **the thesis's method**: ``python -m swarm.bench.thesis`` on the same scenario and
  tolerances (:mod:`swarm.bench.thesis`: scipy's RK45, ode45's pair, over a plain numpy
  right-hand side with all-pairs repulsion by broadcasting), whose integration alone is
  reported too.

Figures per N: the wall times (ours the median of three, on the threads
:func:`engine.sim.cpu_threads` gives, and again on one), ``speedup`` (the baseline's whole
command over ours; ``speedup_1thread`` over ours on one thread), ``speedup_vs_integration``
(the baseline's integration alone over our whole command), the final-position error of each
against a reference (ours at rtol 1e-10, atol 1e-12) [m]. Then a row with a sensing radius
(Z_r = Z_CUT, where the repulsion is below 1e-10 N), **start-up**: ``swarm sim`` of two
agents for 10 ms, against ``python -c "import numpy"`` (the floor any numpy command pays),
medians of seven, on a cached install (one run of each kind first, bytecode written whatever
PYTHONDONTWRITEBYTECODE says); 10,000 agents with a sensing radius under sampled control at
10 Hz (Table 5.1's bounded cluster, in process); and the chapter 6-7 scenarios as whole
``swarm sim`` commands, in real-time factors (medians of three).
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from agent.core.control import SecondOrder
from agent.core.pairwise import PairParams
from agent.core.steering import BoundedRing
from engine.sim import SimConfig, cpu_threads, simulate
from world.core.dynamics import PointMass, get_model

CR, LR = 1.0, 0.5  # Fig. 4.14's repulsion
# Beyond Z_CUT the repulsion, (Cr/Lr) exp(-Z/Lr) < 1e-10 N, is below what the integration
# resolves: the same system to within the tolerance
Z_CUT = LR * math.log(CR / LR / 1e-10)
SCENARIO = "fig4_14_ring"


def _swarm_cmd() -> list[str]:
    """The ``swarm`` command of this install (its console script, else python -m swarm)."""
    script = Path(sys.executable).with_name("swarm")
    return [str(script)] if script.exists() else [sys.executable, "-m", "swarm"]


def _timed(cmd: list[str]) -> tuple[float, str]:
    """(wall seconds, stdout) of a whole command."""
    env = {**os.environ, "RERUN": "off"}
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600,
                          check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.strip()[-400:]}")
    return wall, proc.stdout


def _sets(overrides: list[str]) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]


def _reference(overrides: list[str]) -> np.ndarray:
    """Final positions of the scenario by ours at rtol 1e-10, atol 1e-12 (in process)."""
    import scenarios
    from engine.run import run_scenario
    from swarm.loader import load_scenario

    sc = load_scenario(scenarios.folder() / f"{SCENARIO}.toml",
                       [*overrides, "integration.rtol=1e-10", "integration.atol=1e-12"])
    return np.asarray(run_scenario(sc).positions[-1])


def _row(n: int, t_end: float, zr: float = math.inf) -> dict:
    overrides = [f"agents.n={n}", f"t_end={t_end}", f"integration.sample_dt={t_end}"]
    if math.isfinite(zr):
        overrides.append(f"repulsion.Zr={zr}")
    runs = [_timed([*_swarm_cmd(), "sim", SCENARIO, "--json", *_sets(overrides)])
            for _ in range(3)]  # ours is the short one: a median against the machine's spells
    wall_ours = statistics.median(w for w, _ in runs)
    one = statistics.median(
        _timed([*_swarm_cmd(), "sim", SCENARIO, "--json",
                *_sets([*overrides, "integration.threads=1"])])[0] for _ in range(3))
    ours = json.loads(runs[0][1])
    row = {"n": n, "t_end": t_end, "Zr": zr, "wall_s_ours": wall_ours,
           "threads": cpu_threads(), "wall_s_ours_1thread": one,
           "steps_ours": ours["integration"]["steps"],
           "error_estimate_ours": ours["integration"]["error_estimate"]}
    ref = _reference(overrides)
    row["error_ours"] = float(np.abs(np.asarray(ours["final"]["positions"]) - ref).max())
    wall_base, out = _timed([sys.executable, "-m", "swarm.bench.thesis", SCENARIO,
                             *_sets(overrides)])
    base = json.loads(out)
    row.update({"wall_s_thesis": wall_base, "wall_s_thesis_integration": base["wall_s"],
                "nfev_thesis": base["nfev"],
                "error_thesis": float(np.abs(np.asarray(base["positions"]) - ref).max()),
                "speedup": wall_base / wall_ours, "speedup_1thread": wall_base / one,
                "speedup_vs_integration": base["wall_s"] / wall_ours,
                "realtime_factor": t_end / wall_ours})
    return row


def _cache_bytecode() -> None:
    """Run ``swarm sim`` once with bytecode writing on (whatever PYTHONDONTWRITEBYTECODE
    says), and each kind of run once (the numba kernels, the UAV's gains): every later
    command starts as it does for a cached install."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    for args in (["fig4_14_ring", "--set", "agents.n=2", "--set", "t_end=0.01"],
                 ["table7_3_uav", "--set", "t_end=1.0", "--set", "schedule=[]"],
                 ["table6_3_l2", "--set", "t_end=1.0", "--set", "schedule=[]", "--set",
                  "faults=[]"]):
        subprocess.run([*_swarm_cmd(), "sim", *args, "--json"], capture_output=True,
                       env={**env, "RERUN": "off"}, timeout=600, check=False)


def _startup(repeats: int = 7) -> dict:
    ours = [_timed([*_swarm_cmd(), "sim", SCENARIO, "--json", "--set", "agents.n=2",
                    "--set", "t_end=0.01"])[0] for _ in range(repeats)]
    floor = [_timed([sys.executable, "-c", "import numpy"])[0] for _ in range(repeats)]
    o, f = statistics.median(ours), statistics.median(floor)
    return {"wall_s": o, "numpy_import_s": f, "ratio_to_numpy_import": o / f}


def bench_sim(ns=(300, 1_000), n_big: int = 10_000, quick: bool = False) -> dict:
    """The figures of the module docstring (``quick``: N = 300 for 5 s only, smaller
    sensing-radius and scenario runs)."""
    out: dict = {"what": "sim", "scenario": SCENARIO, "ring": {}, "sensing_radius": {}}
    _cache_bytecode()
    out["startup"] = _startup(3 if quick else 7)
    plan = [(300, 5.0)] if quick else [(n, 30.0 if n <= 300 else 5.0) for n in ns]
    for n, t_end in plan:
        out["ring"][str(n)] = _row(n, t_end)
    n_cut, t_cut = plan[-1]
    out["ring"][f"{n_cut}, Z_r = {Z_CUT:.1f} m"] = _row(n_cut, t_cut, Z_CUT)

    # N = 10,000 with a sensing radius: Table 5.1's cluster stage, sampled control at 10 Hz
    n = 2_000 if quick else n_big
    rng = np.random.default_rng(1)
    pos = rng.uniform(-1.0, 1.0, size=(n, 3)) * [3.5 * math.sqrt(n), 3.5 * math.sqrt(n), 0.0]
    x0 = np.concatenate([pos, np.zeros((n, 3))], axis=1)
    law = SecondOrder(BoundedRing(Ch=0.02, r=0.0, Cz=0.05), PairParams(Cr=1.0, Lr=1.0, Zr=10.0),
                      0.5)
    t_sim = 20.0 if quick else 60.0
    cfg = SimConfig(law, get_model("point_mass"), PointMass(10.0), t_end=t_sim,
                    method="sampled", dt=0.1, control_dt=0.1, sample_dt=t_sim)
    simulate(SimConfig(law, cfg.model, cfg.model_params, t_end=0.2, method="sampled", dt=0.1),
             x0[:50])
    t0 = time.perf_counter()
    simulate(cfg, x0)
    wall = time.perf_counter() - t0
    out["sensing_radius"][str(n)] = {"realtime_factor": t_sim / wall, "wall_s": wall,
                                     "sim_s": t_sim, "control_hz": 10.0, "Zr": 10.0}

    # the chapter 6-7 scenarios as whole `swarm sim` commands (every stage metric)
    out["scenarios"] = {}
    for name in ("table6_1_leo", "table6_3_l2", "table7_3_uav"):
        extra = ["--set", "t_end=300.0", "--set", "schedule=[]"] if quick else []
        runs = [_timed([*_swarm_cmd(), "sim", name, "--json", *extra])
                for _ in range(1 if quick else 3)]
        wall = statistics.median(w for w, _ in runs)
        res = json.loads(runs[0][1])
        out["scenarios"][name] = {"realtime_factor": res["t_end"] / wall, "wall_s": wall,
                                  "sim_s": res["t_end"], "n": res["n"],
                                  "method": res["integration"]["method"]}
    return out


def table(result: dict) -> str:
    st = result["startup"]
    lines = [f"start-up (swarm sim, 2 agents, 10 ms): {st['wall_s']:.3f} s; python -c 'import "
             f"numpy': {st['numpy_import_s']:.3f} s ({st['ratio_to_numpy_import']:.2f}x)", "",
             "| N | t_end [s] | swarm sim [s] (threads) | thesis's method [s] (integration) "
             "| speed-up (vs integration) | one thread [s] (speed-up) | steps | final error "
             "ours / thesis [m] |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for key, r in result["ring"].items():
        lines.append(f"| {key} | {r['t_end']:g} | {r['wall_s_ours']:.2f} ({r['threads']}) | "
                     f"{r['wall_s_thesis']:.2f} ({r['wall_s_thesis_integration']:.2f}) | "
                     f"{r['speedup']:.1f}x ({r['speedup_vs_integration']:.1f}x) | "
                     f"{r['wall_s_ours_1thread']:.2f} ({r['speedup_1thread']:.1f}x) | "
                     f"{r['steps_ours']:,} | {r['error_ours']:.1e} / {r['error_thesis']:.1e} |")
    lines += ["", "| run | wall [s] | real-time factor |", "|---|---:|---:|"]
    for n, r in result["sensing_radius"].items():
        lines.append(f"| {int(n):,} agents, Z_r = 10 m, sampled at 10 Hz (in process) | "
                     f"{r['wall_s']:.2f} | {r['realtime_factor']:.1f} |")
    for name, r in result.get("scenarios", {}).items():
        lines.append(f"| swarm sim {name} ({r['n']} agents, {r['sim_s']:g} s, {r['method']}) | "
                     f"{r['wall_s']:.2f} | {r['realtime_factor']:,.0f} |")
    return "\n".join(lines)
