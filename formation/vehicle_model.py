"""Point-mass multicopter model shared by the offline run and the MAVLink simulator.

The state of N vehicles is a position and a velocity, both (N, 3) arrays in an
east-north-up frame (metres, metres per second; index 2 is height, positive up).
The vehicle behaves like a multicopter's velocity loop: the acceleration is a
first-order response towards the commanded velocity plus an acceleration
feed-forward, limited in magnitude, and the resulting velocity is limited
horizontally and vertically. This is the double integrator of the paper
(eq 3, eq 9 with K = [[0, 1], [0, 0]]) with a realistic inner loop closed around it.

The model and its limits are written once, in formation.kernels.vehicle, which the
compiled offline flight calls too; :func:`step`, :func:`clip_norm` and
:func:`limit_velocity` are their face for numpy callers (the simulator, the live run,
formation.tracking).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy as np


@dataclass(frozen=True)
class VehicleLimits:
    """Physical limits of one vehicle type.

    max_speed_m_s: horizontal speed limit.
    max_accel_m_s2: limit of the acceleration vector's magnitude.
    max_climb_m_s / max_descent_m_s: vertical speed limits (both positive numbers).
    vel_time_constant_s: time constant of the velocity-tracking response.
    """

    max_speed_m_s: float = 8.0
    max_accel_m_s2: float = 3.0
    max_climb_m_s: float = 2.5
    max_descent_m_s: float = 1.5
    vel_time_constant_s: float = 0.3


def row_norm(vec: np.ndarray) -> np.ndarray:
    """The Euclidean norm of each row of ``vec`` (over its last axis): np.linalg.norm's, bit for bit below
    8 columns (its squares summed in order), without its overhead."""
    sq = vec * vec
    total = sq[..., 0]
    for k in range(1, vec.shape[-1]):
        total = total + sq[..., k]
    return np.sqrt(total)


_KERNELS: ModuleType | None = None


def _kernels() -> ModuleType:
    """formation.kernels.vehicle, its cache made fresh before the first call
    (formation.kernels.base.fresh). Imported on first use, not with this module: the kernels
    package imports formation.mission, which imports VehicleLimits from here."""
    global _KERNELS
    if _KERNELS is None:
        from formation.kernels import base, vehicle

        base.fresh()
        _KERNELS = vehicle
    return _KERNELS


def _rows(a: np.ndarray | None, n: int) -> np.ndarray:
    """``a`` as (n, 3) contiguous float64 rows (a (3,) row repeated; None: no rows)."""
    if a is None:
        return np.zeros((0, 3))
    out = np.asarray(a, dtype=np.float64)
    if out.shape != (n, 3):
        out = np.broadcast_to(out, (n, 3))
    if not (out.flags.c_contiguous and out.flags.writeable):  # the kernel is compiled for these only
        out = np.array(out, order="C")
    return out


def clip_norm(vec: np.ndarray, limit: float | np.ndarray) -> np.ndarray:
    """Scale each row of ``vec`` down so that its Euclidean norm is at most ``limit`` (a
    number, or one per row): formation.kernels.vehicle.clip_row of each."""
    out = np.array(vec, dtype=np.float64, order="C")
    rows = out.reshape(-1, out.shape[-1])  # a view: the kernel clips ``out`` in place
    lim = np.asarray(limit, dtype=np.float64)
    if lim.ndim == 0:
        lim = np.full(rows.shape[0], float(lim))
    elif lim.shape != rows.shape[:1]:
        raise ValueError(f"clip_norm: expected one limit or {rows.shape[0]}, got shape {lim.shape}")
    _kernels().clip_rows(rows, np.require(lim, requirements=("C", "W")))
    return out


def limit_velocity(vel_m_s: np.ndarray, limits: VehicleLimits) -> np.ndarray:
    """Apply the horizontal speed limit and the climb/descent limits to (N, 3) velocities
    (formation.kernels.vehicle.limit_row of each)."""
    out = np.array(vel_m_s, dtype=np.float64, order="C")
    _kernels().limit_rows(out, float(limits.max_speed_m_s), float(limits.max_climb_m_s), float(limits.max_descent_m_s))
    return out


def step(
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    vel_cmd_m_s: np.ndarray,
    acc_ff_m_s2: np.ndarray,
    dt_s: float,
    limits: VehicleLimits,
    wind_m_s: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Advance N vehicles by ``dt_s`` and return the new (position, velocity)
    (formation.kernels.vehicle.step, which the compiled offline flight runs too).

    vel_cmd_m_s, acc_ff_m_s2: (N, 3) commanded velocity and acceleration feed-forward.
    wind_m_s: optional (3,) or (N, 3) air-mass velocity; it adds a drag-like push
    towards the wind velocity that the velocity loop then rejects (a steady offset
    of the order of the wind times the time constant ratio is left, as on a real
    copter whose loop has no integrator).

    Integration is exact for constant acceleration over the step (eq 16:
    x += T v + T^2/2 a, v += T a), so the model matches the discretised
    consensus of the core.
    """
    pos = np.array(pos_m, dtype=np.float64, order="C")
    vel = np.array(vel_m_s, dtype=np.float64, order="C")
    n = pos.shape[0]
    lim = (
        float(limits.max_speed_m_s), float(limits.max_accel_m_s2), float(limits.max_climb_m_s),
        float(limits.max_descent_m_s), float(limits.vel_time_constant_s),
    )  # fmt: skip
    _kernels().step(lim, pos, vel, _rows(vel_cmd_m_s, n), _rows(acc_ff_m_s2, n), _rows(wind_m_s, n), float(dt_s))
    return pos, vel


def dead_reckoned(
    pos_m: np.ndarray, vel_m_s: np.ndarray, age_s: np.ndarray, run_on_s: np.ndarray, decel_m_s2: float
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) positions and velocities of vehicles last heard ``age_s`` (N,) ago at ``pos_m``
    with ``vel_m_s``, had each flown on at that horizontal velocity for ``run_on_s`` (N,) (its
    autopilot's setpoint time-out: nothing stops it sooner if our setpoints do not reach it)
    and then braked to a stop at ``decel_m_s2``; the height is taken as held."""
    pos = np.array(pos_m, dtype=float)
    vel = np.array(vel_m_s, dtype=float)
    age = np.maximum(np.asarray(age_s, dtype=float), 0.0)
    v2 = vel[:, :2]
    speed = np.linalg.norm(v2, axis=1)
    t_brake = np.clip(age - run_on_s, 0.0, speed / decel_m_s2)
    left = np.where(speed > 0, 1.0 - decel_m_s2 * t_brake / np.maximum(speed, 1e-9), 0.0)
    pos[:, :2] += v2 * (np.minimum(age, run_on_s) + t_brake * (1.0 + left) / 2.0)[:, None]
    vel[:, :2] = v2 * left[:, None]
    vel[:, 2] = 0.0
    return pos, vel
