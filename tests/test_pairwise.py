"""Pairwise terms, neighbour search and the single-agent form of the law.

* neighbour search equals brute force exactly (pairs at exactly Z_r included);
* repulsion with Z_r = inf equals the all-pairs sum (an independent numpy double loop,
  to 1e-12 relative: the summation order differs);
* with a finite Z_r the neighbour-list kernel equals the dense kernel with the cut-off
  exactly, and the numpy masked sum to 1e-12;
* pair forces are -grad of the pair energy of Eq. 3.52 (finite difference, 1e-6);
* one agent's command from its neighbour list equals its row of the whole-swarm command
  exactly, for every law.
"""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agent.core.control import (
    FirstOrder,
    SecondOrder,
    SpeedHeading,
    agent_command,
    swarm_command,
)
from agent.core.pairwise import PairParams, pair_energy_swarm, pair_force_agent, pair_force_swarm
from agent.core.steering import BoundedRing, Hopf, PitchforkRing
from swarm.bench.forces import numpy_broadcast_forces
from swarm_protocol.validate import ParameterError
from tests.fd import gradient_fd
from world.core.neighbours import closest_pair, neighbours_within


def brute_neighbours(pos, Zr):
    """Reference: all j != i with dx*dx + dy*dy + dz*dz <= Zr*Zr, ascending."""
    n = pos.shape[0]
    out = []
    for i in range(n):
        dx = pos[i, 0] - pos[:, 0]
        dy = pos[i, 1] - pos[:, 1]
        dz = pos[i, 2] - pos[:, 2]
        d2 = dx * dx + dy * dy + dz * dz
        js = np.nonzero(d2 <= Zr * Zr)[0]
        out.append(js[js != i])
    return out


def reference_pair_forces(pos, vel, p: PairParams):
    """Independent double loop over Eqs. 2.26, 3.5, 4.19 with the cut-off of 5.17."""
    n = pos.shape[0]
    f = np.zeros((n, 3))
    for i in range(n):
        for j in range(n):
            xij = pos[i] - pos[j]
            d = math.sqrt(float(xij @ xij))
            if i == j or d == 0 or d * d > p.Zr * p.Zr:
                continue
            e = xij / d
            f[i] += (p.Cr / p.Lr * math.exp(-d / p.Lr) - p.Ca / p.La * math.exp(-d / p.La)) * e
            vij = vel[i] - vel[j]
            f[i] -= p.Co * float(vij @ e) * math.exp(-d / p.Lo) * e
    return f


swarm_pos = st.integers(2, 40).flatmap(
    lambda n: arrays(np.float64, (n, 3), elements=st.floats(-6.0, 6.0))
)
pair_params = st.builds(
    PairParams,
    Cr=st.floats(0.0, 5.0), Lr=st.floats(0.1, 3.0),
    Zr=st.one_of(st.just(math.inf), st.floats(0.3, 8.0)),
    Ca=st.one_of(st.just(0.0), st.floats(0.0, 3.0)), La=st.floats(0.5, 4.0),
    Co=st.one_of(st.just(0.0), st.floats(0.0, 5.0)), Lo=st.floats(0.5, 2.0),
)


@given(swarm_pos, st.floats(0.1, 10.0))
def test_neighbour_search_equals_brute_force(pos, Zr):
    nb = neighbours_within(pos, Zr)
    ref = brute_neighbours(pos, Zr)
    assert nb.indptr.shape == (pos.shape[0] + 1,)
    for i, js in enumerate(ref):
        np.testing.assert_array_equal(nb.of(i), js)


def test_neighbour_search_includes_pairs_exactly_at_zr_and_on_cell_edges():
    Zr = 1.5
    pos = np.array([[0.0, 0.0, 0.0], [1.5, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 1.5, 0.0],
                    [-1.5, 0.0, 0.0], [4.5 + 1e-12, 0.0, 0.0], [0.9, 1.2, 0.0]])
    nb = neighbours_within(pos, Zr)
    ref = brute_neighbours(pos, Zr)
    for i, js in enumerate(ref):
        np.testing.assert_array_equal(nb.of(i), js)
    assert 1 in nb.of(0) and 3 in nb.of(0) and 4 in nb.of(0)


def test_neighbour_search_far_apart_clusters_and_coincident_agents():
    """Memory and correctness do not depend on extent: two groups 1e6 m apart."""
    rng = np.random.default_rng(3)
    pos = np.concatenate([rng.normal(size=(300, 3)), rng.normal(size=(300, 3)) + 1e6])
    pos[5] = pos[6]  # coincident agents are still neighbours (distance 0)
    nb = neighbours_within(pos, 1.0)
    ref = brute_neighbours(pos, 1.0)
    for i, js in enumerate(ref):
        np.testing.assert_array_equal(nb.of(i), js)
    assert 6 in nb.of(5)


@pytest.mark.parametrize("n", [1, 2, 5, 64, 65, 400])
def test_closest_pair_equals_the_all_pairs_minimum(n):
    """Both branches (all pairs up to 64 agents, KD-tree beyond) give the exact minimum."""
    pos = np.random.default_rng(n).normal(scale=3.0, size=(n, 3))
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    expected = d.min() if n > 1 else math.inf
    assert closest_pair(pos) == pytest.approx(expected, rel=1e-15)


def test_neighbour_search_infinite_radius_is_everyone():
    pos = np.random.default_rng(0).normal(size=(6, 3))
    nb = neighbours_within(pos, math.inf)
    for i in range(6):
        np.testing.assert_array_equal(nb.of(i), [j for j in range(6) if j != i])


@given(swarm_pos, pair_params, st.randoms())
def test_pair_forces_equal_independent_double_loop(pos, p, rnd):
    vel = np.array([[rnd.uniform(-2, 2) for _ in range(3)] for _ in range(pos.shape[0])])
    ref = reference_pair_forces(pos, vel, p)
    dense = pair_force_swarm(pos, vel, p)
    scale = max(1.0, float(np.abs(ref).max()))
    np.testing.assert_allclose(dense, ref, rtol=0, atol=1e-12 * scale)
    if math.isfinite(p.Zr):
        csr = pair_force_swarm(pos, vel, p, neighbours_within(pos, p.Zr))
        np.testing.assert_array_equal(csr, dense)


@given(swarm_pos, st.floats(0.2, 3.0), st.floats(0.2, 3.0))
def test_repulsion_infinite_zr_equals_all_pairs_numpy_sum(pos, Cr, Lr):
    p = PairParams(Cr=Cr, Lr=Lr)
    ref = numpy_broadcast_forces(pos, Cr, Lr)
    got = pair_force_swarm(pos, None, p)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * max(1.0, np.abs(ref).max()))


@given(swarm_pos, pair_params)
def test_pair_force_is_minus_gradient_of_pair_energy(pos, p):
    """-d/dx_i (1/2 sum_ij U_ij) = F_i (Eq. 3.52); alignment is velocity-dependent, so off."""
    p = PairParams(Cr=p.Cr, Lr=p.Lr, Ca=p.Ca, La=p.La)
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    if d.min() < 0.05:  # the pair potential has a kink at d = 0
        return
    f = pair_force_swarm(pos, None, p)
    n = pos.shape[0]

    def U(y, i):
        full = pos.copy()
        g = np.empty(y.shape[0])
        for r in range(y.shape[0]):
            full[i] = y[r]
            g[r] = pair_energy_swarm(full, p)
        return g

    for i in range(min(n, 5)):
        g = gradient_fd(lambda y, i=i: U(y, i), pos[i : i + 1])
        scale = max(1.0, float(np.abs(f[i]).max()))
        np.testing.assert_allclose(-g[0], f[i], rtol=0, atol=1e-6 * scale)


laws = st.sampled_from(["second", "second_align", "first", "hopf", "speed_heading"])


def _law(kind, p):
    ring = PitchforkRing(mu=-5.0, r=3.0, alpha=1.0)
    if kind == "second":
        return SecondOrder(ring, p, sigma=2.0)
    if kind == "second_align":
        return SecondOrder(ring, PairParams(p.Cr, p.Lr, p.Zr, Co=5.0, Lo=1.0), sigma=0.0)
    if kind == "first":
        return FirstOrder(BoundedRing(Ch=1, r=15, Cz=1, mu=5, Ce=1, Le=6), p, v_max=3.0)
    if kind == "hopf":
        return FirstOrder(Hopf(mu=5.0, alpha=1.0), p)
    return SpeedHeading(BoundedRing(Ch=1, r=25, Cz=0), p, u_c=2.0, V_max=3.0)


@given(swarm_pos, pair_params, laws, st.floats(0.0, 50.0), st.randoms())
def test_agent_command_equals_its_row_of_the_swarm_command(pos, p, kind, t, rnd):
    law = _law(kind, p)
    n = pos.shape[0]
    vel = np.array([[rnd.uniform(-2, 2) for _ in range(3)] for _ in range(n)])
    nbrs = neighbours_within(pos, p.Zr) if math.isfinite(p.Zr) else None
    swarm = swarm_command(law, t, pos, vel, nbrs)
    assert swarm.shape == (n, law.n_input)
    full = neighbours_within(pos, p.Zr)  # what the world would send each agent
    for i in range(n):
        js = full.of(i)
        one = agent_command(law, t, i, pos[i], vel[i], js, pos[js], vel[js])
        np.testing.assert_array_equal(one, swarm[i])


def test_agent_with_no_neighbours_feels_only_steering():
    p = PairParams(Cr=1.0, Lr=0.5, Zr=2.0)
    f = pair_force_agent(0, np.zeros(3), np.zeros(3), [], np.zeros((0, 3)), np.zeros((0, 3)), p)
    np.testing.assert_array_equal(f, 0.0)


def test_agent_rejects_unsorted_or_mismatched_neighbour_ids():
    p = PairParams(Cr=1.0, Lr=0.5)
    with pytest.raises(ValueError, match="ascending"):
        pair_force_agent(1, np.zeros(3), None, [3, 2], np.ones((2, 3)), None, p)
    with pytest.raises(ValueError, match="2 neighbour ids for 1"):
        pair_force_agent(1, np.zeros(3), None, [2, 3], np.ones((1, 3)), None, p)


def test_coincident_agents_give_finite_forces():
    pos = np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0], [2.0, 2.0, 3.0]])
    f = pair_force_swarm(pos, None, PairParams(Cr=1.0, Lr=0.5))
    assert np.all(np.isfinite(f))


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"Cr": 1.0, "Lr": 0.0}, "Lr"),
        ({"Cr": 1.0, "Lr": -0.5}, "Lr"),
        ({"Cr": 1.0, "Lr": 0.5, "Zr": 0.0}, "Zr"),
        ({"Cr": 1.0, "Lr": 0.5, "Zr": -3.0}, "Zr"),
        ({"Cr": 1.0, "Lr": 0.5, "Zr": float("nan")}, "Zr"),
        ({"Cr": float("nan"), "Lr": 0.5}, "Cr"),
        ({"Cr": -1.0, "Lr": 0.5}, "Cr"),
        ({"Cr": 1.0, "Lr": 0.5, "La": 0.0}, "La"),
        ({"Cr": 1.0, "Lr": 0.5, "Co": 1.0, "Lo": float("inf")}, "Lo"),
    ],
)
def test_bad_pair_parameter_names_it(kwargs, key):
    with pytest.raises(ParameterError) as err:
        PairParams(**kwargs)
    assert err.value.key == key


def test_neighbour_search_rejects_bad_radius_and_positions():
    with pytest.raises(ParameterError, match="^Zr: "):
        neighbours_within(np.zeros((3, 3)), 0.0)
    with pytest.raises(ValueError, match="finite"):
        neighbours_within(np.array([[0.0, np.nan, 0.0]]), 1.0)
