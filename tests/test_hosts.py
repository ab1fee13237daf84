"""Past one machine: agents on their own hosts join a swarm whose router and
world run on another. Here the hosts are Linux network namespaces, each with its own
address, joined to the world's namespace by a veth pair (as root, as CI runs; skipped, with
the reason, where namespaces cannot be made). Realtime clock: a cut link is a wall-clock
matter.

Three agent "hosts" 10.231.K.2 (agent K - 1 on host K) reach the router at 10.231.K.1
(it listens on every address); the world connects on 127.0.0.1. Cutting host 2's link
(``ip link set ... down`` on the world's side) makes agent 1 fail safe (no data within its
watchdog) and the world drop it (its heartbeat silent for runtime.heartbeat_timeout);
restoring the link brings it back: it hears that it was removed and joins again as agent 1.

Access control is on, as the operations guide's recipe runs it: `swarm credentials make`,
the router and the world given the folder, each host only its own agent's file; a
session without credentials is refused by the router.
"""

import json
import os
import shutil
import socket
import subprocess
import sys
import time

import pytest

from swarm_protocol.zenoh_bus import BusError, ZenohBus
from tests.runtime_util import Driver

HOSTS = 3
PREFIX = "swtest"


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("0.0.0.0", 0))
        return s.getsockname()[1]


@pytest.fixture
def hosts():
    """HOSTS namespaces ``swtest1..``, host k at 10.231.k.2, its gateway (the world's
    side, veth ``swtestk``) at 10.231.k.1; removed afterwards."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2 (ip)")
    made = []
    try:
        for k in range(1, HOSTS + 1):
            ns, veth = f"{PREFIX}{k}", f"{PREFIX}{k}"
            _ip("netns", "del", ns, check=False)
            _ip("link", "del", veth, check=False)
            r = _ip("netns", "add", ns, check=False)
            if r.returncode != 0:
                pytest.skip(f"cannot make a network namespace here: {r.stderr.strip()}")
            made.append(k)
            _ip("link", "add", veth, "type", "veth", "peer", "name", "eth0", "netns", ns)
            _ip("addr", "add", f"10.231.{k}.1/24", "dev", veth)
            _ip("link", "set", veth, "up")
            _ip("-n", ns, "addr", "add", f"10.231.{k}.2/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield [f"{PREFIX}{k}" for k in range(1, HOSTS + 1)]
    finally:
        for k in made:
            _ip("link", "del", f"{PREFIX}{k}", check=False)
            _ip("netns", "del", f"{PREFIX}{k}", check=False)


def _swarm(*args: str) -> list[str]:
    return [sys.executable, "-m", "swarm", *args]


def test_agents_on_other_hosts_join_and_a_cut_link_fails_safe_and_comes_back(hosts, tmp_path):
    port = _free_port()
    local = f"tcp/127.0.0.1:{port}"
    logs, procs = tmp_path / "logs", []
    logs.mkdir()
    out = tmp_path / "result.json"

    def start(name, argv):
        with open(logs / f"{name}.log", "wb") as log:
            procs.append(subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                          start_new_session=True))

    def link(state):
        def act(procs_, driver):
            _ip("link", "set", f"{PREFIX}2", state)  # agent 1's host
            marks[state] = driver.t
        return act

    creds = tmp_path / "credentials"
    subprocess.run(_swarm("credentials", "make", str(creds), "--agents", str(HOSTS)),
                   check=True, capture_output=True, timeout=60)
    for k in range(HOSTS):  # what each host is given: its own agent's credential only
        (tmp_path / f"host{k}").mkdir(mode=0o700)
        shutil.copy2(creds / f"agent-{k}", tmp_path / f"host{k}" / f"agent-{k}")
    marks: dict[str, float] = {}
    over = ["--set", 'steering={kind="bounded_ring", r=10.0, Ch=2.0, Cz=2.0}',
            "--set", "control.dt=0.1", "--set", f"agents.n={HOSTS}", "--set", "t_end=26.0",
            "--set", "agents.spread=6.0"]
    try:
        start("router", _swarm("router", "--listen", f"tcp/0.0.0.0:{port}",
                               "--credentials", str(creds)))
        time.sleep(1.0)
        with pytest.raises(BusError, match="Unable to connect"):
            ZenohBus(f"tcp/10.231.1.1:{port}", retry=1.0).close()  # no credentials
        start("world", _swarm("world", "fig4_14_ring", *over, "--connect", local,
                              "--clock", "realtime", "--json-out", str(out),
                              "--credentials", str(creds)))
        for k, ns in enumerate(hosts):
            start(f"agent-{k}", ["ip", "netns", "exec", ns, *_swarm(
                "agent", "--connect", f"tcp/10.231.{k + 1}.1:{port}", "--id", str(k),
                "--credentials", str(tmp_path / f"host{k}"))])
        driver = Driver(local, gs=creds / "gs").at(8.0, link("down")).at(12.0, link("up"))
        driver.on_start(None)
        world = procs[1]
        world.wait(timeout=120)
        driver.done()
        assert world.returncode == 0, (logs / "world.log").read_text()[-2000:]
        for p in procs[2:]:
            p.wait(timeout=30)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    got = json.loads(out.read_text())
    joins = [(e.agent, e.text) for _, e in driver.events if e.kind == "join"]
    assert sorted(a for a, t in joins if "mid-run" not in t) == [0, 1, 2]  # all three hosts
    fails = [(e.t, e.agent, e.text) for _, e in driver.events if e.kind == "fail"]
    assert [a for _, a, _ in fails] == [1] and "no heartbeat" in fails[0][2]
    assert marks["down"] <= fails[0][0] <= marks["up"]
    assert any(a == 1 and "rejoined" in t for a, t in joins)
    log = (logs / "agent-1.log").read_text()
    assert "failsafe" in log and "joining again as agent 1" in log
    assert got["final"]["ids"] == [0, 1, 2]
    assert got["metrics"]["collisions"] == 0
