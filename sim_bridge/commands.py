"""COMMAND_LONG / COMMAND_INT, SET_MODE and the parameter protocol, answered as the autopilots do.

Each handler returns a MAV_RESULT for the COMMAND_ACK; replies that are messages
(AUTOPILOT_VERSION, HOME_POSITION, MESSAGE_INTERVAL, PARAM_VALUE) go through
``reply``. Unknown commands are MAV_RESULT_UNSUPPORTED.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from mavlink_wire.mavlink_enums import MavCmd, MavResult, MsgId
from sim_bridge import messages as m
from sim_bridge import streams as s
from sim_bridge.autopilot import FORCE_MAGIC, Vehicle

Reply = Callable[[m.Msg], None]


class CommandContext:
    """What command handlers need from the simulator: time, streams, message builders, geodesy."""

    def __init__(
        self,
        streams: s.StreamTable,
        build_one: Callable[[Vehicle, int, float], m.Msg | None],
        enu_from_geodetic: Callable[[float, float, float], object],
    ) -> None:
        self.streams = streams
        self.build_one = build_one
        self.enu_from_geodetic = enu_from_geodetic


def _int(x: float) -> int:
    """A float parameter as an int (-1 for NaN and infinities)."""
    return int(x) if math.isfinite(x) else -1


def handle_command(
    ctx: CommandContext,
    v: Vehicle,
    command: int,
    p: list[float],
    t_s: float,
    reply: Reply,
    slot: int | None = None,
    relative_alt: bool = False,
) -> int:
    """Execute one command (params p[0..6] = param1..param7) and return its MAV_RESULT.

    slot: the stream slot of the link the command came on (message rates are per link; None: no link).
    relative_alt: param7 is above home (COMMAND_INT in a relative-altitude frame), else AMSL.
    """
    if command == MavCmd.COMPONENT_ARM_DISARM:
        force = abs(p[1] - FORCE_MAGIC) < 0.5
        return v.arm(t_s, force) if p[0] > 0.5 else v.disarm(t_s, force)
    if command == MavCmd.DO_SET_MODE:
        if v.ardupilot:
            return v.set_mode(v.p.decode_mode(_int(p[1])) if _int(p[0]) & 1 else None, t_s)
        return v.set_mode(v.p.decode_mode(_int(p[1]), max(_int(p[2]), 0)), t_s)
    if command == MavCmd.NAV_TAKEOFF:
        return v.takeoff(p[6], t_s)
    if command == MavCmd.NAV_LAND:
        return v.set_mode(v.p.land_mode, t_s)
    if command == MavCmd.NAV_RETURN_TO_LAUNCH:
        return v.set_mode(v.p.rtl_mode, t_s)
    if command in (MavCmd.SET_MESSAGE_INTERVAL, MavCmd.GET_MESSAGE_INTERVAL) and slot is None:
        return MavResult.DENIED
    if command == MavCmd.SET_MESSAGE_INTERVAL:
        return _set_interval(ctx, slot, _int(p[0]), p[1], t_s)
    if command == MavCmd.GET_MESSAGE_INTERVAL:
        msg_id = _int(p[0])
        if not 0 <= msg_id <= 0xFFFF:
            return MavResult.DENIED
        reply(m.message_interval(msg_id, ctx.streams.interval_us(slot, msg_id)))
        return MavResult.ACCEPTED
    if command in (MavCmd.REQUEST_MESSAGE, MavCmd.REQUEST_AUTOPILOT_CAPABILITIES, MavCmd.GET_HOME_POSITION):
        msg_id = {
            MavCmd.REQUEST_AUTOPILOT_CAPABILITIES: MsgId.AUTOPILOT_VERSION,
            MavCmd.GET_HOME_POSITION: MsgId.HOME_POSITION,
        }.get(command, _int(p[0]))
        return _request(ctx, v, msg_id, t_s, reply)
    if command == MavCmd.DO_SET_HOME:
        return _set_home(ctx, v, p, t_s)
    if command == MavCmd.DO_REPOSITION:
        return _reposition(ctx, v, p, t_s, relative_alt)
    return MavResult.UNSUPPORTED


def _valid_geodetic(lat_deg: float, lon_deg: float, alt_m: float) -> bool:
    return abs(lat_deg) <= 90 and abs(lon_deg) <= 180 and -1000 <= alt_m <= 20000


def _reposition(ctx: CommandContext, v: Vehicle, p: list[float], t_s: float, relative_alt: bool) -> int:
    """DO_REPOSITION: fly to lat/lon/alt (NaN keeps that coordinate). ArduPilot in GUIDED (bit 1 of
    param2 switches to it), PX4 in Hold."""
    if not v.armed or not v.flying:
        return v.p.refused_result
    if v.ardupilot and v.mode != "GUIDED":
        if not _int(p[1]) & 1 or v.set_mode("GUIDED", t_s) != MavResult.ACCEPTED:
            return MavResult.FAILED
    elif not v.ardupilot and v.mode != v.p.hold_mode:
        v.enter(v.p.hold_mode, t_s)
    target = v.world.est_pos[v.idx].copy()
    alt_amsl = p[6] + v.home_alt_amsl_m if relative_alt else p[6]
    if (
        any(math.isfinite(x) for x in p[4:6])
        and not _valid_geodetic(p[4], p[5], 0.0)
        or math.isfinite(alt_amsl)
        and not _valid_geodetic(0.0, 0.0, alt_amsl)
    ):
        return MavResult.DENIED
    if math.isfinite(p[4]) and math.isfinite(p[5]):
        target = ctx.enu_from_geodetic(p[4], p[5], alt_amsl if math.isfinite(alt_amsl) else v.home_alt_amsl_m)
        if not math.isfinite(alt_amsl):
            target[2] = v.world.est_pos[v.idx, 2]
    elif math.isfinite(alt_amsl):
        target[2] = alt_amsl - v.home_alt_amsl_m  # the ground is flat: height above home
    v.world.go_to(v.idx, target)
    v.last_vel_sp_s = None
    return MavResult.ACCEPTED


def _set_interval(ctx: CommandContext, slot: int, msg_id: int, interval_us: float, t_s: float) -> int:
    if not math.isfinite(interval_us):
        return MavResult.DENIED
    if interval_us < -0.5:
        interval = math.inf
    elif interval_us < 0.5:
        interval = None  # the default rate
    else:
        interval = interval_us * 1e-6
    if not ctx.streams.set_interval(slot, msg_id, interval, t_s):
        return MavResult.DENIED
    return MavResult.ACCEPTED


def _request(ctx: CommandContext, v: Vehicle, msg_id: int, t_s: float, reply: Reply) -> int:
    msg = ctx.build_one(v, msg_id, t_s)
    if msg is None:
        return MavResult.FAILED if msg_id == MsgId.HOME_POSITION else MavResult.DENIED
    reply(msg)
    return MavResult.ACCEPTED


def _set_home(ctx: CommandContext, v: Vehicle, p: list[float], t_s: float) -> int:
    if not v.ready(t_s):
        return MavResult.FAILED
    if p[0] > 0.5:
        home = v.world.est_pos[v.idx].copy()
        home[2] = 0.0
    else:
        if not _valid_geodetic(p[4], p[5], p[6]):  # also false for NaN
            return MavResult.FAILED
        home = ctx.enu_from_geodetic(p[4], p[5], p[6])
    v.home_enu_m = home
    v.home_version += 1
    return MavResult.ACCEPTED


# ---------------------------------------------------------------- parameters


def param_names(v: Vehicle) -> list[str]:
    return list(v.params)


def param_msg(v: Vehicle, name: str) -> m.Msg:
    names = param_names(v)
    ptype = v.p.params[name].type
    return m.param_value(name, v.p.param_to_wire(v.params[name], ptype), ptype, len(names), names.index(name))


def param_read(v: Vehicle, name: str, index: int) -> m.Msg | None:
    """PARAM_REQUEST_READ: by index if >= 0, else by name; None for an unknown parameter."""
    names = param_names(v)
    if index >= 0:
        return param_msg(v, names[index]) if index < len(names) else None
    return param_msg(v, name) if name in v.params else None


def param_set(v: Vehicle, name: str, wire_value: float) -> m.Msg | None:
    """PARAM_SET: store and echo the new value; None (no answer, as the autopilots do) if unknown."""
    if name not in v.params or not math.isfinite(wire_value):
        return None
    v.params[name] = v.p.param_from_wire(wire_value, v.p.params[name].type)
    v.apply_params()
    return param_msg(v, name)
