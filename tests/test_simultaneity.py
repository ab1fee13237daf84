"""Honest simultaneity (issue 27's item 6): in realtime the world knows when each agent
applied a formation, and says so.

* the delivery lead (world.core.orders.delivery_lead): the fewest copies that reach every
  agent with 99 % probability, and not one fewer;
* realtime, 50 % and 90 % loss on the command path, real processes, access control on: a
  console's order forced past its pre-flight check with a lead shorter than the link needs.
  Every agent's own log says when it applied the formation; the world's report agrees with
  each of them: the agents late in the logs are the ones reported late, each at its log's
  time, the on-time count is the rest, and the order ends ``applied`` only if none was late
  (before, the console said "applied at t" and the order ended "delivered");
* at 90 %, the same order not forced is refused by the pre-flight check, which names the
  loss, the copies and the lead the link needs; given that lead it is accepted.
"""

import re
import threading
import time

import pytest

from ground_station.station import Station
from swarm.up import free_endpoint
from swarm_protocol.access import read_credential
from swarm_protocol.zenoh_bus import Auth, ZenohBus
from tests.runtime_util import swarm_up
from world.core.orders import DELIVERY_P, delivery_lead

RING = "fig4_14_ring"
N = 10


@pytest.mark.parametrize("n, loss", [(1, 0.5), (10, 0.5), (10, 0.9), (100, 0.3)])
def test_the_delivery_lead_is_the_fewest_copies_that_reach_every_agent(n, loss):
    need = delivery_lead(n, loss, delay=0.05, period=0.02)
    k = need.copies
    assert (1 - loss**k) ** n >= DELIVERY_P > (1 - loss ** (k - 1)) ** n
    assert need.lead == pytest.approx(k * 0.02 + 0.05)
    assert delivery_lead(n, 0.0, 0.05, 0.02).copies == 1
    assert delivery_lead(n, 1.0, 0.05, 0.02).lead == float("inf")


def _console(endpoint, lines, seen):
    """on_start: a ground station in this process (the run's gs credentials) that waits for
    sim time 3 s, then sends each line (``(command, lead[, not before])``: the command at=
    lead seconds after the world's time, once sim time has passed ``not before``:
    a formation change's pre-flight check uses the swarm's measured speed) and, for each
    delivered formation, waits for its application report. An apply time the world's
    clock passed meanwhile (a busy machine) is asked again, later."""

    def go(procs):
        try:
            auth = Auth(read_credential(procs.run_dir / "credentials" / "gs"))
            with ZenohBus(endpoint, retry=20.0, auth=auth) as bus:
                st = Station(bus)
                try:
                    st.wait_world(60.0)
                    while st.telemetry is None or st.telemetry.t < 3.0:
                        time.sleep(0.01)
                    for command, lead, *after in lines:
                        while after and st.telemetry.t < after[0]:  # the swarm settles
                            time.sleep(0.01)
                        for _ in range(5):
                            out = st.run(_with_at(command, lead))
                            if "is not after the world's time" not in out.text:
                                break
                        seen.append(out.text)
                        later = st.applies_later(out)
                        if later is not None:
                            seen.append(st.application(out.order, later).text)
                finally:
                    st.close()
        except Exception as exc:  # shown by the test
            seen.append(f"error: {exc!r}")

    return lambda procs: threading.Thread(target=go, args=(procs,), daemon=True).start()


def _with_at(command, lead):
    """``set mu=-4 --force`` -> ``set mu=-4 at=+0.06s --force`` (from the world's time
    when the station sends it, after its verification)."""
    words = command.split()
    flags = [w for w in words if w.startswith("--")]
    return " ".join([w for w in words if not w.startswith("--")] + [f"at=+{lead:g}s", *flags])


def _applied_in_logs(run_dir, seq):
    """{agent: the sim time its own log says it applied formation seq}."""
    out = {}
    for a in range(N):
        m = re.search(rf"formation {seq} applied at t = ([0-9.e+-]+) s",
                      (run_dir / f"agent-{a}.log").read_text())
        if m:
            out[a] = float(m.group(1))
    return out


@pytest.mark.timeout(400)
@pytest.mark.parametrize("loss, lead", [(0.5, 0.06), (0.9, 0.2)])
def test_realtime_lossy_command_path_reports_each_agents_apply_time_as_its_log_does(
        tmp_path, loss, lead):
    """Realtime, 10 agents, ``loss`` on the command path both ways, an order forced with
    ``lead`` [s] (the link needs more): the report against the agents' logs. At 90 %, then,
    the same change not forced, once the swarm has settled: refused 0.3 s ahead (the link
    needs 66 copies, 1.32 s at 50 Hz, or more where the measured loss is worse), accepted
    2 s ahead."""
    endpoint, seen = free_endpoint(), []
    lines = [("set mu=-4 --force", lead)]
    if loss == 0.9:
        lines += [("set mu=-3", 0.3, 5.5), ("set mu=-3", 2.0)]
    over = [f"agents.n={N}", f"t_end={6.0 if loss == 0.5 else 9.0}",
            f"network.command_loss={loss}", "network.seed=3", "runtime.telemetry_dt=0.02"]
    got = swarm_up(RING, over, tmp_path, connect=endpoint, clock="realtime",
                   on_start=_console(endpoint, lines, seen))
    assert not [s for s in seen if s.startswith("error")], seen
    if loss == 0.9:
        refused = next((s for s in seen if s.startswith("order 2 ")), None)
        accepted = next((s for s in seen if s.startswith("order 3 ")), None)
        assert refused is not None and accepted is not None, seen
        need = delivery_lead(N, 0.9, 0.0, 0.02)
        assert "refused" in refused and "at: " in refused, seen
        # the worst link's loss: as configured, or as measured if that is worse
        m = re.search(r"loss (\d+)%.* only after (\d+) copies", refused)
        assert m and int(m.group(1)) >= 90 and int(m.group(2)) >= need.copies, refused
        assert "99 %" in refused and "--force" in refused, refused
        assert "order 3 delivered" in accepted or "order 3 applied" in accepted, seen
    # the first order not refused (one whose apply time the clock passed is asked again)
    order = next(o for o in got["runtime"]["orders"] if o["state"] != "refused")
    assert got["runtime"]["formations"], (seen, order)
    f = got["runtime"]["formations"][0]
    apply_at, seq = f["apply_at"], f["seq"]
    logs = _applied_in_logs(tmp_path / "run", seq)
    assert sorted(logs) == list(range(N)), logs  # every agent applied it, once
    late_logs = {a: t for a, t in logs.items() if t > apply_at + 1e-6}
    late_events = {e["agent"]: e["applied_at"] for e in got["events"]
                   if e["event"] == "late" and e["formation"] == seq}
    assert sorted(late_events) == sorted(late_logs), (late_events, late_logs)
    for a, t in late_logs.items():
        assert late_events[a] == pytest.approx(t, abs=1e-6)
    on_time = N - len(late_logs)
    if late_logs:
        assert order["state"] == "late", order
        assert f"{on_time} of {N} agents applied it at t = {apply_at:g} s" in order["text"]
    else:
        assert order["state"] == "applied" and f"by all {N}" in order["text"], order
    # what the console printed: delivered (no claim), then the world's report
    k = order["seq"]
    assert seen[0].startswith((f"order {k} delivered", f"order {k} late")), seen
    assert f"order {k} {order['state']}: {order['text']}" in seen[:2], seen
