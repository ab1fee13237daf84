"""The application layer: the ``swarm`` command, the batch simulator and the benchmarks."""
