"""Build the vehicle model and the initial state from a scenario's tables (plain data)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.constants import MU_EARTH
from swarm_protocol.validate import ParameterError
from world.core.dynamics import (
    FirstOrder,
    Libration,
    Model,
    Orbit,
    PointMass,
    SpeedHeading,
    get_model,
)
from world.core.orbital import pco_state
from world.core.uav import UAVParams

__all__ = ["build_model", "initial_state"]


def build_model(dynamics: Mapping[str, Any]) -> tuple[Model, Any]:
    """(model, its parameters) from the ``dynamics`` table; errors name ``dynamics.<key>``."""
    try:
        model = get_model(dynamics["model"])
        if model.name == "point_mass":
            return model, PointMass(m=dynamics["m"])
        if model.name == "first_order":
            return model, FirstOrder()
        if model.name == "uav":
            return model, UAVParams(V_max=dynamics["V_max"])
        if model.name in ("l2_linear", "crtbp"):
            return model, Libration(m=dynamics["m"])
        if model.name in ("hcw", "relative_two_body"):
            return model, Orbit(m=dynamics["m"], R_t=dynamics["R_t"],
                                mu_g=dynamics.get("mu_g") or MU_EARTH)
        return model, SpeedHeading(
            lambda_v=dynamics["lambda_v"], lambda_psi=dynamics["lambda_psi"],
            Vdot_max=dynamics["Vdot_max"],
            psidot_max=math.radians(dynamics["psidot_max_deg"]),
        )
    except ParameterError as exc:
        key = {"psidot_max": "psidot_max_deg"}.get(exc.key, exc.key)
        raise ParameterError(f"dynamics.{key}", exc.reason) from None


def initial_state(agents: Mapping[str, Any], model: Model, n: int,
                  rng: np.random.Generator, params: Any = None,
                  avoid: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """n random initial states (Section 1.6: randn positions and velocities, seeded).

    ``init = "given"``: ``positions`` (n rows), at rest, along +x at ``speed`` or at
    ``velocities`` (n rows).
    ``init = "randn"``: positions centre + spread * N(0, 1) per axis; ``"uniform"``: centre +
    spread * U(-1, 1). Velocities velocity_spread * N(0, 1), or, when ``speed`` is given,
    that speed along a random heading in the x-y plane. ``planar`` zeroes z and vz.
    ``min_spacing`` [m] redraws agents that start closer than that to another, or to any of
    ``avoid`` (M, 3) (agents already flying, when agents are added).
    ``init = "pco"`` (orbital models, ``params`` the Orbit): on the projected circular orbit
    of radius ``pco_radius`` (Eqs. 6.27-6.32), phases alpha0_deg + k 360/n deg.
    """
    if agents["init"] == "given":
        pos = np.asarray(agents["positions"], dtype=np.float64).reshape(-1, 3)
        if pos.shape[0] != n:
            raise ParameterError("agents.positions", f"{pos.shape[0]} positions for n = {n}")
        if agents.get("velocities") is not None:
            vel = np.asarray(agents["velocities"], dtype=np.float64).reshape(-1, 3)
        else:  # along +x at `speed` (at rest if none; a vehicle with a heading faces +x)
            vel = np.tile([agents["speed"] or 0.0, 0.0, 0.0], (n, 1))
        return model.make_state(pos, vel)
    if agents["init"] == "pco":
        a0 = math.radians(agents["alpha0_deg"])
        return pco_state(agents["pco_radius"], a0 + 2 * math.pi * np.arange(n) / n,
                         params.omega)
    centre = np.asarray(agents["centre"], dtype=np.float64)
    spread = np.asarray(agents["spread"], dtype=np.float64)
    planar = agents["planar"] or model.name == "speed_heading"

    def draw(k: int) -> NDArray[np.float64]:
        if agents["init"] == "uniform":
            p = centre + spread * rng.uniform(-1.0, 1.0, size=(k, 3))
        else:
            p = centre + spread * rng.standard_normal((k, 3))
        if planar:
            p[:, 2] = 0.0
        return p

    pos = draw(n)
    d_min = agents.get("min_spacing", 0.0)
    others = np.zeros((0, 3)) if avoid is None else np.asarray(avoid, dtype=np.float64)
    if d_min > 0 and (n > 1 or others.size):
        # redraw agents that start closer than min_spacing to an earlier one (seeded)
        for _ in range(10_000):
            d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
            close = np.triu(d < d_min, 1).any(axis=0)
            if others.size:
                close |= (np.linalg.norm(pos[:, None] - others[None], axis=-1) < d_min).any(1)
            if not close.any():
                break
            pos[close] = draw(int(close.sum()))
        else:
            raise ParameterError("agents.min_spacing",
                                 f"{n} agents cannot be placed {d_min:g} m apart in this spread")
    if agents["speed"] is not None:
        heading = rng.uniform(-math.pi, math.pi, size=n)
        vel = agents["speed"] * np.column_stack([np.cos(heading), np.sin(heading), np.zeros(n)])
    else:
        vel = agents["velocity_spread"] * rng.standard_normal((n, 3))
    if planar:
        vel[:, 2] = 0.0
    return model.make_state(pos, vel)


def rejoin_states(agents: Mapping[str, Any], model: Model, returning: list[NDArray[np.float64]],
                  n_new: int, flying: NDArray[np.float64], rng: np.random.Generator,
                  params: Any = None, d_collision: float = 0.0) -> NDArray[np.float64]:
    """The states of agents joining a flying swarm: each of ``returning`` (a removed agent's
    last state, (n,)) where it left, unless an agent of ``flying`` (M, n) is within
    max(min_spacing, 2 d_collision) [m] of it (then drawn afresh), and ``n_new`` new ones
    drawn as :func:`initial_state` draws them, clear of the flying. Returns
    (len(returning) + n_new, n)."""
    pos = model.positions(flying)
    spacing = max(agents["min_spacing"], 2 * d_collision)
    rows = []
    for row in returning:
        p = model.positions(row[None])[0]
        if pos.shape[0] and np.sqrt(((pos - p) ** 2).sum(1)).min() < spacing:
            row = initial_state(agents, model, 1, rng, params, avoid=pos)[0]
        rows.append(row)
    if n_new:
        rows.extend(initial_state(agents, model, n_new, rng, params, avoid=pos))
    return np.array(rows)
