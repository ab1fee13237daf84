"""The batch simulator's default: the thesis's continuous law, and what its metrics see.

* Against an independent high-accuracy solution: the thesis's equations written here in
  numpy (Eq. 3.29's pitchfork ring, Eq. 3.53's Hopf field, Eqs. 4.18-4.19's rotating ring,
  Eq. 2.26's repulsion by broadcasting) integrated by scipy's DOP853 at rtol 1e-10: the
  default run (rtol 1e-6) within 1e-4 m, and within ten times its own error estimate;
  at rtol 1e-10 within 1e-7 m.
* The rotating ring's angular momentum H_z (Eq. 4.21: central pair forces, an axisymmetric
  potential, no damping) conserved to 1e-6 of its size at the default tolerances.
* A close approach between two output samples (and between two of the integrator's
  steps' ends) is found, and counted as a collision.
* The continuous law's compiled pair pass agrees with the bit-exact kernels to rounding.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import scenarios
from agent.core.control import SecondOrder
from agent.core.pairwise import PairParams, pair_energy_swarm, pair_force_dense, pair_force_swarm
from agent.core.steering import Zero
from engine.approach import closest_approach
from engine.run import run_scenario
from engine.sim import SimConfig, simulate
from swarm.loader import load_scenario
from world.core.build import build_model, initial_state
from world.core.dynamics import PointMass, get_model


def _scenario(name, overrides=()):
    return load_scenario(scenarios.folder() / f"{name}.toml", list(overrides))


def _pairs(p, v, Cr, Lr, Co=0.0, Lo=1.0):
    """Eqs. 2.26 and 4.19 over every pair, numpy broadcasting: (N, 3)."""
    d = p[:, None, :] - p[None, :, :]
    r = np.sqrt((d * d).sum(-1))
    np.fill_diagonal(r, np.inf)
    w = Cr / Lr * np.exp(-r / Lr) / r
    if Co:
        dv = v[:, None, :] - v[None, :, :]
        w = w - Co * np.exp(-r / Lo) * (dv * d).sum(-1) / (r * r)
    return (w[..., None] * d).sum(1)


def _pitchfork(p, mu, r, alpha):
    """-grad of Eq. 3.29, U = -mu/2 (rho - r)^2 + (rho - r)^4 / 4 + alpha z^2 / 2."""
    rho = np.hypot(p[:, 0], p[:, 1])
    s = rho - r
    dU = -mu * s + s**3
    f = np.zeros_like(p)
    f[:, 0], f[:, 1] = -dU * p[:, 0] / rho, -dU * p[:, 1] / rho
    f[:, 2] = -alpha * p[:, 2]
    return f


def _hopf(p, mu, alpha):
    """Eq. 3.53."""
    X, Y = p[:, 0], p[:, 1]
    rho2 = X * X + Y * Y
    return np.column_stack([mu * X + Y - X * rho2, -X + mu * Y - Y * rho2, -alpha * p[:, 2]])


def _reference(name, overrides):
    """(scenario, final state) from the equations above by DOP853 at rtol 1e-10."""
    sc = _scenario(name, overrides)
    model, params = build_model(sc["dynamics"])
    n = sc["agents"]["n"]
    x0 = initial_state(sc["agents"], model, n, np.random.default_rng(sc["agents"]["seed"]),
                       params)
    st, rep, ali = sc["steering"], sc["repulsion"], sc["alignment"]
    if name == "fig4_22_hopf_ring":
        def rhs(t, y):
            p = y.reshape(n, 3)
            return (_hopf(p, st["mu"], st["alpha"]) + _pairs(p, None, rep["Cr"], rep["Lr"])
                    ).ravel()
    else:
        sigma, m = sc["dynamics"]["sigma"], sc["dynamics"]["m"]

        def rhs(t, y):
            x = y.reshape(n, 6)
            p, v = x[:, :3], x[:, 3:]
            f = (_pitchfork(p, st["mu"], st["r"], st["alpha"])
                 + _pairs(p, v, rep["Cr"], rep["Lr"], ali["Co"], ali["Lo"]) - sigma * v)
            return np.concatenate([v, f / m], axis=1).ravel()

    sol = solve_ivp(rhs, (0.0, sc.t_end), x0.ravel(), method="DOP853", rtol=1e-10,
                    atol=1e-12)
    return sc, sol.y[:, -1].reshape(x0.shape)


CASES = [("fig4_14_ring", ["agents.n=12", "t_end=20.0"]),
         ("fig4_22_hopf_ring", ["t_end=20.0"]),
         ("fig4_28_rotating_ring", ["t_end=30.0"])]


@pytest.mark.parametrize(("name", "overrides"), CASES)
def test_the_default_is_the_continuous_law_to_its_tolerance(name, overrides):
    sc, ref = _reference(name, overrides)
    assert sc["integration"]["method"] == "dopri5"
    r = run_scenario(sc)
    err = float(np.abs(r.final_state - ref).max())
    assert r.integration["method"] == "dopri5" and r.integration["rtol"] == 1e-6
    assert err < 1e-4, err
    assert err < 10 * r.integration["error_estimate"], (err, r.integration)
    tight = run_scenario(_scenario(name, [*overrides, "integration.rtol=1e-10",
                                          "integration.atol=1e-12"]))
    assert float(np.abs(tight.final_state - ref).max()) < 1e-7


def test_the_rotating_ring_keeps_its_angular_momentum():
    """Eq. 4.21: H_z = sum m (x v_y - y v_x) is a constant of Eq. 4.18's motion (sigma = 0)."""
    sc = _scenario("fig4_28_rotating_ring")
    assert sc["dynamics"]["sigma"] == 0.0
    r = run_scenario(sc)
    m = sc["dynamics"]["m"]
    H = np.array([m * (x[:, 0] * x[:, 4] - x[:, 1] * x[:, 3]).sum() for x in r.states])
    assert abs(H[0]) > 1.0  # randn velocities: the ring turns
    assert np.abs(H - H[0]).max() < 1e-6 * abs(H[0]), np.abs(H - H[0]).max() / abs(H[0])


def _passing_pair(sample_dt):
    """Two free agents (no steering, no pair force, no damping) passing 2.7 cm apart at
    t = 1.3 s, seen by a run sampled every sample_dt."""
    law = SecondOrder(Zero(), PairParams(Cr=0.0, Lr=1.0), 0.0)
    cfg = SimConfig(law, get_model("point_mass"), PointMass(1.0), t_end=3.0,
                    sample_dt=sample_dt, d_collision=0.05)
    x0 = np.array([[-1.3, 0.0135, 0.0, 1.0, 0.0, 0.0], [1.3, -0.0135, 0.0, -1.0, 0.0, 0.0]])
    steps = []
    res = simulate(cfg, x0, watch=steps.append)
    return res, steps


def test_a_close_approach_between_samples_is_found():
    res, steps = _passing_pair(sample_dt=1.0)
    sampled = min(float(np.linalg.norm(x[0, :3] - x[1, :3])) for x in res.x)
    assert sampled > 0.5  # the samples (t = 0, 1, 2, 3 s) all miss it
    closest = min(steps, key=lambda s: s.min_separation)
    assert closest.min_separation == pytest.approx(0.027, abs=1e-9)
    assert closest.t_min == pytest.approx(1.3, abs=1e-6)
    assert any(s.close.tolist() == [[0, 1]] for s in steps)
    # the steps themselves are longer than the pass: their ends miss it too
    ends = [float(np.linalg.norm(s.x[0, :3] - s.x[1, :3])) for s in steps]
    assert min(ends) > 0.1, min(ends)


def test_the_stage_metrics_count_a_collision_between_samples(tmp_path):
    """Through a scenario: two agents set to pass 2.7 cm apart (d_collision 5 cm) between
    output samples 2 s apart."""
    path = tmp_path / "pass.toml"
    path.write_text('''title = "two agents passing"
reproduces = "-"
t_end = 4.0
[agents]
n = 2
init = "given"
positions = [[-1.3, 0.0135, 0.0], [1.3, -0.0135, 0.0]]
velocities = [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]
[dynamics]
model = "point_mass"
m = 1.0
sigma = 0.0
[steering]
kind = "none"
[repulsion]
Cr = 0.0
Lr = 1.0
[safety]
d_collision = 0.05
[integration]
sample_dt = 2.0
''')
    r = run_scenario(load_scenario(path, []))
    s = r.stages[0]
    assert s["min_separation"] == pytest.approx(0.027, abs=1e-9)
    assert s["collisions"] == 1
    sampled = load_scenario(path, ['integration.method="sampled"', "integration.dt=0.5"])
    assert run_scenario(sampled).stages[0]["min_separation"] > 0.3  # ticks 0.5 s apart miss it


def test_closest_approach_on_a_curved_path():
    """A quartic path: Newton's minimum against a fine grid of the same polynomial."""
    rng = np.random.default_rng(3)
    p0 = rng.standard_normal((6, 3))
    C = 0.3 * rng.standard_normal((4, 6, 3))
    th = np.linspace(0.0, 1.0, 400_001)
    paths = p0[None] + sum(th[:, None, None] ** (k + 1) * C[k][None] for k in range(4))
    d = np.linalg.norm(paths[:, :, None, :] - paths[:, None, :, :], axis=-1)
    d[:, np.arange(6), np.arange(6)] = np.inf
    truth = d.min()
    a = closest_approach(p0, C, float(d[0].min()), float(d[-1].min()), 0.0)
    assert a.min_separation == pytest.approx(truth, abs=1e-9)
    assert a.theta == pytest.approx(th[np.unravel_index(np.argmin(d), d.shape)[0]], abs=1e-4)


@pytest.mark.parametrize("n", [2, 7, 300])
def test_the_compiled_pair_pass_agrees_with_the_exact_kernels(n):
    rng = np.random.default_rng(n)
    pos, vel = rng.standard_normal((n, 3)) * 4, rng.standard_normal((n, 3))
    for params in (PairParams(1.0, 0.5), PairParams(2.0, 1.0, Zr=3.0, Ca=0.5, La=2.0, Co=0.3,
                                                     Lo=1.5)):
        f, sep, u = pair_force_dense(pos, vel, params)
        exact = pair_force_swarm(pos, vel, params)
        np.testing.assert_allclose(f, exact, rtol=0, atol=1e-14 * max(1.0, np.abs(exact).max()))
        d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)[np.triu_indices(n, 1)]
        assert sep == pytest.approx(d.min(), rel=1e-15)
        assert u == pytest.approx(pair_energy_swarm(pos, params), rel=1e-13, abs=1e-300)


_MIXED = PairParams(2.0, 1.0, Ca=0.5, La=2.0, Co=0.3, Lo=1.5)


@pytest.mark.parametrize("n", [127, 128, 129, 301])
def test_the_pair_pass_gives_the_same_bits_on_any_number_of_threads(n):
    """From 128 agents the pass is cut into ranges that threads share: the sums are the same
    for one thread and for eight, and still agree with the exact kernels."""
    rng = np.random.default_rng(n)
    pos, vel = rng.standard_normal((n, 3)) * 4, rng.standard_normal((n, 3))
    for params in (PairParams(1.0, 0.5), _MIXED):
        runs = [pair_force_dense(pos, vel, params, threads) for threads in (1, 2, 3, 8)]
        for f, sep, u in runs[1:]:
            assert f.tobytes() == runs[0][0].tobytes()
            assert (sep, u) == runs[0][1:]
        exact = pair_force_swarm(pos, vel, params)
        np.testing.assert_allclose(runs[0][0], exact, rtol=0,
                                   atol=1e-14 * max(1.0, np.abs(exact).max()))


def test_callers_on_several_threads_each_get_their_own_swarm():
    """Python threads calling the pass at once (one has the workers, the others run every
    range themselves): each result is its own swarm's."""
    import threading

    rng = np.random.default_rng(5)
    swarms = [rng.standard_normal((200 + 17 * k, 3)) * 3 for k in range(6)]
    vels = [rng.standard_normal(p.shape) for p in swarms]
    want = [pair_force_dense(p, v, _MIXED, 1)[0] for p, v in zip(swarms, vels, strict=True)]
    got, errors = [None] * 6, []

    def run(k):
        try:
            for _ in range(20):
                got[k] = pair_force_dense(swarms[k], vels[k], _MIXED, 2)[0]
                assert got[k].tobytes() == want[k].tobytes()
        except AssertionError as exc:
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(k,)) for k in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors and all(not t.is_alive() for t in threads)


def test_a_forked_child_starts_its_own_workers(tmp_path):
    """The workers are threads, which a fork does not copy: a child that uses the pass after
    its parent did starts its own, a real thread, and gets the same bits."""
    script = tmp_path / "fork.py"
    script.write_text("""
import os, sys
import numpy as np
import _agent_dense
from agent.core.pairwise import PairParams, pair_force_dense
pos = np.random.default_rng(1).standard_normal((400, 3))
want = pair_force_dense(pos, None, PairParams(1.0, 0.5), 2)[0]
assert _agent_dense.workers() == 1
pid = os.fork()
if pid == 0:
    before = (_agent_dense.workers(), len(os.listdir("/proc/self/task")))
    got = pair_force_dense(pos, None, PairParams(1.0, 0.5), 2)[0]
    after = (_agent_dense.workers(), len(os.listdir("/proc/self/task")))
    print(before, after, file=sys.stderr)
    if got.tobytes() != want.tobytes():
        os._exit(3)
    os._exit(0 if before[0] == 0 and after == (1, before[1] + 1) else 4)
_, status = os.waitpid(pid, 0)
sys.exit(os.waitstatus_to_exitcode(status))
""")
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, str(script)], timeout=120, capture_output=True,
                          text=True, cwd=Path(__file__).resolve().parent.parent)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_a_scenario_is_the_same_on_one_thread_and_two():
    runs = [run_scenario(_scenario("fig4_14_ring", ["agents.n=150", "t_end=3",
                                                      f"integration.threads={k}"]))
            for k in (1, 2)]
    assert runs[0].final_state.tobytes() == runs[1].final_state.tobytes()
    assert runs[0].to_json() == runs[1].to_json()


@pytest.mark.parametrize("value, why", [("0", "must be >= 1, got 0"),
                                        ('"two"', "must be a whole number, got 'two'"),
                                        ("1.5", "must be a whole number, got 1.5")])
def test_a_bad_thread_count_is_named(value, why):
    from swarm_protocol.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=f"integration.threads: {why}"):
        _scenario("fig4_14_ring", [f"integration.threads={value}"])


def test_rk4_is_a_renamed_mode_with_a_clear_error():
    from swarm_protocol.scenario import ScenarioError

    with pytest.raises(ScenarioError, match='"rk4" is now called "sampled"'):
        _scenario("fig4_14_ring", ['integration.method="rk4"'])


def test_a_distributed_run_is_sampled_whatever_the_file_says():
    from engine.run import run_method

    sc = _scenario("fig4_14_ring")
    assert sc["integration"]["method"] == "dopri5"
    assert run_method(sc, distributed=True) == "sampled"
    assert run_method(sc, distributed=False) == "dopri5"
    assert math.isfinite(sc["integration"]["dt"])
