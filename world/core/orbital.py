"""Orbital mechanics for formation flying in low Earth orbit (thesis Section 6.2).

Constants as the thesis gives them, kept in :mod:`swarm_protocol.constants`: G =
6.673e-11 m^3 kg^-1 s^-2 (Eq. 6.1), Earth's mass 5.9742e24 kg and radius 6371 km
(Section 6.2), so mu_g = G M (Eq. 6.4).

The relative frame (Hill's): origin at the target, which is on a circular orbit of radius
R_t [m] at mean motion omega = sqrt(mu_g / R_t^3) [rad/s]; x radial (outwards), y along
the track, z normal to the orbit. Positions [m], velocities [m/s], time [s].
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.constants import D_EARTH, D_SUN, M_EARTH, M_SUN, MU_EARTH, R_EARTH, G
from swarm_protocol.validate import check_positive

Array = NDArray[np.float64]

__all__ = [
    "MU_EARTH",
    "M_EARTH",
    "R_EARTH",
    "G",
    "SunEarth",
    "hcw_closed_form",
    "mean_motion",
    "pco_state",
    "sun_earth_l2",
]


def mean_motion(R_t: float, mu_g: float = MU_EARTH) -> float:
    """omega = sqrt(mu_g / R_t^3) [rad/s] of a circular orbit of radius R_t [m]."""
    check_positive("R_t", R_t)
    check_positive("mu_g", mu_g)
    return math.sqrt(mu_g / R_t**3)


def hcw_closed_form(t: Array, x0: Array, omega: float) -> Array:
    """Eqs. 6.12-6.14: the uncontrolled HCW motion from x0 = [x y z vx vy vz] (6,) at
    times t (M,) -> states (M, 6); velocities by differentiating the same expressions."""
    t = np.asarray(t, dtype=np.float64)
    x, y, z, vx, vy, vz = np.asarray(x0, dtype=np.float64)
    w = omega
    s, c = np.sin(w * t), np.cos(w * t)
    X = vx / w * s - (3 * x + 2 * vy / w) * c + (4 * x + 2 * vy / w)
    Y = 2 * vx / w * c + (6 * x + 4 * vy / w) * s - (6 * w * x + 3 * vy) * t - 2 * vx / w + y
    Z = vz / w * s + z * c
    VX = vx * c + (3 * x * w + 2 * vy) * s
    VY = -2 * vx * s + (6 * x + 4 * vy / w) * w * c - (6 * w * x + 3 * vy)
    VZ = vz * c - z * w * s
    return np.column_stack([X, Y, Z, VX, VY, VZ])


def pco_state(rho_c: float, alpha0: Array, omega: float) -> Array:
    """Eqs. 6.27-6.32: projected circular orbit (radius rho_c [m] in the y-z plane) at
    phases alpha0 [rad] (N,) -> states (N, 6) [x y z vx vy vz]. alpha0 = pi, rho_c = 1000 m,
    R_t = 6671 km gives Eq. 6.34."""
    check_positive("rho_c", rho_c)
    a = np.atleast_1d(np.asarray(alpha0, dtype=np.float64))
    s, c = np.sin(a), np.cos(a)
    return np.column_stack([rho_c / 2 * s, rho_c * c, rho_c * s,
                            rho_c / 2 * omega * c, -rho_c * omega * s, rho_c * omega * c])


# --------------------------------------------------------------------------------------
# Sun-Earth circular restricted three-body problem (Section 6.3)


class SunEarth:
    """The Sun-Earth CRTBP of Eqs. 6.42-6.46 in the rotating frame: the Sun at X = +D_S,
    the Earth at X = -D_E (the thesis's convention), rotating at omega = sqrt(G (M_S + M_E)
    / D^3) with D = D_S + D_E; mu_S = G M_S, mu_E = G M_E. Constants from Section 6.3."""

    mu_S = G * M_SUN
    mu_E = G * M_EARTH
    D_S = D_SUN
    D_E = D_EARTH
    D = D_SUN + D_EARTH
    omega = math.sqrt(G * (M_SUN + M_EARTH) / (D_SUN + D_EARTH) ** 3)

    @classmethod
    def accel_x_axis(cls, X: float) -> float:
        """X'' of Eq. 6.42 at rest on the X axis (zero at a collinear libration point)."""
        return (cls.omega**2 * X - cls.mu_S * (X - cls.D_S) / abs(X - cls.D_S) ** 3
                - cls.mu_E * (X + cls.D_E) / abs(X + cls.D_E) ** 3)


@functools.lru_cache(maxsize=1)
def sun_earth_l2() -> tuple[float, float]:
    """(X_L2 [m], mu_o^2 [1/s^2]): the L2 point beyond the Earth, by root finding on
    Eq. 6.42 at rest (the thesis: -1.01 D), and Eq. 6.50's mu_o^2 there."""
    from scipy import optimize  # here: importing it takes 0.2 s, only an L2 run needs it

    se = SunEarth
    lo, hi = -se.D_E - 0.05 * se.D, -se.D_E - 1e6  # between far out and just past Earth
    X = optimize.brentq(se.accel_x_axis, lo, hi, xtol=1e-3, rtol=1e-15)
    mu_o2 = se.mu_E / abs(X + se.D_E) ** 3 + se.mu_S / abs(X - se.D_S) ** 3
    return X, mu_o2
