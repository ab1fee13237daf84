"""Guided flight's vertical part (issue 33): a ground station's altitude, in a
SET_POSITION_TARGET_LOCAL_NED's z, a SET_POSITION_TARGET_GLOBAL_INT's alt, a fly-to's or a
DO_CHANGE_ALTITUDE's, and a velocity setpoint's climb rate, flown by the autopilot's
altitude loop (world.autopilot: theta_d = climb / u0 + K_H (h_ref - h) within +-PITCH_MAX)
through the airframe of Eqs. 7.1-7.12, integrated as the world integrates it (the compiled
RK4 hold, the pitch reference its third input column); AUTO stays the thesis's level flight,
bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav2

from swarm_protocol.keys import Keys
from swarm_protocol.mavlink import POSITION_XY, POSITION_XYZ, VELOCITY, Endpoint, geodetic, sysid
from world.autopilot import CLIMB_MAX, PITCH_MAX, Autopilots
from world.core.dynamics import MODELS, uav_velocity
from world.core.uav import UAVParams

UAV = MODELS["uav"]
PARAMS = UAVParams()
_VZ_FREE = mav2.POSITION_TARGET_TYPEMASK_VZ_IGNORE


def _autopilots():
    bad, log = [], []
    ap = Autopilots(Keys(), PARAMS, lambda s, r: bad.append((s, str(r))), log.append)
    for a in range(3):
        ap.add(a)
    return ap, bad, log


def _down(ap, a, frame, x):
    """frame to vehicle a, flying state x (N, 16): the replies, parsed."""
    pos, vel = UAV.positions(x)[a], uav_velocity(x)[a]
    return Endpoint(255, 190).parse(b"".join(ap.on_down(a, frame, pos, vel)))[0]


def _fly(ap, x, t0, seconds, autopilots=True, auto_speed=12.5):
    """x flown for ``seconds`` [s sim] from t0 as the world flies it: at each 0.1 s control
    tick the autopilots' setpoints and pitch references (``autopilots`` False: their pitch
    dropped, the mutation), then ten 10 ms RK4 steps; the heights and climb rates (ticks,
    N) and the pitch references flown."""
    ids = np.arange(x.shape[0])
    guidance = np.tile([auto_speed, 0.0], (x.shape[0], 1))  # AUTO's: level, straight on
    h, climb, pitch = [], [], []
    for k in range(round(seconds / 0.1)):
        t = t0 + 0.1 * k
        ap.expire(t)
        u = ap.inputs(ids, UAV.positions(x), guidance)
        held = u if ap.pitch is None or not autopilots else np.column_stack([u, ap.pitch])
        pitch.append(np.zeros(x.shape[0]) if held.shape[1] == 2 else held[:, 2])
        x = UAV.hold(t, x, held, PARAMS.vector(), 0.01, 10)
        h.append(x[:, 2].copy())
        climb.append(uav_velocity(x)[:, 2])
    return x, np.array(h), np.array(climb), np.array(pitch)


def _start():
    return UAV.make_state(np.array([[0.0, 0.0, 0.0], [0.0, 300.0, 0.0], [0.0, 600.0, 0.0]]),
                          np.tile([1.0, 0.0, 0.0], (3, 1)))


def test_an_altitude_target_is_flown_within_the_climb_limit_and_auto_stays_level():
    """UAV 1: a SET_POSITION_TARGET_GLOBAL_INT 30 m above home (alt AMSL, MAV_FRAME_GLOBAL_INT)
    at a point 3 km ahead: at 60 s within 0.3 m of 30 m, never above 30.5 m, its climb
    rate within CLIMB_MAX (1.25 m/s: 0.1 rad of pitch at 12.5 m/s) to 5 %, the pitch
    reference within PITCH_MAX. UAV 2: a velocity setpoint climbing at 1 m/s (vz = -1,
    GUID_TIMEOUT 0): 60 m at 60 s to 1.5 m. UAV 3 in AUTO: bit for bit the two-column hold
    (the thesis's theta_d = 0). Mutation: the pitch references dropped, UAV 1 stays below
    1 m and the test fails."""
    ap, bad, _ = _autopilots()
    gcs = Endpoint(255, 190)
    x = _start()
    lat, lon, _ = geodetic(ap.origin, (3000.0, 0.0, 0.0))
    _down(ap, 0, gcs.pack(gcs.mav.set_position_target_global_int_encode(
        0, sysid(0), 1, mav2.MAV_FRAME_GLOBAL_INT, POSITION_XYZ,
        round(lat * 1e7), round(lon * 1e7), ap.origin[2] + 30.0, 0, 0, 0, 0, 0, 0, 0, 0)), x)
    _down(ap, 1, gcs.pack(gcs.mav.param_set_encode(sysid(1), 1, b"GUID_TIMEOUT", 0.0,
                                                   mav2.MAV_PARAM_TYPE_REAL32)), x)
    _down(ap, 1, gcs.setpoint(0.0, sysid(1), [12.5, 0.0, -1.0, 0.0], VELOCITY), x)
    assert [v.mode for v in ap.vehicles.values()] == ["guided", "guided", "formation"]
    end, h, climb, pitch = _fly(ap, x, 0.0, 60.0)
    assert h[-1, 0] == pytest.approx(30.0, abs=0.3) and h[:, 0].max() < 30.5
    assert np.abs(climb[:, 0]).max() < 1.05 * CLIMB_MAX
    assert np.abs(pitch).max() <= PITCH_MAX
    assert h[-1, 1] == pytest.approx(60.0, abs=1.5)
    alone = UAV.make_state(np.array([[0.0, 600.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    for k in range(600):
        alone = UAV.hold(0.1 * k, alone, np.array([[12.5, 0.0]]), PARAMS.vector(), 0.01, 10)
    np.testing.assert_array_equal(end[2], alone[0])
    assert not bad
    ap2, _, _ = _autopilots()  # the mutation: as if the world dropped the pitch column
    _down(ap2, 0, gcs.pack(gcs.mav.set_position_target_global_int_encode(
        0, sysid(0), 1, mav2.MAV_FRAME_GLOBAL_INT, POSITION_XYZ,
        round(lat * 1e7), round(lon * 1e7), ap.origin[2] + 30.0, 0, 0, 0, 0, 0, 0, 0, 0)), x)
    _, h_off, _, _ = _fly(ap2, x, 0.0, 60.0, autopilots=False)
    assert abs(h_off[-1, 0]) < 1.0  # the probe reaches its target only through the loop


def test_every_way_a_ground_station_gives_an_altitude_lands_on_the_same_target():
    """The same point 40 m above home as a LOCAL_NED z = -40, a GLOBAL_INT in the relative
    frame (alt 40) and in the AMSL frame (alt home + 40), a DO_REPOSITION (MAVProxy's
    `guided LAT LON 40`), then DO_CHANGE_ALTITUDE to 20 m; a type mask ignoring z holds
    the target in force; CRUISE holds the altitude it has; AUTO rejects DO_CHANGE_ALTITUDE
    (TEMPORARILY_REJECTED). Bad frames and coordinates are refused, named, nothing moved."""
    ap, bad, _ = _autopilots()
    gcs = Endpoint(255, 190)
    x = _start()
    lat, lon, _ = geodetic(ap.origin, (2000.0, 100.0, 0.0))
    la, lo = round(lat * 1e7), round(lon * 1e7)
    pos_z = POSITION_XYZ
    frames = [
        gcs.setpoint(0.0, sysid(0), [0, 0, 0, 0], pos_z, pos=[2000.0, 100.0, -40.0]),
        gcs.pack(gcs.mav.set_position_target_global_int_encode(
            0, sysid(1), 1, mav2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, pos_z, la, lo, 40.0,
            0, 0, 0, 0, 0, 0, 0, 0)),
        gcs.pack(gcs.mav.set_position_target_global_int_encode(
            0, sysid(2), 1, mav2.MAV_FRAME_GLOBAL_INT, pos_z, la, lo, ap.origin[2] + 40.0,
            0, 0, 0, 0, 0, 0, 0, 0))]
    for a, f in enumerate(frames):
        _down(ap, a, f, x)
    targets = [(v.alt, v.override.x, v.override.y) for v in ap.vehicles.values()]
    for t in targets[1:]:
        assert t == pytest.approx(targets[0], abs=0.01)
    (ack,) = _down(ap, 0, gcs.pack(gcs.mav.command_int_encode(
        sysid(0), 1, mav2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav2.MAV_CMD_DO_REPOSITION, 0, 0,
        -1, 1, 0, 0, la, lo, 40.0)), x)
    assert ack.result == mav2.MAV_RESULT_ACCEPTED and ap.vehicles[0].alt == 40.0
    (ack,) = _down(ap, 0, gcs.pack(gcs.mav.command_long_encode(
        sysid(0), 1, mav2.MAV_CMD_DO_CHANGE_ALTITUDE, 0, 20.0,
        mav2.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0, 0, 0, 0, 0)), x)
    assert ack.result == mav2.MAV_RESULT_ACCEPTED and ap.vehicles[0].alt == 20.0
    _down(ap, 0, gcs.setpoint(0.0, sysid(0), [0, 0, 0, 0], POSITION_XY, pos=[0, 900, 0]), x)
    assert ap.vehicles[0].alt == 20.0  # z ignored: the target in force
    ap.add(3)
    x4 = np.vstack([x, UAV.make_state(np.array([[0.0, 900.0, 12.0]]), np.array([[1.0, 0, 0]]))])
    (ack,) = _down(ap, 3, gcs.pack(gcs.mav.command_long_encode(
        sysid(3), 1, mav2.MAV_CMD_DO_CHANGE_ALTITUDE, 0, 20.0,
        mav2.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0, 0, 0, 0, 0)), x4)
    assert ack.result == mav2.MAV_RESULT_TEMPORARILY_REJECTED
    (ack,) = _down(ap, 3, gcs.pack(gcs.mav.command_long_encode(
        sysid(3), 1, mav2.MAV_CMD_NAV_GUIDED_ENABLE, 0, 0, 0, 0, 0, 0, 0, 0)), x4)  # CRUISE
    assert ack.result == mav2.MAV_RESULT_ACCEPTED and ap.vehicles[3].mode == "hold"
    ap.inputs(np.arange(4), UAV.positions(x4), np.zeros((4, 2)))
    assert ap.vehicles[3].alt == 12.0 and ap.pitch[3] == 0.0  # held where it is
    assert not bad
    for frame, word in (
            (gcs.pack(gcs.mav.set_position_target_global_int_encode(
                0, sysid(1), 1, mav2.MAV_FRAME_LOCAL_NED, pos_z, la, lo, 40.0,
                0, 0, 0, 0, 0, 0, 0, 0)), "coordinate_frame: 1; a global frame"),
            (gcs.pack(gcs.mav.set_position_target_global_int_encode(
                0, sysid(1), 1, mav2.MAV_FRAME_GLOBAL_INT, pos_z, 95 * 10**7, lo, 40.0,
                0, 0, 0, 0, 0, 0, 0, 0)), "lat_int, lon_int: (950000000"),
            (gcs.setpoint(0.0, sysid(1), [0, 0, 0, 0], pos_z, pos=[0, 0, math.nan]),
             "z: nan is not finite"),
            (gcs.setpoint(0.0, sysid(1), [12.5, 0, math.inf, 0], VELOCITY & ~_VZ_FREE),
             "vz: inf is not finite")):
        (text,) = _down(ap, 1, frame, x)
        assert text.get_type() == "STATUSTEXT" and "setpoint refused" in text.text
        assert word in bad[-1][1], bad[-1]
    assert ap.vehicles[1].alt == pytest.approx(40.0, abs=0.01)  # the refused moved nothing


def _dive_test(ap, x):
    """UAV 1 flying AUTO at V_max (15 m/s) is sent 60 m down and toward a point at
    AIRSPEED_CRUISE 11 m/s (its slowest), UAV 2 set to CRUISE then DO_CHANGE_SPEED 11,
    UAV 3 flying on in AUTO: 240 s of flight; the largest pitch, the speeds reached and the
    heights."""
    gcs = Endpoint(255, 190)
    _down(ap, 0, gcs.pack(gcs.mav.param_set_encode(sysid(0), 1, b"AIRSPEED_CRUISE", 11.0,
                                                   mav2.MAV_PARAM_TYPE_REAL32)), x)
    _down(ap, 0, gcs.setpoint(0.0, sysid(0), [0, 0, 0, 0], POSITION_XYZ,
                              pos=[3000.0, 0.0, 60.0]), x)
    for cmd, p in ((mav2.MAV_CMD_NAV_GUIDED_ENABLE, [0.0]),
                   (mav2.MAV_CMD_DO_CHANGE_SPEED, [0.0, 11.0])):
        (ack,) = _down(ap, 1, gcs.command_long(sysid(1), 1, cmd, p), x)
        assert ack.result == mav2.MAV_RESULT_ACCEPTED, (cmd, ack)
    end, h, _, _ = _fly(ap, x, 0.0, 240.0, auto_speed=15.0)
    speed = np.hypot(*uav_velocity(end)[:, :2].T)
    return np.abs(end[:, 6]).max(), speed, h


def test_guided_and_cruise_stay_within_the_airframe_from_its_fastest_to_its_slowest():
    """From AUTO at 15 m/s (V_max), GUIDED toward a point 60 m below at 11 m/s (AIRSPEED_MIN)
    and CRUISE slowed to 11 m/s: both end at 11 m/s to 0.1, level within 0.05 rad, UAV 1
    60 m down to 1 m (the altitude loop's integral takes the level pitch off trim speed).
    The protection's control: with the speed demand unslewed and the sink pitch at
    -PITCH_MAX (ACCEL_MAX and PITCH_MIN opened), the same flight saturates the thrust
    and the servo dives (both beyond 30 m/s): the limits keep the airframe flying."""
    import world.autopilot as autopilot

    fast = UAV.make_state(np.array([[0.0, 0.0, 0.0], [0.0, 300.0, 0.0], [0.0, 600.0, 0.0]]),
                          np.tile([15.0, 0.0, 0.0], (3, 1)))
    for k in range(300):  # AUTO at 15 m/s, settled
        fast = UAV.hold(0.1 * k, fast, np.tile([15.0, 0.0], (3, 1)), PARAMS.vector(), 0.01, 10)
    fast[:, 2] = 0.0
    ap, bad, _ = _autopilots()
    pitch, speed, h = _dive_test(ap, fast)
    assert pitch < 0.05 and speed == pytest.approx([11.0, 11.0, 15.0], abs=0.1), (pitch, speed)
    assert h[-1, 0] == pytest.approx(-60.0, abs=1.0) and not bad
    opened = {"ACCEL_MAX": 1e9, "PITCH_MIN": -PITCH_MAX}
    saved = {k: getattr(autopilot, k) for k in opened}
    try:
        for k, value in opened.items():
            setattr(autopilot, k, value)
        pitch, speed, _ = _dive_test(_autopilots()[0], fast)
    finally:
        for k, value in saved.items():
            setattr(autopilot, k, value)
    assert speed[:2].min() > 30.0, (pitch, speed)


def test_a_uav_without_a_command_yet_flies_trim_on_its_heading_not_the_zero_command():
    """A realtime start: until its companion computer's first command the world's rows
    for a UAV hold zeros, which for a fixed wing is a speed demand of 0 m/s (its servo
    saturates and dives: seen from 12.5 m/s to 42 m/s in a realtime run of Table 7.3). The
    command path flies it at trim speed on its heading, as in failsafe, uncounted; a UAV
    with a command, or one in GUIDED, keeps its row. The mutation (no such rows) fails the
    first assertion."""
    from world.runtime.commands import Commands
    from world.runtime.stats import Stats

    ap, _, _ = _autopilots()
    stats = Stats()
    c = Commands(None, None, None, None, stats, None, ap, vehicle=UAV, model_params=PARAMS,
                 n_input=2, period=0.1, command_timeout=0.5)
    x = _start()
    x[:, 11] = [0.3, -0.2, 1.0]  # their headings
    c.cmd_at[1] = 0.0  # UAV 2 has its command
    ap.vehicles[2].mode = "guided"  # UAV 3 is the ground station's
    u = np.array([[0.0, 0.0], [12.0, 0.1], [14.0, 0.5]])
    out = c.fly_failsafe(0.0, x, u, np.arange(3), {}, math.inf)
    np.testing.assert_array_equal(out, [[12.5, 0.3], [12.0, 0.1], [14.0, 0.5]])
    assert stats.failsafe == 0
