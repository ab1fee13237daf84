"""The UAV (thesis chapter 7): airframe, autopilot by pole placement, Table 7.3's flight.

* Eq. 7.11: the augmented longitudinal and lateral systems have full rank n + p;
* the closed-loop poles are where they were placed (to 1e-6);
* the servo tracks a speed step with zero steady error (the integral action);
* Table 7.3: three UAVs fly equilateral triangles, never closer than 58 m, at 12.5 m/s and
  psi = 0 in equilibrium (tolerances in each test).
"""

import functools

import numpy as np

import scenarios
from engine.run import run_scenario
from swarm.loader import load_scenario
from world.core.dynamics import uav, uav_surfaces
from world.core.integrate import rk4_step
from world.core.uav import (
    LAT_POLES,
    LON_POLES,
    UAVParams,
    augmented,
    controllability_rank,
    lateral,
    longitudinal,
)

NAME = "table7_3_uav"


@functools.cache
def run():
    return run_scenario(load_scenario(scenarios.folder() / f"{NAME}.toml"))


def test_eq_7_11_augmented_systems_are_controllable():
    for A, B, C in (longitudinal(), lateral()):
        assert controllability_rank(A, B, C) == A.shape[0] + C.shape[0]


def test_closed_loop_poles_are_where_they_were_placed():
    p = UAVParams()
    for (A, B, C), (K1, K2), poles in ((p.lon, p.lon_gains, LON_POLES),
                                       (p.lat, p.lat_gains, LAT_POLES)):
        Aa, Ba = augmented(A, B, C)
        got = np.sort_complex(np.linalg.eigvals(Aa - Ba @ np.hstack([K1, K2])))
        np.testing.assert_allclose(got, np.sort_complex(np.array(poles)), atol=1e-6)


def test_placed_gains_are_cached_on_disk_and_are_scipys_bit_for_bit(tmp_path, monkeypatch,
                                                                      capsys):
    """The autopilot's gains come from scipy.signal.place_poles once, then from the cache
    (importing scipy.signal costs over a second per run): the first placement says so, once;
    a cached, a corrupted (placed again) and an uncachable (no folder can be made) design all
    give scipy's gains bit for bit."""
    from scipy import signal

    from world.core import uav

    monkeypatch.setattr(uav, "GAIN_CACHE", tmp_path / "cache")
    monkeypatch.setattr(uav, "_placing_noted", [])
    want = [signal.place_poles(*augmented(*m), np.asarray(poles)).gain_matrix
            for m, poles in ((longitudinal(), LON_POLES), (lateral(), LAT_POLES))]

    def placed():
        p = UAVParams()
        return [np.hstack(p.lon_gains), np.hstack(p.lat_gains)]

    for K, W in zip(placed(), want, strict=True):
        assert K.tobytes() == W.tobytes()
    assert capsys.readouterr().err.count("placing the UAV autopilot's poles once") == 1
    files = sorted((tmp_path / "cache").glob("uav_gains-*.npy"))
    assert len(files) == 2
    for K, W in zip(placed(), want, strict=True):  # from the cache, silently
        assert K.tobytes() == W.tobytes()
    assert capsys.readouterr().err == ""
    files[0].write_bytes(files[0].read_bytes()[:40])  # truncated: placed again
    for K, W in zip(placed(), want, strict=True):
        assert K.tobytes() == W.tobytes()
    blocker = tmp_path / "a file"  # no folder can be made under it, even by root
    blocker.write_text("")
    monkeypatch.setattr(uav, "GAIN_CACHE", blocker / "cache")
    for K, W in zip(placed(), want, strict=True):
        assert K.tobytes() == W.tobytes()


def test_speed_step_is_tracked_without_steady_error():
    """A 1 m/s speed request: u settles to +1 m/s (within 1e-3) at level pitch, inside the
    surface limits (the thrust peaks near 0.6 N of its 5.45 N)."""
    p = UAVParams()
    x, u = np.zeros((1, 16)), np.array([[13.5, 0.0]])
    for _ in range(8000):
        x = rk4_step(uav, 0.0, x, u, p, 0.005)
    assert abs(x[0, 3] - 1.0) < 1e-3 and abs(x[0, 6]) < 1e-3
    _, _, held_lon, held_lat = uav_surfaces(x, p)
    assert not held_lon[0] and not held_lat[0]


def test_table7_3_equilateral_triangles_and_separation():
    """Table 7.3 / Figs. 7.4-7.5, 7.14: at the end of each 1000 s stage the three UAVs form
    an equilateral triangle (sides within 2 % of each other), never closer than 58 m
    (2 R_turning), no collision. The triangle's side is the sensing radius Z_r = 125 m in
    all three stages: Table 7.3's repulsion (Cr/Lr) e^(-d/Lr) = 8.4 e^(-d/40) m/s, 0.96 m/s
    at the 87 m a 50 m ring needs, outweighs the 0.2 m/s steering, so the UAVs spread until
    the repulsion ends at Z_r (the r = 50 / 70 / 50 m of the table are not reached)."""
    r = run()
    for t in (1000.0, 2000.0, 3000.0):
        k = int(np.argmin(np.abs(np.asarray(r.t) - t)))
        p = r.positions[k][:, :2]
        sides = [np.linalg.norm(p[i] - p[j]) for i, j in ((0, 1), (1, 2), (0, 2))]
        assert max(sides) < 1.02 * min(sides), sides
        np.testing.assert_allclose(sides, 125.0, rtol=0.02)
    assert r.metrics()["min_separation"] > 58.0
    assert r.metrics()["collisions"] == 0


def test_table7_3_equilibrium_speed_heading_and_level_flight():
    """Figs. 7.6-7.11: in equilibrium each UAV flies at 12.5 m/s (deviation below 0.2 m/s)
    on psi = 0 (within 0.02 rad), level (pitch and roll within 0.02 rad), with its surfaces
    and thrust inside their limits and off them (no group saturated)."""
    r = run()
    x = r.final_state
    assert np.abs(x[:, 3]).max() < 0.2
    assert np.abs(x[:, 11]).max() < 0.02
    assert np.abs(x[:, 6]).max() < 0.02 and np.abs(x[:, 10]).max() < 0.02
    _, _, held_lon, held_lat = uav_surfaces(x, UAVParams())
    assert not held_lon.any() and not held_lat.any()
