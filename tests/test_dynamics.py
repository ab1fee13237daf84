"""Dynamics models (one signature) and the integrators.

* every model: shapes, state round trip, one row computed alone equals its row in a swarm
  (the broadcast convention);
* RK4 converges at 4th order; it is exact for a constant force (a cubic in t);
* DOPRI5 matches scipy's solve_ivp RK45 at the same tolerances (same method, same step
  control: to 1e-12 relative) and the closed form of a damped oscillator to its tolerance;
* the speed/heading vehicle (Eq. 5.23) respects its rate limits and turns the short way.
"""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.integrate import solve_ivp

from swarm_protocol.validate import ParameterError
from world.core.dynamics import (
    MODELS,
    FirstOrder,
    Libration,
    Orbit,
    PointMass,
    SpeedHeading,
    get_model,
    speed_heading,
    wrap_angle,
)
from world.core.integrate import dopri5, rk4_step
from world.core.uav import UAVParams

PARAMS = {
    "point_mass": PointMass(m=2.5),
    "first_order": FirstOrder(),
    "speed_heading": SpeedHeading(lambda_v=0.5, lambda_psi=0.5, Vdot_max=0.981,
                                  psidot_max=math.radians(90)),
    "hcw": Orbit(m=10.0, R_t=6671e3, mu_g=3.986e14),
    "relative_two_body": Orbit(m=10.0, R_t=6671e3, mu_g=3.986e14),
    "l2_linear": Libration(m=10.0),
    "crtbp": Libration(m=10.0),
    "uav": UAVParams(),
}


@pytest.mark.parametrize("name", list(MODELS))
@given(data=st.data())
def test_every_model_has_one_signature_and_broadcasts_row_wise(name, data):
    model = get_model(name)
    n = data.draw(st.integers(1, 8))
    x = data.draw(arrays(np.float64, (n, model.n_state), elements=st.floats(-50, 50)))
    u = data.draw(arrays(np.float64, (n, model.n_input), elements=st.floats(-5, 5)))
    p = PARAMS[name]
    dx = model.f(0.3, x, u, p)
    assert dx.shape == x.shape and np.all(np.isfinite(dx))
    for i in range(n):
        np.testing.assert_array_equal(model.f(0.3, x[i : i + 1], u[i : i + 1], p)[0], dx[i])
    assert model.positions(x).shape == (n, 3)


@pytest.mark.parametrize("name", list(MODELS))
def test_compiled_hold_equals_rk4_steps_bit_for_bit(name):
    """Model.hold (the simulator's and the world's integrator) is n calls of rk4_step."""
    model = get_model(name)
    p = PARAMS[name]
    rng = np.random.default_rng(7)
    x = model.make_state(rng.normal(scale=20.0, size=(6, 3)), rng.normal(size=(6, 3)))
    u = rng.normal(size=(6, model.n_input))
    if name == "uav":
        u[:, 0] += 12.5
    h, t = 0.01 if name == "uav" else 0.05, 1.5
    expected = x
    for k in range(7):
        expected = rk4_step(model.f, t + k * h, expected, u, p, h)
    np.testing.assert_array_equal(model.hold(t, x, u, p.vector(), h, 7), expected)


@pytest.mark.parametrize("name", list(MODELS))
def test_compiled_defect_is_the_largest_change_of_the_derivative(name):
    """Model.defect (the sampled mode's error estimate, every tick): max |f(x, u_new) -
    f(x, u_old)| as numpy computes it from two right-hand sides, NaN when one is."""
    model = get_model(name)
    p = PARAMS[name]
    rng = np.random.default_rng(11)
    x = model.make_state(rng.normal(scale=20.0, size=(5, 3)), rng.normal(size=(5, 3)))
    u_old, u_new = rng.normal(size=(2, 5, model.n_input))
    for bad in (False, True):
        if bad:
            x[2, 1] = math.nan
        with np.errstate(invalid="ignore"):
            want = np.abs(model.f(0.0, x, u_new, p) - model.f(0.0, x, u_old, p)).max()
        got = model.defect(0.0, x, u_old, u_new, p.vector())
        assert got == want or (bad and math.isnan(got) and math.isnan(want))


def test_compiled_uav_velocity_is_the_ground_velocity_formula():
    """x' = (u0 + u) cos psi - v sin psi, y' = (u0 + u) sin psi + v cos psi, h' = u0 theta
    - w, evaluated in numpy, bit for bit."""
    from world.core.dynamics import uav_velocity
    from world.core.uav import U0

    x = np.random.default_rng(5).normal(scale=3.0, size=(50, 16))
    speed, c, s = U0 + x[:, 3], np.cos(x[:, 11]), np.sin(x[:, 11])
    want = np.column_stack([speed * c - x[:, 7] * s, speed * s + x[:, 7] * c,
                            U0 * x[:, 6] - x[:, 4]])
    assert uav_velocity(x).tobytes() == want.tobytes()


@pytest.mark.parametrize("name", list(MODELS))
def test_state_round_trip(name):
    model = get_model(name)
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(5, 3))
    vel = rng.normal(size=(5, 3))
    if name == "speed_heading":
        vel[:, 2] = 0.0  # planar vehicle
    x = model.make_state(pos, vel)
    assert x.shape == (5, model.n_state)
    np.testing.assert_array_equal(model.positions(x), pos)
    if name == "uav":  # a UAV starts at trim: 12.5 m/s along the given heading, level
        v = model.velocities(x)
        np.testing.assert_allclose(np.hypot(v[:, 0], v[:, 1]), 12.5, rtol=1e-12)
        np.testing.assert_allclose(np.arctan2(v[:, 1], v[:, 0]),
                                   np.arctan2(vel[:, 1], vel[:, 0]), atol=1e-12)
    elif model.velocities is not None:
        np.testing.assert_allclose(model.velocities(x), vel, atol=1e-15)


def test_rk4_is_fourth_order_on_a_harmonic_oscillator():
    def f(t, x, u, p):
        return np.column_stack([x[:, 1], -x[:, 0]])

    errs = []
    for h in (0.1, 0.05, 0.025):
        x = np.array([[1.0, 0.0]])
        for k in range(round(2.0 / h)):
            x = rk4_step(f, k * h, x, None, None, h)
        errs.append(abs(x[0, 0] - math.cos(2.0)))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    np.testing.assert_allclose(orders, 4.0, atol=0.1)


def test_rk4_is_exact_for_a_held_force():
    """Zero-order hold: x(t) = x0 + v0 t + u t^2 / 2m exactly (rounding only)."""
    m = PointMass(m=2.0)
    model = get_model("point_mass")
    x = np.array([[1.0, 2.0, 3.0, 0.5, -1.0, 0.25]])
    u = np.array([[0.3, -0.7, 1.1]])
    h = 0.1
    for k in range(30):
        x = rk4_step(model.f, k * h, x, u, m, h)
    t = 3.0
    np.testing.assert_allclose(x[0, :3], [1, 2, 3] + np.array([0.5, -1, 0.25]) * t
                               + u[0] / 2.0 * t * t / 2, rtol=1e-13)


def _lorenz(t, y):
    s, r, b = 10.0, 28.0, 8 / 3
    y = np.asarray(y).reshape(-1, 3)
    out = np.column_stack([s * (y[:, 1] - y[:, 0]), y[:, 0] * (r - y[:, 2]) - y[:, 1],
                           y[:, 0] * y[:, 1] - b * y[:, 2]])
    return out


@pytest.mark.parametrize(("rtol", "atol"), [(1e-6, 1e-9), (1e-10, 1e-12)])
def test_dopri5_matches_scipy_rk45_step_for_step(rtol, atol):
    """Same tableau, error norm and step control as scipy's RK45: the accepted step count
    and the end state agree (1e-10 relative over 2 s of Lorenz, which amplifies every
    difference)."""
    y0 = np.array([[1.0, 1.0, 1.0], [-2.0, 0.5, 20.0]])
    ours = dopri5(_lorenz, 0.0, y0, 2.0, rtol=rtol, atol=atol)
    ref = solve_ivp(lambda t, y: _lorenz(t, y).ravel(), (0.0, 2.0), y0.ravel(), method="RK45",
                    rtol=rtol, atol=atol)
    assert ours.n_steps == ref.t.size - 1
    np.testing.assert_allclose(ours.x_end.ravel(), ref.y[:, -1], rtol=1e-10, atol=1e-10)


def test_dopri5_dense_output_matches_scipy_dense_output():
    y0 = np.array([[1.0, 1.0, 1.0]])
    t_eval = np.linspace(0.0, 1.5, 37)
    ours = dopri5(_lorenz, 0.0, y0, 1.5, rtol=1e-8, atol=1e-10, t_eval=t_eval)
    ref = solve_ivp(lambda t, y: _lorenz(t, y).ravel(), (0.0, 1.5), y0.ravel(), method="RK45",
                    rtol=1e-8, atol=1e-10, t_eval=t_eval)
    np.testing.assert_allclose(ours.x[:, 0, :], ref.y.T, rtol=1e-9, atol=1e-9)


def test_dopri5_meets_its_tolerance_on_a_damped_oscillator():
    """x'' + 2 z w x' + w^2 x = 0: global error within 100 x rtol of the closed form."""
    w, z = 3.0, 0.1

    def g(t, y):
        return np.column_stack([y[:, 1], -2 * z * w * y[:, 1] - w * w * y[:, 0]])

    t = np.linspace(0, 10, 51)
    res = dopri5(g, 0.0, np.array([[1.0, 0.0]]), 10.0, rtol=1e-9, atol=1e-12, t_eval=t)
    wd = w * math.sqrt(1 - z * z)
    exact = np.exp(-z * w * t) * (np.cos(wd * t) + z * w / wd * np.sin(wd * t))
    np.testing.assert_allclose(res.x[:, 0, 0], exact, atol=1e-7)


def test_dopri5_rejects_bad_tolerances_and_intervals():
    with pytest.raises(ParameterError, match="^rtol: "):
        dopri5(_lorenz, 0.0, np.ones((1, 3)), 1.0, rtol=0.0)
    with pytest.raises(ValueError, match="after"):
        dopri5(_lorenz, 1.0, np.ones((1, 3)), 1.0)


def test_speed_heading_rate_limits_and_short_turn():
    p = PARAMS["speed_heading"]
    x = np.array([[0.0, 0.0, 0.0, 2.0, math.radians(170)], [0.0, 0.0, 0.0, 0.0, 0.0]])
    u = np.array([[2.0, math.radians(-170)], [10.0, 0.0]])
    dx = speed_heading(0.0, x, u, p)
    # 170 -> -170 deg is +20 deg the short way: turn positive, below the rate limit
    assert dx[0, 4] == pytest.approx(0.5 * math.radians(20))
    # a 10 m/s step in speed is capped at 0.981 m/s^2
    assert dx[1, 3] == pytest.approx(0.981)
    # a 180 deg error is limited to 90 deg/s
    x2 = np.array([[0.0, 0.0, 0.0, 1.0, 0.0]])
    dx2 = speed_heading(0.0, x2, np.array([[1.0, math.pi - 1e-9]]), SpeedHeading(5.0, 5.0, 1.0,
                                                                                  math.pi / 2))
    assert abs(dx2[0, 4]) == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(wrap_angle(np.array([3 * math.pi, -3 * math.pi])), -math.pi)


@pytest.mark.parametrize(
    ("build", "key"),
    [
        (lambda: PointMass(m=0.0), "m"),
        (lambda: PointMass(m=float("nan")), "m"),
        (lambda: SpeedHeading(lambda_v=-1.0, lambda_psi=1.0), "lambda_v"),
        (lambda: SpeedHeading(lambda_v=1.0, lambda_psi=1.0, psidot_max=0.0), "psidot_max"),
        (lambda: get_model("point_mas"), "model"),
    ],
)
def test_bad_dynamics_parameters_name_the_parameter(build, key):
    with pytest.raises(ParameterError) as err:
        build()
    assert err.value.key == key
