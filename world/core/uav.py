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

This module holds the airframe's tables, the autopilot's design and the parameter vector;
the right-hand side itself (airframe + autopilot + saturation + position, Eqs. 7.1-7.12) is
compiled with every other model's in :mod:`world.core.dynamics` (``uav``, ``uav_surfaces``).

The agent (companion computer) sends the guidance of Eqs. 7.3-7.4 / 5.18-5.21 as a
desired speed and heading (V_d, psi_d); theta_d = phi_d = 0 (level flight).
Note: Table 7.2's Y_r = -12.20 m/s enters Eq. 7.2 as Y_r - u0, as printed; if the table's
value already includes -u0 the Dutch roll changes (the closed loop is placed either way).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.validate import ParameterError

Array = NDArray[np.float64]

__all__ = ["UAV", "UAVParams", "controllability_rank", "uav_vector"]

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
    K = _placed(Aa, Ba, np.asarray(poles, dtype=np.complex128))
    return K[:, :n], K[:, n:]


_placing_noted: list[bool] = []

#: where placed gains are kept (numba's kernels are kept there too)
GAIN_CACHE = Path(__file__).with_name("__pycache__")


def _placed(Aa: Array, Ba: Array, poles: NDArray[np.complex128]) -> Array:
    """scipy.signal.place_poles(Aa, Ba, poles).gain_matrix, cached on disk next to this file
    (as numba caches its kernels) under a digest of the inputs and scipy's version: importing
    scipy.signal takes over a second, and a UAV's design changes only with this file. The
    first run that places a design says so; an unwritable cache is only a slower start."""
    import hashlib
    import sys
    from importlib.metadata import version

    key = hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in (Aa, Ba, poles))
                         + version("scipy").encode()).hexdigest()[:24]
    path = GAIN_CACHE / f"uav_gains-{key}.npy"
    try:
        K = np.load(path, allow_pickle=False)
        if K.dtype == np.float64 and K.shape == (Ba.shape[1], Aa.shape[0]):
            return K
    except (OSError, ValueError, EOFError):
        pass  # none yet, or unreadable: placed again
    if not _placing_noted:
        _placing_noted.append(True)
        print("swarm: placing the UAV autopilot's poles once (scipy.signal; cached on disk "
              "for later runs)", file=sys.stderr, flush=True)
    from scipy import signal

    K = signal.place_poles(Aa, Ba, poles).gain_matrix
    try:
        path.parent.mkdir(exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        with open(tmp, "wb") as fh:
            np.save(fh, K, allow_pickle=False)
        os.replace(tmp, path)
    except OSError:
        pass
    return K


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
        object.__setattr__(self, "_vector", uav_vector(self))

    def vector(self) -> Array:
        """The parameters as the compiled right-hand side reads them (VECTOR_LAYOUT)."""
        return self._vector


# state layout: [x y h | u w q theta | v p r phi psi | int e_u, e_theta, e_phi, e_psi]
POS = slice(0, 3)

#: the parameter vector the compiled right-hand side reads (world.core.dynamics), in this
#: order: name and shape of each block, flattened row-major
VECTOR_LAYOUT = (("A_lon", (4, 4)), ("B_lon", (4, 2)), ("A_lat", (5, 5)), ("B_lat", (5, 2)),
                 ("K1_lon", (2, 4)), ("K2_lon", (2, 2)), ("K1_lat", (2, 5)), ("K2_lat", (2, 2)),
                 ("lo", (4,)), ("hi", (4,)), ("V_max", (1,)), ("u0", (1,)))


def vector_offsets() -> dict[str, int]:
    """Start of each block of VECTOR_LAYOUT in the parameter vector."""
    out, at = {}, 0
    for name, shape in VECTOR_LAYOUT:
        out[name] = at
        at += math.prod(shape)
    out["end"] = at
    return out


def uav_vector(p: UAVParams) -> Array:
    """p as the flat float64 vector of VECTOR_LAYOUT."""
    blocks = {"A_lon": p.lon[0], "B_lon": p.lon[1], "A_lat": p.lat[0], "B_lat": p.lat[1],
              "K1_lon": p.lon_gains[0], "K2_lon": p.lon_gains[1],
              "K1_lat": p.lat_gains[0], "K2_lat": p.lat_gains[1],
              "lo": np.concatenate([LON_MIN, LAT_MIN]), "hi": np.concatenate([LON_MAX, LAT_MAX]),
              "V_max": [p.V_max], "u0": [U0]}
    v = np.concatenate([np.asarray(blocks[name], dtype=np.float64).reshape(-1)
                        for name, _ in VECTOR_LAYOUT])
    assert v.size == vector_offsets()["end"]
    return v


def uav_state(pos: Array, vel: Array) -> Array:
    """Trim flight at position pos (N, 3) heading along vel's x-y direction (N, 3)."""
    x = np.zeros((pos.shape[0], 16))
    x[:, POS] = pos
    x[:, 11] = np.arctan2(vel[:, 1], vel[:, 0])
    return x


UAV = UAVParams
