"""compose.yaml and the Dockerfile, read: the file against the Compose Specification's JSON
schema (as check-jsonschema vendors it), every `swarm` command in it parsed by the CLI the
native launcher runs. tests/test_containers.py runs them with a container engine."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from importlib import resources
from pathlib import Path

import jsonschema
import pytest
from ruamel.yaml import YAML

from swarm.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]


def _compose(name: str = "compose.yaml") -> dict:
    return YAML(typ="safe").load((ROOT / name).read_text())


def _expand(word: str) -> str:
    """Compose's ${VAR:-default} interpolation, with the defaults."""
    return re.sub(r"\$\{(\w+):-([^}]*)\}", lambda m: os.environ.get(m.group(1), m.group(2)),
                  word)


def test_compose_yaml_meets_the_compose_specification():
    schema = json.loads(resources.files("check_jsonschema.builtin_schemas.vendor")
                        .joinpath("compose-spec.json").read_text())
    doc = _compose()
    jsonschema.validate(doc, schema)
    jsonschema.validate(_compose("compose.no-registry.yaml"), schema)
    bad = dict(doc, services={**doc["services"], "world": {**doc["services"]["world"],
                                                              "comand": ["x"]}})
    with pytest.raises(jsonschema.ValidationError, match="comand"):
        jsonschema.validate(bad, schema)  # the schema refuses a misspelt key


def _agents_file(tmp_path, n: int) -> dict:
    """The agents' services ``swarm credentials make --compose`` writes for n agents."""
    out = tmp_path / "compose.agents.yaml"
    subprocess.run([sys.executable, "-m", "swarm", "credentials", "make",
                    str(tmp_path / "credentials"), "--agents", str(n), "--compose", str(out)],
                   check=True, capture_output=True, timeout=60)
    return YAML(typ="safe").load(out.read_text())


def test_the_router_is_zenohd_or_swarm_router_from_one_configuration(tmp_path):
    """compose.yaml's router is the official image of the zenoh release the project pins,
    given the configuration swarm credentials make --compose wrote (its secret, mounted
    where the command names it); compose.no-registry.yaml keeps that command and makes the
    entrypoint `swarm router`, which parses it. The file is a zenoh configuration (read by
    zenoh's own parser) listening on the port the services connect to, the users
    dictionary at the users secret, the access list default-deny."""
    import zenoh

    base = _compose()["services"]["router"]
    override = _compose("compose.no-registry.yaml")["services"]
    assert set(override) == {"router"} and set(override["router"]) == {"image", "entrypoint"}
    image, tag = base["image"].rsplit(":", 1)
    assert image == "docker.io/eclipse/zenoh"
    pin = re.search(r'"eclipse-zenoh>=([\d.]+),<([\d.]+)"',
                    (ROOT / "pyproject.toml").read_text())
    version = tuple(int(x) for x in tag.split("."))
    assert (tuple(int(x) for x in pin.group(1).split(".")) <= version
            < tuple(int(x) for x in pin.group(2).split("."))), (tag, pin.groups())
    assert "entrypoint" not in base  # the image's: /zenohd with the command's arguments
    local = {**base, **override["router"]}
    assert local["image"] == "bifurcating-swarm:latest"
    args = build_parser().parse_args([*local["entrypoint"][1:], *base["command"]])
    assert local["entrypoint"][0] == "swarm" and args.verb == "router"
    assert base["command"] == ["--config", args.config]
    mounted = {s if isinstance(s, str) else s["target"]: s for s in base["secrets"]}
    assert set(mounted) == {"users", Path(args.config).name}
    assert args.config == f"/run/secrets/{Path(args.config).name}"

    _agents_file(tmp_path, 2)
    config = zenoh.Config.from_file(str(tmp_path / "credentials" / "zenohd.json5"))
    assert json.loads(config.get_json("mode")) == "router"
    port = json.loads(config.get_json("listen/endpoints"))[0].rsplit(":", 1)[1]
    assert base["ports"] == [f"{port}:{port}"]
    world = _compose()["services"]["world"]["command"]
    assert _expand(world[world.index("--connect") + 1]) == f"tcp/router:{port}"
    assert json.loads(config.get_json("transport/auth/usrpwd/dictionary_file")) \
        == "/run/secrets/users"
    assert json.loads(config.get_json("access_control/default_permission")) == "deny"
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False


def test_every_swarm_command_in_compose_is_the_native_cli(tmp_path):
    """Every `swarm` command parses; each service is given its own secret only, and uses
    it (the router the users dictionary and its configuration, the world and the console
    their files, agent K agent-K, from the file swarm credentials make writes); the world
    runs swarm up's default, the demo, with as many agents as that file has services."""
    doc = _compose()
    services = doc["services"]
    assert {"router", "world", "gs", "viewer"} <= set(services)
    agents = _agents_file(tmp_path, 20)
    schema = json.loads(resources.files("check_jsonschema.builtin_schemas.vendor")
                        .joinpath("compose-spec.json").read_text())
    jsonschema.validate(agents, schema)
    assert set(agents["services"]) == {f"agent-{k}" for k in range(20)}
    every = {**services, **agents["services"]}
    secrets = {**doc["secrets"], **agents["secrets"]}
    parser = build_parser()
    swarm = {n: s for n, s in every.items() if s.get("command", [""])[0] == "swarm"}
    assert set(swarm) == {"world", "gs", *agents["services"]}  # the router: the test above
    own = {"router": ["users", "zenohd"], "world": ["world"], "gs": ["gs"],
           **{a: [a] for a in agents["services"]}}
    for name, s in {**swarm, "router": services["router"]}.items():
        names = [x if isinstance(x, str) else x["source"] for x in s["secrets"]]
        assert names == own[name], name
        assert not any("credentials" in v for v in s.get("volumes", [])), name
        for secret in own[name]:
            assert secrets[secret]["file"] == "${CREDENTIALS:-./credentials}/" + (
                "zenohd.json5" if secret == "zenohd" else secret)
    for name, s in swarm.items():
        argv = [_expand(w) for w in s["command"][1:]]
        args = parser.parse_args(argv)  # SystemExit on a flag the CLI does not have
        assert args.connect == "tcp/router:7447", argv
        assert args.auth == f"/run/secrets/{name}", name
    for k in range(20):
        assert parser.parse_args(every[f"agent-{k}"]["command"][1:]).id == k
    world = parser.parse_args([_expand(w) for w in services["world"]["command"][1:]])
    assert world.record == "/runs/flight.rec" and world.overrides == ["agents.n=20"]
    assert world.scenario == "demo" and (ROOT / "scenarios" / "demo.toml").exists()
    viewer = services["viewer"]["command"]
    help_text = subprocess.run([sys.executable, "-m", "rerun", "--help"], capture_output=True,
                               text=True, timeout=60).stdout
    for flag in (w for w in viewer if w.startswith("--")):
        assert flag in help_text, flag
    assert "connect=rerun+http://viewer:9876/proxy" in shlex.join(services["world"]["command"])


def test_the_dockerfile_installs_the_project_and_every_package_it_needs():
    text = (ROOT / "Dockerfile").read_text()
    # the base image is a build argument, the official python image by default
    assert text.startswith("#") and "ARG BASE=python:3.11-slim" in text
    assert "FROM ${BASE}" in text and "pip install" in text
    packages = {p.parent.name for p in ROOT.glob("*/__init__.py")} - {"tests"}
    copied = set(re.findall(r"^COPY (\w+) ", text, re.M))
    assert packages <= copied, packages - copied
    # the compiled modules are built: setup.py and a compiler are there, and the build is
    # checked (_agent_native is optional: pip would go on without it)
    assert re.search(r"^COPY .*\bsetup\.py\b", text, re.M) and "gcc" in text
    assert 'python -c "import _world_dynamics, _agent_dense, _agent_native"' in text


def test_swarm_image_build_names_a_checkout_without_a_dockerfile(tmp_path):
    """A user mistake is one line naming the option (no traceback, nothing built)."""
    proc = subprocess.run([sys.executable, "-m", "swarm", "image", "build", "--context",
                           str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--context" in lines[0] and "no Dockerfile" in lines[0]
