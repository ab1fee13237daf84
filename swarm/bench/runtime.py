"""``swarm bench runtime``: the distributed runtime against raw transports, in one run.

* ``rtt``: the sense -> command round trip through a real ``swarm agent`` process (decode,
  the law, encode, over a zenoh router on 127.0.0.1), against raw zenoh-python ping-pong
  (a pong process echoing through a FIFO channel: no codec, no law) and a raw TCP socket
  echo, back to back and paced at 50 Hz, in interleaved rounds (a slow spell of the
  machine hits all three alike); p50 and p99 [ms]; ``rtt_ratio_vs_zenoh_p50``.
  ``cpu_ratio_vs_zenoh_20hz``: the CPU time one message costs the agent process against
  the pong process, paced at an agent's 20 Hz (what bounds ``max_agents_realtime``).
  ``rtt_one_core``: the same with every process on one core (the round trip is then the
  CPU work on its path, without the hypervisor's wake-up of an idle virtual CPU),
  ``rtt_ratio_vs_zenoh_p50_one_core``.
* ``lockstep``: control ticks per second of a 30-agent lockstep run (Fig. 4.14's ring) and
  ``rss_mb_per_agent``: each agent process's resident and proportional set size (PSS counts
  shared pages, such as the interpreter's and numba's, once per sharer) [MB].
* ``realtime``: for a rising number of agents at a 20 Hz control rate, whether the
  realtime mode keeps every command (none late, none lost) with p99 loop latency under one
  period; ``max_agents_realtime`` the largest that does (tried up to 150, past the target
  of 100: ``REALTIME_NS``). ``max_agents_realtime_floor``: the
  same with ``swarm.bench.floor`` processes, which answer each sense message with a zero
  command and do nothing else (no decoding, no law): the baseline of the bus, the world
  and one process per agent on this machine, tried from the size the agents reached.
  ``max_agents_realtime_raw_zenoh``: the same criterion for raw zenoh-python alone, the
  platform's own limit: a pinger (this process) puts one message the size of a sense
  message to each of N pong processes every 50 ms, through a ``swarm router``, and each
  echoes a message the size of a command (no codec, no world, no agent loop); tried from
  the size the floor reached, up to 200 (``RAW_NS``). Each run also says where the CPU
  went: by role [cores], per agent and control tick [us] and the machine's idle share
  [%], for ours and the floor in the steady state (all joined, past the start).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm.bench import latency_stats, peers
from swarm.up import free_endpoint, up_scenario
from swarm_protocol.bus import Inbox
from swarm_protocol.keys import Keys
from swarm_protocol.messages import EXAMPLES, Command, Join, Sense, Welcome, decode, encode


class StampedInbox(Inbox):
    """An inbox whose items are ``(when it came [s, perf_counter], item)``, stamped on the
    thread that delivers it (a benchmark's or a test's listener)."""

    def put(self, item: Any) -> None:
        super().put((time.perf_counter(), item))


ROUNDS = 5  # the round-trip figures are gathered in this many interleaved rounds


def _loop(send, recv, n: int, paced_hz: float | None) -> list[float]:
    out = []
    period = 1.0 / paced_hz if paced_hz else 0.0
    nxt = time.perf_counter()
    for _ in range(n):
        if period:
            nxt += period
            time.sleep(max(0.0, nxt - time.perf_counter()))
        t0 = time.perf_counter()
        send()
        recv()
        out.append(1e3 * (time.perf_counter() - t0))
    return out


def _stop(procs, timeout: float = 5.0) -> None:
    """Terminate processes, then kill those still there after ``timeout`` [s] each."""
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()


def _cpu_s(pid: int) -> float:
    """CPU time a process's threads have run, all of them [s] (the scheduler's own count,
    /proc/PID/task/*/schedstat, in ns: the 10 ms ticks of /proc/PID/stat are too coarse for
    a process that runs 1 ms at a time)."""
    total = 0
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
                total += int(f.read().split()[0])
        except (OSError, ValueError, IndexError):  # a thread that just ended
            pass
    return total / 1e9


def bench_rtt(n: int = 2000, n_paced: int = 250, n_cpu: int = 400) -> dict[str, Any]:
    from swarm_protocol.zenoh_bus import ZenohBus, open_router

    endpoint = free_endpoint()
    router = open_router(endpoint)
    procs: list[subprocess.Popen] = []
    out: dict[str, Any] = {"payload_bytes": len(encode(EXAMPLES["sense"]))}
    try:
        with ZenohBus(endpoint) as bus:
            keys = Keys("bench")
            inbox = Inbox()
            # ---- ours: a real agent process; this process plays the world
            bus.subscribe(keys.join_as(0), inbox)  # it asks for id 0, on its own key
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "swarm", "agent", "--connect", endpoint, "--swarm",
                 "bench", "--id", "0", "--quiet"], stdin=subprocess.DEVNULL))
            join = decode(inbox.get(60.0)[1], Join)
            bus.subscribe(keys.cmd(0), inbox)
            bus.subscribe(keys.heartbeat(0), inbox)
            tables = EXAMPLES["welcome"].tables
            bus.put(keys.welcome(join.nonce), encode(Welcome(
                nonce=join.nonce, id=0, tick=0, t=0.0, model="point_mass", n_input=3,
                tables=tables, formation=0, clock="lockstep", speed=1.0, watchdog=1e9,
                heartbeat=10.0, world_lost="wait", world_timeout=1e9,
                router_timeout=1e9)))
            inbox.get(30.0)  # the first heartbeat: ready
            sense = EXAMPLES["sense"]
            tick = [0]

            def send_sense():
                tick[0] += 1
                bus.put(keys.sense(0), encode(Sense(
                    tick=tick[0], t=0.0, t_now=0.0, id=0, pos=sense.pos, vel=sense.vel,
                    nbr_ids=sense.nbr_ids, nbr_pos=sense.nbr_pos, nbr_vel=sense.nbr_vel,
                    formation=0)))

            def recv_cmd():
                while True:
                    key, payload = inbox.get(10.0)
                    if key == keys.cmd(0):
                        decode(payload, Command)
                        return

            # ---- raw zenoh ping-pong (same payload size, no codec, no law)
            pong = subprocess.Popen(peers.command("zenoh-pong", endpoint),
                                    stdout=subprocess.PIPE, text=True)
            procs.append(pong)
            pong.stdout.readline()
            pongs = Inbox()
            bus.subscribe("bench/pong", pongs)
            payload = encode(EXAMPLES["sense"])
            time.sleep(0.5)  # the pong's subscription reaches the router
            # ---- raw TCP echo
            tcp = subprocess.Popen(peers.command("tcp-pong"), stdout=subprocess.PIPE,
                                   text=True)
            procs.append(tcp)
            port = int(tcp.stdout.readline())
            with socket.create_connection(("127.0.0.1", port)) as c:
                c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                frame = len(payload).to_bytes(4, "little") + payload
                f = c.makefile("rb")
                pairs = {
                    "ours": (send_sense, recv_cmd),
                    "zenoh": (lambda: bus.put("bench/ping", payload), lambda: pongs.get(10.0)),
                    "tcp": (lambda: c.sendall(frame), lambda: f.read(len(frame))),
                }
                # interleaved rounds: a slow spell of this shared machine hits all three
                samples = {k: {"back_to_back": [], "paced_50hz": []} for k in pairs}
                for snd, rcv in pairs.values():
                    _loop(snd, rcv, 100, None)  # warm up
                for _ in range(ROUNDS):
                    for k, (snd, rcv) in pairs.items():
                        samples[k]["back_to_back"] += _loop(snd, rcv, n // ROUNDS, None)
                        samples[k]["paced_50hz"] += _loop(snd, rcv, n_paced // ROUNDS, 50.0)
                for k, modes in samples.items():
                    out[k] = {m: latency_stats(v) for m, v in modes.items()}
                # what one message costs the answering process at an agent's 20 Hz: its
                # CPU time (all threads, user + system) over n_cpu paced round trips
                out["cpu_us_per_message_20hz"] = {}
                for k, proc in (("ours", procs[0]), ("zenoh", pong)):
                    c0 = _cpu_s(proc.pid)
                    _loop(*pairs[k], n_cpu, 20.0)
                    out["cpu_us_per_message_20hz"][k] = 1e6 * (_cpu_s(proc.pid) - c0) / n_cpu
    finally:
        _stop(procs)
        router.close()
    out["rtt_ratio_vs_zenoh_p50"] = (out["ours"]["back_to_back"]["p50_ms"]
                                     / out["zenoh"]["back_to_back"]["p50_ms"])
    out["rtt_ratio_vs_zenoh_p50_paced"] = (out["ours"]["paced_50hz"]["p50_ms"]
                                           / out["zenoh"]["paced_50hz"]["p50_ms"])
    cpu = out["cpu_us_per_message_20hz"]
    out["cpu_ratio_vs_zenoh_20hz"] = cpu["ours"] / cpu["zenoh"] if cpu["zenoh"] else None
    return out


def bench_rtt_one_core(cpu: int = 0, **sizes: int) -> dict[str, Any]:
    """:func:`bench_rtt` with every process of it (this benchmark's own, with the router in
    it, the agent, the pong, the echo) on one core, ``cpu``: the round trip is then the
    sum of the CPU work on its path, and the ratio is that of the work (spread over two
    virtual CPUs a round trip also waits for the hypervisor to wake the other, idle one at
    each hand-over, which varies by machine and hour). Run in a fresh interpreter: zenoh's
    runtime threads take the affinity of the thread that starts them, once per process."""
    proc = subprocess.run(peers.command("rtt-one-core", str(cpu), json.dumps(sizes)), text=True,
                          stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, timeout=900,
                          check=True)
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["cpu"] = cpu
    return out


def _memory(pid: int) -> tuple[float, float]:
    """(RSS, PSS) of a process [MB]."""
    rss = pss = 0.0
    with open(f"/proc/{pid}/smaps_rollup") as f:
        for line in f:
            if line.startswith("Rss:"):
                rss = int(line.split()[1]) / 1024
            elif line.startswith("Pss:"):
                pss = int(line.split()[1]) / 1024
    return rss, pss


def _up(n: int, overrides: list[str], clock: str, run_dir: Path, measure=None, **options):
    return up_scenario("fig4_14_ring", [f"agents.n={n}", *overrides], run_dir,
                       on_start=measure, clock=clock, **options)


def bench_lockstep(n: int = 30, t_end: float = 10.0) -> dict[str, Any]:
    mem: list[tuple[float, float]] = []

    def measure(procs):
        import threading

        def sample():  # every agent's memory, the last reading while the run goes on
            last: dict[str, tuple[float, float]] = {}
            while procs.procs.get("world") is None or procs.procs["world"].poll() is None:
                time.sleep(0.5)
                for name, p in list(procs.procs.items()):
                    if name.startswith("agent-") and p.poll() is None:
                        try:
                            last[name] = _memory(p.pid)
                        except OSError:
                            pass
            mem.extend(last.values())

        threading.Thread(target=sample, daemon=True).start()

    with tempfile.TemporaryDirectory() as d:
        out = _up(n, [f"t_end={t_end}"], "lockstep", Path(d), measure)
    time.sleep(1.0)  # the sampler's last round
    rt = out["runtime"]
    rss = [m[0] for m in mem]
    pss = [m[1] for m in mem]
    return {"n": n, "ticks": rt["ticks"], "wall_s": rt["wall_s"],
            "ticks_per_s": rt["ticks"] / rt["wall_s"] if rt["wall_s"] else None,
            "rss_mb_per_agent": float(np.mean(rss)) if rss else None,
            "pss_mb_per_agent": float(np.mean(pss)) if pss else None,
            "agents_measured": len(mem)}


#: Fig. 4.14's agents on the bounded ring of Eq. 5.6 (its force stays small at a 20 Hz
#: sampled control, where the cubic pitchfork's far field would not)
BOUNDED_20HZ = ['steering={kind="bounded_ring", r=10.0, Ch=2.0, Cz=2.0}', "control.dt=0.05",
                "integration.dt=0.01", "runtime.join_timeout=600"]


#: the swarm sizes bench_realtime tries, in order (it stops at the first that fails):
#: past the target of 100, so that the figure says by how much it is met
REALTIME_NS = (10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 110, 120, 135, 150)


PERIOD_MS = 50.0  # the realtime sweeps' control period (20 Hz) [ms]


def _passes(missing: int, loop_ms: dict | None) -> bool:
    """The realtime criterion: nothing missing, p99 loop latency under one period."""
    return bool(missing == 0 and loop_ms is not None and loop_ms["p99"] < PERIOD_MS)


def _sweep(ns, run) -> dict[str, Any]:
    """``run(n)`` (a dict with ``ok``) for each size in turn, stopping at the first that
    fails; the runs and ``max_agents_realtime``, the largest that passed."""
    out: dict[str, Any] = {"control_hz": 1e3 / PERIOD_MS, "runs": {}}
    best = 0
    for n in ns:
        out["runs"][str(n)] = r = run(n)
        if not r["ok"]:
            break
        best = n
    out["max_agents_realtime"] = best
    return out


def _sizes_from(ns, best: int) -> list[int]:
    """The sizes of ``ns`` (ascending) from the largest one below ``best`` on (all if
    none is below): a baseline tried from just under the size the one before it reached,
    so that one slow spell of the machine at the first size tried does not read as 0."""
    below = [n for n in ns if n < best]
    start = below[-1] if below else ns[0]
    return [n for n in ns if n >= start]


def _machine_idle() -> tuple[int, int]:
    """(idle + iowait, all) of this machine's CPU time so far [jiffies] (/proc/stat)."""
    with open("/proc/stat") as f:
        ticks = [int(x) for x in f.readline().split()[1:]]
    return ticks[3] + ticks[4], sum(ticks)


class _CpuMeter:
    """CPU by role (role -> pids) from its making to :meth:`read`: ``cores`` [cores],
    ``cpu_s`` [s] by role, and the share of the machine's CPU time that went idle
    meanwhile, ``idle_pct`` [%] (0: both cores saturated)."""

    def __init__(self, roles: dict[str, list[int]]):
        self.roles = roles
        self.idle0, self.all0 = _machine_idle()
        self.cpu0 = self._cpu()
        self.wall0 = time.perf_counter()

    def _cpu(self) -> dict[str, float]:
        return {r: sum(map(_cpu_s, pids)) for r, pids in self.roles.items()}

    def read(self) -> dict[str, Any]:
        wall = time.perf_counter() - self.wall0
        cpu = {r: c - self.cpu0[r] for r, c in self._cpu().items()}
        idle, all_ = _machine_idle()
        idle, all_ = idle - self.idle0, all_ - self.all0
        return {"cores": {r: c / wall for r, c in cpu.items()}, "cpu_s": cpu,
                "idle_pct": 100.0 * idle / all_ if all_ > 0 else None}


def _steady_cpu(procs: Any, run_dir: Path, n: int, t_end: float, out: dict) -> None:
    """A realtime run's steady state, into ``out``: once the world has logged all ``n``
    joins (its clock starts then), past the start's transient (``0.2 t_end``), CPU by role
    over ``0.5 t_end`` of wall time and each agent's CPU per control tick (one sense
    message in, one command out) [us]. The joins (n processes loading numpy and the law)
    would otherwise count as the run's load."""
    log = run_dir / "world.log"
    deadline = time.monotonic() + 600.0
    while time.monotonic() < deadline:
        try:
            if log.read_text(errors="replace").count(" joined (") >= n:
                break
        except OSError:
            pass
        time.sleep(0.1)
    else:
        return
    time.sleep(0.2 * t_end)
    pids = {name: p.pid for name, p in list(procs.procs.items())}
    roles = {"agents": [pid for name, pid in pids.items() if name.startswith("agent-")],
             "world": [pids["world"]], "router": [pids["router"]]}
    try:
        meter = _CpuMeter(roles)
        time.sleep(0.5 * t_end)
        w = meter.read()
    except OSError:  # a process ended within the window: no steady state to report
        return
    out["steady"] = {"cores": w["cores"], "idle_pct": w["idle_pct"], "agent_cpu_us_per_tick":
                     1e6 * w["cores"]["agents"] * PERIOD_MS / 1e3 / max(1, len(roles["agents"]))}


def bench_realtime(ns=REALTIME_NS, t_end: float = 10.0, floor: bool = False) -> dict[str, Any]:
    """Realtime at 20 Hz: every command back (none unanswered before the last tick), p99
    loop latency (sense sent -> command back) under one period. Stops at the first N that
    fails. ``floor``: with ``swarm.bench.floor`` processes instead of agents (each
    answers a zero command, decoding nothing, no law), the baseline: what the bus, the
    world and a process per agent sustain with no agent work. Each run's steady state:
    :func:`_steady_cpu`."""
    import threading

    def run(n: int) -> dict[str, Any]:
        steady: dict[str, Any] = {}
        with tempfile.TemporaryDirectory() as d:
            thread: threading.Thread | None = None

            def measure(procs: Any) -> None:  # the launcher calls it once, at the start
                nonlocal thread
                thread = threading.Thread(target=_steady_cpu, daemon=True,
                                          args=(procs, Path(d), n, t_end, steady))
                thread.start()

            res = _up(n, [f"t_end={t_end}", *BOUNDED_20HZ], "realtime", Path(d), measure,
                      agent_module="swarm.bench.floor" if floor else None)
            if thread is not None:
                thread.join(10.0)
        rt = res["runtime"]
        return {"commands_received": rt["commands_received"], "sense_sent": rt["sense_sent"],
                "commands_unanswered": rt["commands_unanswered"], "loop_ms": rt["loop_ms"],
                "ok": _passes(rt["commands_unanswered"], rt["loop_ms"]), **steady}

    return {"floor": floor, **_sweep(ns, run)}


#: the sizes the raw zenoh fan-out tries (from the floor's), past the target
RAW_NS = (*REALTIME_NS, 175, 200)


def _fan_out_run(n: int, t_end: float, python: str = sys.executable) -> dict[str, Any]:
    """One raw zenoh fan-out run at 20 Hz (see the module docstring): the loop latency of
    each echo (ping put -> echo here) [ms], the echoes missing, CPU by role [cores]."""
    from swarm_protocol.zenoh_bus import ZenohBus

    period = PERIOD_MS / 1e3
    endpoint = free_endpoint()
    ids = np.arange(n)
    others = ids != 0
    rng = np.random.default_rng(0)
    pos, vel = rng.uniform(-10, 10, (n, 3)), rng.normal(size=(n, 3))
    # the payloads of the run's messages: a sense message with n - 1 neighbours, a command
    sense = encode(Sense(tick=1, t=0.05, t_now=0.05, id=0, pos=pos[0], vel=vel[0],
                         nbr_ids=ids[others], nbr_pos=pos[others], nbr_vel=vel[others],
                         formation=0))
    cmd_size = len(encode(Command(tick=1, id=0, u=np.zeros(3), mode="law", formation=0)))
    router = subprocess.Popen([python, "-m", "swarm", "router", "--listen", endpoint],
                              stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    pongs: list[subprocess.Popen] = []
    try:
        router.stderr.readline()  # listening
        with ZenohBus(endpoint) as bus:
            got = StampedInbox(capacity=1 << 22)
            bus.subscribe("bench/fan/*/pong", got)
            for i in range(n):
                bus.declare(f"bench/fan/{i}/ping")
                pongs.append(subprocess.Popen(
                    peers.command("zenoh-fan-pong", endpoint, str(i), str(cmd_size),
                                  python=python),
                    stdin=subprocess.DEVNULL))
            hello: set[str] = set()
            deadline = time.monotonic() + 120.0
            while len(hello) < n and time.monotonic() < deadline:
                item = got.get(1.0)
                if item is not None:
                    hello.add(item[1][0])
            if len(hello) < n:
                raise RuntimeError(f"raw fan-out: {len(hello)} of {n} pongs came up")

            def tick(k: int) -> float:
                t0 = time.perf_counter()
                head = k.to_bytes(4, "little")
                for i in range(n):
                    bus.put(f"bench/fan/{i}/ping", head + i.to_bytes(4, "little") + sense)
                return t0

            tick(0)  # a rehearsal, as the realtime world's (routes settle), not counted
            time.sleep(1.0)
            got.drain()
            ticks = round(t_end / period)
            sent: dict[int, float] = {}
            roles = {"pongs": [p.pid for p in pongs], "pinger": [os.getpid()],
                     "router": [router.pid]}
            meter = _CpuMeter(roles)
            nxt = time.perf_counter()
            for k in range(1, ticks + 1):
                nxt += period
                time.sleep(max(0.0, nxt - time.perf_counter()))
                sent[k] = tick(k)
            cpu = meter.read()
            time.sleep(1.0)  # the last echoes
            echoes = got.drain()
    finally:
        _stop((*pongs, router), 10.0)
    lat = [1e3 * (t - sent[k]) for t, (_, payload) in echoes
           if (k := int.from_bytes(payload[:4], "little")) in sent]
    return {"loop_ms": {"p50": float(np.percentile(lat, 50)),
                        "p99": float(np.percentile(lat, 99)), "max": max(lat)} if lat else None,
            "echoes": len(lat), "missing": ticks * n - len(lat),
            "cores": cpu["cores"], "idle_pct": cpu["idle_pct"],
            "pong_cpu_us_per_message": 1e6 * cpu["cpu_s"]["pongs"] / (ticks * n)}


def bench_realtime_raw(ns=RAW_NS, t_end: float = 10.0) -> dict[str, Any]:
    """Raw zenoh-python's fan-out at 20 Hz, the platform's limit by
    :func:`bench_realtime`'s criterion (every echo back, p99 under one period); stops at
    the first N that fails."""
    def run(n: int) -> dict[str, Any]:
        r = _fan_out_run(n, t_end)
        return {**r, "ok": _passes(r["missing"], r["loop_ms"])}

    return _sweep(ns, run)


def bench_latency(n: int = 10, latency: float = 0.05, t_end: float = 10.0,
                  rounds: int = 2) -> dict[str, Any]:
    """Realtime with latency on every downlink: how late each packet left the world
    against its scheduled arrival (measured minus configured delay), with the world at its
    default priority (SCHED_FIFO where permitted: ``rt_priority`` says what it had) and,
    the baseline, at an ordinary one (``--rt-priority 0``), in interleaved rounds; each
    figure the worst round's."""
    runs: dict[str, list] = {"default": [], "ordinary": []}
    rt_priority = None
    for _ in range(rounds):
        for name, prio in (("default", None), ("ordinary", 0)):
            with tempfile.TemporaryDirectory() as d:
                res = _up(n, [f"t_end={t_end}", *BOUNDED_20HZ, f"network.latency={latency}",
                              "network.uplink_latency=0.0"], "realtime", Path(d),
                          rt_priority=prio)
            runs[name].append(res["runtime"]["delivery_error_ms"])
            if prio is None:
                rt_priority = res["runtime"]["rt_priority"]
    worst = {name: {q: max(r[q] for r in rs) for q in ("p50", "p99", "max")}
             for name, rs in runs.items()}
    return {"n": n, "latency_s": latency, "rt_priority": rt_priority, "runs": runs,
            "delivery_error_ms": worst["default"],
            "delivery_error_ms_ordinary": worst["ordinary"]}


def bench_runtime(quick: bool = False) -> dict[str, Any]:
    os.environ.setdefault("RERUN", "off")
    out: dict[str, Any] = {"what": "runtime"}
    # quick: that each part runs and reports its figures (the suite's time), not figures
    out["rtt"] = bench_rtt(n=100 if quick else 2000, n_paced=20 if quick else 250,
                           n_cpu=20 if quick else 400)
    out["rtt_ratio_vs_zenoh_p50"] = out["rtt"]["rtt_ratio_vs_zenoh_p50"]
    out["cpu_ratio_vs_zenoh_20hz"] = out["rtt"]["cpu_ratio_vs_zenoh_20hz"]
    out["rtt_one_core"] = bench_rtt_one_core(  # quick: that it runs (the suite's time)
        n=100 if quick else 2000, n_paced=10 if quick else 250, n_cpu=10 if quick else 400)
    out["rtt_ratio_vs_zenoh_p50_one_core"] = out["rtt_one_core"]["rtt_ratio_vs_zenoh_p50"]
    out["lockstep"] = bench_lockstep(n=6 if quick else 30, t_end=1.0 if quick else 10.0)
    out["rss_mb_per_agent"] = out["lockstep"]["rss_mb_per_agent"]
    out["pss_mb_per_agent"] = out["lockstep"]["pss_mb_per_agent"]
    rt = bench_realtime(ns=(5,) if quick else REALTIME_NS,
                        t_end=2.0 if quick else 10.0)
    out["realtime"] = rt
    out["max_agents_realtime"] = rt["max_agents_realtime"]
    # the baselines from just under the size the one before reached
    best = rt["max_agents_realtime"]
    fl = bench_realtime(ns=(5,) if quick else _sizes_from(REALTIME_NS, best),
                        t_end=2.0 if quick else 10.0, floor=True)
    out["realtime_floor"] = fl
    out["max_agents_realtime_floor"] = fl["max_agents_realtime"]
    best = max(best, fl["max_agents_realtime"])
    raw = bench_realtime_raw(ns=(5,) if quick else _sizes_from(RAW_NS, best),
                             t_end=2.0 if quick else 10.0)
    out["realtime_raw_zenoh"] = raw
    out["max_agents_realtime_raw_zenoh"] = raw["max_agents_realtime"]
    out["latency"] = lat = bench_latency(n=5 if quick else 10, t_end=1.0 if quick else 10.0,
                                         rounds=1 if quick else 2)
    err, ordinary = lat["delivery_error_ms"], lat["delivery_error_ms_ordinary"]
    out["latency_error_p50_ms"], out["latency_error_p99_ms"] = err["p50"], err["p99"]
    out["latency_error_p99_ms_ordinary"] = ordinary["p99"]
    out["latency_rt_priority"] = lat["rt_priority"]
    return out


def table(result: dict) -> str:
    r = result["rtt"]
    rows = ["| transport | back to back p50 / p99 [ms] | paced 50 Hz p50 / p99 [ms] |",
            "|---|---:|---:|"]
    for where, rr in (("", r), (", one core", result["rtt_one_core"])):
        for k in ("ours", "zenoh", "tcp"):
            b, p = rr[k]["back_to_back"], rr[k]["paced_50hz"]
            rows.append(f"| {k}{where} | {b['p50_ms']:.3f} / {b['p99_ms']:.3f} | "
                        f"{p['p50_ms']:.3f} / {p['p99_ms']:.3f} |")
    ls = result["lockstep"]
    rows.append("")
    rows.append(f"rtt_ratio_vs_zenoh_p50 {result['rtt_ratio_vs_zenoh_p50']:.2f} (one core "
                f"{result['rtt_ratio_vs_zenoh_p50_one_core']:.2f}); lockstep "
                f"{ls['ticks_per_s']:.0f} ticks/s at N = {ls['n']}; rss "
                f"{ls['rss_mb_per_agent']:.0f} MB (pss {ls['pss_mb_per_agent']:.0f} MB) per "
                f"agent; max_agents_realtime {result['max_agents_realtime']} (floor "
                f"{result['max_agents_realtime_floor']}, raw zenoh "
                f"{result['max_agents_realtime_raw_zenoh']}); cpu per message "
                f"at 20 Hz {r['cpu_us_per_message_20hz']['ours']:.0f} us (zenoh pong "
                f"{r['cpu_us_per_message_20hz']['zenoh']:.0f} us)")
    lat = result["latency"]
    prio = (f"SCHED_FIFO {lat['rt_priority']}" if lat["rt_priority"]
            else "an ordinary priority")
    rows += ["", f"injected latency ({lat['latency_s'] * 1e3:.0f} ms, {lat['n']} agents), "
             "measured minus configured: p50 / p99 "
             f"{result['latency_error_p50_ms']:.2f} / {result['latency_error_p99_ms']:.2f} ms "
             f"(the world at {prio}); at an ordinary priority p99 "
             f"{result['latency_error_p99_ms_ordinary']:.2f} ms"]
    rows += ["", "| realtime at 20 Hz | N | loop p50 / p99 [ms] | CPU per agent and tick "
             "[us] | cores: agents, world, router | idle [%] |", "|---|---:|---:|---:|---:|---:|"]
    for name, key, who in (("agents", "realtime", ("agents", "world", "router")),
                           ("floor", "realtime_floor", ("agents", "world", "router")),
                           ("raw zenoh", "realtime_raw_zenoh", ("pongs", "pinger", "router"))):
        for n, run in result[key]["runs"].items():
            lat, st = run.get("loop_ms"), run.get("steady", run)
            per = st.get("agent_cpu_us_per_tick", run.get("pong_cpu_us_per_message"))
            cores = st.get("cores")
            rows.append(
                f"| {name} | {n} | " + (f"{lat['p50']:.1f} / {lat['p99']:.1f}" if lat else "-")
                + " | " + (f"{per:.0f}" if per is not None else "-") + " | "
                + (" / ".join(f"{cores[w]:.2f}" for w in who) if cores else "-") + " | "
                + (f"{st['idle_pct']:.0f}" if st.get("idle_pct") is not None else "-") + " |")
    return "\n".join(rows)
