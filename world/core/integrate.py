"""Integrators for ``f(t, x, u, params)`` and for continuous right-hand sides ``g(t, x)``.

* :func:`rk4_step`: the classical fixed-step Runge-Kutta 4 with the command ``u`` held
  constant over the step (zero-order hold, as a sampled controller drives a vehicle).
* :func:`dopri5`: the adaptive Dormand-Prince 5(4) pair with its 4th-order dense output,
  the method of Matlab's ode45 that the thesis used (Section 1.6) and of scipy's RK45.
  Error control, step-size rules and the first step follow Hairer, Norsett & Wanner,
  *Solving ODEs I*, II.4, as scipy does, so the two agree step for step.

States may have any shape ((N, k) for a swarm); norms are RMS over all entries.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_protocol.validate import check_positive

Array = NDArray[np.float64]

__all__ = ["DopriResult", "dopri5", "rk4_step"]


def rk4_step(f: Callable[..., Array], t: float, x: Array, u: Array, params: Any, h: float) -> Array:
    """One RK4 step of dx/dt = f(t, x, u, params) from t to t + h with u held [s]."""
    k1 = f(t, x, u, params)
    k2 = f(t + 0.5 * h, x + (0.5 * h) * k1, u, params)
    k3 = f(t + 0.5 * h, x + (0.5 * h) * k2, u, params)
    k4 = f(t + h, x + h * k3, u, params)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


# Dormand-Prince 5(4) tableau
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_A = [
    [],
    [1 / 5],
    [3 / 40, 9 / 40],
    [44 / 45, -56 / 15, 32 / 9],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
]
_A_ROWS = [np.array(row) for row in _A]
_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
# difference between the 5th- and the embedded 4th-order weights (7 stages, FSAL)
_E = np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
# dense output (Shampine's continuous extension with the optimal c6)
_P = np.array(
    [
        [1, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
        [0, 0, 0, 0],
        [0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
        [0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
        [0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
        [0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
        [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
    ]
)
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_ERR_EXP = -1.0 / 5.0


def _rms(a: Array) -> float:
    return float(np.sqrt(np.mean(a * a))) if a.size else 0.0


@dataclass
class DopriResult:
    """``t`` (M,) output times [s]; ``x`` (M, *state shape); step statistics;
    ``error_estimate``: the sum over the accepted steps of the largest local error estimate
    (the embedded 4th-order solution's difference, state units): a first-order estimate of
    the global error that neither the law's contraction nor its growth corrects."""

    t: Array
    x: Array
    nfev: int
    n_steps: int
    n_rejected: int
    x_end: Array
    f_end: Array
    error_estimate: float = 0.0


def _initial_step(g, t0, x0, f0, t_end, rtol, atol, max_step) -> float:
    scale = atol + np.abs(x0) * rtol
    d0, d1 = _rms(x0 / scale), _rms(f0 / scale)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    h0 = min(h0, t_end - t0)
    x1 = x0 + h0 * f0
    f1 = g(t0 + h0, x1)
    d2 = _rms((f1 - f0) / scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 5.0)
    return min(100.0 * h0, h1, max_step)


def _weighted(w: Array, K: Array) -> Array:
    """sum_s w[..., s] K[s]: w (s,) or (m, s), K (s, *shape) -> shape or (m, *shape); the
    product np.tensordot(w, K, axes=1) forms (one BLAS call on K's rows flattened), without
    its per-call bookkeeping, which a small swarm's step notices."""
    flat = np.dot(w.reshape(-1, w.shape[-1]), K.reshape(K.shape[0], -1))
    return flat.reshape(w.shape[:-1] + K.shape[1:])


def dopri5(
    g: Callable[[float, Array], Array],
    t0: float,
    x0: Array,
    t_end: float,
    *,
    rtol: float = 1e-6,
    atol: float = 1e-9,
    max_step: float = math.inf,
    first_step: float | None = None,
    f0: Array | None = None,
    t_eval: Array | None = None,
    on_step: Callable[[float, float, Array, Array, Array], None] | None = None,
) -> DopriResult:
    """Integrate dx/dt = g(t, x) from t0 to t_end > t0 with error per step below
    atol + rtol |x| (RMS). Returns the state at each ``t_eval`` (default: t_end only),
    from the dense output between steps. ``f0`` = g(t0, x0) may be passed to save a call.

    ``on_step(t, t_new, x, x_new, C)`` is called after every accepted step, the last call
    of g having been g(t_new, x_new); C (4, *shape) is the dense output's polynomial,
    x(t + theta (t_new - t)) = x + sum_k theta^(k+1) C[k] for theta in [0, 1].
    """
    check_positive("rtol", rtol)
    check_positive("atol", atol)
    if not t_end > t0:
        raise ValueError(f"t_end must be after t0, got {t0} -> {t_end}")
    x = np.array(x0, dtype=np.float64, copy=True)
    t_out = np.array([t_end] if t_eval is None else t_eval, dtype=np.float64)
    if t_out.size and (t_out.min() < t0 or t_out.max() > t_end or np.any(np.diff(t_out) < 0)):
        raise ValueError("t_eval must be ascending and inside [t0, t_end]")
    out = np.empty((t_out.size, *x.shape))
    k_out = 0
    while k_out < t_out.size and t_out[k_out] == t0:
        out[k_out] = x
        k_out += 1

    nfev = 0
    f = g(t0, x) if f0 is None else np.asarray(f0, dtype=np.float64)
    nfev += f0 is None
    if first_step is None:
        h = _initial_step(g, t0, x, f, t_end, rtol, atol, max_step)
        nfev += 1
    else:
        h = min(first_step, max_step)
    t = t0
    K = np.empty((7, *x.shape))
    n_steps = n_rejected = 0
    error_sum = 0.0
    while t < t_end:
        h_min = 10.0 * abs(np.nextafter(t, math.inf) - t)
        h = max(h, h_min)
        rejected = False
        while True:
            h = min(h, t_end - t)
            K[0] = f
            for s in range(1, 6):
                dx = _weighted(_A_ROWS[s], K[:s])
                K[s] = g(t + _C[s] * h, x + h * dx)
            x_new = x + h * _weighted(_B, K[:6])
            f_new = g(t + h, x_new)
            K[6] = f_new
            nfev += 6
            scale = atol + np.maximum(np.abs(x), np.abs(x_new)) * rtol
            local = h * _weighted(_E, K)
            err = _rms(local / scale)
            if err < 1.0:
                if err == 0.0:
                    factor = _MAX_FACTOR
                else:
                    factor = min(_MAX_FACTOR, _SAFETY * err**_ERR_EXP)
                if rejected:
                    factor = min(1.0, factor)
                break
            if h <= h_min:
                raise RuntimeError(f"dopri5: step size underflow at t = {t}")
            h *= max(_MIN_FACTOR, _SAFETY * err**_ERR_EXP)
            n_rejected += 1
            rejected = True
        t_new = t + h
        error_sum += float(np.abs(local).max()) if local.size else 0.0
        # dense output for the requested times inside (t, t_new], and for on_step
        wanted = k_out < t_out.size and t_out[k_out] <= t_new
        if wanted or on_step is not None:
            C = h * _weighted(_P.T, K)  # (4, *shape)
            while k_out < t_out.size and t_out[k_out] <= t_new:
                theta = (t_out[k_out] - t) / h
                pw = np.array([theta, theta**2, theta**3, theta**4])
                out[k_out] = x + _weighted(pw, C)
                if t_out[k_out] == t_new:
                    out[k_out] = x_new
                k_out += 1
            if on_step is not None:
                on_step(t, t_new, x, x_new, C)
        t, x, f = t_new, x_new, f_new
        n_steps += 1
        h *= factor
        h = min(h, max_step)
    return DopriResult(t_out, out, int(nfev), n_steps, n_rejected, x, f, error_sum)
