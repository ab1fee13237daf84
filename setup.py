"""The compiled modules. Top-level modules, so that a process finds the ones its install built
wherever it runs (a package directory of the checkout a process starts in has none after a
plain `pip install .`).

* _world_dynamics (world/core/_dynamics.c): the vehicle models and the RK4 hold; required.
  -ffp-contract=off: no fused multiply-adds, so the hold rounds each of RK4's IEEE operations
  as integrate.rk4_step does.
* _agent_dense (agent/_dense.c): the whole swarm's pair forces, vectorised, for the continuous
  law's right-hand side (AVX2 + FMA chosen at load time where the CPU has them), and the
  closest approaches along a step; required.
* _agent_native (agent/_native.c): an agent's per-message path, and the sampled mode's
  small-swarm kernels (every agent's pair force, a UAV swarm's guidance; see
  agent/native.py); optional: without it agents and the batch take the Python path, with the
  same results.
"""

from setuptools import Extension, setup

EXACT = ["-O2", "-ffp-contract=off", "-fno-fast-math"]

setup(ext_modules=[
    Extension("_world_dynamics", ["world/core/_dynamics.c"], extra_compile_args=EXACT),
    Extension("_agent_dense", ["agent/_dense.c"],
              extra_compile_args=["-O3", "-fno-math-errno", "-Wno-psabi"]),
    Extension("_agent_native", ["agent/_native.c"], optional=True, extra_compile_args=EXACT),
])
