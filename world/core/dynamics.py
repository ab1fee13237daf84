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

import numba
import numpy as np
from numpy.typing import NDArray

from swarm_protocol.setpoint import through_wire
from swarm_protocol.validate import check_choice, check_positive, check_positive_or_inf
from world.core.orbital import SunEarth, sun_earth_l2
from world.core.uav import U0, UAVParams, uav_state, uav_velocity, vector_offsets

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
# right-hand sides: compiled kernels (t, x (N, n_state), u (N, n_input), p, out) -> None,
# one row per agent in a fixed order, p the model's parameter vector (``Params.vector()``).
# They all live in this file with the RK4 hold that calls them: numba's cache checks only
# the file a function is defined in, so this keeps a cached hold from going stale.


@numba.njit(cache=True, nogil=True)
def _point_mass(t, x, u, p, out):
    """Eqs. 3.1-3.2: d/dt [pos, vel] = [vel, u / m]; p = [m]."""
    for i in range(x.shape[0]):
        for k in range(3):
            out[i, k] = x[i, 3 + k]
            out[i, 3 + k] = u[i, k] / p[0]


@numba.njit(cache=True, nogil=True)
def _first_order(t, x, u, p, out):
    """Eq. 3.3: d/dt pos = u [m/s]."""
    for i in range(x.shape[0]):
        for k in range(3):
            out[i, k] = u[i, k]


@numba.njit(cache=True, nogil=True)
def _wrap(a):
    """a wrapped into [-pi, pi) [rad] (Python's float modulo, as numpy's)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True, nogil=True)
def _clip(a, lo, hi):
    return min(max(a, lo), hi)


@numba.njit(cache=True, nogil=True)
def _speed_heading(t, x, u, p, out):
    """Eq. 5.23 with its rate limits: x [x y z V psi], u [V_d, psi_d];
    p = [lambda_v, lambda_psi, Vdot_max, psidot_max]. The heading error is wrapped into
    [-pi, pi) so the vehicle turns the short way (Eq. 5.23 writes psi - psi_d; with
    headings from atan2 this is what it means)."""
    for i in range(x.shape[0]):
        V, psi = x[i, 3], x[i, 4]
        out[i, 0] = V * math.cos(psi)
        out[i, 1] = V * math.sin(psi)
        out[i, 2] = 0.0
        out[i, 3] = _clip(-p[0] * (V - u[i, 0]), -p[2], p[2])
        out[i, 4] = _clip(-p[1] * _wrap(psi - u[i, 1]), -p[3], p[3])


@numba.njit(cache=True, nogil=True)
def _hcw(t, x, u, p, out):
    """Eqs. 6.36-6.38 (HCW, 6.9-6.11, with control), force u [N]; p = [m, w, mu_g, R_t]."""
    m, w = p[0], p[1]
    for i in range(x.shape[0]):
        for k in range(3):
            out[i, k] = x[i, 3 + k]
        out[i, 3] = 2 * w * x[i, 4] + 3 * w * w * x[i, 0] + u[i, 0] / m
        out[i, 4] = -2 * w * x[i, 3] + u[i, 1] / m
        out[i, 5] = -w * w * x[i, 2] + u[i, 2] / m


@numba.njit(cache=True, nogil=True)
def _relative_two_body(t, x, u, p, out):
    """Eq. 6.8 in the rotating Hill frame (circular reference orbit, no linearisation):
    x'' - 2w y' - w^2 x = -mu (R_t + x) / r_c^3 + mu / R_t^2, y'' + 2w x' - w^2 y =
    -mu y / r_c^3, z'' = -mu z / r_c^3, with r_c = |(R_t + x, y, z)|; plus u / m."""
    m, w, mu, R = p[0], p[1], p[2], p[3]
    for i in range(x.shape[0]):
        X, Y, Z = x[i, 0], x[i, 1], x[i, 2]
        rc3 = math.hypot(math.hypot(R + X, Y), Z) ** 3
        for k in range(3):
            out[i, k] = x[i, 3 + k]
        out[i, 3] = 2 * w * x[i, 4] + w * w * X - mu * (R + X) / rc3 + mu / R**2 + u[i, 0] / m
        out[i, 4] = -2 * w * x[i, 3] + w * w * Y - mu * Y / rc3 + u[i, 1] / m
        out[i, 5] = -mu * Z / rc3 + u[i, 2] / m


@numba.njit(cache=True, nogil=True)
def _l2_linear(t, x, u, p, out):
    """Eqs. 6.47-6.49 with control: x'' = 2w y' + (w^2 + 2 mu_o^2) x + u_x/m,
    y'' = -2w x' - (mu_o^2 - w^2) y + u_y/m, z'' = -mu_o^2 z + u_z/m (Libration.vector)."""
    m, w, mu2 = p[0], p[1], p[2]
    for i in range(x.shape[0]):
        for k in range(3):
            out[i, k] = x[i, 3 + k]
        out[i, 3] = 2 * w * x[i, 4] + (w * w + 2 * mu2) * x[i, 0] + u[i, 0] / m
        out[i, 4] = -2 * w * x[i, 3] - (mu2 - w * w) * x[i, 1] + u[i, 1] / m
        out[i, 5] = -mu2 * x[i, 2] + u[i, 2] / m


@numba.njit(cache=True, nogil=True)
def _crtbp(t, x, u, p, out):
    """Eqs. 6.42-6.46 for a spacecraft at X = X_L2 + x (relative state about L2): the Sun
    at +D_S, the Earth at -D_E, rotating at w (Libration.vector)."""
    m, w, X_L2, D_S, D_E, mu_S, mu_E = p[0], p[1], p[3], p[4], p[5], p[6], p[7]
    for i in range(x.shape[0]):
        X, Y, Z = X_L2 + x[i, 0], x[i, 1], x[i, 2]
        rS3 = math.hypot(math.hypot(X - D_S, Y), Z) ** 3
        rE3 = math.hypot(math.hypot(X + D_E, Y), Z) ** 3
        for k in range(3):
            out[i, k] = x[i, 3 + k]
        out[i, 3] = (2 * w * x[i, 4] + w * w * X - mu_S * (X - D_S) / rS3
                     - mu_E * (X + D_E) / rE3 + u[i, 0] / m)
        out[i, 4] = (-2 * w * x[i, 3] + w * w * Y - mu_S * Y / rS3 - mu_E * Y / rE3
                     + u[i, 1] / m)
        out[i, 5] = -mu_S * Z / rS3 - mu_E * Z / rE3 + u[i, 2] / m


_UO = vector_offsets()  # the UAV parameter vector's blocks (world.core.uav.VECTOR_LAYOUT)
_A_LON, _B_LON, _A_LAT, _B_LAT = _UO["A_lon"], _UO["B_lon"], _UO["A_lat"], _UO["B_lat"]
_K1_LON, _K2_LON, _K1_LAT, _K2_LAT = _UO["K1_lon"], _UO["K2_lon"], _UO["K1_lat"], _UO["K2_lat"]
_LO, _HI, _VMAX, _U0 = _UO["lo"], _UO["hi"], _UO["V_max"], _UO["u0"]


@numba.njit(cache=True, nogil=True)
def _dot(p, at, row, n, x, i, k0):
    """sum_k p[at + row n + k] x[i, k0 + k], k = 0 .. n-1 in that order (a row of a
    row-major block of p times a stretch of state row i)."""
    s = 0.0
    for k in range(n):
        s += p[at + row * n + k] * x[i, k0 + k]
    return s


@numba.njit(cache=True, nogil=True)
def _autopilot(x, i, p, d):
    """Eq. 7.12 for UAV i, saturated (Section 7.4): d[0:2] = [delta_e, delta_t],
    d[2:4] = [delta_a, delta_r]; returns whether the longitudinal / lateral group is at a
    limit. u = -K1 x - K2 int(e), longitudinal on [u w q theta], lateral on [v p r phi psi]."""
    held_lon, held_lat = False, False
    for r in range(2):
        raw = -_dot(p, _K1_LON, r, 4, x, i, 3) - _dot(p, _K2_LON, r, 2, x, i, 12)
        d[r] = _clip(raw, p[_LO + r], p[_HI + r])
        held_lon = held_lon or d[r] != raw
        raw = -_dot(p, _K1_LAT, r, 5, x, i, 7) - _dot(p, _K2_LAT, r, 2, x, i, 14)
        d[2 + r] = _clip(raw, p[_LO + 2 + r], p[_HI + 2 + r])
        held_lat = held_lat or d[2 + r] != raw
    return held_lon, held_lat


@numba.njit(cache=True, nogil=True)
def _uav(t, x, u, p, out):
    """A fixed-wing UAV under its autopilot (Eqs. 7.1-7.12, :mod:`world.core.uav`): state
    (16,) [x y h | u w q theta | v p r phi psi | int e_u e_theta e_phi e_psi], guidance
    u = (V_d [m/s], psi_d [rad]); p = UAVParams.vector()."""
    d = np.empty(4)
    u0 = p[_U0]
    for i in range(x.shape[0]):
        held_lon, held_lat = _autopilot(x, i, p, d)
        for r in range(4):  # Eq. 7.1: [u w q theta]' = A x + B [delta_e delta_t]
            out[i, 3 + r] = (_dot(p, _A_LON, r, 4, x, i, 3)
                             + (p[_B_LON + 2 * r] * d[0] + p[_B_LON + 2 * r + 1] * d[1]))
        for r in range(5):  # Eq. 7.2: [v p r phi psi]' = A x + B [delta_a delta_r]
            out[i, 7 + r] = (_dot(p, _A_LAT, r, 5, x, i, 7)
                             + (p[_B_LAT + 2 * r] * d[2] + p[_B_LAT + 2 * r + 1] * d[3]))
        speed, psi, v = u0 + x[i, 3], x[i, 11], x[i, 7]
        out[i, 0] = speed * math.cos(psi) - v * math.sin(psi)
        out[i, 1] = speed * math.sin(psi) + v * math.cos(psi)
        out[i, 2] = u0 * x[i, 6] - x[i, 4]
        # the servo's errors (Eq. 7.7): u - (V_d - u0), theta - 0, phi - 0, psi - psi_d
        # (wrapped); anti-windup (conditional integration): while a group's surface is at
        # its limit its integrators hold, so a request the actuators cannot meet (slowing by
        # more than -0.35 N of thrust allows) does not wind them up into a divergence
        if held_lon:
            out[i, 12], out[i, 13] = 0.0, 0.0
        else:
            out[i, 12] = x[i, 3] - (min(u[i, 0], p[_VMAX]) - u0)
            out[i, 13] = x[i, 6]
        if held_lat:
            out[i, 14], out[i, 15] = 0.0, 0.0
        else:
            out[i, 14] = x[i, 10]
            out[i, 15] = _wrap(psi - u[i, 1])


@numba.njit(cache=True, nogil=True)
def _uav_surfaces(x, p, d, held):
    """The autopilot's saturated outputs for every UAV: d (N, 4), held (N, 2)."""
    for i in range(x.shape[0]):
        held[i, 0], held[i, 1] = _autopilot(x, i, p, d[i])


#: the kernels, indexed by Model.kind
POINT_MASS, FIRST_ORDER, SPEED_HEADING, HCW, RELATIVE_TWO_BODY, L2_LINEAR, CRTBP, UAV = range(8)


@numba.njit(cache=True, nogil=True)
def _rhs(kind, t, x, u, p, out):
    if kind == POINT_MASS:
        _point_mass(t, x, u, p, out)
    elif kind == FIRST_ORDER:
        _first_order(t, x, u, p, out)
    elif kind == SPEED_HEADING:
        _speed_heading(t, x, u, p, out)
    elif kind == HCW:
        _hcw(t, x, u, p, out)
    elif kind == RELATIVE_TWO_BODY:
        _relative_two_body(t, x, u, p, out)
    elif kind == L2_LINEAR:
        _l2_linear(t, x, u, p, out)
    elif kind == CRTBP:
        _crtbp(t, x, u, p, out)
    else:
        _uav(t, x, u, p, out)


@numba.njit(cache=True, nogil=True)
def _rk4_hold(kind, t, x, u, p, h, n):
    """n classical RK4 steps of size h [s] from t with u held (zero-order hold): the same
    arithmetic, element by element, as world.core.integrate.rk4_step applied n times."""
    x = x.copy()
    k1, k2, k3, k4, y = (np.empty_like(x), np.empty_like(x), np.empty_like(x),
                         np.empty_like(x), np.empty_like(x))
    N, m = x.shape
    for s in range(n):
        ts = t + s * h
        _rhs(kind, ts, x, u, p, k1)
        for i in range(N):
            for j in range(m):
                y[i, j] = x[i, j] + (0.5 * h) * k1[i, j]
        _rhs(kind, ts + 0.5 * h, y, u, p, k2)
        for i in range(N):
            for j in range(m):
                y[i, j] = x[i, j] + (0.5 * h) * k2[i, j]
        _rhs(kind, ts + 0.5 * h, y, u, p, k3)
        for i in range(N):
            for j in range(m):
                y[i, j] = x[i, j] + h * k3[i, j]
        _rhs(kind, ts + h, y, u, p, k4)
        for i in range(N):
            for j in range(m):
                x[i, j] = x[i, j] + (h / 6.0) * (k1[i, j] + 2.0 * k2[i, j] + 2.0 * k3[i, j]
                                                 + k4[i, j])
    return x


def _f64(a: Array) -> Array:
    return np.ascontiguousarray(a, dtype=np.float64)


def _numpy_rhs(kind: int, name: str, doc: str | None):
    """The model's f(t, x, u, params) -> dx/dt over numpy arrays, from its kernel."""

    def f(t: float, x: Array, u: Array, p: Any) -> Array:
        x = _f64(x)
        out = np.empty_like(x)
        _rhs(kind, float(t), x, _f64(u), p.vector(), out)
        return out

    f.__name__ = f.__qualname__ = name
    f.__doc__ = doc
    return f


point_mass = _numpy_rhs(POINT_MASS, "point_mass", _point_mass.__doc__)
first_order = _numpy_rhs(FIRST_ORDER, "first_order", _first_order.__doc__)
speed_heading = _numpy_rhs(SPEED_HEADING, "speed_heading", _speed_heading.__doc__)
hcw = _numpy_rhs(HCW, "hcw", _hcw.__doc__)
relative_two_body = _numpy_rhs(RELATIVE_TWO_BODY, "relative_two_body",
                               _relative_two_body.__doc__)
l2_linear = _numpy_rhs(L2_LINEAR, "l2_linear", _l2_linear.__doc__)
crtbp = _numpy_rhs(CRTBP, "crtbp", _crtbp.__doc__)
uav = _numpy_rhs(UAV, "uav", _uav.__doc__)


def uav_surfaces(x: Array, p: UAVParams) -> tuple[Array, Array, Array, Array]:
    """The autopilot's outputs, saturated: [delta_e, delta_t] (N, 2), [delta_a, delta_r]
    (N, 2), and per UAV whether the longitudinal / lateral group is at a limit (N,)."""
    x = _f64(x)
    d, held = np.empty((x.shape[0], 4)), np.empty((x.shape[0], 2), dtype=np.bool_)
    _uav_surfaces(x, p.vector(), d, held)
    return d[:, :2], d[:, 2:], held[:, 0], held[:, 1]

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

    def hold(self, t: float, x: Array, u: Array, vector: Array, h: float, n: int) -> Array:
        """x after n RK4 steps of h [s] from t with u held (compiled; ``vector`` =
        params.vector()). Equals n calls of integrate.rk4_step(self.f, ...)."""
        return _rk4_hold(self.kind, float(t), _f64(x), _f64(u), vector, float(h), int(n))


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
