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
3. compiled: the pair weights w (F_ij = w x_ij), elementwise and shared by every caller,
   then each agent's sum of w x_ij.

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

import bisect
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import _agent_dense as _dense
import numpy as np
from numpy.typing import NDArray

from swarm_protocol.validate import (
    check_finite,
    check_nonnegative,
    check_positive,
    check_positive_or_inf,
    strictly_ascending,
)

Array = NDArray[np.float64]
IndexArray = NDArray[np.int64]

__all__ = ["PairParams", "near_pairs", "pair_energy_swarm", "pair_force_agent",
           "pair_force_dense", "pair_force_flat", "pair_force_swarm"]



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
        """[Cr/Lr, Ca/La, Co, Zr^2]: what the compiled weight kernel reads (the length
        scales enter through the exponentials, :func:`_exponentials`)."""
        return np.array(self.kernel_tuple)

    @functools.cached_property
    def kernel_tuple(self) -> tuple[float, float, float, float]:
        """:meth:`kernel_constants` as Python floats (the uncompiled kernels')."""
        zr2 = self.Zr * self.Zr if math.isfinite(self.Zr) else math.inf
        return (self.Cr / self.Lr, self.Ca / self.La, self.Co, zr2)

    @functools.cached_property
    def dense_tuple(self) -> tuple[float, ...]:
        """What :func:`pair_force_dense`'s kernel reads: (Cr/Lr, Ca/La, Co, Zr^2, 1/Lr, 1/La,
        1/Lo, Cr, Ca)."""
        return (*self.kernel_tuple, 1.0 / self.Lr, 1.0 / self.La, 1.0 / self.Lo, self.Cr,
                self.Ca)

    @property
    def has_attraction(self) -> bool:
        return self.Ca != 0.0

    @property
    def has_alignment(self) -> bool:
        return self.Co != 0.0


class _Kernel:
    """A kernel written once, in the subset of Python that numba compiles: ``.jit`` is the
    compiled version (numba is imported on first use: the whole-swarm paths), ``.py`` the
    same source run by the interpreter (one agent's few neighbours: an agent process then
    needs no compiler, about 65 MB less resident memory). Both do the same IEEE double
    operations in the same order (no fast-math), so they give the same bits."""

    def __init__(self, py):
        self.py = py
        self._jit = None
        functools.update_wrapper(self, py)

    @property
    def jit(self):
        if self._jit is None:
            import numba

            self._jit = numba.njit(cache=True, nogil=True)(self.py)
            _note_compiling(self.py)
        return self._jit


_noted: list[bool] = []


def _note_compiling(fn) -> None:
    """Say once per process when the exact kernels are about to be compiled (the first run
    after an install, or after this file changed): numba caches them on disk, next to
    this file, for every later run."""
    import sys
    from pathlib import Path

    cache = Path(__file__).with_name("__pycache__")
    if _noted or any(cache.glob(f"{Path(__file__).stem}.{fn.__name__}-*.nbi")):
        return
    _noted.append(True)
    print("swarm: compiling the exact pair kernels once (numba; cached on disk for later "
          "runs)", file=sys.stderr, flush=True)


def _kernel(py) -> _Kernel:
    return _Kernel(py)


# --------------------------------------------------------------------------------------
# pass 1: geometry of a pair list (compiled)

_BLOCK_PAIRS = 1 << 18  # dense evaluation in blocks of rows of about this many pairs


@_kernel
def _dense_geometry(s, sv, i0, i1, d2, d, dot, with_dot):
    """Pairs (i, j), i0 <= i < i1, j > i, row-major: |x_ij|^2, |x_ij|, v_ij . x_ij."""
    N = s.shape[1]
    sx, sy, sz = s[0], s[1], s[2]
    vx, vy, vz = sv[0], sv[1], sv[2]
    p = 0
    for i in range(i0, i1):
        xi, yi, zi = sx[i], sy[i], sz[i]
        for j in range(i + 1, N):
            dx = xi - sx[j]
            dy = yi - sy[j]
            dz = zi - sz[j]
            q = dx * dx + dy * dy + dz * dz
            d2[p + j - i - 1] = q
            d[p + j - i - 1] = math.sqrt(q)
        if with_dot:
            ui, vi, wi = vx[i], vy[i], vz[i]
            for j in range(i + 1, N):
                dot[p + j - i - 1] = ((ui - vx[j]) * (xi - sx[j]) + (vi - vy[j]) * (yi - sy[j])
                                      + (wi - vz[j]) * (zi - sz[j]))
        p += N - 1 - i
    return p


@_kernel
def _list_geometry(t, tv, s, sv, rows, indptr, indices, upper, d2, d, dot,
                   with_dot):
    """Pairs (m, indices[p]) of CSR rows m < rows (only j > m if ``upper``): as above.
    Components by row (t[0] the x's, ...): numpy arrays compiled, or lists uncompiled."""
    tx, ty, tz = t[0], t[1], t[2]
    ux, uy, uz = tv[0], tv[1], tv[2]
    sx, sy, sz = s[0], s[1], s[2]
    vx, vy, vz = sv[0], sv[1], sv[2]
    q = 0
    for m in range(rows):
        xi, yi, zi = tx[m], ty[m], tz[m]
        ui, vi, wi = ux[m], uy[m], uz[m]
        for p in range(indptr[m], indptr[m + 1]):
            j = indices[p]
            if upper and j <= m:
                continue
            dx = xi - sx[j]
            dy = yi - sy[j]
            dz = zi - sz[j]
            r2 = dx * dx + dy * dy + dz * dz
            d2[q] = r2
            d[q] = math.sqrt(r2)
            if with_dot:
                dot[q] = (ui - vx[j]) * dx + (vi - vy[j]) * dy + (wi - vz[j]) * dz
            q += 1
    return q


# --------------------------------------------------------------------------------------
# pass 2: the exponentials (numpy, the only place they are taken), then the weights


#: exp's argument is clamped here: e^-700 = 1e-304 is still a normal number, while below
#: -708 exp underflows to subnormals, which numpy computes 5-20x slower (and which slow
#: every later product). A pair 700 length scales apart exerts 1e-304 instead of ~0.
_EXP_FLOOR = -700.0


def _exponentials(d: Array, p: PairParams, out: Array) -> Array:
    """out (3, K) <- exp(-d/Lr), exp(-d/La), exp(-d/Lo) for the terms that are on."""
    for row, (on, L) in enumerate(((True, p.Lr), (p.has_attraction, p.La),
                                   (p.has_alignment, p.Lo))):
        if on:
            np.divide(d, -L, out=out[row])
            np.maximum(out[row], _EXP_FLOOR, out=out[row])
            np.exp(out[row], out=out[row])
    return out


@_kernel
def _weights(d2, d, e, dot, k, att, ali, w):
    """w[q] with F_ij = w x_ij, elementwise over a pair list (the same for every caller);
    0 outside Zr and at d = 0."""
    ar, aa, co, zr2 = k[0], k[1], k[2], k[3]
    er, ea, eo = e[0], e[1], e[2]
    for q in range(len(d2)):
        r2 = d2[q]
        if r2 > 0.0 and r2 <= zr2:
            v = ar * er[q]
            if att:
                v = v - aa * ea[q]
            v = v / d[q]
            if ali:
                v = v - co * eo[q] * dot[q] / r2
            w[q] = v
        else:
            w[q] = 0.0


def _pair_weights(d2: Array, d: Array, dot: Array, params: PairParams, e: Array,
                  w: Array) -> Array:
    _exponentials(d, params, e)
    _weights.jit(d2, d, e, dot, params.kernel_constants(), params.has_attraction,
                 params.has_alignment, w)
    return w


# --------------------------------------------------------------------------------------
# pass 3: sums (compiled), in the order of the module docstring


@_kernel
def _dense_accumulate(s, i0, i1, w, low, f, tmp):
    """Rows i0 <= i < i1 of the dense pair list: -F_ij into low[:, j] (a loop that
    vectorises), then S_high(i) summed in ascending j (a separate serial loop)."""
    N = s.shape[1]
    sx, sy, sz = s[0], s[1], s[2]
    lx, ly, lz = low[0], low[1], low[2]
    tx, ty, tz = tmp[0], tmp[1], tmp[2]
    p = 0
    for i in range(i0, i1):
        xi, yi, zi = sx[i], sy[i], sz[i]
        for j in range(i + 1, N):
            wp = w[p + j - i - 1]
            ax = wp * (xi - sx[j])
            ay = wp * (yi - sy[j])
            az = wp * (zi - sz[j])
            tx[j] = ax
            ty[j] = ay
            tz[j] = az
            lx[j] -= ax
            ly[j] -= ay
            lz[j] -= az
        hx = 0.0
        hy = 0.0
        hz = 0.0
        for j in range(i + 1, N):
            hx += tx[j]
            hy += ty[j]
            hz += tz[j]
        f[0, i] = lx[i] + hx
        f[1, i] = ly[i] + hy
        f[2, i] = lz[i] + hz
        p += N - 1 - i


@_kernel
def _symmetric_accumulate(s, indptr, indices, w):
    """The whole swarm over symmetric CSR lists, each pair (i < j) once."""
    N = s.shape[1]
    low = np.zeros((3, N))
    f = np.empty((3, N))
    q = 0
    for i in range(N):
        xi, yi, zi = s[0, i], s[1, i], s[2, i]
        hx = 0.0
        hy = 0.0
        hz = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j <= i:
                continue  # arrives through low[:, i] from agent j's turn
            wq = w[q]
            ax = wq * (xi - s[0, j])
            ay = wq * (yi - s[1, j])
            az = wq * (zi - s[2, j])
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


@_kernel
def _agent_accumulate(t, s, w, split):
    """One agent: S_low over neighbours [0, split), S_high over [split, K), then the sum
    (fx, fy, fz)."""
    tx, ty, tz = t[0][0], t[1][0], t[2][0]
    sx, sy, sz = s[0], s[1], s[2]
    lx = ly = lz = hx = hy = hz = 0.0
    for q in range(len(w)):
        ax = w[q] * (tx - sx[q])
        ay = w[q] * (ty - sy[q])
        az = w[q] * (tz - sz[q])
        if q < split:
            lx += ax
            ly += ay
            lz += az
        else:
            hx += ax
            hy += ay
            hz += az
    return lx + hx, ly + hy, lz + hz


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


@functools.lru_cache(maxsize=64)
def _row_blocks(n: int, block: int = _BLOCK_PAIRS) -> tuple[tuple[int, int, int], ...]:
    """Blocks of rows [i0, i1) of the dense pair list, about ``block`` pairs each."""
    per_row = np.arange(n - 1, -1, -1, dtype=np.int64)  # row i has n - 1 - i pairs
    ends = np.cumsum(per_row)
    out, i0, done = [], 0, 0
    while i0 < n:
        i1 = max(i0 + 1, int(np.searchsorted(ends, done + block, side="right")))
        i1 = min(i1, n)
        out.append((i0, i1, int(ends[i1 - 1] - done)))
        done = int(ends[i1 - 1])
        i0 = i1
    return tuple(out)


class _Buffers:
    """Scratch arrays of the dense path, reused between calls of the same size."""

    def __init__(self, n: int):
        cap = min(_BLOCK_PAIRS + n, n * (n - 1) // 2 + 1)
        self.d2, self.d, self.dot, self.w = (np.empty(cap) for _ in range(4))
        self.e = np.empty((3, cap))
        self.tmp = np.empty((3, n))


@functools.lru_cache(maxsize=8)
def _buffers(n: int) -> _Buffers:
    return _Buffers(n)


def _dense_forces(s: Array, sv: Array, params: PairParams, rows: int | None = None) -> Array:
    """Dense pair forces (3, N) from s, sv (3, N); ``rows`` < N stops early (benchmarks)."""
    n = s.shape[1]
    rows = n if rows is None else rows
    low = np.zeros((3, n))
    f = np.zeros((3, n))
    b = _buffers(n)
    for i0, i1, _ in _row_blocks(n):
        if i0 >= rows:
            break
        i1 = min(i1, rows)
        m = _dense_geometry.jit(s, sv, i0, i1, b.d2, b.d, b.dot, params.has_alignment)
        _pair_weights(b.d2[:m], b.d[:m], b.dot[:m], params, b.e[:, :m], b.w[:m])
        _dense_accumulate.jit(s, i0, i1, b.w, low, f, b.tmp)
    return f


#: up to this many agents the dense path takes the agents' own compiled kernel,
#: ``agent.native.swarm_pair_force`` (the same bits as the numba kernels, checked once per
#: process; each pair is evaluated twice, once per agent, which a small swarm does not
#: notice, and no numba is loaded): beyond it, or where that module is not enabled, numba.
#: A UAV swarm's guidance takes ``agent.native.guidance`` up to the same size.
NATIVE_ROWS = 64


@functools.cache
def _agent_native():
    """agent.native, imported on first use (it imports this module and agent.core.control)."""
    from agent import native

    return native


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
    if neighbours is None and n <= NATIVE_ROWS:
        f = _agent_native().swarm_pair_force(pos, vel, params)
        if f is not None:
            return f
    s, sv = _soa(pos, n), _soa(vel, n)
    if neighbours is None:
        return np.ascontiguousarray(_dense_forces(s, sv, params).T)
    indptr = np.asarray(neighbours[0], dtype=np.int64)
    indices = np.asarray(neighbours[1], dtype=np.int64)
    k = int(indptr[-1]) // 2 + 1
    d2, d, dot, w = (np.empty(k) for _ in range(4))
    m = _list_geometry.jit(s, sv, s, sv, n, indptr, indices, True, d2, d, dot,
                       params.has_alignment)
    _pair_weights(d2[:m], d[:m], dot[:m], params, np.empty((3, m)), w[:m])
    return np.ascontiguousarray(_symmetric_accumulate.jit(s, indptr, indices, w).T)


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
    :func:`pair_force_swarm` exactly, where the swarm's indices are in id order. The work
    is :func:`pair_force_flat`'s.
    """
    return np.array(pair_force_flat(own_id, as_floats(own_pos, 3), as_floats(own_vel, 3),
                                    as_ids(nbr_ids), as_floats(nbr_pos), as_floats(nbr_vel),
                                    params))


def as_floats(a: Any, n: int = -1) -> list[float] | None:
    """An array-like as a flat list of Python floats, C order, of ``n`` values if given (a
    ValueError otherwise); None stays None."""
    return None if a is None else np.asarray(a, dtype=np.float64).reshape(n).tolist()


def as_ids(a: Any) -> list[int]:
    """Ids as a flat list of Python ints."""
    return np.asarray(a, dtype=np.int64).reshape(-1).tolist()


def pair_force_flat(
    own_id: int,
    own_pos: Sequence[float],
    own_vel: Sequence[float] | None,
    nbr_ids: Sequence[int],
    nbr_pos: Sequence[float],
    nbr_vel: Sequence[float] | None,
    params: PairParams,
) -> tuple[float, float, float]:
    """:func:`pair_force_agent` on Python numbers (an agent process's hot path): own
    position and velocity 3 numbers; ``nbr_ids`` K ascending; ``nbr_pos``, ``nbr_vel`` the
    (K, 3) rows flat, 3K numbers (x0, y0, z0, x1, ...). Returns (fx, fy, fz) [N]."""
    K = len(nbr_ids)
    if len(nbr_pos) != 3 * K or (nbr_vel is not None and len(nbr_vel) != 3 * K):
        raise ValueError(f"{K} neighbour ids for {len(nbr_pos) / 3:g} neighbour positions")
    if not strictly_ascending(nbr_ids):
        raise ValueError("neighbour ids must be strictly ascending")
    # one agent's few neighbours: the kernels run uncompiled (see _Kernel), on Python
    # floats (plain lists: the same IEEE operations, without numpy's per-element cost)
    t = [[own_pos[0]], [own_pos[1]], [own_pos[2]]]
    tv = [[0.0]] * 3 if own_vel is None else [[own_vel[0]], [own_vel[1]], [own_vel[2]]]
    s = [nbr_pos[0::3], nbr_pos[1::3], nbr_pos[2::3]]
    sv = [[0.0] * K] * 3 if nbr_vel is None else [nbr_vel[0::3], nbr_vel[1::3], nbr_vel[2::3]]
    d2, d, dot, w = [0.0] * K, [0.0] * K, [0.0] * K, [0.0] * K
    _list_geometry.py(t, tv, s, sv, 1, (0, K), range(K), False, d2, d, dot,
                      params.has_alignment)
    # the exponentials as _exponentials takes them (the same divisions and floor), in one
    # numpy call per term: np.exp, not math.exp, which can differ from it in the last bit;
    # a term that is off has its row read by no one (w stands in for it)
    p = params
    e = [np.exp([max(x / -L, _EXP_FLOOR) for x in d]).tolist() if on and K else w
         for on, L in ((True, p.Lr), (p.has_attraction, p.La), (p.has_alignment, p.Lo))]
    _weights.py(d2, d, e, dot, p.kernel_tuple, p.has_attraction, p.has_alignment, w)
    return _agent_accumulate.py(t, s, w, bisect.bisect_left(nbr_ids, own_id))


def pair_energy_swarm(
    pos: Array,
    params: PairParams,
    neighbours: tuple[IndexArray, IndexArray] | None = None,
) -> float:
    """The pairwise part of the energy, 1/2 sum_i sum_{j != i, |x_ij| <= Zr} U_ij (Eq. 3.52),
    i.e. the sum over unordered pairs of U_ij = Cr e^(-d/Lr) - Ca e^(-d/La)."""
    n = np.shape(pos)[0]
    s = _soa(pos, n)
    zr2 = params.kernel_constants()[3]

    def energies(d2: Array, d: Array) -> float:
        e = _exponentials(d, PairParams(params.Cr, params.Lr, Ca=params.Ca, La=params.La),
                          np.empty((3, d.size)))
        u = params.Cr * e[0] - (params.Ca * e[1] if params.has_attraction else 0.0)
        return float(np.where(d2 <= zr2, u, 0.0).sum())

    if neighbours is None:
        b = _buffers(n)
        total = 0.0
        for i0, i1, _ in _row_blocks(n):
            m = _dense_geometry.jit(s, s, i0, i1, b.d2, b.d, b.dot, False)
            total += energies(b.d2[:m], b.d[:m])
        return total
    indptr = np.asarray(neighbours[0], dtype=np.int64)
    indices = np.asarray(neighbours[1], dtype=np.int64)
    k = int(indptr[-1]) // 2 + 1
    d2, d = np.empty(k), np.empty(k)
    m = _list_geometry.jit(s, s, s, s, n, indptr, indices, True, d2, d, d2, False)
    return energies(d2[:m], d[:m])


def pair_force_dense(pos: Array, vel: Array | None, params: PairParams,
                     threads: int = 1) -> tuple[Array, float, float]:
    """The whole swarm's pair forces (N, 3) over every pair within Zr, with the smallest
    separation [m] (inf for one agent) and the pair potential (Eq. 3.52's pair part, as
    :func:`pair_energy_swarm`), in one pass: the continuous law's right-hand side.

    Compiled and vectorised (``agent/_dense.c``: four pairs at a time, its own exp), so it
    agrees with :func:`pair_force_swarm` to rounding, not bit for bit (the sampled mode and
    the agents use that one). ``threads`` (>= 1): how many threads may share the pass (from
    128 agents up, at most 8); the result is the same bits for any number."""
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    out = np.empty((pos.shape[0], 3))
    v = None if vel is None else np.ascontiguousarray(vel, dtype=np.float64)
    min_q, u = _dense.dense(pos, v if params.has_alignment else None, params.dense_tuple, out,
                            threads)
    return out, math.sqrt(min_q), u



def near_pairs(pos: Array, r: float) -> IndexArray:
    """The pairs (i < j) closer than r [m] of positions (N, 3), (K, 2) row-major."""
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    pairs = np.empty((max(4 * pos.shape[0], 16), 2), dtype=np.int64)
    count = _dense.near(pos, r * r, pairs)
    if count > pairs.shape[0]:
        pairs = np.empty((count, 2), dtype=np.int64)
        count = _dense.near(pos, r * r, pairs)
    return pairs[:count]
