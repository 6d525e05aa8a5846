"""The safety filter as flown (formation.kernels.pairwise.safe_velocity): closing speeds
within the stopping budget, shared between commanded UAVs, obstacles first, and one tick's
acceleration never exceeded.

The budgets are computed here from the physics that docs/method.md (interpretation 13)
states, not taken from the code: with h the clearance beyond the safety distance and
lag = tau + T (the velocity loop's time constant plus one tick), the closing speed may be
at most min(k h, v_stop(h)) where

- k = 1 / (4 lag) is the largest gain of h' = -k h through the lag for which
  lag h'' + h' + k h = 0 does not overshoot (critically damped), and inside the safety
  distance (h < 0) the same k h < 0 makes the pair open again;
- v_stop(h) is the speed from which a UAV reacting after ``lag`` and then braking at half
  its acceleration limit stops within h: v lag + v^2 / (2 a / 2) = h.

Tolerance 1e-6 m/s: the filter stops projecting once every constraint holds within its
1e-6 m/s (TOL_M_S); the projections onto one half-plane are exact to rounding otherwise.
"""

import math

import numpy as np
import pytest

from formation import kernels
from formation.control import kernel_plan
from formation.kernels import step as law
from formation.kernels.pairwise import ITERATIONS, RIGHT_HAND, TOL_M_S, safe_velocity
from formation.mission import parse_mission
from formation.pairs import OBSTACLE
from formation.plan import plan_from_mission, with_velocity_lag

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")

DT = 0.05


def _plan(n_groups=2, obstacles=(), max_accel_m_s2=3.0):
    """Single-UAV groups; a large acceleration limit keeps one tick's disc out of the way
    where a test is about the clearance constraints alone (and makes v_stop the larger term)."""
    groups = [
        {
            "name": f"g{k}",
            "goal_m": [0, 40.0 * k],
            "altitude_m": 10,
            "vehicles": [{"name": f"u{k}", "role": "leader", "position_m": [0, 40.0 * k]}],
        }
        for k in range(n_groups)
    ]
    return plan_from_mission(
        parse_mission(
            {"scene": "t", "groups": groups, "obstacles": list(obstacles), "limits": {"max_accel_m_s2": max_accel_m_s2}}
        )
    )


def _filter(plan, pos2, wanted, previous=None, commanded=None, measured=None):
    """safe_velocity as the control tick calls it, on the pairs the tick finds."""
    tick = kernel_plan(plan)
    f = np.ascontiguousarray
    pos2, wanted = f(pos2, dtype=float), f(wanted, dtype=float)
    previous = wanted if previous is None else f(previous, dtype=float)
    commanded = np.ones(plan.n, dtype=bool) if commanded is None else f(commanded, dtype=bool)
    measured = previous if measured is None else f(measured, dtype=float)
    pairs = law.find_pairs(tick, pos2, np.ones(plan.n, dtype=bool), measured)
    return safe_velocity(
        wanted, previous.copy(), pos2, pairs.uav, pairs.kind != OBSTACLE, pairs.other, pairs.centre_m, pairs.radius_m,
        commanded, measured, tick.safety, np.zeros(plan.n), tick.tau + DT, tick.max_accel, DT, tick.max_speed,
        ITERATIONS, RIGHT_HAND, TOL_M_S,
    )  # fmt: skip


def _lag(plan):
    return plan.limits.vel_time_constant_s + DT


def _no_overshoot_speed(plan, h):
    """k h, k = 1 / (4 lag): the clearance reaches the safety distance without overshoot."""
    return h / (4.0 * _lag(plan))


def _stopping_speed(plan, h):
    """The root v >= 0 of v lag + v^2 / (2 decel) = h, decel = half the acceleration limit."""
    decel, lag = 0.5 * plan.limits.max_accel_m_s2, _lag(plan)
    return -decel * lag + math.sqrt((decel * lag) ** 2 + 2.0 * decel * h)


def _budget(plan, h):
    return _no_overshoot_speed(plan, h) if h < 0 else min(_no_overshoot_speed(plan, h), _stopping_speed(plan, h))


def _towards_an_obstacle(plan, closing_m_s):
    """What the filter leaves of ``closing_m_s`` for the one UAV of ``plan`` at the origin,
    flying straight (east) at the obstacle ahead of it, from a previous command equal to it."""
    out = _filter(plan, np.zeros((1, 2)), np.array([[closing_m_s, 0.0]]))
    assert out[0, 1] == 0.0  # an obstacle cannot yield: the correction is along the normal
    return out[0, 0]


def test_two_commanded_uavs_closing_too_fast_share_the_correction():
    plan = _plan(max_accel_m_s2=1000.0)
    pos2 = np.array([[0.0, 0.0], [12.0, 0.0]])
    wanted = np.array([[3.0, 0.0], [-3.0, 0.0]])  # closing at 6 m/s, 7 m beyond the safety distance
    out = _filter(plan, pos2, wanted)
    h = 12.0 - plan.safety_distance_m
    assert _no_overshoot_speed(plan, h) < _stopping_speed(plan, h)  # braking at 500 m/s^2: k h binds
    closing = out[0, 0] - out[1, 0]
    assert closing == pytest.approx(_no_overshoot_speed(plan, h), abs=1e-6)  # 7 / (4 x 0.35) = 5 m/s
    assert out[0, 0] == pytest.approx(-out[1, 0])  # half and half
    assert out[0, 1] < 0 and out[1, 1] > 0  # each sidesteps to its own right (the right-hand rule)


def test_a_uav_closing_on_an_obstacle_too_fast_is_cut_to_the_speed_it_can_stop_from():
    """8 m beyond the safety distance, braking at 1.5 m/s^2 after 0.35 s: v_stop = 4.40 m/s
    binds (k h = 5.71 m/s). 0.1 m/s too fast is cut to it (within one tick's 0.15 m/s of
    acceleration); 0.1 m/s slower is left alone."""
    h = 8.0
    plan = _plan(1, obstacles=[{"center_m": [2.0 + 5.0 + h, 0.0], "radius_m": 2.0}])
    v_stop = _stopping_speed(plan, h)
    assert v_stop < _no_overshoot_speed(plan, h)
    got = _towards_an_obstacle(plan, v_stop + 0.1)
    assert got == pytest.approx(v_stop, abs=1e-6)
    decel = 0.5 * plan.limits.max_accel_m_s2
    assert got * _lag(plan) + got**2 / (2 * decel) == pytest.approx(h, abs=1e-5)  # it stops within h
    assert _towards_an_obstacle(plan, v_stop - 0.1) == v_stop - 0.1


def test_a_uav_not_commanded_is_taken_to_keep_its_velocity():
    plan = _plan(max_accel_m_s2=1000.0)
    pos2 = np.array([[0.0, 0.0], [12.0, 0.0]])
    wanted = np.array([[3.0, 0.0], [-3.0, 0.0]])
    out = _filter(plan, pos2, wanted, commanded=np.array([True, False]))
    budget = _budget(plan, 12.0 - plan.safety_distance_m)
    assert out[0, 0] - (-3.0) == pytest.approx(budget, abs=1e-6)  # the whole correction on u0
    np.testing.assert_array_equal(out[1], wanted[1])


def test_an_obstacle_cannot_yield_and_comes_last():
    """u0 between an obstacle ahead and u1 behind it pushing: it must not be pushed into the obstacle."""
    plan = _plan(obstacles=[{"center_m": [14.5, 0], "radius_m": 3}])
    pos2 = np.array([[0.0, 0.0], [-6.0, 0.0]])
    wanted = np.array([[2.0, 0.0], [4.0, 0.0]])
    out = _filter(plan, pos2, wanted, previous=np.array([[2.0, 0.0], [2.0, 0.0]]))
    budget_obstacle = _budget(plan, 14.5 - 3.0 - plan.safety_distance_m)
    assert out[0, 0] <= budget_obstacle + 1e-6


def test_the_filter_never_asks_more_than_one_tick_of_acceleration():
    plan = _plan()
    pos2 = np.array([[0.0, 0.0], [9.0, 0.0]])
    previous = np.array([[4.0, 0.0], [-4.0, 0.0]])  # closing at 8 m/s, 4 m beyond: too late to meet the budget
    out = _filter(plan, pos2, previous, previous=previous)
    step = np.linalg.norm(out - previous, axis=1)
    assert step.max() <= plan.limits.max_accel_m_s2 * DT + 1e-9
    assert out[0, 0] < 4.0 and out[1, 0] > -4.0  # and it brakes as hard as it may


def test_uavs_far_apart_are_left_alone():
    plan = _plan()
    pos2 = np.array([[0.0, 0.0], [40.0, 0.0]])
    wanted = np.array([[3.0, 0.0], [-3.0, 0.0]])
    np.testing.assert_array_equal(_filter(plan, pos2, wanted), wanted)


def test_inside_the_safety_distance_a_pair_must_open_again():
    """A pair 2 cm inside (what the velocity loop's lag lets in when a command turns) is made
    to separate at h / (4 (tau + T)), not merely to stop closing: with a budget of zero a
    jammed pair of the beside family crept 7 cm inside over 15 s."""
    plan = _plan(max_accel_m_s2=1000.0)
    gap = plan.safety_distance_m - 0.02
    pos2 = np.array([[0.0, 0.0], [gap, 0.0]])
    out = _filter(plan, pos2, np.zeros((2, 2)))
    opening = -_budget(plan, -0.02)
    assert opening == pytest.approx(0.02 / (4.0 * _lag(plan)))
    assert out[1, 0] - out[0, 0] == pytest.approx(opening, abs=1e-6)  # opening, half each
    assert out[0, 0] == pytest.approx(-out[1, 0])


def test_a_longer_velocity_lag_lowers_every_closing_budget_and_a_shorter_one_changes_nothing():
    plan = _plan(1)
    assert plan.limits.vel_time_constant_s == 0.3
    slow = with_velocity_lag(plan, 0.9)
    assert slow.limits.vel_time_constant_s == 0.9 and slow.limits.max_accel_m_s2 == plan.limits.max_accel_m_s2
    assert with_velocity_lag(plan, 0.2) is plan and with_velocity_lag(plan, 0.0) is plan
    # the linear part k h with k = 1 / (4 (tau + dt)): 0.5 m outside at 0.9 s lag closes at 0.13 m/s, not 0.36
    assert _budget(slow, 0.5) == pytest.approx(0.5 / (4 * 0.95)) and _budget(plan, 0.5) == pytest.approx(0.5 / 1.4)
    for clearance in (5.5, 7.0, 10.0, 20.0):
        h = clearance - plan.safety_distance_m
        fast_budget, slow_budget = _budget(plan, h), _budget(slow, h)
        assert slow_budget < fast_budget
        ahead = _plan(1, obstacles=[{"center_m": [2.0 + clearance, 0.0], "radius_m": 2.0}])
        for lagged, budget in ((ahead, fast_budget), (with_velocity_lag(ahead, 0.9), slow_budget)):
            # the filter flies the budget of its own lag: 0.1 m/s too fast is cut to it
            assert _towards_an_obstacle(lagged, budget + 0.1) == pytest.approx(budget, abs=1e-6), clearance
