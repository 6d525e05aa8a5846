"""Artificial potential fields: the classic one (eqs 7-8) and the improved one
(eq 18 with the direction sampling of eq 17 and the smoothing of section 3.3).

Repulsion is evaluated over *pairs* (UAV i, obstacle j) found by a neighbour
query, never over all pairs, so cost grows with neighbours. A pair is given by
index arrays ``pair_i`` (the UAV) and ``pair_j`` (into the obstacle arrays).
"""

from __future__ import annotations

import numpy as np


def headings(n: int) -> np.ndarray:
    """The n sampled direction angles eta_k = 2 pi k / n of eq 17 (radians, ENU, from east)."""
    return 2.0 * np.pi * np.arange(n) / n


def candidate_points(pos_m: np.ndarray, eta_rad: np.ndarray, step_m: float) -> np.ndarray:
    """(N, n, 2) points P + l (cos eta_k, sin eta_k) of eq 17 for (N, 2) positions."""
    unit = np.stack([np.cos(eta_rad), np.sin(eta_rad)], axis=-1)
    return pos_m[:, None, :] + step_m * unit[None, :, :]


def attraction(points_m: np.ndarray, target_m: np.ndarray, gain: float) -> np.ndarray:
    """Eq 7, U_a = zeta_a |P_goal - P|^2, at (N, K, 2) points for (N, 2) targets -> (N, K)."""
    diff = points_m - target_m[:, None, :]
    return gain * np.einsum("nkd,nkd->nk", diff, diff)


def sum_by(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Rows of ``values`` summed by ``index`` into n rows (np.add.at, but faster): by
    np.bincount for scalars and short vectors, sorted and reduced for wide rows. Both add
    in the order of ``index``."""
    out = np.zeros((n,) + values.shape[1:])
    if index.size == 0:
        return out
    if values.ndim == 1:
        return np.bincount(index, weights=values, minlength=n)
    if values.ndim == 2 and values.shape[1] <= 3:
        for c in range(values.shape[1]):
            out[:, c] = np.bincount(index, weights=values[:, c], minlength=n)
        return out
    order = np.argsort(index, kind="stable")
    idx = index[order]
    starts = np.flatnonzero(np.r_[True, idx[1:] != idx[:-1]])
    out[idx[starts]] = np.add.reduceat(values[order], starts, axis=0)
    return out


def gaussian_repulsion(
    points_m: np.ndarray,
    pair_i: np.ndarray,
    obstacle_xy_m: np.ndarray,
    obstacle_r_m: np.ndarray,
    sigma_m: np.ndarray,
    uav_radius_m: float,
    gain: float,
) -> np.ndarray:
    """Eq 18 summed over each UAV's obstacle pairs -> (N, K).

    U_rep,j = zeta_rep exp(-(|P_u - P_ob,j|^2 - r_u^2 - r_ob,j^2) / sigma_j^2), for
    pair arrays of equal length: pair_i (UAV index), obstacle_xy_m (P, 2),
    obstacle_r_m (P,), sigma_m (P,).
    """
    if pair_i.size == 0:
        return np.zeros(points_m.shape[:2])
    diff = points_m[pair_i] - obstacle_xy_m[:, None, :]
    d2 = np.einsum("pkd,pkd->pk", diff, diff)
    expo = -(d2 - uav_radius_m**2 - obstacle_r_m[:, None] ** 2) / sigma_m[:, None] ** 2
    return sum_by(pair_i, gain * np.exp(np.minimum(expo, 50.0)), points_m.shape[0])


def classic_repulsion(
    pos_m: np.ndarray,
    pair_i: np.ndarray,
    obstacle_xy_m: np.ndarray,
    obstacle_r_m: np.ndarray,
    gain: float,
    influence_m: float,
    n: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq 8, U = 1/2 psi (1/lambda - 1/lambda_0)^2 inside lambda_0, with lambda the
    clearance to the obstacle's surface. Returns (potential (N,), gradient (N, 2))."""
    if pair_i.size == 0:
        return np.zeros(n), np.zeros((n, 2))
    diff = pos_m[pair_i] - obstacle_xy_m
    dist = np.linalg.norm(diff, axis=1)
    lam = np.maximum(dist - obstacle_r_m, 0.05)
    inside = lam < influence_m
    inv = np.where(inside, 1.0 / lam - 1.0 / influence_m, 0.0)
    # dU/dP = -psi (1/lam - 1/lam0) / lam^2 * unit(P - P_ob)
    unit = diff / np.maximum(dist, 1e-9)[:, None]
    return sum_by(pair_i, 0.5 * gain * inv**2, n), sum_by(pair_i, (-gain * inv / lam**2)[:, None] * unit, n)


def smooth(now: np.ndarray, previous: np.ndarray | None, ratio: float) -> np.ndarray:
    """U_s(t) = b U(t) + (1 - b) U_s(t - 1) (section 3.3); the first step takes U as it is."""
    if previous is None:
        return now
    return ratio * now + (1.0 - ratio) * previous


def best_heading(potential: np.ndarray, eta_rad: np.ndarray) -> np.ndarray:
    """Heading of the lowest sampled potential per row of (N, n), refined by a parabola
    through the minimum and its two neighbours so the choice is not quantised to 2 pi / n."""
    n = potential.shape[1]
    k = np.argmin(potential, axis=1)
    rows = np.arange(potential.shape[0])
    left = potential[rows, (k - 1) % n]
    mid = potential[rows, k]
    right = potential[rows, (k + 1) % n]
    curv = left - 2.0 * mid + right
    shift = np.where(curv > 1e-12, 0.5 * (left - right) / np.maximum(curv, 1e-12), 0.0)
    return eta_rad[k] + np.clip(shift, -0.5, 0.5) * (2.0 * np.pi / n)
