"""The thesis's guarantees reproduced: equilibria, spectra, bounds, separations.

Each test names its equation, figure or table and its tolerance. Numerical Jacobians are
central differences of the implemented dynamics with the implemented law (h = 1e-6),
compared with the analytic spectra to 1e-5.
"""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agent.core.control import FirstOrder, SecondOrder, agent_command
from agent.core.guarantees import (
    com_eigenvalues,
    energy,
    equilibria,
    first_order_eigenvalues,
    force_bound,
    hopf_eigenvalues,
    second_order_eigenvalues,
    steering_force_sup,
    turning_radius,
    x_min_first_order,
    x_min_second_order,
    zigzag_spacing,
    zigzag_stiffness,
)
from agent.core.pairwise import PairParams, pair_energy_swarm
from agent.core.steering import (
    BoundedRing,
    CuspSphere,
    Hopf,
    MultiRing,
    PitchforkAxes,
    PitchforkRing,
    PitchforkSphere,
    Quadratic,
    Transcritical,
)
from engine.sim import SimConfig, simulate
from swarm_protocol.validate import ParameterError
from tests.fd import jacobian_fd
from world.core.dynamics import FirstOrder as VelocityField
from world.core.dynamics import PointMass, first_order, get_model, point_mass

VELOCITY_FIELD = VelocityField()  # the model of Eq. 3.3 (no parameters)

NO_PAIRS = PairParams(Cr=0.0, Lr=1.0)


def sorted_eig(v):
    v = np.asarray(v, dtype=complex)
    return v[np.lexsort((np.round(v.imag, 9), np.round(v.real, 9)))]


def closed_loop_second_order(law, m):
    """One agent alone: state (6,) -> d/dt state, through the law and the dynamics."""

    def F(s):
        u = agent_command(law, 0.0, 0, s[:3], s[3:], [], np.zeros((0, 3)), None)
        return point_mass(0.0, s[None], u[None], PointMass(m))[0]

    return F


# ------------------------------------------------------------------ Table 3.2, Eqs. 3.40-3.47


@pytest.mark.parametrize("mu", [-5.0, -0.5])
def test_table_3_2_mu_negative_one_stable_ring(mu):
    eq = equilibria(PitchforkRing(mu=mu, r=3.0, alpha=1.0))
    assert [e.location for e in eq] == [3.0]
    assert eq[0].radial == "minimum" and eq[0].stable and eq[0].hessian_class == "minimum"


def test_table_3_2_mu_positive_double_ring_and_unstable_middle():
    mu, r = 2.0, 3.5
    eq = {round(e.location, 12): e for e in equilibria(PitchforkRing(mu=mu, r=r, alpha=1.0))}
    assert sorted(eq) == pytest.approx([r - math.sqrt(mu), r, r + math.sqrt(mu)], abs=1e-12)
    assert eq[r].radial == "maximum" and not eq[r].stable
    assert eq[r].hessian_class == "saddle"  # D < 0 with alpha > 0 (Eq. 3.32 (iii))
    for R in (r - math.sqrt(mu), r + math.sqrt(mu)):
        e = eq[round(R, 12)]
        assert e.radial == "minimum" and e.stable
        assert e.curvatures[0] == pytest.approx(2 * mu)  # -mu + 3 mu (Eq. 3.33)


@pytest.mark.parametrize(
    ("mu", "sigma", "alpha", "m"),
    [(-5.0, 2.0, 1.0, 1.0), (-0.3, 0.5, 4.0, 1.0), (2.0, 2.0, 1.0, 1.0), (4.0, 1.0, 0.5, 10.0)],
)
def test_eqs_3_42_3_46_3_47_match_the_numerical_jacobian(mu, sigma, alpha, m):
    """At each equilibrium (rho_o, 0, 0) the 6x6 numerical Jacobian of the implemented
    second-order system has the analytic eigenvalues of Eqs. 3.42/3.46/3.47 (with mass m:
    roots of m l^2 + sigma l + k), plus 0 and -sigma/m for the neutral tangential direction
    that the thesis's (rho, z) reduction leaves out."""
    ring = PitchforkRing(mu=mu, r=3.0, alpha=alpha)
    law = SecondOrder(ring, NO_PAIRS, sigma=sigma)
    F = closed_loop_second_order(law, m)
    for e in equilibria(ring):
        s0 = np.array([e.location, 0.0, 0.0, 0.0, 0.0, 0.0])
        np.testing.assert_allclose(F(s0), 0.0, atol=1e-12)  # it is an equilibrium
        J = jacobian_fd(F, s0)
        expected = list(second_order_eigenvalues(e.curvatures, m, sigma)) + [0.0, -sigma / m]
        np.testing.assert_allclose(sorted_eig(np.linalg.eigvals(J)), sorted_eig(expected),
                                   atol=1e-5)
        # and the thesis's unit-mass formulas, Eqs. 3.42 / 3.46 / 3.47, literally
        if m == 1.0:
            k = e.curvatures[0]
            lam = [0.5 * (-sigma + np.sqrt(complex(sigma**2 - 4 * alpha))),
                   0.5 * (-sigma - np.sqrt(complex(sigma**2 - 4 * alpha)))]
            if mu < 0 or abs(e.location - 3.0) < 1e-12:  # rho = r: Eqs. 3.42, 3.46
                lam += [0.5 * (-sigma + np.sqrt(complex(sigma**2 + 4 * mu))),
                        0.5 * (-sigma - np.sqrt(complex(sigma**2 + 4 * mu)))]
            else:  # rho = r +- sqrt(mu): Eq. 3.47
                lam += [0.5 * (-sigma + np.sqrt(complex(sigma**2 - 8 * mu))),
                        0.5 * (-sigma - np.sqrt(complex(sigma**2 - 8 * mu)))]
            np.testing.assert_allclose(
                sorted_eig(second_order_eigenvalues(e.curvatures, m, sigma)), sorted_eig(lam),
                atol=1e-12,
            )
            assert k == pytest.approx(-mu if abs(e.location - 3.0) < 1e-12 else 2 * mu)


@pytest.mark.parametrize(("mu", "alpha"), [(-5.0, 1.0), (5.0, 1.0), (0.7, 3.0)])
def test_eq_3_60_hopf_jacobian_at_origin(mu, alpha):
    law = FirstOrder(Hopf(mu=mu, alpha=alpha), NO_PAIRS)

    def F(s):
        u = agent_command(law, 0.0, 0, s, np.zeros(3), [], np.zeros((0, 3)), None)
        return first_order(0.0, s[None], u[None], VELOCITY_FIELD)[0]

    J = jacobian_fd(F, np.zeros(3))
    np.testing.assert_allclose(sorted_eig(np.linalg.eigvals(J)),
                               sorted_eig(hopf_eigenvalues(mu, alpha)), atol=1e-6)
    eq = equilibria(Hopf(mu=mu, alpha=alpha))
    assert eq[0].stable == (mu < 0)
    if mu > 0:
        assert eq[1].kind == "limit_cycle" and eq[1].location == pytest.approx(math.sqrt(mu))


def test_hopf_limit_cycle_radius_sqrt_mu_is_reached():
    """Eq. 3.63: from inside and outside, rho -> sqrt(mu) (first order, one agent each; the
    continuous law, dopri5 at rtol 1e-10: sampled control would shift the cycle by O(dt))."""
    law = FirstOrder(Hopf(mu=5.0, alpha=1.0), NO_PAIRS)
    model = get_model("first_order")
    cfg = SimConfig(law, model, VELOCITY_FIELD, t_end=20.0, method="dopri5", sample_dt=1.0,
                    rtol=1e-10, atol=1e-12)
    x0 = np.array([[0.3, 0.0, 1.0], [5.0, 1.0, -1.0]])
    res = simulate(cfg, x0)
    rho = np.hypot(res.x[-1, :, 0], res.x[-1, :, 1])
    np.testing.assert_allclose(rho, math.sqrt(5.0), atol=1e-6)
    np.testing.assert_allclose(res.x[-1, :, 2], 0.0, atol=1e-6)


def test_first_order_eigenvalues_match_numerical_jacobian():
    ring = PitchforkRing(mu=2.0, r=3.5, alpha=1.5)
    law = FirstOrder(ring, NO_PAIRS)
    for e in equilibria(ring):

        def F(s):
            u = agent_command(law, 0.0, 0, s, np.zeros(3), [], np.zeros((0, 3)), None)
            return first_order(0.0, s[None], u[None], VELOCITY_FIELD)[0]

        J = jacobian_fd(F, np.array([e.location, 0.0, 0.0]))
        expected = list(first_order_eigenvalues(e.curvatures)) + [0.0]
        np.testing.assert_allclose(np.sort(np.linalg.eigvals(J).real), np.sort(expected),
                                   atol=1e-6)


# ------------------------------------------------------------------------ other equilibria


@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10))
def test_table_4_1_number_of_cluster_attractors(mx, my, mz):
    eq = equilibria(PitchforkAxes(mu_x=mx, mu_y=my, mu_z=mz))
    stable = [e for e in eq if e.stable]
    assert len(stable) == 2 ** sum(m > 0 for m in (mx, my, mz))
    p = PitchforkAxes(mu_x=mx, mu_y=my, mu_z=mz)
    for e in eq:
        np.testing.assert_allclose(p.force(0.0, np.array([e.location])), 0.0, atol=1e-9)


@pytest.mark.parametrize(("my", "mz", "n"), [(-5, -5, 1), (5, -5, 2), (-5, 5, 2), (5, 5, 4)])
def test_table_4_2_number_of_lines(my, mz, n):
    eq = equilibria(PitchforkAxes(mu_y=my, mu_z=mz))
    assert len([e for e in eq if e.stable]) == n
    assert all(e.kind == "line" for e in eq)


@pytest.mark.parametrize(("mu", "y"), [(8.0, 8.0), (4.0, 4.0), (-2.0, 0.0)])
def test_fig_4_30_transcritical_stable_line(mu, y):
    """Fig. 4.30: lines at y = 8, 4, 0 for mu = 8, 4, -2 (the caption's mu = 0 for (v) is
    the degenerate case; the text's mu = -2 is used)."""
    stable = [e for e in equilibria(Transcritical(mu=mu)) if e.stable]
    assert [e.location[0] for e in stable] == [y]


@pytest.mark.parametrize(
    ("mu1", "mu2", "r", "radii"),
    [(-1.0, 0.0, 2.0, [1.0, 3.0]),  # Fig. 4.34 (ii): double sphere 1 and 3
     (-1.0, -1.0, 2.0, [3.3247]),  # (iv): outer sphere "3.3"
     (-1.0, 1.0, 3.0, [1.6753])],  # (vi): inner sphere "1.7"
)
def test_fig_4_34_cusp_sphere_radii(mu1, mu2, r, radii):
    """Tolerance 1e-4 m against the real roots of s^3 + mu1 s + mu2 = 0 (printed to 0.1)."""
    stable = [e.location for e in equilibria(CuspSphere(mu1=mu1, mu2=mu2, r=r)) if e.stable]
    np.testing.assert_allclose(sorted(stable), radii, atol=1e-4)


def test_fig_4_19_double_sphere_radii():
    """Fig. 4.19/4.20: mu = 2, r = 5 gives r_i = 3.6 and r_o = 6.4 (printed to 0.1)."""
    stable = [e.location for e in equilibria(PitchforkSphere(mu=2.0, r=5.0)) if e.stable]
    np.testing.assert_allclose(sorted(stable), [3.6, 6.4], atol=0.05)


def test_table_5_3_bounded_double_ring_radii():
    """Table 5.3 double ring (Ch = 1, r = 15, mu = 5, Ce = 1, Le = 6): Fig. 5.12 (ii)
    reports r_o = 18 m, r_i = 12 m; the roots are 18.2 and 11.8 (tolerance 0.5 m)."""
    eq = equilibria(BoundedRing(Ch=1.0, r=15.0, Cz=1.0, mu=5.0, Ce=1.0, Le=6.0))
    stable = sorted(e.location for e in eq if e.stable)
    np.testing.assert_allclose(stable, [12.0, 18.0], atol=0.5)
    assert [e.location for e in eq if not e.stable] == [15.0]


def test_multiring_minima_are_odd_multiples_of_pi_over_eta():
    eq = equilibria(MultiRing(Am=1.0, eta=10.0))
    stable = [e.location for e in eq if e.stable]
    np.testing.assert_allclose(stable[:3], np.array([1, 3, 5]) * math.pi / 10, rtol=1e-12)


# ---------------------------------------------------------------------- centre of mass (3.14)


def test_fig_3_3_centre_of_mass_eigenvalues():
    """Fig. 3.3 (m = 1, sigma = 1, alpha = 2): lambda = -0.5 +- 1.32i (printed to 0.01)."""
    lam = com_eigenvalues(m=1.0, sigma=1.0, alpha=2.0)
    np.testing.assert_allclose(sorted_eig(lam), sorted_eig([-0.5 - 1.32j, -0.5 + 1.32j]),
                               atol=0.005)


def test_eq_3_14_centre_of_mass_follows_the_damped_oscillator():
    """A Morse swarm (Fig. 3.3's constants) under -alpha x_i: the pair forces cancel in the
    sum, so R_c obeys m R'' + sigma R' + alpha R = 0 exactly: with the continuous law
    (dopri5, rtol 1e-10) to 1e-7 m."""
    m, sigma, alpha = 1.0, 1.0, 2.0
    law = SecondOrder(Quadratic(alpha=alpha), PairParams(Cr=2, Lr=1, Ca=2, La=2), sigma)
    model = get_model("point_mass")
    rng = np.random.default_rng(4)
    x0 = model.make_state(rng.normal(size=(12, 3)) * 2 + 3.0, rng.normal(size=(12, 3)))
    cfg = SimConfig(law, model, PointMass(m), t_end=6.0, method="dopri5", sample_dt=0.5,
                    rtol=1e-10, atol=1e-12)
    res = simulate(cfg, x0)
    R0, V0 = x0[:, :3].mean(0), x0[:, 3:].mean(0)
    lam = com_eigenvalues(m, sigma, alpha)  # -0.5 +- i w
    a, w = lam[0].real, abs(lam[0].imag)
    for t, x in zip(res.t, res.x, strict=True):
        # R(t) = e^{at}(R0 cos wt + (V0 - a R0)/w sin wt)
        R = np.exp(a * t) * (R0 * np.cos(w * t) + (V0 - a * R0) / w * np.sin(w * t))
        np.testing.assert_allclose(x[:, :3].mean(0), R, atol=1e-7)


# ------------------------------------------------------------- Tables 5.1-5.3: bounds, X_min


TABLE_5_1 = {  # formation: (mu, r, Ch, Ce, Le, Cz, Cr, Lr, sigma)
    "ring": (0.0, 25.0, 0.05, 0.0, 1.0, 0.01, 1.0, 1.0, 0.5),
    "cluster": (0.0, 0.0, 0.02, 0.0, 1.0, 0.05, 1.0, 1.0, 0.5),
    "two rings": (4.0, 8.0, 0.1, 0.1, 5.0, 0.05, 1.0, 1.0, 1.0),
}
TABLE_5_2_ANALYTIC = {"ring": 0.15, "cluster": 0.15, "two rings": 0.26}


def test_table_5_1_x_min_is_3_m():
    """Eq. 5.13 with m = 10 kg, V_m = 0.1 m/s, Cr = Lr = 1: ln 20 = 3.0 m (to 0.01 m)."""
    assert x_min_second_order(Cr=1.0, Lr=1.0, m=10.0, V_m=0.1) == pytest.approx(3.0, abs=0.01)
    assert 2 * 1.0 > 10.0 * 0.1**2  # the collision condition 2 Cr > m V_m^2


@pytest.mark.parametrize("formation", list(TABLE_5_1))
def test_table_5_2_analytic_force_bounds(formation):
    """Eq. 5.16 from Table 5.1's constants reproduces Table 5.2's analytic column, printed to
    0.01 N (tolerance 0.005 N)."""
    mu, r, Ch, Ce, Le, Cz, Cr, Lr, sigma = TABLE_5_1[formation]
    steering = BoundedRing(Ch=Ch, r=r, Cz=Cz, mu=mu, Ce=Ce, Le=Le)
    x_min = x_min_second_order(Cr, Lr, m=10.0, V_m=0.1)
    fb = force_bound(steering, PairParams(Cr=Cr, Lr=Lr, Zr=10.0), sigma, V_m=0.1, x_min=x_min)
    assert fb.total == pytest.approx(TABLE_5_2_ANALYTIC[formation], abs=0.005)
    # the hyperbolic term dominates in all three (Section 5.3): sqrt(Ch^2 + Cz^2)
    assert fb.steering == pytest.approx(math.hypot(Ch, Cz), rel=1e-9)


def test_eq_5_8_exponential_dominated_bound_found_numerically():
    """Fig. 5.6 (ii): with Ce = 4 the exponential term dominates; the numerical sup of
    |dU/drho| exceeds Ch and is attained where the combined gradient peaks (checked on a
    1e-4 m grid to 1e-9)."""
    b = BoundedRing(Ch=1.0, r=5.0, Cz=0.0, mu=1.0, Ce=4.0, Le=1.0)
    sup = steering_force_sup(b)
    s = np.arange(-5.0, 20.0, 1e-4)
    assert sup > 1.0
    assert sup == pytest.approx(np.abs(b.dprofile(s)).max(), rel=1e-9)


def test_table_5_3_first_order_x_min_above_twice_the_turning_radius():
    """Eq. 5.24: 3 m/s at 90 deg/s gives R_turning = 1.9 m; Eq. 5.26 with Cr = 34, Lr = 5,
    V_max = 3 gives X_min = 4.09 m > 2 R_turning = 3.8 m."""
    R = turning_radius(3.0, math.radians(90.0))
    assert R == pytest.approx(1.9, abs=0.01)
    x_min = x_min_first_order(Cr=34.0, Lr=5.0, V_max=3.0)
    assert x_min == pytest.approx(5 * math.log(34 / 15), rel=1e-12)
    assert x_min > 2 * R
    assert 2 * R == pytest.approx(3.8, abs=0.05)


def test_unbounded_potentials_report_an_infinite_force_bound():
    assert steering_force_sup(PitchforkRing(mu=-5, r=10)) == math.inf


# ------------------------------------------------------------- zig-zag buckling of a ring


@pytest.mark.parametrize(("s", "Zr"), [(0.7, math.inf), (1.26, math.inf), (0.5, 1.2),
                                       (2.09, 10.0)])
def test_zigzag_stiffness_is_the_repulsions_curvature_along_the_zigzag(s, Zr):
    """The repulsion energy (Eq. 2.26, as Eq. 3.52 sums it, pair_energy_swarm) of a ring of
    400 agents s apart, alternately lifted +-z out of its plane: its curvature per agent,
    (E(z) - E(0)) / (N z^2), is -k*/2 (the plane term k z^2 / 2 must outweigh it). Within
    1e-4 relative: the ring's chords are its arcs to (pi / N)^2 / 6 = 1e-5, z = 1e-4 s."""
    n, Cr, Lr = 400, 3.0 if Zr == 10.0 else 1.0, 5.0 if Zr == 10.0 else 0.5
    R = n * s / (2 * math.pi)
    a = 2 * math.pi * np.arange(n) / n
    flat = np.column_stack([R * np.cos(a), R * np.sin(a), np.zeros(n)])
    z = 1e-4 * s
    lifted = flat.copy()
    lifted[:, 2] = z * (-1.0) ** np.arange(n)
    pair = PairParams(Cr=Cr, Lr=Lr, Zr=Zr)
    curvature = (pair_energy_swarm(lifted, pair) - pair_energy_swarm(flat, pair)) / (n * z * z)
    assert curvature == pytest.approx(-zigzag_stiffness(Cr, Lr, s, Zr) / 2, rel=1e-4)


def test_zigzag_spacing_inverts_the_stiffness_at_chapter_4s_constants():
    """Cr = 1, Lr = 0.5: a plane term alpha = 1 holds a ring flat down to 1.03 m, alpha = 5
    down to 0.55 m (to 5e-3 m); the spacing and the stiffness are inverses (to 1e-9)."""
    assert zigzag_spacing(1.0, 0.5, 1.0) == pytest.approx(1.03, abs=5e-3)
    assert zigzag_spacing(1.0, 0.5, 5.0) == pytest.approx(0.55, abs=5e-3)
    for k in (0.1, 1.0, 4.0, 100.0):
        assert zigzag_stiffness(1.0, 0.5, zigzag_spacing(1.0, 0.5, k)) == pytest.approx(k,
                                                                                        rel=1e-9)
    assert zigzag_spacing(0.0, 0.5, 1.0) == 0.0
    with pytest.raises(ParameterError, match="^s: "):
        zigzag_stiffness(1.0, 0.5, 0.0)


# ---------------------------------------------------------------------------- energy (3.52)


def test_eq_3_52_energy_is_non_increasing_along_a_second_order_run():
    """dE/dt = -sigma sum v^2 <= 0: E sampled every 0.1 s never rises by more than the RK4
    error (1e-9 relative to E(0)), and falls overall."""
    ring = PitchforkRing(mu=2.0, r=3.5, alpha=1.0)
    pair = PairParams(Cr=1.0, Lr=0.5)
    law = SecondOrder(ring, pair, sigma=2.0)
    model = get_model("point_mass")
    rng = np.random.default_rng(7)
    x0 = model.make_state(rng.normal(size=(15, 3)) * 2, rng.normal(size=(15, 3)))
    res = simulate(SimConfig(law, model, PointMass(1.0), t_end=8.0, method="sampled", dt=1e-3,
                             sample_dt=0.1), x0)
    E = np.array([energy(t, x[:, :3], x[:, 3:], 1.0, ring, pair)
                  for t, x in zip(res.t, res.x, strict=True)])
    assert np.all(np.diff(E) <= 1e-9 * abs(E[0]))
    assert E[-1] < 0.5 * E[0]


def test_bad_guarantee_inputs_name_the_parameter():
    with pytest.raises(ParameterError, match="^V_m: "):
        x_min_second_order(1.0, 1.0, 10.0, 0.0)
    with pytest.raises(ParameterError, match="^m: "):
        second_order_eigenvalues([1.0], m=-1.0, sigma=1.0)
    with pytest.raises(ParameterError, match="^psidot_max: "):
        turning_radius(3.0, float("nan"))
