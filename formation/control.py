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

from formation import kernels
from formation.kernels import step as law
from formation.kernels.base import b1, f64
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
) -> tuple[Command, ControlState]:
    """Setpoints for all N vehicles from their (N, 3) ENU positions and velocities: steps 1-5
    of this module's docstring, formation.kernels.step.control_tick.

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
    given = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    if given.shape != (n,):
        raise ValueError(f"active: expected ({n},), got {given.shape}")
    smoothed = state.smoothed
    if smoothed is not None and smoothed.shape != (n, plan.apf.headings):
        raise ValueError(f"state.smoothed: expected ({n}, {plan.apf.headings}), got {smoothed.shape}")

    vel, acc, valid, cmd, ref, smoothed_next = kernels.control_tick(
        kernel_plan(plan), f64(pos_m), f64(vel_m_s), b1(given), f64(state.ref_vel_m_s), f64(state.cmd_vel_m_s),
        np.zeros((0, 0)) if smoothed is None else f64(smoothed), smoothed is not None, float(dt_s),
    )  # fmt: skip
    return Command(vel_m_s=vel, acc_m_s2=acc, valid=valid), ControlState(
        smoothed=smoothed_next if smoothed_next.size else None, cmd_vel_m_s=cmd, ref_vel_m_s=ref
    )


_KERNEL_PLANS: weakref.WeakKeyDictionary[FormationPlan, kernels.Tick] = weakref.WeakKeyDictionary()


def kernel_plan(plan: FormationPlan) -> kernels.Tick:
    """The plan and this module's constants as the law (formation.kernels) takes them: built once per
    plan (a plan never changes; converting one costs 70-150 µs, as much as a small fleet's
    whole compiled step) and kept while the plan lives."""
    tick = _KERNEL_PLANS.get(plan)
    if tick is None:
        tick = _KERNEL_PLANS[plan] = kernels.tick_plan(
            plan, ALTITUDE_GAIN_1_S, KEEP_RIGHT, MATE_BAND_SHARE, APPROACH_TURN_RAD
        )
    return tick
