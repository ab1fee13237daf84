"""The swarm in containers, for real: Podman builds the images without a registry
(``swarm image build``: a debootstrapped Debian base, then the Dockerfile on it), the image
runs ``swarm sim`` as the host does, and podman-compose runs compose.yaml's router, world
and agents (a short lockstep Fig. 4.14 ring of three agents), whose result equals the batch
run's to 1e-9; then everything is torn down, leaving no container, network or volume.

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


@pytest.mark.timeout(900)
def test_compose_runs_the_swarm_and_its_result_is_the_batch_runs(image, tmp_path):
    """compose.yaml's credentials, router, world and agents services under podman-compose
    (the world's command given by an override: a 2 s lockstep ring of three agents, its
    result to a folder of the host's, no viewer): the world's final state equals the
    sampled batch run's to 1e-9, and `down -v` leaves nothing behind."""
    project = f"swarmtest{uuid.uuid4().hex[:8]}"
    runs = tmp_path / "runs"
    runs.mkdir()
    # compose.yaml as it is, but for the world's command (podman-compose 1.0.3 cannot merge
    # an override's command into it) and where it writes (a folder of the host's)
    doc = YAML(typ="safe").load((ROOT / "compose.yaml").read_text())
    world = ["swarm", "world", "fig4_14_ring", *[a for o in RING for a in ("--set", o)],
             "--clock", "lockstep", "--connect", "tcp/router:7447", "--credentials",
             "/credentials", "--json-out", "/out/result.json"]
    svc = doc["services"]["world"]
    svc["command"] = world
    svc["volumes"] = [*svc["volumes"], f"{runs}:/out"]
    svc["depends_on"] = ["router"]
    for s in doc["services"].values():
        s.pop("build", None)  # the image is built (swarm image build)
    compose_file = tmp_path / "compose.yaml"
    compose_file.write_text(json.dumps(doc))
    compose = ["podman-compose", "-p", project, "-f", str(compose_file)]
    env = {"AGENTS": "3", "IDS": "0-2"}
    try:
        _run([*compose, "up", "-d", "credentials"], env=env)
        deadline = time.monotonic() + 120
        while "Exited (0)" not in _run(["podman", "ps", "-a", "--filter",
                                        f"name={project}_credentials_1", "--format",
                                        "{{.Status}}"]).stdout:
            assert time.monotonic() < deadline, "the credentials service did not finish"
            time.sleep(0.5)
        _run([*compose, "up", "-d", "--no-deps", "router", "agents", "world"],
             env=env)
        deadline = time.monotonic() + 300
        while "Exited" not in _run(["podman", "ps", "-a", "--filter",
                                    f"name={project}_world_1", "--format",
                                    "{{.Status}}"]).stdout:
            assert time.monotonic() < deadline, _run(
                ["podman", "logs", f"{project}_world_1"], check=False).stderr[-2000:]
            time.sleep(0.5)
        logs = _run(["podman", "logs", f"{project}_world_1"], check=False).stderr
        assert (runs / "result.json").exists(), logs[-2000:]
        got = json.loads((runs / "result.json").read_text())
        ref = batch_json("fig4_14_ring", RING)
        assert np.abs(np.array(got["final"]["positions"])
                      - np.array(ref["final"]["positions"])).max() < 1e-9
        assert got["final"]["ids"] == [0, 1, 2]
    finally:
        _run([*compose, "down", "-v"], env=env, check=False, timeout=300)
        # podman-compose 1.0.3's down leaves the project's network (operations.md)
        _run(["podman", "network", "rm", f"{project}_default"], check=False)
    assert _project_objects(project) == []
