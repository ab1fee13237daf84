"""Network impairment (world.core.impairment): delay, jitter, Bernoulli and
Gilbert-Elliott loss, seeded per link and scheduled in sim time."""

import numpy as np
import pytest

from swarm_protocol.validate import ParameterError
from world.core.impairment import DOWN, UP, DelayLine, Link, LinkSpec, Network


def _send(spec, n=20_000, seed=1, agent=0):
    ln = Link(spec, seed, DOWN, agent)
    return [ln.send(10.0) for _ in range(n)]


def test_an_ideal_link_delivers_everything_at_once():
    assert _send(LinkSpec(), 100) == [10.0] * 100


def test_delay_and_jitter_statistics():
    """mean delay = latency, std = jitter (a normal truncated at 0: 5 sigma away here);
    tolerances: 4 standard errors of 20,000 draws."""
    arr = np.array(_send(LinkSpec(latency=0.1, jitter=0.02))) - 10.0
    assert abs(arr.mean() - 0.1) < 4 * 0.02 / np.sqrt(arr.size)
    assert abs(arr.std() - 0.02) < 0.001
    assert arr.min() >= 0


def test_bernoulli_loss_rate():
    got = _send(LinkSpec(loss=0.2))
    rate = sum(a is None for a in got) / len(got)
    assert abs(rate - 0.2) < 4 * np.sqrt(0.2 * 0.8 / len(got))


def test_gilbert_elliott_loss_is_bursty_at_its_stationary_rate():
    """p = 0.05, r = 0.25, loss 1 in the bad state: stationary loss p / (p + r) = 1/6, mean
    burst 1 / r = 4 packets (Bernoulli at the same rate would give bursts of 1.2)."""
    got = [a is None for a in _send(LinkSpec(ge_p=0.05, ge_r=0.25, ge_loss=1.0), 60_000)]
    rate = np.mean(got)
    assert abs(rate - 1 / 6) < 0.02
    runs, k = [], 0
    for lost in got:
        if lost:
            k += 1
        elif k:
            runs.append(k)
            k = 0
    assert abs(np.mean(runs) - 4.0) < 0.3


def test_links_are_seeded_and_independent():
    spec = LinkSpec(latency=0.1, jitter=0.02, loss=0.3)
    assert _send(spec, 500, seed=3, agent=5) == _send(spec, 500, seed=3, agent=5)
    assert _send(spec, 500, seed=3, agent=5) != _send(spec, 500, seed=3, agent=6)
    net = Network(spec, LinkSpec(), seed=3)
    a = [net.link(DOWN, 5).send(1.0) for _ in range(50)]
    net2 = Network(spec, LinkSpec(), seed=3)
    for _ in range(70):  # traffic on another link does not change link 5's draws
        net2.link(DOWN, 6).send(1.0)
    assert [net2.link(DOWN, 5).send(1.0) for _ in range(50)] == a
    assert net.link(UP, 5).send(1.0) == 1.0  # the uplink has its own (ideal) spec


def test_run_time_changes_and_overrides():
    net = Network(LinkSpec(), LinkSpec(), overrides={(DOWN, 2): LinkSpec(loss=1.0)})
    assert net.link(DOWN, 2).send(0.0) is None and net.link(DOWN, 1).send(0.0) == 0.0
    net.set(DOWN, None, latency=0.5)
    assert net.link(DOWN, 1).send(0.0) == 0.5 and net.link(DOWN, 2).send(0.0) is None
    net.set(DOWN, 2, loss=0.0)
    assert net.link(DOWN, 2).send(0.0) == 0.0


def test_delay_line_releases_in_arrival_order():
    d = DelayLine()
    for arrival, item in ((0.3, "c"), (0.1, "a"), (0.2, "b"), (0.1, "a2")):
        d.push(arrival, item)
    assert d.next_arrival() == 0.1
    assert d.due(0.15) == ["a", "a2"] and d.due(1.0) == ["b", "c"] and len(d) == 0


@pytest.mark.parametrize(("kwargs", "key"), [({"loss": 1.5}, "loss"),
                                             ({"latency": -1.0}, "latency"),
                                             ({"ge_r": -0.1}, "ge_r")])
def test_bad_link_parameters_name_themselves(kwargs, key):
    with pytest.raises(ParameterError, match=key):
        LinkSpec(**kwargs)


def test_one_list_of_impairment_keys_is_the_links_fields():
    """[network], [[links]], a net fault and the console's `net` take the keys a LinkSpec
    has, in its order: one list (swarm_protocol.scenario.IMPAIRMENT_KEYS)."""
    from dataclasses import fields

    from swarm_protocol.scenario import IMPAIRMENT_KEYS, SCHEMA

    assert IMPAIRMENT_KEYS == tuple(f.name for f in fields(LinkSpec))
    for table in ("network", "links", "faults"):
        assert set(IMPAIRMENT_KEYS) <= set(SCHEMA[table]), table
