"""Build the control law from a stage's parameter tables (plain data from a scenario).

The tables are those of :func:`swarm_protocol.scenario.stages`: ``steering``, ``walls``,
``obstacles``, ``repulsion``, ``attraction``, ``alignment`` and the law's part of
``dynamics``. A :class:`~swarm_protocol.validate.ParameterError` from a constructor is
re-raised with the scenario key that holds the value (``steering.mu``, ``repulsion.Zr``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from agent.core.control import FirstOrder, Law, OrbitTracking, SecondOrder, SpeedHeading
from agent.core.pairwise import PairParams
from agent.core.steering import (
    GaussianObstacles,
    Rotated,
    Steering,
    SteeringTerm,
    Walls,
    make_steering,
)
from swarm_protocol.constants import MU_EARTH
from swarm_protocol.validate import ParameterError

__all__ = ["FORCE_MODELS", "ORBIT_MODELS", "SECOND_ORDER_MODELS", "SPEED_HEADING_MODELS",
           "build_law", "build_pair", "build_steering", "pattern_term"]

#: the vehicle models by the law that drives them: a force with damping (Eq. 5.1), a force
#: tracking an orbit (Eqs. 6.36-6.38), speed and heading guidance (Eqs. 5.18-5.21); all of
#: the first two are second order (Eq. 5.13 applies to them)
FORCE_MODELS = ("point_mass", "l2_linear", "crtbp")
ORBIT_MODELS = ("hcw", "relative_two_body")
SECOND_ORDER_MODELS = FORCE_MODELS + ORBIT_MODELS
SPEED_HEADING_MODELS = ("speed_heading", "uav")

_PAIR_TABLE = {"Cr": "repulsion", "Lr": "repulsion", "Zr": "repulsion", "Ca": "attraction",
               "La": "attraction", "Co": "alignment", "Lo": "alignment"}


def _under(table: str, build: Callable[[], Any], key_map: Mapping[str, str] | None = None):
    """Run ``build``; a ParameterError's key is prefixed with its table."""
    try:
        return build()
    except ParameterError as exc:
        t = key_map.get(exc.key, table) if key_map else table
        raise ParameterError(f"{t}.{exc.key}", exc.reason) from None


def build_steering(tables: Mapping[str, Any]) -> SteeringTerm:
    """The steering potential: the pattern (placed, oriented), plus walls and obstacles."""
    st = dict(tables["steering"])
    kind = st.pop("kind")
    centre = st.pop("centre", (0.0, 0.0, 0.0))
    phi, theta = st.pop("phi_deg", 0.0), st.pop("theta_deg", 0.0)
    pattern = _under("steering", lambda: make_steering(kind, **st))
    if phi or theta or any(centre):
        pattern = _under("steering", lambda: Rotated(pattern, math.radians(phi),
                                                     math.radians(theta), tuple(centre)))
    terms: list[SteeringTerm] = [pattern]
    walls = tables.get("walls")
    if walls:
        terms.append(_under("walls", lambda: Walls(**walls)))
    obstacles = tables.get("obstacles") or []
    if obstacles:
        terms.append(_under("obstacles", lambda: GaussianObstacles(
            centres=[o["centre"] for o in obstacles], C_ob=[o["C_ob"] for o in obstacles],
            L_ob=[o["L_ob"] for o in obstacles])))
    return terms[0] if len(terms) == 1 else Steering(tuple(terms))


def pattern_term(steering: SteeringTerm) -> SteeringTerm:
    """The pattern term of a built steering potential (without walls and obstacles)."""
    return steering.terms[0] if isinstance(steering, Steering) else steering


def build_pair(tables: Mapping[str, Any]) -> PairParams:
    rep, att, ali = tables["repulsion"], tables["attraction"], tables["alignment"]
    return _under("repulsion", lambda: PairParams(
        Cr=rep["Cr"], Lr=rep["Lr"], Zr=rep["Zr"], Ca=att["Ca"], La=att["La"], Co=ali["Co"],
        Lo=ali["Lo"]), _PAIR_TABLE)


def build_law(model: str, tables: Mapping[str, Any]) -> Law:
    """The law for a vehicle model (``point_mass``, ``first_order``, ``speed_heading``)."""
    steering, pair, dyn = build_steering(tables), build_pair(tables), tables["dynamics"]
    if model in FORCE_MODELS:
        return _under("dynamics", lambda: SecondOrder(steering, pair, sigma=dyn["sigma"]))
    if model == "first_order":
        return _under("dynamics", lambda: FirstOrder(steering, pair, v_max=dyn["V_max"]))
    if model in SPEED_HEADING_MODELS:
        return _under("dynamics", lambda: SpeedHeading(steering, pair, u_c=dyn["u_c"],
                                                       V_max=dyn["V_max"]))
    if model in ORBIT_MODELS:
        omega = math.sqrt((dyn.get("mu_g") or MU_EARTH) / dyn["R_t"] ** 3)
        st = tables["steering"]
        rho_c = st.get("rho_c", 0.0) if st["kind"] == "pco" else 0.0
        return _under("dynamics", lambda: OrbitTracking(steering, pair, dyn["lambda_v"],
                                                        rho_c, omega))
    raise ParameterError("dynamics.model", f"unknown value {model!r}")
