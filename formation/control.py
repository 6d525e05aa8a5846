"""One control tick for every vehicle: consensus + potential field + safety + limits.

``control_step`` is a pure function of arrays (no clock, no I/O). The companion
calls it once per control period with the latest telemetry and sends the returned
setpoints; the offline run feeds the same function the vehicle model's reports. The law
itself is written once, in formation.kernels (step.py, field.py, geometry.py,
pairwise.py), as numba-compiled functions that also run as plain Python
(NUMBA_DISABLE_JIT=1); this module checks the inputs and keeps the state.

Per vehicle i (docs/method.md explains each choice):

1. nominal velocity: a companion-steered leader flies to its goal along the shortest
   route around the static obstacles (formation.routes' graph) with a speed that falls to zero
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
4. safety filter (formation.kernels.pairwise): closing speeds capped so every UAV can still stop
   before the safety distance, and the command kept within one tick's acceleration;
5. limits: speed, acceleration (change of the command per tick), climb and descent;
   an inactive vehicle is braked at the acceleration limit; a vehicle whose command is
   not finite is told to stop instead.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from formation.kernels import step as law
from formation.kernels.base import b1, f64, fresh, i64
from formation.kernels.field import eq18_sigma, headings
from formation.plan import FormationPlan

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
    """Goal seeking (K, 2) of steered leaders at (K, 2) positions towards their goals
    (formation.kernels.step.leader_velocity: the nominal velocity of step 1)."""
    return law.leader_velocity(kernel_plan(plan), f64(pos_m), f64(goal_m))


def limited_step(
    plan: FormationPlan, wanted: np.ndarray, previous: np.ndarray, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Step 5 for (N, 3) velocities: (velocity, acceleration) within every limit, stepping
    from the previous command (formation.kernels.step.limited_step)."""
    return law.limited_step(kernel_plan(plan), f64(wanted), f64(previous), float(dt_s))


def control_step(
    plan: FormationPlan,
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    state: ControlState,
    dt_s: float,
    active: np.ndarray | None = None,
    pos_sigma_m: np.ndarray | None = None,
) -> tuple[Command, ControlState]:
    """Setpoints for all N vehicles from their (N, 3) ENU positions and velocities: steps 1-5
    of this module's docstring, formation.kernels.step.control_tick.

    active (N,) bool: vehicles whose telemetry is fresh (and which are still under the
    companion's control). The others are avoided as obstacles at their last known
    position, are braked to a stop at the acceleration limit, and leave the consensus
    graph: followers cut off from their leader by them are pinned to it directly, and
    followers of an inactive leader hold their slots around its last known position.
    A vehicle with a non-finite position or velocity is inactive and left out of every pair.

    pos_sigma_m (N,): each vehicle's reported horizontal position standard deviation along an
    axis, m (0: none reported, or the truth). The safety filter keeps the safety distance
    plus ``plan.uncertainty_sigmas`` of them (formation.kernels.pairwise), so the true
    distance holds too while each error is within that many deviations.
    """
    pos_m = np.asarray(pos_m, dtype=float)
    vel_m_s = np.asarray(vel_m_s, dtype=float)
    n = plan.n
    if pos_m.shape != (n, 3) or vel_m_s.shape != (n, 3):
        raise ValueError(f"expected (N, 3) = ({n}, 3) positions and velocities, got {pos_m.shape} and {vel_m_s.shape}")
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    given = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    if given.shape != (n,):
        raise ValueError(f"active: expected ({n},), got {given.shape}")
    sigma = np.zeros(n) if pos_sigma_m is None else np.asarray(pos_sigma_m, dtype=float)
    if sigma.shape != (n,):
        raise ValueError(f"pos_sigma_m: expected ({n},), got {sigma.shape}")
    if not (np.isfinite(sigma) & (sigma >= 0)).all():
        i = int(np.flatnonzero(~(np.isfinite(sigma) & (sigma >= 0)))[0])
        raise ValueError(f"pos_sigma_m[{i}]: expected a finite value >= 0, got {sigma[i]}")
    smoothed = state.smoothed
    if smoothed is not None and smoothed.shape != (n, plan.apf.headings):
        raise ValueError(f"state.smoothed: expected ({n}, {plan.apf.headings}), got {smoothed.shape}")

    vel, acc, valid, cmd, ref, smoothed_next = law.control_tick(
        kernel_plan(plan), f64(pos_m), f64(vel_m_s), b1(given), f64(sigma), f64(state.ref_vel_m_s),
        f64(state.cmd_vel_m_s),
        np.zeros((0, 0)) if smoothed is None else f64(smoothed), smoothed is not None, float(dt_s),
    )  # fmt: skip
    return Command(vel_m_s=vel, acc_m_s2=acc, valid=valid), ControlState(
        smoothed=smoothed_next if smoothed_next.size else None, cmd_vel_m_s=cmd, ref_vel_m_s=ref
    )


def axis_sigma_m(horizontal_accuracy_m: np.ndarray) -> np.ndarray:
    """control_step's ``pos_sigma_m`` from reported horizontal accuracies (GPS_RAW_INT h_acc,
    PX4's ESTIMATOR_STATUS pos_horiz_accuracy): the RMS of a 2-D error is sqrt 2 times its
    standard deviation along one axis, the line between two vehicles."""
    return np.asarray(horizontal_accuracy_m, dtype=float) / np.sqrt(2.0)


_KERNEL_PLANS: weakref.WeakKeyDictionary[FormationPlan, law.Tick] = weakref.WeakKeyDictionary()


def kernel_plan(plan: FormationPlan) -> law.Tick:
    """The plan and this module's constants as the law (formation.kernels) takes them: built once per
    plan (a plan never changes; converting one costs 70-150 µs, as much as a small fleet's
    whole compiled step) and kept while the plan lives."""
    tick = _KERNEL_PLANS.get(plan)
    if tick is None:
        tick = _KERNEL_PLANS[plan] = tick_plan(plan, ALTITUDE_GAIN_1_S, KEEP_RIGHT, MATE_BAND_SHARE, APPROACH_TURN_RAD)
    return tick


def reach(plan: FormationPlan) -> tuple[np.ndarray, float]:
    """How far (M,) from each static obstacle's centre and from another UAV a pair is
    found: beyond, eq 18's exponent exceeds cutoff_sigmas^2 (e^-9 by default) and the
    body is outside the blend's and the classic field's bands."""
    apf = plan.apf
    r_u = plan.uav_radius_m
    expo = apf.cutoff_sigmas * apf.cutoff_sigmas
    r_ob = plan.obstacle_radius_m
    sig_ob = np.array([eq18_sigma(float(apf.sigma_obstacle_m), float(r)) for r in r_ob])
    reach_obs = np.maximum(np.sqrt(r_ob**2 + r_u**2 + expo * sig_ob**2), r_ob + max(apf.influence_m, apf.blend_start_m))
    sig_uav = eq18_sigma(float(max(apf.sigma_uav_m, apf.sigma_mate_m)), float(r_u))
    reach_uav = max(
        np.sqrt(expo * sig_uav**2 + 2 * r_u**2), apf.blend_uav_start_m, 2.0 * plan.safety_distance_m, apf.influence_m
    )
    return reach_obs.reshape(-1), float(reach_uav)


def tick_plan(
    plan: FormationPlan, altitude_gain: float, keep_right: float, mate_band_share: float, approach_turn: float
) -> law.Tick:
    """The plan as the kernels take it, with formation.control's constants. Every compiled
    path starts here: the kernels' cache is made fresh first (formation.kernels.base.fresh).
    ``kernel_plan`` gives it this module's constants."""
    fresh()
    apf, lim = plan.apf, plan.limits
    order = np.argsort(plan.group_index, kind="stable")
    sorted_groups = plan.group_index[order]
    starts = np.flatnonzero(np.r_[True, sorted_groups[1:] != sorted_groups[:-1], True])
    reach_obstacle, reach_uav = reach(plan)
    eta = headings(apf.headings)
    return law.Tick(
        i64(plan.group_index), i64(order), i64(starts), i64(plan.leader_index),
        b1(plan.is_leader), b1(plan.steer_leader),
        f64(plan.offsets_m), f64(plan.goals_m), f64(plan.altitude_m), f64(plan.laplacian), f64(plan.pinning),
        f64(plan.obstacle_center_m).reshape(-1, 2), f64(plan.obstacle_radius_m), f64(reach_obstacle), float(reach_uav),
        f64(plan.routes.centre_m).reshape(-1, 2), f64(plan.routes.radius_m), f64(plan.routes.corner_m).reshape(-1, 2),
        f64(plan.routes.corner_dist_m).reshape(len(plan.routes.corner_m), len(plan.routes.corner_m)),
        float(plan.uav_radius_m), float(plan.safety_distance_m), float(lim.max_speed_m_s), float(lim.max_accel_m_s2),
        float(lim.max_climb_m_s), float(lim.max_descent_m_s), float(lim.vel_time_constant_s),
        float(plan.consensus.omega), float(plan.consensus.phi), float(plan.leader.cruise_speed_m_s),
        float(plan.leader.gain_1_s), law.METHODS.index(apf.method), bool(apf.filtered), eta,
        apf.step_m * np.stack([np.cos(eta), np.sin(eta)], axis=-1), float(apf.lookahead_m),
        float(apf.attraction_gain), float(apf.repulsion_gain), float(apf.smoothing), float(apf.sigma_obstacle_m),
        float(apf.sigma_uav_m), float(apf.sigma_mate_m),
        np.array([apf.blend_start_m, apf.blend_uav_start_m, 0.0]),
        np.array([apf.blend_full_m, apf.blend_uav_full_m, plan.safety_distance_m]),
        float(apf.blend_start_m), float(apf.blend_full_m), float(apf.classic_gain), float(apf.influence_m),
        float(apf.goal_approach_m), float(altitude_gain), float(keep_right), float(mate_band_share),
        float(approach_turn), float(plan.uncertainty_sigmas),
    )  # fmt: skip
