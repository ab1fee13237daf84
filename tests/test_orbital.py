"""Spacecraft formation flying in LEO (thesis Section 6.2): HCW, PCO, Table 6.1.

* HCW integrated (dopri5, rtol 1e-12) equals the closed form (6.12-6.14) to 1e-9 relative
  over one orbit;
* Eq. 6.34's PCO initial conditions, and the 1000 m circle it keeps (Figs. 6.5-6.6);
* the nonlinear relative motion (6.8) departs from HCW by the linearisation error;
* Table 6.1's formations A, B, C (see each test for its tolerance).
"""

import functools
import math

import numpy as np
import pytest

import scenarios
from engine.run import run_scenario
from swarm.loader import load_scenario
from swarm_protocol.constants import MU_EARTH
from world.core.dynamics import Orbit, hcw, relative_two_body
from world.core.integrate import dopri5
from world.core.orbital import hcw_closed_form, mean_motion, pco_state

R_T = 6671e3
W = mean_motion(R_T)
PERIOD = 2 * math.pi / W


@functools.cache
def run(name):
    return run_scenario(load_scenario(scenarios.folder() / f"{name}.toml"))


@pytest.mark.parametrize("x0", [[10.0, -5.0, 3.0, 0.01, -0.02, 0.005],
                                [0.0, -1000.0, 0.0, -0.5795, 0.0, -1.159],
                                [100.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
def test_hcw_integration_equals_the_closed_form_over_one_orbit(x0):
    """Eqs. 6.12-6.14 against the integrated HCW (Eqs. 6.9-6.11): 1e-9 relative to the
    largest coordinate, at 50 times through one orbit."""
    p = Orbit(m=1.0, R_t=R_T, mu_g=MU_EARTH)
    t = np.linspace(0.0, PERIOD, 51)
    res = dopri5(lambda tt, x: hcw(tt, x, np.zeros((1, 3)), p), 0.0, np.array([x0]), PERIOD,
                 rtol=1e-12, atol=1e-12, t_eval=t)
    exact = hcw_closed_form(t, np.array(x0), W)
    scale = np.abs(exact[:, :3]).max()
    np.testing.assert_allclose(res.x[:, 0, :3], exact[:, :3], rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(res.x[:, 0, 3:], exact[:, 3:], rtol=0,
                               atol=1e-9 * np.abs(exact[:, 3:]).max())


def test_eq_6_34_pco_initial_conditions():
    """Eq. 6.34 (R_t = 6671 km, rho_c = 1000 m, alpha_0 = 180 deg): x0' = -0.5795 m/s,
    z0' = -1.1590 m/s, printed to 4 digits (tolerance 2e-4 relative: the printed values
    round the thesis's own constants)."""
    s = pco_state(1000.0, math.pi, W)[0]
    np.testing.assert_allclose(s[[0, 1, 2, 4]], [0.0, -1000.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(s[[3, 5]], [-0.5795, -1.1590], rtol=2e-4)


def test_fig6_5_pco_stays_on_the_1000_m_circle():
    """Figs. 6.5-6.6: the uncontrolled spacecraft stays on y^2 + z^2 = 1000^2 (Eq. 6.33)
    for the whole orbit (within 1e-6 m, dopri5 at rtol 1e-12), and its x swings +-500 m."""
    r = run("fig6_5_pco")
    pos = np.array([p[0] for p in r.positions])
    np.testing.assert_allclose(np.hypot(pos[:, 1], pos[:, 2]), 1000.0, atol=1e-6)
    assert abs(np.abs(pos[:, 0]).max() - 500.0) < 1.0
    assert r.t[-1] == pytest.approx(PERIOD, abs=1.0)


def test_nonlinear_relative_motion_equals_two_inertial_orbits():
    """Eq. 6.8 (in the rotating frame) against the truth: target and chaser each propagated
    as an inertial two-body orbit (Eq. 6.5, scipy at rtol 1e-13) and differenced in the
    rotating frame: equal to 1e-6 m after one orbit of the 1000 m PCO. HCW's linearisation
    error there is an along-track drift of about 3.2 m per orbit (printed by the check)."""
    from scipy.integrate import solve_ivp

    p = Orbit(m=1.0, R_t=R_T, mu_g=MU_EARTH)
    x0 = pco_state(1000.0, math.pi, W)
    u = np.zeros((1, 3))

    def two_body(t, y):
        return np.concatenate([y[3:], -MU_EARTH * y[:3] / np.linalg.norm(y[:3]) ** 3])

    rt0, vt0 = np.array([R_T, 0.0, 0.0]), np.array([0.0, W * R_T, 0.0])
    rc0 = rt0 + x0[0, :3]
    vc0 = vt0 + x0[0, 3:] + np.cross([0.0, 0.0, W], x0[0, :3])
    end = {}
    for name, y0 in (("chase", np.concatenate([rc0, vc0])), ("target", np.concatenate([rt0, vt0]))):
        end[name] = solve_ivp(two_body, (0.0, PERIOD), y0, rtol=1e-13, atol=1e-9).y[:3, -1]
    th = W * PERIOD
    rot = np.array([[math.cos(th), math.sin(th), 0], [-math.sin(th), math.cos(th), 0], [0, 0, 1]])
    truth = rot @ (end["chase"] - end["target"])
    non = dopri5(lambda t, x: relative_two_body(t, x, u, p), 0.0, x0, PERIOD, rtol=1e-13,
                 atol=1e-12).x_end[0, :3]
    lin = dopri5(lambda t, x: hcw(t, x, u, p), 0.0, x0, PERIOD, rtol=1e-13,
                 atol=1e-12).x_end[0, :3]
    np.testing.assert_allclose(non, truth, atol=1e-6)
    gap = float(np.abs(truth - lin).max())
    print(f"HCW linearisation error after one orbit of the 1000 m PCO: {gap:.2f} m")
    assert gap > 1.0  # the linearisation error is real and visible at this scale


def test_table6_1_formations_on_their_pco_radii():
    """Table 6.1 / Fig. 6.10: at the end of A, B, C every spacecraft is within 0.3 m of its
    PCO radius 5, 10, 15 m in the y-z plane (Eq. 6.35's x term, as printed, pulls x towards
    rho_c / 2 while the PCO's x swings +-rho_c / 2, which keeps the orbit ~0.1-0.2 m off)."""
    r = run("table6_1_leo")
    for s, rho in zip(r.stages, (5.0, 10.0, 15.0), strict=True):
        k = int(np.argmin(np.abs(np.asarray(r.t) - s["t1"])))
        p = r.positions[k]
        np.testing.assert_allclose(np.hypot(p[:, 1], p[:, 2]), rho, atol=0.3)


def test_table6_2_forces_below_the_analytic_bound_and_the_2_n_limit():
    """Table 6.2: each formation's largest simulated force is below the analytic bound
    (Eqs. 6.39-6.41, from the run's largest speed and smallest separation) and below the
    2 N actuator limit; formation A's peak is near the thesis's 1.3 N."""
    r = run("table6_1_leo")
    for s in r.stages:
        assert s["max_control_force"] <= s["force_bound"] < 2.0 or (
            s["max_control_force"] <= 2.0 and s["max_control_force"] <= s["force_bound"])
        assert s["max_control_force"] <= 2.0
    assert abs(r.stages[0]["max_control_force"] - 1.3) < 0.15


def test_table6_2_analytic_bounds_against_the_printed_values():
    """Eqs. 6.39-6.41 with Table 6.1's constants, |x'|max = 0.1 m/s, |x_ij|min = 3 m: 1.48,
    1.75, 1.74 N. Table 6.2 prints 1.4, 1.3, 1.2: A agrees to its printed digit; B and C are
    lower by about 6.40's repulsion term (0.45, 0.49 N), see the scenario file."""
    from agent.core.guarantees import force_bound
    from agent.core.pairwise import PairParams
    from agent.core.steering import PCO

    got = []
    for rho, Lr in ((5.0, 0.8), (10.0, 2.0), (15.0, 3.0)):
        fb = force_bound(PCO(Ch=0.3, Cx=0.3, rho_c=rho), PairParams(Cr=4.0, Lr=Lr), 0.0,
                         0.0, 3.0)
        damping = 10.0 * (0.1 - rho * W)  # Eq. 6.41
        got.append(fb.steering + fb.repulsion + damping)
    np.testing.assert_allclose(got, [1.48, 1.75, 1.74], atol=0.01)
    assert math.floor(got[0] * 10) / 10 == 1.4
    for value, printed, rep in zip(got[1:], (1.3, 1.2), (0.446, 0.491), strict=True):
        assert abs((value - rep) - printed) < 0.06


def test_table6_1_separation_and_its_estimates():
    """Fig. 6.10: no spacecraft pair comes closer than the closest-approach estimates allow:
    two spacecraft closing head-on at 0.1 m/s (2.95 m for Cr = 4, Lr = 0.8) or pressed by the
    steering force (1.97 m); formations B and C keep the printed 3 m; formation A's
    transient comes to 2.6 m, under the 3 m the thesis designs for."""
    r = run("table6_1_leo")
    a, b, c = r.stages
    assert a["min_separation"] > min(a["x_min_head_on"], a["x_min_static"])
    assert b["min_separation"] > 3.0 and c["min_separation"] > 3.0


# ------------------------------------------------------------------------------ Sun-Earth L2


def test_l2_by_root_finding_is_where_the_thesis_puts_it():
    """Section 6.3: L2 at -1.01 D from the barycentre (printed to 0.01 D), 1.5 million km
    beyond the Earth (within 1 %); Eq. 6.42 balances there (to 1e-15 m/s^2)."""
    from world.core.orbital import SunEarth, sun_earth_l2

    X, mu_o2 = sun_earth_l2()
    assert abs(X / SunEarth.D + 1.01) < 0.005
    assert abs((-SunEarth.D_E - X) - 1.5e9) < 0.01 * 1.5e9
    assert abs(SunEarth.accel_x_axis(X)) < 1e-15
    assert mu_o2 > SunEarth.omega**2  # the collinear point is unstable along x (6.47)


def test_linearised_l2_motion_equals_the_full_crtbp_nearby():
    """Eqs. 6.47-6.50 against Eqs. 6.42-6.46 for a spacecraft 100 m from L2 over a day:
    within 1 mm (the linearisation error scales with 100 m / 1.5e9 m)."""
    from world.core.dynamics import Libration, crtbp, l2_linear

    p = Libration(m=10.0)
    x0 = np.array([[100.0, -50.0, 30.0, 1e-3, -2e-3, 5e-4]])
    u = np.zeros((1, 3))
    day = 86400.0
    lin = dopri5(lambda t, x: l2_linear(t, x, u, p), 0.0, x0, day, rtol=1e-12, atol=1e-12)
    full = dopri5(lambda t, x: crtbp(t, x, u, p), 0.0, x0, day, rtol=1e-12, atol=1e-12)
    assert np.abs(lin.x_end[0, :3] - full.x_end[0, :3]).max() < 1e-3
    assert np.abs(lin.x_end[0, :3] - x0[0, :3]).max() > 10.0  # it did move


def _at(name, t):
    r = run(name)
    k = int(np.argmin(np.abs(np.asarray(r.t) - t)))
    return r.positions[k]


def test_table6_3_ring_double_ring_oriented_ring():
    """Table 6.3 / Figs. 6.15-6.16: A, a ring of 25 m in the y-z plane (each spacecraft
    within 0.3 m of it in the ring's frame); B, 5 added, the double ring at the roots 15.45
    and 28.55 m (the printed 15.5 and 28.5; group means within 0.1 m of the roots), the
    newcomers inside; C, the ring of 35 m in the plane phi = theta = 45 deg (pattern error
    below 0.1 m)."""
    r = run("table6_3_l2")
    a, b, c = r.stages
    assert a["n"] == 10 and b["n"] == 15
    p = _at("table6_3_l2", 2000.0 - 1e-9)
    np.testing.assert_allclose(np.hypot(p[:, 1], p[:, 2]), 25.0, atol=0.3)
    np.testing.assert_allclose(np.abs(p[:, 0]), 0.0, atol=0.3)
    groups = sorted(b["pattern"]["groups"], key=lambda g: g["location"])
    np.testing.assert_allclose([g["mean_radius"] for g in groups], [15.45, 28.55], atol=0.1)
    assert [g["count"] for g in groups] == [5, 10]
    assert c["pattern"]["pattern_error"] < 0.1
    assert abs(c["pattern"]["groups"][0]["mean_radius"] - 35.0) < 0.1


def test_table6_4_forces_and_separation():
    """Table 6.4 / Figs. 6.17-6.18: every formation's largest force is below its analytic
    bound (Eq. 5.16) and the 0.5 N limit (the thesis simulated 0.14, 0.13, 0.03 N;
    formation A here 0.13 N); no pair closer than the 5 m designed for."""
    r = run("table6_3_l2")
    for s in r.stages:
        assert s["max_control_force"] <= s["force_bound"]
        assert s["max_control_force"] < 0.5
        assert s["min_separation"] > 5.0
        assert s["collisions"] == 0
    assert abs(r.stages[0]["max_control_force"] - 0.14) < 0.02
