"""Analytic tests of formation.metrics: every summary key on hand-made trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation import metrics
from formation.mission import Group, Mission, Obstacle, Vehicle
from formation.plan import plan_from_mission


def _plan(groups, obstacles=(), uav_radius_m=0.5):
    """A plan from a compact description: groups = [[(name, role, offset), ...], ...].

    Built from the mission dataclasses directly, not parsed: these are hand-made
    trajectories, and their slots need not be a formation that validation would accept."""
    mission = Mission(
        scene="test",
        uav_radius_m=uav_radius_m,
        obstacles=tuple(Obstacle(tuple(c), r) for c, r in obstacles),
        groups=tuple(
            Group(
                name=f"g{k}",
                goal_m=(100.0 * (k + 1), 0.0),
                altitude_m=10,
                vehicles=tuple(
                    Vehicle(name=n, role=role, position_m=(0.0, 0.0), offset_m=tuple(off)) for n, role, off in members
                ),
            )
            for k, members in enumerate(groups)
        ),
    )
    return plan_from_mission(mission)


def _series(pos):
    """t (T,) at 1 s steps and zero velocities/commands for positions (T, N, 3)."""
    pos = np.asarray(pos, dtype=float)
    t = np.arange(pos.shape[0], dtype=float)
    return t, pos, np.zeros_like(pos), np.zeros_like(pos)


def _summary(plan, pos, **kwargs):
    t, pos, vel, cmd = _series(pos)
    return metrics.summarise(plan, t, pos, vel, cmd, scene="test", wall_s=1.25, **kwargs)


PAIR = [[("a", "leader", (0, 0)), ("b", "follower", (0, -3))]]


def test_closest_approach_of_two_uavs_is_found_in_3d():
    # a flies along x at y = 0, z = 10; b hovers at (0, 3, 14): closest 5 m at t = 10 s
    t = np.arange(21.0)
    a = np.column_stack([t - 10.0, np.zeros_like(t), np.full_like(t, 10.0)])
    b = np.tile([0.0, 3.0, 14.0], (len(t), 1))
    s = _summary(_plan(PAIR), np.stack([a, b], axis=1))
    assert s["min_separation_m"] == pytest.approx(5.0)
    assert s["min_separation_same_group_m"] == pytest.approx(5.0)
    assert s["min_separation_other_group_m"] is None
    assert s["collisions"] == 0
    series = metrics.pair_distance_series(np.stack([a, b], axis=1))
    assert series.shape == (21, 1)
    assert np.argmin(series[:, 0]) == 10


def test_same_and_other_group_minima_are_kept_apart():
    plan = _plan([[("a", "leader", (0, 0)), ("b", "follower", (0, -3))], [("c", "leader", (0, 0))]])
    pos = np.array([[[0, 0, 0], [0, 3, 0], [7, 0, 0]], [[0, 0, 0], [0, 4, 0], [6, 0, 0]]], dtype=float)
    s = _summary(plan, pos)
    assert s["min_separation_same_group_m"] == pytest.approx(3.0)
    assert s["min_separation_other_group_m"] == pytest.approx(6.0)  # a-c at t = 1
    assert s["min_separation_m"] == pytest.approx(3.0)
    same, other = metrics.min_separation_series(pos, plan.group_index)
    np.testing.assert_allclose(same, [3.0, 4.0])
    np.testing.assert_allclose(other, [7.0, 6.0])


def test_collision_events_count_entries_not_samples():
    # distance between a and b over time: far, close, close, far, close, far -> 2 events
    gaps = [5.0, 0.5, 0.2, 3.0, 0.9, 4.0]
    pos = np.array([[[0, 0, 0], [g, 0, 0]] for g in gaps])
    s = _summary(_plan(PAIR), pos)
    assert s["collisions"] == 2
    assert [e["time_s"] for e in s["collision_events"]] == [1.0, 4.0]
    assert s["collision_events"][0] == {"time_s": 1.0, "kind": "uav", "vehicle": "a", "other": "b"}


def test_a_run_that_starts_in_collision_counts_one_event():
    pos = np.array([[[0, 0, 0], [g, 0, 0]] for g in (0.5, 0.5, 0.7, 3.0)])
    assert _summary(_plan(PAIR), pos)["collisions"] == 1


def test_obstacle_collision_event_and_clearance():
    # a single UAV crosses a cylinder of radius 2 at the origin along x: clearance |x| - 2
    plan = _plan([[("a", "leader", (0, 0))]], obstacles=[((0.0, 0.0), 2.0)], uav_radius_m=0.5)
    xs = np.array([-6.0, -3.0, -2.4, -1.0, 0.0, 1.0, 3.0, 6.0, 2.2, 6.0])
    pos = np.column_stack([xs, np.zeros_like(xs), np.full_like(xs, 50.0)])[:, None, :]
    s = _summary(plan, pos)
    assert s["min_obstacle_clearance_m"] == pytest.approx(-2.0)  # centre inside, height ignored
    assert s["collisions"] == 2  # entered at x = -1 (not at -2.4: clearance 0.4 < r_u), left, entered at 2.2
    # -2.4 has clearance 0.4 < 0.5 -> the first entry is at t = 2
    assert [e["time_s"] for e in s["collision_events"]] == [2.0, 8.0]
    assert s["collision_events"][0]["other"] == "obstacle[0]"
    assert s["min_separation_m"] is None and s["min_separation_same_group_m"] is None


def test_count_events_chains_across_chunks():
    cond = np.array([[0, 1], [1, 1], [1, 0], [0, 1]], dtype=bool)
    whole, _ = metrics.count_events(cond)
    first, last = metrics.count_events(cond[:2])
    second, _ = metrics.count_events(cond[2:], last)
    np.testing.assert_array_equal(whole, np.vstack([first, second]))
    assert whole.sum() == 3


def test_chunked_reductions_equal_unchunked(monkeypatch):
    rng = np.random.default_rng(3)
    groups = [
        [("l0", "leader", (0, 0))] + [(f"f0_{k}", "follower", (k + 1.0, 0)) for k in range(5)],
        [("l1", "leader", (0, 0))] + [(f"f1_{k}", "follower", (0, k + 1.0)) for k in range(4)],
    ]
    plan = _plan(groups, obstacles=[((5.0, 5.0), 1.0), ((-5.0, 0.0), 2.0)])
    pos = rng.normal(scale=6.0, size=(60, plan.n, 3))
    t, pos, vel, cmd = _series(pos)
    cmd = rng.normal(size=pos.shape)
    whole = metrics.summarise(plan, t, pos, vel, cmd, scene="x")
    monkeypatch.setattr(metrics, "_CHUNK_ELEMENTS", 7)  # a few samples per chunk
    chunked = metrics.summarise(plan, t, pos, vel, cmd, scene="x")
    assert chunked == whole
    assert whole["collisions"] > 0  # the random cloud does collide: the comparison covers events


def test_formation_error_final_and_time_to_formation():
    # follower offset (-12, 0) from the leader; its error falls 5, 3, 0.5, 2, 0.8, 0.6, 0.3
    plan = _plan([[("l", "leader", (0, 0)), ("f", "follower", (-12, 0))]])
    errors = [5.0, 3.0, 0.5, 2.0, 0.8, 0.6, 0.3]
    pos = np.array([[[k, 0, 0], [k - 12 + 0.6 * e, 0.8 * e, 0]] for k, e in enumerate(errors)], dtype=float)
    s = _summary(plan, pos)
    assert s["formation_error_final_rms_m"] == pytest.approx(0.3)
    assert s["time_to_formation_s"] == pytest.approx(4.0)  # below 1 m from t = 4 on (not t = 2)
    err = metrics.formation_error_series(pos, plan.leader_index, plan.offsets_m)
    np.testing.assert_allclose(err[:, 1], errors)
    np.testing.assert_allclose(err[:, 0], 0.0)
    assert _summary(plan, pos, formation_threshold_m=0.4)["time_to_formation_s"] == pytest.approx(6.0)
    assert _summary(plan, pos, formation_threshold_m=0.2)["time_to_formation_s"] is None


def test_formation_rms_is_over_followers_of_all_groups():
    plan = _plan(
        [[("l0", "leader", (0, 0)), ("a", "follower", (1, 0))], [("l1", "leader", (0, 0)), ("b", "follower", (0, 1))]]
    )
    pos = np.array([[[0, 0, 0], [1, 3, 0], [50, 50, 0], [50, 51 + 4, 0]]], dtype=float)  # errors 3 and 4
    assert _summary(plan, pos)["formation_error_final_rms_m"] == pytest.approx(math.sqrt((9 + 16) / 2))


def test_no_followers_gives_none_formation_metrics():
    s = _summary(_plan([[("a", "leader", (0, 0))]]), np.zeros((3, 1, 3)))
    assert s["formation_error_final_rms_m"] is None
    assert s["time_to_formation_s"] is None
    assert s["min_obstacle_clearance_m"] is None
    assert s["collisions"] == 0


def test_heading_jitter_of_a_known_heading_sequence():
    # 2 m/s, heading +0.1 rad every 0.5 s across the +-pi wrap: 0.2 rad/s everywhere
    t = np.arange(0.0, 20.0, 0.5)
    heading = 3.0 + 0.1 * np.arange(len(t))
    cmd = np.zeros((len(t), 2, 3))
    cmd[:, 0, 0], cmd[:, 0, 1] = 2 * np.cos(heading), 2 * np.sin(heading)
    cmd[:, 1, 0] = 1.0  # a second vehicle flying straight east: rate 0
    assert metrics.heading_jitter(t, cmd) == pytest.approx(0.1)  # mean of 0.2 and 0
    assert metrics.heading_jitter(t, cmd[:, :1]) == pytest.approx(0.2)


def test_heading_jitter_ignores_slow_commands():
    t = np.arange(6.0)
    headings = [0.0, 0.1, 2.5, -2.0, 0.3, 0.4]
    speeds = [1.0, 1.0, 0.3, 0.4, 1.0, 1.0]  # the jumps happen while slow
    cmd = np.array([[[s * math.cos(h), s * math.sin(h), 5.0]] for h, s in zip(headings, speeds)])
    assert metrics.heading_jitter(t, cmd) == pytest.approx(0.1)
    rate = metrics.heading_rate_series(t, cmd)
    assert np.isnan(rate[1:4, 0]).all()
    assert metrics.heading_jitter(t, cmd * 0.1) is None  # never fast: no samples


def test_summary_keys_goal_error_speed_and_durations():
    plan = _plan([[("l0", "leader", (0, 0))], [("l1", "leader", (0, 0))]])  # goals (100, 0), (200, 0)
    t = np.array([2.0, 3.0, 5.5])
    pos = np.zeros((3, 2, 3))
    pos[-1, 0] = [100.0, 0.5, 10.0]
    pos[-1, 1] = [197.0, 4.0, 10.0]
    vel = np.zeros_like(pos)
    vel[-1, 1] = [0.0, 0.1, 0.2]
    s = metrics.summarise(plan, t, pos, vel, np.zeros_like(pos), scene="test", wall_s=0.5)
    assert s["leader_goal_error_m"] == pytest.approx(5.0)
    assert s["final_speed_max_mps"] == pytest.approx(math.hypot(0.1, 0.2))
    assert s["sim_duration_s"] == pytest.approx(3.5)
    assert s["wall_s"] == 0.5 and s["scene"] == "test" and s["uavs"] == 2
    assert s["min_separation_same_group_m"] is None
    assert tuple(s) == metrics.SUMMARY_KEYS


def test_shape_errors_are_reported():
    plan = _plan(PAIR)
    t = np.arange(3.0)
    with pytest.raises(ValueError, match="T = 3"):
        metrics.summarise(plan, t, np.zeros((4, 2, 3)), np.zeros((4, 2, 3)), np.zeros((4, 2, 3)), scene="x")
    with pytest.raises(ValueError, match="expected 2 vehicles"):
        metrics.summarise(plan, t, np.zeros((3, 3, 3)), np.zeros((3, 3, 3)), np.zeros((3, 3, 3)), scene="x")


def test_large_swarm_stays_cheap():
    # 200 UAVs on a 10 m grid, drifting: the chunked pass agrees with a direct check
    n, n_t = 200, 400
    grid = np.array([[10.0 * (k % 20), 10.0 * (k // 20), 10.0] for k in range(n)])
    drift = np.linspace(0, 1, n_t)[:, None, None] * np.where(np.arange(n) == 1, -7.0, 0.0)[None, :, None] * [1, 0, 0]
    pos = grid[None] + drift
    plan = _plan([[("l", "leader", (0, 0))] + [(f"f{k}", "follower", (0, 0)) for k in range(1, n)]])
    s = _summary(plan, pos)
    assert s["min_separation_m"] == pytest.approx(3.0)  # vehicle 1 ends 3 m from vehicle 0
    assert s["collisions"] == 0


def test_released_vehicles_are_reported_apart_and_leave_the_formation_metrics():
    """A lost follower 100 m from its slot, and one at its slot: the RMS is the one still
    flown; the lost one still counts in collisions (it is still there)."""
    plan = _plan([[("l", "leader", (0, 0)), ("f1", "follower", (-10, 0)), ("f2", "follower", (10, 0))]])
    pos = np.array(
        [[[0.0, 0, 10], [-10.0, 0, 10], [10.0, 100.0, 10]], [[0.0, 0, 10], [-10.3, 0.4, 10], [0.2, 0.0, 10]]]
    )  # f2 drifts into the leader
    all_in = _summary(plan, pos)
    out = _summary(plan, pos, released=("f2",))
    assert set(out) == set(all_in)  # the same keys, offline or live
    assert all_in["released"] == {}
    assert out["formation_error_final_rms_m"] == pytest.approx(0.5)
    assert out["released"] == {
        "f2": {"formation_error_final_m": pytest.approx(math.hypot(9.8, 0.0)), "final_speed_mps": 0.0}
    }
    assert out["collisions"] == all_in["collisions"] == 1  # l and f2 0.2 m apart
    with pytest.raises(ValueError, match="released: unknown vehicle"):
        _summary(plan, pos, released=("nobody",))


# ---------------------------------------------------------------- the safety verdict


def test_safety_verdict_names_each_breach_in_each_set_of_figures():
    safe = {"collisions": 0, "min_separation_m": 5.0, "min_obstacle_clearance_m": 5.2}
    assert metrics.safety_verdict(safe, 5.0) is None  # at the safety distance: no breach
    assert metrics.safety_verdict({**safe, "min_separation_m": 4.995}, 5.0) is None  # within GPI's 1 cm
    line = metrics.safety_verdict(
        {**safe, "min_separation_m": 4.98, "sim_collisions": 1, "sim_min_separation_m": 0.59, "truth": None}, 5.0
    )
    assert line == (
        "unsafe (safety distance 5 m): reported: closest pair 4.98 m; simulator truth: 1 collision, closest pair 0.59 m"
    )
    truth = {"collisions": 0, "min_separation_m": 6.0, "min_obstacle_clearance_m": 4.2}
    assert metrics.safety_verdict({**safe, "truth": truth}, 5.0) == (
        "unsafe (safety distance 5 m): truth: closest obstacle 4.20 m"
    )
    assert metrics.safety_verdict({"collisions": 2, "min_separation_m": None}, 5.0) == (
        "unsafe (safety distance 5 m): reported: 2 collisions"
    )


def test_a_live_runs_heard_figures_stand_in_for_its_reported_ones():
    """A run that lost a vehicle: its reported figures hold the last position heard, which it has left."""
    summary = {"collisions": 0, "min_separation_m": 3.37, "heard": {"min_separation_m": 7.1}}
    assert metrics.safety_verdict(summary, 5.0) is None
    summary["heard"]["min_obstacle_clearance_m"] = 4.0
    assert metrics.safety_verdict(summary, 5.0) == "unsafe (safety distance 5 m): heard: closest obstacle 4.00 m"
