"""The mission schema (formation/mission_schema.py): its JSON Schema is the committed file and
validates the shipped missions, its defaults are the flights', docs/missions.md lists exactly its
fields; an error in a mission file is one line with the file's line and column
(companion/mission_file.py)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from dataclasses import MISSING, fields
from pathlib import Path
from typing import get_args

import jsonschema
import pytest
import yaml

from companion.mission_file import load_mission
from formation import mission, mission_schema
from formation.geofence import ACTIONS, Geofence
from formation.mission import MissionError
from formation.vehicle_model import VehicleLimits

REPO = Path(__file__).resolve().parents[1]
MISSIONS = REPO / "missions"
SCHEMA_FILE = MISSIONS / "mission.schema.json"
DOC = (REPO / "docs" / "missions.md").read_text()

# two groups, flow and block mappings: every error below is located in this text
TEXT = """\
# yaml-language-server: $schema=./mission.schema.json
scene: located
obstacles:
  - {center_m: [100, 100], radius_m: 5}
groups:
  - name: a
    goal_m: [200, 0]
    altitude_m: 10
    vehicles:
      - {name: a0, role: leader, position_m: [0, 0]}
      - {name: a1, role: follower, position_m: [-10, 0], offset_m: [-10, 0]}
  - name: b
    goal_m: [200, 60]
    altitude_m: 12
    vehicles:
      - {name: b0, role: leader, position_m: [0, 60]}
      - {name: b1, role: follower, position_m: [-10, 60], offset_m: [-10, 0]}
      - name: b2
        role: follower
        position_m: [-20, 60]
        offset_m: [-20, 0]
"""


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=120, cwd=REPO)


def _at(text: str, needle: str) -> str:
    """``line:column`` (from 1) where ``needle`` first starts in ``text``."""
    before = text[: text.index(needle)]
    return f"{before.count(chr(10)) + 1}:{len(before) - before.rfind(chr(10))}"


def _error(tmp_path: Path, text: str) -> str:
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(MissionError) as info:
        load_mission(path)
    message = str(info.value)
    assert "\n" not in message
    return message


# ---------------------------------------------------------------- the schema and its copies


def test_the_committed_schema_file_is_what_companion_schema_prints():
    """Compared as JSON: pydantic versions write a bound 0 or 0.0."""
    done = _run("companion", "schema")
    assert done.returncode == 0, done.stderr
    assert json.loads(SCHEMA_FILE.read_text()) == json.loads(done.stdout), (
        "regenerate it: companion schema > missions/mission.schema.json"
    )


@pytest.mark.parametrize("path", sorted(MISSIONS.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_mission_names_the_schema_and_validates_against_it(path):
    schema = json.loads(SCHEMA_FILE.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    assert path.read_text().splitlines()[0] == "# yaml-language-server: $schema=./mission.schema.json"
    errors = [e.message for e in jsonschema.Draft202012Validator(schema).iter_errors(yaml.safe_load(path.read_text()))]
    assert errors == []
    load_mission(path)


def test_the_json_schema_refuses_an_unknown_key_a_wrong_type_and_a_missing_field():
    validator = jsonschema.Draft202012Validator(mission_schema.json_schema())
    assert not list(validator.iter_errors(yaml.safe_load(TEXT)))
    for change in ({"colour": "red"}, {"offset_m": [1, 2, 3]}, {"sysid": 0}, {"role": "boss"}):
        data = yaml.safe_load(TEXT)
        data["groups"][1]["vehicles"][2].update(change)
        assert list(validator.iter_errors(data)), change
    data = yaml.safe_load(TEXT)
    del data["scene"]
    assert list(validator.iter_errors(data))


@pytest.mark.parametrize(
    "model, cls",
    [
        (mission_schema.Origin, mission.Origin),
        (mission_schema.Limits, VehicleLimits),
        (mission_schema.Consensus, mission.ConsensusGains),
        (mission_schema.Leader, mission.LeaderParams),
        (mission_schema.Apf, mission.ApfParams),
        (mission_schema.Hold, mission.HoldParams),
        (mission_schema.Obstacle, mission.Obstacle),
        (mission_schema.Vehicle, mission.Vehicle),
        (mission_schema.Group, mission.Group),
        (mission_schema.Signing, mission.Signing),
        (mission_schema.Network, mission.Network),
        (mission_schema.Mission, mission.Mission),
    ],
    ids=lambda x: x.__name__,
)
def test_schema_fields_and_defaults_are_the_flights(model, cls):
    """The schema documents the defaults a flight uses (the dataclasses', which parse_mission keeps for
    every field a file leaves out)."""
    assert set(model.model_fields) == {f.name for f in fields(cls)}
    for f in fields(cls):
        if f.default is not MISSING:
            default = model.model_fields[f.name].default
            if f.name == "networks":  # none declared: the file gives no list (an empty one is refused)
                default = ()
            assert (tuple(default) if isinstance(default, list) else default) == f.default, f.name
        else:
            assert model.model_fields[f.name].is_required() == (f.default_factory is MISSING), f.name


def test_geofence_defaults_and_the_choices_are_the_cores():
    for f in fields(Geofence):
        if f.name in mission_schema.Geofence.model_fields and not isinstance(f.default, tuple):
            assert mission_schema.Geofence.model_fields[f.name].default == f.default, f.name
    assert get_args(mission_schema.FENCE_ACTION) == ACTIONS
    assert mission.METHODS == ("improved", "classic", "paper")


def _schema_objects(schema: dict) -> dict[str, tuple[str, set[str]]]:
    """Dotted path (``groups[].vehicles[]``; the top level "") -> (its definition's name, its
    property names), for every object of the schema."""
    out: dict[str, tuple[str, set[str]]] = {}

    def visit(node: dict, path: str, name: str) -> None:
        out[path] = (name, set(node["properties"]))
        for key, prop in node["properties"].items():
            value(prop, f"{path}.{key}" if path else key)

    def value(node: dict, path: str) -> None:
        for sub in node.get("anyOf", [node]):
            if "$ref" in sub:
                ref = sub["$ref"].rsplit("/", 1)[1]
                visit(schema["$defs"][ref], path, ref)
            elif sub.get("type") == "array" and "items" in sub:
                value(sub["items"], f"{path}[]")

    visit(schema, "", "")
    return out


def _doc_tables() -> dict[str, set[str]]:
    """The fields of each table of docs/missions.md, under each path its heading names
    (``## `groups[]` ``; ``## Top level``: "")."""
    tables: dict[str, set[str]] = {}
    paths: list[str] = []
    for line in DOC.splitlines():
        if line.startswith("## "):
            paths = [""] if line == "## Top level" else re.findall(r"`([^`]+)`", line)
        elif line.startswith("| `"):
            for path in paths:
                tables.setdefault(path, set()).update(re.findall(r"`([^`]+)`", line.split("|")[1]))
    return tables


def test_docs_tables_list_exactly_the_schema_fields():
    """Every object of the schema is a table of docs/missions.md (an object used at several paths,
    such as signing, at one of them), listing exactly its fields; no table documents anything else."""
    objects, tables = _schema_objects(mission_schema.json_schema()), _doc_tables()
    assert set(tables) <= set(objects), (
        f"docs/missions.md documents what the schema lacks: {set(tables) - set(objects)}"
    )
    for name in {n for n, _ in objects.values()}:
        paths = sorted(p for p, (n, _) in objects.items() if n == name)
        documented = [p for p in paths if p in tables]
        assert documented, f"docs/missions.md has no table for {' or '.join(paths) or 'the top level'}"
        for path in documented:
            assert tables[path] == objects[path][1], f"{path or 'top level'}: docs {tables[path]} vs schema"


# ---------------------------------------------------------------- errors located in the file


def test_the_located_mission_loads(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(TEXT)
    assert [v.name for v in load_mission(path).vehicles] == ["a0", "a1", "b0", "b1", "b2"]


def test_an_error_in_a_nested_list_item_gives_file_line_column_and_the_path(tmp_path):
    text = TEXT.replace("offset_m: [-20, 0]", "offset_m: [-20, 0, 1]")
    expected = f"{tmp_path / 'm.yaml'}:{_at(text, 'offset_m: [-20, 0, 1]')}: groups[1].vehicles[2].offset_m: "
    assert _error(tmp_path, text) == expected + "expected [east, north], got [-20, 0, 1]"


def test_a_wrong_type_is_located_at_its_key_and_inside_a_list_at_its_item(tmp_path):
    text = TEXT.replace("altitude_m: 12", "altitude_m: high")
    assert _error(tmp_path, text) == (
        f"{tmp_path / 'm.yaml'}:{_at(text, 'altitude_m: high')}: groups[1].altitude_m: expected a number, got 'high'"
    )
    text = TEXT.replace("position_m: [-20, 60]", "position_m: [-20, north]")
    assert _error(tmp_path, text) == (
        f"{tmp_path / 'm.yaml'}:{_at(text, 'north')}: groups[1].vehicles[2].position_m[1]: "
        f"expected a number, got 'north'"
    )


def test_a_missing_field_is_located_at_the_mapping_that_lacks_it(tmp_path):
    text = TEXT.replace("{name: a1, role: follower, ", "{name: a1, ")
    assert (
        _error(tmp_path, text) == f"{tmp_path / 'm.yaml'}:{_at(text, '{name: a1')}: groups[0].vehicles[1].role: missing"
    )
    text = TEXT.replace("        role: follower\n", "")
    assert (
        _error(tmp_path, text) == f"{tmp_path / 'm.yaml'}:{_at(text, 'name: b2')}: groups[1].vehicles[2].role: missing"
    )
    text = TEXT.replace("scene: located\n", "")
    assert _error(tmp_path, text) == f"{tmp_path / 'm.yaml'}:{_at(text, 'obstacles')}: scene: missing"


def test_an_unknown_key_is_located_at_itself_and_named_with_the_allowed_ones(tmp_path):
    text = TEXT.replace("        role: follower\n", "        role: follower\n        colour: red\n")
    assert _error(tmp_path, text) == (
        f"{tmp_path / 'm.yaml'}:{_at(text, 'colour')}: groups[1].vehicles[2].colour: unknown field "
        f"(allowed: connection, name, network, offset_m, position_m, role, sysid, velocity_m_s)"
    )


def test_an_error_between_fields_is_located_at_the_field_it_names(tmp_path):
    text = TEXT.replace("position_m: [-10, 60], offset_m: [-10, 0]", "position_m: [-10, 60], offset_m: [-3, 0]")
    message = _error(tmp_path, text)
    assert message.startswith(
        f"{tmp_path / 'm.yaml'}:{_at(text, 'offset_m: [-3, 0]')}: groups[1].vehicles[1].offset_m: its slot is 3.00 m"
    )


def test_a_yaml_syntax_error_is_one_line_with_its_line_and_column(tmp_path):
    text = TEXT.replace("position_m: [0, 60]}", "position_m: [0, 60]")
    assert re.fullmatch(rf"{re.escape(str(tmp_path / 'm.yaml'))}:\d+:\d+: invalid YAML: [^\n]+", _error(tmp_path, text))


def test_a_file_that_is_not_a_mapping_is_one_line_at_its_start(tmp_path):
    assert (
        _error(tmp_path, "# a list\n- 1\n- 2\n") == f"{tmp_path / 'm.yaml'}:2:1: mission: expected a mapping, got list"
    )
    assert _error(tmp_path, "") == f"{tmp_path / 'm.yaml'}: mission: expected a mapping, got NoneType"


def test_the_cli_prints_a_located_error_on_one_line_without_a_traceback(tmp_path):
    path = tmp_path / "m.yaml"
    text = TEXT.replace("offset_m: [-20, 0]", "offset_m: [-20, 0, 1]")
    path.write_text(text)
    done = _run("companion", "--mission", str(path), "--offline", "--no-figures", "--out", str(tmp_path / "run"))
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr == (
        f"companion: error: {path}:{_at(text, 'offset_m: [-20, 0, 1]')}: groups[1].vehicles[2].offset_m: "
        f"expected [east, north], got [-20, 0, 1]\n"
    )


def test_sim_bridge_reads_a_mission_itself_and_names_the_file_and_field(tmp_path):
    from sim_bridge.mission_file import load_mission as sim_load_mission

    path = tmp_path / "m.yaml"
    path.write_text(TEXT)
    assert sim_load_mission(path).vehicles == load_mission(path).vehicles
    path.write_text(TEXT.replace("altitude_m: 12", "altitude_m: high"))
    with pytest.raises(MissionError, match=rf"^{re.escape(str(path))}: groups\[1\]\.altitude_m: expected a number"):
        sim_load_mission(path)
