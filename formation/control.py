"""One control tick for every vehicle: consensus + potential field + limits.

``control_step`` is a pure function of arrays (no clock, no I/O). The companion
calls it once per control period with the latest telemetry and sends the returned
setpoints; the offline run feeds the same function the vehicle model's state.

Per vehicle i (docs/method.md explains each choice):

1. nominal velocity: a companion-steered leader flies to its goal with a speed that
   falls to zero at the goal (so it settles, unlike the paper's leader); a follower
   takes one step of eq 16 with the consensus acceleration (eqs 5, 10-12 corrected);
2. potential field: the attraction point of eq 7 sits ahead of the UAV along its
   nominal velocity; obstacles are static obstacles and all other UAVs. The improved
   field samples n headings (eq 17) of eq 7 + eq 18 and smooths them over time;
   the classic one follows the negative gradient of eq 7 + eq 8;
3. blend: the APF heading takes over continuously as clearance shrinks;
4. safety filter: the approach speed to any UAV or obstacle closer than the safety
   distance plus a margin is capped (a discrete barrier condition);
5. limits: speed, acceleration (change of the command per tick), climb and descent;
   a vehicle whose command is not finite is told to stop instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation import potential
from formation.consensus import consensus_accel
from formation.neighbours import obstacle_pairs, uav_pairs
from formation.plan import FormationPlan
from formation.vehicle_model import clip_norm

ALTITUDE_GAIN_1_S = 0.8
SAFETY_GAIN_1_S = 1.0
SAFETY_MARGIN_M = 3.0


@dataclass(frozen=True)
class ControlState:
    """What a tick passes to the next: the smoothed sampled potential (N, n) of the
    improved APF (None before the first tick) and the last commanded velocity (N, 3)."""

    smoothed: np.ndarray | None
    cmd_vel_m_s: np.ndarray


@dataclass(frozen=True)
class Command:
    """Setpoints of one tick, ENU: vel_m_s (N, 3), acc_m_s2 (N, 3) feed-forward,
    apf_weight (N,) in [0, 1], and valid (N,) False where a non-finite value was replaced by a stop."""

    vel_m_s: np.ndarray
    acc_m_s2: np.ndarray
    apf_weight: np.ndarray
    valid: np.ndarray


def initial_state(vel_m_s: np.ndarray) -> ControlState:
    """State before the first tick: the command starts from the vehicles' own velocity."""
    return ControlState(smoothed=None, cmd_vel_m_s=np.array(vel_m_s, dtype=float, copy=True))


def _unit(vec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norm = np.linalg.norm(vec, axis=-1)
    return vec / np.maximum(norm, 1e-9)[..., None], norm


def leader_velocity(pos_m: np.ndarray, goal_m: np.ndarray, plan: FormationPlan) -> np.ndarray:
    """Goal seeking of a steered leader (N, 2): cruise speed far away, then the lower of
    a proportional law and the braking profile sqrt(a d), reaching zero at the goal."""
    direction, dist = _unit(goal_m - pos_m)
    brake = np.sqrt(plan.limits.max_accel_m_s2 * dist)
    speed = np.minimum.reduce([np.full_like(dist, plan.leader.cruise_speed_m_s), plan.leader.gain_1_s * dist, brake])
    return direction * speed[:, None]


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _repulsion_sets(plan: FormationPlan, pos2: np.ndarray):
    """Pairs (UAV, obstacle-like) within the potential's reach: static obstacles and other UAVs.

    Returns pair_i, centre (P, 2), radius (P,), sigma (P,), is_uav (P,), pair_j (P,)."""
    apf = plan.apf
    r_u = plan.uav_radius_m
    c = apf.cutoff_sigmas
    reach_obs = np.sqrt((c * apf.sigma_obstacle_m) ** 2 + r_u**2 + plan.obstacle_radius_m**2)
    reach_obs = np.maximum(reach_obs, plan.obstacle_radius_m + max(apf.influence_m, apf.blend_start_m))
    oi, oj = obstacle_pairs(pos2, plan.obstacle_center_m, reach_obs)
    reach_uav = max(np.sqrt((c * apf.sigma_uav_m) ** 2 + 2 * r_u**2), 2.0 * plan.safety_distance_m, apf.influence_m)
    ui, uj = uav_pairs(pos2, reach_uav)
    pair_i = np.concatenate([oi, ui])
    centre = np.concatenate([plan.obstacle_center_m[oj], pos2[uj]])
    radius = np.concatenate([plan.obstacle_radius_m[oj], np.full(len(ui), r_u)])
    sigma = np.concatenate([np.full(len(oi), apf.sigma_obstacle_m), np.full(len(ui), apf.sigma_uav_m)])
    is_uav = np.concatenate([np.zeros(len(oi), bool), np.ones(len(ui), bool)])
    pair_j = np.concatenate([oj, uj])
    return pair_i, centre, radius, sigma, is_uav, pair_j


def _blend_weight(plan: FormationPlan, pos2, pair_i, centre, radius, is_uav) -> np.ndarray:
    """APF weight in [0, 1]: rises smoothly from 0 at the blend start to 1 at full blend.

    Obstacles count their clearance to the surface against (blend_start_m, blend_full_m);
    UAVs count their centre distance against (2, 1) times the safety distance."""
    w = np.zeros(len(pos2))
    if pair_i.size == 0:
        return w
    dist = np.linalg.norm(pos2[pair_i] - centre, axis=1)
    apf = plan.apf
    s = plan.safety_distance_m
    start = np.where(is_uav, 2.0 * s, apf.blend_start_m)
    full = np.where(is_uav, s, apf.blend_full_m)
    clearance = np.where(is_uav, dist, dist - radius)
    np.maximum.at(w, pair_i, _smoothstep((start - clearance) / (start - full)))
    return w


def _apf_heading(plan, pos2, target, state, pair_i, centre, radius, sigma):
    """Heading (N,) chosen by the potential field and the new smoothed potential."""
    apf = plan.apf
    n = len(pos2)
    if apf.method == "classic":
        grad = 2.0 * apf.attraction_gain * (pos2 - target)
        _, rep_grad = potential.classic_repulsion(pos2, pair_i, centre, radius, apf.classic_gain, apf.influence_m, n)
        force = -(grad + rep_grad)
        return np.arctan2(force[:, 1], force[:, 0]), None
    eta = potential.headings(apf.headings)
    points = potential.candidate_points(pos2, eta, apf.step_m)
    total = potential.attraction(points, target, apf.attraction_gain) + potential.gaussian_repulsion(
        points, pair_i, centre, radius, sigma, plan.uav_radius_m, apf.repulsion_gain
    )
    smoothed = potential.smooth(total, state.smoothed, apf.smoothing)
    return potential.best_heading(smoothed, eta), smoothed


def _safety_filter(plan, vel2, pos2, pair_i, centre, radius, is_uav, pair_j, neighbour_vel2) -> np.ndarray:
    """Cap the approach speed: along the unit vector n from the other body to the UAV,
    v . n >= -k (clearance - safety distance) (+ the other UAV's own speed along n, shared
    half and half). A few projection passes handle several neighbours at once."""
    if pair_i.size == 0:
        return vel2
    rel = pos2[pair_i] - centre
    normal, dist = _unit(rel)
    clearance = np.where(is_uav, dist, dist - radius)
    s = plan.safety_distance_m
    active = clearance < s + SAFETY_MARGIN_M
    if not np.any(active):
        return vel2
    normal, clearance = normal[active], clearance[active]
    who, other, uav = pair_i[active], pair_j[active], is_uav[active]
    other_speed = np.where(uav, np.einsum("pd,pd->p", neighbour_vel2[other], normal), 0.0)
    share = np.where(uav, 0.5, 1.0)
    bound = share * (-SAFETY_GAIN_1_S * (clearance - s)) + np.where(uav, 0.5 * other_speed, 0.0)
    out = vel2.copy()
    for _ in range(3):
        along = np.einsum("pd,pd->p", out[who], normal)
        deficit = np.maximum(bound - along, 0.0)
        if not np.any(deficit > 0):
            break
        push = np.zeros_like(out)
        np.add.at(push, who, deficit[:, None] * normal)
        out = out + push
    return out


def control_step(
    plan: FormationPlan,
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    state: ControlState,
    dt_s: float,
    active: np.ndarray | None = None,
) -> tuple[Command, ControlState]:
    """Setpoints for all N vehicles from their (N, 3) ENU positions and velocities.

    active (N,) bool: vehicles whose telemetry is fresh; the others are still avoided
    as obstacles at their last known position but are commanded to stop (and take no
    part in consensus as leaders of anyone: their followers hold their own formation
    slot relative to the stale leader state, which is the safest known reference).
    """
    pos_m = np.asarray(pos_m, dtype=float)
    vel_m_s = np.asarray(vel_m_s, dtype=float)
    n = plan.n
    if pos_m.shape != (n, 3) or vel_m_s.shape != (n, 3):
        raise ValueError(f"expected (N, 3) = ({n}, 3) positions and velocities, got {pos_m.shape} and {vel_m_s.shape}")
    active = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    pos2, vel2 = pos_m[:, :2], vel_m_s[:, :2]
    lim = plan.limits

    # 1. nominal law
    acc_cons = consensus_accel(pos2, vel2, plan.offsets_m, plan.leader_index, plan.laplacian,
                               plan.pinning, plan.consensus.omega, plan.consensus.phi)
    nominal = vel2 + dt_s * acc_cons
    steer = plan.is_leader & plan.steer_leader
    nominal[steer] = leader_velocity(pos2[steer], plan.goals_m[steer], plan)
    nominal[plan.is_leader & ~plan.steer_leader] = vel2[plan.is_leader & ~plan.steer_leader]
    nominal = clip_norm(nominal, lim.max_speed_m_s)

    # 2. potential field
    pair_i, centre, radius, sigma, is_uav, pair_j = _repulsion_sets(plan, pos2)
    target = pos2 + nominal * (plan.apf.lookahead_m / plan.leader.cruise_speed_m_s)
    heading, smoothed = _apf_heading(plan, pos2, target, state, pair_i, centre, radius, sigma)

    # 3. blend
    w = _blend_weight(plan, pos2, pair_i, centre, radius, is_uav)
    speed = np.maximum(np.linalg.norm(nominal, axis=1), w * plan.leader.cruise_speed_m_s)
    apf_vel = speed[:, None] * np.column_stack([np.cos(heading), np.sin(heading)])
    horiz = (1.0 - w)[:, None] * nominal + w[:, None] * apf_vel

    # 4. safety filter, 5. limits
    horiz = _safety_filter(plan, horiz, pos2, pair_i, centre, radius, is_uav, pair_j, vel2)
    horiz = clip_norm(horiz, lim.max_speed_m_s)
    prev = state.cmd_vel_m_s
    horiz = prev[:, :2] + clip_norm(horiz - prev[:, :2], lim.max_accel_m_s2 * dt_s)
    vert = np.clip(ALTITUDE_GAIN_1_S * (plan.altitude_m - pos_m[:, 2]), -lim.max_descent_m_s, lim.max_climb_m_s)
    vert = prev[:, 2] + np.clip(vert - prev[:, 2], -lim.max_accel_m_s2 * dt_s, lim.max_accel_m_s2 * dt_s)
    vel_cmd = np.column_stack([horiz, vert])
    vel_cmd[~active] = 0.0
    acc_cmd = clip_norm((vel_cmd - prev) / dt_s, lim.max_accel_m_s2)
    acc_cmd[~active] = 0.0

    valid = np.isfinite(vel_cmd).all(axis=1) & np.isfinite(acc_cmd).all(axis=1)
    vel_cmd[~valid] = 0.0
    acc_cmd[~valid] = 0.0
    if smoothed is not None and not np.isfinite(smoothed).all():
        smoothed = None
    command = Command(vel_m_s=vel_cmd, acc_m_s2=acc_cmd, apf_weight=w, valid=valid)
    return command, ControlState(smoothed=smoothed, cmd_vel_m_s=vel_cmd.copy())
