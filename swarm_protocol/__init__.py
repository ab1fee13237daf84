"""The shared leaf: the wire contract and what every process agrees on to speak it.

The key space (:mod:`~swarm_protocol.keys`), the messages (:mod:`~swarm_protocol.messages`)
and their codec (:mod:`~swarm_protocol.codec`), the transport interface and its in-memory
fake (:mod:`~swarm_protocol.bus`) and the zenoh adapter (:mod:`~swarm_protocol.zenoh_bus`),
who may say what on it (:mod:`~swarm_protocol.access`: credentials read, the router's
access-control list), MAVLink's conventions (:mod:`~swarm_protocol.mavlink`,
:mod:`~swarm_protocol.setpoint`), the flight record's frames (:mod:`~swarm_protocol.record`),
the thesis's physical constants (:mod:`~swarm_protocol.constants`), the scenario schema
(:mod:`~swarm_protocol.scenario`; files are read by :mod:`swarm.loader`) and parameter
validation (:mod:`~swarm_protocol.validate`).

Every other package may import this one; it imports none of them.
"""
