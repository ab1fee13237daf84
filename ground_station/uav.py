"""The ground station's MAVLink 2 to the UAVs (``dynamics.model = "uav"``,
:mod:`swarm_protocol.mavlink`): ``setpoint`` sends a SET_POSITION_TARGET_LOCAL_NED to a
UAV's autopilot (re-sent until its HEARTBEAT reports GUIDED), ``guidance`` a COMMAND_LONG
under the MAVLink command protocol (re-sent with a rising ``confirmation`` until a
COMMAND_ACK comes); each UAV's latest HEARTBEAT mode is kept for ``status``.

Given the bus, the swarm's keys, the wall clock and the station's condition variable (its
drain thread notifies it as frames come)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from ground_station.core.commands import Outcome, Parsed
from swarm_protocol.bus import Bus
from swarm_protocol.keys import Keys
from swarm_protocol.mavlink import (
    AUTOPILOT,
    GCS_COMP,
    GCS_SYSID,
    POSITION_XY,
    POSITION_XYZ,
    VELOCITY,
    VELOCITY_YAW,
    Endpoint,
    Retry,
    agent_of,
    heartbeat_mode,
    mav2,
    sysid,
)
from swarm_protocol.messages import Status

__all__ = ["UavLink"]


class UavLink:
    """The station's MAVLink endpoint and what the UAVs have said (see the module
    docstring)."""

    def __init__(self, bus: Bus, keys: Keys, clock: Callable[[], float],
                 cond: threading.Condition, mavlink_key: bytes | None, retry: Retry,
                 resend: float, deadline: float):
        self.bus, self.keys, self.clock, self.cond = bus, keys, clock, cond
        self.tx = Endpoint(GCS_SYSID, GCS_COMP, mavlink_key)
        self.rx = Endpoint(GCS_SYSID, GCS_COMP, mavlink_key)
        self.retry, self.resend, self.deadline = retry, resend, deadline  # [s wall]
        #: agent id -> (wall time, its mode: heartbeat_mode of its HEARTBEAT) of each UAV
        self.mode: dict[int, tuple[float, str]] = {}
        self.acks: list[tuple[float, int, Any]] = []  # (wall, agent, COMMAND_ACK)

    def on_up(self, payload: bytes) -> int:
        """The UAVs' frames (``mavlink/<sysid>/up``): each one's HEARTBEAT mode and the
        COMMAND_ACKs to this station kept (the caller holds ``cond``); returns how many
        frames were bad."""
        msgs, bad = self.rx.parse(payload)
        now = self.clock()
        for m in msgs:
            a = agent_of(m.get_srcSystem())
            if a is None:
                continue
            if m.get_type() == "HEARTBEAT":
                self.mode[a] = (now, heartbeat_mode(m))
            elif m.get_type() == "COMMAND_ACK" and m.target_system == GCS_SYSID:
                self.acks.append((now, a, m))
        self.cond.notify_all()
        return len(bad)

    def order(self, p: Parsed, st: Status) -> Outcome:
        """A console's ``setpoint`` or ``guidance`` to a live UAV of the swarm (``st``: the
        world's latest status)."""
        a = p.args["id"]
        if st.model != "uav":
            return Outcome(False, f"error: {p.verb}: the swarm flies {st.model} vehicles; "
                           "MAVLink setpoints and commands are for UAVs (model uav)")
        live = {int(x[0]) for x in st.fleet.get("agents", []) if x[1] in ("ok", "failsafe")}
        if a not in live:
            return Outcome(False, f"error: {p.verb}: no live UAV with agent id {a} (live: "
                           f"{sorted(live)})")
        key = self.keys.mavlink(sysid(a), "down")
        if p.verb == "guidance":
            out = self.command_long(a, mav2.MAV_CMD_NAV_GUIDED_ENABLE,
                                    [1.0 if p.args["on"] else 0.0], p.text)
            if out.ok:  # and the vehicle says so in its HEARTBEAT
                mode = "formation" if p.args["on"] else "hold"
                out.ok = self.heard(a, mode, self.clock(), self.clock() + self.deadline)
                out.text += (f"; HEARTBEAT: {mode.upper()}" if out.ok else
                             f"; its HEARTBEAT did not report {mode.upper()} within "
                             f"{self.deadline:g} s")
            return out
        up = p.args.get("up")
        if "velocity" in p.args:  # vz = -climb (0: the altitude held)
            vx, vy = p.args["velocity"]
            yaw = p.args["yaw"]
            frame = self.tx.setpoint(st.t, sysid(a), [vx, vy, -(up or 0.0), yaw or 0.0],
                                      VELOCITY if yaw is None else VELOCITY_YAW)
        else:  # z = -h, or ignored (the altitude held)
            x, y = p.args["position"]
            frame = self.tx.setpoint(st.t, sysid(a), [0.0] * 4,
                                     POSITION_XY if up is None else POSITION_XYZ,
                                     (x, y, 0.0 if up is None else -up))
        sent = self.clock()
        end = sent + self.deadline
        copies = 0
        while self.clock() < end:
            self.bus.put(key, frame)  # setpoints are idempotent: re-sent until seen
            copies += 1
            if self.heard(a, "guided", sent, min(end, self.clock() + self.resend)):
                return Outcome(True, f"UAV {a} (system {sysid(a)}) GUIDED: flying "
                               f"{p.text.split(maxsplit=2)[2]} ({copies} copies sent)")
        return Outcome(False, f"setpoint to UAV {a}: its HEARTBEAT did not report GUIDED "
                       f"within {self.deadline:g} s ({copies} copies sent"
                       f"{'; the swarm is paused' if st.paused else ''})")

    def heard(self, a: int, mode: str, since: float, until: float) -> bool:
        """Whether UAV a's HEARTBEAT reports ``mode`` after wall time since, by until."""
        with self.cond:
            while True:
                heard = self.mode.get(a)
                if heard is not None and heard[0] > since and heard[1] == mode:
                    return True
                left = until - self.clock()
                if left <= 0:
                    return False
                self.cond.wait(left)

    def command_long(self, a: int, command: int, params: list[float], text: str) -> Outcome:
        """COMMAND_LONG to UAV ``a``'s autopilot under the MAVLink command protocol: sent,
        and re-sent with confirmation + 1 after each ``retry.timeout`` without a
        COMMAND_ACK, ``retry.attempts`` times in all."""
        key = self.keys.mavlink(sysid(a), "down")
        start = self.clock()
        for confirmation in range(self.retry.attempts):
            sent = self.clock()
            self.bus.put(key, self.tx.command_long(sysid(a), AUTOPILOT, command, params,
                                                    confirmation))
            end = sent + self.retry.timeout
            with self.cond:
                while True:
                    ack = next((m for t, x, m in self.acks if x == a and t >= start
                                and m.command == command), None)
                    if ack is not None:
                        name = mav2.enums["MAV_RESULT"][ack.result].name
                        ok = ack.result == mav2.MAV_RESULT_ACCEPTED
                        return Outcome(ok, f"{text}: UAV {a} answered {name} (attempt "
                                       f"{confirmation + 1})")
                    left = end - self.clock()
                    if left <= 0:
                        break
                    self.cond.wait(left)
        return Outcome(False, f"{text}: no COMMAND_ACK from UAV {a} after "
                       f"{self.retry.attempts} attempts, {self.retry.timeout:g} s apart")
