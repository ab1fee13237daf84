"""``swarm bench forces``: pair interactions per second of the repulsion kernel.

Measured in one run, on this machine, against a plain numpy broadcasting kernel (the
baseline: what one writes first in numpy; chunked over target rows so it fits in memory):

* **dense** (Z_r = inf): every agent against every other;
* **sparse** (finite Z_r at a fixed mean number of neighbours, agents spread uniformly in a
  cube whose size grows with N): the neighbour search plus the neighbour-list kernel,
  against the numpy kernel that evaluates every pair and masks those beyond Z_r.

Figures per N: ``pairs_per_s`` (ordered pairs (i, j) evaluated per second: N(N-1) dense, the
neighbour pairs sparse), ``numpy_pairs_per_s``, ``speedup_vs_numpy`` (time ratio for the
same forces), ``ns_per_agent_step`` (one whole swarm evaluation divided by N; sparse
includes the neighbour search). Where a full evaluation would take too long (dense at
large N, and the numpy baseline at large N) a slice of target agents is timed against all
sources and scaled: the per-pair cost does not depend on which targets are timed. The
``slice`` field says when this was done. Timings are the best of several repeats.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from agent.core.pairwise import PairParams, _dense_forces, pair_force_swarm
from world.core.neighbours import neighbours_within

Array = NDArray[np.float64]

CR, LR = 1.0, 0.5  # Chapter 4's repulsion constants


def numpy_broadcast_forces(pos: Array, Cr: float, Lr: float, Zr: float = math.inf,
                           rows: slice | None = None, chunk: int = 256) -> Array:
    """The baseline: repulsion (Eq. 2.26, cut off at Zr) by numpy broadcasting, (M, 3)."""
    rows = slice(0, pos.shape[0]) if rows is None else rows
    idx = np.arange(pos.shape[0])[rows]
    out = np.empty((idx.size, 3))
    for a in range(0, idx.size, chunk):
        i = idx[a : a + chunk]
        d = pos[i, None, :] - pos[None, :, :]
        r = np.sqrt((d * d).sum(-1))
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where((r > 0) & (r <= Zr), (Cr / Lr) * np.exp(-r / Lr) / r, 0.0)
        out[a : a + chunk] = (w[:, :, None] * d).sum(1)
    return out


def _best(fn: Callable[[], object], repeats: int, budget_s: float) -> float:
    fn()  # warm-up (and JIT compilation)
    best = math.inf
    t_start = time.perf_counter()
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
        if time.perf_counter() - t_start > budget_s:
            break
    return best


def _rows_for(n: int, max_pairs: float) -> int:
    """How many target rows keep one timed evaluation under ``max_pairs`` pairs."""
    return int(max(1, min(n, max_pairs // max(n - 1, 1))))


def bench_forces(ns=(100, 1_000, 10_000, 100_000), neighbours: float = 20.0,
                 repeats: int = 7, quick: bool = False, seed: int = 0) -> dict:
    """Run the benchmark; returns the JSON object of figures (see module docstring)."""
    rng = np.random.default_rng(seed)
    budget = 0.5 if quick else 3.0
    max_pairs_numba = 2e7 if quick else 2e8
    max_pairs_numpy = 2e6 if quick else 2e7
    out: dict = {"what": "forces", "kernel": "repulsion, Eq. 2.26 / 5.17", "Cr": CR, "Lr": LR,
                 "mean_neighbours": neighbours, "dense": {}, "sparse": {}}

    for n in ns:
        # dense: agents in a ball of unit density
        pos = rng.uniform(-1.0, 1.0, size=(n, 3)) * (n ** (1 / 3)) / 2
        params = PairParams(Cr=CR, Lr=LR)
        # the kernel evaluates each unordered pair once: rows i < m cover
        # sum_{i<m} (n-1-i) of the n(n-1)/2 pairs
        m = _rows_for(n, 2 * max_pairs_numba)
        if m == n:
            t_k = _best(lambda pos=pos, params=params: pair_force_swarm(pos, None, params),
                        repeats, budget)
        else:
            s_soa = np.ascontiguousarray(pos.T)
            args = (s_soa, np.zeros_like(s_soa), params, m)
            share = (m * (n - 1) - m * (m - 1) / 2) / (n * (n - 1) / 2)
            t_k = _best(lambda args=args: _dense_forces(*args), repeats, budget) / share
        mb = _rows_for(n, max_pairs_numpy)
        t_np = _best(lambda pos=pos, mb=mb: numpy_broadcast_forces(pos, CR, LR,
                                                                   rows=slice(0, mb)),
                     max(2, repeats // 2), budget) * n / mb
        pairs = n * (n - 1)
        out["dense"][str(n)] = {
            "pairs_per_s": pairs / t_k,
            "numpy_pairs_per_s": pairs / t_np,
            "speedup_vs_numpy": t_np / t_k,
            "ns_per_agent_step": t_k / n * 1e9,
            "slice": {"kernel_rows": m, "numpy_rows": mb} if (m < n or mb < n) else None,
        }

        # sparse: uniform in a cube at the density that gives `neighbours` within Zr
        Zr = 2.0
        side = (n * (4.0 / 3.0) * math.pi * Zr**3 / neighbours) ** (1 / 3)
        pos = rng.uniform(0.0, side, size=(n, 3))
        params = PairParams(Cr=CR, Lr=LR, Zr=Zr)

        def sparse_step(pos=pos, params=params, Zr=Zr):
            nb = neighbours_within(pos, Zr)
            return pair_force_swarm(pos, None, params, nb)

        t_s = _best(sparse_step, repeats, budget)
        k_pairs = neighbours_within(pos, Zr).n_pairs
        t_search = _best(lambda pos=pos, Zr=Zr: neighbours_within(pos, Zr), repeats, budget)
        mb = _rows_for(n, max_pairs_numpy)
        t_np = _best(lambda pos=pos, Zr=Zr, mb=mb: numpy_broadcast_forces(
            pos, CR, LR, Zr, rows=slice(0, mb)), max(2, repeats // 2), budget) * n / mb
        out["sparse"][str(n)] = {
            "Zr": Zr,
            "neighbour_pairs": k_pairs,
            "pairs_per_s": k_pairs / t_s,
            "numpy_pairs_per_s": k_pairs / t_np,
            "speedup_vs_numpy": t_np / t_s,
            "ns_per_agent_step": t_s / n * 1e9,
            "search_share": t_search / t_s,
            "slice": {"numpy_rows": mb} if mb < n else None,
        }
    return out


def table(result: dict) -> str:
    """A markdown table of a result (docs/benchmarks.md)."""
    lines = [
        "| case | N | pairs/s (ours) | pairs/s (numpy) | speed-up | ns per agent-step |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for case in ("dense", "sparse"):
        for n, r in result[case].items():
            lines.append(
                f"| {case} | {int(n):,} | {r['pairs_per_s'] / 1e6:.0f} M | "
                f"{r['numpy_pairs_per_s'] / 1e6:.1f} M | {r['speedup_vs_numpy']:.1f}x | "
                f"{r['ns_per_agent_step']:.0f} |"
            )
    return "\n".join(lines)
