"""The benchmarks' baseline peers, each its own process: ``python -m swarm.bench.peers
ROLE ARGS``. They are what a user of the library alone would write (raw zenoh-python in
client mode with multicast scouting off; plain sockets), so that a figure of ours is a
ratio against the platform's own.

* ``zenoh-pong ENDPOINT``: echoes bench/ping to bench/pong (prints "ready" once
  subscribed);
* ``zenoh-fan-pong ENDPOINT I SIZE``: agent I's pong of the raw fan-out: says hello on
  its key once subscribed, answers each ping with its first 8 bytes padded to SIZE
  (shared memory off, as our bus has it);
* ``tcp-pong``: a TCP echo of length-prefixed frames (prints its port);
* ``udp-receiver K``: counts up to K datagrams (prints its port, then "n first last");
* ``mavlink-publisher ENDPOINT K``: puts K MAVLink bundles from 10 UAV systems on the
  bus (prints the seconds it took);
* ``rtt-one-core CPU SIZES``: :func:`swarm.bench.runtime.bench_rtt` pinned to one core
  (prints its JSON).
"""

from __future__ import annotations

import json
import sys


def _zenoh_session(endpoint: str, shared_memory: bool = True):
    import zenoh  # the raw baseline: zenoh-python as its users configure it

    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    if not shared_memory:
        c.insert_json5("transport/shared_memory/enabled", "false")
    return zenoh, zenoh.open(c)


def zenoh_pong(endpoint: str) -> None:
    zenoh, session = _zenoh_session(endpoint)
    with session as s:
        pub = s.declare_publisher("bench/pong")
        sub = s.declare_subscriber("bench/ping", zenoh.handlers.FifoChannel(1024))
        print("ready", flush=True)
        for sample in sub:
            pub.put(sample.payload.to_bytes())


def zenoh_fan_pong(endpoint: str, i: str, size: str) -> None:
    zenoh, session = _zenoh_session(endpoint, shared_memory=False)
    pad = bytes(int(size) - 8)
    with session as s:
        pub = s.declare_publisher(f"bench/fan/{i}/pong")
        sub = s.declare_subscriber(f"bench/fan/{i}/ping", zenoh.handlers.FifoChannel(1024))
        pub.put(b"hello")
        for sample in sub:
            pub.put(sample.payload.to_bytes()[:8] + pad)


def tcp_pong() -> None:
    import socket
    import struct

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    print(srv.getsockname()[1], flush=True)
    c, _ = srv.accept()
    c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    f = c.makefile("rb")
    while True:
        h = f.read(4)
        if len(h) < 4:
            break
        n = struct.unpack("<I", h)[0]
        c.sendall(h + f.read(n))


def udp_receiver(k: str) -> None:
    import socket
    import time

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 25)
    s.bind(("127.0.0.1", 0))
    print(s.getsockname()[1], flush=True)
    want, n, first, last = int(k), 0, None, None
    s.settimeout(30.0)
    while n < want:
        try:
            s.recv(4096)
        except TimeoutError:
            break
        last = time.monotonic()
        first = first or last
        n += 1
        s.settimeout(3.0)
    print(n, first, last, flush=True)


def mavlink_publisher(endpoint: str, k: str) -> None:
    import time

    from swarm.bench.gs import _bundles
    from swarm_protocol.keys import Keys
    from swarm_protocol.zenoh_bus import ZenohBus

    bundles = _bundles(int(k))
    keys = Keys()
    with ZenohBus(endpoint) as bus:
        for s in range(10):
            bus.declare(keys.mavlink(s + 1, "up"))
        time.sleep(1.0)  # routes settle
        t0 = time.monotonic()
        for s, b in bundles:
            bus.put(keys.mavlink(s, "up"), b)
        print(time.monotonic() - t0, flush=True)
        time.sleep(1.0)


def rtt_one_core(cpu: str, sizes: str) -> None:
    import os

    os.sched_setaffinity(0, {int(cpu)})  # before zenoh's runtime threads start
    from swarm.bench.runtime import bench_rtt

    print(json.dumps(bench_rtt(**json.loads(sizes))), flush=True)


ROLES = {"zenoh-pong": zenoh_pong, "zenoh-fan-pong": zenoh_fan_pong, "tcp-pong": tcp_pong,
         "udp-receiver": udp_receiver, "mavlink-publisher": mavlink_publisher,
         "rtt-one-core": rtt_one_core}


def command(role: str, *args: str, python: str = sys.executable) -> list[str]:
    """The argv that starts peer ``role`` with ``args`` in a fresh interpreter."""
    assert role in ROLES, role
    return [python, "-m", "swarm.bench.peers", role, *args]


if __name__ == "__main__":
    ROLES[sys.argv[1]](*sys.argv[2:])
