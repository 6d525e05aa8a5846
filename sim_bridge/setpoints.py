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

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from mavlink_wire.mavlink_enums import (
    FORCE_SET,
    IGNORE_ACCEL,
    IGNORE_POSITION,
    IGNORE_VELOCITY,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    MavFrame,
)
from sim_bridge.geo import LocalFrame, Vec3

LOCAL_FRAMES = (MavFrame.LOCAL_NED, MavFrame.LOCAL_OFFSET_NED, MavFrame.BODY_NED, MavFrame.BODY_OFFSET_NED)
BODY_FRAMES = (MavFrame.BODY_NED, MavFrame.BODY_OFFSET_NED)
ABSOLUTE_FRAMES = (MavFrame.GLOBAL, MavFrame.GLOBAL_INT)  # altitude AMSL
RELATIVE_FRAMES = (MavFrame.GLOBAL_RELATIVE_ALT, MavFrame.GLOBAL_RELATIVE_ALT_INT)  # altitude above home
TERRAIN_FRAMES = (MavFrame.GLOBAL_TERRAIN_ALT, MavFrame.GLOBAL_TERRAIN_ALT_INT)
GLOBAL_FRAMES = ABSOLUTE_FRAMES + RELATIVE_FRAMES + TERRAIN_FRAMES  # x, y are degE7 (lat, lon)
NAN3: Vec3 = (math.nan, math.nan, math.nan)


class Target(NamedTuple):
    """A setpoint in mission ENU; NaN components are not controlled. yaw_rad is the NED heading.

    A NamedTuple: one per setpoint, built in a third of a frozen dataclass's time."""

    pos_enu_m: Vec3
    vel_enu_m_s: Vec3
    acc_enu_m_s2: Vec3
    yaw_rad: float = math.nan
    yaw_rate_rad_s: float = math.nan

    @property
    def timed_out_by_guid_timeout(self) -> bool:
        (v0, v1, v2), (a0, a1, a2) = self.vel_enu_m_s, self.acc_enu_m_s2
        finite = math.isfinite
        return finite(v0) or finite(v1) or finite(v2) or finite(a0) or finite(a1) or finite(a2)

    def climbs(self, pos_enu_m) -> bool:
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


# One setpoint's three vectors are handled in plain floats: numpy's per-call overhead on
# 3-element arrays was most of a setpoint's cost.


def _enu(vec_ned: Vec3) -> Vec3:
    """NED to ENU (the swap is its own inverse), as formation.frames.ned_to_enu."""
    n, e, d = vec_ned
    return (e, n, -d)


def _rot_yaw(vec_ned: Vec3, yaw_rad: float) -> Vec3:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    x, y, z = vec_ned
    return (c * x - s * y, s * x + c * y, z)


def _all_nan(vec) -> bool:
    return all(math.isnan(x) for x in vec)


def _masked(vec: Vec3, type_mask: int, first_bit: int) -> Vec3:
    """NaN on the axes whose ignore bit (first_bit + axis) is set."""
    return tuple(math.nan if type_mask >> (first_bit + k) & 1 else x for k, x in enumerate(vec))  # type: ignore[return-value]


MAX_POS_M, MAX_VEL_M_S = 1e7, 1e3
_LIMITS = (MAX_POS_M,) * 3 + (MAX_VEL_M_S,) * 6


_USED: dict[int, tuple[tuple[int, float], ...]] = {}  # type_mask -> (bit, limit) of the fields it uses


def _insane(ardupilot: bool, type_mask: int, values: tuple[float, ...]) -> Refused | None:
    """Refuse infinite or absurd values in the fields the mask uses (ArduPilot also NaN; PX4 reads NaN as unset).

    values: the nine of position, velocity, acceleration, in the order of the mask's bits."""
    used = _USED.get(type_mask)
    if used is None:
        used = _USED[type_mask] = tuple((b, limit) for b, limit in enumerate(_LIMITS) if not type_mask >> b & 1)
    for b, limit in used:
        x = values[b]
        if abs(x) > limit or (ardupilot and math.isnan(x)):
            return Refused(
                "values out of range",
                stop=ardupilot,
                text=None if ardupilot else "SET_POSITION_TARGET_LOCAL_NED invalid",
            )
    return None


def _keep_nan(convert, vec_enu: Vec3) -> Vec3:
    """``convert`` a local ENU point or vector to mission ENU, NaN axes staying NaN (the frames differ by
    micro-radians)."""
    out = convert(tuple(0.0 if math.isnan(x) else x for x in vec_enu))
    return tuple(math.nan if math.isnan(x) else y for x, y in zip(vec_enu, out))  # type: ignore[return-value]


def local_ned_target(
    ardupilot: bool,
    frame: int,
    type_mask: int,
    pos_ned: Vec3,
    vel_ned: Vec3,
    acc_ned: Vec3,
    yaw: float,
    yaw_rate: float,
    local: LocalFrame,
    pos_now: Callable[[], Vec3],
    yaw_now_rad: float,
) -> Target | Refused:
    """Convert one SET_POSITION_TARGET_LOCAL_NED (wire units: m, m/s, m/s^2, rad) for a vehicle at ``pos_now()``
    (mission ENU; asked only by the offset frames)."""
    insane = _insane(ardupilot, type_mask, (*pos_ned, *vel_ned, *acc_ned))
    if insane is not None:
        return insane
    yaw_t = math.nan if type_mask & IGNORE_YAW or not math.isfinite(yaw) else float(yaw)
    rate_t = math.nan if type_mask & IGNORE_YAW_RATE or not math.isfinite(yaw_rate) else float(yaw_rate)
    if ardupilot:
        return _ardupilot_local(frame, type_mask, pos_ned, vel_ned, acc_ned, yaw_t, rate_t, local, pos_now, yaw_now_rad)
    return _px4_local(frame, type_mask, pos_ned, vel_ned, acc_ned, yaw_t, rate_t, local, yaw_now_rad)


@functools.lru_cache(maxsize=1024)
def _ardupilot_rule(frame: int, type_mask: int) -> Refused | tuple[bool, bool, bool, bool]:
    """What ArduCopter makes of a frame and type mask: why it stops, or which of position, velocity and
    acceleration it takes and whether the frame is a body frame (once per frame and mask)."""
    if frame not in LOCAL_FRAMES:
        return Refused(f"frame {frame} unsupported", stop=True)
    pos_ignore = bool(type_mask & IGNORE_POSITION)
    vel_ignore = bool(type_mask & IGNORE_VELOCITY)
    acc_ignore = bool(type_mask & IGNORE_ACCEL)
    if type_mask & FORCE_SET and not acc_ignore:
        return Refused("force setpoints unsupported", stop=True)
    valid = (
        (not pos_ignore and not vel_ignore)
        or (pos_ignore and not vel_ignore)
        or (pos_ignore and vel_ignore and not acc_ignore)
        or (not pos_ignore and vel_ignore and acc_ignore)
    )
    if not valid:
        return Refused(f"type_mask 0x{type_mask:04X} invalid", stop=True)
    use_acc = not (acc_ignore or (not pos_ignore and vel_ignore))
    return not pos_ignore, not vel_ignore, use_acc, frame in BODY_FRAMES


def _ardupilot_local(frame, type_mask, pos_ned, vel_ned, acc_ned, yaw_t, rate_t, local, pos_now, yaw_now):
    rule = _ardupilot_rule(frame, type_mask)
    if isinstance(rule, Refused):
        return rule
    use_pos, use_vel, use_acc, body = rule
    pos = NAN3
    if use_pos:
        p = _enu(_rot_yaw(pos_ned, yaw_now) if body else pos_ned)
        if frame == MavFrame.LOCAL_NED:
            pos = local.to_mission_enu(p)
        else:
            (x, y, z), (dx, dy, dz) = pos_now(), local.vec_to_mission(p)
            pos = (x + dx, y + dy, z + dz)
    vel = local.vec_to_mission(_enu(_rot_yaw(vel_ned, yaw_now) if body else vel_ned)) if use_vel else NAN3
    acc = local.vec_to_mission(_enu(_rot_yaw(acc_ned, yaw_now) if body else acc_ned)) if use_acc else NAN3
    if body and math.isfinite(yaw_t):
        yaw_t = yaw_now + yaw_t
    return Target(pos, vel, acc, yaw_t, rate_t)


def _px4_local(frame, type_mask, pos_ned, vel_ned, acc_ned, yaw_t, rate_t, local, yaw_now):
    if frame == MavFrame.LOCAL_NED:
        pos = _masked(pos_ned, type_mask, 0)
        vel = _masked(vel_ned, type_mask, 3)
        acc = _masked(acc_ned, type_mask, 6)
        pos_m = _keep_nan(local.to_mission_enu, _enu(pos))
    elif frame == MavFrame.BODY_NED:
        pos_m = NAN3
        vel = NAN3 if type_mask & IGNORE_VELOCITY else _rot_yaw(vel_ned, yaw_now)
        acc = NAN3 if type_mask & IGNORE_ACCEL else _rot_yaw(acc_ned, yaw_now)
    else:
        text = f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported"
        return Refused(f"frame {frame} unsupported", text=text)
    vel_m, acc_m = _keep_nan(local.vec_to_mission, _enu(vel)), _keep_nan(local.vec_to_mission, _enu(acc))
    if not _all_nan(acc) and type_mask & FORCE_SET:
        return Refused("force unsupported", text="SET_POSITION_TARGET_LOCAL_NED force not supported")
    if _all_nan(pos_m) and _all_nan(vel) and _all_nan(acc):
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
    pos_ignore = bool(type_mask & IGNORE_POSITION)
    vel_ignore = bool(type_mask & IGNORE_VELOCITY)
    acc_ignore = bool(type_mask & IGNORE_ACCEL)
    insane = _insane(ardupilot, type_mask | IGNORE_POSITION, (0.0, 0.0, 0.0, *vel_ned, *acc_ned))  # lat/lon: below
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
            pos = (pos[0], pos[1], alt_m)
    vel = NAN3 if vel_ignore else local.vec_to_mission(_enu(vel_ned))
    acc = NAN3 if acc_ignore else local.vec_to_mission(_enu(acc_ned))
    yaw_t = math.nan if type_mask & IGNORE_YAW else float(yaw)
    rate_t = math.nan if type_mask & IGNORE_YAW_RATE else float(yaw_rate)
    if _all_nan(pos) and _all_nan(vel) and _all_nan(acc):
        return Refused("nothing to control", stop=ardupilot)
    return Target(pos, vel, acc, yaw_t, rate_t)
