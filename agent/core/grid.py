"""One-dimensional searches on fine grids, for the guarantees (:mod:`agent.core.guarantees`):
the supremum of |g| and a bracketed root. Vectorised numpy, no optimiser to import: they
run once per stage of every ``swarm sim``, whose start-up counts."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["bracketed_root", "sup_abs"]


def sup_abs(g, lo: float, hi: float, n: int = 20001) -> float:
    """max |g| on [lo, hi]: a fine grid, then a second grid as fine across the two cells
    about its best point (the maximum then within (hi - lo) 1e-8 of where it is: for a
    smooth g, |g| within 1e-16 of its supremum's size)."""
    best = -math.inf
    for _ in range(2):
        s = np.linspace(lo, hi, n)
        v = np.abs(g(s))
        i = int(np.argmax(v))
        best = max(best, float(v[i]))
        lo, hi = s[max(i - 1, 0)], s[min(i + 1, n - 1)]
        if not hi > lo:
            break
    return best


def bracketed_root(g, a: float, b: float, n: int = 4001) -> float:
    """The root of g in [a, b] (a sign change there): the bracket narrowed by grids of n
    points until it is a few ulp wide or g is linear across it to rounding, then the secant
    through its ends (vectorised; no import, where a run's start-up counts)."""
    ga = float(g(np.array([a]))[0])
    for _ in range(4):
        s = np.linspace(a, b, n)
        v = g(s)
        k = int(np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) <= 0)[0][0])
        a, b, ga, gb = float(s[k]), float(s[k + 1]), float(v[k]), float(v[k + 1])
        if b - a <= 4 * np.spacing(max(abs(a), abs(b), 1e-300)):
            break
    return a if ga == gb else a - ga * (b - a) / (gb - ga)
