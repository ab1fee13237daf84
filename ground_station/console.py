"""``swarm gs``: the interactive console (prompt_toolkit) on a :class:`Station`.

History (kept in a file across sessions), tab completion of commands, pattern names,
parameter names of the law in force (``mu=``, ``repulsion.Cr=``) and agent ids, and inline
help: the bottom bar, redrawn twice a second, shows the swarm's time, formation and fleet
(ok, failsafe, late, failed...) and the command being typed with its arguments and what it
does. Events (joins, failures, refusals, collisions) print above the prompt as they come,
each once: not those answering this console's own orders (it printed the outcome), nor one
another event sums up. A command that fails prints its reason; the console never exits on
a bad line. Without a terminal it reads commands line by line and prints plain lines.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import TextIO

from prompt_toolkit import PromptSession
from prompt_toolkit.completion import CompleteEvent, Completer, Completion
from prompt_toolkit.document import Document
from prompt_toolkit.history import FileHistory, InMemoryHistory
from prompt_toolkit.patch_stdout import patch_stdout

from ground_station.core.commands import COMMANDS, PATTERNS, parameter_names
from ground_station.station import Station
from swarm_protocol.messages import Event

__all__ = ["GsCompleter", "run_console", "run_plain"]

BAR_REFRESH = 0.5  # [s wall] the bottom bar is redrawn this often (the world's status rate)

_NET = ("latency=", "jitter=", "loss=", "ge_p=", "ge_r=", "ge_loss=", "agent=", "path=")


class GsCompleter(Completer):
    """Completion from the station's view of the swarm (see the module docstring)."""

    def __init__(self, station: Station):
        self.station = station

    def _words(self, verb: str, n_before: int) -> list[str]:
        st = self.station.status
        tables = st.tables if st is not None else None
        if verb in ("set", "analyze"):
            names = parameter_names(tables)
            dotted = [f"{t}.{k}" for t, k in names.values()]
            return [f"{n}=" for n in (*names, *dotted)] + ["at=+1s", "--force"]
        if verb == "pattern":
            if n_before == 1:
                return list(PATTERNS)
            return [f"{n}=" for n in parameter_names(tables)] + ["at=+1s", "--force"]
        if verb == "orient":
            return ["phi=", "theta=", "at=+1s"]
        if verb == "obstacle":
            return ["add", "remove"] if n_before == 1 else ["C=", "L=", "all", "at=+1s"]
        if verb == "net":
            return list(_NET)
        if verb == "kill":
            return [str(a[0]) for a in (st.fleet.get("agents", []) if st else [])
                    if a[1] != "failed"]
        if verb == "help":
            return list(COMMANDS)
        if verb == "mission":
            return ["run"]
        return []

    def get_completions(self, document: Document, complete_event: CompleteEvent
                        ) -> Iterable[Completion]:
        text = document.text_before_cursor
        words = text.split()
        current = "" if text.endswith(" ") or not words else words[-1]
        before = words if text.endswith(" ") else words[:-1]
        options = list(COMMANDS) if not before else self._words(before[0].lower(),
                                                                len(before))
        for o in options:
            if o.startswith(current):
                yield Completion(o, start_position=-len(current))


def _toolbar(station: Station, session: PromptSession):
    def bar() -> str:
        words = session.default_buffer.document.text.split()
        verb = words[0].lower() if words else ""
        if verb in COMMANDS:
            args, what = COMMANDS[verb]
            return f"{station.headline()}  |  {verb} {args}: {what}"
        return f"{station.headline()}  |  tab completes; help lists the commands"

    return bar


#: events the console does not print: each is summed up by another it prints (an agent's
#: late switch, by the formation_late that names every late agent with its time)
FOLDED = frozenset({"late"})


def _show_event(ev: Event) -> None:
    if ev.kind not in FOLDED:
        print(f"[t = {ev.t:.2f} s] {ev.kind}: {ev.text}", flush=True)


def _stop(*_: object) -> None:
    raise SystemExit(0)  # out of the prompt, through its finally (the terminal restored)


def run_console(station: Station, history_file: Path | None = None, owner: bool = False
                ) -> int:
    """The prompt loop; returns the exit code (0: quit or end of input). ``owner``: the
    console of a ``swarm up``: quitting stops the swarm, so Ctrl-C quits as well (130),
    and SIGTERM (the launcher, at the end of the run) leaves the prompt cleanly. With
    stdin or stdout not a terminal (``| tee``, a script) it is :func:`run_plain`."""
    station.owner = owner
    if owner:
        signal.signal(signal.SIGTERM, _stop)
    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        return run_plain(station, sys.stdin)
    history = FileHistory(str(history_file)) if history_file else InMemoryHistory()
    session: PromptSession = PromptSession(history=history,
                                           completer=GsCompleter(station),
                                           complete_while_typing=False,
                                           refresh_interval=BAR_REFRESH)
    session.bottom_toolbar = _toolbar(station, session)
    station.on_event = _show_event
    print(_banner(owner))
    with patch_stdout(raw=True):
        while True:
            try:
                line = session.prompt("gs> ")
            except KeyboardInterrupt:
                if owner:
                    print("interrupted: stopping the swarm")
                    return 130
                continue  # Ctrl-C clears the line, as in a shell
            except EOFError:
                return 0
            out = station.run(line)
            if out.text:
                print(out.text)
            if out.quit:
                return 0


def run_plain(station: Station, lines: TextIO) -> int:
    """The console without a terminal: one command per input line, plain lines out (the
    outcome, then the events as they come, each once, with no prompt, bar or escape
    codes), so that its output can be piped, logged or read by a script."""
    station.on_event = _show_event
    print(_banner(station.owner), flush=True)
    try:
        for line in lines:
            if not line.strip():
                continue
            out = station.run(line)
            if out.text:
                print(out.text, flush=True)
            if out.quit:
                return 0
    except KeyboardInterrupt:
        if station.owner:
            print("interrupted: stopping the swarm", flush=True)
        return 130
    return 0


def _banner(owner: bool) -> str:
    return ("swarm ground station: help lists the commands, tab completes, quit "
            + ("(or Ctrl-C) stops the swarm" if owner else "leaves"))
