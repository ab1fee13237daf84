"""A rogue process for tests/test_security.py (not collected): it connects with the
credential file it is given and tries what it can, as its own OS process.

    python tests/rogue.py ENDPOINT CREDENTIAL probe   an order, another agent's command,
                                                      the world's clock; prints a JSON line
    python tests/rogue.py ENDPOINT CREDENTIAL flood S every key it may use, at full rate,
                                                      for S seconds; prints the put count
    python tests/rogue.py ENDPOINT CREDENTIAL nan S   commands with a NaN on its own key,
                                                      50 a second for S seconds; the same
"""

import json
import secrets
import sys
import time

import numpy as np

from swarm_protocol.access import read_credential
from swarm_protocol.keys import Keys
from swarm_protocol.messages import Ack, Command, Heartbeat, Join, Order, Tick, encode
from swarm_protocol.zenoh_bus import Auth, ZenohBus

endpoint, cred, mode = sys.argv[1], read_credential(sys.argv[2]), sys.argv[3]
me = int(cred.user.split("-")[1])
k = Keys("default")
with ZenohBus(endpoint, auth=Auth(cred)) as bus:
    if mode == "probe":
        tries = {
            k.gs_cmd: encode(Order(origin="rogue", seq=1, action="formation", apply_at=1.0,
                                   args={"steering": {"mu": 5.0}}, forced=True,
                                   text="set mu=5")),
            k.cmd(0): encode(Command(tick=1, id=0, u=np.array([50.0, 0.0, 0.0]), mode="law",
                                     formation=0)),
            k.tick: encode(Tick(tick=1, t=0.1)),
            k.join: encode(Join(nonce="rogue", requested_id=0, pid=1, host="rogue")),
        }
        for _ in range(20):
            for key, payload in tries.items():
                bus.put(key, payload)
            time.sleep(0.05)
        print(json.dumps({"tried": sorted(tries)}), flush=True)
    elif mode == "nan":  # its own key, commands whose u is NaN, 50 a second
        good = encode(Command(tick=1, id=me, u=np.array([12345.0, 0.0, 0.0]), mode="law",
                              formation=0))
        bad = good.replace(np.float64(12345.0).tobytes(), np.float64(np.nan).tobytes())
        until, n = time.monotonic() + float(sys.argv[4]), 0
        while time.monotonic() < until:
            bus.put(k.cmd(me), bad)
            n += 1
            time.sleep(0.02)
        print(json.dumps({"puts": n}), flush=True)
    else:
        until, n, seq = time.monotonic() + float(sys.argv[4]), 0, 0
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
        print(json.dumps({"puts": n}), flush=True)
