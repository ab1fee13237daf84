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

import _world_dynamics as _native
import numpy as np
from numpy.typing import NDArray

from swarm_protocol.setpoint import through_wire
from swarm_protocol.validate import check_choice, check_positive, check_positive_or_inf
from world.core.orbital import SunEarth, sun_earth_l2
from world.core.uav import U0, UAVParams, uav_state, vector_offsets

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
    "uav",
    "uav_surfaces",
    "uav_velocity",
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

    def vector(self) -> Array:
        """[m] for the compiled right-hand side."""
        return np.array([self.m])


@dataclass(frozen=True)
class FirstOrder:
    """No parameters: the commanded velocity is the velocity."""

    def vector(self) -> Array:
        return np.zeros(0)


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

    def vector(self) -> Array:
        """[m, omega, mu_g, R_t] for the compiled right-hand side."""
        return np.array([self.m, self.omega, self.mu_g, self.R_t])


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

    def vector(self) -> Array:
        """[lambda_v, lambda_psi, Vdot_max, psidot_max] for the compiled right-hand side."""
        return np.array([self.lambda_v, self.lambda_psi, self.Vdot_max, self.psidot_max])


@dataclass(frozen=True)
class Libration:
    """A spacecraft of mass ``m`` [kg] near the Sun-Earth L2 point (Section 6.3)."""

    m: float

    def __post_init__(self) -> None:
        check_positive("m", self.m)

    def vector(self) -> Array:
        """[m, omega, mu_o^2, X_L2, D_S, D_E, mu_S, mu_E] for the compiled right-hand side
        (L2 found by root finding once, :func:`world.core.orbital.sun_earth_l2`)."""
        se = SunEarth
        X_L2, mu_o2 = sun_earth_l2()
        return np.array([self.m, se.omega, mu_o2, X_L2, se.D_S, se.D_E, se.mu_S, se.mu_E])


# --------------------------------------------------------------------------------------
# right-hand sides: compiled (world/core/_dynamics.c, the module _world_dynamics), one row per
# agent in a fixed order, p the model's parameter vector (``Params.vector()``). The C is the
# one implementation of each model: the batch simulator's two modes, the world's hold and
# these functions all call it.

#: the kernels, indexed by Model.kind
POINT_MASS, FIRST_ORDER, SPEED_HEADING, HCW, RELATIVE_TWO_BODY, L2_LINEAR, CRTBP, UAV = range(8)

#: the UAV parameter vector's blocks, in the order _world_dynamics.configure takes them
_UAV_BLOCKS = ("A_lon", "B_lon", "A_lat", "B_lat", "K1_lon", "K2_lon", "K1_lat", "K2_lat", "lo",
               "hi", "V_max", "u0")
_native.configure([vector_offsets()[b] for b in _UAV_BLOCKS])

_DOCS = {
    POINT_MASS: "Eqs. 3.1-3.2: d/dt [pos, vel] = [vel, u / m]; p = [m].",
    FIRST_ORDER: "Eq. 3.3: d/dt pos = u [m/s].",
    SPEED_HEADING: """Eq. 5.23 with its rate limits: x [x y z V psi], u [V_d, psi_d];
    p = [lambda_v, lambda_psi, Vdot_max, psidot_max]. The heading error is wrapped into
    [-pi, pi) so the vehicle turns the short way (Eq. 5.23 writes psi - psi_d; with
    headings from atan2 this is what it means).""",
    HCW: "Eqs. 6.36-6.38 (HCW, 6.9-6.11, with control), force u [N]; p = [m, w, mu_g, R_t].",
    RELATIVE_TWO_BODY: """Eq. 6.8 in the rotating Hill frame (circular reference orbit, no
    linearisation): x'' - 2w y' - w^2 x = -mu (R_t + x) / r_c^3 + mu / R_t^2, y'' + 2w x' -
    w^2 y = -mu y / r_c^3, z'' = -mu z / r_c^3, with r_c = |(R_t + x, y, z)|; plus u / m.""",
    L2_LINEAR: """Eqs. 6.47-6.49 with control: x'' = 2w y' + (w^2 + 2 mu_o^2) x + u_x/m,
    y'' = -2w x' - (mu_o^2 - w^2) y + u_y/m, z'' = -mu_o^2 z + u_z/m (Libration.vector).""",
    CRTBP: """Eqs. 6.42-6.46 for a spacecraft at X = X_L2 + x (relative state about L2): the
    Sun at +D_S, the Earth at -D_E, rotating at w (Libration.vector).""",
    UAV: """A fixed-wing UAV under its autopilot (Eqs. 7.1-7.12, :mod:`world.core.uav`):
    state (16,) [x y h | u w q theta | v p r phi psi | int e_u e_theta e_phi e_psi],
    guidance u = (V_d [m/s], psi_d [rad]), theta_d = 0 (level flight, the thesis's), or u
    (N, 3) with the autopilot's pitch reference theta_d [rad] as its third column (the
    world's GUIDED and CRUISE altitude loop, world.autopilot); p = UAVParams.vector(). The
    servo's integrators of a group hold while its surfaces are at a limit (anti-windup).""",
}


def _f64(a: Array) -> Array:
    return np.ascontiguousarray(a, dtype=np.float64)


def _rhs(kind: int, t: float, x: Array, u: Array, vector: Array) -> Array:
    """f(t, x, u) of the model ``kind`` with its parameter vector, (N, n_state)."""
    x = _f64(x)
    out = np.empty_like(x)
    _native.rhs(kind, float(t), x, _f64(u), vector, out)
    return out


def uav_velocity(x: Array) -> Array:
    """The ground velocity (N, 3) [m/s] of UAV states x (N, 16) (compiled): x' = (u0 + u)
    cos psi - v sin psi, y' = (u0 + u) sin psi + v cos psi, h' = u0 theta - w."""
    x = _f64(x)
    out = np.empty((x.shape[0], 3))
    _native.uav_velocity(x, U0, out)
    return out


def _numpy_rhs(kind: int, name: str):
    """The model's f(t, x, u, params) -> dx/dt over numpy arrays."""

    def f(t: float, x: Array, u: Array, p: Any) -> Array:
        return _rhs(kind, t, x, u, p.vector())

    f.__name__ = f.__qualname__ = name
    f.__doc__ = _DOCS[kind]
    return f


point_mass = _numpy_rhs(POINT_MASS, "point_mass")
first_order = _numpy_rhs(FIRST_ORDER, "first_order")
speed_heading = _numpy_rhs(SPEED_HEADING, "speed_heading")
hcw = _numpy_rhs(HCW, "hcw")
relative_two_body = _numpy_rhs(RELATIVE_TWO_BODY, "relative_two_body")
l2_linear = _numpy_rhs(L2_LINEAR, "l2_linear")
crtbp = _numpy_rhs(CRTBP, "crtbp")
uav = _numpy_rhs(UAV, "uav")


def uav_surfaces(x: Array, p: UAVParams) -> tuple[Array, Array, Array, Array]:
    """The autopilot's outputs, saturated: [delta_e, delta_t] (N, 2), [delta_a, delta_r]
    (N, 2), and per UAV whether the longitudinal / lateral group is at a limit (N,)."""
    x = _f64(x)
    d, held = np.empty((x.shape[0], 4)), np.empty((x.shape[0], 2))
    _native.surfaces(x, p.vector(), d, held)
    return d[:, :2], d[:, 2:], held[:, 0] != 0.0, held[:, 1] != 0.0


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


_NUMPY_RHS = (point_mass, first_order, speed_heading, hcw, relative_two_body, l2_linear,
              crtbp, uav)


@dataclass(frozen=True)
class Model:
    """A dynamics model: its right-hand side (``kind``, the compiled kernel) and its state
    layout."""

    name: str
    kind: int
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
    #: commands (N, n_input) -> as the vehicle receives them (a UAV's autopilot: float32
    #: MAVLink setpoints, :func:`swarm_protocol.setpoint.through_wire`); None: as they are
    wire: Callable[[Array], Array] | None = None

    @property
    def f(self) -> Callable[[float, Array, Array, Any], Array]:
        """f(t, x (N, n_state), u (N, n_input), params) -> dx/dt (N, n_state)."""
        return _NUMPY_RHS[self.kind]

    def velocity(self, x: Array, u: Array) -> Array:
        """Velocities (N, 3) [m/s] of states x: from the state, or, for a first-order model
        (whose state does not hold it), the command u in force."""
        return self.velocities(x) if self.velocities is not None else u

    def rhs(self, t: float, x: Array, u: Array, vector: Array) -> Array:
        """f(t, x, u) with the parameters as ``vector`` = params.vector() (made once by a
        caller that evaluates f many times)."""
        return _rhs(self.kind, t, x, u, vector)

    def defect(self, t: float, x: Array, u_old: Array, u_new: Array, vector: Array) -> float:
        """max |f(t, x, u_new) - f(t, x, u_old)| over every element (compiled; NaN if one
        is): how far a command change moves the state's derivative."""
        return _native.defect(self.kind, float(t), _f64(x), _f64(u_old), _f64(u_new), vector)

    def hold(self, t: float, x: Array, u: Array, vector: Array, h: float, n: int) -> Array:
        """x after n RK4 steps of h [s] from t with u held (compiled; ``vector`` =
        params.vector()). Equals n calls of integrate.rk4_step(self.f, ...)."""
        x = _f64(x)
        out = np.empty_like(x)
        _native.hold(self.kind, float(t), x, _f64(u), vector, float(h), int(n), out)
        return out


def _translational(name: str, kind: int, params: type, equations: str) -> Model:
    """A model whose state is [position, velocity] (N, 6) and whose input is a force (N, 3)."""
    return Model(name, kind, params, 6, 3, lambda x: x[:, :3], lambda x: x[:, 3:], _pm_state,
                 equations)


MODELS: Mapping[str, Model] = {
    "point_mass": _translational("point_mass", POINT_MASS, PointMass, "3.1-3.2"),
    "first_order": Model(
        "first_order", FIRST_ORDER, FirstOrder, 3, 3,
        lambda x: x[:, :3], None, _fo_state, "3.3",
    ),
    "speed_heading": Model(
        "speed_heading", SPEED_HEADING, SpeedHeading, 5, 2,
        lambda x: x[:, :3], _sh_velocity, _sh_state, "5.22-5.23",
    ),
    "hcw": _translational("hcw", HCW, Orbit, "6.9-6.11, 6.36-6.38"),
    "relative_two_body": _translational("relative_two_body", RELATIVE_TWO_BODY, Orbit, "6.8"),
    "l2_linear": _translational("l2_linear", L2_LINEAR, Libration, "6.47-6.50"),
    "crtbp": _translational("crtbp", CRTBP, Libration, "6.42-6.46"),
    "uav": Model(
        "uav", UAV, UAVParams, 16, 2,
        lambda x: x[:, :3], uav_velocity, uav_state, "7.1-7.12", through_wire,
    ),
}


def get_model(name: str) -> Model:
    """The model called ``name`` (``dynamics.model`` in a scenario)."""
    return MODELS[check_choice("model", name, MODELS)]


#: the time constant of the vehicles' own failsafe brake [s]
T_BRAKE = 1.0


def failsafe_input(model: Model, x: Array, params: Any) -> Array:
    """What a vehicle does on its own when its companion computer asks for failsafe
    (stale data), from its true state x (N, n_state) -> u (N, n_input): a second-order
    vehicle brakes, u = -m v / T_BRAKE; a velocity-field agent stops; a speed/heading
    vehicle halves its speed and holds its heading; a UAV slows to trim speed (it cannot
    stop) and holds its heading."""
    n = x.shape[0]
    if model.name == "first_order":
        return np.zeros((n, 3))
    if model.name == "speed_heading":
        return np.column_stack([0.5 * x[:, 3], x[:, 4]])
    if model.name == "uav":
        return np.column_stack([np.full(n, U0), x[:, 11]])
    return -params.m * x[:, 3:6] / T_BRAKE
