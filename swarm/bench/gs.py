"""``swarm bench gs``: the ground station's command delivery and its MAVLink bridge.

* ``delivery``: for 10, 50 and 100 agent processes (`swarm up`, real zenoh router on
  127.0.0.1, lockstep, the world paused so that sim time stands and only the command path
  runs), the wall time from a console's ``set`` (an Order put on the bus) to the world's
  report that every live agent has acknowledged the formation (OrderStatus "delivered"),
  p50 and p99 [ms], without and with 30 % loss each way on the command path (``net
  loss=0.3 path=command``); the ratio of each to the same swarm's lossless p50, and the
  copies the world sent per agent per formation (its re-sends: 1 is none).
* ``mavlink``: the bridge (the class ``swarm gs bridge`` runs) forwarding UAV telemetry
  bundles (ATTITUDE + LOCAL_POSITION_NED + VFR_HUD, as one vehicle sends them each tick)
  from the zenoh bus to a UDP socket, in MAVLink messages per second received, against
  pymavlink's own parse rate of the same bytes in the same run: the ratio says whether the
  bridge or a pymavlink ground station is the bottleneck (> 1: the ground station).
"""

from __future__ import annotations

import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from ground_station.bridge import Bridge, BridgeConfig
from ground_station.station import Station
from swarm.bench import latency_stats, peers
from swarm.up import free_endpoint, station_auth, up_scenario
from swarm_protocol.mavlink import AUTOPILOT, Endpoint

SCENARIO = "fig4_14_ring"
RADII = (3.0, 4.0)  # the formations sent, alternately: safe by the pre-flight check


def bench_delivery(n: int, commands: int = 20, loss: float = 0.3) -> dict[str, Any]:
    """Delivery latency for n agents (see the module docstring)."""
    out: dict[str, Any] = {"n": n}
    endpoint = free_endpoint()
    errors: list[str] = []

    def drive(procs) -> None:
        def go() -> None:
            from swarm_protocol.zenoh_bus import ZenohBus

            try:
                with ZenohBus(endpoint, auth=station_auth(procs.run_dir)) as bus:
                    st = Station(bus, deadline=60.0)
                    try:
                        _wait_fleet(st, n)
                        for name, p in (("lossless", 0.0), (f"loss_{loss:g}", loss)):
                            r = st.run(f"net loss={p} path=command")
                            if not r.ok:
                                raise RuntimeError(r.text)
                            ms = []
                            for k in range(commands):
                                t0 = time.perf_counter()
                                r = st.run(f"set r={RADII[k % 2]}")
                                ms.append(1e3 * (time.perf_counter() - t0))
                                if not r.ok or "delivered" not in r.text:
                                    raise RuntimeError(r.text)
                            out[name] = latency_stats(ms)
                        st.run("net loss=0 path=command")
                    finally:
                        st.run("resume")
                        st.close()
            except Exception as exc:  # reported in the result
                errors.append(repr(exc))

        threading.Thread(target=go, daemon=True).start()

    with tempfile.TemporaryDirectory() as d:
        res = up_scenario(SCENARIO, [f"agents.n={n}", "t_end=1.0", "schedule=[]",
                                     "runtime.join_timeout=600.0"],
                          Path(d) / "run", connect=endpoint, paused=True, on_start=drive)
    if errors:
        raise RuntimeError(f"bench gs delivery, {n} agents: {errors[0]}")
    fs = [f for f in res["runtime"]["formations"] if f["order"] is not None]  # the bench's
    base = out["lossless"]["p50_ms"]
    for i, k in enumerate(("lossless", f"loss_{loss:g}")):
        out[k]["ratio_p50_vs_lossless"] = out[k]["p50_ms"] / base
        group = fs[i * commands:(i + 1) * commands]
        # the ARQ's cost: copies sent per agent per formation (1 = none re-sent)
        out[k]["copies_per_agent"] = float(np.mean([f["copies_sent"] for f in group])) / n
    return out


def _wait_fleet(st: Station, n: int, timeout: float = 900.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        s = st.status
        if s is not None and sum(1 for a in s.fleet.get("agents", []) if a[1] == "ok") >= n:
            return
        time.sleep(0.1)
    raise RuntimeError(f"{n} agents did not join within {timeout:g} s")


def _bundles(k: int, systems: int = 10) -> list[tuple[int, bytes]]:
    eps = [Endpoint(s + 1, AUTOPILOT) for s in range(systems)]
    out = []
    for i in range(k):
        ep = eps[i % systems]
        t = 0.1 * (i // systems)
        out.append((ep.system, ep.attitude(t, (0.01, 0.02, 1.0), (0.0, 0.0, 0.1))
                    + ep.local_position(t, (10.0 * i, 5.0, 30.0), (12.5, 0.0, 0.0))
                    + ep.vfr_hud(12.5, 12.5, 1.0, 0.4, 30.0, 0.0)))
    return out


def bench_mavlink(k: int = 20_000) -> dict[str, Any]:
    """Bridge throughput against pymavlink's parse rate (see the module docstring): the
    UAVs' side publishes from its own process, the ground-control side receives in its own
    process, the bridge runs here; pymavlink parses the same bytes here."""
    from swarm_protocol.zenoh_bus import ZenohBus, open_router

    bundles = _bundles(k)
    frames_per = 3
    rx = Endpoint(255, 190)
    t0 = time.perf_counter()
    parsed = sum(len(rx.parse(b)[0]) for _, b in bundles)
    parse_s = time.perf_counter() - t0
    assert parsed == frames_per * k
    endpoint = free_endpoint()
    router = open_router(endpoint)
    sink = subprocess.Popen(peers.command("udp-receiver", str(k)), stdout=subprocess.PIPE,
                            text=True)
    try:
        port = int(sink.stdout.readline())
        with ZenohBus(endpoint) as bus:
            st = Station(bus)
            bridge = Bridge(bus, st, BridgeConfig(f"udpout:127.0.0.1:{port}"),
                            log=lambda s: None)
            pub = subprocess.run(peers.command("mavlink-publisher", endpoint, str(k)),
                                 capture_output=True, text=True, timeout=300)
            if pub.returncode != 0:
                raise RuntimeError(f"bench gs mavlink: the publisher failed: {pub.stderr}")
            n, first, last = sink.stdout.readline().split()
            bridge.close()
            st.close()
    finally:
        sink.kill()
        router.close()
    n = int(n)
    span = float(last) - float(first) if n > 1 else float("nan")
    bridge_rate = frames_per * (n - 1) / span
    parse_rate = frames_per * k / parse_s
    return {"bundles": k, "frames_per_bundle": frames_per, "delivered": n,
            "publish_msgs_per_s": frames_per * k / float(pub.stdout.split()[0]),
            "bridge_msgs_per_s": bridge_rate, "pymavlink_parse_msgs_per_s": parse_rate,
            "ratio_bridge_vs_pymavlink_parse": bridge_rate / parse_rate}


def bench_gs(quick: bool = False) -> dict[str, Any]:
    out: dict[str, Any] = {"what": "gs"}
    ns = (10,) if quick else (10, 50, 100)
    out["delivery"] = [bench_delivery(n, commands=5 if quick else 20) for n in ns]
    out["mavlink"] = bench_mavlink(k=2_000 if quick else 20_000)
    out["ratio_bridge_vs_pymavlink_parse"] = out["mavlink"]["ratio_bridge_vs_pymavlink_parse"]
    return out


def table(result: dict) -> str:
    rows = ["| agents | lossless p50 / p99 [ms] | copies | 30 % loss p50 / p99 [ms] | copies "
            "| loss / lossless p50 |", "|---:|---:|---:|---:|---:|---:|"]
    for d in result["delivery"]:
        a, b = d["lossless"], d["loss_0.3"]
        rows.append(f"| {d['n']} | {a['p50_ms']:.1f} / {a['p99_ms']:.1f} | "
                    f"{a['copies_per_agent']:.2f} | {b['p50_ms']:.1f} / {b['p99_ms']:.1f} | "
                    f"{b['copies_per_agent']:.2f} | {b['ratio_p50_vs_lossless']:.2f} |")
    m = result["mavlink"]
    rows.append("")
    rows.append(f"MAVLink bridge {m['bridge_msgs_per_s']:.0f} msg/s ({m['delivered']} of "
                f"{m['bundles']} bundles) vs pymavlink parse {m['pymavlink_parse_msgs_per_s']:.0f}"
                f" msg/s: ratio {m['ratio_bridge_vs_pymavlink_parse']:.2f}")
    return "\n".join(rows)
