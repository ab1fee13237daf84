"""MAVSDK (the native MAVSDK library of the ``mavsdk`` wheel, a test dependency) as a
ground station in its own process (tests/mavsdk_client.py): `swarm up` on Table 7.3's three
UAVs, realtime, the bridge sending to 127.0.0.1:PORT where MAVSDK listens. MAVSDK finds the
three vehicles, takes them for ArduPilot fixed wings, streams UAV 2's telemetry (the
position on the map about dynamics.origin, the attitude, the flight mode: ArduPlane's AUTO,
which MAVSDK calls MISSION), sets its GUID_TIMEOUT with its parameter plugin and starts its
offboard mode on UAV 2 with a velocity setpoint (east at 13 m/s, climbing at 1 m/s), which
MAVSDK sends as DO_SET_MODE GUIDED and SET_POSITION_TARGET_LOCAL_NEDs; the world's final
state has UAV 2 flying east and climbing, and MAVSDK's own telemetry saw it go.
"""

from __future__ import annotations

import importlib.util
import json
import math
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from swarm.up import free_endpoint, up_scenario
from swarm_protocol.scenario import DEFAULT_ORIGIN

CLIENT = Path(__file__).with_name("mavsdk_client.py")
SPEED = 20.0  # sim seconds per wall second
T_END = 360.0  # [s sim]


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(300)
def test_mavsdk_streams_telemetry_and_flies_an_offboard_velocity(tmp_path):
    assert importlib.util.find_spec("mavsdk"), "MAVSDK is a test dependency (pyproject [test])"
    port = _udp_port()
    proc = subprocess.Popen([sys.executable, str(CLIENT), str(port)], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, cwd=tmp_path)
    said: list[dict] = []

    def read() -> None:
        for line in proc.stdout:
            if line.startswith("{"):
                said.append(json.loads(line))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        got = up_scenario("table7_3_uav", [f"t_end={T_END}", "schedule=[]"], tmp_path / "run",
                          connect=free_endpoint(), mavlink=f"udpout:127.0.0.1:{port}",
                          clock="realtime", speed=SPEED)
    finally:
        proc.kill()
        proc.wait(30)
        reader.join(10)
    seen = {k: v for d in said for k, v in d.items() if k != "during"}
    during = [d["during"] for d in said if "during" in d]
    assert seen.get("systems") == [1, 2, 3], said
    assert (seen["autopilot"], seen["vehicle"]) == ("ARDUPILOT", "FIXED_WING"), seen
    before = seen["before"]
    assert before["mode"] == "MISSION" and before["armed"] and before["in_air"], before
    assert before["lat"] == pytest.approx(DEFAULT_ORIGIN[0], abs=0.01), before
    assert before["lon"] == pytest.approx(DEFAULT_ORIGIN[1], abs=0.01), before
    assert before["alt"] - before["rel_alt"] == pytest.approx(DEFAULT_ORIGIN[2], abs=0.01)
    assert all(math.isfinite(before[k]) and abs(before[k]) < 15 for k in ("roll", "pitch"))
    assert seen["params"] == {"GUID_TIMEOUT": [3.0, 30.0], "AIRSPEED_MAX": 15.0}, seen
    assert seen["offboard"] == "started" and seen["active"], seen
    assert len(during) >= 5, said
    first, last = during[0], during[-1]
    east = math.radians(last["lon"] - first["lon"]) * 6378137.0 * math.cos(
        math.radians(first["lat"]))
    climbed = last["rel_alt"] - first["rel_alt"]
    span = (len(during) - 1) * SPEED  # [s sim], about
    assert east > 0.5 * 13.0 * span and climbed > 0.5 * 1.0 * span, (east, climbed, span)
    assert abs(last["yaw"] - 90.0) < 10.0, last  # heading east
    log = (tmp_path / "run" / "world.log").read_text()
    assert "UAV 2: GUIDED, velocity (0.00, 13.00) m/s" in log
    assert "UAV 2: GUID_TIMEOUT = 30" in log
    ids = got["final"]["ids"]
    vel = np.asarray(got["final"]["velocities"])[ids.index(1)]
    assert abs(math.atan2(vel[1], vel[0]) - math.pi / 2) < 0.1, vel.tolist()
    assert vel[2] == pytest.approx(1.0, abs=0.2), vel.tolist()  # climbing at 1 m/s
