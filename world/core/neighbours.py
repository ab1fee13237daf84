"""Neighbour search within the sensing radius Z_r (Eq. 5.17), O(N) at a fixed density.

A cell list: space is cut into cubes of side Z_r, each agent is hashed into its cube, and
an agent's neighbours are found among the agents of its own and the 26 adjacent cubes.
Cubes are hashed into a table of ~2N buckets, so memory stays O(N) however far apart the
agents are (a formation 1,000 km across with Z_r = 10 m costs no more than a compact one).

"Within Z_r" means ``dx*dx + dy*dy + dz*dz <= Zr*Zr`` in float64, evaluated in that order:
the same expression as the pair kernels of :mod:`agent.core.pairwise` and a brute-force
search, so the three agree exactly, also for a pair at exactly Z_r.

The result is CSR: agent i's neighbours are ``indices[indptr[i]:indptr[i+1]]``, ascending,
never i itself.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from swarm_protocol.validate import check_positive_or_inf

__all__ = ["Neighbours", "closest_pair", "neighbours_within"]


class Neighbours(NamedTuple):
    """CSR neighbour lists: ``indptr`` (N+1,) int64, ``indices`` (K,) int64."""

    indptr: NDArray[np.int64]
    indices: NDArray[np.int64]

    def of(self, i: int) -> NDArray[np.int64]:
        """Agent i's neighbours, ascending."""
        return self.indices[self.indptr[i] : self.indptr[i + 1]]

    @property
    def n_pairs(self) -> int:
        """Number of directed neighbour pairs (i, j)."""
        return int(self.indptr[-1])


@numba.njit(cache=True, nogil=True)
def _cell_list(s, side, zr2):  # pragma: no cover - compiled
    n = s.shape[1]
    # cell coordinates relative to the lower corner (keeps the integers small)
    lo0, lo1, lo2 = s[0].min(), s[1].min(), s[2].min()
    cell = np.empty((3, n), dtype=np.int64)
    for i in range(n):
        cell[0, i] = np.int64(math.floor((s[0, i] - lo0) / side))
        cell[1, i] = np.int64(math.floor((s[1, i] - lo1) / side))
        cell[2, i] = np.int64(math.floor((s[2, i] - lo2) / side))
    nb = 16
    while nb < 2 * n:
        nb *= 2
    mask = nb - 1
    bucket = np.empty(n, dtype=np.int64)
    for i in range(n):
        h = (cell[0, i] * 73856093) ^ (cell[1, i] * 19349663) ^ (cell[2, i] * 83492791)
        bucket[i] = h & mask
    # counting sort of agents by bucket; stable, so ascending index inside a bucket
    start = np.zeros(nb + 1, dtype=np.int64)
    for i in range(n):
        start[bucket[i] + 1] += 1
    for b in range(nb):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[fill[bucket[i]]] = i
        fill[bucket[i]] += 1

    # positions in bucket order: a cell's candidates are read contiguously
    ps = np.empty((3, n))
    for p in range(n):
        j = order[p]
        ps[0, p] = s[0, j]
        ps[1, p] = s[1, j]
        ps[2, p] = s[2, j]

    indptr = np.zeros(n + 1, dtype=np.int64)
    cap = max(16, 16 * n)
    out = np.empty(cap, dtype=np.int64)
    k = 0
    seen = np.empty(27, dtype=np.int64)
    row = np.empty(n, dtype=np.int64)  # one agent's candidates (at most everyone)
    for i in range(n):
        nseen = 0
        for ox in range(-1, 2):
            for oy in range(-1, 2):
                for oz in range(-1, 2):
                    h = (
                        ((cell[0, i] + ox) * 73856093)
                        ^ ((cell[1, i] + oy) * 19349663)
                        ^ ((cell[2, i] + oz) * 83492791)
                    )
                    b = h & mask
                    dup = False
                    for q in range(nseen):
                        if seen[q] == b:
                            dup = True
                            break
                    if not dup:
                        seen[nseen] = b
                        nseen += 1
        xi, yi, zi = s[0, i], s[1, i], s[2, i]
        c = 0
        for q in range(nseen):
            b = seen[q]
            for p in range(start[b], start[b + 1]):
                dx = xi - ps[0, p]
                dy = yi - ps[1, p]
                dz = zi - ps[2, p]
                if dx * dx + dy * dy + dz * dz <= zr2:
                    row[c] = order[p]
                    c += 1
        # insertion sort of the row, dropping i itself
        m = 0
        for a in range(c):
            v = row[a]
            if v == i:
                continue
            q = m - 1
            while q >= 0 and row[q] > v:
                row[q + 1] = row[q]
                q -= 1
            row[q + 1] = v
            m += 1
        if k + m > cap:
            cap = max(2 * cap, k + m)
            grown = np.empty(cap, dtype=np.int64)
            grown[:k] = out[:k]
            out = grown
        out[k : k + m] = row[:m]
        k += m
        indptr[i + 1] = k
    return indptr, out[:k].copy()


def neighbours_within(pos: NDArray[np.float64], Zr: float) -> Neighbours:
    """Every agent's neighbours within Z_r, as CSR (see module docstring).

    ``pos`` (N, 3) [m], finite; ``Zr`` [m] > 0, inf for everyone (O(N^2), for small swarms).
    """
    check_positive_or_inf("Zr", Zr)
    pos = np.asarray(pos, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3), got {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("positions must be finite")
    n = pos.shape[0]
    if n == 0:
        return Neighbours(np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64))
    if not math.isfinite(Zr):  # row i: every j != i, ascending (one call, not N: a
        # realtime world asks this every tick)
        indices = np.nonzero(~np.eye(n, dtype=bool))[1].astype(np.int64, copy=False)
        return Neighbours(np.arange(n + 1, dtype=np.int64) * (n - 1), indices)
    # cubes a hair larger than Z_r, so that rounding in floor((x - lo) / side) can never put
    # two agents within Z_r more than one cube apart
    side = float(Zr) * (1.0 + 1e-6)
    indptr, indices = _cell_list(np.ascontiguousarray(pos.T), side, float(Zr) * float(Zr))
    return Neighbours(indptr, indices)


@numba.njit(cache=True, nogil=True)
def _closest_brute(pos):  # pragma: no cover - compiled
    best = np.inf
    for i in range(pos.shape[0]):
        for j in range(i + 1, pos.shape[0]):
            dx, dy, dz = pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], pos[i, 2] - pos[j, 2]
            best = min(best, dx * dx + dy * dy + dz * dz)
    return math.sqrt(best)


def closest_pair(pos: NDArray[np.float64]) -> float:
    """The smallest distance between two agents [m] (inf for fewer than two) of positions
    pos (N, 3) [m]: all pairs for up to 64 agents (cheaper than building a tree every
    tick), a KD-tree beyond."""
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    if pos.shape[0] < 2:
        return math.inf
    if pos.shape[0] <= 64:
        return float(_closest_brute(pos))
    dist, _ = cKDTree(pos).query(pos, k=2)
    return float(dist[:, 1].min())
