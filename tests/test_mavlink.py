"""MAVLink 2 for the UAVs (DESIGN.md section 7): real pymavlink
bytes throughout. The adapter's frames and its refusals, the autopilot's command protocol,
the bridge on real UDP sockets, and the whole swarm (`swarm up`, real processes, a real
zenoh router) watched and flown by an independent pymavlink client in its own process."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav2

import scenarios
from ground_station.bridge import Bridge, BridgeConfig, formation_line, parse_url
from ground_station.station import Station
from swarm.loader import load_scenario
from swarm.up import free_endpoint, up_scenario
from swarm_protocol.bus import Inbox, MemoryBus
from swarm_protocol.keys import Keys
from swarm_protocol.mavlink import (
    AUTOPILOT,
    COMPANION,
    MODE_NAME,
    MODES,
    POSITION_XY,
    SWARM_SYSID,
    VELOCITY,
    VELOCITY_YAW,
    Endpoint,
    MavlinkError,
    heartbeat_mode,
    key_from_text,
    setpoint_guidance,
    sysid,
)
from swarm_protocol.messages import Command, DecodeError, decode, encode
from swarm_protocol.setpoint import from_setpoint, through_wire, to_setpoint
from swarm_protocol.validate import ParameterError
from tests.runtime_util import batch_json, gs_auth, in_memory, rel_diff
from world.autopilot import RATES, Autopilots
from world.core.uav import UAVParams

HERE = Path(__file__).parent


# ---------------------------------------------------------------- the adapter


def test_velocity_yaw_type_mask_is_mavlinks_bits():
    """Position, acceleration and yaw rate ignored: 0b100111000111 (MAVLink's
    POSITION_TARGET_TYPEMASK: X/Y/Z 1/2/4, AX/AY/AZ 64/128/256, YAW_RATE 2048)."""
    assert VELOCITY_YAW == 0b100111000111 == 2503
    assert VELOCITY == VELOCITY_YAW | 1024
    assert POSITION_XY & 0b11 == 0 and POSITION_XY & 0b111000 == 0b111000


def test_the_agents_setpoint_is_a_mavlink2_frame_the_autopilot_reads_back_exactly():
    u = np.array([[13.7, 0.4], [15.0, -2.9]])
    sp = to_setpoint(u)
    assert sp.dtype == np.float32
    ep = Endpoint(sysid(4), COMPANION)
    frame = ep.setpoint(12.3, sysid(4), sp[0])
    assert frame[0] == 0xFD  # MAVLink 2
    msgs, bad = Endpoint(5, AUTOPILOT).parse(frame)
    assert not bad and msgs[0].get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    m = msgs[0]
    assert (m.get_srcSystem(), m.get_srcComponent(), m.target_system) == (5, 191, 5)
    assert m.type_mask == VELOCITY_YAW and m.coordinate_frame == mav2.MAV_FRAME_LOCAL_NED
    assert m.time_boot_ms == 12300
    back = from_setpoint(np.array([[m.vx, m.vy, m.vz, m.yaw]]))
    assert np.array_equal(back[0], through_wire(u)[0])  # bit for bit: the batch flies this
    assert np.abs(through_wire(u) - u).max() < 1e-5  # float32 of 15 m/s, 3 rad
    many = np.random.default_rng(2).uniform([0.0, -7.0], [20.0, 7.0], (1000, 2))
    assert through_wire(many).tobytes() == from_setpoint(to_setpoint(many)).tobytes()


@pytest.mark.parametrize("mutate, reason", [
    (lambda f: f[:-4], "truncated frame"),
    (lambda f: f[:12] + bytes([f[12] ^ 0xFF]) + f[13:], "CRC"),
    (lambda f: b"hello, not mavlink", "bad frame"),
])
def test_a_malformed_frame_is_a_one_line_reason_never_an_exception(mutate, reason):
    frame = Endpoint(2, COMPANION).setpoint(1.0, 2, [1.0, 2.0, 0.0, 0.3])
    msgs, bad = Endpoint(2, AUTOPILOT).parse(mutate(frame))
    assert msgs == [] and len(bad) == 1 and reason in bad[0] and "\n" not in bad[0]


def test_mavlink1_frames_are_refused():
    m1 = mav2.MAVLink(None, 1, 1)
    frame = m1.heartbeat_encode(1, 0, 0, 0, 4).pack(m1, force_mavlink1=True)
    msgs, bad = Endpoint(255, 190).parse(frame)
    assert msgs == [] and "MAVLink 1" in bad[0]


def test_signing_refuses_unsigned_and_wrongly_signed_frames():
    """A keyed endpoint that takes only signed frames takes the key's and refuses unsigned
    and wrongly signed ones. Checked against the mutation "signing off" (unsigned frames
    allowed): the test fails."""
    key = key_from_text("correct horse battery staple")
    assert len(key) == 32 and key_from_text(key.hex()) == key
    gcs = Endpoint(255, 190, key)
    uav = Endpoint(2, AUTOPILOT, key, signed_only=True)
    ok, bad = uav.parse(gcs.command_long(2, 1, 92, [1]))
    assert len(ok) == 1 and not bad
    for sender in (Endpoint(255, 190), Endpoint(255, 190, key_from_text("other"))):
        msgs, bad = uav.parse(sender.command_long(2, 1, 92, [1]))
        assert msgs == [] and "signature" in bad[0]


class _M:  # a SET_POSITION_TARGET_LOCAL_NED's fields, for setpoint_guidance
    def __init__(self, **kw):
        self.coordinate_frame, self.type_mask = mav2.MAV_FRAME_LOCAL_NED, VELOCITY_YAW
        self.x = self.y = self.z = self.vx = self.vy = self.vz = self.yaw = 0.0
        self.__dict__.update(kw)


def test_setpoint_guidance_velocity_position_and_refusals():
    row, _ = setpoint_guidance(_M(vx=3.0, vy=4.0, yaw=1.0))
    assert row.tolist() == [3.0, 4.0, 0.0, 1.0]
    row, _ = setpoint_guidance(_M(vx=0.0, vy=-5.0, type_mask=VELOCITY))  # heading from v
    assert row[3] == pytest.approx(-math.pi / 2)
    row, _ = setpoint_guidance(_M(x=100.0, y=100.0, type_mask=POSITION_XY),
                               pos=np.array([0.0, 0.0, 0.0]), cruise=12.5)
    assert row[3] == pytest.approx(math.pi / 4) and math.hypot(*row[:2]) == pytest.approx(12.5)
    for m, word in ((_M(type_mask=VELOCITY_YAW & ~64), "acceleration"),
                    (_M(coordinate_frame=mav2.MAV_FRAME_BODY_NED), "coordinate_frame"),
                    (_M(vx=float("nan")), "vx"), (_M(type_mask=0xFFF & ~512), "neither")):
        with pytest.raises(MavlinkError, match=word):
            setpoint_guidance(m)


def test_a_command_carries_either_u_or_one_frame():
    frame = Endpoint(1, COMPANION).setpoint(0.0, 1, [1.0, 0.0, 0.0, 0.0])
    c = Command(tick=1, id=0, u=np.zeros(0), mode="law", formation=0, mavlink=frame)
    assert decode(encode(c), Command) == c
    for bad in (Command(tick=1, id=0, u=np.ones(2), mode="law", formation=0, mavlink=frame),
                Command(tick=1, id=0, u=np.zeros(0), mode="law", formation=0)):
        with pytest.raises(DecodeError, match="command: (mavlink|u)"):
            decode(encode(bad), Command)


# ---------------------------------------------------------------- the autopilot


def _autopilots(key=None):
    bad, log = [], []
    ap = Autopilots(Keys(), UAVParams(), lambda s, r: bad.append((s, str(r))), log.append, key)
    for a in range(3):
        ap.add(a)
    return ap, bad, log


def _acks(ap, a, frames):
    gcs = Endpoint(255, 190)
    out = []
    for f in frames:
        for r in ap.on_down(a, f, np.zeros(3), np.array([12.5, 0.0, 0.0])):
            out += [m for m in gcs.parse(r)[0] if m.get_type() == "COMMAND_ACK"]
    return out


def test_autopilot_refuses_a_frame_not_its_companions_velocity_yaw_setpoint():
    ap, _, _ = _autopilots()
    good = Endpoint(sysid(1), COMPANION).setpoint(0.0, sysid(1), [3.0, 4.0, 0.0, 0.9])
    assert ap.guidance(1, good) == pytest.approx([5.0, 0.9])
    for frame, word in (
            (Endpoint(sysid(0), COMPANION).setpoint(0.0, sysid(0), [1, 0, 0, 0]), "from 1/191"),
            (Endpoint(sysid(1), COMPANION).setpoint(0.0, sysid(1), [1, 0, 0, 0], VELOCITY),
             "type_mask"),
            (Endpoint(sysid(1), COMPANION).heartbeat("formation"), "HEARTBEAT"),
            (good[:-2], "truncated")):
        with pytest.raises(DecodeError, match=word):
            ap.guidance(1, frame)


def test_autopilot_command_protocol_every_copy_acked_effect_once():
    """COMMAND_LONG: ACCEPTED, a retry (confirmation 1) ACCEPTED again with no second
    mode change; DO_SET_MODE without the custom-mode flag DENIED; an unknown command
    UNSUPPORTED; a setpoint puts the vehicle in GUIDED and its row in the inputs: the
    heading at once, the speed slewed from the 12.5 m/s flown at ACCEL_MAX (0.05 m/s^2)."""
    ap, bad, log = _autopilots()
    gcs = Endpoint(255, 190)
    sp = gcs.setpoint(0.0, sysid(2), [0.0, 14.0, 0.0, math.pi / 2])
    ap.on_down(2, sp, np.zeros(3), np.array([12.5, 0.0, 0.0]))
    assert ap.vehicles[2].mode == "guided"
    speeds = []
    for t in (0.0, 2.0):
        ap.expire(t)
        u = ap.inputs(np.array([0, 1, 2]), np.zeros((3, 3)), np.full((3, 2), 7.0))
        speeds.append(u[2, 0])
        assert u[2, 1] == pytest.approx(math.pi / 2) and u[0].tolist() == [7.0, 7.0]
    assert speeds == pytest.approx([12.5, 12.6])
    acks = _acks(ap, 2, [gcs.command_long(sysid(2), 1, 92, [1], c) for c in (0, 1)])
    assert [a.result for a in acks] == [mav2.MAV_RESULT_ACCEPTED] * 2
    assert all(a.target_system == 255 and a.command == 92 for a in acks)
    assert sum("-> FORMATION" in line for line in log) == 1  # once, though acked twice
    assert ap.vehicles[2].mode == "formation"
    acks = _acks(ap, 2, [gcs.command_long(sysid(2), 1, 176, [0, 15]),
                         gcs.command_long(sysid(2), 1, 176, [1, 7]),
                         gcs.command_long(sysid(2), 1, 183, [1, 1500])])
    assert [a.result for a in acks] == [mav2.MAV_RESULT_DENIED, mav2.MAV_RESULT_ACCEPTED,
                                        mav2.MAV_RESULT_UNSUPPORTED]
    assert ap.vehicles[2].mode == "hold" and not bad


def test_each_uav_is_arduplane_and_pymavlinks_mode_mapping_names_every_mode():
    """HEARTBEAT: a fixed wing with ArduPilot's autopilot id, armed, custom mode
    ArduPlane's number: pymavlink's own mapping (what MAVProxy shows) names the formation
    flight AUTO, the override GUIDED, hold and failsafe CRUISE (the failsafe's system
    status CRITICAL, which tells the two apart)."""
    from pymavlink import mavutil

    plane = mavutil.mode_mapping_bynumber(mav2.MAV_TYPE_FIXED_WING)
    gcs = Endpoint(255, 190)
    for mode, name in MODE_NAME.items():
        (hb,), _ = gcs.parse(Endpoint(sysid(0), AUTOPILOT).heartbeat(mode))
        assert (hb.type, hb.autopilot) == (mav2.MAV_TYPE_FIXED_WING,
                                           mav2.MAV_AUTOPILOT_ARDUPILOTMEGA)
        assert hb.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.base_mode & mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert mavutil.mode_string_v10(hb) == name == plane[hb.custom_mode]
        assert heartbeat_mode(hb) == mode
        assert (hb.system_status == mav2.MAV_STATE_CRITICAL) == (mode == "failsafe")
    assert set(MODES.values()) == {"formation", "guided", "hold"}


def test_set_mode_by_name_as_pymavlink_sends_it():
    """SET_MODE (pymavlink's set_mode for ArduPilot: the custom-mode flag and ArduPlane's
    number, as MAVProxy's `mode CRUISE` sends) is answered with a COMMAND_ACK for
    DO_SET_MODE: CRUISE, GUIDED and AUTO accepted; LOITER and MANUAL, which this autopilot
    does not fly, denied, with the modes it has in the log."""
    from pymavlink import mavutil

    ap, bad, log = _autopilots()
    numbers = mavutil.mode_mapping_byname(mav2.MAV_TYPE_FIXED_WING)
    gcs = Endpoint(255, 190)
    flag = mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    for name, want, mode in (("CRUISE", mav2.MAV_RESULT_ACCEPTED, "hold"),
                             ("GUIDED", mav2.MAV_RESULT_ACCEPTED, "guided"),
                             ("LOITER", mav2.MAV_RESULT_DENIED, "guided"),
                             ("MANUAL", mav2.MAV_RESULT_DENIED, "guided"),
                             ("AUTO", mav2.MAV_RESULT_ACCEPTED, "formation")):
        frame = gcs.pack(gcs.mav.set_mode_encode(sysid(1), flag, numbers[name]))
        (ack,) = _acks(ap, 1, [frame])
        assert (ack.command, ack.result) == (mav2.MAV_CMD_DO_SET_MODE, want), name
        assert ap.vehicles[1].mode == mode, name
    assert any("denied (modes: AUTO 10, GUIDED 15, CRUISE 7)" in line for line in log), log
    assert not bad


def _replies(ap, a, frames):
    gcs = Endpoint(255, 190)
    out = []
    for f in frames:
        for r in ap.on_down(a, f, np.zeros(3), np.array([12.5, 0.0, 0.0])):
            out += gcs.parse(r)[0]
    return out


def test_the_parameter_protocol_as_a_ground_station_uses_it():
    """PARAM_REQUEST_LIST: every parameter (ArduPlane's names, REAL32, the count and each
    index); PARAM_REQUEST_READ by name and by index; PARAM_SET AIRSPEED_CRUISE = 14 taken
    (and flown: a position target is then flown at 14 m/s); refused sets (over the speed
    limit, NaN, a read-only one) answered with the value unchanged and a STATUSTEXT; an
    unknown name, a STATUSTEXT."""
    ap, bad, log = _autopilots()
    gcs = Endpoint(255, 190)
    s = sysid(1)
    got = _replies(ap, 1, [gcs.pack(gcs.mav.param_request_list_encode(s, 1))])
    real = mav2.MAV_PARAM_TYPE_REAL32
    assert [(m.param_id, m.param_value, m.param_index, m.param_count, m.param_type)
            for m in got] == [("AIRSPEED_CRUISE", 12.5, 0, 7, real),
                              ("AIRSPEED_MAX", 15.0, 1, 7, real),
                              ("AIRSPEED_MIN", 11.0, 2, 7, real),
                              ("GUID_TIMEOUT", 3.0, 3, 7, real),
                              ("SYSID_THISMAV", float(s), 4, 7, real),
                              ("TECS_CLMB_MAX", 1.25, 5, 7, real),
                              ("TECS_SINK_MAX", 0.375, 6, 7, real)]
    (by_name,) = _replies(ap, 1, [gcs.pack(gcs.mav.param_request_read_encode(
        s, 1, b"AIRSPEED_MAX", -1))])
    (by_index,) = _replies(ap, 1, [gcs.pack(gcs.mav.param_request_read_encode(s, 1, b"", 4))])
    assert (by_name.param_id, by_index.param_id) == ("AIRSPEED_MAX", "SYSID_THISMAV")

    def set_(name, value):
        return _replies(ap, 1, [gcs.pack(gcs.mav.param_set_encode(
            s, 1, name, value, mav2.MAV_PARAM_TYPE_REAL32))])

    (ok,) = set_(b"AIRSPEED_CRUISE", 14.0)
    assert (ok.param_id, ok.param_value) == ("AIRSPEED_CRUISE", 14.0)
    for name, value, why, now in ((b"AIRSPEED_CRUISE", 99.0, "not in [11, 15]", 14.0),
                                  (b"AIRSPEED_CRUISE", 5.0, "not in [11, 15]", 14.0),
                                  (b"AIRSPEED_CRUISE", float("nan"), "not in [11, 15]", 14.0),
                                  (b"GUID_TIMEOUT", -1.0, "not in [0, 60]", 3.0),
                                  (b"AIRSPEED_MAX", 20.0, "read-only", 15.0)):
        same, text = set_(name, value)
        assert same.param_value == now
        assert text.get_type() == "STATUSTEXT" and why in text.text
    (text,) = set_(b"ARSPD_FBW_MAX", 20.0)
    assert "no parameter 'ARSPD_FBW_MAX'" in text.text
    ap.on_down(1, gcs.setpoint(0.0, s, [0, 0, 0, 0], POSITION_XY, pos=[0.0, 500.0, 0.0]),
               np.zeros(3), np.array([12.5, 0.0, 0.0]))
    ap.expire(30.0)  # the speed demand slews from the 12.5 m/s flown, at 0.05 m/s^2
    u = ap.inputs(np.array([0, 1, 2]), np.zeros((3, 3)), np.zeros((3, 2)))
    assert u[1] == pytest.approx([14.0, math.pi / 2])
    assert any("AIRSPEED_CRUISE = 14" in line for line in log) and not bad


def test_mavlink_ftp_is_answered_as_a_vehicle_without_files_and_the_fence_is_healthy():
    """A FILE_TRANSFER_PROTOCOL OpenFileRO (MAVProxy's parameter download by FTP) gets a NAK
    FileNotFound with the request's seq + 1 and opcode, TerminateSession an ACK, an unknown
    opcode a NAK UnknownCommand (a GCS falls back at once instead of timing out);
    SYS_STATUS reports the geofence present and healthy, not enabled (MAVProxy says "fence
    breach" for a fence that is not healthy)."""
    import struct

    ap, bad, _ = _autopilots()
    gcs = Endpoint(255, 190)

    def ftp(op, seq):
        head = struct.pack("<HBBBBBBI", seq, 7, op, 0, 0, 0, 0, 0)
        (r,) = _replies(ap, 1, [gcs.pack(gcs.mav.file_transfer_protocol_encode(
            0, sysid(1), 1, list(head.ljust(251, b"\0"))))])
        assert (r.get_type(), r.target_system, r.target_component) == (
            "FILE_TRANSFER_PROTOCOL", 255, 190)
        return struct.unpack_from("<HBBBBBBIB", bytes(r.payload))

    assert ftp(4, 41)[:6] + ftp(4, 41)[-1:] == (42, 7, 129, 1, 4, 0, 10)  # OpenFileRO: NAK
    assert ftp(1, 5)[:6] == (6, 7, 128, 0, 1, 0)  # TerminateSession: ACK
    assert ftp(99, 0xFFFF)[:6] + ftp(99, 0xFFFF)[-1:] == (0, 7, 129, 1, 99, 0, 7)
    (status,), _ = gcs.parse(Endpoint(sysid(1), 1).sys_status(True))
    fence = mav2.MAV_SYS_STATUS_GEOFENCE
    assert status.onboard_control_sensors_present & fence
    assert status.onboard_control_sensors_health & fence
    assert not status.onboard_control_sensors_enabled & fence
    assert not bad


def test_a_velocity_setpoint_times_out_back_to_auto_and_says_so():
    """GUIDED on a velocity setpoint: after GUID_TIMEOUT (3 s) without a new one the
    vehicle is back in AUTO (its formation guidance) with a STATUSTEXT; a fresh setpoint
    restarts the clock; a position target stands; GUID_TIMEOUT 0 never times out (the
    mutation "no expiry" fails the first part)."""
    ap, bad, log = _autopilots()
    gcs = Endpoint(255, 190)

    def velocity(a, t):
        ap.expire(t)
        ap.on_down(a, gcs.setpoint(t, sysid(a), [0.0, 14.0, 0.0, math.pi / 2]), np.zeros(3),
                   np.zeros(3))

    velocity(0, 0.0)
    velocity(0, 2.0)  # restarts the clock
    assert ap.expire(4.9) == [] and ap.vehicles[0].mode == "guided"
    ((a, frame),) = ap.expire(5.1)
    (text,), _ = gcs.parse(frame)
    assert a == 0 and ap.vehicles[0].mode == "formation"
    assert text.text == "GUIDED: no setpoint for 3 s: AUTO"
    ap.on_down(1, gcs.setpoint(5.1, sysid(1), [0, 0, 0, 0], POSITION_XY, pos=[0, 900, 0]),
               np.zeros(3), np.zeros(3))
    _replies(ap, 2, [gcs.pack(gcs.mav.param_set_encode(sysid(2), 1, b"GUID_TIMEOUT", 0.0,
                                                       mav2.MAV_PARAM_TYPE_REAL32))])
    velocity(2, 5.1)
    assert ap.expire(100.0) == []
    assert ap.vehicles[1].mode == "guided" and ap.vehicles[2].mode == "guided"
    assert any("UAV 1: no setpoint for 3 s" in line for line in log) and not bad


def test_a_guided_fly_to_as_ardupilot_takes_it():
    """COMMAND_INT DO_REPOSITION and MISSION_ITEM_INT with current = 2 (what MAVProxy's
    `guided` sends): GUIDED toward the point, whose local position is the geodesy's
    inverse (1e-6 m); COMMAND_ACK / MISSION_ACK ACCEPTED; a mission item that is not a
    guided waypoint UNSUPPORTED and counted bad."""
    from swarm_protocol.mavlink import geodetic, local

    ap, bad, _ = _autopilots()
    gcs = Endpoint(255, 190)
    lat, lon, _ = geodetic(ap.origin, (400.0, -300.0, 0.0))
    assert local(ap.origin, lat, lon) == pytest.approx((400.0, -300.0), abs=1e-6)
    frame = mav2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    (ack,) = _replies(ap, 0, [gcs.pack(gcs.mav.command_int_encode(
        sysid(0), 1, frame, mav2.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, 0,
        round(lat * 1e7), round(lon * 1e7), 100.0))])
    assert ack.result == mav2.MAV_RESULT_ACCEPTED and ap.vehicles[0].mode == "guided"
    (ack,) = _replies(ap, 1, [gcs.pack(gcs.mav.mission_item_int_encode(
        sysid(1), 1, 0, frame, mav2.MAV_CMD_NAV_WAYPOINT, 2, 0, 0, 0, 0, 0,
        round(lat * 1e7), round(lon * 1e7), 100.0))])
    assert ack.type == mav2.MAV_MISSION_ACCEPTED and ap.vehicles[1].mode == "guided"
    u = ap.inputs(np.array([0, 1, 2]), np.zeros((3, 3)), np.zeros((3, 2)))
    bearing = math.atan2(-300.0, 400.0)  # to 1e-4 rad: the 1e-7 deg (1 cm) of degE7
    assert u[0] == pytest.approx([12.5, bearing], abs=1e-4)
    assert u[1] == pytest.approx([12.5, bearing], abs=1e-4)
    (ack,) = _replies(ap, 2, [gcs.pack(gcs.mav.mission_item_int_encode(
        sysid(2), 1, 0, frame, mav2.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 0, 0, 0, 0, 100.0))])
    assert ack.type == mav2.MAV_MISSION_UNSUPPORTED and ap.vehicles[2].mode == "formation"
    assert len(bad) == 1 and "no mission is stored here" in bad[0][1]


def test_autopilot_version_on_either_request():
    """MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES and MAV_CMD_REQUEST_MESSAGE(148): ACCEPTED,
    then AUTOPILOT_VERSION (MAVLink 2, float parameters, local targets; uid the system id);
    REQUEST_MESSAGE for a message it does not send: UNSUPPORTED."""
    ap, _, _ = _autopilots()
    gcs = Endpoint(255, 190)
    s = sysid(2)
    for cmd, p1 in ((mav2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1),
                    (mav2.MAV_CMD_REQUEST_MESSAGE, mav2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)):
        ack, version = _replies(ap, 2, [gcs.command_long(s, 1, cmd, [p1])])
        assert (ack.command, ack.result) == (cmd, mav2.MAV_RESULT_ACCEPTED)
        assert version.get_type() == "AUTOPILOT_VERSION" and version.uid == s
        for cap in (mav2.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
                    mav2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
                    mav2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED):
            assert version.capabilities & cap
        assert not version.capabilities & mav2.MAV_PROTOCOL_CAPABILITY_FTP
    (ack,) = _replies(ap, 2, [gcs.command_long(s, 1, mav2.MAV_CMD_REQUEST_MESSAGE, [147])])
    assert ack.result == mav2.MAV_RESULT_UNSUPPORTED  # BATTERY_STATUS: no battery model


def test_home_global_position_and_the_state_a_map_shows():
    """The local frame on WGS-84 about dynamics.origin: HOME_POSITION (on request, by
    GET_HOME_POSITION or REQUEST_MESSAGE(242), and every 5 s) is the origin; a UAV 1 km
    north, 500 m east and 120 m up flying east at 12.5 m/s reports GLOBAL_POSITION_INT at
    the latitude and longitude of the WGS-84 meridian and prime-vertical arcs at the origin
    (1 km north is 0.0090133 deg at 35 deg S; to 1e-6 deg, 0.1 m),
    altitude origin + 120 m, relative 120 m, velocity (0, 1250, 0) cm/s, heading 90 deg;
    EXTENDED_SYS_STATE in the air; arming ACCEPTED, disarming DENIED in flight."""
    origin = (-35.363261, 149.16523, 584.0)
    ap = Autopilots(Keys(), UAVParams(), lambda s, r: None, lambda line: None, None, origin)
    ap.add(0)
    gcs = Endpoint(255, 190)
    for req in (gcs.command_long(sysid(0), 1, mav2.MAV_CMD_GET_HOME_POSITION, []),
                gcs.command_long(sysid(0), 1, mav2.MAV_CMD_REQUEST_MESSAGE, [242])):
        ack, home = _replies(ap, 0, [req])
        assert ack.result == mav2.MAV_RESULT_ACCEPTED and home.get_type() == "HOME_POSITION"
        assert (home.latitude, home.longitude, home.altitude) == (-353632610, 1491652300,
                                                                  584000)
    x = np.zeros((1, 16))
    x[0, :3] = [1000.0, 500.0, 120.0]
    x[0, 11] = math.pi / 2  # heading east: the speed along +y
    got: dict = {}
    for k in range(60):
        for _, frames in ap.telemetry(0.1 * k, x, np.array([0]), set(), 0.0):
            for m in gcs.parse(frames)[0]:
                got.setdefault(m.get_type(), []).append(m)
    assert len(got["GLOBAL_POSITION_INT"]) == 24 and len(got["HOME_POSITION"]) == 2
    assert len(got["EXTENDED_SYS_STATE"]) == 6
    g = got["GLOBAL_POSITION_INT"][0]
    lat = math.radians(origin[0])
    e2, a = 6.69437999014e-3, 6378137.0
    m_r = a * (1 - e2) / (1 - e2 * math.sin(lat) ** 2) ** 1.5
    n_r = a / math.sqrt(1 - e2 * math.sin(lat) ** 2)
    assert g.lat / 1e7 == pytest.approx(origin[0] + math.degrees(1000.0 / m_r), abs=1e-6)
    assert g.lat / 1e7 - origin[0] == pytest.approx(0.0090133, abs=1e-6)
    assert g.lon / 1e7 == pytest.approx(origin[1] + math.degrees(500.0 / (n_r * math.cos(lat))),
                                        abs=1e-6)
    assert (g.alt, g.relative_alt) == (704000, 120000)
    assert (g.vx, g.vy, g.vz, g.hdg) == (0, 1250, 0, 9000)
    assert got["EXTENDED_SYS_STATE"][0].landed_state == mav2.MAV_LANDED_STATE_IN_AIR
    (arm,) = _replies(ap, 0, [gcs.command_long(sysid(0), 1, 400, [1])])
    disarm, why = _replies(ap, 0, [gcs.command_long(sysid(0), 1, 400, [0])])
    assert (arm.result, disarm.result) == (mav2.MAV_RESULT_ACCEPTED, mav2.MAV_RESULT_DENIED)
    assert "disarm refused" in why.text


def test_a_bad_geodetic_origin_is_named():
    from swarm_protocol.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=r"dynamics.origin: \[latitude, longitude"):
        load_scenario(scenarios.folder() / "table7_3_uav.toml", ["dynamics.origin=[95, 0, 0]"])


def test_autopilot_with_signing_ignores_unsigned_commands():
    """A keyed autopilot answers a signed COMMAND_LONG and ignores an unsigned one; its
    telemetry is signed (mutation "signing off": the unsigned one is answered)."""
    key = key_from_text("swarm key")
    ap, bad, _ = _autopilots(key)
    assert _acks(ap, 0, [Endpoint(255, 190).command_long(sysid(0), 1, 92, [0])]) == []
    assert bad and "signature" in bad[0][1]
    acks = _acks(ap, 0, [Endpoint(255, 190, key).command_long(sysid(0), 1, 92, [0])])
    assert [a.result for a in acks] == [mav2.MAV_RESULT_ACCEPTED]
    frames = ap.telemetry(0.0, np.zeros((3, 16)), np.array([0, 1, 2]), set(), 0.0)
    msgs, errs = Endpoint(255, 190, key, signed_only=True).parse(frames[0][1])
    assert not errs and {m.get_type() for m in msgs} == set(RATES)


def test_telemetry_rates_and_fields_in_the_ned_frame():
    """10 s of ticks at 10 Hz: HEARTBEAT, SYS_STATUS and EXTENDED_SYS_STATE 1 Hz, ATTITUDE
    and LOCAL_POSITION_NED 10 Hz, GLOBAL_POSITION_INT and VFR_HUD 4 Hz, HOME_POSITION every
    5 s; a UAV at h = 30 m flying +x (north) at trim
    reports z = -30 m, vx = 12.5 m/s, heading 0 deg, a fixed wing."""
    ap, _, _ = _autopilots()
    x = np.zeros((3, 16))
    x[:, 2] = 30.0
    counts: dict = {}
    gcs = Endpoint(255, 190)
    for k in range(100):
        for a, frames in ap.telemetry(0.1 * k, x, np.array([0, 1, 2]), set(), 0.0):
            for m in gcs.parse(frames)[0]:
                counts[(a, m.get_type())] = counts.get((a, m.get_type()), 0) + 1
                last = m
                if m.get_type() == "LOCAL_POSITION_NED":
                    assert (m.z, m.vx, m.vy) == (-30.0, 12.5, 0.0)
                if m.get_type() == "HEARTBEAT":
                    assert m.type == mav2.MAV_TYPE_FIXED_WING and m.get_srcSystem() == a + 1
                if m.get_type() == "VFR_HUD":
                    assert m.heading == 0 and m.alt == 30.0
    assert last is not None
    assert {k: v for k, v in counts.items() if k[0] == 0} == {
        (0, "HEARTBEAT"): 10, (0, "SYS_STATUS"): 10, (0, "EXTENDED_SYS_STATE"): 10,
        (0, "ATTITUDE"): 100, (0, "LOCAL_POSITION_NED"): 100, (0, "GLOBAL_POSITION_INT"): 40,
        (0, "VFR_HUD"): 40, (0, "HOME_POSITION"): 2}


# ---------------------------------------------------------------- the ground station


@pytest.mark.parametrize("params, cmd, line", [
    ([2, 70.0, 1, 0.5, 0, 0, 0], mav2.MAV_CMD_USER_1, "set r=70.0 mu=0.5"),
    ([5, 300.0, 0, 0, 0, 0, 2.0], mav2.MAV_CMD_USER_1, "set repulsion.Cr=300.0 at=+2.0s"),
    ([2, 1, 5.0, 0, 0, 0, 0], mav2.MAV_CMD_USER_2, "pattern double_ring mu=5.0"),
    ([45, 30, 0, 0, 0, 0, 0], mav2.MAV_CMD_USER_3, "orient phi=45.0 theta=30.0"),
    ([0, 0, 0, 0, 0, 0, 0], mav2.MAV_CMD_DO_PAUSE_CONTINUE, "pause"),
    ([1, 0, 0, 0, 0, 0, 0], mav2.MAV_CMD_DO_PAUSE_CONTINUE, "resume"),
])
def test_formation_commands_map_to_console_lines(params, cmd, line):
    m = mav2.MAVLink_command_long_message(251, 1, cmd, 0, *params)
    assert formation_line(m) == line


@pytest.mark.parametrize("params, cmd, word", [
    ([99, 1, 0, 0, 0, 0, 0], mav2.MAV_CMD_USER_1, "param1: 99"),
    ([0, 0, 0, 0, 0, 0, 0], mav2.MAV_CMD_USER_1, "no \\(code, value\\)"),
    ([2, float("nan"), 0, 0, 0, 0, 0], mav2.MAV_CMD_USER_1, "param2: nan"),
    ([13, 0, 0, 0, 0, 0, 0], mav2.MAV_CMD_USER_2, "pattern number"),
    ([2, 1, 0, 0, 0, 0, -1], mav2.MAV_CMD_USER_1, "param7"),
    ([0.5, 0, 0, 0, 0, 0, 0], mav2.MAV_CMD_DO_PAUSE_CONTINUE, "0 or 1"),
    ([0, 0, 0, 0, 0, 0, 0], mav2.MAV_CMD_NAV_TAKEOFF, "not a formation command"),
])
def test_a_bad_formation_command_names_its_param(params, cmd, word):
    with pytest.raises(MavlinkError, match=word):
        formation_line(mav2.MAVLink_command_long_message(251, 1, cmd, 0, *params))


def test_bridge_urls():
    assert parse_url("udpout:127.0.0.1:14550") == ("udpout", "127.0.0.1", 14550)
    assert parse_url("udpin:0.0.0.0:14551") == ("udpin", "0.0.0.0", 14551)
    for bad in ("udp:1.2.3.4:5", "udpout:127.0.0.1", "udpout:host:99999", "tcp:x:1"):
        with pytest.raises(ParameterError, match="--mavlink"):
            parse_url(bad)


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_bridge_relays_both_ways_on_real_udp_and_drops_bad_frames():
    """The bridge on a real UDP socket (udpin) and the in-memory bus: a UAV's frames go out
    as they are; a client's setpoint for that UAV comes onto its down key, byte for byte;
    one for an unknown system, and garbage, are dropped with one line each."""
    hub = MemoryBus()
    keys = Keys()
    station = Station(hub.peer())
    port = _udp_port()
    logs: list[str] = []
    bridge = Bridge(hub.peer(), station, BridgeConfig(f"udpin:127.0.0.1:{port}"), logs.append)
    world = hub.peer()
    down = Inbox()
    world.subscribe(keys.mavlink("*", "down"), down)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(5.0)
    try:
        gcs = Endpoint(255, 190)
        client.sendto(gcs.heartbeat("formation", vehicle=False), ("127.0.0.1", port))
        hb = Endpoint(3, AUTOPILOT).heartbeat("formation")
        end = time.monotonic() + 5.0
        while bridge.peer is None and time.monotonic() < end:
            time.sleep(0.01)
        world.put(keys.mavlink(3, "up"), hb)
        got = b""
        while got != hb:
            got = client.recvfrom(4096)[0]
            if got != hb:  # the swarm's own heartbeat may come first
                assert Endpoint(255, 190).parse(got)[0][0].get_srcSystem() == 251
        sp = gcs.setpoint(0.0, 3, [1.0, 1.0, 0.0, 0.7])
        client.sendto(sp, ("127.0.0.1", port))
        item = down.get(5.0)
        assert item == (keys.mavlink(3, "down"), sp)
        client.sendto(gcs.setpoint(0.0, 9, [1.0, 1.0, 0.0, 0.7]), ("127.0.0.1", port))
        client.sendto(b"\xfd\x05garbage", ("127.0.0.1", port))
        end = time.monotonic() + 5.0
        while len(logs) < 3 and time.monotonic() < end:
            time.sleep(0.01)
        assert down.get(0.2) is None
        assert any("target_system: 9: no such UAV" in s for s in logs), logs
        assert sum(bridge.bad.values()) == 2 and len(bridge.bad) == 1
    finally:
        client.close()
        bridge.close()
        station.close()


def _bridge_on(url, key=None):
    hub = MemoryBus()
    station = Station(hub.peer())
    logs: list[str] = []
    events = Inbox()
    hub.peer().subscribe(Keys().event, events)
    bridge = Bridge(hub.peer(), station, BridgeConfig(url, key), logs.append)
    down = Inbox()
    hub.peer().subscribe(Keys().mavlink("*", "down"), down)
    bridge.uavs.add(3)  # UAV 3 heard
    return bridge, station, logs, events, down


def _attack(sock, to, gcs_ep):
    """A setpoint for UAV 3 and a pause of the swarm: what a stranger would send."""
    sock.sendto(gcs_ep.setpoint(0.0, 3, [0.0, 9.0, 0.0, 0.0]), to)
    sock.sendto(gcs_ep.command_long(SWARM_SYSID, 1, mav2.MAV_CMD_DO_PAUSE_CONTINUE, [0]), to)


def _answers(sock, timeout=1.0, want=None):
    """The COMMAND_ACK results the bridge sent this socket within ``timeout`` (or until
    ``want`` is among them)."""
    sock.settimeout(0.1)
    out, end = [], time.monotonic() + timeout
    while time.monotonic() < end and want not in out:
        try:
            data = sock.recv(4096)
        except TimeoutError:
            continue
        out += [m.result for m in Endpoint(255, 190).parse(data)[0]
                if m.get_type() == "COMMAND_ACK"]
    return out


@pytest.mark.parametrize("mode", ["udpin", "udpout"])
def test_the_bridge_takes_commands_only_from_its_ground_station(mode):
    """From an unrelated socket on this machine a stranger sends UAV 3 a setpoint and the
    swarm a pause: both are dropped unread (no down frame, no ACK), counted, with one line
    and one `mavlink_refused` event for that sender however many it sends. The positive
    control: the same two frames from the configured ground station (udpout: the HOST:PORT
    sent to; udpin: the first MAVLink peer) are taken: the setpoint comes onto UAV 3's down
    key and the pause is answered IN_PROGRESS. The socket is bound to 127.0.0.1. Checked
    against the mutation "bridge filter off" (the sender test in Bridge._in removed): the
    stranger's setpoint reaches the down key and the test fails."""
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    stranger.bind(("127.0.0.1", 0))
    port = gcs.getsockname()[1] if mode == "udpout" else _udp_port()
    bridge, station, logs, events, down = _bridge_on(f"{mode}:127.0.0.1:{port}")
    ep = Endpoint(255, 190)
    to = ("127.0.0.1", port) if mode == "udpin" else bridge.sock.getsockname()
    try:
        assert bridge.sock.getsockname()[0] == "127.0.0.1"
        if mode == "udpin":  # the ground station speaks first
            gcs.sendto(ep.heartbeat("formation", vehicle=False), to)
            end = time.monotonic() + 5.0
            while bridge.gcs is None and time.monotonic() < end:
                time.sleep(0.01)
        for _ in range(3):
            _attack(stranger, to, ep)
        assert _answers(stranger) == [] and down.get(0.3) is None
        assert bridge.refused[f"127.0.0.1:{stranger.getsockname()[1]}"] == 6
        refused = [e for _, p in events.drain() if (e := decode(p)).kind == "mavlink_refused"]
        assert len(refused) == 1 and str(stranger.getsockname()[1]) in refused[0].text
        assert sum("refused MAVLink from" in s for s in logs) == 1
        _attack(gcs, to, ep)  # the positive control
        assert down.get(5.0)[0] == Keys().mavlink(3, "down")
        assert mav2.MAV_RESULT_IN_PROGRESS in _answers(gcs, 5.0, mav2.MAV_RESULT_IN_PROGRESS)
    finally:
        gcs.close()
        stranger.close()
        bridge.close()
        station.close()


def test_with_signing_the_bridge_takes_any_peer_that_signs():
    """With a signing key the bridge takes a signed frame from any peer (answers go to the
    last one heard) and refuses an unsigned one from a second peer (mutation: signing off
    lets the unsigned setpoint through: checked with the bridge parsing unsigned frames,
    signed_only=False)."""
    key = b"k" * 32
    port = _udp_port()
    bridge, station, _, _, down = _bridge_on(f"udpin:127.0.0.1:{port}", key)
    signer, other, plain = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3))
    to = ("127.0.0.1", port)
    try:
        signer.sendto(Endpoint(255, 190, key).setpoint(0.0, 3, [1.0, 0, 0, 0]), to)
        assert down.get(5.0) is not None
        plain.sendto(Endpoint(255, 190).setpoint(0.0, 3, [9.0, 0, 0, 0]), to)
        other.sendto(Endpoint(254, 190, key).setpoint(0.0, 3, [2.0, 0, 0, 0]), to)
        assert down.get(5.0) is not None  # the second signer's
        assert down.get(0.3) is None  # not the unsigned one
        assert sum(bridge.refused.values()) == 1
    finally:
        for s in (signer, other, plain):
            s.close()
        bridge.close()
        station.close()


# ---------------------------------------------------------------- the whole swarm


def test_uav_guidance_over_mavlink_equals_the_batch_run_exactly():
    """Table 7.3's three UAVs for 60 s through the distributed runtime (in-memory bus,
    lockstep): each agent's guidance goes to its autopilot as a MAVLink 2 frame; the batch
    run flies the same float32 setpoints, so the runs agree bit for bit (0 relative)."""
    over = ["t_end=60.0", "schedule=[]"]
    got, world = in_memory("table7_3_uav", over)
    ref = batch_json("table7_3_uav", over)
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) == 0.0
    assert got["runtime"]["bad_messages"] == 0 and got["runtime"]["commands_received"] > 1500
    assert sorted(world.autopilots.vehicles) == [0, 1, 2]  # every UAV had its autopilot


def test_an_independent_mavlink_client_watches_and_flies_the_uavs(tmp_path):
    """`swarm up` on Table 7.3's UAVs (lockstep, real processes, a real zenoh router) with the
    bridge sending to 127.0.0.1:PORT, where an independent pymavlink client in its own
    process listens (tests/mav_client.py). It sees three UAV systems with HEARTBEAT
    (ArduPlane) and LOCAL_POSITION_NED; it sends UAV 2 a SET_POSITION_TARGET_LOCAL_NED (east
    at 14 m/s) and 30 sim seconds later that UAV flies it (0.1 m/s) in mode GUIDED; a
    COMMAND_LONG back to formation guidance is ACCEPTED at the first attempt and the mode is
    AUTO again; a stranger's socket on this machine sending the bridge a pause and a
    setpoint for UAV 3 is refused (no order, UAV 3 never GUIDED, one line: checked against
    the bridge filter off, which puts UAV 3 in GUIDED); an unsupported command gets
    UNSUPPORTED; the swarm's formation commands are answered IN_PROGRESS then DENIED (Table
    7.3's parameters fail Eq. 5.26: the pre-flight check's reason comes as a STATUSTEXT) or
    ACCEPTED (pause, resume); UAV 3's parameters are listed (three, each with its index),
    one is set, its AUTOPILOT_VERSION comes on request; a malformed frame is dropped and the
    link goes on. Meanwhile `swarm gs exec` flies UAV 0 from the console: a setpoint (GUIDED
    seen in its HEARTBEAT), `guidance 0 off` (CRUISE, COMMAND_ACK ACCEPTED), `status`
    showing the mode, `guidance 0` back to formation; an unknown UAV is refused."""
    port = _udp_port()
    out = tmp_path / "client.json"
    client = subprocess.Popen([sys.executable, str(HERE / "mav_client.py"), str(port),
                               str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True, cwd=HERE.parent)
    endpoint = free_endpoint()
    console: dict = {}

    def from_the_console(procs):  # the console's own MAVLink commands, on UAV 0 (system 1)
        def go():
            console["out"] = subprocess.run(
                [sys.executable, "-m", "swarm", "gs", "exec", "setpoint 0 vx=10 vy=0",
                 "guidance 0 off", "status", "guidance 0", "setpoint 7 vx=1 vy=1",
                 "--connect", endpoint, *gs_auth(procs.run_dir.parent)],
                capture_output=True, text=True, timeout=120)

        threading.Thread(target=go, daemon=True).start()
        threading.Thread(target=_stranger, args=(procs.run_dir / "bridge.log", console),
                         daemon=True).start()

    try:
        got = up_scenario("table7_3_uav", ["t_end=400.0", "schedule=[]"], tmp_path / "run",
                          connect=endpoint, mavlink=f"udpout:127.0.0.1:{port}",
                          on_start=from_the_console)
        client.wait(60.0)
    finally:
        if client.poll() is None:
            client.kill()
    log = client.stdout.read()
    assert client.returncode == 0, log
    seen = json.loads(out.read_text())
    assert seen["three_uavs"] and seen["heartbeat_type"] == mav2.MAV_TYPE_FIXED_WING
    for s in ("1", "2", "3"):
        assert {"HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE", "VFR_HUD", "SYS_STATUS",
                "GLOBAL_POSITION_INT", "HOME_POSITION", "EXTENDED_SYS_STATE"
                } <= set(seen["systems"][s])
    vx, vy = seen["followed"]
    assert abs(vx) < 0.1 and abs(vy - 14.0) < 0.1
    assert seen["guided_heartbeat"] and seen["formation_heartbeat"]
    assert seen["guidance_ack"] == [[["ack", mav2.MAV_RESULT_ACCEPTED]], 1]
    assert seen["unsupported_ack"][0] == [["ack", mav2.MAV_RESULT_UNSUPPORTED]]
    acks = [r for r in seen["set_r"][0] if r[0] == "ack"]
    texts = [r[1] for r in seen["set_r"][0] if r[0] == "text"]
    assert acks == [["ack", mav2.MAV_RESULT_IN_PROGRESS], ["ack", mav2.MAV_RESULT_DENIED]]
    assert texts and "Eq. 5.26" in texts[0]
    assert seen["set_bad_code"][0][-1] == ["ack", mav2.MAV_RESULT_DENIED]
    assert "param1: 99" in seen["set_bad_code"][0][0][1]
    for k in ("pause", "resume"):
        assert seen[k][0][-1] == ["ack", mav2.MAV_RESULT_ACCEPTED], seen[k]
    assert seen["standing"] == 0.0
    assert seen["params"] == {"AIRSPEED_CRUISE": [12.5, 0, 7], "AIRSPEED_MAX": [15.0, 1, 7],
                              "AIRSPEED_MIN": [11.0, 2, 7], "GUID_TIMEOUT": [3.0, 3, 7],
                              "SYSID_THISMAV": [3.0, 4, 7], "TECS_CLMB_MAX": [1.25, 5, 7],
                              "TECS_SINK_MAX": [0.375, 6, 7]}
    assert seen["param_set"] == 13.0
    assert seen["autopilot_version"][0] == 3
    assert seen["autopilot_version"][1] & mav2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    assert seen["after_garbage"]
    assert [o["action"] for o in got["runtime"]["orders"]] == ["pause", "resume"]
    bridge_log = (tmp_path / "run" / "bridge.log").read_text()
    assert "dropped a bad MAVLink frame" in bridge_log and "Traceback" not in bridge_log
    r = console["out"]
    assert r.returncode == 1, r.stdout  # the last command names a UAV that is not there
    assert "UAV 0 (system 1) GUIDED: flying vx=10 vy=0" in r.stdout
    assert ("guidance 0 off: UAV 0 answered MAV_RESULT_ACCEPTED (attempt 1); HEARTBEAT: HOLD"
            in r.stdout)
    assert "guidance 0: UAV 0 answered MAV_RESULT_ACCEPTED" in r.stdout
    assert "no live UAV with agent id 7" in r.stdout
    row = next(line for line in r.stdout.splitlines() if line.strip().startswith("0 "))
    assert row.rstrip().endswith("hold"), r.stdout  # status: UAV 0's MAVLink mode
    world_log = (tmp_path / "run" / "world.log").read_text()
    assert "UAV 2: GUIDED" in world_log and "UAV 2: GUIDED -> FORMATION" in world_log
    # the stranger's pause and setpoint were dropped: no third order, UAV 3 never GUIDED
    assert console["stranger"] == 11 and "UAV 3: GUIDED" not in world_log
    assert bridge_log.count("refused MAVLink from") == 1


def _stranger(bridge_log: Path, out: dict) -> None:
    """Another socket on this machine sends the bridge (its port read from its log) a
    pause of the swarm and a setpoint for UAV 3, five times each, then a resume."""
    end = time.monotonic() + 60.0
    while time.monotonic() < end:
        text = bridge_log.read_text() if bridge_log.exists() else ""
        if "this end " in text:
            host, port = text.split("this end ", 1)[1].split(")", 1)[0].rsplit(":", 1)
            break
        time.sleep(0.1)
    else:
        return
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        ep = Endpoint(255, 190)
        for _ in range(5):
            _attack(s, (host, int(port)), ep)
            time.sleep(0.2)
        s.sendto(ep.command_long(SWARM_SYSID, 1, mav2.MAV_CMD_DO_PAUSE_CONTINUE, [1]),
                 (host, int(port)))  # and a resume (a paused lockstep run waits for one)
    out["stranger"] = 11


def test_a_signed_swarm_answers_only_signed_commands(tmp_path):
    """Table 7.3's UAVs with MAVLink 2 signing (the world keyed, in-memory bus, lockstep):
    a console holding the key sends `guidance 0 off` and gets COMMAND_ACK ACCEPTED and
    HOLD; one without the key gets no answer after its retries (its frames are counted as
    bad, not acted on); every telemetry frame is signed. A key file that is not there is
    one line naming --mavlink-key. Checked against the mutation "signing off" (unsigned
    frames allowed): the stranger's command is answered and the test fails."""
    import threading as th

    from agent.process import AgentConfig
    from agent.process import run as run_agent
    from swarm_protocol.mavlink import Retry, key_file
    from tests.runtime_util import scenario
    from world.process import WorldConfig
    from world.process import run as run_world

    secret = tmp_path / "key"
    secret.write_text("a passphrase for this swarm\n")
    key = key_file(str(secret))
    with pytest.raises(ParameterError, match="--mavlink-key: .*nope"):
        key_file(str(tmp_path / "nope"))
    hub = MemoryBus()
    sc = scenario("table7_3_uav", ["t_end=120.0", "schedule=[]"])
    for i in range(3):
        th.Thread(target=run_agent, daemon=True,
                  args=(AgentConfig(requested_id=i, quiet=True), hub.peer())).start()
    out: dict = {}
    world = th.Thread(target=lambda: out.setdefault("world", run_world(
        WorldConfig(sc, quiet=True, mavlink_key=key), hub.peer())), daemon=True)
    world.start()
    frames = Inbox()
    hub.peer().subscribe(Keys().mavlink("*", "up"), frames)
    keyed = Station(hub.peer(), mavlink_key=key, retry=Retry(0.5, 3))
    stranger = Station(hub.peer(), retry=Retry(0.3, 3))
    try:
        keyed.wait_world(60.0)
        out["keyed"] = keyed.run("guidance 0 off")
        out["stranger"] = stranger.run("guidance 1 off")
    finally:
        keyed.close()
        stranger.close()
    world.join(120.0)
    assert out["keyed"].ok and "ACCEPTED (attempt 1); HEARTBEAT: HOLD" in out["keyed"].text
    assert not out["stranger"].ok and "no COMMAND_ACK from UAV 1 after 3 attempts" in \
        out["stranger"].text
    _, w = out["world"]
    assert w.ctx.bad_counts["mavlink/2"] == 3  # the stranger's three copies, each refused
    assert w.autopilots.vehicles[1].mode == "formation"
    check = Endpoint(255, 190, key, signed_only=True)
    items = frames.drain()
    assert len(items) > 100
    assert all(not check.parse(p)[1] for _, p in items)  # every one signed with the key
