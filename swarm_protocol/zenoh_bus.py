"""The real transport: Eclipse Zenoh (the only module that imports zenoh).

Every process but the router is a client of one router, multicast scouting off, explicit
endpoints (default ``tcp/127.0.0.1:7447``, DESIGN.md section 3). Seen with eclipse-zenoh
1.10: sessions are closed on exit (``with``), callbacks only append to an inbox (no zenoh
call and no blocking inside a callback), processes are started with spawn, not fork.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from swarm_protocol.access import Credential
from swarm_protocol.bus import Inbox
from swarm_protocol.keys import leaf
from swarm_protocol.validate import RunFailure

__all__ = ["MAX_MESSAGE", "Auth", "BusError", "ZenohBus", "auth_from_args", "open_router",
           "open_router_file", "router_config"]


class BusError(RunFailure):
    """The bus could not be opened (router unreachable, port in use, bad endpoint)."""

    exit_code = 2  # a configuration mistake, as a bad scenario value


#: [bytes] the largest message a router takes from a link (zenoh's own default is 1 GiB): a
#: larger put is dropped at the router, so it costs the router no memory and its
#: subscribers nothing. The largest message of a swarm of a few hundred agents (a
#: telemetry snapshot, a sense message of every neighbour) is a few hundred KB
MAX_MESSAGE = 1 << 20


def _settings(mode: str, listen: list[str] | None = None,
              connect: list[str] | None = None, auth: Auth | None = None,
              max_message: int = MAX_MESSAGE) -> dict[str, Any]:
    """A session's zenoh configuration: config path ("transport/shared_memory/enabled")
    -> value."""
    out: dict[str, Any] = {"mode": mode, "scouting/multicast/enabled": False,
                           "scouting/gossip/enabled": mode != "client"}
    # no shared memory: zenoh's default puts every message over 3 KB (a formation's tables,
    # a telemetry frame) in a 16 MB pool that each receiving process maps and faults in;
    # 60 agents doing that at the first formation took the machine's two cores for a second
    # (kernel time), and the processes may be on different hosts anyway
    out["transport/shared_memory/enabled"] = False
    if mode == "router":
        out["transport/link/rx/max_message_size"] = int(max_message)
    if listen is not None:
        out["listen/endpoints"] = list(listen)
    if connect is not None:
        out["connect/endpoints"] = list(connect)
    if mode == "client":  # a router that restarts is found again within 0.1-1 s
        out["connect/retry"] = {"period_init_ms": 100, "period_max_ms": 1000,
                                "period_increase_factor": 2}
    if auth is not None:
        out.update(auth.config(mode))
    return out


def _config(mode: str, **settings: Any) -> zenoh.Config:
    c = zenoh.Config()
    for key, value in _settings(mode, **settings).items():
        c.insert_json5(key, json.dumps(value))
    return c


def router_config(endpoint: str, peers: list[str] | None = None, auth: Auth | None = None,
                  max_message: int = MAX_MESSAGE) -> dict[str, Any]:
    """The router's whole zenoh configuration as a document (nested tables), the one
    :func:`open_router` opens: written as JSON (valid JSON5), it is also a configuration
    file for zenohd, the official router (``zenohd --config FILE``), or for ``swarm router
    --config FILE``."""
    doc: dict[str, Any] = {}
    for path, value in _settings("router", listen=[endpoint], connect=peers or None,
                                 auth=auth, max_message=max_message).items():
        *tables, leaf_key = path.split("/")
        node = doc
        for t in tables:
            node = node.setdefault(t, {})
        node[leaf_key] = value
    return doc


@dataclass(frozen=True)
class Auth:
    """Authentication and access control (:mod:`swarm_protocol.access`), and TLS.

    A client: ``credential`` (its user and password). The router: ``users`` (the
    dictionary file) and ``acl`` (the access_control table). TLS: ``ca`` (the certificate
    authority every side trusts), the router's ``cert`` and ``key``; ``mtls``: clients
    present theirs too (``cert``, ``key``)."""

    credential: Credential | None = None
    users: str | None = None
    acl: dict | None = None
    ca: str | None = None
    cert: str | None = None
    key: str | None = None
    mtls: bool = False

    def config(self, mode: str) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if mode == "router":
            if self.users:
                out["transport/auth/usrpwd/dictionary_file"] = self.users
            if self.acl is not None:
                out["access_control"] = self.acl
        elif self.credential is not None:
            out["transport/auth/usrpwd/user"] = self.credential.user
            out["transport/auth/usrpwd/password"] = self.credential.password
        if self.ca:
            tls = "transport/link/tls/"
            out[tls + "root_ca_certificate"] = self.ca
            side = "listen" if mode == "router" else "connect"
            if self.cert and (mode == "router" or self.mtls):
                out[tls + f"{side}_certificate"] = self.cert
                out[tls + f"{side}_private_key"] = self.key
            if self.mtls:
                out[tls + "enable_mtls"] = True
        return out


def _one_line(text: str) -> str:
    """A parser's report in one line: a JSON5 error's ``--> LINE:COL`` and its ``= what``
    lines become "what (line LINE:COL)"; at most 200 characters."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    where = next((ln[3:].strip() for ln in lines if ln.startswith("-->")), None)
    what = next((ln[1:].strip() for ln in reversed(lines) if ln.startswith("=")), None)
    if where and what:
        return f"{what} (line {where})"[:200]
    return " ".join(text.split())[:200]


def _reason(exc: Exception) -> str:
    text = str(exc).split(" at /")[0].strip()
    return text.rstrip(".!") or type(exc).__name__


def open_router(endpoint: str, peers: list[str] | None = None, auth: Auth | None = None,
                max_message: int = MAX_MESSAGE) -> zenoh.Session:
    """A zenoh session in router mode listening on ``endpoint`` (meshing with the routers
    at ``peers``; with ``auth``, refusing clients without credentials and applying the
    access-control list; dropping messages over ``max_message`` bytes); BusError if it
    cannot."""
    return _open(zenoh.Config.from_json5(json.dumps(
        router_config(endpoint, peers, auth, max_message))), f"router on {endpoint}")


def open_router_file(path: str | Path) -> tuple[zenoh.Session, list[str]]:
    """A router from a zenoh configuration file, as zenohd reads one (JSON5 or YAML, by
    its name's ending; mode router where it names none), and the endpoints it listens on;
    BusError naming the file if it cannot."""
    try:
        config = zenoh.Config.from_file(str(path))
        mode = json.loads(config.get_json("mode") or "null")
        listen = json.loads(config.get_json("listen/endpoints") or "[]")
    except (zenoh.ZError, ValueError) as exc:
        raise BusError(f"--config {str(path)[:200]}: {_one_line(_reason(exc))}") from None
    if mode is None:
        config.insert_json5("mode", '"router"')
    elif mode != "router":
        raise BusError(f"--config {str(path)[:200]}: mode is {mode!r}, not \"router\"")
    if isinstance(listen, dict):  # per mode: {"router": [...], ...}
        listen = listen.get("router", [])
    return _open(config, f"router from {str(path)[:200]}"), list(listen)


def _open(config: zenoh.Config, what: str) -> zenoh.Session:
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise BusError(f"{what}: {_reason(exc)}") from None


def _user(args: Any) -> str:
    """The user a process authenticates as (``args.auth_user``; an agent: agent-ID)."""
    from swarm_protocol.access import agent_user
    from swarm_protocol.validate import ParameterError

    user = getattr(args, "auth_user", None)
    if user == "agent":
        if getattr(args, "id", -1) < 0:
            raise ParameterError("--credentials", "an agent with --credentials needs --id "
                                 "(it uses DIR/agent-ID, its own credential)")
        return agent_user(args.id)
    if user is None:
        raise ParameterError("--credentials", "this command takes --auth FILE")
    return user


def _credential_path(args: Any) -> Path | None:
    import os

    from swarm_protocol.access import own_credential

    path = getattr(args, "auth", None) or os.environ.get("SWARM_AUTH") or None
    folder = getattr(args, "credentials", None)
    if path is None and folder:
        return own_credential(Path(folder), _user(args))
    return Path(path) if path else None


def auth_from_args(args: Any, confine: Callable[[str], None] | None = None) -> Auth | None:
    """A process's --auth (a credential file; default $SWARM_AUTH) or its own file in
    --credentials DIR, and its --tls-* flags. With ``confine`` (a log function), once the
    file is read its folder, which holds the other users' files, is hidden from this
    process (:func:`swarm_protocol.confine.hide`) and ``confine`` gets the line saying so."""
    from swarm_protocol.access import read_credential

    path = _credential_path(args)
    ca = getattr(args, "tls_ca", None)
    if path is None and ca is None:
        return None
    auth = Auth(credential=read_credential(path) if path else None, ca=ca,
                cert=getattr(args, "tls_cert", None), key=getattr(args, "tls_key", None),
                mtls=bool(getattr(args, "tls_cert", None)))
    if confine is not None and path is not None:
        from swarm_protocol.confine import hide

        confine(f"credentials: {hide(path.resolve().parent)}")
    return auth


class _ZenohChannel:
    def __init__(self, sub: zenoh.Subscriber, wake: zenoh.Publisher):
        self._sub, self._wake = sub, wake

    def recv(self) -> bytes:
        return self._sub.recv().payload.to_bytes()

    def wake(self) -> None:
        self._wake.put(b"")


class ZenohBus:
    """A client session on the router at ``endpoint`` (retried for ``retry`` s wall, so a
    process may start just before its router)."""

    def __init__(self, endpoint: str, retry: float = 5.0, auth: Auth | None = None,
                 direct: bool = False):
        self.endpoint, self.direct = endpoint, direct
        deadline = time.monotonic() + retry
        while True:
            try:
                self.session = zenoh.open(_config("client", connect=[endpoint], auth=auth))
                break
            except zenoh.ZError as exc:
                if time.monotonic() >= deadline:
                    who = (f" as {auth.credential.user} (a wrong password is refused like "
                           "this)" if auth is not None and auth.credential else "")
                    hint = ("" if auth is not None and auth.credential else
                            " (no router there, or one that wants credentials: --auth FILE, "
                            "e.g. a swarm up's RUN_DIR/credentials/gs)")
                    raise BusError(f"--connect {endpoint}{who}: {_reason(exc)}{hint}"
                                   ) from None
                time.sleep(0.1)
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._keep: list = []  # subscribers and tokens live as long as the session

    def _publisher(self, key: str) -> zenoh.Publisher:
        # zenoh drops a put when its queue is full (CongestionControl.DROP, the default):
        # on a loaded machine a lockstep run then waits out its deadline for a command
        # that never comes. Only telemetry (a snapshot, superseded 10 times a second) may
        # be dropped; everything else waits for room.
        cc = (zenoh.CongestionControl.DROP if leaf(key) == "telemetry"
              else zenoh.CongestionControl.BLOCK)
        pub = self._pubs[key] = self.session.declare_publisher(key, congestion_control=cc)
        return pub

    def declare(self, key: str) -> None:
        """Declare the publisher of ``key`` ahead of its first put."""
        if key not in self._pubs:
            self._publisher(key)

    def put(self, key: str, payload: bytes) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._publisher(key)
        pub.put(payload)

    def _callback(self, deliver: Callable[[zenoh.Sample], None]) -> zenoh.handlers.Callback:
        """zenoh-python runs a Python callback on a thread of its own per subscription
        (``indirect``), which wakes for each sample; ``direct``: on zenoh's receive thread
        instead, for a process with many subscriptions that each take a message a tick (the
        world: four per agent). What deliver does there is safe there: an append to an
        inbox, no zenoh call, no wait but for the GIL, which every blocking call of
        zenoh-python releases (and :meth:`close` undeclares with it released). A world of
        N agents then runs a handful of threads, not 4 N (``swarm bench runtime``)."""
        return zenoh.handlers.Callback(deliver, indirect=not self.direct)

    def subscribe(self, key_expr: str, inbox: Inbox) -> None:
        if "*" in key_expr:
            def deliver(sample: zenoh.Sample) -> None:
                inbox.put((str(sample.key_expr), sample.payload.to_bytes()))
        else:  # its one key (making the sample's key a str costs every message)
            def deliver(sample: zenoh.Sample) -> None:
                inbox.put((key_expr, sample.payload.to_bytes()))

        self._keep.append(self.session.declare_subscriber(key_expr, self._callback(deliver)))

    def channel(self, key: str, capacity: int = 64) -> _ZenohChannel:
        """A ring channel on ``key`` (latest ``capacity`` kept) that the main thread reads
        (:class:`swarm_protocol.bus.Channel`); its wake is a put that stays in this
        session (Locality.SESSION_LOCAL: the router never sees it, so no access rule of
        ours is involved)."""
        sub = self.session.declare_subscriber(key, zenoh.handlers.RingChannel(capacity))
        wake = self.session.declare_publisher(
            key, allowed_destination=zenoh.Locality.SESSION_LOCAL)
        self._keep += [sub, wake]
        return _ZenohChannel(sub, wake)

    def token(self, key: str) -> None:
        self._keep.append(self.session.liveliness().declare_token(key))

    def watch(self, key_expr: str, inbox: Inbox) -> None:
        def deliver(sample: zenoh.Sample) -> None:
            inbox.put((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        self._keep.append(self.session.liveliness().declare_subscriber(
            key_expr, self._callback(deliver), history=True))

    def routers(self) -> frozenset[str]:
        return frozenset(str(z) for z in self.session.info.routers_zid())

    def close(self) -> None:
        if self.session.is_closed():
            return
        self._pubs.clear()
        for entity in self._keep:  # undeclared here, the GIL released (not when dropped)
            try:
                entity.undeclare()
            except zenoh.ZError:  # the session's close below undeclares what is left
                pass
        self._keep.clear()
        self.session.close()

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
