"""Point-mass multicopter model shared by the offline run and the MAVLink simulator.

The state of N vehicles is a position and a velocity, both (N, 3) arrays in an
east-north-up frame (metres, metres per second; index 2 is height, positive up).
The vehicle behaves like a multicopter's velocity loop: the acceleration is a
first-order response towards the commanded velocity plus an acceleration
feed-forward, limited in magnitude, and the resulting velocity is limited
horizontally and vertically. This is the double integrator of the paper
(eq 3, eq 9 with K = [[0, 1], [0, 0]]) with a realistic inner loop closed around it.
"""

from __future__ import annotations

from dataclasses import dataclass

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


def clip_norm(vec: np.ndarray, limit: float | np.ndarray) -> np.ndarray:
    """Scale each row of ``vec`` down so that its Euclidean norm is at most ``limit``."""
    norm = row_norm(vec)[..., None]
    limit = np.asarray(limit, dtype=float)
    if limit.ndim == 1:
        limit = limit[:, None]
    scale = np.where(norm > limit, limit / np.maximum(norm, 1e-12), 1.0)
    return vec * scale


def limit_velocity(vel_m_s: np.ndarray, limits: VehicleLimits) -> np.ndarray:
    """Apply the horizontal speed limit and the climb/descent limits to (N, 3) velocities."""
    out = np.array(vel_m_s, dtype=float, copy=True)
    out[:, :2] = clip_norm(out[:, :2], limits.max_speed_m_s)
    out[:, 2] = np.clip(out[:, 2], -limits.max_descent_m_s, limits.max_climb_m_s)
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
    """Advance N vehicles by ``dt_s`` and return the new (position, velocity).

    vel_cmd_m_s, acc_ff_m_s2: (N, 3) commanded velocity and acceleration feed-forward.
    wind_m_s: optional (3,) or (N, 3) air-mass velocity; it adds a drag-like push
    towards the wind velocity that the velocity loop then rejects (a steady offset
    of the order of the wind times the time constant ratio is left, as on a real
    copter whose loop has no integrator).

    Integration is exact for constant acceleration over the step (eq 16:
    x += T v + T^2/2 a, v += T a), so the model matches the discretised
    consensus of the core.
    """
    pos = np.asarray(pos_m, dtype=float)
    vel = np.asarray(vel_m_s, dtype=float)
    target = limit_velocity(np.asarray(vel_cmd_m_s, dtype=float), limits)
    tau_s = max(limits.vel_time_constant_s, dt_s)  # an explicit step never overshoots
    acc = np.asarray(acc_ff_m_s2, dtype=float) + (target - vel) / tau_s
    if wind_m_s is not None:
        acc = acc + 0.2 * (np.asarray(wind_m_s, dtype=float) - vel) / tau_s
    acc = clip_norm(acc, limits.max_accel_m_s2)
    new_vel = vel + dt_s * acc
    new_vel = limit_velocity(new_vel, limits)
    acc = (new_vel - vel) / dt_s
    new_pos = pos + dt_s * vel + 0.5 * dt_s * dt_s * acc
    return new_pos, new_vel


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
