"""The thesis's own method, as a command: ode45 over a plain numpy right-hand side.

``python -m swarm.bench.thesis SCENARIO [--set KEY=VALUE ...] [--rtol R --atol A]`` runs a
second-order point-mass scenario (chapter 4's, e.g. ``fig4_14_ring``) the way Section 1.6
describes: the swarm's equations as one first-order ODE, integrated by scipy's
``solve_ivp`` RK45 (the Dormand-Prince pair of Matlab's ode45), with the right-hand side
written plainly in numpy: the steering term's force (the scenario's, vectorised over the
agents), every pair's repulsion by broadcasting (:func:`swarm.bench.forces.numpy_broadcast_forces`,
the sensing radius applied), the damping. From the scenario's own initial state (same seed),
to its t_end. Prints one JSON object: the final positions, the number of right-hand side
evaluations and the integration's own wall time (``wall_s``, start-up excluded).

It is ``swarm bench sim``'s baseline: the same scenario and tolerance as ``swarm sim``, run
as a whole command beside it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m swarm.bench.thesis",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("scenario")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)

    import numpy as np
    from scipy.integrate import solve_ivp

    import scenarios
    from agent.core.build import build_law
    from swarm.bench.forces import numpy_broadcast_forces
    from swarm.loader import find_scenario, load_scenario
    from swarm_protocol.scenario import stages
    from world.core.build import build_model, initial_state

    sc = load_scenario(find_scenario(args.scenario, scenarios.folder()), args.overrides)
    if sc["dynamics"]["model"] != "point_mass" or len(stages(sc)) != 1 or sc["faults"]:
        print(f"swarm.bench.thesis: {sc.name}: a one-stage point-mass scenario without faults "
              "is needed", file=sys.stderr)
        return 2
    model, params = build_model(sc["dynamics"])
    law = build_law(model.name, stages(sc)[0].tables)
    pair = law.pair
    if pair.has_attraction or pair.has_alignment:
        print(f"swarm.bench.thesis: {sc.name}: repulsion only", file=sys.stderr)
        return 2
    n = sc["agents"]["n"]
    x0 = initial_state(sc["agents"], model, n, np.random.default_rng(sc["agents"]["seed"]),
                       params)
    m, sigma, steering = params.m, law.sigma, law.steering

    def rhs(t, y):
        x = y.reshape(n, 6)
        p, v = x[:, :3], x[:, 3:]
        f = steering.force(t, p) + numpy_broadcast_forces(p, pair.Cr, pair.Lr, pair.Zr)
        return np.concatenate([v, (f - sigma * v) / m], axis=1).ravel()

    integ = sc["integration"]
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, sc.t_end), x0.ravel(), method="RK45", rtol=integ["rtol"],
                    atol=integ["atol"])
    wall = time.perf_counter() - t0
    x_end = sol.y[:, -1].reshape(n, 6)
    print(json.dumps({"scenario": sc.name, "n": n, "t_end": sc.t_end, "rtol": integ["rtol"],
                      "atol": integ["atol"], "nfev": int(sol.nfev), "wall_s": wall,
                      "positions": x_end[:, :3].tolist()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
