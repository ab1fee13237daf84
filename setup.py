"""The one compiled module, _agent_native (agent/_native.c: an agent's per-message path; see
agent/native.py). A top-level module, so that a process finds the one its install built
wherever it runs (a package directory of the checkout a process starts in has none after
a plain `pip install .`). Optional: without a C compiler the install goes on without it
and agents take the Python path, with the same results. -ffp-contract=off: no fused
multiply-adds, so the C rounds each of the Python kernel's IEEE operations as Python does."""

from setuptools import Extension, setup

setup(ext_modules=[Extension("_agent_native", ["agent/_native.c"], optional=True,
                             extra_compile_args=["-O2", "-ffp-contract=off",
                                                 "-fno-fast-math"])])
