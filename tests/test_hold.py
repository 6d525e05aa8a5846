"""The hold at the goal (formation.hold): filtered, tolerant of estimator noise, blind to released vehicles."""

import numpy as np
import pytest

from formation import hold
from formation.mission import HoldParams, parse_mission
from formation.plan import plan_from_mission


def _plan():
    mission = parse_mission(
        {
            "scene": "t",
            "groups": [
                {
                    "name": "g",
                    "goal_m": [100, 0],
                    "altitude_m": 10,
                    "vehicles": [
                        {"name": "L", "role": "leader", "position_m": [0, 0]},
                        {"name": "a", "role": "follower", "position_m": [-12, 0], "offset_m": [-12, 0]},
                        {"name": "b", "role": "follower", "position_m": [0, -12], "offset_m": [0, -12]},
                    ],
                }
            ],
        }
    )
    return mission, plan_from_mission(mission)


AT_GOAL = np.array([[100, 0, 10], [88, 0, 10], [100, -12, 10]], dtype=float)


def _run(plan, mission, pos_fn, vel_fn, seconds, dt=0.05, flown=None):
    tracker = hold.HoldTracker()
    flown = np.ones(plan.n, dtype=bool) if flown is None else flown
    held = []
    for k in range(int(seconds / dt)):
        t = k * dt
        tracker = hold.update(
            tracker, plan, mission.hold, mission.leader.goal_tolerance_m, t, pos_fn(t), vel_fn(t), flown
        )
        held.append(tracker.held_for_s(t))
    return np.array(held)


def test_a_formation_at_rest_at_its_goal_holds_from_the_first_sample():
    mission, plan = _plan()
    held = _run(plan, mission, lambda t: AT_GOAL, lambda t: np.zeros((3, 3)), 20.0)
    assert held[-1] == pytest.approx(20.0 - 0.05)


def test_gps_grade_noise_does_not_break_the_hold():
    """White position noise of 0.5 m per axis and velocity noise of 0.2 m/s (the PX4 trace's
    speed noise) on every sample: raw, a follower is outside 1.5 m and some vehicle faster
    than 0.3 m/s on most samples; filtered over 2 s (40 samples at 20 Hz: std / sqrt(40 / 2)
    ~ 0.11 m and 0.045 m/s) the tolerances are 10 and 6 standard deviations away."""
    mission, plan = _plan()
    rng = np.random.default_rng(1)
    held = _run(
        plan, mission, lambda t: AT_GOAL + rng.normal(0, 0.5, (3, 3)), lambda t: rng.normal(0, 0.2, (3, 3)), 40.0
    )
    assert held[-1] >= 40.0 - 4 * mission.hold.filter_s  # settled once the filter has converged, then never broken


def test_a_follower_off_its_slot_breaks_the_hold_and_a_released_one_does_not():
    mission, plan = _plan()
    off = AT_GOAL.copy()
    off[1, :2] += [0, 3.0]  # 3 m off: twice the tolerance
    held = _run(plan, mission, lambda t: off, lambda t: np.zeros((3, 3)), 10.0)
    assert held.max() == 0.0
    held = _run(plan, mission, lambda t: off, lambda t: np.zeros((3, 3)), 10.0, flown=np.array([True, False, True]))
    assert held[-1] > 9.0


def test_an_unknown_state_is_not_settled():
    mission, plan = _plan()
    pos = AT_GOAL.copy()
    pos[2] = np.nan
    held = _run(plan, mission, lambda t: pos, lambda t: np.zeros((3, 3)), 5.0)
    assert held.max() == 0.0


def test_the_filter_follows_a_real_move_within_its_time_constant():
    """A follower that really leaves its slot (a step of 5 m) is out of tolerance once the
    filter has taken 1 - e^-(t / 2 s) of the step: 1.5 m after 2 s * ln(5 / 3.5) = 0.71 s."""
    mission, plan = _plan()
    moved = AT_GOAL.copy()
    moved[1, :2] += [0, 5.0]
    held = _run(plan, mission, lambda t: AT_GOAL if t < 10 else moved, lambda t: np.zeros((3, 3)), 12.0)
    broke = np.flatnonzero(held[200:] == 0.0)[0] * 0.05
    assert 0.6 <= broke <= 0.8


def test_filter_zero_tests_the_raw_samples():
    mission, plan = _plan()
    from dataclasses import replace

    mission = replace(mission, hold=HoldParams(filter_s=0.0))
    moved = AT_GOAL.copy()
    moved[1, :2] += [0, 5.0]
    held = _run(plan, mission, lambda t: AT_GOAL if t < 1 else moved, lambda t: np.zeros((3, 3)), 2.0)
    assert held[20] == 0.0 and held[19] > 0.9
