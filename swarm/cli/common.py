"""What several verbs share: the scenario and its ``--set`` overrides, the bus and
credential flags, the realtime priority, the MAVLink key, the rerun view."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from swarm.sinks import sinks_from_args

if TYPE_CHECKING:
    from swarm.viewer import SwarmView


DEFAULT_SCENARIO = "fig4_14_ring"

DEMO_SCENARIO = "demo"  # swarm up without a scenario: four patterns in 80 s


def scenario_args(p) -> None:
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a scenario value, e.g. steering.mu=2 "
                   "(repeatable; TOML syntax for values)")


def load(name: str, overrides: list[str]):
    import scenarios
    from swarm.loader import find_scenario, load_scenario

    return load_scenario(find_scenario(name, scenarios.folder()), overrides)


def bus_args(p, user: str) -> None:
    """--connect, --swarm and the credentials of a process that authenticates as ``user``
    (``agent``: agent-ID)."""
    from swarm_protocol.keys import DEFAULT_ENDPOINT

    p.add_argument("--connect", default=DEFAULT_ENDPOINT, help="the router's endpoint")
    p.add_argument("--swarm", default="default", help="swarm name (key prefix)")
    auth_args(p, user)


def auth_args(p, user: str) -> None:
    p.add_argument("--auth", metavar="FILE", default=None,
                   help="this process's credential file (user:password; default $SWARM_AUTH; "
                   "swarm up writes them to RUN_DIR/credentials)")
    own = "agent-ID" if user == "agent" else user
    p.add_argument("--credentials", metavar="DIR", default=None,
                   help=f"a credentials folder (swarm credentials make, or a run's "
                   f"RUN_DIR/credentials): this process uses DIR/{own}, its own file, and "
                   f"needs no other" + ("; the agents started get DIR/agent-I each"
                                        if user == "launcher" else ""))
    p.set_defaults(auth_user=user)
    p.add_argument("--tls-ca", metavar="FILE", default=None,
                   help="TLS: the certificate authority to trust (endpoints tls/HOST:PORT)")
    p.add_argument("--tls-cert", metavar="FILE", default=None,
                   help="mutual TLS: this process's certificate (with --tls-key)")
    p.add_argument("--tls-key", metavar="FILE", default=None, help="mutual TLS: its key")


def rt_priority(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 99:
        raise argparse.ArgumentTypeError(f"must be 0 (none) to 99, got {text!r}")
    return value


#: the SCHED_FIFO priority a realtime world asks for (world.process.realtime_priority):
#: above every ordinary process, below the kernel's threaded interrupts (50)
RT_PRIORITY = 10


def rt_priority_arg(p, default: int | None) -> None:
    p.add_argument("--rt-priority", type=rt_priority, default=default, metavar="P",
                   help="realtime: the world's clock and radio at SCHED_FIFO priority P, "
                   f"when permitted (default {RT_PRIORITY}; 0: ordinary priority)")


def key_arg(p) -> None:
    p.add_argument("--mavlink-key", metavar="FILE", default=None,
                   help="MAVLink 2 signing: FILE holds a passphrase (its SHA-256 is the key) "
                   "or 64 hex digits; the UAVs sign and accept signed frames only")


def view(args: argparse.Namespace, name: str) -> SwarmView | None:
    """The rerun view the --rerun/--rrd flags ask for (swarm.viewer.SwarmView), or None;
    rerun is loaded only when one is."""
    sinks = sinks_from_args(args)
    if not sinks.active:
        return None
    from swarm.viewer import SwarmView

    return SwarmView(sinks, name)


UNITS = {"": 1, "B": 1, "KB": 10**3, "MB": 10**6, "KIB": 1 << 10, "MIB": 1 << 20}


def byte_count(text: str) -> int:
    """A size such as 65536, 512KiB or 1MiB [bytes] (argparse type: one-line error)."""
    import re

    m = re.fullmatch(r"\s*([0-9]+)\s*([A-Za-z]*)\s*", text)
    if m is None or m.group(2).upper() not in UNITS or int(m.group(1)) < 1:
        raise argparse.ArgumentTypeError(
            f"{text[:200]!r}: not a size (a whole number of bytes, KB, MB, KiB or MiB)")
    return int(m.group(1)) * UNITS[m.group(2).upper()]


def interrupt(*_: object) -> None:
    raise KeyboardInterrupt
