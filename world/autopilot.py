"""The UAVs' simulated autopilots on MAVLink 2 (DESIGN.md section 7): the world's side.

Each UAV of a ``uav`` swarm has an autopilot, system ``agent id + 1``, component 1
(:mod:`swarm_protocol.mavlink` holds the conventions). It

* presents itself as ArduPlane (:mod:`swarm_protocol.mavlink`: its modes' numbers and
  names);
* takes its companion computer's guidance (the agent's SET_POSITION_TARGET_LOCAL_NED,
  velocity and yaw, inside the agent's command) and flies it in mode AUTO (formation);
* takes frames from the ground station on ``mavlink/<sysid>/down`` through that vehicle's
  command path (the world injects its latency and loss, as for formations):
  a SET_POSITION_TARGET_LOCAL_NED or _GLOBAL_INT overrides the guidance (mode GUIDED: a
  velocity, or a position to fly toward at AIRSPEED_CRUISE; its altitude, or a velocity's
  climb rate -vz, flown by the altitude loop of :data:`K_H` within the airframe's climb
  limit :data:`CLIMB_MAX`; a type mask ignoring both holds the altitude); SET_MODE (the
  custom-mode flag and ArduPlane's mode number, as pymavlink and MAVProxy send a mode by
  name) is answered as ArduPilot answers it, with a COMMAND_ACK for DO_SET_MODE;
  COMMAND_LONG follows the MAVLink command protocol, every copy (a retry has a higher
  ``confirmation``) answered with a COMMAND_ACK, its effect idempotent:

  ===========================  ===============================================  =========
  command                      effect                                           result
  ===========================  ===============================================  =========
  NAV_GUIDED_ENABLE (92)       param1 >= 0.5: back to formation guidance         ACCEPTED
                               (AUTO); < 0.5: CRUISE (hold the present speed
                               and heading)
  DO_SET_MODE (176)            param1 with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,    ACCEPTED
                               param2 ArduPlane's mode: 10 AUTO, 15 GUIDED,      (DENIED
                               7 CRUISE                                          otherwise)
  DO_CHANGE_SPEED (178)        param2 [m/s] within [AIRSPEED_MIN, AIRSPEED_MAX]: ACCEPTED
                               the speed held in GUIDED or CRUISE (AUTO flies    (TEMP. REJ.)
                               the guidance's own speed)
  DO_CHANGE_ALTITUDE (186)     param1 [m] in the global frame param2: the        ACCEPTED
                               altitude held in GUIDED or CRUISE                 (TEMP. REJ.
                                                                                 in AUTO)
  REQUEST_AUTOPILOT_           param1 1: AUTOPILOT_VERSION (capabilities, the    ACCEPTED
  CAPABILITIES (520)           software version, uid the system id)
  REQUEST_MESSAGE (512)        param1 148: AUTOPILOT_VERSION likewise            ACCEPTED
                                                                                 (UNSUPP.
                                                                                 otherwise)
  any other                    none                                              UNSUPPORTED
  ===========================  ===============================================  =========

* answers the parameter protocol (PARAM_REQUEST_LIST, PARAM_REQUEST_READ by name or index,
  PARAM_SET) with PARAM_VALUE for the vehicle's parameters, ArduPilot's names
  (:data:`PARAMS`): AIRSPEED_CRUISE [m/s], the speed a position target is flown at (trim by
  default; settable within [AIRSPEED_MIN, AIRSPEED_MAX]); GUID_TIMEOUT [s], how long a
  velocity setpoint stands (3 s by default, within [0, 60], 0: for ever): after it the
  vehicle goes back to AUTO and says so in a STATUSTEXT (:meth:`Autopilots.expire`); and,
  read-only, the airframe's limits AIRSPEED_MAX, AIRSPEED_MIN [m/s] (a slower setpoint is
  flown at AIRSPEED_MIN), TECS_CLMB_MAX, TECS_SINK_MAX [m/s] (:data:`K_H`), and
  SYSID_THISMAV. A refused PARAM_SET is answered
  with the value unchanged (as ArduPilot does) and a STATUSTEXT saying why; an unknown name
  with a STATUSTEXT;
* answers MAVLink FTP (FILE_TRANSFER_PROTOCOL) as a vehicle without files
  (:meth:`~swarm_protocol.mavlink.Endpoint.ftp_reply`: a path is not found), so a ground
  station trying FTP first falls back to the parameter protocol at once;
* answers COMPONENT_ARM_DISARM (400): arm ACCEPTED (it is armed, flying), disarm DENIED
  with a STATUSTEXT (in flight); GET_HOME_POSITION (410) and REQUEST_MESSAGE(242) with
  HOME_POSITION;
* sends HEARTBEAT (ArduPlane, its mode), SYS_STATUS and EXTENDED_SYS_STATE (in the air) at
  1 Hz, ATTITUDE and LOCAL_POSITION_NED at 10 Hz, GLOBAL_POSITION_INT and VFR_HUD at 4 Hz,
  HOME_POSITION every 5 s (sim time) on ``mavlink/<sysid>/up``, through the same command
  path back (lost or delayed as configured); the global position is the local frame's on
  WGS-84 about the scenario's ``dynamics.origin`` (home).

A malformed or unsigned (when signing is on) frame is counted and dropped by the world's
bad-message accounting, never acted on. In AUTO a vehicle whose companion computer asked
for failsafe flies the failsafe (trim speed, heading held: CRUISE, its HEARTBEAT's system
status CRITICAL); GUIDED and CRUISE are the ground station's and win over it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.keys import Keys
from swarm_protocol.mavlink import (
    AUTOPILOT,
    COMPANION,
    GLOBAL_FRAMES,
    MODE_NAME,
    MODES,
    SETTABLE,
    VELOCITY_YAW,
    Endpoint,
    MavlinkError,
    height,
    is_position_target,
    local,
    local_target,
    mav2,
    position_target,
    setpoint_guidance,
    sysid,
    vertical,
)
from swarm_protocol.messages import DecodeError
from swarm_protocol.scenario import DEFAULT_ORIGIN
from swarm_protocol.setpoint import from_setpoint
from world.core.dynamics import uav_surfaces, uav_velocity
from world.core.uav import LON_MAX, LON_MIN, THETA0, U0, UAVParams

Array = NDArray[np.float64]

__all__ = ["PARAMS", "RATES", "Autopilots"]

#: telemetry periods [s sim]
RATES = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "ATTITUDE": 0.1,
         "LOCAL_POSITION_NED": 0.1, "GLOBAL_POSITION_INT": 0.25, "VFR_HUD": 0.25,
         "HOME_POSITION": 5.0}

_R = mav2

#: the vehicle's parameters (ArduPilot's names) -> whether a ground station may set them
PARAMS = {"AIRSPEED_CRUISE": True, "AIRSPEED_MAX": False, "AIRSPEED_MIN": False,
          "GUID_TIMEOUT": True, "SYSID_THISMAV": False, "TECS_CLMB_MAX": False,
          "TECS_SINK_MAX": False}
#: [s sim] GUID_TIMEOUT's default and its largest value: a velocity setpoint older than it
#: gives the vehicle back to its formation guidance (0: never)
GUIDED_TIMEOUT, GUIDED_TIMEOUT_MAX = 3.0, 60.0
#: The altitude loop of GUIDED and CRUISE (AUTO flies the thesis's level flight, theta_d =
#: 0): the pitch reference theta_d = climb / u0 + K_H e + K_I int(e), e = h_ref - h [m]
#: (h' = u0 theta in steady flight at trim, Eq. 7.1's position row; the integral, within
#: +-I_MAX [rad], taken within I_BAND [m] of the target while the pitch is not limited,
#: takes the level pitch off trim speed), within [PITCH_MIN, PITCH_MAX]: at trim speed the
#: climb rate is at most CLIMB_MAX and the sink rate SINK_MAX [m/s]. K_H [rad/m] settles a
#: 30 m step in about 30 s with under 0.5 m of overshoot.
#: The airframe's limits, found by flying the model (Eqs. 7.1-7.12 with Section 7.4's
#: saturation) from and to every speed in [AIRSPEED_MIN, V_max] at every pitch reference
#: within the limits: beyond them the thrust saturates (it cannot slow the aircraft, or
#: hold a steeper glide, fast enough) and the servo's loop, saturated, diverges into a
#: dive. So does a speed demand falling faster than ACCEL_MAX [m/s^2]: GUIDED and CRUISE
#: slew their speed demand at it, from the speed flown when they take over.
K_H, K_I, I_MAX, I_BAND, PITCH_MIN, PITCH_MAX = 0.01, 0.0002, 0.05, 5.0, -0.03, 0.1
CLIMB_MAX, SINK_MAX = U0 * PITCH_MAX, -U0 * PITCH_MIN
AIRSPEED_MIN, ACCEL_MAX = 11.0, 0.05


def _version() -> tuple[int, int, int]:
    """This install's version (major, minor, patch), for AUTOPILOT_VERSION."""
    from importlib import metadata

    try:
        parts = [int("".join(c for c in p if c.isdigit()) or 0)
                 for p in metadata.version("bifurcating-swarm").split(".")[:3]]
        return (*parts, 0, 0, 0)[:3]
    except (metadata.PackageNotFoundError, ValueError):
        return (0, 0, 0)


@dataclass
class _Vehicle:
    ep: Endpoint
    mode: str = "formation"
    override: object | None = None  # the ground station's SET_POSITION_TARGET_LOCAL_NED
    held: Array | None = None  # CRUISE (hold) / GUIDED: the setpoint row [vx, vy, vz, yaw] flown
    speed: float | None = None  # DO_CHANGE_SPEED [m/s]
    cruise: float = U0  # AIRSPEED_CRUISE [m/s]: a position target's speed
    demand: float = U0  # [m/s] the speed flown in GUIDED and CRUISE, slewed (ACCEL_MAX)
    demand_t: float = 0.0  # [s sim] when it was
    alt_int: float = 0.0  # [m s] the altitude error's integral
    timeout: float = GUIDED_TIMEOUT  # GUID_TIMEOUT [s sim]
    since: float = 0.0  # [s sim] when the last setpoint came
    alt: float | None = None  # [m up] the altitude target at alt_t (None: the present one)
    climb: float = 0.0  # [m/s up] the altitude target's rate (a velocity setpoint's -vz)
    alt_t: float = 0.0  # [s sim]
    due: dict = field(default_factory=lambda: dict.fromkeys(RATES, 0.0))
    setpoints: int = 0


class Autopilots:
    """The autopilots of one UAV swarm (see the module docstring). ``bad(sender, reason)``
    is the world's bad-message accounting."""

    def __init__(self, keys: Keys, params: UAVParams, bad: Callable[[str, str], None],
                 log: Callable[[str], None], key: bytes | None = None,
                 origin: tuple[float, float, float] = DEFAULT_ORIGIN):
        self.keys, self.params, self.bad, self.log = keys, params, bad, log
        self.key, self.origin = key, tuple(float(v) for v in origin)
        self.t = 0.0  # [s sim] now, as expire() was last told
        #: the pitch references theta_d (N,) [rad] of the rows inputs() was last given,
        #: None: all 0 (see :meth:`inputs`)
        self.pitch: Array | None = None
        self.vehicles: dict[int, _Vehicle] = {}
        self.rx = Endpoint(0, 0)  # parses the companion computers' frames (on board)

    def add(self, agent: int) -> None:
        if agent not in self.vehicles:
            self.vehicles[agent] = _Vehicle(Endpoint(sysid(agent), AUTOPILOT, self.key,
                                                     signed_only=self.key is not None))

    def remove(self, agent: int) -> None:
        self.vehicles.pop(agent, None)

    def mode(self, agent: int, failsafe: bool) -> str:
        v = self.vehicles[agent]
        return "failsafe" if failsafe and v.mode == "formation" else v.mode

    # ---------------------------------------------------------------- on board

    def guidance(self, agent: int, frame: bytes) -> Array:
        """The companion computer's frame -> the speed and heading (2,) it asks for;
        DecodeError (naming the field) if it is not a velocity-and-yaw setpoint for this
        vehicle."""
        msgs, bad = self.rx.parse(frame)
        if bad or len(msgs) != 1:
            raise DecodeError(f"command: mavlink: {bad[0] if bad else f'{len(msgs)} frames'}"
                              ", expected one SET_POSITION_TARGET_LOCAL_NED")
        m, me = msgs[0], sysid(agent)
        if m.get_type() != "SET_POSITION_TARGET_LOCAL_NED":
            raise DecodeError(f"command: mavlink: {m.get_type()}, expected "
                              "SET_POSITION_TARGET_LOCAL_NED")
        if (m.get_srcSystem(), m.get_srcComponent(), m.target_system) != (me, COMPANION, me):
            raise DecodeError(f"command: mavlink: from {m.get_srcSystem()}/"
                              f"{m.get_srcComponent()} to {m.target_system}, expected "
                              f"{me}/{COMPANION} to {me}")
        if m.type_mask != VELOCITY_YAW or m.coordinate_frame != _R.MAV_FRAME_LOCAL_NED:
            raise DecodeError(f"command: mavlink: type_mask {m.type_mask} frame "
                              f"{m.coordinate_frame}, expected {VELOCITY_YAW} (velocity and "
                              f"yaw) in MAV_FRAME_LOCAL_NED")
        sp = np.array([[m.vx, m.vy, m.vz, m.yaw]])
        if not np.isfinite(sp).all():
            raise DecodeError("command: mavlink: NaN or inf in the setpoint")
        return from_setpoint(sp)[0]

    # ---------------------------------------------------------------- from the ground

    def on_down(self, agent: int, payload: bytes, pos: Array, vel: Array
                ) -> list[bytes]:
        """Frames from the ground station for vehicle ``agent`` (at its position pos (3,)
        and velocity vel (3,)); returns the replies (COMMAND_ACK, STATUSTEXT)."""
        v = self.vehicles.get(agent)
        if v is None:
            return []
        me = sysid(agent)
        msgs, bad = v.ep.parse(payload)
        for reason in bad:
            self.bad(f"mavlink/{me}", reason)
        out = []
        for m in msgs:
            if getattr(m, "target_system", me) not in (me, 0):
                self.bad(f"mavlink/{me}", f"{m.get_type()}: target_system: "
                         f"{m.target_system} on system {me}'s key")
                continue
            kind = m.get_type()
            if kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
                try:
                    if kind == "SET_POSITION_TARGET_GLOBAL_INT":
                        m = local_target(m, self.origin)
                    row, what = setpoint_guidance(m, pos, v.speed or v.cruise)
                    up = vertical(m)
                except MavlinkError as exc:
                    self.bad(f"mavlink/{me}", str(exc))
                    out.append(v.ep.statustext(f"setpoint refused: {exc}"[:50]))
                    continue
                if v.mode != "guided" or v.setpoints == 0:
                    self.log(f"UAV {me}: GUIDED, {what} (the ground station's setpoint)")
                self._guide(v, m, row, up, pos, vel)
            elif kind == "COMMAND_LONG":
                result, more = self._command(agent, v, m, vel)
                out.append(v.ep.command_ack(m.command, result, m.get_srcSystem(),
                                            m.get_srcComponent()))
                out.extend(more)
            elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
                out.extend(self._param(agent, v, m))
            elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
                ok = m.current == 2 and m.command == _R.MAV_CMD_NAV_WAYPOINT
                scale = 1e-7 if kind == "MISSION_ITEM_INT" else 1.0
                result = self._fly_to(agent, v, m, m.x * scale, m.y * scale, pos, vel, ok)
                out.append(v.ep.mission_ack(m.get_srcSystem(), m.get_srcComponent(),
                                            _R.MAV_MISSION_ACCEPTED if result
                                            else _R.MAV_MISSION_UNSUPPORTED))
            elif kind == "COMMAND_INT":  # DO_REPOSITION: MAVProxy's `guided LAT LON ALT`
                ok = m.command == _R.MAV_CMD_DO_REPOSITION
                result = self._fly_to(agent, v, m, m.x * 1e-7, m.y * 1e-7, pos, vel, ok)
                out.append(v.ep.command_ack(
                    m.command, _R.MAV_RESULT_ACCEPTED if result else (
                        _R.MAV_RESULT_DENIED if ok else _R.MAV_RESULT_UNSUPPORTED),
                    m.get_srcSystem(), m.get_srcComponent()))
            elif kind == "FILE_TRANSFER_PROTOCOL" and len(m.payload) >= 4:  # no files here
                out.append(v.ep.ftp_reply(m))
            elif kind == "SET_MODE":  # answered as DO_SET_MODE, as ArduPilot does
                result = self._mode_by_number(agent, v, m.base_mode, m.custom_mode, vel)
                out.append(v.ep.command_ack(_R.MAV_CMD_DO_SET_MODE, result,
                                            m.get_srcSystem(), m.get_srcComponent()))
        return out

    def _mode_by_number(self, agent: int, v: _Vehicle, base: float, number: float,
                        vel: Array) -> int:
        """DO_SET_MODE's or SET_MODE's (base mode, custom mode): a mode of :data:`SETTABLE`
        by ArduPlane's number, with the custom-mode flag; DENIED otherwise."""
        ok = math.isfinite(base) and math.isfinite(number)
        mode = MODES.get(round(number)) if ok else None
        if (not ok or not int(base) & _R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                or mode not in SETTABLE):
            self.log(f"UAV {sysid(agent)}: set mode {base:g} {number:g} denied (modes: "
                     + ", ".join(f"{MODE_NAME[m]} {n}" for n, m in MODES.items()) + ")")
            return _R.MAV_RESULT_DENIED
        return self._set_mode(agent, v, mode, vel)

    def _fly_to(self, agent: int, v: _Vehicle, m, lat: float, lon: float, pos: Array,
                vel: Array, ok: bool) -> bool:
        """ArduPilot's guided "fly to" (MAVProxy's ``guided LAT LON ALT``: COMMAND_INT
        DO_REPOSITION, or a MISSION_ITEM(_INT) with current = 2, NAV_WAYPOINT): GUIDED toward
        (lat, lon) [deg] at the altitude z [m] in the message's global frame (NaN: the
        altitude held); whether it was taken (``ok``: the message is one of those)."""
        me = sysid(agent)
        if not (ok and m.frame in GLOBAL_FRAMES and math.isfinite(lat)
                and math.isfinite(lon) and abs(lat) < 90 and abs(lon) <= 180
                and not math.isinf(m.z)):
            self.bad(f"mavlink/{me}", f"{m.get_type()}: command {m.command}, frame {m.frame}"
                     f", ({lat:g}, {lon:g}): a guided fly-to is DO_REPOSITION or a mission "
                     "item with current 2 (NAV_WAYPOINT) in a global frame; no mission is "
                     "stored here")
            return False
        x, y = local(self.origin, lat, lon)
        target = position_target(me, x, y, height(self.origin, m.frame, m.z))
        row, what = setpoint_guidance(target, pos, v.speed or v.cruise)
        self.log(f"UAV {me}: GUIDED, {what} (fly to {lat:.7f}, {lon:.7f}, {m.z:g} m)")
        self._guide(v, target, row, vertical(target), pos, vel)
        return True

    def _guide(self, v: _Vehicle, target, row: Array, up: tuple[str, float], pos: Array,
               vel: Array) -> None:
        """GUIDED on a SET_POSITION_TARGET_LOCAL_NED (the ground station's, or one made from
        a fly-to), flying ``row`` now, its vertical part ``up`` (:func:`vertical`), from the
        position pos (3,) [m] and velocity vel (3,) [m/s]; its GUID_TIMEOUT clock
        restarts."""
        self._leave_auto(v, vel)
        kind, value, h = *up, float(pos[2])
        if kind == "altitude":
            v.alt, v.climb = value, 0.0
        elif kind == "climb":
            v.alt, v.climb = h, float(np.clip(value, -SINK_MAX, CLIMB_MAX))
        else:  # the altitude held: the target in force, or the present height
            v.alt, v.climb = self._reference(v, h), 0.0
        v.mode, v.override, v.held = "guided", target, row
        v.setpoints += 1
        v.since = v.alt_t = self.t

    def _leave_auto(self, v: _Vehicle, vel: Array) -> None:
        """Out of AUTO (to GUIDED or CRUISE): the speed demand starts at the speed flown
        (ground speed: there is no wind), whence it slews (ACCEL_MAX)."""
        if v.mode == "formation":
            v.demand, v.demand_t = self._airspeed(math.hypot(vel[0], vel[1])), self.t
            v.alt_int = 0.0

    def _airspeed(self, speed: float) -> float:
        """speed [m/s] within the airframe's [AIRSPEED_MIN, AIRSPEED_MAX]."""
        return min(max(speed, AIRSPEED_MIN), self.params.V_max)

    def _reference(self, v: _Vehicle, h: float) -> float:
        """The altitude target h_ref [m up] now (a climb's ramp from alt_t), or h."""
        return h if v.alt is None else v.alt + v.climb * (self.t - v.alt_t)

    def _param(self, agent: int, v: _Vehicle, m) -> list[bytes]:
        """The parameter protocol's answers (see the module docstring)."""
        names = list(PARAMS)
        values = {"AIRSPEED_CRUISE": v.cruise, "AIRSPEED_MAX": self.params.V_max,
                  "AIRSPEED_MIN": AIRSPEED_MIN, "GUID_TIMEOUT": v.timeout,
                  "SYSID_THISMAV": float(sysid(agent)), "TECS_CLMB_MAX": CLIMB_MAX,
                  "TECS_SINK_MAX": SINK_MAX}
        limits = {"AIRSPEED_CRUISE": (AIRSPEED_MIN, self.params.V_max, "["),
                  "GUID_TIMEOUT": (0.0, GUIDED_TIMEOUT_MAX, "[")}

        def value(i: int) -> bytes:
            return v.ep.param_value(names[i], values[names[i]], len(names), i)

        kind = m.get_type()
        if kind == "PARAM_REQUEST_LIST":
            return [value(i) for i in range(len(names))]
        name = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else ""
        if kind == "PARAM_REQUEST_READ" and m.param_index >= 0:
            if m.param_index < len(names):
                return [value(m.param_index)]
            return [v.ep.statustext(f"no parameter index {m.param_index}")]
        if name not in PARAMS:
            return [v.ep.statustext(f"no parameter {name[:16]!r}")]
        i = names.index(name)
        if kind == "PARAM_REQUEST_READ":
            return [value(i)]
        x = float(m.param_value)
        if not PARAMS[name]:
            return [value(i), v.ep.statustext(f"{name} is read-only")]
        lo, hi, bracket = limits[name]
        if not (math.isfinite(x) and (lo < x if bracket == "(" else lo <= x) and x <= hi):
            return [value(i), v.ep.statustext(f"{name} {x:g}: not in {bracket}{lo:g}, "
                                              f"{hi:g}]")]
        values[name] = x
        if name == "AIRSPEED_CRUISE":
            v.cruise = x
        else:
            v.timeout = x
        self.log(f"UAV {sysid(agent)}: {name} = {x:g}")
        return [value(i)]

    def _command(self, agent: int, v: _Vehicle, m, vel: Array) -> tuple[int, list[bytes]]:
        """A COMMAND_LONG's result and the frames that go with it (AUTOPILOT_VERSION)."""
        if m.command == _R.MAV_CMD_NAV_GUIDED_ENABLE:
            mode = "formation" if m.param1 >= 0.5 else "hold"
            return self._set_mode(agent, v, mode, vel), []
        if m.command == _R.MAV_CMD_DO_SET_MODE:
            return self._mode_by_number(agent, v, m.param1, m.param2, vel), []
        if m.command == _R.MAV_CMD_DO_CHANGE_SPEED:
            if not (math.isfinite(m.param2) and self._airspeed(m.param2) == m.param2):
                return _R.MAV_RESULT_DENIED, []
            if v.mode == "formation":
                return _R.MAV_RESULT_TEMPORARILY_REJECTED, []
            v.speed = float(m.param2)
            if v.held is not None:
                yaw = float(v.held[3])
                v.held = np.array([v.speed * math.cos(yaw), v.speed * math.sin(yaw), 0.0, yaw])
            return _R.MAV_RESULT_ACCEPTED, []
        if m.command == _R.MAV_CMD_DO_CHANGE_ALTITUDE:
            frame = round(m.param2) if math.isfinite(m.param2) else -1
            if frame not in GLOBAL_FRAMES or not math.isfinite(m.param1):
                return _R.MAV_RESULT_DENIED, []
            if v.mode == "formation":
                return _R.MAV_RESULT_TEMPORARILY_REJECTED, []
            v.alt, v.climb, v.alt_t = height(self.origin, frame, m.param1), 0.0, self.t
            return _R.MAV_RESULT_ACCEPTED, []
        if ((m.command == _R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES and m.param1 == 1)
                or (m.command == _R.MAV_CMD_REQUEST_MESSAGE
                    and m.param1 == _R.MAVLINK_MSG_ID_AUTOPILOT_VERSION)):
            return _R.MAV_RESULT_ACCEPTED, [v.ep.autopilot_version(sysid(agent), _version())]
        if (m.command == _R.MAV_CMD_GET_HOME_POSITION
                or (m.command == _R.MAV_CMD_REQUEST_MESSAGE
                    and m.param1 == _R.MAVLINK_MSG_ID_HOME_POSITION)):
            return _R.MAV_RESULT_ACCEPTED, [v.ep.home_position(0.0, self.origin)]
        if m.command == _R.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 == 1:
                return _R.MAV_RESULT_ACCEPTED, []  # armed already: it is flying
            return _R.MAV_RESULT_DENIED, [v.ep.statustext("in flight: disarm refused")]
        return _R.MAV_RESULT_UNSUPPORTED, []

    def _set_mode(self, agent: int, v: _Vehicle, mode: str, vel: Array) -> int:
        if mode == v.mode:
            return _R.MAV_RESULT_ACCEPTED  # a retry, or already so: nothing changes
        if mode == "formation":
            v.override, v.held, v.speed, v.alt, v.climb = None, None, None, None, 0.0
        elif mode == "hold" or v.held is None:  # GUIDED without a setpoint holds as well
            self._leave_auto(v, vel)
            if v.alt is not None:  # the altitude target in force, frozen
                v.alt, v.climb, v.alt_t = self._reference(v, 0.0), 0.0, self.t
            yaw = math.atan2(vel[1], vel[0])
            speed = v.speed or math.hypot(vel[0], vel[1])
            v.held = np.array([speed * math.cos(yaw), speed * math.sin(yaw), 0.0, yaw])
            v.override = None
        self.log(f"UAV {sysid(agent)}: {v.mode.upper()} -> {mode.upper()} "
                 f"({MODE_NAME[mode]})")
        v.mode = mode
        return _R.MAV_RESULT_ACCEPTED

    # ---------------------------------------------------------------- each tick

    def expire(self, t: float) -> list[tuple[int, bytes]]:
        """Sim time is t [s]: a vehicle in GUIDED on a velocity setpoint older than its
        GUID_TIMEOUT goes back to its formation guidance (AUTO), saying so in a
        STATUSTEXT (a position target stands until changed, as ArduPilot's); returns
        (agent, STATUSTEXT) for each."""
        self.t = t
        out = []
        for a, v in self.vehicles.items():
            if (v.mode == "guided" and v.override is not None and v.timeout > 0
                    and not is_position_target(v.override)
                    and t - v.since > v.timeout + 1e-9):
                self.log(f"UAV {sysid(a)}: no setpoint for {v.timeout:g} s")
                self._set_mode(a, v, "formation", np.zeros(3))
                out.append((a, v.ep.statustext(f"GUIDED: no setpoint for {v.timeout:g} s: "
                                               "AUTO")))
        return out

    def inputs(self, ids: NDArray[np.int64], pos: Array, u: Array) -> Array:
        """u (N, 2) with the rows of vehicles in GUIDED or CRUISE replaced by the ground
        station's setpoint (a position target re-aimed from pos (N, 3)); :attr:`pitch` set
        to their altitude loop's pitch references (N,) [rad] (see K_H), 0 in AUTO, or None
        when every vehicle flies AUTO (level flight, the thesis's)."""
        rows = [(i, self.vehicles[a]) for i, a in enumerate(ids.tolist())
                if a in self.vehicles and self.vehicles[a].mode != "formation"]
        self.pitch = None
        if not rows:
            return u
        u, self.pitch = u.copy(), np.zeros(u.shape[0])
        for i, v in rows:
            if v.override is not None:  # a position target is re-aimed every tick
                v.held, _ = setpoint_guidance(v.override, pos[i], v.speed or v.cruise)
            u[i] = from_setpoint(v.held[None, :])[0]
            if v.alt is None:  # CRUISE, or GUIDED without a setpoint: the present height
                v.alt, v.climb, v.alt_t = float(pos[i, 2]), 0.0, self.t
            error, dt = self._reference(v, 0.0) - pos[i, 2], max(self.t - v.demand_t, 0.0)
            pitch = v.climb / U0 + K_H * error + K_I * v.alt_int
            if PITCH_MIN < pitch < PITCH_MAX and abs(error) < I_BAND:  # near, not limited
                v.alt_int = min(max(v.alt_int + error * dt, -I_MAX / K_I), I_MAX / K_I)
            self.pitch[i] = min(max(pitch, PITCH_MIN), PITCH_MAX)
            step = self._airspeed(u[i, 0]) - v.demand
            v.demand += min(max(step, -ACCEL_MAX * dt), ACCEL_MAX * dt)
            v.demand_t, u[i, 0] = self.t, v.demand
        return u

    def telemetry(self, t: float, x: Array, ids: NDArray[np.int64], failsafe: set[int],
                  drop_rate: float) -> list[tuple[int, bytes]]:
        """The frames due at sim time t [s] from each vehicle (state x (N, 16)): a list
        of (agent, frames)."""
        out = []
        vel = uav_velocity(x)
        thrust = None
        for i, a in enumerate(ids.tolist()):
            v = self.vehicles.get(a)
            if v is None:
                continue
            due = [k for k, at in v.due.items() if t + 1e-9 >= at]
            if not due:
                continue
            frames = []
            for k in due:
                v.due[k] = max(v.due[k] + RATES[k], t)
                s = x[i]
                if k == "HEARTBEAT":
                    frames.append(v.ep.heartbeat(self.mode(a, a in failsafe)))
                elif k == "SYS_STATUS":
                    frames.append(v.ep.sys_status(a not in failsafe, drop_rate=drop_rate))
                elif k == "EXTENDED_SYS_STATE":
                    frames.append(v.ep.extended_sys_state())
                elif k == "GLOBAL_POSITION_INT":
                    frames.append(v.ep.global_position(t, self.origin, s[:3], vel[i], s[11]))
                elif k == "HOME_POSITION":
                    frames.append(v.ep.home_position(t, self.origin))
                elif k == "ATTITUDE":
                    frames.append(v.ep.attitude(t, (s[10], THETA0 + s[6], s[11]),
                                                (s[8], s[5], s[9])))
                elif k == "LOCAL_POSITION_NED":
                    frames.append(v.ep.local_position(t, s[:3], vel[i]))
                else:  # VFR_HUD
                    if thrust is None:
                        thrust = uav_surfaces(x, self.params)[0][:, 1]
                    frac = (thrust[i] - LON_MIN[1]) / (LON_MAX[1] - LON_MIN[1])
                    frames.append(v.ep.vfr_hud(U0 + s[3], math.hypot(vel[i, 0], vel[i, 1]),
                                               s[11], frac, s[2], vel[i, 2]))
            out.append((a, b"".join(frames)))
        return out

