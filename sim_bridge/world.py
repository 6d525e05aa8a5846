"""All vehicles' continuous state as (N, 3) ENU arrays, advanced by a fleet model.

Frame: east-north-up metres about the mission origin, z = height above the ground
(the ground is the plane z = 0). Guidance turns each vehicle's targets into a
commanded velocity and acceleration feed-forward for the autopilot's velocity loop
(:class:`~sim_bridge.fleet_model.FleetModel`: ideal, ArduPilot or PX4); ``pos``/``vel``
are the true state. The world also keeps the safety ground truth: collisions and
minimum separations.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.distance import pdist

from formation.vehicle_model import VehicleLimits, row_norm
from sim_bridge.fleet_model import FleetModel
from sim_bridge.wind import WindParams

# guidance kinds
TARGET, LAND, FALL, BRAKE = 0, 1, 2, 3
POS_GAIN_1_S = 1.0
YAW_RATE_MAX_RAD_S = 1.5
BRAKE_DONE_M_S = 0.2
TOUCHDOWN_M = 0.02
SETTLED_M_S = 0.5
_TARGET_ROW = struct.Struct("11d")  # one row of World.targets in native doubles, as numpy stores it


@dataclass
class CollisionLog:
    """Collision events (a pair entering contact counts once) and minimum separations."""

    uav_radius_m: float
    events: list = field(default_factory=list)
    min_separation_m: float = float("inf")
    min_obstacle_clearance_m: float | None = None


class World:
    """N point-mass vehicles; see the module docstring for the frame."""

    def __init__(
        self,
        pos_enu_m: np.ndarray,
        vel_enu_m_s: np.ndarray,
        limits: VehicleLimits,
        names: list[str],
        obstacles: tuple = (),
        uav_radius_m: float = 0.5,
        wind_m_s: np.ndarray | None = None,
        fleet: FleetModel | None = None,
    ) -> None:
        """``fleet`` carries the physics; without one, the ideal model with ``wind_m_s`` (3,) as the mean wind."""
        pos = np.array(pos_enu_m, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"pos_enu_m must be (N, 3), got {pos.shape}")
        n = pos.shape[0]
        self.n = n
        self.names = list(names)
        self.limits = limits
        if fleet is None:
            wind = WindParams(None if wind_m_s is None else tuple(np.asarray(wind_m_s, dtype=float).tolist()))
            fleet = FleetModel("ideal", pos, np.array(vel_enu_m_s, dtype=float).reshape(n, 3), limits, wind=wind)
        self.fleet = fleet
        self.acc = np.zeros((n, 3))
        vh = self.vel[:, :2]
        self.yaw_rad = np.where(np.hypot(vh[:, 0], vh[:, 1]) > 0.1, np.arctan2(vh[:, 0], vh[:, 1]), 0.0)
        self.yaw_rate = np.zeros(n)
        self.guide = np.full(n, TARGET)
        # every target of a vehicle in one row (a setpoint writes it at once), named by views: position,
        # velocity, acceleration (ENU), yaw (NED heading), yaw rate
        self.targets = np.full((n, 11), np.nan)
        self.tgt_pos, self.tgt_vel, self.tgt_acc = self.targets[:, 0:3], self.targets[:, 3:6], self.targets[:, 6:9]
        self.tgt_yaw, self.tgt_yaw_rate = self.targets[:, 9], self.targets[:, 10]
        self._targets_bytes = memoryview(self.targets).cast("B")  # set_targets writes a row in place
        self.land_speed_m_s = np.full(n, 0.5)
        self.land_alt_low_m = np.full(n, 10.0)
        self.flying = pos[:, 2] > TOUCHDOWN_M
        self.time_s = 0.0
        self.obstacles = obstacles
        self._obs_c = np.array([o.center_m for o in obstacles], dtype=float).reshape(-1, 2)
        self._obs_r = np.array([o.radius_m for o in obstacles], dtype=float)
        self.log = CollisionLog(uav_radius_m)
        self._pairs = np.array(np.triu_indices(n, 1)).T
        self._contact: np.ndarray | None = None  # the pairs in contact at the last check, None if none was
        self._obs_contact = np.zeros((n, len(obstacles)), dtype=bool)
        self.hold_here(np.ones(n, dtype=bool))
        self.check_safety()

    @property
    def pos(self) -> np.ndarray:
        """True positions (N, 3), the fleet model's array (writable in place)."""
        return self.fleet.pos_enu_m

    @pos.setter
    def pos(self, value: np.ndarray) -> None:
        self.fleet.pos_enu_m = value

    @property
    def vel(self) -> np.ndarray:
        """True velocities (N, 3), the fleet model's array (writable in place)."""
        return self.fleet.vel_enu_m_s

    @vel.setter
    def vel(self, value: np.ndarray) -> None:
        self.fleet.vel_enu_m_s = value

    @property
    def est_pos(self) -> np.ndarray:
        """Positions (N, 3) as each autopilot's own controller sees them (truth + estimator drift): what its
        position targets and hold points refer to, so that the reported position converges on them."""
        return self.fleet.estimated_pos_enu_m

    # ------------------------------------------------------------------ targets
    def reinit_loop(self, i) -> None:
        """A mode switch: the autopilot re-initialises its position/velocity targets on the current state."""
        mask = np.zeros(self.n, dtype=bool)
        mask[i] = True
        self.fleet.reset(mask)

    def set_targets(self, i: int, row: tuple[float, ...]) -> None:
        """Replace vehicle ``i``'s row of targets by the 11 floats of ``row`` (a setpoint's), in the
        targets' own memory: the same doubles as ``targets[i] = row``, in half its time."""
        _TARGET_ROW.pack_into(self._targets_bytes, i * _TARGET_ROW.size, *row)
        self.guide[i] = TARGET

    def clear_targets(self, i) -> None:
        self.targets[i] = np.nan
        self.guide[i] = TARGET

    def hold_here(self, i) -> None:
        """Hold the current position (hovering or, on the ground, resting)."""
        self.clear_targets(i)
        self.tgt_pos[i] = self.est_pos[i]

    def brake(self, i) -> None:
        """Decelerate to a stop, then hold where stopped."""
        self.clear_targets(i)
        self.tgt_vel[i] = 0.0
        self.guide[i] = BRAKE

    def go_to(self, i: int, pos_enu_m) -> None:
        self.clear_targets(i)
        self.tgt_pos[i] = pos_enu_m

    def land(self, i: int) -> None:
        """Descend over the current point; the descent slows to land_speed below land_alt_low."""
        self.clear_targets(i)
        self.tgt_pos[i, :2] = self.est_pos[i, :2]
        self.guide[i] = LAND

    def fall(self, i: int) -> None:
        """Uncontrolled descent (failed or disarmed in the air)."""
        self.clear_targets(i)
        self.tgt_vel[i] = (0.0, 0.0, -self.limits.max_descent_m_s)
        self.guide[i] = FALL

    # ------------------------------------------------------------------ physics
    def guidance(self) -> tuple[np.ndarray, np.ndarray]:
        """Commanded velocity and acceleration feed-forward (N, 3) from the targets."""
        lim = self.limits
        land = self.guide == LAND
        if land.any():
            high = self.est_pos[:, 2] > self.land_alt_low_m
            self.tgt_vel[land, 2] = -np.where(high, lim.max_descent_m_s, self.land_speed_m_s)[land]
        pos_set = np.isfinite(self.tgt_pos)
        vel_set = np.isfinite(self.tgt_vel)
        acc_set = np.isfinite(self.tgt_acc)
        err = np.where(pos_set, self.tgt_pos - self.est_pos, 0.0)
        a_eff = 0.5 * lim.max_accel_m_s2
        dist_h = np.hypot(err[:, 0], err[:, 1])
        speed_h = np.minimum(lim.max_speed_m_s, np.minimum(POS_GAIN_1_S * dist_h, np.sqrt(2 * a_eff * dist_h)))
        v_pos = np.empty_like(err)
        v_pos[:, :2] = err[:, :2] * (speed_h / np.maximum(dist_h, 1e-9))[:, None]
        dz = np.abs(err[:, 2])
        v_pos[:, 2] = np.sign(err[:, 2]) * np.minimum(POS_GAIN_1_S * dz, np.sqrt(2 * a_eff * dz))
        vel_t = np.where(vel_set, self.tgt_vel, 0.0)
        vel_cmd = np.where(pos_set, v_pos + vel_t, np.where(vel_set, vel_t, np.where(acc_set, self.vel, 0.0)))
        acc_ff = np.where(acc_set, self.tgt_acc, 0.0)
        return vel_cmd, acc_ff

    def step(self, dt_s: float, home_moving: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Advance by ``dt_s``; returns masks of events: touchdown (landed, whatever the guidance), brake_done.

        home_moving: (N,) where the autopilot is still moving its home altitude (PX4; see navigation.nav_step).
        """
        vel_cmd, acc_ff = self.guidance()
        grounded = ~self.flying
        on_ground = grounded.any()  # the masked writes below are skipped where they would write nothing
        if on_ground:
            vel_cmd[grounded] = 0.0
            acc_ff[grounded] = 0.0
        old_vel = self.vel
        position_control = np.isfinite(self.tgt_pos).any(axis=1) | (self.guide == BRAKE) | (self.guide == LAND)
        self.fleet.step(vel_cmd, acc_ff, dt_s, home_moving, position_control)
        self.acc = (self.vel - old_vel) / dt_s
        below = self.pos[:, 2] <= 0.0
        any_below = below.any()
        if on_ground or any_below:
            self.pos[grounded | below, 2] = 0.0
        if any_below:
            self.vel[below, 2] = np.maximum(self.vel[below, 2], 0.0)
        if on_ground:
            self.vel[grounded] = 0.0
        self._step_yaw(dt_s)
        descending = (self.guide == LAND) | (self.guide == FALL)
        settled = (vel_cmd[:, 2] <= 0.0) & (row_norm(self.vel) < SETTLED_M_S)  # a land detector
        touchdown = self.flying & (descending | settled) & (self.pos[:, 2] <= TOUCHDOWN_M)
        if touchdown.any():
            self.flying &= ~touchdown
            self.pos[touchdown, 2] = 0.0
            self.vel[touchdown] = 0.0
        self.fleet.reset(grounded | touchdown, keep_integrator=False)
        braking = self.guide == BRAKE
        brake_done = braking & (row_norm(self.vel) < BRAKE_DONE_M_S) if braking.any() else braking
        if brake_done.any():
            self.hold_here(brake_done)
        self.time_s += dt_s
        self.check_safety()
        return {"touchdown": touchdown, "brake_done": brake_done}

    def _step_yaw(self, dt_s: float) -> None:
        rate = np.where(np.isfinite(self.tgt_yaw_rate), self.tgt_yaw_rate, 0.0)
        has_yaw = np.isfinite(self.tgt_yaw)
        if has_yaw.any():
            diff = np.angle(np.exp(1j * (np.where(has_yaw, self.tgt_yaw, 0.0) - self.yaw_rad)))
            rate = np.where(has_yaw, np.clip(diff / max(dt_s, 1e-6), -YAW_RATE_MAX_RAD_S, YAW_RATE_MAX_RAD_S), rate)
        rate = np.clip(rate, -YAW_RATE_MAX_RAD_S, YAW_RATE_MAX_RAD_S) * self.flying
        self.yaw_rate = rate
        self.yaw_rad = self.yaw_rad + rate * dt_s

    # ------------------------------------------------------------------ safety
    def check_safety(self) -> None:
        """Update collision events and minimum separations (vehicle-vehicle and vehicle-obstacle)."""
        log = self.log
        if self.n > 1:
            dist = pdist(self.pos)
            closest = float(dist.min())
            log.min_separation_m = min(log.min_separation_m, closest)
            if closest < 2 * log.uav_radius_m or self._contact is not None:  # else none in contact, now or before
                self._vehicle_contacts(dist)
        self._check_obstacles()

    def _vehicle_contacts(self, dist: np.ndarray) -> None:
        """Log the pairs (of pdist's ``dist``) that came into contact since the last check."""
        log = self.log
        contact = dist < 2 * log.uav_radius_m
        new = contact if self._contact is None else contact & ~self._contact
        for k in np.flatnonzero(new):
            i, j = self._pairs[k]
            log.events.append(
                {
                    "t_s": round(self.time_s, 3),
                    "kind": "vehicle",
                    "a": self.names[i],
                    "b": self.names[j],
                    "distance_m": round(float(dist[k]), 3),
                }
            )
        self._contact = contact if contact.any() else None

    def _check_obstacles(self) -> None:
        """Update the minimum obstacle clearance and log the vehicles that came into contact with an obstacle."""
        log = self.log
        if len(self._obs_r):
            d = np.linalg.norm(self.pos[:, None, :2] - self._obs_c[None], axis=2) - self._obs_r[None]
            m = float(d.min())
            old = log.min_obstacle_clearance_m
            log.min_obstacle_clearance_m = m if old is None else min(old, m)
            contact = d < log.uav_radius_m
            new = contact & ~self._obs_contact
            for i, k in zip(*np.nonzero(new)):
                log.events.append(
                    {
                        "t_s": round(self.time_s, 3),
                        "kind": "obstacle",
                        "a": self.names[i],
                        "b": f"obstacle{k}",
                        "distance_m": round(float(d[i, k]), 3),
                    }
                )
            self._obs_contact = contact
