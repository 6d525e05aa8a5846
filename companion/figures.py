"""PNG figures of a run, like the paper's figures 5-11, drawn from a Trajectory and its plan.

Uses matplotlib's object API (Figure + Agg canvas), never pyplot's global state.
Files in ``DIR/figures/``: trajectories.png, pairwise_distances.png,
obstacle_distances.png (scenes with obstacles), speeds.png, formation_error.png,
commanded_heading.png.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from companion.trajectory import Trajectory  # noqa: E402
from formation import metrics  # noqa: E402
from formation.plan import FormationPlan  # noqa: E402

MAX_LEGEND_VEHICLES = 12
MAX_PAIR_LINES = 300
MAX_LABELLED_PAIRS = 10
MAX_PLOT_SAMPLES = 4000
_GROUP_STYLES = ("-", "--", "-.", ":")


def _colours(n: int) -> list:
    cmap = matplotlib.colormaps["tab10" if n <= 10 else "turbo"]
    return [cmap(i if n <= 10 else i / max(n - 1, 1)) for i in range(n)]


def _stride(n_t: int) -> int:
    return max(1, int(np.ceil(n_t / MAX_PLOT_SAMPLES)))


def _figure(title: str, rows: int = 1, height: float = 4.5) -> tuple[Figure, list]:
    fig = Figure(figsize=(11, height * rows), dpi=110, layout="constrained")
    axes = [fig.add_subplot(rows, 1, r + 1) for r in range(rows)]
    fig.suptitle(title)
    return fig, axes


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path)
    return path


def _outside_legend(ax) -> None:
    """Legend to the right of the axes, so that it never hides a line."""
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _vehicle_legend(ax, traj: Trajectory) -> None:
    if traj.n <= MAX_LEGEND_VEHICLES:
        _outside_legend(ax)


def trajectories(traj: Trajectory, plan: FormationPlan, title: str, path: Path) -> Path:
    """Horizontal paths, obstacles (filled) with their safety ring, goals, starts, and the
    formation drawn at a few instants."""
    fig = Figure(figsize=(8.5, 8), dpi=110, layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    fig.suptitle(f"{title}: trajectories")
    for c, r in zip(plan.obstacle_center_m, plan.obstacle_radius_m):
        ax.add_patch(Circle(c, r, facecolor="0.6", edgecolor="0.3", zorder=1))
        ax.add_patch(Circle(c, r + plan.safety_distance_m, fill=False, edgecolor="0.5", linestyle=":", zorder=1))
    many = traj.n > MAX_LEGEND_VEHICLES  # then: colour by group, no snapshots
    n_groups = int(plan.group_index.max()) + 1
    colours = [_colours(n_groups)[g] for g in plan.group_index] if many else _colours(traj.n)
    stride = _stride(len(traj.t_s))
    for i in range(traj.n):
        xy = traj.pos_m[::stride, i, :2]
        lead = plan.is_leader[i]
        style = _GROUP_STYLES[plan.group_index[i] % len(_GROUP_STYLES)]
        label = traj.names[i] if (not lead or "leader" in traj.names[i]) else f"{traj.names[i]} (leader)"
        ax.plot(
            xy[:, 0],
            xy[:, 1],
            style,
            color=colours[i],
            lw=(2.2 if lead else 1.3) / (2 if many else 1),
            label=label,
            zorder=3,
        )
        ax.plot(*traj.pos_m[0, i, :2], "o", color=colours[i], ms=3 if many else 5, zorder=4)
        ax.plot(*traj.pos_m[-1, i, :2], "s", color=colours[i], ms=3 if many else 5, mec="k", zorder=4)
    followers = np.nonzero(~plan.is_leader)[0] if not many else np.zeros(0, dtype=int)
    for k in np.linspace(0, len(traj.t_s) - 1, 5).astype(int)[1:-1]:  # leader-follower links
        for i in followers:
            xy = traj.pos_m[k, [plan.leader_index[i], i], :2]
            ax.plot(xy[:, 0], xy[:, 1], "-", color="0.45", lw=0.7, alpha=0.8, zorder=2)
            ax.plot(*xy[1], ".", color=colours[i], ms=6, zorder=4)
        for lead in np.nonzero(plan.is_leader)[0] if not many else ():
            ax.annotate(
                f"t={traj.t_s[k]:.0f} s",
                traj.pos_m[k, lead, :2],
                xytext=(6, -10),
                textcoords="offset points",
                fontsize=7,
                color="0.25",
                zorder=5,
            )
    goals = np.unique(plan.goals_m[plan.is_leader], axis=0)
    ax.plot(goals[:, 0], goals[:, 1], "*", color="gold", mec="k", ms=16, zorder=5, label="goal")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.grid(alpha=0.3)
    if traj.n <= MAX_LEGEND_VEHICLES:
        extra = [
            Line2D([], [], marker="o", ls="", color="k", label="start"),
            Line2D([], [], marker="s", ls="", color="w", mec="k", label="end"),
            Line2D([], [], color="0.45", lw=0.7, label="formation snapshots (leader-follower)"),
        ]
        if len(plan.obstacle_radius_m):
            extra.append(Line2D([], [], color="0.5", ls=":", label=f"obstacle + {plan.safety_distance_m:g} m"))
        handles, _ = ax.get_legend_handles_labels()
        ax.legend(handles=handles + extra, fontsize=8, loc="best")
    return _save(fig, path)


def _distance_axes(axes, safety_m: float, collide_m: float, zoom_m: float) -> None:
    for ax in axes:
        ax.axhline(safety_m, color="red", ls="--", lw=1, label=f"safety distance {safety_m:g} m")
        ax.axhline(collide_m, color="k", ls=":", lw=1, label=f"collision {collide_m:g} m")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("distance (m)")
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0)
    axes[1].set_ylim(0, min(zoom_m, axes[0].get_ylim()[1]))
    axes[1].set_title("close-up", fontsize=9)


def pairwise_distances(traj: Trajectory, plan: FormationPlan, title: str, path: Path) -> Path:
    """UAV-UAV distances over time: same group solid, other groups dashed.

    Few pairs: one coloured line per pair. More: thin lines coloured by kind with the
    closest pair of each kind in bold. Very many: only the closest pairs."""
    fig, axes = _figure(f"{title}: distances between UAVs", rows=2, height=3.8)
    stride = _stride(len(traj.t_s))
    t = traj.t_s[::stride]
    pos = traj.pos_m[::stride]
    pi, pj = metrics.pair_indices(traj.n)
    same = plan.group_index[pi] == plan.group_index[pj]
    if len(pi) <= MAX_PAIR_LINES:
        d = metrics.pair_distance_series(pos, pi, pj)
        colours = _colours(len(pi))
        for p in range(len(pi)):
            if len(pi) <= MAX_LABELLED_PAIRS:
                style = dict(color=colours[p], lw=1.1, label=f"{traj.names[pi[p]]} - {traj.names[pj[p]]}")
            else:
                style = dict(color="C0" if same[p] else "C1", lw=0.6, alpha=0.6)
            for ax in axes:
                ax.plot(t, d[:, p], "-" if same[p] else "--", **style)
    if len(pi) > MAX_LABELLED_PAIRS:
        d_same, d_other = metrics.min_separation_series(pos, plan.group_index)
        for ax in axes:
            if np.isfinite(d_same).any():
                ax.plot(t, d_same, "-", color="C0", lw=2.2, label="closest pair, same group")
            if np.isfinite(d_other).any():
                ax.plot(t, d_other, "--", color="C1", lw=2.2, label="closest pair, different groups")
    _distance_axes(axes, plan.safety_distance_m, 2 * plan.uav_radius_m, 4 * plan.safety_distance_m)
    _outside_legend(axes[0])
    return _save(fig, path)


def obstacle_distances(traj: Trajectory, plan: FormationPlan, title: str, path: Path) -> Path:
    """Clearance of each UAV to each obstacle surface over time (colour: UAV, style: obstacle)."""
    fig, axes = _figure(f"{title}: UAV-obstacle clearance (to the surface)", rows=2, height=3.8)
    stride = _stride(len(traj.t_s))
    t = traj.t_s[::stride]
    clear = metrics.obstacle_clearance_series(traj.pos_m[::stride], plan.obstacle_center_m, plan.obstacle_radius_m)
    colours = _colours(traj.n)
    many = traj.n > MAX_LEGEND_VEHICLES
    for ax in axes:
        for i in range(traj.n):
            if many:
                ax.plot(t, clear[:, i].min(axis=1), "-", color=colours[i], lw=0.8)
                continue
            for m in range(clear.shape[2]):
                ax.plot(
                    t,
                    clear[:, i, m],
                    _GROUP_STYLES[m % len(_GROUP_STYLES)],
                    color=colours[i],
                    lw=1,
                    label=f"{traj.names[i]} - obstacle {m}",
                )
    _distance_axes(axes, plan.safety_distance_m, plan.uav_radius_m, 4 * plan.safety_distance_m)
    if many:
        axes[0].plot([], [], "-", color="0.3", label="each UAV: nearest obstacle")
    _outside_legend(axes[0])
    return _save(fig, path)


def speeds(traj: Trajectory, plan: FormationPlan, title: str, path: Path) -> Path:
    """Horizontal speed of each UAV over time (commanded speed thin and dotted)."""
    fig, (ax,) = _figure(f"{title}: speed")
    stride = _stride(len(traj.t_s))
    t = traj.t_s[::stride]
    speed = np.linalg.norm(traj.vel_m_s[::stride, :, :2], axis=-1)
    cmd = np.linalg.norm(traj.cmd_vel_m_s[::stride, :, :2], axis=-1)
    colours = _colours(traj.n)
    for i in range(traj.n):
        ax.plot(t, speed[:, i], "-", color=colours[i], lw=1.3, label=traj.names[i])
        if traj.n <= MAX_LEGEND_VEHICLES:
            ax.plot(t, cmd[:, i], ":", color=colours[i], lw=0.8)
    ax.axhline(plan.limits.max_speed_m_s, color="k", ls="--", lw=0.8, label="speed limit")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("horizontal speed (m/s); dotted: commanded")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    _vehicle_legend(ax, traj)
    return _save(fig, path)


def formation_error(traj: Trajectory, plan: FormationPlan, title: str, path: Path) -> Path:
    """|x_i - (x_L + F_i)| of each follower over time, the RMS (bold) and the 1 m threshold."""
    fig, (ax,) = _figure(f"{title}: formation error")
    stride = _stride(len(traj.t_s))
    t = traj.t_s[::stride]
    pos = traj.pos_m[::stride]
    err = metrics.formation_error_series(pos, plan.leader_index, plan.offsets_m)
    colours = _colours(traj.n)
    followers = np.nonzero(~plan.is_leader)[0]
    if followers.size:
        rms = metrics.formation_rms_series(pos, plan.leader_index, plan.offsets_m, ~plan.is_leader)
        ax.plot(t, rms, "-", color="0.75", lw=4.5, label="RMS, all followers", zorder=1)
        formed = metrics.time_to_formation(
            traj.t_s, metrics.formation_rms_series(traj.pos_m, plan.leader_index, plan.offsets_m, ~plan.is_leader)
        )
        if formed is not None:
            ax.axvline(traj.t_s[0] + formed, color="k", ls=":", lw=1, label=f"formed for good: {formed:.1f} s")
    for i in followers:
        ax.plot(t, err[:, i], "-", color=colours[i], lw=1.1, label=traj.names[i], zorder=2)
    ax.axhline(
        metrics.FORMATION_THRESHOLD_M,
        color="red",
        ls="--",
        lw=1,
        label=f"formed: RMS < {metrics.FORMATION_THRESHOLD_M:g} m",
    )
    ax.set_yscale("symlog", linthresh=1.0)
    top = max(2.0, float(np.nanmax(err)) * 1.2) if err.size else 2.0
    ax.set_ylim(0, top)
    ticks = [v for v in (0, 0.25, 0.5, 0.75, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000) if v <= top]
    ax.set_yticks(ticks, [f"{v:g}" for v in ticks])
    ax.minorticks_off()
    ax.set_xlabel("time (s)")
    ax.set_ylabel("formation error (m, log above 1 m)")
    ax.grid(alpha=0.3)
    _vehicle_legend(ax, traj)
    return _save(fig, path)


def commanded_heading(traj: Trajectory, plan: FormationPlan, title: str, path: Path) -> Path:
    """Commanded horizontal heading of each UAV (only while faster than the jitter threshold)."""
    fig, (ax,) = _figure(f"{title}: commanded heading")
    stride = _stride(len(traj.t_s))
    t = traj.t_s[::stride]
    cmd = traj.cmd_vel_m_s[::stride]
    heading = np.degrees(np.arctan2(cmd[:, :, 1], cmd[:, :, 0]))
    slow = np.linalg.norm(cmd[:, :, :2], axis=-1) <= metrics.JITTER_MIN_SPEED_M_S
    heading[slow] = np.nan
    wrap = np.zeros_like(slow)
    wrap[1:] = np.abs(np.diff(heading, axis=0)) > 180.0  # break the line where it wraps at +-180
    heading[wrap] = np.nan
    colours = _colours(traj.n)
    for i in range(traj.n):
        ax.plot(t, heading[:, i], "-", color=colours[i], lw=1, label=traj.names[i])
    jitter = metrics.heading_jitter(traj.t_s, traj.cmd_vel_m_s)
    ax.set_title("heading jitter " + ("n/a" if jitter is None else f"{jitter:.3f} rad/s"), fontsize=9)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("heading (deg, from east, counter-clockwise)")
    ax.set_ylim(-180, 180)
    ax.set_yticks(range(-180, 181, 45))
    ax.grid(alpha=0.3)
    _vehicle_legend(ax, traj)
    return _save(fig, path)


def draw_figures(run_dir: str | Path, traj: Trajectory, plan: FormationPlan, title: str = "") -> list[Path]:
    """Draw every figure of a run into ``run_dir/figures/``; returns the written paths."""
    out = Path(run_dir) / "figures"
    out.mkdir(parents=True, exist_ok=True)
    if traj.n != plan.n:
        raise ValueError(f"the trajectory has {traj.n} vehicles, the mission {plan.n}")
    title = title or "run"
    paths = [trajectories(traj, plan, title, out / "trajectories.png")]
    if traj.n > 1:
        paths.append(pairwise_distances(traj, plan, title, out / "pairwise_distances.png"))
    if len(plan.obstacle_radius_m):
        paths.append(obstacle_distances(traj, plan, title, out / "obstacle_distances.png"))
    paths.append(speeds(traj, plan, title, out / "speeds.png"))
    paths.append(formation_error(traj, plan, title, out / "formation_error.png"))
    paths.append(commanded_heading(traj, plan, title, out / "commanded_heading.png"))
    return paths
