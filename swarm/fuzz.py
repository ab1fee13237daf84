"""Fuzzing every decoder a process runs on input it did not make.

Each target is a decoder, a few valid seeds (the canonical examples, the shipped files, real
frames) and the errors it may raise: a one-line refusal is a rejection, anything else is a
crash. Inputs are random bytes, or mutations of a seed (bit flips, bytes replaced,
inserted, deleted, a chunk duplicated, truncation, two seeds spliced; for text: lines
deleted or duplicated, numbers replaced by extremes, characters from a hostile alphabet),
drawn from a seeded generator, so a run is repeatable and a crash has its input. ``run``
returns per target: inputs, accepted, rejected (by the first words of the reason), the
crashes (with their inputs) and the slowest input [ms].

Targets: every bus message type (``swarm_protocol.messages.decode``), an agent's compiled
sense decoder (``agent.native.sense``: what it accepts must be what ``decode`` accepts, with the
same values), scenario files (``parse_scenario``), mission files (``parse_mission``),
console lines (``ground_station.core.commands.parse``), flight records as ``swarm replay``
reads them (``parse_record``, the summary and ``--json``; each frame's checksum made right
again, so that a mutation reaches the frame's fields), and MAVLink 2 as the processes take
it: the ground station's and bridge's parser (``Endpoint.parse``, which reports bad frames
and never raises), a UAV autopilot's guidance frames (``Autopilots.guidance``) and the
ground station's frames to a vehicle (``Autopilots.on_down``).
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["TARGETS", "Target", "run", "targets"]

_HOSTILE = "\x00\"'[]{}=.,#\n\t\\ -+eE0123456789nanifINFxyz\u00e9\U0001f600"
_NUMBERS = ["1e309", "-1e309", "nan", "inf", "-0", "0", "-1", "99999999999999999999", "1e-320",
            "true", '"x"', "[]", "{}", "1.5", "18446744073709551616"]


_MISSION = """scenario = "fig4_32_pitchfork"
reproduces = "Figs. 4.31-4.32"

[[step]]
t = 20.0
do = "set mu=-5 r=0"

[[step]]
t = 40.0
do = "set r=4"
"""


@dataclass
class Target:
    name: str
    decode: Callable[[Any], Any]
    seeds: list[Any]  # bytes or str
    errors: tuple[type[BaseException], ...]


@dataclass
class Outcome:
    inputs: int = 0
    accepted: int = 0
    rejected: Counter = field(default_factory=Counter)
    crashes: list = field(default_factory=list)  # (input, repr(exception))
    slowest_ms: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return {"inputs": self.inputs, "accepted": self.accepted,
                "rejected": sum(self.rejected.values()),
                "reasons": dict(self.rejected.most_common(8)), "crashes": len(self.crashes),
                "crash_examples": [c[1] for c in self.crashes[:3]],
                "slowest_ms": self.slowest_ms}


def _mutate_bytes(rng: np.random.Generator, seed: bytes, other: bytes) -> bytes:
    b = bytearray(seed)
    op = rng.integers(8)
    if op == 0 or not b:  # random bytes
        return rng.bytes(int(rng.integers(0, 2 * len(seed) + 8)))
    for _ in range(int(rng.integers(1, 4))):
        i = int(rng.integers(len(b))) if b else 0
        if op == 1 and b:
            b[i] ^= 1 << int(rng.integers(8))
        elif op == 2 and b:
            b[i] = int(rng.integers(256))
        elif op == 3:
            b[i:i] = rng.bytes(int(rng.integers(1, 9)))
        elif op == 4 and b:
            del b[i:i + int(rng.integers(1, 9))]
        elif op == 5 and b:
            j = int(rng.integers(i, len(b) + 1))
            b[j:j] = b[i:j]
        elif op == 6:
            return bytes(b[:int(rng.integers(len(b) + 1))])
        elif op == 7:
            j = int(rng.integers(len(other) + 1))
            return bytes(b[:i]) + other[j:]
    return bytes(b)


def _mutate_text(rng: np.random.Generator, seed: str, other: str) -> str:
    op = rng.integers(6)
    lines = seed.splitlines(keepends=True)
    if op == 0 and lines:  # a line deleted or duplicated
        i = int(rng.integers(len(lines)))
        lines[i:i + 1] = [] if rng.integers(2) else [lines[i], lines[i]]
        return "".join(lines)
    if op == 1:  # a number (or a value) replaced by an extreme
        import re

        spans = [m.span() for m in re.finditer(r"-?\d+(\.\d+)?(e-?\d+)?|\"[^\"\n]*\"", seed)]
        if spans:
            a, b = spans[int(rng.integers(len(spans)))]
            return seed[:a] + _NUMBERS[int(rng.integers(len(_NUMBERS)))] + seed[b:]
    if op == 2:  # characters from a hostile alphabet
        s = list(seed)
        for _ in range(int(rng.integers(1, 6))):
            i = int(rng.integers(len(s) + 1))
            s.insert(i, _HOSTILE[int(rng.integers(len(_HOSTILE)))])
        return "".join(s)
    if op == 3:  # a line of another seed
        o = other.splitlines(keepends=True)
        if o and lines:
            lines.insert(int(rng.integers(len(lines) + 1)), o[int(rng.integers(len(o)))])
            return "".join(lines)
    if op == 4:
        return seed[:int(rng.integers(len(seed) + 1))]
    raw = _mutate_bytes(rng, seed.encode(), other.encode())
    return raw.decode("utf-8", errors="replace")


def targets() -> list[Target]:
    """The decoders and their seeds (built on demand: the seeds need the packages)."""
    from pathlib import Path

    import scenarios
    from ground_station.core.commands import CommandError
    from ground_station.core.commands import parse as parse_command
    from ground_station.core.mission import parse_mission
    from swarm.loader import parse_scenario
    from swarm_protocol.keys import Keys
    from swarm_protocol.mavlink import COMPANION, GCS_COMP, GCS_SYSID, Endpoint, mav2, sysid
    from swarm_protocol.messages import EXAMPLES, MESSAGES, DecodeError, decode, encode
    from swarm_protocol.record import MAGIC, RecordError, RecordWriter
    from swarm_protocol.scenario import ScenarioError
    from swarm_protocol.validate import ParameterError
    from world.autopilot import Autopilots
    from world.core.uav import UAVParams

    out = [Target(f"message:{name}", decode, [encode(EXAMPLES[name])], (DecodeError,))
           for name in sorted(MESSAGES)]
    out.append(Target("agent:sense", _hot_sense, [encode(EXAMPLES["sense"])], (DecodeError,)))
    scen = [p.read_text() for p in sorted(Path(scenarios.folder()).glob("*.toml"))[:12]]
    out.append(Target("scenario", lambda text: parse_scenario(text, "fuzz.toml"), scen,
                      (ScenarioError, ParameterError)))
    here = Path(__file__).resolve().parents[1] / "missions"  # in a source checkout
    mis = [_MISSION] + [p.read_text() for p in sorted(here.glob("*.toml"))]
    out.append(Target("mission", lambda text: parse_mission(text, "fuzz.toml"), mis,
                      (ScenarioError,)))
    lines = ["set steering.mu=5 at=+1s", "pattern ring mu=-2 r=6",
             "net latency=100ms loss=0.2 agent=3", "hang 2 for=5s",
             "setpoint 1 vx=3 vy=-2 yaw=45", "obstacle add 1,2,0 C=2",
             "router restart down=1s", "orient phi=30 theta=10"]
    out.append(Target("console", parse_command, lines, (CommandError,)))
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        w = RecordWriter(Path(tmp) / "r.rec")
        w.append("header", scenario="fuzz", source="fuzz.toml", model="point_mass",
                 data={"": {"t_end": 1.0, "reproduces": "-"}})
        for k in range(3):
            w.append("tick", t=0.1 * k, tick=k, ids=np.arange(3), x=np.zeros((3, 6)),
                     pos=np.zeros((3, 3)), vel=np.zeros((3, 3)), u=np.zeros((3, 3)),
                     formation=0)
        w.append("event", t=0.2, event="join", agent=1, text="x")
        w.append("result", json={"n": 3})
        w.close()
        rec = (Path(tmp) / "r.rec").read_bytes()
    head = len(MAGIC) + 8 + int.from_bytes(rec[len(MAGIC):len(MAGIC) + 4], "little")
    out.append(Target("flight_record", _replay, [rec, rec[:head]], (RecordError,)))
    gcs = Endpoint(GCS_SYSID, GCS_COMP)
    companion = Endpoint(sysid(0), COMPANION)
    frames = [companion.setpoint(1.0, sysid(0), [3.0, 1.0, 0.0, 0.5]),
              gcs.pack(gcs.mav.command_long_encode(sysid(0), 1, mav2.MAV_CMD_NAV_GUIDED_ENABLE,
                                                   0, 1, 0, 0, 0, 0, 0, 0)),
              gcs.pack(gcs.mav.heartbeat_encode(6, 8, 0, 0, 0))]
    out.append(Target("mavlink:parse", lambda b: _no_raise(Endpoint(GCS_SYSID, GCS_COMP).parse,
                                                           b), frames, ()))
    pilots = Autopilots(Keys("fuzz"), UAVParams(), lambda *a: None, lambda s: None)
    pilots.add(0)
    out.append(Target("mavlink:guidance", lambda b: pilots.guidance(0, b), frames[:1],
                      (DecodeError,)))
    origin = np.zeros(3)
    out.append(Target("mavlink:to_vehicle",
                      lambda b: pilots.on_down(0, b, origin, np.array([12.0, 0.0, 0.0])),
                      frames, ()))
    return out


def _replay(data: bytes) -> Any:
    """``swarm replay``'s reading of a record (the summary and ``--json``) after each whole
    frame's checksum is made right again, so that a mutation reaches the frame's decoding
    and its fields (a wrong checksum alone is the first refusal)."""
    import json
    import struct
    import zlib

    from swarm.replay import _jsonable, record_json, summary
    from swarm_protocol.record import MAGIC, RecordError, parse_record

    buf, at = bytearray(data), len(MAGIC)
    while at + 8 <= len(buf):
        (n,) = struct.unpack_from("<I", buf, at)
        if at + 8 + n > len(buf):
            break
        struct.pack_into("<I", buf, at + 4, zlib.crc32(bytes(buf[at + 8:at + 8 + n])))
        at += 8 + n
    rec = parse_record(bytes(buf))
    if rec.header is None:
        raise RecordError(rec.stopped or "no header frame")
    summary(rec)
    return json.dumps(record_json(rec), default=_jsonable)


def _no_raise(fn: Callable[[Any], Any], x: Any) -> Any:
    return fn(x)


def _hot_sense(payload: bytes) -> Any:
    """The compiled sense decoder and pair force as the example's agent runs them (every
    pair term on): where it reads a message otherwise than the Python path
    (:func:`agent.native.mismatch`), a crash; the verdict is ``decode``'s, as in the agent."""
    from agent import native
    from agent.core.pairwise import PairParams
    from swarm_protocol.messages import EXAMPLES, Sense, decode

    params = PairParams(Cr=1.0, Lr=0.5, Zr=3.0, Ca=0.2, Co=0.3)
    reason = native.mismatch(payload, EXAMPLES["sense"].id, params) if native.enabled() else None
    if reason is not None:
        raise AssertionError(f"agent.native.sense: {reason}")
    return decode(payload, Sense, flat=True)


TARGETS = ("message:*", "agent:sense", "scenario", "mission", "console", "flight_record",
           "mavlink:parse", "mavlink:guidance", "mavlink:to_vehicle")


def run(n: int, seed: int = 0, only: list[Target] | None = None) -> dict[str, Outcome]:
    """``n`` inputs per target (see the module docstring)."""
    rng = np.random.default_rng(seed)
    results: dict[str, Outcome] = {}
    for t in only or targets():
        o = results[t.name] = Outcome()
        text = isinstance(t.seeds[0], str)
        for k in range(n):
            s = t.seeds[k % len(t.seeds)]
            other = t.seeds[int(rng.integers(len(t.seeds)))]
            x = _mutate_text(rng, s, other) if text else _mutate_bytes(rng, s, other)
            o.inputs += 1
            t0 = time.perf_counter()
            try:
                t.decode(x)
                o.accepted += 1
            except t.errors as exc:
                o.rejected[" ".join(str(exc).split()[:3])[:60]] += 1
            except Exception as exc:  # a crash: the finding
                o.crashes.append((x, f"{type(exc).__name__}: {exc}"[:300]))
            o.slowest_ms = max(o.slowest_ms, 1e3 * (time.perf_counter() - t0))
    return results
