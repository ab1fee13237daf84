"""Pairwise terms of the control law: repulsion, Morse attraction, velocity alignment.

For agent i and each neighbour j, with x_ij = x_i - x_j [m], d = |x_ij| and the relative
velocity v_ij = v_i - v_j [m/s], the pair force on i is

    F_ij = [ (Cr/Lr) exp(-d/Lr) - (Ca/La) exp(-d/La) ] x_ij / d          (-grad of 2.26, 3.5)
           - Co (v_ij . x_ij / d) exp(-d/Lo) x_ij / d                    (-Lambda_i, Eq. 4.19)

counted only while |x_ij|^2 <= Zr^2 (the sensing radius, Eq. 5.17). Coincident agents
(d = 0) exert no force on each other (the direction is undefined; it is a collision).

How it is computed (three passes, the same for every caller):

1. compiled: the distance |x_ij| of each pair in a list;
2. numpy: the exponentials exp(-d/L) of the terms that are on, by numpy's vectorised ``exp``
   (the only place they are taken, :func:`_exponentials`; several times faster than a
   scalar exp per pair, and the same bits for an element whatever the array's length);
3. compiled: the pair weights w (F_ij = w x_ij) and each agent's sum of w x_ij.

The pair lists are: every pair once (the whole swarm with Zr = inf), every neighbour pair
once (the whole swarm with a finite Zr, from the symmetric CSR neighbour lists; Newton's
third law, F_ji = -F_ij, exact in IEEE arithmetic, halves the work), or one agent's sensed
neighbours. An agent's pair forces are always summed in the same order: its lower-id
neighbours ascending, separately its higher-id neighbours ascending, then the two partial
sums added. So one agent's command equals its row of the whole-swarm computation exactly;
the batch simulator's ``rk4`` mode and a distributed lockstep run rely on this. No
fast-math anywhere: plain IEEE double arithmetic.

Shapes: positions and velocities (N, 3) [m], [m/s]; forces (N, 3) in the unit of Cr/Lr
([N] for a second-order law, [m/s] for a first-order one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from swarm_protocol.validate import (
    check_finite,
    check_nonnegative,
    check_positive,
    check_positive_or_inf,
)

Array = NDArray[np.float64]
IndexArray = NDArray[np.int64]

__all__ = ["PairParams", "pair_energy_swarm", "pair_force_agent", "pair_force_swarm"]


@dataclass(frozen=True)
class PairParams:
    """Constants of the pairwise terms (thesis symbols).

    ``Cr`` amplitude [U], ``Lr`` length [m] of the repulsion (Eq. 2.26); ``Ca``, ``La``
    of the Morse attraction (Eq. 3.5, 0 = off); ``Co`` [kg/s], ``Lo`` [m] of the alignment
    term (Eq. 4.19, 0 = off); ``Zr`` sensing radius [m] (Eq. 5.17, inf = everyone).
    """

    Cr: float
    Lr: float
    Zr: float = math.inf
    Ca: float = 0.0
    La: float = 1.0
    Co: float = 0.0
    Lo: float = 1.0

    def __post_init__(self) -> None:
        check_nonnegative("Cr", self.Cr)
        check_positive("Lr", self.Lr)
        check_positive_or_inf("Zr", self.Zr)
        check_finite("Ca", self.Ca)
        check_positive("La", self.La)
        check_nonnegative("Co", self.Co)
        check_positive("Lo", self.Lo)

    def kernel_constants(self) -> Array:
        """[Cr/Lr, Lr, Ca/La, La, Co, Lo, Zr^2]: what the compiled kernels read."""
        zr2 = self.Zr * self.Zr if math.isfinite(self.Zr) else math.inf
        return np.array(
            [self.Cr / self.Lr, self.Lr, self.Ca / self.La, self.La, self.Co, self.Lo, zr2]
        )

    @property
    def has_attraction(self) -> bool:
        return self.Ca != 0.0

    @property
    def has_alignment(self) -> bool:
        return self.Co != 0.0


# --------------------------------------------------------------------------------------
# pass 1: distances of a pair list (compiled)

_BLOCK_PAIRS = 1 << 18  # dense evaluation in blocks of rows of about this many pairs


@numba.njit(cache=True, nogil=True)
def _dense_distances(s, i0, i1, d):  # pragma: no cover - compiled
    """|x_ij| for pairs (i, j), i0 <= i < i1, j > i, row-major, into d."""
    N = s.shape[1]
    sx, sy, sz = s[0], s[1], s[2]
    p = 0
    for i in range(i0, i1):
        xi, yi, zi = sx[i], sy[i], sz[i]
        for j in range(i + 1, N):
            dx = xi - sx[j]
            dy = yi - sy[j]
            dz = zi - sz[j]
            d[p] = math.sqrt(dx * dx + dy * dy + dz * dz)
            p += 1
    return p


@numba.njit(cache=True, nogil=True)
def _list_distances(t, s, rows, indptr, indices, upper, d):  # pragma: no cover - compiled
    """|x_ij| for pairs (m, indices[p]) of CSR rows m < rows (only j > m if ``upper``)."""
    q = 0
    for m in range(rows):
        xi, yi, zi = t[0, m], t[1, m], t[2, m]
        for p in range(indptr[m], indptr[m + 1]):
            j = indices[p]
            if upper and j <= m:
                continue
            dx = xi - s[0, j]
            dy = yi - s[1, j]
            dz = zi - s[2, j]
            d[q] = math.sqrt(dx * dx + dy * dy + dz * dz)
            q += 1
    return q


# --------------------------------------------------------------------------------------
# pass 2: the exponentials (numpy, the only place they are taken)


def _exponentials(d: Array, p: PairParams, out: Array) -> Array:
    """out (3, K) <- exp(-d/Lr), exp(-d/La), exp(-d/Lo) for the terms that are on."""
    for row, (on, L) in enumerate(((True, p.Lr), (p.has_attraction, p.La),
                                   (p.has_alignment, p.Lo))):
        if on:
            np.divide(d, -L, out=out[row])
            np.exp(out[row], out=out[row])
    return out


# --------------------------------------------------------------------------------------
# pass 3: weights and sums (compiled), in the order of the module docstring


@numba.njit(inline="always", cache=True)
def _weight(dx, dy, dz, dvx, dvy, dvz, d, er, ea, eo, ar, aa, co, zr2, att,
            ali):  # pragma: no cover - compiled
    """w with F_ij = w x_ij from this pair's exponentials; 0 outside Zr and at d = 0."""
    d2 = dx * dx + dy * dy + dz * dz
    if d2 > 0.0 and d2 <= zr2:
        w = ar * er
        if att:
            w = w - aa * ea
        w = w / d
        if ali:
            w = w - co * eo * (dvx * dx + dvy * dy + dvz * dz) / d2
        return w
    return 0.0


@numba.njit(cache=True, nogil=True)
def _dense_accumulate(s, sv, i0, i1, d, e, k, att, ali, low, f):  # pragma: no cover
    """Rows i0 <= i < i1 of the dense pair list: S_high(i) here, -F_ij into low[:, j]."""
    N = s.shape[1]
    ar, aa, co, zr2 = k[0], k[2], k[4], k[6]
    er, ea, eo = e[0], e[1], e[2]
    sx, sy, sz = s[0], s[1], s[2]
    svx, svy, svz = sv[0], sv[1], sv[2]
    lx, ly, lz = low[0], low[1], low[2]
    p = 0
    for i in range(i0, i1):
        xi, yi, zi = s[0, i], s[1, i], s[2, i]
        ui, vi, wi = sv[0, i], sv[1, i], sv[2, i]
        hx = 0.0
        hy = 0.0
        hz = 0.0
        for j in range(i + 1, N):
            dx = xi - sx[j]
            dy = yi - sy[j]
            dz = zi - sz[j]
            w = _weight(dx, dy, dz, ui - svx[j], vi - svy[j], wi - svz[j],
                        d[p], er[p], ea[p], eo[p], ar, aa, co, zr2, att, ali)
            ax = w * dx
            ay = w * dy
            az = w * dz
            hx += ax
            hy += ay
            hz += az
            lx[j] -= ax
            ly[j] -= ay
            lz[j] -= az
            p += 1
        f[0, i] = lx[i] + hx
        f[1, i] = ly[i] + hy
        f[2, i] = lz[i] + hz


@numba.njit(cache=True, nogil=True)
def _symmetric_accumulate(s, sv, indptr, indices, d, e, k, att, ali):  # pragma: no cover
    """The whole swarm over symmetric CSR lists, each pair (i < j) once."""
    N = s.shape[1]
    ar, aa, co, zr2 = k[0], k[2], k[4], k[6]
    er, ea, eo = e[0], e[1], e[2]
    low = np.zeros((3, N))
    f = np.empty((3, N))
    q = 0
    for i in range(N):
        xi, yi, zi = s[0, i], s[1, i], s[2, i]
        ui, vi, wi = sv[0, i], sv[1, i], sv[2, i]
        hx = 0.0
        hy = 0.0
        hz = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j <= i:
                continue  # arrives through low[:, i] from agent j's turn
            dx = xi - s[0, j]
            dy = yi - s[1, j]
            dz = zi - s[2, j]
            w = _weight(dx, dy, dz, ui - sv[0, j], vi - sv[1, j], wi - sv[2, j],
                        d[q], er[q], ea[q], eo[q], ar, aa, co, zr2, att, ali)
            ax = w * dx
            ay = w * dy
            az = w * dz
            hx += ax
            hy += ay
            hz += az
            low[0, j] -= ax
            low[1, j] -= ay
            low[2, j] -= az
            q += 1
        f[0, i] = low[0, i] + hx
        f[1, i] = low[1, i] + hy
        f[2, i] = low[2, i] + hz
    return f


@numba.njit(cache=True, nogil=True)
def _agent_accumulate(t, tv, s, sv, d, e, k, att, ali, split):  # pragma: no cover
    """One agent: S_low over neighbours [0, split), S_high over [split, K), then the sum."""
    ar, aa, co, zr2 = k[0], k[2], k[4], k[6]
    er, ea, eo = e[0], e[1], e[2]
    lo = np.zeros(3)
    hi = np.zeros(3)
    for q in range(s.shape[1]):
        dx = t[0, 0] - s[0, q]
        dy = t[1, 0] - s[1, q]
        dz = t[2, 0] - s[2, q]
        w = _weight(dx, dy, dz, tv[0, 0] - sv[0, q], tv[1, 0] - sv[1, q],
                    tv[2, 0] - sv[2, q], d[q], er[q], ea[q], eo[q], ar, aa, co, zr2, att, ali)
        acc = lo if q < split else hi
        acc[0] += w * dx
        acc[1] += w * dy
        acc[2] += w * dz
    out = np.empty(3)
    out[0] = lo[0] + hi[0]
    out[1] = lo[1] + hi[1]
    out[2] = lo[2] + hi[2]
    return out


# --------------------------------------------------------------------------------------
# public functions


def _soa(a: Array | None, n: int) -> Array:
    """(N, 3) -> contiguous (3, N); None -> zeros."""
    if a is None:
        return np.zeros((3, n))
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"expected shape (N, 3), got {a.shape}")
    return np.ascontiguousarray(a.T)


def _row_blocks(n: int, block: int = _BLOCK_PAIRS):
    """Blocks of rows [i0, i1) of the dense pair list, about ``block`` pairs each."""
    i0 = 0
    while i0 < n:
        i1, count = i0, 0
        while i1 < n and (i1 == i0 or count + (n - 1 - i1) <= block):
            count += n - 1 - i1
            i1 += 1
        yield i0, i1, count
        i0 = i1


def _dense_forces(s: Array, sv: Array, params: PairParams, rows: int | None = None) -> Array:
    """Dense pair forces (3, N) from s, sv (3, N); ``rows`` < N stops early (benchmarks)."""
    n = s.shape[1]
    rows = n if rows is None else rows
    low = np.zeros((3, n))
    f = np.zeros((3, n))
    cap = min(_BLOCK_PAIRS + n, n * (n - 1) // 2 + 1)
    d = np.empty(cap)
    e = np.empty((3, cap))
    k, att, ali = params.kernel_constants(), params.has_attraction, params.has_alignment
    for i0, i1, _ in _row_blocks(n):
        if i0 >= rows:
            break
        i1 = min(i1, rows)
        m = _dense_distances(s, i0, i1, d)
        _exponentials(d[:m], params, e[:, :m])
        _dense_accumulate(s, sv, i0, i1, d, e, k, att, ali, low, f)
    return f


def pair_force_swarm(
    pos: Array,
    vel: Array | None,
    params: PairParams,
    neighbours: tuple[IndexArray, IndexArray] | None = None,
) -> Array:
    """Pair forces on every agent, (N, 3), each pair evaluated once.

    ``neighbours``: CSR ``(indptr (N+1,), indices (K,))`` from the neighbour search (each
    row ascending, self excluded, symmetric); None sums over every other agent (the dense
    path; it still applies the Zr cut-off). ``vel`` may be None when alignment is off.
    """
    n = np.shape(pos)[0]
    s, sv = _soa(pos, n), _soa(vel, n)
    if neighbours is None:
        return np.ascontiguousarray(_dense_forces(s, sv, params).T)
    indptr = np.asarray(neighbours[0], dtype=np.int64)
    indices = np.asarray(neighbours[1], dtype=np.int64)
    d = np.empty(int(indptr[-1]) // 2 + 1)
    m = _list_distances(s, s, n, indptr, indices, True, d)
    e = _exponentials(d[:m], params, np.empty((3, m)))
    f = _symmetric_accumulate(s, sv, indptr, indices, d, e, params.kernel_constants(),
                              params.has_attraction, params.has_alignment)
    return np.ascontiguousarray(f.T)


def pair_force_agent(
    own_id: int,
    own_pos: Array,
    own_vel: Array | None,
    nbr_ids: NDArray[np.integer],
    nbr_pos: Array,
    nbr_vel: Array | None,
    params: PairParams,
) -> Array:
    """Pair force on one agent from the neighbours it sensed, shape (3,).

    ``own_pos``, ``own_vel`` (3,); ``nbr_ids`` (K,) ascending and ``nbr_pos``, ``nbr_vel``
    (K, 3) in that order (as the world delivers them). The ids fix the summation order
    (neighbours below ``own_id``, then above), so the result equals that agent's row of
    :func:`pair_force_swarm` exactly, where the swarm's indices are in id order.
    """
    nbr_ids = np.asarray(nbr_ids, dtype=np.int64).reshape(-1)
    nbr_pos = np.asarray(nbr_pos, dtype=np.float64).reshape(-1, 3)
    K = nbr_pos.shape[0]
    if nbr_ids.shape[0] != K:
        raise ValueError(f"{nbr_ids.shape[0]} neighbour ids for {K} neighbour positions")
    if K > 1 and np.any(np.diff(nbr_ids) <= 0):
        raise ValueError("neighbour ids must be strictly ascending")
    t = _soa(np.reshape(own_pos, (1, 3)), 1)
    tv = _soa(None if own_vel is None else np.reshape(own_vel, (1, 3)), 1)
    s = _soa(nbr_pos, K)
    sv = _soa(None if nbr_vel is None else np.reshape(nbr_vel, (-1, 3)), K)
    d = np.empty(K)
    _list_distances(t, s, 1, np.array([0, K], dtype=np.int64), np.arange(K, dtype=np.int64),
                    False, d)
    e = _exponentials(d, params, np.empty((3, K)))
    split = int(np.searchsorted(nbr_ids, own_id))
    return _agent_accumulate(t, tv, s, sv, d, e, params.kernel_constants(),
                             params.has_attraction, params.has_alignment, split)


def pair_energy_swarm(
    pos: Array,
    params: PairParams,
    neighbours: tuple[IndexArray, IndexArray] | None = None,
) -> float:
    """The pairwise part of the energy, 1/2 sum_i sum_{j != i, |x_ij| <= Zr} U_ij (Eq. 3.52),
    i.e. the sum over unordered pairs of U_ij = Cr e^(-d/Lr) - Ca e^(-d/La)."""
    n = np.shape(pos)[0]
    s = _soa(pos, n)

    def energies(d: Array) -> float:
        e = _exponentials(d, PairParams(params.Cr, params.Lr, Ca=params.Ca, La=params.La),
                          np.empty((3, d.size)))
        u = params.Cr * e[0] - (params.Ca * e[1] if params.has_attraction else 0.0)
        return float(np.where(d <= params.Zr, u, 0.0).sum())

    if neighbours is None:
        d = np.empty(min(_BLOCK_PAIRS + n, n * (n - 1) // 2 + 1))
        return sum(energies(d[: _dense_distances(s, i0, i1, d)]) for i0, i1, _ in _row_blocks(n))
    indptr = np.asarray(neighbours[0], dtype=np.int64)
    indices = np.asarray(neighbours[1], dtype=np.int64)
    d = np.empty(int(indptr[-1]) // 2 + 1)
    return energies(d[: _list_distances(s, s, n, indptr, indices, True, d)])
