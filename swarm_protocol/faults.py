"""The schema of a scenario's [[faults]] entries and of a link's impairment keys (read by
:mod:`swarm_protocol.scenario`, which validates the whole file and re-exports these)."""

from __future__ import annotations

from swarm_protocol.validate import quote

__all__ = ["FAULT_HOW", "FAULT_KINDS", "FAULT_NET", "IMPAIRMENT_KEYS", "IMPAIRMENT_TIMES",
           "PROCESS_FAULTS", "check_fault"]

#: a link's impairment (world.core.impairment): delays [s], then probabilities; the keys of
#: [network], [[links]], a net fault and the console's `net`
IMPAIRMENT_TIMES = ("latency", "jitter")
IMPAIRMENT_KEYS = (*IMPAIRMENT_TIMES, "loss", "ge_p", "ge_r", "ge_loss")

FAULT_KINDS = ("remove", "ids", "add", "crash", "router", "net")
FAULT_HOW = ("leave", "kill", "hang")  # told to leave, SIGKILL, SIGSTOP
FAULT_NET = IMPAIRMENT_KEYS
#: faults of processes and radio links: only the distributed runtime has them
PROCESS_FAULTS = ("crash", "router", "net")


def check_fault(fail, where: str, f: dict, kind: str) -> None:
    """One [[faults]] entry's keys: only those of its kind, each in range."""
    own = {"remove": ("how", "hang_for"), "ids": ("how", "hang_for"),
           "add": ("init", "spread", "centre"), "crash": (), "router": ("down",),
           "net": ("agent", *FAULT_NET)}[kind]
    defaults = {"how": "leave", "down": 1.0}
    for k in ("how", "hang_for", "init", "spread", "centre", "down", "agent", *FAULT_NET):
        if k not in own and f[k] is not None and f[k] != defaults.get(k):
            fail(f"{where}.{k}", f"does not go with {kind} (its keys: "
                 + (", ".join(own) or "none") + ")")
    if f["how"] not in FAULT_HOW:
        fail(f"{where}.how", f"unknown value {quote(f['how'])}; known: " + ", ".join(FAULT_HOW))
    if f["hang_for"] is not None and (f["how"] != "hang" or not f["hang_for"] > 0):
        fail(f"{where}.hang_for", 'needs how = "hang" and a time > 0 [s sim]')
    if kind == "crash" and f["crash"] != "world":
        fail(f"{where}.crash", f'unknown value {quote(f["crash"])}; known: world')
    if kind == "router" and f["router"] != "restart":
        fail(f"{where}.router", f'unknown value {quote(f["router"])}; known: restart')
    if not f["down"] >= 0:
        fail(f"{where}.down", f"must be >= 0 [s wall], got {quote(f['down'])}")
    if kind == "net":
        if f["net"] not in ("sense", "command", "all"):
            fail(f"{where}.net", f"unknown value {quote(f['net'])}; known: all, command, sense")
        if not any(f[k] is not None for k in FAULT_NET):
            fail(where, "net needs at least one of " + ", ".join(FAULT_NET))
        for k in IMPAIRMENT_TIMES:
            if f[k] is not None and not f[k] >= 0:
                fail(f"{where}.{k}", f"must be >= 0 [s], got {quote(f[k])}")
        for k in IMPAIRMENT_KEYS[len(IMPAIRMENT_TIMES):]:
            if f[k] is not None and not 0 <= f[k] <= 1:
                fail(f"{where}.{k}", f"must be a probability in [0, 1], got {quote(f[k])}")
        if f["agent"] is not None and f["agent"] < 0:
            fail(f"{where}.agent", f"must be an agent id >= 0, got {quote(f['agent'])}")
