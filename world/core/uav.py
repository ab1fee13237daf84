"""A small fixed-wing UAV and its autopilot (thesis chapter 7): the world's side of a UAV.

* The airframe: the linear, decoupled longitudinal (Eq. 7.1) and lateral (Eq. 7.2) models
  about straight and level trim at u0 = 12.5 m/s, with the stability derivatives of Tables
  7.1 and 7.2 (430 g, 1 m span). States are deviations from trim:
  longitudinal [u w q theta] (m/s, m/s, rad/s, rad), inputs [delta_e (rad), delta_t (N)];
  lateral [v p r phi psi] (m/s, rad/s, rad/s, rad, rad), inputs [delta_a, delta_r] (rad).
* The autopilot: the integral LTI servo of Eqs. 7.10-7.12, u = -K1 x - K2 int(e), tracking
  (u, theta) longitudinally and (phi, psi) laterally; K = [K1 K2] by pole placement on the
  augmented system [[A, 0], [C, 0]], [[B], [0]] (scipy.signal.place_poles), which is
  controllable when Eq. 7.11's matrix has full rank n + p.
* Saturation: delta_e within +-0.35 rad, delta_a, delta_r within +-0.79 rad, thrust
  -0.35 ... 5.45 N (Section 7.4), with anti-windup (the thesis does not say what it used;
  without one a 0.9 m/s slow-down saturates the thrust and the loop diverges).
* Position from the perturbed speed and heading: x' = (u0 + u) cos psi - v sin psi,
  y' = (u0 + u) sin psi + v cos psi, and the height h' = u0 theta - w (small angles).

The agent (companion computer) sends the guidance of Eqs. 7.3-7.4 / 5.18-5.21 as a
desired speed and heading (V_d, psi_d); theta_d = phi_d = 0 (level flight).
Note: Table 7.2's Y_r = -12.20 m/s enters Eq. 7.2 as Y_r - u0, as printed; if the table's
value already includes -u0 the Dutch roll changes (the closed loop is placed either way).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from swarm_protocol.validate import ParameterError

Array = NDArray[np.float64]

__all__ = ["UAV", "UAVParams", "controllability_rank", "uav"]

G0 = 9.81  # [m/s^2]
U0 = 12.5  # [m/s] trim speed, Table 7.1
THETA0 = -0.0078  # [rad] trim pitch, Table 7.1

# Table 7.1 (longitudinal) and Table 7.2 (lateral)
LON = dict(Xu=-0.13, Xw=0.14, Zu=-3.17, Zw=-13.06, zq=-1.37, Mu=-1.95, Mw=-17.41, Mq=-21.86,
           Xde=0.0, Xdt=2.32, Zde=-7.73, Zdt=0.0, Mde=-205.25, Mdt=0.0)
LAT = dict(Yv=-0.68, Yp=-0.11, Yr=-12.20, Lv=-32.17, Lp=-56.38, Lr=19.30, Nv=7.89, Np=-3.13,
           Nr=-4.00, Yda=-3.34, Ydr=22.99, Lda=-26.88, Ldr=-6.80, Nda=58.54, Ndr=-226.79)

# saturation, Section 7.4: [delta_e, delta_t] and [delta_a, delta_r]
LON_MIN, LON_MAX = np.array([-0.35, -0.35]), np.array([0.35, 5.45])
LAT_MIN, LAT_MAX = np.array([-0.79, -0.79]), np.array([0.79, 0.79])


def longitudinal() -> tuple[Array, Array, Array]:
    """(A (4, 4), B (4, 2), C (2, 4)) of Eq. 7.1, output (u, theta)."""
    p, g, c, s = LON, G0, math.cos(THETA0), math.sin(THETA0)
    A = np.array([[p["Xu"], p["Xw"], 0.0, -g * c],
                  [p["Zu"], p["Zw"], U0 + p["zq"], -g * s],
                  [p["Mu"], p["Mw"], p["Mq"], 0.0],
                  [0.0, 0.0, 1.0, 0.0]])
    B = np.array([[p["Xde"], p["Xdt"]], [p["Zde"], p["Zdt"]], [p["Mde"], p["Mdt"]], [0.0, 0.0]])
    C = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    return A, B, C


def lateral() -> tuple[Array, Array, Array]:
    """(A (5, 5), B (5, 2), C (2, 5)) of Eq. 7.2, output (phi, psi)."""
    p, g = LAT, G0
    A = np.array([[p["Yv"], p["Yp"], p["Yr"] - U0, g * math.cos(THETA0), 0.0],
                  [p["Lv"], p["Lp"], p["Lr"], 0.0, 0.0],
                  [p["Nv"], p["Np"], p["Nr"], 0.0, 0.0],
                  [0.0, 1.0, math.tan(THETA0), 0.0, 0.0],
                  [0.0, 0.0, 1.0, 0.0, 0.0]])
    B = np.array([[p["Yda"], p["Ydr"]], [p["Lda"], p["Ldr"]], [p["Nda"], p["Ndr"]],
                  [0.0, 0.0], [0.0, 0.0]])
    C = np.array([[0.0, 0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0]])
    return A, B, C


def augmented(A: Array, B: Array, C: Array) -> tuple[Array, Array]:
    """Eq. 7.10's augmented system for [x'; e]: [[A, 0], [C, 0]] and [[B], [0]]."""
    n, p = A.shape[0], C.shape[0]
    Aa = np.block([[A, np.zeros((n, p))], [C, np.zeros((p, p))]])
    Ba = np.vstack([B, np.zeros((p, B.shape[1]))])
    return Aa, Ba


def controllability_rank(A: Array, B: Array, C: Array) -> int:
    """Eq. 7.11: rank [[A, B], [C, 0]]; the servo exists when it equals n + p."""
    return int(np.linalg.matrix_rank(np.block([[A, B], [C, np.zeros((C.shape[0],
                                                                      B.shape[1]))]])))


#: closed-loop poles [1/s]: the fast modes kept near their open-loop values (short period
#: -17.5 +- 13.2i; roll -56.3, Dutch roll -2.4 +- 15.6i), the slow ones (phugoid, spiral,
#: heading) and the integrators moved to 0.5-1 s^-1: gentle enough that a guidance step
#: stays inside the surface limits.
LON_POLES = (-17.5 + 13.2j, -17.5 - 13.2j, -0.8 + 0.6j, -0.8 - 0.6j, -0.5, -0.6)
LAT_POLES = (-56.3, -2.4 + 15.6j, -2.4 - 15.6j, -1.0, -0.8, -0.6, -0.5)


def gains(A: Array, B: Array, C: Array, poles) -> tuple[Array, Array]:
    """(K1, K2) of Eq. 7.12 by pole placement on the augmented system (7.10)."""
    n = A.shape[0]
    if controllability_rank(A, B, C) != n + C.shape[0]:
        raise ParameterError("poles", "Eq. 7.11: the augmented system is not controllable")
    Aa, Ba = augmented(A, B, C)
    K = signal.place_poles(Aa, Ba, np.asarray(poles)).gain_matrix
    return K[:, :n], K[:, n:]


@dataclass(frozen=True)
class UAVParams:
    """The airframe, the autopilot's gains and the limits. ``V_max`` [m/s] caps the
    commanded speed (15 m/s, Section 7.4)."""

    V_max: float = 15.0
    lon: tuple = field(default_factory=longitudinal, repr=False)
    lat: tuple = field(default_factory=lateral, repr=False)
    lon_gains: tuple = field(default=None, repr=False)
    lat_gains: tuple = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.lon_gains is None:
            object.__setattr__(self, "lon_gains", gains(*self.lon, LON_POLES))
        if self.lat_gains is None:
            object.__setattr__(self, "lat_gains", gains(*self.lat, LAT_POLES))


def _rows_times(X: Array, M: Array) -> Array:
    """X (N, k) times M^T (M is (m, k)), each row summed in the same fixed order whatever N
    is (a BLAS product picks kernels by size, so one UAV alone would not equal its row in a
    swarm to the last bit)."""
    out = X[:, :1] * M[:, 0]
    for k in range(1, M.shape[1]):
        out = out + X[:, k : k + 1] * M[:, k]
    return out


# state layout: [x y h | u w q theta | v p r phi psi | int e_u, e_theta, e_phi, e_psi]
POS, LONS, LATS, INTS = slice(0, 3), slice(3, 7), slice(7, 12), slice(12, 16)


def surfaces(x: Array, u: Array, p: UAVParams) -> tuple[Array, Array, Array, Array]:
    """The autopilot's outputs, saturated: [delta_e, delta_t] (N, 2), [delta_a, delta_r]
    (N, 2), and per UAV whether the longitudinal / lateral group is at a limit (N,)."""
    K1l, K2l = p.lon_gains
    K1a, K2a = p.lat_gains
    raw_lon = -_rows_times(x[:, LONS], K1l) - _rows_times(x[:, 12:14], K2l)
    raw_lat = -_rows_times(x[:, LATS], K1a) - _rows_times(x[:, 14:16], K2a)
    d_lon = np.clip(raw_lon, LON_MIN, LON_MAX)
    d_lat = np.clip(raw_lat, LAT_MIN, LAT_MAX)
    return d_lon, d_lat, np.any(d_lon != raw_lon, axis=1), np.any(d_lat != raw_lat, axis=1)


def uav(t: float, x: Array, u: Array, p: UAVParams) -> Array:
    """d/dt of the UAV swarm state (N, 16) under guidance u (N, 2) = (V_d, psi_d)."""
    A_lon, B_lon, _ = p.lon
    A_lat, B_lat, _ = p.lat
    d_lon, d_lat, held_lon, held_lat = surfaces(x, u, p)
    dx = np.empty_like(x)
    lon, lat = x[:, LONS], x[:, LATS]
    dx[:, LONS] = _rows_times(lon, A_lon) + _rows_times(d_lon, B_lon)
    dx[:, LATS] = _rows_times(lat, A_lat) + _rows_times(d_lat, B_lat)
    speed = U0 + lon[:, 0]
    psi = lat[:, 4]
    dx[:, 0] = speed * np.cos(psi) - lat[:, 0] * np.sin(psi)
    dx[:, 1] = speed * np.sin(psi) + lat[:, 0] * np.cos(psi)
    dx[:, 2] = U0 * lon[:, 3] - lon[:, 1]
    # the servo's errors (Eq. 7.7): u - (V_d - u0), theta - 0, phi - 0, psi - psi_d (wrapped)
    v_d = np.minimum(u[:, 0], p.V_max)
    dx[:, 12] = lon[:, 0] - (v_d - U0)
    dx[:, 13] = lon[:, 3]
    dx[:, 14] = lat[:, 3]
    dx[:, 15] = (psi - u[:, 1] + math.pi) % (2 * math.pi) - math.pi
    # anti-windup (conditional integration): while a group's surface is at its limit, its
    # integrators hold, so a request the actuators cannot meet (slowing by more than
    # -0.35 N of thrust allows) does not wind them up into a divergence
    dx[held_lon, 12:14] = 0.0
    dx[held_lat, 14:16] = 0.0
    return dx


def uav_state(pos: Array, vel: Array) -> Array:
    """Trim flight at position pos (N, 3) heading along vel's x-y direction (N, 3)."""
    x = np.zeros((pos.shape[0], 16))
    x[:, POS] = pos
    x[:, 11] = np.arctan2(vel[:, 1], vel[:, 0])
    return x


def uav_velocity(x: Array) -> Array:
    speed, psi, v = U0 + x[:, 3], x[:, 11], x[:, 7]
    return np.column_stack([speed * np.cos(psi) - v * np.sin(psi),
                            speed * np.sin(psi) + v * np.cos(psi), U0 * x[:, 6] - x[:, 4]])


UAV = UAVParams
