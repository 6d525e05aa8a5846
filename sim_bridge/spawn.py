"""Where the vehicles start: a grid for ``--vehicles N`` or the mission's vehicles.

Homes (and EKF origins) are at the spawn point on the ground, or with
``--home-spread-m D`` at a seeded random point D/2..D away from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from formation.mission import Mission, Obstacle, Origin
from formation.networks import assign
from formation.vehicle_model import VehicleLimits

GRID_SPACING_M = 10.0


@dataclass
class Spawn:
    """Initial state of all vehicles (mission ENU frame) and what the world needs to know."""

    names: list[str]
    sysids: list[int]
    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    home_enu_m: np.ndarray
    airborne: bool = False
    origin: Origin = field(default_factory=Origin)
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    obstacles: tuple[Obstacle, ...] = ()
    uav_radius_m: float = 0.5


def grid_spawn(n: int) -> Spawn:
    """N vehicles on the ground in a square grid, named vehicle1..vehicleN, with the system
    ids a mission of N vehicles that names none gets (1..N; formation.networks.assign)."""
    cols = max(1, math.ceil(math.sqrt(n)))
    k = np.arange(n)
    pos = np.column_stack([GRID_SPACING_M * (k % cols), GRID_SPACING_M * (k // cols), np.zeros(n)])
    sysids = [sysid for _, sysid in assign([n])]
    return Spawn([f"vehicle{i + 1}" for i in range(n)], sysids, pos, np.zeros((n, 3)), pos.copy())


def mission_spawn(mission: Mission, network: str | None = None) -> Spawn:
    """One vehicle per mission vehicle (of ``network`` only, if given: one simulator
    process serves one MAVLink network), airborne at its group's altitude or on the ground."""
    airborne = mission.start == "airborne"
    names, sysids, pos, vel = [], [], [], []
    for group in mission.groups:
        for v in group.vehicles:
            if network is not None and v.network != network:
                continue
            names.append(v.name)
            sysids.append(v.sysid)  # parse_mission gives every vehicle one, unique in its network
            pos.append((v.position_m[0], v.position_m[1], group.altitude_m if airborne else 0.0))
            vel.append((v.velocity_m_s[0], v.velocity_m_s[1], 0.0) if airborne else (0.0, 0.0, 0.0))
    pos_a = np.array(pos, dtype=float)
    home = pos_a.copy()
    home[:, 2] = 0.0
    return Spawn(
        names,
        sysids,
        pos_a,
        np.array(vel, dtype=float),
        home,
        airborne,
        mission.origin,
        mission.limits,
        mission.obstacles,
        mission.uav_radius_m,
    )


def spread_homes(spawn: Spawn, spread_m: float, seed: int) -> None:
    """Move each home to a seeded random point at spread_m/2..spread_m from its spawn point (ground level)."""
    if spread_m <= 0:
        return
    rng = np.random.default_rng(seed + 77)
    n = len(spawn.names)
    angle = rng.uniform(0, 2 * math.pi, n)
    radius = rng.uniform(spread_m / 2, spread_m, n)
    spawn.home_enu_m = np.column_stack(
        [spawn.pos_enu_m[:, 0] + radius * np.sin(angle), spawn.pos_enu_m[:, 1] + radius * np.cos(angle), np.zeros(n)]
    )
