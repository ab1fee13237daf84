"""_agent_native, an agent's compiled per-message path (agent/native.py), held to the Python
code it stands for, bit for bit:

* ``sense`` on a well-formed sense message gives the values the Python decoder gives and
  the pair force of :func:`pair_force_flat` (repr-equal: the same bits, -0.0 included), on
  generated messages and pair parameters (attraction, alignment, Z_r, coincident agents);
* on mangled messages (fields replaced by arbitrary data or arrays, dropped, added, given
  twice; truncated, bytes flipped, trailing bytes) and on random bytes it either declines
  (None: the Python decoder then decides) or accepts only what the Python path accepts,
  with the same values; it never raises or crashes;
* ``command`` gives encode()'s bytes;
* a lockstep run over the memory bus equals the batch run bit for bit with the compiled
  path (which its agents take) and without it;
* the batch simulator's small-swarm kernels (``swarm``: every agent's pair force, and
  ``guidance``: a UAV swarm's speed and heading on the bounded ring) give the Python path's
  bits, their own check catches a kernel one bit off, and a sampled Table 7.3 run is the
  same on either path.
"""

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent import native
from agent.core.pairwise import PairParams
from swarm_protocol.codec import MAX_ID
from swarm_protocol.messages import SCHEMA_VERSION, Command, Sense, encode
from tests.runtime_util import batch_json, in_memory
from tests.test_protocol import arrays, plain


def test_the_compiled_path_is_built_and_agrees_with_the_python_one_here():
    """What agents run here: _agent_native built (pip install compiles it) and enabled by its
    own check (agent.native.why_not, generated cases); else they would take the Python path
    and this benchmark's figures would be the Python path's."""
    assert native.why_not() is None


coords = (st.floats(-50.0, 50.0, allow_nan=False) | st.sampled_from([0.0, -0.0, 1e-300, 1e3])
          | st.floats(allow_nan=False, allow_infinity=False))


@st.composite
def pair_params(draw):
    return PairParams(Cr=draw(st.floats(0.0, 5.0)), Lr=draw(st.floats(0.05, 5.0)),
                      Zr=draw(st.sampled_from([math.inf]) | st.floats(0.1, 10.0)),
                      Ca=draw(st.sampled_from([0.0]) | st.floats(-2.0, 2.0)),
                      La=draw(st.floats(0.05, 5.0)),
                      Co=draw(st.sampled_from([0.0]) | st.floats(0.0, 2.0)),
                      Lo=draw(st.floats(0.05, 5.0)))


@st.composite
def senses(draw):
    """A well-formed sense message: 0-8 neighbours around the agent (now and then one at
    its position, or far), any ids ascending without its own."""
    own = draw(st.integers(0, MAX_ID))
    ids = sorted(draw(st.sets(st.integers(0, MAX_ID).filter(lambda i: i != own), max_size=8)))
    k = len(ids)
    pos = np.array(draw(st.lists(coords, min_size=3, max_size=3)))
    near = st.floats(-3.0, 3.0)
    nbr = np.array([[p + draw(near) for p in pos] for _ in range(k)]).reshape(k, 3)
    if k and draw(st.booleans()):
        nbr[0] = pos if draw(st.booleans()) else pos + 1e3
    vel = st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3)
    return Sense(tick=draw(st.integers(-2**53, 2**53)), t=draw(st.floats(0.0, 1e6)),
                 t_now=draw(st.floats(0.0, 1e6)), id=own, pos=pos,
                 vel=np.array(draw(vel)), nbr_ids=np.array(ids, dtype=np.int64),
                 nbr_pos=nbr if np.isfinite(nbr).all() else np.zeros((k, 3)),
                 nbr_vel=np.array([draw(vel) for _ in range(k)]).reshape(k, 3),
                 formation=draw(st.integers(-2**53, 2**53)))


@settings(max_examples=400)
@given(senses(), pair_params())
def test_sense_is_the_python_decode_and_pair_force_bit_for_bit(msg, params):
    payload = encode(msg)
    got = native.sense(payload, msg.id, native.pair_constants(params))
    want = native.expected(payload, msg.id, params)
    assert want is not None and repr(got) == repr(want)
    assert native.sense(payload, msg.id + 1, native.pair_constants(params)) is None  # not its own


_PARAMS = PairParams(Cr=1.0, Lr=0.5, Ca=0.2, Co=0.3)


def _judge(payload, own_id=0, params=_PARAMS):
    """The compiled path accepts only what the Python path accepts, with the same values
    (agent.native.mismatch); what it returns."""
    assert native.mismatch(payload, own_id, params) is None
    return native.sense(payload, own_id, native.pair_constants(params))


def _example(k=3):
    rng = np.random.default_rng(k)
    return Sense(tick=7, t=1.5, t_now=1.55, id=0, pos=rng.normal(size=3),
                 vel=rng.normal(size=3), nbr_ids=np.arange(1, k + 1),
                 nbr_pos=rng.normal(size=(k, 3)), nbr_vel=rng.normal(size=(k, 3)),
                 formation=2)


@settings(max_examples=600)
@given(st.data())
def test_a_mangled_message_is_declined_or_read_as_the_python_path_reads_it(data):
    wire = _example(data.draw(st.integers(0, 4))).to_wire()
    for _ in range(data.draw(st.integers(1, 2))):
        field = data.draw(st.sampled_from(sorted(wire) + ["extra"]))
        how = data.draw(st.integers(0, 3))
        if how == 0:
            wire.pop(field, None)
        elif how == 1 and field in Sense.FIELDS and Sense.FIELDS[field].name == "array":
            wire[field] = data.draw(arrays(Sense.FIELDS[field]))
        else:
            wire[field] = data.draw(plain)
    payload = msgpack.packb(wire, use_bin_type=True)
    _judge(payload)
    cut = data.draw(st.integers(0, len(payload)))
    _judge(payload[:cut])  # truncated
    i = data.draw(st.integers(0, len(payload) - 1))
    flipped = bytearray(payload)
    flipped[i] ^= data.draw(st.integers(1, 255))
    _judge(bytes(flipped))
    _judge(payload + data.draw(st.binary(min_size=1, max_size=4)))  # trailing bytes


@settings(max_examples=300)
@given(st.binary(max_size=600))
def test_random_bytes_are_declined(data):
    assert _judge(data) is None


def _packed(pairs):
    """A msgpack map (at most 15 entries) from (key, value) pairs in order, repeats kept."""
    return bytes([0x80 | len(pairs)]) + b"".join(
        msgpack.packb(k) + msgpack.packb(v, use_bin_type=True) for k, v in pairs)


@pytest.mark.parametrize("case", [
    "version", "type", "unknown field", "missing field", "twice", "nan", "descending",
    "itself", "rows", "another agent", "float32", "int for float", "trailing"])
def test_each_way_off_the_plain_form_is_declined_and_left_to_the_decoder(case):
    """Each of these goes the Python way: refused there (naming the field), or, for an
    encoding the compiled path does not read (a float32, an integer for a float), accepted
    there: the agent still answers it."""
    msg = _example()
    wire = msg.to_wire()
    pairs = list(wire.items())
    own = 0
    if case == "version":
        wire["v"] = SCHEMA_VERSION - 1
    elif case == "type":
        wire["type"] = "command"
    elif case == "unknown field":
        wire["extra"] = 1
    elif case == "missing field":
        del wire["formation"]
    elif case == "nan":
        wire["pos"]["data"] = np.array([0.0, math.nan, 0.0]).tobytes()
    elif case == "descending":
        wire["nbr_ids"]["data"] = np.array([3, 2, 1]).tobytes()
    elif case == "itself":
        wire["nbr_ids"]["data"] = np.array([0, 1, 2]).tobytes()
    elif case == "rows":
        wire["nbr_vel"] = {"shape": [2, 3], "data": np.zeros((2, 3)).tobytes()}
    elif case == "another agent":
        own = 5
    elif case == "int for float":
        wire["t"] = 2
    payload = msgpack.packb(wire, use_bin_type=True)
    if case == "twice":  # a key given twice (msgpack-python keeps the last)
        payload = _packed([*pairs, ("tick", 8)])
    elif case == "float32":
        payload = msgpack.packb(wire, use_bin_type=True, use_single_float=True)
    elif case == "trailing":
        payload += b"\x00"
    assert native.sense(payload, own, native.pair_constants(PairParams(Cr=1.0, Lr=0.5))) is None
    accepted = native.expected(payload, own, PairParams(Cr=1.0, Lr=0.5)) is not None
    assert accepted == (case in ("float32", "int for float", "twice"))


@settings(max_examples=400)
@given(st.integers(-2**53, 2**53), st.integers(0, MAX_ID), st.integers(-2**53, 2**53),
       st.lists(st.floats(allow_nan=True) | st.sampled_from([-0.0, math.inf]), max_size=6))
def test_command_gives_the_bytes_encode_gives(tick, id_, formation, u):
    u = tuple(u)
    assert native.command(tick, id_, u, formation) == encode(Command(
        tick=tick, id=id_, u=u, mode="law", formation=formation))


@pytest.mark.parametrize("compiled", [True, False])
def test_lockstep_equals_the_batch_run_bit_for_bit_on_either_path(compiled, monkeypatch):
    """Fig. 4.32's reconfiguration (a formation change mid-run: one message of each agent
    goes the Python way, with the formation pending: here at 1 s) and Fig. 4.28's rotating
    ring (the alignment term on), 8 agents, no impairment: the same final state as the batch run,
    bit for bit, with every agent on the compiled path and with none on it."""
    from agent.process import Agent

    answered = []  # sense messages answered on the compiled path
    if compiled:
        on_native = Agent._on_sense_native
        monkeypatch.setattr(Agent, "_on_sense_native",
                            lambda self, p: answered.append(1) or on_native(self, p))
    else:
        monkeypatch.setattr(native, "enabled", lambda: False)
    commands = 0
    change = "schedule=[{t = 1.0, steering = {mu = -5.0, r = 0.0}}]"  # double ring -> cluster
    for name, over in (("fig4_32_pitchfork", ["t_end=2.0", change]),
                       ("fig4_28_rotating_ring", ["t_end=0.2"])):
        over = ["agents.n=8", *over]
        got, world = in_memory(name, over)
        ref = batch_json(name, over)
        assert got["final"]["positions"] == ref["final"]["positions"], name
        assert got["final"]["velocities"] == ref["final"]["velocities"], name
        assert world.stats.late == 0 and not world.ctx.bad_counts
        commands += world.stats.cmd_received
    # compiled: all but those that came with the formation pending (a few per agent)
    assert (commands - 8 * 5 <= len(answered) < commands) if compiled else not answered


@pytest.mark.skipif(not native.enabled(), reason=native.why_not() or "")
def test_the_c_path_reads_its_field_names_and_limits_from_the_python_schema():
    """One schema: configured with a field renamed, the C reads the new name (and declines
    the old); a schema whose field it does not read as declared (a kind changed, a field
    added) is refused, naming the field, and the agents would take the Python path."""
    from swarm_protocol.codec import SCHEMA_VERSION as V

    c = native._native
    payload, own, params = next(native._cases())
    good = c.sense(payload, own, native.pair_constants(params))
    assert good is not None
    raw = msgpack.unpackb(payload)
    renamed = msgpack.packb({("arrival" if k == "t_now" else k): v for k, v in raw.items()})
    schema = native.schema()
    try:
        c.configure({**schema, "sense_fields": tuple(
            ("arrival" if n == "t_now" else n, k) for n, k in schema["sense_fields"])})
        assert c.sense(renamed, own, native.pair_constants(params)) == good
        assert c.sense(payload, own, native.pair_constants(params)) is None
        c.configure({**schema, "version": V + 1})  # a message of version V: not this one's
        assert c.sense(payload, own, native.pair_constants(params)) is None
        retyped = tuple((n, "int" if n == "t" else k) for n, k in schema["sense_fields"])
        with pytest.raises(ValueError, match=r"sense_fields\[1\] \(t\): kind int"):
            c.configure({**schema, "sense_fields": retyped})
        assert c.sense(payload, own, native.pair_constants(params)) is None  # unconfigured
        with pytest.raises(ValueError, match="reads 6 fields"):
            c.configure({**schema, "command_fields": (*schema["command_fields"], ("x", "int"))})
    finally:
        c.configure(schema)
    assert c.sense(payload, own, native.pair_constants(params)) == good


def test_the_batch_kernels_are_enabled_here():
    """What the batch simulator's small swarms run here (else the numpy and numba path)."""
    assert native.batch_why_not() is None


@st.composite
def swarms(draw):
    """1-10 agents anywhere in coords (two at one place now and then), any pair parameters."""
    n = draw(st.integers(1, 10))
    pos = np.array(draw(st.lists(st.lists(coords, min_size=3, max_size=3), min_size=n,
                                 max_size=n)))
    if n > 2 and draw(st.booleans()):
        pos[1] = pos[0]
    vel = np.array(draw(st.lists(st.lists(coords, min_size=3, max_size=3), min_size=n,
                                 max_size=n)))
    return pos, vel, draw(pair_params())


@settings(max_examples=150, deadline=None)
@given(swarms())
def test_swarm_pair_force_is_each_agents_and_the_dense_kernels_bit_for_bit(case):
    """native.swarm_pair_force: what each agent computes from the others (pair_force_flat)
    and what the numba dense kernel gives, repr-equal (-0.0 and NaN included)."""
    from agent.core.pairwise import _dense_forces, _soa

    pos, vel, params = case
    got = native.swarm_pair_force(pos, vel, params).tolist()
    assert repr(got) == repr([list(f) for f in native.swarm_expected(pos, vel, params)])
    n = pos.shape[0]
    assert repr(got) == repr(_dense_forces(_soa(pos, n), _soa(vel, n), params).T.tolist())


@st.composite
def guidance_cases(draw):
    """A bounded-ring speed-heading law (exponential term on or off, speed capped or not),
    a time and 1-8 UAVs (one on the ring's moving axis now and then), their pair forces."""
    from agent.core.control import SpeedHeading
    from agent.core.steering import BoundedRing

    law = SpeedHeading(BoundedRing(Ch=draw(st.floats(0.01, 5.0)), r=draw(st.floats(0.0, 200.0)),
                                   Cz=0.0, mu=draw(st.sampled_from([0.0]) | st.floats(-5, 5)),
                                   Ce=draw(st.floats(0.0, 5.0)), Le=draw(st.floats(0.1, 100.0))),
                       PairParams(Cr=1.0, Lr=1.0), u_c=draw(st.floats(0.0, 20.0)),
                       V_max=draw(st.sampled_from([math.inf]) | st.floats(0.1, 30.0)))
    t = draw(st.floats(0.0, 1e4))
    n = draw(st.integers(1, 8))
    pos = np.array(draw(st.lists(st.lists(coords, min_size=3, max_size=3), min_size=n,
                                 max_size=n)))
    if draw(st.booleans()):
        pos[0, :2] = (law.u_c * t, 0.0)
    f = np.array(draw(st.lists(st.lists(st.floats(-10, 10), min_size=3, max_size=3),
                               min_size=n, max_size=n)))
    return law, t, pos, f


@settings(max_examples=200, deadline=None)
@given(guidance_cases())
def test_guidance_is_the_numpy_law_bit_for_bit(case):
    law, t, pos, f = case
    got = native.guidance(law, t, pos, f)
    with np.errstate(all="ignore"):  # far out of range, the numpy path overflows (as the C)
        want = law.numpy_command(t, pos, pos, f)
    assert repr(got.tolist()) == repr(want.tolist())


@pytest.mark.parametrize("kernel", ["swarm", "guidance"])
def test_the_batch_check_catches_a_kernel_one_bit_off(kernel, monkeypatch):
    """The check that enables the batch kernels (positive control: the real kernels pass
    it, test_the_batch_kernels_are_enabled_here) refuses one whose first output is one ulp
    off, and names it; the batch then takes the numpy path."""
    real = getattr(native._native, kernel)

    def off(*args):
        real(*args)
        args[-1][0, 0] = np.nextafter(args[-1][0, 0], math.inf)

    monkeypatch.setattr(native._native, kernel, off)
    native.batch_why_not.cache_clear()
    try:
        reason = native.batch_why_not()
        assert reason is not None and ("swarm pair force" if kernel == "swarm"
                                       else "guidance") in reason
        pos = np.zeros((2, 3))
        assert native.swarm_pair_force(pos, pos, PairParams(Cr=1.0, Lr=1.0)) is None
    finally:
        monkeypatch.undo()
        native.batch_why_not.cache_clear()
    assert native.batch_why_not() is None


def test_a_sampled_uav_run_is_the_same_on_the_compiled_and_the_numpy_path(monkeypatch):
    """Table 7.3's three UAVs, 60 s of sampled guidance: the same JSON, bit for bit, with the
    batch kernels (counted: every tick takes both) and without them."""
    from engine.run import run_scenario
    from tests.runtime_util import scenario

    over = ["t_end=60.0", "schedule=[]"]
    calls = {"swarm": 0, "guidance": 0}
    for name in calls:
        real = getattr(native._native, name)
        monkeypatch.setattr(native._native, name,
                            lambda *a, real=real, name=name: calls.__setitem__(
                                name, calls[name] + 1) or real(*a))
    compiled = run_scenario(scenario("table7_3_uav", over)).to_json()
    assert calls["swarm"] >= 600 and calls["guidance"] >= 600
    monkeypatch.setattr(native, "batch_why_not", lambda: "off for this test")
    before = dict(calls)
    numpy_path = run_scenario(scenario("table7_3_uav", over)).to_json()
    assert calls == before
    assert compiled == numpy_path
