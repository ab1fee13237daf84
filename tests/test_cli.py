"""``swarm sim`` as a user runs it: a real subprocess through the console script.

The result contract (DESIGN.md section 9), every ``--set`` reaching the run, ``--list``,
``--plot``, ``--out``, and one test per class of bad input, each checking that the message
is one line naming the file, the line and the key, with a non-zero exit and no run.
"""

import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

import scenarios
from engine.run import run_scenario
from swarm.loader import load_scenario


def swarm(*args, timeout=600, cwd=None):
    exe = shutil.which("swarm")
    cmd = [exe, *args] if exe else [sys.executable, "-m", "swarm", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd)


def test_help_lists_the_verbs():
    proc = swarm("--help")
    assert proc.returncode == 0
    for verb in ("sim", "up", "router", "world", "agent", "bench"):
        assert verb in proc.stdout
    proc = swarm("sim", "--help")
    for flag in ("--set", "--json", "--plot", "--out", "--list"):
        assert flag in proc.stdout
    # DESIGN.md section 9: every process takes --connect (the router: --listen, and
    # --connect for the routers it meshes with); up takes the flags
    for verb, flags in (("up", ("--set", "--headless", "--json", "--clock", "--speed",
                                "--agents", "--connect")),
                        ("router", ("--listen", "--connect")),
                        ("world", ("--set", "--connect", "--clock", "--speed")),
                        ("agent", ("--connect", "--id"))):
        proc = swarm(verb, "--help")
        assert proc.returncode == 0
        for flag in flags:
            assert flag in proc.stdout, (verb, flag)


def test_list_prints_every_scenario_name_first():
    import scenarios
    from swarm.loader import list_scenarios

    proc = swarm("sim", "--list")
    assert proc.returncode == 0
    names = [line.split()[0] for line in proc.stdout.splitlines()]
    assert names == [p.stem for p in list_scenarios(scenarios.folder())]
    assert "fig4_14_ring" in names and len(names) >= 35


def test_json_contract_and_overrides_reach_the_run(tmp_path):
    """The contract's keys, and each --set visible in the result: n, t_end, the steering
    parameters (the predicted ring moves to r +- sqrt(mu)), the integrator."""
    proc = swarm("sim", "fig4_32_pitchfork", "--json", "--set", "agents.n=12",
                 "--set", "t_end=30.0", "--set", "steering.r=3.0", "--set", "steering.mu=1.0",
                 "--set", "schedule[1].t=25.0")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert {"scenario", "n", "t_end", "final", "metrics", "stages"} <= set(out)
    assert {"positions", "velocities"} <= set(out["final"])
    assert {"min_separation", "max_control_force", "force_bound", "energy_nonincreasing",
            "collisions"} <= set(out["metrics"])
    assert out["n"] == 12 and out["t_end"] == 30.0
    assert np.asarray(out["final"]["positions"]).shape == (12, 3)
    assert [s["t0"] for s in out["stages"]] == [0.0, 20.0, 25.0]
    predicted = sorted(p["location"] for p in out["stages"][0]["pattern"]["predicted"])
    assert predicted == pytest.approx([2.0, 4.0])
    for s in out["stages"]:
        assert {"pattern", "min_separation", "x_min", "max_control_force", "force_bound",
                "energy_nonincreasing", "collisions"} <= set(s)


def test_default_run_is_the_fig4_14_ring_and_prints_a_summary():
    proc = swarm("sim", "--set", "t_end=60.0")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("fig4_14_ring: Ring formation")
    assert "ring 10 m: 50 agents at 10.0" in proc.stdout


def test_the_integration_method_is_chosen_and_stated():
    proc = swarm("sim", "fig4_13_triangle", "--json", "--set", "integration.method=sampled",
                 "--set", "t_end=20.0")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["integration"]["method"] == "sampled"
    r = np.hypot(*np.asarray(out["final"]["positions"])[:, :2].T)
    np.testing.assert_allclose(r, 2.0, atol=0.01)
    proc = swarm("sim", "fig4_13_triangle", "--set", "t_end=20.0")
    assert proc.returncode == 0, proc.stderr
    assert "integration: the continuous law" in proc.stdout and "rtol 1e-06" in proc.stdout
    proc = swarm("sim", "fig4_13_triangle", "--json", "--set", "t_end=20.0")
    out = json.loads(proc.stdout)
    assert out["integration"]["method"] == "dopri5" and out["integration"]["rtol"] == 1e-6
    r = np.hypot(*np.asarray(out["final"]["positions"])[:, :2].T)
    np.testing.assert_allclose(r, 2.0, atol=0.01)


def test_plot_and_out(tmp_path):
    png, out = tmp_path / "ring.png", tmp_path / "run"
    proc = swarm("sim", "fig5_14_failure", "--plot", str(png), "--out", str(out),
                 "--set", "t_end=80.0")
    assert proc.returncode == 0, proc.stderr
    assert f"swarm sim: wrote {png}" in proc.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    data = np.load(out / "trajectory.npz")
    assert data["positions"].shape[1:] == (30, 3)
    assert np.isnan(data["positions"][-1]).sum() == 10 * 3  # ten agents failed at 60 s
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n"] == 20 and metrics["events"][0]["event"] == "remove"


@pytest.mark.parametrize("name", ["fig4_32_pitchfork", "demo"])
def test_the_figure_has_a_panel_per_stage_and_plots_the_reported_minimum(name):
    """Fig. 4.32's reconfiguration (and the demo's four patterns): one panel per stage,
    each with the predicted equilibria drawn; the separation series bottoms exactly at
    the summary's minimum separation (the same samples); every axis has a unit; the
    actuator limit is drawn where there is one, the force bound noted where none is
    finite."""
    import matplotlib

    matplotlib.use("Agg")
    from swarm.plot import swarm_figure

    result = run_scenario(load_scenario(scenarios.folder() / f"{name}.toml",
                                        ["agents.n=12"]))
    fig = swarm_figure(result)
    panels = [ax for ax in fig.axes if ax.get_label().startswith("stage ")]
    assert [ax.get_label() for ax in panels] == [f"stage {k}"
                                                 for k in range(len(result.stages))]
    assert len(panels) == len(result.stages) >= 3
    for ax in panels:  # the predicted equilibria: dashed orange circles, or a cross
        assert any(line.get_color() == "tab:orange" for line in ax.get_lines())
    sep_ax = next(ax for ax in fig.axes if ax.get_ylabel() == "separation [m]")
    sep = sep_ax.get_lines()[0].get_ydata()
    assert np.nanmin(sep) == result.metrics()["min_separation"]
    for ax in fig.axes:
        if ax.get_label() != "final":
            assert "[" in ax.get_ylabel(), ax.get_label()
    cmd_ax = next(ax for ax in fig.axes if ax.get_ylabel().startswith("command ["))
    labels = cmd_ax.get_legend_handles_labels()[1]
    u_max = result.scenario["actuator"]["u_max"]
    assert any(lab.startswith("actuator limit") for lab in labels) == math.isfinite(u_max)
    assert any(lab.startswith("bound (Eq. 5.16): none finite") for lab in labels)
    import matplotlib.pyplot as plt

    plt.close(fig)


# ------------------------------------------------------------------------------ bad input

GOOD = """title = "test"
t_end = 2.0

[agents]
n = 4

[dynamics]
sigma = 2.0

[steering]
kind = "pitchfork_ring"
mu = -5.0
r = 2.0

[repulsion]
Cr = 1.0
Lr = 0.5
"""


@pytest.mark.parametrize(
    ("edit", "where", "message"),
    [
        # unknown key: a typo never falls back to a default
        (("Lr = 0.5", "Lr = 0.5\nZrr = 3.0"), ":18: repulsion.Zrr: unknown key", "known: "),
        (("mu = -5.0", "muu = -5.0"), ":12: steering.muu: not a parameter", "known: alpha"),
        # wrong type
        (("n = 4", 'n = "four"'), ":5: agents.n: must be a whole number", "'four'"),
        (("Cr = 1.0", "Cr = [1.0]"), ":16: repulsion.Cr: must be a number", "[1.0]"),
        # missing value
        (('kind = "pitchfork_ring"\n', ""), ":10: steering.kind: missing (required)", ""),
        (("Lr = 0.5\n", ""), ":15: repulsion.Lr: missing (required)", ""),
        # out of range
        (("Lr = 0.5", "Lr = -0.5"), ":17: repulsion.Lr: must be > 0", "-0.5"),
        (("t_end = 2.0", "t_end = -1.0"), ":2: t_end: must be > 0", ""),
        (("sigma = 2.0", "sigma = -2.0"), ":8: dynamics.sigma: must be >= 0", ""),
        # unknown names
        (('kind = "pitchfork_ring"', 'kind = "pitchfork_rnig"'), ":11: steering.kind: unknown",
         "known: "),
        # TOML syntax
        (("mu = -5.0", "mu = = -5.0"), ":12: toml:", ""),
    ],
)
def test_bad_scenario_names_file_line_and_key(tmp_path, edit, where, message):
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace(*edit))
    proc = swarm("sim", str(path))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"swarm sim: {path}{where}"), lines[0]
    assert message in lines[0]
    assert proc.stdout == ""  # nothing ran


def test_good_scenario_runs(tmp_path):
    path = tmp_path / "good.toml"
    path.write_text(GOOD)
    proc = swarm("sim", str(path), "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["n"] == 4


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("steering.mu=nan", "--set: steering.mu: must be a number, got nan"),
        ("steering.mu=abc", "--set: steering.mu: must be a number, got 'abc'"),
        ("repulsion.Lrr=1", "--set: repulsion.Lrr: unknown key"),
        ("agents.n=0", "--set: agents.n: must be >= 1"),
        ("integration.method=euler", "--set: integration.method: unknown value 'euler'"),
        ("mu", "--set: mu: expected dotted.key=value"),
        ("schedule[5].t=3", "--set: schedule[5].t: there is no schedule[5]"),
        ("runtime.heartbeat_timeout=0.15", "--set: runtime.heartbeat_timeout: must be at least "
         "twice runtime.heartbeat (0.25 s), got 0.15"),
    ],
)
def test_bad_override_names_the_key(override, message):
    proc = swarm("sim", "fig4_14_ring", "--set", override)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"swarm sim: {message}" or proc.stderr.strip().startswith(
        f"swarm sim: {message}"), proc.stderr
    assert proc.stdout == ""


def test_schedule_value_error_points_at_the_schedule_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(GOOD + "\n[[schedule]]\nt = 1.0\nsteering.r = -3.0\n")
    proc = swarm("sim", str(path))
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith(f"swarm sim: {path}:21: schedule[0].steering.r: "
                                          "must be >= 0"), proc.stderr


def test_unknown_scenario_and_verb():
    proc = swarm("sim", "fig4_14_rign")
    assert proc.returncode == 2
    assert "no scenario of that name; did you mean" in proc.stderr or "see swarm sim" in \
        proc.stderr
    proc = swarm("fly")
    assert proc.returncode == 2 and "invalid choice: 'fly'" in proc.stderr


@pytest.mark.parametrize("verb", ["world", "up"])
@pytest.mark.parametrize("value", ["120", "-1", "high"])
def test_a_bad_rt_priority_names_the_flag_and_the_range(verb, value):
    """`--rt-priority` (the realtime world's SCHED_FIFO priority) is 0 (none) to 99; anything
    else stops the process before it starts anything, naming the flag and the value."""
    proc = swarm(verb, "fig4_14_ring", *(["--headless"] if verb == "up" else []),
                 f"--rt-priority={value}")
    assert proc.returncode == 2
    assert (f"argument --rt-priority: must be 0 (none) to 99, got '{value}'"
            in proc.stderr.splitlines()[-1]), proc.stderr


def test_bench_forces_json_has_the_named_figures():
    proc = swarm("bench", "forces", "--quick", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    for case in ("dense", "sparse"):
        assert set(out[case]) == {"100", "1000", "10000"}
        for fig in out[case].values():
            for key in ("pairs_per_s", "speedup_vs_numpy", "ns_per_agent_step"):
                assert fig[key] > 0


def test_a_baseline_is_tried_from_just_under_the_size_the_one_before_reached():
    """`swarm bench runtime`'s floor and raw sweeps start one size under the size the sweep
    before them reached (one spell at that size then reads as that size's failure, not 0)."""
    from swarm.bench.runtime import _sizes_from

    ns = (10, 20, 30, 40)
    assert _sizes_from(ns, 30) == [20, 30, 40]
    assert _sizes_from(ns, 0) == _sizes_from(ns, 10) == [10, 20, 30, 40]  # nothing under it: all
    assert _sizes_from(ns, 99) == [40]


@pytest.mark.parametrize(("scenario", "extra"), [
    ("fig6_5_pco", ["--set", "t_end=600.0"]),
    ("table7_3_uav", ["--set", "t_end=30.0", "--set", "schedule=[]"]),
])
def test_plot_for_orbits_and_uavs(tmp_path, scenario, extra):
    """Chapters 6-7: the orbit in the y-z plane; the UAVs' paths, speed, heading, surfaces."""
    png = tmp_path / f"{scenario}.png"
    proc = swarm("sim", scenario, "--plot", str(png), "--quiet", *extra)
    assert proc.returncode == 0, proc.stderr
    assert f"swarm sim: wrote {png}" in proc.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


@pytest.mark.timeout(900)  # a quick run of each benchmark: runtime's takes minutes
@pytest.mark.parametrize(("what", "figures"), [
    ("runtime", ("rtt_ratio_vs_zenoh_p50", "rtt_ratio_vs_zenoh_p50_one_core",
                 "cpu_ratio_vs_zenoh_20hz", "max_agents_realtime",
                 "max_agents_realtime_floor", "max_agents_realtime_raw_zenoh",
                 "rss_mb_per_agent")),
    ("gs", ("ratio_bridge_vs_pymavlink_parse",)),
    ("telemetry", ("what",)),
    ("launch", ("demo", "faults", "launcher_kill")),
    ("fuzz", ("crashes", "inputs")),
])
def test_every_benchmark_runs_and_names_its_figures(what, figures):
    """Each `swarm bench X --quick --json` runs to its end and reports its named figures
    (a change to the runtime's protocol once broke `bench runtime` unseen: a join on the
    agent's own key)."""
    proc = swarm("bench", what, "--quick", "--json", timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    assert out["what"] == what and all(f in out for f in figures), sorted(out)
    if what == "fuzz":
        assert out["crashes"] == 0 and out["inputs"] >= 24 * 2_000
    if what == "launch":  # every process of the SIGKILLed launcher's run ended
        kill = out["launcher_kill"]
        assert kill["processes"] >= 6 and kill["orphans_at_limit"] == 0, kill
    if what == "runtime":  # the baseline's processes answered (no agent work)
        floor = out["realtime_floor"]
        assert floor["floor"] and floor["runs"]["5"]["commands_received"] > 0
        assert floor["runs"]["5"]["commands_unanswered"] == 0
        raw = out["realtime_raw_zenoh"]["runs"]["5"]  # and raw zenoh's pongs echoed
        assert raw["echoes"] == 5 * 40 and raw["missing"] == 0
        # the steady state's CPU: every agent process ran, the machine's idle share is one
        for st in (out["realtime"]["runs"]["5"]["steady"], floor["runs"]["5"]["steady"]):
            assert st["cores"]["agents"] > 0 and st["agent_cpu_us_per_tick"] > 0
            assert st["cores"]["world"] > 0 and 0 <= st["idle_pct"] <= 100
        assert 0 <= raw["idle_pct"] <= 100
    if what == "launch":
        assert out["demo"]["commands_lost"] == 0 and out["faults"]["router_run_agents_lost"] == 0


def test_the_progress_bar_shows_sim_time_rate_and_time_left():
    import io

    from swarm.cli.sim import Progress

    clock = iter([0.0, 1.0, 3.0, 3.05, 4.0]).__next__
    out = io.StringIO()
    bar = Progress(100.0, stream=out, after=2.0, clock=clock)
    bar(10.0)  # 1 s in: not yet
    assert out.getvalue() == ""
    bar(30.0)  # 3 s in: 10x real time, 70 s of sim left -> 7 s
    assert "t = 30 / 100 s" in out.getvalue() and "10x real time" in out.getvalue()
    assert "ETA 0:07" in out.getvalue() and "30.0%" in out.getvalue()
    bar(31.0)  # 50 ms later: not redrawn
    assert out.getvalue().count("\r") == 1
    bar(100.0)
    bar.done()
    assert out.getvalue().endswith("\r")


def test_no_progress_bar_when_not_a_terminal():
    proc = swarm("sim", "fig4_14_ring", "--set", "t_end=200.0")
    assert proc.returncode == 0, proc.stderr
    assert "real time  ETA" not in proc.stderr
