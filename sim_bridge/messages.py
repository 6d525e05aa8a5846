"""Outgoing MAVLink messages as data: pure functions returning ``Msg(name, fields)``.

Wire units are produced here and only here: degE7, millimetres, cm/s, centidegrees,
milliseconds. Inputs carry their units in their names. The link encodes a Msg with
the per-peer codec; tests check the fields without a socket.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import NamedTuple

import numpy as np

from mavlink_wire.mavlink_enums import EKF_CONST_POS_MODE, EKF_POS_HORIZ_ABS, SENSOR_PREARM_CHECK, MavState, MavType
from sim_bridge.personality import Personality

# SYS_STATUS sensor bits
SENSOR_GYRO = 0x1
SENSOR_ACCEL = 0x2
SENSOR_MAG = 0x4
SENSOR_BARO = 0x8
SENSOR_GPS = 0x20
SENSOR_AHRS = 0x200000
SENSORS_BASE = SENSOR_GYRO | SENSOR_ACCEL | SENSOR_MAG | SENSOR_BARO | SENSOR_AHRS

# EKF_STATUS_REPORT flags: attitude, horizontal and vertical velocity, and once ready the horizontal
# position relative and absolute, the vertical absolute and the predicted horizontal relative and absolute
EKF_NOT_READY = 0x1 | 0x2 | 0x4 | EKF_CONST_POS_MODE
EKF_READY = 0x1 | 0x2 | 0x4 | 0x8 | EKF_POS_HORIZ_ABS | 0x20 | 0x100 | 0x200

# MAV_PROTOCOL_CAPABILITY: PARAM_FLOAT, MISSION_INT, COMMAND_INT, SET_POSITION_TARGET_LOCAL_NED,
# SET_POSITION_TARGET_GLOBAL_INT, MAVLINK2
CAPABILITIES = 0x2 | 0x4 | 0x8 | 0x80 | 0x100 | 0x2000


def _i32(x: float) -> int:
    """Round and saturate to int32 (a wire field never overflows, whatever the state)."""
    return int(min(max(round(x), -(2**31)), 2**31 - 1)) if math.isfinite(x) else 0


def _i16(x: float) -> int:
    return int(min(max(round(x), -(2**15)), 2**15 - 1)) if math.isfinite(x) else 0


def _u16(x: float) -> int:
    return int(min(max(round(x), 0), 2**16 - 1)) if math.isfinite(x) else 0


class Msg(NamedTuple):
    """One outgoing message: its MAVLink name and its wire fields, or, when a tick's messages of its kind
    were packed at once for unsigned links, its payload as MAVLink 2 sends it (fields None; the link
    frames it)."""

    name: str
    fields: dict | None
    payload: bytes | None = None


# packs N messages' payloads at once: (message name, wire columns by field name, N) -> N payloads
PackPayloads = Callable[[str, Mapping[str, np.ndarray], int], list[bytes]]


def heartbeat(p: Personality, mode: str, armed: bool, critical: bool = False) -> Msg:
    status = MavState.CRITICAL if critical else (MavState.ACTIVE if armed else MavState.STANDBY)
    return Msg(
        "HEARTBEAT",
        {
            "type": MavType.QUADROTOR,
            "autopilot": p.autopilot,
            "base_mode": p.base_mode(mode, armed),
            "custom_mode": p.encode_mode(mode),
            "system_status": status,
            "mavlink_version": 3,
        },
    )


def sys_status(ready: bool, battery_remaining_pct: int = 100, drop_rate_pct: float = 0.0) -> Msg:
    present = SENSORS_BASE | SENSOR_GPS | SENSOR_PREARM_CHECK
    health = SENSORS_BASE | ((SENSOR_GPS | SENSOR_PREARM_CHECK) if ready else 0)
    return Msg(
        "SYS_STATUS",
        {
            "onboard_control_sensors_present": present,
            "onboard_control_sensors_enabled": present,
            "onboard_control_sensors_health": health,
            "load": 200,
            "voltage_battery": 12600,
            "current_battery": 1000,
            "battery_remaining": battery_remaining_pct,
            "drop_rate_comm": int(drop_rate_pct * 100),
            "errors_comm": 0,
            "errors_count1": 0,
            "errors_count2": 0,
            "errors_count3": 0,
            "errors_count4": 0,
        },
    )


def gps_raw_int(
    time_usec: int,
    ready: bool,
    lat_deg: float,
    lon_deg: float,
    alt_amsl_m: float,
    ground_speed_m_s: float,
    course_deg: float,
    h_acc_m: float = 0.0,
) -> Msg:
    """``h_acc_m``: the horizontal accuracy (navigation.horizontal_accuracy_m; 0: not reported)."""
    return Msg(
        "GPS_RAW_INT",
        {
            "time_usec": time_usec,
            "fix_type": 3 if ready else 1,
            "lat": _i32(lat_deg * 1e7) if ready else 0,
            "lon": _i32(lon_deg * 1e7) if ready else 0,
            "alt": _i32(alt_amsl_m * 1000) if ready else 0,
            "eph": 70 if ready else 9999,
            "epv": 120 if ready else 9999,
            "vel": _u16(ground_speed_m_s * 100),
            "cog": _u16((course_deg % 360.0) * 100) % 36000,
            "satellites_visible": 14 if ready else 3,
            "h_acc": min(round(h_acc_m * 1000.0), 0xFFFFFFFE) if ready else 0,  # mm
        },
    )


def global_position_int(
    time_boot_ms: int,
    lat_deg: float,
    lon_deg: float,
    alt_amsl_m: float,
    relative_alt_m: float,
    vel_ned_m_s: tuple[float, float, float],
    yaw_rad: float,
) -> Msg:
    return Msg(
        "GLOBAL_POSITION_INT",
        {
            "time_boot_ms": time_boot_ms,
            "lat": _i32(lat_deg * 1e7),
            "lon": _i32(lon_deg * 1e7),
            "alt": _i32(alt_amsl_m * 1000),
            "relative_alt": _i32(relative_alt_m * 1000),
            "vx": _i16(vel_ned_m_s[0] * 100),
            "vy": _i16(vel_ned_m_s[1] * 100),
            "vz": _i16(vel_ned_m_s[2] * 100),
            "hdg": _u16(math.degrees(yaw_rad) % 360.0 * 100) % 36000,
        },
    )


_GPI_LO = np.array([-(2**31)] * 4 + [-(2**15)] * 3 + [0])
_GPI_HI = np.array([2**31 - 1] * 4 + [2**15 - 1] * 3 + [2**16 - 1])
GLOBAL_POSITION_INT_FIELDS = ("time_boot_ms", "lat", "lon", "alt", "relative_alt", "vx", "vy", "vz", "hdg")


def global_position_ints(
    time_boot_ms: list[int],
    lat_deg: np.ndarray,
    lon_deg: np.ndarray,
    alt_amsl_m: np.ndarray,
    relative_alt_m: np.ndarray,
    vel_ned_m_s: np.ndarray,
    yaw_rad: np.ndarray,
    pack: PackPayloads | None = None,
) -> list[Msg]:
    """:func:`global_position_int` for N vehicles at once (arrays of N, ``vel_ned_m_s`` (N, 3)):
    the same fields (tests/test_sim_wire.py compares the two), or with ``pack`` their payloads
    packed at once instead (the same bytes)."""
    with np.errstate(invalid="ignore"):
        scaled = np.column_stack(
            (lat_deg * 1e7, lon_deg * 1e7, alt_amsl_m * 1000, relative_alt_m * 1000, vel_ned_m_s * 100, yaw_rad)
        )
        scaled[:, -1] = np.degrees(scaled[:, -1]) % 360.0 * 100
        # _i32 x 4, _i16 x 3, _u16 over the columns: round half to even, saturate, non-finite to 0
        wire = np.where(np.isfinite(scaled), np.clip(np.rint(scaled), _GPI_LO, _GPI_HI), 0.0).astype(np.int64)
    wire[:, -1] %= 36000
    table = np.column_stack((np.asarray(time_boot_ms, dtype=np.int64), wire))
    if pack is None:
        return [Msg("GLOBAL_POSITION_INT", dict(zip(GLOBAL_POSITION_INT_FIELDS, row))) for row in table.tolist()]
    payloads = pack("GLOBAL_POSITION_INT", dict(zip(GLOBAL_POSITION_INT_FIELDS, table.T)), len(table))
    return [Msg("GLOBAL_POSITION_INT", None, payload) for payload in payloads]


def local_position_ned(
    time_boot_ms: int, pos_ned_m: tuple[float, float, float], vel_ned_m_s: tuple[float, float, float]
) -> Msg:
    return Msg(
        "LOCAL_POSITION_NED",
        {
            "time_boot_ms": time_boot_ms,
            "x": pos_ned_m[0],
            "y": pos_ned_m[1],
            "z": pos_ned_m[2],
            "vx": vel_ned_m_s[0],
            "vy": vel_ned_m_s[1],
            "vz": vel_ned_m_s[2],
        },
    )


def attitude(time_boot_ms: int, roll_rad: float, pitch_rad: float, yaw_rad: float, yaw_rate_rad_s: float) -> Msg:
    yaw = math.atan2(math.sin(yaw_rad), math.cos(yaw_rad))
    return Msg(
        "ATTITUDE",
        {
            "time_boot_ms": time_boot_ms,
            "roll": roll_rad,
            "pitch": pitch_rad,
            "yaw": yaw,
            "rollspeed": 0.0,
            "pitchspeed": 0.0,
            "yawspeed": yaw_rate_rad_s,
        },
    )


def vfr_hud(ground_speed_m_s: float, yaw_rad: float, alt_amsl_m: float, climb_m_s: float, armed: bool) -> Msg:
    return Msg(
        "VFR_HUD",
        {
            "airspeed": ground_speed_m_s,
            "groundspeed": ground_speed_m_s,
            "heading": _i16(math.degrees(yaw_rad)) % 360,
            "throttle": 50 if armed else 0,
            "alt": alt_amsl_m,
            "climb": climb_m_s,
        },
    )


def home_position(
    time_usec: int, lat_deg: float, lon_deg: float, alt_amsl_m: float, home_ned_m: tuple[float, float, float]
) -> Msg:
    return Msg(
        "HOME_POSITION",
        {
            "latitude": _i32(lat_deg * 1e7),
            "longitude": _i32(lon_deg * 1e7),
            "altitude": _i32(alt_amsl_m * 1000),
            "x": home_ned_m[0],
            "y": home_ned_m[1],
            "z": home_ned_m[2],
            "q": [1.0, 0.0, 0.0, 0.0],
            "approach_x": 0.0,
            "approach_y": 0.0,
            "approach_z": 0.0,
            "time_usec": time_usec,
        },
    )


def extended_sys_state(landed_state: int) -> Msg:
    return Msg("EXTENDED_SYS_STATE", {"vtol_state": 0, "landed_state": landed_state})


def ekf_status_report(ready: bool) -> Msg:
    """ArduPilot's EKF_STATUS_REPORT: absolute horizontal position once ready, constant position before."""
    return Msg(
        "EKF_STATUS_REPORT",
        {
            "flags": EKF_READY if ready else EKF_NOT_READY,
            "velocity_variance": 0.05,
            "pos_horiz_variance": 0.03,
            "pos_vert_variance": 0.02,
            "compass_variance": 0.02,
            "terrain_alt_variance": 0.0,
            "airspeed_variance": 0.0,
        },
    )


def command_ack(command: int, result: int, target_system: int = 0, target_component: int = 0) -> Msg:
    return Msg(
        "COMMAND_ACK",
        {
            "command": command,
            "result": result,
            "progress": 0,
            "result_param2": 0,
            "target_system": target_system,
            "target_component": target_component,
        },
    )


def statustext(severity: int, text: str) -> Msg:
    """STATUSTEXT (severity 0 emergency .. 7 debug); text cut to the 50 characters the field holds."""
    return Msg(
        "STATUSTEXT", {"severity": severity, "text": text[:50].encode("ascii", "replace"), "id": 0, "chunk_seq": 0}
    )


def autopilot_version(p: Personality, sysid: int) -> Msg:
    major, minor, patch = p.version
    sw = (major << 24) | (minor << 16) | (patch << 8) | 0xFF  # FIRMWARE_VERSION_TYPE_OFFICIAL
    return Msg(
        "AUTOPILOT_VERSION",
        {
            "capabilities": CAPABILITIES,
            "flight_sw_version": sw,
            "middleware_sw_version": 0,
            "os_sw_version": 0,
            "board_version": 0,
            "flight_custom_version": [0] * 8,
            "middleware_custom_version": [0] * 8,
            "os_custom_version": [0] * 8,
            "vendor_id": 0x1209,
            "product_id": 0x5740,
            "uid": 0x51B0000 + sysid,
            "uid2": [0] * 18,
        },
    )


def param_value(name: str, wire_value: float, ptype: int, count: int, index: int) -> Msg:
    return Msg(
        "PARAM_VALUE",
        {
            "param_id": name.encode("ascii"),
            "param_value": wire_value,
            "param_type": ptype,
            "param_count": count,
            "param_index": index,
        },
    )


def timesync_reply(now_ns: int, ts1: int) -> Msg:
    """Answer to a TIMESYNC request (tc1 = 0): our time in tc1, the request's ts1 echoed."""
    return Msg("TIMESYNC", {"tc1": now_ns, "ts1": ts1})


def system_time(time_unix_usec: int, time_boot_ms: int) -> Msg:
    return Msg("SYSTEM_TIME", {"time_unix_usec": time_unix_usec, "time_boot_ms": time_boot_ms})


def message_interval(message_id: int, interval_us: int) -> Msg:
    return Msg("MESSAGE_INTERVAL", {"message_id": message_id, "interval_us": interval_us})


FTP_ACK, FTP_NAK = 128, 129
FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS = 1, 2
FTP_ERR_FILE_NOT_FOUND = 10
FTP_PAYLOAD_LEN = 251


def ftp_reply(request: bytes, target_system: int, target_component: int) -> Msg:
    """FILE_TRANSFER_PROTOCOL answer to one MAVFTP request: no files are served.

    Session ends are ACKed, everything else is NAKed with FileNotFound, so that a client
    (MAVProxy fetches parameters by FTP first) falls back at once instead of timing out.
    Header: seq u16 (request + 1), session, opcode, size, req_opcode, burst_complete, pad, offset u32.
    """
    seq = (int.from_bytes(bytes(request[0:2]), "little") + 1) & 0xFFFF
    session, req_opcode = request[2], request[3]
    ack = req_opcode in (FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS)
    header = (
        seq.to_bytes(2, "little")
        + bytes([session, FTP_ACK if ack else FTP_NAK, 0 if ack else 1, req_opcode, 0, 0])
        + bytes(4)
    )
    data = header + (b"" if ack else bytes([FTP_ERR_FILE_NOT_FOUND]))
    payload = list(data) + [0] * (FTP_PAYLOAD_LEN - len(data))
    return Msg(
        "FILE_TRANSFER_PROTOCOL",
        {"target_network": 0, "target_system": target_system, "target_component": target_component, "payload": payload},
    )
