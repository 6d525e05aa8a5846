"""Which bodies are near each UAV: (UAV, body) pairs for the potential field, the blend
and the safety filter.

A body is a static obstacle (a vertical cylinder), a UAV of another group or a group
mate. Pairs come from k-d tree queries (formation.neighbours) with each kind's reach, so
the cost grows with the number of close pairs, not with N^2.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from formation.neighbours import obstacle_pairs, uav_pairs
from formation.plan import FormationPlan


def unit(vec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors along the last axis and their norms (a zero vector stays zero)."""
    norm = np.linalg.norm(vec, axis=-1)
    return vec / np.maximum(norm, 1e-9)[..., None], norm


OBSTACLE, OTHER_UAV, MATE = 0, 1, 2
PARKED_SPEED_M_S = (0.5, 1.5)  # parked_share: full at or below the first, none from the second


@dataclass(frozen=True)
class Pairs:
    """(UAV, body) pairs within reach, one entry each: ``uav`` index, ``kind`` (OBSTACLE,
    OTHER_UAV of another group, MATE of the same group), ``other`` index into the
    obstacles or the UAVs, ``centre_m`` (P, 2), ``radius_m`` (P,), ``sigma_m`` (P,) of eq 18,
    ``short`` (P,): how far the range of a UAV of another group is cut to the mates' one
    (:func:`short_range`; 0 for the other kinds)."""

    uav: np.ndarray
    kind: np.ndarray
    other: np.ndarray
    centre_m: np.ndarray
    radius_m: np.ndarray
    sigma_m: np.ndarray
    short: np.ndarray

    @property
    def is_uav(self) -> np.ndarray:
        return self.kind != OBSTACLE


def smoothstep(x: np.ndarray) -> np.ndarray:
    """3 x^2 - 2 x^3 of x clipped to [0, 1]: 0 at 0, 1 at 1, flat at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def parked_share(plan: FormationPlan, pos2: np.ndarray, vel2: np.ndarray) -> np.ndarray:
    """How far (N,) in [0, 1] each UAV is parked at its final slot (goal + offset): 1 within
    the safety distance s of it and slower than PARKED_SPEED_M_S[0], 0 beyond 2 s or faster
    than PARKED_SPEED_M_S[1], a smoothstep in each between. 0 in groups whose leader flies
    its own mission (their final slots are not known)."""
    s = plan.safety_distance_m
    d = np.linalg.norm(pos2 - (plan.goals_m + plan.offsets_m), axis=1)
    slow_lo, slow_hi = PARKED_SPEED_M_S
    speed = np.linalg.norm(vel2, axis=1)
    share = smoothstep((2.0 * s - d) / s) * smoothstep((slow_hi - speed) / (slow_hi - slow_lo))
    return np.where(plan.steer_leader[plan.leader_index], np.nan_to_num(share), 0.0)


def short_range(
    plan: FormationPlan,
    pos2: np.ndarray,
    vel2: np.ndarray,
    oi: np.ndarray,
    oj: np.ndarray,
    ui: np.ndarray,
    uj: np.ndarray,
) -> np.ndarray:
    """Share (K,) in [0, 1] by which UAV ui sees UAV uj of another group with the mates'
    short range instead of the other groups' long one (which is there to meet groups in
    flight early): the larger of

    - uj's :func:`parked_share`: a group holding at its slots with the long range walls off
      the slots of a neighbouring group still arriving (the beside family: a follower
      stopped 14 m from the holding group, its slot on the far side of it);
    - where ui's group comes first (lower index), how far either UAV is among static
      obstacles (the obstacles' blend weight, smoothstep from ``blend_start_m`` to
      ``blend_full_m`` of surface clearance, of the nearer one): in a passage one UAV
      wide, two groups that see each other far off stand off in front of it for good (the
      gap family); the group that comes first goes on, the other, which still sees it far
      off, makes way. The same rule on both sides, so it is never a stand-off.

    Obstacle pairs (oi, oj) give the clearances; the safety filter keeps the distance."""
    apf = plan.apf
    among = np.zeros(len(pos2))
    if oi.size:
        gap = np.linalg.norm(pos2[oi] - plan.obstacle_center_m[oj], axis=1) - plan.obstacle_radius_m[oj]
        x = (apf.blend_start_m - gap) / max(apf.blend_start_m - apf.blend_full_m, 1e-9)
        np.maximum.at(among, oi, smoothstep(x))
    first = plan.group_index[ui] < plan.group_index[uj]
    way = np.where(first, np.maximum(among[ui], among[uj]), 0.0)
    return np.maximum(parked_share(plan, pos2, vel2)[uj], way)


def reach(plan: FormationPlan) -> tuple[np.ndarray, float]:
    """How far (M,) from each static obstacle's centre and from another UAV a pair is
    found: beyond, eq 18's exponent exceeds cutoff_sigmas^2 (e^-9 by default) and the
    body is outside the blend's and the classic field's bands."""
    apf = plan.apf
    r_u = plan.uav_radius_m
    expo = apf.cutoff_sigmas * apf.cutoff_sigmas
    r_ob = plan.obstacle_radius_m
    sig_ob = eq18_sigma(np.full_like(r_ob, apf.sigma_obstacle_m), r_ob)
    reach_obs = np.maximum(np.sqrt(r_ob**2 + r_u**2 + expo * sig_ob**2), r_ob + max(apf.influence_m, apf.blend_start_m))
    sig_uav = float(eq18_sigma(np.array(max(apf.sigma_uav_m, apf.sigma_mate_m)), np.array(r_u)))
    reach_uav = max(
        np.sqrt(expo * sig_uav**2 + 2 * r_u**2), apf.blend_uav_start_m, 2.0 * plan.safety_distance_m, apf.influence_m
    )
    return reach_obs, float(reach_uav)


def find_pairs(plan: FormationPlan, pos2: np.ndarray, present: np.ndarray, vel2: np.ndarray | None = None) -> Pairs:
    """Static obstacles and other UAVs close enough to repel or to be blended in (:func:`reach`).

    present (N,) bool: UAVs whose position is known (finite); the others take no part.
    vel2 (N, 2): measured velocities; given (and for the improved method), a UAV of another
    group repels with a clearance scale that moves from ``sigma_uav_m`` to the mates'
    ``sigma_mate_m`` by the pair's ``short`` share (:func:`short_range`); None: never."""
    apf = plan.apf
    r_u = plan.uav_radius_m
    reach_obs, reach_uav = reach(plan)
    known = np.flatnonzero(present)
    oi, oj = obstacle_pairs(pos2[known], plan.obstacle_center_m, reach_obs)
    oi = known[oi]
    ui, uj = uav_pairs(pos2[known], reach_uav)
    ui, uj = known[ui], known[uj]
    mate = plan.group_index[ui] == plan.group_index[uj]
    radius = np.concatenate([plan.obstacle_radius_m[oj], np.full(len(ui), r_u)])
    sigma_c = np.concatenate(
        [np.full(len(oi), apf.sigma_obstacle_m), np.where(mate, apf.sigma_mate_m, apf.sigma_uav_m)]
    )
    pairs = Pairs(
        uav=np.concatenate([oi, ui]),
        kind=np.concatenate([np.full(len(oi), OBSTACLE), np.where(mate, MATE, OTHER_UAV)]),
        other=np.concatenate([oj, uj]),
        centre_m=np.concatenate([plan.obstacle_center_m[oj], pos2[uj]]),
        radius_m=radius,
        # the paper's eq 18 takes sigma as it is; ours makes it a clearance scale (eq18_sigma)
        sigma_m=sigma_c if apf.method == "paper" else eq18_sigma(sigma_c, radius),
        short=np.zeros(len(oi) + len(ui)),
    )
    if vel2 is None or apf.method != "improved":
        return pairs
    obs, other_uav = pairs.kind == OBSTACLE, pairs.kind == OTHER_UAV
    short = np.zeros(len(pairs.uav))
    short[other_uav] = short_range(
        plan, pos2, vel2, pairs.uav[obs], pairs.other[obs], pairs.uav[other_uav], pairs.other[other_uav]
    )
    sigma = pairs.sigma_m.copy()
    scale = apf.sigma_uav_m + short[other_uav] * (apf.sigma_mate_m - apf.sigma_uav_m)
    sigma[other_uav] = eq18_sigma(scale, np.full_like(scale, r_u))
    return replace(pairs, sigma_m=sigma, short=short)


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
