"""The safety filter (formation.safety): closing speeds within the stopping budget, shared
between commanded UAVs, obstacles first, and one tick's acceleration never exceeded."""

import numpy as np
import pytest

from formation.mission import parse_mission
from formation.pairs import find_pairs
from formation.plan import plan_from_mission
from formation.safety import closing_budget, safe_velocity, stopping_speed

DT = 0.05


def _plan(n_groups=2, obstacles=(), max_accel_m_s2=3.0):
    """Single-UAV groups; a large acceleration limit keeps one tick's disc out of the way
    where a test is about the clearance constraints alone."""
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
    pairs = find_pairs(plan, pos2, np.ones(plan.n, dtype=bool))
    previous = wanted if previous is None else previous
    commanded = np.ones(plan.n, dtype=bool) if commanded is None else commanded
    measured = previous if measured is None else measured
    return safe_velocity(plan, wanted, previous, pos2, pairs, measured, commanded, DT)


def test_stopping_speed_stops_within_the_distance():
    v = stopping_speed(np.array([0.0, 1.0, 10.0]), 1.5, 0.35)
    assert v[0] == 0.0
    np.testing.assert_allclose(v * 0.35 + v**2 / (2 * 1.5), [0.0, 1.0, 10.0])


def test_two_commanded_uavs_closing_too_fast_share_the_correction():
    plan = _plan(max_accel_m_s2=1000.0)
    pos2 = np.array([[0.0, 0.0], [12.0, 0.0]])
    wanted = np.array([[3.0, 0.0], [-3.0, 0.0]])  # closing at 6 m/s, 7 m beyond the safety distance
    out = _filter(plan, pos2, wanted)
    budget = float(closing_budget(plan, np.array([12.0]), DT)[0])
    closing = out[0, 0] - out[1, 0]
    assert closing == pytest.approx(budget, abs=1e-6)
    assert out[0, 0] == pytest.approx(-out[1, 0])  # half and half
    assert out[0, 1] < 0 and out[1, 1] > 0  # each sidesteps to its own right (the right-hand rule)


def test_a_uav_not_commanded_is_taken_to_keep_its_velocity():
    plan = _plan(max_accel_m_s2=1000.0)
    pos2 = np.array([[0.0, 0.0], [12.0, 0.0]])
    wanted = np.array([[3.0, 0.0], [-3.0, 0.0]])
    out = _filter(plan, pos2, wanted, commanded=np.array([True, False]))
    budget = float(closing_budget(plan, np.array([12.0]), DT)[0])
    assert out[0, 0] - (-3.0) == pytest.approx(budget, abs=1e-6)  # the whole correction on u0
    np.testing.assert_array_equal(out[1], wanted[1])


def test_an_obstacle_cannot_yield_and_comes_last():
    """u0 between an obstacle ahead and u1 behind it pushing: it must not be pushed into the obstacle."""
    plan = _plan(obstacles=[{"center_m": [14.5, 0], "radius_m": 3}])
    pos2 = np.array([[0.0, 0.0], [-6.0, 0.0]])
    wanted = np.array([[2.0, 0.0], [4.0, 0.0]])
    out = _filter(plan, pos2, wanted, previous=np.array([[2.0, 0.0], [2.0, 0.0]]))
    budget_obstacle = float(closing_budget(plan, np.array([14.5 - 3.0]), DT)[0])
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
    lag_s = plan.limits.vel_time_constant_s + DT
    assert float(closing_budget(plan, np.array([gap]), DT)[0]) == pytest.approx(-0.02 / (4.0 * lag_s))
    pos2 = np.array([[0.0, 0.0], [gap, 0.0]])
    out = _filter(plan, pos2, np.zeros((2, 2)))
    assert out[1, 0] - out[0, 0] == pytest.approx(0.02 / (4.0 * lag_s), abs=1e-6)  # opening, half each
    assert out[0, 0] == pytest.approx(-out[1, 0])


def test_a_longer_velocity_lag_lowers_every_closing_budget_and_a_shorter_one_changes_nothing():
    from formation.plan import with_velocity_lag

    plan = _plan()
    assert plan.limits.vel_time_constant_s == 0.3
    slow = with_velocity_lag(plan, 0.9)
    assert slow.limits.vel_time_constant_s == 0.9 and slow.limits.max_accel_m_s2 == plan.limits.max_accel_m_s2
    assert with_velocity_lag(plan, 0.2) is plan and with_velocity_lag(plan, 0.0) is plan
    clearance = np.array([5.5, 7.0, 10.0, 20.0])
    fast_budget, slow_budget = closing_budget(plan, clearance, 0.05), closing_budget(slow, clearance, 0.05)
    assert np.all(slow_budget < fast_budget)
    # the linear part k h with k = 1 / (4 (tau + dt)): 0.5 m outside at 0.9 s lag closes at 0.13 m/s, not 0.36
    assert slow_budget[0] == pytest.approx(0.5 / (4 * 0.95)) and fast_budget[0] == pytest.approx(0.5 / (4 * 0.35))
