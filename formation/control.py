"""One control tick for every vehicle: consensus + potential field + limits.

``control_step`` is a pure function of arrays (no clock, no I/O). The companion
calls it once per control period with the latest telemetry and sends the returned
setpoints; the offline run feeds the same function the vehicle model's state.

Per vehicle i (docs/method.md explains each choice):

1. nominal velocity: a companion-steered leader flies to its goal with a speed that
   falls to zero at the goal (so it settles, unlike the paper's leader); a follower
   takes one step of eq 16 with the consensus acceleration (eqs 5, 10-12 corrected);
2. potential field: obstacles are static obstacles and all other UAVs. The improved
   field attracts to a point ahead of the UAV along its nominal velocity, samples n
   headings (eq 17) of eq 7 + eq 18 and smooths them over time; the classic baseline
   follows the negative gradient of eq 7 (to the goal or the formation slot) + eq 8;
3. blend: the improved heading turns from the nominal one to the APF's continuously as
   clearance shrinks, at the nominal speed (never slower than the weight times cruise);
   the classic baseline switches, as the paper describes;
4. safety filter: the closing speed to every UAV or obstacle within reach is capped so
   that the UAV can still stop before the safety distance (a discrete barrier condition);
5. limits: speed, acceleration (change of the command per tick), climb and descent;
   an inactive vehicle is braked at the acceleration limit; a vehicle whose command is
   not finite is told to stop instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation import potential
from formation.consensus import consensus_accel, without_inactive
from formation.neighbours import obstacle_pairs, uav_pairs
from formation.plan import FormationPlan
from formation.vehicle_model import VehicleLimits, clip_norm, limit_velocity

ALTITUDE_GAIN_1_S = 0.8
KEEP_RIGHT = 1e-3
SAFETY_GAIN_1_S = 1.0
SAFETY_ITERATIONS = 12
import os
REF_MODE = os.environ.get('REF_MODE', 'nominal')
ATT_MODE = os.environ.get('ATT_MODE', 'fixed')
LAG = os.environ.get('LAG', '1')
MATE_BAND_SHARE = 0.8
APPROACH_TURN_RAD = np.radians(80.0)


@dataclass(frozen=True)
class ControlState:
    """What a tick passes to the next: the smoothed sampled potential (N, n) of the
    improved APF (None before the first tick), the last commanded velocity (N, 3), from
    which the limits step, and the horizontal velocity reference (N, 2): the velocity
    state of eq 16, i.e. the last tick's wanted velocity (consensus, field and safety
    filter) before the speed and acceleration limits."""

    smoothed: np.ndarray | None
    cmd_vel_m_s: np.ndarray
    ref_vel_m_s: np.ndarray


@dataclass(frozen=True)
class Command:
    """Setpoints of one tick, ENU: vel_m_s (N, 3), acc_m_s2 (N, 3) feed-forward,
    apf_weight (N,) in [0, 1], and valid (N,): False where the result was not finite
    (its rows are then zero: stop). Inactive vehicles get a braking ramp at the
    acceleration limit, valid to send in case they still hear the companion."""

    vel_m_s: np.ndarray
    acc_m_s2: np.ndarray
    apf_weight: np.ndarray
    valid: np.ndarray


def initial_state(vel_m_s: np.ndarray) -> ControlState:
    """State before the first tick: command and reference start from the vehicles' own velocity."""
    vel = np.nan_to_num(np.array(vel_m_s, dtype=float), nan=0.0, posinf=0.0, neginf=0.0)
    return ControlState(smoothed=None, cmd_vel_m_s=vel, ref_vel_m_s=vel[:, :2].copy())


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


OBSTACLE, OTHER_UAV, MATE = 0, 1, 2


@dataclass(frozen=True)
class Pairs:
    """(UAV, body) pairs within reach, one entry each: ``uav`` index, ``kind`` (OBSTACLE,
    OTHER_UAV of another group, MATE of the same group), ``other`` index into the
    obstacles or the UAVs, ``centre_m`` (P, 2), ``radius_m`` (P,), ``sigma_m`` (P,) of eq 18."""

    uav: np.ndarray
    kind: np.ndarray
    other: np.ndarray
    centre_m: np.ndarray
    radius_m: np.ndarray
    sigma_m: np.ndarray

    @property
    def is_uav(self) -> np.ndarray:
        return self.kind != OBSTACLE


def find_pairs(plan: FormationPlan, pos2: np.ndarray, present: np.ndarray) -> Pairs:
    """Static obstacles and other UAVs close enough to repel or to be blended in.

    present (N,) bool: UAVs whose position is known (finite); the others take no part."""
    apf = plan.apf
    r_u = plan.uav_radius_m
    c = apf.cutoff_sigmas
    # beyond these distances the exponent of eq 18 exceeds cutoff_sigmas^2 (e^-9 by default)
    expo = c * c
    r_ob = plan.obstacle_radius_m
    sig_ob = eq18_sigma(np.full_like(r_ob, apf.sigma_obstacle_m), r_ob)
    reach_obs = np.maximum(np.sqrt(r_ob**2 + r_u**2 + expo * sig_ob**2),
                           r_ob + max(apf.influence_m, apf.blend_start_m))
    known = np.flatnonzero(present)
    oi, oj = obstacle_pairs(pos2[known], plan.obstacle_center_m, reach_obs)
    oi = known[oi]
    sig_uav = float(eq18_sigma(np.array(max(apf.sigma_uav_m, apf.sigma_mate_m)), np.array(r_u)))
    reach_uav = max(np.sqrt(expo * sig_uav**2 + 2 * r_u**2), apf.blend_uav_start_m,
                    2.0 * plan.safety_distance_m, apf.influence_m)
    ui, uj = uav_pairs(pos2[known], reach_uav)
    ui, uj = known[ui], known[uj]
    mate = plan.group_index[ui] == plan.group_index[uj]
    kind = np.concatenate([np.full(len(oi), OBSTACLE), np.where(mate, MATE, OTHER_UAV)])
    sigma_uav = np.where(mate, apf.sigma_mate_m, apf.sigma_uav_m)
    radius = np.concatenate([plan.obstacle_radius_m[oj], np.full(len(ui), r_u)])
    sigma_c = np.concatenate([np.full(len(oi), apf.sigma_obstacle_m), sigma_uav])
    return Pairs(
        uav=np.concatenate([oi, ui]),
        kind=kind,
        other=np.concatenate([oj, uj]),
        centre_m=np.concatenate([plan.obstacle_center_m[oj], pos2[uj]]),
        radius_m=radius,
        sigma_m=eq18_sigma(sigma_c, radius),
    )


def eq18_sigma(clearance_scale_m: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
    """sigma of eq 18 for a body of radius r whose repulsion falls to 1/e at clearance c.

    Eq 18's exponent is (|P_u - P_ob|^2 - r_u^2 - r_ob^2) / sigma^2, about (2 r c + c^2) / sigma^2
    at surface clearance c: with one sigma for all, a large obstacle repels over a far
    shorter clearance than a small one. sigma^2 = c^2 + 2 r c makes the exponent 1 at
    clearance c for every radius (docs/method.md)."""
    return np.sqrt(clearance_scale_m**2 + 2.0 * radius_m * clearance_scale_m)


def _clearance(pos2: np.ndarray, pairs: Pairs) -> tuple[np.ndarray, np.ndarray]:
    """Unit vector from the body to the UAV and the clearance: to an obstacle's surface,
    or the centre distance to another UAV (the safety distance is centre to centre)."""
    normal, dist = _unit(pos2[pairs.uav] - pairs.centre_m)
    return normal, np.where(pairs.is_uav, dist, dist - pairs.radius_m)


def _blend_weight(plan: FormationPlan, pos2: np.ndarray, pairs: Pairs) -> np.ndarray:
    """APF weight in [0, 1] per UAV: the largest over its pairs of a smoothstep from the
    blend start (weight 0) to the full blend (weight 1) of that pair's kind.

    Group mates blend from min(2 s, s + 0.8 (|F_i - F_j| - s)) to s (s the safety distance),
    so two mates whose slots are closer than twice the safety distance are outside the
    band when they hold their slots (validation keeps slots at least s apart)."""
    w = np.zeros(len(pos2))
    if pairs.uav.size == 0:
        return w
    _, clearance = _clearance(pos2, pairs)
    apf = plan.apf
    s = plan.safety_distance_m
    mate = pairs.kind == MATE
    slot_gap = np.linalg.norm(plan.offsets_m[pairs.uav] - plan.offsets_m[np.where(mate, pairs.other, pairs.uav)],
                              axis=1)
    mate_start = np.minimum(2.0 * s, s + MATE_BAND_SHARE * (slot_gap - s))
    start = np.choose(pairs.kind, [apf.blend_start_m, apf.blend_uav_start_m, mate_start])
    full = np.choose(pairs.kind, [apf.blend_full_m, apf.blend_uav_full_m, s])
    x = (start - clearance) / np.maximum(start - full, 1e-9)
    if plan.apf.method == "classic":
        np.maximum.at(w, pairs.uav, (x > 0).astype(float))
    else:
        np.maximum.at(w, pairs.uav, _smoothstep(x))
    return w


def turn_limit_rad(plan: FormationPlan, pos2: np.ndarray) -> np.ndarray:
    """Largest turn (N,) the improved APF may impose away from the nominal heading.

    Within reach of its final target (a steered leader's goal; a follower's goal + offset)
    the turn is limited to APPROACH_TURN_RAD * d / apf.goal_approach_m at distance d, so the
    UAV keeps closing on the target and the repulsion's effect vanishes at it: the fix for
    goals non-reachable with obstacles nearby (a goal beside an obstacle is otherwise an
    equilibrium short of the goal). Farther away (and in groups whose leader flies its own
    mission) the turn is free (pi)."""
    target = plan.goals_m + plan.offsets_m
    d = np.linalg.norm(target - pos2, axis=1)
    d = np.where(plan.steer_leader[plan.leader_index], d, np.inf)
    return np.minimum(np.pi, APPROACH_TURN_RAD * d / plan.apf.goal_approach_m)


def _apf_heading(plan: FormationPlan, pos2: np.ndarray, target: np.ndarray, nominal_heading: np.ndarray,
                 state: ControlState, pairs: Pairs):
    """Heading (N,) chosen by the potential field and the new smoothed potential."""
    apf = plan.apf
    n = len(pos2)
    if apf.method == "classic":
        grad = 2.0 * apf.attraction_gain * (pos2 - target)
        _, rep_grad = potential.classic_repulsion(pos2, pairs.uav, pairs.centre_m, pairs.radius_m,
                                                  apf.classic_gain, apf.influence_m, n)
        force = -(grad + rep_grad)
        return np.arctan2(force[:, 1], force[:, 0]), None
    eta = potential.headings(apf.headings)
    points = potential.candidate_points(pos2, eta, apf.step_m)
    total = potential.attraction(points, target, apf.attraction_gain) + potential.gaussian_repulsion(
        points, pairs.uav, pairs.centre_m, pairs.radius_m, pairs.sigma_m, plan.uav_radius_m, apf.repulsion_gain
    )
    # keep right: a tilt of 0.1 % of the sampled spread towards headings right of the
    # nominal one decides exact ties (two UAVs head-on on one line) the same way for both
    spread = np.ptp(total, axis=1, keepdims=True)
    total = total + KEEP_RIGHT * spread * np.sin(eta[None, :] - nominal_heading[:, None])
    smoothed = potential.smooth(total, state.smoothed, apf.smoothing)
    return potential.best_heading(smoothed, eta), smoothed


def stopping_speed(distance_m: np.ndarray, decel_m_s2: float, lag_s: float) -> np.ndarray:
    """The speed v from which a vehicle that reacts after ``lag_s`` and then brakes at
    ``decel_m_s2`` stops within ``distance_m``: v lag + v^2 / (2 decel) = distance."""
    reach = decel_m_s2 * lag_s
    return np.sqrt(reach * reach + 2.0 * decel_m_s2 * distance_m) - reach


def _safety_filter(plan: FormationPlan, vel2: np.ndarray, pos2: np.ndarray, pairs: Pairs,
                   measured_vel2: np.ndarray, commanded: np.ndarray, dt_s: float) -> np.ndarray:
    """Cap the closing speed to every body within reach (a discrete barrier condition).

    With n the unit vector from the body to the UAV and h its clearance beyond the
    safety distance, the closing speed may not exceed min(k h, v_stop(h)), v_stop the
    speed from which the UAV still stops within h, reacting after its velocity loop's
    lag and braking at half its acceleration limit. The companion commands both UAVs of
    a pair, so the constraint is on their relative velocity and the correction is
    shared half and half; a UAV it does not command (stale, released, or a leader that
    flies its own mission) is taken to keep its measured velocity, and a static obstacle
    cannot yield: there the UAV takes the whole correction. The constraints (half-planes
    in velocity) are met by averaged projections (each vehicle moves by the mean of the
    corrections it is owed; they converge when the half-planes have a common point and
    stay bounded when not); a last cycle enforces each UAV's static obstacles one at a
    time, so a UAV squeezed between other UAVs and an obstacle is never pushed into it."""
    if pairs.uav.size == 0:
        return vel2
    normal, clearance = _clearance(pos2, pairs)
    h = np.maximum(clearance - plan.safety_distance_m, 0.0)
    lim = plan.limits
    budget = np.minimum(SAFETY_GAIN_1_S * h, stopping_speed(h, 0.5 * lim.max_accel_m_s2, lim.vel_time_constant_s + dt_s))
    who, other, uav = pairs.uav, pairs.other, pairs.is_uav
    mine = commanded[who]
    theirs = np.zeros(len(who), dtype=bool)
    theirs[uav] = commanded[other[uav]]
    joint = uav & mine & theirs & (who < other)  # each commanded pair once
    one_sided = mine & ((uav & ~theirs) | ~uav)
    rhs = -budget
    moving = uav & ~theirs
    rhs[moving] += np.einsum("pd,pd->p", measured_vel2[other[moving]], normal[moving])
    # a half-plane that no velocity within the limits can cross is dropped
    reach = np.where(joint, 2.0, 1.0) * lim.max_speed_m_s
    keep = (joint | one_sided) & (rhs > -reach)
    if not keep.any():
        return vel2
    who, other, normal, rhs, joint = who[keep], other[keep], normal[keep], rhs[keep], joint[keep]
    obstacle = ~uav[keep]
    share = np.where(joint, 0.5, 1.0)
    partner = np.where(joint, other, who)
    out = vel2.copy()
    n = len(out)
    for _ in range(SAFETY_ITERATIONS):
        along = np.einsum("pd,pd->p", out[who], normal) - joint * np.einsum("pd,pd->p", out[partner], normal)
        deficit = np.maximum(rhs - along, 0.0)
        hit = deficit > 1e-9
        if not hit.any():
            break
        owed = (deficit * share)[:, None] * normal
        count = potential.sum_by(who, hit.astype(float), n) + potential.sum_by(partner[joint], hit[joint].astype(float), n)
        delta = potential.sum_by(who, owed, n) - potential.sum_by(partner[joint], owed[joint], n)
        out = out + delta / np.maximum(count, 1.0)[:, None]
    # last: each UAV's static obstacles, one at a time (round r takes every UAV's r-th)
    who, normal, rhs = who[obstacle], normal[obstacle], rhs[obstacle]
    if who.size:
        order = np.argsort(who, kind="stable")
        who, normal, rhs = who[order], normal[order], rhs[order]
        first = np.flatnonzero(np.r_[True, who[1:] != who[:-1]])
        rank = np.arange(len(who)) - np.repeat(first, np.diff(np.r_[first, len(who)]))
        for _ in range(2):
            for r in range(int(rank.max()) + 1):
                sel = rank == r
                i = who[sel]
                deficit = np.maximum(rhs[sel] - np.einsum("pd,pd->p", out[i], normal[sel]), 0.0)
                out[i] += deficit[:, None] * normal[sel]
    return out


def _nominal_velocity(plan: FormationPlan, pos2: np.ndarray, vel2: np.ndarray, state: ControlState,
                      active: np.ndarray, dt_s: float) -> np.ndarray:
    """Step 1, (N, 2): eq 16 with the consensus acceleration for followers, goal seeking
    for steered leaders, the measured velocity for leaders that are only read.

    The velocity state of eq 16 is the controller's own reference (the previous tick's
    wanted velocity, before the limits); positions are measured. Feeding measured
    velocities back through the acceleration feed-forward would close a positive loop
    around the autopilot's lag; feeding back the acceleration-limited command lets a
    follower boxed in by its mates stall (its wanted heading flips between two ways round
    faster than the limited command can follow, and the reference shrinks with it)."""
    steer = plan.is_leader & plan.steer_leader
    reads_only = (plan.is_leader & ~plan.steer_leader) | ~active | ~np.isfinite(state.ref_vel_m_s).all(axis=1)
    vel_ref = np.where(reads_only[:, None], vel2, state.ref_vel_m_s)
    # an inactive leader is taken as hovering where it was last seen, so that its
    # followers hold their slots instead of flying on with a stale velocity
    vel_ref[~active] = 0.0
    lap, pinning = without_inactive(plan.laplacian, plan.pinning, plan.leader_index, active)
    acc = consensus_accel(pos2, vel_ref, plan.offsets_m, plan.leader_index, lap, pinning,
                          plan.consensus.omega, plan.consensus.phi)
    nominal = vel_ref + dt_s * acc
    nominal[steer] = leader_velocity(pos2[steer], plan.goals_m[steer], plan)
    nominal[reads_only & plan.is_leader] = vel2[reads_only & plan.is_leader]
    return clip_norm(nominal, plan.limits.max_speed_m_s)


def _avoiding_velocity(plan: FormationPlan, pos2: np.ndarray, nominal: np.ndarray, state: ControlState,
                       pairs: Pairs) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Steps 2-3, (N, 2): the potential field's heading blended into the nominal one.

    Returns the velocity, the APF weight (N,) and the new smoothed potential."""
    nominal_heading = np.arctan2(nominal[:, 1], nominal[:, 0])
    if plan.apf.method == "classic":
        slot = pos2[plan.leader_index] + plan.offsets_m
        target = np.where(plan.is_leader[:, None], plan.goals_m, slot)
    else:
        if ATT_MODE == 'speed':
            target = pos2 + nominal * (plan.apf.lookahead_m / plan.leader.cruise_speed_m_s)
        else:
            un, nn = _unit(nominal)
            target = pos2 + un * np.minimum(plan.apf.lookahead_m, nn * 1e6)[:, None]
    heading, smoothed = _apf_heading(plan, pos2, target, nominal_heading, state, pairs)
    w = _blend_weight(plan, pos2, pairs)
    turn = w * np.angle(np.exp(1j * (heading - nominal_heading)))
    if plan.apf.method != "classic":
        limit = turn_limit_rad(plan, pos2)
        turn = np.clip(turn, -limit, limit)
    blended = nominal_heading + turn
    speed = np.linalg.norm(nominal, axis=1)
    return speed[:, None] * np.column_stack([np.cos(blended), np.sin(blended)]), w, smoothed


def limited_step(limits: VehicleLimits, wanted: np.ndarray, previous: np.ndarray,
                 dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Step 5: (velocity, acceleration) within every limit, stepping from the previous command.

    The acceleration limit holds for the 3-D change of the command; stepping from one
    admissible velocity towards another keeps the speed limits too (the set is convex).
    A previous command outside the limits (a vehicle measured faster than allowed at the
    start) is first brought inside them: the speed limit comes first."""
    lim = limits
    previous = limit_velocity(previous, lim)
    vel = previous + clip_norm(limit_velocity(wanted, lim) - previous, lim.max_accel_m_s2 * dt_s)
    return vel, (vel - previous) / dt_s


def control_step(
    plan: FormationPlan,
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    state: ControlState,
    dt_s: float,
    active: np.ndarray | None = None,
) -> tuple[Command, ControlState]:
    """Setpoints for all N vehicles from their (N, 3) ENU positions and velocities.

    active (N,) bool: vehicles whose telemetry is fresh (and which are still under the
    companion's control). The others are avoided as obstacles at their last known
    position, are braked to a stop at the acceleration limit, and leave the consensus
    graph: followers cut off from their leader by them are pinned to it directly, and
    followers of an inactive leader hold their slots around its last known position.
    A vehicle with a non-finite position or velocity is inactive and left out of every pair.
    """
    pos_m = np.asarray(pos_m, dtype=float)
    vel_m_s = np.asarray(vel_m_s, dtype=float)
    n = plan.n
    if pos_m.shape != (n, 3) or vel_m_s.shape != (n, 3):
        raise ValueError(f"expected (N, 3) = ({n}, 3) positions and velocities, got {pos_m.shape} and {vel_m_s.shape}")
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    present = np.isfinite(pos_m).all(axis=1) & np.isfinite(vel_m_s).all(axis=1)
    active = present if active is None else np.asarray(active, dtype=bool) & present
    pos_m = np.where(present[:, None], pos_m, 0.0)
    vel_m_s = np.where(present[:, None], vel_m_s, 0.0)
    pos2 = pos_m[:, :2]

    nominal = _nominal_velocity(plan, pos2, vel_m_s[:, :2], state, active, dt_s)
    pairs = find_pairs(plan, pos2, present)
    horiz, w, smoothed = _avoiding_velocity(plan, pos2, nominal, state, pairs)
    blended = horiz
    horiz = _safety_filter(plan, horiz, pos2, pairs, vel_m_s[:, :2], active & ~(plan.is_leader & ~plan.steer_leader), dt_s)
    wanted = np.column_stack([horiz, ALTITUDE_GAIN_1_S * (plan.altitude_m - pos_m[:, 2])])
    wanted[~active] = 0.0  # an inactive vehicle is braked to a stop
    vel_cmd, acc_cmd = limited_step(plan.limits, wanted, state.cmd_vel_m_s, dt_s)

    valid = np.isfinite(vel_cmd).all(axis=1) & np.isfinite(acc_cmd).all(axis=1)
    vel_cmd[~valid] = 0.0
    acc_cmd[~valid] = 0.0
    if smoothed is not None and not np.isfinite(smoothed).all():
        smoothed = None
    # a vehicle whose command could not be computed restarts from what it does
    ok = valid & np.isfinite(horiz).all(axis=1)
    command = Command(vel_m_s=vel_cmd, acc_m_s2=acc_cmd, apf_weight=w, valid=valid)
    return command, ControlState(smoothed=smoothed, cmd_vel_m_s=np.where(valid[:, None], vel_cmd, vel_m_s),
                                 ref_vel_m_s=np.where(ok[:, None], {'nominal': nominal, 'blend': blended, 'filtered': horiz}[REF_MODE], vel_m_s[:, :2]))
