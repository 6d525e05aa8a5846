"""Routes around the static obstacles: the shortest way from a UAV to its target.

The potential field steers locally; behind a wall or in a field of obstacles it has
local minima where the attraction and the repulsion cancel, and a UAV whose straight
line to its target is blocked stalls there (not in the paper, which flies past single
obstacles only). So the nominal velocity is steered along the shortest route instead:
the obstacles are grown by the safety distance (a UAV on the route keeps it), each grown
circle is circumscribed by a polygon of :data:`SIDES` corners a little farther out, and
the corners that see each other form a visibility graph whose shortest paths are
computed once per mission. A query joins the UAV and its target to the corners they
see; a clear straight line is its own route.

Everything is vectorised: the graph costs O(V^2 M) once (V corners, M obstacles), a
query O(M) per UAV, plus O(V M) for the UAVs whose straight line is blocked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import shortest_path

SIDES = 16
CORNER_MARGIN_M = 0.5  # corners sit this much beyond the grown circle (before circumscribing)
_EPS = 1e-6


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


def _blocked(a: np.ndarray, b: np.ndarray, centre: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Does segment a-b cross a grown circle? a, b (..., 2); centre (M, 2), radius (..., M)
    (broadcast against a's leading shape) -> (...) bool."""
    d = b - a
    length2 = np.einsum("...d,...d->...", d, d)[..., None]
    rel = centre - a[..., None, :]
    t = np.clip(np.einsum("...md,...d->...m", rel, d) / np.maximum(length2, _EPS), 0.0, 1.0)
    closest = a[..., None, :] + t[..., None] * d[..., None, :]
    gap2 = np.einsum("...md,...md->...m", closest - centre, closest - centre)
    return np.any(gap2 < radius * radius - _EPS, axis=-1)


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
        i, j = np.triu_indices(v, 1)
        clear = np.zeros(len(i), dtype=bool)
        for start in range(0, len(i), 4096):  # chunks keep the (pairs, M) temporaries small
            sl = slice(start, start + 4096)
            clear[sl] = ~_blocked(
                corners[i[sl]], corners[j[sl]], centre, np.broadcast_to(grown, (len(i[sl]), len(grown)))
            )
        length = np.linalg.norm(corners[i] - corners[j], axis=1)
        graph = np.zeros((v, v))
        graph[i[clear], j[clear]] = length[clear]
        dist = shortest_path(graph, method="D", directed=False)
    return RouteGraph(centre, grown, corners, dist)


def _local_radius(graph: RouteGraph, *points: np.ndarray) -> np.ndarray:
    """Grown radii (K, M) shrunk where a point sits inside (a UAV that breached a margin
    still has a route out, and a target next to an obstacle is still reachable)."""
    radius = np.broadcast_to(graph.radius_m, (len(points[0]), len(graph.radius_m))).copy()
    for p in points:
        radius = np.minimum(radius, np.linalg.norm(p[:, None] - graph.centre_m[None], axis=-1) - 1e-3)
    return np.maximum(radius, 0.0)


def route(graph: RouteGraph, pos_m: np.ndarray, target_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Direction (K, 2, unit) of the first leg and length (K,) of the shortest route from
    each of (K, 2) positions to its target. Where no route exists the straight line is
    returned (the potential field and the safety filter still act)."""
    pos = np.asarray(pos_m, dtype=float)
    target = np.asarray(target_m, dtype=float)
    delta = target - pos
    length = np.linalg.norm(delta, axis=1)
    direction = delta / np.maximum(length, _EPS)[:, None]
    if graph.empty or len(pos) == 0:
        return direction, length
    radius = _local_radius(graph, pos, target)
    blocked = np.flatnonzero(_blocked(pos, target, graph.centre_m, radius))
    if blocked.size == 0 or len(graph.corner_m) == 0:
        return direction, length
    p, q, r = pos[blocked], target[blocked], radius[blocked]
    corners = graph.corner_m
    seen_p = ~_blocked(
        np.broadcast_to(p[:, None], (len(p), len(corners), 2)),
        np.broadcast_to(corners[None], (len(p), len(corners), 2)),
        graph.centre_m,
        r[:, None, :],
    )
    seen_q = ~_blocked(
        np.broadcast_to(q[:, None], (len(q), len(corners), 2)),
        np.broadcast_to(corners[None], (len(q), len(corners), 2)),
        graph.centre_m,
        r[:, None, :],
    )
    ok = np.zeros(len(blocked), dtype=bool)
    first = np.zeros(len(blocked), dtype=int)
    best = np.full(len(blocked), np.inf)
    for k in range(len(blocked)):  # the blocked few; each a min-plus product over the corners seen
        va, vb = np.flatnonzero(seen_p[k]), np.flatnonzero(seen_q[k])
        if va.size == 0 or vb.size == 0:
            continue
        exit_len = np.linalg.norm(corners[vb] - q[k], axis=1)
        onward = np.min(graph.corner_dist_m[np.ix_(va, vb)] + exit_len[None], axis=1)
        total = np.linalg.norm(corners[va] - p[k], axis=1) + onward
        a = int(np.argmin(total))
        if np.isfinite(total[a]):
            ok[k], first[k], best[k] = True, va[a], total[a]
    leg = corners[first] - p
    leg_len = np.maximum(np.linalg.norm(leg, axis=1), _EPS)
    direction[blocked[ok]] = leg[ok] / leg_len[ok, None]
    length[blocked[ok]] = best[ok]
    return direction, length
