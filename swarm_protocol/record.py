"""The flight record: an append-only, crash-safe file of a run (DESIGN.md section 8).

The file is a magic line, then frames::

    b"SWARM-RECORD 1\\n"
    frame := length (u32 little-endian) | CRC-32 of the payload (u32 LE) | payload
    payload := msgpack map {"k": kind, ...}

Kinds: ``header`` (the scenario's name, source and validated tables, the model, the
clock), ``tick`` (sim time t [s], tick, ids (N,), x (N, n_state) the true states, pos
(N, 3) [m], vel (N, 3) [m/s], u (N, k) the commands in force, formation), ``event`` (one
of the run's events), ``result`` (``json``: the run's JSON contract, written when the run
ends). Arrays travel as messages do: ``{"shape", "data", "dtype"}``,
little-endian float64 or int64.

:class:`RecordWriter` appends and flushes to the operating system at least every
``flush_every`` wall seconds and at the end, so a process killed with SIGKILL loses at
most that much; each frame's length and checksum make a torn tail detectable.
:func:`read_record` reads up to the last whole frame and says where, and why, it stopped.
"""

from __future__ import annotations

import struct
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import msgpack
import numpy as np

from swarm_protocol.validate import RunFailure

__all__ = ["MAGIC", "Record", "RecordError", "RecordWriter", "parse_record", "read_record"]

MAGIC = b"SWARM-RECORD 1\n"
_HEAD = struct.Struct("<II")
MAX_FRAME = 1 << 30  # [bytes] a longer length field is corruption, not a frame


class RecordError(RunFailure):
    """Not a flight record, or none to read (one line naming the file; exit 2)."""

    exit_code = 2


def _pack(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        a = np.ascontiguousarray(v)
        kind = "<i8" if a.dtype.kind in "iu" else "<f8"
        return {"shape": list(a.shape), "data": a.astype(kind).tobytes(), "dtype": kind}
    if isinstance(v, dict):
        return {k: _pack(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_pack(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def _unpack(v: Any) -> Any:
    if isinstance(v, dict):
        if set(v) == {"shape", "data", "dtype"}:
            return np.frombuffer(v["data"], dtype=v["dtype"]).reshape(v["shape"]).copy()
        return {k: _unpack(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_unpack(x) for x in v]
    return v


class RecordWriter:
    """Appends frames to ``path`` (created, or truncated); see the module docstring."""

    def __init__(self, path: str | Path, clock: Callable[[], float] = time.monotonic,
                 flush_every: float = 0.5):
        self.path, self.clock, self.flush_every = Path(path), clock, flush_every
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f: BinaryIO = open(self.path, "wb")
        self.f.write(MAGIC)
        self.f.flush()
        self.next_flush = clock() + flush_every
        self.frames = 0
        self.bytes = len(MAGIC)

    def append(self, kind: str, **data: Any) -> None:
        payload = msgpack.packb({"k": kind, **_pack(data)}, use_bin_type=True)
        self.f.write(_HEAD.pack(len(payload), zlib.crc32(payload)))
        self.f.write(payload)
        self.frames += 1
        self.bytes += _HEAD.size + len(payload)
        now = self.clock()
        if now >= self.next_flush:
            self.f.flush()  # to the OS: a killed process loses nothing after this
            self.next_flush = now + self.flush_every

    def flush(self) -> None:
        """Everything appended so far to the OS (a process killed next loses none of it)."""
        self.f.flush()
        self.next_flush = self.clock() + self.flush_every

    def close(self) -> None:
        if not self.f.closed:
            self.f.flush()
            self.f.close()


@dataclass
class Record:
    """A record read back: its frames by kind, and where reading stopped (None: at the
    end of a whole file)."""

    path: Path
    header: dict | None = None
    ticks: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    result: dict | None = None
    frames: int = 0
    stopped: str | None = None

    @property
    def complete(self) -> bool:
        return self.stopped is None and self.result is not None


def _frames(data: bytes) -> Iterator[tuple[int, dict | None, str | None]]:
    """(the byte after each whole frame, the frame) in order; a bad tail ends the
    iteration with (its start, None, why)."""
    at = len(MAGIC)
    while at < len(data):
        if len(data) - at < _HEAD.size:
            yield at, None, f"a torn frame header ({len(data) - at} of {_HEAD.size} bytes)"
            return
        n, crc = _HEAD.unpack_from(data, at)
        if n > MAX_FRAME:
            yield at, None, f"a frame length of {n} bytes (corrupt)"
            return
        body = data[at + _HEAD.size:at + _HEAD.size + n]
        if len(body) < n:
            yield at, None, f"a torn frame ({len(body)} of {n} bytes)"
            return
        if zlib.crc32(body) != crc:
            yield at, None, "a checksum mismatch"
            return
        try:
            frame = msgpack.unpackb(body, raw=False)
        except (ValueError, msgpack.UnpackException) as exc:
            yield at, None, f"a frame that is not msgpack ({exc})"
            return
        if not isinstance(frame, dict) or "k" not in frame:
            yield at, None, "a frame without a kind"
            return
        at += _HEAD.size + n
        yield at, _unpack(frame), None


def read_record(path: str | Path) -> Record:
    """Every whole frame of the record at ``path``; ``stopped`` says where a cut or
    corrupted tail begins. RecordError if the file is not a flight record."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordError(f"{path}: {exc.strerror or exc}") from None
    return parse_record(data, path)


def parse_record(data: bytes, path: str | Path = "<bytes>") -> Record:
    """A flight record's bytes (as :func:`read_record`; ``path`` names it in messages)."""
    path = Path(path)
    if not data.startswith(MAGIC):
        raise RecordError(f"{path}: not a flight record (it does not start with "
                          f"{MAGIC.strip().decode()!r})")
    rec = Record(path)
    last = len(MAGIC)
    for at, frame, why in _frames(data):
        if frame is None:
            rec.stopped = (f"{path}: read up to byte {last} ({rec.frames} whole frames); "
                           f"then {why}")
            break
        rec.frames += 1
        last = at
        kind = frame.pop("k")
        if kind == "header":
            rec.header = frame
        elif kind == "tick":
            rec.ticks.append(frame)
        elif kind == "event":
            rec.events.append(frame)
        elif kind == "result":
            rec.result = frame.get("json")
    if rec.header is None and rec.stopped is None:
        rec.stopped = f"{path}: no header frame"
    return rec
