"""Limits on what a peer can make others carry or print: the router drops a message over
its size limit (1 MiB by default), and an error line quotes at most 200 characters of
what it refuses."""

from __future__ import annotations

import subprocess
import sys
import time

import msgpack
import pytest

from swarm.loader import parse_scenario
from swarm.up import free_endpoint
from swarm_protocol.bus import Inbox
from swarm_protocol.messages import EXAMPLES, DecodeError, decode, encode
from swarm_protocol.scenario import ScenarioError
from swarm_protocol.validate import QUOTE, ParameterError, check_choice, quote
from swarm_protocol.zenoh_bus import MAX_MESSAGE, ZenohBus


def _delivered(extra: list[str], sizes: list[int]) -> list[int]:
    """The sizes of the messages one client receives of those another puts, in order,
    through a real `swarm router` process started with ``extra``."""
    endpoint = free_endpoint()
    router = subprocess.Popen([sys.executable, "-m", "swarm", "router", "--listen", endpoint,
                               *extra], stderr=subprocess.PIPE, text=True)
    try:
        assert "listening" in router.stderr.readline()
        with ZenohBus(endpoint, retry=20.0) as a, ZenohBus(endpoint, retry=20.0) as b:
            inbox = Inbox()
            b.subscribe("limits/x", inbox)
            time.sleep(0.5)  # the subscription reaches the router
            for n in sizes:
                a.put("limits/x", b"x" * n)
            a.put("limits/x", b"end")
            got = []
            while (item := inbox.get(30.0)) is not None and item[1] != b"end":
                got.append(len(item[1]))
            return got
    finally:
        router.terminate()
        try:
            router.wait(10)
        except subprocess.TimeoutExpired:  # its close is not what this probes: end it
            router.kill()
            router.wait(30)


def test_the_router_drops_a_message_over_its_limit_and_carries_on():
    """1 MiB by default: a 2 MiB put never reaches the subscriber, and the link stays up
    (the messages before and after it arrive); the control, a router allowed 8 MiB,
    delivers it (so the probe does see a large message arrive)."""
    sizes = [1000, MAX_MESSAGE - 4096, 2 * MAX_MESSAGE, 2000]
    assert _delivered([], sizes) == [1000, MAX_MESSAGE - 4096, 2000]
    assert _delivered(["--max-message", "8MiB"], sizes) == sizes


def test_the_routers_limit_is_a_size_or_one_line():
    r = subprocess.run([sys.executable, "-m", "swarm", "router", "--max-message", "lots"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--max-message" in r.stderr and "'lots'" in r.stderr
    assert "Traceback" not in r.stderr


def _one_short_line(text: str) -> None:
    assert "\n" not in text and len(text) <= QUOTE + 120, (len(text), text[:300])


@pytest.mark.parametrize("field", ["type", "v", "key", "shape", "choice"])
def test_a_refused_message_quotes_at_most_200_characters_of_it(field):
    """A malformed message of hundreds of KB (a field, a key, an array's shape) is refused
    with a line that quotes at most QUOTE characters of it."""
    raw = msgpack.unpackb(encode(EXAMPLES["command"]))
    huge = "q" * 3000
    if field == "type":
        raw["type"] = huge
    elif field == "v":
        raw["v"] = list(range(40_000))
    elif field == "key":
        raw[huge] = 1
    elif field == "shape":
        raw["u"] = {"shape": list(range(40_000)), "data": b""}
    else:
        raw = msgpack.unpackb(encode(EXAMPLES["order"]))
        raw["action"] = huge
    data = msgpack.packb(raw)
    assert len(data) > 2900
    with pytest.raises(DecodeError) as exc:
        decode(data)
    _one_short_line(str(exc.value))


def test_parameter_and_scenario_errors_quote_at_most_200_characters():
    with pytest.raises(ParameterError) as exc:
        check_choice("kind", "z" * 100_000, ("ring", "sphere"))
    _one_short_line(str(exc.value))
    with pytest.raises(ScenarioError) as exc:
        parse_scenario('title = "t"\nreproduces = "r"\nt_end = "' + "w" * 50_000 + '"\n')
    _one_short_line(str(exc.value))
    assert quote("short") == "'short'" and len(quote(b"b" * 10**6)) <= QUOTE
