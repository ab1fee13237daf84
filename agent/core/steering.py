"""Steering potentials U^S and the steering force -grad U^S (thesis chapters 2-5).

Conventions, once for the whole module:

* ``x``: agent positions, float64 array of shape (N, 3) [m; world frame], one row per agent.
  One agent is the same computation with N = 1.
* ``t``: time [s], passed in (only the tracking attractor, Eq. 3.15, depends on it).
* ``potential(t, x)``: U^S per agent, shape (N,). Its unit is that of force x length: [J]
  when the law is second order (Eq. 3.2, the gradient is a force in N), [m^2/s] when first
  order (Eq. 3.3, the gradient is a velocity in m/s).
* ``force(t, x)``: the steering term of the control, shape (N, 3): ``-grad U^S`` for a
  potential, or the velocity field itself for a non-gradient field (Hopf, Eq. 3.53).
* ``curvature`` data for the guarantees live in :mod:`agent.core.guarantees`.

Radial potentials are functions of a distance ``s = rho - r`` (ring: rho is the cylindrical
radius in the x-y plane, plus a plane term in z) or ``s = |x| - r`` (sphere). Where the
radius is zero the direction is undefined; the gradient of the radial part is then taken as
zero there (the symmetric choice, equal to the central difference at that point), so no
function divides by zero or returns NaN at the origin or on the z axis.

Every parameter object is a frozen dataclass that validates itself on construction and
raises :class:`swarm_protocol.validate.ParameterError` naming the parameter.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.validate import (
    ParameterError,
    check_choice,
    check_finite,
    check_kwargs,
    check_nonnegative,
    check_positive,
)

Array = NDArray[np.float64]

__all__ = [
    "PCO",
    "STEERING_KINDS",
    "BoundedRing",
    "BoundedSphere",
    "CuspRing",
    "CuspSphere",
    "GaussianObstacles",
    "Grid",
    "Hopf",
    "MultiRing",
    "PitchforkAxes",
    "PitchforkRing",
    "PitchforkSphere",
    "Quadratic",
    "Rotated",
    "Steering",
    "SteeringTerm",
    "Transcritical",
    "Walls",
    "Zero",
    "dcm",
    "force_at",
    "make_steering",
]


@runtime_checkable
class SteeringTerm(Protocol):
    """What every steering term provides (see the module docstring for shapes and units)."""

    is_gradient: ClassVar[bool]

    def potential(self, t: float, x: Array) -> Array: ...

    def force(self, t: float, x: Array) -> Array: ...


def force_at(term: SteeringTerm, t: float, p: Sequence[float]) -> tuple[float, float, float]:
    """One position's steering force on Python floats: p = (x, y, z) [m] -> (fx, fy, fz),
    equal bit for bit to that row of ``term.force`` (an agent process evaluates one row per
    tick, where numpy's per-call cost is most of the work). A term with its own
    ``force_at`` (the radial family, Hopf, Zero, sums) uses it; any other, its row."""
    at = getattr(term, "force_at", None)
    if at is not None:
        return at(t, p)
    fx, fy, fz = term.force(t, np.array([p], dtype=np.float64))[0].tolist()
    return fx, fy, fz


# --------------------------------------------------------------------------------------
# geometry helpers


def _unit(v: Array, norm: Array) -> Array:
    """v / norm row-wise, with 0 where norm == 0 (no NaN at the origin)."""
    out = np.zeros_like(v)
    np.divide(v, norm[:, None], out=out, where=norm[:, None] > 0.0)
    return out


def _cylindrical(x: Array) -> tuple[Array, Array]:
    """rho = sqrt(x^2 + y^2) [m], shape (N,), and the unit radial vector (N, 3) (z = 0)."""
    rho = np.hypot(x[:, 0], x[:, 1])
    radial = np.zeros_like(x)
    radial[:, :2] = x[:, :2]
    return rho, _unit(radial, rho)


def _radius(x: Array) -> Array:
    """|x| [m], shape (N,), by hypot (no underflow to 0 for tiny, non-zero x)."""
    return np.hypot(np.hypot(x[:, 0], x[:, 1]), x[:, 2])


def _spherical(x: Array) -> tuple[Array, Array]:
    """|x| [m], shape (N,), and the unit vector x/|x| (N, 3)."""
    R = _radius(x)
    return R, _unit(x, R)


def _as_positions(x: Any) -> Array:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {x.shape}")
    return x


# --------------------------------------------------------------------------------------
# radial potentials: one mechanism, profiles per bifurcation


class _Radial:
    """U^S = f(s) + plane(z) (ring) or f(s) (sphere), with s = radius - r.

    Subclasses give the 1-D profile ``f(s)``, its derivatives, and for rings the plane term.
    """

    is_gradient: ClassVar[bool] = True
    geometry: ClassVar[str]  # "ring" or "sphere"
    r: float

    # profile: value, first and second derivative in s, arrays of the shape of s
    def profile(self, s: Array) -> Array:
        raise NotImplementedError

    def dprofile(self, s: Array) -> Array:
        raise NotImplementedError

    def d2profile(self, s: Array) -> Array:
        raise NotImplementedError

    # plane term for rings: value and derivative in z (default quadratic, alpha/2 z^2)
    def plane(self, z: Array) -> Array:
        return 0.5 * self.alpha * z * z

    def dplane(self, z: Array) -> Array:
        return self.alpha * z

    def d2plane(self, z: Array) -> Array:
        return np.full_like(z, self.alpha)

    def potential(self, t: float, x: Array) -> Array:
        x = _as_positions(x)
        if self.geometry == "ring":
            rho = np.hypot(x[:, 0], x[:, 1])
            return self.profile(rho - self.r) + self.plane(x[:, 2])
        return self.profile(_radius(x) - self.r)

    def force(self, t: float, x: Array) -> Array:
        x = _as_positions(x)
        if self.geometry == "ring":
            rho, e = _cylindrical(x)
            f = -self.dprofile(rho - self.r)[:, None] * e
            f[:, 2] = -self.dplane(x[:, 2])
            return f
        R, e = _spherical(x)
        return -self.dprofile(R - self.r)[:, None] * e

    def force_at(self, t: float, p: Sequence[float]) -> tuple[float, float, float]:
        """:meth:`force` at one position on floats: the same operations in the same order
        (the profile's ufuncs on scalars, which numpy evaluates as it does array elements),
        so the same bits."""
        x, y, z = p
        if self.geometry == "ring":
            rho = np.hypot(x, y)
            g = -self.dprofile(rho - self.r)
            if rho > 0.0:
                return float(g * (x / rho)), float(g * (y / rho)), float(-self.dplane(z))
            return float(g * 0.0), float(g * 0.0), float(-self.dplane(z))
        R = np.hypot(np.hypot(x, y), z)
        g = -self.dprofile(R - self.r)
        if R > 0.0:
            return float(g * (x / R)), float(g * (y / R)), float(g * (z / R))
        return float(g * 0.0), float(g * 0.0), float(g * 0.0)


class _PitchforkProfile:
    """f(s) = -mu/2 s^2 + s^4/4 (Eqs. 3.29, 4.10), shared by the ring and the sphere."""

    def _check_profile(self) -> None:
        check_finite("mu", self.mu)
        check_nonnegative("r", self.r)

    def profile(self, s):
        return -0.5 * self.mu * s * s + 0.25 * s**4

    def dprofile(self, s):
        return -self.mu * s + np.power(s, 3)  # Eq. 3.30 (np.power: scalars as arrays)

    def d2profile(self, s):
        return -self.mu + 3.0 * s * s  # Eq. 3.33


@dataclass(frozen=True)
class PitchforkRing(_PitchforkProfile, _Radial):
    """Pitchfork ring, Eq. 3.29 = 4.9: U = -mu/2 (rho-r)^2 + 1/4 (rho-r)^4 + alpha/2 z^2.

    mu <= 0: one ring at rho = r; mu > 0: rings at r +- sqrt(mu) (Table 3.2).
    ``mu`` [m^2 per unit of U], ``r`` [m], ``alpha`` [U/m^2].
    """

    mu: float
    r: float
    alpha: float = 1.0
    geometry: ClassVar[str] = "ring"

    def __post_init__(self) -> None:
        self._check_profile()
        check_positive("alpha", self.alpha)


@dataclass(frozen=True)
class PitchforkSphere(_PitchforkProfile, _Radial):
    """Pitchfork sphere, Eq. 4.10: U = -mu/2 (|x|-r)^2 + 1/4 (|x|-r)^4 (no plane term)."""

    mu: float
    r: float
    geometry: ClassVar[str] = "sphere"

    def __post_init__(self) -> None:
        self._check_profile()


class _CuspProfile:
    """f(s) = mu1/2 s^2 + mu2 s + s^4/4 (Eq. 2.31), shared by the ring and the sphere."""

    def _check_profile(self) -> None:
        check_finite("mu1", self.mu1)
        check_finite("mu2", self.mu2)
        check_nonnegative("r", self.r)

    def profile(self, s):
        return 0.5 * self.mu1 * s * s + self.mu2 * s + 0.25 * s**4

    def dprofile(self, s):
        return self.mu1 * s + self.mu2 + np.power(s, 3)

    def d2profile(self, s):
        return self.mu1 + 3.0 * s * s


@dataclass(frozen=True)
class CuspRing(_CuspProfile, _Radial):
    """Cusp catastrophe, Eq. 2.31, in radial form: U = mu1/2 s^2 + mu2 s + s^4/4, s = rho - r,
    plus alpha/2 z^2.

    Equilibria are the real roots of s^3 + mu1 s + mu2 = 0; with mu1 < 0 and
    |mu2| small there are two stable radii, else one (Fig. 2.14).
    """

    mu1: float
    mu2: float
    r: float
    alpha: float = 1.0
    geometry: ClassVar[str] = "ring"

    def __post_init__(self) -> None:
        self._check_profile()
        check_positive("alpha", self.alpha)


@dataclass(frozen=True)
class CuspSphere(_CuspProfile, _Radial):
    """Cusp catastrophe on spheres (s = |x| - r), as in Section 4.2.3 / Fig. 4.34.

    Note: Fig. 4.34 (ii) prints mu1 = 1, but Eq. 2.31 needs mu1 = -1 for the radii 3 and 1
    it reports (r = 2, mu2 = 0: s = +-1); the scenarios use mu1 = -1, following the equation.
    """

    mu1: float
    mu2: float
    r: float
    geometry: ClassVar[str] = "sphere"

    def __post_init__(self) -> None:
        self._check_profile()


class _BoundedProfile:
    """f(s) = Ch sqrt(s^2 + 1) + mu Ce exp(-s^2 / Le) (Eqs. 5.4-5.5), ring and sphere."""

    def _check_profile(self) -> None:
        check_positive("Ch", self.Ch)
        check_nonnegative("r", self.r)
        check_finite("mu", self.mu)
        check_nonnegative("Ce", self.Ce)
        check_positive("Le", self.Le)

    def profile(self, s):
        return self.Ch * np.sqrt(s * s + 1.0) + self.mu * self.Ce * np.exp(-s * s / self.Le)

    def dprofile(self, s):
        g = np.exp(-s * s / self.Le)
        return self.Ch * s / np.sqrt(s * s + 1.0) - 2.0 * self.mu * self.Ce / self.Le * s * g

    def d2profile(self, s):
        g = np.exp(-s * s / self.Le)
        q = s * s + 1.0
        return self.Ch / (q * np.sqrt(q)) + self.mu * self.Ce * g * (
            -2.0 / self.Le + 4.0 * s * s / self.Le**2
        )


@dataclass(frozen=True)
class BoundedRing(_BoundedProfile, _Radial):
    """Bounded hyperbolic-exponential potential, Eqs. 5.4-5.6.

    U = Ch sqrt((rho-r)^2 + 1) + mu Ce exp(-(rho-r)^2 / Le) + Cz sqrt(z^2 + 1).
    The force is bounded: |u_rho| -> Ch far away (Eq. 5.7), |u_z| < Cz; the exponential
    term's largest force is sqrt(2) |mu| Ce / sqrt(Le) e^-0.5 (Eq. 5.8). mu > 0 splits the
    ring into two (Fig. 5.3). ``Ch``, ``Ce``, ``Cz`` [N] (second order) or [m/s] (first
    order); ``Le`` [m^2]; ``r`` [m].
    """

    Ch: float
    r: float
    Cz: float
    mu: float = 0.0
    Ce: float = 0.0
    Le: float = 1.0
    geometry: ClassVar[str] = "ring"

    def __post_init__(self) -> None:
        self._check_profile()
        check_nonnegative("Cz", self.Cz)

    def plane(self, z):
        return self.Cz * np.sqrt(z * z + 1.0)

    def dplane(self, z):
        return self.Cz * z / np.sqrt(z * z + 1.0)

    def d2plane(self, z):
        q = z * z + 1.0
        return self.Cz / (q * np.sqrt(q))


@dataclass(frozen=True)
class BoundedSphere(_BoundedProfile, _Radial):
    """The bounded potential (5.4-5.5) about a sphere |x| = r."""

    Ch: float
    r: float
    mu: float = 0.0
    Ce: float = 0.0
    Le: float = 1.0
    geometry: ClassVar[str] = "sphere"

    def __post_init__(self) -> None:
        self._check_profile()


@dataclass(frozen=True)
class MultiRing(_Radial):
    """Multiple rings, Eq. 4.12: U = Am cos(eta rho) + alpha/2 z^2 (alpha = 1 in the thesis).

    Minima where cos(eta rho) = -sign(Am): concentric rings 2 pi / eta apart.
    """

    Am: float
    eta: float
    alpha: float = 1.0
    r: float = 0.0
    geometry: ClassVar[str] = "ring"

    def __post_init__(self) -> None:
        check_finite("Am", self.Am)
        check_positive("eta", self.eta)
        check_positive("alpha", self.alpha)
        if self.r != 0.0:
            raise ParameterError("r", "multiple rings are centred on the origin (r = 0)")

    def profile(self, s):
        return self.Am * np.cos(self.eta * s)

    def dprofile(self, s):
        return -self.Am * self.eta * np.sin(self.eta * s)

    def d2profile(self, s):
        return -self.Am * self.eta**2 * np.cos(self.eta * s)


@dataclass(frozen=True)
class PCO:
    """The projected-circular-orbit potential, Eq. 6.35, in Hill's frame (x radial):

    U = Cx sqrt((x - rho_c/2)^2 + 1) + Ch sqrt((rho_yz - rho_c)^2 + 1)
        + mu Ce exp(-(rho_yz - rho_c)^2 / Le),   rho_yz = sqrt(y^2 + z^2).

    This is the bounded ring of Eq. 5.6 turned into the y-z plane (a cyclic permutation of
    the axes) with the x term as its plane term, so its equilibria and force bound (Eq. 6.39,
    sqrt(Cx^2 + Ch^2) when the hyperbolic terms dominate) are the bounded ring's.
    The x term is as printed: it pulls x towards rho_c / 2.
    """

    Ch: float
    Cx: float
    rho_c: float
    mu: float = 0.0
    Ce: float = 0.0
    Le: float = 1.0
    is_gradient: ClassVar[bool] = True

    def __post_init__(self) -> None:
        check_nonnegative("Cx", self.Cx)
        check_positive("rho_c", self.rho_c)
        object.__setattr__(self, "_ring", BoundedRing(Ch=self.Ch, r=self.rho_c, Cz=self.Cx,
                                                      mu=self.mu, Ce=self.Ce, Le=self.Le))

    @property
    def ring(self) -> BoundedRing:
        """The bounded ring this potential is, in its own frame."""
        return self._ring  # type: ignore[attr-defined]

    def to_local(self, x: Array) -> Array:
        """(y, z, x - rho_c/2): the ring's frame, (N, 3) [m]."""
        x = _as_positions(x)
        return np.column_stack([x[:, 1], x[:, 2], x[:, 0] - 0.5 * self.rho_c])

    def potential(self, t, x):
        return self.ring.potential(t, self.to_local(x))

    def force(self, t, x):
        f = self.ring.force(t, self.to_local(x))
        return np.column_stack([f[:, 2], f[:, 0], f[:, 1]])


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


# --------------------------------------------------------------------------------------
# additive terms: constraining walls and obstacles


@dataclass(frozen=True)
class Walls:
    """Constraining walls, Eqs. 4.7-4.8: Gaussian ridges at the bounds of each given axis.

    U_c = sum_k Ac [exp(-(x_k - w_k1)^2 / Lc) + exp(-(x_k - w_k2)^2 / Lc)] for the axes
    given as (w1, w2) bounds [m]. Agents stay inside when Ac > v_max^2 / 2 (Section 4.1.2).
    ``Lc`` [m^2].
    """

    Ac: float
    Lc: float
    x: tuple[float, float] | None = None
    y: tuple[float, float] | None = None
    z: tuple[float, float] | None = None
    is_gradient: ClassVar[bool] = True

    def __post_init__(self) -> None:
        check_nonnegative("Ac", self.Ac)
        check_positive("Lc", self.Lc)
        for k in "xyz":
            b = getattr(self, k)
            if b is None:
                continue
            if len(b) != 2:
                raise ParameterError(k, f"bounds must be (lower, upper), got {b!r}")
            lo, hi = check_finite(f"{k}[0]", b[0]), check_finite(f"{k}[1]", b[1])
            if not lo < hi:
                raise ParameterError(k, f"lower bound must be below upper, got {b!r}")
            object.__setattr__(self, k, (lo, hi))

    def _axes(self):
        for i, k in enumerate("xyz"):
            b = getattr(self, k)
            if b is not None:
                yield i, b

    def potential(self, t, x):
        x = _as_positions(x)
        U = np.zeros(x.shape[0])
        for i, (lo, hi) in self._axes():
            for w in (lo, hi):
                d = x[:, i] - w
                U += self.Ac * np.exp(-d * d / self.Lc)
        return U

    def force(self, t, x):
        x = _as_positions(x)
        f = np.zeros_like(x)
        for i, (lo, hi) in self._axes():
            for w in (lo, hi):
                d = x[:, i] - w
                f[:, i] += 2.0 * self.Ac / self.Lc * d * np.exp(-d * d / self.Lc)
        return f


@dataclass(frozen=True)
class GaussianObstacles:
    """Gaussian obstacles, Eq. 2.22: U = sum_k C_ob,k exp(-|x - x_obs,k|^2 / L_ob,k).

    ``centres`` (K, 3) [m]; ``C_ob`` (K,) amplitudes; ``L_ob`` (K,) widths [m^2] (a
    scalar applies to all). Section 5.5.3 uses them to steer a swarm around obstacles.
    """

    centres: Any
    C_ob: Any
    L_ob: Any
    is_gradient: ClassVar[bool] = True

    def __post_init__(self) -> None:
        c = np.array(self.centres, dtype=np.float64).reshape(-1, 3)
        k = c.shape[0]
        C = np.broadcast_to(np.asarray(self.C_ob, dtype=np.float64), (k,)).copy()
        L = np.broadcast_to(np.asarray(self.L_ob, dtype=np.float64), (k,)).copy()
        if not np.all(np.isfinite(c)):
            raise ParameterError("centres", f"must be finite, got {c.tolist()!r}")
        for i in range(k):
            check_nonnegative(f"C_ob[{i}]", C[i])
            check_positive(f"L_ob[{i}]", L[i])
        for a in (c, C, L):
            a.setflags(write=False)
        object.__setattr__(self, "centres", c)
        object.__setattr__(self, "C_ob", C)
        object.__setattr__(self, "L_ob", L)

    def potential(self, t, x):
        x = _as_positions(x)
        U = np.zeros(x.shape[0])
        for c, C, L in zip(self.centres, self.C_ob, self.L_ob, strict=True):
            d = x - c
            U += C * np.exp(-np.einsum("ij,ij->i", d, d) / L)
        return U

    def force(self, t, x):
        x = _as_positions(x)
        f = np.zeros_like(x)
        for c, C, L in zip(self.centres, self.C_ob, self.L_ob, strict=True):
            d = x - c
            g = C * np.exp(-np.einsum("ij,ij->i", d, d) / L)
            f += (2.0 / L) * g[:, None] * d
        return f


# --------------------------------------------------------------------------------------
# orientation and sums


def dcm(phi: float, theta: float) -> Array:
    """Direction cosine matrix C1(phi) C2(theta), Eqs. 4.13-4.15 [phi, theta in rad], (3, 3).

    Note: Eq. 4.15 prints cos(theta) at row 2, column 2, but the product of Eqs. 4.13 and
    4.14 (and orthogonality) gives cos(phi); this follows the two equations.
    """
    check_finite("phi", phi)
    check_finite("theta", theta)
    c1 = np.array(
        [[1.0, 0.0, 0.0], [0.0, math.cos(phi), math.sin(phi)], [0.0, -math.sin(phi), math.cos(phi)]]
    )
    c2 = np.array(
        [
            [math.cos(theta), 0.0, -math.sin(theta)],
            [0.0, 1.0, 0.0],
            [math.sin(theta), 0.0, math.cos(theta)],
        ]
    )
    return c1 @ c2


@dataclass(frozen=True)
class Rotated:
    """A term placed and oriented: U(x) = U_term(DCM (x - centre)) (Eq. 4.16, x' = DCM x).

    The pattern then lies in the plane that the DCM maps onto the x'-y' plane (Fig. 4.27),
    about ``centre`` [m]. ``phi``, ``theta`` [rad]. Force: DCM^T f_term(DCM (x - centre)).
    """

    term: SteeringTerm
    phi: float = 0.0
    theta: float = 0.0
    centre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    matrix: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        m = dcm(self.phi, self.theta)
        m.setflags(write=False)
        object.__setattr__(self, "matrix", m)
        if len(self.centre) != 3:
            raise ParameterError("centre", f"must have 3 entries, got {self.centre!r}")
        c = tuple(check_finite(f"centre[{i}]", v) for i, v in enumerate(self.centre))
        object.__setattr__(self, "centre", c)

    @property
    def is_gradient(self) -> bool:  # type: ignore[override]
        return self.term.is_gradient

    def to_local(self, x: Array) -> Array:
        """Positions in the pattern's frame, DCM (x - centre), (N, 3) [m]."""
        return (_as_positions(x) - np.asarray(self.centre)) @ self.matrix.T

    def potential(self, t, x):
        return self.term.potential(t, self.to_local(x))

    def force(self, t, x):
        return self.term.force(t, self.to_local(x)) @ self.matrix


@dataclass(frozen=True)
class Steering:
    """The steering potential as a sum of terms (pattern + walls + obstacles), Eq. 2.21."""

    terms: tuple[SteeringTerm, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "terms", tuple(self.terms))
        if not self.terms:
            raise ParameterError("steering", "needs at least one term (use Zero for none)")

    @property
    def is_gradient(self) -> bool:
        return all(term.is_gradient for term in self.terms)

    def potential(self, t, x):
        x = _as_positions(x)
        return sum((term.potential(t, x) for term in self.terms), np.zeros(x.shape[0]))

    def force(self, t, x):
        x = _as_positions(x)
        return sum((term.force(t, x) for term in self.terms), np.zeros_like(x))

    def force_at(self, t, p):
        fx = fy = fz = 0.0
        for term in self.terms:  # in the order force sums them
            gx, gy, gz = force_at(term, t, p)
            fx, fy, fz = fx + gx, fy + gy, fz + gz
        return fx, fy, fz


# --------------------------------------------------------------------------------------
# registry: scenario and console names -> constructors


def _fixed(cls: type, **preset: Any) -> Callable[..., Any]:
    """A constructor with some parameters fixed by the kind (e.g. a line's axis weights)."""

    def build(**params: Any) -> Any:
        clash = set(preset) & set(params)
        if clash:
            name = sorted(clash)[0]
            raise ParameterError(name, "is fixed by this kind of steering")
        return cls(**preset, **params)

    build.cls = cls  # type: ignore[attr-defined]
    build.preset = preset  # type: ignore[attr-defined]
    return build


#: kind name -> (constructor, thesis equation). The names are what scenarios and the
#: console use (``steering.kind``).
STEERING_KINDS: Mapping[str, tuple[Callable[..., Any], str]] = {
    "none": (_fixed(Zero), "4.4"),
    "point": (_fixed(Quadratic), "4.1, 3.13"),
    "line": (_fixed(Quadratic, weights=(0.0, 1.0, 1.0)), "4.2"),
    "plane": (_fixed(Quadratic, weights=(0.0, 0.0, 1.0)), "4.3"),
    "track": (_fixed(Quadratic, weights=(1.0, 1.0, 0.0)), "3.15"),
    "pitchfork_clusters": (_fixed(PitchforkAxes), "4.5, Table 4.1"),
    "pitchfork_lines": (_fixed(PitchforkAxes, mu_x=None), "4.6, Table 4.2"),
    "pitchfork_ring": (_fixed(PitchforkRing), "3.29, 4.9"),
    "pitchfork_sphere": (_fixed(PitchforkSphere), "4.10"),
    "transcritical_line": (_fixed(Transcritical), "4.22"),
    "cusp_ring": (_fixed(CuspRing), "2.31"),
    "cusp_sphere": (_fixed(CuspSphere), "2.31, Section 4.2.3"),
    "bounded_ring": (_fixed(BoundedRing), "5.4-5.6"),
    "bounded_sphere": (_fixed(BoundedSphere), "5.4-5.5"),
    "multi_ring": (_fixed(MultiRing), "4.12"),
    "grid": (_fixed(Grid), "4.11"),
    "hopf": (_fixed(Hopf), "3.53"),
    "pco": (_fixed(PCO), "6.35"),
}


def make_steering(kind: str, **params: Any) -> SteeringTerm:
    """Build a steering term by its kind name; every error names the parameter at fault."""
    check_choice("kind", kind, STEERING_KINDS)
    build, _ = STEERING_KINDS[kind]
    cls = build.cls  # type: ignore[attr-defined]
    names = {f.name for f in fields(cls) if f.init} - set(build.preset)  # type: ignore[attr-defined]
    check_kwargs(f"steering kind {kind!r}", params, names)
    required = {
        f.name
        for f in fields(cls)
        if f.init
        and f.default is MISSING
        and f.default_factory is MISSING
        and f.name not in build.preset  # type: ignore[attr-defined]
    }
    for name in sorted(required - set(params)):
        raise ParameterError(name, f"missing (required by steering kind {kind!r})")
    return build(**params)
