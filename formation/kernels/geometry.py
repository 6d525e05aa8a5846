"""Geometry and graph compiled: the pairs of formation.pairs, the routes of formation.routes
and the consensus's product with the Laplacian."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from formation.kernels.base import f64, i64, jit
from formation.routes import _EPS as EPS
from formation.routes import RouteGraph

PAIRS_PER_UAV = 16  # room first made for the pairs (one search; a denser crowd searches twice)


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
        sigma[p] = math.sqrt(sig**2 + 2.0 * radius[p] * sig) if scale_sigma else sig  # formation.pairs.eq18_sigma
    return uav, kind, other, centre, radius, sigma


def _found(search: Callable, capacity: int, *args: object) -> tuple[np.ndarray, np.ndarray]:
    """The pairs a search fills in, searched again with room for all where ``capacity`` fell short."""
    a, b = np.empty(capacity, dtype=np.int64), np.empty(capacity, dtype=np.int64)
    count = search(*args, a, b)
    if count > capacity:
        a, b = np.empty(count, dtype=np.int64), np.empty(count, dtype=np.int64)
        search(*args, a, b)
    return a[:count], b[:count]


def find_pairs(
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
    kinds: tuple[int, int, int],
) -> tuple[np.ndarray, ...]:
    """The arrays of formation.pairs.Pairs (uav, kind, other, centre, radius, sigma), compiled:
    the same pairs, the obstacles' first, then the UAV pairs (a, b) then (b, a); within
    those the order may differ from the k-d tree's. ``sigmas``: obstacle, other UAV, mate;
    ``kinds``: the codes of OBSTACLE, OTHER_UAV, MATE."""
    pos2, known, centre = f64(pos2), i64(known), f64(obstacle_centre).reshape(-1, 2)
    reach_obstacle = f64(reach_obstacle)
    oi, oj = _found(_obstacle_pairs, PAIRS_PER_UAV * len(known), pos2, known, centre, reach_obstacle)
    ua, ub = _found(_uav_pairs, PAIRS_PER_UAV * len(known), pos2, known, float(reach_uav))
    return _assemble_pairs(
        pos2, oi, oj, ua, ub, centre, f64(obstacle_radius), i64(group_index), float(r_u), float(sigmas[0]),
        float(sigmas[1]), float(sigmas[2]), bool(scale_sigma), np.array(kinds, dtype=np.int64),
    )  # fmt: skip


@jit
def _segment_blocked(
    ax: float, ay: float, bx: float, by: float, centre: np.ndarray, radius: np.ndarray, eps: float
) -> bool:
    """formation.routes._blocked for one segment a-b."""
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
def _route(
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
        for m in range(n_obs):  # formation.routes._local_radius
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


def route(graph: RouteGraph, pos_m: np.ndarray, target_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """formation.routes.route, compiled."""
    pos, target = f64(pos_m).reshape(-1, 2), f64(target_m).reshape(-1, 2)
    direction, length = np.empty((len(pos), 2)), np.empty(len(pos))
    _route(
        f64(graph.centre_m), f64(graph.radius_m), f64(graph.corner_m), f64(graph.corner_dist_m),
        pos, target, EPS, direction, length,
    )  # fmt: skip
    return direction, length


@jit
def _block_matvec(lap: np.ndarray, order: np.ndarray, starts: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
    for g in range(starts.shape[0] - 1):
        for a in range(starts[g], starts[g + 1]):
            i = order[a]
            s0, s1 = 0.0, 0.0
            for b in range(starts[g], starts[g + 1]):
                j = order[b]
                s0 += lap[i, j] * y[j, 0]
                s1 += lap[i, j] * y[j, 1]
            out[i, 0], out[i, 1] = s0, s1


def laplacian_times(laplacian: np.ndarray, group_index: np.ndarray, y: np.ndarray) -> np.ndarray:
    """laplacian @ y for (N, 2) y and a Laplacian with no edge between groups: the
    products are taken within each group only (8 MB of a dense 1,000-UAV matrix are not
    read, and no BLAS thread waits on a busy core)."""
    order = np.argsort(group_index, kind="stable")
    starts = np.flatnonzero(np.r_[True, group_index[order][1:] != group_index[order][:-1], True])
    out = np.empty((len(y), 2))
    _block_matvec(f64(laplacian), i64(order), i64(starts), f64(y), out)
    return out
