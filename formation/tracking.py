"""Velocity tracking around an autopilot's velocity loop (not in the paper).

The control law, and its safety filter above all, assume the commanded velocity is flown
after a first-order lag (``vel_time_constant_s``). ArduPilot's GUIDED mode makes that true:
it integrates velocity setpoints into a position target and holds it. PX4's offboard
velocity control is a velocity PID alone, on an airframe whose drag only its slow
integrator cancels: it reaches two thirds of a step within a second and creeps after,
and in gusts it is off by a good part of the gust for seconds (on the simulator's PX4
model in 5 m/s wind with 1.5 m/s gusts: 0.52 m/s median, 1.34 m/s p99 while hovering).

For such vehicles the companion closes an outer loop. With m the velocity the lag model
flies after the law's commands v, and v_meas the reported velocity, the setpoint sent is

    u = v + gain (m - v_meas),

a proportional boost of the autopilot's own velocity loop (gain 1 doubles it: the same
hover errors become 0.32 / 0.83 m/s). There is no integral: the law's own position
feedback (consensus, goal seeking) already removes what is left, and an integral on the
model's open-loop path fights it. The result is kept within the speed limit and within
one tick's acceleration limit of the previous setpoint, horizontally; the vertical axis
is left to the law's own altitude feedback. A vehicle not tracked gets u = v and its
model restarts from what it does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation.vehicle_model import VehicleLimits, clip_norm

GAIN = 1.0  # doubles PX4's MPC_XY_VEL_P_ACC; its dead time and lag leave about 55 deg of phase margin


@dataclass(frozen=True)
class TrackingState:
    """(N, 2) horizontal: the lag model's velocity and the setpoint sent at the previous tick."""

    model_vel_m_s: np.ndarray
    sent_vel_m_s: np.ndarray


def initial_tracking(vel_m_s: np.ndarray) -> TrackingState:
    """Before the first tick: model and setpoint at the vehicles' own velocity."""
    vel2 = np.nan_to_num(np.asarray(vel_m_s, dtype=float)[:, :2])
    return TrackingState(vel2.copy(), vel2.copy())


def track(
    limits: VehicleLimits,
    state: TrackingState,
    cmd_vel_m_s: np.ndarray,
    vel_m_s: np.ndarray,
    dt_s: float,
    tracked: np.ndarray,
) -> tuple[np.ndarray, TrackingState]:
    """(N, 3) setpoints for the law's commands ``cmd_vel_m_s`` given the reported
    velocities ``vel_m_s``, and the next state (module docstring); rows not ``tracked``
    (N,) are the commands unchanged."""
    cmd = np.asarray(cmd_vel_m_s, dtype=float)
    vel2 = np.nan_to_num(np.asarray(vel_m_s, dtype=float)[:, :2])
    on = np.asarray(tracked, dtype=bool)[:, None]
    tau_s = max(limits.vel_time_constant_s, dt_s)
    wanted = cmd[:, :2] + GAIN * (state.model_vel_m_s - vel2)
    step = limits.max_accel_m_s2 * dt_s
    sent2 = clip_norm(state.sent_vel_m_s + clip_norm(wanted - state.sent_vel_m_s, step), limits.max_speed_m_s)
    sent2 = np.where(on & np.isfinite(sent2), sent2, cmd[:, :2])
    model = state.model_vel_m_s + (cmd[:, :2] - state.model_vel_m_s) * (dt_s / tau_s)
    out = cmd.copy()
    out[:, :2] = sent2
    return out, TrackingState(
        model_vel_m_s=np.where(on, model, vel2),
        sent_vel_m_s=sent2,
    )
