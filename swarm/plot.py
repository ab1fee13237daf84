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

ORBITAL = ("hcw", "relative_two_body", "l2_linear", "crtbp")


def plot_run(result: RunResult, path: str) -> None:
    """The figure for a run: chapter 3-5 swarms, orbits (y-z plane), or UAVs."""
    import matplotlib

    matplotlib.use("Agg")
    if result.model_name == "uav":
        return _plot_uav(result, path)
    if result.model_name in ORBITAL:
        return _plot_orbit(result, path)
    return _plot_swarm(result, path)


def _trails(result: RunResult):
    """Per agent id: (t (M,), positions (M, 3)) over the samples it was alive."""
    out: dict[int, tuple[list, list]] = {}
    for t, p, ids in zip(result.t, result.positions, result.ids, strict=True):
        for i, q in zip(ids.tolist(), p, strict=True):
            out.setdefault(i, ([], []))
            out[i][0].append(t)
            out[i][1].append(q)
    return {i: (np.asarray(a), np.asarray(b)) for i, (a, b) in out.items()}


def _plot_orbit(result: RunResult, path: str) -> None:
    """Figs. 6.5-6.10, 6.15-6.16: trails in the y-z plane (the PCO / ring plane) and x-y,
    with the relative-orbit radius rho_yz and the separation against time."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 10))
    for t, q in _trails(result).values():
        axes[0, 0].plot(q[:, 1], q[:, 2], lw=0.8)
        axes[0, 0].plot(q[-1, 1], q[-1, 2], "o", ms=4, color="k")
        axes[0, 1].plot(q[:, 0], q[:, 1], lw=0.8)
        axes[1, 0].plot(t, np.hypot(q[:, 1], q[:, 2]), lw=0.8)
    axes[0, 0].set(xlabel="y [m]", ylabel="z [m]", title="y-z plane", aspect="equal")
    axes[0, 1].set(xlabel="x [m]", ylabel="y [m]", title="x-y plane", aspect="equal")
    axes[1, 0].set(xlabel="t [s]", ylabel="rho_yz [m]", title="relative-orbit radius")
    sep = [_min_sep(p) for p in result.positions]
    axes[1, 1].plot(result.t, sep, color="tab:green")
    axes[1, 1].set(xlabel="t [s]", ylabel="min separation [m]", title="separation")
    for s in result.stages:
        for a in axes.ravel()[2:]:
            a.axvline(s["t0"], color="grey", lw=0.6, ls=":")
    fig.suptitle(result.scenario[""]["title"] or result.scenario.name)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_uav(result: RunResult, path: str) -> None:
    """Figs. 7.4-7.14: flight paths, desired against actual speed and heading, the surfaces
    and thrust (about trim), the separation."""
    import matplotlib.pyplot as plt

    from world.core.dynamics import uav_surfaces
    from world.core.uav import U0, UAVParams

    p = UAVParams(V_max=result.scenario["dynamics"]["V_max"])
    t = np.asarray(result.t)
    X = np.stack(result.states)  # (M, N, 16): the UAV count does not change here
    U = np.stack(result.commands)  # (M, N, 2): V_d, psi_d
    fig = plt.figure(figsize=(13, 10))
    ax = fig.add_subplot(3, 2, (1, 3))
    for k in range(X.shape[1]):
        ax.plot(X[:, k, 0], X[:, k, 1], lw=0.8)
        ax.plot(X[-1, k, 0], X[-1, k, 1], "o", color="k", ms=4)
    ax.set(xlabel="x [m]", ylabel="y [m]", title="flight paths")
    a = fig.add_subplot(3, 2, 2)
    for k in range(X.shape[1]):
        line, = a.plot(t, U0 + X[:, k, 3], lw=0.8)
        a.plot(t, np.minimum(U[:, k, 0], p.V_max), "--", lw=0.8, color=line.get_color())
    a.set(ylabel="speed [m/s]", title="speed: actual (solid), desired (dashed)")
    a = fig.add_subplot(3, 2, 4)
    for k in range(X.shape[1]):
        line, = a.plot(t, np.degrees(X[:, k, 11]), lw=0.8)
        a.plot(t, np.degrees(U[:, k, 1]), "--", lw=0.8, color=line.get_color())
    a.set(ylabel="heading [deg]", title="heading: actual (solid), desired (dashed)")
    d_lon = np.stack([uav_surfaces(x, p)[0] for x in X])
    d_lat = np.stack([uav_surfaces(x, p)[1] for x in X])
    a = fig.add_subplot(3, 2, 6)
    for name, series in (("elevator", d_lon[:, :, 0]), ("aileron", d_lat[:, :, 0]),
                         ("rudder", d_lat[:, :, 1])):
        a.plot(t, series.max(axis=1), lw=0.8, label=f"{name} (max over UAVs)")
    a.plot(t, d_lon[:, :, 1].max(axis=1), lw=0.8, label="thrust [N]")
    a.set(xlabel="t [s]", ylabel="[rad], [N]", title="surfaces and thrust about trim")
    a.legend(fontsize=7)
    a = fig.add_subplot(3, 2, 5)
    a.plot(t, [_min_sep(q) for q in result.positions], color="tab:green")
    a.axhline(58.0, color="tab:red", ls="--", lw=1)
    a.set(xlabel="t [s]", ylabel="min separation [m]", title="separation (58 m: 2 R_turning)")
    fig.suptitle(result.scenario[""]["title"] or result.scenario.name)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _min_sep(p):
    if p.shape[0] < 2:
        return np.nan
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    return d.min()


def _plot_swarm(result: RunResult, path: str) -> None:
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
