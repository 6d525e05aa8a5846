"""The control step: limits always hold, no NaN leaves it, the leader settles, the filter protects."""

import numpy as np
import pytest

from formation.control import control_step, initial_state
from formation.mission import parse_mission
from formation.plan import plan_from_mission
from formation.vehicle_model import step


def _mission(**over):
    data = {
        "scene": "t",
        "groups": [
            {
                "name": "g",
                "goal_m": [100, 0],
                "altitude_m": 10,
                "vehicles": [
                    {"name": "L", "role": "leader", "position_m": [0, 0]},
                    {"name": "a", "role": "follower", "position_m": [-20, 15], "offset_m": [-12, 0]},
                    {"name": "b", "role": "follower", "position_m": [-30, -15], "offset_m": [0, -12]},
                ],
            }
        ],
    }
    data.update(over)
    return parse_mission(data)


def _fly(mission, seconds, pos=None, vel=None, method=None):
    plan = plan_from_mission(mission, method)
    if pos is None:
        pos = np.array([[*v.position_m, 10.0] for v in mission.vehicles])
    if vel is None:
        vel = np.array([[*v.velocity_m_s, 0.0] for v in mission.vehicles])
    state = initial_state(vel)
    dt = mission.time_step_s
    cmds = []
    for _ in range(int(seconds / dt)):
        cmd, state = control_step(plan, pos, vel, state, dt)
        cmds.append(cmd)
        pos, vel = step(pos, vel, cmd.vel_m_s, cmd.acc_m_s2, dt, mission.limits)
    return plan, pos, vel, cmds


def test_speed_and_acceleration_limits_hold_every_tick():
    mission = _mission(
        limits={"max_speed_m_s": 4.0, "max_accel_m_s2": 1.5}, obstacles=[{"center_m": [50, 2], "radius_m": 6}]
    )
    _, _, _, cmds = _fly(mission, 60.0)
    vel = np.array([c.vel_m_s for c in cmds])
    acc = np.array([c.acc_m_s2 for c in cmds])
    assert np.linalg.norm(vel[:, :, :2], axis=-1).max() <= 4.0 + 1e-9
    assert np.linalg.norm(acc, axis=-1).max() <= 1.5 + 1e-9
    dv = np.linalg.norm(np.diff(vel, axis=0), axis=-1).max() / mission.time_step_s
    assert dv <= 1.5 + 1e-6


def test_leader_settles_at_goal_and_followers_in_formation():
    mission = _mission()
    plan, pos, vel, _ = _fly(mission, 120.0)
    assert np.linalg.norm(pos[0, :2] - [100, 0]) < 0.05
    slots = pos[0, :2] + plan.offsets_m
    assert np.linalg.norm(pos[1:, :2] - slots[1:], axis=1).max() < 0.2
    assert np.linalg.norm(vel, axis=1).max() < 0.05
    assert abs(pos[:, 2] - 10).max() < 0.05


def test_non_finite_input_never_leaves_as_a_setpoint():
    mission = _mission()
    plan = plan_from_mission(mission)
    pos = np.array([[0, 0, 10], [np.nan, 5, 10], [-30, -15, 10]], dtype=float)
    vel = np.zeros((3, 3))
    cmd, state = control_step(plan, pos, vel, initial_state(vel), 0.05)
    assert np.isfinite(cmd.vel_m_s).all() and np.isfinite(cmd.acc_m_s2).all()
    np.testing.assert_array_equal(cmd.vel_m_s[1], 0.0)  # unknown state: stop
    assert np.isfinite(state.cmd_vel_m_s).all()


def test_inactive_vehicle_is_braked_within_the_acceleration_limit():
    mission = _mission()
    plan = plan_from_mission(mission)
    pos = np.array([[0, 0, 10], [-20, 15, 10], [-30, -15, 10]], dtype=float)
    vel = np.array([[3, 0, 0], [6, 0, 0], [3, 0, 0]], dtype=float)
    state = initial_state(vel)
    speeds = []
    for _ in range(60):
        cmd, state = control_step(plan, pos, vel, state, 0.05, active=np.array([True, False, True]))
        speeds.append(np.linalg.norm(cmd.vel_m_s[1]))
    steps = -np.diff([6.0] + speeds)
    assert np.all(steps <= mission.limits.max_accel_m_s2 * 0.05 + 1e-9) and np.all(steps >= 0)
    assert speeds[-1] == 0.0 and cmd.valid.all()


def test_inactive_vehicles_are_told_to_stop_but_still_avoided():
    mission = _mission()
    plan = plan_from_mission(mission)
    # b sits stale right on a's path; a must not fly into it
    pos = np.array([[0, 0, 10], [-20, 0, 10], [-12, 0, 10]], dtype=float)
    vel = np.array([[0, 0, 0], [3, 0, 0], [0, 0, 0]], dtype=float)
    state = initial_state(vel)
    active = np.array([True, True, False])
    for _ in range(200):
        cmd, state = control_step(plan, pos, vel, state, 0.05, active=active)
        np.testing.assert_array_equal(cmd.vel_m_s[2], 0.0)
        pos, vel = step(pos, vel, cmd.vel_m_s, cmd.acc_m_s2, 0.05, mission.limits)
        pos[2], vel[2] = [-12, 0, 10], 0.0
        assert np.linalg.norm(pos[1, :2] - pos[2, :2]) > mission.safety_distance_m - 0.2


def test_head_on_pair_keeps_the_safety_distance():
    """Two groups of one flying straight at each other along the same line (the symmetric hard case)."""
    data = {
        "scene": "head-on",
        "groups": [
            {
                "name": "g1",
                "goal_m": [100, 0],
                "altitude_m": 10,
                "vehicles": [{"name": "a", "role": "leader", "position_m": [0, 0]}],
            },
            {
                "name": "g2",
                "goal_m": [0, 0],
                "altitude_m": 10,
                "vehicles": [{"name": "b", "role": "leader", "position_m": [100, 0]}],
            },
        ],
    }
    mission = parse_mission(data)
    plan = plan_from_mission(mission)
    pos = np.array([[0, 0, 10], [100, 0, 10]], dtype=float)
    vel = np.zeros((2, 3))
    state = initial_state(vel)
    closest = np.inf
    for _ in range(int(120 / 0.05)):
        cmd, state = control_step(plan, pos, vel, state, 0.05)
        pos, vel = step(pos, vel, cmd.vel_m_s, cmd.acc_m_s2, 0.05, mission.limits)
        closest = min(closest, np.linalg.norm(pos[0, :2] - pos[1, :2]))
    assert closest >= mission.safety_distance_m
    np.testing.assert_allclose(pos[:, :2], [[100, 0], [0, 0]], atol=0.5)  # and both got through


def _head_on(bias_m: float, pos_sigma_m: float) -> float:
    """Two vehicles flying at each other to goals 5.5 m apart, each reported ``bias_m`` behind
    itself along the line (so the pair looks that much farther apart, twice), each saying its
    position has standard deviation ``pos_sigma_m`` per axis: the true closest distance."""
    groups = [
        {"name": name, "goal_m": goal, "altitude_m": 10, "vehicles": [{"name": v, "role": "leader", "position_m": at}]}
        for name, goal, v, at in (("g1", [50, 0], "a", [0, 0]), ("g2", [55.5, 0], "b", [105.5, 0]))
    ]
    mission = parse_mission({"scene": "head-on", "groups": groups})
    plan = plan_from_mission(mission)
    pos, vel = np.array([[0, 0, 10], [105.5, 0, 10]], dtype=float), np.zeros((2, 3))
    bias = np.array([[-bias_m, 0, 0], [bias_m, 0, 0]])  # a is reported west of itself, b east
    state, closest = initial_state(vel), np.inf
    for _ in range(int(120 / 0.05)):
        cmd, state = control_step(plan, pos + bias, vel, state, 0.05, pos_sigma_m=np.full(2, pos_sigma_m))
        pos, vel = step(pos, vel, cmd.vel_m_s, cmd.acc_m_s2, 0.05, mission.limits)
        closest = min(closest, np.linalg.norm(pos[0, :2] - pos[1, :2]))
    return closest


def test_a_pair_whose_reports_err_keeps_the_safety_distance_in_the_truth_with_its_reported_sigma():
    """Each report 1 m off (2 sigma of 0.5 m), both making the pair look farther apart: kept
    apart by the reports alone, the truth settles 2 m inside the 5 m (at the goals, 5.5 m
    apart as reported); widened by 3 sigma per vehicle (hypot(1.5, 1.5) = 2.12 m), the truth
    keeps the 5 m, and the goals are given up for it."""
    assert _head_on(1.0, 0.0) < 5.0 - 1.0  # the case is hard: blind to the error, the truth comes 1.5 m inside
    assert _head_on(1.0, 0.5) >= 5.0


def test_a_position_sigma_that_is_negative_or_not_finite_is_refused():
    plan = plan_from_mission(_mission())
    for bad in ([0.1, -0.1, 0.0], [0.1, np.nan, 0.0], [0.1, 0.1]):
        with pytest.raises(ValueError, match="pos_sigma_m"):
            control_step(
                plan, np.zeros((3, 3)), np.zeros((3, 3)), initial_state(np.zeros((3, 3))), 0.05, None, np.array(bad)
            )


def test_shape_mismatch_is_a_clear_error():
    plan = plan_from_mission(_mission())
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        control_step(plan, np.zeros((2, 3)), np.zeros((2, 3)), initial_state(np.zeros((3, 3))), 0.05)


def _fly_track(mission, seconds, method=None):
    """_fly that also returns the (T, N, 3) positions of every tick."""
    plan = plan_from_mission(mission, method)
    pos = np.array([[*v.position_m, 10.0] for v in mission.vehicles])
    vel = np.array([[*v.velocity_m_s, 0.0] for v in mission.vehicles])
    state = initial_state(vel)
    track = []
    for _ in range(int(seconds / mission.time_step_s)):
        cmd, state = control_step(plan, pos, vel, state, mission.time_step_s)
        pos, vel = step(pos, vel, cmd.vel_m_s, cmd.acc_m_s2, mission.time_step_s, mission.limits)
        track.append(pos.copy())
    return plan, np.array(track), vel


@pytest.mark.parametrize("method", ["improved", "classic"])
def test_obstacle_on_the_line_is_passed_with_clearance_and_the_goal_reached(method):
    mission = _mission(obstacles=[{"center_m": [50, 0], "radius_m": 8}])
    plan, track, _ = _fly_track(mission, 120.0, method=method)
    clearance = np.linalg.norm(track[:, :, :2] - [50, 0], axis=-1) - 8.0
    assert clearance.min() >= mission.safety_distance_m - 0.01  # 1 cm: GLOBAL_POSITION_INT's resolution
    assert clearance[:, 0].min() < 15.0  # the obstacle was really in the leader's way (within the blend band)
    assert np.linalg.norm(track[-1, 0, :2] - [100, 0]) < 0.1


def test_more_obstacles_than_uavs_next_to_a_uav_is_no_crash():
    """Regression: the safety filter indexed UAV velocities with obstacle indices
    (IndexError as soon as a UAV came near an obstacle whose index >= N)."""
    obstacles = [{"center_m": [200 + 30 * k, 200], "radius_m": 2} for k in range(6)] + [
        {"center_m": [50, 0], "radius_m": 8}
    ]  # index 6 of 3 UAVs, on the path
    mission = _mission(obstacles=obstacles)
    plan, track, _ = _fly_track(mission, 40.0)
    clearance = np.linalg.norm(track[:, :, :2] - [50, 0], axis=-1) - 8.0
    assert clearance.min() < 10.0 and clearance.min() >= mission.safety_distance_m - 0.01


def _group(name, goal, members, **extra):
    return {
        "name": name,
        "goal_m": goal,
        "altitude_m": 10,
        "vehicles": [
            {"name": n, "role": "leader" if k == 0 else "follower", "position_m": p, "offset_m": o}
            for k, (n, p, o) in enumerate(members)
        ],
        **extra,
    }


def test_a_leader_whose_goal_is_beside_an_obstacle_arrives_and_stops():
    """Goals non-reachable with obstacles nearby: the repulsion must vanish at the goal."""
    mission = parse_mission(
        {
            "scene": "t",
            "obstacles": [{"center_m": [100, 7], "radius_m": 1}],
            "groups": [_group("g", [100, 0], [("L", [0, 0], [0, 0])])],
        }
    )
    plan, track, vel = _fly_track(mission, 90.0)
    assert np.linalg.norm(track[-1, 0, :2] - [100, 0]) < 0.05
    assert np.linalg.norm(vel[0]) < 0.05


@pytest.mark.parametrize("layout", ["hold 15 m from an obstacle", "parallel lanes 20 m apart", "slots 9 m apart"])
def test_a_formation_settles_next_to_obstacles_and_other_groups(layout):
    """The three layouts that ran to duration_s moving at 0.8-1.8 m/s under the old speed floor."""
    if layout == "hold 15 m from an obstacle":
        groups = [_group("g", [100, 0], [("L", [0, 0], [0, 0]), ("a", [-12, 0], [-12, 0])])]
        obstacles = [{"center_m": [100, 20], "radius_m": 5}]
    elif layout == "parallel lanes 20 m apart":
        groups = [
            _group("g1", [100, 0], [("L1", [0, 0], [0, 0]), ("a1", [-12, 0], [-12, 0])]),
            _group("g2", [100, 20], [("L2", [0, 20], [0, 0]), ("a2", [-12, 20], [-12, 0])]),
        ]
        obstacles = []
    else:
        groups = [_group("g", [100, 0], [("L", [0, 0], [0, 0]), ("a", [-9, 0], [-9, 0]), ("b", [0, -9], [0, -9])])]
        obstacles = []
    mission = parse_mission({"scene": "t", "obstacles": obstacles, "groups": groups})
    plan, track, vel = _fly_track(mission, 150.0)
    slots = track[-1, plan.leader_index, :2] + plan.offsets_m
    assert np.linalg.norm(track[-1, :, :2] - slots, axis=1).max() < 0.2
    assert np.linalg.norm(vel, axis=1).max() < 0.05  # settled: the ideal model's tail is exponential


def test_a_group_behind_a_wall_goes_round_it():
    """A wall of touching cylinders across the way: the potential field alone stalls in front
    of it (a local minimum); the route around the static obstacles takes the group past."""
    wall = [{"center_m": [50, y], "radius_m": 5} for y in range(-60, 61, 10)]
    groups = [_group("g", [100, 0], [("L", [0, 0], [0, 0]), ("a", [-12, 0], [-12, 0]), ("b", [0, -12], [0, -12])])]
    mission = parse_mission({"scene": "t", "obstacles": wall, "groups": groups, "duration_s": 300})
    plan, track, vel = _fly_track(mission, 200.0)
    centres = np.array([w["center_m"] for w in wall], dtype=float)
    clearance = np.linalg.norm(track[:, :, None, :2] - centres[None, None], axis=-1) - 5.0
    assert clearance.min() >= mission.safety_distance_m - 0.01
    assert np.linalg.norm(track[-1, 0, :2] - [100, 0]) < 0.5


def test_a_vehicle_never_heard_does_not_poison_its_group():
    mission = _mission()
    plan = plan_from_mission(mission)
    pos = np.array([[0, 0, 10], [np.nan, np.nan, np.nan], [-30, -15, 10]], dtype=float)
    vel = np.array([[0, 0, 0], [np.nan, np.nan, np.nan], [1, 0, 0]], dtype=float)
    state = initial_state(vel)
    for _ in range(5):
        cmd, state = control_step(plan, pos, vel, state, 0.05, active=np.array([True, False, True]))
        assert cmd.valid.all()
        np.testing.assert_array_equal(cmd.vel_m_s[1], 0.0)
        assert np.isfinite(cmd.vel_m_s).all() and np.abs(cmd.vel_m_s[2]).sum() > 0


def test_a_stale_follower_does_not_hold_the_others_back():
    mission = _mission(
        groups=[
            {
                "name": "g",
                "goal_m": [100, 0],
                "altitude_m": 10,
                "topology": "chain",
                "vehicles": [
                    {"name": "L", "role": "leader", "position_m": [0, 0]},
                    {"name": "a", "role": "follower", "position_m": [-12, 0], "offset_m": [-12, 0]},
                    {"name": "b", "role": "follower", "position_m": [-24, 0], "offset_m": [-24, 0]},
                ],
            }
        ]
    )
    plan = plan_from_mission(mission)
    pos = np.array([[0, 0, 10], [-12, 30, 10], [-24, 0, 10]], dtype=float)  # a is stuck far off
    vel = np.zeros((3, 3))
    state = initial_state(vel)
    active = np.array([True, False, True])
    for _ in range(int(90 / 0.05)):
        cmd, state = control_step(plan, pos, vel, state, 0.05, active=active)
        new_pos, vel = step(pos, vel, cmd.vel_m_s, cmd.acc_m_s2, 0.05, mission.limits)
        pos = np.where(active[:, None], new_pos, pos)
    # b was reachable only through a: it is pinned to the leader and keeps its slot
    np.testing.assert_allclose(pos[2, :2] - pos[0, :2], [-24, 0], atol=0.3)
    assert np.linalg.norm(pos[0, :2] - [100, 0]) < 0.5


def test_a_vehicle_faster_than_the_limit_is_commanded_within_it_at_once():
    mission = _mission(limits={"max_speed_m_s": 8.0})
    plan = plan_from_mission(mission)
    pos = np.array([[*v.position_m, 10.0] for v in mission.vehicles])
    vel = np.array([[12.0, 0, 0], [0, 11.0, 0], [0, 0, 0]])
    cmd, _ = control_step(plan, pos, vel, initial_state(vel), 0.05)
    assert np.linalg.norm(cmd.vel_m_s[:, :2], axis=1).max() <= 8.0 + 1e-9
    assert np.linalg.norm(cmd.acc_m_s2, axis=1).max() <= mission.limits.max_accel_m_s2 + 1e-9


@pytest.mark.parametrize("dt", [0.0, -0.05, float("nan")])
def test_a_non_positive_period_is_refused(dt):
    plan = plan_from_mission(_mission())
    with pytest.raises(ValueError, match="dt_s must be > 0"):
        control_step(plan, np.zeros((3, 3)), np.zeros((3, 3)), initial_state(np.zeros((3, 3))), dt)


def test_a_follower_turned_round_a_wall_keeps_its_consensus_speed():
    """A follower beside an obstacle whose slot is behind it is turned onto its route by about
    75 degrees. The consensus state must keep the unturned velocity: fed back, the turn
    compounded every tick and the follower was commanded 0.21 m/s instead of 3.2 m/s (it
    crept along walls until duration_s in the gap family)."""
    mission = parse_mission(
        {
            "scene": "t",
            "obstacles": [{"center_m": [0, 0], "radius_m": 8}],
            "groups": [
                {
                    "name": "g",
                    "goal_m": [0, 30],
                    "altitude_m": 10,
                    "vehicles": [
                        {"name": "L", "role": "leader", "position_m": [0, 30]},
                        {"name": "a", "role": "follower", "position_m": [0, -14], "offset_m": [0, -12]},
                    ],
                }
            ],
        }
    )
    plan = plan_from_mission(mission)
    pos = np.array([[0, 30, 10.0], [0, -14, 10.0]])  # held where they are
    vel = np.zeros((2, 3))
    state = initial_state(vel)
    for _ in range(400):  # 20 s: 30 time constants 1 / (b phi) of the velocity state
        cmd, state = control_step(plan, pos, vel, state, mission.time_step_s)
    error_m = np.linalg.norm(pos[1, :2] - (pos[0, :2] + plan.offsets_m[1]))
    steady = mission.consensus.omega / mission.consensus.phi * error_m  # v' = -(omega e + phi v) at rest
    # the route's first leg is tangent to the grown obstacle, so nothing but the turn acts on the speed
    assert np.linalg.norm(cmd.vel_m_s[1, :2]) == pytest.approx(steady, rel=0.02)
    assert np.linalg.norm(state.ref_vel_m_s[1]) == pytest.approx(steady, rel=0.02)


@pytest.mark.parametrize("cols", [2, 3, 7])
def test_row_norm_gives_the_bits_of_numpys_norm(cols):
    from formation.vehicle_model import row_norm

    rng = np.random.default_rng(cols)
    vec = rng.normal(size=(50, cols)) * 10.0 ** rng.integers(-8, 8, size=(50, 1))
    for v in (vec, np.asfortranarray(vec), vec[::-2, ::-1]):  # C, Fortran and strided, reversed
        assert np.array_equal(row_norm(v), np.linalg.norm(v, axis=-1))
