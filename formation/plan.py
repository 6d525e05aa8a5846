"""The arrays the control law needs, built once from a mission.

Vehicles are indexed 0..N-1 in mission order (group after group). Everything
here is plain numpy so that the control step is a pure function of arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from formation import routes
from formation.graph import group_laplacian
from formation.mission import ApfParams, ConsensusGains, Group, LeaderParams, Mission, apf_variant
from formation.vehicle_model import VehicleLimits


@dataclass(frozen=True, eq=False)
class FormationPlan:
    """Per-vehicle arrays and parameters of a mission (immutable; equal only to itself, so
    that what is derived from it can be cached by identity).

    group_index (N,): group of each vehicle; leader_index (N,): index of its group's
    leader; is_leader (N,) bool; steer_leader (N,) bool: True where the companion
    steers this leader (False with ``leader: autopilot``); offsets_m (N, 2): F_i;
    goals_m (N, 2): the group's goal; altitude_m (N,): the group's altitude;
    laplacian (N, N): block-diagonal graph Laplacian over all groups (eqs 1-2);
    pinning (N,): b_i, 1 where a follower hears its leader directly;
    obstacle_center_m (M, 2), obstacle_radius_m (M,); routes: the shortest routes around
    the obstacles grown by the safety distance (formation.routes).
    """

    names: tuple[str, ...]
    group_index: np.ndarray
    leader_index: np.ndarray
    is_leader: np.ndarray
    steer_leader: np.ndarray
    offsets_m: np.ndarray
    goals_m: np.ndarray
    altitude_m: np.ndarray
    laplacian: np.ndarray
    pinning: np.ndarray
    obstacle_center_m: np.ndarray
    obstacle_radius_m: np.ndarray
    uav_radius_m: float
    safety_distance_m: float
    uncertainty_sigmas: float
    limits: VehicleLimits
    consensus: ConsensusGains
    leader: LeaderParams
    apf: ApfParams
    routes: routes.RouteGraph

    @property
    def n(self) -> int:
        return len(self.names)


def follower_graph(group: Group) -> tuple[np.ndarray, np.ndarray, int]:
    """A group's graph split for eq 10 with the leader term apart: the Laplacian among
    its followers (zero row and column for the leader), the pinning b_i (1 for followers
    adjacent to the leader) and the leader's index within the group."""
    glap, leader = group_laplacian(group)
    adj = np.diag(np.diag(glap)) - glap
    pinning = adj[:, leader].copy()
    adj[leader, :] = 0.0
    adj[:, leader] = 0.0
    return np.diag(adj.sum(axis=1)) - adj, pinning, leader


def plan_from_mission(mission: Mission, apf_method: str | None = None) -> FormationPlan:
    """Build the plan; ``apf_method`` overrides the mission's APF method, a method name or an
    ablation variant of one (formation.mission.apf_variant)."""
    n = len(mission.vehicles)
    lap, pinning = np.zeros((n, n)), np.zeros(n)
    group_index, leader_index, is_leader, steer = (
        np.zeros(n, dtype=int),
        np.zeros(n, dtype=int),
        np.zeros(n, dtype=bool),
        np.zeros(n, dtype=bool),
    )
    start = 0
    for gi, group in enumerate(mission.groups):
        block = slice(start, start + len(group.vehicles))
        lap[block, block], pinning[block], leader = follower_graph(group)
        group_index[block] = gi
        leader_index[block] = start + leader
        is_leader[start + leader] = True
        steer[start + leader] = group.leader == "companion"
        start = block.stop
    apf = mission.apf if apf_method is None else apf_variant(mission.apf, apf_method)
    if apf.method != "paper":  # a centralised companion knows every slot: a weak leader term for all followers
        pinning = np.where(is_leader, 0.0, np.maximum(pinning, mission.consensus.leader_weight))
    obstacle_center = np.array([o.center_m for o in mission.obstacles], dtype=float).reshape(-1, 2)
    obstacle_radius = np.array([o.radius_m for o in mission.obstacles], dtype=float)
    return FormationPlan(
        names=tuple(v.name for v in mission.vehicles),
        group_index=group_index,
        leader_index=leader_index,
        is_leader=is_leader,
        steer_leader=steer,
        offsets_m=np.array([v.offset_m for v in mission.vehicles], dtype=float),
        goals_m=np.array([g.goal_m for g in mission.groups for _ in g.vehicles], dtype=float),
        altitude_m=np.array([g.altitude_m for g in mission.groups for _ in g.vehicles], dtype=float),
        laplacian=lap,
        pinning=pinning,
        obstacle_center_m=obstacle_center,
        obstacle_radius_m=obstacle_radius,
        uav_radius_m=mission.uav_radius_m,
        safety_distance_m=mission.safety_distance_m,
        uncertainty_sigmas=mission.uncertainty_sigmas,
        limits=mission.limits,
        consensus=mission.consensus,
        leader=mission.leader,
        apf=apf,
        # only the improved method steers along routes; the others' graph is empty (straight lines)
        routes=routes.build(
            *(
                (obstacle_center, obstacle_radius)
                if apf.method == "improved" and apf.routes
                else (obstacle_center[:0], obstacle_radius[:0])
            ),
            mission.safety_distance_m,
        ),
    )


def with_velocity_lag(plan: FormationPlan, lag_s: float) -> FormationPlan:
    """``plan`` whose vehicles' velocity lag (limits.vel_time_constant_s: the safety filter's reaction time,
    formation.kernels.pairwise.safe_velocity) is at least ``lag_s``: the vehicles' autopilots respond more slowly
    than the mission says (mavlink_wire.autopilot_modes). The same plan when it is not longer."""
    if not lag_s > plan.limits.vel_time_constant_s:
        return plan
    return replace(plan, limits=replace(plan.limits, vel_time_constant_s=float(lag_s)))
