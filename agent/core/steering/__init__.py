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

The kinds by module: :mod:`~agent.core.steering.radial` (rings and spheres),
:mod:`~agent.core.steering.cartesian` (attractors, axes, grid, Hopf),
:mod:`~agent.core.steering.terms` (walls, obstacles, rotation, the sum); this module names
them (:data:`STEERING_KINDS`, :func:`make_steering`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import MISSING, fields
from typing import Any

from agent.core.steering.base import SteeringTerm, dcm, force_at
from agent.core.steering.cartesian import Grid, Hopf, PitchforkAxes, Quadratic, Transcritical, Zero
from agent.core.steering.radial import (
    PCO,
    BoundedRing,
    BoundedSphere,
    CuspRing,
    CuspSphere,
    MultiRing,
    PitchforkRing,
    PitchforkSphere,
)
from agent.core.steering.terms import GaussianObstacles, Rotated, Steering, Walls
from swarm_protocol.validate import ParameterError, check_choice, check_kwargs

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
