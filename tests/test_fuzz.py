"""Fuzz: every decoder of every process, 1,000 random and mutated inputs each
(seeded, so a failure is repeatable); `swarm bench fuzz` runs 100,000 each. A decoder may
accept an input or refuse it with its one-line error; any other exception is a crash, and
there must be none. Each target's seeds are valid (so the mutations start from inputs that
reach the deep checks) and most mutations are refused (so the fuzzer does reach them)."""

import pytest

from swarm.fuzz import run, targets

TARGETS = {t.name: t for t in targets()}


def test_every_decoder_is_a_target():
    from swarm_protocol.messages import MESSAGES

    names = set(TARGETS)
    assert {f"message:{m}" for m in MESSAGES} <= names
    assert {"agent:sense", "scenario", "mission", "console", "flight_record", "mavlink:parse",
            "mavlink:guidance", "mavlink:to_vehicle"} <= names


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_a_thousand_inputs_no_crash_every_refusal_counted(name):
    t = TARGETS[name]
    for s in t.seeds:  # the seeds are valid
        t.decode(s)
    (o,) = run(1000, seed=1, only=[t]).values()
    assert o.crashes == [], o.crashes[:3]
    assert o.inputs == 1000 == o.accepted + sum(o.rejected.values())
    if t.errors:  # a decoder that refuses: most garbage is refused, each with a reason
        assert sum(o.rejected.values()) > 300 and all(o.rejected)


@pytest.mark.parametrize(("override", "key"), [
    ("control.dt=1e309", "control.dt"), ("integration.dt=1e-320", "control.dt"),
    ("integration.dt=inf", "integration.dt"),
])
def test_what_the_fuzzer_found_an_infinite_ratio_of_time_steps_is_one_line(override, key):
    """A control period over an integration step whose ratio overflows (an input of `swarm
    bench fuzz`'s scenario target, seed 0) is the scenario's one-line error naming the key,
    not an OverflowError from round()."""
    import scenarios
    from swarm.loader import load_scenario
    from swarm_protocol.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        load_scenario(scenarios.folder() / "fig4_14_ring.toml",
                      [override, "control.dt=0.02"] if key == "control.dt" and
                      override.startswith("integration") else [override])
