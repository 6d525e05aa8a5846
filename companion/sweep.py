"""`companion sweep`: seeded random missions (formation.families) flown offline in parallel.

One job is one (family, index, method): its mission seed is derived from the sweep seed,
the family and the index alone (:func:`mission_seed`), so a job's row depends on nothing
else, whichever process, pool or Ray worker flies it. A job never raises: an invalid
generated mission or an exception while flying becomes a row with end_reason "error"
and the error in one line. docs/sweep.md documents the columns.
"""

from __future__ import annotations

import sys
import time
import traceback
import zlib
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from companion.errors import CompanionError
from formation import metrics, warmup
from formation.families import FamilyError, generate
from formation.mission import Mission, MissionError, parse_mission

ORCA = "orca"
EXIT_HOLD, EXIT_DURATION, EXIT_INVALID, EXIT_ERROR = 0, 1, 2, 4
COLUMNS = (
    "family",
    "index",
    "seed",
    "method",
    "scene",
    "start",
    "uavs",
    "groups",
    "obstacles",
    "end_reason",
    "exit_code",
    "error",
    "collisions",
    "min_separation_m",
    "min_separation_same_group_m",
    "min_separation_other_group_m",
    "min_obstacle_clearance_m",
    "safety_breaches",
    "worst_breach_m",
    "time_to_formation_s",
    "time_to_goal_s",
    "leader_goal_error_m",
    "formation_error_final_rms_m",
    "final_speed_max_mps",
    "heading_jitter_rad_s",
    "sim_duration_s",
    "wall_s",
)
_FROM_SUMMARY = (
    "collisions",
    "min_separation_m",
    "min_separation_same_group_m",
    "min_separation_other_group_m",
    "min_obstacle_clearance_m",
    "time_to_formation_s",
    "leader_goal_error_m",
    "formation_error_final_rms_m",
    "final_speed_max_mps",
    "heading_jitter_rad_s",
    "sim_duration_s",
)


class SweepError(CompanionError, ValueError):
    """A sweep option is wrong or a backend is missing; the message names it."""


@dataclass(frozen=True)
class Job:
    """One mission flown with one method; ``max_duration_s`` caps the mission's duration_s, and
    ``uncertainty_sigmas`` replaces the mission's (None: its own)."""

    family: str
    index: int
    seed: int
    method: str
    max_duration_s: float | None = None
    vehicle_model: str = "ideal"
    uncertainty_sigmas: float | None = None


def mission_seed(sweep_seed: int, family: str, index: int) -> int:
    """The seed of mission ``index`` of ``family`` in a sweep seeded ``sweep_seed`` (0 .. 2^32-1)."""
    entropy = [sweep_seed, zlib.crc32(family.encode()), index]
    return int(np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint32)[0])


def plan_jobs(
    families: Sequence[str],
    count: int,
    sweep_seed: int,
    methods: Sequence[str],
    max_duration_s: float | None = None,
    vehicle_model: str = "ideal",
    uncertainty_sigmas: float | None = None,
) -> list[Job]:
    """Jobs in row order: family, then index, then method."""
    return [
        Job(f, k, mission_seed(sweep_seed, f, k), m, max_duration_s, vehicle_model, uncertainty_sigmas)
        for f in families
        for k in range(count)
        for m in methods
    ]


def mission_data(
    family: str, seed: int, max_duration_s: float | None = None, uncertainty_sigmas: float | None = None
) -> dict[str, Any]:
    """The mission mapping of (family, seed), with duration_s capped at ``max_duration_s``
    (and hold_s then at most half of it) and ``uncertainty_sigmas`` where given."""
    data = generate(family, seed)
    if uncertainty_sigmas is not None:
        data["uncertainty_sigmas"] = float(uncertainty_sigmas)
    if max_duration_s is not None and data["duration_s"] > max_duration_s:
        data["duration_s"] = float(max_duration_s)
        data["hold_s"] = min(float(data.get("hold_s", 10.0)), max_duration_s / 2)
    return data


def _short(filename: str) -> str:
    """The last two parts of a path (``formation/control.py``)."""
    return "/".join(Path(filename).parts[-2:])


def _one_line(exc: BaseException) -> str:
    """``Type: message (file:line in function)`` of the innermost frame."""
    text = str(exc).strip().splitlines()
    where = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    at = f" ({_short(where[0].filename)}:{where[0].lineno} in {where[0].name})" if where else ""
    return f"{type(exc).__name__}: {text[0] if text else ''}{at}"


def _fly(mission: Mission, job: Job):
    """Fly the job's mission; the vehicle model's noise is seeded by the mission seed."""
    if job.method == ORCA:
        from companion.orca import run_orca

        return run_orca(mission, vehicle_model=job.vehicle_model, seed=job.seed)
    from companion.offline import run_offline

    return run_offline(mission, job.method, vehicle_model=job.vehicle_model, seed=job.seed)


def _round(value: Any) -> Any:
    return round(value, 4) if isinstance(value, float) else value


def run_job(job: Job) -> dict[str, Any]:
    """Fly one job and return its row (keys :data:`COLUMNS`); never raises an Exception."""
    start = time.perf_counter()
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row.update(family=job.family, index=job.index, seed=job.seed, method=job.method)
    try:
        mission = parse_mission(mission_data(job.family, job.seed, job.max_duration_s, job.uncertainty_sigmas))
    except (FamilyError, MissionError) as exc:
        row.update(end_reason="error", exit_code=EXIT_INVALID, error=f"invalid mission: {exc}")
    else:
        row.update(
            scene=mission.scene,
            start=mission.start,
            uavs=len(mission.vehicles),
            groups=len(mission.groups),
            obstacles=len(mission.obstacles),
        )
        try:
            row.update(_measure(mission, _fly(mission, job)))
        except Exception as exc:  # a failing mission is a row, never the end of the sweep
            row.update(end_reason="error", exit_code=EXIT_ERROR, error=_one_line(exc))
    row["wall_s"] = round(time.perf_counter() - start, 3)
    return row


def _measure(mission: Mission, result) -> dict[str, Any]:
    traj, plan = result.trajectory, result.plan
    summary = metrics.summarise(plan, traj.t_s, traj.pos_m, traj.vel_m_s, traj.cmd_vel_m_s, scene=mission.scene)
    breaches, worst = metrics.safety_breaches(plan, traj.pos_m)
    out = {key: _round(summary[key]) for key in _FROM_SUMMARY}
    out.update(
        end_reason=result.end_reason,
        exit_code=EXIT_HOLD if result.end_reason == "hold" else EXIT_DURATION,
        safety_breaches=breaches,
        worst_breach_m=_round(worst),
        time_to_goal_s=metrics.time_to_goal(plan, traj.t_s, traj.pos_m),
    )
    if result.true_pos_m is not None:  # safety is judged on the truth, not on what the vehicles reported
        out.update(
            {key: _round(value) for key, value in metrics.ground_truth(plan, traj.t_s, result.true_pos_m).items()}
        )
    return out


# ---------------------------------------------------------------- running many jobs


class Progress:
    """Progress on a stream: one line rewritten in place on a terminal, otherwise a plain
    line at every tenth of the jobs (and the last)."""

    def __init__(self, total: int, stream: TextIO | None = None) -> None:
        self.total, self.done, self.errors = total, 0, 0
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.monotonic()

    def update(self, row: dict[str, Any]) -> None:
        self.done += 1
        self.errors += row["end_reason"] == "error"
        elapsed = time.monotonic() - self.start
        left = elapsed / self.done * (self.total - self.done)
        text = (
            f"sweep: {self.done}/{self.total} ({100 * self.done // self.total} %), {self.errors} errors, "
            f"{elapsed:.0f} s elapsed, about {left:.0f} s left"
        )
        if self.tty:
            self.stream.write("\r" + text + ("\n" if self.done == self.total else ""))
        elif self.done == self.total or (10 * self.done) // self.total > (10 * (self.done - 1)) // self.total:
            self.stream.write(text + "\n")
        self.stream.flush()


def _crashed_row(job: Job, exc: BaseException) -> dict[str, Any]:
    row = dict.fromkeys(COLUMNS)
    row.update(
        family=job.family,
        index=job.index,
        seed=job.seed,
        method=job.method,
        end_reason="error",
        exit_code=EXIT_ERROR,
        error=f"worker failed: {_one_line(exc)}",
    )
    return row


def run_jobs(
    jobs: Sequence[Job], workers: int, on_row: Callable[[dict], None] = lambda row: None, ray_address: str | None = None
) -> list[dict[str, Any]]:
    """Every job's row, in job order: in this process (workers == 1), in a pool of
    ``workers`` processes, or as Ray tasks (``ray_address``; "local" starts an instance)."""
    if ray_address is not None:
        return _run_ray(jobs, workers, on_row, ray_address)
    warmup.prepare()  # compiled into the cache once here, so no run's wall_s holds a compile
    rows: list[dict[str, Any] | None] = [None] * len(jobs)
    if workers == 1:
        for k, job in enumerate(jobs):
            rows[k] = run_job(job)
            on_row(rows[k])
        return rows
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run_job, job): k for k, job in enumerate(jobs)}
        try:
            for future in as_completed(futures):
                k = futures[future]
                exc = future.exception()
                rows[k] = _crashed_row(jobs[k], exc) if exc is not None else future.result()
                on_row(rows[k])
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return rows


def _run_ray(jobs: Sequence[Job], workers: int, on_row: Callable[[dict], None], address: str) -> list[dict]:
    try:
        import ray
    except ImportError:
        raise SweepError("--ray: ray is not installed (pip install 'formation-companion[ray]')") from None
    options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    try:
        if address == "local":
            ray.init(num_cpus=workers, **options)
        else:
            ray.init(address=address, **options)
    except Exception as exc:
        raise SweepError(f"--ray {address}: cannot connect ({_one_line(exc)})") from None
    try:
        task = ray.remote(num_cpus=1)(run_job)
        refs = {task.remote(job): k for k, job in enumerate(jobs)}
        rows: list[dict[str, Any] | None] = [None] * len(jobs)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            k = refs[done[0]]
            try:
                rows[k] = ray.get(done[0])
            except Exception as exc:  # the worker died or the task failed inside Ray
                rows[k] = _crashed_row(jobs[k], exc)
            on_row(rows[k])
        return rows
    finally:
        ray.shutdown()
