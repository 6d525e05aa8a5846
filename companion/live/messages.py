"""Outgoing MAVLink messages as plain data, built by pure functions.

An :class:`Outgoing` is a message type name and its fields in wire units; the codec
encodes it. Nothing here touches a socket, so tests compare the fields exactly.
Frames: velocities and accelerations are NED (north, east, down) in m/s and m/s^2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavlink_wire.mavlink_enums import (
    AUTOPILOT_COMPID,
    IGNORE_ACCEL,
    IGNORE_POSITION,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    DataStream,
    MavAutopilot,
    MavCmd,
    MavFrame,
    MavModeFlag,
    MavState,
    MavType,
)

TYPE_MASK_VELOCITY = IGNORE_POSITION | IGNORE_ACCEL | IGNORE_YAW | IGNORE_YAW_RATE  # 0x0DC7
TYPE_MASK_VELOCITY_ACCEL = IGNORE_POSITION | IGNORE_YAW | IGNORE_YAW_RATE  # 0x0C07


@dataclass(frozen=True)
class Outgoing:
    """One message to send: ``type`` as in pymavlink ("COMMAND_LONG"), ``fields`` by wire name."""

    type: str
    fields: dict[str, Any] = field(default_factory=dict)


def heartbeat_gcs() -> Outgoing:
    """The companion's 1 Hz heartbeat as a ground station (what ArduPilot's GCS failsafe counts)."""
    return Outgoing(
        "HEARTBEAT",
        {
            "type": int(MavType.GCS),
            "autopilot": int(MavAutopilot.INVALID),
            "base_mode": 0,
            "custom_mode": 0,
            "system_status": int(MavState.ACTIVE),
            "mavlink_version": 3,
        },
    )


def timesync_request(ts1_ns: int) -> Outgoing:
    """A TIMESYNC request (tc1 = 0): the vehicle answers with its time in tc1 and ``ts1_ns`` echoed."""
    return Outgoing("TIMESYNC", {"tc1": 0, "ts1": ts1_ns})


@dataclass(frozen=True, eq=False)
class SetpointBatch:
    """One tick's velocity setpoints: row i (``outgoing(i)``) is the
    SET_POSITION_TARGET_LOCAL_NED of vehicle ``target_system[i]``; the velocities and
    accelerations are (K, 3) arrays (read-only), so that the codec packs every row at once
    (``wire``: what it made of them, kept for the batch's other rows)."""

    time_boot_ms: int
    target_system: tuple[int, ...]
    target_component: int
    type_mask: int
    vel_ned_m_s: np.ndarray
    acc_ned_m_s2: np.ndarray
    coordinate_frame: int = int(MavFrame.LOCAL_NED)
    wire: list[Any] = field(default_factory=list, repr=False)

    def __len__(self) -> int:
        return len(self.target_system)

    def outgoing(self, i: int) -> Outgoing:
        vel, acc = self.vel_ned_m_s[i].tolist(), self.acc_ned_m_s2[i].tolist()
        return Outgoing(
            "SET_POSITION_TARGET_LOCAL_NED",
            {
                "time_boot_ms": self.time_boot_ms,
                "target_system": self.target_system[i],
                "target_component": self.target_component,
                "coordinate_frame": self.coordinate_frame,
                "type_mask": self.type_mask,
                "x": 0.0,
                "y": 0.0,
                "z": 0.0,
                "vx": vel[0],
                "vy": vel[1],
                "vz": vel[2],
                "afx": acc[0],
                "afy": acc[1],
                "afz": acc[2],
                "yaw": 0.0,
                "yaw_rate": 0.0,
            },
        )


def velocity_setpoints(
    target_systems: Sequence[int],
    target_component: int,
    time_boot_ms: int,
    vel_ned_m_s: Sequence[Sequence[float]],
    acc_ned_m_s2: Sequence[Sequence[float]] | None = None,
) -> SetpointBatch:
    """SET_POSITION_TARGET_LOCAL_NED in LOCAL_NED for several vehicles ((K, 3) velocities
    and optional accelerations): velocity, plus the acceleration feed-forward when given;
    position and yaw ignored (the autopilot keeps its yaw policy). Non-finite: ValueError."""
    vel = np.asarray(vel_ned_m_s, dtype=float).reshape(-1, 3)
    acc = np.zeros_like(vel) if acc_ned_m_s2 is None else np.asarray(acc_ned_m_s2, dtype=float).reshape(-1, 3)
    if len(vel) != len(target_systems) or acc.shape != vel.shape:
        raise ValueError(f"{len(target_systems)} vehicles, velocities {vel.shape}, accelerations {acc.shape}")
    if not (np.isfinite(vel).all() and np.isfinite(acc).all()):
        bad = ~(np.isfinite(vel).all(axis=1) & np.isfinite(acc).all(axis=1))
        raise ValueError(f"non-finite setpoint {vel[bad][0].tolist()} {acc[bad][0].tolist()}")
    mask = TYPE_MASK_VELOCITY if acc_ned_m_s2 is None else TYPE_MASK_VELOCITY_ACCEL
    vel, acc = vel.copy(), acc.copy()  # the batch's own, read-only
    vel.flags.writeable = acc.flags.writeable = False
    systems = tuple(map(int, target_systems))
    return SetpointBatch(int(time_boot_ms) & 0xFFFFFFFF, systems, target_component, mask, vel, acc)


def velocity_setpoint(
    target_system: int,
    target_component: int,
    time_boot_ms: int,
    vel_ned_m_s: Sequence[float],
    acc_ned_m_s2: Sequence[float] | None = None,
) -> Outgoing:
    """One vehicle's setpoint (see :func:`velocity_setpoints`)."""
    return velocity_setpoints(
        [target_system], target_component, time_boot_ms, [vel_ned_m_s], None if acc_ned_m_s2 is None else [acc_ned_m_s2]
    ).outgoing(0)


def command_long(
    target_system: int, target_component: int, command: int, params: Sequence[float] = (), confirmation: int = 0
) -> Outgoing:
    """COMMAND_LONG with up to seven params (the rest 0); ``confirmation`` counts resends."""
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    if len(p) != 7:
        raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(params)}")
    fields = {
        "target_system": target_system,
        "target_component": target_component,
        "command": int(command),
        "confirmation": int(confirmation) & 0xFF,
    }
    fields.update({f"param{i + 1}": p[i] for i in range(7)})
    return Outgoing("COMMAND_LONG", fields)


def arm(target_system: int, target_component: int = AUTOPILOT_COMPID, armed: bool = True) -> Outgoing:
    """MAV_CMD_COMPONENT_ARM_DISARM, param1 1 to arm, 0 to disarm."""
    return command_long(target_system, target_component, MavCmd.COMPONENT_ARM_DISARM, [1.0 if armed else 0.0])


def takeoff(target_system: int, target_component: int, altitude_m: float) -> Outgoing:
    """MAV_CMD_NAV_TAKEOFF, param7 = altitude (ArduPilot: metres above home)."""
    return command_long(
        target_system, target_component, MavCmd.NAV_TAKEOFF, [0, 0, 0, math.nan, math.nan, math.nan, altitude_m]
    )


def land(target_system: int, target_component: int = AUTOPILOT_COMPID) -> Outgoing:
    """MAV_CMD_NAV_LAND at the current position (lat/lon NaN: here)."""
    return command_long(target_system, target_component, MavCmd.NAV_LAND, [0, 0, 0, math.nan, math.nan, math.nan, 0])


def set_mode(target_system: int, target_component: int, main_mode: int, sub_mode: int = 0) -> Outgoing:
    """MAV_CMD_DO_SET_MODE with custom mode enabled: param2 the (main) custom mode,
    param3 the PX4 sub mode (0 for ArduPilot)."""
    return command_long(
        target_system, target_component, MavCmd.DO_SET_MODE, [MavModeFlag.CUSTOM_MODE_ENABLED, main_mode, sub_mode]
    )


def set_message_interval(
    target_system: int, target_component: int, message_id: int, interval_s: float | None
) -> Outgoing:
    """MAV_CMD_SET_MESSAGE_INTERVAL: param1 message id, param2 interval in us (-1: disable)."""
    interval_us = -1.0 if interval_s is None else float(round(interval_s * 1e6))
    return command_long(target_system, target_component, MavCmd.SET_MESSAGE_INTERVAL, [message_id, interval_us])


def request_data_stream(
    target_system: int, target_component: int, stream: DataStream, rate_hz: int, start: bool = True
) -> Outgoing:
    """REQUEST_DATA_STREAM (deprecated; the fallback for old ArduPilot firmware)."""
    return Outgoing(
        "REQUEST_DATA_STREAM",
        {
            "target_system": target_system,
            "target_component": target_component,
            "req_stream_id": int(stream),
            "req_message_rate": int(rate_hz),
            "start_stop": 1 if start else 0,
        },
    )


def setup_signing(target_system: int, target_component: int, key: bytes, initial_timestamp_10us: int) -> Outgoing:
    """SETUP_SIGNING: the vehicle stores ``key`` and signs from now on (32 zero bytes and
    timestamp 0 turn signing off). The key travels in plain text: use a trusted link."""
    if len(key) != 32:
        raise ValueError(f"a signing key has 32 bytes, got {len(key)}")
    return Outgoing(
        "SETUP_SIGNING",
        {
            "target_system": target_system,
            "target_component": target_component,
            "secret_key": list(key),
            "initial_timestamp": int(initial_timestamp_10us),
        },
    )
