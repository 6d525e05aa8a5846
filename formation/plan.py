"""The arrays the control law needs, built once from a mission.

Vehicles are indexed 0..N-1 in mission order (group after group). Everything
here is plain numpy so that the control step is a pure function of arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation.graph import group_laplacian
from formation.mission import ApfParams, ConsensusGains, LeaderParams, Mission
from formation.vehicle_model import VehicleLimits


@dataclass(frozen=True)
class FormationPlan:
    """Per-vehicle arrays and parameters of a mission.

    group_index (N,): group of each vehicle; leader_index (N,): index of its group's
    leader; is_leader (N,) bool; steer_leader (N,) bool: True where the companion
    steers this leader (False with ``leader: autopilot``); offsets_m (N, 2): F_i;
    goals_m (N, 2): the group's goal; altitude_m (N,): the group's altitude;
    laplacian (N, N): block-diagonal graph Laplacian over all groups (eqs 1-2);
    pinning (N,): b_i, 1 where a follower hears its leader directly;
    obstacle_center_m (M, 2), obstacle_radius_m (M,).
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
    limits: VehicleLimits
    consensus: ConsensusGains
    leader: LeaderParams
    apf: ApfParams

    @property
    def n(self) -> int:
        return len(self.names)


def plan_from_mission(mission: Mission, apf_method: str | None = None) -> FormationPlan:
    """Build the plan; ``apf_method`` overrides the mission's APF method ("improved"/"classic")."""
    names, group_index, leader_index, is_leader, steer = [], [], [], [], []
    offsets, goals, alts = [], [], []
    n_total = len(mission.vehicles)
    lap = np.zeros((n_total, n_total))
    pinning = np.zeros(n_total)
    start = 0
    for gi, group in enumerate(mission.groups):
        glap, leader_local = group_laplacian(group)
        k = len(group.vehicles)
        leader = start + leader_local
        # the leader's row/column: followers adjacent to it are pinned (b_i = 1); the
        # follower-follower block is the Laplacian among followers (eq 10 with the leader term apart)
        adj = np.diag(np.diag(glap)) - glap
        followers = [i for i in range(k) if i != leader_local]
        sub = adj[np.ix_(followers, followers)]
        idx = [start + i for i in followers]
        lap[np.ix_(idx, idx)] = np.diag(sub.sum(axis=1)) - sub
        pinning[idx] = adj[followers, leader_local]
        for i, vehicle in enumerate(group.vehicles):
            names.append(vehicle.name)
            group_index.append(gi)
            leader_index.append(leader)
            is_leader.append(i == leader_local)
            steer.append(i == leader_local and group.leader == "companion")
            offsets.append(vehicle.offset_m)
            goals.append(group.goal_m)
            alts.append(group.altitude_m)
        start += k
    obstacles = mission.obstacles
    apf = mission.apf
    if apf_method is not None:
        from dataclasses import replace

        apf = replace(apf, method=apf_method)
    return FormationPlan(
        names=tuple(names),
        group_index=np.array(group_index, dtype=int),
        leader_index=np.array(leader_index, dtype=int),
        is_leader=np.array(is_leader, dtype=bool),
        steer_leader=np.array(steer, dtype=bool),
        offsets_m=np.array(offsets, dtype=float),
        goals_m=np.array(goals, dtype=float),
        altitude_m=np.array(alts, dtype=float),
        laplacian=lap,
        pinning=pinning,
        obstacle_center_m=np.array([o.center_m for o in obstacles], dtype=float).reshape(-1, 2),
        obstacle_radius_m=np.array([o.radius_m for o in obstacles], dtype=float),
        uav_radius_m=mission.uav_radius_m,
        safety_distance_m=mission.safety_distance_m,
        limits=mission.limits,
        consensus=mission.consensus,
        leader=mission.leader,
        apf=apf,
    )
