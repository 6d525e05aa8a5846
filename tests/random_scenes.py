"""Randomised missions for robustness tests: the ``random`` family of formation.families
(8-16 UAVs in one to three groups, scattered starts, obstacles on the way)."""

from __future__ import annotations

from formation.families import generate
from formation.mission import Mission, parse_mission


def random_mission(seed: int) -> Mission:
    """The mission of the ``random`` family for ``seed``."""
    return parse_mission(generate("random", seed))
