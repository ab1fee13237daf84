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
                       description="A zenoh session in router mode (no separate binary). "
                       "Its configuration comes from the flags below, or whole from a "
                       "zenoh configuration file (--config, as zenohd takes one); "
                       "--write-config writes the flags' configuration as such a file.")
    p.add_argument("--listen", default=None,
                   help=f"endpoint to listen on (default {DEFAULT_ENDPOINT})")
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
    p.add_argument("--config", metavar="FILE.json5", default=None,
                   help="run from this zenoh configuration file (zenohd's format; "
                   "compose.yaml's, made by swarm credentials make --compose) instead of "
                   "the flags above")
    p.add_argument("--write-config", metavar="FILE.json5", default=None,
                   help="write the configuration the flags give to FILE (for zenohd "
                   "--config FILE or swarm router --config FILE) and exit")
    p.set_defaults(func=main)

#: the flags a --config file replaces
_CONFIG_FLAGS = ("listen", "connect", "users", "acl", "credentials", "tls_ca", "tls_cert",
                 "tls_key", "mtls", "max_message")


@dataclass(frozen=True)
class RouterConfig:
    """The router's endpoint, the routers it meshes with, its access control, its limit."""

    listen: str
    connect: tuple[str, ...] = ()
    auth: Any = None  # swarm_protocol.zenoh_bus.Auth: users, ACL, TLS (None: open)
    max_message: int | None = None  # [bytes] larger messages are dropped (None: 1 MiB)
    config_file: str | None = None  # the whole configuration from this file instead

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> RouterConfig:
        """``swarm router``'s flags; a --credentials folder gives --users and --acl; or a
        --config file, with none of them."""
        from swarm_protocol.keys import DEFAULT_ENDPOINT
        from swarm_protocol.zenoh_bus import Auth

        if args.config is not None:
            given = [f"--{f.replace('_', '-')}" for f in _CONFIG_FLAGS if getattr(args, f)]
            if given or args.write_config:
                raise ParameterError("--config", "the file is the whole configuration: "
                                     f"drop {', '.join(given or ['--write-config'])}")
            return cls(listen="", config_file=args.config)
        args.listen = args.listen or DEFAULT_ENDPOINT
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


def write_config(cfg: RouterConfig, path: str | Path) -> Path:
    """The configuration ``cfg`` gives the router, as a zenoh configuration file (JSON,
    which is JSON5; 0600: it holds the access-control list)."""
    from swarm.credentials import write_private
    from swarm_protocol.zenoh_bus import MAX_MESSAGE, router_config

    doc = router_config(cfg.listen, list(cfg.connect), cfg.auth,
                        cfg.max_message or MAX_MESSAGE)
    try:
        return write_private(Path(path), doc)
    except OSError as exc:
        raise ParameterError("--write-config", f"{path}: {exc.strerror or exc}") from None


def run(cfg: RouterConfig, stop: threading.Event) -> int:
    """The router, until ``stop`` is set (it is the bus: no bus is given)."""
    from swarm_protocol.zenoh_bus import MAX_MESSAGE, open_router, open_router_file

    if cfg.config_file is not None:
        session, listen = open_router_file(cfg.config_file)
        where = f"{', '.join(listen) or 'no endpoint'} ({cfg.config_file})"
    else:
        session = open_router(cfg.listen, list(cfg.connect), cfg.auth,
                              cfg.max_message or MAX_MESSAGE)
        where = cfg.listen
    print(f"swarm router: listening on {where}", file=sys.stderr, flush=True)
    try:
        stop.wait()
    finally:
        session.close()
    return 0


def main(args: argparse.Namespace) -> int:
    cfg = RouterConfig.from_args(args)
    if args.write_config:
        print(f"swarm router: wrote {write_config(cfg, args.write_config)}", file=sys.stderr)
        return 0
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    return run(cfg, stop)
