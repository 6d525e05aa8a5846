"""Run directories: the record of one run, offline or live, in the same files.

A run directory holds
- ``trajectory.csv``: one row per (sample, vehicle), columns :data:`CSV_COLUMNS`
  (time_s from the start of the run; x east, y north, z up, metres, about the
  mission origin; velocities and commanded velocities in the same frame, m/s);
- ``summary.json``: the summary of :func:`formation.metrics.summarise` plus run facts
  (mode, apf_method, end_reason, ...);
- ``mission.yaml``: a copy of the mission file, so that ``companion report`` can
  re-draw obstacles, goals and formation errors;
- ``figures/``: PNGs (companion.figures).

The live run records its samples with :class:`TrajectoryRecorder` and finishes with
:func:`save_run`, exactly as the offline run does.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formation import metrics
from formation.plan import FormationPlan

CSV_COLUMNS = ("time_s", "vehicle", "group", "role", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s",
               "cmd_vx_m_s", "cmd_vy_m_s", "cmd_vz_m_s")
TRAJECTORY_CSV = "trajectory.csv"
SUMMARY_JSON = "summary.json"
MISSION_COPY = "mission.yaml"


class RunDirError(ValueError):
    """A run directory is missing or malformed; the message names the file."""


@dataclass(frozen=True)
class Trajectory:
    """Samples of a run: t_s (T,) seconds from the start; pos_m, vel_m_s, cmd_vel_m_s
    (T, N, 3) ENU; names, groups (group name of each vehicle), roles ("leader"/"follower")."""

    t_s: np.ndarray
    pos_m: np.ndarray
    vel_m_s: np.ndarray
    cmd_vel_m_s: np.ndarray
    names: tuple[str, ...]
    groups: tuple[str, ...]
    roles: tuple[str, ...]

    @property
    def n(self) -> int:
        return len(self.names)


class TrajectoryRecorder:
    """Collects one sample per control tick and builds a :class:`Trajectory`."""

    def __init__(self, names, groups, roles) -> None:
        self.names, self.groups, self.roles = tuple(names), tuple(groups), tuple(roles)
        self._t: list[float] = []
        self._rows: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self._t)

    def add(self, t_s: float, pos_m: np.ndarray, vel_m_s: np.ndarray, cmd_vel_m_s: np.ndarray) -> None:
        """Append the state (N, 3) at time t_s and the command computed from it (N, 3)."""
        row = np.stack([pos_m, vel_m_s, cmd_vel_m_s]).astype(float)
        if row.shape != (3, len(self.names), 3):
            raise ValueError(f"expected (N, 3) arrays with N = {len(self.names)}, got {np.shape(pos_m)}")
        self._t.append(float(t_s))
        self._rows.append(row)

    def trajectory(self) -> Trajectory:
        n = len(self.names)
        rows = np.array(self._rows).reshape(-1, 3, n, 3)
        return Trajectory(t_s=np.array(self._t, dtype=float), pos_m=rows[:, 0], vel_m_s=rows[:, 1],
                          cmd_vel_m_s=rows[:, 2], names=self.names, groups=self.groups, roles=self.roles)


def recorder_for(plan: FormationPlan, group_names: tuple[str, ...]) -> TrajectoryRecorder:
    """A recorder with the plan's vehicle names, group names (by plan.group_index) and roles."""
    groups = [group_names[g] for g in plan.group_index]
    roles = ["leader" if lead else "follower" for lead in plan.is_leader]
    return TrajectoryRecorder(plan.names, groups, roles)


# ---------------------------------------------------------------- trajectory.csv


def write_trajectory(path: str | Path, traj: Trajectory) -> None:
    """Write ``traj`` as trajectory.csv (one row per sample and vehicle, in vehicle order)."""
    num = np.concatenate([traj.pos_m, traj.vel_m_s, traj.cmd_vel_m_s], axis=2)  # (T, N, 9)
    labels = [f"{name},{group},{role}" for name, group, role in zip(traj.names, traj.groups, traj.roles)]
    fmt = ",".join(["%.6f"] * 9)
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(CSV_COLUMNS) + "\n")
        for t, rows in zip(traj.t_s, num):
            fh.writelines(f"{t:.6f},{label}," + fmt % tuple(vals) + "\n" for label, vals in zip(labels, rows))


def read_trajectory(path: str | Path) -> Trajectory:
    """Load trajectory.csv back; every sample time must list every vehicle once, in the same order."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as fh:
            header = fh.readline().strip()
        if tuple(header.split(",")) != CSV_COLUMNS:
            raise RunDirError(f"{path}: expected the columns {', '.join(CSV_COLUMNS)}")
        kwargs = dict(delimiter=",", skiprows=1, ndmin=2, encoding="utf-8")
        num = np.loadtxt(path, usecols=(0, *range(4, len(CSV_COLUMNS))), dtype=float, **kwargs)
        labels = np.loadtxt(path, usecols=(1, 2, 3), dtype=str, **kwargs)
    except OSError as exc:
        raise RunDirError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise RunDirError(f"{path}: bad number or row ({str(exc).splitlines()[0]})") from None
    if len(num) == 0:
        raise RunDirError(f"{path}: no samples")
    vehicle = labels[:, 0]
    repeats = np.nonzero(vehicle[1:] == vehicle[0])[0]
    n = int(repeats[0]) + 1 if repeats.size else len(vehicle)
    if len(vehicle) % n:
        raise RunDirError(f"{path}: {len(vehicle)} rows is not a whole number of samples of {n} vehicles")
    names = tuple(str(v) for v in vehicle[:n])
    if len(set(names)) != n or not (vehicle.reshape(-1, n) == vehicle[:n][None]).all():
        raise RunDirError(f"{path}: every sample must list the vehicles {', '.join(names)} once, in the same order")
    values = num.reshape(-1, n, 10)
    if not (values[:, :, 0] == values[:, :1, 0]).all():
        raise RunDirError(f"{path}: the rows of one sample must share one time_s")
    return Trajectory(t_s=values[:, 0, 0].copy(), pos_m=values[:, :, 1:4], vel_m_s=values[:, :, 4:7],
                      cmd_vel_m_s=values[:, :, 7:10], names=names, groups=tuple(str(g) for g in labels[:n, 1]),
                      roles=tuple(str(r) for r in labels[:n, 2]))


# ---------------------------------------------------------------- summary.json and the whole directory


def write_summary(path: str | Path, summary: dict[str, Any]) -> None:
    Path(path).write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")


def read_summary(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise RunDirError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except json.JSONDecodeError as exc:
        raise RunDirError(f"{path}: invalid JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(data, dict):
        raise RunDirError(f"{path}: expected a JSON object")
    return data


def save_run(out_dir: str | Path, *, plan: FormationPlan, trajectory: Trajectory, scene: str,
             mission_path: str | Path | None, wall_s: float | None, extra: dict[str, Any] | None = None,
             figures: bool = True, released: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Write a complete run directory and return its summary.

    Computes the summary from the trajectory (formation.metrics.summarise; ``released``:
    the vehicles no longer flown, each with facts (why, when, end state) added to its
    entry of the summary's ``released`` block), adds ``extra`` (mode, apf_method,
    end_reason, ...), writes trajectory.csv, summary.json, the mission copy and (unless
    ``figures`` is False) the figures."""
    released = released or {}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = metrics.summarise(plan, trajectory.t_s, trajectory.pos_m, trajectory.vel_m_s, trajectory.cmd_vel_m_s,
                                scene=scene, wall_s=wall_s, released=tuple(released))
    for name, facts in released.items():
        summary["released"][name].update(facts)
    summary.update(extra or {})
    if mission_path is not None:
        src = Path(mission_path)
        if src.resolve() != (out / MISSION_COPY).resolve():
            shutil.copyfile(src, out / MISSION_COPY)
    write_trajectory(out / TRAJECTORY_CSV, trajectory)
    write_summary(out / SUMMARY_JSON, summary)
    if figures:
        from companion.figures import draw_figures  # matplotlib only when drawing

        method = summary.get("apf_method")
        draw_figures(out, trajectory, plan, title=f"{scene}, {method} APF" if method else scene)
    return summary
