"""``swarm bench fuzz``: 100,000 random and mutated inputs per decoder (:mod:`swarm.fuzz`),
in one run: per target the inputs, accepted, refused (with the commonest reasons), crashes
(the target is 0) and inputs per second; the slowest input [ms] says no input makes a
decoder hang (against the median input's time: ``slowest_vs_mean``)."""

from __future__ import annotations

import time
from typing import Any

from swarm.fuzz import run, targets

__all__ = ["bench_fuzz", "table"]


def bench_fuzz(quick: bool = False, seed: int = 0) -> dict[str, Any]:
    n = 2_000 if quick else 100_000
    out: dict[str, Any] = {"what": "fuzz", "inputs_per_target": n, "seed": seed,
                           "targets": {}}
    for t in targets():
        t0 = time.perf_counter()
        (o,) = run(n, seed=seed, only=[t]).values()
        wall = time.perf_counter() - t0
        j = o.to_json()
        j["inputs_per_s"] = n / wall
        j["slowest_vs_mean"] = j["slowest_ms"] / (1e3 * wall / n)
        out["targets"][t.name] = j
    out["crashes"] = sum(j["crashes"] for j in out["targets"].values())
    out["inputs"] = sum(j["inputs"] for j in out["targets"].values())
    return out


def table(result: dict) -> str:
    rows = ["| decoder | inputs | accepted | refused | crashes | inputs/s | slowest [ms] |",
            "|---|---:|---:|---:|---:|---:|---:|"]
    for name, j in result["targets"].items():
        rows.append(f"| {name} | {j['inputs']} | {j['accepted']} | {j['rejected']} | "
                    f"{j['crashes']} | {j['inputs_per_s']:.0f} | {j['slowest_ms']:.1f} |")
    rows.append(f"\n{result['inputs']} inputs, {result['crashes']} crashes")
    return "\n".join(rows)
