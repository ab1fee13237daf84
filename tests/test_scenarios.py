"""Every chapter 3-5 scenario runs and reproduces its published outcome.

Each test names the figure or table and states its tolerance. Runs are full length (the
longest, Table 5.1, is 3,000 s of sim time in about 7 s) and cached for the session, so a
scenario checked in several ways runs once. "Printed to 0.1" means the thesis gives the
value to one decimal: the tolerance is then 0.05 m plus whatever the stated physics adds.
"""

import functools
import math
from pathlib import Path

import numpy as np
import pytest

import scenarios
from engine.run import run_scenario
from swarm.loader import list_scenarios, load_scenario
from tests.shapes import angular_gaps, cluster

ALL = [p.stem for p in list_scenarios(scenarios.folder())]


@functools.cache
def run(name):
    return run_scenario(load_scenario(scenarios.folder() / f"{name}.toml"))


def stage(name, i):
    return run(name).stages[i]


def groups(name, i):
    return stage(name, i)["pattern"]["groups"]


def radii(g):
    return sorted(x["mean_radius"] for x in g)


def at(name, t):
    """(positions, ids) of the sample at time t."""
    r = run(name)
    k = int(np.argmin(np.abs(np.asarray(r.t) - t)))
    assert abs(r.t[k] - t) < 1e-6, (r.t[k], t)
    return r.positions[k], r.ids[k]


def test_every_scenario_file_is_checked():
    """Each shipped scenario has a check of its published outcome in a test module."""
    source = "".join(p.read_text() for p in Path(__file__).parent.glob("test_*.py"))
    assert len(ALL) >= 35
    missing = [n for n in ALL if f'"{n}"' not in source]
    assert not missing, f"scenarios without a check: {missing}"


@pytest.mark.parametrize("name", ALL)
def test_runs_and_keeps_its_own_guarantees(name):
    """Every scenario: finite states; the simulated largest command never exceeds the
    stage's analytic bound (Eq. 5.16) where that bound is finite; E(t) never rose where the
    thesis says it must not (Eqs. 3.7, 3.52, 4.20)."""
    r = run(name)
    assert all(np.all(np.isfinite(p)) for p in r.positions)
    for s in r.stages:
        if s["force_bound"] is not None and math.isfinite(s["force_bound"]):
            assert s["max_control_force"] <= s["force_bound"] * (1 + 1e-9), s
        assert s["energy_nonincreasing"] in (None, True), s


# ------------------------------------------------------------------------------ chapter 3


def test_fig3_3_com_spirals_to_the_origin():
    """Fig. 3.4 / Eq. 3.14: R_c decays like e^{-0.5 t}: |R_c| < 1e-3 m at 30 s (from 5 m)."""
    p, _ = at("fig3_3_com_cluster", 30.0)
    assert np.linalg.norm(p.mean(0)) < 1e-3
    p0, _ = at("fig3_3_com_cluster", 0.0)
    assert np.linalg.norm(p0.mean(0)) > 3.0


@pytest.mark.parametrize(("name", "xi", "zeta"),
                         [("fig3_6_com_circle", 2.0, 2.0), ("fig3_7_com_ellipse", 4.0, 2.0)])
def test_fig3_6_fig3_7_com_tracks_the_path(name, xi, zeta):
    """Figs. 3.6, 3.7 (Table 3.1): after the transient (t >= 15 s, e^-15), the centre of
    mass follows m R'' + sigma R' + alpha R = alpha c(t), c = (xi sin t, zeta cos t), whose
    steady state is H(i) c with H = alpha / (alpha - m + i sigma): within 0.02 m (the
    control is sampled every 10 ms)."""
    H = 10.0 / complex(10.0 - 1.0, 2.0)
    r = run(name)
    for t, p in zip(r.t, r.positions, strict=True):
        if t < 15.0:
            continue
        want = np.array([xi * abs(H) * math.sin(t + np.angle(H)),
                         zeta * abs(H) * math.cos(t + np.angle(H))])
        assert np.linalg.norm(p.mean(0)[:2] - want) < 0.02, (t, p.mean(0), want)


# ------------------------------------------------------------------- Section 4.1.1 attractors


def test_fig4_1_ball():
    """Fig. 4.1: a ball about the origin: centre within 1e-3 m, truly 3-D (the smallest
    principal spread at least half the largest)."""
    p, _ = at("fig4_1_ball", 40.0)
    assert np.linalg.norm(p.mean(0)) < 1e-3
    s = np.linalg.svd(p - p.mean(0), compute_uv=False)
    assert s.min() > 0.5 * s.max()


def test_fig4_2_line():
    """Fig. 4.2: on the x axis at the end (|y|, |z| < 1e-3 m), dispersing along it (the
    closest pair farther apart at the end than at 10 s)."""
    p, _ = at("fig4_2_line", 120.0)
    assert np.abs(p[:, 1:]).max() < 1e-3
    x0 = np.sort(at("fig4_2_line", 10.0)[0][:, 0])
    x1 = np.sort(p[:, 0])
    assert np.diff(x1).min() > np.diff(x0).min()


def test_fig4_3_plane():
    """Fig. 4.3: in the x-y plane (|z| < 1e-3 m), dispersing in it."""
    p, _ = at("fig4_3_plane", 40.0)
    assert np.abs(p[:, 2]).max() < 1e-3
    assert stage("fig4_3_plane", 0)["pattern"]["pattern_error"] < 1e-3


def test_fig4_4_dispersion_slows_down():
    """Fig. 4.4: with no attractor the swarm disperses and slows: the closest pair keeps
    drawing apart over the last 20 s and the largest command falls below 1 % of its peak."""
    r = run("fig4_4_dispersion")
    seps = []
    for t in (20.0, 30.0, 40.0):
        p, _ = at("fig4_4_dispersion", t)
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        seps.append(d.min())
    assert seps[0] < seps[1] < seps[2]
    force = [np.sqrt((u * u).sum(1)).max() for u in r.commands]
    assert force[-1] < 0.01 * max(force)


# ------------------------------------------------------------ pitchfork clusters and lines


@pytest.mark.parametrize(("name", "count"), [("fig4_5_one_cluster", 1), ("fig4_6_two_clusters", 2),
                                             ("fig4_7_four_clusters", 4),
                                             ("fig4_8_eight_clusters", 8)])
def test_fig4_5_to_4_8_clusters_at_the_predicted_attractors(name, count):
    """Figs. 4.5-4.8, Table 4.1: every attractor (+-sqrt(5) on each axis with mu > 0)
    holds agents, and each cluster's centre lies within 0.15 m of its attractor (the quartic
    well is steeper outside, so a crowded cluster's centre sits slightly inside)."""
    g = groups(name, 0)
    assert len(g) == count
    for x in g:
        assert np.linalg.norm(np.subtract(x["mean_position"], x["location"])) < 0.15, x


@pytest.mark.parametrize(("name", "lines"), [("fig4_10_line", 1), ("fig4_11_two_lines", 2),
                                             ("fig4_12_four_lines", 4)])
def test_fig4_10_to_4_12_lines_between_the_walls(name, lines):
    """Figs. 4.10-4.12, Table 4.2: agents on the predicted lines (within 1e-3 m), every line
    occupied, all between the walls at x = +-6, and evenly spaced along each line (gaps
    within 10 % of their mean)."""
    g = groups(name, 0)
    assert len(g) == lines
    assert stage(name, 0)["pattern"]["pattern_error"] < 1e-3
    p, _ = at(name, 80.0)
    assert np.abs(p[:, 0]).max() < 6.0
    for x in g:
        on = np.hypot(p[:, 1] - x["location"][0], p[:, 2] - x["location"][1]) < 0.01
        gaps = np.diff(np.sort(p[on, 0]))
        if gaps.size > 1:
            assert gaps.std() < 0.1 * gaps.mean(), gaps


# ------------------------------------------------------------------------ rings and spheres


def test_fig4_13_equilateral_triangle():
    """Fig. 4.13: three agents at r = 2 m (within 0.01 m), 120 deg apart (within 0.5 deg)."""
    p, _ = at("fig4_13_triangle", 3000.0)
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 1]), 2.0, atol=0.01)
    np.testing.assert_allclose(np.degrees(angular_gaps(p)), 120.0, atol=0.5)


def test_fig4_14_evenly_spaced_ring():
    """Fig. 4.14: one ring of radius 10 m (each agent within 0.05 m), flat (|z| < 0.01 m),
    evenly spaced (every angular gap within 10 % of 2 pi / 50)."""
    p, _ = at("fig4_14_ring", 800.0)
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 1]), 10.0, atol=0.05)
    assert np.abs(p[:, 2]).max() < 0.01
    np.testing.assert_allclose(angular_gaps(p), 2 * math.pi / 50, rtol=0.1)


def test_fig4_15_double_ring():
    """Fig. 4.15 (mu = 5, r = 2): the outer ring at r + sqrt(mu) = 4.24 m (within 0.05 m);
    r - sqrt(mu) < 0, so the inner agents gather at the axis, rho < 0.3 m."""
    g = {round(x["location"], 6): x for x in groups("fig4_15_double_ring", 0)}
    assert set(g) == {0.0, round(2 + math.sqrt(5), 6)}
    assert abs(g[round(2 + math.sqrt(5), 6)]["mean_radius"] - (2 + math.sqrt(5))) < 0.05
    assert g[0.0]["mean_radius"] < 0.3


def test_fig4_16_cluster():
    """Fig. 4.16 (r = 0): one compact cluster about the origin: centre within 1e-3 m, every
    agent within 2 m, none alone (each within 1 m of another)."""
    p, _ = at("fig4_16_cluster", 40.0)
    assert np.linalg.norm(p.mean(0)) < 1e-3
    assert np.linalg.norm(p, axis=1).max() < 2.0
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    assert d.min(axis=1).max() < 1.0


def test_fig4_17_sphere():
    """Figs. 4.17-4.18: a sphere of radius 5 m (each agent within 0.05 m)."""
    p, _ = at("fig4_17_sphere", 40.0)
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 5.0, atol=0.05)


def test_fig4_19_double_sphere_radii():
    """Figs. 4.19-4.20: inner and outer spheres 3.6 and 6.4 m, printed to 0.1 (tolerance
    0.05 m on each sphere's mean radius)."""
    np.testing.assert_allclose(radii(groups("fig4_19_double_sphere", 0)), [3.6, 6.4], atol=0.05)


def _rotation_rate(name, t, dt=0.5):
    (p0, _), (p1, _) = at(name, t - dt), at(name, t)
    a0, a1 = np.arctan2(p0[:, 1], p0[:, 0]), np.arctan2(p1[:, 1], p1[:, 0])
    return float(np.median((a1 - a0 + math.pi) % (2 * math.pi) - math.pi) / dt)


def test_fig4_21_hopf_rotating_cluster():
    """Fig. 4.21 (mu = -5): a cluster about the origin (centre within 0.01 m) that turns
    clockwise at the field's 1 rad/s (within 0.05 rad/s)."""
    p, _ = at("fig4_21_hopf_cluster", 30.0)
    assert np.linalg.norm(p.mean(0)) < 0.01
    assert abs(_rotation_rate("fig4_21_hopf_cluster", 30.0) + 1.0) < 0.05


def test_fig4_22_hopf_rotating_ring():
    """Fig. 4.22 (mu = 5): the limit cycle rho = sqrt(5) = 2.24 m (mean within 0.05 m; the
    repulsion of 20 agents 0.7 m apart pushes it out by 0.02 m), turning at 1 rad/s."""
    (g,) = groups("fig4_22_hopf_ring", 0)
    assert abs(g["mean_radius"] - math.sqrt(5)) < 0.05
    assert abs(_rotation_rate("fig4_22_hopf_ring", 30.0) + 1.0) < 0.05


def _max_z(name, overrides):
    r = run_scenario(load_scenario(scenarios.folder() / f"{name}.toml", overrides))
    return float(np.abs(r.positions[-1][:, 2]).max())


def test_fig4_22_the_ring_leaves_its_plane_where_the_zigzag_criterion_says():
    """Fig. 4.22 is not the planar ring the text describes (Section 3.2.4: "an equally
    spaced ring formation in the x-y plane"): its 20 agents, 0.705 m apart on the limit
    cycle, stay in the plane only under a z term alpha above zigzag_stiffness = 2.83 1/s,
    and Eq. 3.53's alpha = 1 is far below. At 30 s the ring is a zig-zag out of the plane
    (max |z| above 0.3 m). The criterion's own check: the same swarm with alpha 12 % below
    it (2.5) leaves the plane (max |z| above 0.05 m), 6 % above it (3.0) stays in it
    (below 0.01 m)."""
    from agent.core.guarantees import zigzag_stiffness

    (g,) = groups("fig4_22_hopf_ring", 0)
    spacing = 2 * g["mean_radius"] * math.sin(math.pi / 20)
    assert zigzag_stiffness(1.0, 0.5, spacing) == pytest.approx(2.83, abs=0.01)
    p, _ = at("fig4_22_hopf_ring", 30.0)
    assert np.abs(p[:, 2]).max() > 0.3
    assert _max_z("fig4_22_hopf_ring", ["steering.alpha=2.5"]) > 0.05
    assert _max_z("fig4_22_hopf_ring", ["steering.alpha=3.0"]) < 0.01


def test_a_ring_buckles_out_of_its_plane_below_the_zigzag_spacing():
    """A ring held in its plane by alpha z^2 / 2 leaves it in a zig-zag when its agents are
    closer than zigzag_spacing(Cr, Lr, alpha): 1.03 m for chapter 4's constants and
    alpha = 1. Fig. 4.14's swarm with alpha = 1 on a ring of r = 5 m for 150 s: 25 agents
    (1.26 m apart) end flat (max |z| below 1e-6 m), 35 (0.90 m apart) buckled (above
    0.1 m). So Fig. 4.14 itself (1.26 m apart) would be planar with alpha = 1 too."""
    base = ["steering.r=5", "steering.alpha=1", "t_end=150", "agents.spread=1.5"]
    assert _max_z("fig4_14_ring", ["agents.n=25", *base]) < 1e-6
    assert _max_z("fig4_14_ring", ["agents.n=35", *base]) > 0.1


# ------------------------------------------------------------------------- other patterns


def test_fig4_24_grid():
    """Fig. 4.24: the agents settle in the wells of Eq. 4.11 (minima of -cos(10 x) sin(10 y))
    inside the walls. There are 35 wells for 41 agents, and once agents share a well the
    repulsion cannot lift one over the barrier (a local minimum; the thesis: gaps can occur),
    so the checks are: at least 90 % of the agents within 0.1 m of a minimum (a crowded well
    pushes the rest onto its rim), all inside the walls, and the agents spread over more
    wells than falling where they start would give, 35 (1 - (34/35)^41) = 24 +- 2 on
    average: at least 28 occupied."""
    p, _ = at("fig4_24_grid", 30.0)
    wells = []
    for fx, fy in ((0.0, math.pi / 20), (math.pi / 10, -math.pi / 20)):
        for kx in range(-3, 4):
            for ky in range(-4, 5):
                wells.append((fx + 2 * math.pi * kx / 10, fy + 2 * math.pi * ky / 10))
    wells = np.array(wells)
    d = np.linalg.norm(p[:, None, :2] - wells[None], axis=-1)
    assert np.mean(d.min(axis=1) < 0.1) >= 0.9
    occupancy = np.bincount(d.argmin(axis=1), minlength=len(wells))
    inside = (np.abs(wells[:, 0]) < 1.0) & (np.abs(wells[:, 1]) < 1.5)
    assert inside.sum() == 35
    assert (occupancy[inside] > 0).sum() >= 28
    assert np.abs(p[:, 0]).max() < 1.0 and np.abs(p[:, 1]).max() < 1.5


def test_fig4_26_multiple_rings():
    """Fig. 4.26 (chapter 4's Cr = 1, Lr = 0.5): at least four of the rings rho = (2k+1)
    pi / 10 occupied, each ring's mean radius 0-0.02 m outside its prediction (its agents'
    repulsion pushes it out), and evenly spaced, as the thesis describes: on the rings
    that lie wholly inside the walls with room to spare (radius below 2 m) every angular
    gap within 5 % of its ring's mean."""
    s = stage("fig4_26_multiple_rings", 0)
    g = s["pattern"]["groups"]
    assert len(g) >= 4
    for x in g:
        assert 0.0 <= x["mean_radius"] - x["location"] < 0.02, x
    p, _ = at("fig4_26_multiple_rings", 30.0)
    rho = np.hypot(p[:, 0], p[:, 1])
    for x in g:
        if x["location"] < 2.0:
            on = np.abs(rho - x["location"]) < 0.1
            assert on.sum() == x["count"]
            np.testing.assert_allclose(angular_gaps(p[on]), 2 * math.pi / x["count"],
                                       rtol=0.05)


def test_fig4_27_oriented_ring():
    """Fig. 4.27: a ring of radius 3 m in the plane rotated by phi = theta = 45 deg: each
    agent within 0.05 m of the ring in the pattern's frame (which includes the distance out
    of the rotated plane)."""
    s = stage("fig4_27_oriented_ring", 0)
    (g,) = s["pattern"]["groups"]
    assert abs(g["mean_radius"] - 3.0) < 0.05
    assert s["pattern"]["pattern_error"] < 0.05
    p, _ = at("fig4_27_oriented_ring", 40.0)
    assert np.ptp(p[:, 2]) > 3.0  # it really left the x-y plane


def test_fig4_28_rotating_ring_conserves_angular_momentum():
    """Fig. 4.28, Eq. 4.21: the alignment term keeps H_z = sum (x v_y - y v_x) (the ring
    potential is symmetric about z); the ring (radius 3 m within 0.05 m) turns with it.
    H_z is computed from positions 1 ms apart at the end; within 2 % of its initial value."""
    r = run("fig4_28_rotating_ring")
    (g,) = groups("fig4_28_rotating_ring", 0)
    assert abs(g["mean_radius"] - 3.0) < 0.05
    sc = load_scenario(scenarios.folder() / "fig4_28_rotating_ring.toml")
    from world.core.build import build_model, initial_state

    model, _ = build_model(sc["dynamics"])
    x0 = initial_state(sc["agents"], model, sc["agents"]["n"],
                       np.random.default_rng(sc["agents"]["seed"]))
    H0 = float(np.sum(x0[:, 0] * x0[:, 4] - x0[:, 1] * x0[:, 3]))
    vel = r.final_velocities
    p = r.positions[-1]
    H1 = float(np.sum(p[:, 0] * vel[:, 1] - p[:, 1] * vel[:, 0]))
    assert abs(H0) > 1.0
    assert abs(H1 - H0) < 0.02 * abs(H0)


# ------------------------------------------------------------------ Section 4.2 reconfiguring


def test_fig4_30_transcritical_lines_at_8_4_0():
    """Figs. 4.29-4.30: lines at y = 8, 4, 0 at the end of each stage (every agent within
    0.01 m in y), all between the walls at x = +-5."""
    for t, y in ((50.0, 8.0), (100.0, 4.0), (150.0, 0.0)):
        p, _ = at("fig4_30_transcritical", t)
        np.testing.assert_allclose(p[:, 1], y, atol=0.01)
        assert np.abs(p[:, 0]).max() < 5.0


def test_fig4_32_double_ring_cluster_ring():
    """Figs. 4.31-4.32: the double ring r_o = 4.9, r_i = 2.1 (printed to 0.1) at 20 s, a
    cluster at 40 s (all within 1.5 m of the origin), the ring of radius 4 m at 60 s (each
    agent within 0.05 m). The outer ring's mean within 0.05 m. The inner one is a zig-zag
    in its plane, which the thesis does not show: its 26 agents, 0.54 m apart, are closer
    than zigzag_spacing(1, 0.5, 2 mu = 4) = 0.61 m, the spacing its radial well holds
    (Eq. 3.33), so their radii alternate over more than 0.3 m (2.0-2.6 m; the outer ring's
    within 0.05 m) and their mean lies 0.1-0.2 m outside the printed 2.1."""
    from agent.core.guarantees import zigzag_spacing

    inner, outer = radii(groups("fig4_32_pitchfork", 0))
    assert abs(outer - 4.9) < 0.05 + 0.05
    assert 0.1 < inner - 2.1 < 0.2
    p, _ = at("fig4_32_pitchfork", 20.0)
    rho = np.hypot(p[:, 0], p[:, 1])
    ring_i, ring_o = rho[rho < 3.5], rho[rho >= 3.5]
    assert ring_i.size == 26
    assert 2 * math.pi * inner / 26 < zigzag_spacing(1.0, 0.5, 4.0)
    assert np.ptp(ring_i) > 0.3 and np.ptp(ring_o) < 0.05
    p, _ = at("fig4_32_pitchfork", 40.0)
    assert np.linalg.norm(p, axis=1).max() < 1.5
    p, _ = at("fig4_32_pitchfork", 60.0)
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 1]), 4.0, atol=0.05)


def test_fig4_34_cusp_double_outer_inner_sphere():
    """Figs. 4.33-4.34: double sphere 1 and 3 m, then the outer sphere 3.3 m, then the inner
    1.7 m (printed to 0.1: tolerance 0.1 m on each mean radius, and 0.25 m on the 1 m
    sphere of stage 0, whose agents, 1.2 m apart on a 1 m sphere, push it out)."""
    inner, outer = radii(groups("fig4_34_cusp", 0))
    assert abs(outer - 3.0) < 0.1
    assert abs(inner - 1.0) < 0.25
    assert abs(radii(groups("fig4_34_cusp", 1))[0] - 3.3) < 0.1
    assert abs(radii(groups("fig4_34_cusp", 2))[0] - 1.7) < 0.1


def test_fig4_36_hopf_cluster_ring_cluster():
    """Figs. 4.35-4.36: a cluster at 10 s, the ring sqrt(5) = 2.24 m (mean within 0.05 m)
    at 20 s, the cluster again at 30 s: the same as Fig. 4.21's (its largest radius within
    5 %: the field forgets the ring)."""
    p21, _ = at("fig4_21_hopf_cluster", 30.0)
    r21 = np.linalg.norm(p21, axis=1).max()
    for t in (10.0, 30.0):
        p, _ = at("fig4_36_hopf", t)
        assert abs(np.linalg.norm(p, axis=1).max() - r21) < 0.05 * r21
    (g,) = groups("fig4_36_hopf", 1)
    assert abs(g["mean_radius"] - math.sqrt(5)) < 0.05


# ------------------------------------------------------------------------------ chapter 5


def test_table5_1_bounded_ring_cluster_double_ring():
    """Table 5.1 / Fig. 5.9: ring radius 25 m (mean within 0.1 m); a cluster of the printed
    diameter 16 m within 25 % (the repulsion holds neighbours Lr ln(Cr/(Lr Ch)) = 3.9 m apart
    against Ch = 0.02 N, so 20 agents need a disc about 18 m across); the double ring at the
    roots 5.21 and 10.79 m (means within 0.3 m: the inner ring's agents crowd it out)."""
    assert abs(radii(groups("table5_1_bounded", 0))[0] - 25.0) < 0.1
    p, _ = at("table5_1_bounded", 2000.0)
    diameter = 2 * np.linalg.norm(p - p.mean(0), axis=1).max()
    assert abs(diameter - 16.0) < 0.25 * 16.0, diameter
    np.testing.assert_allclose(radii(groups("table5_1_bounded", 2)), [5.21, 10.79], atol=0.3)


def test_table5_2_simulated_forces_below_the_analytic_bounds():
    """Table 5.2: each stage's largest simulated force is below the thesis's analytic bound
    (0.15, 0.15, 0.26 N), as the thesis's own simulation was (0.1, 0.02, 0.115 N)."""
    for i, bound in enumerate((0.15, 0.15, 0.26)):
        assert stage("table5_1_bounded", i)["max_control_force"] < bound


def test_table5_1_no_collisions_and_separation_above_the_estimates():
    """Fig. 5.10: no collisions. The closest approach stays above Eq. 5.13 for two agents
    closing head-on at V_m = 0.1 m/s, X = Lr ln(Cr / (m V_m^2)) = 2.30 m. (Eq. 5.13's
    3.0 m is for an agent meeting a stationary one; this run comes to 2.4 m.)"""
    head_on = 1.0 * math.log(1.0 / (10.0 * 0.1**2))
    for s in run("table5_1_bounded").stages:
        assert s["collisions"] == 0
        assert s["min_separation"] > head_on


def test_table5_3_first_order_double_ring_ring_cluster():
    """Table 5.3 / Fig. 5.12: the double ring r_o = 18, r_i = 12 m (the roots 18.2 and
    11.8 m; means within 0.3 m), the ring of radius 25 m (within 0.1 m), then a cluster;
    no collision: the separation stays above 2 R_turning = 3.8 m throughout (Fig. 5.13)."""
    np.testing.assert_allclose(radii(groups("table5_3_first_order", 0)), [11.78, 18.22],
                               atol=0.3)
    assert abs(radii(groups("table5_3_first_order", 1))[0] - 25.0) < 0.1
    r = run("table5_3_first_order")
    assert r.metrics()["min_separation"] > 2 * 3.0 / math.radians(90.0)
    assert r.metrics()["collisions"] == 0


def test_fig5_14_failure_of_ten_survivors_reform_one_ring():
    """Fig. 5.14: 10 of 30 removed at 60 s; the 20 survivors form one ring of radius 10 m
    (each within 2 %: the long-range repulsion, Lr = 5 m, holds it slightly out) evenly
    spaced (gaps within 10 % of 18 deg)."""
    r = run("fig5_14_failure")
    (ev,) = r.events
    assert ev["event"] == "remove" and len(ev["ids"]) == 10
    p, ids = at("fig5_14_failure", 160.0)
    assert p.shape[0] == 20 and not set(ev["ids"]) & set(ids.tolist())
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 1]), 10.0, rtol=0.02)
    np.testing.assert_allclose(angular_gaps(p), 2 * math.pi / 20, rtol=0.1)


def test_fig5_15_addition_fifty_form_one_cluster():
    """Fig. 5.15: 20 added to 30 at 30 s; the 50 form one cluster: centre within 0.01 m of
    the origin and connected (every agent within 1.5 m of another: no separate group)."""
    r = run("fig5_15_addition")
    (ev,) = r.events
    assert ev["event"] == "add" and ev["ids"] == list(range(30, 50))
    p, _ = at("fig5_15_addition", 80.0)
    assert p.shape[0] == 50
    assert np.linalg.norm(p.mean(0)) < 0.01
    nearest, reached = cluster(p, 1.5)  # every agent within 1.5 m of another, connected
    assert nearest < 1.5 and reached == 50


def test_fig5_16_cluster_passes_the_obstacles_and_forms_the_ring():
    """Fig. 5.16: a cluster at the origin at 30 s; no agent comes within 1.5 m of an
    obstacle's centre while passing; the ring of radius 5 m about (30, 0) at the end (each
    agent within 0.15 m: 30 agents 1 m apart push the ring out by up to 0.11 m)."""
    p, _ = at("fig5_16_obstacles", 30.0)
    assert np.linalg.norm(p, axis=1).max() < 4.0
    r = run("fig5_16_obstacles")
    for c in ((15.0, 4.0), (15.0, -4.0)):
        closest = min(np.hypot(q[:, 0] - c[0], q[:, 1] - c[1]).min() for q in r.positions)
        assert closest > 1.5, (c, closest)
    p = r.positions[-1]
    np.testing.assert_allclose(np.hypot(p[:, 0] - 30.0, p[:, 1]), 5.0, atol=0.15)
