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
3. the same limits (:func:`formation.control.limited_step`) and altitude hold; the offline
   loop itself (vehicle model, physics substeps, the hold condition of
   :mod:`formation.hold`) is :func:`companion.offline.run_offline`'s.
"""

from __future__ import annotations

import math

import numpy as np

from companion.errors import CompanionError
from companion.offline import PHYSICS_DT_S, OfflineResult, initial_airborne_state, run_offline
from formation.control import ALTITUDE_GAIN_1_S, leader_velocity, limited_step
from formation.mission import Mission
from formation.plan import FormationPlan, plan_from_mission
from formation.vehicle_model import clip_norm

POLYGON_SIDES = 16
TIME_HORIZON_S = 5.0  # how far ahead ORCA avoids other UAVs ...
TIME_HORIZON_OBSTACLE_S = 5.0  # ... and static obstacles
NEIGHBOUR_DIST_M = 50.0  # UAVs within this distance are considered
MAX_NEIGHBOURS = 16
KEEP_RIGHT_RAD = 0.01


class OrcaUnavailable(CompanionError, RuntimeError):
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
    sim.set_agent_defaults(
        NEIGHBOUR_DIST_M,
        MAX_NEIGHBOURS,
        TIME_HORIZON_S,
        TIME_HORIZON_OBSTACLE_S,
        plan.safety_distance_m / 2,
        plan.limits.max_speed_m_s,
    )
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


def run_orca(
    mission: Mission, physics_dt_s: float = PHYSICS_DT_S, *, vehicle_model: str = "ideal", seed: int = 0
) -> OfflineResult:
    """Fly ``mission`` offline with ORCA (the offline loop of :func:`companion.offline.run_offline`
    with this controller); the result's plan is the mission's (improved APF parameters unused)."""
    plan = plan_from_mission(mission)
    pos0, vel0 = initial_airborne_state(mission)
    sim = _simulator(plan, pos0[:, :2], mission.time_step_s)
    previous = vel0.copy()

    def control(plan: FormationPlan, pos: np.ndarray, vel: np.ndarray, dt_s: float, pos_sigma_m: np.ndarray):
        nonlocal previous  # ORCA keeps the reported positions apart: it takes no margin for their errors
        horiz = orca_velocity(sim, plan, pos[:, :2], vel[:, :2])
        wanted = np.column_stack([horiz, ALTITUDE_GAIN_1_S * (plan.altitude_m - pos[:, 2])])
        cmd_vel, cmd_acc = limited_step(plan, wanted, previous, dt_s)
        if not (np.isfinite(cmd_vel).all() and np.isfinite(cmd_acc).all()):
            raise FloatingPointError("ORCA gave a non-finite velocity")
        previous = cmd_vel
        return cmd_vel, cmd_acc

    return run_offline(
        mission, physics_dt_s=physics_dt_s, vehicle_model=vehicle_model, seed=seed, controller=control, plan=plan
    )
