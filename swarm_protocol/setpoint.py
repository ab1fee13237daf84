"""A UAV's guidance as its autopilot receives it (pure numpy; DESIGN.md section 7).

The companion computer (the agent) sends its desired speed and heading (V_d [m/s], psi_d
[rad], Eqs. 7.3-7.4 / 5.18-5.21) to the autopilot as a MAVLink SET_POSITION_TARGET_LOCAL_NED
velocity-and-yaw setpoint, whose fields are float32. The local frame: x north, y east, h up
(D = -h); the heading psi, measured from +x toward +y, is the MAVLink yaw. So the setpoint
is ``vx = V cos psi, vy = V sin psi, vz = 0`` (level flight, theta_d = 0) and ``yaw = psi``,
each rounded to float32; the autopilot flies ``V = hypot(vx, vy)`` on heading ``yaw``.

The batch simulator passes its commands through :func:`through_wire` so that it flies
exactly what a distributed UAV's autopilot decodes from the frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["from_setpoint", "through_wire", "to_setpoint"]

Array = NDArray[np.float64]


def to_setpoint(u: Array) -> NDArray[np.float32]:
    """Speed and heading u (N, 2) [m/s, rad] -> setpoints (N, 4) float32 [vx, vy, vz, yaw]
    (m/s north, east, down; rad)."""
    u = np.asarray(u, dtype=np.float64).reshape(-1, 2)
    out = np.zeros((u.shape[0], 4), dtype=np.float32)
    out[:, 0] = u[:, 0] * np.cos(u[:, 1])
    out[:, 1] = u[:, 0] * np.sin(u[:, 1])
    out[:, 3] = u[:, 1]
    return out


def from_setpoint(sp: NDArray) -> Array:
    """Setpoints (N, 4) [vx, vy, vz, yaw] -> speed and heading (N, 2) [m/s, rad] as the
    autopilot flies them: V = hypot(vx, vy), psi = yaw (vz: altitude is held)."""
    sp = np.asarray(sp, dtype=np.float64).reshape(-1, 4)
    return np.column_stack([np.hypot(sp[:, 0], sp[:, 1]), sp[:, 3]])


def through_wire(u: Array) -> Array:
    """u (N, 2) as the autopilot receives it: ``from_setpoint(to_setpoint(u))``, the same
    operations without the setpoint array (the batch simulator calls it every tick)."""
    u = np.asarray(u, dtype=np.float64).reshape(-1, 2)
    out = np.empty_like(u)
    vx = (u[:, 0] * np.cos(u[:, 1])).astype(np.float32)
    vy = (u[:, 0] * np.sin(u[:, 1])).astype(np.float32)
    np.hypot(vx, vy, out=out[:, 0], dtype=np.float64)
    out[:, 1] = u[:, 1].astype(np.float32)
    return out
