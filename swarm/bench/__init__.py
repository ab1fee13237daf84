"""Benchmarks: each figure measured against a baseline in the same run."""

from __future__ import annotations


def latency_stats(ms: list[float]) -> dict[str, float]:
    """p50, p99 and max of samples [ms], and their count."""
    import numpy as np  # here: the baseline peers (swarm.bench.peers) start without it

    a = np.asarray(ms)
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()), "n": int(a.size)}
