"""Steering potentials: analytic gradients against finite differences, and bad parameters.

Tolerance: the 5-point central difference of U agrees with -force to 1e-6 relative to
max(|grad U|, 1) over hypothesis-generated positions, including the origin and the z axis
(rho = 0) where the radial direction is undefined and the gradient is taken as zero.
"""

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agent.core.steering import (
    STEERING_KINDS,
    BoundedRing,
    BoundedSphere,
    CuspRing,
    CuspSphere,
    GaussianObstacles,
    Grid,
    Hopf,
    MultiRing,
    PitchforkAxes,
    PitchforkRing,
    PitchforkSphere,
    Quadratic,
    Rotated,
    Steering,
    Transcritical,
    Walls,
    Zero,
    dcm,
    force_at,
    make_steering,
)
from swarm_protocol.validate import ParameterError
from tests.fd import gradient_fd, jacobian_fd

REL = 1e-6
finite = st.floats(-10.0, 10.0, allow_nan=False)
positive = st.floats(0.2, 5.0)

# every term, with thesis-like parameters drawn by hypothesis
terms = st.one_of(
    st.builds(PitchforkRing, mu=finite, r=st.floats(0.0, 10.0), alpha=positive),
    st.builds(PitchforkSphere, mu=finite, r=st.floats(0.0, 10.0)),
    st.builds(CuspRing, mu1=finite, mu2=finite, r=st.floats(0.0, 5.0), alpha=positive),
    st.builds(CuspSphere, mu1=finite, mu2=finite, r=st.floats(0.0, 5.0)),
    st.builds(BoundedRing, Ch=positive, r=st.floats(0.0, 25.0), Cz=positive, mu=finite,
              Ce=positive, Le=positive),
    st.builds(BoundedSphere, Ch=positive, r=st.floats(0.0, 25.0), mu=finite, Ce=positive,
              Le=positive),
    st.builds(MultiRing, Am=finite, eta=st.floats(0.5, 10.0), alpha=positive),
    st.builds(Quadratic, alpha=positive, weights=st.tuples(*[st.floats(0.0, 2.0)] * 3),
              xi=finite, zeta=finite, omega=positive),
    st.builds(PitchforkAxes, mu_x=st.none() | finite, mu_y=st.none() | finite,
              mu_z=st.none() | finite),
    st.builds(Transcritical, mu=finite, alpha=positive),
    st.builds(Grid, Ax=finite, Ay=finite, Mx=st.floats(0.5, 10.0), My=st.floats(0.5, 10.0)),
    st.builds(Walls, Ac=st.floats(0.0, 50.0), Lc=st.floats(0.05, 2.0),
              x=st.just((-6.0, 6.0)), y=st.none() | st.just((-1.5, 1.5))),
    st.builds(GaussianObstacles, centres=st.just([[1.0, 2.0, 0.0], [-3.0, 0.5, 1.0]]),
              C_ob=st.floats(0.0, 5.0), L_ob=st.floats(0.17, 3.0)),
    st.builds(Zero),
)
positions = arrays(np.float64, (4, 3), elements=st.floats(-12.0, 12.0))
times = st.floats(0.0, 100.0)


def _kink_radius(term, x):
    """Distance of each row from the term's non-smooth set (the axis or the centre)."""
    if isinstance(term, Rotated):
        return _kink_radius(term.term, x @ term.matrix.T)
    if isinstance(term, Steering):
        return np.min([_kink_radius(t, x) for t in term.terms], axis=0)
    geometry = getattr(term, "geometry", None)
    if geometry == "ring":
        return np.hypot(x[:, 0], x[:, 1])
    if geometry == "sphere":
        return np.hypot(np.hypot(x[:, 0], x[:, 1]), x[:, 2])  # as the code: no underflow
    return np.full(x.shape[0], np.inf)


def _check_gradient(term, t, x):
    rk = _kink_radius(term, x)
    # the stencil (steps up to 2h, h = 1e-4 max(1, |x|)) must not come near the kink, where
    # the derivatives grow like 1/rho^n: exactly on it, or 100 steps clear (error ~1e-8)
    h = 1e-4 * np.maximum(1.0, np.abs(x).max(axis=1))
    assume(np.all((rk == 0.0) | (rk > 100 * h)))
    f = term.force(t, x)
    assert f.shape == x.shape
    assert np.all(np.isfinite(f)), "force is not finite"
    assert np.all(np.isfinite(term.potential(t, x)))
    g_fd = gradient_fd(lambda y: term.potential(t, y), x)
    scale = np.maximum(np.abs(f).max(axis=1), 1.0)[:, None]
    assert np.all(np.abs(-f - g_fd) <= REL * scale), (term, x, -f, g_fd)


@given(terms, times, positions)
def test_gradient_matches_finite_difference(term, t, x):
    _check_gradient(term, t, x)


@given(terms, times, st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), positions)
def test_rotated_gradient_matches_finite_difference(term, t, phi, theta, x):
    _check_gradient(Rotated(term, phi, theta), t, x)


@given(st.lists(terms, min_size=1, max_size=3), times, positions)
def test_sum_of_terms_gradient(ts, t, x):
    _check_gradient(Steering(tuple(ts)), t, x)


ORIGIN_AND_AXES = np.array(
    [[0.0, 0.0, 0.0], [0.0, 0.0, 3.0], [0.0, 0.0, -7.5], [2.0, 0.0, 0.0], [0.0, -4.0, 1.0]]
)


@given(terms, times)
def test_origin_and_axes_no_nan_and_symmetric_gradient(term, t):
    """rho = 0 and |x| = 0: finite everywhere; where the radial direction is undefined the
    gradient is zero, which is the central difference there (the potential is symmetric)."""
    x = ORIGIN_AND_AXES
    f = term.force(t, x)
    assert np.all(np.isfinite(f))
    assert np.all(np.isfinite(term.potential(t, x)))
    g_fd = gradient_fd(lambda y: term.potential(t, y), x)
    scale = np.maximum(np.abs(f).max(axis=1), 1.0)[:, None]
    rk = _kink_radius(term, x)
    on = rk == 0.0
    assert np.all(np.abs(-f[on] - g_fd[on]) <= REL * scale[on])


def test_dcm_is_the_product_of_eq_4_13_and_4_14_and_orthogonal():
    phi, theta = math.radians(45), math.radians(45)
    C = dcm(phi, theta)
    np.testing.assert_allclose(C @ C.T, np.eye(3), atol=1e-15)
    # rows 1 and 3 as printed in Eq. 4.15; row 2 with cos(phi) at (2,2) (see dcm's note)
    c, s = math.cos, math.sin
    np.testing.assert_allclose(C[0], [c(theta), 0, -s(theta)], atol=1e-15)
    np.testing.assert_allclose(C[1], [s(phi) * s(theta), c(phi), s(phi) * c(theta)], atol=1e-15)
    np.testing.assert_allclose(C[2], [c(phi) * s(theta), -s(phi), c(phi) * c(theta)], atol=1e-15)


def test_rotated_ring_lies_in_the_rotated_plane():
    """Fig. 4.27: a ring oriented phi = theta = 45 deg: the force vanishes on the ring
    x = DCM^T (r cos a, r sin a, 0)."""
    ring = PitchforkRing(mu=-5, r=3, alpha=1)
    rot = Rotated(ring, math.radians(45), math.radians(45))
    a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    local = np.column_stack([3 * np.cos(a), 3 * np.sin(a), np.zeros_like(a)])
    x = local @ rot.matrix  # = (DCM^T local^T)^T
    np.testing.assert_allclose(rot.force(0.0, x), 0.0, atol=1e-12)
    assert np.abs(x[:, 2]).max() > 1.0  # the ring really left the x-y plane


def test_hopf_field_is_eq_3_53_and_its_jacobian_is_eq_3_59():
    h = Hopf(mu=2.0, alpha=3.0)
    x = np.array([[0.3, -1.2, 0.7]])
    X, Y, Z = x[0]
    r2 = X * X + Y * Y
    np.testing.assert_allclose(
        h.force(0.0, x)[0], [2 * X + Y - X * r2, -X + 2 * Y - Y * r2, -3 * Z], rtol=1e-15
    )
    J = jacobian_fd(lambda v: h.force(0.0, v[None])[0], np.zeros(3))
    np.testing.assert_allclose(J, [[2, 1, 0], [-1, 2, 0], [0, 0, -3]], atol=1e-9)
    assert not h.is_gradient


def test_pitchfork_axes_sign_follows_table_4_1():
    """mu > 0 on an axis splits it (two attractors +-sqrt(mu)); mu < 0 leaves one at 0."""
    p = PitchforkAxes(mu_x=5.0, mu_y=-5.0, mu_z=-5.0)
    pts = np.array([[math.sqrt(5), 0, 0], [-math.sqrt(5), 0, 0]])
    np.testing.assert_allclose(p.force(0.0, pts), 0.0, atol=1e-12)
    # the origin is a maximum along x: a small push in +x is pushed further out
    assert p.force(0.0, np.array([[0.01, 0, 0]]))[0, 0] > 0


# ---------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("kind", "params", "key"),
    [
        ("pitchfork_ring", {"mu": float("nan"), "r": 1.0}, "mu"),
        ("pitchfork_ring", {"mu": -1.0, "r": -2.0}, "r"),
        ("bounded_ring", {"Ch": 1.0, "r": 5.0, "Cz": 1.0, "Le": -1.0}, "Le"),
        ("bounded_ring", {"Ch": 1.0, "r": 5.0, "Cz": 1.0, "Le": 0.0}, "Le"),
        ("multi_ring", {"Am": 1.0, "eta": float("inf")}, "eta"),
        ("point", {"alpha": "one"}, "alpha"),
        ("pitchfork_ring", {"mu": -1.0, "r": 1.0, "alhpa": 1.0}, "alhpa"),
        ("pitchfork_ring", {"mu": -1.0}, "r"),
        ("line", {"alpha": 1.0, "weights": (1, 1, 1)}, "weights"),
        ("rign", {"mu": -1.0, "r": 1.0}, "kind"),
        ("grid", {"Ax": 1, "Ay": 1, "Mx": -10, "My": 10}, "Mx"),
        # a ring's parameter on a sphere does nothing: refused, never ignored
        ("pitchfork_sphere", {"mu": -5.0, "r": 5.0, "alpha": 5.0}, "alpha"),
        ("cusp_sphere", {"mu1": -1.0, "mu2": 0.0, "r": 2.0, "alpha": 1.0}, "alpha"),
        ("bounded_sphere", {"Ch": 1.0, "r": 5.0, "Cz": 1.0}, "Cz"),
    ],
)
def test_bad_parameter_names_the_parameter(kind, params, key):
    with pytest.raises(ParameterError) as err:
        make_steering(kind, **params)
    assert err.value.key == key
    assert str(err.value).startswith(f"{key}: ")


def test_unknown_kind_lists_the_known_ones():
    with pytest.raises(ParameterError, match="known: .*pitchfork_ring"):
        make_steering("pitchfork_rnig", mu=1, r=1)


def test_walls_and_obstacles_reject_bad_geometry():
    with pytest.raises(ParameterError, match="^x: "):
        Walls(Ac=50, Lc=0.05, x=(6.0, -6.0))
    with pytest.raises(ParameterError, match=r"^L_ob\[1\]: "):
        GaussianObstacles(centres=[[0, 0, 0], [1, 1, 1]], C_ob=1.0, L_ob=[1.0, -1.0])
    with pytest.raises(ParameterError, match="^centres: "):
        GaussianObstacles(centres=[[0, np.nan, 0]], C_ob=1.0, L_ob=1.0)


def test_every_registered_kind_builds_from_thesis_parameters():
    examples = {
        "none": {},
        "point": {"alpha": 1.0},
        "line": {"alpha": 1.0},
        "plane": {"alpha": 1.0},
        "track": {"alpha": 10.0, "xi": 2.0, "zeta": 2.0},
        "pitchfork_clusters": {"mu_x": 5, "mu_y": 5, "mu_z": 5},
        "pitchfork_lines": {"mu_y": 5, "mu_z": -5},
        "pitchfork_ring": {"mu": -5, "r": 10},
        "pitchfork_sphere": {"mu": 2, "r": 5},
        "transcritical_line": {"mu": 8},
        "cusp_ring": {"mu1": -1, "mu2": 0, "r": 2},
        "cusp_sphere": {"mu1": -1, "mu2": 0, "r": 2},
        "bounded_ring": {"Ch": 0.1, "r": 8, "Cz": 0.05, "mu": 4, "Ce": 0.1, "Le": 5},
        "bounded_sphere": {"Ch": 0.1, "r": 8, "mu": 4, "Ce": 0.1, "Le": 5},
        "multi_ring": {"Am": 1, "eta": 10},
        "grid": {"Ax": -1, "Ay": 1, "Mx": 10, "My": 10},
        "hopf": {"mu": 5},
        "pco": {"Ch": 0.3, "Cx": 0.3, "rho_c": 5.0},
    }
    assert set(examples) == set(STEERING_KINDS)
    x = np.random.default_rng(0).normal(size=(7, 3))
    for kind, params in examples.items():
        term = make_steering(kind, **params)
        assert term.force(0.0, x).shape == (7, 3)


@given(st.one_of(terms, st.builds(Hopf, mu=finite, alpha=positive),
                 st.lists(terms, min_size=1, max_size=3).map(Steering)), times, positions)
def test_force_at_one_position_is_its_row_of_force_bit_for_bit(term, t, x):
    """An agent process evaluates its own row on floats (force_at); it must be the batch
    simulator's row exactly (the distributed run equals `swarm sim`)."""
    rows = term.force(t, x).tolist()
    for p, row in zip(x.tolist(), rows, strict=True):
        got = force_at(term, t, p)
        assert all(type(v) is float for v in got)
        assert list(got) == row, (term, p)


def test_force_at_on_the_axis_and_at_the_centre_is_its_row():
    for term in (PitchforkRing(mu=1.0, r=2.0), BoundedSphere(Ch=1.0, r=2.0, mu=1.0, Ce=1.0),
                 CuspRing(mu1=-1.0, mu2=0.5, r=1.0), Hopf(mu=2.0)):
        for p in ((0.0, 0.0, 0.0), (0.0, 0.0, -1.5), (-0.0, 0.0, 1.0)):
            row = term.force(0.0, np.array([p])).tolist()[0]
            assert [math.copysign(1.0, v) for v in force_at(term, 0.0, p)] == \
                [math.copysign(1.0, v) for v in row]
            assert list(force_at(term, 0.0, p)) == row
