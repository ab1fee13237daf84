"""The wire contract: versioned messages, a msgpack codec, strict decoding.

Every message is a frozen dataclass; on the wire it is a msgpack map
``{"v": SCHEMA_VERSION, "type": <name>, <field>: <value>, ...}``. Arrays travel as
``{"shape": [...], "data": <little-endian bytes>}`` (float64, or int64 for ids), one row per
agent as everywhere else (SI units). ``EXAMPLES`` holds one canonical instance of every
message (a test round-trips each and feeds every decoder garbage).

:func:`decode` never trusts its input: size, msgpack syntax, the schema version, the type,
the exact field set, every field's type and range, array shapes and dtypes, finiteness (no
NaN or inf in a state or a command; tables may hold inf, as TOML does: Z_r = inf) and
cross-field shapes. Anything wrong raises :class:`DecodeError`, whose text names the message
type and the field; a process counts it, logs it once per sender, and drops the message.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import sys
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import msgpack
import numpy as np
from numpy.typing import NDArray

from swarm_protocol.validate import QUOTE, quote, strictly_ascending

__all__ = [
    "EXAMPLES",
    "MAX_BYTES",
    "MESSAGES",
    "ORDER_ACTIONS",
    "ORDER_STATES",
    "SCHEMA_VERSION",
    "Ack",
    "Command",
    "Control",
    "DecodeError",
    "Done",
    "Event",
    "Flat",
    "Formation",
    "Heartbeat",
    "Join",
    "Order",
    "OrderStatus",
    "Refusal",
    "Restart",
    "Sense",
    "SenseTick",
    "Signal",
    "Spawn",
    "Status",
    "Supervising",
    "Telemetry",
    "Tick",
    "Welcome",
    "decode",
    "encode",
    "fast_decoder",
    "peek_tick",
]

#: the wire schema's version: every message carries it, and a decoder refuses any other
SCHEMA_VERSION = 2
#: the largest message any decoder accepts [bytes] (a 10,000-agent telemetry frame is ~1 MB)
MAX_BYTES = 8 * 1024 * 1024
MAX_ID = 2**31 - 1
MAX_STR = 4096
MAX_FRAMES = 1120  # four MAVLink 2 frames of the largest size (280 bytes)
MAX_DEPTH = 8

Array = NDArray[np.float64]


class DecodeError(ValueError):
    """A message that does not meet the contract (the text names the type and field;
    ``message`` and ``field`` say them apart, where the decoder knew them)."""

    def __init__(self, text: str, message: str | None = None, field: str | None = None):
        super().__init__(text)
        self.message, self.field = message, field


# --------------------------------------------------------------------------------------
# field kinds


@dataclass(frozen=True)
class _Kind:
    name: str
    dtype: str | None = None  # arrays: "<f8" or "<i8"
    shape: tuple | None = None  # arrays: None for a free dimension
    choices: tuple | None = None  # strings


INT = _Kind("int")
ID = _Kind("id")  # 0 <= id <= MAX_ID
OPT_ID = _Kind("opt_id")  # an id or -1 (none)
FLOAT = _Kind("float")  # finite
STR = _Kind("str")
BOOL = _Kind("bool")
BYTES = _Kind("bytes")  # at most MAX_FRAMES bytes (MAVLink frames)
TABLES = _Kind("tables")  # plain data: the scenario's tables (inf allowed, NaN not)


def _array(dtype: str, *shape: int | None) -> _Kind:
    return _Kind("array", dtype, tuple(shape))


def _choice(*choices: str) -> _Kind:
    return _Kind("choice", choices=choices)


def _fail(msg: str, field: str, reason: str):
    raise DecodeError(f"{msg}: {field}: {reason}", msg, field)


def _name(key: Any) -> str:
    """A map key as an error message names it: as it is if it is a short printable
    string, else its quoted repr (a key with a newline in it, or bytes, or 100 KB long,
    still makes a short one-line error)."""
    if isinstance(key, str) and key.isprintable() and len(key) <= QUOTE:
        return key
    return quote(key)


def plain(v: Any) -> Any:
    """Mappings and tuples as plain dicts and lists, recursively: data msgpack carries
    (an order's arguments, the flight record's header)."""
    if isinstance(v, Mapping):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [plain(x) for x in v]
    return v


def _check_plain(msg: str, field: str, v: Any, depth: int = 0) -> Any:
    if depth > MAX_DEPTH:
        _fail(msg, field, f"nested deeper than {MAX_DEPTH}")
    if v is None or isinstance(v, bool | int | str):
        if isinstance(v, str) and len(v) > MAX_STR:
            _fail(msg, field, f"string longer than {MAX_STR}")
        return v
    if isinstance(v, float):
        if math.isnan(v):
            _fail(msg, field, "NaN")
        return v
    if isinstance(v, list | tuple):
        return [_check_plain(msg, field, x, depth + 1) for x in v]
    if isinstance(v, dict):
        out = {}
        for k, x in v.items():
            if not isinstance(k, str):
                _fail(msg, field, f"a key of type {type(k).__name__}")
            out[k] = _check_plain(msg, f"{field}.{_name(k)}", x, depth + 1)
        return out
    _fail(msg, field, f"{type(v).__name__} is not plain data")


_INT_RANGE = {"int": (-(2**53), 2**53), "id": (0, MAX_ID), "opt_id": (-1, MAX_ID)}


def _dec_int(msg: str, field: str, kind: _Kind, v: Any) -> int:
    if type(v) is not int:  # bool is a subclass of int: refused too
        _fail(msg, field, f"expected an integer, got {type(v).__name__}")
    lo, hi = _INT_RANGE[kind.name]
    if not lo <= v <= hi:
        _fail(msg, field, f"{v} is out of range [{lo}, {hi}]")
    return v


def _dec_float(msg: str, field: str, kind: _Kind, v: Any) -> float:
    if type(v) is not float:
        if type(v) is not int:
            _fail(msg, field, f"expected a number, got {type(v).__name__}")
        v = float(v)
    if not math.isfinite(v):
        _fail(msg, field, f"{v} is not finite")
    return v


def _dec_bool(msg: str, field: str, kind: _Kind, v: Any) -> bool:
    if type(v) is not bool:
        _fail(msg, field, f"expected true or false, got {type(v).__name__}")
    return v


def _dec_str(msg: str, field: str, kind: _Kind, v: Any) -> str:
    if not isinstance(v, str) or len(v) > MAX_STR:
        _fail(msg, field, f"expected a string of at most {MAX_STR} characters")
    return v


def _dec_choice(msg: str, field: str, kind: _Kind, v: Any) -> str:
    if v not in kind.choices:
        _fail(msg, field, f"{quote(v)} is not one of {', '.join(kind.choices)}")
    return v


def _dec_bytes(msg: str, field: str, kind: _Kind, v: Any) -> bytes:
    if type(v) is not bytes or len(v) > MAX_FRAMES:
        _fail(msg, field, f"expected at most {MAX_FRAMES} bytes")
    return v


def _dec_tables(msg: str, field: str, kind: _Kind, v: Any) -> dict:
    if not isinstance(v, dict):
        _fail(msg, field, f"expected a map, got {type(v).__name__}")
    return _check_plain(msg, field, v)


#: arrays of at most this many bytes are checked value by value in Python, not by numpy:
#: an agent decodes a few small arrays per tick, 50 ms apart, with the machine's caches
#: cold by then, and there every distinct numpy function called costs a cache-cold call
#: (tens of microseconds) where a Python loop over 64 values costs a few. Decoded flat
#: (into Python numbers: an agent's sense message), an array of any size is checked in
#: Python: there the numbers are made Python numbers anyway.
_SMALL = 8 * 64
_LITTLE = sys.byteorder == "little"  # the wire is little-endian; memoryview is native
_PAYLOADS = (bytes, bytearray, memoryview)  # what decode takes (a tuple, built once)


class Flat(list):
    """An array decoded flat (``decode(..., flat=True)``): its values as Python numbers in
    C order, with the ``shape`` they have (one agent's hot path then touches no numpy)."""

    __slots__ = ("shape",)

    @classmethod
    def of(cls, values: list, shape: list[int]) -> Flat:
        out = cls(values)
        out.shape = tuple(shape)
        return out

    def tolist(self) -> list:
        return self


def _dec_array(msg: str, field: str, kind: _Kind, v: Any, flat: bool = False) -> NDArray:
    shape = v.get("shape") if type(v) is dict and len(v) == 2 else None
    data = v.get("data") if shape is not None else None
    if type(shape) is not list or data is None:
        _fail(msg, field, "expected an array {shape, data}")
    if len(shape) != len(kind.shape):
        _fail(msg, field, f"bad shape {quote(shape)}, expected {len(kind.shape)} dimensions")
    n = 8
    for got, want in zip(shape, kind.shape, strict=True):
        if type(got) is not int or not 0 <= got <= MAX_ID:
            _fail(msg, field, f"bad shape {quote(shape)}, expected {len(kind.shape)} dimensions")
        if want is not None and got != want:
            _fail(msg, field, f"shape {tuple(shape)}, expected {kind.shape}")
        n *= got
    if type(data) is not bytes or len(data) != n:
        _fail(msg, field, f"{len(data) if isinstance(data, bytes) else type(data).__name__} "
              f"bytes of data for shape {tuple(shape)}")
    if (flat or n <= _SMALL) and _LITTLE:  # looked at in Python (see _SMALL)
        values = memoryview(data).cast("d" if kind.dtype == "<f8" else "q")
        if kind.dtype == "<f8":
            if not all(map(math.isfinite, values)):
                _fail(msg, field, "NaN or inf in the array")
        elif n and (min(values) < 0 or max(values) > MAX_ID):
            _fail(msg, field, "an id out of range")
        if flat:
            return Flat.of(values.tolist(), shape)
    a = np.frombuffer(bytearray(data), dtype=kind.dtype).reshape(shape)  # its own memory
    if n > _SMALL or not _LITTLE:
        if kind.dtype == "<f8":
            if not np.isfinite(a).all():
                _fail(msg, field, "NaN or inf in the array")
        elif a.size and (a.min() < 0 or a.max() > MAX_ID):
            _fail(msg, field, "an id out of range")
    return Flat.of(a.reshape(-1).tolist(), shape) if flat else a


def _dec_flat(msg: str, field: str, kind: _Kind, v: Any) -> Flat:
    return _dec_array(msg, field, kind, v, flat=True)


#: one decoder per field kind (looked up once per message type, at registration)
_DECODERS = {"int": _dec_int, "id": _dec_int, "opt_id": _dec_int, "float": _dec_float,
             "str": _dec_str, "bool": _dec_bool, "bytes": _dec_bytes, "choice": _dec_choice,
             "tables": _dec_tables, "array": _dec_array}
_FLAT_DECODERS = {**_DECODERS, "array": _dec_flat}


_FAST_KINDS = frozenset(_DECODERS) - {"tables"}  # the kinds _fast_decoder covers
_UNBUILT = object()


def fast_decoder(cls: type, flat: bool = False) -> Callable[[dict], Any] | None:
    """Message type ``cls``'s one-pass decoder (:func:`_fast_decoder`), made at the first
    call (each process compiles those of the types it decodes, about 0.5 ms each, not all
    of them at import: 15 ms, in each of a hundred agent processes)."""
    attr = "FAST_FLAT" if flat else "FAST"
    fast = getattr(cls, attr)
    if fast is _UNBUILT:
        fast = _fast_decoder(cls, flat)
        setattr(cls, attr, fast)
    return fast


def _fast_decoder(cls: type, flat: bool) -> Callable[[dict], Any] | None:
    """One function that decodes a message of type ``cls`` from its unpacked map in one
    pass, for the well-formed case only: it returns None at the first field that is not
    plainly right (missing, another type, out of range, NaN or inf, a large array to
    decode into numpy), and :func:`decode` then takes the field-by-field path, which
    accepts or refuses it and says why. What it accepts it decodes to the same values (a
    test compares the two on generated messages and on mangled ones). A sense message is
    decoded in one function instead of sixteen calls (each call a cost on an agent's
    per-message path). None for a type with a field it does not cover (a table)."""
    fields = cls.FIELDS
    if any(kind.name not in _FAST_KINDS for kind in fields.values()):
        return None
    env: dict[str, Any] = {"cls": cls, "isfinite": math.isfinite, "memoryview": memoryview,
                           "Flat": Flat, "np": np, "bytearray": bytearray,
                           "object_new": object.__new__}
    names = list(fields)
    lines = ["def fast(raw):", "    try:",
             *(f"        v{i} = raw[{name!r}]" for i, name in enumerate(names)),
             "    except KeyError:", "        return None"]
    for i, kind in enumerate(fields.values()):
        v = f"v{i}"
        k = kind.name
        if k in _INT_RANGE:
            lo, hi = _INT_RANGE[k]
            lines.append(f"    if type({v}) is not int or not {lo} <= {v} <= {hi}: return None")
        elif k == "float":
            lines.append(f"    if type({v}) is not float or not isfinite({v}): return None")
        elif k == "str":
            lines.append(f"    if type({v}) is not str or len({v}) > {MAX_STR}: return None")
        elif k == "bool":
            lines.append(f"    if type({v}) is not bool: return None")
        elif k == "bytes":
            lines.append(f"    if type({v}) is not bytes or len({v}) > {MAX_FRAMES}: "
                         "return None")
        elif k == "choice":
            env[f"c{i}"] = frozenset(kind.choices)
            lines.append(f"    if type({v}) is not str or {v} not in c{i}: return None")
        else:  # an array (small unless flat), little-endian host: as _dec_array checks it
            if not _LITTLE:
                return None
            dims = len(kind.shape)
            lines += [f"    if type({v}) is not dict or len({v}) != 2: return None",
                      f"    s{i} = {v}.get('shape'); d{i} = {v}.get('data')",
                      f"    if type(s{i}) is not list or len(s{i}) != {dims} or "
                      f"type(d{i}) is not bytes: return None"]
            size = ["8"]
            for j, want in enumerate(kind.shape):
                dim = f"s{i}[{j}]"
                lines.append(f"    if type({dim}) is not int or not 0 <= {dim} <= {MAX_ID}"
                             + (f" or {dim} != {want}" if want is not None else "")
                             + ": return None")
                size.append(dim)
            # decoded flat, an array of any size becomes Python numbers (see _SMALL)
            big = "" if flat else f" or len(d{i}) > {_SMALL}"
            lines.append(f"    if len(d{i}) != {' * '.join(size)}{big}: return None")
            if kind.dtype == "<f8":
                lines += [f"    x{i} = memoryview(d{i}).cast('d').tolist()",
                          # a sum is finite only if every term is (one that overflows
                          # goes the long way, which accepts it)
                          f"    if not isfinite(sum(x{i})): return None"]
            else:
                lines += [f"    x{i} = memoryview(d{i}).cast('q').tolist()",
                          f"    if x{i} and (min(x{i}) < 0 or max(x{i}) > {MAX_ID}): "
                          "return None"]
            if flat:
                lines += [f"    {v} = Flat(x{i})", f"    {v}.shape = tuple(s{i})"]
            else:
                lines.append(f"    {v} = np.frombuffer(bytearray(d{i}), "
                             f"dtype={kind.dtype!r}).reshape(s{i})")
    lines += ["    msg = object_new(cls)",
              "    msg.__dict__.update(" + ", ".join(f"{name}=v{i}" for i, name in
                                                    enumerate(names)) + ")",
              "    return msg"]
    exec("\n".join(lines), env)  # the source is made here, from FIELDS only
    return env["fast"]


def _encode_field(kind: _Kind, v: Any) -> Any:
    if kind.name == "array":
        if type(v) is tuple and kind.dtype == "<f8" and len(kind.shape) == 1:
            # a few floats (one agent's command): packed as they are, no numpy
            return {"shape": [len(v)], "data": struct.pack(f"<{len(v)}d", *v)}
        a = np.ascontiguousarray(v, dtype=kind.dtype)
        return {"shape": list(a.shape), "data": a.tobytes()}
    if kind.name == "float":
        return float(v)
    if kind.name in ("int", "id", "opt_id"):
        return int(v)
    return v


class _Message:
    TYPE: ClassVar[str]
    FIELDS: ClassVar[dict[str, _Kind]]
    DECODE: ClassVar[tuple]
    DECODE_FLAT: ClassVar[tuple]  # the same, arrays as Flat
    FAST: ClassVar[Any]  # the one-pass decoder (fast_decoder), built at its first use
    FAST_FLAT: ClassVar[Any]
    KEYS: ClassVar[frozenset]  # the keys of its wire map

    def check(self) -> None:
        """Cross-field rules (shapes that must agree); raises DecodeError."""

    def to_wire(self) -> dict[str, Any]:
        out: dict[str, Any] = {"v": SCHEMA_VERSION, "type": self.TYPE}
        for name, kind in self.FIELDS.items():
            out[name] = _encode_field(kind, getattr(self, name))
        return out

    def __eq__(self, other: object) -> bool:  # arrays compare by value
        if type(other) is not type(self):
            return NotImplemented
        return all(np.array_equal(getattr(self, f), getattr(other, f))
                   if isinstance(getattr(self, f), np.ndarray) else
                   getattr(self, f) == getattr(other, f) for f in self.FIELDS)

    __hash__ = None  # type: ignore[assignment]


def _message(type_name: str, **fields: _Kind):
    """Class decorator: register a message type and its field kinds."""

    def wrap(cls):
        cls = dataclass(frozen=True, eq=False)(cls)
        cls.TYPE, cls.FIELDS = type_name, fields
        cls.DECODE = tuple((name, _DECODERS[kind.name], kind) for name, kind in fields.items())
        cls.DECODE_FLAT = tuple((name, _FLAT_DECODERS[kind.name], kind)
                                for name, kind in fields.items())
        cls.KEYS = frozenset(fields) | {"v", "type"}
        cls.FAST = cls.FAST_FLAT = _UNBUILT  # built at its first use (fast_decoder)
        names = [f.name for f in dataclasses.fields(cls)]
        assert names == list(fields), (type_name, names)
        MESSAGES[type_name] = cls
        return cls

    return wrap


MESSAGES: dict[str, type] = {}


# --------------------------------------------------------------------------------------
# the messages


@_message("tick", tick=INT, t=FLOAT)
class Tick(_Message):
    """The world's clock: control tick number and sim time [s]."""

    tick: int
    t: float


@_message("join", nonce=STR, requested_id=OPT_ID, pid=INT, host=STR)
class Join(_Message):
    """An agent asks to join; ``requested_id`` -1 lets the world choose; ``pid`` and
    ``host`` name its process in logs and events (nothing signals a PID an agent reports:
    kills and hangs go through the launcher that started it)."""

    nonce: str
    requested_id: int
    pid: int
    host: str


@_message("welcome", nonce=STR, id=ID, tick=INT, t=FLOAT, model=STR, n_input=INT,
          tables=TABLES, formation=INT, clock=_choice("lockstep", "realtime"), speed=FLOAT,
          watchdog=FLOAT, heartbeat=FLOAT, world_lost=_choice("exit", "wait"),
          world_timeout=FLOAT, router_timeout=FLOAT)
class Welcome(_Message):
    """The world's answer to a join: the agent's id, the law's tables in force (steering,
    repulsion, ..., dynamics), the formation sequence number they belong to, the clock
    mode and speed (sim s per wall s, realtime), the stale-data watchdog [s sim time],
    the heartbeat period [s wall], and what the agent does when the world's liveliness
    token goes (failsafe at once, then ``exit`` after ``world_timeout`` [s wall] or
    ``wait`` for a new world; a router gone ``router_timeout`` [s wall] counts as the
    world's loss)."""

    nonce: str
    id: int
    tick: int
    t: float
    model: str
    n_input: int
    tables: dict
    formation: int
    clock: str
    speed: float
    watchdog: float
    heartbeat: float
    world_lost: str
    world_timeout: float
    router_timeout: float


@_message("refusal", nonce=STR, reason=STR)
class Refusal(_Message):
    """The world's answer to a join it will not take (on the same key as a welcome): the
    id it asks for is flying in another process, whose pid and host ``reason`` names."""

    nonce: str
    reason: str


@_message("supervising", host=STR, pid=INT, ids=_array("<i8", None))
class Supervising(_Message):
    """A per-host supervisor (``swarm supervise``, process ``pid`` on ``host``) started the
    processes of these agent ids, and says so about once a second: the world asks it, as
    it asks its launcher (world/signal), for their kills, hangs and continues. It signals
    only processes it started itself."""

    host: str
    pid: int
    ids: NDArray[np.int64]


@_message("formation", seq=INT, apply_at=FLOAT, tables=TABLES)
class Formation(_Message):
    """New law tables for every agent, applied at sim time ``apply_at`` [s] (the swarm
    bifurcates at once); applying one twice changes nothing. The world re-sends it to each
    agent, over that agent's command path, until the agent acknowledges it."""

    seq: int
    apply_at: float
    tables: dict


@_message("ack", id=ID, seq=INT, state=_choice("received", "applied"), t=FLOAT)
class Ack(_Message):
    """Agent ``id`` has formation ``seq`` ("received": it will apply it at ``t`` [s sim]),
    or applied it at sim time ``t`` ("applied"). Sent for every copy received."""

    id: int
    seq: int
    state: str
    t: float


ORDER_ACTIONS = ("formation", "net", "kill", "hang", "cont", "add", "crash", "router",
                 "pause", "resume")


@_message("order", origin=STR, seq=INT, action=_choice(*ORDER_ACTIONS), apply_at=FLOAT,
          args=TABLES, forced=BOOL, text=STR)
class Order(_Message):
    """A ground station's order to the world, ``seq`` counting per ``origin`` (the
    console's session); re-sent until the world answers, applied once.

    ``formation``: ``args`` is a schedule change (``{"steering": {"mu": 5.0}}``) that every
    agent applies at ``apply_at`` [s sim]; ``net``: impairment keys (``latency``, ``loss``,
    ...) plus optional ``agent`` and ``path`` (sense|command|all); ``kill``: ``ids``;
    ``hang``: ``ids`` and optional ``for`` [s sim] (SIGSTOP, SIGCONT after); ``cont``:
    ``ids`` (SIGCONT); ``add``: ``n``; ``crash``: none (the world kills itself);
    ``router``: ``down`` [s wall] (the launcher restarts it); ``pause``, ``resume``: none.
    ``forced``: sent past a failed pre-flight check (flagged in the events). ``text``: the
    command as typed."""

    origin: str
    seq: int
    action: str
    apply_at: float
    args: dict
    forced: bool
    text: str


ORDER_STATES = ("accepted", "refused", "delivered", "applied", "late", "failed")


@_message("order_status", origin=STR, seq=INT, state=_choice(*ORDER_STATES), formation=INT,
          apply_at=FLOAT, acked=_array("<i8", None), missing=_array("<i8", None), text=STR)
class OrderStatus(_Message):
    """The world's answer to an order, re-published as its delivery progresses:
    ``accepted`` (formation seq assigned), ``refused`` (with the reason in ``text``),
    ``delivered`` (every live agent acknowledged), then the application report: ``applied``
    (every agent due applied it at ``apply_at``), ``late`` (every one applied it, some
    after ``apply_at``: ``text`` says who and by how much), or ``failed`` (the agents in
    ``missing`` had not acknowledged, or never applied it, by the deadline). Orders other
    than formations end ``applied`` or ``refused``."""

    origin: str
    seq: int
    state: str
    formation: int
    apply_at: float
    acked: NDArray[np.int64]
    missing: NDArray[np.int64]
    text: str


@_message("status", t=FLOAT, tick=INT, clock=_choice("lockstep", "realtime"), paused=BOOL,
          scenario=STR, model=STR, formation=INT, tables=TABLES, context=TABLES,
          fleet=TABLES)
class Status(_Message):
    """The world's state for a ground station, about twice a second: sim time, the law's
    tables in force (formation ``formation``), what a pre-flight check needs (``context``:
    the scenario's dynamics, actuator, safety and control tables) and ``fleet``:
    ``{"agents": [[id, state, seconds since last heard, formation], ...]}``."""

    t: float
    tick: int
    clock: str
    paused: bool
    scenario: str
    model: str
    formation: int
    tables: dict
    context: dict
    fleet: dict


@_message("sense", tick=INT, t=FLOAT, t_now=FLOAT, id=ID, pos=_array("<f8", 3),
          vel=_array("<f8", 3), nbr_ids=_array("<i8", None), nbr_pos=_array("<f8", None, 3),
          nbr_vel=_array("<f8", None, 3), formation=INT)
class Sense(_Message):
    """What agent ``id`` senses: its own position [m] and velocity [m/s] and its neighbours
    within Z_r (ids ascending), as the world saw them at sim time ``t``, delivered at
    ``t_now`` (later by the link's latency); ``formation`` the latest formation issued."""

    tick: int
    t: float
    t_now: float
    id: int
    pos: Array
    vel: Array
    nbr_ids: NDArray[np.int64]
    nbr_pos: Array
    nbr_vel: Array
    formation: int

    def check(self) -> None:
        k = self.nbr_ids.shape[0]
        if self.nbr_pos.shape[0] != k or self.nbr_vel.shape[0] != k:
            raise DecodeError(f"sense: nbr_pos: {self.nbr_pos.shape[0]} rows for {k} ids")
        ids = self.nbr_ids.tolist()
        if not strictly_ascending(ids):
            raise DecodeError("sense: nbr_ids: not strictly ascending")
        if self.id in ids:
            raise DecodeError("sense: nbr_ids: contains the agent itself")


@_message("command", tick=INT, id=ID, u=_array("<f8", None), mode=_choice("law", "failsafe"),
          formation=INT, mavlink=BYTES)
class Command(_Message):
    """Agent ``id``'s command for control tick ``tick`` (force [N], velocity [m/s], or
    speed [m/s] and heading [rad]); ``mode`` "failsafe" asks the vehicle to brake (second
    order) or slow down and hold heading (speed/heading) on its own. A UAV's guidance
    travels as its autopilot takes it: ``u`` empty and ``mavlink`` one MAVLink 2
    SET_POSITION_TARGET_LOCAL_NED frame (:mod:`swarm_protocol.mavlink`)."""

    tick: int
    id: int
    u: Array
    mode: str
    formation: int
    mavlink: bytes = b""

    def check(self) -> None:
        if self.mavlink:
            if self.u.shape[0] or self.mode != "law":
                raise DecodeError("command: mavlink: a guidance frame comes with an empty u "
                                  "and mode law")
        elif not 1 <= self.u.shape[0] <= 3:
            raise DecodeError(f"command: u: {self.u.shape[0]} components, expected 1-3")


@_message("heartbeat", id=ID, seq=INT, state=_choice("ok", "failsafe"), t=FLOAT)
class Heartbeat(_Message):
    """The agent's application heartbeat (``t`` the last sim time it saw)."""

    id: int
    seq: int
    state: str
    t: float


@_message("control", id=ID, action=_choice("leave", "rejoin"), reason=STR, nonce=STR)
class Control(_Message):
    """The world tells an agent it was removed: ``leave`` (exit), or ``rejoin`` (it was
    taken for hung: join again, asking for the same id). ``nonce`` is the join request of
    the membership it ends: a copy that comes after the agent has joined again (the world
    re-tells a removed agent that still talks) ends nothing."""

    id: int
    action: str
    reason: str
    nonce: str


@_message("spawn", ids=_array("<i8", None), t=FLOAT)
class Spawn(_Message):
    """The world asks the launcher for agent processes with these ids (a fault adds them)."""

    ids: NDArray[np.int64]
    t: float


@_message("signal", ids=_array("<i8", None), how=_choice("kill", "stop", "cont"), t=FLOAT)
class Signal(_Message):
    """The world asks the launcher to signal the agent processes it started with these
    ids: SIGKILL (``kill``), SIGSTOP (``stop``: a hang) or SIGCONT (``cont``), at sim time
    ``t``. Only the launcher knows its processes' PIDs; nothing signals a PID an agent
    reported about itself."""

    ids: NDArray[np.int64]
    how: str
    t: float


@_message("restart", role=_choice("router"), down=FLOAT, t=FLOAT)
class Restart(_Message):
    """The world asks the launcher to stop a process it started and start it again after
    ``down`` [s wall] (a fault: the router restarts; sim time ``t``)."""

    role: str
    down: float
    t: float


@_message("done", t=FLOAT, reason=STR)
class Done(_Message):
    """The run is over at sim time ``t``."""

    t: float
    reason: str


@_message("telemetry", tick=INT, t=FLOAT, ids=_array("<i8", None), pos=_array("<f8", None, 3),
          vel=_array("<f8", None, 3), u=_array("<f8", None, None), min_separation=FLOAT)
class Telemetry(_Message):
    """A swarm snapshot at sim time ``t``: ids (N,), positions (N, 3) [m], velocities
    (N, 3) [m/s], commands in force (N, k), and the smallest separation [m] (0 for N < 2)."""

    tick: int
    t: float
    ids: NDArray[np.int64]
    pos: Array
    vel: Array
    u: Array
    min_separation: float

    def check(self) -> None:
        n = self.ids.shape[0]
        if self.pos.shape[0] != n or self.vel.shape[0] != n or self.u.shape[0] != n:
            raise DecodeError(f"telemetry: pos: rows do not match {n} ids")


@_message("event", t=FLOAT, kind=STR, agent=OPT_ID, text=STR, origin=STR)
class Event(_Message):
    """Something that happened (join, leave, fail, hang, collision, fault, bad_message...)
    at sim time ``t`` [s], about ``agent`` (-1: none). ``origin``: the ground station
    whose order it answers (an order accepted or refused, the formation it starts) or
    that put it; "" for the world's own events. A console does not print those of its
    own origin: it printed the command's outcome."""

    t: float
    kind: str
    agent: int
    text: str
    origin: str = ""


# --------------------------------------------------------------------------------------
# codec


#: each thread's msgpack Packer (msgpack.packb makes one per call, which costs an agent a
#: fresh object on every command)
_PACKERS = threading.local()


def encode(msg: _Message) -> bytes:
    """The message as msgpack bytes."""
    return _packer().pack(msg.to_wire())


class SenseTick:
    """Every agent's sense message of one control tick, each ``encode(Sense(...))`` byte for
    byte, at a fraction of its cost: the states and the neighbour rows are gathered and made
    bytes once for the tick (one numpy call each, not three per agent), and each message is
    its slices of them in the wire map. ``ids`` (N,) int, ``pos`` and ``vel`` (N, 3) [m, m/s],
    the neighbour lists CSR (``indptr`` (N+1,), ``indices`` (K,), rows of ascending ids, as
    :func:`world.core.neighbours.neighbours_within` gives). A realtime world builds N of
    them every control period on its main thread, so this is on the world's critical path
    (``swarm bench runtime``)."""

    def __init__(self, tick: int, t: float, ids: NDArray[np.int64], pos: NDArray[np.float64],
                 vel: NDArray[np.float64], indptr: NDArray[np.int64],
                 indices: NDArray[np.int64], formation: int):
        self.head = {"v": SCHEMA_VERSION, "type": Sense.TYPE, "tick": int(tick),
                     "t": float(t)}
        self.formation = int(formation)
        self.ids = ids.tolist()
        self.ptr = indptr.tolist()
        self.pos = np.ascontiguousarray(pos, dtype="<f8").tobytes()
        self.vel = np.ascontiguousarray(vel, dtype="<f8").tobytes()
        self.nbr_ids = np.ascontiguousarray(ids[indices], dtype="<i8").tobytes()
        self.nbr_pos = np.ascontiguousarray(pos[indices], dtype="<f8").tobytes()
        self.nbr_vel = np.ascontiguousarray(vel[indices], dtype="<f8").tobytes()

    def encode(self, i: int, t_now: float) -> bytes:
        """Row i's message, delivered at sim time ``t_now`` [s]."""
        a, b = self.ptr[i], self.ptr[i + 1]
        k = b - a
        wire = {**self.head, "t_now": float(t_now), "id": self.ids[i],
                "pos": {"shape": [3], "data": self.pos[24 * i:24 * i + 24]},
                "vel": {"shape": [3], "data": self.vel[24 * i:24 * i + 24]},
                "nbr_ids": {"shape": [k], "data": self.nbr_ids[8 * a:8 * b]},
                "nbr_pos": {"shape": [k, 3], "data": self.nbr_pos[24 * a:24 * b]},
                "nbr_vel": {"shape": [k, 3], "data": self.nbr_vel[24 * a:24 * b]},
                "formation": self.formation}
        return _packer().pack(wire)


def _packer() -> msgpack.Packer:
    packer = getattr(_PACKERS, "packer", None)
    if packer is None:  # made once per thread (a Packer is not thread-safe), not per call
        packer = _PACKERS.packer = msgpack.Packer(use_bin_type=True)
    return packer


def decode(data: bytes, expect: type | tuple[type, ...] | None = None,
           flat: bool = False) -> Any:
    """A message from msgpack bytes, validated (see the module docstring); ``expect`` the
    type(s) this key may carry; ``flat``: its arrays as :class:`Flat` lists of Python
    numbers, not numpy arrays (an agent's hot path). Raises DecodeError."""
    if not isinstance(data, _PAYLOADS):
        raise DecodeError(f"message: payload of type {type(data).__name__}")
    if len(data) > MAX_BYTES:
        raise DecodeError(f"message: {len(data)} bytes, more than the {MAX_BYTES} allowed")
    raw = _unpack(data)
    if not isinstance(raw, dict):
        raise DecodeError(f"message: expected a map, got {type(raw).__name__}")
    if raw.get("v") != SCHEMA_VERSION:
        raise DecodeError(f"message: schema version {quote(raw.get('v'))}, expected "
                          f"{SCHEMA_VERSION}")
    cls = MESSAGES.get(raw.get("type")) if isinstance(raw.get("type"), str) else None
    if cls is None:
        raise DecodeError(f"message: unknown type {quote(raw.get('type'))}")
    if expect is not None and not issubclass(cls, expect):
        raise DecodeError(f"{cls.TYPE}: not a message this key carries")
    if not raw.keys() <= cls.KEYS:
        extra = min(set(raw) - cls.KEYS, key=quote)  # keys may be str and bytes
        raise DecodeError(f"{cls.TYPE}: {_name(extra)}: unknown field")
    fast = fast_decoder(cls, flat)
    msg = fast(raw) if fast is not None else None
    if msg is None:  # not plainly well-formed: field by field, each refusal says why
        msg = _decode_fields(cls, raw, flat)
    msg.check()
    return msg


def _unpack(data: bytes | bytearray | memoryview) -> Any:
    """msgpack's unpacking within the decoders' limits; DecodeError if it is not msgpack."""
    try:
        return msgpack.unpackb(bytes(data), raw=False, strict_map_key=True,
                               max_bin_len=MAX_BYTES, max_str_len=MAX_STR,
                               max_array_len=100_000, max_map_len=1_000)
    except Exception as exc:  # msgpack raises several types for bad input
        raise DecodeError(f"message: not msgpack ({type(exc).__name__})") from None


def peek_tick(data: bytes) -> int | None:
    """The ``tick`` field of a message, read without validating anything else (None if
    it has none that is an integer): what ``swarm agent --floor``, the runtime benchmark's
    baseline, reads of a sense message. Never a substitute for :func:`decode`."""
    try:
        raw = _unpack(data)
    except DecodeError:
        return None
    tick = raw.get("tick") if isinstance(raw, dict) else None
    return tick if type(tick) is int else None


def _decode_fields(cls: type, raw: dict, flat: bool) -> Any:
    """A message of type ``cls`` from its unpacked map, field by field (DecodeError at the
    first field that is wrong, naming it); cross-field rules not yet checked."""
    values = {}
    for name, dec, kind in cls.DECODE_FLAT if flat else cls.DECODE:
        if name not in raw:
            raise DecodeError(f"{cls.TYPE}: {name}: missing")
        values[name] = dec(cls.TYPE, name, kind, raw[name])
    # every field is set here, decoded: the frozen dataclass's __init__ would only set
    # them again, one object.__setattr__ each (a sense message is decoded N times a tick)
    msg = object.__new__(cls)
    msg.__dict__.update(values)
    return msg


# --------------------------------------------------------------------------------------
# one canonical example per message

#: the law's tables as a scenario's stage holds them (Fig. 4.14's ring)
_TABLES = {
    "steering": {"kind": "pitchfork_ring", "mu": -5.0, "r": 10.0, "alpha": 5.0,
                 "centre": [0.0, 0.0, 0.0], "phi_deg": 0.0, "theta_deg": 0.0},
    "walls": None, "obstacles": [],
    "repulsion": {"Cr": 1.0, "Lr": 0.5, "Zr": math.inf},
    "attraction": {"Ca": 0.0, "La": 1.0}, "alignment": {"Co": 0.0, "Lo": 1.0},
    "dynamics": {"model": "point_mass", "m": 1.0, "sigma": 2.0, "lambda_v": 0.5,
                 "lambda_psi": 0.5, "Vdot_max": math.inf, "psidot_max_deg": math.inf,
                 "V_max": math.inf, "u_c": 0.0, "R_t": None, "mu_g": None},
}

EXAMPLES: dict[str, _Message] = {
    "tick": Tick(tick=42, t=4.2),
    "join": Join(nonce="3f2a9c", requested_id=-1, pid=4242, host="ground-1"),
    "welcome": Welcome(nonce="3f2a9c", id=7, tick=0, t=0.0, model="point_mass", n_input=3,
                       tables=_TABLES, formation=0, clock="lockstep", speed=1.0, watchdog=1.0,
                       heartbeat=0.1, world_lost="exit", world_timeout=3.0,
                       router_timeout=30.0),
    "refusal": Refusal(nonce="3f2a9c", reason="agent 7 flies in pid 4242 on ground-1"),
    "supervising": Supervising(host="ground-2", pid=5150, ids=np.array([10, 11, 12])),
    "formation": Formation(seq=1, apply_at=30.0, tables=_TABLES),
    "ack": Ack(id=7, seq=1, state="received", t=30.0),
    "order": Order(origin="a41c", seq=3, action="formation", apply_at=31.0,
                   args={"steering": {"mu": 5.0}}, forced=False, text="set mu=5 at=+1s"),
    "order_status": OrderStatus(origin="a41c", seq=3, state="accepted", formation=2,
                                apply_at=31.0, acked=np.array([0, 1]), missing=np.array([2]),
                                text="formation 2 at t = 31 s"),
    "status": Status(t=30.0, tick=300, clock="lockstep", paused=False,
                     scenario="fig4_14_ring", model="point_mass", formation=1,
                     tables=_TABLES, context={"actuator": {"u_max": math.inf}},
                     fleet={"agents": [[0, "ok", 0.02, 1], [1, "failsafe", 0.5, 1]]}),
    "sense": Sense(tick=42, t=4.1, t_now=4.2, id=7, pos=np.array([1.0, 2.0, 0.0]),
                   vel=np.array([0.1, 0.0, 0.0]), nbr_ids=np.array([2, 9]),
                   nbr_pos=np.array([[1.5, 2.0, 0.0], [0.0, 2.5, 0.0]]),
                   nbr_vel=np.zeros((2, 3)), formation=0),
    "command": Command(tick=42, id=7, u=np.array([0.5, -0.25, 0.0]), mode="law", formation=0),
    "heartbeat": Heartbeat(id=7, seq=120, state="ok", t=4.2),
    "control": Control(id=7, action="leave", reason="removed by faults[0]",
                       nonce="3f2a9c"),
    "spawn": Spawn(ids=np.array([30, 31]), t=40.0),
    "restart": Restart(role="router", down=2.0, t=40.0),
    "signal": Signal(ids=np.array([3]), how="kill", t=40.0),
    "done": Done(t=100.0, reason="t_end"),
    "telemetry": Telemetry(tick=42, t=4.2, ids=np.array([0, 1]),
                           pos=np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
                           vel=np.zeros((2, 3)), u=np.zeros((2, 3)), min_separation=1.0),
    "event": Event(t=4.2, kind="join", agent=7, text="agent 7 joined (pid 4242)"),
}
