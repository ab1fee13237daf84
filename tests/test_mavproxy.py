"""MAVProxy, ArduPilot's own ground-control program (from the package index), flies the
UAVs: `swarm up` on Table 7.3's three UAVs with the bridge sending to 127.0.0.1:PORT, where
MAVProxy listens in its own process (`mavproxy.py --master=udpin:...`, commands on its
standard input as a user types them). It detects the three vehicles, shows the formation
flight as AUTO, switches UAV 2 to GUIDED by name (`mode GUIDED`), fetches its parameters,
and sends it a guided position (`guided LAT LON ALT`, which MAVProxy sends as COMMAND_INT
DO_REPOSITION, the altitude above home); the world's final state has UAV 2 at that point
(circling it) at that altitude while the others flew on in formation guidance.
"""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from swarm.up import free_endpoint, up_scenario
from swarm_protocol.mavlink import geodetic
from swarm_protocol.scenario import DEFAULT_ORIGIN

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
TARGET = (1200.0, -700.0)  # [m] (x north, y east) of the origin: where UAV 2 is sent
ALTITUDE = 60.0  # [m] above home (the UAVs start at 0)


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Mavproxy:
    """MAVProxy in its own process, its output collected line by line."""

    def __init__(self, port: int, cwd: Path):
        self.proc = subprocess.Popen(
            [str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}", "--source-system=255",
             "--nowait"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, cwd=cwd)
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def wait_for(self, text: str, timeout: float = 60.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(text in line for line in self.lines):
                return True
            time.sleep(0.1)
        return False

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(30)


@pytest.mark.timeout(300)
def test_mavproxy_names_the_uavs_switches_one_to_guided_and_flies_it_there(tmp_path):
    assert MAVPROXY.exists(), f"{MAVPROXY}: MAVProxy is a test dependency (pyproject)"
    port = _udp_port()
    mp = _Mavproxy(port, tmp_path)
    lat, lon, _ = geodetic(DEFAULT_ORIGIN, (*TARGET, 0.0))
    said: dict = {}

    def fly(procs):
        def go():
            said["three"] = all(mp.wait_for(f"Detected vehicle {s}:1") for s in (1, 2, 3))
            said["auto"] = mp.wait_for("Mode AUTO")
            mp.send("vehicle 2")
            said["picked"] = mp.wait_for("Set vehicle 2")
            mp.send("mode GUIDED")
            said["guided"] = mp.wait_for("DO_SET_MODE: ACCEPTED", 30.0)
            mp.send(f"guided {lat:.7f} {lon:.7f} {ALTITUDE:g}")
            said["sent"] = mp.wait_for("Guided (", 30.0)
            mp.send("param fetch")
            said["params"] = mp.wait_for("Received 7 parameters", 60.0)

        threading.Thread(target=go, daemon=True).start()

    try:
        got = up_scenario("table7_3_uav", ["t_end=600.0", "schedule=[]"], tmp_path / "run",
                          connect=free_endpoint(), mavlink=f"udpout:127.0.0.1:{port}",
                          clock="realtime", speed=20.0, on_start=fly)
    finally:
        mp.stop()
    out = "\n".join(mp.lines)
    assert said == {"three": True, "auto": True, "picked": True, "guided": True,
                    "sent": True, "params": True}, out[-3000:]
    assert "FTP: request timed out" not in out and "fence breach" not in out, out[-3000:]
    world_log = (tmp_path / "run" / "world.log").read_text()
    assert "UAV 2: FORMATION -> GUIDED (GUIDED)" in world_log
    assert "UAV 2: GUIDED, toward" in world_log and "fly to" in world_log
    ids = got["final"]["ids"]
    pos = np.asarray(got["final"]["positions"])
    d = math.hypot(*(pos[ids.index(1), :2] - np.asarray(TARGET)))
    assert d < 250.0, (d, pos.tolist())  # there, turning about the point at its turn radius
    others = [math.hypot(*(pos[ids.index(a), :2] - np.asarray(TARGET))) for a in (0, 2)]
    assert min(others) > 1000.0, others  # the others flew on in AUTO
    h = pos[ids.index(1), 2]
    assert h == pytest.approx(ALTITUDE, abs=2.0), pos.tolist()  # climbed there
