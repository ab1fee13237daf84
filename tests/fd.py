"""Finite differences for the tests: a 5-point central stencil (error O(h^4))."""

import numpy as np


def gradient_fd(U, x, rel_step=1e-4):
    """Central 5-point gradient of a row-wise scalar field U: (N, 3) -> (N,), at x (N, 3)."""
    x = np.asarray(x, dtype=np.float64)
    g = np.empty_like(x)
    for k in range(3):
        h = rel_step * np.maximum(1.0, np.abs(x[:, k]))
        e = np.zeros_like(x)
        e[:, k] = h

        def at(c, e=e):
            return U(x + c * e)

        g[:, k] = (at(-2) - 8 * at(-1) + 8 * at(1) - at(2)) / (12 * h)
    return g


def jacobian_fd(F, x, h=1e-6):
    """Central-difference Jacobian of F: (n,) -> (n,) at x (n,)."""
    x = np.asarray(x, dtype=np.float64)
    n = x.size
    J = np.empty((n, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        J[:, k] = (F(x + e) - F(x - e)) / (2 * h)
    return J
