"""MAVSDK (the ``mavsdk`` wheel: the native MAVSDK library in-process) as a ground station,
in its own process: ``python tests/mavsdk_client.py PORT``.

It listens on udpin://127.0.0.1:PORT (where the bridge's udpout sends), waits for the three
UAVs, reads UAV 2's telemetry through MAVSDK's telemetry plugin (position, attitude, flight
mode, armed, in air) and its autopilot type, reads and sets its GUID_TIMEOUT through
MAVSDK's parameter plugin, then starts MAVSDK's offboard mode on it with a velocity setpoint
(east at 13 m/s, climbing at 1 m/s), sent again every 0.5 s (MAVSDK 4 does not take
ArduPlane's GUIDED for offboard: its own 20 Hz stream stops 3 s after each setpoint),
sampling the telemetry each second. Each observation is a JSON line on standard output;
the process runs until it is killed.
"""

from __future__ import annotations

import json
import math
import sys
import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import Telemetry

TIMEOUT = 60.0  # [s wall] for each wait
#: the offboard setpoint: north, east, down [m/s], yaw [deg]
SETPOINT = (0.0, 13.0, -1.0, 90.0)
GUID_TIMEOUT = 30.0  # [s sim] set on the vehicle: above the setpoints' period in sim time
#: (0.5 s wall: 10 s sim at the test's --speed 20)


def say(**kw) -> None:
    print(json.dumps(kw), flush=True)


def sample(tel: Telemetry) -> dict:
    p, a = tel.position(), tel.attitude_euler()
    return {"lat": p.latitude_deg, "lon": p.longitude_deg, "alt": p.absolute_altitude_m,
            "rel_alt": p.relative_altitude_m, "roll": a.roll_deg, "pitch": a.pitch_deg,
            "yaw": a.yaw_deg, "mode": tel.flight_mode().name, "armed": tel.armed(),
            "in_air": tel.in_air()}


def main(port: int) -> int:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    with Mavsdk(cfg) as m:
        say(version=m.version(), connection=int(m.add_any_connection(
            f"udpin://127.0.0.1:{port}")))
        end = time.monotonic() + TIMEOUT
        uavs = []
        while time.monotonic() < end and len(uavs) < 3:
            uavs = [s for s in m.get_systems() if s.has_autopilot()
                    and 1 <= s.get_system_id() <= 250]
            time.sleep(0.2)
        say(systems=sorted(s.get_system_id() for s in uavs))
        s = next(s for s in uavs if s.get_system_id() == 2)
        tel = Telemetry(s)
        while time.monotonic() < end and not (
                math.isfinite(tel.position().latitude_deg) and tel.position().latitude_deg):
            time.sleep(0.2)
        time.sleep(2.0)  # a few heartbeats: the autopilot type and the mode
        say(autopilot=s.autopilot_type().name, vehicle=s.vehicle_type().name,
            before=sample(tel))
        param = Param(s)
        was = param.get_param_float("GUID_TIMEOUT")
        param.set_param_float("GUID_TIMEOUT", GUID_TIMEOUT)
        say(params={"GUID_TIMEOUT": [was, param.get_param_float("GUID_TIMEOUT")],
                    "AIRSPEED_MAX": param.get_param_float("AIRSPEED_MAX")})
        off = Offboard(s)
        off.set_velocity_ned(VelocityNedYaw(*SETPOINT))
        off.start()
        say(offboard="started", active=off.is_active())
        while True:
            for _ in range(2):
                time.sleep(0.5)
                off.set_velocity_ned(VelocityNedYaw(*SETPOINT))
            say(during=sample(tel))


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1])))
