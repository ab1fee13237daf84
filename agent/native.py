"""An agent's per-message path compiled: ``_agent_native`` (C, ``agent/_native.c``, built by
``pip install``; a top-level module, see ``setup.py``), called ``_native`` here.

Why: a 20 Hz agent sleeps 50 ms between sense messages, so every message finds the caches
cold, and then what a message costs is how much the process touches, not how many
instructions it runs. The Python decode, pair force and encode touch many objects (each a
cache miss); two calls replace them: ``_native.sense`` decodes a well-formed sense message
and computes the pair force (:func:`pair_force_flat`'s operations, in its order),
``_native.command`` encodes the command, and ``_native.swarm`` is that pair force for every
agent of a small swarm over all the others (:func:`swarm_pair_force`: the batch simulator's
sampled control, computing what the agents would, without numba's start-up);
``_native.guidance`` is a UAV swarm's speed and heading on the bounded ring (:func:`guidance`,
the batch simulator's chapter 7 runs, where numpy's per-call cost is most of a tick). The
steering term and the law's ``command_at`` stay
the Python ones (every kind, one implementation). ``swarm bench runtime`` measures what a
message costs the whole agent process against a raw zenoh pong (docs/benchmarks.md).

The contracts stay where they are: :func:`swarm_protocol.messages.decode` decides what a
message is (``_native.sense`` returns None for anything not plainly right, and the agent then
decodes it there, which accepts or refuses it and says why), and :mod:`agent.core.pairwise`
is the pair force (``tests/test_native.py`` holds the C to both, bit for bit, on generated and
mangled messages). :func:`enabled` checks the C against them here too, once per process,
on generated cases (the C takes libm's ``exp``, numpy's can differ in the last bit on
other CPUs): where a bit differs, or the module was not built (no C compiler at install),
agents take the Python path, with the same results.

There is one schema: the C reads its field names, type names, array keys and limits from
the Python definitions (:func:`schema`, given to ``_native.configure`` at import), and
refuses a schema whose fields' kinds it does not read (then :func:`why_not` says so).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from agent.core.control import SpeedHeading
from agent.core.pairwise import _EXP_FLOOR, PairParams, pair_force_flat
from agent.core.steering import BoundedRing
from swarm_protocol import codec
from swarm_protocol.messages import Command, DecodeError, Sense, decode, encode

try:
    import _agent_native as _native
except ImportError:  # not built: the Python path
    _native = None

__all__ = ["batch_why_not", "command", "enabled", "expected", "guidance", "mismatch",
           "pair_constants", "schema", "sense", "swarm_pair_force", "why_not"]


def _kind(k) -> str:
    """A field kind as the C names it: int, id, float, choice, bytes, array<f8>[?,3]."""
    if k.name != "array":
        return k.name
    return f"array<{k.dtype[1:]}>[" + ",".join("?" if d is None else str(d)
                                                for d in k.shape) + "]"


def schema() -> dict:
    """The wire schema as the C path takes it (``_native.configure``): the sense and
    command messages' fields (name, kind) in their order, their type names, the keys of a
    message's version and type and of an array's map, a law command's mode, the limits."""
    return {"version": codec.SCHEMA_VERSION, "max_id": codec.MAX_ID,
            "int_limit": codec.INT_LIMIT, "max_bytes": codec.MAX_BYTES,
            "exp_floor": _EXP_FLOOR, "v_key": codec.V_KEY, "type_key": codec.TYPE_KEY,
            "sense_type": Sense.TYPE, "command_type": Command.TYPE,
            "shape_key": codec.SHAPE_KEY, "data_key": codec.DATA_KEY,
            "law_mode": "law",
            "sense_fields": tuple((n, _kind(k)) for n, k in Sense.FIELDS.items()),
            "command_fields": tuple((n, _kind(k)) for n, k in Command.FIELDS.items())}


_refused: str | None = None  # why _native.configure refused the schema
if _native is not None:
    try:
        _native.configure(schema())
    except (TypeError, ValueError) as exc:
        _refused = str(exc)

#: the compiled calls (None where not built; agents call them only when :func:`enabled`):
#: ``sense(payload, own_id, pair_constants) -> (tick, t, t_now, formation, pos, vel,
#: f_pair) | None`` (pos, vel [m, m/s], f_pair [N] as 3 floats each), ``command(tick, id,
#: u, formation) -> bytes``
sense = getattr(_native, "sense", None)
command = getattr(_native, "command", None)


def pair_constants(p: PairParams) -> tuple:
    """What ``_native.sense`` reads of the pair parameters: the weight kernel's constants
    (:attr:`PairParams.kernel_tuple`), the three length scales, which terms are on."""
    return (*p.kernel_tuple, p.Lr, p.La, p.Lo, p.has_attraction, p.has_alignment)


def _random_pair_params(rng: np.random.Generator, i: int) -> PairParams:
    """Case i's pair parameters: a sensing radius every third case, attraction on odd
    cases, alignment when bit 1 of i is set."""
    return PairParams(Cr=float(rng.uniform(0.5, 3.0)), Lr=float(rng.uniform(0.2, 2.0)),
                      Zr=math.inf if i % 3 else float(rng.uniform(0.5, 3.0)),
                      Ca=float(rng.uniform(0.1, 1.0)) if i & 1 else 0.0,
                      La=float(rng.uniform(0.5, 3.0)),
                      Co=float(rng.uniform(0.1, 1.0)) if i & 2 else 0.0,
                      Lo=float(rng.uniform(0.5, 3.0)))


def _cases(n: int = 48, seed: int = 13):
    """Generated (sense message, its agent's id, pair parameters): 0-6 neighbours, some
    beyond Z_r, one at the agent's own position, every combination of attraction and
    alignment."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        k = int(rng.integers(0, 7))
        own = int(rng.integers(0, 20))
        ids = np.sort(rng.choice([j for j in range(20) if j != own], k, replace=False))
        pos = rng.normal(0.0, 3.0, 3)
        nbr = pos + rng.normal(0.0, 1.5, (k, 3))
        if k and i % 5 == 0:
            nbr[0] = pos  # coincident: weight 0
        params = _random_pair_params(rng, i)
        yield encode(Sense(tick=i, t=0.05 * i, t_now=0.05 * i, id=own, pos=pos,
                           vel=rng.normal(0.0, 1.0, 3), nbr_ids=ids.astype(np.int64),
                           nbr_pos=nbr, nbr_vel=rng.normal(0.0, 1.0, (k, 3)),
                           formation=i)), own, params


def expected(payload: bytes, own_id: int, params: PairParams) -> tuple | None:
    """What the Python path makes of ``payload`` for agent ``own_id``, in ``sense``'s form
    (tick, t, t_now, formation, pos, vel, f_pair); None where ``decode`` refuses it or it
    is another agent's."""
    try:
        s = decode(payload, Sense, flat=True)
    except DecodeError:
        return None
    if s.id != own_id:
        return None
    f = pair_force_flat(s.id, s.pos, s.vel, s.nbr_ids, s.nbr_pos, s.nbr_vel, params)
    return (s.tick, s.t, s.t_now, s.formation, tuple(s.pos), tuple(s.vel), f)


def mismatch(payload: bytes, own_id: int, params: PairParams) -> str | None:
    """Where ``_native`` reads ``payload`` otherwise than the Python path it stands for (it
    accepts what that refuses, or gives other values, pair force or command bytes), or
    None. Declining is no mismatch: the Python path then takes the message."""
    got = _native.sense(payload, own_id, pair_constants(params))
    if got is None:
        return None
    want = expected(payload, own_id, params)
    if repr(got) != repr(want):  # repr: -0.0 and 0.0 differ too
        return f"sense: {got!r} != {want!r}"
    tick, _, _, formation, _, _, u = want  # the pair force as a command's three floats
    if _native.command(tick, own_id, u, formation) != encode(Command(
            tick=tick, id=own_id, u=u, mode="law", formation=formation)):
        return "command: other bytes than encode()"
    return None


def _swarm_cases(n: int = 24, seed: int = 17):
    """Generated swarms (pos, vel (N, 3), pair parameters) of 1-9 agents, some pairs beyond
    Z_r, two agents at one position, with and without attraction and alignment."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        k = int(rng.integers(1, 10))
        pos = rng.normal(0.0, 2.0, (k, 3))
        if k > 2 and i % 4 == 0:
            pos[2] = pos[1]
        yield pos, rng.normal(0.0, 1.0, (k, 3)), _random_pair_params(rng, i)


def swarm_expected(pos, vel, params: PairParams) -> list[tuple[float, float, float]]:
    """What each agent i of the swarm (rows in ascending id order) computes in Python from
    the others: pair_force_flat over every row but its own."""
    p, v, n = pos.tolist(), vel.tolist(), len(pos)
    out = []
    for i in range(n):
        others = [j for j in range(n) if j != i]
        out.append(pair_force_flat(i, p[i], v[i], others, [c for j in others for c in p[j]],
                                   [c for j in others for c in v[j]], params))
    return out


def _swarm(pos, vel, params: PairParams) -> np.ndarray:
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    out = np.empty((pos.shape[0], 3))
    _native.swarm(pos, None if vel is None else np.ascontiguousarray(vel, dtype=np.float64),
                  pair_constants(params), out)
    return out


def swarm_pair_force(pos: np.ndarray, vel: np.ndarray | None,
                     params: PairParams) -> np.ndarray | None:
    """Every agent's pair force (N, 3) [N] over every other agent (pos, vel (N, 3), rows in
    ascending id order; vel may be None without alignment), as each agent computes it
    (:func:`swarm_expected`, the same bits); None where :func:`batch_why_not` says why not."""
    return _swarm(pos, vel, params) if batch_why_not() is None else None


def _guidance(law: SpeedHeading, t: float, pos: np.ndarray, f_pair: np.ndarray) -> np.ndarray:
    st = law.steering
    out = np.empty((pos.shape[0], 2))
    _native.guidance(np.ascontiguousarray(pos, dtype=np.float64),
                     np.ascontiguousarray(f_pair, dtype=np.float64), float(t),
                     (law.u_c, law.V_max, st.Ch, st.r, st.mu, st.Ce, st.Le), out)
    return out


def guidance(law: SpeedHeading, t: float, pos: np.ndarray,
             f_pair: np.ndarray) -> np.ndarray | None:
    """``law.command`` (speed and heading, (N, 2)) where its steering is the bounded ring
    (:class:`BoundedRing`), compiled: the same bits as :meth:`SpeedHeading.numpy_command`;
    None for another steering term or where :func:`batch_why_not` says why not."""
    if type(law.steering) is not BoundedRing or batch_why_not() is not None:
        return None
    return _guidance(law, t, pos, f_pair)


def _guidance_cases(n: int = 24, seed: int = 19):
    """Generated (law, t, pos, f_pair): rings with and without the exponential term, capped
    and uncapped speed, an agent on the axis."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        k = int(rng.integers(1, 8))
        law = SpeedHeading(BoundedRing(Ch=float(rng.uniform(0.1, 2.0)),
                                       r=float(rng.uniform(0.0, 80.0)), Cz=0.0,
                                       mu=float(rng.normal()) if i & 1 else 0.0,
                                       Ce=float(rng.uniform(0.0, 3.0)),
                                       Le=float(rng.uniform(0.5, 50.0))),
                           PairParams(Cr=1.0, Lr=1.0), u_c=float(rng.uniform(0.0, 15.0)),
                           V_max=float(rng.uniform(1.0, 20.0)) if i & 2 else math.inf)
        t = float(rng.uniform(0.0, 100.0))
        pos = rng.normal(0.0, 60.0, (k, 3))
        if i % 4 == 0:
            pos[0, :2] = (law.u_c * t, 0.0)
        yield law, t, pos, rng.normal(0.0, 1.0, (k, 3))


@functools.cache
def batch_why_not() -> str | None:
    """Why the batch simulator's small swarms take the numpy path in this process (None:
    they take ``_native.swarm`` and ``_native.guidance``), checked once on generated cases."""
    reason = why_not()
    if reason is not None:
        return reason
    for pos, vel, params in _swarm_cases():
        if _swarm(pos, vel, params).tolist() != [list(f) for f in swarm_expected(pos, vel,
                                                                                   params)]:
            return "_agent_native's swarm pair force differs from the Python path"
    for law, t, pos, f in _guidance_cases():
        if not np.array_equal(_guidance(law, t, pos, f), law.numpy_command(t, pos, pos, f),
                              equal_nan=True):
            return "_agent_native's guidance differs from the Python path"
    return None


@functools.cache
def why_not() -> str | None:
    """Why agents take the Python path in this process (None: they take ``_native``'s)."""
    if _native is None:
        return "_agent_native is not built (no C compiler when the package was installed)"
    if _refused is not None:
        return f"_agent_native reads another schema than this one's: {_refused}"
    if not _native.LITTLE_ENDIAN:
        return "_agent_native: a big-endian host (the wire's arrays are little-endian)"
    for payload, own, params in _cases():
        if _native.sense(payload, own, pair_constants(params)) is None:
            return "_agent_native declined a well-formed sense message"
        reason = mismatch(payload, own, params)
        if reason is not None:
            return f"_agent_native differs from the Python path here: {reason}"
    return None


def enabled() -> bool:
    return why_not() is None
