"""The runtime benchmark's floor agent (``swarm bench runtime``: ``max_agents_realtime_floor``):
``python -m swarm.bench.floor`` with ``swarm agent``'s flags. It joins and takes part as
an agent does (heartbeats, formations, leave), but answers each sense message with a zero
command for its tick, read with :func:`peek_tick` (nothing decoded or checked, no law, no
watchdog): what the bus and a process per agent cost by themselves. Its command is
encoded as an agent's is (compiled where :mod:`agent.native` is enabled), so that the
baseline costs no more than the agent on that count."""

from __future__ import annotations

import argparse
import sys

import msgpack

from agent import native
from agent.process import Agent, AgentError, main
from swarm_protocol.messages import Command, DecodeError, Tick, Welcome, encode

__all__ = ["FloorAgent", "peek_tick"]


def peek_tick(data: bytes) -> int | None:
    """The ``tick`` field of a message, read without validating anything else (None if it
    has none that is an integer). Never a substitute for :func:`swarm_protocol.codec.decode`."""
    try:
        raw = msgpack.unpackb(bytes(data), raw=False)
    except Exception:  # msgpack raises several types for bad input
        return None
    tick = raw.get("tick") if isinstance(raw, dict) else None
    return tick if type(tick) is int else None


class FloorAgent(Agent):
    """An agent that computes nothing (see the module docstring)."""

    def _session(self, w: Welcome) -> int | str:
        if w.model == "uav":
            raise AgentError("the floor agent: a benchmark's baseline for swarms without "
                             "MAVLink (a UAV's command is a MAVLink frame)")
        return super()._session(w)

    def _take_sense(self, payload: bytes) -> None:
        tick = peek_tick(payload)
        if tick is None:
            self._bad(DecodeError("sense: tick: missing or not an integer"))
            return
        if self.native is not None:
            cmd = native.command(tick, self.id, self.zero_t, self.formation)
        else:
            cmd = encode(Command(tick=tick, id=self.id, u=self.zero_u, mode="law",
                                 formation=self.formation))
        self.bus.put(self.cmd_key, cmd)
        self._answered(tick)

    def _on_tick(self, tick: Tick) -> None:
        if self.realtime:
            super()._on_tick(tick)
        else:  # it reads no sense message's time: no stale-data watchdog
            self.t_seen = max(self.t_seen, tick.t)


if __name__ == "__main__":
    from swarm.cli.agent import add_arguments

    parser = argparse.ArgumentParser(prog="python -m swarm.bench.floor",
                                     description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    sys.exit(main(parser.parse_args(), FloorAgent))
