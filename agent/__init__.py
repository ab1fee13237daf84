"""The agent: one swarm member. Its pure core (:mod:`agent.core`) is the control law."""
