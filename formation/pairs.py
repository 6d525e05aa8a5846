"""Which bodies are near each UAV: (UAV, body) pairs for the potential field, the blend
and the safety filter.

A body is a static obstacle (a vertical cylinder), a UAV of another group or a group
mate. Pairs come from k-d tree queries (formation.neighbours) with each kind's reach, so
the cost grows with the number of close pairs, not with N^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation import kernels
from formation.neighbours import obstacle_pairs, uav_pairs
from formation.plan import FormationPlan


def unit(vec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors along the last axis and their norms (a zero vector stays zero)."""
    norm = np.linalg.norm(vec, axis=-1)
    return vec / np.maximum(norm, 1e-9)[..., None], norm


OBSTACLE, OTHER_UAV, MATE = 0, 1, 2


@dataclass(frozen=True)
class Pairs:
    """(UAV, body) pairs within reach, one entry each: ``uav`` index, ``kind`` (OBSTACLE,
    OTHER_UAV of another group, MATE of the same group), ``other`` index into the
    obstacles or the UAVs, ``centre_m`` (P, 2), ``radius_m`` (P,), ``sigma_m`` (P,) of eq 18."""

    uav: np.ndarray
    kind: np.ndarray
    other: np.ndarray
    centre_m: np.ndarray
    radius_m: np.ndarray
    sigma_m: np.ndarray

    @property
    def is_uav(self) -> np.ndarray:
        return self.kind != OBSTACLE


def find_pairs(plan: FormationPlan, pos2: np.ndarray, present: np.ndarray, compiled: bool = False) -> Pairs:
    """Static obstacles and other UAVs close enough to repel or to be blended in.

    present (N,) bool: UAVs whose position is known (finite); the others take no part.
    compiled: found by formation.kernels (a grid instead of the k-d tree; the same pairs)."""
    apf = plan.apf
    r_u = plan.uav_radius_m
    c = apf.cutoff_sigmas
    # beyond these distances the exponent of eq 18 exceeds cutoff_sigmas^2 (e^-9 by default)
    expo = c * c
    r_ob = plan.obstacle_radius_m
    sig_ob = eq18_sigma(np.full_like(r_ob, apf.sigma_obstacle_m), r_ob)
    reach_obs = np.maximum(np.sqrt(r_ob**2 + r_u**2 + expo * sig_ob**2), r_ob + max(apf.influence_m, apf.blend_start_m))
    known = np.flatnonzero(present)
    sig_uav = float(eq18_sigma(np.array(max(apf.sigma_uav_m, apf.sigma_mate_m)), np.array(r_u)))
    reach_uav = max(
        np.sqrt(expo * sig_uav**2 + 2 * r_u**2), apf.blend_uav_start_m, 2.0 * plan.safety_distance_m, apf.influence_m
    )
    if compiled:
        sigmas = (apf.sigma_obstacle_m, apf.sigma_uav_m, apf.sigma_mate_m)
        found = kernels.find_pairs(
            pos2, known, plan.obstacle_center_m, plan.obstacle_radius_m, reach_obs, reach_uav, plan.group_index,
            r_u, sigmas, apf.method != "paper", (OBSTACLE, OTHER_UAV, MATE),
        )  # fmt: skip
        return Pairs(*found)
    oi, oj = obstacle_pairs(pos2[known], plan.obstacle_center_m, reach_obs)
    oi = known[oi]
    ui, uj = uav_pairs(pos2[known], reach_uav)
    ui, uj = known[ui], known[uj]
    mate = plan.group_index[ui] == plan.group_index[uj]
    kind = np.concatenate([np.full(len(oi), OBSTACLE), np.where(mate, MATE, OTHER_UAV)])
    sigma_uav = np.where(mate, apf.sigma_mate_m, apf.sigma_uav_m)
    radius = np.concatenate([plan.obstacle_radius_m[oj], np.full(len(ui), r_u)])
    sigma_c = np.concatenate([np.full(len(oi), apf.sigma_obstacle_m), sigma_uav])
    return Pairs(
        uav=np.concatenate([oi, ui]),
        kind=kind,
        other=np.concatenate([oj, uj]),
        centre_m=np.concatenate([plan.obstacle_center_m[oj], pos2[uj]]),
        radius_m=radius,
        # the paper's eq 18 takes sigma as it is; ours makes it a clearance scale (eq18_sigma)
        sigma_m=sigma_c if apf.method == "paper" else eq18_sigma(sigma_c, radius),
    )


def eq18_sigma(clearance_scale_m: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
    """sigma of eq 18 for a body of radius r whose repulsion falls to 1/e at clearance c.

    Eq 18's exponent is (|P_u - P_ob|^2 - r_u^2 - r_ob^2) / sigma^2, about (2 r c + c^2) / sigma^2
    at surface clearance c: with one sigma for all, a large obstacle repels over a far
    shorter clearance than a small one. sigma^2 = c^2 + 2 r c makes the exponent 1 at
    clearance c for every radius (docs/method.md)."""
    return np.sqrt(clearance_scale_m**2 + 2.0 * radius_m * clearance_scale_m)


def clearance(pos2: np.ndarray, pairs: Pairs) -> tuple[np.ndarray, np.ndarray]:
    """Unit vector from the body to the UAV and the clearance: to an obstacle's surface,
    or the centre distance to another UAV (the safety distance is centre to centre)."""
    normal, dist = unit(pos2[pairs.uav] - pairs.centre_m)
    return normal, np.where(pairs.is_uav, dist, dist - pairs.radius_m)
