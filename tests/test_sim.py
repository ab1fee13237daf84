"""The batch simulator's integration modes.

* dopri5 (the law inside the right-hand side) agrees with scipy's solve_ivp (RK45,
  rtol 1e-11) on a small scenario to 1e-6 m;
* the sampled mode converges to it as the control period shrinks (first order in dt: a
  held command is a different system, off by O(dt)), and its error estimate (the hold's
  summed local deviation) is first order too and above that difference;
* the per-agent arithmetic: a sampled step computed agent by agent from neighbour lists,
  as the distributed runtime does, equals the batch step exactly.
"""

import numpy as np
from scipy.integrate import solve_ivp

import scenarios
from agent.core.build import build_law
from agent.core.control import agent_command, swarm_command
from engine.run import run_scenario
from swarm.loader import load_scenario
from swarm_protocol.scenario import stages
from world.core.build import build_model, initial_state
from world.core.integrate import rk4_step
from world.core.neighbours import neighbours_within

SMALL = ["agents.n=6", "t_end=4.0", "integration.sample_dt=1.0"]


def _setup(name, overrides=SMALL):
    sc = load_scenario(scenarios.folder() / f"{name}.toml", list(overrides))
    model, params = build_model(sc["dynamics"])
    law = build_law(model.name, stages(sc)[0].tables)
    x0 = initial_state(sc["agents"], model, sc["agents"]["n"],
                       np.random.default_rng(sc["agents"]["seed"]))
    return sc, model, params, law, x0


def test_dopri5_agrees_with_solve_ivp():
    sc, model, params, law, x0 = _setup("fig4_14_ring", [*SMALL, "integration.method=dopri5",
                                                         "integration.rtol=1e-11",
                                                         "integration.atol=1e-12"])

    def rhs(t, y):
        x = y.reshape(x0.shape)
        u = swarm_command(law, t, model.positions(x), model.velocities(x))
        return model.f(t, x, u, params).ravel()

    ref = solve_ivp(rhs, (0.0, 4.0), x0.ravel(), method="RK45", rtol=1e-11, atol=1e-12)
    ours = run_scenario(sc)
    np.testing.assert_allclose(ours.final_state.ravel(), ref.y[:, -1], atol=1e-6)


def test_sampled_control_converges_at_first_order():
    ref = run_scenario(load_scenario(scenarios.folder() / "fig4_14_ring.toml",
                                     [*SMALL, "integration.method=dopri5",
                                      "integration.rtol=1e-11", "integration.atol=1e-12"]))
    errs, estimates = [], []
    for dt in (0.004, 0.002, 0.001):
        r = run_scenario(load_scenario(scenarios.folder() / "fig4_14_ring.toml",
                                       [*SMALL, f"integration.dt={dt}",
                                        'integration.method="sampled"']))
        assert r.integration["method"] == "sampled"
        errs.append(np.abs(r.final_state - ref.final_state).max())
        estimates.append(r.integration["error_estimate"])
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    np.testing.assert_allclose(rates, 1.0, atol=0.15)
    # the estimate halves with dt too; it sums the local deviations, which the damped law
    # then contracts, so here it is above the true difference (by about 40)
    np.testing.assert_allclose(np.log2(np.array(estimates[:-1]) / np.array(estimates[1:])),
                               1.0, atol=0.15)
    assert all(e < est < 100 * e for e, est in zip(errs, estimates, strict=True))


def test_sampled_step_agent_by_agent_equals_the_batch_step():
    """One control tick of Table 5.1's bounded swarm (finite Z_r): every agent's command from
    its own neighbour list, then the same RK4 step, equals the batch exactly."""
    _, model, params, law, x0 = _setup("table5_1_bounded", ())
    pos, vel = model.positions(x0), model.velocities(x0)
    nb = neighbours_within(pos, law.pair.Zr)
    u_batch = swarm_command(law, 0.0, pos, vel, nb)
    u_agents = np.stack([agent_command(law, 0.0, i, pos[i], vel[i], nb.of(i), pos[nb.of(i)],
                                       vel[nb.of(i)]) for i in range(len(pos))])
    np.testing.assert_array_equal(u_agents, u_batch)
    np.testing.assert_array_equal(rk4_step(model.f, 0.0, x0, u_agents, params, 0.05),
                                  rk4_step(model.f, 0.0, x0, u_batch, params, 0.05))
