"""Control laws: from what an agent senses to its command (thesis Eqs. 3.2, 3.3, 4.18, 5.18-5.21).

A law combines a steering term (:mod:`agent.core.steering`) with the pairwise terms
(:mod:`agent.core.pairwise`). It is written once, over rows: ``command(t, pos, vel, f_pair)``
takes (M, 3) arrays and returns (M, n_input). The two entry points only differ in where the
pair forces come from:

* :func:`swarm_command`: every agent at once from the true state (the batch simulator);
* :func:`agent_command`: one agent from its own state and the neighbours it sensed (the
  agent process). It equals that agent's row of :func:`swarm_command` exactly.

Laws:

* :class:`SecondOrder` (Eqs. 3.2, 5.1; 4.18 with the alignment term): a force [N],
  u = -grad U^S - grad U^R - sigma v.
* :class:`FirstOrder` (Eqs. 3.3, 3.53): a velocity [m/s], v = -grad U^S - grad U^R
  (a Hopf steering field enters as the field itself).
* :class:`SpeedHeading` (Eqs. 5.18-5.21): the first-order field evaluated with the steering
  centre moving at u_c along x (x_n = x - u_c t), plus u_c, turned into a desired speed
  V_d = min(|v_d|, V_max) [m/s] and heading psi_d = atan2(v_dy, v_dx) [rad].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from agent.core.pairwise import (
    NATIVE_ROWS,
    PairParams,
    _agent_native,
    as_floats,
    as_ids,
    pair_force_flat,
    pair_force_swarm,
)
from agent.core.steering import SteeringTerm, force_at
from swarm_protocol.validate import check_finite, check_nonnegative, check_positive_or_inf

Array = NDArray[np.float64]
Vec = Sequence[float]  # one row on Python floats (an agent process's hot path)

__all__ = ["FirstOrder", "Law", "OrbitTracking", "SecondOrder", "SpeedHeading", "agent_command",
           "agent_command_flat", "pco_velocity", "swarm_command"]


@dataclass(frozen=True)
class SecondOrder:
    """u_i = -grad_i U^S - grad_i U^R - sigma v_i [N] (Eqs. 3.2, 5.1, 5.2).

    ``sigma`` [kg/s] >= 0; with the alignment term of ``pair`` (Co > 0) and sigma = 0 this
    is Eq. 4.18's rotating swarm.
    """

    steering: SteeringTerm
    pair: PairParams
    sigma: float
    n_input: ClassVar[int] = 3

    def __post_init__(self) -> None:
        check_nonnegative("sigma", self.sigma)

    def command(self, t: float, pos: Array, vel: Array, f_pair: Array) -> Array:
        return self.steering.force(t, pos) + f_pair - self.sigma * vel

    def command_at(self, t: float, p: Vec, v: Vec, f: Vec) -> tuple[float, ...]:
        sx, sy, sz = force_at(self.steering, t, p)
        c = self.sigma
        return sx + f[0] - c * v[0], sy + f[1] - c * v[1], sz + f[2] - c * v[2]


@dataclass(frozen=True)
class FirstOrder:
    """v_i = -grad_i U^S - grad_i U^R [m/s] (Eq. 3.3); a Hopf field enters as itself (3.53).

    ``v_max`` [m/s] caps the commanded speed (inf: uncapped, as in the thesis).
    """

    steering: SteeringTerm
    pair: PairParams
    v_max: float = math.inf
    n_input: ClassVar[int] = 3

    def __post_init__(self) -> None:
        check_positive_or_inf("v_max", self.v_max)

    def command(self, t: float, pos: Array, vel: Array, f_pair: Array) -> Array:
        v = self.steering.force(t, pos) + f_pair
        if math.isfinite(self.v_max):
            speed = np.sqrt(np.einsum("ij,ij->i", v, v))
            scale = np.minimum(1.0, np.divide(self.v_max, speed, out=np.ones_like(speed),
                                              where=speed > 0.0))
            v = v * scale[:, None]
        return v

    def command_at(self, t: float, p: Vec, v: Vec, f: Vec) -> tuple[float, ...]:
        if math.isfinite(self.v_max):  # the cap's einsum: its row, for the same bits
            return _command_row(self, t, p, v, f)
        sx, sy, sz = force_at(self.steering, t, p)
        return sx + f[0], sy + f[1], sz + f[2]


@dataclass(frozen=True)
class SpeedHeading:
    """Speed and heading guidance, Eqs. 5.18-5.21 -> (V_d [m/s], psi_d [rad]), (M, 2).

    ``u_c`` [m/s] is the forward drift along +x: the steering potential is evaluated at
    x_n = x - u_c t (Eqs. 5.18-5.19) and u_c is added to the desired x velocity.
    ``V_max`` [m/s] caps V_d (Section 5.4: 3 m/s).
    """

    steering: SteeringTerm
    pair: PairParams
    u_c: float = 0.0
    V_max: float = math.inf
    n_input: ClassVar[int] = 2

    def __post_init__(self) -> None:
        check_finite("u_c", self.u_c)
        check_positive_or_inf("V_max", self.V_max)

    def desired_velocity(self, t: float, pos: Array, f_pair: Array) -> Array:
        """(xdot_d, ydot_d, 0) of Eqs. 5.18-5.19, (M, 3) [m/s]."""
        xn = pos.copy()
        xn[:, 0] -= self.u_c * t
        v = self.steering.force(t, xn) + f_pair
        v[:, 0] += self.u_c
        v[:, 2] = 0.0
        return v

    def command(self, t: float, pos: Array, vel: Array, f_pair: Array) -> Array:
        if pos.shape[0] <= NATIVE_ROWS:  # a small swarm: compiled where it can be
            u = _agent_native().guidance(self, t, pos, f_pair)
            if u is not None:
                return u
        return self.numpy_command(t, pos, vel, f_pair)

    def numpy_command(self, t: float, pos: Array, vel: Array, f_pair: Array) -> Array:
        """:meth:`command` in numpy, for every steering term (agent.native.guidance gives
        the same bits, compiled, for the bounded ring)."""
        v = self.desired_velocity(t, pos, f_pair)
        out = np.empty((v.shape[0], 2))
        np.minimum(np.hypot(v[:, 0], v[:, 1], out=out[:, 0]), self.V_max,
                   out=out[:, 0])  # Eq. 5.20
        np.arctan2(v[:, 1], v[:, 0], out=out[:, 1])  # Eq. 5.21, in the right quadrant
        return out

    def command_at(self, t: float, p: Vec, v: Vec, f: Vec) -> tuple[float, ...]:
        sx, sy, _ = force_at(self.steering, t, (p[0] - self.u_c * t, p[1], p[2]))
        vx, vy = sx + f[0] + self.u_c, sy + f[1]
        return float(min(np.hypot(vx, vy), self.V_max)), float(np.arctan2(vy, vx))


def pco_velocity(pos: Array, rho_c: float, omega: float) -> Array:
    """The projected circular orbit's velocity (Eqs. 6.30-6.32) at each agent's own phase
    alpha = atan2(z, y) [rad], (N, 3) [m/s]: the desired velocity of Eqs. 6.36-6.38. The
    thesis writes it with the constant alpha_0 of one spacecraft's initial condition; for a
    swarm spread around the orbit, each spacecraft's own phase keeps it on its PCO."""
    a = np.arctan2(pos[:, 2], pos[:, 1])
    out = np.empty((a.shape[0], 3))
    c = np.cos(a, out=out[:, 2])
    np.multiply(rho_c / 2 * omega, c, out=out[:, 0])
    np.multiply(-rho_c * omega, np.sin(a), out=out[:, 1])
    out[:, 2] *= rho_c * omega
    return out


@dataclass(frozen=True)
class OrbitTracking:
    """Spacecraft in LEO, Eqs. 6.36-6.38: u = -grad U^S - grad U^R - lambda_v (v - v_d) [N]
    with v_d the PCO velocity of radius ``rho_c`` [m] at mean motion ``omega`` [rad/s]
    (:func:`pco_velocity`); ``lambda_v`` [kg/s]. rho_c = 0 gives v_d = 0 (plain damping).

    Eqs. 6.36-6.38 are printed per unit mass, but Table 6.2 compares Cx, Ch with forces in N,
    so, as in chapter 5, the right-hand side is the force on a spacecraft of mass m.
    """

    steering: SteeringTerm
    pair: PairParams
    lambda_v: float
    rho_c: float
    omega: float
    n_input: ClassVar[int] = 3

    def __post_init__(self) -> None:
        check_nonnegative("lambda_v", self.lambda_v)
        check_nonnegative("rho_c", self.rho_c)
        check_nonnegative("omega", self.omega)

    def command(self, t: float, pos: Array, vel: Array, f_pair: Array) -> Array:
        v_d = pco_velocity(pos, self.rho_c, self.omega)
        return self.steering.force(t, pos) + f_pair - self.lambda_v * (vel - v_d)

    def command_at(self, t: float, p: Vec, v: Vec, f: Vec) -> tuple[float, ...]:
        return _command_row(self, t, p, v, f)


def _command_row(law: Law, t: float, p: Vec, v: Vec, f: Vec) -> tuple[float, ...]:
    """``law.command`` on one row, back as floats (the laws without a float form)."""
    def row(a):
        return np.array([a], dtype=np.float64)

    return tuple(law.command(t, row(p), row(v), row(f))[0].tolist())


Law = SecondOrder | FirstOrder | SpeedHeading | OrbitTracking


def swarm_command(
    law: Law,
    t: float,
    pos: Array,
    vel: Array,
    neighbours: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None,
) -> Array:
    """Every agent's command from the true state: pos, vel (N, 3) -> (N, n_input).

    ``neighbours``: CSR lists within Z_r (required in effect when Z_r is finite: without
    them the dense kernel still applies the cut-off, at O(N^2) cost).
    """
    pos = np.asarray(pos, dtype=np.float64)
    vel = np.asarray(vel, dtype=np.float64)
    f_pair = pair_force_swarm(pos, vel, law.pair, neighbours)
    return law.command(t, pos, vel, f_pair)


def agent_command(
    law: Law,
    t: float,
    own_id: int,
    own_pos: Array,
    own_vel: Array,
    nbr_ids: NDArray[np.integer],
    nbr_pos: Array,
    nbr_vel: Array | None,
) -> Array:
    """One agent's command from its state (3,) and its sensed neighbours: ids (K,)
    ascending, positions and velocities (K, 3) in that order.

    Returns (n_input,). Equal to the agent's row of :func:`swarm_command`; the work is
    :func:`agent_command_flat`'s.
    """
    return np.array(agent_command_flat(
        law, t, own_id, as_floats(own_pos, 3), as_floats(own_vel, 3), as_ids(nbr_ids),
        as_floats(nbr_pos), as_floats(nbr_vel)))


def agent_command_flat(
    law: Law,
    t: float,
    own_id: int,
    own_pos: Vec,
    own_vel: Vec,
    nbr_ids: Sequence[int],
    nbr_pos: Vec,
    nbr_vel: Vec | None,
) -> tuple[float, ...]:
    """:func:`agent_command` on Python numbers, as an agent process decodes its sense
    message (``swarm_protocol.messages.decode(..., flat=True)``): own state 3 numbers,
    the neighbours' (K, 3) rows flat (3K numbers). Returns n_input floats, the same bits:
    each law's ``command_at`` and the steering's ``force_at`` do the same operations on
    one row as ``command`` and ``force`` on all (one agent touches no array on its hot
    path, where each numpy call costs more than its arithmetic)."""
    f = pair_force_flat(own_id, own_pos, own_vel, nbr_ids, nbr_pos, nbr_vel, law.pair)
    return law.command_at(t, own_pos, own_vel, f)
