"""The vehicle model, written once: a multicopter's velocity loop closed around the double
integrator of the paper (eq 3, eq 9 with K = [[0, 1], [0, 0]]), integrated exactly over a
step (eq 16), and the speed limits it and the control law keep.

numba compiles these functions for the kernels (formation.kernels.step flies the offline
run of the ideal model with :func:`step`) and for formation.vehicle_model, their numpy
face (the simulator, the other vehicle models, the live run's guard); with
NUMBA_DISABLE_JIT=1 they run as plain Python.
"""

from __future__ import annotations

import math

import numpy as np

from formation.kernels.base import jit


@jit
def shrink(norm: float, limit: float) -> float:
    """The factor that scales a vector of ``norm`` down to ``limit`` where it is longer, else 1
    (a NaN norm: 1, the vector left as it is)."""
    return limit / max(norm, 1e-12) if norm > limit else 1.0


@jit
def clip_row(v: np.ndarray, limit: float) -> None:
    """Scale the vector ``v`` down in place so that its Euclidean norm is at most ``limit``
    (its squares summed in order; :func:`shrink`)."""
    s = 0.0
    for c in range(v.shape[0]):
        s += v[c] * v[c]
    scale = shrink(math.sqrt(s), limit)
    if scale != 1.0:
        for c in range(v.shape[0]):
            v[c] *= scale


@jit
def limit_row(v: np.ndarray, max_speed: float, max_climb: float, max_descent: float) -> None:
    """The horizontal speed limit and the climb and descent limits on one (3,) velocity, in
    place (a NaN stays NaN)."""
    clip_row(v[:2], max_speed)
    z = v[2]
    v[2] = -max_descent if z < -max_descent else (max_climb if z > max_climb else z)


@jit
def clip_rows(vec: np.ndarray, limit: np.ndarray) -> None:
    """:func:`clip_row` of each row of ``vec`` (M, K) with its ``limit`` (M,), in place."""
    for i in range(vec.shape[0]):
        clip_row(vec[i], limit[i])


@jit
def limit_rows(vel: np.ndarray, max_speed: float, max_climb: float, max_descent: float) -> None:
    """:func:`limit_row` of each row of ``vel`` (N, 3), in place."""
    for i in range(vel.shape[0]):
        limit_row(vel[i], max_speed, max_climb, max_descent)


@jit
def step(
    limits: tuple[float, float, float, float, float],
    pos: np.ndarray,
    vel: np.ndarray,
    vel_cmd: np.ndarray,
    acc_ff: np.ndarray,
    wind: np.ndarray,
    dt: float,
) -> None:
    """Advance N vehicles by ``dt`` in place: positions and velocities (N, 3) under the
    commanded velocities and acceleration feed-forward (N, 3). ``limits``: max speed,
    acceleration, climb, descent and the velocity time constant tau.

    The acceleration is the feed-forward plus (limited command - velocity) / max(tau, dt)
    (an explicit step never overshoots), plus with ``wind`` (N, 3) a drag-like push of 0.2
    (wind - velocity) / tau that the loop then rejects (``wind`` of no rows: still air, no
    drag); it is limited in norm, the new velocity is limited, and the position advances by
    eq 16 with the acceleration that was flown: x += T v + T^2/2 a, v += T a, exact for a
    constant acceleration over the step, as the core's discretised consensus."""
    max_speed, max_accel, max_climb, max_descent, time_constant = limits
    tau = max(time_constant, dt)
    windy = wind.shape[0] > 0
    target, acc, new_vel = np.empty(3), np.empty(3), np.empty(3)
    for i in range(pos.shape[0]):
        target[:] = vel_cmd[i]
        limit_row(target, max_speed, max_climb, max_descent)
        for c in range(3):
            acc[c] = acc_ff[i, c] + (target[c] - vel[i, c]) / tau
            if windy:
                acc[c] = acc[c] + 0.2 * (wind[i, c] - vel[i, c]) / tau
        clip_row(acc, max_accel)
        for c in range(3):
            new_vel[c] = vel[i, c] + dt * acc[c]
        limit_row(new_vel, max_speed, max_climb, max_descent)
        for c in range(3):
            a = (new_vel[c] - vel[i, c]) / dt
            pos[i, c] = pos[i, c] + dt * vel[i, c] + 0.5 * dt * dt * a
            vel[i, c] = new_vel[c]
