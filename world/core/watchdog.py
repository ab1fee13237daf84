"""The divergence watchdog: a growing or sustained oscillation of one agent, in its true state.

Under the second-order law (Eq. 3.2) with sigma > 0 and a gradient steering field the
swarm's energy (Eq. 3.52) falls at the rate the law dissipates, dE/dt = -sigma sum |v|^2,
and each agent's own share

    e_i = 1/2 m |v_i|^2 + U^S(x_i)        [J]

falls with it (the pair terms only move a little energy between neighbours). A loop that
is unstable where the agent flies (its command applied too late for the local stiffness of
the field) pumps energy in as fast as the damping takes it out, or faster: the agent
oscillates on, or more and more. Per agent and per window of ``window`` seconds [s sim]
the watchdog compares the change of e_i with the energy D_i = int sigma |v_i|^2 dt the law
dissipated meanwhile. The agent diverges when

* in ``WINDOWS`` windows in a row it moved (D_i above ``floor``) and kept more than half of
  what its law dissipated (de_i > -D_i / 2): a sustained or growing oscillation;
* within a window e_i rises more than ``BURST`` times max(floor, the last window's D_i,
  |e_i| at its start) above its start: an explosive one (a cubic field, delayed,
  overflows in seconds; a sampled command's transient in a stiff field gains far less);
* its state or energy is not finite: it diverged already.

``floor`` [J] is the kinetic energy of an agent at the floor speed (the settling motion
below it is never a divergence). Where the energy does not hold (no dissipation, a
non-gradient field such as Hopf's, a velocity-commanded or an orbiting vehicle) e_i is the
kinetic energy alone, which may rise as a vehicle spins up, and only a KINETIC_BURST fold
rise above max(floor, its start) counts.

Pure: arrays in, the ids that diverged out; time is passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.validate import check_positive

__all__ = ["BURST", "KINETIC_BURST", "WINDOWS", "Watchdog", "agent_energy"]

Array = NDArray[np.float64]

WINDOWS = 3  # windows in a row that kept more than half their dissipation
BURST = 10.0  # a rise within a window, in units of max(floor, the last window's D)
KINETIC_BURST = 100.0  # the same for the kinetic energy alone, against max(floor, start)


def agent_energy(t: float, pos: Array, vel: Array, m: float, steering, full: bool) -> Array:
    """Each agent's energy [J], shape (N,): 1/2 m |v|^2 + U^S(t, x) (Eq. 3.52 without the
    pair terms) when ``full``, else the kinetic energy alone. pos, vel (N, 3) [m, m/s]."""
    e = 0.5 * m * np.einsum("ij,ij->i", vel, vel)
    if full:
        with np.errstate(over="ignore", invalid="ignore"):
            e = e + steering.potential(t, pos)
    return e


@dataclass
class _Track:
    t0: float  # [s sim] the current window's start
    t: float  # [s sim] the last update
    e0: float  # [J] the energy at the window's start
    dissipated: float = 0.0  # [J] what the law dissipated in the window so far
    before: float = 0.0  # [J] what it dissipated in the last window
    kept: int = 0  # windows in a row that kept more than half of it
    diverged: bool = False


@dataclass
class Watchdog:
    """Per agent, does its oscillation go on or grow? ``window`` [s sim], ``floor`` [J],
    ``full``: the energy is a Lyapunov function here (see the module docstring)."""

    window: float
    floor: float
    full: bool
    _tracks: dict[int, _Track] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_positive("window", self.window)
        check_positive("floor", self.floor)

    def restart(self, ids=None) -> None:
        """Watch again from the next update: every agent (a new law: a new energy), or
        those given (a new or returning agent)."""
        if ids is None:
            self._tracks.clear()
        for a in ids or ():
            self._tracks.pop(int(a), None)

    def update(self, t: float, ids: NDArray[np.int64], energy: Array, power: Array,
               finite: NDArray[np.bool_], flown: NDArray[np.bool_]) -> list[int]:
        """One tick at t [s sim]: ``energy`` (N,) [J] from :func:`agent_energy`, ``power``
        (N,) [W] the rate its law dissipates, sigma |v|^2 (0 where the energy does not
        hold), ``finite`` (N,) whether each state is finite, ``flown`` (N,) whether its
        vehicle flies its law's own command (one has come, it is fresh, and the actuator
        does not saturate it: otherwise the energy does not account for the force, and
        the agent's window starts again). Returns the ids that diverged now; each is
        reported once (not watched again until :meth:`restart` names it)."""
        out = []
        rows = zip(ids.tolist(), energy.tolist(), power.tolist(), finite.tolist(),
                   flown.tolist(), strict=True)
        for a, e, p, ok, law in rows:
            tr = self._tracks.get(a)
            if tr is not None and tr.diverged:
                continue
            if not ok or not (math.isfinite(e) and math.isfinite(p)):
                out.append(self._diverged(a, t))
                continue
            if tr is None or not law:
                self._tracks[a] = _Track(t0=t, t=t, e0=e)
                continue
            tr.dissipated += p * (t - tr.t)
            tr.t = t
            if self.full:
                burst = e - tr.e0 > BURST * max(self.floor, tr.before, abs(tr.e0))
            else:
                burst = e - tr.e0 > KINETIC_BURST * max(self.floor, tr.e0)
            if burst:
                out.append(self._diverged(a, t))
                continue
            if t - tr.t0 < self.window - 1e-9:
                continue
            moved = tr.dissipated > self.floor
            tr.kept = tr.kept + 1 if moved and e - tr.e0 > -0.5 * tr.dissipated else 0
            if tr.kept >= WINDOWS:
                out.append(self._diverged(a, t))
                continue
            tr.t0, tr.e0, tr.before, tr.dissipated = t, e, tr.dissipated, 0.0
        return out

    def _diverged(self, a: int, t: float) -> int:
        self._tracks[a] = _Track(t0=t, t=t, e0=math.nan, diverged=True)
        return a
