"""Neighbour queries: which (UAV, UAV) and (UAV, obstacle) pairs are close enough to matter.

A k-d tree keeps the cost proportional to the number of close pairs rather than N^2.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def uav_pairs(pos_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Ordered pairs (i, j), i != j, of (N, 2) positions closer than ``radius_m``; both (i, j) and (j, i)."""
    if len(pos_m) < 2:
        empty = np.zeros(0, dtype=int)
        return empty, empty
    pairs = cKDTree(pos_m).query_pairs(radius_m, output_type="ndarray")
    if pairs.size == 0:
        empty = np.zeros(0, dtype=int)
        return empty, empty
    return np.concatenate([pairs[:, 0], pairs[:, 1]]), np.concatenate([pairs[:, 1], pairs[:, 0]])


def obstacle_pairs(pos_m: np.ndarray, center_m: np.ndarray, reach_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (UAV i, obstacle j) whose centre distance is below the obstacle's ``reach_m[j]``."""
    if len(center_m) == 0 or len(pos_m) == 0:
        empty = np.zeros(0, dtype=int)
        return empty, empty
    hits = cKDTree(pos_m).query_ball_point(center_m, float(np.max(reach_m)))
    obs = np.repeat(np.arange(len(center_m)), [len(h) for h in hits])
    uav = np.fromiter((i for h in hits for i in h), dtype=int, count=len(obs))
    keep = np.linalg.norm(pos_m[uav] - center_m[obs], axis=1) < reach_m[obs]
    return uav[keep], obs[keep]
