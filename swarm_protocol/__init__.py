"""The shared leaf: what every process agrees on.

The key space (:mod:`~swarm_protocol.keys`), the wire contract (:mod:`~swarm_protocol.messages`),
the transport interface and its in-memory fake (:mod:`~swarm_protocol.bus`) and the zenoh
adapter (:mod:`~swarm_protocol.zenoh_bus`), MAVLink's conventions
(:mod:`~swarm_protocol.mavlink`, :mod:`~swarm_protocol.setpoint`), the flight record's
frames (:mod:`~swarm_protocol.record`), credentials and the access-control list
(:mod:`~swarm_protocol.access`), the scenario schema and loader
(:mod:`~swarm_protocol.scenario`) and parameter validation (:mod:`~swarm_protocol.validate`).

Every other package may import this one; it imports none of them.
"""
