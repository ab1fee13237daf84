"""The world: physics and radio. Its pure core (:mod:`world.core`) is dynamics,
integration and sensing."""
