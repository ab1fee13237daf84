"""Run a scenario in the batch simulator: schedule, faults, and the metrics of every stage.

Everything is built before anything runs (every stage's law, the model, the initial
state), so a bad value stops the run with its ``FILE:LINE: key: reason`` before the first
step. Then the run goes segment by segment: a segment ends at a schedule change (a new
stage, new parameters for every agent at once, the thesis's reconfigurations) or at a
fault (agents removed, agents added).

Per stage (an interval of the schedule) the metrics are:

* ``pattern``: the predicted stable equilibria of the steering potential, the agents'
  RMS distance from the nearest one at the end of the stage (``pattern_error`` [m]) and
  the groups the agents fell into (count and mean radius or position);
* ``min_separation`` [m] over the stage (the continuous law: on every accepted step, between
  its ends too, :mod:`engine.approach`; sampled control: every control tick) against
  ``x_min``, the
  thesis's estimate (Eq. 5.13, or 5.26 for a speed/heading vehicle) at the largest speed
  seen in the stage, ``x_min_head_on`` (two agents closing at that speed) and
  ``x_min_static`` (where the steering force's supremum is held by the repulsion), the two
  cases 5.13 leaves out;
* ``max_control_force`` (|u|, [N] or [m/s]) against ``force_bound``, Eq. 5.16 with the
  stage's largest speed and smallest separation;
* ``energy_nonincreasing``: E(t) (Eq. 3.52), at every accepted step, never rose by more
  than ``energy_tolerance`` [J], where the thesis says it must not (the continuous law of
  a second-order swarm with dissipation and a fixed gradient steering field); None where
  it makes no such claim, and under sampled control (a held command is another system:
  its E may rise by O(dt) in a tick). ``energy_start``/``energy_end``: E at the stage's
  start and end;
* ``collisions``: distinct pairs that came closer than ``safety.d_collision`` (the
  continuous law: at any time, found on the dense output).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from agent.core.build import (
    FORCE_MODELS,
    ORBIT_MODELS,
    SECOND_ORDER_MODELS,
    SPEED_HEADING_MODELS,
    build_law,
    pattern_term,
)
from agent.core.guarantees import (
    energy,
    equilibria,
    force_bound,
    steering_force_sup,
    x_min_first_order,
    x_min_head_on,
    x_min_second_order,
    x_min_static,
)
from agent.core.steering import PCO, Rotated, SteeringTerm
from engine.approach import pairs_within, separation
from engine.sim import CommandSource, SimConfig, Step, simulate
from swarm_protocol.scenario import (
    PROCESS_FAULTS,
    Scenario,
    ScenarioError,
    Stage,
    merge_change,
    stages,
)
from swarm_protocol.validate import ParameterError
from world.core.build import build_model, initial_state
from world.core.dynamics import Model

Array = NDArray[np.float64]

__all__ = [
    "Batch",
    "RunResult",
    "Runtime",
    "ScenarioError",
    "Trace",
    "build_plan",
    "json_finite",
    "largest_command",
    "pattern_metrics",
    "run_scenario",
]


# --------------------------------------------------------------------------------------
# pattern error


def _local(term: SteeringTerm, pos: Array) -> tuple[SteeringTerm, Array]:
    if isinstance(term, Rotated):
        return term.term, term.to_local(pos)
    if isinstance(term, PCO):
        return term.ring, term.to_local(pos)
    return term, pos


def _distance_to(eq, p: Array) -> Array:
    """Distance of each row of p (N, 3) [m, pattern frame] from an equilibrium set."""
    rho = np.hypot(p[:, 0], p[:, 1])
    if eq.kind in ("ring", "limit_cycle"):
        return np.hypot(rho - eq.location, p[:, 2])
    if eq.kind == "sphere":
        return np.abs(np.linalg.norm(p, axis=1) - eq.location)
    if eq.kind in ("point", "origin"):
        return np.linalg.norm(p - np.asarray(eq.location), axis=1)
    if eq.kind == "line":  # along x at (y, z)
        return np.hypot(p[:, 1] - eq.location[0], p[:, 2] - eq.location[1])
    if eq.kind == "plane":
        return np.abs(p[:, 2] - eq.location[2])
    raise AssertionError(eq.kind)  # pragma: no cover


def pattern_metrics(term: SteeringTerm, pos: Array) -> dict[str, Any] | None:
    """Predicted stable equilibria, RMS distance from the nearest, and the groups."""
    base, p = _local(term, pos)
    try:
        stable = [e for e in equilibria(base) if e.stable]
    except ParameterError:
        return None
    if not stable or pos.shape[0] == 0:
        return None
    D = np.stack([_distance_to(e, p) for e in stable], axis=1)
    nearest = np.argmin(D, axis=1)
    groups = []
    for k, e in enumerate(stable):
        members = p[nearest == k]
        if members.shape[0] == 0:
            continue
        g: dict[str, Any] = {"kind": e.kind, "location": e.location, "count": len(members)}
        if e.kind in ("ring", "limit_cycle"):
            g["mean_radius"] = float(np.hypot(members[:, 0], members[:, 1]).mean())
        elif e.kind == "sphere":
            g["mean_radius"] = float(np.linalg.norm(members, axis=1).mean())
        else:
            g["mean_position"] = members.mean(axis=0).tolist()
        groups.append(g)
    return {
        "predicted": [{"kind": e.kind, "location": e.location} for e in stable],
        "pattern_error": float(np.sqrt(np.mean(D[np.arange(len(p)), nearest] ** 2))),
        "groups": groups,
    }


# --------------------------------------------------------------------------------------
# the run


@dataclass
class _StageAcc:
    """What the monitor gathers through a stage."""

    max_force: float = 0.0
    min_sep: float = math.inf
    max_speed: float = 0.0
    collided: set = field(default_factory=set)
    energies: list = field(default_factory=list)  # one list per segment (faults change E)


@dataclass
class Trace:
    """What the run's monitor measured at every control tick: the very values the stage
    metrics are the extremes of (a plot of ``min_separation`` bottoms at the reported
    minimum), E(t) (Eq. 3.52) where the thesis claims it does not rise, and each stage's
    final positions in its pattern's frame (the frame its equilibria are given in)."""

    t: list[float] = field(default_factory=list)  # [s]
    min_separation: list[float] = field(default_factory=list)  # [m] (inf: one agent)
    max_command: list[float] = field(default_factory=list)  # [N] |u| (speed-heading: V_d [m/s])
    energy_t: list[float] = field(default_factory=list)  # [s]
    energy: list[float] = field(default_factory=list)  # [J]
    ends: list[Array] = field(default_factory=list)  # per stage, (N, 3) [m, pattern frame]


@dataclass
class RunResult:
    """A finished run: samples (ragged when the swarm changes size), the stage metrics and
    the monitor's per-tick :class:`Trace` (empty for a run read back from a record)."""

    scenario: Scenario
    t: list[float]
    positions: list[Array]
    ids: list[NDArray[np.int64]]
    commands: list[Array]
    final_state: Array
    final_ids: NDArray[np.int64]
    stages: list[dict]
    events: list[dict]
    model_name: str
    final_velocities: Array
    states: list[Array] = field(default_factory=list)  # the full state at each sample
    trace: Trace = field(default_factory=Trace)
    #: how it was integrated: method, its settings, the error estimate (engine.sim)
    integration: dict = field(default_factory=dict)

    def metrics(self) -> dict[str, Any]:
        """Whole-run metrics: the worst of the stages."""
        st = self.stages
        e = [s["energy_nonincreasing"] for s in st if s["energy_nonincreasing"] is not None]
        return {
            "min_separation": min(s["min_separation"] for s in st),
            "max_control_force": max(s["max_control_force"] for s in st),
            "force_bound": max(s["force_bound"] for s in st),
            "energy_nonincreasing": all(e) if e else None,
            "collisions": sum(s["collisions"] for s in st),
        }

    def to_json(self) -> dict[str, Any]:
        """The result contract of DESIGN.md section 9."""
        return {
            "scenario": self.scenario.name,
            "reproduces": self.scenario[""]["reproduces"],
            "n": int(self.final_ids.size),
            "t_end": self.scenario.t_end,
            "final": {
                "ids": self.final_ids.tolist(),
                "positions": self.positions[-1].tolist(),
                "velocities": self.final_velocities.tolist(),
            },
            "integration": json_finite(self.integration),
            "metrics": json_finite(self.metrics()),
            "stages": [json_finite(s) for s in self.stages],
            "events": self.events,
        }


def json_finite(obj):
    """JSON has no inf or NaN: such figures become None (reported, not raised)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_finite(v) for v in obj]
    return obj


def largest_command(u: Array) -> float:
    """The largest command of a tick, u (N, k): |u| [N] for a force, the commanded
    speed V_d [m/s] for a speed/heading vehicle (u = (V_d, psi_d))."""
    return float(np.sqrt((u * u).sum(1)).max() if u.shape[1] == 3 else u[:, 0].max())


def _aligned(sc: Scenario, key: str, t: float, period: float) -> None:
    k = t / period
    if abs(k - round(k)) > 1e-6:
        raise sc.error(key, f"must be a multiple of the control period {period:g} s, got {t:g}")


def _energy_claim(model_name: str, law, stage_kind: str) -> bool:
    """Where the thesis says E(t) must not rise (Eqs. 3.7, 3.52, 4.20)."""
    dissipative = getattr(law, "sigma", 0.0) > 0 or law.pair.has_alignment
    return (model_name == "point_mass" and law.steering.is_gradient and dissipative
            and stage_kind != "track")


def build_plan(sc: Scenario, method: str | None = None
               ) -> tuple[Model, Any, list[tuple[Stage, Any]]]:
    """(model, its parameters, [(stage, law)]): everything a run needs, built and checked
    before anything runs (errors are ScenarioErrors naming the file, line and key);
    ``method``: the integration method the run uses (default the scenario's)."""
    try:
        model, model_params = build_model(sc["dynamics"])
    except ParameterError as exc:
        raise sc.error(exc.key, exc.reason) from None
    plan: list[tuple[Stage, Any]] = []
    for stage in stages(sc):
        tables = dict(stage.tables)
        try:
            law = build_law(model.name, tables)
        except ParameterError as exc:
            key = exc.key
            table = key.split(".", 1)[0]
            changed = stage.index > 0 and table in sc["schedule"][stage.index - 1]
            raise sc.error(f"{stage.key_prefix}{key}" if changed else key, exc.reason) from None
        plan.append((stage, law))
    integ = sc["integration"]
    period = sc["control"]["dt"] or integ["dt"]
    if (method or integ["method"]) == "sampled":
        for i, e in enumerate(sc["schedule"]):
            _aligned(sc, f"schedule[{i}].t", e["t"], period)
        for i, f in enumerate(sc["faults"]):
            _aligned(sc, f"faults[{i}].t", f["t"], period)
        _aligned(sc, "t_end", sc.t_end, period)
    return model, model_params, plan


class Runtime(Protocol):
    """What a distributed run plugs into :func:`run_scenario` (the world process): the
    commands come from the agents, and the membership can change between ticks
    (:class:`Batch`: the one-process run's, which does nothing)."""

    distributed: bool  # agents in their own processes (sampled control; faults signal them)

    def start(self, x: Array, ids: NDArray[np.int64], plan: list) -> None:
        """Before the first tick: the initial agents join and get their states."""

    def begin_stage(self, stage: Stage, law: Any) -> None:
        """A schedule change at stage.t0: every agent applies it then."""

    def source(self, cfg: SimConfig, live: dict) -> CommandSource:
        """The command source of one segment (``live["ids"]``: the rows' agent ids)."""
        ...

    def observe(self, t: float, x: Array, u: Array, ids: NDArray[np.int64], min_sep: float,
                close: list[tuple[int, int]]) -> None:
        """Every control tick: the true state, the commands in force, the smallest
        separation [m] (inf for one agent) and the id pairs closer than d_collision."""

    def fault(self, t: float, event: dict, x: Array, ids: NDArray[np.int64]) -> None:
        """A scheduled fault was applied (agents removed or added)."""

    def membership(self, t: float, x: Array, ids: NDArray[np.int64], u: Array,
                   next_id: int) -> tuple:
        """Apply the pending joins and failures: (x, ids, u, next_id, events)."""
        ...

    def reconfigure(self, t: float) -> tuple[dict, str] | None:
        """A console's formation order due at t: (the law's new tables, a label for
        errors); the run starts a stage with them (and :meth:`begin_stage`)."""
        ...

    def agent_states(self) -> Mapping[int, str]:
        """Each live agent's state (ok, failsafe, failed, joining), for the telemetry."""
        ...


class Batch:
    """The runtime of a run in one process (``swarm sim``): the law computes every
    command, nobody joins or leaves but by the scenario's faults, no console orders."""

    distributed = False

    def start(self, x: Array, ids: NDArray[np.int64], plan: list) -> None:
        pass

    def begin_stage(self, stage: Stage, law: Any) -> None:
        pass

    def source(self, cfg: SimConfig, live: dict) -> CommandSource | None:
        return None  # the law, row by row (simulate's own)

    def observe(self, t: float, x: Array, u: Array, ids: NDArray[np.int64], min_sep: float,
                close: list[tuple[int, int]]) -> None:
        pass

    def fault(self, t: float, event: dict, x: Array, ids: NDArray[np.int64]) -> None:
        pass

    def membership(self, t: float, x: Array, ids: NDArray[np.int64], u: Array,
                   next_id: int) -> tuple:
        return x, ids, u, next_id, []

    def reconfigure(self, t: float) -> tuple[dict, str] | None:
        return None

    def agent_states(self) -> Mapping[int, str] | None:
        return None


class Telemetry(Protocol):
    """Where a run shows itself while it runs (:class:`swarm.viewer.SwarmView`)."""

    def law(self, t: float, tables: Mapping[str, Any]) -> None:
        """A stage's law comes in force at t."""

    def tick(self, t: float, ids: NDArray[np.int64], pos: Array, vel: Array, u: Array,
             min_sep: float, states: Mapping[int, str] | None = None) -> None:
        """Every control tick."""

    def scalar(self, t: float, name: str, value: float) -> None:
        """One figure at t (``metrics/energy``, ...)."""

    def stage(self, s: Mapping[str, Any]) -> None:
        """A stage's metrics, when it ends."""

    def event(self, t: float, kind: str, text: str) -> None:
        """Something happened."""


class _Watch:
    """What a stage's run is watched with: the metrics (:class:`_StageAcc`), the
    :class:`Trace`, the runtime's observer and the telemetry. Sampled control: everything at
    every control tick (``tick``; E every sample, and at a segment's end, ``end``). The
    continuous law:
    the metrics at every accepted step (``step``, closest approaches between its ends
    included), the telemetry at the output samples (``tick``)."""

    def __init__(self, model: Model, law, claim: bool, d_col: float, m: float, method: str,
                 acc: _StageAcc, trace: Trace, runtime: Runtime, telemetry, live: dict,
                 every: int):
        self.model, self.law, self.claim, self.d_col, self.m = model, law, claim, d_col, m
        self.continuous = method == "dopri5"
        self.every, self.ticks = every, 0  # sampled: E every `every` ticks (no claim judged)
        self.acc, self.trace, self.runtime, self.telemetry, self.live = (acc, trace, runtime,
                                                                         telemetry, live)

    def _speed_force(self, vel: Array, u: Array) -> float:
        force = largest_command(u)
        self.acc.max_force = max(self.acc.max_force, force)
        self.acc.max_speed = max(self.acc.max_speed, float(np.sqrt((vel * vel).sum(1)).max()))
        return force

    def _energy(self, t: float, pos: Array, vel: Array, pair_part: float | None = None) -> None:
        if not self.claim:
            return
        seg = self.acc.energies[-1]
        if seg and abs(self.trace.energy_t[-1] - t) < 1e-12:
            return  # the segment's end, already seen
        E = energy(t, pos, vel, self.m, self.law.steering, self.law.pair, pair_part=pair_part)
        seg.append(E)
        self.trace.energy_t.append(t)
        self.trace.energy.append(E)
        if self.telemetry is not None:
            self.telemetry.scalar(t, "metrics/energy", E)

    def tick(self, t: float, xs: Array, u: Array) -> None:
        model, ids_now = self.model, self.live["ids"]
        pos, vel = model.positions(xs), model.velocity(xs, u)
        sep, close = separation(pos), []
        if not self.continuous and sep < self.d_col:
            close = [(int(ids_now[i]), int(ids_now[j])) for i, j in pairs_within(pos, self.d_col)]
        if not self.continuous:
            force = self._speed_force(vel, u)
            self.acc.min_sep = min(self.acc.min_sep, sep)
            self.acc.collided.update(close)
            self.trace.t.append(t)
            self.trace.min_separation.append(sep)
            self.trace.max_command.append(force)
            if self.ticks % self.every == 0:
                self._energy(t, pos, vel)
            self.ticks += 1
        self.runtime.observe(t, xs, u, ids_now, sep, close)
        if self.telemetry is not None:
            self.telemetry.tick(t, ids_now, pos, vel, u, sep, self.runtime.agent_states())

    def step(self, s: Step) -> None:
        model, ids_now = self.model, self.live["ids"]
        pos, vel = model.positions(s.x), model.velocity(s.x, s.u)
        force = self._speed_force(vel, s.u)
        self.acc.min_sep = min(self.acc.min_sep, s.min_separation)
        self.acc.collided.update((int(ids_now[i]), int(ids_now[j])) for i, j in s.close)
        self.trace.t.append(s.t_min if s.min_separation < math.inf else s.t)
        self.trace.min_separation.append(s.min_separation)
        self.trace.max_command.append(force)
        self._energy(s.t, pos, vel, s.pair_energy)

    def end(self, t: float, x: Array, u: Array) -> None:
        """A segment ended at t (x, u there): E at its end (the sampled mode's last tick is
        one period before it)."""
        if self.claim and not self.continuous:
            self._energy(t, self.model.positions(x), self.model.velocity(x, u))


def run_scenario(sc: Scenario, progress: Callable[[float], None] | None = None,
                 runtime: Runtime | None = None, telemetry: Telemetry | None = None
                 ) -> RunResult:
    """Run a validated scenario to t_end (see the module docstring); with ``runtime``
    (the world process; None: :class:`Batch`) the agents compute the commands, which is
    sampled control whatever ``integration.method`` says (:func:`run_method`);
    ``telemetry`` sees every tick, stage and event."""
    if runtime is None:
        runtime = Batch()
    method = run_method(sc, runtime.distributed)
    model, model_params, plan = build_plan(sc, method)
    integ = sc["integration"]

    rng = np.random.default_rng(sc["agents"]["seed"])
    n0 = sc["agents"]["n"]
    x = initial_state(sc["agents"], model, n0, rng, model_params)
    ids = np.arange(n0, dtype=np.int64)
    next_id = n0
    u_prev = np.zeros((n0, plan[0][1].n_input))
    faults = sorted(enumerate(sc["faults"]), key=lambda f: f[1]["t"])
    events: list[dict] = []
    t_s: list[float] = []
    x_s: list[Array] = []
    pos_s: list[Array] = []
    id_s: list[NDArray[np.int64]] = []
    u_s: list[Array] = []
    stage_out: list[dict] = []
    trace = Trace()
    error_estimate, steps = 0.0, 0

    runtime.start(x, ids, plan)
    queue = list(plan)
    while queue:
        stage, law = queue.pop(0)
        stage = replace(stage, index=len(stage_out))
        if stage.index > 0:
            runtime.begin_stage(stage, law)
        acc = _StageAcc()
        if telemetry is not None:
            telemetry.law(stage.t0, stage.tables)
        claim = _energy_claim(model.name, law, stage.tables["steering"]["kind"])

        live = {"ids": ids}
        period = sc["control"]["dt"] or integ["dt"]
        watch = _Watch(model, law, claim, sc["safety"]["d_collision"], sc["dynamics"]["m"],
                       method, acc, trace, runtime, telemetry, live,
                       max(1, round(integ["sample_dt"] / period)))

        # segments of this stage, split at faults and at a console's formation orders
        t = stage.t0
        cuts = [f for f in faults if stage.t0 <= f[1]["t"] < stage.t1]
        bounds = [f[1]["t"] for f in cuts] + [stage.t1]
        change = None
        for k, t_next in enumerate(bounds):
            while t_next > t + 1e-9:
                change = runtime.reconfigure(t)
                if change is not None and t > stage.t0 + 1e-9:
                    break
                change = None
                live["ids"] = ids
                acc.energies.append([])
                cfg = SimConfig(law=law, model=model, model_params=model_params, t_end=t_next,
                                method=method, dt=integ["dt"],
                                control_dt=sc["control"]["dt"], sample_dt=integ["sample_dt"],
                                u_max=sc["actuator"]["u_max"], rtol=integ["rtol"],
                                atol=integ["atol"], d_collision=sc["safety"]["d_collision"],
                                threads=integ["threads"])
                src = runtime.source(cfg, live)
                res = simulate(cfg, x, t0=t, progress=progress, monitor=watch.tick, u0=u_prev,
                               source=src, watch=watch.step)
                error_estimate += res.stats.get("error_estimate", 0.0)
                steps += res.stats.get("steps", 0)
                for tk, xk, uk in zip(res.t, res.x, res.u, strict=True):
                    if t_s and abs(tk - t_s[-1]) < 1e-9:
                        continue
                    t_s.append(float(tk))
                    x_s.append(xk.copy())
                    pos_s.append(model.positions(xk).copy())
                    id_s.append(ids.copy())
                    u_s.append(uk.copy())
                interrupted = res.stats.get("interrupted", False)
                x, u_prev, t = res.x_end, res.u_end, res.stats["t"] if interrupted else t_next
                watch.end(t, x, u_prev)
                if not t_s or abs(t_s[-1] - t) > 1e-9:
                    t_s.append(t)
                    x_s.append(x.copy())
                    pos_s.append(model.positions(x).copy())
                    id_s.append(ids.copy())
                    u_s.append(u_prev.copy())
                if interrupted:  # distributed: agents failed or joined, or an order is due
                    x, ids, u_prev, next_id, evs = runtime.membership(t, x, ids, u_prev,
                                                                      next_id)
                    events.extend(evs)
            if change is not None:
                break
            if k < len(cuts):
                fi, f = cuts[k]
                x, ids, u_prev, next_id, ev = _apply_fault(sc, fi, f, x, ids, u_prev, next_id,
                                                           model, rng, runtime.distributed)
                events.append(ev)
                if telemetry is not None:
                    telemetry.event(t, ev["event"], _fault_text(ev))
                runtime.fault(t, ev, x, ids)

        pos_end = model.positions(x)
        vel_end = model.velocity(x, u_prev)
        if change is not None:  # the stage ends here; the order's stage takes the rest
            ended = replace(stage, t1=t)
            stage_out.append(_stage_metrics(sc, ended, law, model.name, pos_end, vel_end, acc,
                                           method))
            trace.ends.append(_pattern_frame(ended, law, model.name, pos_end)[1])
            if telemetry is not None:
                telemetry.stage(json_finite(stage_out[-1]))
            queue = _insert_stage(sc, model, Stage(-1, t, stage.t1, change[0], change[1]),
                                  queue)
            continue
        stage_out.append(_stage_metrics(sc, stage, law, model.name, pos_end, vel_end, acc,
                                           method))
        trace.ends.append(_pattern_frame(stage, law, model.name, pos_end)[1])
        if telemetry is not None:
            telemetry.stage(json_finite(stage_out[-1]))

    vel_final = model.velocity(x, u_prev)
    return RunResult(sc, t_s, pos_s, id_s, u_s, x, ids, stage_out, events, model.name,
                     np.asarray(vel_final), x_s, trace,
                     integration_info(sc, method, error_estimate, steps))


def integration_info(sc: Scenario, method: str, error_estimate: float, steps: int) -> dict:
    """How a run was integrated, for its result: the method and its settings, the number of
    steps (accepted dopri5 steps, or RK4 steps) and the error estimate (state units,
    :mod:`engine.sim`)."""
    integ = sc["integration"]
    if method == "dopri5":
        out = {"method": "dopri5", "law": "continuous", "rtol": integ["rtol"],
               "atol": integ["atol"]}
    else:
        out = {"method": "sampled", "law": "sampled (zero-order hold)", "dt": integ["dt"],
               "control_dt": sc["control"]["dt"] or integ["dt"]}
    return {**out, "steps": int(steps), "error_estimate": float(error_estimate)}


def run_method(sc: Scenario, distributed: bool) -> str:
    """The integration method a run uses: the scenario's, except that a distributed run
    (agents computing their commands over the bus) is sampled control by nature."""
    return "sampled" if distributed else sc["integration"]["method"]


def _insert_stage(sc: Scenario, model: Model, stage: Stage,
                  later: list[tuple[Stage, Any]]) -> list[tuple[Stage, Any]]:
    """A console's order starts ``stage``; the schedule's later changes then merge into
    its tables (they change what they name, and keep the order's other values)."""
    out = [(stage, _law_for(sc, model, stage))]
    tables = stage.tables
    for st, _ in later:
        i = int(st.key_prefix.removeprefix("schedule[").split("]")[0])
        tables = merge_change(tables, sc["schedule"][i])
        st = replace(st, tables=tables)
        out.append((st, _law_for(sc, model, st)))
    return out


def _law_for(sc: Scenario, model: Model, stage: Stage):
    try:
        return build_law(model.name, dict(stage.tables))
    except ParameterError as exc:
        raise sc.error(f"{stage.key_prefix}{exc.key}", exc.reason) from None


def _fault_text(ev: dict) -> str:
    what = f"agents {ev['ids']}" if ev["ids"] else ev["event"]
    return f"{what} (faults[{ev['fault']}]){': ' + ev['note'] if 'note' in ev else ''}"


def _apply_fault(sc, fi, f, x, ids, u_prev, next_id, model, rng, distributed=False):
    """One [[faults]] entry at its time: the new state and its event. Batch: ``remove``
    and ``ids`` take the agents out at once (however they go, ``how``), and a process
    fault (a world crash, a router restart, a change of the radio) is recorded with a
    note, not modelled. Distributed: agents killed or hung stay in until the world detects
    it (the runtime's ``fault`` signals their processes), and the process faults run."""
    key = f"faults[{fi}]"
    kind = next(k for k in PROCESS_FAULTS if f[k] is not None) if any(
        f[k] is not None for k in PROCESS_FAULTS) else None
    if kind is not None:
        ev = {"t": f["t"], "event": kind, "ids": [], "fault": fi}
        if not distributed:
            ev["note"] = "a process fault; swarm up runs it, the batch simulator does not"
        return x, ids, u_prev, next_id, ev
    if f["add"] is not None:
        where = dict(sc["agents"])
        for k in ("init", "spread", "centre"):
            if f[k] is not None:
                where[k] = f[k]
        new = initial_state(where, model, f["add"], rng, None, avoid=model.positions(x))
        new_ids = np.arange(next_id, next_id + f["add"], dtype=np.int64)
        ev = {"t": f["t"], "event": "add", "ids": new_ids.tolist(), "fault": fi}
        return (np.concatenate([x, new]), np.concatenate([ids, new_ids]),
                np.concatenate([u_prev, np.zeros((f["add"], u_prev.shape[1]))]),
                next_id + f["add"], ev)
    if f["ids"] is not None:
        gone = np.asarray(f["ids"], dtype=np.int64)
        unknown = sorted(set(gone.tolist()) - set(ids.tolist()))
        if unknown:
            raise sc.error(f"{key}.ids", f"no live agent with id {unknown[0]} at t = {f['t']:g}")
    else:
        if f["remove"] >= ids.size:
            raise sc.error(f"{key}.remove", f"cannot remove {f['remove']} of {ids.size} agents")
        gone = np.sort(rng.choice(ids, size=f["remove"], replace=False))
    how = f["how"]
    if distributed and how != "leave":  # SIGKILL or SIGSTOP: the world must find out
        return x, ids, u_prev, next_id, {"t": f["t"], "event": how, "ids": gone.tolist(),
                                         "fault": fi}
    keep = ~np.isin(ids, gone)
    ev = {"t": f["t"], "event": "remove", "ids": gone.tolist(), "fault": fi}
    if how == "hang" and f["hang_for"] is not None:
        ev["note"] = "removed; the batch simulator does not model the rejoin after SIGCONT"
    return x[keep], ids[keep], u_prev[keep], next_id, ev


def _shifted(stage: Stage, model_name: str, pos: Array) -> Array:
    """Positions (N, 3) [m] at the stage's end, less the drift of a speed/heading swarm's
    pattern (it travels at u_c along x: Eqs. 5.18-5.19)."""
    u_c = (stage.tables["dynamics"].get("u_c", 0.0) if model_name in SPEED_HEADING_MODELS
           else 0.0)
    return pos - np.array([u_c * stage.t1, 0.0, 0.0])


def _pattern_frame(stage: Stage, law, model_name: str, pos: Array) -> tuple[Any, Array]:
    """The steering's untransformed term and the stage's final positions (N, 3) in its
    frame [m] (centre at the origin, rotation undone): where its equilibria lie."""
    return _local(pattern_term(law.steering), _shifted(stage, model_name, pos))


def _stage_metrics(sc, stage: Stage, law, model_name: str, pos: Array, vel: Array,
                   acc: _StageAcc, method: str) -> dict[str, Any]:
    pair = law.pair
    # a non-finite figure (an agent that diverged before the world removed it) is
    # reported as such, and the bounds that take it are not computed
    V = acc.max_speed if math.isfinite(acc.max_speed) else 0.0
    x_head_on = None
    if model_name in SPEED_HEADING_MODELS:
        x_min = x_min_first_order(pair.Cr, pair.Lr, V) if pair.Cr > 0 and V > 0 else None
    elif model_name in SECOND_ORDER_MODELS:
        x_min = (x_min_second_order(pair.Cr, pair.Lr, sc["dynamics"]["m"], V)
                 if pair.Cr > 0 and V > 0 else None)
        x_head_on = (x_min_head_on(pair.Cr, pair.Lr, sc["dynamics"]["m"], V)
                     if pair.Cr > 0 and V > 0 else None)
    else:
        x_min = x_min_first_order(pair.Cr, pair.Lr, V) if pair.Cr > 0 and V > 0 else None
    sigma = getattr(law, "sigma", 0.0)
    sep = acc.min_sep
    fb = force_bound(law.steering, pair, sigma, V, sep if math.isfinite(sep) else 0.0)
    u_c = (stage.tables["dynamics"].get("u_c", 0.0) if model_name in SPEED_HEADING_MODELS
           else 0.0)
    if model_name in FORCE_MODELS:
        fb_total = fb.total  # Eq. 5.16 [N]
    elif model_name in ORBIT_MODELS:  # Eqs. 6.39-6.41
        fb_total = fb.steering + fb.repulsion + law.lambda_v * max(V - law.rho_c * law.omega,
                                                                   0.0)
    else:  # a velocity command [m/s]: no damping term, the drift u_c, capped by V_max
        fb_total = min(fb.steering + fb.repulsion + abs(u_c), sc["dynamics"]["V_max"])
    x_static = x_min_static(pair.Cr, pair.Lr, fb.steering) if pair.Cr > 0 else None
    term, shifted = pattern_term(law.steering), _shifted(stage, model_name, pos)
    segments = [np.asarray(e) for e in acc.energies if len(e) > 1]
    E = np.concatenate(segments) if segments else np.zeros(0)
    nonincreasing = tol = None
    if segments and method == "dopri5":  # the claim is the continuous law's (sampled: None)
        # between two accepted steps E may rise by rounding (1e-9 of its size), by the
        # integrator's error (rtol of it: what the error control allows a step), and by
        # Cr e^(-Zr/Lr) for each pair crossing Zr (the truncated potential, Eq. 5.17, jumps)
        jump = pair.Cr * math.exp(-pair.Zr / pair.Lr) if math.isfinite(pair.Zr) else 0.0
        tol = ((1e-9 + sc["integration"]["rtol"]) * max(1.0, float(np.abs(E).max()))
               + pos.shape[0] * jump)
        nonincreasing = bool(all(np.all(np.diff(e) <= tol) for e in segments))
    return {
        "index": stage.index,
        "t0": stage.t0,
        "t1": stage.t1,
        "n": int(pos.shape[0]),
        "steering": {k: v for k, v in stage.tables["steering"].items()},
        "pattern": pattern_metrics(term, shifted),
        "min_separation": sep,
        "x_min": x_min,
        "x_min_head_on": x_head_on,
        "x_min_static": x_static,
        "max_speed": acc.max_speed,
        "max_control_force": acc.max_force,
        "force_bound": fb_total,
        "steering_force_sup": steering_force_sup(law.steering),
        "energy_nonincreasing": nonincreasing,
        "energy_tolerance": tol,
        "energy_start": float(E[0]) if E.size else None,
        "energy_end": float(E[-1]) if E.size else None,
        "collisions": len(acc.collided),
    }

