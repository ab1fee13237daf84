"""``swarm router``: the zenoh router every process connects to."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm.cli import common
from swarm_protocol.validate import ParameterError


def add_parser(sub) -> None:
    from swarm_protocol.keys import DEFAULT_ENDPOINT

    p = sub.add_parser("router", help="the zenoh router every process connects to",
                       description="A zenoh session in router mode (no separate binary).")
    p.add_argument("--listen", default=DEFAULT_ENDPOINT, help="endpoint to listen on")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="another router to mesh with (repeatable)")
    p.add_argument("--users", metavar="FILE", default=None,
                   help="require user/password authentication: one user:password per line")
    p.add_argument("--acl", metavar="FILE.json", default=None,
                   help="zenoh access control (swarm up writes RUN_DIR/credentials/acl.json)")
    p.add_argument("--credentials", metavar="DIR", default=None,
                   help="a credentials folder (swarm credentials make): --users DIR/users "
                   "and --acl DIR/acl.json")
    p.add_argument("--tls-ca", metavar="FILE", default=None, help="TLS: the CA certificate")
    p.add_argument("--tls-cert", metavar="FILE", default=None, help="TLS: the router's")
    p.add_argument("--tls-key", metavar="FILE", default=None, help="TLS: the router's key")
    p.add_argument("--mtls", action="store_true", help="clients must present certificates")
    p.add_argument("--max-message", type=common.byte_count, default=None, metavar="BYTES",
                   help="drop any message larger than this (e.g. 1MiB, 4MB, 65536; "
                   "default 1MiB)")
    p.set_defaults(func=main)


@dataclass(frozen=True)
class RouterConfig:
    """The router's endpoint, the routers it meshes with, its access control, its limit."""

    listen: str
    connect: tuple[str, ...] = ()
    auth: Any = None  # swarm_protocol.zenoh_bus.Auth: users, ACL, TLS (None: open)
    max_message: int | None = None  # [bytes] larger messages are dropped (None: 1 MiB)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> RouterConfig:
        """``swarm router``'s flags; a --credentials folder gives --users and --acl."""
        from swarm_protocol.zenoh_bus import Auth

        users, acl_file = args.users, args.acl
        if args.credentials:
            from swarm_protocol.access import ACL_FILE, USERS_FILE, own_credential

            folder = Path(args.credentials)
            users = users or str(own_credential(folder, USERS_FILE))
            acl_file = acl_file or str(own_credential(folder, ACL_FILE))
        auth = None
        if users or acl_file or args.tls_ca:
            acl = None
            if acl_file:
                try:
                    acl = json.loads(Path(acl_file).read_text())
                except (OSError, ValueError) as exc:
                    raise ParameterError("--acl", f"{acl_file}: {exc}") from None
            auth = Auth(users=users, acl=acl, ca=args.tls_ca, cert=args.tls_cert,
                        key=args.tls_key, mtls=args.mtls)
        return cls(args.listen, tuple(args.connect), auth, args.max_message)


def run(cfg: RouterConfig, stop: threading.Event) -> int:
    """The router, until ``stop`` is set (it is the bus: no bus is given)."""
    from swarm_protocol.zenoh_bus import MAX_MESSAGE, open_router

    session = open_router(cfg.listen, list(cfg.connect), cfg.auth,
                          cfg.max_message or MAX_MESSAGE)
    print(f"swarm router: listening on {cfg.listen}", file=sys.stderr, flush=True)
    try:
        stop.wait()
    finally:
        session.close()
    return 0


def main(args: argparse.Namespace) -> int:
    cfg = RouterConfig.from_args(args)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    return run(cfg, stop)
