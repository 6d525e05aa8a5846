"""The potential field compiled: eq 18's repulsion summed over pairs and the improved
APF's heading choice (eq 7, the keep-right tilt, the smoothing, best_heading)."""

from __future__ import annotations

import math

import numpy as np

from formation.kernels.base import f64, i64, jit

EXP_CHUNK_PAIRS = 1024  # pairs per np.exp call: a (1024, 72) block stays in cache


@jit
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


@jit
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
    """formation.potential.gaussian_repulsion at the points pos2 + offset (N, K), offset the
    steps of eq 17 along evenly spaced headings: numpy's exp (SIMD) between two compiled
    loops, a chunk of pairs at a time. pair_j: the other UAV of a UAV pair, -1 for an
    obstacle; a UAV pair listed both ways is evaluated once."""
    pos2, offset, centre, radius, sigma = f64(pos2), f64(offset), f64(centre), f64(radius), f64(sigma)
    pair_i, pair_j = i64(pair_i), i64(pair_j)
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


@jit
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
    prev = f64(previous) if previous is not None else np.zeros((0, 0))
    _finish_heading(
        f64(pos2), offset, f64(eta), f64(target), float(attraction_gain), f64(repulsion),
        f64(nominal_heading), float(keep_right), prev, previous is not None, float(ratio), smoothed, heading,
    )  # fmt: skip
    return heading, smoothed
