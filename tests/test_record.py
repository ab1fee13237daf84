"""The flight record: framed msgpack with checksums, flushed at
least every half second; read back up to its last whole frame; `swarm replay`."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.up import UpError, free_endpoint
from swarm_protocol.record import MAGIC, RecordError, RecordWriter, read_record
from tests.runtime_util import Driver, swarm_up


def _write(path, n=20):
    w = RecordWriter(path)
    w.append("header", scenario="s", source="s.toml", data={"": {"t_end": 1.0}},
             model="point_mass", clock="lockstep", speed=1.0)
    for k in range(n):
        w.append("tick", t=0.1 * k, tick=k, ids=np.arange(3), x=np.full((3, 6), float(k)),
                 pos=np.zeros((3, 3)), vel=np.ones((3, 3)), u=np.zeros((3, 3)), formation=0)
    w.append("event", t=0.5, event="join", agent=1, text="agent 1 joined")
    w.append("result", json={"scenario": "s", "metrics": {"x": None}})
    w.close()
    return w


def test_a_record_reads_back_whole(tmp_path):
    p = tmp_path / "r.rec"
    w = _write(p)
    rec = read_record(p)
    assert rec.complete and rec.stopped is None and rec.frames == w.frames == 23
    assert len(rec.ticks) == 20 and rec.ticks[7]["tick"] == 7
    assert rec.ticks[7]["x"].shape == (3, 6) and rec.ticks[7]["x"][0, 0] == 7.0
    assert rec.ticks[7]["ids"].dtype == np.int64
    assert rec.events == [{"t": 0.5, "event": "join", "agent": 1, "text": "agent 1 joined"}]
    assert rec.result == {"scenario": "s", "metrics": {"x": None}}


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_a_record_cut_at_any_byte_reads_up_to_its_last_whole_frame(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("cut") / "r.rec"
    _write(p, n=5)
    whole = p.read_bytes()
    ends, at = [], len(MAGIC)  # where each frame ends
    while at < len(whole):
        at += 8 + int.from_bytes(whole[at:at + 4], "little")
        ends.append(at)
    cut = data.draw(st.integers(len(MAGIC), len(whole) - 1))
    p.write_bytes(whole[:cut])
    rec = read_record(p)
    whole_frames = sum(1 for e in ends if e <= cut)
    assert rec.frames == whole_frames and not rec.complete
    last = max([len(MAGIC)] + [e for e in ends if e <= cut])
    if cut > last:  # a torn frame: the message says where reading stopped
        assert f"read up to byte {last} ({whole_frames} whole frames); then a torn" in \
            rec.stopped


def test_a_corrupted_byte_stops_at_that_frame_with_a_checksum_mismatch(tmp_path):
    p = tmp_path / "r.rec"
    _write(p, n=5)
    b = bytearray(p.read_bytes())
    b[len(MAGIC) + 300] ^= 0x40
    p.write_bytes(bytes(b))
    rec = read_record(p)
    assert "checksum mismatch" in rec.stopped and rec.frames >= 1 and not rec.complete


def test_not_a_record_is_one_line(tmp_path):
    p = tmp_path / "x.rec"
    p.write_bytes(b"hello")
    with pytest.raises(RecordError, match="x.rec: not a flight record"):
        read_record(p)
    with pytest.raises(RecordError, match="nope.rec"):
        read_record(tmp_path / "nope.rec")
    r = subprocess.run([sys.executable, "-m", "swarm", "replay", str(p)], capture_output=True,
                       text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_the_writer_flushes_on_its_timer_while_nothing_new_comes(tmp_path):
    """A frame appended and then nothing more (a paused world's last event) is on disk
    within the flush period, while the writer is still open (what a SIGKILL leaves). The
    control: with a period longer than the wait it is still in the writer's buffer, so
    the probe does see what a lost flush loses."""
    def on_disk_after(period: float, wait: float) -> int:
        p = tmp_path / f"r{period}.rec"
        w = RecordWriter(p, flush_every=period)
        w.append("event", t=0.0, event="e", agent=-1, text="the last thing")
        deadline = time.monotonic() + wait
        while read_record(p).frames == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        frames = read_record(p).frames
        w.close()
        assert read_record(p).frames == 1
        return frames

    assert on_disk_after(0.05, wait=30.0) == 1
    assert on_disk_after(3600.0, wait=0.3) == 0


def test_replay_json_equals_the_live_run_and_plots(tmp_path):
    """`swarm up` (real processes, lockstep) writes RUN_DIR/flight.rec: `swarm replay
    --json` prints exactly the live run's JSON, every tick is in it, and --plot draws."""
    got = swarm_up("fig4_14_ring", ["agents.n=6", "t_end=5.0"], tmp_path)
    rec_path = tmp_path / "run" / "flight.rec"
    r = subprocess.run([sys.executable, "-m", "swarm", "replay", str(rec_path), "--json",
                        "--plot", str(tmp_path / "replay.png")], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == got
    rec = read_record(rec_path)
    assert rec.complete and len(rec.ticks) == got["runtime"]["ticks"] + 1
    assert np.array_equal(rec.ticks[-1]["ids"], got["final"]["ids"])
    assert [e["text"] for e in rec.events] == [e["text"] for e in got["events"]
                                               if "text" in e]
    assert (tmp_path / "replay.png").stat().st_size > 10_000


def test_the_record_of_a_world_killed_with_sigkill_replays(tmp_path):
    """The world is SIGKILLed at t = 3 s of a 20 s run: its record holds every tick up to
    within the last flush, and `swarm replay --json` says the run is incomplete, where it
    got to and where the record stops."""
    endpoint = free_endpoint()
    drv = Driver(endpoint).at(3.0, lambda procs, d: procs.procs["world"].send_signal(
        signal.SIGKILL))
    with pytest.raises(UpError, match="the world was killed by SIGKILL"):
        swarm_up("fig4_14_ring", ["agents.n=6", "t_end=20.0"], tmp_path, driver=drv)
    rec_path = tmp_path / "run" / "flight.rec"
    rec = read_record(rec_path)
    assert rec.header["scenario"] == "fig4_14_ring" and rec.result is None
    assert 2.0 < rec.ticks[-1]["t"] < 20.0
    ts = [k["t"] for k in rec.ticks]
    assert ts == sorted(ts) and ts[0] == 0.0
    r = subprocess.run([sys.executable, "-m", "swarm", "replay", str(rec_path), "--json"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["complete"] is False and out["t_reached"] == pytest.approx(ts[-1])
    assert len(out["final"]["ids"]) == 6


def _frame(payload: bytes) -> bytes:
    import struct
    import zlib

    return struct.pack("<II", len(payload), zlib.crc32(payload)) + payload


@pytest.mark.parametrize("body, why", [
    (b"\x82\xa1k\xa5event\xa1x" + b"\x91" * 600 + b"\xc0", "nested deeper"),  # 640 bytes
    (b"\x82\xa1k\xa4tick\xa1t\xa1x", "without its time or ids"),
    (b"\x81\xa1k\xa6header", "without its scenario"),
])
def test_a_crafted_record_is_one_line_from_replay(tmp_path, body, why):
    """Whole frames with the right checksum whose contents this module did not write (a
    nesting deep enough to exhaust Python's recursion, a tick without its fields, a
    header without its tables) end the reading with the reason: `swarm replay` prints
    one line, no traceback."""
    p = tmp_path / "crafted.rec"
    p.write_bytes(MAGIC + _frame(body))
    rec = read_record(p)
    assert rec.frames == 0 and why in rec.stopped
    for extra in ([], ["--json"]):
        r = subprocess.run([sys.executable, "-m", "swarm", "replay", str(p), *extra],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and why in r.stderr, r.stderr
        assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_a_paused_worlds_last_events_survive_a_sigkill(tmp_path):
    """`swarm up` (real processes, access control on) with the world paused: a console's
    two orders are answered at once (their events appended to the record, the second
    within a flush period of the first), no tick follows, and the world is SIGKILLed, not
    the cooperative crash (which flushes first). Both events are in the record: the
    writer's timer flushed the second although nothing new was appended after it."""
    from tests.runtime_util import gs_auth

    endpoint = free_endpoint()
    run_dir = tmp_path / "run"
    done: dict = {}

    def act(procs):
        def go():
            try:
                deadline = time.monotonic() + 120.0
                while "paused at" not in _log(run_dir / "world.log"):
                    assert time.monotonic() < deadline, "the world did not pause"
                    time.sleep(0.1)
                r = subprocess.run([sys.executable, "-m", "swarm", "gs", "exec",
                                    "net latency=20ms", "net latency=30ms", "--connect",
                                    endpoint,
                                    *gs_auth(tmp_path)], capture_output=True, text=True,
                                   timeout=60)
                done["gs"] = r.returncode, r.stderr
                time.sleep(2.0)  # four flush periods, and no tick: paused
            finally:
                procs.procs["world"].send_signal(signal.SIGKILL)
        threading.Thread(target=go, daemon=True).start()

    with pytest.raises(UpError, match="the world was killed by SIGKILL"):
        swarm_up("fig4_14_ring", ["agents.n=4", "t_end=20.0"], tmp_path, connect=endpoint,
                 paused=True, on_start=act)
    assert done["gs"][0] == 0, done["gs"][1]
    rec = read_record(run_dir / "flight.rec")
    assert rec.result is None and all(k["t"] == 0.0 for k in rec.ticks)  # paused at 0
    texts = [e["text"] for e in rec.events]
    assert any("net latency=20ms" in t for t in texts), texts
    assert any("net latency=30ms" in t for t in texts), texts


def _log(path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""
