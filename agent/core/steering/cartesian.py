"""Cartesian potentials (thesis chapters 3-4): the quadratic point, line, plane and
tracking attractors (Eqs. 4.1-4.3, 3.15), none (Eq. 4.4), the pitchfork on each axis
(Eqs. 4.5-4.6), the transcritical line (Eq. 4.22), the grid (Eq. 4.11) and the Hopf
field (Eq. 3.53, not a gradient)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from agent.core.steering.base import (
    _as_positions,
)
from swarm_protocol.validate import (
    ParameterError,
    check_finite,
    check_nonnegative,
    check_positive,
)

Array = NDArray[np.float64]


# --------------------------------------------------------------------------------------
# Cartesian potentials


@dataclass(frozen=True)
class Quadratic:
    """Quadratic attractor, Eqs. 4.1-4.3, 3.13 and 3.15: U = alpha/2 sum_k w_k (x_k - c_k(t))^2.

    ``weights`` (w_x, w_y, w_z) choose the attractor: (1,1,1) a point (4.1, the
    centre-of-mass attraction 3.13), (0,1,1) a line along x (4.2), (0,0,1) the x-y plane
    (4.3). The centre tracks c(t) = (xi sin(omega t), zeta cos(omega t), 0) (Eq. 3.15,
    omega = 1 rad/s in the thesis); xi = zeta = 0 is a fixed attractor at the origin.
    """

    alpha: float
    weights: tuple[float, float, float] = (1.0, 1.0, 1.0)
    xi: float = 0.0
    zeta: float = 0.0
    omega: float = 1.0
    is_gradient: ClassVar[bool] = True

    def __post_init__(self) -> None:
        check_positive("alpha", self.alpha)
        if len(self.weights) != 3:
            raise ParameterError("weights", f"must have 3 entries, got {self.weights!r}")
        for k, w in zip("xyz", self.weights, strict=True):
            check_nonnegative(f"weights.{k}", w)
        object.__setattr__(self, "weights", tuple(float(w) for w in self.weights))
        check_finite("xi", self.xi)
        check_finite("zeta", self.zeta)
        check_finite("omega", self.omega)

    def centre(self, t: float) -> Array:
        """c(t) [m], shape (3,)."""
        w = self.omega * t
        return np.array([self.xi * math.sin(w), self.zeta * math.cos(w), 0.0])

    def potential(self, t, x):
        d = _as_positions(x) - self.centre(t)
        return 0.5 * self.alpha * (d * d) @ np.asarray(self.weights)

    def force(self, t, x):
        d = _as_positions(x) - self.centre(t)
        return -self.alpha * d * np.asarray(self.weights)


@dataclass(frozen=True)
class Zero:
    """No steering (Eq. 4.4): the swarm interacts through the pairwise terms only."""

    is_gradient: ClassVar[bool] = True

    def potential(self, t, x):
        return np.zeros(_as_positions(x).shape[0])

    def force(self, t, x):
        return np.zeros_like(_as_positions(x))

    def force_at(self, t, p):
        return 0.0, 0.0, 0.0


@dataclass(frozen=True)
class PitchforkAxes:
    """Per-axis pitchfork, Eq. 4.5 (clusters) and Eq. 4.6 (lines).

    U = sum over the axes k that have a parameter of ( x_k^4/4 - mu_k x_k^2/2 ).
    An axis whose mu is None carries no term (Eq. 4.6 leaves x free: lines along x).
    Each axis with mu_k > 0 has two attractors +-sqrt(mu_k), else one at 0, so 1/2/4/8
    clusters (Table 4.1) or 1/2/4 lines (Table 4.2).

    Note: Eq. 4.5 is printed with +mu/2 x^2, which contradicts Table 4.1, Figs. 4.5-4.8
    and the text (mu < 0 on every axis gives one cluster) and the sign of Eqs. 2.29 and
    4.6; the sign here follows those.
    """

    mu_x: float | None = None
    mu_y: float | None = None
    mu_z: float | None = None
    is_gradient: ClassVar[bool] = True

    def __post_init__(self) -> None:
        for name in ("mu_x", "mu_y", "mu_z"):
            v = getattr(self, name)
            if v is not None:
                check_finite(name, v)

    def _mu(self) -> tuple[Array, Array]:
        mus = (self.mu_x, self.mu_y, self.mu_z)
        on = np.array([m is not None for m in mus], dtype=np.float64)
        mu = np.array([0.0 if m is None else m for m in mus])
        return on, mu

    def potential(self, t, x):
        x = _as_positions(x)
        on, mu = self._mu()
        return ((0.25 * x**4 - 0.5 * mu * x * x) * on).sum(axis=1)

    def force(self, t, x):
        x = _as_positions(x)
        on, mu = self._mu()
        return -(x**3 - mu * x) * on


@dataclass(frozen=True)
class Transcritical:
    """Transcritical line, Eq. 4.22: U = y^3/3 - mu y^2/2 + alpha/2 z^2 (alpha = 1 printed).

    Equilibria y = 0 and y = mu; the stable one is y = mu for mu > 0, y = 0 for mu < 0
    (Fig. 2.13). Walls along x (Eq. 4.8) are a separate :class:`Walls` term.
    """

    mu: float
    alpha: float = 1.0
    is_gradient: ClassVar[bool] = True

    def __post_init__(self) -> None:
        check_finite("mu", self.mu)
        check_positive("alpha", self.alpha)

    def potential(self, t, x):
        x = _as_positions(x)
        y, z = x[:, 1], x[:, 2]
        return y**3 / 3.0 - 0.5 * self.mu * y * y + 0.5 * self.alpha * z * z

    def force(self, t, x):
        x = _as_positions(x)
        f = np.zeros_like(x)
        y = x[:, 1]
        f[:, 1] = -(y * y - self.mu * y)
        f[:, 2] = -self.alpha * x[:, 2]
        return f


@dataclass(frozen=True)
class Grid:
    """Grid, Eq. 4.11: U = Ax cos(Mx x) Ay sin(My y) + alpha/2 z^2 (alpha = 1 printed)."""

    Ax: float
    Ay: float
    Mx: float
    My: float
    alpha: float = 1.0
    is_gradient: ClassVar[bool] = True

    def __post_init__(self) -> None:
        check_finite("Ax", self.Ax)
        check_finite("Ay", self.Ay)
        check_positive("Mx", self.Mx)
        check_positive("My", self.My)
        check_positive("alpha", self.alpha)

    def potential(self, t, x):
        x = _as_positions(x)
        A = self.Ax * self.Ay
        return (
            A * np.cos(self.Mx * x[:, 0]) * np.sin(self.My * x[:, 1])
            + 0.5 * self.alpha * x[:, 2] ** 2
        )

    def force(self, t, x):
        x = _as_positions(x)
        A = self.Ax * self.Ay
        cx, sx = np.cos(self.Mx * x[:, 0]), np.sin(self.Mx * x[:, 0])
        cy, sy = np.cos(self.My * x[:, 1]), np.sin(self.My * x[:, 1])
        f = np.empty_like(x)
        f[:, 0] = A * self.Mx * sx * sy
        f[:, 1] = -A * self.My * cx * cy
        f[:, 2] = -self.alpha * x[:, 2]
        return f


@dataclass(frozen=True)
class Hopf:
    """Hopf velocity field, Eq. 3.53 (a non-gradient steering field, first-order law).

    f = (mu x + y - x rho^2, -x + mu y - y rho^2, -alpha z). mu < 0: a stable spiral to
    the origin; mu > 0: a limit cycle of radius sqrt(mu) in the x-y plane (Eq. 3.63),
    traversed clockwise seen from +z. At the origin the Jacobian has eigenvalues
    -alpha, mu +- i (Eq. 3.60). ``potential`` returns the Lyapunov function of Eq. 3.61,
    L = rho^2 / 2, which is not a potential of this field.
    """

    mu: float
    alpha: float = 1.0
    is_gradient: ClassVar[bool] = False

    def __post_init__(self) -> None:
        check_finite("mu", self.mu)
        check_positive("alpha", self.alpha)

    def potential(self, t, x):
        x = _as_positions(x)
        return 0.5 * (x[:, 0] ** 2 + x[:, 1] ** 2)

    def force(self, t, x):
        x = _as_positions(x)
        X, Y = x[:, 0], x[:, 1]
        rho2 = X * X + Y * Y
        f = np.empty_like(x)
        f[:, 0] = self.mu * X + Y - X * rho2
        f[:, 1] = -X + self.mu * Y - Y * rho2
        f[:, 2] = -self.alpha * x[:, 2]
        return f

    def force_at(self, t, p):
        X, Y, Z = p
        rho2 = X * X + Y * Y
        return (self.mu * X + Y - X * rho2, -X + self.mu * Y - Y * rho2, -self.alpha * Z)
