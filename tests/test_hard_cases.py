"""The hard cases of the 1,000-mission sweep (docs/sweep.md) that the law once missed: a group
arriving beside a group that already holds, a follower cut off behind a wall, two groups
head-on in a gap one UAV wide, and the one mission that entered the safety distance."""

import numpy as np
import pytest

from companion.sweep import Job, run_job
from formation.control import kernel_plan
from formation.kernels import step as law
from formation.mission import parse_mission
from formation.pairs import OTHER_UAV
from formation.plan import plan_from_mission


def _two_groups(goal_b, obstacles=()):
    """Single-UAV groups g0 (goal at the origin) and g1 (goal ``goal_b``), both at their goals."""
    groups = [
        {
            "name": f"g{k}",
            "goal_m": list(goal),
            "altitude_m": 10,
            "vehicles": [{"name": f"u{k}", "role": "leader", "position_m": list(goal)}],
        }
        for k, goal in enumerate([(0.0, 0.0), goal_b])
    ]
    return plan_from_mission(parse_mission({"scene": "t", "groups": groups, "obstacles": list(obstacles)}))


def _short(plan, pos2, vel2):
    """The short-range share of (u0 sees u1, u1 sees u0) and their sigmas of eq 18, as the
    control tick finds them."""
    pairs = law.find_pairs(kernel_plan(plan), pos2, np.ones(plan.n, dtype=bool), vel2)
    uav = pairs.kind == OTHER_UAV
    order = np.argsort(pairs.uav[uav])
    return pairs.short[uav][order], pairs.sigma_m[uav][order]


def test_a_uav_parked_at_its_final_slot_is_seen_at_the_mates_range_and_one_in_flight_is_not():
    plan = _two_groups((12.0, 0.0))
    pos2 = np.array([[0.0, 0.0], [12.0, 0.0]])
    short, sigma = _short(plan, pos2, np.zeros((2, 2)))
    np.testing.assert_array_equal(short, [1.0, 1.0])  # both at their slots, at rest
    far, sigma_far = _short(plan, pos2 + [[0.0, 12.0], [0.0, 12.0]], np.zeros((2, 2)))  # 12 m > 2 s from them
    np.testing.assert_array_equal(far, [0.0, 0.0])
    assert np.all(sigma < sigma_far)
    moving, _ = _short(plan, pos2, np.array([[2.0, 0.0], [0.0, 0.0]]))  # u0 at its slot but at 2 m/s
    np.testing.assert_array_equal(moving, [1.0, 0.0])  # u1 sees u0 far off, u0 sees the parked u1 short


def test_among_obstacles_the_first_group_sees_the_second_short_and_not_the_other_way():
    """In a passage between obstacles one group must make way; the rule is the group index."""
    plan = _two_groups((200.0, 0.0), obstacles=[{"center_m": [-30.0, 12.0], "radius_m": 5.0}])
    pos2 = np.array([[-30.0, 0.0], [-18.0, 0.0]])  # u0 7 m from the obstacle's surface, both far from their goals
    short, _ = _short(plan, pos2, np.array([[3.0, 0.0], [-3.0, 0.0]]))
    assert short[0] > 0.5 and short[1] == 0.0
    open_air, _ = _short(plan, pos2 + [0.0, -40.0], np.array([[3.0, 0.0], [-3.0, 0.0]]))
    np.testing.assert_array_equal(open_air, [0.0, 0.0])  # in the open both keep the long range


@pytest.mark.parametrize(
    "family, seed, what",
    [
        ("beside", 815061437, "a follower stopped 14 m from a holding group, its slot on the far side of it"),
        ("gap", 1362374469, "followers cut off behind the wall crept along it at 0.3 m/s"),
        ("gap", 457365256, "two groups head-on in a gap one UAV wide stood off in front of it"),
        ("beside", 1110109511, "a jammed pair crept 7 cm into the safety distance"),
    ],
)
def test_a_hard_mission_of_the_1000_mission_sweep_now_holds_safely(family, seed, what):
    """Each ran to duration_s under the law of commit 1705323 (``what`` says why); each
    must hold, without a collision or an entry into the safety distance."""
    row = run_job(Job(family, 0, seed, "improved"))
    assert row["end_reason"] == "hold", (what, row["end_reason"], row["error"], row["sim_duration_s"])
    assert row["collisions"] == 0 and row["safety_breaches"] == 0, (what, row["worst_breach_m"])
