"""The engine: the run loop shared by ``swarm sim`` and the world process (DESIGN.md
section 2), below the process shells and above the pure cores.

* :mod:`engine.sim`: one segment of a run (the sampled or dopri5 law, the integrator, the
  actuator limit), commands from the law or from a distributed runtime;
* :mod:`engine.run`: a scenario's stages, faults and per-stage metrics, with a runtime
  (the world's processes) and a telemetry sink passed in;
* :mod:`engine.predict`: a formation change run ahead from a live state (the ground
  station's verification).

It imports no bus, rerun, pymavlink or process module (an import-linter contract).
"""
