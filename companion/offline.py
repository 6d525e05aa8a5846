"""The offline run: the control law and the shared vehicle model in one loop, no MAVLink.

Vehicles start as "airborne" whatever the mission's ``start`` says: at their mission
positions, at their group's altitude, with their initial velocities. Each control
period the core computes setpoints from the current state (recorded with that state),
then the vehicle model advances by the period in ``physics_dt_s`` substeps with the
setpoint held, as an autopilot holds the last setpoint between ticks.

The run ends when every companion-steered leader has been within its goal tolerance,
every follower within :data:`HOLD_FORMATION_M` of its slot and every vehicle slower
than :data:`HOLD_SPEED_M_S` for ``mission.hold_s`` seconds
without a break (end_reason "hold"), or at ``mission.duration_s`` (end_reason "duration").
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from formation import vehicle_model
from formation.control import control_step, initial_state
from formation.mission import Mission
from formation.plan import FormationPlan, plan_from_mission
from companion.rundir import Trajectory, recorder_for

HOLD_SPEED_M_S = 0.2
HOLD_FORMATION_M = 0.5
PHYSICS_DT_S = 0.02  # 50 Hz, the simulator's default physics rate


@dataclass(frozen=True)
class OfflineResult:
    """A finished offline run: its trajectory, the plan flown, why it ended
    ("hold" or "duration") and the wall-clock time of the loop."""

    trajectory: Trajectory
    plan: FormationPlan
    end_reason: str
    wall_s: float


def initial_airborne_state(mission: Mission) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) ENU positions at group altitude and (N, 3) initial velocities, mission order."""
    pos = np.array([[*v.position_m, g.altitude_m] for g in mission.groups for v in g.vehicles], dtype=float)
    vel = np.array([[*v.velocity_m_s, 0.0] for g in mission.groups for v in g.vehicles], dtype=float)
    return pos.reshape(-1, 3), vel.reshape(-1, 3)


def settled(plan: FormationPlan, pos_m: np.ndarray, vel_m_s: np.ndarray, speed_m_s: float = HOLD_SPEED_M_S,
            formation_m: float = HOLD_FORMATION_M) -> bool:
    """True when every steered leader is within goal tolerance of its goal (horizontally),
    every follower within ``formation_m`` of its slot (leader position + offset) and every
    vehicle's 3-D speed below ``speed_m_s``: the condition the hold at the goal counts."""
    steered = plan.is_leader & plan.steer_leader
    goal_err = np.linalg.norm(pos_m[steered, :2] - plan.goals_m[steered], axis=1)
    slot_err = np.linalg.norm(pos_m[:, :2] - pos_m[plan.leader_index, :2] - plan.offsets_m, axis=1)[~plan.is_leader]
    slow = np.linalg.norm(vel_m_s, axis=1) < speed_m_s
    return bool(np.all(goal_err <= plan.leader.goal_tolerance_m) and np.all(slot_err <= formation_m) and np.all(slow))


def run_offline(mission: Mission, apf_method: str | None = None, physics_dt_s: float = PHYSICS_DT_S) -> OfflineResult:
    """Simulate ``mission`` with the core (``apf_method`` overrides the mission's APF method)."""
    plan = plan_from_mission(mission, apf_method)
    dt = mission.time_step_s
    substeps = max(1, math.ceil(dt / physics_dt_s - 1e-9))
    sub_dt = dt / substeps
    n_ticks = math.ceil(mission.duration_s / dt - 1e-9)
    recorder = recorder_for(plan, tuple(g.name for g in mission.groups))
    pos, vel = initial_airborne_state(mission)
    state = initial_state(vel)
    hold_since: float | None = None
    end_reason = "duration"
    start = time.perf_counter()
    for k in range(n_ticks + 1):
        t = round(k * dt, 9)
        command, state = control_step(plan, pos, vel, state, dt)
        recorder.add(t, pos, vel, command.vel_m_s)
        if settled(plan, pos, vel):
            hold_since = t if hold_since is None else hold_since
            if t - hold_since >= mission.hold_s - 1e-9:
                end_reason = "hold"
                break
        else:
            hold_since = None
        if k == n_ticks:
            break
        for _ in range(substeps):
            pos, vel = vehicle_model.step(pos, vel, command.vel_m_s, command.acc_m_s2, sub_dt, mission.limits)
    wall_s = time.perf_counter() - start
    return OfflineResult(recorder.trajectory(), plan, end_reason, wall_s)
