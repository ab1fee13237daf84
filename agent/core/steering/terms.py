"""Additive terms and composition (thesis chapter 4): constraining walls and Gaussian
obstacles, a pattern rotated by its Euler angles (:class:`Rotated`), and the sum a law
steers by (:class:`Steering`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from agent.core.steering.base import (
    SteeringTerm,
    _as_positions,
    dcm,
    force_at,
)
from swarm_protocol.validate import (
    ParameterError,
    check_finite,
    check_nonnegative,
    check_positive,
)

Array = NDArray[np.float64]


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
