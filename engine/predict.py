"""What a formation change will do, before it is sent: the batch simulator run from the
swarm's live state under the new law (pure: arrays in, a Prediction out).

The ground station's pre-flight verification (``ground_station.station``, ``analyze``)
calls :func:`predict` with the agents' positions and velocities from the freshest
telemetry, the law the change puts in force (:func:`agent.core.build.build_law`, the
agents' own), the vehicles' model and actuator limit, the control period and the command
path's delay (each command computed on the state that many control periods old). It
integrates ``horizon`` seconds at a time (RK4, zero-order hold at the control period, the actuator
saturating as :func:`engine.sim.actuator_limit` does), stopping once every agent has been
at rest for HOLD seconds (a swarm that still moves, however close to its pattern, may
yet collide), and reports:

* the smallest separation and when (the closest pair at every control tick), against
  ``safety.d_collision``;
* the largest command and the share of agent-ticks at the actuator limit;
* the time to settle: from then on every sample (each SAMPLE s) is either in the
  predicted pattern (RMS distance from the nearest stable equilibrium of the new law,
  :func:`engine.run.pattern_metrics`, within ``max(PATTERN_TOL, L_r)``: the repulsion
  holds agents about L_r off it) or at rest (every agent slower than V_REST);
* the pattern reached at the end.

The simulation goes on a window of ``horizon`` seconds at a time while the swarm still
closes in on its pattern (the last third of a window ending below FALLING of where it
began), up to MAX_HORIZON: a slow swarm that converges steadily is followed until it
settles. A change is unsafe when the prediction collides (closer than ``d_collision``),
diverges, or stops closing in before it settles (it oscillates or drifts). The thesis's
certificates (Eqs. 5.13, 5.16, 5.26: :mod:`ground_station.core.preflight`) are
sufficient conditions; where they do not apply
(an unbounded potential, a negative X_min) this is what says whether the change is safe.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agent.core.build import build_law, pattern_term
from engine.run import pattern_metrics
from engine.sim import Diverged, LawSource, SimConfig, simulate
from world.core.build import build_model
from world.core.neighbours import closest_pair

__all__ = ["HOLD", "HORIZON", "MAX_HORIZON", "PATTERN_TOL", "PREDICTABLE", "SAMPLE", "V_REST",
           "Prediction", "predict"]

Array = NDArray[np.float64]

HORIZON = 60.0  # [s sim] one window of the simulation (more while it still converges)
MAX_HORIZON = 600.0  # [s sim] the most it simulates
FALLING = 0.9  # still converging: the last third of the horizon ends below this share
HOLD = 5.0  # [s sim] settled this long: the simulation stops there
SAMPLE = 0.25  # [s sim] how often the pattern and the speeds are looked at
V_REST = 0.01  # [m/s] every agent slower than this: at rest
PATTERN_TOL = 0.1  # [m] RMS distance from the predicted pattern that counts as in it
MAX_STEP = 0.01  # [s] the RK4 step at most (a whole fraction of the control period)
DEFAULT_PERIOD = 0.05  # [s] the control period where the context gives none
#: the models whose whole state the telemetry's positions and velocities give (a UAV's
#: autopilot, attitude and airspeed are not in it: its prediction would start wrong)
PREDICTABLE = frozenset({"point_mass", "first_order", "speed_heading", "hcw",
                         "relative_two_body", "l2_linear", "crtbp"})


@dataclass(frozen=True)
class Prediction:
    """The forecast of one change. Times are seconds after the change; ``settle`` None:
    not settled within ``horizon``."""

    horizon: float
    period: float
    delay: float
    n: int
    min_separation: float
    t_min_separation: float
    d_collision: float
    peak_command: float
    u_max: float
    saturated: float  # share of agent-ticks at the actuator limit, 0..1
    settle: float | None
    pattern_error: float | None  # [m] at the end (None: the law predicts no pattern)
    pattern: str  # the stable equilibria, as words
    diverged: bool = False
    ran: float = math.nan  # [s sim] how far it simulated (less than horizon: at rest)
    converging: bool = False  # not settled at the horizon, but still closing in

    @property
    def collides(self) -> bool:
        return self.min_separation < self.d_collision

    @property
    def safe(self) -> bool:
        return not self.diverged and not self.collides and (
            self.settle is not None or self.converging)

    @property
    def reasons(self) -> str:
        out = []
        if self.diverged:
            out.append("the simulated swarm diverges")
        if self.collides:
            out.append(f"predicted collision: separation {self.min_separation:.3g} m at "
                       f"+{self.t_min_separation:.3g} s < d_collision {self.d_collision:g} m")
        if not self.diverged and self.settle is None and not self.converging:
            out.append(f"no convergence within {self.horizon:g} s (pattern error "
                       f"{_m(self.pattern_error)} at the end, not falling)")
        return "; ".join(out)

    def lines(self) -> list[str]:
        """The forecast for a user, one fact a line."""
        head = (f"predicted from the live state ({self.n} agents, control period "
                f"{self.period:g} s, command delay {self.delay * 1e3:.0f} ms), "
                f"{self.ran:.3g} s simulated (at most {self.horizon:g}):")
        if self.diverged:
            return [head, "  the simulated swarm diverges"]
        limit = (f" (actuator limit {self.u_max:g}, at it {self.saturated:.0%} of agent-ticks)"
                 if math.isfinite(self.u_max) else " (no actuator limit)")
        return [
            head,
            f"  min separation {self.min_separation:.3g} m at +{self.t_min_separation:.3g} s "
            f"(d_collision {self.d_collision:g} m){': COLLISION' if self.collides else ''}",
            f"  peak command {self.peak_command:.3g}{limit}",
            ("  settles in " + f"{self.settle:.3g} s" if self.settle is not None
             else f"  still converging at {self.horizon:g} s" if self.converging
             else f"  does not settle within {self.horizon:g} s"),
            f"  pattern: {self.pattern or 'none predicted'}; error at the end "
            f"{_m(self.pattern_error)}",
        ]


def _m(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g} m"


class _Delayed(LawSource):
    """The law on the state ``k`` control periods old (the command path's delay); it
    ends the run once the swarm has been at rest (``rest()``: since when) for HOLD
    seconds."""

    def __init__(self, cfg: SimConfig, k: int, rest):
        super().__init__(cfg)
        self.past: deque[Array] = deque(maxlen=k + 1)
        self.rest = rest

    def command(self, t: float, x: Array, u: Array) -> Array:
        self.past.append(x.copy())
        return super().command(t, self.past[0], u)

    def interrupted(self, t: float) -> bool:
        since = self.rest()
        return since is not None and t - since >= HOLD


def _words(metrics: Mapping[str, Any] | None) -> str:
    if metrics is None:
        return ""
    return ", ".join(f"{e['kind']} at {_loc(e['location'])}" for e in metrics["predicted"])


def _loc(x: Any) -> str:
    if isinstance(x, (list, tuple)):
        return "(" + ", ".join(f"{v:.3g}" for v in x) + ") m"
    return f"{x:.3g} m"


def predict(model_name: str, tables: Mapping[str, Any], context: Mapping[str, Any],
            pos: Array, vel: Array, horizon: float = HORIZON, delay: float = 0.0
            ) -> Prediction:
    """The forecast of putting ``tables`` (a stage's law, with ``dynamics``) in force now
    on vehicles ``model_name`` at positions ``pos`` (N, 3) [m] with velocities ``vel``
    (N, 3) [m/s]; ``context`` the scenario's dynamics, actuator, safety and the control
    ``period`` [s]; ``delay`` [s] the command path's. ParameterError if the tables make no
    law."""
    dyn = {**context.get("dynamics", {}), **tables.get("dynamics", {})}
    law = build_law(model_name, dict(tables))
    model, params = build_model(dyn)
    period = float(context.get("period") or DEFAULT_PERIOD)
    dt = period / math.ceil(period / MAX_STEP - 1e-9)
    u_max = float(context.get("actuator", {}).get("u_max", math.inf))
    d_col = float(context.get("safety", {}).get("d_collision", 0.0))
    pos, vel = np.asarray(pos, dtype=np.float64), np.asarray(vel, dtype=np.float64)
    n = pos.shape[0]
    x0 = model.make_state(pos, vel)
    cfg = SimConfig(law, model, params, t_end=horizon, method="sampled", dt=dt,
                    control_dt=period, sample_dt=SAMPLE, u_max=u_max)
    term = pattern_term(law.steering)
    tol = max(PATTERN_TOL, float(law.pair.Lr))
    acc: dict[str, Any] = {"sep": math.inf, "t_sep": 0.0, "peak": 0.0, "at_limit": 0,
                           "ticks": 0, "next": 0.0, "since": None, "rest": None,
                           "error": None, "trend": []}

    def look(t: float, x: Array, u: Array) -> None:
        """Every SAMPLE: in the pattern or at rest (settled since when), or not."""
        m = pattern_metrics(term, model.positions(x))
        acc["error"] = None if m is None else m["pattern_error"]
        v = model.velocity(x, u)
        speed = float(np.sqrt((v * v).sum(1)).max()) if v.shape[0] else 0.0
        rest = speed <= V_REST
        acc["trend"].append((t, acc["error"] if acc["error"] is not None else speed))
        for key, ok in (("since", rest or (acc["error"] is not None
                                           and acc["error"] <= tol)), ("rest", rest)):
            if not ok:
                acc[key] = None
            elif acc[key] is None:
                acc[key] = t

    def monitor(t: float, x: Array, u: Array) -> None:
        sep = closest_pair(model.positions(x))
        if sep < acc["sep"]:
            acc["sep"], acc["t_sep"] = sep, t
        norm = np.sqrt(np.einsum("ij,ij->i", u, u))
        acc["peak"] = max(acc["peak"], float(norm.max()) if n else 0.0)
        if math.isfinite(u_max) and u.shape[1] == 3:
            acc["at_limit"] += int((norm >= u_max * (1 - 1e-6)).sum())
        acc["ticks"] += n
        if t + 1e-9 >= acc["next"]:
            look(t, x, u)
            acc["next"] = t + SAMPLE

    words = _words(pattern_metrics(term, pos))
    source = _Delayed(cfg, round(delay / period), lambda: acc["rest"])
    t0, x, u, ran, converging = 0.0, x0, None, 0.0, False
    while True:  # a window of `horizon` s at a time, on while it still closes in
        end = t0 + horizon
        try:
            res = simulate(dataclasses.replace(cfg, t_end=end), x, t0=t0, u0=u,
                           source=source, monitor=monitor)
        except Diverged:
            return Prediction(end, period, delay, n, acc["sep"], acc["t_sep"], d_col,
                              acc["peak"], u_max, 0.0, None, None, words, diverged=True)
        if res.stats.get("interrupted"):  # at rest for HOLD s
            ran, converging = float(res.stats["t"]), False
            break
        look(end, res.x_end, res.u_end)
        ran, x, u, t0 = end, res.x_end, res.u_end, end
        converging = acc["since"] is None and _falling(acc["trend"], end - horizon, end)
        if not converging or end >= MAX_HORIZON - 1e-9:
            break
    return Prediction(ran if converging or acc["since"] is None else horizon, period, delay,
                      n, acc["sep"], acc["t_sep"], d_col, acc["peak"], u_max,
                      acc["at_limit"] / max(acc["ticks"], 1), acc["since"], acc["error"],
                      words, ran=ran, converging=converging)


def _falling(trend: list[tuple[float, float]], t0: float, t1: float) -> bool:
    """Whether the distance from the pattern (or, with none, the top speed) ends the last
    third of [t0, t1] below FALLING of where that third began, and never rose above it."""
    tail = [d for t, d in trend if t >= t0 + (t1 - t0) * 2 / 3]
    return len(tail) >= 2 and tail[-1] < FALLING * tail[0] and max(tail) <= tail[0] * (1 + 1e-9)
