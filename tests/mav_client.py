"""An independent MAVLink ground-control client (pymavlink, its own process), as MAVProxy
or QGroundControl would be: ``python tests/mav_client.py PORT OUT.json``.

It listens on udpin:127.0.0.1:PORT (where the bridge's udpout sends), waits for three UAV
systems with HEARTBEAT and LOCAL_POSITION_NED, overrides UAV 2's guidance with a
SET_POSITION_TARGET_LOCAL_NED (fly east at 14 m/s), watches it follow, sends it back to
formation guidance with COMMAND_LONG (the command protocol: re-sent with a rising
confirmation until COMMAND_ACK), sends the swarm (system 251) formation commands, fetches
UAV 3's parameters, sets one and asks for its AUTOPILOT_VERSION, sends a malformed frame,
and writes what it saw to OUT.json.
"""

from __future__ import annotations

import json
import math
import sys
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav2

TIMEOUT = 120.0  # [s wall] for each wait


def main(port: int, out_path: str) -> int:
    seen: dict = {"systems": {}, "errors": []}
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                      source_component=190, dialect="common")
    log: list = []

    def recv(until, timeout=TIMEOUT):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = conn.recv_match(blocking=True, timeout=0.5)
            if m is None or m.get_type() == "BAD_DATA":
                continue
            s = m.get_srcSystem()
            kinds = seen["systems"].setdefault(str(s), [])
            if m.get_type() not in kinds:
                kinds.append(m.get_type())
            log.append(m)
            r = until(m)
            if r:
                return r
        return None

    def three(m):
        ok = [s for s, k in seen["systems"].items()
              if 1 <= int(s) <= 250 and "HEARTBEAT" in k and "LOCAL_POSITION_NED" in k]
        return len(ok) >= 3

    seen["three_uavs"] = bool(recv(three))
    hb = next(m for m in log if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 2)
    seen["heartbeat_type"] = hb.type
    target = 2
    # 1. override: east (NED y) at 14 m/s, heading 90 deg, standing (GUID_TIMEOUT 0: a
    # velocity setpoint is not streamed here)
    conn.mav.param_set_send(target, 1, b"GUID_TIMEOUT", 0.0, mav2.MAV_PARAM_TYPE_REAL32)
    standing = recv(lambda m: m if m.get_type() == "PARAM_VALUE"
                    and m.get_srcSystem() == target and m.param_id == "GUID_TIMEOUT" else None)
    seen["standing"] = standing.param_value if standing else None
    t0 = None
    mask = (0b111 | 0b111000000 | mav2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
    for _ in range(3):
        conn.mav.set_position_target_local_ned_send(0, target, 1, mav2.MAV_FRAME_LOCAL_NED,
                                                    mask, 0, 0, 0, 0.0, 14.0, 0.0, 0, 0, 0,
                                                    math.pi / 2, 0)
    first = recv(lambda m: m if m.get_type() == "LOCAL_POSITION_NED"
                 and m.get_srcSystem() == target else None)
    t0 = first.time_boot_ms
    follow = recv(lambda m: m if m.get_type() == "LOCAL_POSITION_NED"
                  and m.get_srcSystem() == target and m.time_boot_ms > t0 + 30_000 else None)
    seen["followed"] = [follow.vx, follow.vy] if follow else None
    guided = recv(lambda m: m if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == target
                  and m.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
                  and mavutil.mode_string_v10(m) == "GUIDED" else None)
    seen["guided_heartbeat"] = guided is not None

    # 2. back to formation guidance, under the command protocol
    def command(system, component, cmd, params, want_final=True):
        results = []
        for confirmation in range(5):
            conn.mav.command_long_send(system, component, cmd, confirmation, *params)
            end = time.monotonic() + 2.0
            while time.monotonic() < end:
                m = recv(lambda m: m if m.get_type() in ("COMMAND_ACK", "STATUSTEXT")
                         and m.get_srcSystem() == system else None, timeout=end - time.monotonic())
                if m is None:
                    break
                if m.get_type() == "STATUSTEXT":
                    results.append(("text", m.text))
                    continue
                if m.command != cmd:
                    continue
                results.append(("ack", m.result))
                if m.result != mav2.MAV_RESULT_IN_PROGRESS or not want_final:
                    return results, confirmation + 1
                end = time.monotonic() + 30.0  # in progress: wait for the final answer
        return results, 5

    seen["guidance_ack"] = command(target, 1, mav2.MAV_CMD_NAV_GUIDED_ENABLE,
                                   [1, 0, 0, 0, 0, 0, 0])
    back = recv(lambda m: m if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == target
                and m.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
                and mavutil.mode_string_v10(m) == "AUTO" else None)
    seen["formation_heartbeat"] = back is not None
    seen["unsupported_ack"] = command(target, 1, mav2.MAV_CMD_DO_SET_SERVO,
                                      [1, 1500, 0, 0, 0, 0, 0])
    # 3. the swarm's formation commands (system 251)
    seen["set_r"] = command(251, 1, mav2.MAV_CMD_USER_1, [2, 70.0, 0, 0, 0, 0, 0])
    seen["set_bad_code"] = command(251, 1, mav2.MAV_CMD_USER_1, [99, 1.0, 0, 0, 0, 0, 0])
    seen["pause"] = command(251, 1, mav2.MAV_CMD_DO_PAUSE_CONTINUE, [0, 0, 0, 0, 0, 0, 0])
    seen["resume"] = command(251, 1, mav2.MAV_CMD_DO_PAUSE_CONTINUE, [1, 0, 0, 0, 0, 0, 0])
    # 4. what a ground station asks on connect: UAV 3's parameters (the list, one set, as
    # MAVProxy's `param fetch` and `param set` do) and its AUTOPILOT_VERSION
    conn.mav.param_request_list_send(3, 1)
    params: dict = {}

    def listed(m):
        if m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == 3:
            params[m.param_id] = (m.param_value, m.param_index, m.param_count)
            return len(params) == m.param_count
        return False

    seen["params"] = params if recv(listed, 30.0) else None
    conn.mav.param_set_send(3, 1, b"AIRSPEED_CRUISE", 13.0, mav2.MAV_PARAM_TYPE_REAL32)
    now = recv(lambda m: m if m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == 3
               and m.param_id == "AIRSPEED_CRUISE" else None, 30.0)
    seen["param_set"] = now.param_value if now else None
    conn.mav.command_long_send(3, 1, mav2.MAV_CMD_REQUEST_MESSAGE, 0,
                               mav2.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    version = recv(lambda m: m if m.get_type() == "AUTOPILOT_VERSION"
                   and m.get_srcSystem() == 3 else None, 30.0)
    seen["autopilot_version"] = [version.uid, version.capabilities] if version else None
    # 5. a malformed frame, then the link still works
    conn.write(b"\xfd\x09\x00\x00\x07\xff\xbe\x4c\x00\x00garbage!!")
    seen["after_garbage"] = recv(lambda m: m.get_type() == "HEARTBEAT", 30.0) is True
    with open(out_path, "w", encoding="utf-8") as f:
        json.dump(seen, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]), sys.argv[2]))
