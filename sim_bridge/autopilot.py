"""Per-vehicle autopilot logic: arming, modes, takeoff/land/RTL, failsafes, parameters.

One :class:`Vehicle` per simulated autopilot holds the discrete state and acts on
the shared :class:`~sim_bridge.world.World` arrays through its index. Rules and
parameter names follow the personality (ArduCopter or PX4); the timers and failsafes
that run every tick are in :mod:`sim_bridge.failsafes`. Messages it wants to
say (STATUSTEXT) go to ``outbox``; the server sends them. All times are sim seconds.
"""

from __future__ import annotations

import math

import numpy as np

from mavlink_wire.mavlink_enums import LandedState, MavAutopilot, MavResult, MavType
from sim_bridge import messages as m
from sim_bridge.personality import Personality
from sim_bridge.world import LAND, World

SEV_CRITICAL, SEV_WARNING, SEV_INFO = 2, 4, 6
FORCE_MAGIC = 21196


class Vehicle:
    """One simulated autopilot (system id ``sysid``, component 1) driving world row ``idx``."""

    def __init__(
        self, idx: int, sysid: int, name: str, p: Personality, world: World, home_enu_m: np.ndarray, ready_at_s: float
    ) -> None:
        self.idx, self.sysid, self.name, self.p, self.world = idx, sysid, name, p, world
        self.ardupilot = p.autopilot == MavAutopilot.ARDUPILOTMEGA
        self.params = {k: float(v.default) for k, v in p.params.items()}
        self.params[p.sysid_param] = float(sysid)
        self.mode = p.boot_mode
        self.armed = False
        self.ready_at_s = ready_at_s
        self.origin_enu_m = np.array(home_enu_m, dtype=float)
        self.home_enu_m = self.origin_enu_m.copy()
        self.home_version = 0
        self.outbox: list[m.Msg] = []
        self.failed = False
        self.last_vel_sp_s: float | None = None
        self.last_sp_s: float | None = None
        self.last_sp = None
        self.last_gcs_hb_s: float | None = None
        self.gcs_failsafe = False
        self.ground_since_s: float | None = None
        self.landed_at_s: float | None = None
        self.rtl_phase: str | None = None
        self.rtl_alt_m = 0.0
        self.home_alt_amsl_m = 0.0  # kept by the telemetry from the geodetic home
        self.takeoff_alt_m: float | None = None
        self.refuse_arm = False  # test faults (--refuse-arm, --deny-mode)
        self.denied_modes: frozenset[str] = frozenset()
        self.apply_params()

    # ------------------------------------------------------------------ helpers
    @property
    def behaviour(self) -> str:
        return self.p.behaviour.get(self.mode, "hold")

    @property
    def flying(self) -> bool:
        return bool(self.world.flying[self.idx])

    def ready(self, t_s: float) -> bool:
        """GPS fix, position estimate and EKF origin all present."""
        return t_s >= self.ready_at_s

    def say(self, severity: int, text: str) -> None:
        self.outbox.append(m.statustext(severity, text))

    def apply_params(self) -> None:
        """Push the parameters that shape the physics into the world."""
        i, w = self.idx, self.world
        if self.ardupilot:
            w.land_speed_m_s[i] = max(self.params["LAND_SPEED"], 30.0) / 100.0
            w.land_alt_low_m[i] = self.params["LAND_ALT_LOW"] / 100.0
        else:
            w.land_speed_m_s[i] = max(self.params["MPC_LAND_SPEED"], 0.1)

    def landed_state(self) -> int:
        if not self.flying:
            return LandedState.ON_GROUND
        if self.world.guide[self.idx] == LAND:
            return LandedState.LANDING
        if self.takeoff_alt_m is not None:
            return LandedState.TAKEOFF
        return LandedState.IN_AIR

    # ------------------------------------------------------------------ modes
    def set_mode(self, mode: str | None, t_s: float) -> int:
        """Switch to ``mode`` if the rules allow; returns a MAV_RESULT."""
        p = self.p
        if mode is None or mode not in p.modes:
            return MavResult.FAILED if self.ardupilot else MavResult.DENIED
        if mode == self.mode:
            return MavResult.ACCEPTED
        if mode in self.denied_modes:
            self.say(SEV_WARNING, f"Flight mode change failed (injected: {mode})")
            return MavResult.DENIED
        behaviour = p.behaviour.get(mode)
        if behaviour is None:
            self.say(
                SEV_WARNING,
                "Flight mode change failed" if self.ardupilot else f"Switching to {mode} is currently not available",
            )
            return p.refused_result
        if not self.ready(t_s) and mode in p.position_modes and mode != p.boot_mode:
            self.say(
                SEV_WARNING,
                "Flight mode change failed: requires position"
                if self.ardupilot
                else "Switching to mode denied: no valid position estimate",
            )
            return p.refused_result
        if mode == "OFFBOARD" and not self.offboard_stream_ok(t_s):
            self.say(SEV_CRITICAL, "Switching to Offboard is currently not available")
            return p.refused_result
        if behaviour == "takeoff" and not (self.armed and not self.flying):
            return p.refused_result
        self.enter(mode, t_s)
        return MavResult.ACCEPTED

    def enter(self, mode: str, t_s: float) -> None:
        """Enter ``mode`` unconditionally and set up its guidance."""
        self.mode = mode
        self.rtl_phase = None
        i, w = self.idx, self.world
        w.reinit_loop(i)
        behaviour = self.behaviour
        if behaviour != "takeoff":
            self.takeoff_alt_m = None
        if behaviour == "brake":
            w.brake(i)
        elif behaviour == "guided":
            w.hold_here(i)
            if mode == "OFFBOARD" and self.last_sp is not None:
                self.apply_target(self.last_sp)
        elif behaviour == "land":
            if self.flying:
                w.land(i)
            else:
                w.hold_here(i)
                if self.armed and self.ardupilot:
                    self.disarm(t_s, force=True)
        elif behaviour == "rtl":
            if self.flying:
                self.rtl_phase = "climb"
                self.rtl_alt_m = max(float(w.est_pos[i, 2]), self.rtl_altitude_m())
                w.go_to(i, (w.est_pos[i, 0], w.est_pos[i, 1], self.rtl_alt_m))
            else:
                w.hold_here(i)
        elif behaviour == "takeoff":
            self.start_takeoff(self.param_takeoff_alt_m())
        else:
            w.brake(i) if self.flying else w.hold_here(i)

    def rtl_altitude_m(self) -> float:
        return self.params["RTL_ALT"] / 100.0 if self.ardupilot else self.params["RTL_RETURN_ALT"]

    def param_takeoff_alt_m(self) -> float:
        return 2.5 if self.ardupilot else self.params["MIS_TAKEOFF_ALT"]

    def offboard_stream_ok(self, t_s: float) -> bool:
        """PX4 enters OFFBOARD only while setpoints arrive (the last within COM_OF_LOSS_T)."""
        return self.last_sp_s is not None and t_s - self.last_sp_s <= self.params["COM_OF_LOSS_T"]

    # ------------------------------------------------------------------ arming
    def arm(self, t_s: float, force: bool = False) -> int:
        if self.armed:
            return MavResult.ACCEPTED
        if self.refuse_arm and not force:
            self.say(
                SEV_CRITICAL,
                "PreArm: Throttle not neutral (injected)" if self.ardupilot else "Preflight Fail: (injected)",
            )
            return self.p.refused_result
        if not force and not self.ready(t_s):
            self.say(
                SEV_CRITICAL,
                "PreArm: Need Position Estimate" if self.ardupilot else "Preflight Fail: No valid global position",
            )
            return self.p.refused_result
        if not force and self.mode not in self.p.armable_modes:
            self.say(SEV_CRITICAL, "Arm: Mode not armable" if self.ardupilot else "Arming denied: mode not armable")
            return self.p.refused_result
        if self.mode == "OFFBOARD" and not self.offboard_stream_ok(t_s):
            self.say(SEV_CRITICAL, "Arming denied: offboard signal lost")
            return self.p.refused_result
        self.armed = True
        self.ground_since_s = t_s
        self.landed_at_s = None
        self.home_enu_m = self.world.est_pos[self.idx].copy()
        self.home_enu_m[2] = 0.0
        self.home_version += 1
        self.say(SEV_INFO, "Arming motors" if self.ardupilot else "Armed by external command")
        return MavResult.ACCEPTED

    def disarm(self, t_s: float, force: bool = False) -> int:
        if not self.armed:
            return MavResult.ACCEPTED
        if self.flying and not force:
            self.say(SEV_CRITICAL, "Disarm: vehicle is flying" if self.ardupilot else "Disarming denied: not landed")
            return self.p.refused_result
        self.armed = False
        self.ground_since_s = None
        self.takeoff_alt_m = None
        if self.flying:
            self.world.fall(self.idx)
        self.say(SEV_INFO, "Disarming motors" if self.ardupilot else "Disarmed by external command")
        return MavResult.ACCEPTED

    # ------------------------------------------------------------------ takeoff / setpoints
    def takeoff(self, alt_param_m: float, t_s: float) -> int:
        """NAV_TAKEOFF: ArduPilot param7 is the height above home, PX4 param7 is AMSL (NaN = default)."""
        if not self.armed or self.flying:
            return self.p.refused_result
        if self.ardupilot:
            if self.mode != "GUIDED" or not math.isfinite(alt_param_m):
                return MavResult.FAILED
            self.start_takeoff(max(alt_param_m, 0.5))
            return MavResult.ACCEPTED
        alt = self.param_takeoff_alt_m()
        if math.isfinite(alt_param_m) and alt_param_m - self.home_alt_amsl_m > 0.5:
            alt = alt_param_m - self.home_alt_amsl_m
        self.mode = "AUTO.TAKEOFF"
        self.start_takeoff(alt)
        return MavResult.ACCEPTED

    def start_takeoff(self, alt_m: float) -> None:
        i, w = self.idx, self.world
        self.takeoff_alt_m = alt_m
        w.flying[i] = True
        w.go_to(i, (w.est_pos[i, 0], w.est_pos[i, 1], alt_m))

    def setpoint(self, target, t_s: float) -> bool:
        """A SET_POSITION_TARGET_* already converted to world ENU; True if it was applied."""
        if self.ardupilot:
            if self.mode != "GUIDED" or not self.armed or not self.flying:
                return False
            self.apply_target(target)
            self.takeoff_alt_m = None
            self.last_vel_sp_s = t_s if target.timed_out_by_guid_timeout else None
            return True
        self.last_sp_s = t_s
        self.last_sp = target
        if self.mode != "OFFBOARD" or not self.armed:
            return False
        if not self.flying and target.climbs(self.world.est_pos[self.idx]):
            self.world.flying[self.idx] = True
        self.apply_target(target)
        return True

    def apply_target(self, target) -> None:
        """Replace every target of this vehicle (its row of World.targets) by the setpoint's."""
        t = target
        self.world.set_targets(self.idx, (*t.pos_enu_m, *t.vel_enu_m_s, *t.acc_enu_m_s2, t.yaw_rad, t.yaw_rate_rad_s))

    # ------------------------------------------------------------------ link and failure
    def gcs_heartbeat(self, src_sysid: int, mav_type: int, t_s: float) -> None:
        """Heartbeats from the GCS: ArduPilot counts SYSID_MYGCS only, PX4 any GCS-type sender."""
        if self.ardupilot and src_sysid != int(self.params["SYSID_MYGCS"]):
            return
        if not self.ardupilot and mav_type != MavType.GCS:
            return
        self.last_gcs_hb_s = t_s
        if self.gcs_failsafe:
            self.gcs_failsafe = False
            self.say(SEV_CRITICAL, "GCS Failsafe Cleared" if self.ardupilot else "Data link regained")

    def fail(self) -> None:
        """Stop responding and descend (a vehicle failure)."""
        self.failed = True
        if self.flying:
            self.world.fall(self.idx)
