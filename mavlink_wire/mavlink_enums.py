"""IntEnum copies of the MAVLink constants (common.xml values) the companion and the simulator use.

The one home of these numbers: the companion (companion/live) speaks them, the simulator
(sim_bridge) answers in them. Plain integers, so neither side needs pymavlink outside its
one codec module (companion/live/codec.py, sim_bridge/link.py).
"""

from __future__ import annotations

from enum import IntEnum

GCS_SYSID = 255  # the ground station's system id (ArduPilot SYSID_MYGCS default; MAVProxy's and QGC's own)
AUTOPILOT_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1: the component id of a vehicle's autopilot


class MavCmd(IntEnum):
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_SET_MODE = 176
    DO_SET_HOME = 179
    DO_REPOSITION = 192
    COMPONENT_ARM_DISARM = 400
    GET_HOME_POSITION = 410
    GET_MESSAGE_INTERVAL = 510
    SET_MESSAGE_INTERVAL = 511
    REQUEST_MESSAGE = 512
    REQUEST_AUTOPILOT_CAPABILITIES = 520


class MavResult(IntEnum):
    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6


class MavAutopilot(IntEnum):
    ARDUPILOTMEGA = 3
    INVALID = 8
    PX4 = 12


class MavType(IntEnum):
    QUADROTOR = 2
    GCS = 6


class MavState(IntEnum):
    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5


class MavModeFlag(IntEnum):
    CUSTOM_MODE_ENABLED = 1
    AUTO_ENABLED = 4
    GUIDED_ENABLED = 8
    STABILIZE_ENABLED = 16
    MANUAL_INPUT_ENABLED = 64
    SAFETY_ARMED = 128


class MavParamType(IntEnum):
    INT32 = 6
    REAL32 = 9


class MavFrame(IntEnum):
    GLOBAL = 0
    LOCAL_NED = 1
    GLOBAL_RELATIVE_ALT = 3
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    LOCAL_OFFSET_NED = 7
    BODY_NED = 8
    BODY_OFFSET_NED = 9
    GLOBAL_TERRAIN_ALT = 10
    GLOBAL_TERRAIN_ALT_INT = 11


class LandedState(IntEnum):
    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class MsgId(IntEnum):
    HEARTBEAT = 0
    SYS_STATUS = 1
    SYSTEM_TIME = 2
    SET_MODE = 11
    GPS_RAW_INT = 24
    ATTITUDE = 30
    LOCAL_POSITION_NED = 32
    GLOBAL_POSITION_INT = 33
    VFR_HUD = 74
    AUTOPILOT_VERSION = 148
    EKF_STATUS_REPORT = 193
    HOME_POSITION = 242
    EXTENDED_SYS_STATE = 245


class DataStream(IntEnum):
    """MAV_DATA_STREAM ids of the deprecated REQUEST_DATA_STREAM (old ArduPilot)."""

    ALL = 0
    EXTENDED_STATUS = 2
    POSITION = 6
    EXTRA1 = 10
    EXTRA2 = 11
    EXTRA3 = 12


# type_mask bits of SET_POSITION_TARGET_* (POSITION_TARGET_TYPEMASK), by field group: set = ignored
IGNORE_POSITION = 0x0007
IGNORE_VELOCITY = 0x0038
IGNORE_ACCEL = 0x01C0
FORCE_SET = 0x0200  # the acceleration is a force
IGNORE_YAW = 0x0400
IGNORE_YAW_RATE = 0x0800
# SYS_STATUS onboard_control_sensors_* bit of "pre-arm checks passed" (MAV_SYS_STATUS_PREARM_CHECK)
SENSOR_PREARM_CHECK = 0x10000000
# EKF_STATUS_REPORT flags: absolute horizontal position good, constant position mode
EKF_POS_HORIZ_ABS = 0x10
EKF_CONST_POS_MODE = 0x80
