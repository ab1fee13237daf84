"""Credentials made for a swarm (``swarm credentials make``, ``swarm up``): a fresh
password per user in a 0700 folder, one 0600 file each, the router's dictionary and its
access-control list (:func:`swarm_protocol.access.acl`); or a folder the user supplies,
checked."""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

from swarm_protocol.access import (
    ACL_FILE,
    ROLES,
    USERS_FILE,
    AccessError,
    acl,
    agent_user,
    read_credential,
)
from swarm_protocol.keys import Keys

__all__ = ["ROUTER_CONFIG", "compose_agents", "compose_router", "existing_credentials",
           "make_credentials", "write_credentials", "write_private"]

#: the router's zenoh configuration file in a credentials folder (for compose) or a run's
#: folder (swarm up): swarm_protocol.zenoh_bus.router_config, as zenohd --config reads it
ROUTER_CONFIG = "zenohd.json5"


def _write(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.chmod(path, 0o600)


def write_private(path: Path, doc: dict) -> Path:
    """A JSON document (valid JSON5: a zenoh configuration file) to ``path``, 0600."""
    _write(path, json.dumps(doc, indent=2) + "\n")
    return path


def write_credentials(folder: Path, agent_ids: range) -> dict[str, Path]:
    """A fresh password per user (world, gs, launcher, agent-K for each id) into
    ``folder`` (mode 0700, files 0600); returns user -> its credential file, plus
    ``users`` -> the router's dictionary."""
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    users = [*ROLES, *(agent_user(a) for a in agent_ids)]
    out, lines = {}, []
    for u in users:
        pw = secrets.token_urlsafe(18)
        lines.append(f"{u}:{pw}")
        out[u] = folder / u
        _write(out[u], f"{u}:{pw}\n")
    out[USERS_FILE] = folder / USERS_FILE
    _write(out[USERS_FILE], "\n".join(lines) + "\n")
    return out


def make_credentials(folder: Path, keys: Keys, agent_ids: range) -> dict[str, Path]:
    """A credentials folder for a swarm (``swarm credentials make``, ``swarm up``): a
    fresh password per user (:func:`write_credentials`) and the router's access-control
    list for ``keys``' swarm (``acl.json``, 0600); user -> file, plus ``users`` and
    ``acl``."""
    out = write_credentials(folder, agent_ids)
    out["acl"] = folder / ACL_FILE
    _write(out["acl"], json.dumps(acl(keys, agent_ids)))
    return out


def existing_credentials(folder: Path) -> tuple[dict[str, Path], range]:
    """A credentials folder the user supplies (one made by an earlier `swarm up`, or by
    hand: the ``users`` dictionary and one ``user:password`` file per user in it):
    user -> file, and the agent ids it covers (0 .. K-1, each agent-K needed). AccessError
    naming what is missing or does not match."""
    users = folder / USERS_FILE
    try:
        lines = [ln.strip() for ln in users.read_text(encoding="utf-8").splitlines()
                 if ln.strip()]
    except OSError as exc:
        raise AccessError(f"--credentials {folder}: {USERS_FILE}: {exc.strerror or exc}"
                          ) from None
    table = dict(ln.split(":", 1) for ln in lines if ":" in ln)
    out: dict[str, Path] = {USERS_FILE: users}
    for u in (*ROLES, *(x for x in table if x.startswith("agent-"))):
        if u not in table:
            raise AccessError(f"--credentials {folder}: {USERS_FILE} has no user {u!r}")
        c = read_credential(folder / u)
        if (c.user, c.password) != (u, table[u]):
            raise AccessError(f"--credentials {folder}: {u}: not the password {USERS_FILE} "
                              "has for it")
        out[u] = folder / u
    ids = sorted(int(u.split("-", 1)[1]) for u in table if u.startswith("agent-")
                 and u.split("-", 1)[1].isdigit())
    if ids != list(range(len(ids))):
        raise AccessError(f"--credentials {folder}: agent ids must be 0..K-1, got {ids[:5]}...")
    return out, range(len(ids))


#: inside compose.yaml's router container: where it listens, where its users secret is
COMPOSE_LISTEN, COMPOSE_USERS = "tcp/0.0.0.0:7447", "/run/secrets/users"


def compose_router(keys: Keys, agent_ids: range) -> dict:
    """compose.yaml's router configuration (``zenohd.json5``, mounted as a secret): zenohd's
    or ``swarm router --config``'s, listening on every address of its container, the users
    dictionary from its secret, the access-control list for ``keys``' swarm inline."""
    from swarm_protocol.zenoh_bus import Auth, router_config

    return router_config(COMPOSE_LISTEN, auth=Auth(users=COMPOSE_USERS,
                                                  acl=acl(keys, agent_ids)))


def compose_agents(agent_ids: range) -> dict:
    """compose.yaml's agents, one service each (``agent-K``: ``swarm agent --id K``), each
    with its own credential as a compose secret (``agent-K``, from
    ``${CREDENTIALS:-./credentials}/agent-K``, mounted at /run/secrets/agent-K): the file
    ``swarm credentials make --compose`` writes beside the credentials."""
    services, secrets_ = {}, {}
    for a in agent_ids:
        user = agent_user(a)
        services[user] = {
            "image": "bifurcating-swarm:latest", "restart": "no",
            "command": ["swarm", "agent", "--id", str(a), "--connect",
                        "${ROUTER:-tcp/router:7447}", "--auth", f"/run/secrets/{user}"],
            "secrets": [user]}
        secrets_[user] = {"file": f"${{CREDENTIALS:-./credentials}}/{user}"}
    return {"services": services, "secrets": secrets_}
