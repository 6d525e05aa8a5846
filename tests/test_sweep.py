"""`companion sweep`: the mission families, the jobs and their rows, the files, the backends.

The missions flown here are capped at a few tens of simulated seconds (--max-duration-s):
the machinery is under test, not the control law (its quality bar is in test_scenes.py).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from companion import cli, sweep_report
from companion.mission_file import load_mission
from companion.sweep import (
    COLUMNS,
    EXIT_ERROR,
    EXIT_INVALID,
    Job,
    Progress,
    mission_data,
    mission_seed,
    plan_jobs,
    run_job,
    run_jobs,
)
from formation import families, metrics
from formation.families import FAMILIES, MARGIN_M, SAFETY_M, approach_distance, generate, lateral_width, shape_offsets
from formation.feasibility import feasibility_problems
from formation.mission import parse_mission
from formation.plan import plan_from_mission

DOCS = Path(__file__).resolve().parents[1] / "docs" / "sweep.md"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SEEDS = range(12)
CAP_S = 20.0  # simulated seconds per mission in the sweeps below: enough for every code path


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


def _without_wall(rows):
    return [{k: v for k, v in row.items() if k != "wall_s"} for row in rows]


def _final_slots(group) -> np.ndarray:
    return np.array(group["goal_m"]) + np.array([v["offset_m"] for v in group["vehicles"]])


def _surface_clearance(points, obstacles) -> np.ndarray:
    centre = np.array([o["center_m"] for o in obstacles]).reshape(-1, 2)
    radius = np.array([o["radius_m"] for o in obstacles])
    return np.linalg.norm(np.asarray(points)[:, None] - centre[None], axis=-1) - radius


# ---------------------------------------------------------------- the families


@pytest.mark.parametrize("family", FAMILIES)
def test_a_family_is_a_pure_function_of_its_seed(family):
    assert generate(family, 3) == generate(family, 3)
    assert generate(family, 3) != generate(family, 4)
    assert generate(family, 3)["scene"] == f"{family}-3"


@pytest.mark.parametrize("family", FAMILIES)
def test_every_generated_mission_parses_and_keeps_the_rules_with_the_margin(family):
    for seed in SEEDS:
        data = generate(family, seed)
        mission = parse_mission(data)
        assert feasibility_problems(data, MARGIN_M) == []
        assert mission.safety_distance_m == SAFETY_M and mission.hold_s < mission.duration_s
        assert len({g.altitude_m for g in mission.groups}) == 1  # one height: the planar hard case
        if mission.start == "ground":
            assert all(v.velocity_m_s == (0.0, 0.0) for v in mission.vehicles)


def _plain(value) -> bool:
    if isinstance(value, dict):
        return all(isinstance(k, str) and _plain(v) for k, v in value.items())
    if isinstance(value, list):
        return all(_plain(v) for v in value)
    return type(value) in (str, int, float, bool)


@pytest.mark.parametrize("family", FAMILIES)
def test_missions_hold_plain_python_values_that_yaml_and_json_write(family):
    for seed in SEEDS:
        data = generate(family, seed)
        assert _plain(data), seed  # numpy scalars are neither safe YAML nor JSON
        assert yaml.safe_load(yaml.safe_dump(data)) == data


def test_both_start_modes_occur_in_every_family_but_random():
    for family in FAMILIES:
        modes = {generate(family, seed)["start"] for seed in SEEDS}
        assert modes == ({"airborne"} if family == "random" else {"airborne", "ground"}), family


def test_crossing_has_two_to_six_groups_of_two_to_five():
    counts = set()
    for seed in SEEDS:
        groups = generate("crossing", seed)["groups"]
        counts.add(len(groups))
        assert all(2 <= len(g["vehicles"]) <= 5 for g in groups)
    assert counts <= set(range(2, 7)) and len(counts) >= 3


def test_obstacle_fields_have_more_obstacles_than_uavs():
    for seed in SEEDS:
        data = generate("obstacle-field", seed)
        assert len(data["obstacles"]) > sum(len(g["vehicles"]) for g in data["groups"])


def test_gaps_are_narrower_than_the_formation_and_wide_enough_for_one_uav():
    for seed in SEEDS:
        data = generate("gap", seed)
        centre = np.array([o["center_m"] for o in data["obstacles"]])
        radius = np.array([o["radius_m"] for o in data["obstacles"]])
        wall = np.linalg.svd(centre - centre.mean(axis=0))[2][0]  # the wall's direction
        order = np.argsort(centre @ wall)
        c, r = centre[order], radius[order]
        gaps = np.linalg.norm(np.diff(c, axis=0), axis=1) - r[1:] - r[:-1]  # between neighbours on the wall
        heading = math.atan2(wall[0], -wall[1])  # the group flies across the wall
        offsets = np.array([v["offset_m"] for v in data["groups"][0]["vehicles"]])
        openings = gaps[gaps > 1e-3]
        assert 1 <= openings.size <= 2, seed  # elsewhere the cylinders touch
        assert np.all(openings >= 2 * (SAFETY_M + MARGIN_M) - 1e-3), seed
        assert np.all(openings < lateral_width(offsets, heading)), seed


def test_beside_puts_hold_points_just_beyond_the_safety_distance_of_obstacles_and_groups():
    for seed in SEEDS:
        data = generate("beside", seed)
        slots = [_final_slots(g) for g in data["groups"]]
        to_obstacles = _surface_clearance(np.concatenate(slots), data["obstacles"]).min()
        to_groups = min(
            np.linalg.norm(a[:, None] - b[None], axis=-1).min() for i, a in enumerate(slots) for b in slots[i + 1 :]
        )
        for closest in (to_obstacles, to_groups):
            assert SAFETY_M + MARGIN_M - 1e-3 <= closest <= SAFETY_M + 2.5 + 1e-3, seed


def test_tight_formations_are_spaced_two_to_two_and_a_half_safety_distances():
    for seed in SEEDS:
        for group in generate("tight", seed)["groups"]:
            offsets = np.array([v["offset_m"] for v in group["vehicles"]])
            d = np.linalg.norm(offsets[:, None] - offsets[None], axis=-1)
            closest = d[np.triu_indices(len(offsets), 1)].min()
            assert 2.02 * SAFETY_M - 1e-2 <= closest <= 2.4 * SAFETY_M + 1e-2


def test_large_missions_span_four_to_sixty_four_uavs():
    sizes = [sum(len(g["vehicles"]) for g in generate("large", seed)["groups"]) for seed in range(30)]
    assert 4 <= min(sizes) <= 12 and 50 <= max(sizes) <= 64


@pytest.mark.parametrize("shape", families.SHAPES)
def test_formation_shapes_put_the_leader_first_and_neighbours_one_spacing_apart(shape):
    for size in (2, 5, 9, 16):
        offsets = shape_offsets(shape, size, 12.0, heading_rad=0.7)
        np.testing.assert_allclose(offsets[0], [0.0, 0.0])
        d = np.linalg.norm(offsets[:, None] - offsets[None], axis=-1)
        assert d[np.triu_indices(size, 1)].min() == pytest.approx(12.0)


def test_approach_distance_touches_the_reach_of_the_nearest_point():
    points = np.array([[0.0, 0.0], [10.0, 3.0], [-4.0, 8.0]])
    direction = np.array([0.6, 0.8])
    t = approach_distance(points, direction, 7.0)
    assert np.linalg.norm(points - t * direction, axis=1).min() == pytest.approx(7.0)


def test_feasibility_names_every_broken_rule():
    leader = {"name": "l", "role": "leader", "position_m": [0, 0]}
    data = {
        "safety_distance_m": 5.0,
        "obstacles": [{"center_m": [100, 0], "radius_m": 5}],
        "groups": [
            {
                "name": "a",
                "goal_m": [92, 0],
                "vehicles": [leader, {"name": "f", "role": "follower", "position_m": [3, 0], "offset_m": [4, 0]}],
            },
            {"name": "b", "goal_m": [92, 5], "vehicles": [{"name": "m", "role": "leader", "position_m": [0, 50]}]},
        ],
    }
    problems = feasibility_problems(data, margin_m=0.5)
    assert any(p.startswith("groups[0].vehicles[1].offset_m: slot 4.00 m") for p in problems)  # (a)
    assert any(p.startswith("groups[0].goal_m:") and "obstacles[0]" in p for p in problems)  # (b)
    assert any(p.startswith("groups[0].vehicles[1].position_m: 3.00 m") for p in problems)  # (c)
    assert any(p.startswith("groups[1].goal_m: a final slot is") for p in problems)  # (d)
    data["groups"][0]["vehicles"][1].update(position_m=[-20, 0], offset_m=[-12, 0])
    data["groups"][0]["goal_m"], data["groups"][1]["goal_m"] = [40, 0], [40, 30]
    assert feasibility_problems(data, margin_m=0.5) == []


def test_a_family_that_finds_no_valid_mission_says_so(monkeypatch):
    monkeypatch.setitem(FAMILIES, "never", lambda rng: None)
    with pytest.raises(families.FamilyError, match="family never, seed 1: no valid mission in 200 draws"):
        generate("never", 1)
    with pytest.raises(families.FamilyError, match="unknown family 'nope'"):
        generate("nope", 1)


# ---------------------------------------------------------------- jobs and rows


def test_mission_seeds_depend_on_sweep_seed_family_and_index_only():
    assert mission_seed(7, "gap", 2) == mission_seed(7, "gap", 2)
    seeds = {mission_seed(s, f, k) for s in (0, 1) for f in FAMILIES for k in range(5)}
    assert len(seeds) == 2 * len(FAMILIES) * 5
    jobs = plan_jobs(["gap", "tight"], 2, 7, ["improved", "classic"])
    assert [(j.family, j.index, j.method) for j in jobs] == [
        ("gap", 0, "improved"),
        ("gap", 0, "classic"),
        ("gap", 1, "improved"),
        ("gap", 1, "classic"),
        ("tight", 0, "improved"),
        ("tight", 0, "classic"),
        ("tight", 1, "improved"),
        ("tight", 1, "classic"),
    ]
    assert jobs[2].seed == mission_seed(7, "gap", 1)


def test_an_invalid_generated_mission_is_an_error_row(monkeypatch):
    def broken(rng):
        data = generate("crossing", 0)
        data["obstacles"] = [{"center_m": [500.0, 500.0], "radius_m": -1.0}]
        return data

    monkeypatch.setitem(FAMILIES, "broken", broken)
    row = run_job(Job("broken", 0, 5, "improved"))
    assert row["end_reason"] == "error" and row["exit_code"] == EXIT_INVALID
    assert row["error"] == "invalid mission: obstacles[0].radius_m: must be > 0, got -1.0"
    assert set(row) == set(COLUMNS) and row["wall_s"] >= 0


def test_an_exception_while_flying_is_an_error_row_and_the_sweep_goes_on(monkeypatch):
    import companion.offline

    real = companion.offline.run_offline

    def flaky(mission, method=None, **kwargs):
        if method == "classic":
            raise RuntimeError("boom\nsecond line")
        return real(mission, method, **kwargs)

    monkeypatch.setattr(companion.offline, "run_offline", flaky)
    jobs = plan_jobs(["crossing"], 1, 0, ["improved", "classic"], max_duration_s=2.0)
    good, bad = run_jobs(jobs, workers=1)
    assert good["end_reason"] == "duration" and good["error"] is None
    assert bad["end_reason"] == "error" and bad["exit_code"] == EXIT_ERROR
    assert bad["error"].startswith("RuntimeError: boom (tests/test_sweep.py:") and "in flaky" in bad["error"]
    assert bad["uavs"] == good["uavs"] and bad["collisions"] is None


# ---------------------------------------------------------------- the command and its files


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "out"
    argv = [
        "sweep",
        "--families",
        "crossing,beside",
        "--count",
        "1",
        "--seed",
        "3",
        "--apf",
        "improved,classic",
        "--workers",
        "2",
        "--max-duration-s",
        str(CAP_S),
        "--keep-missions",
        "--out",
        str(out),
    ]
    code, stdout, stderr = _main(argv)
    rows = json.loads((out / "results.json").read_text())["rows"]
    return {"out": out, "code": code, "stdout": stdout, "stderr": stderr, "rows": rows}


def test_sweep_writes_csv_json_summary_histograms_and_missions(swept):
    out, rows = swept["out"], swept["rows"]
    assert swept["code"] == 0, swept["stderr"]
    assert [(r["family"], r["method"]) for r in rows] == [
        ("crossing", "improved"),
        ("crossing", "classic"),
        ("beside", "improved"),
        ("beside", "classic"),
    ]
    with open(out / "results.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames) == COLUMNS
        table = list(reader)
    for row, line in zip(rows, table):
        assert line == {k: "" if row[k] is None else str(row[k]) for k in COLUMNS}
        assert row["end_reason"] in ("hold", "duration") and row["sim_duration_s"] <= CAP_S
        assert row["uavs"] >= 4 and row["error"] is None and row["collisions"] >= 0
    meta = json.loads((out / "results.json").read_text())["sweep"]
    assert meta["jobs"] == 4 and meta["workers"] == 2 and meta["seed"] == 3 and meta["wall_s"] > 0
    summary = (out / "summary.md").read_text()
    assert swept["stdout"] == summary
    for family in ("crossing", "beside"):
        for method in ("improved", "classic"):
            assert f"| {family} | {method} | 1 |" in summary
    for name in (sweep_report.HIST_SEPARATION, sweep_report.HIST_TIME_TO_GOAL):
        assert (out / name).read_bytes()[:8] == PNG_MAGIC
    assert "sweep: 4/4 (100 %)" in swept["stderr"]


def test_kept_missions_reproduce_the_rows_through_companion_offline(swept, tmp_path):
    out, row = swept["out"], swept["rows"][2]
    path = out / "missions" / f"{row['family']}-{row['seed']}.yaml"
    assert sorted(p.name for p in (out / "missions").iterdir()) == sorted(
        {f"{r['family']}-{r['seed']}.yaml" for r in swept["rows"]}
    )
    expected = generate(row["family"], row["seed"])
    assert yaml.safe_load(path.read_text())["groups"] == expected["groups"]
    assert load_mission(path).duration_s == CAP_S
    code, stdout, stderr = _main(["--mission", str(path), "--offline", "--no-figures", "--out", str(tmp_path / "r")])
    summary = json.loads(stdout)
    assert code == row["exit_code"] == summary["exit_code"], stderr  # a run that did not hold exits 1 offline too
    assert summary["end_reason"] == row["end_reason"]
    assert round(summary["min_separation_m"], 4) == row["min_separation_m"]


def test_parallel_and_serial_sweeps_give_identical_rows(swept):
    jobs = plan_jobs(["crossing", "beside"], 1, 3, ["improved", "classic"], max_duration_s=CAP_S)
    assert _without_wall(run_jobs(jobs, workers=1)) == _without_wall(swept["rows"])


def test_ray_runs_give_the_rows_of_the_local_run(swept):
    pytest.importorskip("ray")
    jobs = plan_jobs(["crossing", "beside"], 1, 3, ["improved", "classic"], max_duration_s=CAP_S)
    assert _without_wall(run_jobs(jobs, workers=2, ray_address="local")) == _without_wall(swept["rows"])


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--families", "crossing,nope"], "--families: unknown family 'nope' (known: crossing,"),
        (["--apf", "improved,bogus"], "--apf bogus: apf method 'bogus': expected one of improved, classic, paper"),
        (["--count", "0"], "--count: must be >= 1, got 0"),
        (["--workers", "0"], "--workers: must be >= 1, got 0"),
        (["--families", "gap,gap"], "--families: 'gap,gap' names one twice"),
        (["--uncertainty-sigmas", "-1"], "--uncertainty-sigmas: must be >= 0, got -1.0"),
    ],
)
def test_bad_sweep_options_are_one_line_and_exit_2(argv, needle, tmp_path):
    code, stdout, stderr = _main(["sweep", "--out", str(tmp_path / "o"), *argv])
    lines = stderr.strip().splitlines()
    assert code == 2 and stdout == ""
    assert len(lines) == 1 and lines[0].startswith("companion: error: ") and needle in lines[0]
    assert not (tmp_path / "o").exists()


def test_a_sweeps_uncertainty_sigmas_replaces_every_missions_own():
    data = mission_data("beside", 7, uncertainty_sigmas=0.0)
    assert data["uncertainty_sigmas"] == 0.0 and parse_mission(data).uncertainty_sigmas == 0.0
    assert "uncertainty_sigmas" not in mission_data("beside", 7)  # the mission's own default (3)
    job = plan_jobs(["beside"], 1, 5, ["improved"], 5.0, "px4", 4.0)[0]
    assert job.uncertainty_sigmas == 4.0 and job.vehicle_model == "px4"


def test_progress_is_a_plain_line_per_tenth_off_a_terminal_and_one_line_on_it():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    plain, tty = io.StringIO(), Tty()
    for stream in (plain, tty):
        progress = Progress(20, stream)
        for k in range(20):
            progress.update({"end_reason": "error" if k == 3 else "hold"})
    lines = plain.getvalue().splitlines()
    assert len(lines) == 10 and lines[0].startswith("sweep: 2/20 (10 %), 0 errors")
    assert lines[-1].startswith("sweep: 20/20 (100 %), 1 errors")
    assert tty.getvalue().count("\r") == 20 and tty.getvalue().count("\n") == 1


def test_docs_list_every_column_and_family():
    text = DOCS.read_text()
    for column in COLUMNS:
        assert f"`{column}`" in text, column
    for family in FAMILIES:
        assert f"`{family}`" in text, family


# ---------------------------------------------------------------- the ORCA baseline


def _head_on_pair():
    def group(name, start, goal):
        return {
            "name": name,
            "goal_m": goal,
            "altitude_m": 10,
            "vehicles": [{"name": f"{name}_l", "role": "leader", "position_m": start}],
        }

    return parse_mission(
        {
            "scene": "pair",
            "start": "airborne",
            "duration_s": 60,
            "hold_s": 2,
            "groups": [group("a", [0, 0], [60, 0]), group("b", [60, 0], [0, 0])],
        }
    )


def test_orca_flies_a_head_on_pair_past_each_other():
    pytest.importorskip("pyrvo")
    from companion.orca import run_orca

    mission = _head_on_pair()
    result = run_orca(mission)
    traj = result.trajectory
    summary = metrics.summarise(result.plan, traj.t_s, traj.pos_m, traj.vel_m_s, traj.cmd_vel_m_s, scene="pair")
    assert result.end_reason == "hold" and summary["collisions"] == 0
    # ORCA keeps discs of radius s/2 apart in its own model; our vehicle follows its velocity
    # with the 0.3 s time constant, so at a closing speed of at most 2 x 3 m/s (cruise) the pair
    # can come at most 6 m/s x 0.3 s = 1.8 m closer than ORCA planned
    assert summary["min_separation_m"] >= mission.safety_distance_m - 1.8


def test_orca_rows_sit_beside_ours_in_a_sweep():
    pytest.importorskip("pyrvo")
    ours, orca = run_jobs(plan_jobs(["tight"], 1, 0, ["improved", "orca"], max_duration_s=CAP_S), workers=1)
    assert orca["method"] == "orca" and orca["error"] is None and orca["end_reason"] in ("hold", "duration")
    assert (orca["seed"], orca["uavs"], orca["obstacles"]) == (ours["seed"], ours["uavs"], ours["obstacles"])


def test_orca_obstacle_polygons_are_counter_clockwise_and_contain_the_cylinder():
    from companion.orca import obstacle_polygon

    poly = np.array(obstacle_polygon(np.array([3.0, -2.0]), 4.0, sides=16))
    x, y = poly[:, 0], poly[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0  # shoelace: counter-clockwise
    midpoints = 0.5 * (poly + np.roll(poly, -1, axis=0))
    np.testing.assert_allclose(np.linalg.norm(midpoints - [3.0, -2.0], axis=1), 4.0)  # edges touch the circle


def test_orca_preferred_velocity_is_our_goal_seeking_turned_right_and_zero_in_formation():
    from companion.orca import KEEP_RIGHT_RAD, preferred_velocity
    from formation.control import leader_velocity

    mission = parse_mission(generate("tight", 1))
    plan = plan_from_mission(mission)
    pos2 = np.array([v.position_m for v in mission.vehicles])
    vel2 = np.zeros_like(pos2)
    pref = preferred_velocity(plan, pos2, vel2)
    lead = plan.is_leader
    c, s = math.cos(KEEP_RIGHT_RAD), math.sin(KEEP_RIGHT_RAD)
    turned_right = leader_velocity(pos2[lead], plan.goals_m[lead], plan) @ np.array([[c, -s], [s, c]])
    np.testing.assert_allclose(pref[lead], turned_right)
    in_slots = pos2[plan.leader_index] + plan.offsets_m
    np.testing.assert_allclose(preferred_velocity(plan, in_slots, vel2)[~lead], 0.0, atol=1e-12)


def test_missing_pyrvo_skips_orca_with_one_line(monkeypatch, tmp_path):
    import companion.orca

    monkeypatch.setattr(companion.orca, "available", lambda: False)
    code, _, stderr = _main(
        [
            "sweep",
            "--families",
            "crossing",
            "--count",
            "1",
            "--apf",
            "improved,orca",
            "--workers",
            "1",
            "--max-duration-s",
            "1",
            "--no-figures",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert code == 0 and "orca skipped: pyrvo is not installed" in stderr
    rows = json.loads((tmp_path / "o" / "results.json").read_text())["rows"]
    assert [r["method"] for r in rows] == ["improved"]


# ---------------------------------------------------------------- metrics the sweep adds


def _line_plan(n_uavs: int, obstacles=()):
    vehicles = [{"name": f"l{i}", "role": "leader", "position_m": [0, 20 * i]} for i in range(n_uavs)]
    groups = [
        {"name": f"g{i}", "goal_m": [50, 20 * i], "altitude_m": 10, "vehicles": [v]} for i, v in enumerate(vehicles)
    ]
    return plan_from_mission(parse_mission({"scene": "m", "groups": groups, "obstacles": list(obstacles)}))


def test_safety_breaches_count_entries_deeper_than_the_tolerance_and_report_the_deepest():
    plan = _line_plan(2)
    gap_m = np.array([8.0, 4.0, 3.5, 6.0, 4.995, 4.995, 8.0])  # one breach, then 5 mm inside: within 1 cm
    pos = np.zeros((len(gap_m), 2, 3))
    pos[:, 1, 0] = gap_m
    count, worst = metrics.safety_breaches(plan, pos)
    assert count == 1 and worst == pytest.approx(1.5)
    count, worst = metrics.safety_breaches(plan, pos[4:])
    assert count == 0 and worst == pytest.approx(0.005)


def test_safety_breaches_count_obstacle_surfaces_too():
    plan = _line_plan(1, [{"center_m": [20, 0], "radius_m": 5}])
    pos = np.zeros((3, 1, 3))
    pos[:, 0, 0] = [0.0, 11.0, 0.0]  # clearance 15, 4, 15 m
    assert metrics.safety_breaches(plan, pos) == (1, pytest.approx(1.0))


def test_time_to_goal_is_the_last_leaders_first_arrival():
    plan = _line_plan(2)
    t = np.arange(4) * 0.5
    pos = np.zeros((4, 2, 3))
    pos[:, 0, :2] = [[0, 0], [50, 0], [50, 0], [50, 0]]
    pos[:, 1, :2] = [[0, 20], [0, 20], [49.8, 20], [50, 20]]
    assert metrics.time_to_goal(plan, t, pos) == 1.0
    assert metrics.time_to_goal(plan, t[:2], pos[:2]) is None


def test_the_summary_says_which_figures_are_true_and_which_reported():
    meta = {"families": ["gap"], "count": 1, "seed": 0, "methods": ["improved"], "workers": 1, "jobs": 0, "wall_s": 1.0}
    ideal = sweep_report.summary_markdown([], {**meta, "vehicle_model": "ideal"})
    px4 = sweep_report.summary_markdown([], {**meta, "vehicle_model": "px4"})
    assert "every figure is true" in ideal
    assert "separations and clearances are of the TRUE positions" in px4 and "reported" in px4
