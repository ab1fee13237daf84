"""The closest approach of a swarm within one integrator step, on the step's dense output.

An adaptive step can be long compared with the time two agents take to pass each other, so
the separations at the step's ends miss what happened between them. Over a Dormand-Prince
step the positions are a quartic in theta in [0, 1] (:func:`world.core.integrate.dopri5`'s
``C``): p_i(theta) = p_i + sum_k theta^(k+1) C_k,i. Agent i moves at most
r_i = sum_k |C_k,i| from where the step began, so only pairs with
|p_i - p_j| < D + r_i + r_j can come closer than D during the step. D is the larger of the
collision threshold and the smallest separation already known (at either end of the step):
only those pairs can lower the minimum or collide. Each candidate pair's separation is then
minimised over theta (compiled, ``_agent_dense.minimize``): the squared separation is a
polynomial of degree 8, evaluated on a grid of 17 points; from the vertex of the parabola
through the three about the best point, three Newton iterations on its derivative inside
the cells either side (over a step the error control accepted it has one minimum there,
and Newton's quadratic convergence takes the vertex's 1e-6 to rounding).

Shapes: positions (N, 3) [m], C (4, N, 3) [m]. Pure: arrays in, arrays out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import _agent_dense as _dense
import numpy as np
from numpy.typing import NDArray

from agent.core.pairwise import PairParams, near_pairs, pair_force_dense

Array = NDArray[np.float64]

__all__ = ["Approach", "closest_approach", "pairs_within", "separation"]

#: up to this many agents the all-pairs passes (compiled) beat neighbour lists and KD-trees:
#: the separations here and the continuous law's pair forces (engine.sim)
ALL_PAIRS_MAX = 2_000
_GEOMETRY = PairParams(Cr=0.0, Lr=1.0)  # a pass for the distances only


@dataclass(frozen=True)
class Approach:
    """``min_separation`` [m] over the step (ends included) and where it falls
    (``theta`` in [0, 1]); ``close`` (K, 2) the rows of the pairs that came closer than
    the collision threshold, ``close_d`` (K,) [m] how close."""

    min_separation: float
    theta: float
    close: NDArray[np.int64]
    close_d: Array


_M = np.arange(9.0)
_D1 = _M[1:]  # s' coefficients' factors
_D2 = _M[2:] * (_M[2:] - 1.0)


def closest_approach(p0: Array, C: Array, sep_start: float, sep_end: float,
                     d_collision: float) -> Approach:
    """The closest approach over one step from positions p0 (N, 3) with dense-output
    coefficients C (4, N, 3), given the smallest separations at its start and its end [m]
    (see the module docstring). ``d_collision`` [m] (0: none)."""
    empty = np.zeros((0, 2), dtype=np.int64)
    best, theta = (sep_start, 0.0) if sep_start <= sep_end else (sep_end, 1.0)
    n = p0.shape[0]
    if n < 2 or not math.isfinite(best):
        return Approach(best, theta, empty, np.zeros(0))
    reach = np.sqrt((C * C).sum(-1)).sum(0)  # (N,) [m]
    bound = max(best, d_collision)
    pairs = pairs_within(p0, bound + 2.0 * float(reach.max()))
    if pairs.size:
        i, j = pairs[:, 0], pairs[:, 1]
        D0 = p0[i] - p0[j]
        keep = np.sqrt((D0 * D0).sum(1)) < bound + reach[i] + reach[j]
        pairs, D0 = pairs[keep], D0[keep]
    if not pairs.size:
        return Approach(best, theta, empty, np.zeros(0))
    i, j = pairs[:, 0], pairs[:, 1]
    P = np.ascontiguousarray(np.concatenate([D0[None], C[:, i] - C[:, j]]))  # (5, K, 3)
    d, t_pair = np.empty(pairs.shape[0]), np.empty(pairs.shape[0])
    _dense.minimize(P, d, t_pair)
    c_min = int(np.argmin(d))
    if d[c_min] < best:
        best, theta = float(d[c_min]), float(t_pair[c_min])
    hit = d < d_collision
    return Approach(best, theta, pairs[hit], d[hit])


def separation(pos: Array) -> float:
    """The smallest distance between two agents [m] of positions (N, 3) (inf for fewer
    than two)."""
    if pos.shape[0] < 2:
        return math.inf
    if pos.shape[0] <= ALL_PAIRS_MAX:
        return pair_force_dense(pos, None, _GEOMETRY)[1]
    from world.core.neighbours import closest_pair  # a KD-tree (scipy): only when needed

    return closest_pair(pos)


def pairs_within(pos: Array, r: float) -> NDArray[np.int64]:
    """The pairs (i < j) closer than r [m] of positions (N, 3), (K, 2)."""
    if pos.shape[0] <= ALL_PAIRS_MAX:
        return near_pairs(pos, r)
    from world.core.neighbours import neighbours_within

    nb = neighbours_within(pos, r)
    return np.array([(i, j) for i in range(pos.shape[0]) for j in nb.of(i) if i < j],
                    dtype=np.int64).reshape(-1, 2)
