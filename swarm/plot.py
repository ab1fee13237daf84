"""``--plot FILE.png``: the figure the thesis shows for a run.

Chapters 3-5 (:func:`swarm_figure`): one panel per stage, the pattern it ends in with the
predicted equilibria, and below it the separation, the command and the energy against
time, each with the bound that applies. Orbits (Chapter 6) and UAVs (Chapter 7) have
figures of their own kinds.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from engine.run import RunResult, largest_command
from swarm_protocol.validate import ParameterError, quote

ORBITAL = ("hcw", "relative_two_body", "l2_linear", "crtbp")


#: the formats --plot writes (matplotlib's, by the file's extension)
FORMATS = ("png", "pdf", "svg")


def check_plot_path(path: str) -> None:
    """Before a run: ParameterError naming --plot if ``path`` cannot be written (its
    folder missing, or a format not in FORMATS), so a run's result is never lost to it."""
    p = Path(path)
    ext = p.suffix.lower().lstrip(".")
    if ext not in FORMATS:
        raise ParameterError("--plot", f"{quote(path)}: give a file ending in "
                             + ", ".join(f".{f}" for f in FORMATS))
    folder = p.parent if str(p.parent) else Path(".")
    if not folder.is_dir():
        raise ParameterError("--plot", f"{quote(path)}: no folder {quote(str(folder))}")


def plot_run(result: RunResult, path: str) -> None:
    """The figure for a run: chapter 3-5 swarms, orbits (y-z plane), or UAVs, written to
    ``path`` (ParameterError naming --plot if it cannot be)."""
    import matplotlib

    matplotlib.use("Agg")
    try:
        _draw(result, path)
    except OSError as exc:
        raise ParameterError("--plot", f"{quote(path)}: {exc.strerror or exc}") from None


def _draw(result: RunResult, path: str) -> None:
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


def swarm_figure(result: RunResult):
    """The figure of a chapter 3-5 run, as the thesis draws its reconfigurations: a row
    of panels, one per stage, each the pattern at the end of the stage in the pattern's
    frame with the predicted stable equilibria (Section 3.4's analysis) drawn over it;
    below, against time with the stages marked: the minimum separation with the safety
    distance and X_min (Eq. 5.13/5.26), the largest command with its bound (Eq. 5.16)
    and the actuator limit, and the energy E (Eq. 3.52) where the thesis claims it does
    not rise. The series are the monitor's own (every control tick, :class:`Trace`), so
    their extremes are the figures the summary reports; a run read back from a record
    has no trace and its samples are used. Returns the matplotlib Figure."""
    import matplotlib.pyplot as plt

    sc, stages = result.scenario, result.stages
    n = len(stages)
    cols = max(min(n, MAX_COLUMNS), 3)
    rows = math.ceil(n / cols)
    fig = plt.figure(figsize=(max(13.0, 3.2 * cols), 3.4 * rows + 7.5))
    grid = fig.add_gridspec(rows + 3, cols, height_ratios=[3.4] * rows + [2.2, 2.2, 2.2])
    for k, st in enumerate(stages):
        pos, local = _stage_end(result, k, st)
        flat = _flat(pos)  # the plane it lies in, else 3-D
        ax = fig.add_subplot(grid[k // cols, k % cols], **({} if flat else
                                                            {"projection": "3d"}))
        ax.set_label(f"stage {k}")
        _stage_panel(ax, pos, local, k, st, flat)
    if n % cols:  # the rest of the row: the swarm as it ends, in the world frame
        end = result.positions[-1]
        ax = fig.add_subplot(grid[rows - 1, n % cols:], **({} if _flat(end) else
                                                           {"projection": "3d"}))
        ax.set_label("final")
        if _flat(end):
            ax.scatter(end[:, 0], end[:, 1], s=12, c="tab:blue")
            ax.set_aspect("equal", adjustable="datalim")
        else:
            ax.scatter(end[:, 0], end[:, 1], end[:, 2], s=8, c="tab:blue")
            ax.set_zlabel("z [m]")
        ax.set(xlabel="x [m]", ylabel="y [m]")
        ax.set_title(f"t = {result.t[-1]:g} s, world frame, {end.shape[0]} agents", fontsize=8)
    series = [fig.add_subplot(grid[rows + i, :]) for i in range(3)]
    for ax in series[1:]:
        ax.sharex(series[0])
    _separation(series[0], result)
    _command(series[1], result)
    _energy(series[2], result)
    for ax in series:
        for st in stages[1:]:
            ax.axvline(st["t0"], color="grey", lw=0.6, ls=":")
        ax.grid(alpha=0.3)
    series[2].set_xlabel("t [s]")
    fig.suptitle(sc[""]["title"] or sc.name)
    fig.tight_layout()
    return fig


MAX_COLUMNS = 6  # stage panels per row


def _flat(p) -> bool:
    return p.shape[0] == 0 or float(np.ptp(p[:, 2])) < 1e-3 * max(1.0, float(np.ptp(p[:, :2])))


def _stage_end(result: RunResult, k: int, st: dict):
    """The positions (N, 3) [m] at the end of stage k, and whether in the pattern's frame."""
    if k < len(result.trace.ends):
        return result.trace.ends[k], True
    t = np.asarray(result.t)
    i = int(np.searchsorted(t, st["t1"] - 1e-9)) if t.size else 0
    return result.positions[min(i, len(result.positions) - 1)], False


def _stage_panel(ax, pos, local: bool, k: int, st: dict, flat: bool) -> None:
    steer = st["steering"]
    moved = any(steer.get(key) for key in ("phi_deg", "theta_deg")) or any(
        steer.get("centre", (0, 0, 0)))
    if flat:
        ax.scatter(pos[:, 0], pos[:, 1], s=12, c="tab:blue", zorder=3)
        ax.set_aspect("equal", adjustable="datalim")
    else:
        ax.scatter(pos[:, 0], pos[:, 1], pos[:, 2], s=8, c="tab:blue")
        ax.set_zlabel("z [m]")
    frame = "pattern frame " if local and moved else ""
    ax.set_xlabel(f"x [m] ({frame.strip()})" if frame else "x [m]")
    ax.set_ylabel("y [m]")
    if st.get("pattern") and (local or not moved):
        _equilibria(ax, st["pattern"]["predicted"], pos, flat)
    words = [f"{key}={v:g}" for key, v in steer.items()  # its own parameters first
             if isinstance(v, int | float) and not isinstance(v, bool)
             and not (key in ("phi_deg", "theta_deg") and v == 0)][:3]
    err = (f", error {st['pattern']['pattern_error']:.2g} m" if st.get("pattern") else "")
    ax.set_title(f"stage {k}: t = {st['t0']:g}-{st['t1']:g} s\n{steer.get('kind', '')} "
                 f"{' '.join(words)}{err}", fontsize=8)


def _equilibria(ax, predicted: list, pos, flat: bool) -> None:
    """The predicted stable equilibria (dashed orange): rings, limit cycles and spheres
    (their equator) as circles, points as crosses, lines along x as lines."""
    a = np.linspace(0.0, 2.0 * math.pi, 200)
    span = float(np.abs(pos[:, 0]).max()) if pos.size else 1.0
    style = {"color": "tab:orange", "lw": 1.0, "ls": "--", "zorder": 2}
    for e in predicted:
        loc = e["location"]
        if e["kind"] in ("ring", "limit_cycle", "sphere") and loc == 0.0:
            e = {"kind": "origin", "location": (0.0, 0.0, 0.0)}  # a ring of radius 0
            loc = e["location"]
        if e["kind"] in ("ring", "limit_cycle", "sphere"):
            xy = (loc * np.cos(a), loc * np.sin(a))
        elif e["kind"] in ("point", "origin"):
            q = np.asarray(loc, dtype=float) if np.ndim(loc) else np.zeros(3)
            q = np.pad(q, (0, 3 - q.size))
            ax.plot(*(q[:2] if flat else q), "x", color="tab:orange", ms=8, zorder=4)
            continue
        elif e["kind"] == "line":  # along x at (y, z)
            xy = (np.array([-span, span]), np.full(2, loc[0]))
            if not flat:
                ax.plot(*xy, np.full(2, loc[1]), **style)
                continue
        else:
            continue
        ax.plot(*xy, **style) if flat else ax.plot(*xy, np.zeros_like(xy[0]), **style)


def _series(result: RunResult):
    """(t [s], min separation [m], max command) at every control tick, or the samples."""
    tr = result.trace
    if tr.t:
        return np.asarray(tr.t), np.asarray(tr.min_separation), np.asarray(tr.max_command)
    t = np.asarray(result.t)
    sep = np.array([_min_sep(p) for p in result.positions])
    cmd = np.array([largest_command(u) for u in result.commands])
    return t, sep, cmd


def _per_stage(ax, stages: list, key: str, colour: str, label: str, none: str) -> None:
    """A stage's certificate as a dashed line over its stage, where it is finite and
    positive (where it guarantees something); a legend note ``none`` if no stage's is."""
    shown = False
    for st in stages:
        v = st.get(key)
        if v is not None and math.isfinite(v) and v > 0:
            ax.hlines(v, st["t0"], st["t1"], colors=colour, linestyles="--", lw=1,
                      label=None if shown else label)
            shown = True
    if not shown:
        ax.plot([], [], " ", label=f"{label}: {none}")


def _separation(ax, result: RunResult) -> None:
    t, sep, _ = _series(result)
    sep = np.where(np.isfinite(sep), sep, np.nan)
    low = float(np.nanmin(sep)) if np.isfinite(sep).any() else math.nan
    ax.plot(t, sep, color="tab:green", lw=1, label=f"min separation (lowest {low:.3g} m)")
    d = result.scenario["safety"]["d_collision"]
    if d > 0:
        ax.axhline(d, color="tab:red", ls="-", lw=1, label=f"safety distance d_collision "
                   f"= {d:g} m")
    _per_stage(ax, result.stages, "x_min", "tab:olive", "X_min (Eq. 5.13/5.26)",
               "assures nothing in this run (negative or not defined)")
    if np.isfinite(sep).any() and np.nanmax(sep) > 30 * max(low, 1e-9):
        ax.set_yscale("log")
    ax.set_ylabel("separation [m]")
    ax.legend(loc="best", fontsize=7)


def _command(ax, result: RunResult) -> None:
    t, _, cmd = _series(result)
    force = result.commands[-1].shape[1] == 3
    unit = "N" if force else "m/s"
    ax.plot(t, cmd, color="tab:red", lw=1, label="max |u|" if force else "max V_d")
    _per_stage(ax, result.stages, "force_bound", "tab:purple",
               "bound (Eq. 5.16)" if force else "bound (Eq. 5.16 for V_d)",
               "none finite (an unbounded potential)")
    u_max = result.scenario["actuator"]["u_max"]
    if math.isfinite(u_max):
        ax.axhline(u_max, color="black", lw=1, label=f"actuator limit u_max = {u_max:g} {unit}")
    else:
        ax.set_title("no actuator limit (u_max = inf)", fontsize=8, loc="right")
    if cmd.size and cmd.max() > 50 * max(cmd[cmd > 0].min() if (cmd > 0).any() else 1, 1e-12):
        ax.set_yscale("log")
        top = max(cmd.max(), u_max if math.isfinite(u_max) else 0.0)
        ax.set_ylim(top=3.0 * top)  # the limit's line and the saturated command in sight
    ax.set_ylabel(f"command [{unit}]")
    ax.legend(loc="best", fontsize=7)


def _energy(ax, result: RunResult) -> None:
    tr = result.trace
    if tr.energy:
        t, e = np.asarray(tr.energy_t), np.asarray(tr.energy)
        cut = np.searchsorted(t, [st["t0"] for st in result.stages[1:]])  # a new law, a new E
        ax.plot(np.insert(t, cut, np.nan), np.insert(e, cut, np.nan), lw=1,
                color="tab:brown", label="E (Eq. 3.52), per stage")
        ax.legend(loc="best", fontsize=7)
    else:
        ax.text(0.5, 0.5, "E(t): the thesis claims no decrease for these laws (or no trace: "
                "a record)", ha="center", va="center", transform=ax.transAxes, fontsize=8)
    ax.set_ylabel("energy E [J]")


def _plot_swarm(result: RunResult, path: str) -> None:
    import matplotlib.pyplot as plt

    fig = swarm_figure(result)
    fig.savefig(path, dpi=110)
    plt.close(fig)
