"""Seeded families of random missions: ``generate(family, seed)`` is a pure function that
returns a mission mapping (as read from YAML) for :func:`formation.mission.parse_mission`.

Each family draws from ``numpy.random.default_rng(seed)``; a candidate that breaks a
rule of :mod:`formation.feasibility` (with :data:`MARGIN_M`) is redrawn from the same
generator, so the result still depends on (family, seed) alone. docs/sweep.md lists
the families and their ranges. Every group flies at one mission-wide altitude (the
law is planar: equal heights are the hard case); the formation faces the direction
from its start to its goal (offsets are fixed in the mission frame, rotated once).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from formation.errors import FormationError
from formation.feasibility import feasibility_problems

SAFETY_M = 5.0  # every family keeps the mission default safety distance
MARGIN_M = 0.5  # rules of formation.feasibility hold with this much to spare
CRUISE_M_S = 3.0  # the default leader cruise speed, for the duration
MAX_DRAWS = 200
SHAPES = ("line", "column", "wedge", "grid")
TOPOLOGIES = ("complete", "ring", "chain", "star")


class FamilyError(FormationError):
    """A family name is unknown, or a family found no valid mission for a seed."""


Mission = dict[str, Any]


# ---------------------------------------------------------------- geometry


def _unit(angle_rad: float) -> np.ndarray:
    return np.array([math.cos(angle_rad), math.sin(angle_rad)])


def shape_offsets(shape: str, size: int, spacing_m: float, heading_rad: float) -> np.ndarray:
    """(size, 2) offsets from the leader (row 0, at (0, 0)), east-north, for a formation
    facing ``heading_rad``; neighbouring slots are exactly ``spacing_m`` apart.

    line: abreast, alternating left and right; column: in file behind the leader;
    wedge: a V behind the leader at 45 degrees; grid: rows of ceil(sqrt(size)) behind it."""
    k = np.arange(size)
    rank = np.ceil(k / 2.0)
    side = np.where(k % 2 == 1, 1.0, -1.0)
    if shape == "line":
        local = np.column_stack([np.zeros(size), side * rank])
    elif shape == "column":
        local = np.column_stack([-k, np.zeros(size)]).astype(float)
    elif shape == "wedge":
        local = np.column_stack([-rank, side * rank]) * math.sqrt(0.5)
    elif shape == "grid":
        width = math.ceil(math.sqrt(size))
        local = np.column_stack([-(k // width), k % width]).astype(float)
    else:
        raise FamilyError(f"unknown formation shape {shape!r}")
    forward, left = _unit(heading_rad), _unit(heading_rad + math.pi / 2)
    return spacing_m * (local[:, :1] * forward + local[:, 1:] * left)


def lateral_width(offsets_m: np.ndarray, heading_rad: float) -> float:
    """Extent of the slots across the direction of flight (m)."""
    across = offsets_m @ _unit(heading_rad + math.pi / 2)
    return float(np.ptp(across))


def approach_distance(points_m: np.ndarray, direction: np.ndarray, reach_m: float) -> float:
    """Largest t such that some point of ``points_m`` is exactly ``reach_m`` from t * direction
    and none is closer: how far along a unit ``direction`` a body sits when it touches
    the reach of the nearest point, coming from far away."""
    along = points_m @ direction
    disc = reach_m**2 - (points_m**2).sum(axis=1) + along**2
    ok = disc >= 0
    return float(np.max(along[ok] + np.sqrt(disc[ok]))) if ok.any() else 0.0


def _r(values: Any) -> list[float]:
    """Plain floats rounded to the millimetre (mission files stay readable and round-trip)."""
    return [_mm(x) for x in np.ravel(values)]


def _mm(value: float) -> float:
    """A plain float rounded to the millimetre."""
    return round(float(value), 3)


# ---------------------------------------------------------------- building blocks


def _starts(
    rng: np.random.Generator, centre_m: np.ndarray, offsets_m: np.ndarray, style: str, taken: list[np.ndarray]
) -> list[np.ndarray] | None:
    """Starting positions: "formed" (slots around the centre, +-1.5 m) or "scattered" (a disc
    around it), all at least the safety distance + 1 m from each other and from ``taken``."""
    need = SAFETY_M + MARGIN_M + 1.0
    spread = max(25.0, 1.2 * float(np.linalg.norm(offsets_m, axis=1).max()))
    out: list[np.ndarray] = []
    for slot in offsets_m:
        for _ in range(500):
            if style == "formed":
                p = centre_m + slot + rng.uniform(-1.5, 1.5, size=2)
            else:
                p = centre_m + rng.uniform(-spread, spread, size=2)
            if all(np.linalg.norm(p - q) >= need for q in taken + out):
                out.append(p)
                break
        else:
            return None
    taken += out
    return out


def _group(
    rng: np.random.Generator,
    gi: int,
    start_m: np.ndarray,
    goal_m: np.ndarray,
    offsets_m: np.ndarray,
    start_mode: str,
    altitude_m: float,
    taken: list[np.ndarray],
) -> dict | None:
    """Group ``gi`` (mapping), its vehicles starting formed or scattered (drawn) about ``start_m``."""
    starts = _starts(rng, start_m, offsets_m, str(rng.choice(["formed", "scattered"])), taken)
    if starts is None:
        return None
    vehicles = []
    for k, p in enumerate(starts):
        vel = rng.uniform(-2.0, 2.0, size=2) if start_mode == "airborne" else np.zeros(2)
        vehicles.append(
            {
                "name": f"g{gi}_{k}",
                "role": "leader" if k == 0 else "follower",
                "position_m": _r(p),
                "velocity_m_s": _r(vel),
                "offset_m": _r(offsets_m[k]) if k else [0.0, 0.0],
            }
        )
    return {
        "name": f"group{gi}",
        "goal_m": _r(goal_m),
        "altitude_m": _mm(altitude_m),
        "topology": str(rng.choice(TOPOLOGIES)),
        "vehicles": vehicles,
    }


def _place_obstacles(
    rng: np.random.Generator,
    count: int,
    sample: Callable[[], np.ndarray],
    radius_m: tuple[float, float],
    keep_clear: np.ndarray,
    clear_m: float,
    gap_m: float,
    existing: list[dict] | None = None,
) -> list[dict] | None:
    """``count`` cylinders at centres drawn by ``sample``: clear of the points ``keep_clear`` by
    ``clear_m`` (surface) and of each other by a surface gap of ``gap_m``; None if they do not fit."""
    out = list(existing or [])
    placed = 0
    for _ in range(200 * count):
        if placed == count:
            break
        c, r = sample(), float(rng.uniform(*radius_m))
        if len(keep_clear) and np.min(np.linalg.norm(keep_clear - c, axis=1)) - r < clear_m:
            continue
        if any(np.linalg.norm(c - np.array(o["center_m"])) - r - o["radius_m"] < gap_m for o in out):
            continue
        out.append({"center_m": _r(c), "radius_m": _mm(r)})
        placed += 1
    return out if placed == count else None


def _points(groups: list[dict]) -> np.ndarray:
    """Every starting position and final slot of the groups, (P, 2)."""
    pts = []
    for g in groups:
        for v in g["vehicles"]:
            pts += [v["position_m"], np.add(g["goal_m"], v["offset_m"])]
    return np.array(pts, dtype=float).reshape(-1, 2)


def _mission(groups: list[dict], obstacles: list[dict], start_mode: str) -> Mission:
    """The mission mapping; duration: a minute plus 1.8 times the longest leader's flight at cruise."""
    longest = max(np.linalg.norm(np.subtract(g["goal_m"], g["vehicles"][0]["position_m"])) for g in groups)
    return {
        "scene": "",
        "start": start_mode,
        "end": "land" if start_mode == "ground" else "hold",
        "duration_s": float(math.ceil(60.0 + 1.8 * longest / CRUISE_M_S)),
        "hold_s": 5.0,
        "safety_distance_m": SAFETY_M,
        "groups": groups,
        "obstacles": obstacles,
    }


def _draw_formation(
    rng: np.random.Generator,
    heading: float,
    sizes: tuple[int, int],
    spacing: tuple[float, float],
    shapes: tuple[str, ...] = SHAPES,
) -> np.ndarray:
    size = int(rng.integers(sizes[0], sizes[1] + 1))
    return shape_offsets(str(rng.choice(shapes)), size, float(rng.uniform(*spacing)), heading)


def _through_centre(
    rng: np.random.Generator,
    n_groups: int,
    radius_m: tuple[float, float],
    goal_jitter_m: float,
    sizes: tuple[int, int],
    spacing: tuple[float, float],
    start_mode: str,
    altitude_m: float,
) -> list[dict] | None:
    """Groups starting on a circle (evenly spread, each moved by up to 15 % of its share of the
    circle either way) and flying across it, through its centre, to the far side (goals
    jittered by up to ``goal_jitter_m`` on each axis)."""
    centre = rng.uniform(-20.0, 20.0, size=2)
    base = rng.uniform(0.0, 2 * math.pi)
    groups: list[dict] = []
    taken: list[np.ndarray] = []
    for gi in range(n_groups):
        angle = base + 2 * math.pi * gi / n_groups + rng.uniform(-0.3, 0.3) * math.pi / n_groups
        r = rng.uniform(*radius_m)
        start = centre + r * _unit(angle)
        goal = centre - r * _unit(angle) + rng.uniform(-goal_jitter_m, goal_jitter_m, size=2)
        heading = math.atan2(*(goal - start)[::-1])
        group = _group(
            rng, gi, start, goal, _draw_formation(rng, heading, sizes, spacing), start_mode, altitude_m, taken
        )
        if group is None:
            return None
        groups.append(group)
    return groups


def _start_mode(rng: np.random.Generator) -> str:
    return str(rng.choice(["airborne", "ground"]))


# ---------------------------------------------------------------- the families


def crossing(rng: np.random.Generator) -> Mission | None:
    """2-6 groups of 2-5 crossing through one point (head-on for two, at angles for more),
    each holding on the far side of a circle of radius 90-140 m."""
    mode, alt = _start_mode(rng), float(rng.uniform(10, 30))
    groups = _through_centre(rng, int(rng.integers(2, 7)), (90.0, 140.0), 0.0, (2, 5), (12.0, 18.0), mode, alt)
    return None if groups is None else _mission(groups, [], mode)


def obstacle_field(rng: np.random.Generator) -> Mission | None:
    """1-2 groups of 3-6 (the second flies the other way on a lane 20-40 m aside) through a field
    of N+1 to 2N cylinders (N UAVs; radius 2-6 m, surface gaps >= 11 m) between start and goal."""
    mode, alt = _start_mode(rng), float(rng.uniform(10, 30))
    heading, length = rng.uniform(0, 2 * math.pi), rng.uniform(180.0, 240.0)
    along, across = _unit(heading), _unit(heading + math.pi / 2)
    mid = rng.uniform(-20.0, 20.0, size=2)
    groups: list[dict] = []
    taken: list[np.ndarray] = []
    for gi in range(int(rng.integers(1, 3))):
        sign = 1.0 if gi == 0 else -1.0
        lane = 0.0 if gi == 0 else rng.choice([-1.0, 1.0]) * rng.uniform(20.0, 40.0)
        start, goal = mid - sign * length / 2 * along + lane * across, mid + sign * length / 2 * along + lane * across
        offsets = _draw_formation(rng, heading if gi == 0 else heading + math.pi, (3, 6), (12.0, 18.0))
        group = _group(rng, gi, start, goal, offsets, mode, alt, taken)
        if group is None:
            return None
        groups.append(group)
    n_uavs = sum(len(g["vehicles"]) for g in groups)
    count = n_uavs + int(rng.integers(1, n_uavs + 1))

    def sample() -> np.ndarray:
        return mid + rng.uniform(-0.3, 0.3) * length * along + rng.uniform(-60.0, 60.0) * across

    obstacles = _place_obstacles(rng, count, sample, (2.0, 6.0), _points(groups), 20.0, 2 * (SAFETY_M + MARGIN_M))
    return None if obstacles is None else _mission(groups, obstacles, mode)


def _wall(
    centre: np.ndarray,
    across: np.ndarray,
    extent: tuple[float, float],
    gaps: list[tuple[float, float]],
    radius_m: float,
) -> list[dict]:
    """Cylinders of radius ``radius_m`` touching along a line (``across``, from -extent[0] to
    +extent[1] about ``centre``), except in the ``gaps`` (intervals along that line)."""
    edges = [-extent[0]] + [x for lo, hi in sorted(gaps) for x in (lo, hi)] + [extent[1]]
    out = []
    for a, b in zip(edges[::2], edges[1::2]):
        n = max(1, math.ceil((b - a) / (2 * radius_m)))
        r = min(radius_m, (b - a) / 2)
        for c in np.linspace(a + r, b - r, n) if n > 1 else [(a + b) / 2]:
            out.append({"center_m": _r(centre + c * across), "radius_m": _mm(r)})
    return out


def gap(rng: np.random.Generator) -> Mission | None:
    """One group of 3-6 abreast or in a wedge (a second, with probability 0.3, the other way on a
    lane 30-50 m aside) meets a wall of touching cylinders (radius 3-6 m) across its path, with
    1-2 gaps narrower than the formation (11 m to min(15 m, width - 1 m)); the wall ends 15-60 m
    beyond the formation's half-width on each side, so it can squeeze through or go round."""
    mode, alt = _start_mode(rng), float(rng.uniform(10, 30))
    heading, length = rng.uniform(0, 2 * math.pi), rng.uniform(160.0, 220.0)
    along, across = _unit(heading), _unit(heading + math.pi / 2)
    mid = rng.uniform(-20.0, 20.0, size=2)
    offsets = _draw_formation(rng, heading, (3, 6), (12.0, 18.0), ("line", "wedge"))
    width = lateral_width(offsets, heading)
    g_min = 2 * (SAFETY_M + MARGIN_M)
    if width - 1.0 <= g_min:
        return None
    g = rng.uniform(g_min, min(3 * SAFETY_M, width - 1.0))
    first = rng.uniform(-15.0, 15.0)
    gaps = [(first - g / 2, first + g / 2)]
    if rng.random() < 0.5:
        second = first + rng.choice([-1.0, 1.0]) * rng.uniform(g + 15.0, g + 35.0)
        gaps.append((second - g / 2, second + g / 2))
    extent = (width / 2 + rng.uniform(15, 60), width / 2 + rng.uniform(15, 60))
    if min(lo for lo, _ in gaps) < -extent[0] + 6 or max(hi for _, hi in gaps) > extent[1] - 6:
        return None
    wall_at = mid + rng.uniform(-15.0, 15.0) * along
    obstacles = _wall(wall_at, across, extent, gaps, float(rng.uniform(3.0, 6.0)))
    taken: list[np.ndarray] = []
    groups = [_group(rng, 0, mid - length / 2 * along, mid + length / 2 * along, offsets, mode, alt, taken)]
    if rng.random() < 0.3:
        lane = rng.choice([-1.0, 1.0]) * rng.uniform(30.0, 50.0) * across
        back = _draw_formation(rng, heading + math.pi, (2, 4), (12.0, 18.0))
        groups.append(
            _group(rng, 1, mid + length / 2 * along + lane, mid - length / 2 * along + lane, back, mode, alt, taken)
        )
    flown = [g for g in groups if g is not None]
    return _mission(flown, obstacles, mode) if len(flown) == len(groups) else None


def beside(rng: np.random.Generator) -> Mission | None:
    """2-3 groups of 2-5 whose hold points sit right beside each other and beside obstacles
    (radius 3-10 m): the nearest final slots of neighbouring groups, and of a group and its
    obstacle, are the safety distance + 0.55 to 2.5 m apart. Groups arrive from 120-180 m away,
    from random directions; 0-2 further obstacles lie on the approach."""
    mode, alt = _start_mode(rng), float(rng.uniform(10, 30))
    n_groups = int(rng.integers(2, 4))
    headings = rng.uniform(0, 2 * math.pi, size=n_groups)
    offsets = [_draw_formation(rng, h, (2, 5), (12.0, 18.0)) for h in headings]
    goals = [rng.uniform(-20.0, 20.0, size=2)]
    for gi in range(1, n_groups):
        nxt = int(rng.integers(0, gi))  # beside one of the groups placed so far
        pair = (offsets[nxt][:, None] - offsets[gi][None]).reshape(-1, 2)
        d = _unit(rng.uniform(0, 2 * math.pi))
        goals.append(goals[nxt] + approach_distance(pair, d, SAFETY_M + rng.uniform(MARGIN_M + 0.05, 2.5)) * d)
    obstacles = []
    for gi in range(n_groups):
        if gi and rng.random() < 0.5:
            continue
        d, r = _unit(rng.uniform(0, 2 * math.pi)), float(rng.uniform(3.0, 10.0))
        reach = r + SAFETY_M + rng.uniform(MARGIN_M + 0.05, 2.5)
        obstacles.append({"center_m": _r(goals[gi] + approach_distance(offsets[gi], d, reach) * d), "radius_m": _mm(r)})
    groups: list[dict] = []
    taken: list[np.ndarray] = []
    for gi in range(n_groups):
        start = goals[gi] - rng.uniform(120.0, 180.0) * _unit(headings[gi])
        group = _group(rng, gi, start, goals[gi], offsets[gi], mode, alt, taken)
        if group is None:
            return None
        groups.append(group)
    lo, hi = np.min(_points(groups), axis=0), np.max(_points(groups), axis=0)
    placed = _place_obstacles(
        rng,
        int(rng.integers(0, 3)),
        lambda: rng.uniform(lo, hi),
        (3.0, 8.0),
        _points(groups),
        15.0,
        2 * (SAFETY_M + MARGIN_M),
        obstacles,
    )
    return None if placed is None else _mission(groups, placed, mode)


def tight(rng: np.random.Generator) -> Mission | None:
    """1-3 groups of 4-8 with formation spacing 10.1-12 m (2.02-2.4 safety distances) crossing a
    circle of radius 90-130 m through its centre (goals jittered +-15 m), 0-3 obstacles of radius
    3-8 m within 50 m of the centre."""
    mode, alt = _start_mode(rng), float(rng.uniform(10, 30))
    spacing = (2.02 * SAFETY_M, 2.4 * SAFETY_M)
    groups = _through_centre(rng, int(rng.integers(1, 4)), (90.0, 130.0), 15.0, (4, 8), spacing, mode, alt)
    if groups is None:
        return None
    centre = np.mean([g["goal_m"] for g in groups] + [g["vehicles"][0]["position_m"] for g in groups], axis=0)
    obstacles = _place_obstacles(
        rng,
        int(rng.integers(0, 4)),
        lambda: centre + rng.uniform(-50, 50, size=2),
        (3.0, 8.0),
        _points(groups),
        15.0,
        2 * (SAFETY_M + MARGIN_M),
    )
    return None if obstacles is None else _mission(groups, obstacles, mode)


def group_sizes(rng: np.random.Generator, n_uavs: int, max_size: int = 16) -> list[int]:
    """Sizes of ceil(N/max)..min(8, N/2) groups of 2..max_size UAVs adding up to N (N >= 4)."""
    n_groups = int(rng.integers(math.ceil(n_uavs / max_size), min(8, n_uavs // 2) + 1))
    sizes = np.full(n_groups, 2)
    for _ in range(n_uavs - 2 * n_groups):
        room = np.flatnonzero(sizes < max_size)
        sizes[rng.choice(room)] += 1
    return [int(s) for s in sizes]


def large(rng: np.random.Generator) -> Mission | None:
    """4-64 UAVs (uniform) in groups of 2-16 (grids above 6), crossing a circle of radius
    120 m + 30 m per group through its centre (goals jittered +-20 m); 0-4 obstacles of radius
    3-10 m within 60 m of the centre."""
    mode, alt = _start_mode(rng), float(rng.uniform(10, 30))
    sizes = group_sizes(rng, int(rng.integers(4, 65)))
    centre = rng.uniform(-20.0, 20.0, size=2)
    base = rng.uniform(0.0, 2 * math.pi)
    radius = 120.0 + 30.0 * len(sizes)
    groups: list[dict] = []
    taken: list[np.ndarray] = []
    for gi, size in enumerate(sizes):
        angle = base + 2 * math.pi * gi / len(sizes) + rng.uniform(-0.3, 0.3) * math.pi / len(sizes)
        start = centre + radius * _unit(angle)
        goal = centre - radius * _unit(angle) + rng.uniform(-20.0, 20.0, size=2)
        heading = math.atan2(*(goal - start)[::-1])
        shape = "grid" if size > 6 else str(rng.choice(SHAPES))
        group = _group(
            rng, gi, start, goal, shape_offsets(shape, size, float(rng.uniform(12.0, 18.0)), heading), mode, alt, taken
        )
        if group is None:
            return None
        groups.append(group)
    obstacles = _place_obstacles(
        rng,
        int(rng.integers(0, 5)),
        lambda: centre + rng.uniform(-60, 60, size=2),
        (3.0, 10.0),
        _points(groups),
        15.0,
        2 * (SAFETY_M + MARGIN_M),
    )
    return None if obstacles is None else _mission(groups, obstacles, mode)


RANDOM_SLOTS = np.array(
    [[0, 0], [-12, 0], [0, -12], [-12, -12], [-24, 0], [0, -24], [-24, -12], [-12, -24]], dtype=float
)


def random_crossing(rng: np.random.Generator) -> Mission | None:
    """The robustness scenes of the tests: 8-16 UAVs in 1-3 groups (grid slots 12 m apart),
    starting scattered on a circle of radius 130 m and flying across it (goals jittered
    +-20 m), 1-4 obstacles of radius 4-12 m within 70 m of the centre; airborne."""
    n_total = int(rng.integers(8, 17))
    n_groups = int(rng.integers(1, 4))
    sizes = np.full(n_groups, n_total // n_groups)
    sizes[: n_total % n_groups] += 1
    sizes = np.minimum(sizes, len(RANDOM_SLOTS))
    base = rng.uniform(0, 2 * np.pi)
    groups: list[dict] = []
    taken: list[np.ndarray] = []
    sysid = 1
    for gi, size in enumerate(sizes):
        angle = base + 2 * np.pi * gi / n_groups + rng.uniform(-0.3, 0.3)
        start = 130.0 * np.array([np.cos(angle), np.sin(angle)])
        goal = -start + rng.uniform(-20, 20, size=2)
        heading = np.arctan2(*(goal - start)[::-1])
        c, s = np.cos(heading - np.pi / 4), np.sin(heading - np.pi / 4)
        offsets = RANDOM_SLOTS[:size] @ np.array([[c, s], [-s, c]])
        starts: list[np.ndarray] = []
        while len(starts) < size:
            p = start + rng.uniform(-30.0, 30.0, size=2)
            if all(np.linalg.norm(p - q) > 10.0 for q in taken + starts):
                starts.append(p)
        taken += starts
        vehicles = []
        for k in range(int(size)):
            vehicles.append(
                {
                    "name": f"g{gi}_{k}",
                    "role": "leader" if k == 0 else "follower",
                    "position_m": _r(starts[k]),
                    "velocity_m_s": _r(rng.uniform(-3, 3, size=2)),
                    "offset_m": _r(offsets[k]) if k else [0.0, 0.0],
                    "sysid": sysid,
                }
            )
            sysid += 1
        groups.append(
            {
                "name": f"group{gi}",
                "goal_m": _r(goal),
                "altitude_m": 10.0,
                "topology": str(rng.choice(list(TOPOLOGIES))),
                "vehicles": vehicles,
            }
        )
    obstacles: list[dict] = []
    for _ in range(int(rng.integers(1, 5))):
        for _attempt in range(100):
            centre = rng.uniform(-70, 70, size=2)
            radius = float(rng.uniform(4, 12))
            clear_of_starts = all(np.linalg.norm(centre - q) > radius + 25 for q in taken)
            clear_of_goals = all(np.linalg.norm(centre - np.array(g["goal_m"])) > radius + 45 for g in groups)
            clear_of_others = all(
                np.linalg.norm(centre - np.array(o["center_m"])) > radius + o["radius_m"] + 20 for o in obstacles
            )
            if clear_of_starts and clear_of_goals and clear_of_others:
                obstacles.append({"center_m": _r(centre), "radius_m": _mm(radius)})
                break
    return {
        "scene": "",
        "start": "airborne",
        "duration_s": 400.0,
        "hold_s": 5.0,
        "groups": groups,
        "obstacles": obstacles,
    }


FAMILIES: dict[str, Callable[[np.random.Generator], Mission | None]] = {
    "crossing": crossing,
    "obstacle-field": obstacle_field,
    "gap": gap,
    "beside": beside,
    "tight": tight,
    "large": large,
    "random": random_crossing,
}


def generate(family: str, seed: int) -> Mission:
    """The mission of ``family`` for ``seed`` (scene "<family>-<seed>"), checked against
    :func:`formation.feasibility.feasibility_problems` with :data:`MARGIN_M`."""
    if family not in FAMILIES:
        raise FamilyError(f"unknown family {family!r} (known: {', '.join(FAMILIES)})")
    rng = np.random.default_rng(seed)
    problem = "no candidate fitted"
    for _ in range(MAX_DRAWS):
        mission = FAMILIES[family](rng)
        if mission is None:
            continue
        problems = feasibility_problems(mission, MARGIN_M)
        if not problems:
            mission["scene"] = f"{family}-{seed}"
            return mission
        problem = problems[0]
    raise FamilyError(f"family {family}, seed {seed}: no valid mission in {MAX_DRAWS} draws (last: {problem})")
