"""SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT into world-ENU targets, with each autopilot's rules.

ArduCopter (GUIDED): frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED;
a field group (position, velocity, acceleration) is ignored if any of its bits is
set; accepted combinations are pos, vel, acc, pos+vel(+acc), vel+acc; others (and
unknown frames, FORCE with acceleration) make the copter stop.
PX4: LOCAL_NED per axis, BODY_NED velocity/acceleration rotated by yaw; other
frames, FORCE and all-ignored masks are refused with a critical STATUSTEXT.
A refused setpoint is never applied: :class:`Refused` says why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formation.frames import ned_to_enu
from formation.mavlink_enums import (
    FORCE_SET,
    IGNORE_ACCEL,
    IGNORE_POSITION,
    IGNORE_VELOCITY,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    MavFrame,
)
from sim_bridge.geo import LocalFrame

LOCAL_FRAMES = (MavFrame.LOCAL_NED, MavFrame.LOCAL_OFFSET_NED, MavFrame.BODY_NED, MavFrame.BODY_OFFSET_NED)
BODY_FRAMES = (MavFrame.BODY_NED, MavFrame.BODY_OFFSET_NED)
ABSOLUTE_FRAMES = (MavFrame.GLOBAL, MavFrame.GLOBAL_INT)  # altitude AMSL
RELATIVE_FRAMES = (MavFrame.GLOBAL_RELATIVE_ALT, MavFrame.GLOBAL_RELATIVE_ALT_INT)  # altitude above home
TERRAIN_FRAMES = (MavFrame.GLOBAL_TERRAIN_ALT, MavFrame.GLOBAL_TERRAIN_ALT_INT)
GLOBAL_FRAMES = ABSOLUTE_FRAMES + RELATIVE_FRAMES + TERRAIN_FRAMES  # x, y are degE7 (lat, lon)
NAN3 = np.full(3, np.nan)


@dataclass(frozen=True)
class Target:
    """A setpoint in mission ENU; NaN components are not controlled. yaw_rad is the NED heading."""

    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    acc_enu_m_s2: np.ndarray
    yaw_rad: float = math.nan
    yaw_rate_rad_s: float = math.nan

    @property
    def timed_out_by_guid_timeout(self) -> bool:
        return bool(np.isfinite(self.vel_enu_m_s).any() or np.isfinite(self.acc_enu_m_s2).any())

    def climbs(self, pos_enu_m: np.ndarray) -> bool:
        """Would this setpoint lift a vehicle off the ground at ``pos_enu_m``?"""
        if math.isfinite(self.pos_enu_m[2]) and self.pos_enu_m[2] > pos_enu_m[2] + 0.3:
            return True
        return bool(math.isfinite(self.vel_enu_m_s[2]) and self.vel_enu_m_s[2] > 0.05)


@dataclass(frozen=True)
class Refused:
    """A setpoint that is not applied. stop: ArduPilot answers it by stopping; text: PX4's STATUSTEXT."""

    reason: str
    stop: bool = False
    text: str | None = None


def _rot_yaw(vec_ned, yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    x, y, z = vec_ned
    return np.array([c * x - s * y, s * x + c * y, z])


MAX_POS_M, MAX_VEL_M_S = 1e7, 1e3
_LIMITS = (MAX_POS_M,) * 3 + (MAX_VEL_M_S,) * 6


def _insane(ardupilot: bool, type_mask: int, *groups: np.ndarray) -> Refused | None:
    """Refuse infinite or absurd values in the fields the mask uses (ArduPilot also NaN; PX4 reads NaN as unset).

    Nine scalars: a plain loop (numpy's per-call overhead was most of a setpoint's handling)."""
    raw = [x for g in groups for x in g.tolist()]
    bad = any(
        not type_mask >> b & 1 and (abs(x) > limit or (ardupilot and math.isnan(x)))
        for b, (x, limit) in enumerate(zip(raw, _LIMITS))
    )
    if bad:
        return Refused(
            "values out of range", stop=ardupilot, text=None if ardupilot else "SET_POSITION_TARGET_LOCAL_NED invalid"
        )
    return None


def _vec_keep_nan(local: LocalFrame, vec_ned: np.ndarray) -> np.ndarray:
    """NED vector in the local frame to mission ENU, NaN axes staying NaN (the frames differ by micro-radians)."""
    v = ned_to_enu(vec_ned)
    return np.where(np.isnan(v), np.nan, local.vec_to_mission(np.nan_to_num(v)))


def local_ned_target(
    ardupilot: bool,
    frame: int,
    type_mask: int,
    pos_ned,
    vel_ned,
    acc_ned,
    yaw: float,
    yaw_rate: float,
    local: LocalFrame,
    pos_enu_m: np.ndarray,
    yaw_now_rad: float,
) -> Target | Refused:
    """Convert one SET_POSITION_TARGET_LOCAL_NED (wire units: m, m/s, m/s^2, rad) for a vehicle at ``pos_enu_m``."""
    pos_ned, vel_ned, acc_ned = (np.asarray(v, dtype=float) for v in (pos_ned, vel_ned, acc_ned))
    insane = _insane(ardupilot, type_mask, pos_ned, vel_ned, acc_ned)
    if insane is not None:
        return insane
    yaw_t = math.nan if type_mask & IGNORE_YAW or not math.isfinite(yaw) else float(yaw)
    rate_t = math.nan if type_mask & IGNORE_YAW_RATE or not math.isfinite(yaw_rate) else float(yaw_rate)
    if ardupilot:
        return _ardupilot_local(
            frame, type_mask, pos_ned, vel_ned, acc_ned, yaw_t, rate_t, local, pos_enu_m, yaw_now_rad
        )
    return _px4_local(frame, type_mask, pos_ned, vel_ned, acc_ned, yaw_t, rate_t, local, yaw_now_rad)


def _ardupilot_local(frame, type_mask, pos_ned, vel_ned, acc_ned, yaw_t, rate_t, local, pos_enu_m, yaw_now):
    if frame not in LOCAL_FRAMES:
        return Refused(f"frame {frame} unsupported", stop=True)
    pos_ignore, vel_ignore, acc_ignore = (bool(type_mask & b) for b in (IGNORE_POSITION, IGNORE_VELOCITY, IGNORE_ACCEL))
    if type_mask & FORCE_SET and not acc_ignore:
        return Refused("force setpoints unsupported", stop=True)
    body = frame in BODY_FRAMES
    valid = (
        (not pos_ignore and not vel_ignore)
        or (pos_ignore and not vel_ignore)
        or (pos_ignore and vel_ignore and not acc_ignore)
        or (not pos_ignore and vel_ignore and acc_ignore)
    )
    if not valid:
        return Refused(f"type_mask 0x{type_mask:04X} invalid", stop=True)
    pos = NAN3
    if not pos_ignore:
        p = _rot_yaw(pos_ned, yaw_now) if body else pos_ned
        if frame == MavFrame.LOCAL_NED:
            pos = local.to_mission_enu(ned_to_enu(p))
        else:
            pos = pos_enu_m + local.vec_to_mission(ned_to_enu(p))
    vel = NAN3 if vel_ignore else local.vec_to_mission(ned_to_enu(_rot_yaw(vel_ned, yaw_now) if body else vel_ned))
    acc = (
        NAN3
        if acc_ignore or (not pos_ignore and vel_ignore)
        else local.vec_to_mission(ned_to_enu(_rot_yaw(acc_ned, yaw_now) if body else acc_ned))
    )
    if body and math.isfinite(yaw_t):
        yaw_t = yaw_now + yaw_t
    return Target(pos, vel, acc, yaw_t, rate_t)


def _px4_local(frame, type_mask, pos_ned, vel_ned, acc_ned, yaw_t, rate_t, local, yaw_now):
    if frame == MavFrame.LOCAL_NED:
        pos = np.where([type_mask & 1, type_mask & 2, type_mask & 4], np.nan, pos_ned)
        vel = np.where([type_mask & 8, type_mask & 16, type_mask & 32], np.nan, vel_ned)
        acc = np.where([type_mask & 64, type_mask & 128, type_mask & 256], np.nan, acc_ned)
        pos_enu = ned_to_enu(pos)
        pos_m = np.where(np.isnan(pos_enu), np.nan, local.to_mission_enu(np.nan_to_num(pos_enu)))
    elif frame == MavFrame.BODY_NED:
        pos_m = NAN3
        vel = NAN3 if type_mask & IGNORE_VELOCITY else _rot_yaw(vel_ned, yaw_now)
        acc = NAN3 if type_mask & IGNORE_ACCEL else _rot_yaw(acc_ned, yaw_now)
    else:
        text = f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported"
        return Refused(f"frame {frame} unsupported", text=text)
    vel_m, acc_m = _vec_keep_nan(local, vel), _vec_keep_nan(local, acc)
    if np.isfinite(acc).any() and type_mask & FORCE_SET:
        return Refused("force unsupported", text="SET_POSITION_TARGET_LOCAL_NED force not supported")
    if np.isnan(pos_m).all() and np.isnan(vel).all() and np.isnan(acc).all():
        return Refused("nothing to control", text="SET_POSITION_TARGET_LOCAL_NED invalid")
    return Target(pos_m, vel_m, acc_m, yaw_t, rate_t)


def global_int_target(
    ardupilot: bool,
    frame: int,
    type_mask: int,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    vel_ned,
    acc_ned,
    yaw: float,
    yaw_rate: float,
    pos_from_geodetic,
    home_alt_amsl_m: float,
    local: LocalFrame,
) -> Target | Refused:
    """Convert one SET_POSITION_TARGET_GLOBAL_INT; ``pos_from_geodetic(lat, lon, alt_amsl)`` gives mission ENU."""
    allowed = (
        GLOBAL_FRAMES
        if ardupilot
        else (MavFrame.GLOBAL_INT, MavFrame.GLOBAL_RELATIVE_ALT_INT, MavFrame.GLOBAL_TERRAIN_ALT_INT)
    )
    if frame not in allowed:
        return Refused(
            f"frame {frame} unsupported",
            stop=ardupilot,
            text=None if ardupilot else f"SET_POSITION_TARGET_GLOBAL_INT invalid coordinate frame {frame}",
        )
    pos_ignore, vel_ignore, acc_ignore = (bool(type_mask & b) for b in (IGNORE_POSITION, IGNORE_VELOCITY, IGNORE_ACCEL))
    vel_ned, acc_ned = np.asarray(vel_ned, dtype=float), np.asarray(acc_ned, dtype=float)
    insane = _insane(ardupilot, type_mask | IGNORE_POSITION, np.zeros(3), vel_ned, acc_ned)  # lat/lon: checked below
    if insane is not None:
        return Refused(
            insane.reason, stop=ardupilot, text=None if ardupilot else "SET_POSITION_TARGET_GLOBAL_INT invalid"
        )
    if type_mask & FORCE_SET and not acc_ignore:
        return Refused(
            "force unsupported",
            stop=ardupilot,
            text=None if ardupilot else "SET_POSITION_TARGET_GLOBAL_INT force not supported",
        )
    pos = NAN3
    if not pos_ignore:
        if not (abs(lat_deg) <= 90 and abs(lon_deg) <= 180 and math.isfinite(alt_m)):
            return Refused("latitude/longitude out of range", stop=ardupilot)
        if frame in ABSOLUTE_FRAMES:
            alt_amsl = alt_m
        elif frame in RELATIVE_FRAMES:
            alt_amsl = home_alt_amsl_m + alt_m
        else:
            alt_amsl = None
        pos = pos_from_geodetic(lat_deg, lon_deg, alt_amsl if alt_amsl is not None else 0.0)
        if alt_amsl is None:  # terrain frames: height above the (flat) ground
            pos = np.array([pos[0], pos[1], alt_m])
    vel = NAN3 if vel_ignore else local.vec_to_mission(ned_to_enu(vel_ned))
    acc = NAN3 if acc_ignore else local.vec_to_mission(ned_to_enu(acc_ned))
    yaw_t = math.nan if type_mask & IGNORE_YAW else float(yaw)
    rate_t = math.nan if type_mask & IGNORE_YAW_RATE else float(yaw_rate)
    if np.isnan(pos).all() and np.isnan(vel).all() and np.isnan(acc).all():
        return Refused("nothing to control", stop=ardupilot)
    return Target(pos, vel, acc, yaw_t, rate_t)
