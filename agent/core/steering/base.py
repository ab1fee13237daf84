"""The steering terms' shared parts: what every term provides (:class:`SteeringTerm`), one
agent's force (:func:`force_at`), the geometry of radial potentials (zero direction where
the radius is zero) and the rotation of a pattern (:func:`dcm`, Eq. 4.13)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.validate import (
    check_finite,
)

Array = NDArray[np.float64]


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
    if norm.all():
        return v / norm[:, None]
    out = np.zeros_like(v)
    np.divide(v, norm[:, None], out=out, where=norm[:, None] > 0.0)
    return out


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
