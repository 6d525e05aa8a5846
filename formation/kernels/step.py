"""The control law, one tick for every vehicle (steps 1-5 of formation.control's
docstring) in one call: :func:`control_tick`; and the offline flight of the ideal vehicle
model, many ticks a call, with formation.hold's hold condition.

The plan goes in as a :class:`Tick`, its arrays and parameters as the kernels take them
(formation.control.tick_plan). numba compiles these functions; with NUMBA_DISABLE_JIT=1 they run as
plain Python, the same code.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from formation.kernels.base import b1, f64, jit
from formation.kernels.field import eq18_sigma, gaussian_repulsion, improved_heading
from formation.kernels.geometry import ROUTE_EPS, grid_pairs, route
from formation.kernels.hold import held, settled_since
from formation.kernels.pairwise import ITERATIONS, RIGHT_HAND, TOL_M_S, _max_nan, blend_weight, safe_velocity
from formation.kernels.vehicle import clip_row, limit_row
from formation.kernels.vehicle import step as vehicle_step
from formation.mission import HoldParams
from formation.pairs import MATE, OBSTACLE, OTHER_UAV, PARKED_SPEED_M_S, Pairs
from formation.vehicle_model import VehicleLimits

METHODS = ("improved", "classic", "paper")
_FMAX = float(np.finfo(np.float64).max)
IMPROVED, CLASSIC, PAPER = 0, 1, 2


class Tick(NamedTuple):
    """A plan for the kernels (formation.plan.FormationPlan's fields, the control law's
    constants, the pairs' reach and the groups' order)."""

    group_index: np.ndarray
    group_order: np.ndarray  # the vehicles by group, and where each group starts in it
    group_starts: np.ndarray
    leader_index: np.ndarray
    is_leader: np.ndarray
    steer_leader: np.ndarray
    offsets: np.ndarray
    goals: np.ndarray
    altitude: np.ndarray
    laplacian: np.ndarray
    pinning: np.ndarray
    obstacle_centre: np.ndarray
    obstacle_radius: np.ndarray
    reach_obstacle: np.ndarray
    reach_uav: float
    route_centre: np.ndarray
    route_radius: np.ndarray
    route_corner: np.ndarray
    route_corner_dist: np.ndarray
    uav_radius: float
    safety: float
    max_speed: float
    max_accel: float
    max_climb: float
    max_descent: float
    tau: float
    omega: float
    phi: float
    cruise: float
    leader_gain: float
    method: int
    filtered: bool
    eta: np.ndarray
    offset: np.ndarray  # eq 17's steps along eta
    lookahead: float
    attraction_gain: float
    repulsion_gain: float
    smoothing: float
    sigma_obstacle: float
    sigma_uav: float
    sigma_mate: float
    blend_starts: np.ndarray  # by kind (the mates' from their slots)
    blend_fulls: np.ndarray
    blend_start: float
    blend_full: float
    classic_gain: float
    influence: float
    goal_approach: float
    altitude_gain: float
    keep_right: float
    mate_band_share: float
    approach_turn: float
    uncertainty_sigmas: float  # a UAV's position margin is this many of its reported standard deviations


@jit
def _smoothstep(x: float) -> float:
    """3 x^2 - 2 x^3 of x clipped to [0, 1]: 0 at 0, 1 at 1, flat at both ends (a NaN stays NaN)."""
    x = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
    return x * x * (3.0 - 2.0 * x)


@jit
def _finite(v: np.ndarray) -> bool:
    for c in range(v.shape[0]):
        if not math.isfinite(v[c]):
            return False
    return True


@jit
def _pinning(p: Tick, active: np.ndarray) -> np.ndarray:
    """The pinning gains (N,) of the graph without the inactive vehicles (its Laplacian is
    :func:`_lap_entry`'s): a follower of an inactive leader, or one cut off from its leader
    through active edges, is pinned to it directly (gain 1); an inactive one has none."""
    n = active.shape[0]
    pin = p.pinning.copy()
    if active.all():
        return pin
    reached = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        pin[i] = pin[i] if active[i] and active[p.leader_index[i]] else 0.0
        reached[i] = pin[i] > 0.0
    for g in range(p.group_starts.shape[0] - 1):  # followers reachable through active edges
        members = p.group_order[p.group_starts[g] : p.group_starts[g + 1]]
        grown = True
        while grown:
            grown = False
            for i in members:
                if not reached[i]:
                    continue
                for j in members:
                    if not reached[j] and _lap_entry(p.laplacian, active, i, j) < 0.0:
                        reached[j] = grown = True
    for i in range(n):
        if i != p.leader_index[i] and active[i] and not reached[i]:
            pin[i] = 1.0
    return pin


@jit
def _lap_entry(lap: np.ndarray, active: np.ndarray, i: int, j: int) -> float:
    """L_ij of the Laplacian without the inactive vehicles: their edges dropped, the degrees recomputed."""
    if not active[i]:
        return 0.0
    if i != j:
        return lap[i, j] if active[j] else 0.0
    degree = 0.0
    for k in range(lap.shape[0]):
        if k != i and active[k]:
            degree -= lap[i, k]
    return degree


@jit
def _consensus_accel(p: Tick, pos2: np.ndarray, vel2: np.ndarray, active: np.ndarray) -> np.ndarray:
    """The consensus acceleration (N, 2) of eqs 10-12 (corrected: docs/method.md) on the
    graph without the inactive vehicles: a_i = -sum_j L_ij y_j - g_i (omega (x_i - F_i -
    x_leader) + phi (v_i - v_leader)), y_j = omega (x_j - F_j) + phi v_j, with the pinning g
    of :func:`_pinning`; the product with L taken within each group only (the graph has no
    edge between groups)."""
    n = pos2.shape[0]
    pin = _pinning(p, active)
    every = active.all()
    y = np.empty((n, 2))
    for i in range(n):
        for c in range(2):
            y[i, c] = p.omega * (pos2[i, c] - p.offsets[i, c]) + p.phi * vel2[i, c]
    acc = np.empty((n, 2))
    for g in range(p.group_starts.shape[0] - 1):
        members = p.group_order[p.group_starts[g] : p.group_starts[g + 1]]
        for i in members:
            s0, s1 = 0.0, 0.0
            for j in members:
                lij = p.laplacian[i, j] if every else _lap_entry(p.laplacian, active, i, j)
                s0 += lij * y[j, 0]
                s1 += lij * y[j, 1]
            lead = p.leader_index[i]
            for c in range(2):
                err = pos2[i, c] - p.offsets[i, c]
                pinned = -pin[i] * (p.omega * (err - pos2[lead, c]) + p.phi * (vel2[i, c] - vel2[lead, c]))
                acc[i, c] = -(s0 if c == 0 else s1) + pinned
    return acc


@jit
def _routes(p: Tick, pos2: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first leg's direction (K, 2) and the route's length (K,) from each pos2 to its
    target around the static obstacles (formation.kernels.geometry.route)."""
    direction, length = np.empty((pos2.shape[0], 2)), np.empty(pos2.shape[0])
    route(p.route_centre, p.route_radius, p.route_corner, p.route_corner_dist, pos2, target, ROUTE_EPS, direction,
          length)  # fmt: skip
    return direction, length


@jit
def leader_velocity(p: Tick, pos2: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Goal seeking of steered leaders (K, 2) at pos2 (K, 2): along the shortest route around
    the static obstacles to each goal (K, 2), at cruise speed far away, then the lower of a
    proportional law and the braking profile sqrt(a d) in the route's remaining length d,
    reaching zero at the goal (so it settles, unlike the paper's leader)."""
    direction, dist = _routes(p, pos2, goal)
    out = np.empty((pos2.shape[0], 2))
    for k in range(pos2.shape[0]):
        speed = min(p.cruise, p.leader_gain * dist[k], math.sqrt(p.max_accel * dist[k]))
        out[k, 0], out[k, 1] = direction[k, 0] * speed, direction[k, 1] * speed
    return out


@jit
def _limited_row(p: Tick, wanted: np.ndarray, previous: np.ndarray, dt: float) -> None:
    """Step 5 for one vehicle, in place: ``wanted`` (3,) becomes the velocity within every
    limit stepping from ``previous`` (3,), which is first brought inside them (a vehicle
    measured faster than allowed at the start): the speed limit comes first. The
    acceleration limit holds for the 3-D change of the command; stepping from one
    admissible velocity towards another keeps the speed limits too (the set is convex)."""
    limit_row(previous, p.max_speed, p.max_climb, p.max_descent)
    limit_row(wanted, p.max_speed, p.max_climb, p.max_descent)
    for c in range(3):
        wanted[c] -= previous[c]
    clip_row(wanted, p.max_accel * dt)
    for c in range(3):
        wanted[c] += previous[c]


@jit
def limited_step(p: Tick, wanted: np.ndarray, previous: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Step 5 for (N, 3) velocities (:func:`_limited_row`): the velocity and the acceleration
    setpoints within every limit, stepping from the ``previous`` command."""
    vel, prev = wanted.copy(), previous.copy()
    for i in range(vel.shape[0]):
        _limited_row(p, vel[i], prev[i], dt)
    return vel, (vel - prev) / dt


@jit
def _nominal_velocity(
    p: Tick, pos2: np.ndarray, vel2: np.ndarray, ref_in: np.ndarray, active: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Step 1, (N, 2) twice: the nominal velocity (eq 16 with the consensus acceleration for
    followers, turned onto their routes; goal seeking for steered leaders; the measured
    velocity for leaders that are only read) and the consensus's next velocity state.

    The velocity state of eq 16 is the controller's own reference ``ref_in``, the previous
    tick's nominal velocity; positions are measured. Feeding measured velocities back
    through the acceleration feed-forward would close a positive loop around the
    autopilot's lag; feeding back the command that the field and the safety filter bent
    would make the blend a rate rather than a share (a lasting weight w turns the
    reference all the way to the field's heading, and a follower boxed in by its mates
    stalls). An inactive leader is taken as hovering where it was last seen, so that its
    followers hold their slots instead of flying on with a stale velocity.

    The state is the velocity before the turn onto the route: fed back, the turn would
    compound tick after tick (a turn of 90 degrees beside a wall, against the consensus's
    restoring share of about phi b T per tick, leaves a few per cent of the speed), and a
    follower on the far side of a wall crept along it at 0.3 m/s (the gap family). The turn
    is the angle between the straight line to the slot and the route's first leg:
    nothing where the line is clear."""
    n = pos2.shape[0]
    reads_only = np.empty(n, dtype=np.bool_)
    vel_ref = np.empty((n, 2))
    for i in range(n):
        reads_only[i] = (p.is_leader[i] and not p.steer_leader[i]) or not active[i] or not _finite(ref_in[i])
        for c in range(2):
            vel_ref[i, c] = 0.0 if not active[i] else (vel2[i, c] if reads_only[i] else ref_in[i, c])
    acc = _consensus_accel(p, pos2, vel_ref, active)
    nominal = vel_ref + dt * acc  # eq 16's velocity row
    steer = np.flatnonzero(p.is_leader & p.steer_leader)
    nominal[steer] = leader_velocity(p, pos2[steer], p.goals[steer])
    for i in range(n):
        if reads_only[i] and p.is_leader[i]:
            nominal[i, 0], nominal[i, 1] = vel2[i, 0], vel2[i, 1]
        clip_row(nominal[i], p.max_speed)
    reference = nominal.copy()
    around = np.flatnonzero(~p.is_leader & active)
    slot = pos2[p.leader_index[around]] + p.offsets[around]
    direction, _ = _routes(p, pos2[around], slot)
    for k in range(around.shape[0]):  # turned by the route's first leg
        i = around[k]
        straight = math.atan2(slot[k, 1] - pos2[i, 1], slot[k, 0] - pos2[i, 0])
        turn = math.atan2(direction[k, 1], direction[k, 0]) - straight
        cos_t, sin_t = math.cos(turn), math.sin(turn)
        vx, vy = reference[i, 0], reference[i, 1]
        nominal[i, 0], nominal[i, 1] = cos_t * vx - sin_t * vy, sin_t * vx + cos_t * vy
    return nominal, reference


@jit
def _pairs(
    p: Tick, pos2: np.ndarray, present: np.ndarray, vel2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The (UAV, body) pairs within reach (formation.pairs.Pairs: uav, kind, other, centre,
    radius, sigma, short) of the UAVs ``present`` (known position), with eq 18's sigma as a
    clearance scale (eq18_sigma; the paper's method takes it as it is).

    For the improved method, a UAV i sees a UAV j of another group with a clearance scale
    moved from ``sigma_uav_m`` to the mates' ``sigma_mate_m`` by the pair's ``short`` share:
    the larger of

    - how far j is parked at its final slot (goal + offset): 1 within the safety distance
      s of it and slower than PARKED_SPEED_M_S[0], 0 beyond 2 s or faster than
      PARKED_SPEED_M_S[1], a smoothstep in each between (0 where the leader flies its own
      mission). A group holding at its slots with the long range walls off the slots of a
      neighbouring group still arriving (the beside family);
    - where i's group comes first (lower index), how far either UAV is among static
      obstacles (the obstacles' blend weight of the nearer one): in a passage one UAV wide,
      two groups that see each other far off stand off in front of it for good (the gap
      family); the group that comes first goes on, the other, which still sees it far off,
      makes way. The same rule on both sides, so it is never a stand-off.

    The safety filter keeps the distance whatever the share."""
    n = pos2.shape[0]
    kinds = np.array([OBSTACLE, OTHER_UAV, MATE], dtype=np.int64)
    sigmas = (p.sigma_obstacle, p.sigma_uav, p.sigma_mate)
    uav, kind, other, centre, radius, sigma = grid_pairs(
        pos2, np.flatnonzero(present), p.obstacle_centre, p.obstacle_radius, p.reach_obstacle, p.reach_uav,
        p.group_index, p.uav_radius, sigmas, p.method != PAPER, kinds,
    )  # fmt: skip
    short = np.zeros(uav.shape[0])
    if p.method != IMPROVED:
        return uav, kind, other, centre, radius, sigma, short
    among = np.zeros(n)  # how far each UAV is among static obstacles
    for q in range(uav.shape[0]):
        if kind[q] == OBSTACLE:
            i, j = uav[q], other[q]
            dx, dy = pos2[i, 0] - p.obstacle_centre[j, 0], pos2[i, 1] - p.obstacle_centre[j, 1]
            gap = math.sqrt(dx * dx + dy * dy) - p.obstacle_radius[j]
            x = (p.blend_start - gap) / max(p.blend_start - p.blend_full, 1e-9)
            among[i] = _max_nan(among[i], _smoothstep(x))
    parked = np.zeros(n)  # how far each UAV is parked at its final slot
    slow_lo, slow_hi = PARKED_SPEED_M_S
    for i in range(n):
        if p.steer_leader[p.leader_index[i]]:
            dx, dy = pos2[i, 0] - (p.goals[i, 0] + p.offsets[i, 0]), pos2[i, 1] - (p.goals[i, 1] + p.offsets[i, 1])
            d = math.sqrt(dx * dx + dy * dy)
            speed = math.sqrt(vel2[i, 0] * vel2[i, 0] + vel2[i, 1] * vel2[i, 1])
            share = _smoothstep((2.0 * p.safety - d) / p.safety) * _smoothstep((slow_hi - speed) / (slow_hi - slow_lo))
            parked[i] = share if math.isfinite(share) else 0.0  # np.nan_to_num (a share is never infinite)
    for q in range(uav.shape[0]):
        if kind[q] == OTHER_UAV:
            i, j = uav[q], other[q]
            way = _max_nan(among[i], among[j]) if p.group_index[i] < p.group_index[j] else 0.0
            short[q] = _max_nan(parked[j], way)
            scale = p.sigma_uav + short[q] * (p.sigma_mate - p.sigma_uav)
            sigma[q] = eq18_sigma(scale, p.uav_radius)
    return uav, kind, other, centre, radius, sigma, short


def find_pairs(p: Tick, pos2: np.ndarray, present: np.ndarray, vel2: np.ndarray) -> Pairs:
    """The pairs :func:`control_tick` finds (:func:`_pairs`) as a formation.pairs.Pairs, for
    callers that look at them (the control step finds its own)."""
    found = _pairs(p, f64(pos2), b1(present), f64(vel2))
    return Pairs(*found)


@jit
def _apf_heading(
    p: Tick,
    pos2: np.ndarray,
    target: np.ndarray,
    nominal_heading: np.ndarray,
    previous: np.ndarray,
    has_previous: bool,
    uav: np.ndarray,
    kind: np.ndarray,
    other: np.ndarray,
    centre: np.ndarray,
    radius: np.ndarray,
    sigma: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Step 2: the heading (N,) chosen by the potential field and the new smoothed potential
    (N, K; empty for the classic field, which samples no headings). The improved field
    attracts to ``target`` and samples K headings of eq 7 + eq 18 (formation.kernels.field);
    the paper's field leaves the mates out; the classic baseline follows the negative
    gradient of eq 7 + eq 8, U_r = 1/2 zeta (1/lambda - 1/lambda_0)^2 within the influence
    distance lambda_0 of a body's surface."""
    n = pos2.shape[0]
    heading = np.empty(n)
    if p.method == CLASSIC:  # the gradients of eq 7 and eq 8
        force = np.empty((n, 2))
        for i in range(n):
            for c in range(2):
                force[i, c] = 2.0 * p.attraction_gain * (pos2[i, c] - target[i, c])
        rep = np.zeros((n, 2))
        for q in range(uav.shape[0]):
            i = uav[q]
            dx, dy = pos2[i, 0] - centre[q, 0], pos2[i, 1] - centre[q, 1]
            dist = math.sqrt(dx * dx + dy * dy)
            lam = max(dist - radius[q], 0.05)
            inv = 1.0 / lam - 1.0 / p.influence if lam < p.influence else 0.0
            scale = max(dist, 1e-9)
            g = -p.classic_gain * inv / lam**2
            rep[i, 0] += g * (dx / scale)
            rep[i, 1] += g * (dy / scale)
        for i in range(n):
            heading[i] = math.atan2(-(force[i, 1] + rep[i, 1]), -(force[i, 0] + rep[i, 0]))
        return heading, np.zeros((0, 0))
    keep = np.flatnonzero(kind != MATE) if p.method == PAPER else np.arange(uav.shape[0])
    pair_j = np.where(kind != OBSTACLE, other, -1)
    repulsion = gaussian_repulsion(
        pos2, p.offset, uav[keep], pair_j[keep], centre[keep], radius[keep], sigma[keep], p.uav_radius,
        p.repulsion_gain,
    )  # fmt: skip
    smoothed = np.empty(repulsion.shape)
    improved_heading(pos2, p.offset, p.eta, target, p.attraction_gain, repulsion, nominal_heading, p.keep_right,
                     previous, has_previous, p.smoothing, smoothed, heading)  # fmt: skip
    return heading, smoothed


@jit
def control_tick(
    p: Tick,
    pos_in: np.ndarray,
    vel_in: np.ndarray,
    active_in: np.ndarray,
    pos_sigma_in: np.ndarray,
    ref_in: np.ndarray,
    cmd_in: np.ndarray,
    previous_smoothed: np.ndarray,
    has_smoothed: bool,
    dt: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """formation.control.control_step's law (steps 1-5 of its docstring) on (N, 3) positions
    and velocities, the activity (N,), the reported position standard deviations (N,; a
    non-finite one counts as 0) and the state (reference (N, 2), last command (N, 3), smoothed potential
    (N, K) when ``has_smoothed``). Returns the velocity and acceleration setpoints (N, 3),
    valid (N,), and the next state: command (N, 3), reference (N, 2), smoothed potential
    (N, K; (0, 0) where there is none or it was not finite)."""
    n = pos_in.shape[0]
    present, active = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
    pos, vel = np.zeros((n, 3)), np.zeros((n, 3))
    for i in range(n):
        present[i] = _finite(pos_in[i]) and _finite(vel_in[i])
        active[i] = active_in[i] and present[i]
        if present[i]:
            pos[i], vel[i] = pos_in[i], vel_in[i]
    pos2, vel2 = pos[:, :2].copy(), vel[:, :2].copy()
    margin = np.zeros(n)
    for i in range(n):
        sigma_i = pos_sigma_in[i]
        margin[i] = p.uncertainty_sigmas * sigma_i if sigma_i > 0.0 and sigma_i < np.inf else 0.0

    nominal, consensus_vel = _nominal_velocity(p, pos2, vel2, ref_in, active, dt)
    uav, kind, other, centre, radius, sigma, short = _pairs(p, pos2, present, vel2)

    # steps 2-3: the field's heading blended into the nominal one
    nominal_heading = np.empty(n)
    speed = np.empty(n)
    target = np.empty((n, 2))
    for i in range(n):
        nominal_heading[i] = math.atan2(nominal[i, 1], nominal[i, 0])
        speed[i] = math.sqrt(nominal[i, 0] * nominal[i, 0] + nominal[i, 1] * nominal[i, 1])
        for c in range(2):
            if p.method == IMPROVED:
                ahead = p.lookahead if speed[i] > 0 else 0.0
                target[i, c] = pos2[i, c] + nominal[i, c] / max(speed[i], 1e-9) * ahead
            else:  # eq 7 as written: the goal, for a follower its formation slot
                slot = pos2[p.leader_index[i], c] + p.offsets[i, c]
                target[i, c] = p.goals[i, c] if p.is_leader[i] else slot
    heading, smoothed = _apf_heading(p, pos2, target, nominal_heading, previous_smoothed, has_smoothed, uav, kind,
                                     other, centre, radius, sigma)  # fmt: skip
    w = blend_weight(n, uav, kind, other, pos2, centre, radius, short, p.offsets, p.blend_starts, p.blend_fulls,
                     p.safety, p.mate_band_share, p.method, MATE, OBSTACLE)  # fmt: skip
    horiz = np.empty((n, 2))
    for i in range(n):
        d = heading[i] - nominal_heading[i]
        turn = w[i] * math.atan2(math.sin(d), math.cos(d))
        # near its final target the turn is limited to approach_turn d / goal_approach at distance d,
        # so the UAV keeps closing on it and the repulsion's effect vanishes there (a goal beside an
        # obstacle is otherwise an equilibrium short of it); farther away, or where the leader flies
        # its own mission, the turn is free (pi)
        if p.method == IMPROVED:
            dx = p.goals[i, 0] + p.offsets[i, 0] - pos2[i, 0]
            dy = p.goals[i, 1] + p.offsets[i, 1] - pos2[i, 1]
            far = math.sqrt(dx * dx + dy * dy) if p.steer_leader[p.leader_index[i]] else np.inf
            limit = min(np.pi, p.approach_turn * far / p.goal_approach)
            turn = -limit if turn < -limit else (limit if turn > limit else turn)
        blended = nominal_heading[i] + turn
        v = p.cruise if p.method == PAPER and w[i] > 0 else speed[i]
        horiz[i, 0], horiz[i, 1] = v * math.cos(blended), v * math.sin(blended)

    # steps 4-5: the safety filter (formation.kernels.pairwise), the limits
    previous = np.empty((n, 3))
    for i in range(n):
        for c in range(3):
            x = cmd_in[i, c]
            previous[i, c] = 0.0 if x != x else min(max(x, -_FMAX), _FMAX)  # np.nan_to_num
        limit_row(previous[i], p.max_speed, p.max_climb, p.max_descent)
    if p.filtered:
        commanded = active & ~(p.is_leader & ~p.steer_leader)
        horiz = safe_velocity(horiz, previous[:, :2].copy(), pos2, uav, kind != OBSTACLE, other, centre, radius,
                              commanded, vel2, p.safety, margin, p.tau + dt, p.max_accel, dt, p.max_speed, ITERATIONS,
                              RIGHT_HAND, TOL_M_S)  # fmt: skip
    vel_cmd, acc_cmd = np.empty((n, 3)), np.empty((n, 3))
    valid = np.empty(n, dtype=np.bool_)
    next_cmd, next_ref = np.empty((n, 3)), np.empty((n, 2))
    wanted = np.empty(3)
    for i in range(n):
        if active[i]:
            wanted[0], wanted[1] = horiz[i, 0], horiz[i, 1]
            wanted[2] = p.altitude_gain * (p.altitude[i] - pos[i, 2])
        else:  # an inactive vehicle is braked to a stop
            wanted[:] = 0.0
        _limited_row(p, wanted, previous[i], dt)
        vel_cmd[i] = wanted
        acc_cmd[i] = (vel_cmd[i] - previous[i]) / dt
        valid[i] = _finite(vel_cmd[i]) and _finite(acc_cmd[i])
        if not valid[i]:
            vel_cmd[i], acc_cmd[i] = 0.0, 0.0
        # the paper's state s is the UAV's own: its velocity row follows what the UAV is commanded
        reference = vel_cmd[i, :2] if p.method == PAPER else consensus_vel[i]
        next_cmd[i] = vel_cmd[i] if valid[i] else vel[i]
        next_ref[i] = reference if valid[i] and _finite(reference) else vel2[i]
    for i in range(smoothed.shape[0]):
        if not _finite(smoothed[i]):
            smoothed = np.zeros((0, 0))
            break
    return vel_cmd, acc_cmd, valid, next_cmd, next_ref, smoothed


@jit
def _fly(
    p: Tick,
    pos: np.ndarray,
    vel: np.ndarray,
    ref: np.ndarray,
    cmd: np.ndarray,
    smoothed: np.ndarray,
    hold_pos: np.ndarray,
    hold_vel: np.ndarray,
    since: np.ndarray,
    t: np.ndarray,
    alpha: np.ndarray,
    hold: tuple[float, float, float, float],
    limits: tuple[float, float, float, float, float],
    first_tick: int,
    ticks: int,
    substeps: int,
    dt: float,
    out_pos: np.ndarray,
    out_vel: np.ndarray,
    out_cmd: np.ndarray,
) -> tuple[int, bool, np.ndarray]:
    """Up to ``ticks`` ticks of companion.offline.run_offline's loop from tick ``first_tick``:
    the report (the ideal model's is the truth) recorded, the control tick, the hold
    (formation.kernels.hold, every vehicle flown), then ``substeps`` steps of the model in
    still air (formation.kernels.vehicle.step, eq 16). The state arrays are advanced in
    place. Returns the ticks flown, whether it held, the smoothed potential."""
    active = np.ones(pos.shape[0], dtype=np.bool_)
    exact = np.zeros(pos.shape[0])  # the ideal model reports the truth
    still_air = np.zeros((0, 3))
    goal_tol, formation_tol, speed, hold_s = hold
    tolerances = (goal_tol, formation_tol, speed)
    sub_dt = dt / substeps
    for r in range(ticks):
        k = first_tick + r
        out_pos[r], out_vel[r] = pos, vel
        vel_cmd, acc_cmd, _, next_cmd, next_ref, smoothed = control_tick(
            p, pos, vel, active, exact, ref, cmd, smoothed, smoothed.shape[0] > 0, dt
        )
        cmd[:], ref[:] = next_cmd, next_ref
        out_cmd[r] = vel_cmd
        since[0] = settled_since(
            p.is_leader, p.steer_leader, p.leader_index, p.goals, p.offsets, hold_pos, hold_vel, pos, vel, active,
            tolerances, alpha[k], k == 0, since[0], t[k],
        )  # fmt: skip
        if held(since[0], t[k], hold_s):
            return r + 1, True, smoothed
        if k == t.shape[0] - 1:
            return r + 1, False, smoothed
        for _ in range(substeps):
            vehicle_step(limits, pos, vel, vel_cmd, acc_cmd, still_air, sub_dt)
    return ticks, False, smoothed


class IdealFlight:
    """The offline flight of the ideal vehicle model under the compiled control step, from
    (N, 3) positions and velocities at the tick times ``t_s`` (T,), a control period of
    ``dt_s`` in ``substeps`` physics steps of vehicles with ``limits`` (the mission's: the
    plan's may differ); the hold (formation.kernels.hold) with ``hold`` and the filter gains
    ``alpha`` (T,) of each sample (formation.hold.filter_gains). :meth:`fly` advances by up
    to a number of ticks."""

    def __init__(
        self,
        tick: Tick,
        pos_m: np.ndarray,
        vel_m_s: np.ndarray,
        t_s: np.ndarray,
        alpha: np.ndarray,
        hold: HoldParams,
        goal_tolerance_m: float,
        hold_s: float,
        dt_s: float,
        substeps: int,
        limits: VehicleLimits,
    ) -> None:
        vel = np.nan_to_num(f64(vel_m_s), nan=0.0, posinf=0.0, neginf=0.0)  # formation.control.initial_state
        self.tick, self.pos, self.vel = tick, f64(pos_m).copy(), f64(vel_m_s).copy()
        self.cmd, self.ref = vel, vel[:, :2].copy()
        self.smoothed = np.zeros((0, 0))
        self.hold_pos, self.hold_vel = np.zeros_like(self.pos), np.zeros_like(self.pos)
        self.since = np.full(1, np.nan)
        self.t, self.alpha = f64(t_s), f64(alpha)
        self.hold = (float(goal_tolerance_m), float(hold.formation_tolerance_m), float(hold.speed_m_s), float(hold_s))
        self.dt, self.substeps, self.next_tick = float(dt_s), int(substeps), 0
        self.limits = (
            float(limits.max_speed_m_s), float(limits.max_accel_m_s2), float(limits.max_climb_m_s),
            float(limits.max_descent_m_s), float(limits.vel_time_constant_s),
        )  # fmt: skip

    def fly(self, ticks: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """Up to ``ticks`` more ticks (fewer at the hold or the last tick): the reported
        positions, velocities and commanded velocities (T', N, 3) and whether it held."""
        n = self.pos.shape[0]
        out = [np.empty((ticks, n, 3)) for _ in range(3)]
        flown, done, self.smoothed = _fly(
            self.tick, self.pos, self.vel, self.ref, self.cmd, self.smoothed, self.hold_pos, self.hold_vel,
            self.since, self.t, self.alpha, self.hold, self.limits, self.next_tick, ticks, self.substeps, self.dt, *out,
        )  # fmt: skip
        self.next_tick += flown
        return out[0][:flown], out[1][:flown], out[2][:flown], done
