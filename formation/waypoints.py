"""A leader's route of waypoints before its goal (a mission's ``waypoints_m``, a QGroundControl
plan's mission items): which point each companion-steered leader is steered to now.

The law steers a leader to its group's goal (plan.goals_m); with waypoints, the goal of the
law's plan is the group's current waypoint, and the hold is still judged at the real goal.
A leader within ``leader.waypoint_radius_m`` of its current waypoint (its horizontal
position) goes on to the next; the last point is the goal itself, which it never passes.
Pure functions of arrays: the shells (the live loop, the offline loop) keep the index.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from formation.plan import FormationPlan


def route_points(plan: FormationPlan, waypoints_m: tuple[tuple[tuple[float, float], ...], ...]) -> list[np.ndarray]:
    """Each group's points to fly through, (K_g + 1, 2): its waypoints, then its goal."""
    out = []
    for g, points in enumerate(waypoints_m):
        goal = plan.goals_m[np.flatnonzero(plan.group_index == g)[0]]
        out.append(np.vstack([np.asarray(points, dtype=float).reshape(-1, 2), goal[None]]))
    return out


def leader_rows(plan: FormationPlan) -> np.ndarray:
    """The row (G,) of each group's leader."""
    groups = int(plan.group_index.max()) + 1 if plan.n else 0
    return np.array([np.flatnonzero(plan.is_leader & (plan.group_index == g))[0] for g in range(groups)], dtype=int)


def advance(routes: list[np.ndarray], index: np.ndarray, leader_xy: np.ndarray, radius_m: float) -> np.ndarray:
    """The index (G,) of each group's current point, moved on past every point its leader
    (``leader_xy`` (G, 2); NaN: not heard, stays) is within ``radius_m`` of; never past the goal."""
    index = np.array(index, dtype=int)
    for g, pts in enumerate(routes):
        while index[g] < len(pts) - 1 and np.hypot(*(leader_xy[g] - pts[index[g]])) <= radius_m:
            index[g] += 1
    return index


def steered_plan(plan: FormationPlan, routes: list[np.ndarray], index: np.ndarray) -> FormationPlan:
    """``plan`` with each group's goal the group's current point (the same plan when all are at the goal)."""
    goals = np.array([routes[g][index[g]] for g in plan.group_index], dtype=float)
    if np.array_equal(goals, plan.goals_m):
        return plan
    return replace(plan, goals_m=goals)
