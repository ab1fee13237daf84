"""The divergence watchdog's shell (DESIGN.md section 8; the test itself is
:mod:`world.core.watchdog`): on the true states each tick, an agent whose oscillation
grows flies its failsafe for the rest of the run (one event); one whose state is no longer
finite is removed (it cannot be flown, nor sensed by its neighbours).

Given the context, the membership (the removed), the vehicle model and the scenario."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from agent.core.build import FORCE_MODELS
from world.core.watchdog import Watchdog, agent_energy
from world.runtime.context import Context
from world.runtime.membership import Membership

__all__ = ["Divergence"]

Array = NDArray[np.float64]


class Divergence:
    """Which agents diverged, and when [s sim]."""

    def __init__(self, ctx: Context, members: Membership, model, sc, law):
        self.ctx, self.members, self.model, self.sc = ctx, members, model, sc
        self.diverged: dict[int, float] = {}
        self.new_law(law)

    def new_law(self, law) -> None:
        """A new stage's law: a new energy (the full one, with its dissipation, where the
        law is a damped gradient on a force-driven vehicle)."""
        m, rt = self.sc["dynamics"]["m"], self.ctx.rt
        self.law = law
        self.watchdog = Watchdog(rt["diverge_window"], 0.5 * m * rt["diverge_speed"] ** 2,
                                 full=(self.model.name in FORCE_MODELS
                                       and law.steering.is_gradient
                                       and getattr(law, "sigma", 0.0) > 0))

    def joined(self, ids: list[int]) -> None:
        """Newcomers: watched afresh."""
        self.watchdog.restart(ids)
        for a in ids:
            self.diverged.pop(a, None)

    def watch(self, t: float, x: Array, u: Array, ids: NDArray[np.int64],
              flown: NDArray[np.bool_]) -> None:
        """One tick's states x (N, n) under inputs u (N, m) of agents ``ids``; ``flown``:
        per row, whether the vehicle flies the law's command (the only ones judged)."""
        finite = np.isfinite(x).all(axis=1)
        pos, vel = self.model.positions(x), self.model.velocity(x, u)
        if not finite.all():
            pos, vel = np.where(finite[:, None], pos, 0.0), np.where(finite[:, None], vel, 0.0)
        full = self.watchdog.full
        e = agent_energy(t, pos, vel, self.sc["dynamics"]["m"], self.law.steering, full)
        power = (self.law.sigma * np.einsum("ij,ij->i", vel, vel) if full
                 else np.zeros(ids.size))
        u_max = self.sc["actuator"]["u_max"]
        if u.shape[1] == 3 and math.isfinite(u_max):
            flown = flown & (np.einsum("ij,ij->i", u, u) < (u_max * (1 - 1e-9)) ** 2)
        for a in self.watchdog.update(t, ids, e, power, finite, flown):
            i = int(np.flatnonzero(ids == a)[0])
            if not finite[i]:
                self.members.failed[a] = "its state is no longer finite (it diverged)"
                self.members.departed.pop(a, None)
                continue
            self.diverged[a] = t
            speed = float(np.sqrt(vel[i] @ vel[i]))
            self.ctx.event("diverged", a, f"agent {a}: its oscillation grows (speed "
                           f"{speed:.3g} m/s, energy {e[i]:.3g} J): its vehicle flies its "
                           f"failsafe for the rest of the run", speed=speed)
