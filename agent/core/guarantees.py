"""The thesis's guarantees as code: equilibria, stability, energy, force bound, separation.

What a user can compute *before* flying a swarm (what makes it "verifiable"):

* :func:`equilibria`: the predicted equilibria of a bifurcating steering potential (rings at
  rho = r or r +- sqrt(mu), lines at y = 0 or mu, the cusp's real roots, the Hopf limit cycle
  sqrt(mu), the 1/2/4/8 clusters of Table 4.1, ...), each with the curvatures of U^S there
  (the Hessian in the reduced coordinates the thesis uses) and its stability (Table 3.2).
* :func:`second_order_eigenvalues`, :func:`first_order_eigenvalues`,
  :func:`hopf_eigenvalues`, :func:`com_eigenvalues`: the linearised spectra of Eqs. 3.42,
  3.46, 3.47, 3.60 and 3.14.
* :func:`energy`: the total effective energy E of Eq. 3.52 (non-increasing for sigma > 0).
* :func:`force_bound`: the analytic actuator-force bound of Eqs. 5.9-5.16.
* :func:`x_min_second_order` (5.13), :func:`x_min_first_order` (5.26),
  :func:`turning_radius` (5.24): minimum-separation estimates and their conditions, and
  :func:`x_min_static`, the separation a steady steering push achieves, and
  :func:`x_min_head_on`, 5.13 for two moving agents (two cases that 5.13 omits).
* :func:`zigzag_stiffness`, :func:`zigzag_spacing`: how steep the steering potential must
  be across a ring or a line for agents a given distance apart to stay on it instead of
  buckling into a zig-zag (out of a ring's plane, or within it), which the thesis's
  figures assume without saying so.

Scale separation (Section 3.2.1) is assumed wherever the thesis assumes it: the equilibria
and spectra are of the steering potential alone.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import singledispatch

import numpy as np
from numpy.typing import NDArray

from agent.core.grid import bracketed_root, sup_abs
from agent.core.pairwise import PairParams, pair_energy_swarm
from agent.core.steering import (
    PCO,
    BoundedRing,
    BoundedSphere,
    CuspRing,
    CuspSphere,
    GaussianObstacles,
    Hopf,
    MultiRing,
    PitchforkAxes,
    PitchforkRing,
    PitchforkSphere,
    Quadratic,
    Rotated,
    Steering,
    SteeringTerm,
    Transcritical,
    Walls,
    Zero,
)
from agent.core.steering.radial import Radial
from swarm_protocol.validate import ParameterError, check_nonnegative, check_positive

Array = NDArray[np.float64]

__all__ = [
    "Equilibrium",
    "ForceBound",
    "com_eigenvalues",
    "energy",
    "equilibria",
    "first_order_eigenvalues",
    "force_bound",
    "hopf_eigenvalues",
    "second_order_eigenvalues",
    "steering_force_sup",
    "turning_radius",
    "x_min_first_order",
    "x_min_head_on",
    "x_min_second_order",
    "x_min_static",
    "zigzag_spacing",
    "zigzag_stiffness",
]


@dataclass(frozen=True)
class Equilibrium:
    """One equilibrium set of a steering potential.

    ``kind``: "ring" (location = radius rho [m]), "sphere" (radius |x| [m]), "point"
    (location = (x, y, z) [m]), "line" (a line along x; location = (y, z) [m]), "plane"
    (location = z [m]), "limit_cycle" (radius [m]), "origin".
    ``curvatures``: second derivatives of U^S at the equilibrium in the reduced coordinates
    (ring: (d2U/drho2, d2U/dz2), Eqs. 3.33-3.34; sphere: (d2U/dR2,); point/line: one per
    constrained axis). ``radial``: "minimum", "maximum" or "degenerate" (zero curvature)
    along the first coordinate (Table 3.2's column). ``stable``: a strict local minimum of
    U^S, so Lyapunov stable by the second method; with every curvature > 0 also linearly
    (a degenerate minimum such as the quartic at mu = 0 is stable, not hyperbolic). For the
    Hopf field: the sign of the real parts (Eq. 3.60) and the attracting limit cycle.
    """

    kind: str
    location: float | tuple[float, ...]
    curvatures: tuple[float, ...]
    radial: str
    stable: bool

    @property
    def hessian_class(self) -> str:
        """Eq. 3.32's classification from D = product of the curvatures (2 coordinates)."""
        c = self.curvatures
        if len(c) == 1:
            return "minimum" if c[0] > 0 else "maximum" if c[0] < 0 else "degenerate"
        D = c[0] * c[1]
        if D > 0:
            return "minimum" if c[0] > 0 else "maximum"
        return "saddle" if D < 0 else "degenerate"


def _radial_word(k: float) -> str:
    return "minimum" if k > 0 else "maximum" if k < 0 else "degenerate"


def _real_roots(coeffs: list[float]) -> list[float]:
    """Real roots of a polynomial (highest power first), sorted, repeated roots once."""
    roots = np.roots(coeffs)
    scale = max(1.0, float(np.max(np.abs(roots)))) if roots.size else 1.0
    real = sorted(float(z.real) for z in roots if abs(z.imag) <= 1e-7 * scale)
    out: list[float] = []
    for x in real:
        if not out or abs(x - out[-1]) > 1e-9 * scale:
            out.append(x)
    return out


def _is_min_1d(profile, s: float, k: float) -> bool:
    """Is s a strict local minimum of a 1-D profile with U''(s) = k? A degenerate point
    (k = 0, e.g. the quartic s^4/4 at mu = 0) is decided by the profile on either side."""
    if k != 0.0:
        return k > 0.0
    d = 1e-3 * max(1.0, abs(s))
    u = profile(np.array([s - d, s, s + d]))
    return bool(u[0] > u[1] and u[2] > u[1])


def _radial_set(term: Radial, roots_s: list[float]) -> list[Equilibrium]:
    """Equilibrium radii R = r + s >= 0 of a radial potential, with their curvatures.

    A ring's plane term with zero curvature (Cz = 0: a planar vehicle) leaves z neutral and
    is left out. When the potential falls towards the axis (dU/ds > 0 at rho = 0, possible
    when r < sqrt(mu)), the axis / centre attracts: it is listed as radius 0 ("cone": the
    potential has a kink there, so no curvature), as Fig. 4.15's inner agents show.
    """
    out = []
    kz = float(term.d2plane(np.array([0.0]))[0]) if term.geometry == "ring" else None
    for s in roots_s:
        R = term.r + s
        if R < 0.0 or (R == 0.0 and term.r > 0.0):
            continue  # not a radius (the origin is a cone point, see below)
        k = float(term.d2profile(np.array([s]))[0])
        stable = _is_min_1d(term.profile, s, k)
        curv: tuple[float, ...] = (k,) if not kz else (k, kz)
        if kz is not None and kz < 0:
            stable = False
        out.append(Equilibrium(term.geometry, float(R), curv, _radial_word(k), stable))
    if term.r > 0.0 and float(term.dprofile(np.array([-term.r]))[0]) > 0.0:
        curv = (math.inf,) if not kz else (math.inf, kz)
        out.insert(0, Equilibrium(term.geometry, 0.0, curv, "cone", kz is None or kz >= 0))
    return out


@singledispatch
def equilibria(term: SteeringTerm) -> list[Equilibrium]:
    """The predicted equilibria of a steering term (see :class:`Equilibrium`)."""
    raise ParameterError("steering", f"no equilibrium analysis for {type(term).__name__}")


@equilibria.register
def _(term: PitchforkRing) -> list[Equilibrium]:
    # d/ds(-mu/2 s^2 + s^4/4) = s (s^2 - mu) = 0: s = 0, and +-sqrt(mu) for mu > 0 (3.30)
    roots = [0.0] if term.mu <= 0 else [-math.sqrt(term.mu), 0.0, math.sqrt(term.mu)]
    return _radial_set(term, roots)


equilibria.register(PitchforkSphere, equilibria.registry[PitchforkRing])


@equilibria.register
def _(term: CuspRing) -> list[Equilibrium]:
    # s^3 + mu1 s + mu2 = 0 (Eq. 2.31)
    return _radial_set(term, _real_roots([1.0, 0.0, term.mu1, term.mu2]))


equilibria.register(CuspSphere, equilibria.registry[CuspRing])


def _bounded_roots(term: BoundedRing) -> list[float]:
    """Roots of dU/ds for the bounded potential: 0 and, for mu > 0, +-s* (odd function)."""
    g = term.dprofile
    S = max(term.r, 10.0 * math.sqrt(term.Le)) + 10.0
    grid = np.linspace(0.0, S, 40001)[1:]
    v = g(grid)
    pos = [bracketed_root(g, grid[i], grid[i + 1])
           for i in np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)[0]]
    return sorted([-s for s in pos] + [0.0] + pos)


@equilibria.register
def _(term: BoundedRing) -> list[Equilibrium]:
    return _radial_set(term, _bounded_roots(term))


equilibria.register(BoundedSphere, equilibria.registry[BoundedRing])


@equilibria.register
def _(term: MultiRing, extent: float | None = None) -> list[Equilibrium]:
    """Rings at rho = k pi / eta (every other one a minimum), up to ``extent`` [m]."""
    extent = 10.0 * 2.0 * math.pi / term.eta if extent is None else extent
    out = []
    for k in range(1, int(extent * term.eta / math.pi) + 1):
        rho = k * math.pi / term.eta
        out.extend(_radial_set(term, [rho]))
    return out


@equilibria.register
def _(term: PitchforkAxes) -> list[Equilibrium]:
    """Products of the per-axis roots (0, and +-sqrt(mu_k) when mu_k > 0): Table 4.1/4.2."""
    axes = [(i, m) for i, m in enumerate((term.mu_x, term.mu_y, term.mu_z)) if m is not None]
    per_axis = []
    for _, mu in axes:
        per_axis.append([0.0] if mu <= 0 else [-math.sqrt(mu), 0.0, math.sqrt(mu)])
    out = []
    for combo in itertools.product(*per_axis):
        curv = tuple(3.0 * c * c - mu for c, (_, mu) in zip(combo, axes, strict=True))
        stable = all(
            _is_min_1d(lambda q, mu=mu: 0.25 * q**4 - 0.5 * mu * q * q, c, k)
            for c, k, (_, mu) in zip(combo, curv, axes, strict=True)
        )
        if len(axes) == 3:
            kind, loc = "point", tuple(combo)
        else:  # x free: lines along x at (y, z)
            kind, loc = "line", tuple(combo)
        if not axes:  # no axis has a potential: nothing is an equilibrium of note
            return []
        out.append(Equilibrium(kind, loc, curv, _radial_word(curv[0]), stable))
    return out


@equilibria.register
def _(term: Transcritical) -> list[Equilibrium]:
    """Lines along x at y = 0 and y = mu (one line if mu = 0); d2U/dy2 = 2y - mu (Fig. 2.13)."""
    ys = [0.0] if term.mu == 0 else sorted({0.0, float(term.mu)})
    out = []
    for y in ys:
        curv = (2.0 * y - term.mu, term.alpha)
        out.append(Equilibrium("line", (y, 0.0), curv, _radial_word(curv[0]),
                               all(k > 0 for k in curv)))
    return out


@equilibria.register
def _(term: Hopf) -> list[Equilibrium]:
    """Origin (eigenvalues -alpha, mu +- i, Eq. 3.60) and, for mu > 0, the limit cycle
    rho = sqrt(mu) in z = 0 (Eq. 3.63), which attracts (L' < 0 outside, > 0 inside)."""
    out = [Equilibrium("origin", (0.0, 0.0, 0.0), (-term.mu, term.alpha),
                       _radial_word(-term.mu), term.mu < 0)]
    if term.mu > 0:
        # radial dynamics rho' = rho (mu - rho^2): slope -2 mu at rho = sqrt(mu)
        out.append(Equilibrium("limit_cycle", math.sqrt(term.mu), (2.0 * term.mu, term.alpha),
                               "minimum", True))
    return out


@equilibria.register
def _(term: Quadratic) -> list[Equilibrium]:
    """A point (4.1), a line along x (4.2) or the x-y plane (4.3); a tracking attractor
    (3.15, xi or zeta != 0) moves, so it has no static equilibrium (an empty list)."""
    if term.xi or term.zeta:
        return []
    on = tuple(w > 0 for w in term.weights)
    kind = {(True, True, True): "point", (False, True, True): "line",
            (False, False, True): "plane"}.get(on)
    if kind is None:
        return []
    k = tuple(term.alpha * w for w in term.weights if w > 0)
    return [Equilibrium(kind, (0.0, 0.0, 0.0), k, "minimum", True)]


@equilibria.register
def _(term: PCO) -> list[Equilibrium]:
    """Those of its bounded ring, in the PCO's frame (y, z, x - rho_c/2)."""
    return equilibria(term.ring)


@equilibria.register
def _(term: Rotated) -> list[Equilibrium]:
    """Those of the pattern, in the pattern's own frame (x' = DCM x)."""
    return equilibria(term.term)


@equilibria.register
def _(term: Steering) -> list[Equilibrium]:
    """Those of the first pattern term (walls and obstacles only confine or deflect)."""
    for t in term.terms:
        if not isinstance(t, Walls | GaussianObstacles | Zero):
            return equilibria(t)
    return []


# --------------------------------------------------------------------------------------
# linear stability


def second_order_eigenvalues(curvatures, m: float, sigma: float) -> NDArray[np.complex128]:
    """Roots of m lambda^2 + sigma lambda + k = 0 for each curvature k [U/m^2], (2 K,).

    For unit mass these are Eqs. 3.42, 3.46 and 3.47: 1/2(-sigma +- sqrt(sigma^2 - 4k)).
    """
    check_positive("m", m)
    check_nonnegative("sigma", sigma)
    out = []
    for k in curvatures:
        disc = np.sqrt(complex(sigma * sigma - 4.0 * m * k))
        out += [(-sigma + disc) / (2.0 * m), (-sigma - disc) / (2.0 * m)]
    return np.array(out)


def first_order_eigenvalues(curvatures) -> Array:
    """Eigenvalues -k of the first-order law x' = -grad U at the equilibrium (Eq. 3.3)."""
    return -np.asarray(curvatures, dtype=np.float64)


def hopf_eigenvalues(mu: float, alpha: float) -> NDArray[np.complex128]:
    """Eq. 3.60: -alpha, mu + i, mu - i (the Jacobian 3.59 at the origin)."""
    return np.array([-alpha, mu + 1j, mu - 1j])


def com_eigenvalues(m: float, sigma: float, alpha: float) -> NDArray[np.complex128]:
    """Centre of mass, Eq. 3.14: lambda = (-sigma +- sqrt(sigma^2 - 4 alpha m)) / 2m."""
    return second_order_eigenvalues([alpha], m, sigma)


# --------------------------------------------------------------------------------------
# energy


def energy(
    t: float,
    pos: Array,
    vel: Array,
    m: float,
    steering: SteeringTerm,
    pair: PairParams,
    neighbours=None,
    pair_part: float | None = None,
) -> float:
    """Total effective energy, Eq. 3.52 [J]:
    E = 1/2 sum m v^2 + sum U^S(x_i) + 1/2 sum_i sum_{j != i} U^R(x_ij) (within Zr).
    ``pair_part``: the last term where it is known (the continuous law's pass computes it).

    dE/dt = -sigma sum v^2 <= 0 for a second-order swarm with a time-independent gradient
    steering field; a sensing radius adds a jump of Cr exp(-Zr/Lr) when a pair crosses it.
    """
    pos = np.asarray(pos, dtype=np.float64)
    vel = np.asarray(vel, dtype=np.float64)
    kinetic = 0.5 * m * float(np.einsum("ij,ij->", vel, vel))
    if pair_part is None:
        pair_part = pair_energy_swarm(pos, pair, neighbours)
    return kinetic + float(steering.potential(t, pos).sum()) + pair_part


# --------------------------------------------------------------------------------------
# force bound


@singledispatch
def steering_force_sup(term: SteeringTerm) -> float:
    """sup over space of |grad U^S| (inf where the potential is unbounded, e.g. Eq. 3.29)."""
    return math.inf


@steering_force_sup.register
def _(term: Zero) -> float:
    return 0.0


@steering_force_sup.register(BoundedRing)
@steering_force_sup.register(BoundedSphere)
def _(term: BoundedRing | BoundedSphere) -> float:
    """Eq. 5.9: sqrt(sup|dU/drho|^2 + sup|dU/dz|^2), with sup|dU/dz| = Cz (Eq. 5.7).

    sup over rho >= 0 (s >= -r) of |Ch s/sqrt(s^2+1) - 2 mu Ce s/Le exp(-s^2/Le)|: Ch (the
    hyperbolic asymptote, Eq. 5.7) unless the exponential term dominates somewhere
    (Fig. 5.6), where it is found numerically.
    """
    S = max(term.r, 10.0 * math.sqrt(term.Le)) + 10.0
    sup_rho = max(term.Ch, sup_abs(term.dprofile, -term.r, S))
    cz = term.Cz if isinstance(term, BoundedRing) else 0.0
    return math.hypot(sup_rho, cz)


@steering_force_sup.register
def _(term: Walls) -> float:
    # each ridge: max of 2 Ac/Lc d exp(-d^2/Lc) = Ac sqrt(2/Lc) e^-1/2, two per axis
    n = sum(1 for k in "xyz" if getattr(term, k) is not None)
    per = term.Ac * math.sqrt(2.0 / term.Lc) * math.exp(-0.5)
    return math.sqrt(n) * 2.0 * per


@steering_force_sup.register
def _(term: GaussianObstacles) -> float:
    return float(np.sum(term.C_ob * np.sqrt(2.0 / term.L_ob) * math.exp(-0.5)))


@steering_force_sup.register
def _(term: Rotated) -> float:
    return steering_force_sup(term.term)


@steering_force_sup.register
def _(term: PCO) -> float:
    """Eq. 6.39: sqrt(Cx^2 + Ch^2) when the hyperbolic terms dominate (else numerically)."""
    return steering_force_sup(term.ring)


@steering_force_sup.register
def _(term: Steering) -> float:
    return float(sum(steering_force_sup(t) for t in term.terms))  # triangle inequality


@dataclass(frozen=True)
class ForceBound:
    """The parts of Eq. 5.15/5.16 [N]: steering (5.9), repulsion (5.10), damping (5.14)."""

    steering: float
    repulsion: float
    damping: float

    @property
    def total(self) -> float:
        return self.steering + self.repulsion + self.damping


def force_bound(
    steering: SteeringTerm, pair: PairParams, sigma: float, V_m: float, x_min: float
) -> ForceBound:
    """Analytic bound on |u_i| (Eq. 5.16): sup|grad U^S| + (Cr/Lr) e^(-x_min/Lr) + sigma V_m.

    ``V_m`` the agents' largest speed [m/s]; ``x_min`` the closest approach [m] (Eq. 5.13).
    The repulsion term is that of the nearest neighbour, as in Eq. 5.10; a Morse
    attraction adds at most Ca/La.
    """
    check_nonnegative("sigma", sigma)
    check_nonnegative("V_m", V_m)
    rep = pair.Cr / pair.Lr * math.exp(-max(x_min, 0.0) / pair.Lr) + abs(pair.Ca) / pair.La
    return ForceBound(steering_force_sup(steering), rep, sigma * V_m)


# --------------------------------------------------------------------------------------
# separation


def x_min_second_order(Cr: float, Lr: float, m: float, V_m: float) -> float:
    """Eq. 5.13: X_min = Lr ln(2 Cr / (m V_m^2)) [m]; positive (collision avoided) iff
    2 Cr > m V_m^2. Returns -inf when Cr = 0 (no repulsion, nothing assured)."""
    check_nonnegative("Cr", Cr)
    check_positive("Lr", Lr)
    check_positive("m", m)
    check_positive("V_m", V_m)
    return Lr * math.log(2.0 * Cr / (m * V_m * V_m)) if Cr > 0 else -math.inf


def x_min_head_on(Cr: float, Lr: float, m: float, V_m: float) -> float:
    """Eq. 5.11-5.13 for two agents closing head-on, each at V_m: the relative motion has
    reduced mass m/2 and speed 2 V_m, so X = Lr ln(Cr / (m V_m^2)) [m].

    Eq. 5.13 assumes one agent meets a stationary one; in a swarm both move, and the
    closest approach can be Lr ln 2 nearer (Table 5.1's agents: 2.3 m, not 3 m).
    """
    check_nonnegative("Cr", Cr)
    check_positive("Lr", Lr)
    check_positive("m", m)
    check_positive("V_m", V_m)
    return Lr * math.log(Cr / (m * V_m * V_m)) if Cr > 0 else -math.inf


def x_min_first_order(Cr: float, Lr: float, V_max: float) -> float:
    """Eq. 5.26: X_min = Lr ln(Cr / (V_max Lr)) [m] (a first-order agent at V_max meeting
    repulsion only); it must exceed 2 R_turning (Section 5.4)."""
    check_nonnegative("Cr", Cr)
    check_positive("Lr", Lr)
    check_positive("V_max", V_max)
    return Lr * math.log(Cr / (V_max * Lr)) if Cr > 0 else -math.inf


def x_min_static(Cr: float, Lr: float, F: float) -> float:
    """Where a steady push F [N, or m/s for a first-order law] towards a neighbour is held
    by the repulsion alone: (Cr/Lr) exp(-d/Lr) = F, so d = Lr ln(Cr / (Lr F)) [m].

    Eq. 5.13 counts only the kinetic energy of an approach; the steering potential can press
    two agents closer (e.g. Table 5.1's double ring, Ch = 0.1 N: 2.3 m against 5.13's 3 m).
    The smaller of the two is the closer estimate of the closest approach.
    """
    check_nonnegative("Cr", Cr)
    check_positive("Lr", Lr)
    if math.isnan(F) or F < 0:
        raise ParameterError("F", f"must be >= 0, got {F!r}")
    if Cr == 0 or math.isinf(F):
        return -math.inf  # nothing holds an unbounded push
    return math.inf if F == 0 else Lr * math.log(Cr / (Lr * F))


def turning_radius(V_max: float, psidot_max: float) -> float:
    """Eq. 5.24: R_turning = V_max / psidot_max [m] (psidot_max in rad/s)."""
    check_positive("V_max", V_max)
    check_positive("psidot_max", psidot_max)
    return V_max / psidot_max


def zigzag_stiffness(Cr: float, Lr: float, s: float, Zr: float = math.inf) -> float:
    """The stiffness k* below which agents s [m] apart in a row buckle into a zig-zag
    across it: k* = 4 (Cr/Lr) sum over odd k (ks <= Zr) of e^(-ks/Lr) / (ks) [N/m for a
    second-order law, 1/s for a first-order one].

    k is the steering potential's curvature across the row: for a ring, alpha out of its
    plane (Eq. 3.34) and d^2 U^S / d rho^2 within it (Eq. 3.33: -mu at the ring of mu < 0,
    2 mu at either ring of mu > 0; 2 mu too for the Hopf limit cycle, Eq. 3.53); for the
    line of Eq. 4.2, alpha. Agents in a straight row alternately displaced by +-z across
    it: a pair k places apart, k odd, draws 2z apart, which lowers its repulsion (Eq.
    2.26) by (Cr/Lr) e^(-ks/Lr) 2 z^2 / (ks); pairs with k even do not move. The straight
    row is the equilibrium while k > k*, and the zig-zag grows when k < k* (the Hessian's
    zig-zag eigenvalue changes sign, for first- and second-order laws alike); a ring
    buckles in whichever direction is the softer. A ring of radius R counts as a row
    while R is large against Lr and s (its chords are then its arcs). The sum over every
    odd k is atanh(e^(-s/Lr)); a sensing radius Z_r cuts it at k s = Z_r.
    """
    check_nonnegative("Cr", Cr)
    check_positive("Lr", Lr)
    check_positive("s", s)
    if math.isnan(Zr) or Zr <= 0:
        raise ParameterError("Zr", f"must be > 0, got {Zr!r}")
    a = s / Lr
    if Zr / s < 1.0:
        return 0.0
    if Zr / s <= 100_001:  # the pairs within Z_r, one by one
        last = int(Zr / s)
        total = math.fsum(math.exp(-k * a) / k for k in range(1, last + 1, 2))
    else:  # all of them, less the tail beyond Z_r (an integral: e^(-ka)/k varies slowly)
        total = 0.5 * math.log1p(2.0 / math.expm1(a))  # atanh(e^-a)
        if math.isfinite(Zr):
            from scipy import special  # as in _bounded_roots

            total -= 0.5 * float(special.exp1(a * (int(Zr / s) + 1)))
    return 4.0 * (Cr / (Lr * s)) * total


def zigzag_spacing(Cr: float, Lr: float, k: float, Zr: float = math.inf) -> float:
    """The spacing s* [m] below which a row or ring of agents held across it by a stiffness
    k (see :func:`zigzag_stiffness`) buckles into a zig-zag: the root of
    ``zigzag_stiffness(Cr, Lr, s, Zr) = k``, which falls as s grows (0 when nothing
    repels). Chapter 4's constants (Cr = 1, Lr = 0.5): 1.03 m at k = 1, 0.55 m at k = 5."""
    check_nonnegative("Cr", Cr)
    check_positive("Lr", Lr)
    check_positive("k", k)
    if Cr == 0:
        return 0.0
    lo, hi = 0.0, Lr
    while zigzag_stiffness(Cr, Lr, hi, Zr) > k:
        lo, hi = hi, 2.0 * hi
    while hi - lo > 1e-12 * hi:  # bisection (the stiffness steps down at each k s = Z_r)
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if zigzag_stiffness(Cr, Lr, mid, Zr) > k else (lo, mid)
    return hi
