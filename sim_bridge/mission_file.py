"""The simulator's mission file: a mission YAML read into a Mission.

The companion reads mission files (companion.mission_file: plans too, errors with their line and
column) and hands the simulator a mission YAML it has already validated; sim_bridge never imports
the companion, so run on its own it reads the file here: errors name the file and the field.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from formation.mission import Mission, MissionError, parse_mission


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission YAML; errors are one line naming the file."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise MissionError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise MissionError(f"{path}: not UTF-8 text") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        raise MissionError(f"{at}: invalid YAML: {getattr(exc, 'problem', None) or 'unreadable'}") from None
    try:
        return parse_mission(data)
    except MissionError as exc:
        raise MissionError(f"{path}: {exc}", exc.loc) from None
