"""Pre-flight verification of a parameter set: the thesis's guarantees, before sending (pure).

For the law's tables a command would put in force (and the scenario's vehicles):

* **force bound**, Eq. 5.16: sup|grad U^S| (5.9) + (C_r/L_r) e^(-X_min/L_r) (5.10) +
  sigma V_m (5.14) must not exceed the actuator limit ``actuator.u_max`` [N]. An unbounded
  potential (Eq. 3.29) has no sup: the bound does not apply, and says so;
* **collision condition**, Eq. 5.13 (second-order agents): where 2 C_r > m V_m^2,
  X_min = L_r ln(2 C_r / (m V_m^2)) must exceed ``safety.d_collision``; otherwise X_min
  would be negative and the condition does not apply;
* **speed/heading vehicles**, Eq. 5.26 with 5.24: X_min = L_r ln(C_r / (V_max L_r)) must be
  at least 2 R_turning = 2 V_max / psidot_max.

V_m [m/s], the largest speed: for a second-order agent under a bounded steering force,
the terminal speed sup|grad U^S| / sigma (force balance against the damping of Eq. 5.1),
or the fastest agent the world reports if that is larger; for an unbounded potential
(the pitchfork, Eq. 3.29) the thesis gives no a-priori speed, so the measured one is used
and the report says so. A speed/heading vehicle flies at most V_max.

These are sufficient conditions: a check that holds assures its property, one that is
violated or does not apply assures nothing. The ground station decides with the
prediction (:mod:`engine.predict`: the batch simulator from the live state) when it has
the swarm's state, and with these checks only when it has none yet.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from agent.core.build import (
    SECOND_ORDER_MODELS,
    SPEED_HEADING_MODELS,
    build_law,
    pattern_term,
)
from agent.core.guarantees import (
    equilibria,
    force_bound,
    steering_force_sup,
    turning_radius,
    x_min_first_order,
    x_min_second_order,
)

__all__ = ["Check", "Report", "preflight"]



@dataclass(frozen=True)
class Check:
    """One guarantee: ``ok`` True (holds), False (violated), None (cannot be assured)."""

    name: str
    ok: bool | None
    text: str


@dataclass(frozen=True)
class Report:
    checks: list[Check]
    numbers: dict[str, Any] = field(default_factory=dict)
    equilibria: list[str] = field(default_factory=list)

    @property
    def safe(self) -> bool:
        return all(c.ok is not False for c in self.checks)

    @property
    def reasons(self) -> str:
        return "; ".join(f"{c.name}: {c.text}" for c in self.checks if c.ok is False)

    def lines(self) -> list[str]:
        mark = {True: "ok  ", False: "FAIL", None: "??  "}
        out = [f"{mark[c.ok]} {c.name}: {c.text}" for c in self.checks]
        if self.equilibria:
            out.append("predicted: " + "; ".join(self.equilibria))
        return out


def _g(x: float) -> str:
    return "inf" if math.isinf(x) else f"{x:.4g}"


def preflight(model: str, tables: Mapping[str, Any], context: Mapping[str, Any],
              v_measured: float | None = None) -> Report:
    """The checks of the module docstring for ``tables`` (a stage's, with ``dynamics``)
    on vehicles ``model`` with the scenario's ``context`` (dynamics, actuator, safety);
    ``v_measured`` the fastest agent now [m/s]. ParameterError if the tables do not make
    a law."""
    law = build_law(model, dict(tables))
    pair = law.pair
    dyn = {**context.get("dynamics", {}), **tables.get("dynamics", {})}
    u_max = float(context.get("actuator", {}).get("u_max", math.inf))
    d_col = float(context.get("safety", {}).get("d_collision", 0.0))
    f_sup = steering_force_sup(law.steering)
    checks: list[Check] = []
    numbers: dict[str, Any] = {"steering_force_sup": f_sup, "u_max": u_max}
    eq = []
    try:
        eq = [f"{e.kind} at {e.location}" for e in equilibria(pattern_term(law.steering))
              if e.stable]
    except Exception:
        eq = []

    if model in SPEED_HEADING_MODELS:
        V = float(dyn.get("V_max", math.inf))
        psidot = math.radians(float(dyn.get("psidot_max_deg", math.inf)))
        numbers.update(V_max=V)
        if not math.isfinite(V) or pair.Cr <= 0:
            checks.append(Check("Eq. 5.26", None, "no finite V_max or no repulsion: no "
                                "separation is assured"))
        else:
            x_min = x_min_first_order(pair.Cr, pair.Lr, V)
            r_turn = turning_radius(V, psidot) if math.isfinite(psidot) and psidot > 0 else 0.0
            numbers.update(x_min=x_min, R_turning=r_turn)
            ok = x_min >= 2 * r_turn and x_min > d_col
            checks.append(Check("Eq. 5.26", ok, f"X_min = L_r ln(C_r/(V_max L_r)) = "
                                f"{_g(x_min)} m {'>=' if ok else '<'} 2 R_turning = "
                                f"{_g(2 * r_turn)} m (C_r = {_g(pair.Cr)}, L_r = "
                                f"{_g(pair.Lr)} m, V_max = {_g(V)} m/s"
                                + ("" if r_turn else "; no turn-rate limit given: "
                                   "dynamics.psidot_max_deg") + ")"))
        checks.append(Check("speed", True, f"V_d is capped at V_max = {_g(V)} m/s (Eq. 5.20)"))
        return Report(checks, numbers, eq)

    m = float(dyn.get("m", 1.0))
    sigma = float(getattr(law, "sigma", getattr(law, "lambda_v", 0.0)))
    source = "measured"
    V = v_measured if v_measured is not None else math.nan
    if math.isfinite(f_sup) and sigma > 0 and model in SECOND_ORDER_MODELS:
        v_term = f_sup / sigma
        if not v_measured or v_term >= v_measured:
            V, source = v_term, f"sup|grad U^S| / sigma = {_g(f_sup)} / {_g(sigma)}"
    numbers.update(V_m=V, m=m, sigma=sigma)
    if model not in SECOND_ORDER_MODELS:  # a velocity law: Eq. 5.26 with its speed
        V_cap = float(dyn.get("V_max", math.inf))
        V = min(V, V_cap) if math.isfinite(V) else V_cap
        if math.isfinite(V) and V > 0 and pair.Cr > 0:
            x_min = x_min_first_order(pair.Cr, pair.Lr, V)
            ok = x_min > d_col
            checks.append(Check("Eq. 5.26", ok, f"X_min = {_g(x_min)} m against d_collision "
                                f"{_g(d_col)} m (V = {_g(V)} m/s)"))
        else:
            checks.append(Check("Eq. 5.26", None, "no speed bound: no separation assured"))
        x_min = d_col
    elif not (V > 0):
        checks.append(Check("Eq. 5.13", None, "no speed known yet (unbounded potential, no "
                            "telemetry): separation not assured"))
        x_min = 0.0
    elif pair.Cr <= 0:
        checks.append(Check("Eq. 5.13", False, "C_r = 0: no repulsion, agents can collide"))
        x_min = 0.0
    else:
        lhs, rhs = 2 * pair.Cr, m * V * V
        x_min = x_min_second_order(pair.Cr, pair.Lr, m, V)
        numbers["x_min"] = x_min
        what = (f"2 C_r = {_g(lhs)} {'>' if lhs > rhs else '<='} m V_m^2 = {_g(rhs)} "
                f"(m = {_g(m)} kg, V_m = {_g(V)} m/s, {source})")
        if lhs <= rhs:  # X_min would be negative: the condition assures nothing
            checks.append(Check("Eq. 5.13", None, f"does not apply: {what}, X_min < 0"))
        else:
            ok = x_min > d_col
            checks.append(Check("Eq. 5.13", ok, f"{what}; X_min = {_g(x_min)} m against "
                                f"d_collision {_g(d_col)} m"))
    if model in SECOND_ORDER_MODELS:
        fb = force_bound(law.steering, pair, sigma if model == "point_mass" else 0.0,
                         V if math.isfinite(V) else 0.0, max(x_min, 0.0))
        numbers["force_bound"] = fb.total
        if math.isinf(fb.steering):
            checks.append(Check("Eq. 5.16", None, "does not apply: the potential is "
                                "unbounded (no sup |grad U^S|, Eq. 3.29)"))
        elif math.isinf(u_max):
            checks.append(Check("Eq. 5.16", True, f"bound {_g(fb.total)} N; no actuator "
                                "limit to exceed"))
        else:
            ok = fb.total <= u_max
            checks.append(Check("Eq. 5.16", ok, f"force bound {_g(fb.steering)} + "
                                f"{_g(fb.repulsion)} + {_g(fb.damping)} = {_g(fb.total)} N "
                                f"{'<=' if ok else '>'} actuator limit u_max = {_g(u_max)} N"))
    return Report(checks, numbers, eq)
