"""Compiled (numba) versions of the control step's hot loops.

Each kernel does the arithmetic of its numpy reference, in the same order where that is
cheap: ``improved_heading`` that of formation.potential's candidate points, eq 7, eq 18,
the keep-right tilt, the smoothing and ``best_heading`` (as formation.control chains
them); ``project`` the alternating projections of formation.safety; ``route`` the queries
of formation.routes. Only the keep-right tilt's sine is computed another way (an angle
difference), which moves the sampled potential by about 1e-16 of its spread.
The numpy functions stay the reference; tests/test_kernels.py compares the two.

``control_step(compiled=...)`` selects them per call; the default is AVAILABLE (numba
imports). Compiled code is cached on disk (cache=True): the first process compiles
for a few seconds, later ones load it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, TypeVar, cast

import numpy as np

from formation.routes import _EPS as EPS
from formation.routes import RouteGraph
from formation.vehicle_model import VehicleLimits

if TYPE_CHECKING:  # formation.pairs imports this module
    from formation.pairs import Pairs

try:
    import numba

    AVAILABLE = True
except ImportError:  # the numpy reference runs instead
    AVAILABLE = False

F = TypeVar("F", bound=Callable)


def _jit(fn: F) -> F:
    """numba.njit(cache=True) when numba imports (the function as it is otherwise: never
    called then, control_step refuses compiled=True)."""
    return cast(F, numba.njit(cache=True)(fn)) if AVAILABLE else fn


EXP_CHUNK_PAIRS = 1024  # pairs per np.exp call: a (1024, 72) block stays in cache


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _i64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int64)


@_jit
def _relu(x: float) -> float:
    """np.maximum(x, 0.0): a NaN stays NaN."""
    return 0.0 if x < 0.0 else x


@_jit
def _exponents(
    pos2: np.ndarray,
    offset: np.ndarray,
    pair_i: np.ndarray,
    centre: np.ndarray,
    radius: np.ndarray,
    sigma: np.ndarray,
    r_u: float,
    out: np.ndarray,
) -> None:
    """Eq 18's exponent, capped at 50, per pair and candidate point into out (P, K)."""
    r_u2 = r_u**2
    off_x, off_y = offset[:, 0].copy(), offset[:, 1].copy()
    for p in range(pair_i.shape[0]):
        px, py = pos2[pair_i[p], 0], pos2[pair_i[p], 1]
        cx, cy = centre[p, 0], centre[p, 1]
        r2, s2 = radius[p] ** 2, sigma[p] ** 2
        row = out[p]
        for k in range(off_x.shape[0]):
            dx = (px + off_x[k]) - cx
            dy = (py + off_y[k]) - cy
            expo = -(dx * dx + dy * dy - r_u2 - r2) / s2
            row[k] = 50.0 if expo > 50.0 else expo  # np.minimum(expo, 50.0): a NaN stays NaN


@_jit
def _add_rows(
    total: np.ndarray, pair_i: np.ndarray, pair_j: np.ndarray, terms: np.ndarray, gain: float, mirrored: bool
) -> None:
    """total[i] += gain * terms of each pair; ``mirrored``: also the pair seen from j, whose
    terms are i's turned by half a circle (|P_j + l u_k - P_i| = |P_i + l u_(k + K/2) - P_j|)."""
    k_count = terms.shape[1]
    half = k_count // 2
    for p in range(pair_i.shape[0]):
        i = pair_i[p]
        for k in range(k_count):
            total[i, k] += gain * terms[p, k]
        if mirrored:
            j = pair_j[p]
            for k in range(half):
                total[j, k] += gain * terms[p, k + half]
            for k in range(half, k_count):
                total[j, k] += gain * terms[p, k - half]


def _mirrored_half(pair_i: np.ndarray, pair_j: np.ndarray, radius: np.ndarray, sigma: np.ndarray, k_count: int) -> int:
    """Where the UAV pairs come as formation.neighbours.uav_pairs gives them, (i, j) then the
    same pairs as (j, i) with the same radius and sigma, after the obstacles: the index of
    their first half; -1 otherwise (or for an odd number of headings)."""
    first_uav = int(np.count_nonzero(pair_j < 0))
    h2 = len(pair_j) - first_uav
    if k_count % 2 or h2 == 0 or h2 % 2 or np.any(pair_j[first_uav:] < 0):
        return -1
    a, b = slice(first_uav, first_uav + h2 // 2), slice(first_uav + h2 // 2, None)
    same = (pair_i[a] == pair_j[b]) & (pair_j[a] == pair_i[b]) & (radius[a] == radius[b]) & (sigma[a] == sigma[b])
    return first_uav if same.all() else -1


def gaussian_repulsion(
    pos2: np.ndarray,
    offset: np.ndarray,
    pair_i: np.ndarray,
    pair_j: np.ndarray,
    centre: np.ndarray,
    radius: np.ndarray,
    sigma: np.ndarray,
    uav_radius_m: float,
    gain: float,
) -> np.ndarray:
    """formation.potential.gaussian_repulsion at the points pos2 + offset (N, K): numpy's
    exp (SIMD) between two compiled loops, a chunk of pairs at a time. pair_j: the other
    UAV of a UAV pair, -1 for an obstacle; a UAV pair listed both ways is evaluated once."""
    pos2, offset, centre, radius, sigma = _f64(pos2), _f64(offset), _f64(centre), _f64(radius), _f64(sigma)
    pair_i, pair_j = _i64(pair_i), _i64(pair_j)
    total = np.zeros((len(pos2), len(offset)))
    first = _mirrored_half(pair_i, pair_j, radius, sigma, len(offset))
    spans = [(0, len(pair_i), False)] if first < 0 else [(0, first, False), (first, (first + len(pair_i)) // 2, True)]
    block = np.empty((min(EXP_CHUNK_PAIRS, len(pair_i)), len(offset)))
    for lo, hi, mirrored in spans:
        for start in range(lo, hi, EXP_CHUNK_PAIRS):
            sl = slice(start, min(start + EXP_CHUNK_PAIRS, hi))
            expo = block[: sl.stop - sl.start]
            _exponents(pos2, offset, pair_i[sl], centre[sl], radius[sl], sigma[sl], float(uav_radius_m), expo)
            np.exp(expo, out=expo)
            _add_rows(total, pair_i[sl], pair_j[sl], expo, float(gain), mirrored)
    return total


@_jit
def _finish_heading(
    pos2: np.ndarray,
    offset: np.ndarray,
    eta: np.ndarray,
    target: np.ndarray,
    gain: float,
    repulsion: np.ndarray,
    nominal_heading: np.ndarray,
    keep_right: float,
    previous: np.ndarray,
    has_previous: bool,
    ratio: float,
    smoothed: np.ndarray,
    heading: np.ndarray,
) -> None:
    n, k_count = repulsion.shape
    cos_eta, sin_eta = np.cos(eta), np.sin(eta)
    off_x, off_y = offset[:, 0].copy(), offset[:, 1].copy()
    row = np.empty(k_count)
    for i in range(n):
        px, py, tx, ty = pos2[i, 0], pos2[i, 1], target[i, 0], target[i, 1]
        for k in range(k_count):
            dx = (px + off_x[k]) - tx
            dy = (py + off_y[k]) - ty
            row[k] = gain * (dx * dx + dy * dy) + repulsion[i, k]
        lo, hi = row[0], row[0]
        for k in range(1, k_count):
            lo, hi = min(lo, row[k]), max(hi, row[k])
        tilt = keep_right * (hi - lo)
        c, s = math.cos(nominal_heading[i]), math.sin(nominal_heading[i])
        out = smoothed[i]
        for k in range(k_count):
            out[k] = row[k] + tilt * (sin_eta[k] * c - cos_eta[k] * s)
        if has_previous:
            for k in range(k_count):
                out[k] = ratio * out[k] + (1.0 - ratio) * previous[i, k]
        best = 0
        for k in range(1, k_count):  # the first lowest or the first NaN, as np.argmin
            if out[k] < out[best] or (out[k] != out[k] and out[best] == out[best]):
                best = k
        left, mid, right = out[(best - 1) % k_count], out[best], out[(best + 1) % k_count]
        curv = left - 2.0 * mid + right
        shift = 0.5 * (left - right) / max(curv, 1e-12) if curv > 1e-12 else 0.0
        heading[i] = eta[best] + min(max(shift, -0.5), 0.5) * (2.0 * np.pi / k_count)


def improved_heading(
    pos2: np.ndarray,
    eta: np.ndarray,
    step_m: float,
    target: np.ndarray,
    attraction_gain: float,
    repulsion: np.ndarray,
    nominal_heading: np.ndarray,
    keep_right: float,
    previous: np.ndarray | None,
    ratio: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Heading (N,) and smoothed potential (N, K) of the improved APF from the summed
    repulsion (N, K): eq 7 at the candidate points, the keep-right tilt, the smoothing
    and formation.potential.best_heading, fused."""
    n, k_count = repulsion.shape
    offset = step_m * np.stack([np.cos(eta), np.sin(eta)], axis=-1)
    smoothed = np.empty((n, k_count))
    heading = np.empty(n)
    prev = _f64(previous) if previous is not None else np.zeros((0, 0))
    _finish_heading(
        _f64(pos2), offset, _f64(eta), _f64(target), float(attraction_gain), _f64(repulsion),
        _f64(nominal_heading), float(keep_right), prev, previous is not None, float(ratio), smoothed, heading,
    )  # fmt: skip
    return heading, smoothed


@_jit
def _clip_norm2(x: float, y: float, limit: float) -> tuple[float, float]:
    """formation.vehicle_model.clip_norm of one 2-vector."""
    norm = math.sqrt(x * x + y * y)
    scale = limit / max(norm, 1e-12) if norm > limit else 1.0
    return x * scale, y * scale


@_jit
def _violated(
    out: np.ndarray,
    s_who: np.ndarray,
    s_partner: np.ndarray,
    s_joint: np.ndarray,
    s_n: np.ndarray,
    s_rhs: np.ndarray,
    h_who: np.ndarray,
    h_n: np.ndarray,
    h_rhs: np.ndarray,
    tol: float,
) -> bool:
    for p in range(s_who.shape[0]):
        w, q = s_who[p], s_partner[p]
        a = out[w, 0] * s_n[p, 0] + out[w, 1] * s_n[p, 1]
        b = out[q, 0] * s_n[p, 0] + out[q, 1] * s_n[p, 1]
        if s_rhs[p] - (a - (1.0 if s_joint[p] else 0.0) * b) > tol:
            return True
    for p in range(h_who.shape[0]):
        w = h_who[p]
        if h_rhs[p] - (out[w, 0] * h_n[p, 0] + out[w, 1] * h_n[p, 1]) > tol:
            return True
    return False


@_jit
def _project(
    out: np.ndarray,
    previous2: np.ndarray,
    idx: np.ndarray,
    step_m_s: float,
    max_speed_m_s: float,
    s_who: np.ndarray,
    s_partner: np.ndarray,
    s_joint: np.ndarray,
    s_share: np.ndarray,
    s_n: np.ndarray,
    s_right: np.ndarray,
    s_rhs: np.ndarray,
    h_who: np.ndarray,
    h_n: np.ndarray,
    h_rhs: np.ndarray,
    iterations: int,
    right_hand: float,
    tol: float,
) -> None:
    n = out.shape[0]
    count, count_j = np.zeros(n), np.zeros(n)
    delta, delta_j = np.zeros((n, 2)), np.zeros((n, 2))
    for _ in range(iterations):
        if s_who.shape[0]:
            count[:], count_j[:], delta[:], delta_j[:] = 0.0, 0.0, 0.0, 0.0
            for p in range(s_who.shape[0]):
                w, q = s_who[p], s_partner[p]
                a = out[w, 0] * s_n[p, 0] + out[w, 1] * s_n[p, 1]
                b = out[q, 0] * s_n[p, 0] + out[q, 1] * s_n[p, 1]
                deficit = _relu(s_rhs[p] - (a - (1.0 if s_joint[p] else 0.0) * b))
                hit = 1.0 if deficit > tol else 0.0
                f = deficit * s_share[p]
                o0 = f * (s_n[p, 0] + right_hand * s_right[p, 0])
                o1 = f * (s_n[p, 1] + right_hand * s_right[p, 1])
                count[w] += hit
                delta[w, 0] += o0
                delta[w, 1] += o1
                if s_joint[p]:
                    count_j[q] += hit
                    delta_j[q, 0] += o0
                    delta_j[q, 1] += o1
            for i in range(n):
                c = max(count[i] + count_j[i], 1.0)
                out[i, 0] = out[i, 0] + (delta[i, 0] - delta_j[i, 0]) / c
                out[i, 1] = out[i, 1] + (delta[i, 1] - delta_j[i, 1]) / c
        for p in range(h_who.shape[0]):  # each UAV's obstacles in order, as the reference's rounds
            w = h_who[p]
            deficit = _relu(h_rhs[p] - (out[w, 0] * h_n[p, 0] + out[w, 1] * h_n[p, 1]))
            out[w, 0] += deficit * h_n[p, 0]
            out[w, 1] += deficit * h_n[p, 1]
        settled = True
        for i in idx:
            x0, x1 = out[i, 0], out[i, 1]
            dx, dy = _clip_norm2(x0 - previous2[i, 0], x1 - previous2[i, 1], step_m_s)
            out[i, 0], out[i, 1] = _clip_norm2(previous2[i, 0] + dx, previous2[i, 1] + dy, max_speed_m_s)
            settled = settled and abs(out[i, 0] - x0) < tol and abs(out[i, 1] - x1) < tol
        if settled and not _violated(out, s_who, s_partner, s_joint, s_n, s_rhs, h_who, h_n, h_rhs, tol):
            break


@_jit
def _clearance(pos2: np.ndarray, i: int, centre: np.ndarray, radius: float, is_uav: bool) -> tuple[float, float, float]:
    """formation.pairs.clearance of one pair: the unit normal from the body to the UAV and the gap."""
    dx, dy = pos2[i, 0] - centre[0], pos2[i, 1] - centre[1]
    dist = math.sqrt(dx * dx + dy * dy)
    scale = max(dist, 1e-9)
    return dx / scale, dy / scale, (dist if is_uav else dist - radius)


@_jit
def _safe_velocity(
    wanted2: np.ndarray,
    previous2: np.ndarray,
    pos2: np.ndarray,
    who: np.ndarray,
    is_uav: np.ndarray,
    other: np.ndarray,
    centre: np.ndarray,
    radius: np.ndarray,
    commanded: np.ndarray,
    measured_vel2: np.ndarray,
    safety_m: float,
    lag_s: float,
    max_accel_m_s2: float,
    dt_s: float,
    max_speed_m_s: float,
    iterations: int,
    right_hand: float,
    tol: float,
) -> np.ndarray:
    n_pairs = who.shape[0]
    s_who, s_partner = np.empty(n_pairs, dtype=np.int64), np.empty(n_pairs, dtype=np.int64)
    s_joint, s_share = np.empty(n_pairs, dtype=np.bool_), np.empty(n_pairs)
    s_n, s_right, s_rhs = np.empty((n_pairs, 2)), np.empty((n_pairs, 2)), np.empty(n_pairs)
    h_who, h_n, h_rhs = np.empty(n_pairs, dtype=np.int64), np.empty((n_pairs, 2)), np.empty(n_pairs)
    decel = 0.5 * max_accel_m_s2
    reach = decel * lag_s
    soft = hard = 0
    for p in range(n_pairs):
        w, o, uav = who[p], other[p], is_uav[p]
        mine = commanded[w]
        theirs = uav and commanded[o]
        joint = uav and mine and theirs and w < o
        moving = uav and mine and not theirs
        if not (joint or moving or (not uav and mine)):
            continue
        n0, n1, gap = _clearance(pos2, w, centre[p], radius[p], uav)
        h = _relu(gap - safety_m)  # formation.safety.closing_budget
        budget = min(h / (4.0 * lag_s), math.sqrt(reach * reach + 2.0 * decel * h) - reach)
        rhs = -budget
        if moving:
            rhs += measured_vel2[o, 0] * n0 + measured_vel2[o, 1] * n1
        if not rhs > -(2.0 if joint else 1.0) * max_speed_m_s:  # no velocity within the limit crosses it
            continue
        if uav:
            s_who[soft], s_partner[soft], s_joint[soft] = w, (o if joint else w), joint
            s_share[soft], s_rhs[soft] = (0.5 if joint else 1.0), rhs
            s_n[soft, 0], s_n[soft, 1], s_right[soft, 0], s_right[soft, 1] = n0, n1, -n1, n0
            soft += 1
        else:
            h_who[hard], h_n[hard, 0], h_n[hard, 1], h_rhs[hard] = w, n0, n1, rhs
            hard += 1
    out = wanted2.copy()
    idx = np.flatnonzero(commanded)
    _project(
        out, previous2, idx, max_accel_m_s2 * dt_s, max_speed_m_s,
        s_who[:soft], s_partner[:soft], s_joint[:soft], s_share[:soft], s_n[:soft], s_right[:soft], s_rhs[:soft],
        h_who[:hard], h_n[:hard], h_rhs[:hard], iterations, right_hand, tol,
    )  # fmt: skip
    return out


def safe_velocity(
    wanted2: np.ndarray,
    previous2: np.ndarray,
    pos2: np.ndarray,
    pairs: Pairs,
    measured_vel2: np.ndarray,
    commanded: np.ndarray,
    safety_m: float,
    limits: VehicleLimits,
    dt_s: float,
    iterations: int,
    right_hand: float,
    tol: float,
) -> np.ndarray:
    """formation.safety.safe_velocity, compiled: the constraints built and projected in one pass."""
    return _safe_velocity(
        _f64(wanted2), _f64(previous2), _f64(pos2), _i64(pairs.uav), np.ascontiguousarray(pairs.is_uav),
        _i64(pairs.other), _f64(pairs.centre_m), _f64(pairs.radius_m), np.ascontiguousarray(commanded, dtype=np.bool_),
        _f64(measured_vel2), float(safety_m), float(limits.vel_time_constant_s + dt_s), float(limits.max_accel_m_s2),
        float(dt_s), float(limits.max_speed_m_s), int(iterations), float(right_hand), float(tol),
    )  # fmt: skip


@_jit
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


@_jit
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
    pos, target = _f64(pos_m).reshape(-1, 2), _f64(target_m).reshape(-1, 2)
    direction, length = np.empty((len(pos), 2)), np.empty(len(pos))
    _route(
        _f64(graph.centre_m), _f64(graph.radius_m), _f64(graph.corner_m), _f64(graph.corner_dist_m),
        pos, target, EPS, direction, length,
    )  # fmt: skip
    return direction, length


@_jit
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
    _block_matvec(_f64(laplacian), _i64(order), _i64(starts), _f64(y), out)
    return out


@_jit
def _max_nan(a: float, b: float) -> float:
    """np.maximum: NaN wins."""
    if a != a or b != b:
        return np.nan
    return a if a > b else b


@_jit
def _blend_weight(
    n: int,
    uav: np.ndarray,
    kind: np.ndarray,
    other: np.ndarray,
    pos2: np.ndarray,
    centre: np.ndarray,
    radius: np.ndarray,
    offsets: np.ndarray,
    starts: np.ndarray,
    fulls: np.ndarray,
    safety_m: float,
    mate_band_share: float,
    method: int,
    mate_kind: int,
    obstacle_kind: int,
) -> np.ndarray:
    w = np.zeros(n)
    for p in range(uav.shape[0]):
        i, kd = uav[p], kind[p]
        gap = _clearance(pos2, i, centre[p], radius[p], kd != obstacle_kind)[2]
        start, full = starts[kd], fulls[kd]
        if kd == mate_kind:
            dx = offsets[i, 0] - offsets[other[p], 0]
            dy = offsets[i, 1] - offsets[other[p], 1]
            slot_gap = math.sqrt(dx * dx + dy * dy)
            start = min(2.0 * safety_m, safety_m + mate_band_share * (slot_gap - safety_m))
        x = (start - gap) / max(start - full, 1e-9)
        if method == 0:  # improved: a smoothstep
            x = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
            value = x * x * (3.0 - 2.0 * x)
        else:  # classic, paper: a switch (the paper's not for mates)
            value = 1.0 if x > 0.0 and not (method == 2 and kd == mate_kind) else 0.0
        w[i] = _max_nan(w[i], value)
    return w


def blend_weight(
    pos2: np.ndarray,
    pairs: Pairs,
    offsets: np.ndarray,
    starts: tuple[float, float],
    fulls: tuple[float, float],
    safety_m: float,
    mate_band_share: float,
    method: str,
    kinds: tuple[int, int, int],
) -> np.ndarray:
    """formation.control._blend_weight, compiled: ``starts`` and ``fulls`` of the obstacle and
    other-UAV kinds (a mate's start comes from its slot gap, its full blend is safety_m);
    ``kinds``: the codes of OBSTACLE, OTHER_UAV, MATE (0, 1, 2)."""
    method_code = ("improved", "classic", "paper").index(method)
    start_by_kind = np.array([starts[0], starts[1], 0.0])  # indexed by kind
    full_by_kind = np.array([fulls[0], fulls[1], safety_m])
    return _blend_weight(
        len(pos2), _i64(pairs.uav), _i64(pairs.kind), _i64(pairs.other), _f64(pos2), _f64(pairs.centre_m),
        _f64(pairs.radius_m), _f64(offsets), start_by_kind, full_by_kind, float(safety_m), float(mate_band_share),
        method_code, kinds[2], kinds[0],
    )  # fmt: skip


@_jit
def _uav_pairs(pos2: np.ndarray, known: np.ndarray, reach: float, fill: bool, a: np.ndarray, b: np.ndarray) -> int:
    """Pairs (a, b), a < b, of known UAVs at most ``reach`` apart (as scipy's query_pairs):
    a grid of reach-sized cells sorted column by column; each UAV is checked against the
    rest of its cell, the cell above and the three of the next column (each pair once).
    Returns their number; fill=False only counts."""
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
                    if fill:
                        a[count], b[count] = min(si[u], si[v]), max(si[u], si[v])
                    count += 1
                v += 1
    return count


@_jit
def _obstacle_pairs(
    pos2: np.ndarray, known: np.ndarray, centre: np.ndarray, reach: np.ndarray, fill: bool, a: np.ndarray, b: np.ndarray
) -> int:
    """(UAV, obstacle) pairs closer than the obstacle's reach, by obstacle, then by UAV."""
    count = 0
    for j in range(centre.shape[0]):
        for i in known:
            ex, ey = pos2[i, 0] - centre[j, 0], pos2[i, 1] - centre[j, 1]
            if math.sqrt(ex * ex + ey * ey) < reach[j]:
                if fill:
                    a[count], b[count] = i, j
                count += 1
    return count


@_jit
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
    pos2, known, centre = _f64(pos2), _i64(known), _f64(obstacle_centre).reshape(-1, 2)
    empty = np.empty(0, dtype=np.int64)
    counts = (
        _obstacle_pairs(pos2, known, centre, _f64(reach_obstacle), False, empty, empty),
        _uav_pairs(pos2, known, float(reach_uav), False, empty, empty),
    )
    oi, oj, ua, ub = (np.empty(c, dtype=np.int64) for c in (counts[0], counts[0], counts[1], counts[1]))
    _obstacle_pairs(pos2, known, centre, _f64(reach_obstacle), True, oi, oj)
    _uav_pairs(pos2, known, float(reach_uav), True, ua, ub)
    return _assemble_pairs(
        pos2, oi, oj, ua, ub, centre, _f64(obstacle_radius), _i64(group_index), float(r_u), float(sigmas[0]),
        float(sigmas[1]), float(sigmas[2]), bool(scale_sigma), np.array(kinds, dtype=np.int64),
    )  # fmt: skip
