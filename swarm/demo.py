"""The embedded default batch run: Fig. 4.14's ring (n = 50, mu = -5, r = 10 m).

Chapter 4's constants: Cr = 1, Lr = 0.5 m, sigma = 2, unit mass; random initial positions
and velocities (randn, seeded), as in Section 1.6. Scenario files replace this in the
batch-simulator issue; it stays as the no-argument default.
"""

from __future__ import annotations

import numpy as np

from agent.core.control import SecondOrder
from agent.core.guarantees import energy, equilibria
from agent.core.pairwise import PairParams
from agent.core.steering import PitchforkRing
from swarm.sim import SimConfig, simulate
from world.core.dynamics import PointMass, get_model
from world.core.neighbours import neighbours_within


def run_demo_ring(method: str = "rk4", n: int = 50, seed: int = 1, t_end: float = 30.0) -> dict:
    """Run the ring and return its summary (``text`` for people, the rest as figures)."""
    steering = PitchforkRing(mu=-5.0, r=10.0, alpha=1.0)
    pair = PairParams(Cr=1.0, Lr=0.5)
    law = SecondOrder(steering=steering, pair=pair, sigma=2.0)
    model = get_model("point_mass")
    cfg = SimConfig(law=law, model=model, model_params=PointMass(m=1.0), t_end=t_end,
                    method=method, dt=0.01, sample_dt=0.5)
    rng = np.random.default_rng(seed)
    x0 = model.make_state(rng.standard_normal((n, 3)) * 3.0, rng.standard_normal((n, 3)))
    res = simulate(cfg, x0)
    pos = res.positions()
    rho = np.hypot(pos[-1, :, 0], pos[-1, :, 1])
    predicted = [e.location for e in equilibria(steering) if e.stable]
    E = [energy(t, model.positions(x), model.velocities(x), 1.0, steering, pair)
         for t, x in zip(res.t, res.x, strict=True)]
    nb = neighbours_within(pos[-1], np.inf)
    d = np.linalg.norm(pos[-1][:, None, :] - pos[-1][None, :, :], axis=-1)
    d[np.diag_indices(n)] = np.inf
    summary = {
        "scenario": "fig4_14_ring (embedded default)",
        "n": n,
        "t_end": t_end,
        "method": method,
        "predicted_radius": predicted,
        "mean_radius": float(rho.mean()),
        "radius_std": float(rho.std()),
        "max_abs_z": float(np.abs(pos[-1, :, 2]).max()),
        "min_separation": float(d.min()),
        "energy_start": E[0],
        "energy_end": E[-1],
        "energy_nonincreasing": bool(np.all(np.diff(E) <= 1e-9 * max(1.0, abs(E[0])))),
        "neighbour_pairs": nb.n_pairs,
    }
    summary["text"] = (
        f"Fig. 4.14 ring, {n} agents, {method}, {t_end:g} s: mean radius "
        f"{summary['mean_radius']:.3f} m (predicted {predicted[0]:g} m, spread "
        f"{summary['radius_std']:.1e} m), |z| <= {summary['max_abs_z']:.1e} m, min separation "
        f"{summary['min_separation']:.2f} m, energy {E[0]:.1f} -> {E[-1]:.1f} J "
        f"({'non-increasing' if summary['energy_nonincreasing'] else 'NOT monotone'})"
    )
    return summary
