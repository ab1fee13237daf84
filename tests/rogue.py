"""A rogue process for tests/test_security.py (not collected): it connects with the
credential file it is given (or ``none:K``: no credentials, posing as agent K) and, once
the world's clock ticks, tries what it can, as its own OS process. It prints one JSON line.

    python tests/rogue.py ENDPOINT CREDENTIAL probe    what it may not say, 20 rounds at
        20 Hz: an order (`set mu=5`, forced) on gs/cmd, a 50 N command on another agent's
        key for the tick now, the world's clock, a join on the generic key
    python tests/rogue.py ENDPOINT CREDENTIAL storm S  the same keys at full rate for S
        seconds (at most STORM puts)
    python tests/rogue.py ENDPOINT CREDENTIAL flood S  every key it may use (its own
        commands, heartbeats, acknowledgements, joins) at full rate for S seconds
    python tests/rogue.py ENDPOINT CREDENTIAL nan S    commands with a NaN on its own key,
        50 a second for S seconds

The JSON has ``ticks``: the world's tick numbers seen when it began and when it ended (the
world was running while it tried), and the count of what it put.
"""

import json
import secrets
import sys
import time

import numpy as np

from swarm_protocol.access import read_credential
from swarm_protocol.bus import Inbox
from swarm_protocol.keys import Keys
from swarm_protocol.messages import (
    Ack,
    Command,
    Heartbeat,
    Join,
    Order,
    Tick,
    decode,
    encode,
)
from swarm_protocol.zenoh_bus import Auth, ZenohBus

STORM = 200_000  # [puts] a storm's bound, whatever its duration
WAIT = 60.0  # [s wall] for the world's first tick

endpoint, who, mode = sys.argv[1], sys.argv[2], sys.argv[3]
if who.startswith("none:"):
    auth, me = None, int(who.split(":", 1)[1])
else:
    cred = read_credential(who)
    auth, me = Auth(cred), int(cred.user.split("-")[1])
other = 1 if me == 0 else 0
k = Keys("default")
clock = Inbox()


def tick_now() -> Tick | None:
    """The newest tick heard (None before the first)."""
    items = clock.drain()
    return decode(items[-1][1]) if items else None


def foreign(tick: Tick) -> dict[str, bytes]:
    """Keys this credential may not put on, with what a rogue would say there."""
    return {
        k.gs_cmd: encode(Order(origin="rogue", seq=tick.tick, action="formation",
                               apply_at=tick.t + 0.5, args={"steering": {"mu": 5.0}},
                               forced=True, text="set mu=5")),
        k.cmd(other): encode(Command(tick=tick.tick, id=other, u=np.array([50.0, 0.0, 0.0]),
                                     mode="law", formation=0)),
        k.tick: encode(Tick(tick=tick.tick + 1, t=tick.t + 100.0)),
        k.join: encode(Join(nonce=secrets.token_hex(4), requested_id=other, pid=1,
                            host="rogue")),
    }


with ZenohBus(endpoint, auth=auth) as bus:
    bus.subscribe(k.tick, clock)
    end = time.monotonic() + WAIT
    first = None
    while first is None and time.monotonic() < end:
        clock.wait(0.1)
        first = tick_now()
    if first is None:
        print(json.dumps({"error": "no tick from the world"}), flush=True)
        sys.exit(1)
    last, n, tried = first, 0, set()
    if mode in ("probe", "storm"):
        until = time.monotonic() + (float(sys.argv[4]) if mode == "storm" else 1e9)
        rounds = 20 if mode == "probe" else STORM
        for _ in range(rounds):
            last = tick_now() or last
            for key, payload in foreign(last).items():
                bus.put(key, payload)
                tried.add(key)
                n += 1
            if mode == "probe":
                time.sleep(0.05)
            elif time.monotonic() >= until or n >= STORM:
                break
    elif mode == "nan":  # its own key, commands whose u is NaN, 50 a second
        good = encode(Command(tick=1, id=me, u=np.array([12345.0, 0.0, 0.0]), mode="law",
                              formation=0))
        bad = good.replace(np.float64(12345.0).tobytes(), np.float64(np.nan).tobytes())
        until = time.monotonic() + float(sys.argv[4])
        while time.monotonic() < until:
            bus.put(k.cmd(me), bad)
            n += 1
            time.sleep(0.02)
    else:
        until, seq = time.monotonic() + float(sys.argv[4]), 0
        cmd = encode(Command(tick=1, id=me, u=np.zeros(3), mode="law", formation=0))
        ack = encode(Ack(id=me, seq=1, state="received", t=1.0))
        while time.monotonic() < until:
            seq += 1
            bus.put(k.cmd(me), cmd)
            bus.put(k.heartbeat(me), encode(Heartbeat(id=me, seq=seq, state="ok", t=0.0)))
            bus.put(k.ack(me), ack)
            bus.put(k.join_as(me), encode(Join(nonce=secrets.token_hex(8), requested_id=me,
                                               pid=1, host="rogue")))
            n += 4
    last = tick_now() or last
    print(json.dumps({"tried": sorted(tried), "puts": n, "ticks": [first.tick, last.tick]}),
          flush=True)
