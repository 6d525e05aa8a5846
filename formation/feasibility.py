"""Geometric rules a generated mission keeps, with a margin: a pure check of the mission
mapping (as read from YAML), used by :mod:`formation.families` to redraw a candidate
until it holds.

The rules are those the mission validation enforces, plus one between
groups, so a family stays valid whatever that validation's exact code:

(a) the formation slots of a group (the leader at (0, 0), every follower at its
    offset) are at least ``safety + margin`` apart;
(b) every final slot (goal + offset; the leader's is the goal) has at least
    ``safety + margin`` of clearance to every obstacle surface;
(c) the starting positions are at least ``safety + margin`` apart and clear of every
    obstacle surface by as much;
(d) the final slots of different groups are at least ``safety + margin`` apart, so
    that the holds at the goals can all be kept at once.

Obstacles are vertical cylinders; every distance is horizontal, in metres.
"""

from __future__ import annotations

from typing import Any

import numpy as np

DEFAULT_SAFETY_DISTANCE_M = 5.0  # formation.mission.Mission's default


def _vec(value: Any) -> np.ndarray:
    return np.asarray(value, dtype=float).reshape(-1, 2)


def _closest_pair(a: np.ndarray, b: np.ndarray | None = None) -> tuple[float, int, int]:
    """Smallest distance between points of ``a`` and ``b`` (within ``a`` if b is None: then
    the first index is the later point) and the indices of the pair."""
    other = a if b is None else b
    d = np.linalg.norm(a[:, None] - other[None], axis=-1)
    if b is None:
        d[np.triu_indices(len(a))] = np.inf  # each pair once, never a point with itself
    if d.size == 0 or not np.isfinite(d).any():
        return np.inf, -1, -1
    i, j = np.unravel_index(np.argmin(d), d.shape)
    return float(d[i, j]), int(i), int(j)


def _worst_clearance(points: np.ndarray, centre_m: np.ndarray, radius_m: np.ndarray) -> tuple[float, int, int]:
    """Smallest clearance of ``points`` to the cylinder surfaces, the point and the obstacle."""
    if len(points) == 0 or len(radius_m) == 0:
        return np.inf, -1, -1
    c = np.linalg.norm(points[:, None] - centre_m[None], axis=-1) - radius_m[None]
    i, j = np.unravel_index(np.argmin(c), c.shape)
    return float(c[i, j]), int(i), int(j)


def feasibility_problems(mission: dict[str, Any], margin_m: float) -> list[str]:
    """Every breach of rules (a)-(d) in ``mission`` (a mission mapping), one line each
    naming the field; an empty list when the mission keeps them all."""
    need = float(mission.get("safety_distance_m", DEFAULT_SAFETY_DISTANCE_M)) + margin_m
    obstacles = mission.get("obstacles") or []
    centre = _vec([o["center_m"] for o in obstacles])
    radius = np.array([float(o["radius_m"]) for o in obstacles])
    problems: list[str] = []
    finals, starts, labels = [], [], []
    for gi, group in enumerate(mission["groups"]):
        vehicles = group["vehicles"]
        offsets = _vec([v.get("offset_m", [0.0, 0.0]) for v in vehicles])
        d, i, j = _closest_pair(offsets)
        if d < need:
            problems.append(
                f"groups[{gi}].vehicles[{i}].offset_m: slot {d:.2f} m from vehicles[{j}]'s (need {need:.2f} m)"
            )
        final = _vec(group["goal_m"]) + offsets
        c, i, k = _worst_clearance(final, centre, radius)
        if c < need:
            problems.append(
                f"groups[{gi}].goal_m: the final slot of vehicles[{i}] is {c:.2f} m from the "
                f"surface of obstacles[{k}] (need {need:.2f} m)"
            )
        finals.append(final)
        starts.append(_vec([v["position_m"] for v in vehicles]))
        labels += [f"groups[{gi}].vehicles[{k}]" for k in range(len(vehicles))]
    start = np.concatenate(starts)
    d, i, j = _closest_pair(start)
    if d < need:
        problems.append(f"{labels[i]}.position_m: {d:.2f} m from {labels[j]} (need {need:.2f} m)")
    c, i, k = _worst_clearance(start, centre, radius)
    if c < need:
        problems.append(f"{labels[i]}.position_m: {c:.2f} m from the surface of obstacles[{k}] (need {need:.2f} m)")
    for ga in range(len(finals)):
        for gb in range(ga + 1, len(finals)):
            d, _, _ = _closest_pair(finals[ga], finals[gb])
            if d < need:
                problems.append(
                    f"groups[{gb}].goal_m: a final slot is {d:.2f} m from one of groups[{ga}] (need {need:.2f} m)"
                )
    return problems
