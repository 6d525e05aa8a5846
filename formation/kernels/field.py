"""The improved artificial potential field: eq 18's Gaussian repulsion summed over pairs,
sampled at the candidate points of eq 17, with eq 7's attraction, the keep-right tilt and
the smoothing of section 3.3, and the heading of the lowest smoothed potential.

Repulsion is evaluated over *pairs* (UAV i, body j) found by the neighbour search
(formation.kernels.geometry), never over all pairs, so cost grows with neighbours.
"""

from __future__ import annotations

import math

import numpy as np

from formation.kernels.base import jit

EXP_CHUNK_PAIRS = 1024  # pairs per block of exponentials: a (1024, 72) block stays in cache


def headings(n: int) -> np.ndarray:
    """The n sampled direction angles eta_k = 2 pi k / n of eq 17 (radians, ENU, from east)."""
    return 2.0 * np.pi * np.arange(n) / n


@jit
def eq18_sigma(clearance_scale_m: float, radius_m: float) -> float:
    """sigma of eq 18 for a body of radius r whose repulsion falls to 1/e at clearance c.

    Eq 18's exponent is (|P_u - P_ob|^2 - r_u^2 - r_ob^2) / sigma^2, about (2 r c + c^2) / sigma^2
    at surface clearance c: with one sigma for all, a large obstacle repels over a far
    shorter clearance than a small one. sigma^2 = c^2 + 2 r c makes the exponent 1 at
    clearance c for every radius (docs/method.md)."""
    return math.sqrt(clearance_scale_m * clearance_scale_m + 2.0 * radius_m * clearance_scale_m)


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


# exp(x) = 2^k e^r, k = round(x / ln 2), |r| <= ln 2 / 2: e^r by its Taylor series to r^13
# (the remainder, 0.35^14 / 14! = 4e-18, is below half an ulp), 2^k by the float's bits
_LOG2E, _LN2_HI, _LN2_LO = 1.4426950408889634, 6.93147180369123816490e-01, 1.90821492927058770002e-10
_T3, _T4, _T5, _T6, _T7, _T8 = 1 / 6, 1 / 24, 1 / 120, 1 / 720, 1 / 5040, 1 / 40320  # 1 / k!
_T9, _T10, _T11, _T12, _T13 = 1 / 362880, 1 / 3628800, 1 / 39916800, 1 / 479001600, 1 / 6227020800
_SHIFT = 6755399441055744.0  # 1.5 * 2^52: x + _SHIFT - _SHIFT rounds x to an integer, kept in the low bits
_EXP_MIN = -708.0  # below this, exp(x) is subnormal (taken as 0: it is < 1e-307 of one Gaussian)


@jit
def _exp(values: np.ndarray, count: int, bits: np.ndarray) -> None:
    """np.exp of the first ``count`` of ``values`` (1-D) in place, in flat loops that LLVM
    vectorises (numba's math.exp is scalar, 6x slower than numpy's SIMD exp; so is this on
    2-D indexing); within 1 ulp of it. A NaN stays NaN. ``bits``: scratch as long."""
    for q in range(count):
        x0 = values[q]
        x = x0 if x0 > _EXP_MIN else _EXP_MIN
        shifted = x * _LOG2E + _SHIFT
        n = shifted - _SHIFT
        r = (x - n * _LN2_HI) - n * _LN2_LO
        e = (((((_T13 * r + _T12) * r + _T11) * r + _T10) * r + _T9) * r + _T8) * r + _T7
        e = (((((((e * r + _T6) * r + _T5) * r + _T4) * r + _T3) * r + 0.5) * r + 1.0) * r) + 1.0
        bits[q] = shifted
        values[q] = e if x0 >= _EXP_MIN else (0.0 if x0 < _EXP_MIN else x0)
    scale = bits.view(np.int64)
    for q in range(count):
        scale[q] = (scale[q] + 1023) << 52  # 2^n: the low bits of shifted hold 2^51 + n
    two_n = bits.view(np.float64)
    for q in range(count):
        values[q] *= two_n[q]


@jit
def _mirrored_half(pair_i: np.ndarray, pair_j: np.ndarray, k_count: int) -> int:
    """Where the UAV pairs come as formation.kernels.geometry.grid_pairs gives them, (i, j)
    then the same pairs as (j, i), after the obstacles: the index of their first half; -1
    otherwise (or for an odd number of headings)."""
    first_uav = 0
    for p in range(pair_j.shape[0]):
        if pair_j[p] < 0:
            first_uav += 1
    h2 = pair_j.shape[0] - first_uav
    if k_count % 2 or h2 == 0 or h2 % 2:
        return -1
    half = h2 // 2
    for p in range(first_uav, first_uav + half):
        q = p + half
        if pair_j[p] < 0 or pair_j[q] < 0 or pair_i[p] != pair_j[q] or pair_j[p] != pair_i[q]:
            return -1
    return first_uav


@jit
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
    """Eq 18, U_r = zeta_r sum_j exp(-(|P - P_j|^2 - r_u^2 - r_j^2) / sigma_j^2), at the points
    pos2 + offset (N, K), offset the steps of eq 17 along evenly spaced headings, summed per
    UAV over its pairs (pair_i, centre, radius, sigma), a chunk of pairs at a time. pair_j: the
    other UAV of a UAV pair, -1 for an obstacle; a UAV pair listed both ways with the same
    radius and sigma is evaluated once (one seen from a group that makes way has its own)."""
    k_count = offset.shape[0]
    n_pairs = pair_i.shape[0]
    total = np.zeros((pos2.shape[0], k_count))
    first = _mirrored_half(pair_i, pair_j, k_count)
    if first < 0:
        singles, mirrors = np.arange(n_pairs), np.arange(0)
    else:
        half = (n_pairs - first) // 2
        a, b = np.arange(first, first + half), np.arange(first + half, n_pairs)
        same = (radius[a] == radius[b]) & (sigma[a] == sigma[b])
        mirrors = a[same]
        singles = np.concatenate((np.arange(first), a[~same], b[~same]))
    rows = min(EXP_CHUNK_PAIRS, n_pairs)
    flat, bits = np.empty(rows * k_count), np.empty(rows * k_count)
    block = flat.reshape((rows, k_count))
    for mirrored in (False, True):
        idx = mirrors if mirrored else singles
        for start in range(0, idx.shape[0], EXP_CHUNK_PAIRS):
            sel = idx[start : min(start + EXP_CHUNK_PAIRS, idx.shape[0])]
            expo = block[: sel.shape[0]]
            _exponents(pos2, offset, pair_i[sel], centre[sel], radius[sel], sigma[sel], uav_radius_m, expo)
            _exp(flat, sel.shape[0] * k_count, bits)
            _add_rows(total, pair_i[sel], pair_j[sel], expo, gain, mirrored)
    return total


@jit
def improved_heading(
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
    """Heading (N,) and smoothed potential (N, K) of the improved APF into ``heading`` and
    ``smoothed``, from the summed repulsion (N, K), fused in one pass per UAV:

    - eq 7, U_a = zeta_a |P_target - P|^2, at the candidate points pos2 + offset (eq 17);
    - keep right: a tilt of ``keep_right`` times the sampled spread towards headings right
      of the nominal one decides exact ties (two UAVs head-on on one line) the same way
      for both;
    - section 3.3's smoothing U_s(t) = b U(t) + (1 - b) U_s(t - 1) with ``previous`` (the
      first step takes U as it is);
    - the heading of the lowest sampled potential, refined by a parabola through the
      minimum and its two neighbours so the choice is not quantised to 2 pi / K."""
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
