"""What the method must do on the paper's scenes and on randomised ones."""

from pathlib import Path

import pytest

from companion.mission_file import load_mission
from companion.offline import run_offline
from companion.sweep import plan_jobs, run_jobs
from formation.families import FAMILIES
from formation.metrics import summarise
from random_scenes import random_mission

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def _summary(mission, method=None):
    result = run_offline(mission, method)
    t = result.trajectory
    summary = summarise(
        result.plan, t.t_s, t.pos_m, t.vel_m_s, t.cmd_vel_m_s, scene=mission.scene, wall_s=result.wall_s
    )
    return result, summary


@pytest.fixture(scope="module")
def static_runs():
    mission = load_mission(MISSIONS / "static.yaml")
    return {m: _summary(mission, m)[1] for m in ("improved", "classic")}


@pytest.fixture(scope="module")
def dynamic_run():
    return _summary(load_mission(MISSIONS / "dynamic.yaml"))


def _assert_paper_bar(summary, mission):
    assert summary["collisions"] == 0
    assert summary["min_separation_m"] >= mission.safety_distance_m
    assert summary["leader_goal_error_m"] <= 1.0
    assert summary["final_speed_max_mps"] <= 0.2
    assert summary["formation_error_final_rms_m"] <= 0.5


def test_static_scene_meets_the_bar(static_runs):
    mission = load_mission(MISSIONS / "static.yaml")
    summary = static_runs["improved"]
    _assert_paper_bar(summary, mission)
    assert summary["min_obstacle_clearance_m"] >= mission.safety_distance_m
    assert summary["min_separation_other_group_m"] is None


def test_dynamic_scene_meets_the_bar(dynamic_run):
    result, summary = dynamic_run
    mission = load_mission(MISSIONS / "dynamic.yaml")
    _assert_paper_bar(summary, mission)
    assert summary["min_separation_other_group_m"] >= mission.safety_distance_m
    assert summary["min_separation_same_group_m"] >= mission.safety_distance_m
    assert result.end_reason == "hold"


def test_improved_apf_jitters_at_most_a_third_of_the_classic(static_runs):
    improved, classic = static_runs["improved"]["heading_jitter_rad_s"], static_runs["classic"]["heading_jitter_rad_s"]
    assert improved <= classic / 3.0, (improved, classic)


def test_static_obstacles_are_really_in_the_way():
    """The straight flight of the formation from its slots at the start would hit both obstacles."""
    import numpy as np

    mission = load_mission(MISSIONS / "static.yaml")
    group = mission.groups[0]
    leader = np.array(group.leader_vehicle.position_m)
    goal = np.array(group.goal_m)
    hits = set()
    for vehicle in group.vehicles:
        start, end = leader + vehicle.offset_m, goal + vehicle.offset_m
        for k, ob in enumerate(mission.obstacles):
            c = np.array(ob.center_m)
            u = (end - start) / np.linalg.norm(end - start)
            closest = start + np.clip((c - start) @ u, 0, np.linalg.norm(end - start)) * u
            if np.linalg.norm(c - closest) < ob.radius_m + mission.uav_radius_m:
                hits.add(k)
    assert hits == set(range(len(mission.obstacles))) and len(hits) >= 2


@pytest.mark.parametrize("seed", [0, 5, 7, 13, 15, 21])
def test_randomised_missions_stay_collision_free(seed):
    mission = random_mission(seed)
    assert 8 <= len(mission.vehicles) <= 16
    result, summary = _summary(mission)
    assert summary["collisions"] == 0
    assert summary["min_separation_m"] >= mission.safety_distance_m
    if mission.obstacles:
        assert summary["min_obstacle_clearance_m"] >= mission.safety_distance_m
    assert summary["leader_goal_error_m"] <= 1.0
    assert result.end_reason == "hold"


def test_swarm_scene_is_what_its_script_writes():
    import sys

    import yaml

    sys.path.insert(0, str(MISSIONS.parent / "tools"))
    from swarm_mission import mission as swarm_mission

    assert yaml.safe_load((MISSIONS / "swarm-100.yaml").read_text()) == swarm_mission()


def test_swarm_streams_cross_and_their_lanes_pass_obstacles():
    import numpy as np

    mission = load_mission(MISSIONS / "swarm-100.yaml")
    assert len(mission.groups) == 12 and len(mission.vehicles) == 96 and mission.start == "airborne"
    legs = [(np.array(g.leader_vehicle.position_m), np.array(g.goal_m)) for g in mission.groups]
    headings = {tuple(np.sign(goal - start).astype(int)) for start, goal in legs}
    assert headings == {(1, 0), (-1, 0), (0, 1), (0, -1)}  # four streams, pairwise crossing or opposed
    blocked = set()
    for start, goal in legs:
        u = (goal - start) / np.linalg.norm(goal - start)
        for k, ob in enumerate(mission.obstacles):
            c = np.array(ob.center_m)
            if np.linalg.norm(c - (start + ((c - start) @ u) * u)) < ob.radius_m:
                blocked.add(k)
    assert blocked == set(range(len(mission.obstacles))) == {0, 1, 2, 3}  # each stands on a leader's lane


def test_swarm_scene_holds_without_entering_the_safety_distance():
    """96 UAVs, 12 groups crossing past four obstacles: the run holds at the goals, no two
    UAVs come closer than the safety distance and none comes closer to an obstacle surface
    (the crossings are the hard part)."""
    mission = load_mission(MISSIONS / "swarm-100.yaml")
    result, summary = _summary(mission)
    assert result.end_reason == "hold" and summary["collisions"] == 0
    assert summary["min_separation_m"] >= mission.safety_distance_m
    assert summary["min_obstacle_clearance_m"] >= mission.safety_distance_m
    assert summary["leader_goal_error_m"] <= 1.0 and summary["formation_error_final_rms_m"] <= 0.5


SWEEP_SEED = 2027  # not a seed the law was developed on (those were 1-4); 2026 is the documented 1,000-mission sweep
SWEEP_COUNT = 2  # missions per family: 14 in all, about a minute on two workers


@pytest.fixture(scope="module")
def ci_sweep():
    jobs = plan_jobs(FAMILIES, SWEEP_COUNT, SWEEP_SEED, ["improved"])
    return run_jobs(jobs, workers=2)


def test_ci_sized_sweep_of_every_family_never_collides_nor_breaches_the_safety_distance(ci_sweep):
    """What docs/sweep.md records at 1,000 missions, asserted on 14: no collision and no
    entry into the safety distance (minus the 1 cm resolution of the reported positions,
    formation.metrics.safety_breaches) in any mission of any family."""
    bad = [
        (r["scene"], r["collisions"], r["safety_breaches"], r["worst_breach_m"])
        for r in ci_sweep
        if r["error"] is not None or r["collisions"] != 0 or r["safety_breaches"] != 0
    ]
    assert not bad, bad


def test_ci_sized_sweep_holds_or_names_why_not(ci_sweep):
    """Every mission holds, or ends 'duration' with exit code 1 (never an error), and all 14
    hold: at the 99.7 % of the 1,000-mission sweep (docs/sweep.md) 14 missions miss 0.04 on
    average, one miss happens for 1 seed in 25 (and two for 1 in 1,250); the seed is fixed,
    so the test cannot flicker, and a law that loses the hold rate fails it."""
    assert all(
        r["end_reason"] in ("hold", "duration") and r["exit_code"] == (0 if r["end_reason"] == "hold" else 1)
        for r in ci_sweep
    ), [(r["scene"], r["end_reason"], r["exit_code"], r["error"]) for r in ci_sweep]
    held = sum(r["end_reason"] == "hold" for r in ci_sweep)
    assert held == len(ci_sweep), [(r["scene"], r["end_reason"]) for r in ci_sweep]
