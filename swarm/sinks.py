"""Where live telemetry goes (``--rerun``, ``--rrd``): plain flags, no rerun import, so a
process that shows nothing never loads it (:mod:`swarm.viewer` does the showing)."""

from __future__ import annotations

import argparse
import dataclasses
import ipaddress
from dataclasses import dataclass

from swarm_protocol.validate import ParameterError

__all__ = ["LOOPBACK", "Sinks", "add_sink_args", "launch_sinks", "sinks_from_args"]

LOOPBACK = "127.0.0.1"


@dataclass(frozen=True)
class Sinks:
    """Where the recording goes: ``spawn`` a viewer, ``connect`` to one (gRPC URL, e.g.
    ``rerun+http://127.0.0.1:9876/proxy``), ``rrd`` a file, ``web`` serve the web viewer
    on this port (its data on a free gRPC port). ``bind``: the address the viewer's
    servers listen on (the web viewer's, a spawned viewer's); 127.0.0.1 unless the user
    opens them to the network (``--rerun-bind 0.0.0.0``)."""

    spawn: bool = False
    connect: str | None = None
    rrd: str | None = None
    web: int | None = None
    bind: str = LOOPBACK

    @property
    def open(self) -> bool:
        """Whether a server listens beyond this machine."""
        return bool(self.spawn or self.web) and not _is_loopback(self.bind)

    @property
    def active(self) -> bool:
        return bool(self.spawn or self.connect or self.rrd or self.web)

    def argv(self) -> list[str]:
        """The same sinks as command-line flags (for a child process)."""
        out = ["--rerun", "spawn"] if self.spawn else []
        out += ["--rerun", f"connect={self.connect}"] if self.connect else []
        out += ["--rerun", f"web={self.web}"] if self.web else []
        out += ["--rerun-bind", self.bind] if self.bind != LOOPBACK else []
        return out + (["--rrd", self.rrd] if self.rrd else [])


def _is_loopback(addr: str) -> bool:
    try:
        return ipaddress.ip_address(addr).is_loopback
    except ValueError:
        return addr == "localhost"


def add_sink_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rerun", action="append", default=[], metavar="SINK",
                   help="live telemetry in rerun: spawn (a viewer), connect[=URL] (a running "
                   "viewer), web[=PORT] (serve the web viewer); repeatable")
    p.add_argument("--rrd", metavar="FILE", default=None,
                   help="save the rerun recording to FILE.rrd")
    p.add_argument("--rerun-bind", metavar="ADDR", default=LOOPBACK,
                   help="the address the viewer's servers listen on (default 127.0.0.1: "
                   "this machine only; 0.0.0.0 opens them to the network)")


def sinks_from_args(args: argparse.Namespace) -> Sinks:
    """The --rerun / --rrd flags as Sinks; ParameterError naming a bad one."""
    spawn, connect, web = False, None, None
    for s in args.rerun:
        name, _, value = s.partition("=")
        if name == "spawn" and not value:
            spawn = True
        elif name == "connect":
            connect = value or "rerun+http://127.0.0.1:9876/proxy"
        elif name == "web":
            if value and not (value.isdigit() and 0 < int(value) < 65536):
                raise ParameterError("--rerun", f"web={value}: the port must be 1-65535")
            web = int(value) if value else 9090
        else:
            raise ParameterError("--rerun", f"{s!r}: use spawn, connect[=URL] or web[=PORT]")
    if args.rrd is not None and not args.rrd.endswith(".rrd"):
        raise ParameterError("--rrd", f"{args.rrd!r}: the file name must end in .rrd")
    bind = getattr(args, "rerun_bind", LOOPBACK)
    try:
        ipaddress.ip_address(bind)
    except ValueError:
        raise ParameterError("--rerun-bind", f"{bind[:200]!r}: not an IP address "
                             "(127.0.0.1, 0.0.0.0, ::)") from None
    return Sinks(spawn, connect, args.rrd, web, bind)


def launch_sinks(given: Sinks, headless: bool, record: str | None,
                 env: dict[str, str], why: str = "headless") -> tuple[Sinks, str]:
    """`swarm up`'s telemetry and the line that says where it goes: the flags if any;
    else, with a console, the native viewer when a display exists (``DISPLAY`` or
    ``WAYLAND_DISPLAY``), otherwise the web viewer on port 9090; headless, none.
    ``record`` (``--record``) also saves the recording to that .rrd file; ``why`` says
    why there is no console (headless, or no terminal)."""
    if given.active:
        chosen, why = given, "as asked"
    elif headless:
        chosen = Sinks()
    elif env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"):
        chosen, why = Sinks(spawn=True, bind=given.bind), "a display is there"
    else:
        chosen, why = Sinks(web=9090, bind=given.bind), "no display: the web viewer"
    if record is not None and chosen.rrd is None:
        chosen = dataclasses.replace(chosen, rrd=record)
    where = [w for w, on in (("a rerun viewer", chosen.spawn),
                             (f"the rerun viewer at {chosen.connect}", chosen.connect),
                             (f"the rerun web viewer on port {chosen.web}", chosen.web),
                             (f"the recording {chosen.rrd}", chosen.rrd)) if on]
    line = f"telemetry: {' and '.join(where) or 'none'} ({why})"
    if chosen.open:
        line += f"; the viewer is OPEN TO THE NETWORK on {chosen.bind} (--rerun-bind)"
    return chosen, line
