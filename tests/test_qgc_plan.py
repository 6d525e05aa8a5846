"""QGroundControl plans as missions (formation/qgc_plan.py, companion.mission_file.mission_data):
plans QGroundControl wrote (tests/data/qgc/README.md), fence-only and circle-fence plans,
malformed ones (one line naming the JSON path), fuzzing, and flights offline and over MAVLink."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pymap3d
import pytest
import yaml
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from companion.mission_file import load_mission, mission_data
from companion.offline import run_offline
from formation.geofence import clearance_m
from formation.mission import MissionError, parse_mission
from formation.qgc_plan import PlanError, mission_from_plan
from live_procs import REPO

PLANS = REPO / "tests" / "data" / "qgc"


def _metres(lat, lon, home):
    e, n, _ = pymap3d.geodetic2enu(lat, lon, home[2], *home)
    return (e, n)


def test_qgroundcontrols_simple_square_is_a_take_off_then_four_waypoints_the_last_the_goal():
    plan = json.loads((PLANS / "simple_square.plan").read_text())
    home = plan["mission"]["plannedHomePosition"]
    m = load_mission(PLANS / "simple_square.plan")
    corners = [_metres(it["params"][4], it["params"][5], home) for it in plan["mission"]["items"][1:]]
    assert np.array(m.groups[0].waypoints_m) == pytest.approx(np.array(corners[:-1]), abs=1e-2)
    assert m.groups[0].goal_m == pytest.approx(corners[-1], abs=1e-2)
    assert m.groups[0].altitude_m == 20 and m.leader.cruise_speed_m_s == 5  # the take-off altitude, hoverSpeed
    assert (m.origin.lat_deg, m.origin.lon_deg, m.origin.alt_m) == tuple(home)
    assert [v.name for v in m.vehicles] == ["leader", "follower1", "follower2", "follower3"]  # the default shape
    assert m.start == "ground" and m.end == "land" and m.geofence is None


def test_qgroundcontrols_px4_plan_and_its_older_format_name_what_is_not_flown():
    """Waypoints kilometres apart with AMSL and terrain frames, DO_CHANGE_SPEED after the first
    waypoint (not the cruise speed), DO_SET_ROI_LOCATION named and ignored; the older format's
    coordinate field and DO_MOUNT_CONTROL."""
    data, ignored = mission_data(PLANS / "PX4SITL-PX4-MultiRotor.plan")
    m = parse_mission(data)
    assert len(m.groups[0].waypoints_m) == 7 and m.groups[0].altitude_m == 30
    assert ignored == ("plan.mission.items[4] (command 195)",)
    assert m.groups[0].goal_m == pytest.approx((0.0, 299.6), abs=0.5)  # NAV_LAND at the take-off spot, north of home
    data, ignored = mission_data(PLANS / "SectionTest.plan")
    assert len(parse_mission(data).groups[0].waypoints_m) == 2 and ignored == ("plan.mission.items[3] (command 205)",)


def test_a_take_off_at_here_still_gives_the_altitude():
    """ArduPilot-style plans put NAV_TAKEOFF at (0, 0), "here": its altitude (5 m) is the group's,
    not the first waypoint's (20 m)."""
    plan = json.loads((PLANS / "simple_square.plan").read_text())
    plan["mission"]["items"][0]["params"][4:7] = [0, 0, 5]
    data, _ = mission_from_plan(plan)
    assert data["groups"][0]["altitude_m"] == 5


def test_a_circle_fence_plan_gives_the_fence_an_obstacle_and_names_the_survey_and_rally_points():
    data, ignored = mission_data(PLANS / "circle_fence.plan")
    m = parse_mission(data)
    fence = m.geofence
    assert len(fence.inclusion_circles) == 1 and fence.inclusion_circles[0][2] == 150
    assert len(fence.exclusion_circles) == 1 and m.obstacles[0].radius_m == 6
    assert m.obstacles[0].center_m == pytest.approx(fence.exclusion_circles[0][:2], abs=1e-3)
    assert ignored == ("plan.mission.items[2] (survey)", "rallyPoints (1)")
    assert m.leader.cruise_speed_m_s == 4


def test_a_fence_only_plan_needs_a_formation_with_the_goal_and_flies_with_one(tmp_path):
    with pytest.raises(MissionError, match="a plan with a fence alone needs --formation with the groups' goal_m"):
        load_mission(PLANS / "fence_only.plan")
    formation = tmp_path / "f.yaml"
    formation.write_text(
        yaml.safe_dump(
            {
                "scene": "fenced",
                "start": "airborne",
                "end": "hold",
                "duration_s": 200,
                "groups": [
                    {
                        "name": "g",
                        "goal_m": [130, 20],
                        "altitude_m": 10,
                        "vehicles": [
                            {"name": "lead", "role": "leader", "position_m": [0, 0]},
                            {"name": "left", "role": "follower", "position_m": [-8, 8], "offset_m": [-8, 8]},
                        ],
                    }
                ],
            }
        )
    )
    m = load_mission(PLANS / "fence_only.plan", formation)
    assert len(m.geofence.inclusion) == 1 and len(m.geofence.exclusion) == 1
    assert m.obstacles[0].radius_m == pytest.approx(np.hypot(10, 10), abs=0.05)  # the 20 m square's enclosing circle
    result = run_offline(m)
    assert result.exit_code == 0 and result.fence_breaches == ()
    assert clearance_m(m.geofence, result.trajectory.pos_m.reshape(-1, 3)).min() >= 0.0


def test_the_simple_square_flies_offline_through_every_corner():
    m = load_mission(PLANS / "simple_square.plan")
    result = run_offline(m)
    assert result.exit_code == 0, result.end_reason
    lead = result.trajectory.pos_m[:, 0, :2]
    for point in (*m.groups[0].waypoints_m, m.groups[0].goal_m):
        assert np.hypot(*(lead - np.array(point)).T).min() <= m.leader.waypoint_radius_m


def _plan(**changes):
    plan = json.loads((PLANS / "circle_fence.plan").read_text())
    for path, value in changes.items():
        node = plan
        keys = path.split(".")
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        last = keys[-1]
        if value is KeyError:
            del node[int(last) if last.isdigit() else last]
        else:
            node[int(last) if last.isdigit() else last] = value
    return plan


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"fileType": "Mission"}, "plan.fileType: expected 'Plan'"),
        ({"mission": KeyError}, "plan.mission: missing"),
        ({"mission.plannedHomePosition": [95, 8]}, "plan.mission.plannedHomePosition: [95.0, 8.0] is no latitude"),
        ({"mission.items.1.params": [0, 0, 0]}, "plan.mission.items[1].params: expected 7 values, got 3"),
        ({"mission.items.1.params.4": "north"}, "plan.mission.items[1].params[4]: expected a number, got 'north'"),
        ({"mission.items.1.type": "Waypoint"}, "plan.mission.items[1].type: expected SimpleItem or ComplexItem"),
        ({"mission.items.1.frame": 10}, "plan.mission.items[1].frame: 10 is not supported"),
        ({"geoFence.circles.0.circle.radius": -3}, "plan.geoFence.circles[0].circle.radius: must be > 0"),
        (
            {"geoFence.polygons": [{"inclusion": True, "polygon": [[47.39, 8.54], [47.4, 8.54]]}]},
            "plan.geoFence.polygons[0].polygon: expected at least 3 vertices",
        ),
        ({"geoFence.circles.1.inclusion": "no"}, "plan.geoFence.circles[1].inclusion: expected bool, got 'no'"),
    ],
)
def test_a_malformed_plan_is_one_line_naming_the_json_path(tmp_path, changes, message):
    path = tmp_path / "bad.plan"
    path.write_text(json.dumps(_plan(**changes)))
    with pytest.raises(MissionError) as err:
        load_mission(path)
    assert str(err.value).startswith(f"{path}: {message}"), str(err.value)
    assert "\n" not in str(err.value)


def test_invalid_json_and_a_formation_that_gives_what_the_plan_gives_are_one_line_errors(tmp_path):
    bad = tmp_path / "bad.plan"
    bad.write_text('{"fileType": "Plan",\n "mission": }')
    with pytest.raises(MissionError, match=r"bad.plan: line 2, column 13: invalid JSON: Expecting value"):
        load_mission(bad)
    formation = tmp_path / "f.yaml"
    formation.write_text(
        yaml.safe_dump({"origin": {"lat_deg": 1, "lon_deg": 2, "alt_m": 0}, "groups": [{"name": "g"}]})
    )
    with pytest.raises(MissionError, match="formation.origin: the plan gives it"):
        load_mission(PLANS / "circle_fence.plan", formation)
    with pytest.raises(MissionError, match="--formation: only with a QGroundControl plan"):
        load_mission(REPO / "missions" / "static.yaml", formation)


def test_a_mission_yaml_may_name_its_plan_and_its_key_file_stays_its_own(tmp_path):
    """Its relative key file is the YAML's neighbour, not the run directory's (where the mission
    flown is written)."""
    (tmp_path / "site.plan").write_text((PLANS / "simple_square.plan").read_text())
    mission = tmp_path / "m.yaml"
    formation = yaml.safe_load((REPO / "missions" / "static.yaml").read_text())
    for key in ("origin", "obstacles"):
        formation.pop(key)
    group = formation["groups"][0]
    group.pop("goal_m")
    mission.write_text(yaml.safe_dump({**formation, "plan": "site.plan", "signing": {"key_file": "fleet.key"}}))
    m = load_mission(mission)
    assert len(m.groups[0].waypoints_m) == 3 and m.groups[0].altitude_m == 10  # the formation's altitude kept
    assert m.signing.key_file == str(tmp_path / "fleet.key")


_json = st.recursive(
    st.none() | st.booleans() | st.integers(-1000, 1000) | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=12), inner, max_size=6),
    max_leaves=40,
)


@settings(max_examples=300, deadline=None)
@given(
    base=st.sampled_from(["simple_square", "circle_fence", "PX4SITL-PX4-MultiRotor"]),
    where=st.sampled_from(
        [
            "mission",
            "mission.items",
            "mission.items.1",
            "mission.items.1.params",
            "geoFence",
            "geoFence.circles",
            "geoFence.circles.0",
            "mission.plannedHomePosition",
        ]
    ),
    value=_json,
)
def test_fuzzed_plans_are_missions_or_one_line_errors(base, where, value):
    """A part of a real plan replaced by any JSON value: a mission, or a PlanError / MissionError
    (one line), never another exception."""
    plan = json.loads((PLANS / f"{base}.plan").read_text())
    node = plan
    keys = where.split(".")
    try:
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        node[int(keys[-1]) if keys[-1].isdigit() else keys[-1]] = value
    except (IndexError, KeyError):
        assume(False)  # that part is not in this plan
    try:
        data, _ = mission_from_plan(plan)
        parse_mission(data)
    except (PlanError, MissionError) as exc:
        assert "\n" not in str(exc)


@pytest.mark.integration
def test_a_qgroundcontrol_plan_flies_over_mavlink_on_the_bundled_simulator(tmp_path):
    """The simple square with the default formation, from the ground, landing at the last corner:
    the newcomer's command with a .plan; the plan's survey-free route is flown corner by corner."""
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "companion", "--mission", str(PLANS / "simple_square.plan"), "--out", str(out),
         "--sim-speedup", "5", "--no-status", "--no-figures"],
        capture_output=True, text=True, timeout=300, cwd=REPO,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["end_reason"] == "hold" and s["sim_collisions"] == 0 and s["collisions"] == 0
    log = (out / "events.log").read_text()
    assert "leader: waypoint 3 of 3 passed, on to the goal" in log
    m = load_mission(out / "mission.yaml")  # the mission flown, written out: a plain mission file
    assert len(m.groups[0].waypoints_m) == 3
