"""The batch simulator: the whole swarm in one process, the reference for the distributed run.

Two integration modes (DESIGN.md section 4):

* ``rk4``: sampled control, as on a real vehicle. Every control period ``control_dt`` each
  agent's command is computed from the state at that tick (the world's neighbour search,
  then the agent's law: the same arithmetic as one agent computing from its neighbour
  list), saturated to the actuator limit, and held while RK4 integrates
  ``control_dt / dt`` steps.
* ``dopri5``: the law evaluated continuously inside the right-hand side, integrated by the
  adaptive Dormand-Prince pair (the thesis's ode45 runs).

This module holds the loop only; laws, dynamics, integrators and metrics are the pure cores.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from agent.core.control import Law, swarm_command
from swarm_protocol.validate import (
    ParameterError,
    RunFailure,
    check_choice,
    check_positive,
    check_positive_or_inf,
)
from world.core.dynamics import Model
from world.core.integrate import dopri5
from world.core.neighbours import neighbours_within

Array = NDArray[np.float64]

__all__ = ["CommandSource", "LawSource", "SimConfig", "SimResult", "actuator_limit", "saturate",
           "simulate"]


def saturate(u: Array, u_max: float) -> Array:
    """Scale each row of u (N, k) down to norm <= u_max (an actuator limit; inf = none)."""
    if not math.isfinite(u_max):
        return u
    norm = np.sqrt(np.einsum("ij,ij->i", u, u))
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
        super().__init__(f"the state diverged by t = {t:g} s (rk4 dt = {cfg.dt:g} s{ctl}): "
                         "a shorter control.dt or integration.dt, or an actuator limit "
                         "(actuator.u_max), keeps it bounded")


@dataclass(frozen=True)
class SimConfig:
    """What one batch run needs (a scenario compiles into this).

    ``method`` "rk4" or "dopri5"; ``dt`` [s] the RK4 step (rk4) or the output sampling
    (dopri5); ``control_dt`` [s] the control period, a whole multiple of dt (rk4);
    ``sample_dt`` [s] how often the trajectory is kept; ``u_max`` the actuator limit on
    |u| (force [N] or speed command [m/s]; speed/heading commands are not saturated here:
    their limits are in the vehicle model); ``rtol``/``atol`` for dopri5.
    """

    law: Law
    model: Model
    model_params: object
    t_end: float
    method: str = "rk4"
    dt: float = 0.01
    control_dt: float | None = None
    sample_dt: float = 0.1
    u_max: float = math.inf
    rtol: float = 1e-8
    atol: float = 1e-10

    def __post_init__(self) -> None:
        check_choice("integration.method", self.method, ("rk4", "dopri5"))
        check_positive("t_end", self.t_end)
        check_positive("integration.dt", self.dt)
        check_positive("integration.sample_dt", self.sample_dt)
        check_positive_or_inf("u_max", self.u_max)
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
    command in force at each sample (rk4) or evaluated there (dopri5)."""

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
        if self.ref is not None and self.ref.shape == pos.shape:
            moved = np.einsum("ij,ij->i", pos - self.ref, pos - self.ref).max()
            if moved <= (0.5 * self.skin) ** 2:
                return self.lists
        self.ref = pos.copy()
        self.lists = neighbours_within(pos, self.Zr + self.skin)
        self.builds += 1
        return self.lists


def _command(cfg: SimConfig, t: float, x: Array, u_last: Array,
             cache: NeighbourCache | None = None) -> Array:
    pos = cfg.model.positions(x)
    vel = cfg.model.velocity(x, u_last)
    if not math.isfinite(cfg.law.pair.Zr):
        nbrs = None
    elif cache is not None:
        nbrs = cache.get(pos)
    else:
        nbrs = neighbours_within(pos, cfg.law.pair.Zr)
    u = swarm_command(cfg.law, t, pos, vel, nbrs)
    if cfg.model.wire is not None:  # as the vehicle receives it (a UAV: MAVLink float32)
        u = cfg.model.wire(u)
    return actuator_limit(u, cfg.u_max)


class CommandSource(Protocol):
    """Where the commands come from during an rk4 run. The batch simulator's own is the law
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

    def interrupted(self, t: float) -> bool:
        return False

    def end(self, t: float) -> None:
        pass


def simulate(
    cfg: SimConfig,
    x0: Array,
    t0: float = 0.0,
    progress: Callable[[float], None] | None = None,
    monitor: Callable[[float, Array, Array], None] | None = None,
    u0: Array | None = None,
    source: CommandSource | None = None,
) -> SimResult:
    """Integrate the swarm from state x0 (N, n_state) at t0 to cfg.t_end.

    ``monitor(t, x, u)`` is called at every control tick (rk4) or output sample (dopri5)
    with the state and the command then in force; ``u0`` is the previous command (for a
    first-order model, whose state does not hold its velocity). ``source`` (rk4 only)
    supplies the commands instead of the law; when it interrupts, the result ends there
    (``stats["interrupted"]`` = True, ``x_end`` the state at that tick).
    """
    x = np.array(x0, dtype=np.float64, copy=True)
    if x.ndim != 2 or x.shape[1] != cfg.model.n_state:
        raise ValueError(f"state must be (N, {cfg.model.n_state}), got {x.shape}")
    n = x.shape[0]
    u_last = np.zeros((n, cfg.law.n_input)) if u0 is None else np.asarray(u0, dtype=float)
    f, p = cfg.model.f, cfg.model_params
    n_samples = math.floor((cfg.t_end - t0) / cfg.sample_dt + 1e-9) + 1
    ts = t0 + cfg.sample_dt * np.arange(n_samples)
    xs = np.empty((n_samples, *x.shape))
    us = np.empty((n_samples, n, cfg.law.n_input))

    if cfg.method == "rk4":
        src = source if source is not None else LawSource(cfg)
        h = cfg.dt
        n_steps = round((cfg.t_end - t0) / h)
        k_sample, every = 0, cfg.substeps
        vector = p.vector()
        u = u_last
        step = 0
        while True:
            t = t0 + step * h
            if step % every == 0 and step < n_steps:
                if step > 0 and src.interrupted(t):
                    return SimResult(ts[:k_sample], xs[:k_sample], us[:k_sample], cfg.model,
                                     x, u, {"steps": step, "interrupted": True, "t": t})
                u = src.command(t, x, u)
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
            x = cfg.model.hold(t, x, u, vector, h, stop - step)
            if not np.isfinite(x).all():
                raise Diverged(t0 + stop * h, cfg)
            if progress is not None and stop // 100 != step // 100:
                progress(t0 + stop * h)
            step = stop
        src.end(t0 + n_steps * h)
        return SimResult(ts[:k_sample], xs[:k_sample], us[:k_sample], cfg.model, x, u,
                         {"steps": n_steps})

    # dopri5: the law inside the right-hand side
    cache = NeighbourCache(cfg.law.pair.Zr) if math.isfinite(cfg.law.pair.Zr) else None
    state = {"u": u_last}

    def rhs(t: float, y: Array) -> Array:
        u = _command(cfg, t, y, state["u"], cache)
        state["u"] = u
        return f(t, y, u, p)

    res = dopri5(rhs, t0, x, cfg.t_end, rtol=cfg.rtol, atol=cfg.atol, t_eval=ts)
    for k in range(n_samples):
        us[k] = _command(cfg, ts[k], res.x[k], state["u"], cache)
        if monitor is not None:
            monitor(ts[k], res.x[k], us[k])
    u_end = _command(cfg, cfg.t_end, res.x_end, state["u"], cache)
    return SimResult(ts, res.x, us, cfg.model, res.x_end, u_end,
                     {"nfev": res.nfev, "steps": res.n_steps, "rejected": res.n_rejected})
