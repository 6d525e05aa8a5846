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
:func:`save_run`, exactly as the offline run does. The recorder streams the samples to a
spool file on disk (raw float64 rows) and holds at most SPOOL_BUFFER_BYTES of them in
memory; its Trajectory is a memory-mapped view of that file, so a long run of many
vehicles costs disk, not memory, and the summary reads it in time chunks
(formation.metrics).
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path
from typing import IO, Any

import numpy as np

from companion.errors import CompanionError
from companion.trajectory import Trajectory  # defined apart: companion.figures draws one without this module
from formation import metrics
from formation.plan import FormationPlan

# the exit codes of a run that flew to its end: held, not held within duration_s, vehicles lost or released
EXIT_OK, EXIT_DURATION, EXIT_RELEASED = 0, 1, 5
EXIT_UNSAFE = 6  # flown, but a collision or a breach of the safety distance (summary.json's error says which)
EXIT_FENCE = 7  # flown, but a vehicle was found outside the geofence (summary.json's geofence.breaches)
FLOWN_EXIT_CODES = (EXIT_OK, EXIT_DURATION, EXIT_RELEASED, EXIT_FENCE)


def fence_error(breaches: list[dict]) -> str:
    """The one-line error of a run whose vehicles were found outside the geofence."""
    return "geofence breach: " + "; ".join(
        f"{b['vehicle']} outside at t={b['t_s']:.1f} s (sent to {b['action']})" for b in breaches
    )


CSV_COLUMNS = (
    "time_s",
    "vehicle",
    "group",
    "role",
    "x_m",
    "y_m",
    "z_m",
    "vx_m_s",
    "vy_m_s",
    "vz_m_s",
    "cmd_vx_m_s",
    "cmd_vy_m_s",
    "cmd_vz_m_s",
)
TRAJECTORY_CSV = "trajectory.csv"
SUMMARY_JSON = "summary.json"
MISSION_COPY = "mission.yaml"
SPOOL_BUFFER_BYTES = 1 << 20  # samples held in memory before they go to the spool file
_CSV_VALUES = ",".join(["%.6f"] * 9)


class RunDirError(CompanionError, ValueError):
    """A run directory is missing or malformed; the message names the file."""


class TrajectoryRecorder:
    """Collects one sample per control tick and builds a :class:`Trajectory`.

    Each sample is one row of 1 + 9 N float64 (t, then the (N, 3) position, velocity
    and commanded velocity) appended to a spool file (an anonymous temporary file), at
    most SPOOL_BUFFER_BYTES of them held in memory at a time; ``trajectory()`` maps the
    file (copy-on-write: the arrays can be changed, the file never is)."""

    def __init__(self, names, groups, roles) -> None:
        self.names, self.groups, self.roles = tuple(names), tuple(groups), tuple(roles)
        self._width = 1 + 9 * len(self.names)
        self._buffer = np.empty((max(1, SPOOL_BUFFER_BYTES // (8 * self._width)), self._width), dtype="<f8")
        self._buffered = 0
        self._spool: IO[bytes] = tempfile.TemporaryFile(prefix="trajectory-", suffix=".f64")
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def add(self, t_s: float, pos_m: np.ndarray, vel_m_s: np.ndarray, cmd_vel_m_s: np.ndarray) -> None:
        """Append the state (N, 3) at time t_s and the command computed from it (N, 3)."""
        n = len(self.names)
        if np.shape(pos_m) != (n, 3) or np.shape(vel_m_s) != (n, 3) or np.shape(cmd_vel_m_s) != (n, 3):
            raise ValueError(f"expected (N, 3) arrays with N = {n}, got {np.shape(pos_m)}")
        row = self._buffer[self._buffered]
        row[0] = t_s
        row[1 : 1 + 3 * n], row[1 + 3 * n : 1 + 6 * n], row[1 + 6 * n :] = (
            np.ravel(pos_m),
            np.ravel(vel_m_s),
            np.ravel(cmd_vel_m_s),
        )
        self._buffered += 1
        self._count += 1
        if self._buffered == len(self._buffer):
            self._flush()

    def extend(self, t_s: np.ndarray, pos_m: np.ndarray, vel_m_s: np.ndarray, cmd_vel_m_s: np.ndarray) -> None:
        """Append T samples at once, as T calls of :meth:`add`: times (T,), states and the
        commands computed from them (T, N, 3) (written straight to the spool file)."""
        count, n = len(t_s), len(self.names)
        for name, a in (("pos_m", pos_m), ("vel_m_s", vel_m_s), ("cmd_vel_m_s", cmd_vel_m_s)):
            if np.shape(a) != (count, n, 3):
                raise ValueError(f"{name}: expected ({count}, {n}, 3), got {np.shape(a)}")
        rows = np.empty((count, self._width), dtype="<f8")
        rows[:, 0] = t_s
        for k, a in enumerate((pos_m, vel_m_s, cmd_vel_m_s)):
            rows[:, 1 + 3 * n * k : 1 + 3 * n * (k + 1)] = np.reshape(a, (count, 3 * n))
        self._flush()
        self._spool.write(memoryview(rows).cast("B"))
        self._count += count

    def _flush(self) -> None:
        if self._buffered:
            self._spool.write(memoryview(self._buffer[: self._buffered]).cast("B"))
            self._buffered = 0
        self._spool.flush()

    def trajectory(self) -> Trajectory:
        """Every sample so far, as arrays mapped from the spool file (t_s (T,), the rest (T, N, 3))."""
        n = len(self.names)
        self._flush()
        if self._count == 0:
            empty = np.zeros((0, n, 3))
            return Trajectory(np.zeros(0), empty, empty.copy(), empty.copy(), self.names, self.groups, self.roles)
        rows = np.memmap(self._spool, dtype="<f8", mode="c", shape=(self._count, self._width))
        block = [rows[:, 1 + 3 * n * k : 1 + 3 * n * (k + 1)].reshape(self._count, n, 3) for k in range(3)]
        return Trajectory(
            t_s=rows[:, 0],
            pos_m=block[0],
            vel_m_s=block[1],
            cmd_vel_m_s=block[2],
            names=self.names,
            groups=self.groups,
            roles=self.roles,
        )


def recorder_for(plan: FormationPlan, group_names: tuple[str, ...]) -> TrajectoryRecorder:
    """A recorder with the plan's vehicle names, group names (by plan.group_index) and roles."""
    groups = [group_names[g] for g in plan.group_index]
    roles = ["leader" if lead else "follower" for lead in plan.is_leader]
    return TrajectoryRecorder(plan.names, groups, roles)


# ---------------------------------------------------------------- trajectory.csv


def csv_formats(names, groups, roles) -> list[str]:
    """Each vehicle's row after the time: its "vehicle,group,role" text (a % in a name
    escaped) and the %-format of its nine values, newline-terminated."""
    labels = (f"{name},{group},{role}".replace("%", "%%") for name, group, role in zip(names, groups, roles))
    return [f"{label},{_CSV_VALUES}\n" for label in labels]


def csv_rows(t_s: float, formats: list[str], pos_m: np.ndarray, vel_m_s: np.ndarray, cmd_vel_m_s: np.ndarray) -> str:
    """The trajectory.csv rows of one sample (every vehicle in order; ``formats``: csv_formats),
    formatted at once: the rows' formats joined by the time (which holds no %) take every
    vehicle's nine values in one %-operation (plain floats, which format fastest)."""
    prefix = f"{t_s:.6f},"
    values = np.concatenate([pos_m, vel_m_s, cmd_vel_m_s], axis=1).ravel().tolist()
    return (prefix + prefix.join(formats)) % tuple(values)


def write_trajectory(path: str | Path, traj: Trajectory) -> None:
    """Write ``traj`` as trajectory.csv (one row per sample and vehicle, in vehicle order)."""
    formats = csv_formats(traj.names, traj.groups, traj.roles)
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(CSV_COLUMNS) + "\n")
        for k in range(len(traj.t_s)):
            fh.write(csv_rows(float(traj.t_s[k]), formats, traj.pos_m[k], traj.vel_m_s[k], traj.cmd_vel_m_s[k]))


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
    return Trajectory(
        t_s=values[:, 0, 0].copy(),
        pos_m=values[:, :, 1:4],
        vel_m_s=values[:, :, 4:7],
        cmd_vel_m_s=values[:, :, 7:10],
        names=names,
        groups=tuple(str(g) for g in labels[:n, 1]),
        roles=tuple(str(r) for r in labels[:n, 2]),
    )


# ---------------------------------------------------------------- summary.json and the whole directory


def latest_sample_time_s(path: str | Path) -> float:
    """The newest sample time of a trajectory.csv being written (0.0 while there is none yet):
    what a watcher of a run (the tests, benchmarks/reliability.py) waits on. A row still
    being written is not counted."""
    try:
        lines = Path(path).read_text(encoding="utf-8", errors="replace").splitlines()[1:]  # may end mid-character
    except FileNotFoundError:
        return 0.0
    whole = [ln for ln in lines if ln.count(",") == len(CSV_COLUMNS) - 1]
    return float(whole[-1].split(",", 1)[0]) if whole else 0.0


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


def save_run(
    out_dir: str | Path,
    *,
    plan: FormationPlan,
    trajectory: Trajectory,
    scene: str,
    mission_path: str | Path | None,
    wall_s: float | None,
    extra: dict[str, Any] | None = None,
    figures: bool = True,
    released: dict[str, dict[str, Any]] | None = None,
    write_csv: bool = True,
) -> dict[str, Any]:
    """Write a complete run directory and return its summary.

    Computes the summary from the trajectory (formation.metrics.summarise; ``released``:
    the vehicles no longer flown, each with facts (why, when, end state) added to its
    entry of the summary's ``released`` block), adds ``extra`` (mode, apf_method,
    end_reason, exit_code, error, ...), judges the run's safety (formation.metrics.safety_verdict:
    a flown run, exit code 0, 1 or 5, that collided or came closer than the safety distance
    exits EXIT_UNSAFE, its error saying how), writes trajectory.csv (unless ``write_csv`` is
    False: a live run streamed it while flying), summary.json, the mission copy and (unless
    ``figures`` is False) the figures."""
    released = released or {}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = metrics.summarise(
        plan,
        trajectory.t_s,
        trajectory.pos_m,
        trajectory.vel_m_s,
        trajectory.cmd_vel_m_s,
        scene=scene,
        wall_s=wall_s,
        released=tuple(released),
    )
    for name, facts in released.items():
        summary["released"][name].update(facts)
    summary.update(extra or {})
    unsafe = metrics.safety_verdict(summary, plan.safety_distance_m)
    if unsafe is not None and summary.get("exit_code") in FLOWN_EXIT_CODES:
        error = summary.get("error")
        summary.update(exit_code=EXIT_UNSAFE, error=unsafe + (f"; {error}" if error else ""))
    if mission_path is not None:
        src = Path(mission_path)
        if src.resolve() != (out / MISSION_COPY).resolve():
            shutil.copyfile(src, out / MISSION_COPY)
    if write_csv:
        write_trajectory(out / TRAJECTORY_CSV, trajectory)
    write_summary(out / SUMMARY_JSON, summary)
    if figures:
        from companion.figures import draw_figures  # matplotlib only when drawing

        method = summary.get("apf_method")
        draw_figures(out, trajectory, plan, title=f"{scene}, {method} APF" if method else scene)
    return summary
