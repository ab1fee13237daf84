"""The wire contract (swarm_protocol.messages, keys) and the in-memory bus.

* every message's canonical example round-trips exactly;
* every decoder survives hypothesis-generated garbage and mutated examples: it returns a
  message or raises DecodeError (never anything else), and what it returns re-encodes;
* strictness: a wrong schema version, unknown type or field, wrong types, NaN, bad shapes,
  oversized payloads and impersonation-shaped ids are refused, each naming the field;
* key expressions match as zenoh's do.
"""

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_protocol import codec
from swarm_protocol.bus import Inbox, MemoryBus, key_matches
from swarm_protocol.keys import Keys, id_from_key
from swarm_protocol.messages import (
    EXAMPLES,
    MAX_BYTES,
    MESSAGES,
    SCHEMA_VERSION,
    Command,
    DecodeError,
    Flat,
    Sense,
    SenseTick,
    decode,
    encode,
    fast_decoder,
)


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_every_example_round_trips(name):
    msg = EXAMPLES[name]
    assert msg.TYPE == name and type(msg) is MESSAGES[name]
    assert decode(encode(msg)) == msg
    assert decode(encode(msg), type(msg)) == msg


def test_every_message_type_has_an_example():
    assert set(EXAMPLES) == set(MESSAGES)


def _decode_or_reject(data, expect=None):
    try:
        msg = decode(data, expect)
    except DecodeError as exc:
        assert str(exc)  # a reason, one line
        assert "\n" not in str(exc)
        with pytest.raises(DecodeError) as flat:  # decoded flat: the same verdict and reason
            decode(data, expect, flat=True)
        assert str(flat.value) == str(exc)
        return None
    assert decode(encode(msg)) == msg  # whatever is accepted is a valid message
    _assert_flat_equals(decode(data, expect, flat=True), msg)
    return msg


def _assert_flat_equals(flat, msg):
    """A flat decode holds the same fields, its arrays as Flat lists of the same values."""
    assert type(flat) is type(msg)
    for name in msg.FIELDS:
        got, want = getattr(flat, name), getattr(msg, name)
        if isinstance(want, np.ndarray):
            assert type(got) is Flat and got.shape == want.shape
            values = want.reshape(-1).tolist()  # Python floats or ints, as tolist gives
            assert list(got) == values and list(map(type, got)) == list(map(type, values))
        else:
            assert got == want


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_every_example_decodes_flat_to_the_same_values(name):
    wire = encode(EXAMPLES[name])
    _assert_flat_equals(decode(wire, flat=True), decode(wire))


def test_a_tuple_of_floats_encodes_as_the_same_array():
    """The agent's command: its u a tuple of floats (packed without numpy)."""
    u = (0.5, -0.25, 1e-300)
    a = Command(tick=1, id=2, u=np.array(u), mode="law", formation=0)
    b = Command(tick=1, id=2, u=u, mode="law", formation=0)
    assert encode(a) == encode(b)
    assert decode(encode(b)) == a


def test_encode_is_msgpack_packb_in_every_thread_and_after_a_failed_encode():
    """encode keeps one msgpack Packer per thread (not one per call): its bytes are
    msgpack.packb's, from four threads encoding at once, and after an encode that failed
    half-way (a value msgpack cannot pack) the next is whole."""
    import threading

    want = {n: msgpack.packb(m.to_wire(), use_bin_type=True) for n, m in EXAMPLES.items()}
    bad = []

    def work():
        for _ in range(200):
            bad.extend(n for n, m in EXAMPLES.items() if encode(m) != want[n])

    threads = [threading.Thread(target=work) for _ in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert bad == []
    broken = Command(tick=1, id=2, u=np.zeros(3), mode=object(), formation=0)
    with pytest.raises(TypeError):
        encode(broken)
    assert encode(EXAMPLES["sense"]) == want["sense"]


@settings(max_examples=300)
@given(st.binary(max_size=2000))
def test_decoders_survive_random_bytes(data):
    for expect in (None, *MESSAGES.values()):
        _decode_or_reject(data, expect)


plain = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats(allow_nan=True)
    | st.text(max_size=20) | st.binary(max_size=40),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                               max_size=4),
    max_leaves=20)


@settings(max_examples=300)
@given(st.sampled_from(sorted(EXAMPLES)), st.data())
def test_decoders_survive_mutated_examples(name, data):
    """One field of a valid message replaced by arbitrary msgpack data, or dropped."""
    wire = EXAMPLES[name].to_wire()
    field = data.draw(st.sampled_from(sorted(wire)))
    if data.draw(st.booleans()):
        wire[field] = data.draw(plain)
    else:
        del wire[field]
    _decode_or_reject(msgpack.packb(wire, use_bin_type=True))


@st.composite
def arrays(draw, kind):
    """An array as the wire carries one for field kind ``kind``, mostly well-formed: its
    dimensions (a fixed one now and then off by one, a free one 0-4, now and then -1) and
    as many values (finite, huge, NaN, inf; ids from -2 up), mostly of its dtype, now and
    then 8 bytes too many."""
    shape = [draw(st.sampled_from([0, 1, 2, 3, 4, 2, -1])) if want is None else
             draw(st.sampled_from([want] * 5 + [want + 1])) for want in kind.shape]
    if draw(st.integers(0, 9)) == 0:
        shape = shape[:-1] or [1, 1]
    n = math.prod(max(d, 0) for d in shape)
    dtype = kind.dtype if draw(st.integers(0, 9)) else draw(st.sampled_from(["<f8", "<i8"]))
    values = draw(st.lists(
        st.floats(allow_nan=True) | st.sampled_from([1e308, -1e308, math.inf, math.nan])
        if dtype == "<f8"
        else st.integers(-2, 2**31) | st.sampled_from([-1, 2**31 - 1, 2**31]),
        min_size=n, max_size=n))
    pad = draw(st.sampled_from([b""] * 9 + [b"\x00" * 8]))
    return {"shape": shape, "data": np.array(values, dtype=dtype).tobytes() + pad}


def _has_arrays(cls):
    return any(k.name == "array" for k in cls.FIELDS.values())


#: the types the one-pass decoder covers, those with arrays three times over
_FAST_NAMES = sorted(n for n, m in EXAMPLES.items() if fast_decoder(type(m))
                     for _ in range(3 if _has_arrays(type(m)) else 1))


@settings(max_examples=600)
@given(st.sampled_from(_FAST_NAMES), st.data())
def test_the_one_pass_decoder_agrees_with_the_field_by_field_one(name, data):
    """decode's one-pass path (codec._fast_decoder) either declines a map or decodes it
    to what the field-by-field path gives, value, type and dtype, both ways (numpy arrays
    and flat); on examples with up to two fields replaced by arbitrary data or an
    arbitrary array of the field's kind (NaN, inf, sums that overflow, negative or huge
    ids, wrong sizes), or dropped."""
    cls = type(EXAMPLES[name])
    wire = EXAMPLES[name].to_wire()
    array_fields = sorted(f for f, k in cls.FIELDS.items() if k.name == "array")
    for _ in range(data.draw(st.sampled_from([1, 1, 1, 2]))):
        field = data.draw(st.sampled_from(array_fields if array_fields and
                                          data.draw(st.integers(0, 3)) else
                                          sorted(cls.FIELDS)))
        kind = cls.FIELDS[field]
        how = data.draw(st.integers(0, 4))
        if how == 0:
            wire.pop(field, None)
        elif kind.name == "array" and how > 1:
            wire[field] = data.draw(arrays(kind))
        else:
            wire[field] = data.draw(plain)
    raw = msgpack.unpackb(msgpack.packb(wire, use_bin_type=True), raw=False)
    for flat in (False, True):
        fast = fast_decoder(cls, flat)
        got = fast(raw)
        if got is None:
            continue
        want = codec._decode_fields(cls, raw, flat)
        for f in cls.FIELDS:
            a, b = getattr(got, f), getattr(want, f)
            assert type(a) is type(b), f
            if isinstance(b, np.ndarray):
                assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
            elif isinstance(b, Flat):
                assert a.shape == b.shape and list(a) == list(b)
                assert list(map(type, a)) == list(map(type, b))
            else:
                assert a == b


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_every_example_takes_the_one_pass_decoder_where_its_type_has_one(name):
    """The one-pass path is not declined for a well-formed message (else it only costs);
    the types it does not cover are those with a table."""
    cls = type(EXAMPLES[name])
    raw = msgpack.unpackb(encode(EXAMPLES[name]), raw=False)
    has_tables = any(k.name == "tables" for k in cls.FIELDS.values())
    assert (fast_decoder(cls) is None) == has_tables
    if not has_tables:
        assert fast_decoder(cls)(raw) == EXAMPLES[name]
        _assert_flat_equals(fast_decoder(cls, flat=True)(raw), EXAMPLES[name])


def _sense(k, **changes):
    """A sense message with k neighbours (ids 1..k), fields replaced by ``changes``."""
    rng = np.random.default_rng(k)
    fields = dict(tick=3, t=0.1, t_now=0.1, id=0, pos=rng.normal(size=3),
                  vel=rng.normal(size=3), nbr_ids=np.arange(1, k + 1),
                  nbr_pos=rng.normal(size=(k, 3)), nbr_vel=rng.normal(size=(k, 3)),
                  formation=1)
    return Sense(**{**fields, **changes})


@pytest.mark.parametrize("k", [1, 21, 22, 59, 500])
def test_a_sense_message_of_any_size_decodes_flat_in_one_pass(k):
    """An agent decodes its sense message flat, into Python numbers: in one pass at every
    size (a large neighbour list once went through numpy's checks, its costliest path in a
    realtime run), to the values of the numpy decode."""
    msg = _sense(k)
    raw = msgpack.unpackb(encode(msg), raw=False)
    fast = fast_decoder(Sense, flat=True)(raw)
    assert fast is not None
    _assert_flat_equals(fast, msg)
    _assert_flat_equals(decode(encode(msg), Sense, flat=True), decode(encode(msg), Sense))


@pytest.mark.parametrize("k", [2, 59])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_neighbour_is_refused_at_every_size_both_ways(k, bad):
    pos = np.ones((k, 3))
    pos[k - 1, 1] = bad
    wire = encode(_sense(k, nbr_pos=pos))
    for flat in (False, True):
        with pytest.raises(DecodeError, match="sense: nbr_pos: NaN or inf"):
            decode(wire, Sense, flat=flat)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 40), st.integers(0, 2**31), st.integers(-1, 10**9),
       st.floats(0, 1e7) | st.integers(0, 10**6), st.floats(0, 1e7) | st.integers(0, 10**6),
       st.integers(0, 2**20))
def test_a_ticks_sense_messages_are_each_the_encode_of_its_sense(n, seed, tick, t, lag,
                                                                  formation):
    """The world encodes a tick's sense messages at once (SenseTick): each is, byte for byte,
    ``encode(Sense(...))`` of that agent's row and its neighbours' rows, for any swarm
    size, ids, neighbour lists (none, some, all) and values (times given as ints too), and
    decodes back to it."""
    rng = np.random.default_rng(seed)
    ids = np.sort(rng.choice(10**6, size=n, replace=False)).astype(np.int64)
    pos, vel = rng.normal(size=(n, 3)) * 1e3, rng.normal(size=(n, 3))
    within = rng.random((n, n)) < rng.random()  # a neighbour relation of any density
    lists = [np.flatnonzero(within[i] & (np.arange(n) != i)) for i in range(n)]
    indptr = np.concatenate([[0], np.cumsum([len(js) for js in lists])]).astype(np.int64)
    indices = np.concatenate([np.zeros(0, np.int64), *lists]).astype(np.int64)
    batch = SenseTick(tick, t, ids, pos, vel, indptr, indices, formation)
    for i, js in enumerate(lists):
        msg = Sense(tick=tick, t=t, t_now=t + lag, id=int(ids[i]), pos=pos[i], vel=vel[i],
                    nbr_ids=ids[js], nbr_pos=pos[js], nbr_vel=vel[js], formation=formation)
        wire = batch.encode(i, t + lag)
        assert wire == encode(msg)
        assert decode(wire, Sense) == msg


def test_peek_tick_reads_the_tick_and_nothing_else():
    """The benchmark's floor agent's only read of a sense message: its tick (any other
    message's too); None, never an exception, for anything without an integer tick."""
    from swarm.bench.floor import peek_tick

    assert peek_tick(encode(_sense(3, tick=77))) == 77
    assert peek_tick(encode(EXAMPLES["tick"])) == EXAMPLES["tick"].tick
    for junk in (b"", b"\xc1", msgpack.packb([1]), msgpack.packb({"tick": True}),
                 msgpack.packb({"tick": 1.5}), msgpack.packb({"t": 1}), b"\x00" * 64):
        assert peek_tick(junk) is None


@given(st.lists(st.integers(-5, 5), max_size=8))
def test_strictly_ascending_is_each_less_than_the_next(values):
    from swarm_protocol.validate import strictly_ascending

    want = values == sorted(set(values))  # sorted, each once
    assert strictly_ascending(values) is want
    assert strictly_ascending(tuple(values)) is want


def _wire(name, **changes):
    w = EXAMPLES[name].to_wire()
    w.update(changes)
    return msgpack.packb(w, use_bin_type=True)


@pytest.mark.parametrize(("payload", "reason"), [
    (b"\xc1", "not msgpack"),
    (msgpack.packb([1, 2]), "expected a map"),
    (_wire("tick", v=SCHEMA_VERSION + 1), f"schema version {SCHEMA_VERSION + 1}"),
    (_wire("tick", v=SCHEMA_VERSION - 1), f"schema version {SCHEMA_VERSION - 1}"),
    (_wire("tick", type="nope"), "unknown type 'nope'"),
    (_wire("tick", extra=1), "extra: unknown field"),
    (_wire("tick", t="soon"), "tick: t: expected a number"),
    (_wire("tick", t=math.nan), "tick: t: nan is not finite"),
    (_wire("tick", tick=True), "tick: tick: expected an integer"),
    (_wire("command", id=-3), "command: id: -3 is out of range"),
    (_wire("command", mode="turbo"), "command: mode: 'turbo' is not one of law, failsafe"),
    (_wire("command", u={"shape": [3], "data": np.array([1.0, math.nan, 0.0]).tobytes()}),
     "command: u: NaN or inf"),
    (_wire("command", u={"shape": [3], "data": b"\x00" * 8}), "command: u: 8 bytes"),
    (_wire("sense", pos={"shape": [2], "data": b"\x00" * 16}), "sense: pos: shape (2,)"),
    (_wire("sense", nbr_ids={"shape": [2], "data": np.array([9, 2]).tobytes()}),
     "sense: nbr_ids: not strictly ascending"),
    (_wire("sense", nbr_ids={"shape": [1], "data": np.array([2]).tobytes()}),
     "sense: nbr_pos: 2 rows for 1 ids"),
    (_wire("welcome", tables={"repulsion": {"Zr": math.nan}}), "welcome: tables.repulsion.Zr"),
    (b"\x00" * (MAX_BYTES + 1), "more than the"),
])
def test_bad_messages_are_refused_naming_the_field(payload, reason):
    with pytest.raises(DecodeError, match=reason.replace("(", r"\(").replace(")", r"\)")):
        decode(payload)


def test_a_key_that_is_not_printable_is_named_in_one_line():
    """A map key with a newline in it (or bytes) is named by its repr: the refusal stays
    one line (hypothesis found `status: context.` and `: bytes is not plain data` on two)."""
    cases = [
        (_wire("status", context={"\n": b""}),
         "status: context.'\\n': bytes is not plain data"),
        (msgpack.packb({**EXAMPLES["tick"].to_wire(), "a\nb": 1, b"k": 2}, use_bin_type=True),
         "tick: 'a\\nb': unknown field"),
        (msgpack.packb({**EXAMPLES["tick"].to_wire(), b"k": 2}, use_bin_type=True),
         "tick: b'k': unknown field"),
    ]
    for payload, reason in cases:
        with pytest.raises(DecodeError) as exc:
            decode(payload)
        assert str(exc.value) == reason and "\n" not in str(exc.value)


def test_a_key_carries_only_its_types():
    with pytest.raises(DecodeError, match="not a message this key carries"):
        decode(encode(EXAMPLES["tick"]), (Command, Sense))


def test_tables_may_hold_infinity_as_toml_does():
    msg = decode(encode(EXAMPLES["welcome"]))
    assert msg.tables["repulsion"]["Zr"] == math.inf


def test_keys_are_versioned_and_validated():
    k = Keys("alpha")
    assert k.cmd(7) == "swarm/v1/alpha/agent/7/cmd"
    assert id_from_key(k.cmd(7), "agent") == "7"
    assert k.alive("agent", 3) == "swarm/v1/alpha/alive/agent/3"
    with pytest.raises(ValueError, match="swarm name"):
        Keys("one/two")


@pytest.mark.parametrize(("expr", "key", "match"), [
    ("p/*/r", "p/q/r", True), ("p/*/r", "p/q/x/r", False), ("p/**", "p/q/r", True),
    ("p/**/r", "p/r", True), ("p/**/r", "p/x/y/r", True), ("p/q", "p/q/r", False),
])
def test_memory_bus_matches_keys_as_zenoh_does(expr, key, match):
    assert key_matches(expr, key) is match


def test_memory_bus_delivers_and_reports_liveliness():
    with MemoryBus() as a:
        b = a.peer()
        inbox, alive = Inbox(), Inbox()
        b.subscribe("x/*", inbox)
        b.watch("alive/**", alive)
        a.token("alive/agent/1")
        a.put("x/1", b"hi")
        assert inbox.get(1.0) == ("x/1", b"hi")
        assert alive.get(1.0) == ("alive/agent/1", True)
        a.close()
        assert alive.get(1.0) == ("alive/agent/1", False)
        b.close()


def test_inbox_is_bounded_and_keeps_the_latest():
    box = Inbox(capacity=3)
    for i in range(5):
        box.put(i)
    assert box.dropped == 2 and box.drain() == [2, 3, 4]


def test_a_channel_is_read_by_its_own_thread_and_woken_by_the_waker():
    """swarm_protocol.bus.Channel and Waker: the main thread waits in recv(); the waker
    wakes it (an empty payload) when the inbox has something, when the deadline passes,
    and at once when the deadline is brought forward; never twice before a rearm."""
    import time

    from swarm_protocol.bus import Waker

    with MemoryBus() as a:
        b = a.peer()
        ch, inbox = b.channel("agent/0/sense"), Inbox()
        b.subscribe("agent/0/ctl", inbox)
        waker = Waker(ch, inbox)
        try:
            a.put("agent/0/sense", b"s1")
            assert ch.recv() == b"s1"  # a message: no wake needed
            a.put("agent/0/ctl", b"c1")
            assert ch.recv() == b""  # the inbox has one: woken
            assert inbox.drain() == [("agent/0/ctl", b"c1")]
            a.put("agent/0/ctl", b"c2")  # not rearmed: no second wake
            time.sleep(0.2)
            assert len(ch.inbox) == 0
            inbox.drain()
            waker.set_deadline(time.monotonic() + 30.0)
            waker.rearm()
            time.sleep(0.1)
            assert len(ch.inbox) == 0  # nothing in the inbox, the deadline far
            t0 = time.monotonic()
            waker.set_deadline(t0 + 0.2)  # brought forward: it is no longer waiting 30 s
            assert ch.recv() == b""
            assert 0.2 <= time.monotonic() - t0 < 10.0
        finally:
            waker.stop()
        assert not waker._thread.is_alive()


def test_a_deadline_pushed_back_on_every_message_wakes_the_waker_once_per_slack():
    """An agent pushes its next heartbeat back with every command: the waker looks again
    no sooner than ``slack`` after it last found the deadline moved (one wake-up of its
    thread per slack, not per message), and still wakes the main thread once the pushing
    stops and the deadline passes. (A slow machine can only make it look less often.)"""
    import time

    from swarm_protocol.bus import Waker

    class Counting(Inbox):
        waits = 0

        def wait(self, timeout):
            Counting.waits += 1
            return super().wait(timeout)

    with MemoryBus() as a:
        ch, inbox = a.channel("agent/0/sense"), Counting()
        waker = Waker(ch, inbox, slack=0.2)
        try:
            t_end = time.monotonic() + 0.6
            while time.monotonic() < t_end:  # a command every 10 ms, the heartbeat 50 ms on
                waker.set_deadline(time.monotonic() + 0.05)
                time.sleep(0.01)
            looks = Counting.waits
            assert looks <= 1 + 0.6 / 0.2 + 1  # (slack 0: one per 50 ms, about 12)
            t0 = time.monotonic()
            assert ch.recv() == b""  # the last deadline passes: woken
            assert time.monotonic() - t0 < 10.0
        finally:
            waker.stop()
