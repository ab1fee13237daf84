"""``swarm supervise``: the agents of one host, started and owned by one process.

On a host of its own (docs/operations.md, "Several hosts") the agents have no ``swarm up``
to own them. This supervisor starts one ``swarm agent --id I`` per id it is given, each
dying with it (swarm.supervise), and says which ids it started (``Supervising`` on
``supervisor/<name>``, about once a second, so a world that starts or restarts later
hears it). The world then asks it for those agents' kills, hangs and continues over
world/signal, as it asks its launcher; the supervisor signals only the processes it
started itself, by the PIDs it knows, never a PID anybody reported. It runs until its
agents have all ended (or it is stopped: SIGINT or SIGTERM stop them too), and says how
each ended.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import sys
import time
from pathlib import Path

import numpy as np

from swarm.up import _SIGNALS, Processes, _cmd
from swarm_protocol.access import agent_user
from swarm_protocol.bus import Inbox
from swarm_protocol.keys import Keys
from swarm_protocol.messages import DecodeError, Signal, Supervising, decode, encode
from swarm_protocol.validate import ParameterError, quote

__all__ = ["ANNOUNCE", "main", "parse_ids"]

ANNOUNCE = 1.0  # [s wall] how often it says which agents it started


def parse_ids(text: str) -> list[int]:
    """``0-9``, ``3,5,7`` or a mix (``0-3,8``) -> the ids, ascending; ParameterError
    naming the part at fault."""
    ids: set[int] = set()
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if m is None or (m.group(2) is not None and int(m.group(2)) < int(m.group(1))):
            raise ParameterError("--ids", f"{quote(part)} is not an id or a range "
                                 "like 0-9")
        lo = int(m.group(1))
        ids.update(range(lo, int(m.group(2) or lo) + 1))
    return sorted(ids)


def _name(host: str, pid: int) -> str:
    """A key chunk for this supervisor: its host and pid, letters, digits, _ and -."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", f"{host}-{pid}")


def main(args: argparse.Namespace) -> int:
    from swarm_protocol.zenoh_bus import ZenohBus, auth_from_args

    ids = parse_ids(args.ids)
    host, pid = socket.gethostname(), os.getpid()
    run_dir = Path(args.run_dir or f"runs/supervise-{_name(host, pid)}")
    run_dir.mkdir(parents=True, exist_ok=True)
    creds = Path(args.credentials) if args.credentials else None
    procs = Processes(run_dir, {})
    k = Keys(args.swarm)
    say = (lambda s: None) if args.quiet else (
        lambda s: print(f"swarm supervise: {s}", file=sys.stderr, flush=True))
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    with ZenohBus(args.connect, auth=auth_from_args(args)) as bus:
        inbox = Inbox()
        bus.subscribe(k.signal, inbox)
        key = k.supervisor(_name(host, pid))
        bus.declare(key)
        announce = encode(Supervising(host=host, pid=pid, ids=np.array(ids, dtype=np.int64)))
        try:
            for a in ids:
                auth = ["--auth", str(creds / agent_user(a))] if creds else []
                procs.start(f"agent-{a}", _cmd("agent", "--connect", args.connect, "--swarm",
                                               args.swarm, "--id", str(a), *auth))
            say(f"agents {ids} on {host}, logs in {run_dir}")
            next_say = 0.0
            while any(p.poll() is None for p in procs.procs.values()):
                if time.monotonic() >= next_say:
                    bus.put(key, announce)
                    next_say = time.monotonic() + ANNOUNCE
                item = inbox.get(0.2)
                if item is None:
                    continue
                try:
                    msg = decode(item[1], Signal)
                except DecodeError:
                    continue
                mine = [a for a in msg.ids.tolist() if f"agent-{a}" in procs.procs]
                if mine:
                    sig = _SIGNALS[msg.how]
                    procs.signal([f"agent-{a}" for a in mine], sig)
                    say(f"{sig.name} to agents {mine} (pids "
                        f"{[procs.procs[f'agent-{a}'].pid for a in mine]}), asked by the world")
        except KeyboardInterrupt:
            pass
        finally:
            procs.stop()
    for a in ids:
        code = procs.procs[f"agent-{a}"].returncode
        how = f"by {signal.Signals(-code).name}" if code < 0 else f"with exit {code}"
        say(f"agent {a} (pid {procs.procs[f'agent-{a}'].pid}) ended {how}")
    return 0
