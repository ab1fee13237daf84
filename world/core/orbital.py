"""Orbital mechanics for formation flying in low Earth orbit (thesis Section 6.2).

Constants as the thesis gives them, kept in :mod:`swarm_protocol.constants`: G =
6.673e-11 m^3 kg^-1 s^-2 (Eq. 6.1), Earth's mass 5.9742e24 kg and radius 6371 km
(Section 6.2), so mu_g = G M (Eq. 6.4).

The relative frame (Hill's): origin at the target, which is on a circular orbit of radius
R_t [m] at mean motion omega = sqrt(mu_g / R_t^3) [rad/s]; x radial (outwards), y along
the track, z normal to the orbit. Positions [m], velocities [m/s], time [s].
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.constants import M_EARTH, MU_EARTH, R_EARTH, G
from swarm_protocol.validate import check_positive

Array = NDArray[np.float64]

__all__ = [
    "MU_EARTH",
    "M_EARTH",
    "R_EARTH",
    "G",
    "hcw_closed_form",
    "mean_motion",
    "pco_state",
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
