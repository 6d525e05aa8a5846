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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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


def _filtered(old: np.ndarray | None, new: np.ndarray, alpha: float) -> np.ndarray:
    new = np.asarray(new, dtype=float)
    if old is None:
        return new.copy()
    start = ~np.isfinite(old) & np.isfinite(new)  # a vehicle's first sample starts its filter
    out = old + alpha * (new - old)
    out[start] = new[start]
    keep = ~np.isfinite(new)  # an unknown sample leaves the filter where it was
    out[keep] = old[keep]
    return out


def settled(
    plan: FormationPlan,
    hold: HoldParams,
    goal_tolerance_m: float,
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    flown: np.ndarray,
) -> bool:
    """The hold condition (module docstring) on (N, 3) positions and velocities."""
    flown = np.asarray(flown, dtype=bool)
    steered = plan.is_leader & plan.steer_leader & flown
    goal_err = np.linalg.norm(pos_m[steered, :2] - plan.goals_m[steered], axis=1)
    followers = ~plan.is_leader & flown
    slot = pos_m[plan.leader_index[followers], :2] + plan.offsets_m[followers]
    slot_err = np.linalg.norm(pos_m[followers, :2] - slot, axis=1)
    speed = np.linalg.norm(vel_m_s[flown], axis=1)
    # NaN compares False: an unknown state is not settled
    return bool(
        np.all(goal_err <= goal_tolerance_m)
        and np.all(slot_err <= hold.formation_tolerance_m)
        and np.all(speed < hold.speed_m_s)
    )


def filter_gain(dt_s: float | np.ndarray, hold: HoldParams) -> float | np.ndarray:
    """The low-pass filter's gain for a sample ``dt_s`` after the last (sample-time exact)."""
    return 1.0 - np.exp(-np.asarray(dt_s) / hold.filter_s) if hold.filter_s > 0 else np.ones_like(dt_s, dtype=float)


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
    """Take the sample of time ``t_s``; returns the new tracker."""
    dt = 0.0 if tracker.t_s is None else max(t_s - tracker.t_s, 0.0)
    alpha = float(filter_gain(dt, hold))
    pos_f = _filtered(tracker.pos_m, pos_m, alpha)
    vel_f = _filtered(tracker.vel_m_s, vel_m_s, alpha)
    ok = settled(plan, hold, goal_tolerance_m, pos_f, vel_f, flown)
    since = (tracker.since_s if tracker.since_s is not None else t_s) if ok else None
    return HoldTracker(t_s=t_s, pos_m=pos_f, vel_m_s=vel_f, since_s=since)
