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

:class:`RecordWriter` appends, and a timer flushes to the operating system every
``flush_every`` wall seconds whatever was appended, and at the end, so a process killed
with SIGKILL loses at most that much; each frame's length and checksum make a torn tail
detectable. :func:`read_record` reads up to the last whole frame it can use (each kind's
fields checked: a crafted or corrupted frame ends the reading with the reason, never an
exception) and says where, and why, it stopped.
"""

from __future__ import annotations

import math
import struct
import threading
import zlib
from collections.abc import Iterator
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
MAX_DEPTH = 32  # nesting of a frame's maps and lists; deeper is not a frame this module wrote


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
            if v["dtype"] not in ("<f8", "<i8") or not isinstance(v["data"], bytes) or not (
                    isinstance(v["shape"], list)
                    and all(isinstance(d, int) and d >= 0 for d in v["shape"])):
                raise ValueError("an array that is not little-endian float64 or int64")
            return np.frombuffer(v["data"], dtype=v["dtype"]).reshape(v["shape"]).copy()
        return {k: _unpack(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_unpack(x) for x in v]
    return v


def _depth(v: Any) -> int:
    """How deeply the maps and lists of a decoded frame nest (iteratively: any depth)."""
    deepest, todo = 0, [(v, 1)]
    while todo:
        x, d = todo.pop()
        if isinstance(x, dict | list):
            deepest = max(deepest, d)
            if d <= MAX_DEPTH:
                todo += [(y, d + 1) for y in (x.values() if isinstance(x, dict) else x)]
    return deepest


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _rows(v: Any, n: int, cols: int | None = None) -> bool:
    return (isinstance(v, np.ndarray) and v.ndim == 2 and v.shape[0] == n
            and (cols is None or v.shape[1] == cols))


def _check(kind: str, f: dict) -> str | None:
    """Why a decoded frame of ``kind`` is not one this module wrote (None: it is)."""
    if kind == "header":
        data = f.get("data")
        if not (isinstance(f.get("scenario"), str) and isinstance(f.get("source"), str)
                and isinstance(f.get("model"), str) and isinstance(data, dict)
                and isinstance(data.get(""), dict) and _number(data[""].get("t_end"))
                and isinstance(data[""].get("reproduces", ""), str)):
            return "a header frame without its scenario, source, tables or model"
    elif kind == "tick":
        ids = f.get("ids")
        if not (_number(f.get("t")) and isinstance(ids, np.ndarray) and ids.ndim == 1
                and ids.dtype.kind == "i"):
            return "a tick frame without its time or ids"
        n = ids.size
        if not all(_rows(f.get(k), n, 3 if k in ("pos", "vel") else None)
                   for k in ("pos", "vel", "x", "u")):
            return f"a tick frame at t = {f['t']:g} s whose arrays are not one row per agent"
    elif kind == "event":
        if not (_number(f.get("t")) and isinstance(f.get("event"), str)
                and isinstance(f.get("text", ""), str)):
            return "an event frame without its time and kind"
    elif kind == "result" and not isinstance(f.get("json"), dict):
        return "a result frame without the run's JSON"
    return None


class RecordWriter:
    """Appends frames to ``path`` (created, or truncated); see the module docstring.

    A daemon thread flushes whatever was appended at most ``flush_every`` wall seconds
    earlier, also while nothing new comes (a paused world's last events reach the OS
    within ``flush_every`` of their append, not at the next tick)."""

    def __init__(self, path: str | Path, flush_every: float = 0.5):
        self.path, self.flush_every = Path(path), flush_every
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f: BinaryIO = open(self.path, "wb")
        self.f.write(MAGIC)
        self.f.flush()
        self.frames = 0
        self.bytes = len(MAGIC)
        self._lock = threading.Lock()
        self._dirty = False
        self._closed = threading.Event()
        self._timer = threading.Thread(target=self._flush_loop, daemon=True,
                                       name="record-flush")
        self._timer.start()

    def _flush_loop(self) -> None:
        while not self._closed.wait(self.flush_every):
            self.flush()

    def append(self, kind: str, **data: Any) -> None:
        payload = msgpack.packb({"k": kind, **_pack(data)}, use_bin_type=True)
        with self._lock:
            if self.f.closed:
                return
            self.f.write(_HEAD.pack(len(payload), zlib.crc32(payload)) + payload)
            self._dirty = True
        self.frames += 1
        self.bytes += _HEAD.size + len(payload)

    def flush(self) -> None:
        """Everything appended so far to the OS (a process killed next loses none of it)."""
        with self._lock:
            if self._dirty and not self.f.closed:
                self.f.flush()
                self._dirty = False

    def close(self) -> None:
        self._closed.set()
        with self._lock:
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
            frame = msgpack.unpackb(body, raw=False, strict_map_key=True)
        except (ValueError, TypeError, msgpack.UnpackException) as exc:
            yield at, None, f"a frame that is not msgpack ({str(exc)[:200] or type(exc).__name__})"
            return
        if not isinstance(frame, dict) or not isinstance(frame.get("k"), str):
            yield at, None, "a frame without a kind"
            return
        if _depth(frame) > MAX_DEPTH:
            yield at, None, f"a frame nested deeper than {MAX_DEPTH} levels"
            return
        try:
            frame = _unpack(frame)
        except (ValueError, TypeError) as exc:
            yield at, None, f"a {frame['k'][:40]} frame whose array does not decode " \
                            f"({str(exc)[:200]})"
            return
        why = _check(frame["k"], frame)
        if why is not None:
            yield at, None, why
            return
        at += _HEAD.size + n
        yield at, frame, None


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
