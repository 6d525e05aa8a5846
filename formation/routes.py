"""Routes around the static obstacles: the shortest way from a UAV to its target.

The potential field steers locally; behind a wall or in a field of obstacles it has
local minima where the attraction and the repulsion cancel, and a UAV whose straight
line to its target is blocked stalls there (not in the paper, which flies past single
obstacles only). So the nominal velocity is steered along the shortest route instead:
the obstacles are grown by the safety distance (a UAV on the route keeps it), each grown
circle is circumscribed by a polygon of :data:`SIDES` corners a little farther out, and
the corners that see each other form a visibility graph whose shortest paths are
computed once per mission (:func:`build`, O(V^2 M) for V corners and M obstacles, the
visibility test the tick's: formation.kernels.geometry.corner_graph). Each
tick's query (formation.kernels.geometry.route) joins the UAV and its target to the
corners they see; a clear straight line is its own route: O(M) per UAV, plus O(V M) for
the UAVs whose straight line is blocked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import shortest_path

from formation.kernels.base import f64
from formation.kernels.geometry import ROUTE_EPS, corner_graph

SIDES = 16
CORNER_MARGIN_M = 0.5  # corners sit this much beyond the grown circle (before circumscribing)


@dataclass(frozen=True)
class RouteGraph:
    """Grown obstacles (centres (M, 2), radii (M,)), usable corners (V, 2) and the
    shortest route lengths between corners (V, V), inf where none exists."""

    centre_m: np.ndarray
    radius_m: np.ndarray
    corner_m: np.ndarray
    corner_dist_m: np.ndarray

    @property
    def empty(self) -> bool:
        return len(self.radius_m) == 0


def build(centre_m: np.ndarray, radius_m: np.ndarray, clearance_m: float) -> RouteGraph:
    """The route graph of cylinders (centre, radius) grown by ``clearance_m``."""
    centre = np.asarray(centre_m, dtype=float).reshape(-1, 2)
    grown = np.asarray(radius_m, dtype=float) + clearance_m
    if len(grown) == 0:
        return RouteGraph(centre, grown, np.zeros((0, 2)), np.zeros((0, 0)))
    angle = 2.0 * np.pi * (np.arange(SIDES) + 0.5) / SIDES
    ring = (grown + CORNER_MARGIN_M)[:, None, None] / np.cos(np.pi / SIDES)
    corners = (centre[:, None, :] + ring * np.stack([np.cos(angle), np.sin(angle)], -1)[None]).reshape(-1, 2)
    inside = np.linalg.norm(corners[:, None] - centre[None], axis=-1) < grown[None]
    corners = corners[~inside.any(axis=1)]
    v = len(corners)
    dist = np.full((v, v), np.inf)
    if v:
        graph = corner_graph(f64(corners), f64(centre), f64(grown), ROUTE_EPS)
        dist = shortest_path(graph, method="D", directed=False)
    return RouteGraph(centre, grown, corners, dist)
