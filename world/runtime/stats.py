"""The distributed run's counters (:class:`Stats`) and their JSON (the ``runtime`` object
of ``swarm world``'s result, DESIGN.md section 5)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["SAMPLES", "Stats", "percentiles"]

SAMPLES = 200_000  # latency samples kept per run


@dataclass
class Stats:
    """Counts over the run (messages, losses, ticks in failsafe) and latency samples."""

    late: int = 0  # lockstep: commands missing at the deadline
    sense_sent: int = 0
    sense_lost: int = 0
    cmd_received: int = 0
    cmd_lost: int = 0
    failsafe: int = 0
    stale: int = 0  # vehicle-ticks flown in failsafe: its command older than command_timeout
    stale_episodes: int = 0  # times a vehicle went over it
    unanswered: int = 0  # sense messages delivered whose command never came
    from_removed: int = 0  # messages from agents already removed (a hung one's backlog)
    outages: list = field(default_factory=list)  # [s wall] each router outage
    #: [s wall] sense sent -> its command back (per command), and, in realtime, how late a
    #: packet left against its scheduled arrival (the injected latency's fidelity)
    loop: list = field(default_factory=list)
    delivery_error: list = field(default_factory=list)

    @property
    def drop_rate(self) -> float:
        """The fraction of sense messages the downlinks lost so far."""
        return self.sense_lost / self.sense_sent if self.sense_sent else 0.0

    def sample(self, samples: list, value: float) -> None:
        """One latency sample [s wall], up to SAMPLES per list."""
        if len(samples) < SAMPLES:
            samples.append(value)

    def to_json(self, bad: dict[str, int]) -> dict[str, Any]:
        """The counters (``bad``: bad messages per sender) and latency percentiles."""
        return {"bad_messages": sum(bad.values()), "bad_senders": len(bad),
                "late_commands": self.late,
                "sense_sent": self.sense_sent, "sense_lost": self.sense_lost,
                "commands_received": self.cmd_received, "commands_lost": self.cmd_lost,
                "commands_unanswered": self.unanswered,
                "failsafe_ticks": self.failsafe,
                "stale_ticks": self.stale, "command_timeouts": self.stale_episodes,
                "from_removed": self.from_removed, "outages": list(self.outages),
                "loop_ms": percentiles(self.loop),
                "delivery_error_ms": percentiles(self.delivery_error)}


def percentiles(samples: list[float]) -> dict[str, float] | None:
    """p50, p99 and max of wall-time samples [s], in ms (None: no sample)."""
    if not samples:
        return None
    a = 1e3 * np.asarray(samples)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "n": int(a.size)}
