"""``swarm bench sim``: the batch simulator against the thesis's own method, in one run.

The baseline is what the thesis did (Section 1.6), written plainly: scipy's ``solve_ivp``
RK45 (the ode45 equivalent) over a numpy right-hand side with all-pairs repulsion by
broadcasting. Ours is the batch simulator's ``dopri5`` mode (the same Dormand-Prince pair,
the law from the compiled kernels). Both run the same swarm at the same tolerances, which
gives the same step sequence; each final state's error against a reference solution
(ours at rtol 1e-11) is reported, so the comparison is at matched final-state error.

The swarm: a bounded ring (Eq. 5.6, Ch = Cz = 1 N, radius N * 2 m / 2 pi so the spacing is
2 m at every N) of unit-mass agents, sigma = 1, Cr = 1, Lr = 0.5, all agents sensing
all (Z_r = inf, as the thesis assumed in chapter 4), from randn positions, for 5 s.

Figures per N: ``speedup_vs_ode45`` (wall-time ratio; ours with the repulsion cut at
Z_CUT = 12.2 m, where it is below 1e-10 N, the same system to within the tolerance, at
O(N): Section 5.2's point), ``speedup_vs_ode45_dense`` (ours all-pairs, as the baseline),
``realtime_factor`` (sim time / wall time, ours), ``error_ours``, ``error_ours_dense``,
``error_ode45`` [m] (max abs final-state error against the all-pairs reference).
And at N = 10,000 with a sensing radius (Table 5.1's bounded cluster at 10 Hz sampled
control, Z_r = 10 m): ``realtime_factor`` of the rk4 mode; and ``scenarios``: the
real-time factor of Tables 6.1, 6.3 and 7.3 as ``swarm sim`` runs them (metrics included).
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.integrate import solve_ivp

from agent.core.control import SecondOrder
from agent.core.pairwise import PairParams
from agent.core.steering import BoundedRing
from engine.sim import SimConfig, simulate
from swarm.bench.forces import numpy_broadcast_forces
from world.core.dynamics import PointMass, get_model

SIGMA, CR, LR, T_END = 1.0, 1.0, 0.5, 5.0


def _ring(n: int, seed: int = 0):
    r = n * 2.0 / (2 * math.pi)
    rng = np.random.default_rng(seed)
    pos = rng.standard_normal((n, 3)) * (0.5 * r)
    vel = rng.standard_normal((n, 3)) * 0.1
    return r, np.concatenate([pos, vel], axis=1)


def numpy_rhs(r: float):
    """The plain right-hand side: Eq. 5.6's gradient and all-pairs repulsion, numpy."""

    def rhs(t, y):
        x = y.reshape(-1, 6)
        p, v = x[:, :3], x[:, 3:]
        rho = np.hypot(p[:, 0], p[:, 1])
        s = rho - r
        du = s / np.sqrt(s * s + 1.0)  # Ch = 1
        with np.errstate(invalid="ignore", divide="ignore"):
            e = np.where(rho[:, None] > 0, p[:, :2] / rho[:, None], 0.0)
        f = np.zeros_like(p)
        f[:, :2] = -du[:, None] * e
        f[:, 2] = -p[:, 2] / np.sqrt(p[:, 2] ** 2 + 1.0)  # Cz = 1
        f += numpy_broadcast_forces(p, CR, LR)
        return np.concatenate([v, f - SIGMA * v], axis=1).ravel()

    return rhs


# Beyond Z_CUT the repulsion, (Cr/Lr) exp(-Z/Lr) < 1e-10 N, is below what the integration
# resolves: the same system to within the tolerance, at O(N) (Section 5.2's point). The
# final-state error of the run with it is measured against the all-pairs reference.
Z_CUT = LR * math.log(CR / LR / 1e-10)


def _ours(n: int, r: float, rtol: float, atol: float, x0: np.ndarray, Zr: float = math.inf):
    law = SecondOrder(BoundedRing(Ch=1.0, r=r, Cz=1.0), PairParams(Cr=CR, Lr=LR, Zr=Zr), SIGMA)
    cfg = SimConfig(law, get_model("point_mass"), PointMass(1.0), t_end=T_END,
                    method="dopri5", sample_dt=T_END, rtol=rtol, atol=atol)
    t0 = time.perf_counter()
    res = simulate(cfg, x0)
    return time.perf_counter() - t0, res.x_end, res.stats


def bench_sim(ns=(100, 300, 1_000), n_big: int = 10_000, rtol: float = 1e-6,
              atol: float = 1e-8, quick: bool = False) -> dict:
    out: dict = {"what": "sim", "rtol": rtol, "atol": atol, "t_end": T_END, "ring": {},
                 "sensing_radius": {}}
    for n in ns:
        r, x0 = _ring(n)
        _ours(min(n, 20), r, rtol, atol, x0[: min(n, 20)])  # compile outside the timing
        _ours(min(n, 20), r, rtol, atol, x0[: min(n, 20)], Z_CUT)
        _, ref, _ = _ours(n, r, 1e-11, 1e-12, x0)
        t_dense, x_dense, _ = _ours(n, r, rtol, atol, x0)
        t_ours, x_ours, stats = _ours(n, r, rtol, atol, x0, Z_CUT)
        t1 = time.perf_counter()
        sol = solve_ivp(numpy_rhs(r), (0.0, T_END), x0.ravel(), method="RK45", rtol=rtol,
                        atol=atol)
        t_base = time.perf_counter() - t1
        x_base = sol.y[:, -1].reshape(x0.shape)
        out["ring"][str(n)] = {
            "speedup_vs_ode45": t_base / t_ours,
            "speedup_vs_ode45_dense": t_base / t_dense,
            "realtime_factor": T_END / t_ours,
            "Zr": Z_CUT,
            "wall_s_ours": t_ours,
            "wall_s_ours_dense": t_dense,
            "wall_s_ode45": t_base,
            "error_ours": float(np.abs(x_ours - ref).max()),
            "error_ours_dense": float(np.abs(x_dense - ref).max()),
            "error_ode45": float(np.abs(x_base - ref).max()),
            "steps_ours": stats["steps"],
            "steps_ode45": int(sol.t.size - 1),
        }

    # N = 10,000 with a sensing radius: Table 5.1's cluster stage, sampled control at 10 Hz
    n = 2_000 if quick else n_big
    rng = np.random.default_rng(1)
    pos = rng.uniform(-1.0, 1.0, size=(n, 3)) * [3.5 * math.sqrt(n), 3.5 * math.sqrt(n), 0.0]
    x0 = np.concatenate([pos, np.zeros((n, 3))], axis=1)
    law = SecondOrder(BoundedRing(Ch=0.02, r=0.0, Cz=0.05), PairParams(Cr=1.0, Lr=1.0, Zr=10.0),
                      0.5)
    t_sim = 20.0 if quick else 60.0
    cfg = SimConfig(law, get_model("point_mass"), PointMass(10.0), t_end=t_sim, method="rk4",
                    dt=0.1, control_dt=0.1, sample_dt=t_sim)
    simulate(SimConfig(law, cfg.model, cfg.model_params, t_end=0.2, dt=0.1), x0[:50])
    t0 = time.perf_counter()
    simulate(cfg, x0)
    wall = time.perf_counter() - t0
    out["sensing_radius"][str(n)] = {"realtime_factor": t_sim / wall, "wall_s": wall,
                                     "sim_s": t_sim, "control_hz": 10.0, "Zr": 10.0}

    # the chapter 6-7 scenarios as `swarm sim` runs them (with every stage metric)
    import scenarios
    from engine.run import run_scenario
    from swarm.loader import load_scenario

    out["scenarios"] = {}
    for name in ("table6_1_leo", "table6_3_l2", "table7_3_uav"):
        sc = load_scenario(scenarios.folder() / f"{name}.toml",
                           ["t_end=300.0", "schedule=[]", "faults=[]"] if quick else [])
        t0 = time.perf_counter()
        run_scenario(sc)
        wall = time.perf_counter() - t0
        out["scenarios"][name] = {"realtime_factor": sc.t_end / wall, "wall_s": wall,
                                  "sim_s": sc.t_end, "n": sc["agents"]["n"]}
    return out


def table(result: dict) -> str:
    lines = ["| N | ours [s] | ours all-pairs [s] | ode45 (scipy RK45 + numpy) [s] | "
             "speed-up | speed-up all-pairs | real-time factor | final error ours / "
             "all-pairs / ode45 [m] |", "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for n, r in result["ring"].items():
        lines.append(f"| {int(n):,} | {r['wall_s_ours']:.3f} | {r['wall_s_ours_dense']:.3f} | "
                     f"{r['wall_s_ode45']:.2f} | {r['speedup_vs_ode45']:.1f}x | "
                     f"{r['speedup_vs_ode45_dense']:.1f}x | {r['realtime_factor']:.0f} | "
                     f"{r['error_ours']:.1e} / {r['error_ours_dense']:.1e} / "
                     f"{r['error_ode45']:.1e} |")
    for n, r in result["sensing_radius"].items():
        lines.append(f"| {int(n):,}, Z_r = 10 m, 10 Hz control | {r['wall_s']:.2f} | - | - | "
                     f"- | - | {r['realtime_factor']:.1f} | - |")
    for name, r in result.get("scenarios", {}).items():
        lines.append(f"| {name} ({r['n']} agents, {r['sim_s']:g} s) | {r['wall_s']:.2f} | - | "
                     f"- | - | - | {r['realtime_factor']:.0f} | - |")
    return "\n".join(lines)
