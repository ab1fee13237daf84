"""``--plot FILE.png``: the figure the thesis shows for a run.

Left: the final pattern (3-D when the swarm is not flat, else the plane it lies in), with
the predicted equilibria drawn as guides. Right, against time: the agents' radius about the
pattern's centre, the minimum separation with X_min, and the largest command with its bound,
the schedule's stages shaded.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.run import RunResult


def plot_run(result: RunResult, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sc = result.scenario
    pos = result.positions[-1]
    fig = plt.figure(figsize=(13, 6.5))
    flat = float(np.ptp(pos[:, 2])) < 1e-3 * max(1.0, float(np.ptp(pos[:, :2])))
    if flat:
        ax = fig.add_subplot(1, 2, 1)
        ax.scatter(pos[:, 0], pos[:, 1], s=18, c="tab:blue", zorder=3)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    else:
        ax = fig.add_subplot(1, 2, 1, projection="3d")
        ax.scatter(pos[:, 0], pos[:, 1], pos[:, 2], s=14, c="tab:blue")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
    last = result.stages[-1]
    centre = np.asarray(last["steering"].get("centre", (0, 0, 0)), dtype=float)
    if flat and last["pattern"]:
        a = np.linspace(0, 2 * math.pi, 200)
        for p in last["pattern"]["predicted"]:
            if p["kind"] in ("ring", "limit_cycle", "sphere") and not (
                last["steering"].get("phi_deg") or last["steering"].get("theta_deg")):
                R = p["location"]
                ax.plot(centre[0] + R * np.cos(a), centre[1] + R * np.sin(a), "--",
                        color="tab:orange", lw=1, zorder=2)
    ax.set_title(f"{sc.name}: t = {result.t[-1]:g} s, {pos.shape[0]} agents")

    t = np.asarray(result.t)
    radius = [np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1]) for p in result.positions]
    sep = []
    for p in result.positions:
        if p.shape[0] > 1:
            d = np.linalg.norm(p[:, None] - p[None], axis=-1)
            np.fill_diagonal(d, np.inf)
            sep.append(d.min())
        else:
            sep.append(np.nan)
    force = [np.sqrt((u * u).sum(1)).max() if u.shape[1] == 3 else u[:, 0].max()
             for u in result.commands]
    axes = [fig.add_subplot(3, 2, k) for k in (2, 4, 6)]
    axes[0].plot(t, [r.mean() for r in radius], color="tab:blue", label="mean radius")
    axes[0].fill_between(t, [r.min() for r in radius], [r.max() for r in radius],
                         color="tab:blue", alpha=0.2, label="min-max")
    axes[0].set_ylabel("radius [m]")
    axes[0].legend(loc="best", fontsize=8)
    axes[1].plot(t, sep, color="tab:green", label="min separation")
    axes[1].set_ylabel("separation [m]")
    axes[2].plot(t, force, color="tab:red", label="max |u|")
    axes[2].set_yscale("log" if max(force) > 50 * max(min(force), 1e-12) else "linear")
    axes[2].set_ylabel("command")
    axes[2].set_xlabel("t [s]")
    labelled = set()
    for s in result.stages:
        for a_ in axes:
            a_.axvline(s["t0"], color="grey", lw=0.6, ls=":")
        for key, ax_, colour, label in (("x_min", axes[1], "tab:green", "X_min (5.13/5.26)"),
                                        ("x_min_head_on", axes[1], "tab:olive",
                                         "X_min head-on"),
                                        ("force_bound", axes[2], "tab:red", "bound (5.16)")):
            v = s.get(key)
            if v is not None and math.isfinite(v) and v > 0:
                ax_.hlines(v, s["t0"], s["t1"], colors=colour, linestyles="--", lw=1,
                           label=None if label in labelled else label)
                labelled.add(label)
    axes[1].legend(loc="best", fontsize=8)
    axes[2].legend(loc="best", fontsize=8)
    fig.suptitle(sc[""]["title"] or sc.name)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
