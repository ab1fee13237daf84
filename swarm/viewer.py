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
* Scalars, each with its colour and legend name (SERIES): ``metrics/min_separation``
  [m] with ``metrics/d_collision`` (the safety distance) and ``metrics/x_min/stage_K``
  (Eqs. 5.13 / 5.26, one series per stage, drawn only where positive);
  ``metrics/max_command`` [N or m/s] with ``metrics/force_bound/stage_K`` (Eq. 5.16,
  only where finite) and ``metrics/u_max`` (the actuator limit); ``metrics/energy`` [J]
  (Eq. 3.52, where the run samples it); ``metrics/pattern_error`` [m] (a point at each
  stage's end); ``link/loss`` and ``link/loop_ms`` (distributed runs).
* ``events``: TextLog, each line led by its sim time (commands, acknowledgements,
  refusals, joins, failures, collisions; and the view's notes: a certificate that
  assures nothing in a stage, no actuator limit).

The swarm is sampled every ``every`` sim seconds (0.1 s: 10 Hz), the separation and the
command as their worst since the last sample; the flight record keeps every tick.

A blueprint lays out the 3D view, the time series (each with its unit, all over the
same time range) and the log. Sinks (:class:`swarm.sinks.Sinks`): spawn a viewer, connect
to a running one (gRPC URL), save an ``.rrd`` file, serve the web viewer
(:class:`WebServer`, which outlives the recording's clean end so a finished run stays on
screen); several at once.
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

from agent.core.build import SPEED_HEADING_MODELS, build_steering, pattern_term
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


#: every time series shows the same range: from t = 0 to the time cursor
_LINKED = rrb.TimeAxis(view_range=rr.TimeRange(
    start=rr.TimeRangeBoundary.absolute(seconds=0.0),
    end=rr.TimeRangeBoundary.cursor_relative(seconds=0.0)))

#: (colour, legend name) of each series; a stage's certificate is one series per stage
#: (metrics/x_min/stage_K), so no line joins one stage's value to the next's
SERIES = {
    "metrics/min_separation": ((46, 160, 67), "min separation"),
    "metrics/d_collision": ((214, 39, 40), "safety distance d_collision"),
    "metrics/x_min": ((188, 189, 34), "X_min (Eq. 5.13/5.26)"),
    "metrics/max_command": ((214, 39, 40), "max |u|"),
    "metrics/force_bound": ((148, 103, 189), "force bound (Eq. 5.16)"),
    "metrics/u_max": ((20, 20, 20), "actuator limit u_max"),
    "metrics/energy": ((140, 86, 75), "E (Eq. 3.52)"),
    "metrics/pattern_error": ((31, 119, 180), "pattern error"),
    "link/loop_ms": ((23, 190, 207), "control loop delay (median)"),
    "link/loss": ((127, 127, 127), "sense messages lost (share)"),
}


def _blueprint(unit: str = "N or m/s", link: bool = True) -> rrb.Blueprint:
    """The layout: the 3-D swarm; each time series with its unit on one shared time
    axis (separation with the safety distance and X_min; the command with its bound and
    the actuator limit; energy; pattern error; with ``link`` (a distributed run) the
    link's delay and loss apart); the events, each line led by its sim time. ``unit``:
    the command's ([N] for a force, [m/s] for a speed/heading vehicle's V_d)."""
    def series(name: str, *contents: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, contents=list(contents), axis_x=_LINKED)

    log_columns = rrb.TextLogColumns(
        timeline_columns=[rrb.encodings.TimelineColumn("sim", visible=False),  # in the text
                          rrb.encodings.TimelineColumn("log_time", visible=False),
                          rrb.encodings.TimelineColumn("log_tick", visible=False)],
        text_log_columns=[rrb.encodings.TextLogColumn("LogLevel"),
                          rrb.encodings.TextLogColumn("Body"),
                          rrb.encodings.TextLogColumn("EntityPath", visible=False)])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="swarm [m]", origin="swarm"),
                rrb.TextLogView(name="events", origin="events",
                                columns=log_columns),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                series("separation [m]", "metrics/min_separation", "metrics/d_collision",
                       "metrics/x_min/**"),
                series(f"command [{unit}]", "metrics/max_command", "metrics/force_bound/**",
                       "metrics/u_max"),
                series("energy E [J]", "metrics/energy"),
                series("pattern error [m] (at each stage's end)", "metrics/pattern_error"),
                *([rrb.Horizontal(series("link: control loop delay [ms]", "link/loop_ms"),
                                  series("link: sense loss [share, 0-1]", "link/loss"))]
                  if link else []),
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


class WebServer:
    """rerun's web viewer, served from a child process (it dies with this one, SIGKILL
    included): the page on ``port``, the recording's gRPC proxy on a free port, both on
    ``bind``. Recordings stream to :attr:`proxy`; the page at :attr:`page` shows them.
    It outlives a recording's end (:meth:`SwarmView.close`), so a finished run stays on
    screen, until :meth:`stop`."""

    def __init__(self, bind: str, port: int):
        self.bind = bind
        grpc = _free_port(bind)
        self.proc = _rerun(["--serve-web", "--bind", bind, "--port", str(grpc),
                            "--web-viewer-port", str(port),
                            "--server-memory-limit", SERVER_MEMORY], detach=False)
        for p in (grpc, port):
            _wait_listening(bind, p, self.proc)
        self.proxy = _proxy(bind, grpc)
        host = LOOPBACK if _is_any(bind) else bind
        self.page = f"http://{host}:{port}/?url={quote(self.proxy, safe='')}"

    def serve_until_interrupted(self, what: str) -> None:
        """Keep serving (``what``: the program's name, for its line) until Ctrl-C."""
        print(f"{what}: the rerun web viewer keeps the recording at {self.page} "
              "(Ctrl-C to stop)", file=sys.stderr, flush=True)
        try:
            while self.proc.poll() is None:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
        self.stop()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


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
        self.server: WebServer | None = None  # the web viewer's, if this view serves it
        self.web_url = None
        if sinks.spawn:  # a native viewer on SPAWN_PORT (or the one already there)
            if not _listening(sinks.bind, SPAWN_PORT):
                _rerun(["--bind", sinks.bind, "--port", str(SPAWN_PORT)], detach=True)
            out.append(rr.GrpcSink(_proxy(sinks.bind, SPAWN_PORT)))
        if sinks.web:
            self.server = WebServer(sinks.bind, sinks.web)
            out.append(rr.GrpcSink(self.server.proxy))
            self.web_url = self.server.page
            print(f"rerun web viewer: {self.web_url}"
                  f"{' (open to the network: ' + sinks.bind + ')' if sinks.open else ''}",
                  file=sys.stderr, flush=True)
        if out:
            self.rec.set_sinks(*out, default_blueprint=bp)
        for path, (colour, label) in SERIES.items():
            if path not in ("metrics/x_min", "metrics/force_bound", "metrics/pattern_error"):
                self._style(path, colour, label)
        colour, label = SERIES["metrics/pattern_error"]  # one value per stage: no line
        self.rec.log("metrics/pattern_error", rr.SeriesPoints(
            colors=[colour], names=[label], marker_sizes=[4.0]), static=True)
        self.u_max, self.d_collision = math.inf, 0.0  # the constant lines (setup)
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

    def serve_until_interrupted(self, what: str) -> None:
        """A finished run served to the web viewer (if this view serves it): keep
        serving until Ctrl-C, then stop."""
        if self.server is not None:
            self.server.serve_until_interrupted(what)

    def close(self, serving: bool = False) -> None:
        """End the recording: what is buffered sent, the stream flushed and closed (a
        viewer sees a complete recording, not a broken connection). The web viewer's
        server, if this view serves it, stops too unless ``serving`` (then
        :meth:`serve_until_interrupted` or the server's :meth:`WebServer.stop`)."""
        self._flush()
        self.rec.flush()
        self.rec.disconnect()
        if self.server is not None and not serving:
            self.server.stop()

    def setup_for(self, sc: Any, link: bool) -> None:
        """:meth:`setup` with scenario ``sc``'s vehicle, actuator limit and safety distance."""
        self.setup(sc["dynamics"]["model"], sc["actuator"]["u_max"],
                   sc["safety"]["d_collision"], link)

    def setup(self, model: str, u_max: float, d_collision: float, link: bool) -> None:
        """The run's vehicle and limits, once known: the command's unit ([N], or [m/s]
        for a speed/heading vehicle's V_d) in the layout, the actuator limit u_max and
        the safety distance drawn as lines (where finite and positive), the link's plots
        if ``link``."""
        unit = "m/s" if model in SPEED_HEADING_MODELS else "N"
        self.rec.send_blueprint(_blueprint(unit, link))
        self.u_max, self.d_collision = u_max, d_collision
        colour, label = SERIES["metrics/u_max"]
        self._style("metrics/u_max", colour, f"{label} = {u_max:g} {unit}")
        colour, label = SERIES["metrics/d_collision"]
        self._style("metrics/d_collision", colour, f"{label} = {d_collision:g} m")
        if not math.isfinite(u_max):
            self.note(0.0, "no actuator limit (u_max = inf): no limit line on the command")

    def _style(self, path: str, colour: tuple, label: str) -> None:
        self.rec.log(path, rr.SeriesLines(colors=[colour], names=[label]), static=True)

    def note(self, t: float, text: str) -> None:
        """A line in the events log, from the view itself (what a plot does not show)."""
        self._at(t)
        self.rec.log("events", rr.TextLog(f"t = {t:.2f} s  note: {text}", level="INFO"))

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
        for path, v in (("metrics/u_max", self.u_max), ("metrics/d_collision",
                                                        self.d_collision)):
            if math.isfinite(v) and v > 0:  # a constant, at the same times
                rec.send_columns(path, indexes=[times], columns=rr.Scalars.columns(
                    scalars=np.full(len(b["t"]), v)))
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
        """A stage's certificates, drawn over [t0, t1] where they guarantee something:
        X_min (Eq. 5.13/5.26) where positive, the force bound (Eq. 5.16) where finite,
        each stage its own series; otherwise a note in the events says why not. And its
        pattern error at t1."""
        k = s.get("index", 0)
        for name, key, what in (("metrics/x_min", "x_min", "X_min (Eq. 5.13/5.26)"),
                                ("metrics/force_bound", "force_bound",
                                 "the force bound (Eq. 5.16)")):
            v = s.get(key)
            if v is not None and math.isfinite(v) and v > 0:
                path = f"{name}/stage_{k}"
                self._style(path, *SERIES[name])
                for t in (s["t0"], s["t1"]):
                    self.scalar(t, path, v)
            else:
                why = ("an unbounded potential" if key == "force_bound" else
                       f"it is {v:.3g} m" if v is not None else "not defined here")
                self.note(s["t0"], f"stage {k} (t = {s['t0']:g}-{s['t1']:g} s): {what} "
                          f"assures nothing ({why}), not drawn")
        p = s.get("pattern") or {}
        self.scalar(s["t1"], "metrics/pattern_error", p.get("pattern_error"))

    def event(self, t: float, kind: str, text: str) -> None:
        self._flush()  # what led up to it is shown with it
        self._at(t)
        level = "WARN" if kind in ("collision", "fail", "refusal", "bad_message",
                                   "formation_late") else "INFO"
        self.rec.log("events", rr.TextLog(f"t = {t:.2f} s  {kind}: {text}", level=level))

