"""An agent's per-message path compiled: ``_agent_hot`` (C, ``agent/_hot.c``, built by
``pip install``; a top-level module, see ``setup.py``), called ``_hot`` here.

Why: a 20 Hz agent sleeps 50 ms between sense messages, so every message finds the caches
cold, and then what a message costs is how much the process touches, not how many
instructions it runs. The Python decode, pair force and encode touch many objects (each a
cache miss); two calls replace them: ``_hot.sense`` decodes a well-formed sense message
and computes the pair force (:func:`pair_force_flat`'s operations, in its order),
``_hot.command`` encodes the command. The steering term and the law's ``command_at`` stay
the Python ones (every kind, one implementation). ``swarm bench runtime`` measures what a
message costs the whole agent process against a raw zenoh pong (docs/benchmarks.md).

The contracts stay where they are: :func:`swarm_protocol.messages.decode` decides what a
message is (``_hot.sense`` returns None for anything not plainly right, and the agent then
decodes it there, which accepts or refuses it and says why), and :mod:`agent.core.pairwise`
is the pair force (``tests/test_hot.py`` holds the C to both, bit for bit, on generated and
mangled messages). :func:`enabled` checks the C against them here too, once per process,
on generated cases (the C takes libm's ``exp``, numpy's can differ in the last bit on
other CPUs): where a bit differs, or the module was not built (no C compiler at install),
agents take the Python path, with the same results.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from agent.core.pairwise import PairParams, pair_force_flat
from swarm_protocol.messages import Command, DecodeError, Sense, decode, encode

try:
    import _agent_hot as _hot
except ImportError:  # not built: the Python path
    _hot = None

__all__ = ["command", "enabled", "expected", "mismatch", "pair_constants", "sense", "why_not"]

#: the compiled calls (None where not built; agents call them only when :func:`enabled`):
#: ``sense(payload, own_id, pair_constants) -> (tick, t, t_now, formation, pos, vel,
#: f_pair) | None`` (pos, vel [m, m/s], f_pair [N] as 3 floats each), ``command(tick, id,
#: u, formation) -> bytes``
sense = getattr(_hot, "sense", None)
command = getattr(_hot, "command", None)


def pair_constants(p: PairParams) -> tuple:
    """What ``_hot.sense`` reads of the pair parameters: the weight kernel's constants
    (:attr:`PairParams.kernel_tuple`), the three length scales, which terms are on."""
    return (*p.kernel_tuple, p.Lr, p.La, p.Lo, p.has_attraction, p.has_alignment)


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
        params = PairParams(Cr=float(rng.uniform(0.5, 3.0)), Lr=float(rng.uniform(0.2, 2.0)),
                            Zr=math.inf if i % 3 else float(rng.uniform(0.5, 3.0)),
                            Ca=float(rng.uniform(0.1, 1.0)) if i & 1 else 0.0,
                            La=float(rng.uniform(0.5, 3.0)),
                            Co=float(rng.uniform(0.1, 1.0)) if i & 2 else 0.0,
                            Lo=float(rng.uniform(0.5, 3.0)))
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
    """Where ``_hot`` reads ``payload`` otherwise than the Python path it stands for (it
    accepts what that refuses, or gives other values, pair force or command bytes), or
    None. Declining is no mismatch: the Python path then takes the message."""
    got = _hot.sense(payload, own_id, pair_constants(params))
    if got is None:
        return None
    want = expected(payload, own_id, params)
    if repr(got) != repr(want):  # repr: -0.0 and 0.0 differ too
        return f"sense: {got!r} != {want!r}"
    tick, _, _, formation, _, _, u = want  # the pair force as a command's three floats
    if _hot.command(tick, own_id, u, formation) != encode(Command(
            tick=tick, id=own_id, u=u, mode="law", formation=formation)):
        return "command: other bytes than encode()"
    return None


@functools.cache
def why_not() -> str | None:
    """Why agents take the Python path in this process (None: they take ``_hot``'s)."""
    if _hot is None:
        return "_agent_hot is not built (no C compiler when the package was installed)"
    if not _hot.LITTLE_ENDIAN:
        return "_agent_hot: a big-endian host (the wire's arrays are little-endian)"
    for payload, own, params in _cases():
        if _hot.sense(payload, own, pair_constants(params)) is None:
            return "_agent_hot declined a well-formed sense message"
        reason = mismatch(payload, own, params)
        if reason is not None:
            return f"_agent_hot differs from the Python path here: {reason}"
    return None


def enabled() -> bool:
    return why_not() is None
