"""One control tick for every vehicle: consensus + potential field + safety + limits.

``control_step`` is a pure function of arrays (no clock, no I/O). The companion
calls it once per control period with the latest telemetry and sends the returned
setpoints; the offline run feeds the same function the vehicle model's reports.

Per vehicle i (docs/method.md explains each choice):

1. nominal velocity: a companion-steered leader flies to its goal along the shortest
   route around the static obstacles (formation.routes) with a speed that falls to zero
   at the goal (so it settles, unlike the paper's leader); a follower takes one step of
   eq 16 with the consensus acceleration (eqs 5, 10-12 corrected), turned onto its
   route where a static obstacle stands between it and its slot;
2. potential field: the bodies are static obstacles and all other UAVs. The improved
   field attracts to a point ``lookahead_m`` ahead of the UAV along its nominal
   velocity, samples n headings (eq 17) of eq 7 + eq 18 and smooths them over time;
   the classic baseline follows the negative gradient of eq 7 (to the goal or the
   formation slot) + eq 8;
3. blend: the improved heading turns from the nominal one towards the field's by the
   weight w, which rises continuously as clearance shrinks, at the nominal speed; near
   its final target the turn is limited so the UAV keeps closing on it (repulsion that
   vanishes at the goal); the classic baseline switches, as the paper describes;
4. safety filter (formation.safety): closing speeds capped so every UAV can still stop
   before the safety distance, and the command kept within one tick's acceleration;
5. limits: speed, acceleration (change of the command per tick), climb and descent;
   an inactive vehicle is braked at the acceleration limit; a vehicle whose command is
   not finite is told to stop instead.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from formation import kernels, potential, routes
from formation.consensus import consensus_accel, step_state, without_inactive
from formation.pairs import MATE, Pairs, clearance, find_pairs, smoothstep, unit
from formation.plan import FormationPlan
from formation.safety import safe_velocity
from formation.vehicle_model import VehicleLimits, clip_norm, limit_velocity

ALTITUDE_GAIN_1_S = 0.8
KEEP_RIGHT = 1e-3
MATE_BAND_SHARE = 0.8
APPROACH_TURN_RAD = np.radians(80.0)


@dataclass(frozen=True)
class ControlState:
    """What a tick passes to the next: the smoothed sampled potential (N, n) of the
    improved APF (None before the first tick), the last commanded velocity (N, 3), from
    which the limits step, and the consensus's velocity reference (N, 2): the velocity
    state of eq 16, i.e. the last tick's nominal velocity, before the turn onto a route,
    the field, the safety filter and the limits bend it."""

    smoothed: np.ndarray | None
    cmd_vel_m_s: np.ndarray
    ref_vel_m_s: np.ndarray


@dataclass(frozen=True)
class Command:
    """Setpoints of one tick, ENU: vel_m_s (N, 3), acc_m_s2 (N, 3) feed-forward,
    and valid (N,): False where the result was not finite
    (its rows are then zero: stop). Inactive vehicles get a braking ramp at the
    acceleration limit, valid to send in case they still hear the companion."""

    vel_m_s: np.ndarray
    acc_m_s2: np.ndarray
    valid: np.ndarray


def initial_state(vel_m_s: np.ndarray) -> ControlState:
    """State before the first tick: command and reference start from the vehicles' own velocity."""
    vel = np.nan_to_num(np.array(vel_m_s, dtype=float), nan=0.0, posinf=0.0, neginf=0.0)
    return ControlState(smoothed=None, cmd_vel_m_s=vel, ref_vel_m_s=vel[:, :2].copy())


def leader_velocity(pos_m: np.ndarray, goal_m: np.ndarray, plan: FormationPlan) -> np.ndarray:
    """Goal seeking of a steered leader (N, 2): along the shortest route around the static
    obstacles (formation.routes), at cruise speed far away, then the lower of a
    proportional law and the braking profile sqrt(a d) in the route's remaining length d,
    reaching zero at the goal."""
    direction, dist = routes.route(plan.routes, pos_m, goal_m)
    brake = np.sqrt(plan.limits.max_accel_m_s2 * dist)
    speed = np.minimum.reduce([np.full_like(dist, plan.leader.cruise_speed_m_s), plan.leader.gain_1_s * dist, brake])
    return direction * speed[:, None]


def _around_obstacles(plan: FormationPlan, pos2: np.ndarray, target: np.ndarray, vel2: np.ndarray) -> np.ndarray:
    """(K, 2) velocities turned by the angle between the straight line to their target and
    the first leg of the shortest route there: unchanged where the line is clear."""
    direction, _ = routes.route(plan.routes, pos2, target)
    straight = np.arctan2(target[:, 1] - pos2[:, 1], target[:, 0] - pos2[:, 0])
    turn = np.arctan2(direction[:, 1], direction[:, 0]) - straight
    c, s = np.cos(turn), np.sin(turn)
    return np.column_stack([c * vel2[:, 0] - s * vel2[:, 1], s * vel2[:, 0] + c * vel2[:, 1]])


def _blend_weight(plan: FormationPlan, pos2: np.ndarray, pairs: Pairs) -> np.ndarray:
    """APF weight in [0, 1] per UAV: the largest over its pairs of a smoothstep from the
    blend start (weight 0) to the full blend (weight 1) of that pair's kind.

    Group mates blend from min(2 s, s + 0.8 (|F_i - F_j| - s)) to s (s the safety distance),
    so two mates whose slots are closer than twice the safety distance are outside the
    band when they hold their slots (validation keeps slots at least s apart). A UAV of
    another group moves from the other groups' band towards the mates' default, 2 s to s,
    by the pair's short-range share (formation.pairs.short_range)."""
    w = np.zeros(len(pos2))
    if pairs.uav.size == 0:
        return w
    apf = plan.apf
    s = plan.safety_distance_m
    _, gap = clearance(pos2, pairs)
    mate = pairs.kind == MATE
    slot_gap = np.linalg.norm(
        plan.offsets_m[pairs.uav] - plan.offsets_m[np.where(mate, pairs.other, pairs.uav)], axis=1
    )
    mate_start = np.minimum(2.0 * s, s + MATE_BAND_SHARE * (slot_gap - s))
    short = pairs.short
    uav_start = apf.blend_uav_start_m + short * (2.0 * s - apf.blend_uav_start_m)
    uav_full = apf.blend_uav_full_m + short * (s - apf.blend_uav_full_m)
    start = np.choose(pairs.kind, [apf.blend_start_m, uav_start, mate_start])
    full = np.choose(pairs.kind, [apf.blend_full_m, uav_full, s])
    x = (start - gap) / np.maximum(start - full, 1e-9)
    if apf.method == "improved":
        np.maximum.at(w, pairs.uav, smoothstep(x))
    else:  # the paper switches to the field on meeting an obstacle (the classic baseline too)
        inside = x > 0
        if apf.method == "paper":
            inside &= ~mate  # the paper's obstacles are static obstacles and the other group
        np.maximum.at(w, pairs.uav, inside.astype(float))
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


def _apf_heading(
    plan: FormationPlan,
    pos2: np.ndarray,
    target: np.ndarray,
    nominal_heading: np.ndarray,
    state: ControlState,
    pairs: Pairs,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Heading (N,) chosen by the potential field and the new smoothed potential (None for the
    classic field, which samples no headings)."""
    apf = plan.apf
    n = len(pos2)
    if apf.method == "classic":
        grad = 2.0 * apf.attraction_gain * (pos2 - target)
        _, rep_grad = potential.classic_repulsion(
            pos2, pairs.uav, pairs.centre_m, pairs.radius_m, apf.classic_gain, apf.influence_m, n
        )
        force = -(grad + rep_grad)
        return np.arctan2(force[:, 1], force[:, 0]), None
    eta = potential.headings(apf.headings)
    keep = pairs.kind != MATE if apf.method == "paper" else slice(None)
    points = potential.candidate_points(pos2, eta, apf.step_m)
    total = potential.attraction(points, target, apf.attraction_gain) + potential.gaussian_repulsion(
        points,
        pairs.uav[keep],
        pairs.centre_m[keep],
        pairs.radius_m[keep],
        pairs.sigma_m[keep],
        plan.uav_radius_m,
        apf.repulsion_gain,
    )
    # keep right: a tilt of 0.1 % of the sampled spread towards headings right of the
    # nominal one decides exact ties (two UAVs head-on on one line) the same way for both
    spread = np.ptp(total, axis=1, keepdims=True)
    total = total + KEEP_RIGHT * spread * np.sin(eta[None, :] - nominal_heading[:, None])
    smoothed = potential.smooth(total, state.smoothed, apf.smoothing)
    return potential.best_heading(smoothed, eta), smoothed


def _nominal_velocity(
    plan: FormationPlan,
    pos2: np.ndarray,
    vel2: np.ndarray,
    state: ControlState,
    active: np.ndarray,
    dt_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Step 1, (N, 2) twice: the nominal velocity (eq 16 with the consensus acceleration for
    followers, turned onto their routes; goal seeking for steered leaders; the measured
    velocity for leaders that are only read) and the consensus's next velocity state.

    The velocity state of eq 16 is the controller's own reference, the previous tick's
    nominal velocity; positions are measured. Feeding measured velocities back through
    the acceleration feed-forward would close a positive loop around the autopilot's lag;
    feeding back the command that the field and the safety filter bent would make the
    blend a rate rather than a share (a lasting weight w turns the reference all the way
    to the field's heading, and a follower boxed in by its mates stalls).

    The state is the velocity before the turn onto the route: fed back, the turn would
    compound tick after tick (a turn of 90 degrees beside a wall, against the consensus's
    restoring share of about phi b T per tick, leaves a few per cent of the speed), and a
    follower on the far side of a wall crept along it at 0.3 m/s (the gap family)."""
    steer = plan.is_leader & plan.steer_leader
    reads_only = (plan.is_leader & ~plan.steer_leader) | ~active | ~np.isfinite(state.ref_vel_m_s).all(axis=1)
    vel_ref = np.where(reads_only[:, None], vel2, state.ref_vel_m_s)
    # an inactive leader is taken as hovering where it was last seen, so that its
    # followers hold their slots instead of flying on with a stale velocity
    vel_ref[~active] = 0.0
    lap, pinning = without_inactive(plan.laplacian, plan.pinning, plan.leader_index, active)
    acc = consensus_accel(
        pos2,
        vel_ref,
        plan.offsets_m,
        plan.leader_index,
        lap,
        pinning,
        plan.consensus.omega,
        plan.consensus.phi,
    )
    _, nominal = step_state(pos2, vel_ref, acc, dt_s)  # eq 16: s((k+1)T) = Kd s(kT) + Zd a(kT), velocity row
    nominal[steer] = leader_velocity(pos2[steer], plan.goals_m[steer], plan)
    nominal[reads_only & plan.is_leader] = vel2[reads_only & plan.is_leader]
    reference = clip_norm(nominal, plan.limits.max_speed_m_s)
    around = ~plan.is_leader & active
    slot = pos2[plan.leader_index[around]] + plan.offsets_m[around]
    nominal = reference.copy()
    nominal[around] = _around_obstacles(plan, pos2[around], slot, reference[around])
    return nominal, reference


def _avoiding_velocity(
    plan: FormationPlan, pos2: np.ndarray, nominal: np.ndarray, state: ControlState, pairs: Pairs
) -> tuple[np.ndarray, np.ndarray | None]:
    """Steps 2-3, (N, 2): the potential field's heading blended into the nominal one.

    Returns the velocity and the new smoothed potential."""
    nominal_heading = np.arctan2(nominal[:, 1], nominal[:, 0])
    method = plan.apf.method
    if method == "improved":
        ahead, speed = unit(nominal)
        target = pos2 + ahead * np.where(speed > 0, plan.apf.lookahead_m, 0.0)[:, None]
    else:  # eq 7 as written: the goal, for a follower its formation slot
        slot = pos2[plan.leader_index] + plan.offsets_m
        target = np.where(plan.is_leader[:, None], plan.goals_m, slot)
    heading, smoothed = _apf_heading(plan, pos2, target, nominal_heading, state, pairs)
    w = _blend_weight(plan, pos2, pairs)
    turn = w * np.angle(np.exp(1j * (heading - nominal_heading)))
    if method == "improved":
        limit = turn_limit_rad(plan, pos2)
        turn = np.clip(turn, -limit, limit)
    blended = nominal_heading + turn
    speed = np.linalg.norm(nominal, axis=1)
    if method == "paper":  # eq 17: in the field's mode the UAV steps along eta, at the cruise speed
        speed = np.where(w > 0, plan.leader.cruise_speed_m_s, speed)
    return speed[:, None] * np.column_stack([np.cos(blended), np.sin(blended)]), smoothed


def limited_step(
    limits: VehicleLimits, wanted: np.ndarray, previous: np.ndarray, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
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
    compiled: bool | None = None,
) -> tuple[Command, ControlState]:
    """Setpoints for all N vehicles from their (N, 3) ENU positions and velocities.

    active (N,) bool: vehicles whose telemetry is fresh (and which are still under the
    companion's control). The others are avoided as obstacles at their last known
    position, are braked to a stop at the acceleration limit, and leave the consensus
    graph: followers cut off from their leader by them are pinned to it directly, and
    followers of an inactive leader hold their slots around its last known position.
    A vehicle with a non-finite position or velocity is inactive and left out of every pair.

    compiled: the whole step in one call of formation.kernels (numba) instead of the numpy
    reference; None (the default) when numba imports.
    """
    pos_m = np.asarray(pos_m, dtype=float)
    vel_m_s = np.asarray(vel_m_s, dtype=float)
    n = plan.n
    if pos_m.shape != (n, 3) or vel_m_s.shape != (n, 3):
        raise ValueError(f"expected (N, 3) = ({n}, 3) positions and velocities, got {pos_m.shape} and {vel_m_s.shape}")
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    compiled = kernels.AVAILABLE if compiled is None else compiled
    if compiled and not kernels.AVAILABLE:
        raise ValueError("compiled=True: numba did not import (it is a dependency: pip install numba)")
    given = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    if given.shape != (n,):
        raise ValueError(f"active: expected ({n},), got {given.shape}")
    if compiled:
        return _compiled_step(plan, pos_m, vel_m_s, state, dt_s, given)
    present = np.isfinite(pos_m).all(axis=1) & np.isfinite(vel_m_s).all(axis=1)
    active = given & present
    pos_m = np.where(present[:, None], pos_m, 0.0)
    vel_m_s = np.where(present[:, None], vel_m_s, 0.0)
    pos2 = pos_m[:, :2]

    nominal, consensus_vel = _nominal_velocity(plan, pos2, vel_m_s[:, :2], state, active, dt_s)
    pairs = find_pairs(plan, pos2, present, vel_m_s[:, :2])
    horiz, smoothed = _avoiding_velocity(plan, pos2, nominal, state, pairs)
    previous = limit_velocity(np.nan_to_num(state.cmd_vel_m_s), plan.limits)
    if plan.apf.filtered:
        commanded = active & ~(plan.is_leader & ~plan.steer_leader)
        horiz = safe_velocity(plan, horiz, previous[:, :2], pos2, pairs, vel_m_s[:, :2], commanded, dt_s)
    wanted = np.column_stack([horiz, ALTITUDE_GAIN_1_S * (plan.altitude_m - pos_m[:, 2])])
    wanted[~active] = 0.0  # an inactive vehicle is braked to a stop
    vel_cmd, acc_cmd = limited_step(plan.limits, wanted, previous, dt_s)

    valid = np.isfinite(vel_cmd).all(axis=1) & np.isfinite(acc_cmd).all(axis=1)
    vel_cmd[~valid] = 0.0
    acc_cmd[~valid] = 0.0
    if smoothed is not None and not np.isfinite(smoothed).all():
        smoothed = None
    # a vehicle whose command could not be computed restarts from what it does
    # the paper's state s is the UAV's own: its velocity row follows what the UAV is commanded
    reference = vel_cmd[:, :2] if plan.apf.method == "paper" else consensus_vel
    ok = valid & np.isfinite(reference).all(axis=1)
    command = Command(vel_m_s=vel_cmd, acc_m_s2=acc_cmd, valid=valid)
    return command, ControlState(
        smoothed=smoothed,
        cmd_vel_m_s=np.where(valid[:, None], vel_cmd, vel_m_s),
        ref_vel_m_s=np.where(ok[:, None], reference, vel_m_s[:, :2]),
    )


_KERNEL_PLANS: weakref.WeakKeyDictionary[FormationPlan, kernels.Tick] = weakref.WeakKeyDictionary()


def kernel_plan(plan: FormationPlan) -> kernels.Tick:
    """The plan and this module's constants as formation.kernels take them: built once per
    plan (a plan never changes; converting one costs 70-150 µs, as much as a small fleet's
    whole compiled step) and kept while the plan lives."""
    tick = _KERNEL_PLANS.get(plan)
    if tick is None:
        tick = _KERNEL_PLANS[plan] = kernels.tick_plan(
            plan, ALTITUDE_GAIN_1_S, KEEP_RIGHT, MATE_BAND_SHARE, APPROACH_TURN_RAD
        )
    return tick


def _compiled_step(
    plan: FormationPlan, pos_m: np.ndarray, vel_m_s: np.ndarray, state: ControlState, dt_s: float, active: np.ndarray
) -> tuple[Command, ControlState]:
    """control_step by formation.kernels.control_tick."""
    smoothed = state.smoothed
    if smoothed is not None and smoothed.shape != (plan.n, plan.apf.headings):
        raise ValueError(f"state.smoothed: expected ({plan.n}, {plan.apf.headings}), got {smoothed.shape}")

    def c(a: np.ndarray, dtype: type = float) -> np.ndarray:
        """The types the kernel was compiled for (C-contiguous, writable): another would compile anew."""
        return np.require(a, dtype=dtype, requirements=("C", "W"))

    vel, acc, valid, cmd, ref, smoothed_next = kernels.control_tick(
        kernel_plan(plan), c(pos_m), c(vel_m_s), c(active, bool), c(state.ref_vel_m_s), c(state.cmd_vel_m_s),
        np.zeros((0, 0)) if smoothed is None else c(smoothed), smoothed is not None, float(dt_s),
    )  # fmt: skip
    return Command(vel_m_s=vel, acc_m_s2=acc, valid=valid), ControlState(
        smoothed=smoothed_next if smoothed_next.size else None, cmd_vel_m_s=cmd, ref_vel_m_s=ref
    )
