"""The hold at the goal: when a flight counts as flown (one rule for the offline and live runs).

Reported positions carry estimator noise (PX4's wander by a metre; ArduPilot SITL's by
millimetres) and reported speeds carry its noise too, so a test on the raw samples
flickers and a formation never "holds". The rule tests low-pass filtered values instead
(first order, time constant ``hold.filter_s``, sample-time exact, so irregular live ticks
filter like regular ones):

- every companion-steered leader still flown is within ``leader.goal_tolerance_m`` of
  its group's goal (horizontal);
- every follower still flown is within ``hold.formation_tolerance_m`` of its slot: its
  leader's filtered position plus its offset (horizontal);
- every vehicle still flown is slower than ``hold.speed_m_s`` (3-D).

Settled without a break for ``hold_s`` seconds: the mission is held. "Still flown" are
the vehicles the run has not released (a lost vehicle does not keep the others from
holding, and a released leader's goal is not asked for). A vehicle whose state is not
known (never heard) is not settled.

The rule is written once, in formation.kernels.hold, which the compiled offline flight
calls too (formation.kernels.step); this module is its face for numpy callers: the live
run and the offline runs of the other vehicle models.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formation.kernels import hold as kernel
from formation.kernels.base import b1, f64, fresh, i64
from formation.mission import HoldParams
from formation.plan import FormationPlan


@dataclass(frozen=True)
class HoldTracker:
    """Filter state and bookkeeping: the last sample time, the filtered (N, 3) position
    and velocity (None before the first sample), and since when the group has been
    settled (None while it is not)."""

    t_s: float | None = None
    pos_m: np.ndarray | None = None
    vel_m_s: np.ndarray | None = None
    since_s: float | None = None

    def held_for_s(self, t_s: float) -> float:
        """Seconds settled without a break at ``t_s`` (0 while not settled)."""
        return 0.0 if self.since_s is None else t_s - self.since_s

    def held(self, t_s: float, hold_s: float) -> bool:
        """Whether the flight has held at ``t_s``: settled for ``hold_s`` without a break."""
        return bool(kernel.held(math.nan if self.since_s is None else self.since_s, float(t_s), float(hold_s)))


def filter_gains(t_s: np.ndarray, hold: HoldParams) -> np.ndarray:
    """The low-pass filter's gain (T,) for each sample of times ``t_s`` (T,), as
    :func:`update` takes them one by one (sample-time exact)."""
    fresh()
    return kernel.filter_gains(f64(t_s), float(hold.filter_s))


def update(
    tracker: HoldTracker,
    plan: FormationPlan,
    hold: HoldParams,
    goal_tolerance_m: float,
    t_s: float,
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    flown: np.ndarray,
) -> HoldTracker:
    """Take the sample of time ``t_s`` (positions and velocities (N, 3), the vehicles
    still ``flown`` (N,)); returns the new tracker."""
    fresh()
    pos, vel = f64(pos_m), f64(vel_m_s)
    if tracker.t_s is None or tracker.pos_m is None or tracker.vel_m_s is None:  # the first sample
        first, dt, pos_f, vel_f = True, 0.0, pos.copy(), vel.copy()
    else:
        first, dt, pos_f, vel_f = False, max(t_s - tracker.t_s, 0.0), tracker.pos_m.copy(), tracker.vel_m_s.copy()
    since = kernel.settled_since(
        b1(plan.is_leader), b1(plan.steer_leader), i64(plan.leader_index), f64(plan.goals_m), f64(plan.offsets_m),
        pos_f, vel_f, pos, vel, b1(flown),
        (float(goal_tolerance_m), float(hold.formation_tolerance_m), float(hold.speed_m_s)),
        kernel.filter_gain(float(dt), float(hold.filter_s)), first,
        math.nan if tracker.since_s is None else float(tracker.since_s), float(t_s),
    )  # fmt: skip
    return HoldTracker(t_s=t_s, pos_m=pos_f, vel_m_s=vel_f, since_s=None if math.isnan(since) else since)
