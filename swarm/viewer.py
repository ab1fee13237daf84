"""The swarm in rerun (DESIGN.md section 8): the one module that imports rerun.

One recording per run, one timeline, ``sim`` (sim time [s]). Entities:

* ``swarm/agents``: Points3D [m], one batch per tick, coloured by state (ok green,
  failsafe orange, failed red, joining blue);
  ``swarm/commands``: Arrows3D from each agent, its command (a force [N] drawn as
  metres, or a speed/heading vehicle's commanded velocity [m/s]); ``swarm/trails``:
  LineStrips3D of the last TRAIL samples (with every TRAIL_FLUSHES-th flush);
  ``swarm/pattern``: the predicted equilibria drawn as a guide (rings, spheres, points,
  lines: :func:`agent.core.guarantees.equilibria`);
  ``swarm/obstacles``: Gaussian obstacles (Points3D, radius L_ob).
* ``metrics/min_separation`` with ``metrics/x_min`` (Eqs. 5.13 / 5.26, per stage),
  ``metrics/max_command`` with ``metrics/force_bound`` (Eq. 5.16, per stage),
  ``metrics/energy`` (Eq. 3.52, where the run samples it), ``metrics/pattern_error``
  (per stage), ``link/loss`` and ``link/loop_ms`` (distributed runs): Scalars.
* ``events``: TextLog (commands, acknowledgements, refusals, joins, failures,
  collisions).

The swarm is sampled every ``every`` sim seconds (0.1 s: 10 Hz), the separation and the
command as their worst since the last sample; the flight record keeps every tick.

A blueprint lays out the 3D view, the time series and the log. Sinks
(:class:`swarm.sinks.Sinks`): spawn a viewer, connect to a running one (gRPC URL), save an
``.rrd`` file, serve the web viewer; several at once.
"""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import rerun_cli
from numpy.typing import NDArray

from agent.core.build import build_steering, pattern_term
from agent.core.guarantees import equilibria
from agent.core.steering import dcm
from swarm.sinks import LOOPBACK, Sinks
from swarm_protocol.validate import ParameterError

__all__ = ["STATE_COLOURS", "SwarmView"]

Array = NDArray[np.float64]

STATE_COLOURS = {"ok": (46, 160, 67), "failsafe": (255, 140, 0), "failed": (214, 39, 40),
                 "joining": (31, 119, 180), "diverged": (148, 103, 189)}
TRAIL = 100  # samples of trail per agent
FLUSH_TICKS = 20  # samples buffered, then sent as columns (a viewer watching)
FILE_FLUSH_TICKS = 200  # the same when the recording only goes to a file
FLUSH_WALL = 0.5  # [s wall] or after this long (a live view lags at most this much)
TRAIL_FLUSHES = 4  # the trails go out with every this many flushes
SPAWN_PORT = 9876  # a native viewer's gRPC port (rerun's default)
SERVER_MEMORY = "1GiB"  # the web viewer's server keeps this much for late viewers
_OK = np.array(STATE_COLOURS["ok"], dtype=np.uint8)


def _blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="swarm", origin="swarm"),
            rrb.Vertical(
                rrb.TimeSeriesView(name="separation [m]", contents=[
                    "metrics/min_separation", "metrics/x_min"]),
                rrb.TimeSeriesView(name="command and its bound", contents=[
                    "metrics/max_command", "metrics/force_bound"]),
                rrb.TimeSeriesView(name="energy E(t), pattern error", contents=[
                    "metrics/energy", "metrics/pattern_error"]),
                rrb.TimeSeriesView(name="link", origin="link"),
                rrb.TextLogView(name="events", origin="events"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _circle(r: float, n: int = 96) -> Array:
    a = np.linspace(0.0, 2.0 * math.pi, n)
    return np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(n)])


def _rerun(args: list[str], detach: bool) -> subprocess.Popen:
    """The rerun viewer binary (rerun_cli's) with these arguments: a native viewer that
    outlives the run (``detach``), or the web viewer's server, a child of this process."""
    exe = [str(Path(rerun_cli.__file__).with_name("rerun")), *args]
    if not detach:  # it dies with this process, SIGKILL included (swarm.supervise)
        exe = [sys.executable, "-m", "swarm.supervise", *exe]
    return subprocess.Popen(exe, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=detach)


def _is_any(addr: str) -> bool:
    return addr in ("0.0.0.0", "::")


def _proxy(bind: str, port: int) -> str:
    host = LOOPBACK if _is_any(bind) else bind
    return f"rerun+http://{host if ':' not in host else '[' + host + ']'}:{port}/proxy"


def _free_port(bind: str) -> int:
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.bind((bind, 0))
        return int(s.getsockname()[1])


def _listening(bind: str, port: int) -> bool:
    host = LOOPBACK if _is_any(bind) else bind
    try:
        socket.create_connection((host, port), timeout=0.2).close()
        return True
    except OSError:
        return False


def _wait_listening(bind: str, port: int, proc: subprocess.Popen, timeout: float = 20.0
                    ) -> None:
    """Until the viewer listens on ``port`` (ParameterError naming the port if it exits
    first: the port is taken, say)."""
    end = time.monotonic() + timeout
    while not _listening(bind, port):
        if proc.poll() is not None or time.monotonic() > end:
            proc.kill()
            raise ParameterError("--rerun", f"the rerun viewer could not listen on "
                                 f"{bind}:{port} (is the port taken?)")
        time.sleep(0.05)


class SwarmView:
    """One run in rerun (see the module docstring)."""

    def __init__(self, sinks: Sinks, name: str, recording_id: str | None = None,
                 every: float = 0.1):
        self.rec = rr.RecordingStream("bifurcating-swarm", recording_id=recording_id)
        self.rec.send_recording_name(name)
        bp = _blueprint()
        out: list[Any] = []
        if sinks.rrd:
            out.append(rr.FileSink(sinks.rrd))
        if sinks.connect:
            out.append(rr.GrpcSink(sinks.connect))
        self.server: subprocess.Popen | None = None  # the web viewer's server
        self.web_url = None
        if sinks.spawn:  # a native viewer on SPAWN_PORT (or the one already there)
            if not _listening(sinks.bind, SPAWN_PORT):
                _rerun(["--bind", sinks.bind, "--port", str(SPAWN_PORT)], detach=True)
            out.append(rr.GrpcSink(_proxy(sinks.bind, SPAWN_PORT)))
        if sinks.web:
            grpc = _free_port(sinks.bind)
            self.server = _rerun(["--serve-web", "--bind", sinks.bind, "--port", str(grpc),
                                  "--web-viewer-port", str(sinks.web),
                                  "--server-memory-limit", SERVER_MEMORY], detach=False)
            for port in (grpc, sinks.web):
                _wait_listening(sinks.bind, port, self.server)
            url = _proxy(sinks.bind, grpc)
            out.append(rr.GrpcSink(url))
            host = LOOPBACK if _is_any(sinks.bind) else sinks.bind
            self.web_url = f"http://{host}:{sinks.web}/?url={quote(url, safe='')}"
            print(f"rerun web viewer: {self.web_url}"
                  f"{' (open to the network: ' + sinks.bind + ')' if sinks.open else ''}",
                  file=sys.stderr, flush=True)
        if out:
            self.rec.set_sinks(*out, default_blueprint=bp)
        self.buf: dict[str, list] = {k: [] for k in ("t", "pos", "vec", "col", "sep", "cmd")}
        self.trail: Array | None = None  # (TRAIL, N, 3) the last positions, by row
        self.trail_ids: NDArray[np.int64] | None = None
        self.ticks = 0
        self.flushes = 0
        live = sinks.spawn or sinks.connect or sinks.web
        #: a viewer watching: small batches, sent soon; only a file: large ones
        self.flush_ticks = FLUSH_TICKS if live else FILE_FLUSH_TICKS
        self.flush_at = time.monotonic() + FLUSH_WALL
        self.every, self.next_log = every, -math.inf  # [s sim] the swarm's sample period
        self.sep_min, self.cmd_max = math.inf, 0.0  # over the ticks since the last sample

    def serve_until_interrupted(self) -> None:
        """A finished batch run served to the web viewer: keep serving until Ctrl-C."""
        if self.web_url is None:
            return
        print(f"rerun web viewer: {self.web_url} (Ctrl-C to stop)", file=sys.stderr,
              flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass

    def close(self) -> None:
        self._flush()
        self.rec.flush()
        self.rec.disconnect()
        if self.server is not None:  # the web viewer's server ends with the run
            self.server.terminate()
            try:
                self.server.wait(5.0)
            except subprocess.TimeoutExpired:
                self.server.kill()
                self.server.wait()

    def _at(self, t: float) -> None:
        self.rec.set_time("sim", duration=float(t))

    # ---------------------------------------------------------------- the law

    def law(self, t: float, tables: Mapping[str, Any]) -> None:
        """The guide for the law in force from t: the predicted pattern, the obstacles."""
        self._at(t)
        try:
            steering = build_steering(tables)
            eqs = [e for e in equilibria(pattern_term(steering)) if e.stable]
        except (ParameterError, ValueError, NotImplementedError):
            eqs = []
        st = tables.get("steering", {})
        centre = np.asarray(st.get("centre", (0.0, 0.0, 0.0)), dtype=float)
        phi, theta = math.radians(st.get("phi_deg", 0.0)), math.radians(st.get("theta_deg", 0.0))
        m = dcm(phi, theta)  # local = m (x - centre): a local row r is at r @ m + centre
        strips, points = [], []
        for e in eqs:
            if e.kind in ("ring", "limit_cycle"):
                strips.append(_circle(float(e.location)) @ m + centre)
            elif e.kind == "sphere":
                c = _circle(float(e.location))
                for axes in ((0, 1, 2), (0, 2, 1), (2, 0, 1)):
                    strips.append(c[:, axes] @ m + centre)
            elif e.kind == "point":
                points.append(np.asarray(e.location, dtype=float) @ m + centre)
            elif e.kind == "line":
                y, z = (float(v) for v in e.location)
                strips.append(np.array([[-50.0, y, z], [50.0, y, z]]) @ m + centre)
        self.rec.log("swarm/pattern", rr.LineStrips3D(strips, colors=(150, 150, 150),
                                                      radii=0.03))
        self.rec.log("swarm/pattern_points", rr.Points3D(
            np.asarray(points).reshape(-1, 3), colors=(150, 150, 150), radii=0.25))
        obs = tables.get("obstacles") or []
        self.rec.log("swarm/obstacles", rr.Points3D(
            np.asarray([o["centre"] for o in obs], dtype=float).reshape(-1, 3),
            radii=[float(o["L_ob"]) for o in obs], colors=(120, 60, 160)))

    # ---------------------------------------------------------------- each tick

    def tick(self, t: float, ids: NDArray[np.int64], pos: Array, vel: Array, u: Array,
             min_sep: float, states: Mapping[int, str] | None = None) -> None:
        """One tick: the agents (N, 3) [m], their commands u (N, 3) or (N, 2)
        (speed, heading), the smallest separation [m]. Sampled every ``every`` sim
        seconds (the separation and the command as their worst since the last sample, so
        nothing is hidden), and buffered: FLUSH_TICKS samples go to rerun as columns in
        one call per entity (batched logging)."""
        self.sep_min = min(self.sep_min, min_sep)
        if self.trail_ids is None or not np.array_equal(self.trail_ids, ids):
            self.trail_ids = ids.copy()
            self.trail = np.repeat(np.asarray(pos, dtype=np.float32)[None], TRAIL, axis=0)
            self.next_log = -math.inf  # the swarm changed: show it now
        if t + 1e-9 < self.next_log:
            if u.shape[1] == 3:
                self.cmd_max = max(self.cmd_max, float(np.sqrt((u * u).sum(1)).max()))
            else:
                self.cmd_max = max(self.cmd_max, float(np.abs(u[:, 0]).max()))
            return
        self.next_log = t + self.every
        if u.shape[1] == 3:
            vec = u
        else:  # speed and heading: the commanded velocity
            vec = np.column_stack([u[:, 0] * np.cos(u[:, 1]), u[:, 0] * np.sin(u[:, 1]),
                                   np.zeros(u.shape[0])])
        if states:
            col = np.array([STATE_COLOURS[states.get(a, "ok")] for a in ids.tolist()],
                           dtype=np.uint8).reshape(-1, 3)
        else:
            col = np.broadcast_to(_OK, (ids.size, 3))
        b = self.buf
        b["t"].append(float(t))
        b["pos"].append(np.asarray(pos, dtype=np.float32))
        b["vec"].append(np.asarray(vec, dtype=np.float32))
        b["col"].append(col)
        b["sep"].append(self.sep_min if math.isfinite(self.sep_min) else math.nan)
        b["cmd"].append(max(self.cmd_max, float(np.sqrt(np.einsum("ij,ij->i", vec, vec)).max())
                            if vec.size else 0.0))
        self.sep_min, self.cmd_max = math.inf, 0.0
        self.trail[self.ticks % TRAIL] = pos  # a ring: the oldest row is overwritten
        self.ticks += 1
        if len(b["t"]) >= self.flush_ticks or time.monotonic() >= self.flush_at:
            self._flush()

    def _flush(self) -> None:
        b = self.buf
        if not b["t"]:
            return
        rec = self.rec
        times = rr.TimeColumn("sim", duration=np.asarray(b["t"]))
        lengths = [p.shape[0] for p in b["pos"]]
        rec.send_columns("swarm/agents", indexes=[times], columns=rr.Points3D.columns(
            positions=np.concatenate(b["pos"]), colors=np.concatenate(b["col"]),
            radii=np.full(sum(lengths), 0.15, dtype=np.float32)).partition(lengths))
        rec.send_columns("swarm/commands", indexes=[times], columns=rr.Arrows3D.columns(
            origins=np.concatenate(b["pos"]), vectors=np.concatenate(b["vec"]),
            colors=np.concatenate(b["col"])).partition(lengths))
        sep = np.asarray(b["sep"])
        ok = np.isfinite(sep)
        if ok.any():
            rec.send_columns("metrics/min_separation", indexes=[rr.TimeColumn(
                "sim", duration=np.asarray(b["t"])[ok])], columns=rr.Scalars.columns(
                    scalars=sep[ok]))
        rec.send_columns("metrics/max_command", indexes=[times],
                         columns=rr.Scalars.columns(scalars=np.asarray(b["cmd"])))
        self.flushes += 1
        if self.flushes % TRAIL_FLUSHES == 1 or self.flush_ticks > FLUSH_TICKS:  # trails
            self._at(b["t"][-1])
            ring = np.roll(self.trail, -(self.ticks % TRAIL), axis=0)  # oldest first
            rec.log("swarm/trails", rr.LineStrips3D(np.swapaxes(ring, 0, 1),
                                                    colors=b["col"][-1], radii=0.02))
        for k in b:
            b[k].clear()
        self.flush_at = time.monotonic() + FLUSH_WALL

    def scalar(self, t: float, name: str, value: float) -> None:
        if value is not None and math.isfinite(value):
            self._at(t)
            self.rec.log(name, rr.Scalars(float(value)))

    def stage(self, s: Mapping[str, Any]) -> None:
        """A stage's certificates, drawn over [t0, t1]: X_min, the force bound, and its
        pattern error at t1."""
        for name, key in (("metrics/x_min", "x_min"), ("metrics/force_bound", "force_bound")):
            v = s.get(key)
            if v is not None and math.isfinite(v):
                for t in (s["t0"], s["t1"]):
                    self.scalar(t, name, v)
        p = s.get("pattern") or {}
        self.scalar(s["t1"], "metrics/pattern_error", p.get("pattern_error"))

    def event(self, t: float, kind: str, text: str) -> None:
        self._flush()  # what led up to it is shown with it
        self._at(t)
        level = "WARN" if kind in ("collision", "fail", "refusal", "bad_message",
                                   "formation_late") else "INFO"
        self.rec.log("events", rr.TextLog(f"{kind}: {text}", level=level))

