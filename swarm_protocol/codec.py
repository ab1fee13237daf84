"""The wire codec: msgpack maps, field kinds, strict decoding (the messages themselves are
:mod:`swarm_protocol.messages`).

On the wire a message is a msgpack map ``{"v": SCHEMA_VERSION, "type": <name>, <field>:
<value>, ...}``. Arrays travel as ``{"shape": [...], "data": <little-endian bytes>}``
(float64, or int64 for ids), one row per agent as everywhere else (SI units).

:func:`decode` never trusts its input: size, msgpack syntax, the schema version, the type,
the exact field set, every field's type and range, array shapes and dtypes, finiteness (no
NaN or inf in a state or a command; tables may hold inf, as TOML does: Z_r = inf) and
cross-field shapes. Anything wrong raises :class:`DecodeError`, whose text names the message
type and the field; a process counts it, logs it once per sender, and drops the message.
A message type is declared once, with :func:`message` (its fields and their kinds), and
every decoder (field by field, the one-pass :func:`fast_decoder`, the agent's C path)
reads that declaration.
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

from swarm_protocol.validate import QUOTE, quote

__all__ = [
    "BOOL",
    "BYTES",
    "DATA_KEY",
    "FLOAT",
    "ID",
    "INT",
    "INT_LIMIT",
    "MAX_BYTES",
    "MESSAGES",
    "OPT_ID",
    "SCHEMA_VERSION",
    "SHAPE_KEY",
    "STR",
    "TABLES",
    "TYPE_KEY",
    "V_KEY",
    "DecodeError",
    "Flat",
    "Message",
    "array",
    "choice",
    "decode",
    "encode",
    "fast_decoder",
    "message",
    "packer",
    "plain",
]

#: the wire schema's version: every message carries it, and a decoder refuses any other
SCHEMA_VERSION = 2
#: the keys of a message's version and type, and of an array's map
V_KEY, TYPE_KEY = "v", "type"
SHAPE_KEY, DATA_KEY = "shape", "data"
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


def array(dtype: str, *shape: int | None) -> _Kind:
    return _Kind("array", dtype, tuple(shape))


def choice(*choices: str) -> _Kind:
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


INT_LIMIT = 2**53  # the "int" kind's range is [-INT_LIMIT, INT_LIMIT]
_INT_RANGE = {"int": (-INT_LIMIT, INT_LIMIT), "id": (0, MAX_ID), "opt_id": (-1, MAX_ID)}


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
    shape = v.get(SHAPE_KEY) if type(v) is dict and len(v) == 2 else None
    data = v.get(DATA_KEY) if shape is not None else None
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
                      f"    s{i} = {v}.get({SHAPE_KEY!r}); d{i} = {v}.get({DATA_KEY!r})",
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
            return {SHAPE_KEY: [len(v)], DATA_KEY: struct.pack(f"<{len(v)}d", *v)}
        a = np.ascontiguousarray(v, dtype=kind.dtype)
        return {SHAPE_KEY: list(a.shape), DATA_KEY: a.tobytes()}
    if kind.name == "float":
        return float(v)
    if kind.name in ("int", "id", "opt_id"):
        return int(v)
    return v


class Message:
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
        out: dict[str, Any] = {V_KEY: SCHEMA_VERSION, TYPE_KEY: self.TYPE}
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


def message(type_name: str, **fields: _Kind):
    """Class decorator: register a message type and its field kinds."""

    def wrap(cls):
        cls = dataclass(frozen=True, eq=False)(cls)
        cls.TYPE, cls.FIELDS = type_name, fields
        cls.DECODE = tuple((name, _DECODERS[kind.name], kind) for name, kind in fields.items())
        cls.DECODE_FLAT = tuple((name, _FLAT_DECODERS[kind.name], kind)
                                for name, kind in fields.items())
        cls.KEYS = frozenset(fields) | {V_KEY, TYPE_KEY}
        cls.FAST = cls.FAST_FLAT = _UNBUILT  # built at its first use (fast_decoder)
        names = [f.name for f in dataclasses.fields(cls)]
        assert names == list(fields), (type_name, names)
        MESSAGES[type_name] = cls
        return cls

    return wrap


MESSAGES: dict[str, type] = {}



_PACKERS = threading.local()


def encode(msg: Message) -> bytes:
    """The message as msgpack bytes."""
    return packer().pack(msg.to_wire())


def packer() -> msgpack.Packer:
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
    if raw.get(V_KEY) != SCHEMA_VERSION:
        raise DecodeError(f"message: schema version {quote(raw.get(V_KEY))}, expected "
                          f"{SCHEMA_VERSION}")
    kind = raw.get(TYPE_KEY)
    cls = MESSAGES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise DecodeError(f"message: unknown type {quote(kind)}")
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
