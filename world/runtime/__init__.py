"""The parts of the world process (DESIGN.md sections 4-5), each given the bus, its keys,
the clocks and the event sink (:class:`~world.runtime.context.Context`) and the other
parts it needs, never the world:

* :mod:`~world.runtime.config`: the frozen :class:`WorldConfig`, the network from a scenario;
* :mod:`~world.runtime.membership`: who is in the swarm (joins, welcomes, refusals,
  failures by token or heartbeat, leaving, who may signal whose process);
* :mod:`~world.runtime.formations`: formations over each agent's command path (re-sent
  until acknowledged, the delivery and application reports);
* :mod:`~world.runtime.orders`: a ground station's orders (taken once, carried out by the
  handlers the world gives, answered);
* :mod:`~world.runtime.faults`: process faults, router restarts, the world's own crash,
  network changes;
* :mod:`~world.runtime.sense` and :mod:`~world.runtime.commands`: the sense downlink
  (scheduled, paced, delivered, awaited) and the command uplink (checked, delayed,
  applied, held; failsafe, stale and garbled commands);
* :mod:`~world.runtime.source`: the bus source, one control tick of the parts in order;
* :mod:`~world.runtime.router`: the router's presence, and an outage waited out;
* :mod:`~world.runtime.divergence`: the divergence watchdog on the true states;
* :mod:`~world.runtime.uav`: the UAVs' MAVLink over the command path;
* :mod:`~world.runtime.telemetry`: the status, the telemetry, the flight record's ticks;
* :mod:`~world.runtime.stats`: the runtime's counters;
* :mod:`~world.runtime.start`: the realtime start (warm-up, rehearsal, the clock's one
  message, SCHED_FIFO).

:mod:`world.process` wires them into the :class:`~engine.run.Runtime` of a distributed run.
"""
