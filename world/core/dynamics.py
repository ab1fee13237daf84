"""Vehicle dynamics, one signature for every model: ``f(t, x, u, params) -> dx/dt``.

``x`` is the swarm state, shape (N, n_state), one row per agent; ``u`` the commands held
over the step, shape (N, n_input); SI units; time passed in. Every model also says how to
read positions and velocities from its state and how to build a state from them, so one
integrator and one set of tests serve all of them.

Models (thesis equations):

* ``point_mass``: second order, Eqs. 3.1-3.2: state [x y z vx vy vz], input force [N],
  m dv/dt = u.
* ``first_order``: velocity field, Eq. 3.3: state [x y z], input velocity [m/s].
* ``hcw``: a spacecraft relative to a target on a circular orbit, Hill-Clohessy-Wiltshire,
  Eqs. 6.9-6.11 with control (6.36-6.38): state [x y z vx vy vz] in Hill's frame (x radial,
  y along track, z normal), input force [N]; m a = u + the HCW terms.
* ``relative_two_body``: the same spacecraft under the nonlinear relative two-body motion
  (Eq. 6.8) written in the rotating frame, to see the linearisation error of HCW.
* ``l2_linear``: a spacecraft near the Sun-Earth L2 point, the linearised CRTBP, Eqs.
  6.47-6.50: state [x y z vx vy vz] relative to L2 (x along the Sun-Earth line), force [N].
* ``crtbp``: the same spacecraft under the full CRTBP (Eqs. 6.42-6.46) about L2.
* ``uav``: a fixed-wing UAV, linear longitudinal and lateral airframe with its integral LTI
  autopilot (Eqs. 7.1-7.12, :mod:`world.core.uav`), commanded in speed and heading.
* ``speed_heading``: a vehicle commanded in speed and heading, Eqs. 5.22-5.23: state
  [x y z V psi] (V [m/s], psi [rad] from +x towards +y), input [V_d, psi_d]; first-order
  lags with inverse time constants lambda_v, lambda_psi [1/s], rate-limited to
  |dV/dt| <= Vdot_max [m/s^2] and |dpsi/dt| <= psidot_max [rad/s]; moves in the x-y plane.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.validate import check_choice, check_positive, check_positive_or_inf
from world.core.orbital import SunEarth, sun_earth_l2
from world.core.uav import UAVParams, uav, uav_state, uav_velocity

Array = NDArray[np.float64]

__all__ = [
    "MODELS",
    "FirstOrder",
    "Libration",
    "Model",
    "Orbit",
    "PointMass",
    "SpeedHeading",
    "crtbp",
    "first_order",
    "get_model",
    "hcw",
    "l2_linear",
    "point_mass",
    "relative_two_body",
    "speed_heading",
    "wrap_angle",
]


def wrap_angle(a: Array) -> Array:
    """Angle difference wrapped into [-pi, pi) [rad]."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


# --------------------------------------------------------------------------------------
# parameters


@dataclass(frozen=True)
class PointMass:
    """``m`` mass [kg]."""

    m: float

    def __post_init__(self) -> None:
        check_positive("m", self.m)


@dataclass(frozen=True)
class FirstOrder:
    """No parameters: the commanded velocity is the velocity."""


@dataclass(frozen=True)
class Orbit:
    """A spacecraft of mass ``m`` [kg] relative to a target on a circular orbit of radius
    ``R_t`` [m] about a body of gravitational parameter ``mu_g`` [m^3/s^2]."""

    m: float
    R_t: float
    mu_g: float

    def __post_init__(self) -> None:
        check_positive("m", self.m)
        check_positive("R_t", self.R_t)
        check_positive("mu_g", self.mu_g)

    @property
    def omega(self) -> float:
        """Mean motion [rad/s]."""
        return math.sqrt(self.mu_g / self.R_t**3)


@dataclass(frozen=True)
class SpeedHeading:
    """Speed/heading vehicle of Section 5.4 (Table 5.3: lambda_v = lambda_psi = 0.5 1/s,
    V_max = 3 m/s, Vdot_max = 0.981 m/s^2, psidot_max = 90 deg/s)."""

    lambda_v: float
    lambda_psi: float
    Vdot_max: float = math.inf
    psidot_max: float = math.inf

    def __post_init__(self) -> None:
        check_positive("lambda_v", self.lambda_v)
        check_positive("lambda_psi", self.lambda_psi)
        check_positive_or_inf("Vdot_max", self.Vdot_max)
        check_positive_or_inf("psidot_max", self.psidot_max)


# --------------------------------------------------------------------------------------
# right-hand sides


def point_mass(t: float, x: Array, u: Array, p: PointMass) -> Array:
    """Eqs. 3.1-3.2: d/dt [pos, vel] = [vel, u / m]. x (N, 6), u (N, 3) [N]."""
    dx = np.empty_like(x)
    dx[:, :3] = x[:, 3:]
    dx[:, 3:] = u / p.m
    return dx


def first_order(t: float, x: Array, u: Array, p: FirstOrder) -> Array:
    """Eq. 3.3: d/dt pos = u. x (N, 3), u (N, 3) [m/s]."""
    return np.array(u, dtype=np.float64, copy=True)


def hcw(t: float, x: Array, u: Array, p: Orbit) -> Array:
    """Eqs. 6.36-6.38 (HCW, 6.9-6.11, with control): x (N, 6), u (N, 3) force [N]."""
    w = p.omega
    dx = np.empty_like(x)
    dx[:, :3] = x[:, 3:]
    dx[:, 3] = 2 * w * x[:, 4] + 3 * w * w * x[:, 0] + u[:, 0] / p.m
    dx[:, 4] = -2 * w * x[:, 3] + u[:, 1] / p.m
    dx[:, 5] = -w * w * x[:, 2] + u[:, 2] / p.m
    return dx


def relative_two_body(t: float, x: Array, u: Array, p: Orbit) -> Array:
    """Eq. 6.8 in the rotating Hill frame (circular reference orbit, no linearisation):
    x'' - 2w y' - w^2 x = -mu (R_t + x) / r_c^3 + mu / R_t^2, y'' + 2w x' - w^2 y =
    -mu y / r_c^3, z'' = -mu z / r_c^3, with r_c = |(R_t + x, y, z)|; plus u / m."""
    w, mu, R = p.omega, p.mu_g, p.R_t
    X, Y, Z = x[:, 0], x[:, 1], x[:, 2]
    rc3 = np.hypot(np.hypot(R + X, Y), Z) ** 3
    dx = np.empty_like(x)
    dx[:, :3] = x[:, 3:]
    dx[:, 3] = 2 * w * x[:, 4] + w * w * X - mu * (R + X) / rc3 + mu / R**2 + u[:, 0] / p.m
    dx[:, 4] = -2 * w * x[:, 3] + w * w * Y - mu * Y / rc3 + u[:, 1] / p.m
    dx[:, 5] = -mu * Z / rc3 + u[:, 2] / p.m
    return dx


@dataclass(frozen=True)
class Libration:
    """A spacecraft of mass ``m`` [kg] near the Sun-Earth L2 point (Section 6.3)."""

    m: float

    def __post_init__(self) -> None:
        check_positive("m", self.m)


def _l2():
    X, mu_o2 = sun_earth_l2()  # cached: found once
    return SunEarth, X, mu_o2


def l2_linear(t: float, x: Array, u: Array, p: Libration) -> Array:
    """Eqs. 6.47-6.49 with control: x'' = 2w y' + (w^2 + 2 mu_o^2) x + u_x/m,
    y'' = -2w x' - (mu_o^2 - w^2) y + u_y/m, z'' = -mu_o^2 z + u_z/m."""
    se, _, mu2 = _l2()
    w = se.omega
    dx = np.empty_like(x)
    dx[:, :3] = x[:, 3:]
    dx[:, 3] = 2 * w * x[:, 4] + (w * w + 2 * mu2) * x[:, 0] + u[:, 0] / p.m
    dx[:, 4] = -2 * w * x[:, 3] - (mu2 - w * w) * x[:, 1] + u[:, 1] / p.m
    dx[:, 5] = -mu2 * x[:, 2] + u[:, 2] / p.m
    return dx


def crtbp(t: float, x: Array, u: Array, p: Libration) -> Array:
    """Eqs. 6.42-6.46 for a spacecraft at X = X_L2 + x (relative state about L2)."""
    se, X_L2, _ = _l2()
    w = se.omega
    X, Y, Z = X_L2 + x[:, 0], x[:, 1], x[:, 2]
    rS3 = np.hypot(np.hypot(X - se.D_S, Y), Z) ** 3
    rE3 = np.hypot(np.hypot(X + se.D_E, Y), Z) ** 3
    dx = np.empty_like(x)
    dx[:, :3] = x[:, 3:]
    dx[:, 3] = (2 * w * x[:, 4] + w * w * X - se.mu_S * (X - se.D_S) / rS3
                - se.mu_E * (X + se.D_E) / rE3 + u[:, 0] / p.m)
    dx[:, 4] = (-2 * w * x[:, 3] + w * w * Y - se.mu_S * Y / rS3 - se.mu_E * Y / rE3
                + u[:, 1] / p.m)
    dx[:, 5] = -se.mu_S * Z / rS3 - se.mu_E * Z / rE3 + u[:, 2] / p.m
    return dx


def speed_heading(t: float, x: Array, u: Array, p: SpeedHeading) -> Array:
    """Eq. 5.23 with its rate limits. x (N, 5) [x y z V psi], u (N, 2) [V_d, psi_d].

    The heading error is wrapped into [-pi, pi) so the vehicle turns the short way
    (Eq. 5.23 writes psi - psi_d; with headings from atan2 this is what it means).
    """
    V, psi = x[:, 3], x[:, 4]
    dx = np.zeros_like(x)
    dx[:, 0] = V * np.cos(psi)
    dx[:, 1] = V * np.sin(psi)
    dx[:, 3] = np.clip(-p.lambda_v * (V - u[:, 0]), -p.Vdot_max, p.Vdot_max)
    dx[:, 4] = np.clip(-p.lambda_psi * wrap_angle(psi - u[:, 1]), -p.psidot_max, p.psidot_max)
    return dx


# --------------------------------------------------------------------------------------
# state layout per model


def _pm_state(pos: Array, vel: Array) -> Array:
    return np.concatenate([pos, vel], axis=1)


def _fo_state(pos: Array, vel: Array) -> Array:
    return np.array(pos, dtype=np.float64, copy=True)


def _sh_state(pos: Array, vel: Array) -> Array:
    V = np.hypot(vel[:, 0], vel[:, 1])
    psi = np.arctan2(vel[:, 1], vel[:, 0])
    return np.column_stack([pos, V, psi])


def _sh_velocity(x: Array) -> Array:
    v = np.zeros((x.shape[0], 3))
    v[:, 0] = x[:, 3] * np.cos(x[:, 4])
    v[:, 1] = x[:, 3] * np.sin(x[:, 4])
    return v


@dataclass(frozen=True)
class Model:
    """A dynamics model: its right-hand side and its state layout."""

    name: str
    f: Callable[[float, Array, Array, Any], Array]
    params: type
    n_state: int
    n_input: int
    #: (N, n_state) -> (N, 3) [m]
    positions: Callable[[Array], Array]
    #: (N, n_state) -> (N, 3) [m/s]; for first_order the velocity is the last command,
    #: which the state does not hold: the simulator keeps it
    velocities: Callable[[Array], Array] | None
    #: (pos (N,3), vel (N,3)) -> (N, n_state)
    make_state: Callable[[Array, Array], Array]
    equations: str


def _translational(name: str, f, params: type, equations: str) -> Model:
    """A model whose state is [position, velocity] (N, 6) and whose input is a force (N, 3)."""
    return Model(name, f, params, 6, 3, lambda x: x[:, :3], lambda x: x[:, 3:], _pm_state,
                 equations)


MODELS: Mapping[str, Model] = {
    "point_mass": _translational("point_mass", point_mass, PointMass, "3.1-3.2"),
    "first_order": Model(
        "first_order", first_order, FirstOrder, 3, 3,
        lambda x: x[:, :3], None, _fo_state, "3.3",
    ),
    "speed_heading": Model(
        "speed_heading", speed_heading, SpeedHeading, 5, 2,
        lambda x: x[:, :3], _sh_velocity, _sh_state, "5.22-5.23",
    ),
    "hcw": _translational("hcw", hcw, Orbit, "6.9-6.11, 6.36-6.38"),
    "relative_two_body": _translational("relative_two_body", relative_two_body, Orbit, "6.8"),
    "l2_linear": _translational("l2_linear", l2_linear, Libration, "6.47-6.50"),
    "crtbp": _translational("crtbp", crtbp, Libration, "6.42-6.46"),
    "uav": Model(
        "uav", uav, UAVParams, 16, 2,
        lambda x: x[:, :3], uav_velocity, uav_state, "7.1-7.12",
    ),
}


def get_model(name: str) -> Model:
    """The model called ``name`` (``dynamics.model`` in a scenario)."""
    return MODELS[check_choice("model", name, MODELS)]
