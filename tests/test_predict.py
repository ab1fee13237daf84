"""Predictive verification (engine/predict.py): a formation change is simulated from the
live state before it is sent, and refused only when the simulation collides or does not
settle. The live state here is the batch simulator's: the demo (scenarios/demo.toml) run to
50 s with its ring (mu = -2, r = 4) formed, then each console command a new user would try
on it. The thesis's certificates do not apply to the demo's cubic potential (Eq. 3.29 has
no finite force bound), which is why the prediction decides."""

from __future__ import annotations

import math

import pytest

from engine.predict import HOLD, Prediction, predict
from engine.run import build_plan, run_scenario
from ground_station.core.commands import parse
from ground_station.core.preflight import preflight
from swarm_protocol.scenario import merge_change
from tests.runtime_util import scenario

RING_AT = ('schedule=[{t=20.0, steering.kind="point", steering.alpha=0.5}, '
           '{t=35.0, steering.kind="pitchfork_ring", steering.mu=-2.0, steering.r=4.0}]')


@pytest.fixture(scope="module")
def demo_ring():
    """The demo's swarm at t = 50 s (its third stage, the ring formed): the model's name,
    the law in force, the context a world's status gives, positions, velocities."""
    sc = scenario("demo", ["t_end=50.0", RING_AT])
    model, _, plan = build_plan(sc)
    res = run_scenario(sc)
    ctx = {k: dict(sc[k]) for k in ("dynamics", "actuator", "safety")}
    ctx["period"] = sc["control"]["dt"]
    return model.name, plan[2][0].tables, ctx, res.positions[-1], res.final_velocities


NATURAL = ["pattern ring", "pattern double_ring mu=3", "orient phi=45 theta=0",
           "set alpha=2", "set mu=0.5", "set r=6"]


@pytest.mark.parametrize("line", NATURAL)
def test_the_demos_natural_commands_are_predicted_safe(demo_ring, line):
    """Each settles without a collision; the force-bound certificate says it does not
    apply (the pitchfork potential is unbounded) instead of refusing."""
    model, tables, ctx, pos, vel = demo_ring
    new = merge_change(tables, parse(line, tables).change)
    pred = predict(model, new, ctx, pos, vel, delay=0.05)
    assert pred.safe, pred.lines()
    assert pred.min_separation > ctx["safety"]["d_collision"]
    assert pred.settle is not None and pred.settle < 30.0
    assert pred.peak_command <= ctx["actuator"]["u_max"] * (1 + 1e-9)
    eq16 = next(c for c in preflight(model, new, ctx, 0.1).checks if c.name == "Eq. 5.16")
    assert eq16.ok is None and eq16.text.startswith("does not apply")


def test_a_change_the_batch_simulator_shows_colliding_is_predicted_to_collide(demo_ring):
    """The cluster without repulsion (C_r = 0), from the ring: the prediction collides
    (closer than d_collision = 0.05 m), and so does the batch simulator given the same
    change as a scheduled stage at t = 50 s (its collision count for that stage)."""
    model, tables, ctx, pos, vel = demo_ring
    change = {"steering": {"kind": "point", "alpha": 0.5}, "repulsion": {"Cr": 0.0}}
    pred = predict(model, merge_change(tables, change), ctx, pos, vel)
    assert pred.collides and not pred.safe
    assert "predicted collision: separation" in pred.reasons
    sched = RING_AT[:-1] + (', {t=50.0, steering.kind="point", steering.alpha=0.5, '
                            'repulsion.Cr=0.0}]')
    run = run_scenario(scenario("demo", [f"t_end={50.0 + pred.t_min_separation + 1.0}",
                                         sched]))
    assert run.stages[-1]["collisions"] > 0
    assert run.stages[-1]["min_separation"] < ctx["safety"]["d_collision"]


def test_a_change_that_never_settles_is_refused_with_its_reason(demo_ring):
    """No damping (sigma = 0) under a new radius: the swarm oscillates for the whole
    horizon; the prediction says it does not converge."""
    model, tables, ctx, pos, vel = demo_ring
    pred = predict(model, merge_change(tables, {"steering": {"r": 6.0},
                                                "dynamics": {"sigma": 0.0}}), ctx, pos, vel)
    assert pred.settle is None and not pred.safe
    assert "no convergence within" in pred.reasons


def test_a_swarm_at_rest_stops_the_prediction_early(demo_ring):
    """The law already in force, on the formed ring: in its pattern from the start; the
    simulation ends once every agent has been at rest for HOLD seconds, long before the
    horizon."""
    model, tables, ctx, pos, vel = demo_ring
    pred = predict(model, tables, ctx, pos, vel)
    assert pred.safe and pred.settle == 0.0
    assert math.isfinite(pred.min_separation)
    lines = "\n".join(pred.lines())
    assert "settles in 0 s" in lines and "ring at 4 m" in lines
    assert HOLD <= pred.ran < pred.horizon and isinstance(pred, Prediction)
