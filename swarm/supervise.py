"""A launched process dies with its launcher.

The launcher (``swarm up``) starts every process of a run with ``LAUNCHER_ENV`` set to its
own PID. Such a child calls :func:`die_with_launcher` first thing: on Linux it asks the
kernel for SIGKILL when its parent dies (``prctl(PR_SET_PDEATHSIG)``, which also covers a
SIGKILLed launcher), and elsewhere a daemon thread checks its parent every
``POLL`` seconds. A launcher that died before the request is seen at once (the parent is
then no longer that PID), so no process of a run outlives its launcher, however the
launcher ends.

``python -m swarm.supervise PROGRAM ARGS...`` runs a program that is not ours (the rerun
viewer's server) the same way: the signal is asked for, then PROGRAM replaces this
process (the request survives ``execv``), so it dies with the process that started it.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from pathlib import Path

__all__ = ["LAUNCHER_ENV", "POLL", "alive", "children", "die_with_launcher", "wait_gone"]

LAUNCHER_ENV = "SWARM_LAUNCHER_PID"
POLL = 0.5  # [s wall] where there is no parent-death signal: how often the parent is checked
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _parent_death_signal(sig: int) -> bool:
    """Linux: the kernel sends ``sig`` to this process when its parent thread exits."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)  # this process's own symbols: libc's
        return libc.prctl(_PR_SET_PDEATHSIG, sig, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(POLL)
    os._exit(1)


def die_with_launcher(env: dict[str, str] | None = None) -> int | None:
    """If this process was started by a launcher (``LAUNCHER_ENV``), end it when the
    launcher ends; returns the launcher's PID, or None when there is none to follow."""
    # popped: a process this one starts follows its own launcher, not this one's
    value = (os.environ if env is None else env).pop(LAUNCHER_ENV, None)
    if not value:
        return None
    try:
        parent = int(value)
    except ValueError:
        return None
    if not _parent_death_signal(signal.SIGKILL):
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True,
                         name="parent-watch").start()
    if os.getppid() != parent:  # the launcher was gone before the request took hold
        os._exit(1)
    return parent


def children(pid: int) -> list[int]:
    """Linux: the PIDs whose parent is ``pid`` (from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    """Linux: whether ``pid`` runs (a zombie has ended; only its parent's wait is left)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def wait_gone(pids: list[int], wait: float) -> list[int]:
    """Wait up to ``wait`` wall seconds for every one of ``pids`` to end; those left."""
    deadline = time.monotonic() + wait
    while (left := [p for p in pids if alive(p)]) and time.monotonic() < deadline:
        time.sleep(0.02)
    return left


def _exec_dying_with_parent(argv: list[str]) -> None:
    parent = os.getppid()
    if not _parent_death_signal(signal.SIGKILL) or os.getppid() != parent:
        os._exit(1)
    os.execv(argv[0], argv)


if __name__ == "__main__":
    _exec_dying_with_parent(sys.argv[1:])
