"""The swarm in containers, for real: Podman builds the images without a registry (``swarm
image build``: a debootstrapped Debian base, then the Dockerfile on it), the image runs
``swarm sim`` as the host does, and podman-compose runs compose.yaml's router (with
compose.no-registry.yaml: ``swarm router`` from zenohd's configuration file, as the official
image cannot be pulled here) and world and three agents' containers (a short lockstep Fig.
4.14 ring), whose result equals the batch run's to 1e-9; one agent's container killed, the
world removes that agent; then everything is torn down, leaving no container, network or
volume.

Marked ``containers``: it needs root, podman, podman-compose and debootstrap (``.ci/run``
installs them from Debian's packages on a fresh machine; elsewhere the test is skipped and
says why). Podman takes ``podman/containers.conf`` (runc, cgroupfs, ulimits within the
shell's). The image layers are reused between runs while their inputs are unchanged.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from ruamel.yaml import YAML

from tests.runtime_util import batch_json

ROOT = Path(__file__).resolve().parents[1]
NEEDS = ("podman", "podman-compose", "debootstrap")
MISSING = [c for c in NEEDS if shutil.which(c) is None]

pytestmark = [
    pytest.mark.containers,
    pytest.mark.skipif(bool(MISSING) or os.geteuid() != 0,
                       reason=f"needs root and {', '.join(NEEDS)} (missing: "
                       f"{', '.join(MISSING) or 'root'}); .ci/run installs them"),
]

RING = ["agents.n=3", "t_end=2.0"]


def _env() -> dict:
    return {**os.environ, "CONTAINERS_CONF": str(ROOT / "podman" / "containers.conf")}


def _run(cmd, timeout=600, check=True, env=None):
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**_env(), **(env or {})},
                          timeout=timeout, check=False)
    if check and proc.returncode != 0:
        raise AssertionError(f"{' '.join(map(str, cmd))}: rc {proc.returncode}\n"
                             f"{proc.stderr[-2000:]}")
    return proc


@pytest.fixture(scope="module")
def image():
    _run([sys.executable, "-m", "swarm", "image", "build", "--context", str(ROOT)],
         timeout=900)
    return "bifurcating-swarm:latest"


@pytest.mark.timeout(900)
def test_the_image_runs_swarm_sim_as_the_host_does(image):
    """The same scenario inside the image and on the host: the same final state (1e-9 m:
    the two installs may hold other numpy builds)."""
    sets = [a for o in RING for a in ("--set", o)]
    inside = json.loads(_run(["podman", "run", "--rm", image, "swarm", "sim", "fig4_14_ring",
                              *sets, "--json", "--quiet"]).stdout)
    host = json.loads(_run([sys.executable, "-m", "swarm", "sim", "fig4_14_ring", *sets,
                            "--json", "--quiet"]).stdout)
    assert np.abs(np.array(inside["final"]["positions"])
                  - np.array(host["final"]["positions"])).max() < 1e-9


def _project_objects(project: str) -> list[str]:
    """Containers, networks and volumes podman-compose made for ``project``."""
    out = []
    label = f"label=io.podman.compose.project={project}"
    for kind, fmt in (("ps", "{{.Names}}"), ("network", "{{.Name}}"),
                      ("volume", "{{.Name}}")):
        cmd = (["podman", "ps", "-a", "--filter", label, "--format", fmt] if kind == "ps"
               else ["podman", kind, "ls", "--filter", label, "--format", fmt])
        out += [f"{kind}:{n}" for n in _run(cmd).stdout.split()]
    return out


def _status(name: str) -> str:
    return _run(["podman", "ps", "-a", "--filter", f"name=^{name}$", "--format",
                 "{{.Status}}"]).stdout.strip()


def _wait_exited(name: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not _status(name).startswith("Exited"):
        assert time.monotonic() < deadline, (
            f"{name}: {_status(name)!r}\n"
            + _run(["podman", "logs", name], check=False).stderr[-2000:])
        time.sleep(0.5)


def _compose_files(tmp_path: Path, world_args: list[str], tag: str) -> list[str]:
    """compose.yaml as it is but for the world's command (the scenario of the test, its
    result to a folder of the host's; no viewer) and the build (swarm image build made the
    image), then compose.no-registry.yaml as a user without a registry gives it (the router
    `swarm router` from the same configuration file as zenohd), then the agents' file
    swarm credentials make wrote: podman-compose 1.0.3 cannot merge an override's command
    into a service's (it appends lists), so the world's is a whole copy."""
    doc = YAML(typ="safe").load((ROOT / "compose.yaml").read_text())
    svc = doc["services"]["world"]
    svc["command"] = ["swarm", "world", "fig4_14_ring", *world_args, "--connect",
                      "tcp/router:7447", "--auth", "/run/secrets/world", "--json-out",
                      "/out/result.json"]
    svc["volumes"] = [f"{tmp_path / tag}:/out"]
    svc["depends_on"] = ["router"]
    for s in doc["services"].values():
        s.pop("build", None)
    (tmp_path / tag).mkdir()
    base = tmp_path / f"compose.{tag}.yaml"
    base.write_text(json.dumps(doc))
    return ["-f", str(base), "-f", str(ROOT / "compose.no-registry.yaml"),
            "-f", str(tmp_path / "compose.agents.yaml")]


@pytest.mark.timeout(900)
def test_compose_runs_the_swarm_and_its_result_is_the_batch_runs(image, tmp_path):
    """compose.yaml's router and world and the three agents' services that `swarm
    credentials make --compose` writes (each service mounting its own secret only), under
    podman-compose: a 2 s lockstep ring gives the batch run's final state (1e-9 m); then,
    in a realtime run, one agent's container is killed and the world removes that agent
    (its liveliness token lost) while the other two fly on; `down -v` leaves no
    container, network or volume of the project."""
    project = f"swarmtest{uuid.uuid4().hex[:8]}"
    creds = tmp_path / "credentials"
    _run([sys.executable, "-m", "swarm", "credentials", "make", str(creds), "--agents", "3",
          "--compose", str(tmp_path / "compose.agents.yaml")])
    env = {"AGENTS": "3", "CREDENTIALS": str(creds)}
    agents = ["agent-0", "agent-1", "agent-2"]
    sets = [a for o in RING for a in ("--set", o)]
    lockstep = _compose_files(tmp_path, [*sets, "--clock", "lockstep"], "lockstep")
    realtime = _compose_files(tmp_path, ["--set", "agents.n=3", "--set", "t_end=12.0",
                                         "--clock", "realtime"], "realtime")
    compose = ["podman-compose", "-p", project]
    try:
        _run([*compose, *lockstep, "up", "-d", "router", "world", *agents], env=env)
        _wait_exited(f"{project}_world_1", 300)
        got = json.loads((tmp_path / "lockstep" / "result.json").read_text())
        ref = batch_json("fig4_14_ring", RING)
        assert got["final"]["ids"] == [0, 1, 2]
        assert np.abs(np.array(got["final"]["positions"])
                      - np.array(ref["final"]["positions"])).max() < 1e-9
        for a in agents:  # each agent's container saw the run end, and left
            _wait_exited(f"{project}_{a}_1", 60)

        _run([*compose, *realtime, "up", "-d", "--force-recreate", "--no-deps", "world",
              *agents], env=env)
        deadline = time.monotonic() + 120
        while "agent 2 joined" not in _run(["podman", "logs", f"{project}_world_1"],
                                           check=False).stderr:
            assert time.monotonic() < deadline, "the agents did not join"
            time.sleep(0.5)
        time.sleep(3.0)  # flying
        _run(["podman", "kill", f"{project}_agent-1_1"])
        _wait_exited(f"{project}_world_1", 120)
        got = json.loads((tmp_path / "realtime" / "result.json").read_text())
        fails = [e for e in got["events"] if e["event"] == "fail" and "agent" in e]
        assert [e["agent"] for e in fails] == [1], got["events"]
        assert "liveliness token lost" in fails[0]["text"]
        assert got["final"]["ids"] == [0, 2]
    finally:
        _run([*compose, *lockstep, "down", "-v"], env=env, check=False, timeout=300)
        # podman-compose 1.0.3's down leaves the project's network (operations.md)
        _run(["podman", "network", "rm", f"{project}_default"], check=False)
    assert _project_objects(project) == []
