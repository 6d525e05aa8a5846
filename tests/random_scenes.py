"""Randomised missions for robustness tests: 8-16 UAVs in one to three groups,
scattered starts, obstacles on the way. Pure function of a seed."""

from __future__ import annotations

import numpy as np

from formation.mission import Mission, parse_mission

SLOTS = np.array([[0, 0], [-12, 0], [0, -12], [-12, -12], [-24, 0], [0, -24], [-24, -12], [-12, -24]], dtype=float)


def _rotate(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return points @ np.array([[c, s], [-s, c]])


def _scatter(rng: np.random.Generator, centre: np.ndarray, count: int, taken: list, spread: float) -> list:
    out = []
    while len(out) < count:
        p = centre + rng.uniform(-spread, spread, size=2)
        if all(np.linalg.norm(p - q) > 10.0 for q in taken + out):
            out.append(p)
    return out


def random_mission(seed: int) -> Mission:
    """A mission of 8-16 UAVs; groups start on a circle and fly across it."""
    rng = np.random.default_rng(seed)
    n_total = int(rng.integers(8, 17))
    n_groups = int(rng.integers(1, 4))
    sizes = np.full(n_groups, n_total // n_groups)
    sizes[: n_total % n_groups] += 1
    sizes = np.minimum(sizes, len(SLOTS))
    base = rng.uniform(0, 2 * np.pi)
    groups, taken = [], []
    sysid = 1
    for gi, size in enumerate(sizes):
        angle = base + 2 * np.pi * gi / n_groups + rng.uniform(-0.3, 0.3)
        start = 130.0 * np.array([np.cos(angle), np.sin(angle)])
        goal = -start + rng.uniform(-20, 20, size=2)
        heading = np.arctan2(*(goal - start)[::-1])
        offsets = _rotate(SLOTS[:size], heading - np.pi / 4)
        starts = _scatter(rng, start, int(size), taken, 30.0)
        taken += starts
        vehicles = []
        for k in range(int(size)):
            vehicles.append({
                "name": f"g{gi}_{k}", "role": "leader" if k == 0 else "follower",
                "position_m": [float(x) for x in starts[k]],
                "velocity_m_s": [float(x) for x in rng.uniform(-3, 3, size=2)],
                "offset_m": [float(x) for x in offsets[k]] if k else [0, 0], "sysid": sysid,
            })
            sysid += 1
        groups.append({"name": f"group{gi}", "goal_m": [float(x) for x in goal], "altitude_m": 10,
                       "topology": str(rng.choice(["complete", "ring", "chain", "star"])), "vehicles": vehicles})
    obstacles = []
    for _ in range(int(rng.integers(1, 5))):
        for _attempt in range(100):
            centre = rng.uniform(-70, 70, size=2)
            radius = float(rng.uniform(4, 12))
            clear_of_starts = all(np.linalg.norm(centre - q) > radius + 25 for q in taken)
            clear_of_goals = all(np.linalg.norm(centre - np.array(g["goal_m"])) > radius + 45 for g in groups)
            clear_of_others = all(np.linalg.norm(centre - np.array(o["center_m"])) > radius + o["radius_m"] + 20
                                  for o in obstacles)
            if clear_of_starts and clear_of_goals and clear_of_others:
                obstacles.append({"center_m": [float(x) for x in centre], "radius_m": radius})
                break
    return parse_mission({"scene": f"random-{seed}", "start": "airborne", "duration_s": 400, "hold_s": 5,
                          "groups": groups, "obstacles": obstacles})
