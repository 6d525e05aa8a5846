"""Geometry per tick: which bodies are near each UAV (the pairs of formation.pairs.Pairs,
from a uniform grid, so the cost grows with the close pairs, not with N^2) and the first
leg of each UAV's shortest route around the static obstacles (the graph of
formation.routes.build, whose visibility test is :func:`corner_graph`'s, the same as the
tick's)."""

from __future__ import annotations

import math

import numpy as np

from formation.kernels.base import jit
from formation.kernels.field import eq18_sigma

PAIRS_PER_UAV = 16  # room first made for the pairs (one search; a denser crowd searches twice)
ROUTE_EPS = 1e-6  # of the routes' visibility tests (m^2) and of a leg's length (m)


@jit
def _uav_pairs(pos2: np.ndarray, known: np.ndarray, reach: float, a: np.ndarray, b: np.ndarray) -> int:
    """Pairs (a, b), a < b, of known UAVs at most ``reach`` apart (as scipy's query_pairs):
    a grid of reach-sized cells sorted column by column; each UAV is checked against the
    rest of its cell, the cell above and the three of the next column (each pair once).
    Returns their number, filling a and b as far as they reach."""
    m = known.shape[0]
    if m < 2:
        return 0
    px, py = pos2[known, 0], pos2[known, 1]
    cell = reach * (1.0 + 1e-9)  # two UAVs within reach are never two cells apart, whatever the rounding
    cx = np.floor((px - px.min()) / cell).astype(np.int64)
    cy = np.floor((py - py.min()) / cell).astype(np.int64)
    stride = cy.max() + 2  # a cell's neighbours never wrap onto an occupied cell of another column
    key = cx * stride + cy
    order = np.argsort(key)
    sk, sx, sy, si = key[order], px[order], py[order], known[order]
    r2 = reach * reach
    count = 0
    for u in range(m):
        k = sk[u]
        for column in range(2):
            if column == 0:
                v, last = u + 1, k + 1
            else:  # the first UAV at or after cell k + stride - 1
                lo, hi, want, last = u + 1, m, k + stride - 1, k + stride + 1
                while lo < hi:
                    mid = (lo + hi) // 2
                    if sk[mid] < want:
                        lo = mid + 1
                    else:
                        hi = mid
                v = lo
            while v < m and sk[v] <= last:
                ex, ey = sx[v] - sx[u], sy[v] - sy[u]
                if ex * ex + ey * ey <= r2:
                    if count < a.shape[0]:
                        a[count], b[count] = min(si[u], si[v]), max(si[u], si[v])
                    count += 1
                v += 1
    return count


@jit
def _obstacle_pairs(
    pos2: np.ndarray, known: np.ndarray, centre: np.ndarray, reach: np.ndarray, a: np.ndarray, b: np.ndarray
) -> int:
    """(UAV, obstacle) pairs closer than the obstacle's reach, by obstacle, then by UAV."""
    count = 0
    for j in range(centre.shape[0]):
        for i in known:
            ex, ey = pos2[i, 0] - centre[j, 0], pos2[i, 1] - centre[j, 1]
            if math.sqrt(ex * ex + ey * ey) < reach[j]:
                if count < a.shape[0]:
                    a[count], b[count] = i, j
                count += 1
    return count


@jit
def _assemble_pairs(
    pos2: np.ndarray,
    oi: np.ndarray,
    oj: np.ndarray,
    ua: np.ndarray,
    ub: np.ndarray,
    obstacle_centre: np.ndarray,
    obstacle_radius: np.ndarray,
    group_index: np.ndarray,
    r_u: float,
    sigma_obstacle: float,
    sigma_uav: float,
    sigma_mate: float,
    scale_sigma: bool,
    kinds: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    n_obs, n_uav = oi.shape[0], ua.shape[0]
    total = n_obs + 2 * n_uav
    uav, kind, other = np.empty(total, np.int64), np.empty(total, np.int64), np.empty(total, np.int64)
    centre, radius, sigma = np.empty((total, 2)), np.empty(total), np.empty(total)
    for p in range(total):
        if p < n_obs:
            i, j = oi[p], oj[p]
            kind[p], radius[p], sig = kinds[0], obstacle_radius[j], sigma_obstacle
            centre[p, 0], centre[p, 1] = obstacle_centre[j, 0], obstacle_centre[j, 1]
        else:
            q = p - n_obs
            i, j = (ua[q], ub[q]) if q < n_uav else (ub[q - n_uav], ua[q - n_uav])  # both ways, as uav_pairs
            mate = group_index[i] == group_index[j]
            kind[p], radius[p], sig = (kinds[2] if mate else kinds[1]), r_u, (sigma_mate if mate else sigma_uav)
            centre[p, 0], centre[p, 1] = pos2[j, 0], pos2[j, 1]
        uav[p], other[p] = i, j
        sigma[p] = eq18_sigma(sig, radius[p]) if scale_sigma else sig  # the paper's eq 18 takes sigma as it is
    return uav, kind, other, centre, radius, sigma


@jit
def grid_pairs(
    pos2: np.ndarray,
    known: np.ndarray,
    obstacle_centre: np.ndarray,
    obstacle_radius: np.ndarray,
    reach_obstacle: np.ndarray,
    reach_uav: float,
    group_index: np.ndarray,
    r_u: float,
    sigmas: tuple[float, float, float],
    scale_sigma: bool,
    kinds: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The arrays of formation.pairs.Pairs (uav, kind, other, centre, radius, sigma) of the
    ``known`` UAVs: each static obstacle within its ``reach_obstacle`` of a UAV and each
    pair of UAVs within ``reach_uav`` (formation.pairs.reach), found through a uniform grid
    of cells one reach wide; the obstacles' pairs first, then the UAV pairs (a, b) then
    (b, a). ``sigmas``: obstacle, other UAV, mate; ``kinds``: the
    codes of OBSTACLE, OTHER_UAV, MATE. Each search runs again with room for all where the
    first guess of PAIRS_PER_UAV a UAV fell short."""
    capacity = PAIRS_PER_UAV * known.shape[0]
    oi, oj = np.empty(capacity, dtype=np.int64), np.empty(capacity, dtype=np.int64)
    n_obs = _obstacle_pairs(pos2, known, obstacle_centre, reach_obstacle, oi, oj)
    if n_obs > capacity:
        oi, oj = np.empty(n_obs, dtype=np.int64), np.empty(n_obs, dtype=np.int64)
        _obstacle_pairs(pos2, known, obstacle_centre, reach_obstacle, oi, oj)
    ua, ub = np.empty(capacity, dtype=np.int64), np.empty(capacity, dtype=np.int64)
    n_uav = _uav_pairs(pos2, known, reach_uav, ua, ub)
    if n_uav > capacity:
        ua, ub = np.empty(n_uav, dtype=np.int64), np.empty(n_uav, dtype=np.int64)
        _uav_pairs(pos2, known, reach_uav, ua, ub)
    return _assemble_pairs(
        pos2, oi[:n_obs], oj[:n_obs], ua[:n_uav], ub[:n_uav], obstacle_centre, obstacle_radius, group_index, r_u,
        sigmas[0], sigmas[1], sigmas[2], scale_sigma, kinds,
    )  # fmt: skip


@jit
def _segment_blocked(
    ax: float, ay: float, bx: float, by: float, centre: np.ndarray, radius: np.ndarray, eps: float
) -> bool:
    """Does segment a-b cross a circle (centre, radius), by more than ``eps``?"""
    dx, dy = bx - ax, by - ay
    length2 = max(dx * dx + dy * dy, eps)
    for m in range(centre.shape[0]):
        t = ((centre[m, 0] - ax) * dx + (centre[m, 1] - ay) * dy) / length2
        t = min(max(t, 0.0), 1.0)
        gx = (ax + t * dx) - centre[m, 0]
        gy = (ay + t * dy) - centre[m, 1]
        if gx * gx + gy * gy < radius[m] * radius[m] - eps:
            return True
    return False


@jit
def corner_graph(corner: np.ndarray, centre: np.ndarray, grown: np.ndarray, eps: float) -> np.ndarray:
    """The visibility graph of the corners (V, 2) around the grown circles (centre, grown):
    (V, V), the length of each pair a < b whose segment crosses no circle, else 0."""
    v = corner.shape[0]
    graph = np.zeros((v, v))
    for a in range(v):
        for b in range(a + 1, v):
            ax, ay, bx, by = corner[a, 0], corner[a, 1], corner[b, 0], corner[b, 1]
            if not _segment_blocked(ax, ay, bx, by, centre, grown, eps):
                graph[a, b] = math.sqrt((bx - ax) * (bx - ax) + (by - ay) * (by - ay))
    return graph


@jit
def route(
    centre: np.ndarray,
    grown: np.ndarray,
    corner: np.ndarray,
    corner_dist: np.ndarray,
    pos: np.ndarray,
    target: np.ndarray,
    eps: float,
    direction: np.ndarray,
    length: np.ndarray,
) -> None:
    """The first leg's direction (K, 2) and the route's length (K,), into ``direction`` and
    ``length``, of the shortest route from each pos to its target around the grown
    obstacles (formation.routes): a clear straight line is its own route; else the UAV and
    its target are joined to the graph's corners they see. An obstacle is shrunk to leave
    the UAV and the target outside it (one inside a grown obstacle still has a route)."""
    n_obs, n_corner = centre.shape[0], corner.shape[0]
    radius = np.empty(n_obs)
    exit_len = np.empty(n_corner)
    seen_q = np.zeros(n_corner, dtype=np.bool_)
    for k in range(pos.shape[0]):
        px, py, qx, qy = pos[k, 0], pos[k, 1], target[k, 0], target[k, 1]
        dx, dy = qx - px, qy - py
        length[k] = math.sqrt(dx * dx + dy * dy)
        scale = max(length[k], eps)
        direction[k, 0], direction[k, 1] = dx / scale, dy / scale
        if n_obs == 0:
            continue
        for m in range(n_obs):  # shrunk to leave pos and target outside
            ex, ey = px - centre[m, 0], py - centre[m, 1]
            fx, fy = qx - centre[m, 0], qy - centre[m, 1]
            r = min(grown[m], math.sqrt(ex * ex + ey * ey) - 1e-3)
            radius[m] = max(min(r, math.sqrt(fx * fx + fy * fy) - 1e-3), 0.0)
        if n_corner == 0 or not _segment_blocked(px, py, qx, qy, centre, radius, eps):
            continue
        for v in range(n_corner):
            seen_q[v] = not _segment_blocked(qx, qy, corner[v, 0], corner[v, 1], centre, radius, eps)
            ex, ey = corner[v, 0] - qx, corner[v, 1] - qy
            exit_len[v] = math.sqrt(ex * ex + ey * ey)
        best, first = np.inf, -1
        for va in range(n_corner):
            if _segment_blocked(px, py, corner[va, 0], corner[va, 1], centre, radius, eps):
                continue
            onward = np.inf
            for vb in range(n_corner):
                if seen_q[vb]:
                    onward = min(onward, corner_dist[va, vb] + exit_len[vb])
            ex, ey = corner[va, 0] - px, corner[va, 1] - py
            total = math.sqrt(ex * ex + ey * ey) + onward
            if total < best:
                best, first = total, va
        if first >= 0:
            lx, ly = corner[first, 0] - px, corner[first, 1] - py
            leg_len = max(math.sqrt(lx * lx + ly * ly), eps)
            direction[k, 0], direction[k, 1] = lx / leg_len, ly / leg_len
            length[k] = best
