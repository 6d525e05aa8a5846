"""The ORCA baseline: the same missions flown with ORCA (RVO2, through the optional
``pyrvo`` package: ``pip install 'formation-companion[orca]'``) in place of our law.

Each control period, as in :func:`companion.offline.run_offline`:

1. preferred velocity: a steered leader takes the goal seeking of our law
   (:func:`formation.control.leader_velocity`); a follower flies towards its slot
   (its leader's position + offset) with that same profile, plus its leader's measured
   velocity, capped at the speed limit (our followers' consensus is not ORCA's to use);
   a leader flown by its autopilot keeps its measured velocity; every preferred velocity
   is turned right by :data:`KEEP_RIGHT_RAD`, as the RVO2 examples perturb theirs, or
   two UAVs meeting exactly head-on stop nose to nose (ORCA's symmetric deadlock);
2. ORCA picks, for every UAV, the velocity closest to the preferred one that avoids the
   others (reciprocally, from their measured positions and velocities) and the static
   obstacles over the time horizons below. Agents have radius safety_distance_m / 2, so
   two discs that do not overlap keep one safety distance between centres; each
   cylinder is a polygon of :data:`POLYGON_SIDES` sides circumscribing radius +
   safety_distance_m / 2, so a disc clear of it keeps the safety distance from the
   cylinder's surface;
3. the same limits (:func:`formation.control.limited_step`), the same altitude hold and
   the same vehicle model and physics substeps as our offline run; the same hold
   condition (:func:`companion.offline.settled`) ends the run.
"""

from __future__ import annotations

import math
import time

import numpy as np

from formation import vehicle_model
from formation.control import ALTITUDE_GAIN_1_S, leader_velocity, limited_step
from formation.mission import Mission
from formation.plan import FormationPlan, plan_from_mission
from formation.vehicle_model import clip_norm
from companion.offline import PHYSICS_DT_S, OfflineResult, initial_airborne_state, settled
from companion.rundir import recorder_for

POLYGON_SIDES = 16
TIME_HORIZON_S = 5.0  # how far ahead ORCA avoids other UAVs ...
TIME_HORIZON_OBSTACLE_S = 5.0  # ... and static obstacles
NEIGHBOUR_DIST_M = 50.0  # UAVs within this distance are considered
MAX_NEIGHBOURS = 16
KEEP_RIGHT_RAD = 0.01


class OrcaUnavailable(RuntimeError):
    """pyrvo (the ORCA library's bindings) is not installed."""


def available() -> bool:
    """True when pyrvo can be imported."""
    try:
        import pyrvo  # noqa: F401
    except ImportError:
        return False
    return True


def obstacle_polygon(center_m: np.ndarray, radius_m: float, sides: int = POLYGON_SIDES) -> list[tuple[float, float]]:
    """Vertices, counter-clockwise (as RVO2 wants them), of a regular polygon circumscribing
    the circle of ``radius_m`` about ``center_m``."""
    corner = radius_m / math.cos(math.pi / sides)
    angles = 2 * math.pi * np.arange(sides) / sides
    return [(float(center_m[0] + corner * math.cos(a)), float(center_m[1] + corner * math.sin(a))) for a in angles]


def preferred_velocity(plan: FormationPlan, pos2: np.ndarray, vel2: np.ndarray) -> np.ndarray:
    """Step 1 above, (N, 2)."""
    steer = plan.is_leader & plan.steer_leader
    pref = vel2.copy()
    pref[steer] = leader_velocity(pos2[steer], plan.goals_m[steer], plan)
    follow = ~plan.is_leader
    lead = plan.leader_index[follow]
    slot = pos2[lead] + plan.offsets_m[follow]
    pref[follow] = vel2[lead] + leader_velocity(pos2[follow], slot, plan)
    c, s = math.cos(KEEP_RIGHT_RAD), math.sin(KEEP_RIGHT_RAD)
    return clip_norm(pref @ np.array([[c, -s], [s, c]]), plan.limits.max_speed_m_s)


def _simulator(plan: FormationPlan, pos2: np.ndarray, dt_s: float):
    try:
        import pyrvo
    except ImportError:
        raise OrcaUnavailable("the ORCA baseline needs pyrvo: pip install 'formation-companion[orca]'") from None
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(dt_s)
    sim.set_agent_defaults(NEIGHBOUR_DIST_M, MAX_NEIGHBOURS, TIME_HORIZON_S, TIME_HORIZON_OBSTACLE_S,
                           plan.safety_distance_m / 2, plan.limits.max_speed_m_s)
    for p in pos2:
        sim.add_agent((float(p[0]), float(p[1])))
    for centre, radius in zip(plan.obstacle_center_m, plan.obstacle_radius_m):
        sim.add_obstacle(obstacle_polygon(centre, float(radius) + plan.safety_distance_m / 2))
    sim.process_obstacles()
    return sim


def orca_velocity(sim, plan: FormationPlan, pos2: np.ndarray, vel2: np.ndarray) -> np.ndarray:
    """Step 2 above, (N, 2): ORCA's velocities from the measured state."""
    pref = preferred_velocity(plan, pos2, vel2)
    for i in range(plan.n):
        sim.set_agent_position(i, (float(pos2[i, 0]), float(pos2[i, 1])))
        sim.set_agent_velocity(i, (float(vel2[i, 0]), float(vel2[i, 1])))
        sim.set_agent_pref_velocity(i, (float(pref[i, 0]), float(pref[i, 1])))
    sim.do_step()
    out = np.empty((plan.n, 2))
    for i in range(plan.n):
        v = sim.get_agent_velocity(i)
        out[i] = (v.x, v.y)
    return out


def run_orca(mission: Mission, physics_dt_s: float = PHYSICS_DT_S) -> OfflineResult:
    """Fly ``mission`` offline with ORCA; the result's plan is the mission's (improved APF
    parameters unused)."""
    plan = plan_from_mission(mission)
    dt = mission.time_step_s
    substeps = max(1, math.ceil(dt / physics_dt_s - 1e-9))
    sub_dt = dt / substeps
    n_ticks = math.ceil(mission.duration_s / dt - 1e-9)
    recorder = recorder_for(plan, tuple(g.name for g in mission.groups))
    pos, vel = initial_airborne_state(mission)
    sim = _simulator(plan, pos[:, :2], dt)
    previous = vel.copy()
    hold_since: float | None = None
    end_reason = "duration"
    start = time.perf_counter()
    for k in range(n_ticks + 1):
        t = round(k * dt, 9)
        horiz = orca_velocity(sim, plan, pos[:, :2], vel[:, :2])
        wanted = np.column_stack([horiz, ALTITUDE_GAIN_1_S * (plan.altitude_m - pos[:, 2])])
        cmd_vel, cmd_acc = limited_step(plan.limits, wanted, previous, dt)
        if not (np.isfinite(cmd_vel).all() and np.isfinite(cmd_acc).all()):
            raise FloatingPointError(f"ORCA gave a non-finite velocity at t = {t} s")
        previous = cmd_vel
        recorder.add(t, pos, vel, cmd_vel)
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
            pos, vel = vehicle_model.step(pos, vel, cmd_vel, cmd_acc, sub_dt, mission.limits)
    return OfflineResult(recorder.trajectory(), plan, end_reason, time.perf_counter() - start)
