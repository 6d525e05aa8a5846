"""Mission files: a mission YAML, or a QGroundControl plan, read into a validated Mission.

The file reading of missions lives here, at the edge (formation.mission validates mappings, and
reads no file). An error is one line that names the file and the field; for a mission YAML also
the line and column where the field is written (its key, or its list item; for a missing field,
the mapping that lacks it), as compilers and editors print them::

    missions/x.yaml:12:7: groups[0].vehicles[1].offset_m: expected [east, north], got [1, 2, 3]

A mission flown from a plan names the plan (or the YAML that names it) without a line: its fields
come from two files. The simulator reads its mission itself (sim_bridge.mission_file: sim_bridge
never imports the companion).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

from formation.mission import Mission, MissionError, parse_mission
from formation.mission_schema import Loc
from formation.qgc_plan import PlanError, mission_from_plan

Marks = dict[Loc, yaml.Mark]  # path in the mapping -> where its key (or list item) starts


class MarkedLoader(yaml.SafeLoader):
    """A SafeLoader that also records where each mapping key and sequence item starts, by its path
    in the document (``("groups", 0, "vehicles")``); the path () is the document's top node."""

    def __init__(self, text: str) -> None:
        super().__init__(text)
        self.field_marks: Marks = {}

    def document(self) -> Any:
        """The document's data (None for an empty one), filling :attr:`field_marks`."""
        node = self.get_single_node()
        if node is None:
            return None
        data = self.construct_document(node)  # merge keys (<<) are flattened into the nodes here
        self.field_marks[()] = node.start_mark
        self._record(node, (), set())
        return data

    def _record(self, node: yaml.Node, loc: Loc, inside: set[int]) -> None:
        if id(node) in inside:  # an alias of one of its own parents
            return
        inside = inside | {id(node)}
        if isinstance(node, yaml.MappingNode):
            for key_node, value_node in node.value:
                key = self.construct_object(key_node, deep=True)
                if isinstance(key, (str, int)) and not isinstance(key, bool):
                    self.field_marks[(*loc, key)] = key_node.start_mark
                    self._record(value_node, (*loc, key), inside)
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                self.field_marks[(*loc, i)] = item.start_mark
                self._record(item, (*loc, i), inside)


def where(path: Path, marks: Marks, loc: Loc) -> str:
    """``FILE:LINE:COLUMN`` of the field at ``loc`` (or of the nearest mapping or list holding it), or
    ``FILE`` when the file gave no marks."""
    for k in range(len(loc), -1, -1):
        mark = marks.get(loc[:k])
        if mark is not None:
            return f"{path}:{mark.line + 1}:{mark.column + 1}"
    return str(path)


def _read_text(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MissionError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MissionError(f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})") from None


def read_yaml(path: Path) -> tuple[Any, Marks]:
    """The data of a YAML file and where each of its fields is written; errors name the file (and the
    line and column of a syntax error)."""
    text = _read_text(path)
    try:
        loader = MarkedLoader(text)  # its reader refuses control characters at once
        try:
            return loader.document(), loader.field_marks
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise MissionError(f"{at}: invalid YAML: {problem}") from None


def _read_plan(path: Path) -> Any:
    try:
        return json.loads(_read_text(path))
    except json.JSONDecodeError as exc:
        raise MissionError(f"{path}: line {exc.lineno}, column {exc.colno}: invalid JSON: {exc.msg}") from None


def _read(path: Path, formation: str | Path | None) -> tuple[Any, Marks, tuple[str, ...] | None]:
    """The mission mapping of a mission file, where its fields are written (none for a plan's), and
    what a plan in it had that is not flown (None: no plan)."""
    if formation is not None and path.suffix != ".plan":
        raise MissionError(f"--formation: only with a QGroundControl plan (--mission FILE.plan), not {path.name}")
    try:
        if path.suffix == ".plan":
            form = read_yaml(Path(formation))[0] if formation is not None else None
            if form is not None and not isinstance(form, dict):
                raise MissionError(f"{formation}: expected a mapping (a mission without what the plan supplies)")
            data, ignored = _from_plan(_read_plan(path), form, path.stem)
            return _keys_from(data, Path(formation).parent if formation is not None else path.parent), {}, ignored
        data, marks = read_yaml(path)
        if isinstance(data, dict) and "plan" in data:
            plan_path = data.pop("plan")
            if not isinstance(plan_path, str) or not plan_path:
                at = where(path, marks, ("plan",))
                raise MissionError(f"{at}: plan: expected the path of a .plan file, got {plan_path!r}")
            plan_file = Path(plan_path) if Path(plan_path).is_absolute() else path.parent / plan_path
            data, ignored = _from_plan(_read_plan(plan_file), data, path.stem)
            return _keys_from(data, path.parent), {}, ignored
        return data, marks, None
    except MissionError as exc:
        raise MissionError(f"{path}: {exc}" if not str(exc).startswith(str(path)) else str(exc)) from None


def _keys_from(data: dict, base: Path) -> dict:
    """``data`` with its signing key files relative to ``base`` made absolute: the mission flown
    from a plan is written elsewhere (the run's mission.yaml) and read from there."""
    sections = [data.get("signing")] + [n.get("signing") for n in data.get("networks") or [] if isinstance(n, dict)]
    for section in sections:
        if not isinstance(section, dict):
            continue
        key_file = section.get("key_file")
        if isinstance(key_file, str) and key_file and not Path(key_file).is_absolute():
            section["key_file"] = str(base / key_file)
    return data


def _from_plan(plan: Any, formation: dict | None, scene: str) -> tuple[dict, tuple[str, ...]]:
    try:
        data, ignored = mission_from_plan(plan, formation, scene)
    except PlanError as exc:
        raise MissionError(str(exc)) from None
    return data, tuple(ignored)


def mission_data(path: str | Path, formation: str | Path | None = None) -> tuple[Any, tuple[str, ...] | None]:
    """The mission mapping of a mission file, and what a plan in it had that is not flown (None:
    no plan).

    A ``.plan`` file (QGroundControl) is flown by ``formation`` (a mission YAML without what the
    plan supplies; None: formation.qgc_plan.DEFAULT_SHAPE); a mission YAML with a ``plan:`` key
    (a path relative to it) is the formation of that plan. Errors name the file and the field."""
    data, _, ignored = _read(Path(path), formation)
    return data, ignored


def load_mission(path: str | Path, formation: str | Path | None = None) -> Mission:
    """Read and validate a mission file (YAML, or a QGroundControl plan: mission_data); errors
    name the file, the line and column, and the field (module docstring)."""
    path = Path(path)
    data, marks, _ = _read(path, formation)
    try:
        return parse_mission(data)
    except MissionError as exc:
        raise MissionError(f"{where(path, marks, exc.loc)}: {exc}", exc.loc) from None
