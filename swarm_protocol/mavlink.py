"""MAVLink 2 for the UAVs (DESIGN.md section 7): the one module that imports pymavlink.

The contract every side keeps (agent, world, ground station, and any MAVLink program):

* MAVLink 2 framing, the common dialect. A UAV is system ``agent id + 1`` (1-250): its
  autopilot (simulated by the world) is component 1, its companion computer (the agent)
  component 191. The ground station is system 255, component 190. The swarm as a whole is
  system :data:`SWARM_SYSID` (251): the formation commands of
  :mod:`ground_station.mavlink` are addressed to it.
* The local frame: x north, y east, h up, so NED is (x, y, -h); the heading psi (from +x
  toward +y) is the MAVLink yaw [rad]. Scaled integers (centidegrees, percent, mV) exist
  only in this module; everything outside it is SI.
* On the bus, ``mavlink/<sysid>/down`` carries frames to a vehicle (setpoints,
  COMMAND_LONG) and ``mavlink/<sysid>/up`` frames from it (telemetry, COMMAND_ACK); the
  agent's guidance rides inside its :class:`~swarm_protocol.messages.Command` (the lockstep
  envelope) as one SET_POSITION_TARGET_LOCAL_NED frame.
* Each UAV presents itself as ArduPlane does (HEARTBEAT: MAV_TYPE_FIXED_WING,
  MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode ArduPlane's mode number), so pymavlink's mode
  mapping, MAVProxy and QGroundControl name its modes (:data:`MODES`): the formation
  flight is AUTO (the companion computer's guidance), the ground station's override GUIDED
  (a setpoint), hold CRUISE (ArduPlane's hold of heading and speed: the present ones), and
  the failsafe CRUISE too (the companion computer asked for it: trim speed, heading held),
  told apart by HEARTBEAT.system_status CRITICAL (:func:`heartbeat_mode`). ArduPlane
  rather than PX4: ArduPilot's
  custom mode is the mode number itself (PX4 packs a main and a sub mode), its GUIDED takes
  a ground station's position and velocity targets as this override does, and MAVProxy,
  ArduPilot's own ground station, is the reference client.
* MAVLink 2 signing (optional): an :class:`Endpoint` given a 32-byte key signs every frame
  it packs and, with ``signed_only``, rejects unsigned or wrongly signed frames.

:meth:`Endpoint.parse` never raises on bad bytes: it returns the good messages and a
one-line reason for each bad frame (CRC, length, signature, truncation).
"""

from __future__ import annotations

import hashlib
import math
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mav2

from swarm_protocol.validate import ParameterError

__all__ = [
    "AUTOPILOT",
    "COMPANION",
    "GCS_COMP",
    "GCS_SYSID",
    "GLOBAL_FRAMES",
    "MODES",
    "MODE_NAME",
    "MODE_NUMBER",
    "POSITION_XY",
    "POSITION_XYZ",
    "SETTABLE",
    "SWARM_SYSID",
    "VELOCITY",
    "VELOCITY_YAW",
    "Endpoint",
    "MavlinkError",
    "Retry",
    "agent_of",
    "geodetic",
    "heartbeat_mode",
    "height",
    "is_position_target",
    "key_from_text",
    "local",
    "local_target",
    "mav2",
    "position_target",
    "setpoint_guidance",
    "sysid",
    "vertical",
]

GCS_SYSID, GCS_COMP = 255, mav2.MAV_COMP_ID_MISSIONPLANNER
SWARM_SYSID = 251
AUTOPILOT = mav2.MAV_COMP_ID_AUTOPILOT1
COMPANION = mav2.MAV_COMP_ID_ONBOARD_COMPUTER
MAX_UAV = 250

_T = mav2
#: SET_POSITION_TARGET_LOCAL_NED type_mask for "velocity and yaw": position, acceleration
#: and yaw rate ignored (0b100111000111 = 2503)
VELOCITY_YAW = (_T.POSITION_TARGET_TYPEMASK_X_IGNORE | _T.POSITION_TARGET_TYPEMASK_Y_IGNORE
                | _T.POSITION_TARGET_TYPEMASK_Z_IGNORE | _T.POSITION_TARGET_TYPEMASK_AX_IGNORE
                | _T.POSITION_TARGET_TYPEMASK_AY_IGNORE | _T.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                | _T.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
#: velocity only (the heading follows it), and a horizontal position target only
VELOCITY = VELOCITY_YAW | _T.POSITION_TARGET_TYPEMASK_YAW_IGNORE
POSITION_XY = (_T.POSITION_TARGET_TYPEMASK_Z_IGNORE | _T.POSITION_TARGET_TYPEMASK_VX_IGNORE
               | _T.POSITION_TARGET_TYPEMASK_VY_IGNORE | _T.POSITION_TARGET_TYPEMASK_VZ_IGNORE
               | _T.POSITION_TARGET_TYPEMASK_AX_IGNORE | _T.POSITION_TARGET_TYPEMASK_AY_IGNORE
               | _T.POSITION_TARGET_TYPEMASK_AZ_IGNORE | _T.POSITION_TARGET_TYPEMASK_YAW_IGNORE
               | _T.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
#: a position target with its height (z)
POSITION_XYZ = POSITION_XY & ~_T.POSITION_TARGET_TYPEMASK_Z_IGNORE
_POS = (_T.POSITION_TARGET_TYPEMASK_X_IGNORE | _T.POSITION_TARGET_TYPEMASK_Y_IGNORE)
_VEL = (_T.POSITION_TARGET_TYPEMASK_VX_IGNORE | _T.POSITION_TARGET_TYPEMASK_VY_IGNORE)
_ACC = (_T.POSITION_TARGET_TYPEMASK_AX_IGNORE | _T.POSITION_TARGET_TYPEMASK_AY_IGNORE
        | _T.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
_YAW = _T.POSITION_TARGET_TYPEMASK_YAW_IGNORE

#: ArduPlane's mode numbers (HEARTBEAT.custom_mode, DO_SET_MODE's param2, SET_MODE) ->
#: the autopilot's modes; the names ArduPlane gives them in :data:`MODE_NAME`
MODES = {10: "formation", 15: "guided", 7: "hold"}
MODE_NUMBER = {**{v: k for k, v in MODES.items()}, "failsafe": 7}
MODE_NAME = {"formation": "AUTO", "guided": "GUIDED", "hold": "CRUISE", "failsafe": "CRUISE"}
#: the modes a ground station may choose (failsafe is the companion computer's)
SETTABLE = ("formation", "guided", "hold")


def heartbeat_mode(msg: Any) -> str:
    """A UAV's HEARTBEAT -> its mode (:data:`MODES`; "failsafe" for CRUISE with system
    status CRITICAL; the number itself for any other)."""
    if msg.custom_mode == MODE_NUMBER["failsafe"] and msg.system_status == _T.MAV_STATE_CRITICAL:
        return "failsafe"
    return MODES.get(msg.custom_mode, str(msg.custom_mode))

#: sensors a small fixed wing has (SYS_STATUS)
_SENSORS = (_T.MAV_SYS_STATUS_SENSOR_3D_GYRO | _T.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | _T.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | _T.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | _T.MAV_SYS_STATUS_SENSOR_GPS
            | _T.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | _T.MAV_SYS_STATUS_SENSOR_YAW_POSITION | _T.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | _T.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | _T.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)


#: MAVLink FTP (FILE_TRANSFER_PROTOCOL's payload): the opcodes answered with an ACK
#: (TerminateSession 1, ResetSessions 2), those naming a path (ListDirectory 3, OpenFileRO
#: 4, CreateFile 6, RemoveFile 8, CreateDirectory 9, RemoveDirectory 10, OpenFileWO 11,
#: Rename 13, CalcFileCRC32 14), ACK 128, NAK 129, errors FileNotFound 10, UnknownCommand 7
_FTP_ACK, _FTP_PATH = {1, 2}, {3, 4, 6, 8, 9, 10, 11, 13, 14}
_FTP_OP_ACK, _FTP_OP_NAK, _FTP_ERR_NOT_FOUND, _FTP_ERR_UNKNOWN = 128, 129, 10, 7


class MavlinkError(ValueError):
    """A MAVLink message the receiver cannot act on; the text names the message and field."""


def sysid(agent_id: int) -> int:
    """The MAVLink system id of UAV agent ``agent_id`` (0-249)."""
    if not 0 <= agent_id < MAX_UAV:
        raise MavlinkError(f"agent {agent_id}: a UAV's system id is its id + 1, so ids "
                           f"0-{MAX_UAV - 1} only")
    return agent_id + 1


def agent_of(system: int) -> int | None:
    """The agent id of MAVLink system ``system``, or None if it is no UAV's."""
    return system - 1 if 1 <= system <= MAX_UAV else None


def key_from_text(text: str) -> bytes:
    """A signing key from a passphrase or 64 hex digits: SHA-256 of the passphrase (as
    MAVProxy's ``signing setup`` does), or the 32 bytes themselves."""
    t = text.strip()
    if len(t) == 64 and all(c in "0123456789abcdefABCDEF" for c in t):
        return bytes.fromhex(t)
    if not t:
        raise MavlinkError("signing key: empty")
    return hashlib.sha256(t.encode()).digest()


def key_file(path: str | None) -> bytes | None:
    """The signing key in file ``path`` (``--mavlink-key``: a passphrase or 64 hex
    digits), or None; ParameterError naming the flag and the file."""
    if path is None:
        return None
    try:
        with open(path, encoding="utf-8") as f:
            return key_from_text(f.read())
    except (OSError, UnicodeDecodeError, MavlinkError) as exc:
        raise ParameterError("--mavlink-key", f"{path}: {exc}") from None


def _f(x: Any) -> float:
    return float(x)


class Endpoint:
    """One MAVLink system/component: packs frames (its own sequence numbers; signed when
    keyed) and parses what it receives. ``signed_only``: refuse unsigned frames."""

    def __init__(self, system: int, component: int, key: bytes | None = None,
                 signed_only: bool = False, link_id: int = 0):
        self.system = system
        self.mav = mav2.MAVLink(None, srcSystem=system, srcComponent=component)
        self.mav.robust_parsing = True
        if key is not None:
            if len(key) != 32:
                raise MavlinkError(f"signing key: {len(key)} bytes, MAVLink 2 takes 32")
            s = self.mav.signing
            s.secret_key, s.sign_outgoing, s.link_id = key, True, link_id
            s.allow_unsigned_callback = (lambda mav, msg_id: not signed_only)
            # 10 us units since 2015-01-01 (the MAVLink signing clock)
            s.timestamp = int((max(time.time(), 1420070400) - 1420070400) * 1e5)

    # ---------------------------------------------------------------- packing

    def pack(self, msg: Any) -> bytes:
        return bytes(msg.pack(self.mav))

    def setpoint(self, t: float, target: int, sp: Sequence[float],
                 type_mask: int = VELOCITY_YAW, pos: Sequence[float] = (0.0, 0.0, 0.0)
                 ) -> bytes:
        """SET_POSITION_TARGET_LOCAL_NED at sim time t [s] to system ``target``'s
        autopilot: sp = [vx, vy, vz, yaw] (m/s NED, rad), pos [m NED] (ignored by default)."""
        return self.pack(self.mav.set_position_target_local_ned_encode(
            _ms(t), target, AUTOPILOT, _T.MAV_FRAME_LOCAL_NED, type_mask,
            _f(pos[0]), _f(pos[1]), _f(pos[2]), _f(sp[0]), _f(sp[1]), _f(sp[2]),
            0.0, 0.0, 0.0, _f(sp[3]), 0.0))

    def heartbeat(self, mode: str, vehicle: bool = True) -> bytes:
        """HEARTBEAT: ArduPlane, armed, in mode ``mode`` (its number, :data:`MODE_NUMBER`;
        the base mode's flags as ArduPlane sets them: guided for AUTO and GUIDED,
        stabilised only for CRUISE), or the ground station."""
        if not vehicle:
            return self.pack(self.mav.heartbeat_encode(
                _T.MAV_TYPE_GCS, _T.MAV_AUTOPILOT_INVALID, 0, 0, _T.MAV_STATE_ACTIVE))
        base = (_T.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _T.MAV_MODE_FLAG_SAFETY_ARMED
                | _T.MAV_MODE_FLAG_STABILIZE_ENABLED)
        if MODE_NAME[mode] != "CRUISE":
            base |= _T.MAV_MODE_FLAG_GUIDED_ENABLED
        state = _T.MAV_STATE_CRITICAL if mode == "failsafe" else _T.MAV_STATE_ACTIVE
        return self.pack(self.mav.heartbeat_encode(
            _T.MAV_TYPE_FIXED_WING, _T.MAV_AUTOPILOT_ARDUPILOTMEGA, base, MODE_NUMBER[mode],
            state))

    def attitude(self, t: float, euler: Sequence[float], rates: Sequence[float]) -> bytes:
        """ATTITUDE: roll, pitch, yaw [rad] and their body rates p, q, r [rad/s]."""
        return self.pack(self.mav.attitude_encode(_ms(t), *map(_f, euler), *map(_f, rates)))

    def local_position(self, t: float, pos: Sequence[float], vel: Sequence[float]) -> bytes:
        """LOCAL_POSITION_NED from the local frame's pos [m] and vel [m/s] (x, y, h up)."""
        return self.pack(self.mav.local_position_ned_encode(
            _ms(t), _f(pos[0]), _f(pos[1]), -_f(pos[2]), _f(vel[0]), _f(vel[1]), -_f(vel[2])))

    def global_position(self, t: float, origin: Sequence[float], pos: Sequence[float],
                        vel: Sequence[float], heading: float) -> bytes:
        """GLOBAL_POSITION_INT: pos [m] and vel [m/s] of the local frame (x, y, h up) on
        WGS-84 about ``origin`` (:func:`geodetic`; altitude above mean sea level, and above
        the origin, home), heading [rad]."""
        lat, lon, alt = geodetic(origin, pos)
        hdg = round(math.degrees(heading) * 100) % 36000
        return self.pack(self.mav.global_position_int_encode(
            _ms(t), round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
            round(_f(pos[2]) * 1000), round(_f(vel[0]) * 100), round(_f(vel[1]) * 100),
            round(-_f(vel[2]) * 100), hdg))

    def home_position(self, t: float, origin: Sequence[float]) -> bytes:
        """HOME_POSITION: the local frame's origin (home), on WGS-84 and at (0, 0, 0)."""
        return self.pack(self.mav.home_position_encode(
            round(origin[0] * 1e7), round(origin[1] * 1e7), round(origin[2] * 1000),
            0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, round(1e6 * t)))

    def extended_sys_state(self) -> bytes:
        """EXTENDED_SYS_STATE: a fixed wing (no VTOL state), in the air."""
        return self.pack(self.mav.extended_sys_state_encode(
            _T.MAV_VTOL_STATE_UNDEFINED, _T.MAV_LANDED_STATE_IN_AIR))

    def vfr_hud(self, airspeed: float, groundspeed: float, heading: float, throttle: float,
                alt: float, climb: float) -> bytes:
        """VFR_HUD: speeds [m/s], heading [rad] (sent as 0-359 deg), throttle [0-1] (sent
        as percent), altitude [m] and climb rate [m/s]."""
        deg = round(math.degrees(heading)) % 360
        pct = round(100 * min(max(throttle, 0.0), 1.0))
        return self.pack(self.mav.vfr_hud_encode(_f(airspeed), _f(groundspeed), deg, pct,
                                                 _f(alt), _f(climb)))

    def sys_status(self, healthy: bool, load: float = 0.1, drop_rate: float = 0.0) -> bytes:
        """SYS_STATUS: the sensors, their health, load [0-1] and the link's drop rate
        [0-1] (sent in units of 0.1 % and 0.01 %); no battery model (-1). The geofence is
        present and healthy but not enabled, as on an ArduPlane with FENCE_ENABLE 0."""
        fence = _T.MAV_SYS_STATUS_GEOFENCE
        health = _SENSORS if healthy else _SENSORS & ~_T.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        return self.pack(self.mav.sys_status_encode(
            _SENSORS | fence, _SENSORS, health | fence, int(1000 * load), 65535, -1, -1,
            round(10000 * min(max(drop_rate, 0.0), 1.0)), 0, 0, 0, 0, 0))

    def command_long(self, target: int, component: int, command: int,
                     params: Sequence[float], confirmation: int = 0) -> bytes:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        return self.pack(self.mav.command_long_encode(target, component, command,
                                                      confirmation, *p))

    def command_ack(self, command: int, result: int, target: int, component: int,
                    progress: int = 0) -> bytes:
        return self.pack(self.mav.command_ack_encode(command, result, progress, 0, target,
                                                     component))

    def mission_ack(self, target: int, component: int, result: int) -> bytes:
        return self.pack(self.mav.mission_ack_encode(target, component, result))

    def ftp_reply(self, request: Any) -> bytes:
        """The answer of a vehicle without a file system to a MAVLink FTP request (a
        FILE_TRANSFER_PROTOCOL from a ground station): ACK for TerminateSession and
        ResetSessions, NAK FileNotFound for anything that opens or lists a path, NAK
        UnknownCommand otherwise, so a GCS that tries FTP first (MAVProxy's parameter
        download) falls back at once. The payload is the FTP header: seq (the request's
        + 1), session, opcode, size, req_opcode, burst_complete, padding, offset, data."""
        seq, session, op = struct.unpack_from("<HBB", bytes(request.payload))
        if op in _FTP_ACK:
            opcode, data = _FTP_OP_ACK, b""
        else:
            opcode = _FTP_OP_NAK
            data = bytes([_FTP_ERR_NOT_FOUND if op in _FTP_PATH else _FTP_ERR_UNKNOWN])
        header = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, opcode, len(data), op,
                             0, 0, 0)
        payload = (header + data).ljust(251, b"\0")
        return self.pack(self.mav.file_transfer_protocol_encode(
            0, request.get_srcSystem(), request.get_srcComponent(), list(payload)))

    def statustext(self, text: str, severity: int = _T.MAV_SEVERITY_WARNING) -> bytes:
        return self.pack(self.mav.statustext_encode(severity, text[:50].encode()))

    def param_value(self, name: str, value: float, count: int, index: int) -> bytes:
        """PARAM_VALUE: parameter ``name`` (at most 16 characters) = value, a REAL32, the
        index-th of count."""
        return self.pack(self.mav.param_value_encode(name.encode()[:16], float(value),
                                                     _T.MAV_PARAM_TYPE_REAL32, count, index))

    def autopilot_version(self, uid: int, version: tuple[int, int, int]) -> bytes:
        """AUTOPILOT_VERSION: what this autopilot does (MAVLink 2, float parameters, local
        position and velocity targets), its software version (major, minor, patch, as
        ArduPilot encodes it: one byte each, then the release type, here development), and
        ``uid`` (the system id)."""
        caps = (_T.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | _T.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | _T.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | _T.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | _T.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)
        major, minor, patch = (min(max(int(x), 0), 255) for x in version)
        sw = (major << 24) | (minor << 16) | (patch << 8) | _T.FIRMWARE_VERSION_TYPE_DEV
        return self.pack(self.mav.autopilot_version_encode(
            caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid))

    # ---------------------------------------------------------------- parsing

    def parse(self, data: bytes) -> tuple[list[Any], list[str]]:
        """The messages in one datagram or bus payload, and a reason per bad frame."""
        m = self.mav
        m.buf, m.buf_index, m.have_prefix_error = bytearray(), 0, False
        m.expected_length = mav2.HEADER_LEN_V1 + 2
        good, bad = [], []
        try:
            out = m.parse_buffer(bytes(data)) or []
        except Exception as exc:  # pymavlink raises on some malformed input even when robust
            return [], [f"malformed frame: {exc}"]
        for msg in out:
            if msg.get_type() == "BAD_DATA":
                bad.append(f"bad frame: {getattr(msg, 'reason', 'unparseable')}")
            elif msg.get_msgbuf()[:1] != b"\xfd":
                bad.append(f"{msg.get_type()}: MAVLink 1 frame; MAVLink 2 only")
            else:
                good.append(msg)
        left = len(m.buf) - m.buf_index
        if left > 0:
            bad.append(f"truncated frame ({left} bytes left over)")
        return good, bad


#: WGS-84: semi-major axis [m] and first eccentricity squared
_WGS84_A, _WGS84_E2 = 6378137.0, 6.69437999014e-3


def _radii(lat_deg: float) -> tuple[float, float]:
    """[m] per radian north and per radian east at latitude ``lat_deg`` on WGS-84: the
    meridian radius, and the prime-vertical radius times the latitude's cosine."""
    lat = math.radians(lat_deg)
    w = 1.0 - _WGS84_E2 * math.sin(lat) ** 2
    return _WGS84_A * (1.0 - _WGS84_E2) / w ** 1.5, _WGS84_A / math.sqrt(w) * math.cos(lat)


def geodetic(origin: Sequence[float], pos: Sequence[float]) -> tuple[float, float, float]:
    """The local frame's pos [m] (x north, y east, h up) on WGS-84 about ``origin``
    (latitude [deg], longitude [deg], altitude [m]): (latitude, longitude [deg], altitude
    [m]), by the local tangent plane (the meridian and prime-vertical radii at the origin:
    centimetres over a few kilometres)."""
    north, east = _radii(origin[0])
    return (origin[0] + math.degrees(pos[0] / north),
            origin[1] + math.degrees(pos[1] / east), origin[2] + pos[2])


def local(origin: Sequence[float], lat: float, lon: float) -> tuple[float, float]:
    """:func:`geodetic`'s inverse on the plane: a latitude and longitude [deg] about
    ``origin`` -> the local frame's (x north, y east) [m]."""
    north, east = _radii(origin[0])
    return math.radians(lat - origin[0]) * north, math.radians(lon - origin[1]) * east


def position_target(target: int, x: float, y: float, h: float | None = None) -> Any:
    """A SET_POSITION_TARGET_LOCAL_NED message (not packed): fly toward (x north, y east)
    [m], as :func:`setpoint_guidance` reads it, at height h [m up] (None: the altitude
    held)."""
    return mav2.MAVLink_set_position_target_local_ned_message(
        0, target, AUTOPILOT, _T.MAV_FRAME_LOCAL_NED,
        POSITION_XY if h is None else POSITION_XYZ, float(x), float(y),
        0.0 if h is None else -float(h), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


#: the global frames a position may come in -> whether its altitude is above mean sea level
#: (else above home; there is no terrain model: the ground is flat at home's altitude)
GLOBAL_FRAMES = {_T.MAV_FRAME_GLOBAL: True, _T.MAV_FRAME_GLOBAL_INT: True,
                 _T.MAV_FRAME_GLOBAL_RELATIVE_ALT: False,
                 _T.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: False,
                 _T.MAV_FRAME_GLOBAL_TERRAIN_ALT: False,
                 _T.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: False}


def height(origin: Sequence[float], frame: int, alt: float) -> float | None:
    """An altitude [m] in a global frame of :data:`GLOBAL_FRAMES` -> the local frame's
    height h [m up] above ``origin`` (lat, lon [deg], alt [m AMSL]); None if it is NaN
    (MAVLink's "keep the present altitude")."""
    if math.isnan(alt):
        return None
    return float(alt) - float(origin[2]) if GLOBAL_FRAMES[frame] else float(alt)


def local_target(msg: Any, origin: Sequence[float]) -> Any:
    """A SET_POSITION_TARGET_GLOBAL_INT as the SET_POSITION_TARGET_LOCAL_NED it means
    about ``origin`` (the same type mask, velocity and yaw; lat_int, lon_int [1e-7 deg] ->
    x, y [m]; alt -> z = -h); MavlinkError naming the field if its frame is not global or a
    coordinate is out of range."""
    name = "SET_POSITION_TARGET_GLOBAL_INT"
    if msg.coordinate_frame not in GLOBAL_FRAMES:
        raise MavlinkError(f"{name}: coordinate_frame: {msg.coordinate_frame}; a global "
                           f"frame ({', '.join(map(str, sorted(GLOBAL_FRAMES)))}) expected")
    x = y = z = 0.0
    if (msg.type_mask & _POS) != _POS:
        lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
        if not (abs(lat) < 90 and abs(lon) <= 180):
            raise MavlinkError(f"{name}: lat_int, lon_int: ({msg.lat_int}, {msg.lon_int}) "
                               "is not on the globe")
        x, y = local(origin, lat, lon)
    if not msg.type_mask & _T.POSITION_TARGET_TYPEMASK_Z_IGNORE:
        h = height(origin, msg.coordinate_frame, float(msg.alt))
        if h is None or not math.isfinite(h):
            raise MavlinkError(f"{name}: alt: {msg.alt} is not finite")
        z = -h
    return mav2.MAVLink_set_position_target_local_ned_message(
        msg.time_boot_ms, msg.target_system, msg.target_component, _T.MAV_FRAME_LOCAL_NED,
        msg.type_mask, x, y, z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz, msg.yaw,
        msg.yaw_rate)


def vertical(msg: Any) -> tuple[str, float]:
    """A SET_POSITION_TARGET_LOCAL_NED's vertical part, as the fixed wing flies it:
    ("altitude", h [m up], NED z = -h) for a position target with z; ("climb", rate [m/s
    up], -vz) for a velocity setpoint with vz; ("hold", 0.0) when the type mask ignores
    the vertical (the altitude held). MavlinkError if the value is not finite."""
    mask = msg.type_mask
    if is_position_target(msg) and not mask & _T.POSITION_TARGET_TYPEMASK_Z_IGNORE:
        kind, field, value = "altitude", "z", -float(msg.z)
    elif not is_position_target(msg) and not mask & _T.POSITION_TARGET_TYPEMASK_VZ_IGNORE:
        kind, field, value = "climb", "vz", -float(msg.vz)
    else:
        return "hold", 0.0
    if not math.isfinite(value):
        raise MavlinkError(f"{msg.get_type()}: {field}: {getattr(msg, field)} is not finite")
    return kind, value


def _ms(t: float) -> int:
    """Sim time [s] -> time_boot_ms (uint32)."""
    return round(1000.0 * t) & 0xFFFFFFFF


def is_position_target(msg: Any) -> bool:
    """Whether a SET_POSITION_TARGET_LOCAL_NED's type_mask asks for a position (no
    velocity: :func:`setpoint_guidance` flies toward it) rather than a velocity."""
    mask = msg.type_mask
    return (mask & _VEL) == _VEL and (mask & _POS) != _POS


def setpoint_guidance(msg: Any, pos: np.ndarray | None = None, cruise: float = 12.5
                      ) -> tuple[np.ndarray, str]:
    """A SET_POSITION_TARGET_LOCAL_NED as a fixed wing's setpoint row [vx, vy, vz, yaw]
    (the form :func:`swarm_protocol.setpoint.from_setpoint` reads) and a description.

    * velocity given: that velocity; the yaw if given, else the velocity's direction;
    * only a position given: toward it at ``cruise`` [m/s], from ``pos`` (local frame,
      h up), the yaw the bearing;
    * acceleration or force setpoints, or a frame other than MAV_FRAME_LOCAL_NED: refused.
    """
    name = "SET_POSITION_TARGET_LOCAL_NED"
    if msg.coordinate_frame != _T.MAV_FRAME_LOCAL_NED:
        raise MavlinkError(f"{name}: coordinate_frame: {msg.coordinate_frame}; only "
                           f"MAV_FRAME_LOCAL_NED ({_T.MAV_FRAME_LOCAL_NED}) is supported")
    mask = msg.type_mask
    if (mask & _ACC) != _ACC or mask & _T.POSITION_TARGET_TYPEMASK_FORCE_SET:
        raise MavlinkError(f"{name}: type_mask: {mask}: acceleration and force setpoints are "
                           "not supported by a fixed wing's speed and heading guidance")
    use_vel, use_pos = (mask & _VEL) != _VEL, is_position_target(msg)
    use_yaw = not mask & _YAW
    fields = (["vx", "vy"] if use_vel else []) + (["x", "y"] if use_pos and not use_vel
                                                  else []) + (["yaw"] if use_yaw else [])
    for f in fields:
        if not math.isfinite(getattr(msg, f)):
            raise MavlinkError(f"{name}: {f}: {getattr(msg, f)} is not finite")
    if use_vel:
        vx, vy = float(msg.vx), float(msg.vy)
        yaw = float(msg.yaw) if use_yaw else math.atan2(vy, vx)
        return np.array([vx, vy, 0.0, yaw]), f"velocity ({vx:.2f}, {vy:.2f}) m/s"
    if use_pos:
        if pos is None:
            raise MavlinkError(f"{name}: a position target needs the vehicle's position")
        dx, dy = float(msg.x) - float(pos[0]), float(msg.y) - float(pos[1])
        bearing = math.atan2(dy, dx)
        return (np.array([cruise * math.cos(bearing), cruise * math.sin(bearing), 0.0,
                          bearing]), f"toward ({msg.x:.1f}, {msg.y:.1f}) m")
    raise MavlinkError(f"{name}: type_mask: {mask}: neither a velocity nor a position")


@dataclass(frozen=True)
class Retry:
    """The MAVLink command protocol's retry schedule: ``timeout`` [s wall] per attempt,
    ``attempts`` in all (COMMAND_LONG.confirmation counts the re-sends)."""

    timeout: float = 1.0
    attempts: int = 5
