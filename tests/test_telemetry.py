"""Telemetry in rerun: recordings saved with --rrd by a
distributed run, the batch simulator and a replay, read back with rerun's own reader."""

from __future__ import annotations

import argparse
import json
import math
import socket
import subprocess
import sys
import threading
from collections import Counter
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from swarm.sinks import Sinks, add_sink_args, sinks_from_args
from swarm_protocol.record import read_record
from swarm_protocol.validate import ParameterError
from tests.runtime_util import gs_auth, swarm_up

SWARM = {"/swarm/agents", "/swarm/commands", "/swarm/trails", "/swarm/pattern",
         "/swarm/obstacles", "/metrics/min_separation", "/metrics/max_command",
         "/metrics/energy", "/metrics/pattern_error", "/metrics/u_max", "/metrics/d_collision"}


def _samples(times, every: float = 0.1) -> int:
    """How many ticks the view samples: the first, then each at least ``every`` sim
    seconds after the last sampled one (the swarm's size does not change here)."""
    n, due = 0, -1.0
    for t in times:
        if t + 1e-9 >= due:
            n, due = n + 1, t + every
    return n


def _rows(path) -> Counter:
    """Rows on the timeline per entity (static rows, a series' style, not counted)."""
    rows: Counter = Counter()
    for c in RrdReader(str(path)).stream().to_chunks():
        if not c.is_static:
            rows[c.entity_path] += c.num_rows
    return rows


def _swarm(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "swarm", *args], capture_output=True,
                          text=True, timeout=300)


def _notes(stages, u_max: float) -> int:
    """The view's notes: a certificate that assures nothing in a stage (X_min not
    positive, the force bound not finite), and no actuator limit."""
    def assures(v):
        return v is not None and math.isfinite(v) and v > 0

    return sum((not assures(s["x_min"])) + (not assures(s["force_bound"])) for s in stages) \
        + (not math.isfinite(u_max))


def test_a_distributed_run_saved_with_rrd_has_every_tick_series_and_event(tmp_path):
    """`swarm up --rrd` of the demo (real processes, lockstep, 20 Hz control): the world
    logs one row per 10 Hz sample of the agents, their commands, the separation, the
    largest command, and the actuator limit and safety distance beside them; a row of
    X_min at each end of each stage where it is positive, in that stage's own series,
    and a note in the events where it is not (or the force bound is not finite); the
    energy where the run samples it, the link's loss and loop time every telemetry
    period, and every event as a text log row; the flight record of the same run has
    every tick."""
    rrd = tmp_path / "live.rrd"
    got = swarm_up("demo", ["agents.n=6", "control.dt=0.05", "runtime.clock=lockstep"],
                   tmp_path, sinks=Sinks(rrd=str(rrd)))
    rows = _rows(rrd)
    assert SWARM | {"/events", "/link/loss", "/link/loop_ms"} <= set(rows)
    rec = read_record(tmp_path / "run" / "flight.rec")
    ticks = len(rec.ticks)
    assert ticks == got["runtime"]["ticks"] + 1
    samples = _samples([k["t"] for k in rec.ticks])
    assert samples == (ticks + 1) // 2  # every other tick at 20 Hz
    for e in ("/swarm/agents", "/swarm/commands", "/metrics/min_separation",
              "/metrics/max_command", "/metrics/u_max", "/metrics/d_collision"):
        assert rows[e] == samples, e
    # each stage's certificate its own series, only where it assures something
    x_min = {e: n for e, n in rows.items() if e.startswith("/metrics/x_min/stage_")}
    positive = [k for k, s in enumerate(got["stages"]) if (s["x_min"] or 0) > 0]
    assert positive and set(x_min) == {f"/metrics/x_min/stage_{k}" for k in positive}
    assert sum(x_min.values()) == 2 * len(positive)
    assert rows["/metrics/pattern_error"] == sum(1 for s in got["stages"] if s["pattern"])
    # every event the world saw: joins, and the formation changes the JSON leaves out
    notes = _notes(got["stages"], 5.0)
    assert 0 < notes < 2 * len(got["stages"])
    assert rows["/events"] - notes == len(rec.events) > sum(1 for e in got["events"]
                                                             if "text" in e)
    assert rows["/swarm/pattern"] == len(got["stages"])  # one guide per stage's law


def test_the_batch_simulator_logs_the_same_way_and_replay_too(tmp_path):
    """`swarm sim --rrd` on Fig. 5.14 (agents fail at 60 s): a row per sample and one
    event per fault; `swarm replay RECORD --rrd` of a distributed run logs a row per
    sample of its recorded ticks."""
    rrd = tmp_path / "sim.rrd"
    r = _swarm("sim", "fig5_14_failure", "--set", "t_end=70.0", "--set", "agents.n=12",
               "--set", "faults[0].remove=2", "--rrd", str(rrd), "--json")
    assert r.returncode == 0, r.stderr
    rows = _rows(rrd)
    assert SWARM - {"/metrics/energy", "/metrics/u_max"} <= set(rows)
    assert rows["/swarm/agents"] == rows["/metrics/min_separation"] > 600  # 70 s, 10 Hz
    assert rows["/events"] == 1 + _notes(json.loads(r.stdout)["stages"], math.inf)
    got = swarm_up("fig4_14_ring", ["agents.n=5", "t_end=3.0"], tmp_path)
    rec = tmp_path / "run" / "flight.rec"
    out = tmp_path / "replay.rrd"
    r = _swarm("replay", str(rec), "--rrd", str(out))
    assert r.returncode == 0, r.stderr
    rows = _rows(out)
    recorded = read_record(rec)
    assert len(recorded.ticks) == got["runtime"]["ticks"] + 1
    assert rows["/swarm/agents"] == _samples([k["t"] for k in recorded.ticks])
    assert len(recorded.events) >= 5  # the joins at least
    assert rows["/events"] == len(recorded.events) + _notes(got["stages"], math.inf)


@pytest.mark.parametrize("flags, word", [
    (["--rerun", "sapwn"], "--rerun: 'sapwn'"),
    (["--rerun", "web=99999"], "--rerun: web=99999"),
    (["--rrd", "out.txt"], "--rrd: 'out.txt'"),
    (["--rerun", "web", "--rerun-bind", "everywhere"], "--rerun-bind: 'everywhere'"),
])
def test_a_bad_sink_flag_is_one_line(flags, word):
    p = argparse.ArgumentParser()
    add_sink_args(p)
    with pytest.raises(ParameterError, match=word):
        sinks_from_args(p.parse_args(flags))
    r = _swarm("sim", "--quiet", *flags)
    assert r.returncode == 2 and word in r.stderr and r.stderr.count("\n") == 1


def test_sinks_round_trip_as_flags():
    p = argparse.ArgumentParser()
    add_sink_args(p)
    s = Sinks(spawn=True, connect="rerun+http://10.0.0.2:9876/proxy", rrd="a.rrd", web=9091)
    assert sinks_from_args(p.parse_args(s.argv())) == s
    s = Sinks(web=9091, bind="0.0.0.0")
    assert sinks_from_args(p.parse_args(s.argv())) == s and s.open and not Sinks(web=1).open
    assert not Sinks().active and Sinks(rrd="x.rrd").active


def _outward_address() -> str | None:
    """This machine's address on its way out (not loopback), if it has one."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("192.0.2.255", 9))  # no datagram is sent: only the route is chosen
            addr = s.getsockname()[0]
        except OSError:
            return None
    return None if addr.startswith("127.") else addr


def _listeners(ports) -> dict[int, str]:
    """port -> the IPv4 address a socket listens on it with (from /proc/net/tcp)."""
    out = {}
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        addr, port = local.split(":")
        if state == "0A" and int(port, 16) in ports:
            out[int(port, 16)] = socket.inet_ntoa(bytes.fromhex(addr)[::-1])
    return out


def _reaches(host: str, port: int) -> bool:
    try:
        socket.create_connection((host, port), timeout=2.0).close()
        return True
    except OSError:
        return False


@pytest.mark.parametrize("bind", ["127.0.0.1", "0.0.0.0"])
def test_the_web_viewer_listens_on_this_machine_only_unless_opened(bind):
    """The web viewer (rerun's server, a child of the process showing the swarm) listens
    on 127.0.0.1 by default: from this machine's own outward address its ports refuse a
    connection, from 127.0.0.1 the page loads. The positive control, `--rerun-bind
    0.0.0.0`: the same probe from the outward address connects. Checked against the
    mutation "bind 0.0.0.0 by default", which makes the first case fail. The server ends
    with the view."""
    from urllib.request import urlopen

    from swarm.viewer import SwarmView

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        web = s.getsockname()[1]
    flags = ["--rerun", f"web={web}"] + (["--rerun-bind", bind] if bind != "127.0.0.1"
                                         else [])  # the default: no flag
    p = argparse.ArgumentParser()
    add_sink_args(p)
    view = SwarmView(sinks_from_args(p.parse_args(flags)), "listeners")
    try:
        grpc = int(view.web_url.rsplit("%3A", 1)[1].split("%2F", 1)[0])
        assert _listeners({web, grpc}) == {web: bind, grpc: bind}
        with urlopen(f"http://127.0.0.1:{web}/", timeout=10) as r:
            assert r.status == 200
        outward = _outward_address()
        if outward is not None:
            assert _reaches(outward, web) == (bind == "0.0.0.0")
            assert _reaches(outward, grpc) == (bind == "0.0.0.0")
    finally:
        view.close()
    assert _listeners({web, grpc}) == {}


def test_a_ground_station_shows_a_running_swarm_from_the_bus(tmp_path):
    """`swarm gs view --rrd` attached to a paused `swarm up` (its own zenoh client); once
    it watches, a console sends `set r=8` and resumes. The recording has the swarm from
    the world's telemetry (never more samples than were published), the separation, the
    law's guide before and after the change, and the order's events."""
    import signal as sig

    from swarm.up import free_endpoint, up_scenario

    endpoint, rrd = free_endpoint(), tmp_path / "gs.rrd"
    gs: dict = {}

    def attach(procs):
        def go():
            p = subprocess.Popen([sys.executable, "-m", "swarm", "gs", "view", "--rrd",
                                  str(rrd), "--connect", endpoint, *gs_auth(tmp_path)],
                                 stderr=subprocess.PIPE, text=True)
            gs["p"] = p
            line = p.stderr.readline()  # "swarm gs view: on swarm ...", after a
            while line.startswith("swarm gs: waiting for the world"):  # world slow to start
                line = p.stderr.readline()
            gs["ready"] = line
            gs["exec"] = _swarm("gs", "exec", "set r=8 at=+1s", "resume", "--connect",
                                endpoint, *gs_auth(tmp_path))

        threading.Thread(target=go, daemon=True).start()

    got = up_scenario("fig4_14_ring", ["agents.n=5", "t_end=30.0"], tmp_path / "run",
                      connect=endpoint, paused=True, on_start=attach)
    p = gs["p"]
    p.send_signal(sig.SIGINT)
    assert p.wait(60.0) == 0, p.stderr.read()
    assert "swarm gs view: on swarm" in gs["ready"] and gs["exec"].returncode == 0
    rows = _rows(rrd)
    published = round(30.0 / 0.1) + 1  # runtime.telemetry_dt
    assert 0 < rows["/swarm/agents"] <= published
    assert rows["/metrics/min_separation"] == rows["/swarm/agents"]
    assert rows["/swarm/pattern"] == 2  # r = 10, then r = 8
    assert rows["/events"] >= 2  # the order, its formation
    assert [s["steering"]["r"] for s in got["stages"]] == [10.0, 8.0]


def test_swarm_up_keeps_serving_the_finished_recording_until_ctrl_c(tmp_path):
    """`swarm up --rerun web=PORT` on a terminal: the launcher serves the web viewer, so
    when the run ends (t_end) and the world has closed its recording, the page still
    loads (a viewer keeps showing the complete recording, no broken connection) until
    Ctrl-C, which stops it; exit 0. Checked against a launcher that stops the server
    with the run (the page then refuses after the summary)."""
    import os
    import time
    from urllib.request import urlopen

    import pexpect

    from swarm.up import free_endpoint

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        web = s.getsockname()[1]
    child = pexpect.spawn(sys.executable, [
        "-m", "swarm", "up", "fig4_14_ring", "--agents", "3", "--set", "t_end=3.0",
        "--connect", free_endpoint(), "--run-dir", str(tmp_path / "run"),
        "--rerun", f"web={web}"], encoding="utf-8", timeout=120, dimensions=(40, 160),
        env={**os.environ, "PROMPT_TOOLKIT_NO_CPR": "1"})
    try:
        child.expect(f"rerun web viewer: http://127.0.0.1:{web}/")
        child.expect("the rerun web viewer keeps the recording at ")
        assert (tmp_path / "run" / "result.json").exists()  # the world is done
        time.sleep(1.0)
        with urlopen(f"http://127.0.0.1:{web}/", timeout=10) as r:
            assert r.status == 200
        child.sendintr()
        child.expect(pexpect.EOF)
    finally:
        child.close()
    assert child.exitstatus == 0
    assert _listeners({web}) == {}
