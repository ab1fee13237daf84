"""Radial potentials (thesis chapters 2-5): one mechanism (:class:`Radial`, a function of
``s = rho - r`` for a ring, ``s = |x| - r`` for a sphere) and a profile per bifurcation:
pitchfork (Eqs. 3.29, 4.9-4.10), cusp (Eq. 2.31), bounded (Eqs. 5.4-5.6), several rings
(Eq. 4.12) and the projected circular orbit (Eq. 6.35)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from agent.core.steering.base import (
    _as_positions,
    _radius,
    _spherical,
    _unit,
)
from swarm_protocol.validate import (
    ParameterError,
    check_finite,
    check_nonnegative,
    check_positive,
)

Array = NDArray[np.float64]


# --------------------------------------------------------------------------------------
# radial potentials: one mechanism, profiles per bifurcation


class Radial:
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
            rho = np.hypot(x[:, 0], x[:, 1])
            f = np.empty_like(x)
            np.multiply(-self.dprofile(rho - self.r)[:, None], _unit(x[:, :2], rho),
                        out=f[:, :2])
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
class PitchforkRing(_PitchforkProfile, Radial):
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
class PitchforkSphere(_PitchforkProfile, Radial):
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
class CuspRing(_CuspProfile, Radial):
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
class CuspSphere(_CuspProfile, Radial):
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
        hyperbolic = self.Ch * s / np.sqrt(s * s + 1.0)
        if self.mu * self.Ce == 0.0:  # no exponential term (one ring): nothing to subtract
            return hyperbolic
        g = np.exp(-s * s / self.Le)
        return hyperbolic - 2.0 * self.mu * self.Ce / self.Le * s * g

    def d2profile(self, s):
        g = np.exp(-s * s / self.Le)
        q = s * s + 1.0
        return self.Ch / (q * np.sqrt(q)) + self.mu * self.Ce * g * (
            -2.0 / self.Le + 4.0 * s * s / self.Le**2
        )


@dataclass(frozen=True)
class BoundedRing(_BoundedProfile, Radial):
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
        if self.Cz == 0.0:  # the same bits as 0 z / sqrt(z^2 + 1): a signed zero, or NaN
            return self.Cz * z
        return self.Cz * z / np.sqrt(z * z + 1.0)

    def d2plane(self, z):
        q = z * z + 1.0
        return self.Cz / (q * np.sqrt(q))


@dataclass(frozen=True)
class BoundedSphere(_BoundedProfile, Radial):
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
class MultiRing(Radial):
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
        local = _as_positions(x)[:, (1, 2, 0)]
        local[:, 2] -= 0.5 * self.rho_c
        return local

    def potential(self, t, x):
        return self.ring.potential(t, self.to_local(x))

    def force(self, t, x):
        return self.ring.force(t, self.to_local(x))[:, (2, 0, 1)]
