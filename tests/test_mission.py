"""Missions: every wrong field gives a one-line error naming it (formation.mission, companion.mission_file)."""

import copy
from pathlib import Path

import pytest
import yaml

from companion.mission_file import load_mission
from formation.mission import MissionError, parse_mission

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


@pytest.fixture()
def base():
    return yaml.safe_load((MISSIONS / "static.yaml").read_text())


def _error(data) -> str:
    with pytest.raises(MissionError) as info:
        parse_mission(data)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_shipped_missions_load():
    static = load_mission(MISSIONS / "static.yaml")
    dynamic = load_mission(MISSIONS / "dynamic.yaml")
    assert [v.position_m for v in static.vehicles] == [(20, 20), (0, 0), (60, 5), (30, 50)]  # Table 1
    assert [v.velocity_m_s for v in static.vehicles] == [(1, 1), (5, 0), (0, 3), (2, 2)]
    assert static.groups[0].goal_m == (200, 200) and len(static.obstacles) >= 2
    assert [v.position_m for v in dynamic.vehicles] == [
        (20, 20),
        (0, 0),
        (10, 25),
        (0, 50),
        (170, 170),
        (190, 180),
        (210, 155),
        (180, 200),
    ]  # Table 2
    assert [v.velocity_m_s for v in dynamic.vehicles][4:] == [(-1, -1), (-5, -5), (-3, -3), (-2, -2)]
    assert static.safety_distance_m == 5.0


def test_defaults_are_documented_values():
    m = parse_mission(
        {
            "scene": "s",
            "groups": [
                {
                    "name": "g",
                    "goal_m": [1, 1],
                    "altitude_m": 5,
                    "vehicles": [
                        {"name": "L", "role": "leader", "position_m": [0, 0]},
                        {"name": "f", "role": "follower", "position_m": [5, 0], "offset_m": [-8, 0], "sysid": 7},
                    ],
                }
            ],
        }
    )
    assert m.safety_distance_m == 5.0 and m.apf.method == "improved" and m.time_step_s == 0.05
    assert [v.sysid for v in m.vehicles] == [1, 7]  # index + 1 unless given


@pytest.mark.parametrize(
    "mutate,field",
    [
        (lambda d: d.pop("groups"), "groups: missing"),
        (lambda d: d.update(time_step_s=-1), "time_step_s: must be >= 0.005"),
        (lambda d: d.update(tim_step_s=0.1), "tim_step_s: unknown field (allowed: abort, apf, consensus,"),
        (lambda d: d["groups"][0]["vehicles"][2].update(position_m=[1, 2, 3]), "groups[0].vehicles[2].position_m"),
        (lambda d: d["groups"][0]["vehicles"][1].update(role="boss"), "groups[0].vehicles[1].role"),
        (lambda d: d["groups"][0]["vehicles"][1].update(sysid=300), "groups[0].vehicles[1].sysid: must be <= 254"),
        (lambda d: d["groups"][0]["vehicles"][2].update(sysid=1), "groups[0].vehicles[2].sysid: 1 already used"),
        (lambda d: d["groups"][0]["vehicles"][3].update(name="leader"), "groups[0].vehicles[3].name"),
        (lambda d: d["groups"][0]["vehicles"][0].update(offset_m=[1, 0]), "groups[0].vehicles[0].offset_m"),
        (lambda d: d["groups"][0]["vehicles"][0].update(role="follower"), "exactly one leader"),
        (lambda d: d["obstacles"][1].update(radius_m=0), "obstacles[1].radius_m: must be > 0"),
        (lambda d: d["obstacles"][0].update(center_m="here"), "obstacles[0].center_m"),
        (lambda d: d.update(apf={"method": "magic"}), "apf.method: expected one of improved, classic"),
        (lambda d: d.update(apf={"smoothing": 1.5}), "apf.smoothing: must be <= 1"),
        (lambda d: d.update(apf={"headings": 7.5}), "apf.headings: expected an integer"),
        (lambda d: d.update(limits={"max_speed_m_s": "fast"}), "limits.max_speed_m_s: expected a number"),
        (lambda d: d.update(limits={"max_sped_m_s": 3}), "limits.max_sped_m_s: unknown field"),
        (lambda d: d.update(consensus={"omega": 0}), "consensus.omega: must be > 0"),
        (lambda d: d.update(end="crash"), "end: expected one of land, hold"),
        (
            lambda d: d["groups"][0].update(
                topology="edges", edges=[["leader", "follower1"], ["follower2", "follower3"]]
            ),
            "groups[0].edges: no path from the leader to follower2, follower3",
        ),
        (
            lambda d: d["groups"][0].update(topology="edges", edges=[["leader", "nobody"]]),
            "groups[0].edges[0]: unknown vehicle",
        ),
        (lambda d: d["groups"][0].update(leader="pilot"), "groups[0].leader"),
        (lambda d: d.update(origin={"lat_deg": 95}), "origin.lat_deg: must be <= 90"),
        (lambda d: d.update(safety_distance_m=0.5), "safety_distance_m: must exceed twice uav_radius_m"),
        (lambda d: d.update(duration_s=float("nan")), "duration_s: must be finite"),
        (lambda d: d.update(hold_s=300), "hold_s: must be shorter than duration_s"),
        (lambda d: d.update(time_step_s=2.0), "time_step_s: must be <= 1, got 2.0"),
        (lambda d: d.update(time_step_s=1e-6), "time_step_s: must be >= 0.005"),
        (
            lambda d: (d["groups"][0]["vehicles"][0].pop("sysid"), d["groups"][0]["vehicles"][1].update(sysid=1)),
            "groups[0].vehicles[1].sysid: 1 already used by leader",
        ),
    ],
)
def test_each_bad_field_is_named(base, mutate, field):
    data = copy.deepcopy(base)
    mutate(data)
    assert field in _error(data)


def test_file_errors_name_the_file_and_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("scene: x\ngroups: [\n")
    with pytest.raises(MissionError, match=r"bad.yaml:3:1: invalid YAML"):
        load_mission(bad)
    with pytest.raises(MissionError, match="cannot read"):
        load_mission(tmp_path / "missing.yaml")
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("scene: x\ngroups: 3\n")
    with pytest.raises(MissionError, match=r"wrong.yaml:2:1: groups: expected a list, got 3"):
        load_mission(wrong)
    top = tmp_path / "list.yaml"
    top.write_text("- 1\n")
    with pytest.raises(MissionError, match="list.yaml:1:1: mission: expected a mapping, got list"):
        load_mission(top)


@pytest.mark.parametrize(
    "mutate,needle",
    [
        (
            lambda d: d["groups"][0]["vehicles"][2].update(offset_m=[-12, -8]),
            "groups[0].vehicles[2].offset_m: its slot is 4.00 m from the slot of vehicles[1]",
        ),
        (
            lambda d: d["groups"][0]["vehicles"][1].update(offset_m=[0, -3]),
            "groups[0].vehicles[1].offset_m: its slot is 3.00 m from the slot of vehicles[0]",
        ),
        (
            lambda d: d["obstacles"].append({"center_m": [196, 190], "radius_m": 3}),
            "groups[0].goal_m: the final slot of vehicles[2] (goal + offset) is 1.47 m "
            "from the surface of obstacles[2]",
        ),
        (
            lambda d: d["groups"][0]["vehicles"][3].update(position_m=[22, 23]),
            "groups[0].vehicles[3].position_m: 3.61 m from groups[0].vehicles[0]",
        ),
        (
            lambda d: d["groups"][0]["vehicles"][3].update(position_m=[75, 89]),
            "groups[0].vehicles[3].position_m: 3.00 m from the surface of obstacles[0]",
        ),
    ],
)
def test_a_formation_that_cannot_be_held_or_an_unsafe_start_is_refused(base, mutate, needle):
    mutate(base)
    message = _error(base)
    assert needle in message and "safety_distance_m (5)" in message


def test_final_slots_of_two_groups_closer_than_the_safety_distance_are_refused():
    data = yaml.safe_load((MISSIONS / "dynamic.yaml").read_text())
    data["groups"][1]["goal_m"] = [172, 168]  # group 2's leader 2.8 m from group 1's
    assert "groups[1].goal_m: the final slot of vehicles[0] is 2.83 m from that of groups[0].vehicles[0]" in _error(
        data
    )


def test_a_mission_file_that_is_not_utf8_is_one_line(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes("scene: caf\xe9\n".encode("latin-1"))
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)
