"""Who may say what on the bus: credentials and the router's access-control list.

Every process authenticates to the router with a user name and password (zenoh's
user/password authentication); the router denies by default and allows each user only its
own keys (zenoh's access control, applied by the router to what enters it and what leaves
it). The roles, and what each may put (each may also subscribe to what it listens to):

* ``world``: the clock, welcomes, status, orders' states, spawn, restart and signal
  requests, the run's end (``world/**``), each agent's ``sense``, ``ctl`` and
  ``formation``, telemetry, events, the UAVs' MAVLink ``up``; its liveliness token.
* ``gs`` (console, missions, the MAVLink bridge, viewers): orders (``gs/cmd``), MAVLink
  ``down`` frames and events (its refusals). Only the ground station commands the swarm.
* ``launcher``: nothing (it listens for spawn, restart and signal requests and the status).
* ``agent-K``: its join request (``agent/K/join``), its own ``cmd``, ``ack`` and
  ``heartbeat``, its liveliness token; it hears only its own ``sense``, ``ctl`` and
  ``formation``, the clock, welcomes and the run's end.

A credential file holds one line ``user:password`` (mode 0600); the router's dictionary is
one such line per user. Pure: no zenoh here (``zenoh_bus`` turns these into its config).
Credentials are made by the launcher and ``swarm credentials`` (:mod:`swarm.credentials`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm_protocol.keys import Keys
from swarm_protocol.validate import RunFailure

__all__ = ["ACL_FILE", "ROLES", "USERS_FILE", "AccessError", "Credential", "acl",
           "agent_user", "agents_in", "own_credential", "read_credential"]

ROLES = ("world", "gs", "launcher")
USERS_FILE = "users"  # the router's dictionary, in the credentials folder
ACL_FILE = "acl.json"  # the router's access-control list, beside it


class AccessError(RunFailure):
    """A credential file that cannot be used (missing, unreadable, not user:password)."""

    exit_code = 2


@dataclass(frozen=True)
class Credential:
    user: str
    password: str


def agent_user(agent_id: int) -> str:
    return f"agent-{agent_id}"


def read_credential(path: str | Path) -> Credential:
    """The ``user:password`` line of a credential file; AccessError naming the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8").strip()
    except OSError as exc:
        raise AccessError(f"--auth {path}: {exc.strerror or exc}") from None
    user, sep, password = text.partition(":")
    if not sep or not user or not password or "\n" in text:
        raise AccessError(f"--auth {path}: expected one line user:password")
    return Credential(user, password)


def own_credential(folder: Path, user: str) -> Path:
    """A process's own file in a credentials folder (it needs no other); AccessError
    naming the file when it is not there."""
    path = folder / user
    if not path.is_file():
        raise AccessError(f"--credentials {folder}: no file {user!r} (`swarm credentials "
                          "make DIR --agents N` writes one per user, and the router's)")
    return path


def agents_in(folder: str | Path | None) -> int | None:
    """How many agent ids a credentials folder holds files for (0..K-1: K), from the
    names alone (no secret is read); None for no folder or none there."""
    if not folder:
        return None
    ids = {int(p.name.split("-", 1)[1]) for p in Path(folder).glob("agent-*")
           if p.name.split("-", 1)[1].isdigit()}
    k = 0
    while k in ids:
        k += 1
    return k or None


def _rule(rid: str, messages: list[str], flow: str, keys: list[str]) -> dict[str, Any]:
    return {"id": rid, "messages": messages, "flows": [flow], "permission": "allow",
            "key_exprs": keys}


_PUT = ["put", "delete"]
_SUB = ["declare_subscriber"]
_TOKEN = ["liveliness_token"]
_WATCH = ["declare_liveliness_subscriber", "liveliness_query"]
_HEAR = ["put", "delete", "liveliness_token", "reply"]  # what reaches a subscriber


def acl(keys: Keys, agent_ids: range) -> dict[str, Any]:
    """The router's ``access_control`` (default deny) for this swarm and these agents."""
    r = keys.root
    role_keys = {
        "world": {
            "put": [f"{r}/world/**", f"{r}/agent/*/sense", f"{r}/agent/*/ctl",
                    f"{r}/agent/*/formation", keys.telemetry, keys.event,
                    f"{r}/mavlink/*/up"],
            "token": [f"{r}/alive/world/*"],
            "hear": [f"{r}/world/join", f"{r}/agent/*/join", f"{r}/agent/*/cmd",
                     f"{r}/agent/*/heartbeat", f"{r}/agent/*/ack", keys.gs_cmd,
                     f"{r}/mavlink/*/down", f"{r}/supervisor/*"],
            "watch": [f"{r}/alive/agent/*"]},
        "gs": {
            "put": [keys.gs_cmd, f"{r}/mavlink/*/down", keys.event],
            "token": [],
            "hear": [keys.status, keys.order, keys.event, keys.telemetry,
                     f"{r}/mavlink/*/up", keys.done],
            "watch": []},
        "launcher": {  # swarm up, or a host's swarm supervise
            "put": [f"{r}/supervisor/*"], "token": [],
            "hear": [keys.spawn, keys.restart, keys.signal, keys.status],
            "watch": []},
    }
    for a in agent_ids:
        role_keys[agent_user(a)] = {
            "put": [keys.join_as(a), keys.cmd(a), keys.ack(a), keys.heartbeat(a)],
            "token": [keys.alive("agent", a)],
            "hear": [f"{r}/world/join/*", keys.sense(a), keys.ctl(a), keys.formation(a),
                     keys.tick, keys.done],
            "watch": [f"{r}/alive/world/*"]}
    rules, subjects, policies = [], [], []
    for user, k in role_keys.items():
        ids = []
        for name, messages, flow, exprs in (
                ("put", _PUT, "ingress", k["put"]), ("token", _TOKEN, "ingress", k["token"]),
                # who listens to what it puts (zenoh sends a put only where a subscriber is)
                ("routes", _SUB, "egress", k["put"]),
                ("sub", _SUB, "ingress", k["hear"]), ("hear", _HEAR, "egress", k["hear"]),
                ("watch", _WATCH, "ingress", k["watch"]),
                ("seen", _HEAR, "egress", k["watch"])):
            if exprs:
                rid = f"{user}:{name}"
                rules.append(_rule(rid, messages, flow, exprs))
                ids.append(rid)
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"rules": ids, "subjects": [user]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}
