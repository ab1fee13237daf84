"""The batch simulator: the whole swarm in one process, the reference for the distributed run.

Two integration modes (DESIGN.md section 4):

* ``dopri5`` (the default): the thesis's law, evaluated continuously inside the right-hand
  side and integrated by the adaptive Dormand-Prince pair, the method of the ode45 runs the
  thesis shows (Section 1.6), at rtol 1e-6, atol 1e-9 unless told otherwise. Every
  accepted step is watched (:class:`Step`): the closest approach on the dense output
  between its ends (:mod:`engine.approach`), the commands and the pair potential at its end.
* ``sampled``: sampled control, as on a real vehicle and as the distributed run does. Every
  control period ``control_dt`` each agent's command is computed from the state at that
  tick (the world's neighbour search, then the agent's law: the same arithmetic as one
  agent computing from its neighbour list), saturated to the actuator limit, and held
  while RK4 integrates ``control_dt / dt`` steps. It approximates the continuous law to
  first order in the control period.

Both report an error estimate (``stats["error_estimate"]``, state units: m, m/s, ...): the
integrator's summed local errors (dopri5), or the zero-order hold's summed local deviation
from the continuous law, sum over ticks of dt/2 max|f(x, u_new) - f(x, u_old)| (sampled).

This module holds the loop only; laws, dynamics, integrators and metrics are the pure cores.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from agent.core.control import Law, swarm_command
from agent.core.pairwise import pair_energy_swarm, pair_force_dense
from engine.approach import ALL_PAIRS_MAX, closest_approach, separation
from swarm_protocol.scenario import DEFAULT_ATOL, DEFAULT_RTOL, METHODS
from swarm_protocol.validate import (
    ParameterError,
    RunFailure,
    check_choice,
    check_positive,
    check_positive_or_inf,
)
from world.core.dynamics import Model
from world.core.integrate import dopri5

Array = NDArray[np.float64]

__all__ = ["CommandSource", "LawSource", "SimConfig", "SimResult", "Step",
           "actuator_limit", "saturate", "simulate"]




def saturate(u: Array, u_max: float) -> Array:
    """Scale each row of u (N, k) down to norm <= u_max (an actuator limit; inf = none)."""
    if not math.isfinite(u_max):
        return u
    norm = np.sqrt(np.einsum("ij,ij->i", u, u))
    if not norm.size or norm.max() <= u_max:  # nothing to scale: u as it is (u * 1 = u)
        return u
    scale = np.minimum(1.0, np.divide(u_max, norm, out=np.ones_like(norm), where=norm > 0))
    return u * scale[:, None]


def actuator_limit(u: Array, u_max: float) -> Array:
    """Commands as the actuators deliver them: a force or velocity command (N, 3) scaled
    to |u| <= u_max; a speed/heading command (N, 2) as it is (its limits are the vehicle
    model's)."""
    return u if u.shape[1] == 2 else saturate(u, u_max)


class Diverged(RunFailure):
    """The state left the floating-point range: the integration or the sampled control
    is too coarse for the law's stiffness (one line for the user, exit 1)."""

    def __init__(self, t: float, cfg: SimConfig):
        ctl = f", control.dt = {cfg.control_dt:g} s" if cfg.control_dt else ""
        super().__init__(f"the state diverged by t = {t:g} s (sampled, integration.dt = "
                         f"{cfg.dt:g} s{ctl}): a shorter control.dt or integration.dt, or an "
                         "actuator limit (actuator.u_max), keeps it bounded")


@dataclass(frozen=True)
class SimConfig:
    """What one batch run needs (a scenario compiles into this).

    ``method`` "dopri5" or "sampled" (:data:`METHODS`); ``dt`` [s] the RK4 step (sampled);
    ``control_dt`` [s] the control period, a whole multiple of dt (sampled; default dt);
    ``sample_dt`` [s] how often the trajectory is kept; ``u_max`` the actuator limit on
    |u| (force [N] or speed command [m/s]; speed/heading commands are not saturated here:
    their limits are in the vehicle model); ``rtol``/``atol`` for dopri5;
    ``d_collision`` [m]: dopri5 reports the pairs that come closer than this in a step;
    ``threads``: how many threads share dopri5's pair pass (None: :func:`cpu_threads`), which
    changes its speed only.
    """

    law: Law
    model: Model
    model_params: object
    t_end: float
    method: str = "dopri5"
    dt: float = 0.01
    control_dt: float | None = None
    sample_dt: float = 0.1
    u_max: float = math.inf
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL
    d_collision: float = 0.0
    threads: int | None = None

    def __post_init__(self) -> None:
        check_choice("integration.method", self.method, METHODS)
        check_positive("t_end", self.t_end)
        check_positive("integration.dt", self.dt)
        check_positive("integration.sample_dt", self.sample_dt)
        check_positive_or_inf("u_max", self.u_max)
        if self.threads is not None and not (isinstance(self.threads, int)
                                             and self.threads >= 1):
            raise ParameterError("integration.threads",
                                 f"must be a whole number >= 1, got {self.threads!r}")
        if self.control_dt is not None:
            check_positive("control.dt", self.control_dt)
            ratio = self.control_dt / self.dt
            if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
                raise ParameterError(
                    "control.dt",
                    f"must be a whole multiple of integration.dt = {self.dt}, "
                    f"got {self.control_dt}",
                )

    @property
    def substeps(self) -> int:
        return 1 if self.control_dt is None else round(self.control_dt / self.dt)


@dataclass
class SimResult:
    """Sampled trajectory: ``t`` (M,), ``x`` (M, N, n_state), ``u`` (M, N, n_input) the
    command in force at each sample (sampled) or evaluated there (dopri5)."""

    t: Array
    x: Array
    u: Array
    model: Model
    x_end: Array
    u_end: Array
    stats: dict = field(default_factory=dict)


class NeighbourCache:
    """Verlet lists for the batch simulator: neighbours within Zr + skin, reused until some
    agent has moved more than skin / 2 since they were built (so no pair within Zr can be
    missing). Pairs beyond Zr in the lists contribute exactly zero in the pair kernel, so the
    forces equal those from exact lists. ``skin`` = 0.2 Zr. The world's sensing (what an
    agent is told) always uses exact lists; this only saves the batch simulator searches.
    """

    def __init__(self, Zr: float, skin_fraction: float = 0.2):
        self.Zr, self.skin = Zr, skin_fraction * Zr
        self.ref: Array | None = None
        self.lists = None
        self.builds = 0

    def get(self, pos: Array):
        from world.core.neighbours import neighbours_within  # numba and scipy: when needed

        if self.ref is not None and self.ref.shape == pos.shape:
            moved = np.einsum("ij,ij->i", pos - self.ref, pos - self.ref).max()
            if moved <= (0.5 * self.skin) ** 2:
                return self.lists
        self.ref = pos.copy()
        self.lists = neighbours_within(pos, self.Zr + self.skin)
        self.builds += 1
        return self.lists


#: up to this many agents the sampled mode's pair forces take every pair (the exact dense
#: kernel, which applies the sensing radius itself: a pair beyond it weighs exactly 0, so
#: the sums are those over the neighbour lists) rather than building neighbour lists
SMALL_SWARM = 64


def _command(cfg: SimConfig, t: float, x: Array, u_last: Array,
             cache: NeighbourCache | None = None) -> Array:
    pos = cfg.model.positions(x)
    vel = cfg.model.velocity(x, u_last)
    if not math.isfinite(cfg.law.pair.Zr) or pos.shape[0] <= SMALL_SWARM:
        nbrs = None
    elif cache is not None:
        nbrs = cache.get(pos)
    else:
        from world.core.neighbours import neighbours_within

        nbrs = neighbours_within(pos, cfg.law.pair.Zr)
    u = swarm_command(cfg.law, t, pos, vel, nbrs)
    if cfg.model.wire is not None:  # as the vehicle receives it (a UAV: MAVLink float32)
        u = cfg.model.wire(u)
    return actuator_limit(u, cfg.u_max)


@dataclass(frozen=True)
class Step:
    """One accepted dopri5 step, from t0 to t [s], as the run's metrics see it: the state x
    (N, n_state) and commands u (N, n_input) at t; the smallest separation [m] over the
    step on the dense output and the time it falls at; the rows (i, j) of the pairs that came
    closer than ``d_collision`` and how close (K,) [m]; the pair potential at t [J]."""

    t0: float
    t: float
    x: Array
    u: Array
    min_separation: float
    t_min: float
    close: NDArray[np.int64]
    close_d: Array
    pair_energy: float


class CommandSource(Protocol):
    """Where the commands come from during a sampled run. The batch simulator's own is the law
    (:class:`LawSource`); the world's is the agents over the bus (``world.process``)."""

    def command(self, t: float, x: Array, u: Array) -> Array:
        """The commands (N, n_input) in force from control tick t (u: those until now)."""
        ...

    def next_change(self, t: float, t_next: float) -> float | None:
        """The sim time of the next command change strictly inside (t, t_next), or None."""
        ...

    def changed(self, t: float, u: Array) -> Array:
        """The commands in force from t, between two control ticks."""
        ...

    def held(self, u: Array) -> Array:
        """The input the vehicles integrate under the commands u (N, n_input): u itself, or
        with the vehicles' own references added (a UAV autopilot's pitch reference theta_d
        as a third column, world.autopilot)."""
        ...

    def interrupted(self, t: float) -> bool:
        """Whether the segment must end at control tick t (the membership changed)."""
        ...

    def end(self, t: float) -> None:
        """The segment has been integrated to its end t (not called when interrupted)."""
        ...


class LawSource:
    """Every agent's command from the law and the true state, saturated (the batch run)."""

    def __init__(self, cfg: SimConfig):
        self.cfg = cfg
        self.cache = NeighbourCache(cfg.law.pair.Zr) if math.isfinite(cfg.law.pair.Zr) else None

    def command(self, t: float, x: Array, u: Array) -> Array:
        return _command(self.cfg, t, x, u, self.cache)

    def next_change(self, t: float, t_next: float) -> float | None:
        return None

    def changed(self, t: float, u: Array) -> Array:
        return u

    def held(self, u: Array) -> Array:
        return u

    def interrupted(self, t: float) -> bool:
        return False

    def end(self, t: float) -> None:
        pass


def cpu_threads() -> int:
    """dopri5's pair pass threads by default: the CPUs this process may run on, at most 8
    (the pass's ranges)."""
    try:
        return max(1, min(8, len(os.sched_getaffinity(0))))
    except (AttributeError, OSError):  # no affinity on this platform
        return max(1, min(8, os.cpu_count() or 1))


class _ContinuousLaw:
    """The continuous law's right-hand side g(t, x) = f(t, x, u(t, x)): the law inside the
    model, with what each evaluation saw of the swarm (the last command, the smallest
    separation [m] and the pair potential [J]) kept for the step's watcher. Every pair in
    one compiled pass (:func:`pair_force_dense`, the cut-off applied inside it) where the
    sensing radius is infinite or the swarm has at most ALL_PAIRS_MAX agents; neighbour
    lists and the exact kernels beyond."""

    def __init__(self, cfg: SimConfig, n: int, u0: Array):
        self.cfg, self.u = cfg, u0
        self.vector = cfg.model_params.vector()
        pair = cfg.law.pair
        self.dense = not math.isfinite(pair.Zr) or n <= ALL_PAIRS_MAX
        self.geometry = replace(pair, Co=0.0)  # the distances and the potential only
        self.cache = None if self.dense else NeighbourCache(pair.Zr)
        self.min_sep, self.pair_energy = math.inf, 0.0
        self.threads = cpu_threads() if cfg.threads is None else cfg.threads

    def command(self, t: float, x: Array) -> Array:
        cfg = self.cfg
        pos = cfg.model.positions(x)
        vel = cfg.model.velocity(x, self.u)
        if self.dense:
            f_pair, self.min_sep, self.pair_energy = pair_force_dense(pos, vel, cfg.law.pair,
                                                                        self.threads)
            u = cfg.law.command(t, pos, vel, f_pair)
        else:
            u = swarm_command(cfg.law, t, pos, vel, self.cache.get(pos))
            self.min_sep, self.pair_energy = math.nan, math.nan  # the watcher computes them
        if cfg.model.wire is not None:
            u = cfg.model.wire(u)
        self.u = actuator_limit(u, cfg.u_max)
        return self.u

    def __call__(self, t: float, x: Array) -> Array:
        return self.cfg.model.rhs(t, x, self.command(t, x), self.vector)


def _continuous(cfg: SimConfig, x: Array, t0: float, u_last: Array, ts: Array,
                monitor, watch, progress) -> SimResult:
    """The dopri5 mode of :func:`simulate`."""
    g = _ContinuousLaw(cfg, x.shape[0], u_last)
    model = cfg.model
    start = {"min": math.nan}

    def on_step(t: float, t_new: float, y: Array, y_new: Array, C: Array) -> None:
        # the last evaluation was g(t_new, y_new): its command and figures are the step's end
        end_sep, pair_energy = g.min_sep, g.pair_energy
        if math.isnan(end_sep):  # neighbour lists: the figures computed here
            end_sep, pair_energy = _separation_and_energy(g, model.positions(y_new))
        if math.isnan(start["min"]):
            start["min"] = _separation_and_energy(g, model.positions(y))[0]
        Cp = model.positions(C.reshape(-1, C.shape[-1])).reshape(C.shape[0], -1, 3)
        a = closest_approach(model.positions(y), Cp, start["min"], end_sep, cfg.d_collision)
        start["min"] = end_sep
        if watch is not None:
            watch(Step(t, t_new, y_new, g.u, a.min_separation, t + a.theta * (t_new - t),
                       a.close, a.close_d, pair_energy))
        if progress is not None:
            progress(t_new)

    res = dopri5(g, t0, x, cfg.t_end, rtol=cfg.rtol, atol=cfg.atol, t_eval=ts,
                 on_step=on_step if (watch is not None or progress is not None) else None)
    n_samples = ts.size
    us = np.empty((n_samples, x.shape[0], cfg.law.n_input))
    for k in range(n_samples):
        us[k] = g.command(ts[k], res.x[k])
        if monitor is not None:
            monitor(ts[k], res.x[k], us[k])
    u_end = g.command(cfg.t_end, res.x_end)
    if not np.isfinite(res.x_end).all():
        raise RunFailure(f"the state diverged by t = {cfg.t_end:g} s (dopri5, rtol = "
                         f"{cfg.rtol:g}): the law or its parameters are unbounded")
    return SimResult(ts, res.x, us, model, res.x_end, u_end,
                     {"nfev": res.nfev, "steps": res.n_steps, "rejected": res.n_rejected,
                      "error_estimate": res.error_estimate})


def _separation_and_energy(g: _ContinuousLaw, pos: Array) -> tuple[float, float]:
    """The smallest separation [m] and pair potential [J] of positions (N, 3): one compiled
    pass for a swarm the dense pass serves, a KD-tree and the neighbour lists beyond."""
    if g.dense:
        _, sep, u = pair_force_dense(pos, None, g.geometry, g.threads)
        return sep, u
    return separation(pos), pair_energy_swarm(pos, g.cfg.law.pair, g.cache.get(pos))


def simulate(
    cfg: SimConfig,
    x0: Array,
    t0: float = 0.0,
    progress: Callable[[float], None] | None = None,
    monitor: Callable[[float, Array, Array], None] | None = None,
    u0: Array | None = None,
    source: CommandSource | None = None,
    watch: Callable[[Step], None] | None = None,
) -> SimResult:
    """Integrate the swarm from state x0 (N, n_state) at t0 to cfg.t_end.

    ``monitor(t, x, u)`` is called at every control tick (sampled) or output sample
    (dopri5) with the state and the command then in force; ``watch(step)`` after every
    accepted dopri5 step (:class:`Step`). ``u0`` is the previous command (for a
    first-order model, whose state does not hold its velocity). ``source`` (sampled only)
    supplies the commands instead of the law; when it interrupts, the result ends there
    (``stats["interrupted"]`` = True, ``x_end`` the state at that tick).
    """
    x = np.array(x0, dtype=np.float64, copy=True)
    if x.ndim != 2 or x.shape[1] != cfg.model.n_state:
        raise ValueError(f"state must be (N, {cfg.model.n_state}), got {x.shape}")
    n = x.shape[0]
    u_last = np.zeros((n, cfg.law.n_input)) if u0 is None else np.asarray(u0, dtype=float)
    n_samples = math.floor((cfg.t_end - t0) / cfg.sample_dt + 1e-9) + 1
    ts = t0 + cfg.sample_dt * np.arange(n_samples)
    if cfg.method == "dopri5":
        return _continuous(cfg, x, t0, u_last, ts, monitor, watch, progress)

    xs = np.empty((n_samples, *x.shape))
    us = np.empty((n_samples, n, cfg.law.n_input))
    src = source if source is not None else LawSource(cfg)
    h = cfg.dt
    n_steps = round((cfg.t_end - t0) / h)
    k_sample, every = 0, cfg.substeps
    vector = cfg.model_params.vector()
    u = u_last
    step = 0
    hold_error = 0.0
    while True:
        t = t0 + step * h
        if step % every == 0 and step < n_steps:
            if step > 0 and src.interrupted(t):
                return SimResult(ts[:k_sample], xs[:k_sample], us[:k_sample], cfg.model,
                                 x, u, {"steps": step, "interrupted": True, "t": t,
                                        "error_estimate": hold_error})
            u_old = u
            u = src.command(t, x, u)
            if step > 0:
                hold_error += _hold_defect(cfg, t, x, u_old, u, vector, every * h)
            if monitor is not None:
                monitor(t, x, u)
        elif step < n_steps:
            u = src.changed(t, u)
        while k_sample < n_samples and ts[k_sample] <= t + 0.5 * h:
            xs[k_sample], us[k_sample] = x, u
            k_sample += 1
        if step == n_steps:
            break
        # the compiled hold runs to the next control tick, sample, command change or
        # end (a sample is taken at the first step within h/2 of its time, a change at
        # the first step at or after its arrival: never stop later than either)
        stop = min(n_steps, (step // every + 1) * every)
        if k_sample < n_samples:
            stop = min(stop, max(step + 1, math.floor((ts[k_sample] - t0) / h - 0.5)))
        tc = src.next_change(t, t0 + stop * h)
        if tc is not None:
            stop = min(stop, max(step + 1, math.ceil((tc - t0) / h - 1e-9)))
        x = cfg.model.hold(t, x, src.held(u), vector, h, stop - step)
        if not np.isfinite(x).all():
            raise Diverged(t0 + stop * h, cfg)
        if progress is not None and stop // 100 != step // 100:
            progress(t0 + stop * h)
        step = stop
    src.end(t0 + n_steps * h)
    return SimResult(ts[:k_sample], xs[:k_sample], us[:k_sample], cfg.model, x, u,
                     {"steps": n_steps, "error_estimate": hold_error})


def _hold_defect(cfg: SimConfig, t: float, x: Array, u_old: Array, u_new: Array,
                 vector: Array, period: float) -> float:
    """The zero-order hold's local deviation from the continuous law over the control period
    that ends at tick t: period/2 max|f(x, u_new) - f(x, u_old)| (state units; the command
    drifted from u_old to u_new while u_old was held)."""
    if u_old.shape != u_new.shape:
        return 0.0
    return 0.5 * period * cfg.model.defect(t, x, u_old, u_new, vector)
