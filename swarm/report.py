"""What ``swarm sim`` prints and saves: the human summary, ``--out DIR``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from agent.core.build import SPEED_HEADING_MODELS
from engine.run import RunResult


def _fmt(v, unit: str = "", digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}g}{unit}"


def _x_min(v) -> str:
    """A minimum-separation bound: a negative X_min assures nothing (the condition of Eq.
    5.13 or 5.26 fails), so it is not printed as if it were one."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return _fmt(v, " m") if v > 0 else f"none assured ({v:.3g} m < 0)"


def _pattern_text(p: dict | None) -> str:
    if not p:
        return "no predicted equilibrium"
    parts = []
    for g in p["groups"]:
        if "mean_radius" in g:
            parts.append(f"{g['kind']} {g['location']:.3g} m: {g['count']} agents at "
                         f"{g['mean_radius']:.3f} m")
        else:
            loc = ", ".join(f"{v:.3g}" for v in np.ravel(g["location"]))
            parts.append(f"{g['kind']} ({loc}): {g['count']} agents")
    return "; ".join(parts) + f"; pattern error {p['pattern_error']:.3g} m"


def human_summary(result: RunResult, wall_s: float) -> str:
    sc = result.scenario
    lines = [
        f"{sc.name}: {sc['']['title']}",
        f"  {sc['agents']['n']} agents, {sc['dynamics']['model']}, 0 -> {sc.t_end:g} s sim in "
        f"{wall_s:.1f} s wall ({sc.t_end / max(wall_s, 1e-9):,.0f}x real time)",
        f"  {integration_text(result.integration)}",
    ]
    for ev in result.events:
        lines.append(f"  t = {ev['t']:g} s: {ev['event']} agents {ev['ids']}")
    return "\n".join(lines + stage_lines(result.stages, result.model_name))


def integration_text(info: dict) -> str:
    """How a run was integrated, one line (RunResult.integration)."""
    if not info:
        return "integration: not recorded"
    if info["method"] == "dopri5":
        how = (f"the continuous law, adaptive Dormand-Prince 5(4) (ode45's method), rtol "
               f"{info['rtol']:g}, atol {info['atol']:g}, {info['steps']:,} steps")
    else:
        how = (f"sampled control every {info['control_dt']:g} s (command held), RK4 at "
               f"{info['dt']:g} s")
    return f"integration: {how}; error estimate {info['error_estimate']:.2g}"


def stage_lines(stages: list[dict], model_name: str) -> list[str]:
    """Each stage's pattern, separation and force against the theory (the JSON's
    ``stages``), two lines per stage."""
    lines = []
    eq = "5.26" if model_name in SPEED_HEADING_MODELS else "5.13"
    for s in stages:
        params = ", ".join(f"{k}={v:g}" for k, v in s["steering"].items()
                           if isinstance(v, int | float) and not isinstance(v, bool)
                           and k not in ("phi_deg", "theta_deg"))
        lines.append(f"  stage {s['index']} [{s['t0']:g}, {s['t1']:g}] s, "
                     f"{s['steering']['kind']} {params}, {s['n']} agents")
        lines.append(f"    {_pattern_text(s['pattern'])}")
        energy = {None: "no claim", True: "non-increasing", False: "ROSE"}[
            s["energy_nonincreasing"]]
        lines.append(
            f"    min separation {_fmt(s['min_separation'], ' m')} (X_min {eq} "
            f"{_x_min(s['x_min'])}, head-on {_x_min(s['x_min_head_on'])}, static "
            f"{_x_min(s['x_min_static'])}), max command {_fmt(s['max_control_force'])} (bound "
            f"{_fmt(s['force_bound'])}), energy {energy}, collisions {s['collisions']}")
    return lines


def up_summary(out: dict, wall_s: float, model_name: str) -> str:
    """`swarm up`'s result (the JSON contract) for a person: what ran, each stage against
    the theory, and the runtime's counters that say whether the swarm kept up."""
    rt = out["runtime"]
    loop = rt["loop_ms"]
    lp = f"; loop p50 / p99 {loop['p50']:.1f} / {loop['p99']:.1f} ms" if loop else ""
    faults = [e for e in out["events"] if e["event"] in ("fault", "fail", "join",
                                                          "router_lost", "router_back")]
    head = [f"{out['scenario']}: {out['n']} agents at t = {out['t_end']:g} s in {wall_s:.1f} s "
            f"wall ({rt['clock']}); min separation {out['metrics']['min_separation']:.3g} m, "
            f"collisions {out['metrics']['collisions']}"]
    if out.get("integration"):  # a distributed run: sampled control, whatever the file says
        head.append(f"  {integration_text(out['integration'])}")
    head += [f"  t = {e['t']:g} s: {e['event']}: {e['text']}" for e in faults
             if "text" in e and (e["event"] != "join" or "mid-run" in e["text"])]
    tail = [f"  runtime: commands received {rt['commands_received']}, lost "
            f"{rt['commands_lost']}, late {rt['late_commands']}, unanswered "
            f"{rt['commands_unanswered']}; bad messages {rt['bad_messages']}; router outages "
            f"{len(rt['outages'])}{lp}"]
    return "\n".join(head + stage_lines(out["stages"], model_name) + tail)


def save_run(result: RunResult, out: str) -> None:
    """DIR/trajectory.npz (t (M,), ids (M, N_max), positions (M, N_max, 3), NaN-padded when
    the swarm changes size) and DIR/metrics.json (the --json result)."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    M = len(result.t)
    n_max = max(p.shape[0] for p in result.positions)
    pos = np.full((M, n_max, 3), np.nan)
    ids = np.full((M, n_max), -1, dtype=np.int64)
    for k, (p, i) in enumerate(zip(result.positions, result.ids, strict=True)):
        pos[k, : p.shape[0]] = p
        ids[k, : i.shape[0]] = i
    np.savez_compressed(d / "trajectory.npz", t=np.asarray(result.t), ids=ids, positions=pos)
    (d / "metrics.json").write_text(json.dumps(result.to_json(), indent=1))
