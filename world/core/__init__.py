"""Dynamics, integrators and neighbour search, pure (see :mod:`agent.core` for the rules)."""
