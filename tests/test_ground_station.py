"""The ground station: its command language, pre-flight checks and missions (pure), and,
with real processes and a real router on 127.0.0.1 (lockstep): missions equal to the batch
scenario, reliable commands under 50 % loss, refusals, and the console in a pseudo-terminal.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
from pathlib import Path

import pexpect
import pytest

from engine.run import build_plan
from ground_station.core.commands import CommandError, parse
from ground_station.core.mission import load_mission, parse_mission
from ground_station.core.preflight import preflight
from swarm.up import free_endpoint, up_scenario
from swarm_protocol.bus import Inbox
from swarm_protocol.keys import Keys
from swarm_protocol.messages import Event, decode
from swarm_protocol.scenario import ScenarioError, merge_change, stages
from swarm_protocol.validate import ParameterError
from swarm_protocol.zenoh_bus import ZenohBus
from tests.runtime_util import batch_json, gs_auth, gs_bus_auth, rel_diff, scenario
from tests.screen import Screen
from world.core.orders import plan_formation

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
RING = scenario("fig4_14_ring")
RING_TABLES = stages(RING)[0].tables


# ------------------------------------------------------------------ the command language


@pytest.mark.parametrize(("line", "word"), [
    ("sett mu=1", "did you mean 'set'"), ("set mux=1", "did you mean 'mu'"),
    ("set mu=nan", "NaN"), ("set mu=abc", "'abc' is not a number"),
    ("set mu", "expected NAME=VALUE"), ("set", "at least one"),
    ("set mu=1 mu=2", "given twice"), ("set mu=1 at=+1s at=3", "at: given twice"),
    ("set mu=1 at=-2", "at: must be"), ("set bogus.Cr=1", "unknown table"),
    ("net loss=1.5", "probability"), ("net latency=-1ms", "time >= 0"),
    ("net foo=1", "foo: unknown"), ("net agent=3", "at least one"),
    ("kill", "give the agent ids"), ("kill x", "'x' is not a whole number"),
    ("add 0", "[1, 1000]"), ("pattern rng", "did you mean 'ring'"),
    ("pattern double_ring mu=-1", "mu > 0"), ("orient psi=3", "phi= and theta="),
    ("obstacle add 1,2", "is not X,Y,Z"), ("obstacle remove 0", "there are 0"),
    ("status now", "takes no arguments"), ("pause --force", "--force applies"),
    ("help sett", "no such command"), ("", "empty command"),
    ("setpoint 1 x=1 y=2 climb=1", "climb: a position takes h="),
    ("setpoint 1 vx=1 vy=0 h=30", "h: a velocity takes climb="),
    ("setpoint 1 x=1 y=2 hh=3", "hh: unknown"), ("setpoint 1 x=1 y=2 h=nan", "NaN"),
])
def test_a_bad_command_is_one_line_naming_the_word_at_fault(line, word):
    with pytest.raises(CommandError) as exc:
        parse(line, RING_TABLES)
    assert word in str(exc.value) and "\n" not in str(exc.value)


def test_commands_become_schedule_changes_with_units():
    assert parse("setpoint 2 x=100 y=50 h=40").args == {
        "id": 2, "yaw": None, "up": 40.0, "position": [100.0, 50.0]}
    assert parse("setpoint 2 vx=0 vy=13 yaw=90deg climb=1").args == {
        "id": 2, "yaw": pytest.approx(math.pi / 2), "up": 1.0, "velocity": [0.0, 13.0]}
    assert parse("setpoint 2 x=100 y=50").args["up"] is None  # the altitude held
    assert parse("set mu=5 r=3.5 at=+1s", RING_TABLES).change == {
        "steering": {"mu": 5.0, "r": 3.5}}
    p = parse("set repulsion.Cr=2 sigma=1 at=40 --force", RING_TABLES)
    assert p.change == {"repulsion": {"Cr": 2.0}, "dynamics": {"sigma": 1.0}}
    assert (p.at, p.force) == (("abs", 40.0), True)
    assert parse("net latency=100ms jitter=20ms loss=20% agent=3 path=command").args == {
        "latency": 0.1, "jitter": 0.02, "loss": 0.2, "agent": 3, "path": "command"}
    assert parse("pattern sphere mu=1 r=4").change == {
        "steering": {"kind": "pitchfork_sphere", "mu": 1.0, "r": 4.0}}
    # the same kind keeps the parameters not given
    assert parse("pattern double_ring mu=2", RING_TABLES).change["steering"] == {
        "kind": "pitchfork_ring", "mu": 2.0, "r": 10.0, "alpha": RING_TABLES["steering"][
            "alpha"]}
    assert parse("orient phi=45 theta=30").change == {
        "steering": {"phi_deg": 45.0, "theta_deg": 30.0}}
    ob = parse("obstacle add 1,2,0 C=3", RING_TABLES).change["obstacles"]
    assert ob == [{"centre": [1.0, 2.0, 0.0], "C_ob": 3.0, "L_ob": 1.0}]


# ------------------------------------------------------------------ pre-flight checks


def _context(sc):
    return {k: dict(sc[k]) for k in ("dynamics", "actuator", "safety")}


def test_preflight_table5_1_eq5_13_holds_or_does_not_apply():
    """Table 5.1 (bounded ring, m = 10 kg, sigma = 0.5): V_m = sup|grad U^S| / sigma; Eq.
    5.13 holds for C_r = 1; for C_r = 0.01, 2 C_r = 0.02 <= m V_m^2 = 0.104, so X_min would
    be negative and the condition does not apply (it assures nothing, and says so)."""
    sc = scenario("table5_1_bounded")
    model, _, plan = build_plan(sc)
    tables = plan[0][0].tables
    ok = preflight(model.name, tables, _context(sc))
    assert ok.safe and ok.checks[0].ok is True, ok.lines()
    bad = preflight(model.name, merge_change(tables, {"repulsion": {"Cr": 0.01}}),
                    _context(sc))
    eq = next(c for c in bad.checks if c.name == "Eq. 5.13")
    assert eq.ok is None and eq.text.startswith("does not apply")
    assert "2 C_r = 0.02 <= m V_m^2 = 0.104" in eq.text
    v = bad.numbers["V_m"]
    assert v == pytest.approx(bad.numbers["steering_force_sup"] / 0.5, rel=1e-12)


def test_preflight_force_bound_against_the_actuator_limit():
    """Eq. 5.16 against u_max: Table 6.1's LEO swarm passes at its own limit and fails when
    the limit is a hundredth of its bound."""
    sc = scenario("table6_1_leo")
    model, _, plan = build_plan(sc)
    tables = plan[0][0].tables
    rep = preflight(model.name, tables, _context(sc), v_measured=0.01)
    bound = rep.numbers["force_bound"]
    tight = _context(sc) | {"actuator": {"u_max": bound / 100}}
    bad = preflight(model.name, tables, tight, v_measured=0.01)
    assert "Eq. 5.16" in bad.reasons and "> actuator limit" in bad.reasons


def test_preflight_a_bad_value_is_a_parameter_error():
    with pytest.raises(ParameterError, match="Lr"):
        preflight("point_mass", merge_change(RING_TABLES, {"repulsion": {"Lr": -1.0}}),
                  _context(RING))


# ------------------------------------------------------------------ missions


@pytest.mark.parametrize("path", sorted(MISSIONS.glob("*.toml")), ids=lambda p: p.stem)
def test_each_shipped_mission_reproduces_its_scenarios_schedule(path):
    """Stepping through the mission from the scenario's first stage gives every stage's
    tables of the scenario's own schedule, at the same times."""
    m = load_mission(path)
    sc = scenario(m.scenario)
    st = stages(sc)
    assert [s.t for s in m.steps] == [s.t0 for s in st[1:]]
    tables = st[0].tables
    for step, stage in zip(m.steps, st[1:], strict=True):
        tables = merge_change(tables, parse(step.do, tables).change)
        assert tables == stage.tables


@pytest.mark.parametrize(("text", "where"), [
    ('scenario = "x"\n[[step]]\nt = 1\ndo = "status"\n', "m.toml:4: step[0].do"),
    ('scenario = "x"\n[[step]]\nt = 2\ndo = "set mu=1"\n[[step]]\nt = 1\ndo = "pause"\n',
     "m.toml:6: step[1].t"),
    ('scenario = "x"\n[[step]]\nt = 1\ndo = "set mu=1 at=+1s"\n', "step[0].do"),
    ('scenario = "x"\nfoo = 1\n[[step]]\nt = 1\ndo = "pause"\n', "m.toml:2: foo"),
    ('[[step]]\nt = 1\ndo = "pause"\n', "scenario"),
])
def test_a_bad_mission_names_file_line_and_key(text, where):
    with pytest.raises(ScenarioError) as exc:
        parse_mission(text, "m.toml")
    assert where in str(exc.value)


def test_an_order_applies_after_now_after_pending_and_not_on_a_schedule_tick():
    sched = [{"t": 10.0, "steering": {"r": 5.0}}]
    ch = {"steering": {"mu": 1.0}}
    t, tables = plan_formation(2.0, 0.1, 12.04, ch, RING_TABLES, [], sched)
    assert t == pytest.approx(12.1)  # the next control tick
    assert tables["steering"]["r"] == 5.0 and tables["steering"]["mu"] == 1.0
    for now, at, pending, sched_, key in [(2.0, 1.0, [], [], "not after the world's"),
                                          (2.0, 5.0, [(6.0, RING_TABLES)], [], "pending"),
                                          (2.0, 10.0, [], sched, "schedule")]:
        with pytest.raises(ParameterError, match=key):
            plan_formation(now, 0.1, at, ch, RING_TABLES, pending, sched_)


# ------------------------------------------------------------------ distributed runs


def _formations_applied_at_once(got, n):
    for f in got["runtime"]["formations"]:
        assert f["agents_switched"] == n, f
        assert f["switched_at"] == [pytest.approx(f["apply_at"], abs=1e-9)], f


def test_mission_fig4_32_through_the_distributed_runtime_equals_the_batch_scenario(
        tmp_path):
    """Fig. 4.32 as a mission (the scenario without its schedule, the two reconfigurations
    sent by `swarm gs mission`): 12 agents, 20 Hz control; final positions 1e-9 relative,
    every stage's pattern error 1e-9 relative, each command applied by every agent at its
    sim time."""
    over = ["agents.n=12", "control.dt=0.05"]
    got = up_scenario("fig4_32_pitchfork", [*over, "schedule=[]"], tmp_path / "run",
                      connect=free_endpoint(), mission=str(MISSIONS / "fig4_32_pitchfork.toml"))
    ref = batch_json("fig4_32_pitchfork", over)
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) <= 1e-9
    assert len(got["stages"]) == len(ref["stages"]) == 3
    for g, r in zip(got["stages"], ref["stages"], strict=True):
        assert (g["t0"], g["t1"]) == (r["t0"], r["t1"])
        assert g["pattern"]["pattern_error"] == pytest.approx(r["pattern"]["pattern_error"],
                                                              rel=1e-9, abs=1e-12)
    _formations_applied_at_once(got, 12)
    assert [o["state"] for o in got["runtime"]["orders"]] == ["applied"] * 3


def test_commands_with_50_percent_loss_on_the_command_path_apply_once_and_at_once(tmp_path):
    """50 % loss both ways on the command path (formations out, acknowledgements back): the
    world re-sends until acknowledged, every agent applies each formation exactly at its
    sim time, and since sensing is not impaired the run equals the batch one (1e-9)."""
    over = ["agents.n=12", "control.dt=0.05"]
    got = up_scenario("fig4_32_pitchfork", [*over, "schedule=[]", "network.command_loss=0.5",
                                            "network.seed=7"], tmp_path / "run",
                      connect=free_endpoint(), mission=str(MISSIONS / "fig4_32_pitchfork.toml"))
    ref = batch_json("fig4_32_pitchfork", over)
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) <= 1e-9
    _formations_applied_at_once(got, 12)
    fs = got["runtime"]["formations"]
    assert all(f["copies_lost"] > 0 and f["acks_lost"] > 0 for f in fs), fs
    assert all(f["copies_sent"] > 12 for f in fs)  # re-sent
    for log in (tmp_path / "run").glob("agent-*.log"):  # once each
        text = log.read_text()
        assert text.count("formation 1 applied") == 1 and text.count("formation 2 applied") == 1


def _gs(endpoint: str, tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    """`swarm gs ARGS` on the run in tmp_path/run, with its ground-station credentials."""
    return subprocess.run([sys.executable, "-m", "swarm", "gs", *args, "--connect", endpoint,
                           *gs_auth(tmp_path)], capture_output=True, text=True, timeout=120)


def _console(endpoint: str, history: Path, tmp_path: Path) -> pexpect.spawn:
    """`swarm gs` (the interactive console) in a pseudo-terminal, as a user runs it, at its
    first prompt."""
    child = pexpect.spawn(sys.executable, ["-m", "swarm", "gs", "--connect", endpoint,
                                           "--history", str(history), *gs_auth(tmp_path)],
                          encoding="utf-8", timeout=60, dimensions=(40, 160),
                          env={**os.environ, "PROMPT_TOOLKIT_NO_CPR": "1"})
    child.expect("gs>")
    return child


def _in_thread(seen: dict, script, after):
    """An on_start callback for up_scenario: script() in a thread (an exception lands in
    seen["error"], for the test to show), then after()."""
    def on_start(procs):
        def go():
            try:
                script()
            except Exception as exc:
                seen["error"] = repr(exc)
            finally:
                after()

        threading.Thread(target=go, daemon=True).start()

    return on_start


def test_console_refusal_force_and_the_real_prompt_in_a_pseudo_terminal(tmp_path):
    """A paused 4-agent bounded ring (Table 5.1's): the console (prompt_toolkit in a pty)
    shows the fleet, completes a command, rejects a typo, sends `set r=20` and sees it
    delivered; `swarm gs exec` refuses a change the prediction shows colliding (C_r
    1e-4 on a 5 cm ring: the batch simulator from the live state, with its numbers; exit
    1, a refusal event) and sends it with --force (flagged); an unknown agent id is refused; then
    resume, and the run ends with both changes applied by every agent at their ticks.
    The world's answer to the console's own order is not printed a second time; `swarm gs`
    with its output piped prints plain lines."""
    endpoint = free_endpoint()
    seen: dict = {}

    def script():
        child = _console(endpoint, tmp_path / "hist", tmp_path)
        screen = Screen(child)
        child.sendline("status")
        child.expect("formation 0")
        child.expect("gs>")
        child.send("pat\t")  # tab completion
        child.expect("pattern")
        child.sendcontrol("u")
        child.sendline("sett r=20")
        child.expect("unknown command; did you mean 'set'")
        child.sendline("set r=20 at=+2s")
        child.expect("delivered: every live agent \\(4\\)")
        child.sendline("quit")
        child.expect(pexpect.EOF)
        seen["console"] = screen.text
        # without a terminal (stdout piped): plain lines, no prompt, bar or escape codes
        seen["plain"] = subprocess.run(
            [sys.executable, "-m", "swarm", "gs", "--connect", endpoint, *gs_auth(tmp_path)],
            input="status\nsett r=1\nquit\n", capture_output=True, text=True, timeout=120)
        with ZenohBus(endpoint, auth=gs_bus_auth(tmp_path)) as bus:  # the refusal: an event
            inbox = Inbox()
            bus.subscribe(Keys().event, inbox)
            r = _gs(endpoint, tmp_path, "exec", "set repulsion.Cr=0.0001 r=0.05")
            seen["refused"] = (r.returncode, r.stdout)
            item = inbox.get(5.0)
            while item is not None:
                ev = decode(item[1], Event)
                seen.setdefault("events", []).append((ev.kind, ev.text))
                item = inbox.get(0.5)
        r = _gs(endpoint, tmp_path, "exec", "set repulsion.Cr=0.0001 r=0.05 at=+3s --force")
        seen["forced"] = (r.returncode, r.stdout)
        r = _gs(endpoint, tmp_path, "exec", "kill 99")
        seen["kill"] = (r.returncode, r.stdout)

    def after():
        seen["resume"] = _gs(endpoint, tmp_path, "exec", "resume").returncode

    got = up_scenario("table5_1_bounded", ["agents.n=4", "t_end=20.0", "schedule=[]"],
                      tmp_path / "run",
                      connect=endpoint, paused=True, on_start=_in_thread(seen, script, after))
    assert "error" not in seen, seen
    assert seen["resume"] == 0
    # the world's answer to this console's own order is not printed again (checked
    # against a station that does not filter its own origin)
    assert "delivered: every live agent (4)" in seen["console"]
    assert "order: order 1 'set r=20 at=+2s' accepted" not in seen["console"]
    plain = seen["plain"]
    assert plain.returncode == 0 and "\x1b" not in plain.stdout and "gs>" not in plain.stdout
    assert "formation 0 (bounded_ring)" in plain.stdout
    assert "unknown command; did you mean 'set'" in plain.stdout
    code, out = seen["refused"]
    assert code == 1 and "refused" in out and "predicted collision: separation" in out
    assert any(k == "refusal" and "predicted collision" in t for k, t in seen["events"])
    code, out = seen["forced"]
    assert code == 0 and "FORCED" in out
    code, out = seen["kill"]
    assert code == 1 and "no live agent with id 99" in out
    orders = got["runtime"]["orders"]
    forced = [e for e in got["events"] if e.get("forced")]
    assert len(forced) == 1 and "Cr=0.0001" in forced[0]["text"]
    assert [s["steering"]["r"] for s in got["stages"]] == [25.0, 20.0, 0.05]
    assert got["stages"][2]["t0"] == pytest.approx(got["stages"][1]["t0"] + 1.0)
    _formations_applied_at_once(got, 4)
    assert any(o["state"] == "refused" and "99" in o["text"] for o in orders)
    assert not math.isnan(got["metrics"]["min_separation"])
    assert (tmp_path / "hist").read_text().count("set r=20") == 1


def test_console_add_starts_agents_that_join_the_fleet(tmp_path):
    """`add 2` typed at the real prompt (pty) on a paused 3-agent swarm: the world asks the
    launcher for two agent processes; after `resume` they join and `status` shows a fleet
    of 5 live agents (their joins printed above the prompt as events); the run's record
    has both mid-run joins."""
    endpoint = free_endpoint()
    seen: dict = {}

    def script():
        child = _console(endpoint, tmp_path / "hist", tmp_path)
        child.sendline("add 2")
        child.expect("applied: 2 agent processes asked for")
        child.expect("gs>")
        child.sendline("resume")
        child.expect("running at")
        for _ in range(2):  # the joins print above the prompt as events
            child.expect(r"join: agent [34] joined mid-run")
        for _ in range(40):  # the world's status goes out every 0.5 s
            child.sendline("status")
            if child.expect(["ok: 5", "gs>"]) == 0:
                seen["five"] = True
                break
            child.expect(pexpect.TIMEOUT, timeout=0.25)
        child.expect("gs>")
        child.sendline("quit")
        child.expect(pexpect.EOF)

    got = up_scenario("table5_1_bounded", ["agents.n=3", "t_end=150.0", "schedule=[]"],
                      tmp_path / "run", connect=endpoint, paused=True,
                      on_start=_in_thread(seen, script,
                                          lambda: _gs(endpoint, tmp_path, "exec", "resume")))
    assert "error" not in seen, seen
    assert seen.get("five"), seen
    joins = [e for e in got["events"] if e["event"] == "join" and "agent" in e]
    assert len(joins) == 5 and sum("mid-run" in e["text"] for e in joins) == 2
    assert got["n"] == 5


def test_help_names_the_laws_parameters_and_the_patterns_completion_offers():
    """`help set` lists the parameters valid for the law in force, with an example;
    `help pattern` lists every name tab completion offers, and no other."""
    import re

    from ground_station.console import GsCompleter
    from ground_station.core.commands import help_text as _help

    text = _help("set", RING_TABLES)
    names = re.search(r"parameters of the law in force \((\w+)\): (.*)", text)
    assert names and names.group(1) == RING_TABLES["steering"]["kind"]
    assert {"mu", "r", "alpha", "Cr", "Lr"} <= set(names.group(2).split(", "))
    assert "example: set mu=0.5" in text
    assert "(no world heard yet)" in _help("set", None)
    helped = set()
    for line in _help("pattern").splitlines():
        if line.startswith(("  patterns: ", "  or a steering kind: ")):
            helped |= set(line.split(": ", 1)[1].split(", "))

    class _Quiet:
        status = None

    assert helped == set(GsCompleter(_Quiet())._words("pattern", 1))


def test_history_lists_what_was_typed_and_marks_failures():
    """`history` shows each command typed, a failed one marked FAILED with its reason
    (one the parser refused included); help and history themselves are not listed."""
    from ground_station.station import Station
    from swarm_protocol.bus import MemoryBus

    st = Station(MemoryBus().peer())
    try:
        st.run("help")
        st.run("sett r=20")
        st.run("help set")
        out = st.run("history").text.splitlines()
    finally:
        st.close()
    assert len(out) == 1 and out[0].split()[0] == "1"
    assert "sett r=20  FAILED: error: " in out[0] and "did you mean 'set'" in out[0]


def test_the_console_is_not_told_its_own_events_twice():
    """A refusal the station puts on the bus comes back on its own subscription; the
    console (on_event) is not given it again (it printed the outcome), but an event from
    anyone else with the same words is."""
    import time

    from ground_station.station import Station
    from swarm_protocol.bus import MemoryBus
    from swarm_protocol.messages import Event, encode

    hub = MemoryBus()
    got: list = []
    st = Station(hub.peer(), on_event=lambda e: got.append((e.kind, e.text)))
    other = hub.peer()
    try:
        st.event("refusal", "refused 'set mu=9': predicted collision")
        other.put(Keys().event, encode(Event(t=0.0, kind="refusal", agent=-1,
                                             text="refused 'set mu=9': predicted collision")))
        other.put(Keys().event, encode(Event(t=0.0, kind="join", agent=3, text="agent 3")))
        end = time.monotonic() + 5.0
        while len(got) < 2 and time.monotonic() < end:
            time.sleep(0.01)
        time.sleep(0.2)
    finally:
        st.close()
    assert got == [("refusal", "refused 'set mu=9': predicted collision"), ("join", "agent 3")]


def test_a_pattern_from_another_law_says_what_it_needs_with_an_example():
    """`pattern hopf` under the clusters law names the parameter it needs and an example;
    every pattern's example is a command that parses from another kind's law; an unknown
    name lists the law's own parameters."""
    from ground_station.core.commands import PATTERNS, pattern_example

    clusters = {"steering": {"kind": "pitchfork_clusters", "mu_x": 4.0}}
    with pytest.raises(CommandError) as err:
        parse("pattern hopf", clusters)
    assert "needs mu=" in str(err.value) and "e.g. pattern hopf mu=-5" in str(err.value)
    for name in PATTERNS:
        assert parse(pattern_example(name), clusters).change["steering"]["kind"] == \
            PATTERNS[name][0]
    with pytest.raises(CommandError) as err:
        parse("set mu=abc", clusters)
    assert "takes mu_x, mu_y, mu_z" in str(err.value)
